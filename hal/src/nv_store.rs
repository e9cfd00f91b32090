//! Non-volatile memory and the power-fail-safe record store on it (issue 16, item 1).
//!
//! [`NonVolatileMemory`] is the device: a few kilobytes of byte-addressed memory that keeps its
//! contents through resets and power loss (FRAM, EEPROM, or a flash sector behind a driver). A
//! write may be cut short by a power loss at any byte, leaving a prefix of the new bytes and
//! the old bytes after it.
//!
//! The [`RecordStore`] keeps small records (the anti-replay high-water mark, the image-id
//! high-water mark, keys) on it so that such a torn write never loses a record: each record has
//! two slots of [`SLOT_LEN`] bytes, and each write goes to the slot that does *not* hold the
//! newest valid copy, with a sequence number one higher and a CRC-32 over the slot. A reader
//! takes the valid slot with the higher sequence number; a torn slot fails its CRC and the other
//! slot, the previous value, is read instead. Each write is read back and compared.
//!
//! A record neither of whose slots is valid is one of two things: never written (both slots
//! erased, all 0xff or all 0x00), which [`RecordStore::load`] reports as `None`; or corrupt
//! (at least one slot holds something that is not a valid copy), which it reports as
//! [`RecordError::Corrupt`], so a caller never mistakes a damaged record for a first boot. (A
//! power loss during the very first write of a record also reads as corrupt: fail closed.)
//!
//! Slot layout (little-endian): magic `b"RS"` (2 bytes), record id (1), payload length (1),
//! sequence number (4), payload (up to [`MAX_RECORD_LEN`]), CRC-32/ISO-HDLC of all the bytes
//! before it (4).

use crate::{Error as _, ErrorKind, ErrorType};

/// Byte-addressed non-volatile memory.
pub trait NonVolatileMemory: ErrorType {
    /// Size of the memory in bytes.
    fn capacity(&self) -> u32;

    /// Reads `buf.len()` bytes from `offset`.
    ///
    /// Fails with [`ErrorKind::OutOfRange`] past the end.
    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), Self::Error>;

    /// Writes `data` at `offset`. A power loss during the write leaves any prefix of `data`
    /// written and the old bytes after it.
    ///
    /// Fails with [`ErrorKind::OutOfRange`] past the end.
    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), Self::Error>;
}

impl<T: NonVolatileMemory + ?Sized> NonVolatileMemory for &mut T {
    fn capacity(&self) -> u32 {
        T::capacity(self)
    }
    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), Self::Error> {
        T::read(self, offset, buf)
    }
    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), Self::Error> {
        T::write(self, offset, data)
    }
}

/// Bytes of one slot; a record takes two.
pub const SLOT_LEN: usize = 64;
/// Slot header: magic, record id, length, sequence number.
const HEADER_LEN: usize = 8;
/// The CRC-32 after the payload.
const CRC_LEN: usize = 4;
/// Longest record payload.
pub const MAX_RECORD_LEN: usize = SLOT_LEN - HEADER_LEN - CRC_LEN;
/// Marks a written slot (erased memory reads 0xff or 0x00, never this).
const MAGIC: [u8; 2] = *b"RS";
/// CRC of a slot.
const SLOT_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Which record: record `n` lives in slots `2n` and `2n + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RecordId(pub u8);

/// Why a record could not be read or written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum RecordError {
    /// The memory failed (the kind it reported).
    Device(ErrorKind),
    /// The payload is longer than [`MAX_RECORD_LEN`].
    TooLong {
        /// The payload's length.
        len: usize,
    },
    /// The record's slots lie past the end of the memory.
    OutOfSpace {
        /// The record.
        record: RecordId,
    },
    /// The read-back of a written slot differed from what was written.
    VerifyFailed {
        /// The record.
        record: RecordId,
    },
    /// The caller's buffer is shorter than the stored payload.
    BufferTooSmall {
        /// The stored payload's length.
        len: usize,
    },
    /// Neither slot holds a valid copy and at least one is not erased: the record was written
    /// and is now damaged (not a record that was never written).
    Corrupt {
        /// The record.
        record: RecordId,
    },
}

impl crate::Error for RecordError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Device(kind) => *kind,
            Self::TooLong { .. } | Self::BufferTooSmall { .. } => ErrorKind::OutOfRange,
            Self::OutOfSpace { .. } => ErrorKind::Full,
            Self::VerifyFailed { .. } => ErrorKind::Other,
            Self::Corrupt { .. } => ErrorKind::SensorFault,
        }
    }
}

/// A valid slot's sequence number and payload length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct SlotInfo {
    sequence: u32,
    len: usize,
}

/// The record store over a non-volatile memory.
#[derive(Debug)]
pub struct RecordStore<N> {
    memory: N,
}

impl<N: NonVolatileMemory> RecordStore<N> {
    /// The store on `memory` (nothing is read until asked).
    pub const fn new(memory: N) -> Self {
        Self { memory }
    }

    /// The memory back.
    pub fn into_inner(self) -> N {
        self.memory
    }

    /// Reads the newest valid copy of `record` into `buf`; returns its length, or `None` when
    /// the record was never written (both slots erased). Neither slot valid and one not
    /// erased is [`RecordError::Corrupt`].
    pub fn load(&mut self, record: RecordId, buf: &mut [u8]) -> Result<Option<usize>, RecordError> {
        let mut slot = [0u8; SLOT_LEN];
        let Some((index, info)) = self.newest(record, &mut slot)? else {
            for index in 0..2 {
                self.read_slot(record, index, &mut slot)?;
                if !is_erased(&slot) {
                    return Err(RecordError::Corrupt { record });
                }
            }
            return Ok(None);
        };
        let out = buf
            .get_mut(..info.len)
            .ok_or(RecordError::BufferTooSmall { len: info.len })?;
        // `newest` left the other slot in `slot` when it was read second: read the winner again.
        self.read_slot(record, index, &mut slot)?;
        let payload = slot
            .get(HEADER_LEN..HEADER_LEN + info.len)
            .ok_or(RecordError::BufferTooSmall { len: info.len })?;
        out.copy_from_slice(payload);
        Ok(Some(info.len))
    }

    /// Writes `payload` as the new value of `record`, into the slot not holding the newest
    /// valid copy, then reads it back. A power loss at any point leaves either the old or the
    /// new value readable.
    pub fn store(&mut self, record: RecordId, payload: &[u8]) -> Result<(), RecordError> {
        if payload.len() > MAX_RECORD_LEN {
            return Err(RecordError::TooLong { len: payload.len() });
        }
        let mut slot = [0u8; SLOT_LEN];
        let (index, sequence) = match self.newest(record, &mut slot)? {
            Some((newest, info)) => (1 - newest, info.sequence.wrapping_add(1)),
            None => (0, 1),
        };
        let len = encode_slot(record, sequence, payload, &mut slot);
        let written = slot.get(..len).unwrap_or_default();
        let offset = slot_offset(record, index)?;
        self.memory
            .write(offset, written)
            .map_err(|e| RecordError::Device(e.kind()))?;
        let mut check = [0u8; SLOT_LEN];
        self.read_slot(record, index, &mut check)?;
        if check.get(..len) != Some(written) {
            return Err(RecordError::VerifyFailed { record });
        }
        Ok(())
    }

    /// The slot (0 or 1) holding the newest valid copy of `record`, and its header.
    fn newest(
        &mut self,
        record: RecordId,
        scratch: &mut [u8; SLOT_LEN],
    ) -> Result<Option<(usize, SlotInfo)>, RecordError> {
        self.check_space(record)?;
        let mut best: Option<(usize, SlotInfo)> = None;
        for index in 0..2 {
            self.read_slot(record, index, scratch)?;
            let Some(info) = decode_slot(record, scratch) else {
                continue;
            };
            let newer = match best {
                None => true,
                // Serial-number arithmetic: survives the wrap of the sequence number.
                Some((_, b)) => (info.sequence.wrapping_sub(b.sequence) as i32) > 0,
            };
            if newer {
                best = Some((index, info));
            }
        }
        Ok(best)
    }

    fn read_slot(
        &mut self,
        record: RecordId,
        index: usize,
        slot: &mut [u8; SLOT_LEN],
    ) -> Result<(), RecordError> {
        let offset = slot_offset(record, index)?;
        self.memory
            .read(offset, slot)
            .map_err(|e| RecordError::Device(e.kind()))
    }

    fn check_space(&self, record: RecordId) -> Result<(), RecordError> {
        let end = slot_offset(record, 1)? as usize + SLOT_LEN;
        if end > self.memory.capacity() as usize {
            return Err(RecordError::OutOfSpace { record });
        }
        Ok(())
    }

    /// Checks that `record` fits the memory (so a later write cannot fail for space).
    pub fn fits(&self, record: RecordId) -> bool {
        self.check_space(record).is_ok()
    }

    /// The memory, to inject faults in a test or to read it raw.
    pub fn memory_mut(&mut self) -> &mut N {
        &mut self.memory
    }
}

fn slot_offset(record: RecordId, index: usize) -> Result<u32, RecordError> {
    let slot = usize::from(record.0) * 2 + index;
    u32::try_from(slot * SLOT_LEN).map_err(|_| RecordError::OutOfSpace { record })
}

/// Writes the slot bytes for `payload` (at most [`MAX_RECORD_LEN`]); returns their length.
fn encode_slot(
    record: RecordId,
    sequence: u32,
    payload: &[u8],
    slot: &mut [u8; SLOT_LEN],
) -> usize {
    let len = payload.len().min(MAX_RECORD_LEN);
    let [m0, m1] = MAGIC;
    let [s0, s1, s2, s3] = sequence.to_le_bytes();
    let header = [m0, m1, record.0, len as u8, s0, s1, s2, s3];
    for (dst, src) in slot
        .iter_mut()
        .zip(header.iter().chain(payload.iter().take(len)))
    {
        *dst = *src;
    }
    let body = HEADER_LEN + len;
    let crc = SLOT_CRC.checksum(slot.get(..body).unwrap_or_default());
    if let Some(dst) = slot.get_mut(body..body + CRC_LEN) {
        dst.copy_from_slice(&crc.to_le_bytes());
    }
    body + CRC_LEN
}

/// Whether a slot reads as erased memory (all 0xff, as flash and EEPROM erase, or all 0x00).
fn is_erased(slot: &[u8; SLOT_LEN]) -> bool {
    slot.iter().all(|&b| b == 0xff) || slot.iter().all(|&b| b == 0)
}

/// The header of a valid slot of `record`, or `None` for an erased, torn or foreign one.
fn decode_slot(record: RecordId, slot: &[u8; SLOT_LEN]) -> Option<SlotInfo> {
    let [m0, m1, id, len, s0, s1, s2, s3, ..] = *slot;
    let len = usize::from(len);
    if [m0, m1] != MAGIC || id != record.0 || len > MAX_RECORD_LEN {
        return None;
    }
    let body = HEADER_LEN + len;
    let stored = slot.get(body..body + CRC_LEN)?;
    let crc = SLOT_CRC.checksum(slot.get(..body)?);
    if stored != crc.to_le_bytes() {
        return None;
    }
    Some(SlotInfo {
        sequence: u32::from_le_bytes([s0, s1, s2, s3]),
        len,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RAM standing in for the memory, with a power loss after `tear_after` bytes of a write.
    struct Ram {
        bytes: [u8; 512],
        tear_after: Option<usize>,
    }

    impl ErrorType for Ram {
        type Error = ErrorKind;
    }

    impl NonVolatileMemory for Ram {
        fn capacity(&self) -> u32 {
            self.bytes.len() as u32
        }
        fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), ErrorKind> {
            let start = offset as usize;
            let src = self
                .bytes
                .get(start..start + buf.len())
                .ok_or(ErrorKind::OutOfRange)?;
            buf.copy_from_slice(src);
            Ok(())
        }
        fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorKind> {
            let start = offset as usize;
            let n = self.tear_after.take().unwrap_or(data.len()).min(data.len());
            let dst = self
                .bytes
                .get_mut(start..start + n)
                .ok_or(ErrorKind::OutOfRange)?;
            dst.copy_from_slice(&data[..n]);
            if n < data.len() {
                return Err(ErrorKind::Other);
            }
            Ok(())
        }
    }

    fn erased() -> RecordStore<Ram> {
        RecordStore::new(Ram {
            bytes: [0xff; 512],
            tear_after: None,
        })
    }

    fn load_u32(store: &mut RecordStore<Ram>, record: RecordId) -> Option<u32> {
        let mut buf = [0u8; 4];
        let n = store.load(record, &mut buf).unwrap()?;
        assert_eq!(n, 4);
        Some(u32::from_le_bytes(buf))
    }

    #[test]
    fn erased_memory_holds_no_record() {
        let mut store = erased();
        assert_eq!(load_u32(&mut store, RecordId(0)), None);
    }

    #[test]
    fn newest_write_wins_and_records_are_independent() {
        let mut store = erased();
        for v in 1..=5u32 {
            store.store(RecordId(0), &v.to_le_bytes()).unwrap();
            store.store(RecordId(1), &(100 + v).to_le_bytes()).unwrap();
        }
        assert_eq!(load_u32(&mut store, RecordId(0)), Some(5));
        assert_eq!(load_u32(&mut store, RecordId(1)), Some(105));
    }

    #[test]
    fn torn_write_at_every_byte_leaves_the_previous_value() {
        // Length of one 4-byte record's slot bytes: header 8 + payload 4 + CRC 4.
        let written = HEADER_LEN + 4 + CRC_LEN;
        for tear in 0..written {
            let mut store = erased();
            store.store(RecordId(2), &7u32.to_le_bytes()).unwrap();
            store.store(RecordId(2), &8u32.to_le_bytes()).unwrap();
            store.memory_mut().tear_after = Some(tear);
            assert!(store.store(RecordId(2), &9u32.to_le_bytes()).is_err());
            assert_eq!(load_u32(&mut store, RecordId(2)), Some(8), "torn at {tear}");
            // The next write after the power loss works and wins.
            store.store(RecordId(2), &10u32.to_le_bytes()).unwrap();
            assert_eq!(load_u32(&mut store, RecordId(2)), Some(10), "after {tear}");
        }
    }

    #[test]
    fn a_record_with_both_slots_damaged_is_corrupt_not_absent() {
        let mut store = erased();
        store.store(RecordId(1), &7u32.to_le_bytes()).unwrap();
        store.store(RecordId(1), &8u32.to_le_bytes()).unwrap();
        // One bit flipped in each slot's payload: both fail their CRC.
        for slot in [2usize, 3] {
            store.memory_mut().bytes[slot * SLOT_LEN + HEADER_LEN] ^= 0x01;
        }
        let mut buf = [0u8; 4];
        assert_eq!(
            store.load(RecordId(1), &mut buf),
            Err(RecordError::Corrupt {
                record: RecordId(1)
            })
        );
        // Never written (erased) is still absent, and one damaged slot leaves the other.
        assert_eq!(store.load(RecordId(0), &mut buf), Ok(None));
        store.store(RecordId(1), &9u32.to_le_bytes()).unwrap();
        assert_eq!(load_u32(&mut store, RecordId(1)), Some(9));
    }

    #[test]
    fn sequence_numbers_compare_across_the_wrap() {
        let mut store = erased();
        let mut slot = [0u8; SLOT_LEN];
        let n = encode_slot(RecordId(0), u32::MAX, &1u32.to_le_bytes(), &mut slot);
        store.memory_mut().write(0, &slot[..n]).unwrap();
        let n = encode_slot(RecordId(0), 0, &2u32.to_le_bytes(), &mut slot);
        store
            .memory_mut()
            .write(SLOT_LEN as u32, &slot[..n])
            .unwrap();
        assert_eq!(load_u32(&mut store, RecordId(0)), Some(2));
    }

    #[test]
    fn bad_arguments_are_named() {
        let mut store = erased();
        assert_eq!(
            store.store(RecordId(0), &[0u8; MAX_RECORD_LEN + 1]),
            Err(RecordError::TooLong {
                len: MAX_RECORD_LEN + 1
            })
        );
        store.store(RecordId(0), &[1u8; 8]).unwrap();
        let mut short = [0u8; 4];
        assert_eq!(
            store.load(RecordId(0), &mut short),
            Err(RecordError::BufferTooSmall { len: 8 })
        );
        assert!(!store.fits(RecordId(4)));
        assert!(store.fits(RecordId(3)));
        assert_eq!(
            store.store(RecordId(4), &[1]),
            Err(RecordError::OutOfSpace {
                record: RecordId(4)
            })
        );
    }
}
