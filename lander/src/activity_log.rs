//! Which activity is running, how the last one ended, and the duplicates of either (DESIGN
//! section 4: every telecommand is executed at most once).
//!
//! The ground sends an activity command (survey, capture, localisation, path) again, with a
//! new anti-replay counter, when its acknowledgement was lost. The copy authenticates as a new
//! command, so the lander recognises it by its payload: a copy of the running activity, or of
//! the one that ended less than [`LanderConfig::duplicate_window`](crate::LanderConfig) ago
//! with no other activity started since, is acknowledged as accepted again and not started a
//! second time.
//!
//! How an activity ended is kept as a [`protocol::ActivityReport`] that every housekeeping
//! sample repeats, and is also sent once as a [`protocol::CommandStatus::Completed`] (or
//! [`protocol::CommandStatus::Ended`] with the outcome, for one that did not complete)
//! acknowledgement for each accepted copy of its command.

use hal::{Duration, Instant};
use protocol::{ActivityKind, ActivityOutcome, ActivityReport, CommandAck, Telecommand};

/// Identity of one accepted telecommand copy, as its acknowledgement names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandId {
    /// Sequence count of the telecommand packet.
    pub sequence_count: u16,
    /// Its anti-replay counter.
    pub counter: u32,
}

/// An activity command: what it starts, and the digest of its payload that copies share.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActivityCommand {
    /// Kind of activity it starts.
    pub kind: ActivityKind,
    /// Plan or path id (0 for a capture or localisation).
    pub id: u16,
    /// CRC-32 of the command's payload bytes: equal for copies, different for a new command.
    pub digest: u32,
}

impl ActivityCommand {
    /// The activity `command` would start, with `payload` its encoded bytes; `None` for a
    /// command that starts no activity.
    pub fn of(command: &Telecommand, payload: &[u8]) -> Option<Self> {
        let (kind, id) = match command {
            Telecommand::SurveyPlan(plan) => (ActivityKind::Survey, plan.plan_id),
            Telecommand::CaptureAt(_) => (ActivityKind::Capture, 0),
            Telecommand::LocaliseRover { .. } => (ActivityKind::Localise, 0),
            Telecommand::ExecutePath { path_id } => (ActivityKind::Path, *path_id),
            _ => return None,
        };
        Some(Self {
            kind,
            id,
            digest: PAYLOAD_CRC.checksum(payload),
        })
    }
}

/// CRC of command payloads for duplicate detection.
const PAYLOAD_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What the log says about an incoming activity command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Duplicate {
    /// Not a copy: validate and execute it.
    No,
    /// A copy of the running activity: acknowledge it as accepted; its completion will be
    /// reported under this copy's counter too.
    OfRunning,
    /// A copy of the activity that just ended: acknowledge it as accepted, then as completed.
    OfEnded,
}

#[derive(Debug, Clone, Copy)]
struct Ticket {
    command: ActivityCommand,
    first: CommandId,
    latest: CommandId,
}

/// The running activity's command, the last ended one, and its report.
#[derive(Debug, Default)]
pub struct ActivityLog {
    running: Option<Ticket>,
    ended: Option<(Ticket, Instant)>,
    report: Option<ActivityReport>,
    ended_count: u32,
}

impl ActivityLog {
    /// Nothing run yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// How the last activity ended (`None` before the first ended).
    pub fn report(&self) -> Option<ActivityReport> {
        self.report
    }

    /// Whether `command` (accepted as `id` at `now`) copies the running or the just-ended
    /// activity; records the copy's id when it does.
    pub fn check(
        &mut self,
        command: &ActivityCommand,
        id: CommandId,
        now: Instant,
        window: Duration,
    ) -> Duplicate {
        if let Some(t) = self.running.as_mut()
            && t.command == *command
        {
            t.latest = id;
            return Duplicate::OfRunning;
        }
        if let Some((t, ended_at)) = self.ended.as_mut()
            && t.command == *command
            && now.saturating_since(*ended_at) <= window
        {
            t.latest = id;
            if let Some(report) = self.report.as_mut() {
                report.counter = id.counter;
            }
            return Duplicate::OfEnded;
        }
        Duplicate::No
    }

    /// A command that changes what an activity would do (a path chunk, a calibration, limits)
    /// was accepted: a later copy of the ended activity's command is a new command again, run
    /// on the new state. (The running activity keeps its copies.)
    pub fn forget_ended(&mut self) {
        self.ended = None;
    }

    /// `command`, accepted as `id`, started its activity.
    pub fn begin(&mut self, command: ActivityCommand, id: CommandId) {
        self.running = Some(Ticket {
            command,
            first: id,
            latest: id,
        });
        // A new activity: a late copy of the previous one is a new command again.
        self.ended = None;
    }

    /// The running activity ended at `now` with `outcome`. Calls `ack` with the completion
    /// acknowledgement of each accepted copy of its command (one or two). Does nothing when no
    /// activity command is running.
    pub fn end(&mut self, outcome: ActivityOutcome, now: Instant, mut ack: impl FnMut(CommandAck)) {
        let Some(ticket) = self.running.take() else {
            return;
        };
        self.ended_count = self.ended_count.saturating_add(1);
        self.report = Some(ActivityReport {
            kind: ticket.command.kind,
            id: ticket.command.id,
            counter: ticket.latest.counter,
            outcome,
            sequence: self.ended_count,
        });
        ack(completed(ticket.first, outcome));
        if ticket.latest != ticket.first {
            ack(completed(ticket.latest, outcome));
        }
        self.ended = Some((ticket, now));
    }
}

/// The end acknowledgement of one command copy: [`protocol::CommandStatus::Completed`] for an
/// activity that completed, [`protocol::CommandStatus::Ended`] with the outcome otherwise.
pub fn completed(id: CommandId, outcome: ActivityOutcome) -> CommandAck {
    let status = match outcome {
        ActivityOutcome::Completed => protocol::CommandStatus::Completed,
        other => protocol::CommandStatus::Ended(other),
    };
    CommandAck {
        sequence_count: id.sequence_count,
        counter: id.counter,
        status,
    }
}
