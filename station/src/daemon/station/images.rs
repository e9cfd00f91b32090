//! Image downlink at the station: manifests and chunks into the archive's image index, the
//! selective-repeat requests for the gaps ([`super::super::reassembly`]) and the acknowledgement
//! once the whole-image CRC-32 matches (split out of `station.rs`, issue 19; code moved verbatim).

use std::time::Duration;

use protocol::{
    IMAGE_CHUNK_LEN, ImageChunk, ImageManifest, MissionTime, RetransmissionRequest, Telecommand,
};

use super::super::link_stats::StationError;
use super::super::reassembly::{Transfer, missing_ranges};
use super::{GroundStation, StationNotice, to_json};
use crate::archive::{
    ArchiveError, ChunkOutcome, CompletionOutcome, ImageManifestRecord, ImageState,
};

fn manifest_record(m: &ImageManifest) -> ImageManifestRecord {
    let survey = |v: u8| (v != u8::MAX).then_some(u32::from(v));
    ImageManifestRecord {
        image_id: m.image_id,
        pair_id: m.pair_id,
        camera: match m.camera {
            protocol::Camera::Left => "left".into(),
            protocol::Camera::Right => "right".into(),
        },
        ring: survey(m.ring),
        segment: survey(m.segment),
        pan_rad: f64::from(m.encoder.pan),
        tilt_rad: f64::from(m.encoder.tilt),
        pan_commanded_rad: f64::from(m.commanded.pan),
        tilt_commanded_rad: f64::from(m.commanded.tilt),
        mission_time_s: m.captured_at.as_secs_f64(),
        width: u32::from(m.width),
        height: u32::from(m.height),
        bits: m.bits_per_pixel,
        codec: format!("{:?}", m.codec),
        byte_len: m.byte_len,
        crc32: m.crc32,
        chunk_count: m.byte_len.div_ceil(IMAGE_CHUNK_LEN as u32),
        chunk_len: IMAGE_CHUNK_LEN as u32,
        manifest: to_json(m),
    }
}

impl GroundStation {
    pub(super) fn on_manifest(
        &mut self,
        manifest: &ImageManifest,
        sent_at: MissionTime,
        now: Duration,
    ) -> Result<(), StationError> {
        let record = manifest_record(manifest);
        let id = manifest.image_id;
        let state = match self.archive.begin_image(&record) {
            Ok(state) => state,
            Err(ArchiveError::ManifestConflict { what, .. }) => {
                tracing::warn!(image_id = id, what, "manifest conflicts with the archive");
                self.archive.record_event(
                    None,
                    Some(manifest.captured_at.as_secs_f64()),
                    "Warning",
                    "ManifestConflict",
                    &serde_json::json!({ "image_id": id, "field": what }),
                )?;
                return Ok(());
            }
            Err(ArchiveError::BadChunk { why, .. }) => {
                tracing::warn!(image_id = id, why, "manifest rejected");
                return Ok(());
            }
            Err(e) => return Err(e.into()),
        };
        match state {
            ImageState::Receiving { .. } => {
                let count = u16::try_from(record.chunk_count).unwrap_or(u16::MAX);
                // Announced again: the lander has sent all of it (its acknowledgement timeout is
                // longer than its downlink queue) and waits for the ground.
                let grace = self.config.nak_grace;
                match self.transfers.entry(id) {
                    std::collections::btree_map::Entry::Vacant(e) => {
                        e.insert(Transfer::new(count, now));
                    }
                    std::collections::btree_map::Entry::Occupied(mut e) => {
                        e.get_mut().on_announce(sent_at, now, grace);
                    }
                }
                if let Some(orphans) = self.orphans.remove(&id) {
                    self.orphan_count -= orphans.len();
                    for chunk in orphans {
                        self.on_chunk(chunk, now)?;
                    }
                }
            }
            // The lander announces again an image the ground holds: its acknowledgement was lost.
            ImageState::Complete | ImageState::Acknowledged => self.acknowledge_image(id, now)?,
        }
        Ok(())
    }

    fn acknowledge_image(&mut self, image_id: u32, now: Duration) -> Result<(), StationError> {
        let already = self.uplink.has(
            |tc| matches!(tc, Telecommand::AcknowledgeImage { image_id: i } if *i == image_id),
        );
        if !already {
            self.send(Telecommand::AcknowledgeImage { image_id }, now)?;
        }
        Ok(())
    }

    pub(super) fn on_chunk(
        &mut self,
        chunk: ImageChunk,
        now: Duration,
    ) -> Result<(), StationError> {
        let id = chunk.image_id;
        let index = chunk.chunk_index;
        let outcome = match self.archive.store_chunk(id, u32::from(index), &chunk.data) {
            Ok(outcome) => outcome,
            Err(ArchiveError::UnknownImage(_)) => {
                // Its manifest was lost or is late: keep the chunk until it comes.
                if self.orphan_count < self.config.max_orphan_chunks {
                    self.orphans.entry(id).or_default().push(chunk);
                    self.orphan_count += 1;
                }
                return Ok(());
            }
            Err(ArchiveError::BadChunk { why, .. }) => {
                tracing::warn!(image_id = id, index, why, "chunk rejected");
                self.stats.packets_rejected += 1;
                return Ok(());
            }
            Err(e) => return Err(e.into()),
        };
        match outcome {
            ChunkOutcome::Duplicate | ChunkOutcome::AlreadyComplete => {
                self.stats.duplicate_chunks += 1;
                self.note_chunk(id, index, now);
            }
            ChunkOutcome::Stored { received, total } => {
                self.stats.image_payload_bytes += chunk.data.len() as u64;
                if received == total {
                    self.finish_image(id, now)?;
                } else {
                    self.note_chunk(id, index, now);
                }
            }
        }
        Ok(())
    }

    /// Notes a chunk's arrival on its transfer; schedules a request if it closes a pass.
    fn note_chunk(&mut self, image_id: u32, index: u16, now: Duration) {
        let grace = self.config.nak_grace;
        if let Some(t) = self
            .transfers
            .get_mut(&image_id)
            .and_then(|t| t.on_chunk(index, now).then_some(t))
        {
            t.schedule_request(now, grace);
        }
    }

    fn finish_image(&mut self, image_id: u32, now: Duration) -> Result<(), StationError> {
        self.finish_image_for(image_id, "complete", now)
    }

    /// Completes the image if it is whole, or asks for what is missing (`why`: the trigger, for
    /// the log).
    pub(super) fn finish_image_for(
        &mut self,
        image_id: u32,
        why: &'static str,
        now: Duration,
    ) -> Result<(), StationError> {
        match self.archive.complete_image(image_id)? {
            CompletionOutcome::Complete(_) => {
                self.transfers.remove(&image_id);
                let pair_id = self
                    .archive
                    .image(image_id)?
                    .map_or(0, |r| r.manifest.pair_id);
                tracing::info!(image_id, pair_id, "image complete");
                self.notices
                    .push_back(StationNotice::ImageComplete { image_id, pair_id });
                self.acknowledge_image(image_id, now)?;
            }
            CompletionOutcome::Missing(_) => self.request_missing(image_id, why, now)?,
            CompletionOutcome::CrcMismatch { expected, computed } => {
                self.stats.image_crc_failures += 1;
                tracing::warn!(
                    image_id,
                    expected,
                    computed,
                    "image CRC mismatch: all chunks again"
                );
                if let Some(t) = self.transfers.get_mut(&image_id) {
                    t.restart();
                }
                self.archive.record_event(
                    None,
                    None,
                    "Warning",
                    "ImageCrcMismatch",
                    &serde_json::json!({ "image_id": image_id, "expected": expected, "computed": computed }),
                )?;
                self.request_missing(image_id, "crc-mismatch", now)?;
            }
        }
        Ok(())
    }

    /// Asks for the missing chunks of an image that may be asked for now (none still on their
    /// way: see [`super::reassembly`]).
    fn request_missing(
        &mut self,
        image_id: u32,
        why: &'static str,
        now: Duration,
    ) -> Result<(), StationError> {
        let mut missing = self.archive.missing_chunks(image_id)?;
        if let Some(t) = self.transfers.get(&image_id) {
            missing = t.requestable(&missing);
        }
        let ranges = missing_ranges(&missing);
        if ranges.is_empty() {
            if let Some(t) = self.transfers.get_mut(&image_id) {
                t.on_request(&[], now);
            }
            return Ok(());
        }
        let chunks: u64 = ranges.iter().map(|r| u64::from(r.count)).sum();
        let mut list = heapless::Vec::new();
        for r in &ranges {
            // `missing_ranges` caps the list at the request's capacity.
            let _ = list.push(*r);
        }
        self.send(
            Telecommand::RequestRetransmission(RetransmissionRequest {
                image_id,
                missing: list,
            }),
            now,
        )?;
        self.stats.retransmission_requests += 1;
        self.stats.chunks_requested += chunks;
        if let Some(t) = self.transfers.get_mut(&image_id) {
            t.on_request(&ranges, now);
        }
        tracing::debug!(image_id, chunks, why, "retransmission requested");
        Ok(())
    }
}
