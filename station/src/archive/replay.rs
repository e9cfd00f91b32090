//! What a replay of the mission reads from the archive (issue 17, item 4): every decoded
//! telemetry sample, event and packet with the wall-clock time the station received it, in
//! arrival order, so the console's timeline can scrub through fixes, events and the link.

use super::{Archive, ArchiveError};

/// One decoded telemetry sample, with when it arrived.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedTelemetry {
    /// Wall clock at the station, Unix seconds.
    pub received_unix_s: f64,
    /// Mission time the lander stamped it with, seconds.
    pub mission_time_s: Option<f64>,
    /// The message name (`PoseFix`, `Housekeeping`, ...).
    pub kind: String,
    /// The decoded body (JSON).
    pub body: serde_json::Value,
}

/// One event, lander or ground.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedEvent {
    /// Wall clock at the station when its packet arrived (`None` for the ground's own events).
    pub received_unix_s: Option<f64>,
    /// Mission time, seconds.
    pub mission_time_s: Option<f64>,
    /// "lander" or "ground".
    pub source: String,
    /// The severity's name.
    pub severity: String,
    /// The code's name.
    pub code: String,
    /// The values or details (JSON).
    pub body: serde_json::Value,
}

/// One packet on the link, either way.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPacket {
    /// Wall clock at the station, Unix seconds.
    pub received_unix_s: f64,
    /// Whether it went down (true) or up.
    pub downlink: bool,
    /// Its framed length, bytes.
    pub bytes: u64,
    /// Whether it verified.
    pub ok: bool,
}

fn json(text: &str, what: &'static str) -> Result<serde_json::Value, ArchiveError> {
    serde_json::from_str(text).map_err(|source| ArchiveError::Json { what, source })
}

impl Archive {
    /// Telemetry samples of the given kinds in arrival order, with their arrival time.
    pub fn timed_telemetry(&self, kinds: &[&str]) -> Result<Vec<TimedTelemetry>, ArchiveError> {
        let rows: Vec<(f64, Option<f64>, String, String)> = self.db(|c| {
            let mut stmt = c.prepare(
                "SELECT p.received_unix_s, t.mission_time_s, t.kind, t.body \
                 FROM telemetry t JOIN packets p ON p.id = t.packet_id ORDER BY t.id",
            )?;
            let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?;
            rows.collect()
        })?;
        rows.into_iter()
            .filter(|r| kinds.contains(&r.2.as_str()))
            .map(|(received_unix_s, mission_time_s, kind, body)| {
                Ok(TimedTelemetry {
                    received_unix_s,
                    mission_time_s,
                    kind,
                    body: json(&body, "telemetry body")?,
                })
            })
            .collect()
    }

    /// Every event in arrival order.
    pub fn timed_events(&self) -> Result<Vec<TimedEvent>, ArchiveError> {
        type Row = (Option<f64>, Option<f64>, String, String, String, String);
        let rows: Vec<Row> = self.db(|c| {
            let mut stmt = c.prepare(
                "SELECT p.received_unix_s, e.mission_time_s, e.source, e.severity, e.code, e.body \
                 FROM events e LEFT JOIN packets p ON p.id = e.packet_id ORDER BY e.id",
            )?;
            let rows = stmt.query_map([], |r| {
                Ok((
                    r.get(0)?,
                    r.get(1)?,
                    r.get(2)?,
                    r.get(3)?,
                    r.get(4)?,
                    r.get(5)?,
                ))
            })?;
            rows.collect()
        })?;
        rows.into_iter()
            .map(
                |(received_unix_s, mission_time_s, source, severity, code, body)| {
                    Ok(TimedEvent {
                        received_unix_s,
                        mission_time_s,
                        source,
                        severity,
                        code,
                        body: json(&body, "event body")?,
                    })
                },
            )
            .collect()
    }

    /// Every packet in arrival order (times, directions and sizes only).
    pub fn timed_packets(&self) -> Result<Vec<TimedPacket>, ArchiveError> {
        self.db(|c| {
            let mut stmt = c.prepare(
                "SELECT received_unix_s, direction = 'downlink', length(raw), error IS NULL \
                 FROM packets ORDER BY id",
            )?;
            let rows = stmt.query_map([], |r| {
                Ok(TimedPacket {
                    received_unix_s: r.get(0)?,
                    downlink: r.get(1)?,
                    bytes: r.get::<_, i64>(2)?.unsigned_abs(),
                    ok: r.get(3)?,
                })
            })?;
            rows.collect()
        })
    }
}
