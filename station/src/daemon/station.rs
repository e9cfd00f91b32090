//! The ground station's link logic, sans-IO: bytes from the link in, framed telecommands out,
//! time passed in. The tokio shell ([`super::serve`]) only moves bytes and ticks the clock, so
//! every behaviour here is tested synchronously against a lander.
//!
//! What it does with each downlinked packet: deframe, parse and verify (CRC, header, version,
//! the telemetry tag and counter: [`super::telemetry_auth`]; forged and replayed packets are
//! counted and archived as rejected, never acted on), archive it raw with what it decoded to, count per-APID sequence gaps, and then by message:
//! telemetry and events into the archive and out as [`StationNotice`]s; image manifests and
//! chunks into the archive's image index, with selective-repeat requests for the gaps
//! ([`super::reassembly`]) and an acknowledgement once the whole-image CRC-32 matches;
//! command acknowledgements close the telecommands waiting for them.
//!
//! Telecommands: each takes a fresh anti-replay counter from the archive (durably, before it is
//! sent), is archived as sent, and is re-sent byte for byte (same counter) until the lander
//! answers or the attempts run out. A retry answered "replayed" means an earlier attempt got
//! through and only its answer was lost.

mod images;

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::Duration;

use protocol::{
    AuthKey, CommandStatus as AckStatus, DeframeEvent, Deframer, Event, Housekeeping, ImageChunk,
    MTU, MissionTime, PathProgress, PoseFix, RejectReason, Telecommand, Telemetry, TelemetryHeader,
    TelemetryVerifier,
};

use super::link_stats::{LinkStats, StationError};
use super::reassembly::{Transfer, Trigger};
use super::uplink::{Answer, CommandTicket, Outbox, Uplink};
use crate::archive::{Archive, Direction, ImageState, PacketRecord};

/// Timing and retry policy of the station.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StationConfig {
    /// How long to wait for a telecommand's acknowledgement before sending it again.
    pub command_timeout: Duration,
    /// Times a telecommand is sent before the station gives up on it.
    pub command_attempts: u32,
    /// How long an image transfer may go without a chunk before its gaps are requested again.
    pub nak_idle: Duration,
    /// How long after a trigger (the image's last chunk, the chunk closing a request, a
    /// re-announcement) its gaps are requested: a chunk the link reordered arrives meanwhile.
    pub nak_grace: Duration,
    /// Chunks of images not yet announced that are held in memory until their manifest comes.
    pub max_orphan_chunks: usize,
}

impl Default for StationConfig {
    fn default() -> Self {
        Self {
            command_timeout: Duration::from_secs(3),
            command_attempts: 5,
            nak_idle: Duration::from_secs(2),
            nak_grace: Duration::from_secs(1),
            max_orphan_chunks: 4096,
        }
    }
}

/// What the station tells its user (the mission orchestration) about.
#[derive(Clone, Debug, PartialEq)]
pub enum StationNotice {
    /// The lander answered telecommand `counter`.
    CommandAnswered {
        /// The ticket [`GroundStation::send`] returned.
        ticket: CommandTicket,
        /// The anti-replay counter of the copy answered.
        counter: u32,
        /// The message name.
        kind: &'static str,
        /// The answer. A long command answers `Accepted` first and `Completed` later.
        status: AckStatus,
    },
    /// Telecommand `counter` went unanswered after every attempt.
    CommandTimedOut {
        /// The ticket [`GroundStation::send`] returned.
        ticket: CommandTicket,
        /// The anti-replay counter of the last copy.
        counter: u32,
        /// The message name.
        kind: &'static str,
    },
    /// An image arrived whole with a matching CRC-32 and is in the archive.
    ImageComplete {
        /// The image id.
        image_id: u32,
        /// Its stereo pair.
        pair_id: u32,
    },
    /// A rover pose fix.
    PoseFix(MissionTime, PoseFix),
    /// Path progress.
    PathProgress(MissionTime, PathProgress),
    /// A lander event.
    Event(MissionTime, Event),
    /// Housekeeping.
    Housekeeping(MissionTime, Housekeeping),
}

/// The ground side of the link.
pub struct GroundStation {
    pub(super) archive: Archive,
    config: StationConfig,
    deframer: Box<Deframer<MTU>>,
    pub(super) uplink: Uplink,
    outgoing: Vec<u8>,
    transfers: BTreeMap<u32, Transfer>,
    orphans: HashMap<u32, Vec<ImageChunk>>,
    orphan_count: usize,
    notices: VecDeque<StationNotice>,
    last_time: Option<(MissionTime, Duration)>,
    pub(super) stats: LinkStats,
    /// The telemetry gate: tag and counter of every downlinked packet.
    pub(super) telemetry: TelemetryVerifier,
    /// A re-keying sent and not yet answered: its key id and key.
    pub(super) pending_rekey: Option<(u16, AuthKey)>,
    /// The id of the key telecommands are signed with.
    pub(super) key_id: u16,
}

pub(crate) fn to_json<T: serde::Serialize>(value: &T) -> serde_json::Value {
    serde_json::to_value(value).unwrap_or(serde_json::Value::Null)
}

impl GroundStation {
    /// A station on `archive`, resuming what the archive holds: unfinished transfers get their
    /// gaps requested once the link is quiet, complete images not yet acknowledged are
    /// acknowledged again.
    pub fn new(
        archive: Archive,
        key: AuthKey,
        config: StationConfig,
        now: Duration,
    ) -> Result<Self, StationError> {
        let telemetry = match archive.telemetry_floor()? {
            Some(floor) => TelemetryVerifier::resume(key.telemetry_key(), floor),
            None => TelemetryVerifier::new(key.telemetry_key()),
        };
        let mut station = Self {
            archive,
            config,
            deframer: Box::new(Deframer::new()),
            telemetry,
            pending_rekey: None,
            key_id: 0,
            uplink: Uplink::new(key, config.command_timeout),
            outgoing: Vec::new(),
            transfers: BTreeMap::new(),
            orphans: HashMap::new(),
            orphan_count: 0,
            notices: VecDeque::new(),
            last_time: None,
            stats: LinkStats::default(),
        };
        for record in station.archive.unfinished_images()? {
            let id = record.manifest.image_id;
            match record.state {
                ImageState::Receiving { .. } => {
                    let count = u16::try_from(record.manifest.chunk_count).unwrap_or(u16::MAX);
                    // Nothing is in flight after a restart: ask as soon as the link is quiet.
                    station.transfers.insert(id, Transfer::resumed(count, now));
                }
                ImageState::Complete => {
                    station.send(Telecommand::AcknowledgeImage { image_id: id }, now)?;
                }
                ImageState::Acknowledged => {}
            }
        }
        tracing::info!(
            resumed_transfers = station.transfers.len(),
            "ground station ready"
        );
        Ok(station)
    }

    /// The archive (for reports and exports).
    pub fn archive(&self) -> &Archive {
        &self.archive
    }

    /// Link counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Images still arriving.
    pub fn transfers_in_progress(&self) -> usize {
        self.transfers.len()
    }

    /// Telecommands waiting for an answer.
    pub fn commands_pending(&self) -> usize {
        self.uplink.outstanding()
    }

    /// The next notice for the user, oldest first.
    pub fn next_notice(&mut self) -> Option<StationNotice> {
        self.notices.pop_front()
    }

    /// The framed bytes to write to the link now (and forgets them).
    pub fn take_outgoing(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.outgoing)
    }

    /// The ground's estimate of mission time: the last telemetry time plus what passed since.
    pub fn mission_time(&self, now: Duration) -> MissionTime {
        self.last_time.map_or(MissionTime::default(), |(t, at)| {
            let since = now.saturating_sub(at).as_micros();
            MissionTime::from_micros(t.micros.saturating_add(since as u64))
        })
    }

    /// Submits a telecommand: sent now or, while an activity command waits for its answer,
    /// as soon as that is answered; retried until answered (see the `uplink` module).
    pub fn send(
        &mut self,
        telecommand: Telecommand,
        now: Duration,
    ) -> Result<CommandTicket, StationError> {
        let attempts = match telecommand {
            // A request is renewed by the reassembly policy with fresh contents, not re-sent.
            Telecommand::RequestRetransmission(_) => 1,
            _ => self.config.command_attempts,
        };
        let time = self.mission_time(now);
        let mut out = Outbox {
            bytes: &mut self.outgoing,
            stats: &mut self.stats,
        };
        self.uplink.submit(
            &mut self.archive,
            telecommand,
            attempts,
            now,
            time,
            &mut out,
        )
    }

    /// Handles bytes that arrived from the link.
    pub fn receive(&mut self, bytes: &[u8], now: Duration) -> Result<(), StationError> {
        self.stats.bytes_down += bytes.len() as u64;
        let mut frames: Vec<Result<Vec<u8>, protocol::FrameDrop>> = Vec::new();
        self.deframer.feed(bytes, |event| match event {
            DeframeEvent::Frame(f) => frames.push(Ok(f.to_vec())),
            DeframeEvent::Dropped(why) => frames.push(Err(why)),
        });
        for frame in frames {
            match frame {
                Ok(packet) => self.on_packet(&packet, now)?,
                Err(why) => {
                    self.stats.packets_rejected += 1;
                    tracing::debug!(?why, "frame dropped");
                }
            }
        }
        Ok(())
    }

    fn on_packet(&mut self, packet: &[u8], now: Duration) -> Result<(), StationError> {
        let (header, telemetry) = match self.verify_telemetry(packet) {
            Ok(parsed) => parsed,
            Err(error) => {
                self.stats.packets_rejected += 1;
                let reader = protocol::SpacePacketReader::new_checked(packet).ok();
                let text = error.to_string();
                self.archive.record_packet(&PacketRecord {
                    direction: Direction::Downlink,
                    apid: reader.as_ref().map(|r| r.apid()),
                    sequence_count: reader.as_ref().map(|r| r.sequence_count()),
                    kind: "rejected",
                    mission_time_s: None,
                    raw: packet,
                    error: Some(&text),
                })?;
                tracing::debug!(%error, "telemetry packet rejected");
                return Ok(());
            }
        };
        self.stats.packets_down += 1;
        self.last_time = Some((header.time, now));
        let apid = header.primary.apid;
        let lost = self
            .archive
            .note_sequence(apid, header.primary.sequence_count)?;
        if lost > 0 {
            self.stats.sequence_gaps += u64::from(lost);
            tracing::debug!(apid, lost, "sequence gap");
        }
        let packet_id = self.archive.record_packet(&PacketRecord {
            direction: Direction::Downlink,
            apid: Some(apid),
            sequence_count: Some(header.primary.sequence_count),
            kind: telemetry.name(),
            mission_time_s: Some(header.time.as_secs_f64()),
            raw: packet,
            error: None,
        })?;
        self.on_telemetry(header, telemetry, packet_id, packet.len(), now)
    }

    fn on_telemetry(
        &mut self,
        header: TelemetryHeader,
        telemetry: Telemetry,
        packet_id: i64,
        packet_len: usize,
        now: Duration,
    ) -> Result<(), StationError> {
        let time = header.time;
        let time_s = Some(time.as_secs_f64());
        let payload_len = packet_len.saturating_sub(protocol::packet::TM_OVERHEAD) as u64;
        if !matches!(telemetry, Telemetry::ImageChunk(_)) {
            self.stats.telemetry_payload_bytes += payload_len;
        }
        match telemetry {
            Telemetry::ImageChunk(chunk) => self.on_chunk(chunk, now)?,
            Telemetry::ImageManifest(manifest) => {
                self.archive.record_telemetry(
                    packet_id,
                    "ImageManifest",
                    time_s,
                    &to_json(&manifest),
                )?;
                self.on_manifest(&manifest, time, now)?;
            }
            Telemetry::CommandAck(ack) => {
                self.archive
                    .record_telemetry(packet_id, "CommandAck", time_s, &to_json(&ack))?;
                let time = self.mission_time(now);
                let mut out = Outbox {
                    bytes: &mut self.outgoing,
                    stats: &mut self.stats,
                };
                let answer = self.uplink.on_ack(
                    &mut self.archive,
                    ack.counter,
                    ack.sequence_count,
                    ack.status,
                    now,
                    time,
                    &mut out,
                )?;
                if let Some(answer) = answer {
                    self.on_answer(answer, time)?;
                }
            }
            Telemetry::Event(event) => {
                self.archive.record_event(
                    Some(packet_id),
                    time_s,
                    &format!("{:?}", event.severity),
                    &format!("{:?}", event.code),
                    &to_json(&event.values),
                )?;
                tracing::info!(
                    severity = ?event.severity,
                    code = ?event.code,
                    values = %event_values(&event.values),
                    "lander event"
                );
                self.notices.push_back(StationNotice::Event(time, event));
            }
            Telemetry::Housekeeping(hk) => {
                self.archive
                    .record_telemetry(packet_id, "Housekeeping", time_s, &to_json(&hk))?;
                if self
                    .archive
                    .raise_command_counter(hk.last_command_counter)?
                {
                    tracing::info!(
                        floor = hk.last_command_counter,
                        "lander's anti-replay floor is ahead (a reset): counters continue above it"
                    );
                }
                self.notices
                    .push_back(StationNotice::Housekeeping(time, hk));
            }
            Telemetry::PoseFix(fix) => {
                self.archive
                    .record_telemetry(packet_id, "PoseFix", time_s, &to_json(&fix))?;
                self.notices.push_back(StationNotice::PoseFix(time, fix));
            }
            Telemetry::PathProgress(progress) => {
                self.archive.record_telemetry(
                    packet_id,
                    "PathProgress",
                    time_s,
                    &to_json(&progress),
                )?;
                self.notices
                    .push_back(StationNotice::PathProgress(time, progress));
            }
            Telemetry::Pong { token } => {
                self.archive.record_telemetry(
                    packet_id,
                    "Pong",
                    time_s,
                    &serde_json::json!({ "token": token }),
                )?;
            }
        }
        Ok(())
    }

    fn on_answer(&mut self, answer: Answer, acked_at: MissionTime) -> Result<(), StationError> {
        match (&answer.telecommand, answer.status) {
            (Telecommand::AcknowledgeImage { image_id }, AckStatus::Accepted)
            | (
                Telecommand::AcknowledgeImage { image_id },
                AckStatus::Rejected(RejectReason::UnknownImage),
            ) => {
                // Accepted, or the lander had already deleted it after an earlier copy.
                self.archive.mark_image_acknowledged(*image_id)?;
            }
            (
                Telecommand::RequestRetransmission(r),
                AckStatus::Rejected(RejectReason::UnknownImage),
            ) => {
                tracing::warn!(image_id = r.image_id, "lander no longer holds the image");
                self.transfers.remove(&r.image_id);
            }
            (Telecommand::RequestRetransmission(r), AckStatus::Rejected(reason)) => {
                tracing::warn!(image_id = r.image_id, ?reason, "retransmission refused");
                if let Some(t) = self.transfers.get_mut(&r.image_id) {
                    t.on_request_refused(&r.missing);
                }
            }
            (Telecommand::RequestRetransmission(r), _) => {
                if let Some(t) = self.transfers.get_mut(&r.image_id) {
                    t.on_request_acknowledged(&r.missing, acked_at);
                }
            }
            (Telecommand::Rekey(rekey), AckStatus::Accepted) => {
                self.on_rekey_accepted(rekey.key_id)
            }
            _ => {}
        }
        self.notices.push_back(StationNotice::CommandAnswered {
            ticket: answer.ticket,
            counter: answer.counter,
            kind: answer.kind,
            status: answer.status,
        });
        Ok(())
    }

    /// Advances the timers: re-sends unanswered telecommands, gives up on those out of
    /// attempts, and requests the gaps of image transfers that went quiet.
    pub fn tick(&mut self, now: Duration) -> Result<(), StationError> {
        let time = self.mission_time(now);
        let mut out = Outbox {
            bytes: &mut self.outgoing,
            stats: &mut self.stats,
        };
        let given_up = self.uplink.tick(&mut self.archive, now, time, &mut out)?;
        for (ticket, counter, kind) in given_up {
            self.notices.push_back(StationNotice::CommandTimedOut {
                ticket,
                counter,
                kind,
            });
        }
        let idle = self.config.nak_idle;
        let wanting: Vec<(u32, Trigger)> = self
            .transfers
            .iter_mut()
            .filter_map(|(id, t)| {
                let trigger = t.trigger(now, idle)?;
                if trigger == Trigger::Quiet {
                    t.on_quiet(now);
                }
                Some((*id, trigger))
            })
            .collect();
        for (id, trigger) in wanting {
            let why = match trigger {
                Trigger::Due => "scheduled",
                Trigger::Quiet => "quiet",
            };
            self.finish_image_for(id, why, now)?;
        }
        Ok(())
    }
}

/// An event's values as an operator reads them: "1, 32805, -0.25".
fn event_values(values: &[protocol::EventValue]) -> String {
    values
        .iter()
        .map(|v| match v {
            protocol::EventValue::U32(x) => x.to_string(),
            protocol::EventValue::I32(x) => x.to_string(),
            protocol::EventValue::F32(x) => x.to_string(),
        })
        .collect::<Vec<_>>()
        .join(", ")
}
