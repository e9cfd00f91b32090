//! The board's non-volatile memory, for now a buffer in RAM: it keeps the record store's bytes
//! for as long as the firmware runs but NOT through a reset (issue 15 item 4 wants it served by
//! the device server over the device wire so that it does; not done yet). After a reset the
//! lander therefore boots with erased memory, as on a first boot.

use hal::ErrorKind;

/// Size of the memory, bytes (the same as sim-hw's `NV_MEMORY_BYTES`).
pub const NV_MEMORY_BYTES: usize = 8 * 1024;

/// Non-volatile memory in RAM (erased: all 0xff).
pub struct RamNvMemory {
    bytes: [u8; NV_MEMORY_BYTES],
}

impl RamNvMemory {
    /// Erased memory.
    pub const fn new() -> Self {
        Self {
            bytes: [0xff; NV_MEMORY_BYTES],
        }
    }

    fn range(&self, offset: u32, len: usize) -> Result<core::ops::Range<usize>, ErrorKind> {
        let start = offset as usize;
        let end = start.checked_add(len).ok_or(ErrorKind::OutOfRange)?;
        if end > self.bytes.len() {
            return Err(ErrorKind::OutOfRange);
        }
        Ok(start..end)
    }
}

impl hal::ErrorType for RamNvMemory {
    type Error = ErrorKind;
}

impl hal::NonVolatileMemory for RamNvMemory {
    fn capacity(&self) -> u32 {
        NV_MEMORY_BYTES as u32
    }

    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), ErrorKind> {
        let range = self.range(offset, buf.len())?;
        buf.copy_from_slice(self.bytes.get(range).ok_or(ErrorKind::OutOfRange)?);
        Ok(())
    }

    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorKind> {
        let range = self.range(offset, data.len())?;
        self.bytes
            .get_mut(range)
            .ok_or(ErrorKind::OutOfRange)?
            .copy_from_slice(data);
        Ok(())
    }
}
