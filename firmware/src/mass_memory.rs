//! Mass memory in PSRAM: the `hal::MassMemory` object store over one byte buffer. Objects are
//! extents kept sorted by offset; a new object takes the first gap that holds its reservation
//! (first fit), `seal` gives back the unwritten tail, `delete` frees the extent. It does not
//! survive a reset (the PSRAM keeps its bytes, but the table is in RAM): an image not yet
//! acknowledged is captured again after a reset, as on the host.

use hal::{ErrorKind, ObjectId};
use heapless::Vec;

/// Objects held at once (a full survey is 70 images).
pub const MAX_OBJECTS: usize = 128;

#[derive(Debug, Clone, Copy)]
struct Extent {
    id: ObjectId,
    offset: usize,
    len: usize,
    reserved: usize,
    sealed: bool,
}

/// The object store.
pub struct PsramMemory {
    bytes: &'static mut [u8],
    extents: Vec<Extent, MAX_OBJECTS>,
}

impl PsramMemory {
    /// An empty store over `bytes`.
    pub fn new(bytes: &'static mut [u8]) -> Self {
        Self {
            bytes,
            extents: Vec::new(),
        }
    }

    fn find(&self, id: ObjectId) -> Result<usize, ErrorKind> {
        self.extents
            .iter()
            .position(|e| e.id == id)
            .ok_or(ErrorKind::NotFound)
    }

    /// Where a reservation of `size` bytes fits first, and at which table index.
    fn first_fit(&self, size: usize) -> Option<(usize, usize)> {
        let mut start = 0usize;
        for (i, e) in self.extents.iter().enumerate() {
            if e.offset.saturating_sub(start) >= size {
                return Some((i, start));
            }
            start = e.offset + e.reserved;
        }
        (self.bytes.len().saturating_sub(start) >= size).then_some((self.extents.len(), start))
    }

    fn reserved(&self) -> usize {
        self.extents.iter().map(|e| e.reserved).sum()
    }
}

impl hal::ErrorType for PsramMemory {
    type Error = ErrorKind;
}

impl hal::MassMemory for PsramMemory {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), ErrorKind> {
        if self.find(id).is_ok() {
            return Err(ErrorKind::Busy);
        }
        let size = capacity as usize;
        let (index, offset) = self.first_fit(size).ok_or(ErrorKind::Full)?;
        let extent = Extent {
            id,
            offset,
            len: 0,
            reserved: size,
            sealed: false,
        };
        self.extents
            .insert(index, extent)
            .map_err(|_| ErrorKind::Full)
    }

    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        let i = self.find(id)?;
        let e = self.extents.get_mut(i).ok_or(ErrorKind::NotFound)?;
        let end = e.len.checked_add(data.len()).ok_or(ErrorKind::Full)?;
        if e.sealed || end > e.reserved {
            return Err(ErrorKind::Full);
        }
        let at = e.offset + e.len;
        self.bytes
            .get_mut(at..e.offset + end)
            .ok_or(ErrorKind::Full)?
            .copy_from_slice(data);
        e.len = end;
        Ok(())
    }

    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        let i = self.find(id)?;
        let e = self.extents.get_mut(i).ok_or(ErrorKind::NotFound)?;
        e.reserved = e.len;
        e.sealed = true;
        Ok(())
    }

    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let e = *self
            .extents
            .get(self.find(id)?)
            .ok_or(ErrorKind::NotFound)?;
        let start = (offset as usize).min(e.len);
        let n = buf.len().min(e.len - start);
        let src = self
            .bytes
            .get(e.offset + start..e.offset + start + n)
            .ok_or(ErrorKind::Other)?;
        buf.get_mut(..n)
            .ok_or(ErrorKind::Other)?
            .copy_from_slice(src);
        Ok(n)
    }

    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        let e = self
            .extents
            .get(self.find(id)?)
            .ok_or(ErrorKind::NotFound)?;
        Ok(e.len as u32)
    }

    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        let i = self.find(id)?;
        if i < self.extents.len() {
            self.extents.remove(i);
        }
        Ok(())
    }

    fn free_bytes(&mut self) -> u32 {
        self.bytes.len().saturating_sub(self.reserved()) as u32
    }

    fn capacity_bytes(&self) -> u32 {
        self.bytes.len() as u32
    }

    /// The smallest id above `after` (the table is sorted by offset, not id: one scan of at
    /// most [`MAX_OBJECTS`] extents). After a reset the table is empty, so this lists nothing.
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        Ok(self
            .extents
            .iter()
            .map(|e| e.id)
            .filter(|id| after.is_none_or(|a| *id > a))
            .min())
    }
}
