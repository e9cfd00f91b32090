//! Value types shared by telecommands and telemetry (DESIGN section 3: SI units, radians,
//! right-handed frames, `a_from_b` transforms). `f32` throughout: the lander computes in `f32`
//! and f32 resolves 20 m to about 2 µm.

use serde::{Deserialize, Serialize};

/// Mission time: microseconds since the lander's clock epoch (power-on), the same unit as the
/// `hal` clock. Sent big-endian as 8 bytes in every secondary header.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct MissionTime {
    /// Microseconds since the epoch.
    pub micros: u64,
}

impl MissionTime {
    /// The time `micros` microseconds after the epoch.
    pub const fn from_micros(micros: u64) -> Self {
        Self { micros }
    }

    /// Seconds since the epoch.
    pub fn as_secs_f64(self) -> f64 {
        self.micros as f64 * 1e-6
    }
}

/// A pan and tilt angle pair in radians: encoder readings or commanded angles (DESIGN section 3:
/// positive pan turns the view left, positive tilt looks down).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PanTilt {
    /// Pan, radians.
    pub pan: f32,
    /// Tilt, radians.
    pub tilt: f32,
}

/// One camera of the stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Camera {
    /// The left (reference) camera.
    Left,
    /// The right camera, at `left_from_right` in the left camera frame.
    Right,
}

/// Which cameras a capture uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CameraSelection {
    /// Left only.
    Left,
    /// Right only.
    Right,
    /// Both, as a stereo pair (two images sharing one pair id).
    Both,
}

/// A planar rover pose in the site frame S: position in metres, heading in radians about +z
/// from +x.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarPose {
    /// x in S, metres.
    pub x: f32,
    /// y in S, metres.
    pub y: f32,
    /// Heading, radians, counter-clockwise from +x.
    pub heading: f32,
}

/// A rigid transform `a_from_b`: `p_a = rotation · p_b + translation_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidTransform {
    /// Rotation matrix, row-major (rows of 3), orthonormal.
    pub rotation: [[f32; 3]; 3],
    /// Translation, metres.
    pub translation_m: [f32; 3],
}

impl RigidTransform {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation_m: [0.0; 3],
    };
}

/// Pinhole intrinsics of one camera (both cameras share them), pixels, (0, 0) at the centre of
/// the top-left pixel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width, pixels.
    pub width: u16,
    /// Image height, pixels.
    pub height: u16,
    /// Focal length along u, pixels.
    pub fx: f32,
    /// Focal length along v, pixels.
    pub fy: f32,
    /// Principal point u, pixels.
    pub cx: f32,
    /// Principal point v, pixels.
    pub cy: f32,
}

/// The tilt axis at encoder zero, in the site frame S (the pan rotation carries it along).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TiltAxis {
    /// Unit direction, right-handed rotation sense for positive tilt.
    pub direction: [f32; 3],
    /// A point on the axis, metres.
    pub point_m: [f32; 3],
}

/// The head calibration the ground uplinks (DESIGN section 8, `robust-calibration/1`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Intrinsics shared by both cameras.
    pub camera: CameraIntrinsics,
    /// Right camera in the left camera frame.
    pub left_from_right: RigidTransform,
    /// Left camera in S at pan = tilt = 0.
    pub site_from_left_at_zero: RigidTransform,
    /// Tilt axis in S at encoder zero.
    pub tilt_axis: TiltAxis,
}
