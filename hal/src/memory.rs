//! Mass memory for images: a small object store. An image stays here until the ground
//! acknowledges it (DESIGN section 4), so the store outlives any one downlink pass.

use crate::ErrorType;

/// The name of a stored object (the lander uses the image id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectId(pub u32);

/// Non-volatile storage for compressed images, written and read in pieces.
pub trait MassMemory: ErrorType {
    /// Creates an empty object `id` that will hold at most `capacity` bytes, reserving the space.
    ///
    /// Fails with [`ErrorKind::Full`](crate::ErrorKind::Full) when the space is not free, and
    /// [`ErrorKind::Busy`](crate::ErrorKind::Busy) when `id` exists already.
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), Self::Error>;

    /// Appends `data` to object `id`.
    ///
    /// Fails with [`ErrorKind::Full`](crate::ErrorKind::Full) past its reserved capacity and
    /// [`ErrorKind::NotFound`](crate::ErrorKind::NotFound) for an unknown id.
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), Self::Error>;

    /// Shrinks the reservation of `id` to what has been written and marks it complete.
    fn seal(&mut self, id: ObjectId) -> Result<(), Self::Error>;

    /// Reads up to `buf.len()` bytes of `id` from `offset`; returns how many were read (0 at or
    /// past the end).
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, Self::Error>;

    /// The number of bytes written to `id`.
    fn len(&mut self, id: ObjectId) -> Result<u32, Self::Error>;

    /// Deletes `id` and frees its space.
    fn delete(&mut self, id: ObjectId) -> Result<(), Self::Error>;

    /// Bytes still free for new objects.
    fn free_bytes(&mut self) -> u32;

    /// The object directory: the smallest id above `after` (from the first with `None`), or
    /// `None` past the last. The lander lists what survived a reset with it.
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, Self::Error>;

    /// Total capacity in bytes.
    fn capacity_bytes(&self) -> u32;
}

impl<T: MassMemory + ?Sized> MassMemory for &mut T {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), Self::Error> {
        T::create(self, id, capacity)
    }
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), Self::Error> {
        T::append(self, id, data)
    }
    fn seal(&mut self, id: ObjectId) -> Result<(), Self::Error> {
        T::seal(self, id)
    }
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, Self::Error> {
        T::read(self, id, offset, buf)
    }
    fn len(&mut self, id: ObjectId) -> Result<u32, Self::Error> {
        T::len(self, id)
    }
    fn delete(&mut self, id: ObjectId) -> Result<(), Self::Error> {
        T::delete(self, id)
    }
    fn free_bytes(&mut self) -> u32 {
        T::free_bytes(self)
    }
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, Self::Error> {
        T::next_object(self, after)
    }
    fn capacity_bytes(&self) -> u32 {
        T::capacity_bytes(self)
    }
}
