//! The tokio shell around [`GroundStation`]: connects to the link, moves bytes both ways, ticks
//! the station's timers, serves requests from a [`DaemonHandle`] and broadcasts the station's
//! notices. A dropped link is reconnected; a failing archive stops the daemon (nothing more
//! could be acknowledged safely).

use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use protocol::{AuthKey, CommandStatus as AckStatus, Telecommand};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::{broadcast, mpsc, oneshot};

use super::feed::{Feed, ImageArchived, LinkReport, PlanUplinked, StationEvent};
use super::link_stats::{LinkStats, StationError, error_chain};
use super::station::{GroundStation, StationNotice};
use super::uplink::CommandTicket;

/// Period of the station's timer tick.
const TICK: Duration = Duration::from_millis(20);
/// Wait between attempts to (re)connect the link.
const RECONNECT_DELAY: Duration = Duration::from_millis(200);
/// Notices buffered for slow subscribers.
const NOTICE_CAPACITY: usize = 1 << 16;
/// Bytes read from the link at a time.
const READ_BUFFER: usize = 64 * 1024;
/// Period of the link report on the feed.
const LINK_REPORT_PERIOD: Duration = Duration::from_millis(500);

/// Where the link is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkSpec {
    /// `tcp://HOST:PORT`: the daemon connects to a TCP server (the radio's modem, or the
    /// simulated lander's link relay).
    Tcp(String),
    /// `serial:/dev/PATH` or `serial:/dev/PATH?baud=N`: a serial line opened through
    /// tokio-serial in raw mode, 8 data bits, no parity, one stop bit, no flow control, at `baud`
    /// ([`DEFAULT_BAUD`] when not given).
    Serial {
        /// The device.
        path: PathBuf,
        /// Bits per second.
        baud: u32,
    },
}

impl std::fmt::Display for LinkSpec {
    /// The link as written on the command line (`tcp://HOST:PORT`, `serial:PATH?baud=N`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkSpec::Tcp(addr) => write!(f, "tcp://{addr}"),
            LinkSpec::Serial { path, baud } => write!(f, "serial:{}?baud={baud}", path.display()),
        }
    }
}

/// Baud rate of a serial link that does not name one.
pub const DEFAULT_BAUD: u32 = 115_200;

impl FromStr for LinkSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(addr) = s.strip_prefix("tcp://") {
            if addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
            {
                return Ok(LinkSpec::Tcp(addr.to_string()));
            }
            return Err(format!("link {s:?}: expected tcp://HOST:PORT"));
        }
        if let Some(rest) = s.strip_prefix("serial:").filter(|p| !p.is_empty()) {
            let (path, baud) = match rest.split_once('?') {
                None => (rest, DEFAULT_BAUD),
                Some((path, query)) => {
                    let baud = query
                        .strip_prefix("baud=")
                        .and_then(|b| b.parse::<u32>().ok())
                        .filter(|&b| b > 0)
                        .ok_or_else(|| {
                            format!("link {s:?}: expected serial:/dev/PATH?baud=N, N > 0")
                        })?;
                    (path, baud)
                }
            };
            if path.is_empty() {
                return Err(format!("link {s:?}: the serial device path is empty"));
            }
            return Ok(LinkSpec::Serial {
                path: PathBuf::from(path),
                baud,
            });
        }
        Err(format!(
            "link {s:?}: expected tcp://HOST:PORT or serial:/dev/PATH[?baud=N]"
        ))
    }
}

/// Why the daemon stopped or a request failed.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The station failed (the archive, typically).
    #[error(transparent)]
    Station(#[from] StationError),
    /// The daemon is no longer running.
    #[error("the daemon has stopped")]
    Stopped,
    /// The telecommand key file is unusable.
    #[error(transparent)]
    Key(#[from] super::KeyFileError),
    /// The archive could not be opened.
    #[error(transparent)]
    Archive(#[from] crate::archive::ArchiveError),
    /// A setting is out of range.
    #[error("{0}")]
    Config(String),
    /// The link could not be opened.
    #[error("link {link}")]
    Link {
        /// The link.
        link: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

enum Request {
    Send(
        Box<Telecommand>,
        oneshot::Sender<Result<CommandTicket, StationError>>,
    ),
    Rekey(
        u16,
        AuthKey,
        oneshot::Sender<Result<CommandTicket, StationError>>,
    ),
    Snapshot(oneshot::Sender<Snapshot>),
    OperatorAction(
        Box<OperatorAction>,
        oneshot::Sender<Result<(), StationError>>,
    ),
    Shutdown,
}

/// Something an operator did (issue 17), for the archive: what, and its details.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorAction {
    /// What was done ("plan", "approve", "refused", ...).
    pub action: String,
    /// Its details (the goal, the plan id, the reason a request was refused).
    pub details: serde_json::Value,
}

/// The station's counters at one moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    /// Link counters.
    pub stats: LinkStats,
    /// Images still arriving.
    pub transfers_in_progress: usize,
    /// Telecommands waiting for an answer.
    pub commands_pending: usize,
    /// Images in the archive, complete (acknowledged or not).
    pub images_complete: usize,
    /// Images in the archive whose acknowledgement the lander accepted.
    pub images_acknowledged: usize,
}

/// What the mission uses to talk to a running daemon. Cheap to clone.
#[derive(Clone)]
pub struct DaemonHandle {
    requests: mpsc::Sender<Request>,
    notices: broadcast::Sender<StationNotice>,
    feed: Feed,
}

impl DaemonHandle {
    /// Notices from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<StationNotice> {
        self.notices.subscribe()
    }

    /// The daemon's live feed (issue 17): typed events and the snapshot of the mission so far.
    pub fn feed(&self) -> &Feed {
        &self.feed
    }

    /// Puts a path the ground uplinked on the feed (the station does not know paths; the
    /// mission that plans them tells it).
    pub fn announce_plan(&self, plan: PlanUplinked) {
        self.feed.publish(StationEvent::PlanUplinked(plan));
    }

    /// Submits a telecommand; returns its ticket.
    pub async fn send(&self, telecommand: Telecommand) -> Result<CommandTicket, DaemonError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(Request::Send(Box::new(telecommand), tx))
            .await
            .map_err(|_| DaemonError::Stopped)?;
        Ok(rx.await.map_err(|_| DaemonError::Stopped)??)
    }

    /// Sends a telecommand and waits for the lander's first answer (`Accepted` or `Rejected`);
    /// `None` if every attempt went unanswered.
    pub async fn command(
        &self,
        telecommand: Telecommand,
    ) -> Result<Option<AckStatus>, DaemonError> {
        let mut notices = self.subscribe();
        let ticket = self.send(telecommand).await?;
        wait_for_answer(&mut notices, ticket, false).await
    }

    /// Sends a long-running telecommand (survey, path) and waits until the lander reports it
    /// `Completed`; returns the first non-`Accepted` answer, or `None` if unanswered.
    pub async fn run_to_completion(
        &self,
        telecommand: Telecommand,
    ) -> Result<Option<AckStatus>, DaemonError> {
        let mut notices = self.subscribe();
        let ticket = self.send(telecommand).await?;
        wait_for_answer(&mut notices, ticket, true).await
    }

    /// Re-keys the lander to key `key_id` ([`GroundStation::rekey`]) and waits for its first
    /// answer; once accepted, the daemon signs with `key` (the caller keeps it in its key
    /// file for the next start).
    pub async fn rekey(&self, key_id: u16, key: AuthKey) -> Result<Option<AckStatus>, DaemonError> {
        let mut notices = self.subscribe();
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(Request::Rekey(key_id, key, tx))
            .await
            .map_err(|_| DaemonError::Stopped)?;
        let ticket = rx.await.map_err(|_| DaemonError::Stopped)??;
        wait_for_answer(&mut notices, ticket, false).await
    }

    /// The station's counters now.
    pub async fn snapshot(&self) -> Result<Snapshot, DaemonError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(Request::Snapshot(tx))
            .await
            .map_err(|_| DaemonError::Stopped)?;
        rx.await.map_err(|_| DaemonError::Stopped)
    }

    /// Writes an operator's action into the archive's events (code `OperatorAction`, source
    /// ground) with the wall-clock time (Unix seconds) and the ground's estimate of mission time.
    pub async fn record_operator_action(&self, action: OperatorAction) -> Result<(), DaemonError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(Request::OperatorAction(Box::new(action), tx))
            .await
            .map_err(|_| DaemonError::Stopped)?;
        Ok(rx.await.map_err(|_| DaemonError::Stopped)??)
    }

    /// Asks the daemon to stop after writing what it has queued.
    pub async fn shutdown(&self) {
        let _ = self.requests.send(Request::Shutdown).await;
    }
}

async fn wait_for_answer(
    notices: &mut broadcast::Receiver<StationNotice>,
    ticket: CommandTicket,
    to_completion: bool,
) -> Result<Option<AckStatus>, DaemonError> {
    loop {
        match notices.recv().await {
            Ok(StationNotice::CommandAnswered {
                ticket: t, status, ..
            }) if t == ticket => {
                if to_completion && status == AckStatus::Accepted {
                    continue;
                }
                return Ok(Some(status));
            }
            Ok(StationNotice::CommandTimedOut { ticket: t, .. }) if t == ticket => {
                return Ok(None);
            }
            Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
            Err(broadcast::error::RecvError::Closed) => return Err(DaemonError::Stopped),
        }
    }
}

type LinkHalves = (
    Box<dyn AsyncRead + Unpin + Send>,
    Box<dyn AsyncWrite + Unpin + Send>,
);

async fn open_link(link: &LinkSpec) -> Result<LinkHalves, DaemonError> {
    let err = |source| DaemonError::Link {
        link: link.to_string(),
        source,
    };
    match link {
        LinkSpec::Tcp(addr) => {
            let stream = tokio::net::TcpStream::connect(addr).await.map_err(err)?;
            stream.set_nodelay(true).map_err(err)?;
            let (r, w) = stream.into_split();
            Ok((Box::new(r), Box::new(w)))
        }
        LinkSpec::Serial { path, baud } => {
            let port = tokio_serial::SerialPortBuilderExt::open_native_async(tokio_serial::new(
                path.to_string_lossy(),
                *baud,
            ))
            .map_err(|e| err(std::io::Error::from(e)))?;
            let (r, w) = tokio::io::split(port);
            Ok((Box::new(r), Box::new(w)))
        }
    }
}

/// Starts the daemon on the current tokio runtime: the station on `link`. Returns the handle and
/// the task, which ends with the final link counters after [`DaemonHandle::shutdown`].
pub fn spawn(
    link: LinkSpec,
    station: GroundStation,
    started: Instant,
) -> (
    DaemonHandle,
    tokio::task::JoinHandle<Result<LinkStats, DaemonError>>,
) {
    let (req_tx, req_rx) = mpsc::channel(256);
    let (notice_tx, _) = broadcast::channel(NOTICE_CAPACITY);
    let feed = Feed::new();
    let handle = DaemonHandle {
        requests: req_tx,
        notices: notice_tx.clone(),
        feed: feed.clone(),
    };
    let channels = Channels {
        requests: req_rx,
        notices: notice_tx,
        feed,
    };
    let task = tokio::spawn(run(link, station, started, channels));
    (handle, task)
}

/// What the daemon task talks through.
struct Channels {
    requests: mpsc::Receiver<Request>,
    notices: broadcast::Sender<StationNotice>,
    feed: Feed,
}

async fn run(
    link: LinkSpec,
    mut station: GroundStation,
    started: Instant,
    channels: Channels,
) -> Result<LinkStats, DaemonError> {
    let Channels {
        mut requests,
        notices,
        feed,
    } = channels;
    let mut buf = vec![0u8; READ_BUFFER];
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut link_report = tokio::time::interval(LINK_REPORT_PERIOD);
    link_report.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        let (mut reader, mut writer) = loop {
            match open_link(&link).await {
                Ok(halves) => break halves,
                Err(error) => {
                    tracing::debug!(error = %error_chain(&error), "link not up; retrying");
                    tokio::select! {
                        _ = tokio::time::sleep(RECONNECT_DELAY) => {}
                        req = requests.recv() => match req {
                            None | Some(Request::Shutdown) => return Ok(station.stats()),
                            Some(other) => serve_request(&mut station, other, started, &feed)?,
                        },
                    }
                }
            }
        };
        tracing::info!(%link, "link up");
        feed.publish(link_event(&station, started, true));
        let mut shutdown = false;
        loop {
            let mut link_down = false;
            tokio::select! {
                read = reader.read(&mut buf) => match read {
                    Ok(0) | Err(_) => link_down = true,
                    Ok(n) => station.receive(&buf[..n], started.elapsed())?,
                },
                req = requests.recv() => match req {
                    None | Some(Request::Shutdown) => shutdown = true,
                    Some(other) => serve_request(&mut station, other, started, &feed)?,
                },
                _ = tick.tick() => station.tick(started.elapsed())?,
                _ = link_report.tick() => feed.publish(link_event(&station, started, true)),
            }
            let out = station.take_outgoing();
            if !out.is_empty() && writer.write_all(&out).await.is_err() {
                link_down = true;
            }
            while let Some(notice) = station.next_notice() {
                feed.publish(feed_event(&station, &notice));
                let _ = notices.send(notice);
            }
            if shutdown {
                let _ = writer.flush().await;
                tracing::info!(stats = %station.stats(), "daemon stopped");
                return Ok(station.stats());
            }
            if link_down {
                tracing::warn!("link down; reconnecting");
                feed.publish(link_event(&station, started, false));
                break;
            }
        }
    }
}

/// The link's report now.
fn link_event(station: &GroundStation, started: Instant, up: bool) -> StationEvent {
    StationEvent::Link(LinkReport {
        up,
        wall_s: started.elapsed().as_secs_f64(),
        stats: station.stats(),
        transfers_in_progress: station.transfers_in_progress(),
        commands_pending: station.commands_pending(),
    })
}

/// A notice as the feed carries it (an archived image with its place in the survey).
fn feed_event(station: &GroundStation, notice: &StationNotice) -> StationEvent {
    match notice {
        StationNotice::CommandAnswered {
            ticket,
            counter,
            kind,
            status,
        } => StationEvent::CommandAnswered {
            ticket: ticket.0,
            counter: *counter,
            kind,
            status: *status,
        },
        StationNotice::CommandTimedOut {
            ticket,
            counter,
            kind,
        } => StationEvent::CommandTimedOut {
            ticket: ticket.0,
            counter: *counter,
            kind,
        },
        StationNotice::ImageComplete { image_id, pair_id } => {
            // Best effort: the image is archived; a manifest the feed cannot read back (a busy
            // or failing disk) costs the console its ring and segment, never the daemon.
            let record = station.archive().image(*image_id).unwrap_or_else(|error| {
                tracing::warn!(
                    image_id,
                    error = %error_chain(&error),
                    "the live feed could not read an archived image's manifest"
                );
                None
            });
            let m = record.as_ref().map(|r| &r.manifest);
            StationEvent::ImageArchived(ImageArchived {
                image_id: *image_id,
                pair_id: *pair_id,
                camera: m.map_or_else(String::new, |m| m.camera.clone()),
                ring: m.and_then(|m| m.ring),
                segment: m.and_then(|m| m.segment),
                width: m.map_or(0, |m| m.width),
                height: m.map_or(0, |m| m.height),
            })
        }
        StationNotice::PoseFix(t, fix) => StationEvent::RoverFix {
            time_s: t.as_secs_f64(),
            fix: *fix,
        },
        StationNotice::PathProgress(t, progress) => StationEvent::PathProgress {
            time_s: t.as_secs_f64(),
            progress: *progress,
        },
        StationNotice::Event(t, event) => StationEvent::LanderEvent {
            time_s: t.as_secs_f64(),
            event: event.clone(),
        },
        StationNotice::Housekeeping(t, housekeeping) => StationEvent::Housekeeping {
            time_s: t.as_secs_f64(),
            housekeeping: *housekeeping,
        },
    }
}

fn serve_request(
    station: &mut GroundStation,
    request: Request,
    started: Instant,
    feed: &Feed,
) -> Result<(), DaemonError> {
    match request {
        Request::Send(tc, reply) => {
            let kind = tc.name();
            let result = station.send(*tc, started.elapsed());
            if let Ok(ticket) = &result {
                feed.publish(StationEvent::CommandSent {
                    ticket: ticket.0,
                    kind,
                    wall_s: started.elapsed().as_secs_f64(),
                });
            }
            let _ = reply.send(result);
        }
        Request::Rekey(key_id, key, reply) => {
            let result = station.rekey(key_id, key, started.elapsed());
            let _ = reply.send(result);
        }
        Request::Snapshot(reply) => {
            // Best effort: a snapshot with no image counts beats a daemon stopped by a busy disk.
            let images = station.archive().images().unwrap_or_else(|error| {
                tracing::warn!(
                    error = %error_chain(&error),
                    "snapshot without image counts: the archive's image table could not be read"
                );
                Vec::new()
            });
            let complete = |i: &&crate::archive::ImageRecord| {
                !matches!(i.state, crate::archive::ImageState::Receiving { .. })
            };
            let _ = reply.send(Snapshot {
                stats: station.stats(),
                transfers_in_progress: station.transfers_in_progress(),
                commands_pending: station.commands_pending(),
                images_complete: images.iter().filter(complete).count(),
                images_acknowledged: images
                    .iter()
                    .filter(|i| i.state == crate::archive::ImageState::Acknowledged)
                    .count(),
            });
        }
        Request::OperatorAction(action, reply) => {
            let unix_s = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            let mission_s = station.mission_time(started.elapsed()).as_secs_f64();
            let body = serde_json::json!({
                "action": action.action,
                "unix_time_s": unix_s,
                "details": action.details,
            });
            let result = station.archive().record_event(
                None,
                Some(mission_s),
                "Info",
                "OperatorAction",
                &body,
            );
            let _ = reply.send(result.map_err(StationError::from));
        }
        Request::Shutdown => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests;
