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

use hal::{
    Board, Error as _, ErrorKind, MassMemory, NonVolatileMemory, ObjectId, RecordError, RecordId,
    RecordStore,
};
use protocol::{
    EventCode, EventValue, ImageManifest, MTU, RejectReason, Severity, Telemetry, encode_telemetry,
    parse_telemetry,
};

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

/// Mass-memory objects with this bit set hold the manifest of the image named by the other
/// bits (as an image-manifest telemetry packet: CRC-checked, and what the ground is sent).
/// Image ids stay below it.
pub const MANIFEST_OBJECT_BIT: u32 = 1 << 31;
/// Most mass-memory objects looked at when the image table is rebuilt at boot (images, their
/// manifests, and strays from a reset mid-capture).
pub const MAX_BOOT_OBJECTS: usize = 4 * crate::downlink::MAX_STORED_IMAGES;

/// The object holding the manifest of image `image_id`.
pub const fn manifest_object(image_id: u32) -> ObjectId {
    ObjectId(image_id | MANIFEST_OBJECT_BIT)
}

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
        self.restore_keys(hw.nv());
        self.restore_marks(hw.nv());
        self.restore_images(hw.memory());
    }

    /// Rebuilds the downlink table from mass memory (issue 16, item 2): every sealed image whose
    /// manifest object is intact is held for downlink again and will be announced again; an
    /// image without a usable manifest (a reset mid-capture) and a manifest without its image
    /// are deleted, with an [`EventCode::ImageDeleted`] event whose second value is 2. The next
    /// image id is above every id found.
    fn restore_images<M: MassMemory>(&mut self, memory: &mut M) {
        let mut after = None;
        for _ in 0..MAX_BOOT_OBJECTS {
            let Ok(Some(id)) = memory.next_object(after) else {
                break;
            };
            after = Some(id);
            let image_id = id.0 & !MANIFEST_OBJECT_BIT;
            if id.0 & MANIFEST_OBJECT_BIT != 0 {
                let orphan = matches!(
                    memory.len(ObjectId(image_id)),
                    Err(e) if e.kind() == ErrorKind::NotFound
                );
                if orphan {
                    let _ = memory.delete(id);
                }
                continue;
            }
            self.next_image_id = self.next_image_id.max(image_id.saturating_add(1));
            match load_manifest(memory, image_id) {
                Some(manifest) => {
                    // A full table leaves the rest in memory, to be found at the next boot.
                    let _ = self.downlink.restore(manifest);
                }
                None => {
                    let _ = memory.delete(id);
                    let _ = memory.delete(manifest_object(image_id));
                    self.event(
                        Severity::Warning,
                        EventCode::ImageDeleted,
                        &[EventValue::U32(image_id), EventValue::U32(2)],
                    );
                }
            }
        }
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
    id < MANIFEST_OBJECT_BIT && mark.as_mut().is_some_and(|m| m.cover(nv, id).is_ok())
}

/// Writes the manifest object of a sealed image, so the image survives a reset.
pub(crate) fn store_manifest<M: MassMemory>(
    memory: &mut M,
    manifest: &ImageManifest,
) -> Result<(), ErrorKind> {
    let mut packet = [0u8; MTU];
    let telemetry = Telemetry::ImageManifest(*manifest);
    let len = encode_telemetry(0, manifest.captured_at, &telemetry, &mut packet)
        .map_err(|_| ErrorKind::OutOfRange)?;
    let bytes = packet.get(..len).ok_or(ErrorKind::OutOfRange)?;
    let id = manifest_object(manifest.image_id);
    match memory.create(id, len as u32) {
        Err(e) if e.kind() == ErrorKind::Busy => {
            memory.delete(id).map_err(|e| e.kind())?;
            memory.create(id, len as u32).map_err(|e| e.kind())?;
        }
        other => other.map_err(|e| e.kind())?,
    }
    memory.append(id, bytes).map_err(|e| e.kind())?;
    memory.seal(id).map_err(|e| e.kind())
}

/// The manifest of image `image_id` from its manifest object, if that is intact and agrees
/// with the image's length.
fn load_manifest<M: MassMemory>(memory: &mut M, image_id: u32) -> Option<ImageManifest> {
    let mut packet = [0u8; MTU];
    let id = manifest_object(image_id);
    let len = memory.read(id, 0, &mut packet).ok()?;
    let (_, telemetry) = parse_telemetry(packet.get(..len)?).ok()?;
    let Telemetry::ImageManifest(manifest) = telemetry else {
        return None;
    };
    let stored = memory.len(ObjectId(image_id)).ok()?;
    (manifest.image_id == image_id && manifest.byte_len == stored).then_some(manifest)
}
