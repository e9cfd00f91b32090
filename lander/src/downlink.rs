//! Reliable image downlink (DESIGN section 4): every stored image is announced by its manifest,
//! sent chunk by chunk at the MTU, re-sent chunk by chunk as the ground asks (selective repeat),
//! and deleted from mass memory only when the ground acknowledges the whole image. An image whose
//! transfer is not acknowledged within the acknowledgement timeout is announced again, at most
//! `max_announcements` times; then the lander gives up on it (it stays in memory, and an event
//! says so) so that one lost image cannot hold up the rest.

use hal::{Duration, Instant, MassMemory, ObjectId};
use heapless::{Deque, Vec};
use protocol::{
    ChunkRange, IMAGE_CHUNK_LEN, ImageChunk, ImageManifest, RetransmissionRequest, Telemetry,
    chunk_span,
};

/// Most images held in mass memory at once (awaiting downlink or acknowledgement).
pub const MAX_STORED_IMAGES: usize = 96;
/// Most chunk ranges waiting for retransmission, over all images.
pub const MAX_RESEND_RANGES: usize = 128;

/// One stored image and where its transfer stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredImage {
    /// Its manifest (as announced).
    pub manifest: ImageManifest,
    chunks: u16,
    next_chunk: u16,
    /// When the last chunk went out, or the manifest was last re-announced.
    waiting_since: Option<Instant>,
    announcements: u8,
    abandoned: bool,
    /// Restored from mass memory after a reset: announce it again, then wait for the ground to
    /// ask for what it misses.
    announce_pending: bool,
}

/// Why a request about an image was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DownlinkError {
    /// No stored image has that id.
    UnknownImage,
    /// A requested chunk is past the image's last chunk, or a range is empty.
    BadRange,
    /// The store of images or of resend requests is full.
    Full,
}

/// What the downlink wants the lander to report.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum DownlinkNotice {
    /// Re-announce this manifest (no acknowledgement came in time).
    Announce(ImageManifest),
    /// Gave up on this image after the last announcement.
    GaveUp(u32),
}

/// The set of stored images and the retransmission queue.
#[derive(Debug, Default)]
pub struct Downlink {
    images: Vec<StoredImage, MAX_STORED_IMAGES>,
    resend: Deque<(u32, ChunkRange), MAX_RESEND_RANGES>,
}

impl Downlink {
    /// No images.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of images held.
    pub fn stored(&self) -> usize {
        self.images.len()
    }

    /// Whether another image can be tracked.
    pub fn has_room(&self) -> bool {
        !self.images.is_full()
    }

    /// Adds a sealed image for downlink (its manifest is queued by the caller).
    pub fn add(&mut self, manifest: ImageManifest) -> Result<(), DownlinkError> {
        let chunks = manifest
            .chunk_count()
            .map_err(|_| DownlinkError::BadRange)?;
        self.images
            .push(StoredImage {
                manifest,
                chunks,
                next_chunk: 0,
                waiting_since: None,
                announcements: 1,
                abandoned: false,
                announce_pending: false,
            })
            .map_err(|_| DownlinkError::Full)
    }

    /// Adds an image found in mass memory at boot: it may have been sent in whole or in part
    /// before the reset, so it is announced again (by [`tick`](Self::tick)) and its chunks go
    /// out when the ground asks for them.
    pub fn restore(&mut self, manifest: ImageManifest) -> Result<(), DownlinkError> {
        if self
            .images
            .iter()
            .any(|i| i.manifest.image_id == manifest.image_id)
        {
            return Ok(());
        }
        let chunks = manifest
            .chunk_count()
            .map_err(|_| DownlinkError::BadRange)?;
        self.images
            .push(StoredImage {
                manifest,
                chunks,
                next_chunk: chunks,
                waiting_since: None,
                announcements: 0,
                abandoned: false,
                announce_pending: true,
            })
            .map_err(|_| DownlinkError::Full)
    }

    /// Whether an image of this id is held.
    pub fn holds(&self, image_id: u32) -> bool {
        self.images.iter().any(|i| i.manifest.image_id == image_id)
    }

    /// The ground holds `image_id` whole: forget it (the caller deletes it from memory).
    pub fn acknowledge(&mut self, image_id: u32) -> Result<(), DownlinkError> {
        let index = self
            .images
            .iter()
            .position(|i| i.manifest.image_id == image_id)
            .ok_or(DownlinkError::UnknownImage)?;
        self.images.remove(index);
        // Pending resends of it are skipped when they come up.
        Ok(())
    }

    /// Checks a retransmission request completely, then queues it (all or nothing).
    pub fn request(&mut self, request: &RetransmissionRequest) -> Result<(), DownlinkError> {
        let image = self
            .images
            .iter_mut()
            .find(|i| i.manifest.image_id == request.image_id)
            .ok_or(DownlinkError::UnknownImage)?;
        for range in &request.missing {
            let end = u32::from(range.first) + u32::from(range.count);
            if range.count == 0 || end > u32::from(image.chunks) {
                return Err(DownlinkError::BadRange);
            }
        }
        if self.resend.capacity() - self.resend.len() < request.missing.len() {
            return Err(DownlinkError::Full);
        }
        for range in &request.missing {
            let _ = self.resend.push_back((request.image_id, *range));
        }
        // The ground is talking about this image: it is not lost; its clock restarts as the
        // requested chunks go out.
        image.abandoned = false;
        image.announcements = 1;
        Ok(())
    }

    /// The next image chunk to send, read from `memory`: requested resends first, then new
    /// chunks in storage order. A read error skips the chunk (the ground will ask again).
    pub fn next_chunk<M: MassMemory>(&mut self, memory: &mut M, now: Instant) -> Option<Telemetry> {
        let (image_id, index) = self.take_next(now)?;
        let byte_len = self
            .images
            .iter()
            .find(|i| i.manifest.image_id == image_id)?
            .manifest
            .byte_len;
        let span = chunk_span(byte_len, index).ok()?;
        let mut buf = [0u8; IMAGE_CHUNK_LEN];
        let len = span.len().min(IMAGE_CHUNK_LEN);
        let part = buf.get_mut(..len)?;
        let offset = u32::try_from(span.start).ok()?;
        let read = memory.read(ObjectId(image_id), offset, part).ok()?;
        if read != len {
            return None;
        }
        ImageChunk::new(image_id, index, part)
            .ok()
            .map(Telemetry::ImageChunk)
    }

    fn take_next(&mut self, now: Instant) -> Option<(u32, u16)> {
        // Bounded: each pass pops one range entry or one chunk.
        for _ in 0..MAX_RESEND_RANGES {
            let Some((image_id, range)) = self.resend.front_mut() else {
                break;
            };
            let image_id = *image_id;
            let index = range.first;
            range.first = range.first.saturating_add(1);
            range.count = range.count.saturating_sub(1);
            if range.count == 0 {
                self.resend.pop_front();
            }
            if let Some(image) = self
                .images
                .iter_mut()
                .find(|i| i.manifest.image_id == image_id)
            {
                if image.next_chunk >= image.chunks {
                    image.waiting_since = Some(now);
                }
                return Some((image_id, index));
            }
        }
        let image = self
            .images
            .iter_mut()
            .find(|i| !i.abandoned && i.next_chunk < i.chunks)?;
        let index = image.next_chunk;
        image.next_chunk = image.next_chunk.saturating_add(1);
        if image.next_chunk >= image.chunks {
            image.waiting_since = Some(now);
        }
        Some((image.manifest.image_id, index))
    }

    /// Checks the acknowledgement clocks; returns at most one notice per call (call every poll).
    pub fn tick(
        &mut self,
        now: Instant,
        ack_timeout: Duration,
        max_announcements: u8,
    ) -> Option<DownlinkNotice> {
        if let Some(image) = self.images.iter_mut().find(|i| i.announce_pending) {
            image.announce_pending = false;
            image.announcements = 1;
            image.waiting_since = Some(now);
            return Some(DownlinkNotice::Announce(image.manifest));
        }
        let image = self.images.iter_mut().find(|i| {
            !i.abandoned
                && i.waiting_since
                    .is_some_and(|t| now.saturating_since(t) >= ack_timeout)
        })?;
        if image.announcements >= max_announcements {
            image.abandoned = true;
            image.waiting_since = None;
            return Some(DownlinkNotice::GaveUp(image.manifest.image_id));
        }
        image.announcements = image.announcements.saturating_add(1);
        image.waiting_since = Some(now);
        Some(DownlinkNotice::Announce(image.manifest))
    }

    /// Whether every stored image has been sent and no resend is pending.
    pub fn is_drained(&self) -> bool {
        self.resend.is_empty() && self.images.iter().all(|i| i.next_chunk >= i.chunks)
    }
}
