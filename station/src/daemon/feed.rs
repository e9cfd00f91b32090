//! The station's live feed (issue 17, DESIGN section 6): every thing the station learns, as a
//! typed [`StationEvent`] on a tokio broadcast channel the daemon owns, beside a bounded
//! [`FeedSnapshot`] of the mission so far that the same lock keeps in step with the channel.
//!
//! A subscriber (the operator's console, the demo) takes the snapshot and a receiver at once
//! ([`Feed::subscribe`]), so it sees every event after the snapshot exactly once. Publishing
//! never waits: a subscriber that falls more than [`FEED_CAPACITY`] events behind is told it
//! lagged and takes a new snapshot, so a slow browser cannot slow the daemon.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use protocol::{CommandStatus, Event, Housekeeping, PathProgress, PoseFix};
use tokio::sync::broadcast;

use super::link_stats::LinkStats;

/// Events buffered for each subscriber before it lags.
pub const FEED_CAPACITY: usize = 4096;
/// Rover fixes kept in the snapshot (the oldest go first): hours of a 1 Hz fix.
pub const FIXES_KEPT: usize = 20_000;
/// Lander events kept in the snapshot.
pub const EVENTS_KEPT: usize = 2_000;
/// Commands kept in the snapshot's history.
pub const COMMANDS_KEPT: usize = 2_000;
/// Images kept in the snapshot's list of archived images.
pub const IMAGES_KEPT: usize = 2_000;
/// Plans kept in the snapshot.
pub const PLANS_KEPT: usize = 100;

/// The link's state at one moment.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LinkReport {
    /// Whether the daemon has the link open.
    pub up: bool,
    /// Seconds since the daemon started (wall clock), for rates.
    pub wall_s: f64,
    /// The counters.
    pub stats: LinkStats,
    /// Images still arriving.
    pub transfers_in_progress: usize,
    /// Telecommands waiting for an answer.
    pub commands_pending: usize,
}

/// An image archived whole, with where in the survey it was taken.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ImageArchived {
    /// The image id.
    pub image_id: u32,
    /// Its stereo pair.
    pub pair_id: u32,
    /// "left" or "right".
    pub camera: String,
    /// Survey ring (`None` outside a survey).
    pub ring: Option<u32>,
    /// Survey segment (`None` outside a survey).
    pub segment: Option<u32>,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// A path the ground uplinked, in the site frame S.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlanUplinked {
    /// The path id the lander executes it under.
    pub path_id: u16,
    /// The poses (x m, y m, heading rad) in S.
    pub poses: Vec<[f64; 3]>,
    /// The planner's cost.
    pub cost: f64,
    /// Length, metres.
    pub length_m: f64,
}

/// One thing the station learnt or did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "type")]
#[non_exhaustive]
pub enum StationEvent {
    /// The link's counters (periodically, and when the link goes up or down).
    Link(LinkReport),
    /// Lander housekeeping: mode, tether, memory, the last activity's outcome.
    Housekeeping {
        /// Mission time of the sample, seconds.
        time_s: f64,
        /// The sample.
        housekeeping: Housekeeping,
    },
    /// A lander event.
    LanderEvent {
        /// Mission time, seconds.
        time_s: f64,
        /// The event.
        event: Event,
    },
    /// A telecommand submitted through the daemon's handle went out.
    CommandSent {
        /// Its ticket.
        ticket: u64,
        /// The message name.
        kind: &'static str,
        /// Seconds since the daemon started.
        wall_s: f64,
    },
    /// The lander answered a telecommand.
    CommandAnswered {
        /// Its ticket.
        ticket: u64,
        /// The anti-replay counter of the copy answered.
        counter: u32,
        /// The message name.
        kind: &'static str,
        /// Accepted, Completed, or Rejected with its reason.
        status: CommandStatus,
    },
    /// A telecommand went unanswered after every attempt.
    CommandTimedOut {
        /// Its ticket.
        ticket: u64,
        /// The anti-replay counter of the last copy.
        counter: u32,
        /// The message name.
        kind: &'static str,
    },
    /// An image arrived whole and is in the archive (survey progress).
    ImageArchived(ImageArchived),
    /// A rover pose fix with its covariance.
    RoverFix {
        /// Mission time, seconds.
        time_s: f64,
        /// The fix.
        fix: PoseFix,
    },
    /// Progress along the path being driven.
    PathProgress {
        /// Mission time, seconds.
        time_s: f64,
        /// The progress.
        progress: PathProgress,
    },
    /// The ground uplinked a path.
    PlanUplinked(PlanUplinked),
}

/// A command in the snapshot's history: what was sent and every answer since.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CommandRecord {
    /// Its ticket.
    pub ticket: u64,
    /// The message name.
    pub kind: String,
    /// Seconds since the daemon started when it was sent.
    pub sent_wall_s: f64,
    /// The answers in order (Accepted, then Completed; or Rejected).
    pub answers: Vec<CommandStatus>,
    /// Whether every attempt went unanswered.
    pub timed_out: bool,
}

/// The mission so far, bounded: what a subscriber starts from.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FeedSnapshot {
    /// Events published before this snapshot (the sequence number of the last one).
    pub sequence: u64,
    /// The link's last report.
    pub link: Option<LinkReport>,
    /// The last housekeeping (mission time s, sample).
    pub housekeeping: Option<(f64, Housekeeping)>,
    /// The latest lander events, oldest first (mission time s, event).
    pub events: VecDeque<(f64, Event)>,
    /// The latest commands sent through the handle, oldest first.
    pub commands: VecDeque<CommandRecord>,
    /// The images archived, oldest first.
    pub images: VecDeque<ImageArchived>,
    /// The rover's latest fixes, oldest first (mission time s, fix).
    pub fixes: VecDeque<(f64, PoseFix)>,
    /// The last path progress (mission time s, progress).
    pub progress: Option<(f64, PathProgress)>,
    /// The plans uplinked, oldest first.
    pub plans: VecDeque<PlanUplinked>,
}

fn push_bounded<T>(queue: &mut VecDeque<T>, item: T, kept: usize) {
    if queue.len() >= kept {
        queue.pop_front();
    }
    queue.push_back(item);
}

impl FeedSnapshot {
    /// Folds one event into the snapshot.
    pub fn apply(&mut self, event: &StationEvent) {
        self.sequence += 1;
        match event {
            StationEvent::Link(report) => self.link = Some(*report),
            StationEvent::Housekeeping {
                time_s,
                housekeeping,
            } => self.housekeeping = Some((*time_s, *housekeeping)),
            StationEvent::LanderEvent { time_s, event } => {
                push_bounded(&mut self.events, (*time_s, event.clone()), EVENTS_KEPT);
            }
            StationEvent::CommandSent {
                ticket,
                kind,
                wall_s,
            } => push_bounded(
                &mut self.commands,
                CommandRecord {
                    ticket: *ticket,
                    kind: (*kind).to_string(),
                    sent_wall_s: *wall_s,
                    answers: Vec::new(),
                    timed_out: false,
                },
                COMMANDS_KEPT,
            ),
            StationEvent::CommandAnswered { ticket, status, .. } => {
                if let Some(c) = self.command_mut(*ticket) {
                    c.answers.push(*status);
                }
            }
            StationEvent::CommandTimedOut { ticket, .. } => {
                if let Some(c) = self.command_mut(*ticket) {
                    c.timed_out = true;
                }
            }
            StationEvent::ImageArchived(image) => {
                push_bounded(&mut self.images, image.clone(), IMAGES_KEPT);
            }
            StationEvent::RoverFix { time_s, fix } => {
                push_bounded(&mut self.fixes, (*time_s, *fix), FIXES_KEPT);
            }
            StationEvent::PathProgress { time_s, progress } => {
                self.progress = Some((*time_s, *progress));
            }
            StationEvent::PlanUplinked(plan) => {
                push_bounded(&mut self.plans, plan.clone(), PLANS_KEPT);
            }
        }
    }

    fn command_mut(&mut self, ticket: u64) -> Option<&mut CommandRecord> {
        // Answers come for recent commands: search from the newest.
        self.commands.iter_mut().rev().find(|c| c.ticket == ticket)
    }
}

/// An event with its sequence number (1 for the first event the feed published).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Sequenced {
    /// Its place in the feed.
    pub sequence: u64,
    /// The event.
    pub event: StationEvent,
}

/// The feed: the broadcast channel and the snapshot behind one lock. Cheap to clone.
#[derive(Clone, Debug)]
pub struct Feed {
    snapshot: Arc<Mutex<FeedSnapshot>>,
    events: broadcast::Sender<Sequenced>,
}

impl Default for Feed {
    fn default() -> Self {
        Self::new()
    }
}

impl Feed {
    /// An empty feed.
    pub fn new() -> Self {
        Self {
            snapshot: Arc::new(Mutex::new(FeedSnapshot::default())),
            events: broadcast::channel(FEED_CAPACITY).0,
        }
    }

    fn lock(&self) -> MutexGuard<'_, FeedSnapshot> {
        // A panic elsewhere while holding the lock leaves a snapshot that is still consistent
        // (each `apply` arm is one assignment or push).
        self.snapshot.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Publishes `event` to every subscriber and folds it into the snapshot. Never waits.
    pub fn publish(&self, event: StationEvent) {
        let mut snapshot = self.lock();
        snapshot.apply(&event);
        let sequence = snapshot.sequence;
        // No subscriber is not an error: the snapshot still has it.
        let _ = self.events.send(Sequenced { sequence, event });
    }

    /// The snapshot now and a receiver of every event after it.
    pub fn subscribe(&self) -> (FeedSnapshot, broadcast::Receiver<Sequenced>) {
        let snapshot = self.lock();
        let receiver = self.events.subscribe();
        (snapshot.clone(), receiver)
    }

    /// The snapshot now.
    pub fn snapshot(&self) -> FeedSnapshot {
        self.lock().clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(ticket: u64) -> StationEvent {
        StationEvent::CommandSent {
            ticket,
            kind: "Ping",
            wall_s: 0.0,
        }
    }

    #[test]
    fn a_subscriber_sees_every_event_after_its_snapshot_once() {
        let feed = Feed::new();
        feed.publish(sent(1));
        let (snapshot, mut rx) = feed.subscribe();
        feed.publish(sent(2));
        feed.publish(StationEvent::CommandAnswered {
            ticket: 2,
            counter: 7,
            kind: "Ping",
            status: CommandStatus::Accepted,
        });
        assert_eq!(snapshot.sequence, 1);
        assert_eq!(snapshot.commands.len(), 1);
        let a = rx.try_recv().unwrap();
        let b = rx.try_recv().unwrap();
        assert_eq!((a.sequence, b.sequence), (2, 3));
        assert!(rx.try_recv().is_err());
        let now = feed.snapshot();
        assert_eq!(now.commands[1].answers, vec![CommandStatus::Accepted]);
    }

    #[test]
    fn a_slow_subscriber_lags_without_blocking_and_resyncs_from_the_snapshot() {
        let feed = Feed::new();
        let (_, mut rx) = feed.subscribe();
        let n = FEED_CAPACITY as u64 + 10;
        for t in 0..n {
            feed.publish(sent(t));
        }
        match rx.try_recv() {
            Err(broadcast::error::TryRecvError::Lagged(missed)) => assert_eq!(missed, 10),
            other => panic!("expected a lag, got {other:?}"),
        }
        let (snapshot, mut rx) = feed.subscribe();
        assert_eq!(snapshot.sequence, n);
        assert_eq!(snapshot.commands.len(), (n as usize).min(COMMANDS_KEPT));
        assert!(rx.try_recv().is_err());
    }

    #[test]
    fn the_snapshot_keeps_at_most_the_stated_number_of_fixes() {
        let mut snapshot = FeedSnapshot::default();
        let fix = PoseFix {
            pose: protocol::PlanarPose {
                x: 1.0,
                y: 2.0,
                heading: 0.0,
            },
            z_m: 0.0,
            pitch: 0.0,
            roll: 0.0,
            covariance: [0.0; 6],
            leds_used: 0,
            residual_m: 0.0,
        };
        for k in 0..FIXES_KEPT + 5 {
            snapshot.apply(&StationEvent::RoverFix {
                time_s: k as f64,
                fix,
            });
        }
        assert_eq!(snapshot.fixes.len(), FIXES_KEPT);
        assert_eq!(snapshot.fixes.front().map(|f| f.0), Some(5.0));
    }
}
