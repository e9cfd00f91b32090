//! The board's non-volatile memory as a client of the device wire (issue 15 item 4): the device
//! server keeps the bytes (sim-hw's `SimNvMemory`, one per server), so they outlive a reset of
//! the emulated board as an FRAM's would. A read or write goes in chunks of at most
//! [`MAX_NV_CHUNK`] bytes, in order, each with the control timeout of the other devices: a
//! write cut short leaves a prefix of the new bytes, which the record store tolerates.

use device_wire::{MAX_NV_CHUNK, NvChunk, Request, Response};
use hal::ErrorKind;

use crate::devices::{Bus, CONTROL_TIMEOUT_US, call, expect_done};

/// Size of the memory, bytes (sim-hw's `NV_MEMORY_BYTES`, which the server serves).
pub const NV_MEMORY_BYTES: u32 = 8 * 1024;

/// The non-volatile memory behind the device server.
#[derive(Clone, Copy)]
pub struct BoardNvMemory {
    /// The device wire.
    pub bus: Bus,
}

impl BoardNvMemory {
    /// Refuses a range past the end before anything crosses the wire.
    fn check(offset: u32, len: usize) -> Result<(), ErrorKind> {
        let len = u32::try_from(len).map_err(|_| ErrorKind::OutOfRange)?;
        match offset.checked_add(len) {
            Some(end) if end <= NV_MEMORY_BYTES => Ok(()),
            _ => Err(ErrorKind::OutOfRange),
        }
    }
}

impl hal::ErrorType for BoardNvMemory {
    type Error = ErrorKind;
}

impl hal::NonVolatileMemory for BoardNvMemory {
    fn capacity(&self) -> u32 {
        NV_MEMORY_BYTES
    }

    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), ErrorKind> {
        Self::check(offset, buf.len())?;
        let mut at = offset;
        // Bounded: at most NV_MEMORY_BYTES / MAX_NV_CHUNK chunks (checked above).
        for chunk in buf.chunks_mut(MAX_NV_CHUNK) {
            let len = u8::try_from(chunk.len()).map_err(|_| ErrorKind::OutOfRange)?;
            match call(
                self.bus,
                Request::NvRead { offset: at, len },
                CONTROL_TIMEOUT_US,
            )? {
                Response::NvData(data) if data.len() == chunk.len() => {
                    chunk.copy_from_slice(&data);
                }
                _ => return Err(ErrorKind::Other),
            }
            at = at.saturating_add(u32::from(len));
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorKind> {
        Self::check(offset, data.len())?;
        let mut at = offset;
        for chunk in data.chunks(MAX_NV_CHUNK) {
            let bytes = NvChunk::from_slice(chunk).map_err(|_| ErrorKind::OutOfRange)?;
            expect_done(
                self.bus,
                Request::NvWrite {
                    offset: at,
                    data: bytes,
                },
            )?;
            at = at.saturating_add(u32::try_from(chunk.len()).map_err(|_| ErrorKind::OutOfRange)?);
        }
        Ok(())
    }
}
