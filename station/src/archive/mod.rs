//! The mission archive (issue 8): everything that crossed the link, in one SQLite database with
//! the downlinked image files beside it.
//!
//! ```text
//! ARCHIVE/
//!   archive.sqlite      packets, telemetry, events, commands, image index, chunks in flight
//!   images/<id>.img     each complete image, exactly the bytes the lander stored (compressed)
//! ```
//!
//! Crash safety: the database runs in WAL mode and every change is one transaction, so a process
//! killed at any moment leaves the state of the last committed change. Chunks are cheap commits
//! (`synchronous = NORMAL`: durable against a process crash); the commits the ground tells the
//! lander about — an image complete before its acknowledgement, a telecommand counter before the
//! command is sent — run with `synchronous = FULL`, so they survive a power cut as well. An image
//! file is written to a temporary name, synced and renamed before its row says `complete`, so the
//! row never points at a partial file. On reopening, [`Archive::unfinished_images`] lists the
//! transfers to resume, with their chunks still in the database.
//!
//! The telecommand key never enters the archive: only packets (whose tag is an HMAC, not the key)
//! and decoded payloads are stored.

mod commands;
mod export;
mod images;
mod replay;
mod schema;

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OptionalExtension, params};

pub use commands::{CommandRecord, CommandStatus, MAX_COUNTER_RESYNC, MAX_COUNTER_RESYNC_TOTAL};
pub use export::{SurveyGeometry, decode_image, export_survey};
pub use images::{ChunkOutcome, CompletionOutcome, ImageManifestRecord, ImageRecord, ImageState};
pub use replay::{TimedEvent, TimedPacket, TimedTelemetry};

/// Name of the database file inside an archive directory.
pub const DATABASE_FILE: &str = "archive.sqlite";
/// Name of the directory of complete images inside an archive directory.
pub const IMAGES_DIR: &str = "images";

/// Sequence counts are 14-bit (CCSDS 133.0-B); a jump of more than half the modulus is read as a
/// late or duplicated packet, not as a gap.
const SEQUENCE_MODULUS: u32 = 1 << 14;

/// Why an archive operation failed.
#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    /// The database said no.
    #[error("archive database {path}")]
    Database {
        /// The database file.
        path: PathBuf,
        /// What SQLite said.
        source: rusqlite::Error,
    },
    /// A file beside the database could not be read or written.
    #[error("archive file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The archive was written by a newer schema.
    #[error("archive {path} has schema version {found}; this ground knows version {known}")]
    SchemaVersion {
        /// The database file.
        path: PathBuf,
        /// The version found.
        found: i64,
        /// The version this code writes.
        known: i64,
    },
    /// An operation named an image the index does not hold.
    #[error("image {0} is not in the archive")]
    UnknownImage(u32),
    /// A manifest arrived for an image id the archive holds with different contents.
    #[error("image {image_id} was announced before with a different manifest ({what} differs)")]
    ManifestConflict {
        /// The image id.
        image_id: u32,
        /// The first field that differs.
        what: &'static str,
    },
    /// A chunk does not fit its image's manifest.
    #[error("chunk {index} of image {image_id}: {why}")]
    BadChunk {
        /// The image id.
        image_id: u32,
        /// The chunk index.
        index: u32,
        /// What is wrong.
        why: String,
    },
    /// A stored value could not be (de)serialised.
    #[error("archive record {what}")]
    Json {
        /// What was being (de)serialised.
        what: &'static str,
        /// The serde error.
        source: serde_json::Error,
    },
    /// Every telecommand counter value has been used; the key must be changed.
    #[error("telecommand counter exhausted: re-key")]
    CounterExhausted,
    /// A survey directory could not be written from the archive.
    #[error("survey export: {0}")]
    Export(String),
}

/// Which way a packet went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Lander to ground (telemetry).
    Downlink,
    /// Ground to lander (telecommand).
    Uplink,
}

impl Direction {
    fn as_str(self) -> &'static str {
        match self {
            Direction::Downlink => "downlink",
            Direction::Uplink => "uplink",
        }
    }
}

/// One packet as the archive records it.
#[derive(Clone, Debug)]
pub struct PacketRecord<'a> {
    /// Which way it went.
    pub direction: Direction,
    /// Its APID, if the header could be read.
    pub apid: Option<u16>,
    /// Its sequence count, if the header could be read.
    pub sequence_count: Option<u16>,
    /// What it decoded to (a message name), or `"undecodable"`.
    pub kind: &'a str,
    /// Mission time from its secondary header, seconds.
    pub mission_time_s: Option<f64>,
    /// The packet's bytes (deframed, before decoding).
    pub raw: &'a [u8],
    /// Why it was rejected, if it was.
    pub error: Option<&'a str>,
}

/// Counts of what one APID's sequence counter showed so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceStats {
    /// Packets received on the APID.
    pub received: u64,
    /// Packets the gaps in the count say were lost.
    pub lost: u64,
}

/// An open mission archive. One process owns it at a time (the daemon); it is `Send`, not `Sync`.
pub struct Archive {
    conn: Connection,
    dir: PathBuf,
    db_path: PathBuf,
}

/// Wall-clock time now, seconds since the Unix epoch, for the `*_unix_s` columns.
pub(crate) fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl Archive {
    /// Opens the archive in `dir`, creating the directory, database and schema if needed.
    pub fn open(dir: &Path) -> Result<Self, ArchiveError> {
        let images = dir.join(IMAGES_DIR);
        std::fs::create_dir_all(&images).map_err(|source| ArchiveError::Io {
            path: images.clone(),
            source,
        })?;
        let db_path = dir.join(DATABASE_FILE);
        let conn = Connection::open(&db_path).map_err(|source| ArchiveError::Database {
            path: db_path.clone(),
            source,
        })?;
        let archive = Self {
            conn,
            dir: dir.to_path_buf(),
            db_path,
        };
        archive.initialise()?;
        Ok(archive)
    }

    fn initialise(&self) -> Result<(), ArchiveError> {
        self.db(|c| {
            c.busy_timeout(std::time::Duration::from_secs(5))?;
            c.pragma_update(None, "journal_mode", "WAL")?;
            c.pragma_update(None, "synchronous", "NORMAL")?;
            c.pragma_update(None, "foreign_keys", "ON")?;
            c.execute_batch(schema::SCHEMA)
        })?;
        let found: Option<String> = self.db(|c| {
            c.query_row(
                "SELECT value FROM meta WHERE key = 'schema_version'",
                [],
                |r| r.get(0),
            )
            .optional()
        })?;
        match found.and_then(|v| v.parse::<i64>().ok()) {
            None => self.db(|c| {
                c.execute(
                    "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema_version', ?1)",
                    params![schema::SCHEMA_VERSION.to_string()],
                )
                .map(drop)
            }),
            Some(v) if v == schema::SCHEMA_VERSION => Ok(()),
            Some(found) => Err(ArchiveError::SchemaVersion {
                path: self.db_path.clone(),
                found,
                known: schema::SCHEMA_VERSION,
            }),
        }
    }

    /// The archive directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Runs `f` on the connection, naming the database in any error.
    pub(crate) fn db<T>(
        &self,
        f: impl FnOnce(&Connection) -> rusqlite::Result<T>,
    ) -> Result<T, ArchiveError> {
        f(&self.conn).map_err(|source| ArchiveError::Database {
            path: self.db_path.clone(),
            source,
        })
    }

    /// Runs `f` in one transaction; with `durable`, the commit is synced to disk
    /// (`synchronous = FULL`) so it survives a power cut, not only a process crash.
    pub(crate) fn transaction<T>(
        &mut self,
        durable: bool,
        f: impl FnOnce(&rusqlite::Transaction<'_>) -> Result<T, ArchiveError>,
    ) -> Result<T, ArchiveError> {
        let path = self.db_path.clone();
        let wrap = |source| ArchiveError::Database {
            path: path.clone(),
            source,
        };
        if durable {
            self.conn
                .pragma_update(None, "synchronous", "FULL")
                .map_err(wrap)?;
        }
        let result = (|| {
            let tx = self.conn.transaction().map_err(wrap)?;
            let value = f(&tx)?;
            tx.commit().map_err(wrap)?;
            Ok(value)
        })();
        if durable {
            self.conn
                .pragma_update(None, "synchronous", "NORMAL")
                .map_err(wrap)?;
        }
        result
    }

    /// Records one packet and returns its row id (for the telemetry or event it carried).
    pub fn record_packet(&self, packet: &PacketRecord<'_>) -> Result<i64, ArchiveError> {
        self.db(|c| {
            c.execute(
                "INSERT INTO packets (received_unix_s, direction, apid, sequence_count, kind,
                     mission_time_s, raw, error) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![
                    unix_now(),
                    packet.direction.as_str(),
                    packet.apid,
                    packet.sequence_count,
                    packet.kind,
                    packet.mission_time_s,
                    packet.raw,
                    packet.error
                ],
            )?;
            Ok(c.last_insert_rowid())
        })
    }

    /// Records a decoded telemetry message carried by packet `packet_id`.
    pub fn record_telemetry(
        &self,
        packet_id: i64,
        kind: &str,
        mission_time_s: Option<f64>,
        body: &serde_json::Value,
    ) -> Result<(), ArchiveError> {
        self.db(|c| {
            c.execute(
                "INSERT INTO telemetry (packet_id, kind, mission_time_s, body)
                 VALUES (?1, ?2, ?3, ?4)",
                params![packet_id, kind, mission_time_s, body.to_string()],
            )
            .map(drop)
        })
    }

    /// Records an event: from the lander (with the packet that carried it) or the ground's own.
    pub fn record_event(
        &self,
        packet_id: Option<i64>,
        mission_time_s: Option<f64>,
        severity: &str,
        code: &str,
        body: &serde_json::Value,
    ) -> Result<(), ArchiveError> {
        let source = if packet_id.is_some() {
            "lander"
        } else {
            "ground"
        };
        self.db(|c| {
            c.execute(
                "INSERT INTO events (packet_id, source, mission_time_s, severity, code, body)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![
                    packet_id,
                    source,
                    mission_time_s,
                    severity,
                    code,
                    body.to_string()
                ],
            )
            .map(drop)
        })
    }

    /// Notes the sequence count of a downlinked packet on `apid` and returns how many packets the
    /// gap before it says were lost (0 when it follows on, or is late or a duplicate).
    pub fn note_sequence(&mut self, apid: u16, sequence_count: u16) -> Result<u32, ArchiveError> {
        self.transaction(false, |tx| {
            let last: Option<u32> = tx
                .query_row(
                    "SELECT last_seq FROM apid_sequence WHERE apid = ?1",
                    params![apid],
                    |r| r.get(0),
                )
                .optional()
                .map_err(|e| db_err(tx, e))?;
            let seq = u32::from(sequence_count) % SEQUENCE_MODULUS;
            let (missing, advance) = match last {
                None => (0, true),
                Some(last) => {
                    let step = (seq + SEQUENCE_MODULUS - last) % SEQUENCE_MODULUS;
                    if step == 0 || step > SEQUENCE_MODULUS / 2 {
                        (0, false)
                    } else {
                        (step - 1, true)
                    }
                }
            };
            tx.execute(
                "INSERT INTO apid_sequence (apid, last_seq, received, lost) VALUES (?1, ?2, 1, ?3)
                 ON CONFLICT (apid) DO UPDATE SET
                   last_seq = CASE WHEN ?4 THEN ?2 ELSE last_seq END,
                   received = received + 1, lost = lost + ?3",
                params![apid, seq, missing, advance],
            )
            .map_err(|e| db_err(tx, e))?;
            if missing > 0 {
                tx.execute(
                    "INSERT INTO sequence_gaps (apid, after_seq, missing, unix_s)
                     VALUES (?1, ?2, ?3, ?4)",
                    params![apid, last, missing, unix_now()],
                )
                .map_err(|e| db_err(tx, e))?;
            }
            Ok(missing)
        })
    }

    /// What the sequence counter of `apid` showed so far.
    pub fn sequence_stats(&self, apid: u16) -> Result<SequenceStats, ArchiveError> {
        let row: Option<(i64, i64)> = self.db(|c| {
            c.query_row(
                "SELECT received, lost FROM apid_sequence WHERE apid = ?1",
                params![apid],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
        })?;
        Ok(
            row.map_or(SequenceStats::default(), |(received, lost)| SequenceStats {
                received: received.unsigned_abs(),
                lost: lost.unsigned_abs(),
            }),
        )
    }

    /// Number of rows in `table` (one of the archive's tables), for reports and tests.
    pub fn count(&self, table: ArchiveTable) -> Result<u64, ArchiveError> {
        let sql = format!("SELECT COUNT(*) FROM {}", table.name());
        let n: i64 = self.db(|c| c.query_row(&sql, [], |r| r.get(0)))?;
        Ok(n.unsigned_abs())
    }

    /// Telemetry bodies of one kind in arrival order, with their mission time.
    pub fn telemetry_of_kind(
        &self,
        kind: &str,
    ) -> Result<Vec<(Option<f64>, serde_json::Value)>, ArchiveError> {
        let rows: Vec<(Option<f64>, String)> = self.db(|c| {
            let mut stmt = c.prepare(
                "SELECT mission_time_s, body FROM telemetry WHERE kind = ?1 ORDER BY id",
            )?;
            let rows = stmt.query_map(params![kind], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect()
        })?;
        rows.into_iter()
            .map(|(t, body)| {
                serde_json::from_str(&body)
                    .map(|v| (t, v))
                    .map_err(|source| ArchiveError::Json {
                        what: "telemetry body",
                        source,
                    })
            })
            .collect()
    }

    /// Events in arrival order as (source, severity, code, body).
    pub fn events(&self) -> Result<Vec<(String, String, String, String)>, ArchiveError> {
        self.db(|c| {
            let mut stmt =
                c.prepare("SELECT source, severity, code, body FROM events ORDER BY id")?;
            let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?;
            rows.collect()
        })
    }
}

/// The archive's tables, for [`Archive::count`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArchiveTable {
    /// Every packet, both directions.
    Packets,
    /// Decoded telemetry.
    Telemetry,
    /// Events.
    Events,
    /// Telecommands sent.
    Commands,
    /// The image index.
    Images,
    /// Chunks of unfinished images.
    ImageChunks,
    /// Sequence gaps seen.
    SequenceGaps,
}

impl ArchiveTable {
    fn name(self) -> &'static str {
        match self {
            ArchiveTable::Packets => "packets",
            ArchiveTable::Telemetry => "telemetry",
            ArchiveTable::Events => "events",
            ArchiveTable::Commands => "commands",
            ArchiveTable::Images => "images",
            ArchiveTable::ImageChunks => "image_chunks",
            ArchiveTable::SequenceGaps => "sequence_gaps",
        }
    }
}

/// Wraps a SQLite error raised inside a transaction, naming the database.
pub(crate) fn db_err(tx: &rusqlite::Transaction<'_>, source: rusqlite::Error) -> ArchiveError {
    ArchiveError::Database {
        path: tx.path().map(PathBuf::from).unwrap_or_default(),
        source,
    }
}
