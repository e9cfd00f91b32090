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
    Telecommand, TelecommandCreator, Telemetry, TelemetryVerifier, TiltAxis, frame_packet,
};

/// The bytes of `AuthKey::test_key()` (0, 1, ..., 31), for a ground that re-creates its key.
pub const TEST_KEY_BYTES: [u8; protocol::KEY_LEN] = {
    let mut k = [0u8; protocol::KEY_LEN];
    let mut i = 0;
    while i < protocol::KEY_LEN {
        k[i] = i as u8;
        i += 1;
    }
    k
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

mod devices;
mod ground;
mod world;

pub use devices::*;
pub use ground::*;
pub use world::*;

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
