//! Replay of a past mission from its archive (issue 17, item 4), read-only: the whole mission
//! as one snapshot (every fix, event, housekeeping sample) plus a [`Timeline`] that places each
//! on the station's wall clock, so the page's slider shows the rover's fixes against the plan,
//! the events and the link as they were at that moment.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

use protocol::{
    CommandStatus as AckStatus, Event, Housekeeping, PathProgress, PoseFix, RejectReason,
};
use station::archive::{Archive, ArchiveError, CommandStatus, ImageState, TimedEvent};
use station::daemon::feed::{CommandRecord, ImageArchived};
use station::daemon::{FeedSnapshot, PlanUplinked};

/// Width of one bin of the link's history, seconds.
pub const LINK_BIN_S: f64 = 1.0;

/// Most link bins a replay holds (a day at [`LINK_BIN_S`]); a longer archive gets wider bins.
pub const MAX_LINK_BINS: usize = 86_400;

/// The link in one bin of the timeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LinkBin {
    /// Bytes received from the lander in the bin.
    pub down_bytes: u64,
    /// Bytes sent to the lander.
    pub up_bytes: u64,
    /// Packets that failed to verify.
    pub rejected: u64,
}

/// When each thing of the replay's snapshot happened, seconds after the first packet.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Timeline {
    /// The first packet's arrival, Unix seconds.
    pub start_unix_s: f64,
    /// The last packet's arrival, seconds after the first.
    pub end_s: f64,
    /// Arrival of each of the snapshot's fixes (same order).
    pub fix_at: Vec<f64>,
    /// Arrival of each of the snapshot's events (same order).
    pub event_at: Vec<f64>,
    /// Housekeeping samples with their arrival.
    pub housekeeping: Vec<(f64, Housekeeping)>,
    /// The link in bins of `link_bin_s`, the first at 0.
    pub link: Vec<LinkBin>,
    /// Width of a link bin, seconds: [`LINK_BIN_S`], widened so that a long archive (or one
    /// whose clock stepped) has at most [`MAX_LINK_BINS`] bins.
    pub link_bin_s: f64,
    /// Operator actions with their time (from the action's own wall-clock stamp).
    pub operator: Vec<(f64, serde_json::Value)>,
}

/// A past mission.
#[derive(Clone, Debug)]
pub struct Replay {
    /// Everything, as the live feed would have shown it at the end.
    pub snapshot: FeedSnapshot,
    /// When each thing happened.
    pub timeline: Timeline,
}

/// Why an archive cannot be replayed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// No archive there.
    #[error(
        "no mission archive in {0} (expected the directory `ground demo` or `ground serve` wrote)"
    )]
    Missing(std::path::PathBuf),
    /// The archive could not be read.
    #[error(transparent)]
    Archive(#[from] ArchiveError),
}

fn decode<T: serde::de::DeserializeOwned>(body: &serde_json::Value) -> Option<T> {
    serde_json::from_value(body.clone()).ok()
}

fn lander_event(e: &TimedEvent) -> Option<Event> {
    let severity = decode(&serde_json::Value::String(e.severity.clone()))?;
    let code = decode(&serde_json::Value::String(e.code.clone()))?;
    let values = decode(&e.body)?;
    Some(Event {
        severity,
        code,
        values,
    })
}

/// The images archived whole, in image id order.
fn archived_images(archive: &Archive) -> Result<Vec<ImageArchived>, ArchiveError> {
    Ok(archive
        .images()?
        .into_iter()
        .filter(|r| !matches!(r.state, ImageState::Receiving { .. }))
        .map(|r| ImageArchived {
            image_id: r.manifest.image_id,
            pair_id: r.manifest.pair_id,
            camera: r.manifest.camera.clone(),
            ring: r.manifest.ring,
            segment: r.manifest.segment,
            width: r.manifest.width,
            height: r.manifest.height,
        })
        .collect())
}

/// The telecommands sent, by anti-replay counter, with the answer the archive kept (it keeps
/// acceptance or rejection, not a long command's completion).
fn sent_commands(archive: &Archive) -> Result<Vec<CommandRecord>, ArchiveError> {
    Ok(archive
        .commands()?
        .into_iter()
        .filter(|c| {
            !matches!(
                c.kind.as_str(),
                "AcknowledgeImage" | "RequestRetransmission"
            )
        })
        .map(|c| {
            let rejected = c
                .reason
                .as_ref()
                .and_then(|r| decode::<RejectReason>(&serde_json::Value::String(r.clone())));
            let answers = match (c.status, rejected) {
                (CommandStatus::Accepted, _) => vec![AckStatus::Accepted],
                (CommandStatus::Rejected, Some(reason)) => vec![AckStatus::Rejected(reason)],
                _ => Vec::new(),
            };
            CommandRecord {
                ticket: u64::from(c.counter),
                kind: c.kind,
                sent_wall_s: 0.0,
                answers,
                timed_out: c.status == CommandStatus::TimedOut,
            }
        })
        .collect())
}

/// The paths uplinked, from the archive's `UploadPathChunk` telecommands (the last upload of
/// each path id; the archive keeps no cost, so it is NaN, shown as null).
fn uplinked_paths(archive: &Archive) -> Result<Vec<PlanUplinked>, ArchiveError> {
    let mut chunks: BTreeMap<u16, BTreeMap<u16, Vec<[f64; 3]>>> = BTreeMap::new();
    for c in archive.commands()? {
        if c.kind != "UploadPathChunk" {
            continue;
        }
        let body = c.body.get("UploadPathChunk").unwrap_or(&c.body);
        let Some(chunk) = decode::<protocol::PathChunk>(body) else {
            continue;
        };
        let poses = chunk
            .poses
            .iter()
            .map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.heading)])
            .collect();
        if chunk.chunk_index == 0 {
            chunks.remove(&chunk.path_id);
        }
        chunks
            .entry(chunk.path_id)
            .or_default()
            .insert(chunk.chunk_index, poses);
    }
    Ok(chunks
        .into_iter()
        .map(|(path_id, parts)| {
            let poses: Vec<[f64; 3]> = parts.into_values().flatten().collect();
            let length_m = poses
                .windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum();
            PlanUplinked {
                path_id,
                poses,
                cost: f64::NAN,
                length_m,
            }
        })
        .collect())
}

impl Replay {
    /// Reads the archive in `dir`.
    pub fn open(dir: &Path) -> Result<Self, ReplayError> {
        if !dir.join(station::archive::DATABASE_FILE).is_file() {
            return Err(ReplayError::Missing(dir.to_path_buf()));
        }
        let archive = Archive::open(dir)?;
        let packets = archive.timed_packets()?;
        let start = packets.first().map_or(0.0, |p| p.received_unix_s);
        let rel = |t: f64| (t - start).max(0.0);
        let end_s = packets.last().map_or(0.0, |p| rel(p.received_unix_s));
        let mut timeline = Timeline {
            start_unix_s: start,
            end_s,
            ..Timeline::default()
        };
        let bin_s = LINK_BIN_S.max(end_s / MAX_LINK_BINS as f64);
        let bins = ((end_s / bin_s) as usize + 1).min(MAX_LINK_BINS);
        timeline.link = vec![LinkBin::default(); bins];
        timeline.link_bin_s = bin_s;
        for p in &packets {
            let k = ((rel(p.received_unix_s) / bin_s) as usize).min(bins - 1);
            if let Some(bin) = timeline.link.get_mut(k) {
                match (p.downlink, p.ok) {
                    (true, true) => bin.down_bytes += p.bytes,
                    (true, false) => bin.rejected += 1,
                    (false, _) => bin.up_bytes += p.bytes,
                }
            }
        }
        let mut snapshot = FeedSnapshot::default();
        let samples = archive.timed_telemetry(&["PoseFix", "Housekeeping", "PathProgress"])?;
        for s in &samples {
            let t = s.mission_time_s.unwrap_or(0.0);
            match s.kind.as_str() {
                "PoseFix" => {
                    if let Some(fix) = decode::<PoseFix>(&s.body) {
                        snapshot.fixes.push_back((t, fix));
                        timeline.fix_at.push(rel(s.received_unix_s));
                    }
                }
                "Housekeeping" => {
                    if let Some(hk) = decode::<Housekeeping>(&s.body) {
                        snapshot.housekeeping = Some((t, hk));
                        timeline.housekeeping.push((rel(s.received_unix_s), hk));
                    }
                }
                _ => {
                    if let Some(p) = decode::<PathProgress>(&s.body) {
                        snapshot.progress = Some((t, p));
                    }
                }
            }
        }
        let mut events = VecDeque::new();
        for e in archive.timed_events()? {
            if e.code == "OperatorAction" {
                let at = e.body["unix_time_s"].as_f64().map_or(0.0, rel);
                timeline.operator.push((at, e.body.clone()));
            } else if let Some(event) = lander_event(&e) {
                events.push_back((e.mission_time_s.unwrap_or(0.0), event));
                timeline.event_at.push(e.received_unix_s.map_or(0.0, rel));
            }
        }
        snapshot.events = events;
        snapshot.plans = uplinked_paths(&archive)?.into();
        snapshot.images = archived_images(&archive)?.into();
        snapshot.commands = sent_commands(&archive)?.into();
        Ok(Self { snapshot, timeline })
    }
}
