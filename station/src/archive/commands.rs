//! Telecommands in the archive: the anti-replay counter and every command sent with its fate.
//!
//! The counter is the one number the ground must never repeat (the lander rejects a counter it
//! has seen), so [`Archive::next_command_counter`] commits the increment durably *before* the
//! caller builds and sends the packet: a crash after it only skips a value.

use rusqlite::{OptionalExtension, params};

use super::{Archive, ArchiveError, db_err, unix_now};

/// What became of a telecommand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandStatus {
    /// Sent, no acknowledgement yet.
    Pending,
    /// The lander accepted it.
    Accepted,
    /// The lander rejected it (the reason is in the record).
    Rejected,
    /// Every attempt went unanswered.
    TimedOut,
}

impl CommandStatus {
    fn as_str(self) -> &'static str {
        match self {
            CommandStatus::Pending => "pending",
            CommandStatus::Accepted => "accepted",
            CommandStatus::Rejected => "rejected",
            CommandStatus::TimedOut => "timed_out",
        }
    }

    fn parse(s: &str) -> Self {
        match s {
            "accepted" => CommandStatus::Accepted,
            "rejected" => CommandStatus::Rejected,
            "timed_out" => CommandStatus::TimedOut,
            _ => CommandStatus::Pending,
        }
    }
}

/// One telecommand as archived.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandRecord {
    /// Its anti-replay counter (unique).
    pub counter: u32,
    /// The message name.
    pub kind: String,
    /// The message, decoded, as JSON.
    pub body: serde_json::Value,
    /// The packet bytes as sent (header, payload, tag, CRC).
    pub raw: Vec<u8>,
    /// Times it was sent.
    pub attempts: u32,
    /// Its fate so far.
    pub status: CommandStatus,
    /// The lander's rejection reason, or why the ground gave up.
    pub reason: Option<String>,
}

const COUNTER_KEY: &str = "last_command_counter";
/// Total of the jumps so far (see [`MAX_COUNTER_RESYNC_TOTAL`]).
const RESYNC_TOTAL_KEY: &str = "command_counter_resync_total";
/// Highest telemetry counter accepted (the ground's telemetry floor across its own restarts).
const TELEMETRY_COUNTER_KEY: &str = "last_telemetry_counter";
/// Largest jump of the command counter taken from the lander's housekeeping: the lander
/// reserves 64 counters per write of its anti-replay ceiling, so a reset moves its floor at
/// most that far past the last counter it accepted.
pub const MAX_COUNTER_RESYNC: u32 = 1024;
/// Largest total of all such jumps over the archive's life (review of issue 16, B3: the cap
/// per jump alone let a stream of housekeeping walk the counter up without end). 65,536 is
/// a thousand resets' windows of 64; telemetry is authenticated since protocol 4, so only the
/// lander's own housekeeping raises the counter at all, and this bounds even that.
pub const MAX_COUNTER_RESYNC_TOTAL: u32 = 1 << 16;

impl Archive {
    /// Reserves the next anti-replay counter (strictly above every counter this archive ever
    /// handed out) and commits it durably before returning it.
    pub fn next_command_counter(&mut self) -> Result<u32, ArchiveError> {
        self.transaction(true, |tx| {
            let last = meta_u32(tx, COUNTER_KEY)
                .map_err(|e| db_err(tx, e))?
                .unwrap_or(0);
            let next = last.checked_add(1).ok_or(ArchiveError::CounterExhausted)?;
            tx.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)",
                params![COUNTER_KEY, next.to_string()],
            )
            .map_err(|e| db_err(tx, e))?;
            Ok(next)
        })
    }

    /// Raises the last handed-out counter to `floor` when it is below it and at most
    /// [`MAX_COUNTER_RESYNC`] above it: after a reset the lander refuses every counter up to
    /// its persisted ceiling (housekeeping's `last_command_counter`), so the ground continues
    /// above it. Never lowers the counter. Returns whether it was raised. (The bound limits
    /// what a forged housekeeping packet can burn until telemetry is authenticated.)
    pub fn raise_command_counter(&mut self, floor: u32) -> Result<bool, ArchiveError> {
        self.transaction(true, |tx| {
            let last = meta_u32(tx, COUNTER_KEY)
                .map_err(|e| db_err(tx, e))?
                .unwrap_or(0);
            if floor <= last || floor - last > MAX_COUNTER_RESYNC {
                return Ok(false);
            }
            let total = meta_u32(tx, RESYNC_TOTAL_KEY)
                .map_err(|e| db_err(tx, e))?
                .unwrap_or(0);
            let total = total.saturating_add(floor - last);
            if total > MAX_COUNTER_RESYNC_TOTAL {
                return Ok(false);
            }
            tx.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2), (?3, ?4)",
                params![
                    COUNTER_KEY,
                    floor.to_string(),
                    RESYNC_TOTAL_KEY,
                    total.to_string()
                ],
            )
            .map_err(|e| db_err(tx, e))?;
            Ok(true)
        })
    }

    /// The highest telemetry counter accepted so far, if any (the station resumes its
    /// telemetry gate from it, so a packet replayed after a ground restart is refused).
    pub fn telemetry_floor(&self) -> Result<Option<u32>, ArchiveError> {
        self.db(|c| meta_u32(c, TELEMETRY_COUNTER_KEY))
    }

    /// Records `counter` as the highest telemetry counter accepted (`None`: forgets it, when
    /// telemetry moved to a new key and a new counter window). Not synced to disk per packet:
    /// a power cut of the ground may lose the last few, which a replay could then reuse once.
    pub fn set_telemetry_floor(&mut self, counter: Option<u32>) -> Result<(), ArchiveError> {
        self.transaction(false, |tx| {
            match counter {
                Some(c) => tx.execute(
                    "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)",
                    params![TELEMETRY_COUNTER_KEY, c.to_string()],
                ),
                None => tx.execute(
                    "DELETE FROM meta WHERE key = ?1",
                    params![TELEMETRY_COUNTER_KEY],
                ),
            }
            .map_err(|e| db_err(tx, e))
            .map(drop)
        })
    }

    /// Records that the telecommand with `counter` was sent for the first time.
    pub fn record_command_sent(
        &mut self,
        counter: u32,
        kind: &str,
        body: &serde_json::Value,
        raw: &[u8],
    ) -> Result<(), ArchiveError> {
        self.transaction(true, |tx| {
            tx.execute(
                "INSERT INTO commands (counter, kind, body, raw, first_sent_unix_s, attempts, status)
                 VALUES (?1, ?2, ?3, ?4, ?5, 1, 'pending')",
                params![counter, kind, body.to_string(), raw, unix_now()],
            )
            .map_err(|e| db_err(tx, e))
            .map(drop)
        })
    }

    /// Records one more attempt at sending the telecommand `counter`.
    pub fn record_command_retry(&self, counter: u32) -> Result<(), ArchiveError> {
        self.db(|c| {
            c.execute(
                "UPDATE commands SET attempts = attempts + 1 WHERE counter = ?1",
                params![counter],
            )
            .map(drop)
        })
    }

    /// Records the fate of telecommand `counter`. A command already accepted or rejected keeps
    /// its first answer (a late duplicate acknowledgement changes nothing).
    pub fn record_command_outcome(
        &mut self,
        counter: u32,
        status: CommandStatus,
        reason: Option<&str>,
    ) -> Result<(), ArchiveError> {
        self.transaction(true, |tx| {
            tx.execute(
                "UPDATE commands SET status = ?2, reason = ?3, acked_unix_s = ?4
                 WHERE counter = ?1 AND status IN ('pending', 'timed_out')",
                params![counter, status.as_str(), reason, unix_now()],
            )
            .map_err(|e| db_err(tx, e))
            .map(drop)
        })
    }

    /// Every telecommand, in counter order.
    pub fn commands(&self) -> Result<Vec<CommandRecord>, ArchiveError> {
        type Row = (u32, String, String, Vec<u8>, u32, String, Option<String>);
        let rows: Vec<Row> = self.db(|c| {
            let mut stmt = c.prepare(
                "SELECT counter, kind, body, raw, attempts, status, reason FROM commands
                 ORDER BY counter",
            )?;
            let rows = stmt.query_map([], |r| {
                Ok((
                    r.get(0)?,
                    r.get(1)?,
                    r.get(2)?,
                    r.get(3)?,
                    r.get(4)?,
                    r.get(5)?,
                    r.get(6)?,
                ))
            })?;
            rows.collect()
        })?;
        rows.into_iter()
            .map(|(counter, kind, body, raw, attempts, status, reason)| {
                Ok(CommandRecord {
                    counter,
                    kind,
                    body: serde_json::from_str(&body).map_err(|source| ArchiveError::Json {
                        what: "command body",
                        source,
                    })?,
                    raw,
                    attempts,
                    status: CommandStatus::parse(&status),
                    reason,
                })
            })
            .collect()
    }
}

/// The counter stored under `key` in the archive's meta table (`None`: never stored, or not a
/// number).
fn meta_u32(conn: &rusqlite::Connection, key: &str) -> rusqlite::Result<Option<u32>> {
    let value: Option<String> = conn
        .query_row("SELECT value FROM meta WHERE key = ?1", params![key], |r| {
            r.get(0)
        })
        .optional()?;
    Ok(value.and_then(|v| v.parse::<u32>().ok()))
}
