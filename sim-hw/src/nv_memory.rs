//! The lander's simulated non-volatile memory (issue 16, item 1): bytes that survive a reset of
//! the flight software (a new `Lander` over the same devices), erased to 0xff like flash or
//! EEPROM, with fault injection for a power loss in the middle of a write.

use hal::{ErrorKind, ErrorType, NonVolatileMemory};

/// Size of the simulated non-volatile memory, bytes (a small FRAM).
pub const NV_MEMORY_BYTES: u32 = 8 * 1024;

/// Simulated non-volatile memory.
#[derive(Debug, Clone)]
pub struct SimNvMemory {
    bytes: Vec<u8>,
    tear_after: Option<usize>,
    failing: bool,
    failing_reads: u32,
    writes: u64,
}

impl SimNvMemory {
    /// Erased memory of `capacity` bytes.
    pub fn new(capacity: u32) -> Self {
        Self {
            bytes: vec![0xff; capacity as usize],
            tear_after: None,
            failing: false,
            failing_reads: 0,
            writes: 0,
        }
    }

    /// Memory holding `bytes` (its capacity is their length): contents kept from before, for
    /// instance the device server's file of the board's memory.
    pub fn from_bytes(bytes: Vec<u8>) -> Self {
        Self {
            bytes,
            tear_after: None,
            failing: false,
            failing_reads: 0,
            writes: 0,
        }
    }

    /// The next write loses power after `bytes` bytes: that prefix is written, the rest keeps
    /// its old contents, and the write reports [`ErrorKind::Other`] (a real lander would not see
    /// the return at all).
    pub fn tear_next_write(&mut self, bytes: usize) {
        self.tear_after = Some(bytes);
    }

    /// The next `reads` reads fail with [`ErrorKind::Timeout`] (a memory that misses a few
    /// answers), then reads work again.
    pub fn fail_next_reads(&mut self, reads: u32) {
        self.failing_reads = reads;
    }

    /// Every read and write fails with [`ErrorKind::Timeout`] while `failing` is set.
    pub fn set_failing(&mut self, failing: bool) {
        self.failing = failing;
    }

    /// Writes completed or torn so far (the medium's endurance is counted in these).
    pub fn writes(&self) -> u64 {
        self.writes
    }

    /// The raw contents.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    fn range(&self, offset: u32, len: usize) -> Result<std::ops::Range<usize>, ErrorKind> {
        let start = offset as usize;
        let end = start.checked_add(len).ok_or(ErrorKind::OutOfRange)?;
        if end > self.bytes.len() {
            return Err(ErrorKind::OutOfRange);
        }
        Ok(start..end)
    }
}

impl Default for SimNvMemory {
    fn default() -> Self {
        Self::new(NV_MEMORY_BYTES)
    }
}

impl ErrorType for SimNvMemory {
    type Error = ErrorKind;
}

impl NonVolatileMemory for SimNvMemory {
    fn capacity(&self) -> u32 {
        self.bytes.len() as u32
    }

    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), ErrorKind> {
        if self.failing {
            return Err(ErrorKind::Timeout);
        }
        if self.failing_reads > 0 {
            self.failing_reads -= 1;
            return Err(ErrorKind::Timeout);
        }
        let range = self.range(offset, buf.len())?;
        buf.copy_from_slice(&self.bytes[range]);
        Ok(())
    }

    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorKind> {
        if self.failing {
            return Err(ErrorKind::Timeout);
        }
        let range = self.range(offset, data.len())?;
        self.writes += 1;
        let n = self.tear_after.take().unwrap_or(data.len()).min(data.len());
        self.bytes[range.start..range.start + n].copy_from_slice(&data[..n]);
        if n < data.len() {
            return Err(ErrorKind::Other);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use hal::{RecordId, RecordStore, SLOT_LEN};

    use super::*;

    fn load(store: &mut RecordStore<&mut SimNvMemory>, record: RecordId) -> Option<Vec<u8>> {
        let mut buf = [0u8; 48];
        let n = store.load(record, &mut buf).unwrap()?;
        Some(buf[..n].to_vec())
    }

    #[test]
    fn torn_write_at_any_byte_leaves_the_previous_record_readable() {
        // A 40-byte record (like a key record): its slot write is 52 bytes; tear it at each.
        let old = [0x11u8; 40];
        let new = [0x22u8; 40];
        let mut torn_reads_new = 0;
        for tear in 0..=SLOT_LEN {
            let mut nv = SimNvMemory::default();
            let mut store = RecordStore::new(&mut nv);
            store.store(RecordId(3), &[0x00; 40]).unwrap();
            store.store(RecordId(3), &old).unwrap();
            store.memory_mut().tear_next_write(tear);
            let result = store.store(RecordId(3), &new);
            let read = load(&mut store, RecordId(3)).unwrap();
            if result.is_ok() {
                // Torn at or past the slot's end: the write was whole.
                assert!(tear >= 52, "tear {tear} reported success");
                assert_eq!(read, new);
                torn_reads_new += 1;
            } else {
                assert_eq!(read, old, "torn at byte {tear}");
            }
        }
        // Tears at 52..=64 bytes cut nothing: 13 whole writes, 52 torn ones.
        assert_eq!(torn_reads_new, 13);
    }

    #[test]
    fn failing_memory_is_an_error_not_an_empty_record() {
        let mut nv = SimNvMemory::default();
        nv.set_failing(true);
        let mut store = RecordStore::new(&mut nv);
        let mut buf = [0u8; 8];
        assert_eq!(
            store.load(RecordId(0), &mut buf),
            Err(hal::RecordError::Device(ErrorKind::Timeout))
        );
    }
}
