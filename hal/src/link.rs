//! The radio link to the ground, as a non-blocking byte stream. Packets on it are COBS-framed by
//! `protocol`; the link itself knows nothing of packets.

use crate::ErrorType;

/// A non-blocking, full-duplex byte link.
pub trait Link: ErrorType {
    /// How many bytes [`write`](Self::write) would accept right now (the radio's credit).
    fn writable(&mut self) -> usize;

    /// Queues up to `bytes.len()` bytes for sending and returns how many were taken (possibly 0).
    fn write(&mut self, bytes: &[u8]) -> Result<usize, Self::Error>;

    /// Moves received bytes into `buf` and returns how many (0 when nothing has arrived).
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error>;
}

impl<T: Link + ?Sized> Link for &mut T {
    fn writable(&mut self) -> usize {
        T::writable(self)
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, Self::Error> {
        T::write(self, bytes)
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error> {
        T::read(self, buf)
    }
}
