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
//! * The telemetry-counter high-water mark, the same way with [`TELEMETRY_COUNTER_WINDOW`]:
//!   every telemetry packet carries a counter the ground checks (issue 16, item 8), so a reset
//!   never sends a counter twice and a replayed old packet is refused by the ground.
//! * A key installed by re-keying, and one waiting for confirmation ([`crate::keys`]).
//!
//! A record that reads as corrupt ([`RecordError::Corrupt`], or a payload of the wrong length)
//! is not a first boot. The anti-replay ceiling, the telemetry-counter ceiling and the key
//! records are then *lost*: a critical [`EventCode::RecordCorrupt`] names the record, and every
//! telecommand but `Rekey` is refused ([`RejectReason::RecordsLost`]) until the first
//! telecommand under a new key confirms it (while the active-key record itself is lost, `Rekey`
//! passes only under a pending key, or when no re-keying ever began: the key in use may be a
//! retired one); that rewrites the lost records (a new key makes
//! every telecommand and telemetry packet recorded before unusable, whatever its counter). A
//! corrupt image-id ceiling is re-established at once [`IMAGE_ID_JUMP`] above the highest id in
//! mass memory.

use hal::{
    Board, Error as _, ErrorKind, MassMemory, NonVolatileMemory, ObjectId, RecordError, RecordId,
    RecordStore,
};
use protocol::{
    EventCode, EventValue, ImageManifest, MANIFEST_RECORD_MAX_LEN, RejectReason, Severity,
    encode_manifest_record, parse_manifest_record,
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
/// Record of the telemetry-counter ceiling.
pub const TELEMETRY_COUNTER_RECORD: RecordId = RecordId(4);

/// Counters reserved by one write of the anti-replay ceiling.
pub const COUNTER_WINDOW: u32 = 64;
/// Image ids reserved by one write of the image-id ceiling.
pub const IMAGE_ID_WINDOW: u32 = 16;
/// Telemetry counters reserved by one write of the telemetry-counter ceiling (an image chunk
/// is a packet: a 35-pair survey of 1024² images is about 1,500 packets, two writes).
pub const TELEMETRY_COUNTER_WINDOW: u32 = 1024;
/// How far above the highest stored image id new ids start when the image-id ceiling is
/// corrupt (ids deleted before the reset lie below it with high probability; the ground's
/// archive refuses a reused id as a manifest conflict, so a reuse is seen, not silent).
pub const IMAGE_ID_JUMP: u32 = 1 << 16;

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
    /// The ceiling stored in `record` (`None` when the record was never written). A record of
    /// the wrong length is [`RecordError::Corrupt`] like one whose slots both fail their CRC.
    pub fn restore<N: NonVolatileMemory>(
        nv: &mut N,
        record: RecordId,
        window: u32,
    ) -> Result<Self, RecordError> {
        let mut buf = [0u8; 8];
        let ceiling = match RecordStore::new(nv).load(record, &mut buf) {
            Ok(Some(4)) => {
                let [a, b, c, d, ..] = buf;
                Some(u32::from_le_bytes([a, b, c, d]))
            }
            Ok(Some(_)) | Err(RecordError::BufferTooSmall { .. }) => {
                return Err(RecordError::Corrupt { record });
            }
            Ok(None) => None,
            Err(e) => return Err(e),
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
    /// Restores what survived the reset: the keys, the anti-replay floor, the telemetry counter
    /// and the next image id from the non-volatile memory, the image table from mass memory.
    /// What could not be read is tried again on every poll ([`Self::retry_restore`]).
    pub(crate) fn restore<B: Board>(&mut self, hw: &mut B) {
        self.restore_keys(hw.nv());
        self.restore_marks(hw.nv());
        self.images_restored = self.restore_images(hw.memory());
    }

    /// Tries again what the boot could not read (a memory that failed to answer).
    pub(crate) fn retry_restore<B: Board>(&mut self, hw: &mut B) {
        if !self.keys_restored {
            self.restore_keys(hw.nv());
        }
        self.restore_marks(hw.nv());
        if !self.images_restored {
            self.images_restored = self.restore_images(hw.memory());
        }
    }

    /// Rebuilds the downlink table from mass memory (issue 16, item 2): every image whose
    /// manifest object is intact is held for downlink again and will be announced again (and
    /// sealed, if the reset came between its manifest and its seal). An image whose manifest
    /// is absent or damaged (a reset mid-capture) and a manifest without its image are deleted,
    /// with an [`EventCode::ImageDeleted`] event whose second value is 2. A memory that fails
    /// to answer deletes nothing: the image stays and the table is rebuilt again on a later
    /// poll. Returns whether the whole directory was read. The next image id is above every id
    /// found.
    fn restore_images<M: MassMemory>(&mut self, memory: &mut M) -> bool {
        let mut after = None;
        let mut complete = true;
        for _ in 0..MAX_BOOT_OBJECTS {
            let id = match memory.next_object(after) {
                Ok(Some(id)) => id,
                Ok(None) => break,
                Err(_) => return false,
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
                Ok(Some(manifest)) => {
                    // The manifest is written before the image is sealed: a reset between the
                    // two leaves a whole image, sealed here.
                    let _ = memory.seal(id);
                    // A full table leaves the rest in memory, to be found at the next boot.
                    let _ = self.downlink.restore(manifest);
                }
                Ok(None) => {
                    let _ = memory.delete(id);
                    let _ = memory.delete(manifest_object(image_id));
                    self.event(
                        Severity::Warning,
                        EventCode::ImageDeleted,
                        &[EventValue::U32(image_id), EventValue::U32(2)],
                    );
                }
                Err(_) => complete = false,
            }
        }
        complete
    }

    /// Reads the high-water marks not read yet (a failed read is tried again before the next
    /// command, image id or telemetry packet needs it).
    fn restore_marks<N: NonVolatileMemory>(&mut self, nv: &mut N) {
        if self.counters.is_none() {
            match HighWaterMark::restore(nv, COUNTER_RECORD, COUNTER_WINDOW) {
                Ok(mark) => {
                    if let Some(ceiling) = mark.ceiling() {
                        self.verifier.skip_to(ceiling);
                    }
                    self.counters = Some(mark);
                }
                Err(RecordError::Corrupt { .. }) => {
                    self.counters = Some(HighWaterMark::unknown(COUNTER_RECORD, COUNTER_WINDOW));
                    self.record_lost(COUNTER_RECORD);
                }
                Err(_) => {}
            }
        }
        if self.image_ids.is_none() {
            match HighWaterMark::restore(nv, IMAGE_ID_RECORD, IMAGE_ID_WINDOW) {
                Ok(mark) => {
                    if let Some(ceiling) = mark.ceiling() {
                        self.next_image_id = self.next_image_id.max(ceiling.saturating_add(1));
                    }
                    self.image_ids = Some(mark);
                }
                Err(RecordError::Corrupt { .. }) => {
                    self.next_image_id = self.next_image_id.saturating_add(IMAGE_ID_JUMP);
                    self.image_ids = Some(HighWaterMark::unknown(IMAGE_ID_RECORD, IMAGE_ID_WINDOW));
                    self.event(
                        Severity::Critical,
                        EventCode::RecordCorrupt,
                        &[
                            EventValue::U32(u32::from(IMAGE_ID_RECORD.0)),
                            EventValue::U32(1),
                        ],
                    );
                }
                Err(_) => {}
            }
        }
        if self.telemetry_counters.is_none() {
            let window = TELEMETRY_COUNTER_WINDOW;
            match HighWaterMark::restore(nv, TELEMETRY_COUNTER_RECORD, window) {
                Ok(mark) => {
                    let next = mark.ceiling().map_or(0, |c| c.saturating_add(1));
                    let key = self.verifier.active_key().telemetry_key();
                    self.outbox.rekey(key, next);
                    self.telemetry_counters = Some(mark);
                }
                Err(RecordError::Corrupt { .. }) => {
                    self.telemetry_counters =
                        Some(HighWaterMark::unknown(TELEMETRY_COUNTER_RECORD, window));
                    self.record_lost(TELEMETRY_COUNTER_RECORD);
                }
                Err(_) => {}
            }
        }
    }

    /// Marks `record` lost (once), with a critical event naming it.
    pub(crate) fn record_lost(&mut self, record: RecordId) {
        let bit = 1u8 << (record.0 & 7);
        if self.lost_records & bit == 0 {
            self.lost_records |= bit;
            self.event(
                Severity::Critical,
                EventCode::RecordCorrupt,
                &[EventValue::U32(u32::from(record.0)), EventValue::U32(1)],
            );
        }
    }

    /// After a new key was confirmed: the lost records are written again (the anti-replay
    /// ceiling already was, by the confirming telecommand), each with an event.
    pub(crate) fn reestablish_records(&mut self) {
        for record in 0..8u8 {
            if self.lost_records & (1 << record) != 0 {
                self.event(
                    Severity::Critical,
                    EventCode::RecordCorrupt,
                    &[EventValue::U32(u32::from(record)), EventValue::U32(0)],
                );
            }
        }
        self.lost_records = 0;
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

    /// The highest telemetry counter the outbox may use in this poll: the persisted ceiling,
    /// raised first when this poll's packets could pass it. `None` (nothing sent) until the
    /// ceiling was read once. A failed write does not stop the downlink: the counters then run
    /// on unpersisted, so after a reset some may repeat, and the ground refuses those as
    /// replays (the lander is heard again once it passes them), never accepts one twice.
    pub(crate) fn telemetry_ceiling<N: NonVolatileMemory>(&mut self, nv: &mut N) -> Option<u32> {
        if self.telemetry_counters.is_none() {
            self.restore_marks(nv);
        }
        let next = self.outbox.next_counter()?;
        let mark = self.telemetry_counters.as_mut()?;
        let needed = next.saturating_add(crate::outbox::MAX_PACKETS_PER_POLL as u32);
        // While the record is lost the ground refuses these counters anyway (until a new key);
        // the record is written again only once a new key is confirmed.
        if self.lost_records & (1 << TELEMETRY_COUNTER_RECORD.0) != 0 {
            return Some(needed);
        }
        match mark.cover(nv, needed) {
            Ok(_) => mark.ceiling(),
            Err(_) => Some(needed),
        }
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

/// Writes the manifest object of a compressed image (before the image is sealed), so the
/// image survives a reset.
pub(crate) fn store_manifest<M: MassMemory>(
    memory: &mut M,
    manifest: &ImageManifest,
) -> Result<(), ErrorKind> {
    let mut record = [0u8; MANIFEST_RECORD_MAX_LEN];
    let len = encode_manifest_record(manifest, &mut record).map_err(|_| ErrorKind::OutOfRange)?;
    let bytes = record.get(..len).ok_or(ErrorKind::OutOfRange)?;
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

/// The manifest of image `image_id` from its manifest object: `Some` if that is intact and
/// agrees with the image's length, `None` if it is absent or does not (the image was cut by a
/// reset), and the memory's error if it failed to answer (which says nothing of the image).
fn load_manifest<M: MassMemory>(
    memory: &mut M,
    image_id: u32,
) -> Result<Option<ImageManifest>, ErrorKind> {
    let mut record = [0u8; MANIFEST_RECORD_MAX_LEN];
    let id = manifest_object(image_id);
    let len = match memory.read(id, 0, &mut record) {
        Ok(len) => len,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.kind()),
    };
    let stored = memory.len(ObjectId(image_id)).map_err(|e| e.kind())?;
    let manifest = record
        .get(..len)
        .and_then(|bytes| parse_manifest_record(bytes).ok());
    Ok(manifest.filter(|m| m.image_id == image_id && m.byte_len == stored))
}
