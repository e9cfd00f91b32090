//! What the lander keeps across a reset (issue 16, items 1, 2 and 9), in the board's
//! non-volatile record store ([`hal::RecordStore`]: two slots a record, sequence number, CRC,
//! so a power loss mid-write leaves the previous value).
//!
//! * The anti-replay high-water mark: before a telecommand takes effect its counter must be at
//!   or below the persisted ceiling; when it is not, the ceiling is raised to the counter plus
//!   [`COUNTER_WINDOW`] first (one write per window of commands spares the medium). At boot the
//!   verifier resumes from the ceiling, so no counter accepted before the reset is accepted
//!   again; the ground's next counters skip at most one window (it reads the new floor from
//!   housekeeping's `last_command_counter`).
//! * The image-id high-water mark, the same way with [`IMAGE_ID_WINDOW`]: ids stay unique across
//!   resets, even for images deleted before the reset.
//! * A key installed by re-keying, and one waiting for confirmation ([`crate::keys`]).

use hal::{Board, NonVolatileMemory, RecordError, RecordId, RecordStore};
use protocol::RejectReason;

use crate::lander::Lander;

/// Record of the anti-replay counter ceiling.
pub const COUNTER_RECORD: RecordId = RecordId(0);
/// Record of the image-id ceiling.
pub const IMAGE_ID_RECORD: RecordId = RecordId(1);
/// Record of the key in use after a confirmed re-keying.
pub const ACTIVE_KEY_RECORD: RecordId = RecordId(2);
/// Record of a key uplinked by re-keying and not yet confirmed.
pub const PENDING_KEY_RECORD: RecordId = RecordId(3);

/// Counters reserved by one write of the anti-replay ceiling.
pub const COUNTER_WINDOW: u32 = 64;
/// Image ids reserved by one write of the image-id ceiling.
pub const IMAGE_ID_WINDOW: u32 = 16;

/// A persisted ceiling: every value at or below it may have been used before a reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HighWaterMark {
    record: RecordId,
    window: u32,
    ceiling: Option<u32>,
}

impl HighWaterMark {
    /// The ceiling stored in `record` (`None` when the record was never written).
    pub fn restore<N: NonVolatileMemory>(
        nv: &mut N,
        record: RecordId,
        window: u32,
    ) -> Result<Self, RecordError> {
        let mut buf = [0u8; 4];
        let ceiling = match RecordStore::new(nv).load(record, &mut buf)? {
            Some(4) => Some(u32::from_le_bytes(buf)),
            // A record of the wrong length is not ours: treat it as the highest mark, so nothing
            // is ever reused (the ground then sees every counter refused and can re-provision).
            Some(_) => Some(u32::MAX),
            None => None,
        };
        Ok(Self {
            record,
            window,
            ceiling,
        })
    }

    /// A mark that was never written (before [`restore`](Self::restore) could run).
    pub const fn unknown(record: RecordId, window: u32) -> Self {
        Self {
            record,
            window,
            ceiling: None,
        }
    }

    /// The persisted ceiling.
    pub const fn ceiling(&self) -> Option<u32> {
        self.ceiling
    }

    /// Makes sure `value` is at or below the persisted ceiling, raising it to `value + window`
    /// (saturating) first when it is not. Returns whether a write was needed.
    pub fn cover<N: NonVolatileMemory>(
        &mut self,
        nv: &mut N,
        value: u32,
    ) -> Result<bool, RecordError> {
        if self.ceiling.is_some_and(|c| value <= c) {
            return Ok(false);
        }
        let ceiling = value.saturating_add(self.window);
        RecordStore::new(nv).store(self.record, &ceiling.to_le_bytes())?;
        self.ceiling = Some(ceiling);
        Ok(true)
    }
}

impl Lander<'_> {
    /// Restores what survived the reset: the anti-replay floor and the next image id from the
    /// non-volatile memory (the images themselves in [`crate::downlink`]).
    pub(crate) fn restore<B: Board>(&mut self, hw: &mut B) {
        self.restore_marks(hw.nv());
    }

    /// Reads the high-water marks not read yet (a failed read is tried again before the next
    /// command or image id needs it).
    fn restore_marks<N: NonVolatileMemory>(&mut self, nv: &mut N) {
        if self.counters.is_none()
            && let Ok(mark) = HighWaterMark::restore(nv, COUNTER_RECORD, COUNTER_WINDOW)
        {
            if let Some(ceiling) = mark.ceiling() {
                self.verifier.skip_to(ceiling);
            }
            self.counters = Some(mark);
        }
        if self.image_ids.is_none()
            && let Ok(mark) = HighWaterMark::restore(nv, IMAGE_ID_RECORD, IMAGE_ID_WINDOW)
        {
            if let Some(ceiling) = mark.ceiling() {
                self.next_image_id = self.next_image_id.max(ceiling.saturating_add(1));
            }
            self.image_ids = Some(mark);
        }
    }

    /// Makes sure the accepted `counter` is covered by the persisted ceiling before its command
    /// takes effect. A memory that cannot be read or written refuses the command.
    pub(crate) fn persist_counter<B: Board>(
        &mut self,
        hw: &mut B,
        counter: u32,
    ) -> Result<(), RejectReason> {
        self.restore_marks(hw.nv());
        let mark = self.counters.as_mut().ok_or(RejectReason::HardwareFault)?;
        mark.cover(hw.nv(), counter)
            .map(|_| ())
            .map_err(|_| RejectReason::HardwareFault)
    }
}

/// Reserves image id `id` in the persisted ceiling before it is used; false when the memory
/// cannot be read or written (the id must not be used then).
pub(crate) fn reserve_image_id<N: NonVolatileMemory>(
    nv: &mut N,
    mark: &mut Option<HighWaterMark>,
    id: u32,
) -> bool {
    if mark.is_none() {
        *mark = HighWaterMark::restore(nv, IMAGE_ID_RECORD, IMAGE_ID_WINDOW).ok();
    }
    mark.as_mut().is_some_and(|m| m.cover(nv, id).is_ok())
}
