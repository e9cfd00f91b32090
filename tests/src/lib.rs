//! Shared fixtures for the hardware-in-the-loop tests: the `lander` flight software on `sim-hw`
//! hardware behind the link emulator on a loopback TCP socket, and the real ground daemon
//! (`station::daemon`) connected to it, with a fresh random telecommand key in a temporary file.
#![warn(missing_docs)]

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ground::demo::sim_lander::{LanderView, SimLander, WorldChange};
use protocol::{AuthKey, PanTilt, SurveyPlan, SurveyPosition, Telecommand};
use sim_hw::Scene;
use station::daemon::{
    LinkSpec, RunningDaemon, Snapshot, StationConfig, load_key, write_random_key,
};

/// Simulated seconds per wall second in the tests.
pub const TEST_SPEEDUP: f64 = 40.0;

/// Daemon timing for a link sped up [`TEST_SPEEDUP`] times: the default link's worst-case
/// acknowledgement delay (a full 64 KiB queue at 64 kbit/s, plus 2 × 1.3 s latency) is about
/// 11 s of mission time, 0.3 s of wall time.
pub fn test_station_config() -> StationConfig {
    StationConfig {
        command_timeout: Duration::from_millis(1500),
        command_attempts: 6,
        nak_idle: Duration::from_millis(2000),
        nak_grace: Duration::from_millis(40),
        max_orphan_chunks: 4096,
    }
}

/// The lander, the daemon and their files.
pub struct Hil {
    /// Temporary directory holding the key file and the archive.
    pub dir: tempfile::TempDir,
    /// The simulated lander.
    pub lander: SimLander,
    daemon: Option<RunningDaemon>,
    config: StationConfig,
}

impl Hil {
    /// Starts the simulated lander on `scene` and a daemon connected to it.
    pub fn start(scene: &Scene) -> Self {
        Self::start_with(scene, TEST_SPEEDUP, test_station_config())
    }

    /// Starts the simulated lander on `scene` at up to `speedup` × the wall clock and a daemon
    /// with `config` connected to it.
    pub fn start_with(scene: &Scene, speedup: f64, config: StationConfig) -> Self {
        let dir = tempfile::tempdir().expect("temporary directory");
        let key = write_random_key(&dir.path().join("tc.key")).expect("key file");
        let lander = SimLander::start(scene, key, speedup).expect("simulated lander");
        let mut hil = Self {
            dir,
            lander,
            daemon: None,
            config,
        };
        hil.start_daemon();
        hil
    }

    /// The key, as the daemon reads it from its file.
    pub fn key(&self) -> AuthKey {
        load_key(&self.dir.path().join("tc.key")).expect("key file")
    }

    /// The archive directory.
    pub fn archive_dir(&self) -> PathBuf {
        self.dir.path().join("archive")
    }

    fn start_daemon(&mut self) {
        let link = LinkSpec::Tcp(self.lander.addr().to_string());
        let daemon = RunningDaemon::start(link, &self.archive_dir(), self.key(), self.config)
            .expect("daemon");
        self.daemon = Some(daemon);
    }

    /// The running daemon.
    pub fn daemon(&mut self) -> &mut RunningDaemon {
        self.daemon.as_mut().expect("daemon running")
    }

    /// Kills the daemon (no shutdown step) and starts a new one on the same archive.
    pub fn kill_and_restart_daemon(&mut self, down_for: Duration) {
        if let Some(d) = self.daemon.take() {
            d.kill();
        }
        std::thread::sleep(down_for);
        self.start_daemon();
    }

    /// Applies a change to the simulated world (a fault, a link setting).
    pub fn change(&self, change: WorldChange) {
        self.lander.change(change);
    }

    /// Runs `read` on the simulated world at its next step and returns what it found (ground
    /// truth for the checks; `None` if the simulation did not answer within ten seconds).
    pub fn query<T: Send + 'static>(
        &self,
        read: impl FnOnce(&mut sim_hw::hardware::SimCore) -> T + Send + 'static,
    ) -> Option<T> {
        let (tx, rx) = std::sync::mpsc::channel();
        self.change(Box::new(move |core| {
            let _ = tx.send(read(core));
        }));
        rx.recv_timeout(Duration::from_secs(10)).ok()
    }

    /// The rover's true pose in the simulated world now (`None`: no rover in the scene).
    pub fn rover_pose(&self) -> Option<sim_hw::rover::RoverPose> {
        self.query(|core| core.world.rover.as_ref().map(|r| r.pose()))
            .flatten()
    }

    /// Waits up to `timeout` (wall) until `done` holds for the daemon's snapshot and the
    /// lander's view; returns whether it did.
    pub fn wait_until(
        &mut self,
        timeout: Duration,
        mut done: impl FnMut(&Snapshot, &LanderView) -> bool,
    ) -> bool {
        let start = Instant::now();
        while start.elapsed() < timeout {
            let snapshot = self.daemon().snapshot().expect("daemon snapshot");
            if done(&snapshot, &self.lander.view()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        false
    }

    /// Checks that the archive holds every image the lander stored, byte for byte; returns
    /// how many, or what differs.
    pub fn images_identical(&mut self) -> Result<usize, String> {
        let stored = self.lander.stored_images();
        let archive =
            station::archive::Archive::open(&self.archive_dir()).map_err(|e| e.to_string())?;
        for (id, bytes) in &stored {
            let archived = archive
                .image_bytes(*id)
                .map_err(|e| format!("image {id}: {e}"))?;
            if &archived != bytes {
                return Err(format!(
                    "image {id} differs ({} vs {} bytes)",
                    archived.len(),
                    bytes.len()
                ));
            }
        }
        Ok(stored.len())
    }

    /// Stops the daemon and returns its link counters.
    pub fn stop_daemon(&mut self) -> station::daemon::LinkStats {
        self.daemon
            .take()
            .expect("daemon running")
            .stop()
            .expect("daemon stops")
    }
}

/// A survey telecommand of the first `max` positions of the scene's survey plan.
pub fn survey_of(scene: &Scene, max: usize) -> (Telecommand, usize) {
    let plan = sim_hw::SurveyPlan::from_scene(scene);
    let mut positions = heapless::Vec::new();
    for p in plan
        .positions
        .iter()
        .take(max.min(protocol::MAX_SURVEY_POSITIONS))
    {
        let _ = positions.push(SurveyPosition {
            ring: p.ring as u8,
            segment: p.segment as u8,
            pan_tilt: PanTilt {
                pan: p.pan as f32,
                tilt: p.tilt as f32,
            },
        });
    }
    let n = positions.len();
    (
        Telecommand::SurveyPlan(SurveyPlan {
            plan_id: 1,
            positions,
        }),
        n,
    )
}

/// The default scene at `size` × `size` pixels with a clean link of the given loss.
pub fn scene(size: u32) -> Scene {
    Scene::default().with_image_size(size)
}
