//! A daemon on its own tokio runtime, driven from plain threads: what the mission orchestration,
//! the demo and the hardware-in-the-loop tests use, and the foreground daemon of `ground serve`
//! ([`serve_until_interrupted`]), so that tokio stays inside this crate.

use std::path::Path;
use std::time::{Duration, Instant};

use protocol::{CommandStatus as AckStatus, Telecommand};
use tokio::sync::broadcast;

use super::link_stats::LinkStats;
use super::serve::{DaemonError, DaemonHandle, LinkSpec, Snapshot, spawn};
use super::station::{GroundStation, StationConfig, StationNotice};
use super::uplink::CommandTicket;
use crate::archive::Archive;

/// A tokio runtime with `workers` threads and every driver enabled.
fn runtime(workers: usize) -> Result<tokio::runtime::Runtime, DaemonError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .enable_all()
        .build()
        .map_err(|source| DaemonError::Link {
            link: "tokio runtime".into(),
            source,
        })
}

/// Runs the daemon on `link` in the foreground until Ctrl-C (`ground serve`) and returns the link
/// counters.
pub fn serve_until_interrupted(
    link: LinkSpec,
    archive: Archive,
    key: protocol::AuthKey,
    config: StationConfig,
) -> Result<LinkStats, DaemonError> {
    serve_until_interrupted_with(link, archive, key, config, |_, _| Ok(()))
}

/// [`serve_until_interrupted`], calling `attach` with the runtime and the daemon's handle once
/// the daemon runs (`ground serve --console` serves the operator's console there); what
/// `attach` returns is kept until the daemon stops, and an error from it stops the daemon.
pub fn serve_until_interrupted_with<T>(
    link: LinkSpec,
    archive: Archive,
    key: protocol::AuthKey,
    config: StationConfig,
    attach: impl FnOnce(&tokio::runtime::Handle, &DaemonHandle) -> Result<T, DaemonError>,
) -> Result<LinkStats, DaemonError> {
    let runtime = runtime(2)?;
    let started = Instant::now();
    let station = GroundStation::new(archive, key, config, started.elapsed())?;
    let (handle, task) = {
        let _guard = runtime.enter();
        spawn(link, station, started)
    };
    let attached = match attach(runtime.handle(), &handle) {
        Ok(attached) => attached,
        Err(e) => {
            runtime.block_on(handle.shutdown());
            return Err(e);
        }
    };
    let stats = runtime.block_on(async move {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {
                tracing::info!("Ctrl-C: stopping");
                handle.shutdown().await;
            }
            _ = std::future::pending::<()>() => {}
        }
        task.await.map_err(|_| DaemonError::Stopped)?
    });
    drop(attached);
    stats
}

/// A running daemon.
pub struct RunningDaemon {
    runtime: tokio::runtime::Runtime,
    handle: DaemonHandle,
    task: Option<tokio::task::JoinHandle<Result<LinkStats, DaemonError>>>,
    notices: broadcast::Receiver<StationNotice>,
}

impl RunningDaemon {
    /// Opens the archive in `archive_dir` (resuming it) and starts the daemon on `link`.
    pub fn start(
        link: LinkSpec,
        archive_dir: &Path,
        key: protocol::AuthKey,
        config: StationConfig,
    ) -> Result<Self, DaemonError> {
        let runtime = runtime(1)?;
        let archive = Archive::open(archive_dir)?;
        let started = Instant::now();
        let station = GroundStation::new(archive, key, config, started.elapsed())?;
        let (handle, task, notices) = {
            let _guard = runtime.enter();
            let (handle, task) = spawn(link, station, started);
            let notices = handle.subscribe();
            (handle, task, notices)
        };
        Ok(Self {
            runtime,
            handle,
            task: Some(task),
            notices,
        })
    }

    /// Submits a telecommand.
    pub fn send(&self, telecommand: Telecommand) -> Result<CommandTicket, DaemonError> {
        self.runtime.block_on(self.handle.send(telecommand))
    }

    /// Sends a telecommand and waits for its first answer (`None`: unanswered after every
    /// attempt).
    pub fn command(&self, telecommand: Telecommand) -> Result<Option<AckStatus>, DaemonError> {
        self.runtime.block_on(self.handle.command(telecommand))
    }

    /// Re-keys the lander to key `key_id` and waits for its first answer (`None`: unanswered).
    pub fn rekey(
        &self,
        key_id: u16,
        key: protocol::AuthKey,
    ) -> Result<Option<AckStatus>, DaemonError> {
        self.runtime.block_on(self.handle.rekey(key_id, key))
    }

    /// The daemon's live feed (issue 17).
    pub fn feed(&self) -> super::feed::Feed {
        self.handle.feed().clone()
    }

    /// Puts a path the ground uplinked on the feed.
    pub fn announce_plan(&self, plan: super::feed::PlanUplinked) {
        self.handle.announce_plan(plan);
    }

    /// The handle to the daemon (for async users on [`Self::runtime`]).
    pub fn handle(&self) -> &DaemonHandle {
        &self.handle
    }

    /// The tokio runtime the daemon runs on (the operator's console serves on it too).
    pub fn runtime(&self) -> &tokio::runtime::Handle {
        self.runtime.handle()
    }

    /// The station's counters now.
    pub fn snapshot(&self) -> Result<Snapshot, DaemonError> {
        self.runtime.block_on(self.handle.snapshot())
    }

    /// Notices that arrived since the last call, oldest first (without waiting).
    pub fn drain_notices(&mut self) -> Vec<StationNotice> {
        let mut out = Vec::new();
        loop {
            match self.notices.try_recv() {
                Ok(n) => out.push(n),
                Err(broadcast::error::TryRecvError::Lagged(_)) => continue,
                Err(_) => break,
            }
        }
        out
    }

    /// Waits up to `timeout` for a notice that `pred` accepts; the notices passed over are
    /// handed to `seen` as well.
    pub fn wait_for(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&StationNotice) -> bool,
    ) -> Option<StationNotice> {
        let deadline = tokio::time::Instant::now() + timeout;
        let notices = &mut self.notices;
        self.runtime.block_on(async {
            loop {
                match tokio::time::timeout_at(deadline, notices.recv()).await {
                    Ok(Ok(n)) if pred(&n) => return Some(n),
                    Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
                    Ok(Err(_)) | Err(_) => return None,
                }
            }
        })
    }

    /// Stops the daemon cleanly and returns its link counters.
    pub fn stop(mut self) -> Result<LinkStats, DaemonError> {
        self.runtime.block_on(self.handle.shutdown());
        match self.task.take() {
            Some(task) => self
                .runtime
                .block_on(task)
                .map_err(|_| DaemonError::Stopped)?,
            None => Err(DaemonError::Stopped),
        }
    }

    /// Kills the daemon without any shutdown step (its task is aborted wherever it is waiting
    /// and the runtime dropped), as `kill -9` would; the archive is what it had committed.
    pub fn kill(mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}
