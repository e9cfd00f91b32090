//! Telecommands on their way up: anti-replay counters, retries, and the ordering rule that keeps
//! every retry unambiguous.
//!
//! The lander's verifier keeps only the last counter it accepted, so a command re-sent after a
//! newer one got through is refused as "old" whether or not its first copy arrived. Commands
//! whose repetition is harmless (pings, acknowledgements, retransmission requests, settings,
//! path chunks, abort) are then simply issued again with a fresh counter. Commands that start
//! something (survey, capture, localise, execute) must not run twice, so while one of them waits
//! for its answer no newer command is sent: its retries always carry the newest counter, and a
//! "replayed" answer to a retry proves that an earlier copy was accepted.
//!
//! Each command the user submits gets a [`CommandTicket`] that stays the same across re-issues.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::Duration;

use protocol::{
    AuthKey, CommandStatus as AckStatus, MAX_FRAME_LEN, MTU, MissionTime, RejectReason,
    Telecommand, apid, encode_telecommand, frame_packet,
};

use super::link_stats::{LinkStats, StationError};
use crate::archive::{Archive, CommandStatus, Direction, PacketRecord};

/// Names one submitted telecommand through every re-issue and retry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CommandTicket(pub u64);

/// A command's answer, for the station to act on.
#[derive(Clone, Debug)]
pub(crate) struct Answer {
    pub ticket: CommandTicket,
    pub counter: u32,
    pub kind: &'static str,
    pub status: AckStatus,
    pub telecommand: Telecommand,
}

struct Pending {
    ticket: CommandTicket,
    telecommand: Telecommand,
    raw: Vec<u8>,
    sequence_count: u16,
    sent_at: Duration,
    attempts: u32,
    max_attempts: u32,
}

/// Whether running the command twice would do something twice.
fn starts_activity(tc: &Telecommand) -> bool {
    matches!(
        tc,
        Telecommand::SurveyPlan(_)
            | Telecommand::CaptureAt(_)
            | Telecommand::ExecutePath { .. }
            | Telecommand::LocaliseRover { .. }
    )
}

fn to_json<T: serde::Serialize>(value: &T) -> serde_json::Value {
    serde_json::to_value(value).unwrap_or(serde_json::Value::Null)
}

/// Where framed bytes and counts go.
pub(crate) struct Outbox<'a> {
    pub bytes: &'a mut Vec<u8>,
    pub stats: &'a mut LinkStats,
}

impl Outbox<'_> {
    fn transmit(&mut self, packet: &[u8]) {
        let mut frame = [0u8; MAX_FRAME_LEN];
        if let Ok(n) = frame_packet(packet, &mut frame) {
            self.bytes.extend_from_slice(&frame[..n]);
            self.stats.bytes_up += n as u64;
            self.stats.packets_up += 1;
        }
    }
}

/// The uplink side of the station.
pub(crate) struct Uplink {
    key: AuthKey,
    timeout: Duration,
    tc_sequence: u16,
    next_ticket: u64,
    queue: VecDeque<(CommandTicket, Telecommand, u32)>,
    pending: BTreeMap<u32, Pending>,
    /// Accepted activity commands still to report `Completed`, by counter.
    running: HashMap<u32, (CommandTicket, &'static str)>,
}

impl Uplink {
    pub fn new(key: AuthKey, timeout: Duration) -> Self {
        Self {
            key,
            timeout,
            tc_sequence: 0,
            next_ticket: 0,
            queue: VecDeque::new(),
            pending: BTreeMap::new(),
            running: HashMap::new(),
        }
    }

    /// The key telecommands are signed with.
    pub fn key(&self) -> &AuthKey {
        &self.key
    }

    /// Signs telecommands sent from now on with `key` (a re-keying the lander accepted; retries
    /// of packets already sent keep their bytes).
    pub fn set_key(&mut self, key: AuthKey) {
        self.key = key;
    }

    /// Commands queued or waiting for an answer.
    pub fn outstanding(&self) -> usize {
        self.pending.len() + self.queue.len()
    }

    /// Whether a command matching `pred` is queued or waiting.
    pub fn has(&self, pred: impl Fn(&Telecommand) -> bool) -> bool {
        self.pending.values().any(|p| pred(&p.telecommand))
            || self.queue.iter().any(|(_, tc, _)| pred(tc))
    }

    fn activity_pending(&self) -> bool {
        self.pending
            .values()
            .any(|p| starts_activity(&p.telecommand))
    }

    /// Queues a command and sends what the ordering rule allows.
    pub fn submit(
        &mut self,
        archive: &mut Archive,
        telecommand: Telecommand,
        max_attempts: u32,
        now: Duration,
        time: MissionTime,
        out: &mut Outbox<'_>,
    ) -> Result<CommandTicket, StationError> {
        let ticket = CommandTicket(self.next_ticket);
        self.next_ticket += 1;
        self.queue.push_back((ticket, telecommand, max_attempts));
        self.flush(archive, now, time, out)?;
        Ok(ticket)
    }

    fn flush(
        &mut self,
        archive: &mut Archive,
        now: Duration,
        time: MissionTime,
        out: &mut Outbox<'_>,
    ) -> Result<(), StationError> {
        while !self.activity_pending() {
            let Some((ticket, tc, attempts)) = self.queue.pop_front() else {
                break;
            };
            self.issue(archive, ticket, tc, attempts, now, time, out)?;
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn issue(
        &mut self,
        archive: &mut Archive,
        ticket: CommandTicket,
        telecommand: Telecommand,
        max_attempts: u32,
        now: Duration,
        time: MissionTime,
        out: &mut Outbox<'_>,
    ) -> Result<(), StationError> {
        let kind = telecommand.name();
        let counter = archive.next_command_counter()?;
        let mut packet = [0u8; MTU];
        let sequence_count = self.tc_sequence;
        let len = encode_telecommand(
            sequence_count,
            time,
            counter,
            &telecommand,
            &self.key,
            &mut packet,
        )
        .map_err(|source| StationError::Encode { kind, source })?;
        self.tc_sequence = (self.tc_sequence + 1) & protocol::space_packet::MAX_SEQUENCE_COUNT;
        let raw = packet[..len].to_vec();
        archive.record_command_sent(counter, kind, &to_json(&telecommand), &raw)?;
        archive.record_packet(&PacketRecord {
            direction: Direction::Uplink,
            apid: Some(apid::TELECOMMAND),
            sequence_count: Some(sequence_count),
            kind,
            mission_time_s: Some(time.as_secs_f64()),
            raw: &raw,
            error: None,
        })?;
        out.transmit(&raw);
        tracing::debug!(counter, kind, "telecommand sent");
        self.pending.insert(
            counter,
            Pending {
                ticket,
                telecommand,
                raw,
                sequence_count,
                sent_at: now,
                attempts: 1,
                max_attempts,
            },
        );
        Ok(())
    }

    fn resend(
        &mut self,
        archive: &Archive,
        counter: u32,
        now: Duration,
        out: &mut Outbox<'_>,
    ) -> Result<(), StationError> {
        let Some(p) = self.pending.get_mut(&counter) else {
            return Ok(());
        };
        p.attempts += 1;
        p.sent_at = now;
        out.stats.command_retries += 1;
        archive.record_command_retry(counter)?;
        out.transmit(&p.raw);
        Ok(())
    }

    /// Handles a command acknowledgement; returns the answer the user should hear of, if any.
    #[allow(clippy::too_many_arguments)]
    pub fn on_ack(
        &mut self,
        archive: &mut Archive,
        counter: u32,
        sequence_count: u16,
        status: AckStatus,
        now: Duration,
        time: MissionTime,
        out: &mut Outbox<'_>,
    ) -> Result<Option<Answer>, StationError> {
        // A packet refused before its counter was read is named by its sequence count.
        let counter = if counter == 0 {
            match self
                .pending
                .iter()
                .find(|(_, p)| p.sequence_count == sequence_count)
            {
                Some((c, _)) => *c,
                None => return Ok(None),
            }
        } else {
            counter
        };
        if matches!(status, AckStatus::Completed | AckStatus::Ended(_)) {
            return Ok(self.running.remove(&counter).map(|(ticket, kind)| Answer {
                ticket,
                counter,
                kind,
                status,
                telecommand: Telecommand::Ping { token: 0 },
            }));
        }
        let Some(p) = self.pending.get(&counter) else {
            return Ok(None);
        };
        let (status, reason) = match status {
            AckStatus::Rejected(
                RejectReason::BadCrc | RejectReason::BadLength | RejectReason::TruncatedTag,
            ) => {
                // Damaged on the way up: at once again.
                self.resend(archive, counter, now, out)?;
                return Ok(None);
            }
            AckStatus::Rejected(RejectReason::Replayed) if p.attempts > 1 => (
                AckStatus::Accepted,
                Some("an earlier copy was accepted; its answer was lost".to_string()),
            ),
            // A retry after a newer command got through, or a copy the link reordered behind
            // a newer one: a harmless command goes again with a fresh counter.
            AckStatus::Rejected(RejectReason::OldCounter)
                if p.max_attempts > 1 && !starts_activity(&p.telecommand) =>
            {
                let Some(p) = self.pending.remove(&counter) else {
                    return Ok(None);
                };
                archive.record_command_outcome(
                    counter,
                    CommandStatus::Rejected,
                    Some("OldCounter: issued again with a new counter"),
                )?;
                self.queue
                    .push_front((p.ticket, p.telecommand, p.max_attempts));
                self.flush(archive, now, time, out)?;
                return Ok(None);
            }
            AckStatus::Rejected(reason) => (status, Some(format!("{reason:?}"))),
            other => (other, None),
        };
        let Some(p) = self.pending.remove(&counter) else {
            return Ok(None);
        };
        let archived = match status {
            AckStatus::Rejected(_) => CommandStatus::Rejected,
            _ => CommandStatus::Accepted,
        };
        archive.record_command_outcome(counter, archived, reason.as_deref())?;
        let kind = p.telecommand.name();
        if status == AckStatus::Accepted && starts_activity(&p.telecommand) {
            self.running.insert(counter, (p.ticket, kind));
        }
        if let AckStatus::Rejected(reason) = status {
            tracing::warn!(counter, kind, %reason, "telecommand rejected");
        }
        self.flush(archive, now, time, out)?;
        Ok(Some(Answer {
            ticket: p.ticket,
            counter,
            kind,
            status,
            telecommand: p.telecommand,
        }))
    }

    /// Re-sends what went unanswered; returns the commands given up on (ticket, counter, kind).
    pub fn tick(
        &mut self,
        archive: &mut Archive,
        now: Duration,
        time: MissionTime,
        out: &mut Outbox<'_>,
    ) -> Result<Vec<(CommandTicket, u32, &'static str)>, StationError> {
        let due: Vec<(u32, bool)> = self
            .pending
            .iter()
            .filter(|(_, p)| now.saturating_sub(p.sent_at) >= self.timeout)
            .map(|(c, p)| (*c, p.attempts >= p.max_attempts))
            .collect();
        let mut given_up = Vec::new();
        for (counter, exhausted) in due {
            if !exhausted {
                tracing::debug!(counter, "telecommand unanswered: sending again");
                self.resend(archive, counter, now, out)?;
                continue;
            }
            if let Some(p) = self.pending.remove(&counter) {
                archive.record_command_outcome(
                    counter,
                    CommandStatus::TimedOut,
                    Some("no answer"),
                )?;
                let kind = p.telecommand.name();
                if p.max_attempts > 1 {
                    tracing::warn!(
                        counter,
                        kind,
                        attempts = p.attempts,
                        "telecommand timed out"
                    );
                }
                given_up.push((p.ticket, counter, kind));
            }
        }
        self.flush(archive, now, time, out)?;
        Ok(given_up)
    }
}
