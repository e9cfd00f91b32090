//! Safe states on hostile hardware (issue 16, items 4, 6 and 10): a sensor value that is not
//! finite or not physical is a fault of the device that read it; safe mode stops every
//! mechanism and confirms the drive's stop (at boot too); a fault that repeats every poll is
//! reported once; each device's fault has its own event.

mod common;

use std::cell::Cell;
use std::rc::Rc;

use common::*;
use hal::{
    DriveStatus, EncoderCounts, EncoderScale, ErrorKind, ErrorType, Hardware, Instant, Link,
    PanTilt, PanTiltLimits, PanTiltUnit, RoverDrive, Tether, TetherReading,
};
use lander::Lander;
use lander::localise::Device;
use protocol::{AuthKey, Event, EventCode, EventValue, Mode, Severity};

/// A tether whose reading can be replaced by the test.
struct BadTether {
    inner: MockTether,
    reading: Rc<Cell<Option<TetherReading>>>,
}
impl ErrorType for BadTether {
    type Error = ErrorKind;
}
impl Tether for BadTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        match self.reading.get() {
            Some(r) => Ok(r),
            None => self.inner.read(),
        }
    }
    fn max_length_m(&self) -> f32 {
        self.inner.max_length_m()
    }
}

/// A pan-tilt whose encoder scale can be broken by the test.
struct BadEncoder {
    inner: MockPanTilt,
    scale: Rc<Cell<Option<f32>>>,
}
impl ErrorType for BadEncoder {
    type Error = ErrorKind;
}
impl PanTiltUnit for BadEncoder {
    fn command(&mut self, target: PanTilt) -> Result<(), ErrorKind> {
        self.inner.command(target)
    }
    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        self.inner.is_settled()
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        self.inner.read_counts()
    }
    fn scale(&self) -> EncoderScale {
        match self.scale.get() {
            Some(q) => EncoderScale {
                pan_rad_per_count: q,
                tilt_rad_per_count: q,
            },
            None => self.inner.scale(),
        }
    }
    fn limits(&self) -> PanTiltLimits {
        self.inner.limits()
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        self.inner.stop()
    }
}

/// A drive whose stop fails the first `stop_failures` times, or that keeps reporting a motion
/// after it was stopped; counts its stops.
struct BadDrive {
    inner: MockDrive,
    stop_failures: Rc<Cell<u32>>,
    moving_after_stop: Rc<Cell<bool>>,
    stops: Rc<Cell<u32>>,
}
impl ErrorType for BadDrive {
    type Error = ErrorKind;
}
impl RoverDrive for BadDrive {
    fn start_turn(&mut self, angle: f32) -> Result<(), ErrorKind> {
        self.inner.start_turn(angle)
    }
    fn start_drive(&mut self, distance: f32) -> Result<(), ErrorKind> {
        self.inner.start_drive(distance)
    }
    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        if self.moving_after_stop.get() {
            return Ok(DriveStatus::Moving { remaining: 0.4 });
        }
        self.inner.status()
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        self.stops.set(self.stops.get() + 1);
        let left = self.stop_failures.get();
        if left > 0 {
            self.stop_failures.set(left - 1);
            return Err(ErrorKind::Timeout);
        }
        self.inner.stop()
    }
}

/// A link that can go dead (every read and write fails).
struct DeadLink {
    inner: MockLink,
    dead: Rc<Cell<bool>>,
}
impl ErrorType for DeadLink {
    type Error = ErrorKind;
}
impl Link for DeadLink {
    fn writable(&mut self) -> usize {
        self.inner.writable()
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, ErrorKind> {
        if self.dead.get() {
            return Err(ErrorKind::Timeout);
        }
        self.inner.write(bytes)
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        if self.dead.get() {
            return Err(ErrorKind::Timeout);
        }
        self.inner.read(buf)
    }
}

type BadHw = Hardware<
    BadEncoder,
    MockCamera,
    MockLeds,
    BadDrive,
    BadTether,
    MockMemory,
    sim_hw::SimNvMemory,
    DeadLink,
>;

/// The knobs of a [`BadHw`].
#[derive(Default, Clone)]
struct Knobs {
    tether: Rc<Cell<Option<TetherReading>>>,
    scale: Rc<Cell<Option<f32>>>,
    stop_failures: Rc<Cell<u32>>,
    moving_after_stop: Rc<Cell<bool>>,
    stops: Rc<Cell<u32>>,
    dead: Rc<Cell<bool>>,
}

fn bad_hardware(world: &Shared) -> (BadHw, Knobs) {
    let k = Knobs::default();
    let mock = hardware(world, 1 << 20, 1 << 20);
    let hw = Hardware::new(
        BadEncoder {
            inner: mock.pan_tilt,
            scale: k.scale.clone(),
        },
        mock.camera,
        mock.leds,
        BadDrive {
            inner: mock.drive,
            stop_failures: k.stop_failures.clone(),
            moving_after_stop: k.moving_after_stop.clone(),
            stops: k.stops.clone(),
        },
        BadTether {
            inner: mock.tether,
            reading: k.tether.clone(),
        },
        mock.memory,
        mock.nv,
        DeadLink {
            inner: mock.link,
            dead: k.dead.clone(),
        },
    );
    (hw, k)
}

fn world() -> Shared {
    World::new(
        TINY_FORMAT,
        RoverTruth {
            x: 5.0,
            y: 0.0,
            heading: 0.0,
        },
    )
}

/// Polls `n` times, 100 ms apart, handing the downlink to `ground`.
fn polls(lander: &mut Lander<'_>, hw: &mut BadHw, world: &Shared, ground: &mut Ground, n: usize) {
    for _ in 0..n {
        let now = world.borrow().now;
        lander.poll(hw, now);
        ground.receive(&mut hw.link.inner, now);
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(100);
    }
}

fn boot<'s>(scratch: &'s mut [u16], hw: &mut BadHw) -> Lander<'s> {
    let mut cfg = config();
    cfg.housekeeping_period = hal::Duration::from_millis(500);
    Lander::boot(
        cfg,
        AuthKey::test_key(),
        scratch,
        hw,
        Instant::from_micros(0),
    )
}

fn critical(ground: &Ground, code: EventCode) -> Vec<Event> {
    ground
        .events()
        .into_iter()
        .filter(|e| e.severity == Severity::Critical && e.code == code)
        .collect()
}

/// The values of a device-fault event: the device and the hal error kind.
fn fault_values(device: Device, kind: ErrorKind) -> Vec<EventValue> {
    vec![
        EventValue::U32(device as u32),
        EventValue::U32(lander::error_kind_code(kind)),
    ]
}

#[test]
fn a_nan_or_impossible_tether_reading_is_a_tether_fault() {
    let bad = [
        (f32::NAN, 2.0),
        (3.0, f32::NAN),
        (f32::INFINITY, 2.0),
        (3.0, -1.0),
        (400.0, 2.0),
    ];
    for (payout_m, tension_n) in bad {
        let world = world();
        let (mut hw, knobs) = bad_hardware(&world);
        let mut ground = Ground::new();
        let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
        let mut lander = boot(&mut scratch, &mut hw);
        polls(&mut lander, &mut hw, &world, &mut ground, 3);
        assert_eq!(lander.mode(), Mode::Idle);
        knobs.tether.set(Some(TetherReading {
            payout_m,
            tension_n,
        }));
        polls(&mut lander, &mut hw, &world, &mut ground, 10);
        assert_eq!(lander.mode(), Mode::Safe, "{payout_m} m, {tension_n} N");
        let events = critical(&ground, EventCode::TetherFault);
        assert_eq!(events.len(), 1, "{:?}", ground.events());
        assert_eq!(
            events[0].values.to_vec(),
            fault_values(Device::Tether, ErrorKind::SensorFault)
        );
    }
}

#[test]
fn a_nan_encoder_angle_is_a_pan_tilt_fault() {
    for scale in [f32::NAN, f32::INFINITY, 1.0] {
        let world = world();
        world.borrow_mut().reached = PanTilt {
            pan: 0.2,
            tilt: 0.1,
        };
        let (mut hw, knobs) = bad_hardware(&world);
        let mut ground = Ground::new();
        let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
        let mut lander = boot(&mut scratch, &mut hw);
        polls(&mut lander, &mut hw, &world, &mut ground, 3);
        assert_eq!(lander.mode(), Mode::Idle);
        // 1.0 rad a count: 20,000 counts read as 20,000 rad, far past the limits.
        knobs.scale.set(Some(scale));
        polls(&mut lander, &mut hw, &world, &mut ground, 10);
        assert_eq!(lander.mode(), Mode::Safe, "scale {scale}");
        let events = critical(&ground, EventCode::PanTiltFault);
        assert_eq!(events.len(), 1, "{:?}", ground.events());
        assert_eq!(
            events[0].values.to_vec(),
            fault_values(Device::PanTilt, ErrorKind::SensorFault)
        );
    }
}

#[test]
fn boot_stops_a_rover_left_moving_by_a_reset() {
    let world = world();
    // A watchdog reset in the middle of a 2 m drive.
    world.borrow_mut().motion = Some((false, 2.0, Instant::from_micros(20_000_000)));
    let (mut hw, knobs) = bad_hardware(&world);
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut lander = boot(&mut scratch, &mut hw);
    polls(&mut lander, &mut hw, &world, &mut ground, 1);
    assert!(world.borrow().motion.is_none(), "the first poll stopped it");
    assert!(knobs.stops.get() >= 1);
    assert_eq!(lander.mode(), Mode::Idle);
    assert!(critical(&ground, EventCode::StopUnconfirmed).is_empty());
}

#[test]
fn a_failed_stop_is_retried_and_an_unconfirmable_one_is_its_own_critical_event() {
    // Two failures: the third attempt of the same call confirms it; no event.
    let world = world();
    let (mut hw, knobs) = bad_hardware(&world);
    knobs.stop_failures.set(2);
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut lander = boot(&mut scratch, &mut hw);
    polls(&mut lander, &mut hw, &world, &mut ground, 3);
    assert_eq!(knobs.stops.get(), 3, "stopped at boot after two retries");
    assert_eq!(lander.mode(), Mode::Idle);
    assert!(critical(&ground, EventCode::StopUnconfirmed).is_empty());

    // A drive that answers the stop but still reports a motion: unconfirmed, safe mode, one
    // event however many polls it lasts, retried every poll until it is confirmed.
    let world = self::world();
    let (mut hw, knobs) = bad_hardware(&world);
    knobs.moving_after_stop.set(true);
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut lander = boot(&mut scratch, &mut hw);
    polls(&mut lander, &mut hw, &world, &mut ground, 20);
    assert_eq!(lander.mode(), Mode::Safe);
    let events = critical(&ground, EventCode::StopUnconfirmed);
    assert_eq!(events.len(), 1, "{:?}", ground.events());
    assert_eq!(
        events[0].values.to_vec(),
        fault_values(Device::Drive, ErrorKind::Busy)
    );
    let stops = knobs.stops.get();
    assert!(stops >= 20, "retried every poll: {stops} stops in 20 polls");
    knobs.moving_after_stop.set(false);
    polls(&mut lander, &mut hw, &world, &mut ground, 5);
    let after = knobs.stops.get();
    polls(&mut lander, &mut hw, &world, &mut ground, 5);
    assert_eq!(knobs.stops.get(), after, "no more retries once confirmed");
}

#[test]
fn a_dead_link_is_one_link_fault_not_one_critical_event_a_poll() {
    let world = world();
    let (mut hw, knobs) = bad_hardware(&world);
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut lander = boot(&mut scratch, &mut hw);
    polls(&mut lander, &mut hw, &world, &mut ground, 3);
    knobs.dead.set(true);
    polls(&mut lander, &mut hw, &world, &mut ground, 100);
    assert_eq!(lander.mode(), Mode::Safe);
    knobs.dead.set(false);
    polls(&mut lander, &mut hw, &world, &mut ground, 20);
    let criticals: Vec<Event> = ground
        .events()
        .into_iter()
        .filter(|e| e.severity == Severity::Critical)
        .collect();
    assert_eq!(criticals.len(), 1, "{criticals:?}");
    assert_eq!(criticals[0].code, EventCode::LinkFault);
    assert_eq!(
        criticals[0].values.to_vec(),
        fault_values(Device::Link, ErrorKind::Timeout)
    );
}

/// A drive that finishes every motion at once and counts the motions started.
#[derive(Default)]
struct CountingDrive {
    motions: u32,
}
impl ErrorType for CountingDrive {
    type Error = ErrorKind;
}
impl RoverDrive for CountingDrive {
    fn start_turn(&mut self, _angle: f32) -> Result<(), ErrorKind> {
        self.motions += 1;
        Ok(())
    }
    fn start_drive(&mut self, _distance: f32) -> Result<(), ErrorKind> {
        self.motions += 1;
        Ok(())
    }
    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        Ok(DriveStatus::Idle)
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
}

/// A tether that reads what it is told.
struct FixedTether(TetherReading);
impl ErrorType for FixedTether {
    type Error = ErrorKind;
}
impl Tether for FixedTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        Ok(self.0)
    }
    fn max_length_m(&self) -> f32 {
        40.0
    }
}

fn fix_at(x: f32, sigma: f32) -> lander::rover_fix::RoverFix {
    lander::rover_fix::RoverFix {
        position: nalgebra::Point3::new(x, 0.0, 0.0),
        heading: 0.0,
        pitch: 0.0,
        roll: 0.0,
        sigma_position_m: sigma,
        sigma_heading_rad: 0.01,
        residual_rms_m: 0.004,
        leds_used: 0b1111,
    }
}

/// A run from (0, 0) to (1, 0) that has taken its first fix and started its first step.
fn started_run(drive: &mut CountingDrive) -> lander::path::PathRun {
    use protocol::PlanarPose;
    let mut poses = heapless::Vec::new();
    for x in [0.0, 1.0] {
        poses
            .push(PlanarPose {
                x,
                y: 0.0,
                heading: 0.0,
            })
            .unwrap();
    }
    let mut run = lander::path::PathRun::new(1, poses);
    let limits = lander::config::DEFAULT_LIMITS;
    let t = hal::Duration::from_secs(60);
    let first = run.on_fix(
        Some(&fix_at(0.0, 0.003)),
        &limits,
        drive,
        t,
        Instant::default(),
    );
    assert_eq!(first, lander::path::PathRequest::Moving);
    run
}

#[test]
fn a_nan_tether_reading_mid_drive_is_a_fault_not_a_passed_limit() {
    use lander::path::PathRequest;
    let limits = lander::config::DEFAULT_LIMITS;
    let t = hal::Duration::from_secs(60);
    for (payout_m, tension_n) in [(f32::NAN, 2.0), (3.0, f32::NAN), (3.0, f32::INFINITY)] {
        let mut drive = CountingDrive::default();
        let mut run = started_run(&mut drive);
        let mut tether = FixedTether(TetherReading {
            payout_m,
            tension_n,
        });
        let r = run.poll_motion(&limits, &mut drive, &mut tether, t, Instant::default());
        let expected = PathRequest::Fault(lander::localise::HardwareFault {
            device: Device::Tether,
            kind: ErrorKind::SensorFault,
        });
        // Infinite tension is past any limit too, but a sensor that reads it is broken.
        assert_eq!(r, expected, "{payout_m} m, {tension_n} N");
    }
}

#[test]
fn a_fix_with_a_nan_covariance_is_lost_and_moves_nothing() {
    use lander::path::PathRequest;
    let limits = lander::config::DEFAULT_LIMITS;
    let t = hal::Duration::from_secs(60);
    let mut tether = FixedTether(TetherReading {
        payout_m: 3.0,
        tension_n: 2.0,
    });
    for sigma in [f32::NAN, f32::INFINITY, -0.01] {
        let mut drive = CountingDrive::default();
        let mut run = started_run(&mut drive);
        let done = run.poll_motion(&limits, &mut drive, &mut tether, t, Instant::default());
        assert!(matches!(done, PathRequest::Localise(_)), "{done:?}");
        let before = drive.motions;
        let mut bad = fix_at(0.5, sigma);
        let r = run.on_fix(Some(&bad), &limits, &mut drive, t, Instant::default());
        assert!(matches!(r, PathRequest::Localise(_)), "σ {sigma}: {r:?}");
        assert_eq!(drive.motions, before, "σ {sigma}: no motion on a bad fix");
        // And a NaN position, which makes the cross-track deviation NaN.
        bad = fix_at(f32::NAN, 0.003);
        let r = run.on_fix(Some(&bad), &limits, &mut drive, t, Instant::default());
        assert!(matches!(r, PathRequest::Localise(_)), "NaN x: {r:?}");
        assert_eq!(drive.motions, before);
    }
}
