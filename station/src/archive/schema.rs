//! The archive's SQLite schema, one statement batch, applied when an archive is created.
//!
//! Every table is append-mostly; the only rows that change are a command's status, an image's
//! state and the per-APID sequence state. Chunk rows *are* the received-chunk state of an
//! unfinished image (one source of truth), and they are deleted in the same transaction that
//! marks the image complete.

/// Version of the schema below, kept in `meta` under `schema_version`.
pub const SCHEMA_VERSION: i64 = 1;

/// The schema. `IF NOT EXISTS` everywhere so that opening an existing archive is a no-op.
pub const SCHEMA: &str = r#"
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);

-- Every packet that crossed the link, both directions, raw bytes as framed-out (before COBS),
-- whether it verified, and what it decoded to.
CREATE TABLE IF NOT EXISTS packets (
    id              INTEGER PRIMARY KEY,
    received_unix_s REAL    NOT NULL,
    direction       TEXT    NOT NULL CHECK (direction IN ('downlink', 'uplink')),
    apid            INTEGER,
    sequence_count  INTEGER,
    kind            TEXT    NOT NULL,
    mission_time_s  REAL,
    raw             BLOB    NOT NULL,
    error           TEXT
);
CREATE INDEX IF NOT EXISTS packets_by_kind ON packets (kind);

-- Decoded telemetry (housekeeping, pose fixes, path progress, ...), one JSON document a packet.
CREATE TABLE IF NOT EXISTS telemetry (
    id             INTEGER PRIMARY KEY,
    packet_id      INTEGER NOT NULL REFERENCES packets (id),
    kind           TEXT    NOT NULL,
    mission_time_s REAL,
    body           TEXT    NOT NULL
);
CREATE INDEX IF NOT EXISTS telemetry_by_kind ON telemetry (kind);

-- Lander events (severity + code + values), and the daemon's own notable events.
CREATE TABLE IF NOT EXISTS events (
    id             INTEGER PRIMARY KEY,
    packet_id      INTEGER REFERENCES packets (id),
    source         TEXT    NOT NULL CHECK (source IN ('lander', 'ground')),
    mission_time_s REAL,
    severity       TEXT    NOT NULL,
    code           TEXT    NOT NULL,
    body           TEXT    NOT NULL
);

-- Telecommands sent, keyed by their anti-replay counter, and what became of them.
CREATE TABLE IF NOT EXISTS commands (
    counter        INTEGER PRIMARY KEY,
    kind           TEXT    NOT NULL,
    body           TEXT    NOT NULL,
    raw            BLOB    NOT NULL,
    first_sent_unix_s REAL NOT NULL,
    attempts       INTEGER NOT NULL,
    status         TEXT    NOT NULL CHECK (status IN ('pending', 'accepted', 'rejected', 'timed_out')),
    reason         TEXT,
    acked_unix_s   REAL
);

-- Image index: the manifest fields, and the state of the transfer.
CREATE TABLE IF NOT EXISTS images (
    image_id       INTEGER PRIMARY KEY,
    pair_id        INTEGER NOT NULL,
    camera         TEXT    NOT NULL,
    ring           INTEGER,
    segment        INTEGER,
    pan_rad        REAL    NOT NULL,
    tilt_rad       REAL    NOT NULL,
    pan_commanded_rad  REAL NOT NULL,
    tilt_commanded_rad REAL NOT NULL,
    mission_time_s REAL    NOT NULL,
    width          INTEGER NOT NULL,
    height         INTEGER NOT NULL,
    bits           INTEGER NOT NULL,
    codec          TEXT    NOT NULL,
    byte_len       INTEGER NOT NULL,
    crc32          INTEGER NOT NULL,
    chunk_count    INTEGER NOT NULL,
    chunk_len      INTEGER NOT NULL,
    manifest       TEXT    NOT NULL,
    state          TEXT    NOT NULL CHECK (state IN ('receiving', 'complete', 'acknowledged')),
    crc_failures   INTEGER NOT NULL DEFAULT 0,
    file           TEXT,
    first_seen_unix_s REAL NOT NULL,
    completed_unix_s  REAL
);

-- Chunks of images still being received (deleted when the image completes).
CREATE TABLE IF NOT EXISTS image_chunks (
    image_id INTEGER NOT NULL REFERENCES images (image_id),
    idx      INTEGER NOT NULL,
    data     BLOB    NOT NULL,
    PRIMARY KEY (image_id, idx)
) WITHOUT ROWID;

-- Per-APID downlink sequence state and the gaps seen.
CREATE TABLE IF NOT EXISTS apid_sequence (
    apid      INTEGER PRIMARY KEY,
    last_seq  INTEGER NOT NULL,
    received  INTEGER NOT NULL,
    lost      INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS sequence_gaps (
    id        INTEGER PRIMARY KEY,
    apid      INTEGER NOT NULL,
    after_seq INTEGER NOT NULL,
    missing   INTEGER NOT NULL,
    unix_s    REAL    NOT NULL
);
"#;
