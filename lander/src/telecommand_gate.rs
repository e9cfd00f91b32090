//! The telecommand gate (DESIGN section 4): bytes from the link are deframed, each packet is
//! authenticated and checked against the anti-replay counter, its counter persisted before the
//! command takes effect, duplicates of an activity command are answered without running it
//! again, and every authentic telecommand is acknowledged. Frames that fail authentication are
//! counted and dropped unanswered. Execution itself is in [`crate::commands`].

use hal::{Board, Instant, Link};
use protocol::{
    ActivityOutcome, CommandAck, CommandStatus, DeframeEvent, EventCode, EventValue, KeyUsed, MTU,
    RejectReason, Severity, Telecommand, TelecommandHeader,
};

use crate::activity_log::{ActivityCommand, CommandId, Duplicate, completed};
use crate::config::RX_BYTES_PER_POLL;
use crate::lander::Lander;
use crate::localise::{Device, HardwareFault};
use crate::outbox::Queued;
use crate::persistence::ACTIVE_KEY_RECORD;

/// Shortest time between two [`EventCode::UnauthenticatedFrames`] events.
pub const UNAUTHENTICATED_EVENT_PERIOD: hal::Duration = hal::Duration::from_secs(60);
/// Most NAKs for authentic but stale or malformed telecommands (a replayed copy) in one poll;
/// more are counted as rejected and not answered.
pub const STALE_NAKS_PER_POLL: u8 = 4;

impl Lander<'_> {
    pub(crate) fn receive<B: Board>(&mut self, hw: &mut B, now: Instant) {
        let mut bytes = [0u8; 256];
        let mut packet = [0u8; MTU];
        let mut budget = RX_BYTES_PER_POLL;
        self.stale_naks = 0;
        while budget > 0 {
            let want = budget.min(bytes.len());
            let n = match hw.link().read(bytes.get_mut(..want).unwrap_or_default()) {
                Ok(n) => n.min(want),
                Err(e) => {
                    let fault = HardwareFault::of(Device::Link, &e);
                    self.enter_safe(hw, fault);
                    return;
                }
            };
            if n == 0 {
                break;
            }
            budget -= n;
            for &byte in bytes.get(..n).unwrap_or_default() {
                let mut len = None;
                if let Some(DeframeEvent::Frame(frame)) = self.deframer.push(byte)
                    && let Some(dst) = packet.get_mut(..frame.len())
                {
                    dst.copy_from_slice(frame);
                    len = Some(frame.len());
                }
                if let Some(len) = len {
                    self.handle_packet(packet.get(..len).unwrap_or_default(), hw, now);
                }
            }
        }
    }

    fn handle_packet<B: Board>(&mut self, bytes: &[u8], hw: &mut B, now: Instant) {
        let mut then_completed = None;
        let (sequence_count, counter, status) =
            match protocol::parse_telecommand(bytes, &mut self.verifier) {
                Ok((header, command)) => {
                    let persisted = self.admit(hw, &header, &command);
                    let id = CommandId {
                        sequence_count: header.primary.sequence_count,
                        counter: header.counter,
                    };
                    let activity = ActivityCommand::of(&command, telecommand_payload(bytes));
                    // (A path chunk forgets the ended activity itself, unless it is a duplicate.)
                    let changes_state = matches!(
                        command,
                        protocol::Telecommand::SetCalibration(_)
                            | protocol::Telecommand::SetLimits(_)
                    );
                    let window = self.config.duplicate_window;
                    let duplicate = match &activity {
                        Some(a) => self.activities.check(a, id, now, window),
                        None => Duplicate::No,
                    };
                    let status = match (persisted, duplicate) {
                        (Err(reason), _) => Err(reason),
                        // A copy sent again because its acknowledgement was lost: accepted
                        // again, not executed again.
                        (Ok(()), Duplicate::OfRunning) => Ok(()),
                        (Ok(()), Duplicate::OfEnded) => {
                            let outcome = self
                                .activities
                                .report()
                                .map_or(ActivityOutcome::Completed, |r| r.outcome);
                            then_completed = Some(completed(id, outcome));
                            Ok(())
                        }
                        (Ok(()), Duplicate::No) => self.execute(command, hw, now).inspect(|()| {
                            if let Some(a) = activity {
                                self.activities.begin(a, id);
                            } else if changes_state {
                                self.activities.forget_ended();
                            }
                        }),
                    };
                    let status = match status {
                        Ok(()) => CommandStatus::Accepted,
                        Err(reason) => CommandStatus::Rejected(reason),
                    };
                    (header.primary.sequence_count, header.counter, status)
                }
                Err(error) if !passed_authentication(&error) => {
                    // Not from the ground (or damaged on the way): nothing in it can be trusted,
                    // not even the sequence count to answer, so it is counted and dropped. A NAK
                    // for each would let a flood crowd real acknowledgements and events out of
                    // the downlink queue.
                    self.drop_unauthenticated(now);
                    return;
                }
                Err(error) => {
                    // Authentic but stale or malformed: the ground needs the NAK (a "replayed"
                    // answer proves an earlier copy was accepted), but a recorded frame replayed
                    // in a flood gets at most `STALE_NAKS_PER_POLL` answers a poll.
                    self.rejected = self.rejected.saturating_add(1);
                    if self.stale_naks >= STALE_NAKS_PER_POLL {
                        return;
                    }
                    self.stale_naks += 1;
                    let sequence = match (bytes.get(2), bytes.get(3)) {
                        (Some(&a), Some(&b)) => u16::from_be_bytes([a & 0x3f, b]),
                        _ => 0,
                    };
                    let counter = match bytes.get(15..19) {
                        Some(&[a, b, c, d]) => u32::from_be_bytes([a, b, c, d]),
                        _ => 0,
                    };
                    let reason = protocol::RejectReason::from(error);
                    self.outbox.push(Queued::Ack(CommandAck {
                        sequence_count: sequence,
                        counter,
                        status: CommandStatus::Rejected(reason),
                    }));
                    return;
                }
            };
        match status {
            CommandStatus::Rejected(_) => self.rejected = self.rejected.saturating_add(1),
            _ => self.accepted = self.accepted.saturating_add(1),
        }
        self.outbox.push(Queued::Ack(CommandAck {
            sequence_count,
            counter,
            status,
        }));
        if let Some(ack) = then_completed {
            self.outbox.push(Queued::Ack(ack));
        }
    }

    /// What must hold before an authentic, fresh telecommand takes effect: the key records
    /// were read; its counter is covered by the persisted ceiling (after a reset it is refused);
    /// a telecommand under the pending key has stored that key as the one in use
    /// ([`crate::keys`]). While records are lost ([`crate::persistence`]) only `Rekey` and the
    /// first telecommand under the new key pass, and no counter is persisted before the latter.
    fn admit<B: Board>(
        &mut self,
        hw: &mut B,
        header: &TelecommandHeader,
        command: &Telecommand,
    ) -> Result<(), RejectReason> {
        // Until the key records and the counter's ceiling were read, the counter just checked
        // was checked against no floor: refused, not admitted (the memory is retried each poll).
        if !self.keys_restored || self.counters.is_none() {
            return Err(RejectReason::HardwareFault);
        }
        let under_pending = header.key_used == KeyUsed::Pending;
        if self.lost_records != 0 && !under_pending {
            // While the key in use is itself lost it may be a retired key: it cannot re-key,
            // unless no re-keying ever began (then it is the provisioned key, never retired).
            let active_lost = self.lost_records & (1 << ACTIVE_KEY_RECORD.0) != 0;
            return match command {
                Telecommand::Rekey(_) if !active_lost || self.never_rekeyed => Ok(()),
                _ => Err(RejectReason::RecordsLost),
            };
        }
        // Persisted before the command takes effect: after a reset it is refused.
        self.persist_counter(hw, header.counter)?;
        if under_pending {
            self.confirm_pending_key(hw)?;
        }
        Ok(())
    }

    /// Counts an unauthenticated frame; says so in an event at most once per
    /// [`UNAUTHENTICATED_EVENT_PERIOD`].
    pub(crate) fn drop_unauthenticated(&mut self, now: Instant) {
        self.unauthenticated = self.unauthenticated.saturating_add(1);
        if now >= self.next_unauthenticated_event {
            self.next_unauthenticated_event = now + UNAUTHENTICATED_EVENT_PERIOD;
            self.event(
                Severity::Warning,
                EventCode::UnauthenticatedFrames,
                &[EventValue::U32(self.unauthenticated)],
            );
        }
    }
}

/// The payload bytes of an authenticated telecommand packet (between its secondary header and
/// its tag); empty if the packet is shorter than its overhead.
fn telecommand_payload(packet: &[u8]) -> &[u8] {
    use protocol::packet::{CRC_LEN, TC_OVERHEAD};
    let start = TC_OVERHEAD - protocol::TAG_LEN - CRC_LEN;
    let end = packet.len().saturating_sub(protocol::TAG_LEN + CRC_LEN);
    packet.get(start..end).unwrap_or_default()
}

/// Whether a telecommand refused with `error` had a valid tag (it failed a later check: the
/// anti-replay counter or the payload). Anything else, including any error this version does
/// not know, is treated as unauthenticated.
fn passed_authentication(error: &protocol::Error) -> bool {
    use protocol::Error as E;
    matches!(
        error,
        E::ReplayedCounter { .. }
            | E::OldCounter { .. }
            | E::EmptyPayload
            | E::UnknownMessageType(_)
            | E::MalformedPayload(_)
            | E::TrailingPayloadBytes { .. }
    )
}
