//! The simulated lander behind a TCP socket (issue 8): the `lander` flight software on `sim-hw`
//! hardware, in simulated time, with the link emulator between it and a loopback TCP listener.
//! The ground daemon connects to that listener exactly as to a real modem.
//!
//! Simulated time runs in its own thread at up to `speedup` times the wall clock: a 64 kbit/s
//! link with 1.3 s latency then costs 1/`speedup` of its real time, while the daemon on the other
//! side still runs on the wall clock with timeouts sized for the sped-up link. While no ground
//! station is connected, the downlink's bytes are lost, as they would be on a real pass.
//!
//! The harness also watches the lander's mass memory, keeping a copy of every image the lander
//! stored, so that a test can check the archive holds exactly those bytes.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use hal::{MassMemory, ObjectId};
use lander::{Lander, LanderConfig};
use protocol::{AuthKey, Mode};
use sim_hw::hardware::{SimControl, SimCore, SimHardware};
use sim_hw::relay::{LinkSide, TcpLinkEnd};
use sim_hw::{Heightfield, RoverPose, Scene, World};

/// Simulated time per step of the loop, seconds.
const STEP_S: f64 = 0.01;
/// Highest image id the harness watches for in mass memory.
const MAX_WATCHED_IMAGE_ID: u32 = 4096;
/// The true rover track gets a new sample when the rover moved this far, metres.
const TRACK_STEP_M: f64 = 0.005;
/// ... or turned this far, radians.
const TRACK_TURN_RAD: f64 = 0.01;
/// Most samples of the true rover track kept (a 25 m tether at 5 mm per sample is 5000).
const MAX_TRACK_SAMPLES: usize = 20_000;

/// A fault or change applied to the simulated world at the next step.
pub type WorldChange = Box<dyn FnOnce(&mut SimCore) + Send>;

/// What the harness knows about the lander, for reports and tests.
#[derive(Clone, Debug, Default)]
pub struct LanderView {
    /// Simulated time, seconds.
    pub now_s: f64,
    /// The lander's mode.
    pub mode: Option<Mode>,
    /// Images in its mass memory.
    pub images_stored: usize,
    /// Whether all telemetry and image data has gone out.
    pub downlink_idle: bool,
    /// Telecommands accepted and rejected.
    pub commands: (u32, u32),
    /// Bytes the lander put on the downlink, and how many of them arrived.
    pub downlink_sent_bytes: u64,
    /// Packets (frames) lost or corrupted on the downlink.
    pub downlink_lost: u64,
    /// Frames corrupted on the downlink.
    pub downlink_corrupted: u64,
    /// Bytes the ground put on the uplink.
    pub uplink_sent_bytes: u64,
}

/// A running simulated lander.
pub struct SimLander {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    changes: mpsc::Sender<WorldChange>,
    view: Arc<Mutex<LanderView>>,
    stored: Arc<Mutex<BTreeMap<u32, Vec<u8>>>>,
    truth: serde_json::Value,
    terrain: Heightfield,
    track: Arc<Mutex<Vec<TrackSample>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// One sample of the rover's true pose (sim-hw's ground truth, not what the lander measured).
#[derive(Clone, Copy, Debug)]
pub struct TrackSample {
    /// Simulated time, seconds.
    pub time_s: f64,
    /// The true pose in S.
    pub pose: RoverPose,
}

/// Why the simulated lander could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimLanderError {
    /// The scene is invalid.
    #[error(transparent)]
    Sim(#[from] sim_hw::SimError),
    /// The loopback listener could not be opened.
    #[error("loopback listener: {0}")]
    Listen(std::io::Error),
    /// The lander's LED layout is invalid.
    #[error("LED layout: {0:?}")]
    Layout(lander::rover_fix::LayoutError),
}

impl SimLander {
    /// Starts the lander on `scene` with telecommand key `key`, its link on a loopback port.
    pub fn start(scene: &Scene, key: AuthKey, speedup: f64) -> Result<Self, SimLanderError> {
        let world = World::new(scene)?;
        let truth = world
            .head
            .calibration_json()
            .map_err(sim_hw::SimError::from)?;
        let terrain = world.terrain.clone();
        let listener = TcpListener::bind("127.0.0.1:0").map_err(SimLanderError::Listen)?;
        listener
            .set_nonblocking(true)
            .map_err(SimLanderError::Listen)?;
        let addr = listener.local_addr().map_err(SimLanderError::Listen)?;
        let layout = lander::config::default_layout().map_err(SimLanderError::Layout)?;
        let config = LanderConfig::new(layout);
        let pixels = (scene.camera.width * scene.camera.height) as usize;
        let stop = Arc::new(AtomicBool::new(false));
        let (changes, change_rx) = mpsc::channel();
        let view = Arc::new(Mutex::new(LanderView::default()));
        let stored = Arc::new(Mutex::new(BTreeMap::new()));
        let track = Arc::new(Mutex::new(Vec::new()));
        let thread = {
            let watch = Watch {
                stop: stop.clone(),
                changes: change_rx,
                view: view.clone(),
                stored: stored.clone(),
                track: track.clone(),
            };
            std::thread::Builder::new()
                .name("sim-lander".into())
                .spawn(move || run(world, (config, key), pixels, listener, speedup, watch))
                .map_err(SimLanderError::Listen)?
        };
        Ok(Self {
            addr,
            stop,
            changes,
            view,
            stored,
            truth,
            terrain,
            track,
            thread: Some(thread),
        })
    }

    /// The true head calibration (`robust-calibration/1` fields), to judge the ground's estimate.
    pub fn truth_calibration(&self) -> &serde_json::Value {
        &self.truth
    }

    /// The true terrain (sim-hw's heightfield, without the rover), to judge the ground's DEM.
    pub fn true_terrain(&self) -> &Heightfield {
        &self.terrain
    }

    /// The rover's true track so far: a sample whenever it moved `TRACK_STEP_M` or turned
    /// `TRACK_TURN_RAD`, the first at the start.
    pub fn true_track(&self) -> Vec<TrackSample> {
        self.track.lock().map(|t| t.clone()).unwrap_or_default()
    }

    /// The address the ground daemon connects to (`tcp://ADDR`).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Applies `change` to the simulated world at the next step (faults, link settings).
    pub fn change(&self, change: WorldChange) {
        let _ = self.changes.send(change);
    }

    /// What the harness sees of the lander now.
    pub fn view(&self) -> LanderView {
        self.view.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// Every image the lander stored so far, by image id, as its mass memory held it.
    pub fn stored_images(&self) -> BTreeMap<u32, Vec<u8>> {
        self.stored.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops the simulation.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SimLander {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What the simulation thread shares with the harness.
struct Watch {
    stop: Arc<AtomicBool>,
    changes: mpsc::Receiver<WorldChange>,
    view: Arc<Mutex<LanderView>>,
    stored: Arc<Mutex<BTreeMap<u32, Vec<u8>>>>,
    track: Arc<Mutex<Vec<TrackSample>>>,
}

fn run(
    world: World,
    (config, key): (LanderConfig, AuthKey),
    pixels: usize,
    listener: TcpListener,
    speedup: f64,
    watch: Watch,
) {
    let Watch {
        stop,
        changes,
        view,
        stored,
        track,
    } = watch;
    let (mut hal, _clock, control) = SimHardware::from_world(world);
    let mut scratch = vec![0u16; pixels];
    let mut lander = Lander::boot(config, key, &mut scratch, &mut hal, control.now());
    let mut ground: Option<TcpLinkEnd> = None;
    let mut lengths: BTreeMap<u32, (u32, u32)> = BTreeMap::new();
    let started = Instant::now();
    let mut step: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(change) = changes.try_recv() {
            control.with(change);
        }
        lander.poll(&mut hal, control.now());
        pump_ground(&listener, &mut ground, &control);
        watch_memory(&mut hal.memory, &mut lengths, &stored);
        watch_rover(&control, &track);
        if step.is_multiple_of(50) {
            publish(&view, &lander, &control);
        }
        step += 1;
        control.advance(STEP_S);
        // Hold simulated time to at most `speedup` × the wall clock (uncapped when not finite).
        if !speedup.is_finite() {
            continue;
        }
        let ahead = control.now().as_secs_f64() / speedup - started.elapsed().as_secs_f64();
        if ahead > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(ahead.min(0.05)));
        }
    }
    publish(&view, &lander, &control);
}

fn pump_ground(listener: &TcpListener, ground: &mut Option<TcpLinkEnd>, control: &SimControl) {
    if ground.as_ref().is_some_and(|g| g.is_closed()) {
        tracing::info!("ground station disconnected");
        *ground = None;
    }
    // A new connection takes over from an old one (a restarted daemon).
    if let Ok((stream, peer)) = listener.accept() {
        match TcpLinkEnd::new(stream, LinkSide::Ground) {
            Ok(end) => {
                tracing::info!(%peer, "ground station connected");
                *ground = Some(end);
            }
            Err(error) => tracing::warn!(
                error = %station::daemon::error_chain(&error),
                "cannot use ground connection"
            ),
        }
    }
    control.with(|core| {
        let now = core.now_s();
        match ground.as_mut() {
            Some(end) => {
                if end.pump(&mut core.link, now).is_err() {
                    *ground = None;
                }
            }
            None => {
                // Nobody listening on the ground: what arrives is lost.
                let mut sink = [0u8; 4096];
                while core.link.downlink.read(&mut sink, now) > 0 {}
            }
        }
    });
}

fn watch_memory(
    memory: &mut impl MassMemory,
    lengths: &mut BTreeMap<u32, (u32, u32)>,
    stored: &Mutex<BTreeMap<u32, Vec<u8>>>,
) {
    // Image ids count up from 1; look a little past the highest seen.
    // An image is copied once its length stayed the same for one step (compression done).
    let highest = lengths.keys().next_back().copied().unwrap_or(0);
    for id in 1..=(highest + 2).min(MAX_WATCHED_IMAGE_ID) {
        let Ok(len) = memory.len(ObjectId(id)) else {
            continue;
        };
        let (seen, copied) = lengths.get(&id).copied().unwrap_or((u32::MAX, u32::MAX));
        if len != seen || len == copied {
            lengths.insert(id, (len, copied));
            continue;
        }
        let mut bytes = vec![0u8; len as usize];
        if memory.read(ObjectId(id), 0, &mut bytes).is_ok() {
            lengths.insert(id, (len, len));
            if let Ok(mut s) = stored.lock() {
                s.insert(id, bytes);
            }
        }
    }
}

fn watch_rover(control: &SimControl, track: &Mutex<Vec<TrackSample>>) {
    let Some(pose) = control.with(|core| core.world.rover.as_ref().map(|r| r.pose())) else {
        return;
    };
    let Ok(mut t) = track.lock() else {
        return;
    };
    let moved = t.last().is_none_or(|last| {
        let p = &last.pose;
        (pose.x - p.x).hypot(pose.y - p.y) >= TRACK_STEP_M
            || (pose.heading - p.heading).abs() >= TRACK_TURN_RAD
    });
    if moved && t.len() < MAX_TRACK_SAMPLES {
        t.push(TrackSample {
            time_s: control.now().as_secs_f64(),
            pose,
        });
    }
}

fn publish(view: &Mutex<LanderView>, lander: &Lander<'_>, control: &SimControl) {
    let (down, up) = control.with(|core| (core.link.downlink.stats(), core.link.uplink.stats()));
    if let Ok(mut v) = view.lock() {
        *v = LanderView {
            now_s: control.now().as_secs_f64(),
            mode: Some(lander.mode()),
            images_stored: lander.images_stored(),
            downlink_idle: lander.downlink_idle(),
            commands: lander.command_counts(),
            downlink_sent_bytes: down.sent_bytes,
            downlink_lost: down.lost,
            downlink_corrupted: down.corrupted,
            uplink_sent_bytes: up.sent_bytes,
        };
    }
}
