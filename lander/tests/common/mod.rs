//! A small deterministic world for the lander's tests: pan-tilt, cameras rendering the LEDs
//! through the *true* head model with a pixel-integrated Gaussian PSF and noise, a tracked rover
//! with slip on bumpy terrain, tether, mass memory and a lossy link, all in simulated time; plus a
//! minimal ground that authenticates telecommands and reassembles images with selective repeat.
//! (sim-hw will replace the devices once its hal implementations land; the ground truth here is
//! the same kind: the true pose and the true head the images are rendered from.)
#![allow(dead_code)]

use std::cell::RefCell;
use std::collections::{HashMap, VecDeque};
use std::rc::Rc;

use hal::{
    CameraSide, DriveFault, DriveStatus, EncoderCounts, EncoderScale, ErrorKind, ErrorType,
    Hardware, ImageFormat, Instant, Link, MassMemory, ObjectId, PanTilt, PanTiltLimits,
    PanTiltUnit, Roi, RoverDrive, RoverLeds, StereoCamera, Tether, TetherReading,
};
use lander::head_model::{HeadModel, Intrinsics};
use lander::{Lander, LanderConfig};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use protocol::{
    AuthKey, Calibration, CameraIntrinsics, DeframeEvent, Deframer, ImageReception, RigidTransform,
    Telecommand, TelecommandCreator, Telemetry, TiltAxis, frame_packet, parse_telemetry,
};

/// Deterministic xorshift generator.
#[derive(Clone)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Approximately normal (sum of 4 uniforms), unit variance.
    pub fn normal(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.uniform()).sum();
        (s - 2.0) * (3.0f64).sqrt()
    }
}

/// The paper's head with a landing perturbation: tilted tilt axis, head rolled a little.
pub fn true_head() -> HeadModel {
    let k = Intrinsics {
        fx: 2517.0,
        fy: 2517.0,
        cx: 511.5,
        cy: 511.5,
    };
    let toe = (0.25f32 / 7.7).atan();
    let left_from_right = Isometry3::from_parts(
        Translation3::new(0.5, 0.003, -0.002),
        UnitQuaternion::from_euler_angles(0.002, -2.0 * toe, 0.001),
    );
    let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let cam_to_site = UnitQuaternion::from_euler_angles(0.01, -0.008, 0.004)
        * UnitQuaternion::from_matrix(&r)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), toe);
    let site_from_left_at_zero =
        Isometry3::from_parts(Translation3::new(0.05, 0.25, 1.52), cam_to_site);
    HeadModel::new(
        k,
        left_from_right,
        site_from_left_at_zero,
        Vector3::new(0.01, 1.0, -0.02),
        Point3::new(0.02, 0.0, 1.5),
    )
    .unwrap()
}

/// The uplinked form of a head model.
pub fn calibration_of(head: &HeadModel, format: ImageFormat) -> Calibration {
    let rt = |iso: &Isometry3<f32>| {
        let m = iso.rotation.to_rotation_matrix();
        let mut rotation = [[0.0f32; 3]; 3];
        for (i, row) in rotation.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        let t = iso.translation.vector;
        RigidTransform {
            rotation,
            translation_m: [t.x, t.y, t.z],
        }
    };
    let d = head.tilt_axis_direction;
    let p = head.tilt_axis_point;
    Calibration {
        camera: CameraIntrinsics {
            width: format.width,
            height: format.height,
            fx: head.intrinsics.fx,
            fy: head.intrinsics.fy,
            cx: head.intrinsics.cx,
            cy: head.intrinsics.cy,
        },
        left_from_right: rt(&head.left_from_right),
        site_from_left_at_zero: rt(&head.site_from_left_at_zero),
        tilt_axis: TiltAxis {
            direction: [d.x, d.y, d.z],
            point_m: [p.x, p.y, p.z],
        },
    }
}

/// Ground height of the test site: gentle undulation plus rocks (bumps), metres.
pub fn terrain_z(x: f32, y: f32, rocky: bool) -> f32 {
    if !rocky {
        return 0.0;
    }
    0.04 * (0.9 * x).sin() * (0.7 * y).cos() + 0.03 * (2.3 * x + 1.1 * y).sin()
}

/// The rover's true state.
#[derive(Debug, Clone, Copy)]
pub struct RoverTruth {
    pub x: f32,
    pub y: f32,
    pub heading: f32,
}

/// Faults a test can inject.
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    pub pan_tilt_stall: bool,
    pub rover_stuck: bool,
    pub dead_leds: u8,
    pub tether_snag_at_m: Option<f32>,
    /// A bright reflection that lights with the LEDs, offset from LED 0 in S.
    pub reflection: Option<Vector3<f32>>,
    /// Extra drift per metre driven, metres sideways (a deviation the lander must catch).
    pub sideways_drift_per_m: f32,
}

/// Everything the devices share.
pub struct World {
    pub now: Instant,
    pub head: HeadModel,
    pub format: ImageFormat,
    pub layout: Vec<Point3<f32>>,
    pub rover: RoverTruth,
    pub rocky: bool,
    pub faults: Faults,
    pub leds_on: u8,
    pub rng: Rng,
    pub noise_sigma: f64,
    pub led_flux: f64,
    /// Pan-tilt: reached angles, target and when the slew ends.
    pub reached: PanTilt,
    pub settle_at: Instant,
    /// Rover motion in progress: kind, amount, end time.
    pub motion: Option<(bool, f32, Instant)>,
    pub drive_fault: Option<DriveFault>,
    pub travelled_m: f32,
    pub slip: f32,
    pub drive_commands: u32,
    /// Full frames captured (side, pixels), for checking the downlinked images.
    pub frames: Vec<(CameraSide, Vec<u16>)>,
}

pub type Shared = Rc<RefCell<World>>;

impl World {
    pub fn new(format: ImageFormat, rover: RoverTruth) -> Shared {
        let layout = lander::config::DEFAULT_LED_LAYOUT
            .iter()
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect();
        Rc::new(RefCell::new(World {
            now: Instant::from_micros(0),
            head: true_head(),
            format,
            layout,
            rover,
            rocky: false,
            faults: Faults::default(),
            leds_on: 0,
            rng: Rng(0x9e37_79b9_7f4a_7c15),
            noise_sigma: 2.0,
            led_flux: 6000.0,
            reached: PanTilt::default(),
            settle_at: Instant::from_micros(0),
            motion: None,
            drive_fault: None,
            travelled_m: 0.0,
            slip: 0.0,
            drive_commands: 0,
            frames: Vec::new(),
        }))
    }

    /// The rover's full true pose: site_from_rover, with z, pitch and roll from the terrain.
    pub fn site_from_rover(&self) -> Isometry3<f32> {
        let r = self.rover;
        let (c, s) = (r.heading.cos(), r.heading.sin());
        let z =
            |dx: f32, dy: f32| terrain_z(r.x + c * dx - s * dy, r.y + s * dx + c * dy, self.rocky);
        // Pitch and roll from the terrain under the track ends (the paper's simple gravity model).
        let pitch = ((z(-0.15, 0.0) - z(0.15, 0.0)) / 0.30).atan();
        let roll = ((z(0.0, -0.1) - z(0.0, 0.1)) / 0.20).atan();
        let rot = UnitQuaternion::from_euler_angles(roll, pitch, r.heading);
        Isometry3::from_parts(Translation3::new(r.x, r.y, z(0.0, 0.0)), rot)
    }

    fn background(&self, side: CameraSide, u: f32, v: f32) -> f64 {
        let k = if side == CameraSide::Left { 0.0 } else { 1.7 };
        let (p, t) = (
            self.reached.pan as f64 * 3000.0,
            self.reached.tilt as f64 * 3000.0,
        );
        let (x, y) = (u as f64 + p + k, v as f64 + t);
        900.0
            + 300.0 * ((x * 0.071).sin() * (y * 0.053).cos())
            + 150.0 * ((x * 0.31 + y * 0.17).sin())
    }

    fn render(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) {
        let site_from_left = self.head.site_from_left(self.reached);
        let site_from_rover = self.site_from_rover();
        let mut spots: Vec<(f32, f32, f64)> = Vec::new();
        let mut emitters: Vec<Point3<f32>> = Vec::new();
        for (i, led) in self.layout.iter().enumerate() {
            let lit = self.leds_on & (1 << i) != 0 && self.faults.dead_leds & (1 << i) == 0;
            if lit {
                emitters.push(site_from_rover * led);
            }
        }
        if let (Some(offset), true) = (self.faults.reflection, self.leds_on != 0) {
            emitters.push(site_from_rover * self.layout[0] + offset);
        }
        for p_site in emitters {
            let p_left = site_from_left.inverse_transform_point(&p_site);
            let range = p_left.coords.norm() as f64;
            if let Some((u, v)) = self.head.project(side, &p_left) {
                spots.push((u, v, self.led_flux * (5.0 / range).powi(2).min(4.0)));
            }
        }
        let sigma = 0.8f64;
        let cdf = |x: f64| 0.5 * (1.0 + libm::erf(x / (sigma * std::f64::consts::SQRT_2)));
        let max = ((1u32 << self.format.bits) - 1) as f64;
        for row in 0..roi.height {
            for col in 0..roi.width {
                let (u, v) = (f32::from(roi.x + col), f32::from(roi.y + row));
                let mut value = self.background(side, u, v);
                for &(su, sv, flux) in &spots {
                    let (du, dv) = (u as f64 - su as f64, v as f64 - sv as f64);
                    if du.abs() < 6.0 && dv.abs() < 6.0 {
                        value += flux
                            * (cdf(du + 0.5) - cdf(du - 0.5))
                            * (cdf(dv + 0.5) - cdf(dv - 0.5));
                    }
                }
                value += self.noise_sigma * self.rng.normal();
                out[usize::from(row) * usize::from(roi.width) + usize::from(col)] =
                    value.round().clamp(0.0, max) as u16;
            }
        }
    }

    /// Applies a finished rover motion with slip.
    fn finish_motion(&mut self) {
        let Some((is_turn, amount, end)) = self.motion else {
            return;
        };
        if self.now < end {
            return;
        }
        self.motion = None;
        if self.faults.rover_stuck {
            return;
        }
        if is_turn {
            self.rover.heading += amount * (1.0 + 0.5 * self.slip);
        } else {
            let d = amount * (1.0 - self.slip);
            let (c, s) = (self.rover.heading.cos(), self.rover.heading.sin());
            let side = self.slip * 0.3 * amount + self.faults.sideways_drift_per_m * amount;
            self.rover.x += c * d - s * side;
            self.rover.y += s * d + c * side;
            self.travelled_m += d.abs();
        }
    }
}

pub struct MockPanTilt(pub Shared);
pub struct MockCamera(pub Shared);
pub struct MockLeds(pub Shared);
pub struct MockDrive(pub Shared);
pub struct MockTether(pub Shared);

impl ErrorType for MockPanTilt {
    type Error = ErrorKind;
}
impl ErrorType for MockCamera {
    type Error = ErrorKind;
}
impl ErrorType for MockLeds {
    type Error = ErrorKind;
}
impl ErrorType for MockDrive {
    type Error = ErrorKind;
}
impl ErrorType for MockTether {
    type Error = ErrorKind;
}

const RAD_PER_COUNT: f32 = 1e-5;
const LIMITS: PanTiltLimits = PanTiltLimits {
    pan_min: -3.1,
    pan_max: 3.1,
    tilt_min: -0.3,
    tilt_max: 1.3,
};

impl PanTiltUnit for MockPanTilt {
    fn command(&mut self, target: PanTilt) -> Result<(), ErrorKind> {
        if !LIMITS.contains(target) {
            return Err(ErrorKind::OutOfRange);
        }
        let mut w = self.0.borrow_mut();
        let slew = (target.pan - w.reached.pan)
            .abs()
            .max((target.tilt - w.reached.tilt).abs());
        // 0.5 rad/s plus 0.3 s of settling; the reached angle misses the command slightly.
        w.settle_at = w.now + hal::Duration::from_micros((slew / 0.5 * 1e6) as u64 + 300_000);
        w.reached = PanTilt {
            pan: target.pan + 0.0013,
            tilt: target.tilt - 0.0007,
        };
        Ok(())
    }
    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        let w = self.0.borrow();
        if w.faults.pan_tilt_stall {
            return Err(ErrorKind::Stalled);
        }
        Ok(w.now >= w.settle_at)
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        let w = self.0.borrow();
        Ok(EncoderCounts {
            pan: (w.reached.pan / RAD_PER_COUNT).round() as i32,
            tilt: (w.reached.tilt / RAD_PER_COUNT).round() as i32,
        })
    }
    fn scale(&self) -> EncoderScale {
        EncoderScale {
            pan_rad_per_count: RAD_PER_COUNT,
            tilt_rad_per_count: RAD_PER_COUNT,
        }
    }
    fn limits(&self) -> PanTiltLimits {
        LIMITS
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
}

impl StereoCamera for MockCamera {
    fn format(&self) -> ImageFormat {
        self.0.borrow().format
    }
    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), ErrorKind> {
        self.capture(CameraSide::Left, roi, left)?;
        self.capture(CameraSide::Right, roi, right)
    }
    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        if !roi.fits(&w.format) || out.len() < roi.pixels() {
            return Err(ErrorKind::OutOfRange);
        }
        w.render(side, roi, out);
        if roi == w.format.full_frame() {
            let frame = out[..roi.pixels()].to_vec();
            w.frames.push((side, frame));
        }
        Ok(())
    }
}

impl RoverLeds for MockLeds {
    fn count(&self) -> u8 {
        self.0.borrow().layout.len() as u8
    }
    fn set(&mut self, mask: u8) -> Result<(), ErrorKind> {
        self.0.borrow_mut().leds_on = mask;
        Ok(())
    }
}

impl RoverDrive for MockDrive {
    fn start_turn(&mut self, angle: f32) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        w.drive_commands += 1;
        let end = w.now + hal::Duration::from_micros((angle.abs() / 0.3 * 1e6) as u64 + 1);
        w.motion = Some((true, angle, end));
        Ok(())
    }
    fn start_drive(&mut self, distance: f32) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        w.drive_commands += 1;
        let end = w.now + hal::Duration::from_micros((distance.abs() / 0.1 * 1e6) as u64 + 1);
        w.motion = Some((false, distance, end));
        Ok(())
    }
    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        let mut w = self.0.borrow_mut();
        if let Some(f) = w.drive_fault {
            return Ok(DriveStatus::Faulted(f));
        }
        w.finish_motion();
        Ok(match w.motion {
            Some((_, amount, _)) => DriveStatus::Moving { remaining: amount },
            None => DriveStatus::Idle,
        })
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        self.0.borrow_mut().motion = None;
        Ok(())
    }
}

impl Tether for MockTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        let w = self.0.borrow();
        let start = 3.0;
        let payout = start + w.travelled_m;
        let snagged = w
            .faults
            .tether_snag_at_m
            .is_some_and(|s| w.travelled_m >= s);
        Ok(TetherReading {
            payout_m: payout,
            tension_n: if snagged { 45.0 } else { 2.0 },
        })
    }
    fn max_length_m(&self) -> f32 {
        40.0
    }
}

/// Mass memory backed by a map.
pub struct MockMemory {
    pub objects: HashMap<u32, (Vec<u8>, u32, bool)>,
    pub capacity: u32,
}

impl ErrorType for MockMemory {
    type Error = ErrorKind;
}

impl MockMemory {
    pub fn new(capacity: u32) -> Self {
        Self {
            objects: HashMap::new(),
            capacity,
        }
    }
    fn used(&self) -> u32 {
        self.objects
            .values()
            .map(|(d, cap, sealed)| if *sealed { d.len() as u32 } else { *cap })
            .sum()
    }
}

impl MassMemory for MockMemory {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), ErrorKind> {
        if self.objects.contains_key(&id.0) {
            return Err(ErrorKind::Busy);
        }
        if self.used() + capacity > self.capacity {
            return Err(ErrorKind::Full);
        }
        self.objects.insert(id.0, (Vec::new(), capacity, false));
        Ok(())
    }
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        let (d, cap, _) = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        if d.len() + data.len() > *cap as usize {
            return Err(ErrorKind::Full);
        }
        d.extend_from_slice(data);
        Ok(())
    }
    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        let o = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        o.2 = true;
        Ok(())
    }
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let (d, _, _) = self.objects.get(&id.0).ok_or(ErrorKind::NotFound)?;
        let start = (offset as usize).min(d.len());
        let n = buf.len().min(d.len() - start);
        buf[..n].copy_from_slice(&d[start..start + n]);
        Ok(n)
    }
    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        self.objects
            .get(&id.0)
            .map(|o| o.0.len() as u32)
            .ok_or(ErrorKind::NotFound)
    }
    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.objects
            .remove(&id.0)
            .map(|_| ())
            .ok_or(ErrorKind::NotFound)
    }
    fn free_bytes(&mut self) -> u32 {
        self.capacity - self.used()
    }
    fn capacity_bytes(&self) -> u32 {
        self.capacity
    }
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        let above = after.map_or(0, |id| u64::from(id.0) + 1);
        Ok(self
            .objects
            .keys()
            .filter(|&&k| u64::from(k) >= above)
            .min()
            .map(|&k| ObjectId(k)))
    }
}

/// The lander's end of the radio: bytes up and down, with a per-poll downlink credit.
pub struct MockLink {
    pub up: VecDeque<u8>,
    pub down: Vec<u8>,
    pub credit: usize,
    pub credit_per_poll: usize,
}

impl ErrorType for MockLink {
    type Error = ErrorKind;
}

impl Link for MockLink {
    fn writable(&mut self) -> usize {
        self.credit
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, ErrorKind> {
        let n = bytes.len().min(self.credit);
        self.down.extend_from_slice(&bytes[..n]);
        self.credit -= n;
        Ok(n)
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let n = buf.len().min(self.up.len());
        for b in buf.iter_mut().take(n) {
            *b = self.up.pop_front().unwrap();
        }
        Ok(n)
    }
}

pub type Hw = Hardware<
    MockPanTilt,
    MockCamera,
    MockLeds,
    MockDrive,
    MockTether,
    MockMemory,
    sim_hw::SimNvMemory,
    MockLink,
>;

pub fn hardware(world: &Shared, memory_bytes: u32, credit_per_poll: usize) -> Hw {
    Hardware::new(
        MockPanTilt(world.clone()),
        MockCamera(world.clone()),
        MockLeds(world.clone()),
        MockDrive(world.clone()),
        MockTether(world.clone()),
        MockMemory::new(memory_bytes),
        sim_hw::SimNvMemory::default(),
        MockLink {
            up: VecDeque::new(),
            down: Vec::new(),
            credit: credit_per_poll,
            credit_per_poll,
        },
    )
}

/// The 64 × 48, 12-bit frames of the command and activity tests (small, so a survey is quick).
pub const TINY_FORMAT: ImageFormat = ImageFormat {
    width: 64,
    height: 48,
    bits: 12,
};

/// A world with the rover 5 m east of the lander heading east (where the command and downlink
/// tests keep it), its hardware (`memory_bytes` of mass memory, `credit_per_poll` link bytes a
/// poll) and a fresh ground station.
pub fn rover_at_5_m(
    format: ImageFormat,
    memory_bytes: u32,
    credit_per_poll: usize,
) -> (Shared, Hw, Ground) {
    let world = World::new(
        format,
        RoverTruth {
            x: 5.0,
            y: 0.0,
            heading: 0.0,
        },
    );
    let hw = hardware(&world, memory_bytes, credit_per_poll);
    (world, hw, Ground::new())
}

/// The lander's default configuration with the test key and layout.
pub fn config() -> LanderConfig {
    let mut c = LanderConfig::new(lander::config::default_layout().unwrap());
    c.ack_timeout = hal::Duration::from_secs(2);
    c
}

/// A minimal ground station: authenticates telecommands, decodes telemetry, reassembles images.
pub struct Ground {
    pub creator: TelecommandCreator,
    /// The key the creator signs with (kept to continue above the lander's floor).
    pub key: AuthKey,
    pub deframer: Deframer,
    pub telemetry: Vec<Telemetry>,
    pub receptions: HashMap<u32, (ImageReception, Vec<u8>)>,
    pub images: HashMap<u32, (protocol::ImageManifest, Vec<u8>)>,
    /// Probability of dropping a frame in each direction, and of flipping one bit in a frame.
    pub loss: f64,
    pub bit_error: f64,
    pub rng: Rng,
    pub frames_lost: u32,
}

impl Ground {
    pub fn new() -> Self {
        Self {
            creator: TelecommandCreator::new(AuthKey::test_key(), 1),
            key: AuthKey::test_key(),
            deframer: Deframer::new(),
            telemetry: Vec::new(),
            receptions: HashMap::new(),
            images: HashMap::new(),
            loss: 0.0,
            bit_error: 0.0,
            rng: Rng(12345),
            frames_lost: 0,
        }
    }

    /// Encodes, authenticates and frames a telecommand.
    pub fn frame(&mut self, tc: &Telecommand, now: Instant) -> Vec<u8> {
        let mut packet = [0u8; protocol::MTU];
        let n = self
            .creator
            .emit(
                protocol::MissionTime::from_micros(now.micros),
                tc,
                &mut packet,
            )
            .unwrap();
        let mut framed = vec![0u8; protocol::MAX_FRAME_LEN];
        let m = frame_packet(&packet[..n], &mut framed).unwrap();
        framed.truncate(m);
        framed
    }

    /// Sends a telecommand over the (possibly lossy) uplink.
    pub fn send(&mut self, link: &mut MockLink, tc: &Telecommand, now: Instant) {
        let mut framed = self.frame(tc, now);
        if self.rng.uniform() < self.loss {
            self.frames_lost += 1;
            return;
        }
        self.corrupt(&mut framed);
        link.up.extend(framed);
    }

    fn corrupt(&mut self, frame: &mut [u8]) {
        if self.rng.uniform() < self.bit_error && frame.len() > 2 {
            let i = (self.rng.next_u64() as usize) % (frame.len() - 1);
            frame[i] ^= 1 << (self.rng.next_u64() % 8);
        }
    }

    /// Takes the downlinked bytes (with loss and bit errors per frame) and reacts: stores
    /// chunks, acknowledges complete images, asks for missing chunks when an image is
    /// announced again.
    pub fn receive(&mut self, link: &mut MockLink, now: Instant) {
        let bytes = std::mem::take(&mut link.down);
        link.credit = link.credit_per_poll;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let mut current = Vec::new();
        for b in bytes {
            current.push(b);
            if b == 0 {
                frames.push(std::mem::take(&mut current));
            }
        }
        link.down = current; // a part-frame waits for the rest
        let mut packets = Vec::new();
        for mut f in frames {
            if self.rng.uniform() < self.loss {
                self.frames_lost += 1;
                continue;
            }
            self.corrupt(&mut f);
            self.deframer.feed(&f, |e| {
                if let DeframeEvent::Frame(p) = e {
                    packets.push(p.to_vec());
                }
            });
        }
        for p in packets {
            let Ok((_, tm)) = parse_telemetry(&p) else {
                continue;
            };
            self.react(&tm, link, now);
            self.telemetry.push(tm);
        }
    }

    fn react(&mut self, tm: &Telemetry, link: &mut MockLink, now: Instant) {
        match tm {
            // After a reset the lander refuses counters up to its persisted ceiling, which
            // housekeeping reports: continue above it.
            Telemetry::Housekeeping(h)
                if self
                    .creator
                    .next_counter()
                    .is_some_and(|next| next <= h.last_command_counter) =>
            {
                self.creator =
                    TelecommandCreator::new(self.key.clone(), h.last_command_counter + 1);
            }
            Telemetry::ImageManifest(m) => {
                if self.images.contains_key(&m.image_id) {
                    self.send(
                        link,
                        &Telecommand::AcknowledgeImage {
                            image_id: m.image_id,
                        },
                        now,
                    );
                    return;
                }
                if let Some((rx, _)) = self.receptions.get(&m.image_id) {
                    // Announced again: the lander is waiting, so ask for what is missing.
                    let request = rx.retransmission_request();
                    self.send(link, &Telecommand::RequestRetransmission(request), now);
                    return;
                }
                let rx = ImageReception::new(*m).unwrap();
                self.receptions
                    .insert(m.image_id, (rx, vec![0u8; m.byte_len as usize]));
            }
            Telemetry::ImageChunk(c) => {
                let Some((rx, buf)) = self.receptions.get_mut(&c.image_id) else {
                    return;
                };
                let Ok(true) = rx.accept(c, buf) else { return };
                if let Ok(bytes) = rx.finish(buf) {
                    let manifest = *rx.manifest();
                    let bytes = bytes.to_vec();
                    self.receptions.remove(&c.image_id);
                    self.images.insert(c.image_id, (manifest, bytes));
                    self.send(
                        link,
                        &Telecommand::AcknowledgeImage {
                            image_id: c.image_id,
                        },
                        now,
                    );
                }
            }
            _ => {}
        }
    }

    pub fn acks(&self) -> Vec<protocol::CommandAck> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::CommandAck(a) => Some(*a),
                _ => None,
            })
            .collect()
    }

    pub fn events(&self) -> Vec<protocol::Event> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::Event(e) => Some(e.clone()),
                _ => None,
            })
            .collect()
    }

    pub fn fixes(&self) -> Vec<protocol::PoseFix> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::PoseFix(f) => Some(*f),
                _ => None,
            })
            .collect()
    }
}

/// Runs lander and ground for `polls` steps of `step_ms`, or until `done` says so.
pub fn run(
    lander: &mut Lander<'_>,
    hw: &mut Hw,
    world: &Shared,
    ground: &mut Ground,
    step_ms: u64,
    polls: usize,
    mut done: impl FnMut(&Lander<'_>, &Ground) -> bool,
) -> usize {
    for i in 0..polls {
        let now = world.borrow().now;
        lander.poll(hw, now);
        ground.receive(&mut hw.link, now);
        if done(lander, ground) {
            return i;
        }
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(step_ms);
    }
    polls
}
