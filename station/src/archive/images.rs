//! The image index: manifests, chunks in flight, completion against the whole-image CRC-32, and
//! the image files beside the database.
//!
//! The chunk rows of an image are its received-chunk state; completion checks the reassembled
//! bytes against the manifest's CRC-32, writes `images/<id>.img` (temporary name, sync, rename),
//! then in one durable transaction marks the image complete and drops its chunks. A CRC mismatch
//! drops the chunks too (one of them is bad and there is no telling which), so the transfer
//! starts over.

use std::io::Write;
use std::path::PathBuf;

use rusqlite::{OptionalExtension, params};

use super::{Archive, ArchiveError, IMAGES_DIR, db_err, unix_now};

/// The manifest of an image as the archive indexes it.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageManifestRecord {
    /// The lander's image id.
    pub image_id: u32,
    /// The stereo capture it belongs to: the left and right image of one capture share it.
    pub pair_id: u32,
    /// "left" or "right".
    pub camera: String,
    /// Survey ring, `None` for a capture outside a survey.
    pub ring: Option<u32>,
    /// Survey segment, `None` for a capture outside a survey.
    pub segment: Option<u32>,
    /// Pan encoder reading at capture, radians.
    pub pan_rad: f64,
    /// Tilt encoder reading at capture, radians.
    pub tilt_rad: f64,
    /// Commanded pan, radians.
    pub pan_commanded_rad: f64,
    /// Commanded tilt, radians.
    pub tilt_commanded_rad: f64,
    /// Mission time of the capture, seconds.
    pub mission_time_s: f64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bits per pixel.
    pub bits: u8,
    /// The codec the bytes are in.
    pub codec: String,
    /// Length of the stored (compressed) image in bytes.
    pub byte_len: u32,
    /// CRC-32 of those bytes.
    pub crc32: u32,
    /// Number of chunks the image is sent in.
    pub chunk_count: u32,
    /// Bytes in every chunk but the last.
    pub chunk_len: u32,
    /// The whole manifest as decoded, for fields the index has no column for.
    pub manifest: serde_json::Value,
}

/// Where an image's transfer stands.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ImageState {
    /// Still arriving; these chunks are missing.
    Receiving {
        /// Indices of the chunks not yet received, ascending.
        missing: Vec<u32>,
    },
    /// Every byte is in and the CRC matched; the file is written; not yet acknowledged.
    Complete,
    /// Complete and acknowledged to the lander.
    Acknowledged,
}

/// An image as the index holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageRecord {
    /// The manifest.
    pub manifest: ImageManifestRecord,
    /// Where its transfer stands.
    pub state: ImageState,
    /// Times the reassembled bytes failed the CRC.
    pub crc_failures: u32,
    /// The image file, once complete.
    pub file: Option<PathBuf>,
}

/// What storing a chunk did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkOutcome {
    /// A new chunk; `received` of `total` are now in.
    Stored {
        /// Chunks received so far.
        received: u32,
        /// Chunks of the image.
        total: u32,
    },
    /// This chunk was already in.
    Duplicate,
    /// The image is already complete; the chunk is not needed.
    AlreadyComplete,
}

/// What an attempt to complete an image found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CompletionOutcome {
    /// Completed now (or before): the file holds the verified bytes.
    Complete(PathBuf),
    /// Chunks are still missing.
    Missing(Vec<u32>),
    /// Every chunk was in but the bytes fail the CRC; the chunks were dropped.
    CrcMismatch {
        /// CRC-32 from the manifest.
        expected: u32,
        /// CRC-32 of the reassembled bytes.
        computed: u32,
    },
}

/// The CRC-32 of a whole image, as the manifest carries it.
pub(crate) fn image_crc32(bytes: &[u8]) -> u32 {
    crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(bytes)
}

impl ImageManifestRecord {
    /// Bytes chunk `index` must carry.
    pub fn expected_chunk_len(&self, index: u32) -> Option<u32> {
        if index >= self.chunk_count {
            return None;
        }
        let before = u64::from(index) * u64::from(self.chunk_len);
        let left = u64::from(self.byte_len).checked_sub(before)?;
        u32::try_from(left.min(u64::from(self.chunk_len))).ok()
    }
}

impl Archive {
    /// Path of the file that holds image `image_id` once complete.
    pub fn image_path(&self, image_id: u32) -> PathBuf {
        self.dir.join(IMAGES_DIR).join(format!("{image_id}.img"))
    }

    /// Indexes an announced image, or checks a repeated manifest against the one held, and
    /// returns where its transfer stands.
    pub fn begin_image(&mut self, m: &ImageManifestRecord) -> Result<ImageState, ArchiveError> {
        if let Some(existing) = self.image(m.image_id)? {
            let e = &existing.manifest;
            let conflict = [
                ("byte_len", e.byte_len != m.byte_len),
                ("crc32", e.crc32 != m.crc32),
                ("chunk_count", e.chunk_count != m.chunk_count),
                ("chunk_len", e.chunk_len != m.chunk_len),
                ("camera", e.camera != m.camera),
            ]
            .into_iter()
            .find(|(_, differs)| *differs);
            if let Some((what, _)) = conflict {
                return Err(ArchiveError::ManifestConflict {
                    image_id: m.image_id,
                    what,
                });
            }
            return Ok(existing.state);
        }
        if m.chunk_len == 0
            || u64::from(m.chunk_count) * u64::from(m.chunk_len) < u64::from(m.byte_len)
        {
            return Err(ArchiveError::BadChunk {
                image_id: m.image_id,
                index: 0,
                why: format!(
                    "manifest's {} chunks of {} bytes cannot hold {} bytes",
                    m.chunk_count, m.chunk_len, m.byte_len
                ),
            });
        }
        self.db(|c| {
            c.execute(
                "INSERT INTO images (image_id, camera, pan_rad, tilt_rad, mission_time_s, width,
                    height, bits, codec, byte_len, crc32, chunk_count, chunk_len, manifest, state,
                    first_seen_unix_s, pair_id, ring, segment, pan_commanded_rad,
                    tilt_commanded_rad)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14,
                    'receiving', ?15, ?16, ?17, ?18, ?19, ?20)",
                params![
                    m.image_id,
                    m.camera,
                    m.pan_rad,
                    m.tilt_rad,
                    m.mission_time_s,
                    m.width,
                    m.height,
                    m.bits,
                    m.codec,
                    m.byte_len,
                    m.crc32,
                    m.chunk_count,
                    m.chunk_len,
                    m.manifest.to_string(),
                    unix_now(),
                    m.pair_id,
                    m.ring,
                    m.segment,
                    m.pan_commanded_rad,
                    m.tilt_commanded_rad
                ],
            )
            .map(drop)
        })?;
        Ok(ImageState::Receiving {
            missing: (0..m.chunk_count).collect(),
        })
    }

    /// Stores chunk `index` of image `image_id`.
    pub fn store_chunk(
        &mut self,
        image_id: u32,
        index: u32,
        data: &[u8],
    ) -> Result<ChunkOutcome, ArchiveError> {
        let record = self
            .image(image_id)?
            .ok_or(ArchiveError::UnknownImage(image_id))?;
        if !matches!(record.state, ImageState::Receiving { .. }) {
            return Ok(ChunkOutcome::AlreadyComplete);
        }
        let m = &record.manifest;
        let expected = m
            .expected_chunk_len(index)
            .ok_or_else(|| ArchiveError::BadChunk {
                image_id,
                index,
                why: format!("the image has {} chunks", m.chunk_count),
            })?;
        if data.len() != expected as usize {
            return Err(ArchiveError::BadChunk {
                image_id,
                index,
                why: format!("{} bytes, {expected} expected", data.len()),
            });
        }
        let total = m.chunk_count;
        self.transaction(false, |tx| {
            let inserted = tx
                .execute(
                    "INSERT OR IGNORE INTO image_chunks (image_id, idx, data) VALUES (?1, ?2, ?3)",
                    params![image_id, index, data],
                )
                .map_err(|e| db_err(tx, e))?;
            if inserted == 0 {
                return Ok(ChunkOutcome::Duplicate);
            }
            let received: u32 = tx
                .query_row(
                    "SELECT COUNT(*) FROM image_chunks WHERE image_id = ?1",
                    params![image_id],
                    |r| r.get(0),
                )
                .map_err(|e| db_err(tx, e))?;
            Ok(ChunkOutcome::Stored { received, total })
        })
    }

    /// Indices of the chunks of `image_id` not yet received (empty once complete).
    pub fn missing_chunks(&self, image_id: u32) -> Result<Vec<u32>, ArchiveError> {
        match self
            .image(image_id)?
            .ok_or(ArchiveError::UnknownImage(image_id))?
            .state
        {
            ImageState::Receiving { missing } => Ok(missing),
            _ => Ok(Vec::new()),
        }
    }

    /// Reassembles image `image_id` if every chunk is in, checks its CRC-32 and, if it matches,
    /// writes the file and marks the image complete (durably: the caller may acknowledge it to
    /// the lander as soon as this returns [`CompletionOutcome::Complete`]).
    pub fn complete_image(&mut self, image_id: u32) -> Result<CompletionOutcome, ArchiveError> {
        let record = self
            .image(image_id)?
            .ok_or(ArchiveError::UnknownImage(image_id))?;
        let missing = match record.state {
            ImageState::Receiving { missing } => missing,
            _ => return Ok(CompletionOutcome::Complete(self.image_path(image_id))),
        };
        if !missing.is_empty() {
            return Ok(CompletionOutcome::Missing(missing));
        }
        let m = record.manifest;
        let chunks: Vec<Vec<u8>> = self.db(|c| {
            let mut stmt =
                c.prepare("SELECT data FROM image_chunks WHERE image_id = ?1 ORDER BY idx")?;
            let rows = stmt.query_map(params![image_id], |r| r.get(0))?;
            rows.collect()
        })?;
        let bytes = chunks.concat();
        let computed = image_crc32(&bytes);
        if bytes.len() != m.byte_len as usize || computed != m.crc32 {
            self.transaction(false, |tx| {
                tx.execute(
                    "DELETE FROM image_chunks WHERE image_id = ?1",
                    params![image_id],
                )
                .map_err(|e| db_err(tx, e))?;
                tx.execute(
                    "UPDATE images SET crc_failures = crc_failures + 1 WHERE image_id = ?1",
                    params![image_id],
                )
                .map_err(|e| db_err(tx, e))
                .map(drop)
            })?;
            return Ok(CompletionOutcome::CrcMismatch {
                expected: m.crc32,
                computed,
            });
        }
        let path = self.image_path(image_id);
        write_durably(&path, &bytes)?;
        let file_name = format!("{IMAGES_DIR}/{image_id}.img");
        self.transaction(true, |tx| {
            tx.execute(
                "UPDATE images SET state = 'complete', file = ?2, completed_unix_s = ?3
                 WHERE image_id = ?1",
                params![image_id, file_name, unix_now()],
            )
            .map_err(|e| db_err(tx, e))?;
            tx.execute(
                "DELETE FROM image_chunks WHERE image_id = ?1",
                params![image_id],
            )
            .map_err(|e| db_err(tx, e))
            .map(drop)
        })?;
        Ok(CompletionOutcome::Complete(path))
    }

    /// Records that the lander was told image `image_id` arrived (it may now delete it).
    pub fn mark_image_acknowledged(&mut self, image_id: u32) -> Result<(), ArchiveError> {
        let changed = self.db(|c| {
            c.execute(
                "UPDATE images SET state = 'acknowledged'
                 WHERE image_id = ?1 AND state IN ('complete', 'acknowledged')",
                params![image_id],
            )
        })?;
        if changed == 0 {
            return Err(ArchiveError::UnknownImage(image_id));
        }
        Ok(())
    }

    /// The bytes of a complete image, read back from its file.
    pub fn image_bytes(&self, image_id: u32) -> Result<Vec<u8>, ArchiveError> {
        let path = self.image_path(image_id);
        std::fs::read(&path).map_err(|source| ArchiveError::Io { path, source })
    }

    /// The image `image_id`, if indexed.
    pub fn image(&self, image_id: u32) -> Result<Option<ImageRecord>, ArchiveError> {
        let row = self.db(|c| {
            c.query_row(
                &format!("{IMAGE_COLUMNS} WHERE image_id = ?1"),
                params![image_id],
                image_row,
            )
            .optional()
        })?;
        row.map(|r| self.finish_record(r)).transpose()
    }

    /// Every indexed image, by id.
    pub fn images(&self) -> Result<Vec<ImageRecord>, ArchiveError> {
        let rows = self.db(|c| {
            let mut stmt = c.prepare(&format!("{IMAGE_COLUMNS} ORDER BY image_id"))?;
            let rows = stmt.query_map([], image_row)?;
            rows.collect::<rusqlite::Result<Vec<_>>>()
        })?;
        rows.into_iter().map(|r| self.finish_record(r)).collect()
    }

    /// The images whose transfer has not finished (what a restarted daemon resumes), by id.
    pub fn unfinished_images(&self) -> Result<Vec<ImageRecord>, ArchiveError> {
        Ok(self
            .images()?
            .into_iter()
            .filter(|r| !matches!(r.state, ImageState::Acknowledged))
            .collect())
    }

    fn finish_record(&self, row: ImageRow) -> Result<ImageRecord, ArchiveError> {
        let manifest_json =
            serde_json::from_str(&row.manifest_json).map_err(|source| ArchiveError::Json {
                what: "image manifest",
                source,
            })?;
        let m = ImageManifestRecord {
            manifest: manifest_json,
            ..row.manifest
        };
        let state = match row.state.as_str() {
            "complete" => ImageState::Complete,
            "acknowledged" => ImageState::Acknowledged,
            _ => {
                let have: Vec<u32> = self.db(|c| {
                    let mut stmt =
                        c.prepare("SELECT idx FROM image_chunks WHERE image_id = ?1 ORDER BY idx")?;
                    let rows = stmt.query_map(params![m.image_id], |r| r.get(0))?;
                    rows.collect()
                })?;
                let mut have = have.into_iter().peekable();
                let missing = (0..m.chunk_count)
                    .filter(|i| {
                        if have.peek() == Some(i) {
                            have.next();
                            false
                        } else {
                            true
                        }
                    })
                    .collect();
                ImageState::Receiving { missing }
            }
        };
        Ok(ImageRecord {
            file: row.file.map(|f| self.dir.join(f)),
            manifest: m,
            state,
            crc_failures: row.crc_failures,
        })
    }
}

const IMAGE_COLUMNS: &str = "SELECT image_id, camera, pan_rad, tilt_rad, mission_time_s, width,
    height, bits, codec, byte_len, crc32, chunk_count, chunk_len, manifest, state, crc_failures,
    file, pair_id, ring, segment, pan_commanded_rad, tilt_commanded_rad FROM images";

struct ImageRow {
    manifest: ImageManifestRecord,
    manifest_json: String,
    state: String,
    crc_failures: u32,
    file: Option<String>,
}

fn image_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<ImageRow> {
    Ok(ImageRow {
        manifest: ImageManifestRecord {
            image_id: r.get(0)?,
            pair_id: r.get(17)?,
            camera: r.get(1)?,
            ring: r.get(18)?,
            segment: r.get(19)?,
            pan_rad: r.get(2)?,
            tilt_rad: r.get(3)?,
            pan_commanded_rad: r.get(20)?,
            tilt_commanded_rad: r.get(21)?,
            mission_time_s: r.get(4)?,
            width: r.get(5)?,
            height: r.get(6)?,
            bits: r.get(7)?,
            codec: r.get(8)?,
            byte_len: r.get(9)?,
            crc32: r.get(10)?,
            chunk_count: r.get(11)?,
            chunk_len: r.get(12)?,
            manifest: serde_json::Value::Null,
        },
        manifest_json: r.get(13)?,
        state: r.get(14)?,
        crc_failures: r.get(15)?,
        file: r.get(16)?,
    })
}

/// Writes `bytes` to `path` so that `path` is either absent or whole: a temporary file, synced,
/// renamed over the target, and the directory synced.
fn write_durably(path: &std::path::Path, bytes: &[u8]) -> Result<(), ArchiveError> {
    let io = |source| ArchiveError::Io {
        path: path.to_path_buf(),
        source,
    };
    let tmp = path.with_extension("img.partial");
    let mut file = std::fs::File::create(&tmp).map_err(io)?;
    file.write_all(bytes).map_err(io)?;
    file.sync_all().map_err(io)?;
    drop(file);
    std::fs::rename(&tmp, path).map_err(io)?;
    if let Some(dir) = path.parent() {
        std::fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io)?;
    }
    Ok(())
}
