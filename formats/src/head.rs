//! The kinematic model of the stereo head on its pan-tilt unit, and the calibration file.
//!
//! This is the model every ground stage shares (paper, section 2; DESIGN sections 3 and 8): two
//! pinhole cameras with known intrinsics K, the right camera at `left_from_right` in the left
//! camera's frame, and a pan-tilt chain
//!
//! ```text
//! site_from_left(pan, tilt) = R_pan(pan) · R_tilt(tilt) · site_from_left_at_zero
//! ```
//!
//! where `R_pan` rotates about z of the site frame S (the pan axis, through the origin) and
//! `R_tilt` rotates about the tilt axis, a line in S given at encoder zero which the pan rotation
//! carries along. Both rotations are right-handed, so positive pan turns the view to the left and
//! positive tilt (about a tilt axis along +y) looks down.
//!
//! Calibration recovers `site_from_left_at_zero`, the tilt axis and `left_from_right`; the file
//! type [`crate::calibration::CalibrationFile`] ("robust-calibration/1") carries them to the other
//! stages and up the link.

use nalgebra::{Isometry3, Matrix3, Point2, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The `format` string of the calibration file [`crate::calibration`] reads and writes (here because
/// [`HeadModelError::UnknownFormat`] names it).
pub const CALIBRATION_FORMAT: &str = "robust-calibration/1";

/// Pinhole intrinsics of one camera (both cameras of the head share them), in pixels, with (0, 0)
/// the centre of the top-left pixel. Field names are those of the `camera` object in the survey
/// and calibration files.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, in pixels.
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point, u.
    pub cx: f64,
    /// Principal point, v.
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Square-pixel intrinsics with the principal point at the image centre and the given
    /// horizontal field of view in degrees (23° at 1024 px gives f ≈ 2517 px).
    pub fn from_fov(width: u32, height: u32, fov_deg: f64) -> CameraIntrinsics {
        let fx = 0.5 * f64::from(width) / (0.5 * fov_deg.to_radians()).tan();
        CameraIntrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * (f64::from(width) - 1.0),
            cy: 0.5 * (f64::from(height) - 1.0),
        }
    }

    /// The 3 × 3 calibration matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, 0.0, self.cx, //
            0.0, self.fy, self.cy, //
            0.0, 0.0, 1.0,
        )
    }

    /// K⁻¹ in closed form.
    pub fn k_inverse(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Projects a point given in the camera frame (x right, y down, z forward) to pixels, or
    /// `None` when it is not in front of the camera.
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if p_camera.z <= f64::EPSILON {
            return None;
        }
        Some(Point2::new(
            self.fx * p_camera.x / p_camera.z + self.cx,
            self.fy * p_camera.y / p_camera.z + self.cy,
        ))
    }

    /// Normalised image coordinates (x/z, y/z) of a pixel: the direction of its ray at depth 1.
    pub fn normalised(&self, pixel: &Point2<f64>) -> Point2<f64> {
        Point2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// The viewing direction of pixel (u, v) in the camera frame, with z = 1 (not unit length):
    /// the renderer's ray, without the normalisation of [`CameraIntrinsics::ray`].
    pub fn ray_at_unit_depth(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Unit direction of the ray through a pixel, in the camera frame.
    pub fn ray(&self, pixel: &Point2<f64>) -> Unit<Vector3<f64>> {
        let n = self.normalised(pixel);
        Unit::new_normalize(Vector3::new(n.x, n.y, 1.0))
    }

    /// Whether a pixel position lies inside the image (pixel centres run from 0 to width − 1).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= f64::from(self.width) - 0.5
            && pixel.y <= f64::from(self.height) - 0.5
    }

    /// Checks the values are usable: positive size and focal lengths, finite principal point.
    pub fn validate(&self) -> Result<(), HeadModelError> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite();
        if ok {
            Ok(())
        } else {
            Err(HeadModelError::Invalid(format!(
                "camera intrinsics must have positive size and focal lengths and finite principal \
                 point, got {self:?}"
            )))
        }
    }
}

/// The tilt axis: a line in the site frame S at encoder zero (the pan rotation carries it along).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TiltAxis {
    /// Unit direction of the axis; positive tilt is a right-handed rotation about it.
    pub direction: Unit<Vector3<f64>>,
    /// A point on the axis, in metres in S.
    pub point: Point3<f64>,
}

impl TiltAxis {
    /// The rigid motion of a right-handed rotation by `angle` about this line.
    pub fn rotation(&self, angle: f64) -> Isometry3<f64> {
        rotation_about_line(&self.point, &self.direction, angle)
    }
}

/// A right-handed rotation by `angle` about the line through `point` along `direction`.
pub fn rotation_about_line(
    point: &Point3<f64>,
    direction: &Unit<Vector3<f64>>,
    angle: f64,
) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_axis_angle(direction, angle);
    // x ↦ p + R (x − p): the translation is p − R p.
    let translation = point.coords - rotation * point.coords;
    Isometry3::from_parts(Translation3::from(translation), rotation)
}

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

/// The stereo head on its pan-tilt unit: the complete extrinsic model (DESIGN section 3).
#[derive(Clone, Debug, PartialEq)]
pub struct HeadModel {
    /// Intrinsics shared by both cameras; known and fixed.
    pub camera: CameraIntrinsics,
    /// Pose of the right camera in the left camera's frame; its translation's length is the
    /// baseline.
    pub left_from_right: Isometry3<f64>,
    /// Pose of the left camera in S at encoder zero (pan = tilt = 0).
    pub site_from_left_at_zero: Isometry3<f64>,
    /// The tilt axis at encoder zero, in S.
    pub tilt_axis: TiltAxis,
    /// Height of the head above the nominal ground (defines the origin of S), metres.
    pub head_height_m: f64,
}

/// The name the design documents use for the same model.
pub type PanTiltModel = HeadModel;

impl HeadModel {
    /// Baseline length: the distance between the two camera centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.left_from_right.translation.vector.norm()
    }

    /// The rigid motion of the pan-tilt unit at the given encoder angles, acting on S:
    /// `R_pan(pan) · R_tilt(tilt)`.
    pub fn site_from_head_motion(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        pan_rotation(pan) * self.tilt_axis.rotation(tilt)
    }

    /// Pose of the left camera in S at the given encoder angles (radians).
    pub fn site_from_left(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_head_motion(pan, tilt) * self.site_from_left_at_zero
    }

    /// Pose of the right camera in S at the given encoder angles (radians).
    pub fn site_from_right(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_left(pan, tilt) * self.left_from_right
    }

    /// Pose of either camera in S at the given encoder angles (radians).
    pub fn site_from_camera(&self, side: Side, pan: f64, tilt: f64) -> Isometry3<f64> {
        match side {
            Side::Left => self.site_from_left(pan, tilt),
            Side::Right => self.site_from_right(pan, tilt),
        }
    }

    /// Projects a point of S into one camera at (pan, tilt); `None` behind it. The pixel may lie
    /// off the sensor (check with [`CameraIntrinsics::contains`]). The simulator's projection:
    /// the inverse pose applied to the point, where [`HeadModel::project_left`] uses
    /// `inverse_transform_point` (the two may differ in the last bits).
    pub fn project(
        &self,
        side: Side,
        pan: f64,
        tilt: f64,
        p_site: &Point3<f64>,
    ) -> Option<Point2<f64>> {
        let camera_from_site = self.site_from_camera(side, pan, tilt).inverse();
        self.camera.project(&(camera_from_site * p_site))
    }

    /// Projects a point of S into the left image at the given encoder angles.
    pub fn project_left(&self, pan: f64, tilt: f64, p_site: &Point3<f64>) -> Option<Point2<f64>> {
        let p_left = self
            .site_from_left(pan, tilt)
            .inverse_transform_point(p_site);
        self.camera.project(&p_left)
    }

    /// Projects a point of S into the right image at the given encoder angles.
    pub fn project_right(&self, pan: f64, tilt: f64, p_site: &Point3<f64>) -> Option<Point2<f64>> {
        let p_right = self
            .site_from_right(pan, tilt)
            .inverse_transform_point(p_site);
        self.camera.project(&p_right)
    }

    /// The pan axis (z of S) expressed in the left camera frame at encoder zero: the gauge-free
    /// way to compare it with the truth (DESIGN section 3).
    pub fn pan_axis_in_left_at_zero(&self) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(self.site_from_left_at_zero.rotation.inverse() * Vector3::z())
    }

    /// The tilt axis direction expressed in the left camera frame at encoder zero.
    pub fn tilt_axis_in_left_at_zero(&self) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(
            self.site_from_left_at_zero.rotation.inverse() * *self.tilt_axis.direction,
        )
    }

    /// The essential matrix E with `x_leftᵀ E x_right = 0` for normalised image coordinates of
    /// the same point in the left and right image.
    pub fn essential_left_right(&self) -> Matrix3<f64> {
        let t = self.left_from_right.translation.vector;
        let r = self.left_from_right.rotation.to_rotation_matrix();
        t.cross_matrix() * r.matrix()
    }

    /// The fundamental matrix F with `m_leftᵀ F m_right = 0` for pixel coordinates.
    pub fn fundamental_left_right(&self) -> Matrix3<f64> {
        let k_inv = self.camera.k_inverse();
        k_inv.transpose() * self.essential_left_right() * k_inv
    }

    /// Re-expresses the model in the site frame as DESIGN section 3 defines it: keeps z along the
    /// pan axis, puts the origin `head_height_m` below the point of the pan axis closest to the
    /// tilt axis, and turns x to the left camera's optical axis at encoder zero made
    /// perpendicular to z. An estimate in any frame with z along the pan axis becomes comparable
    /// with the truth after this.
    pub fn in_canonical_site_frame(&self) -> Result<HeadModel, HeadModelError> {
        let d = self.tilt_axis.direction.into_inner();
        let p = self.tilt_axis.point.coords;
        // Closest point on the z axis to the tilt line: minimise |(0,0,s) − p − u d| over s, u.
        let dz = d.z;
        let denom = 1.0 - dz * dz;
        if denom < 1e-9 {
            return Err(HeadModelError::Invalid(
                "the tilt axis is parallel to the pan axis, so the site frame is undefined".into(),
            ));
        }
        let pz_along_d = p.dot(&d);
        let s = (p.z - dz * pz_along_d) / denom;

        let optical_axis = self.site_from_left_at_zero.rotation * Vector3::z();
        let horizontal = Vector3::new(optical_axis.x, optical_axis.y, 0.0);
        if horizontal.norm() < 1e-9 {
            return Err(HeadModelError::Invalid(
                "the left optical axis at encoder zero is along the pan axis, so x of the site \
                 frame is undefined"
                    .into(),
            ));
        }
        let heading = horizontal.y.atan2(horizontal.x);
        // new_from_old: rotate by −heading about z, then shift along z.
        let new_from_old = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.head_height_m - s),
            UnitQuaternion::identity(),
        ) * pan_rotation(-heading);
        Ok(HeadModel {
            camera: self.camera,
            left_from_right: self.left_from_right,
            site_from_left_at_zero: new_from_old * self.site_from_left_at_zero,
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(new_from_old.rotation * d),
                point: new_from_old * self.tilt_axis.point,
            },
            head_height_m: self.head_height_m,
        })
    }
}

/// The pan rotation: right-handed about z of S through its origin.
pub fn pan_rotation(pan: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pan),
    )
}

/// Errors of the head model and its file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HeadModelError {
    /// The file could not be read or written.
    #[error("calibration file {path}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The text is not valid JSON or lacks a field.
    #[error("calibration file")]
    Json(#[from] serde_json::Error),
    /// The `format` field is missing or names a version this reader does not know.
    #[error(
        "calibration file has format {found:?}, but this reader only knows {CALIBRATION_FORMAT:?}"
    )]
    UnknownFormat {
        /// What the file declares (empty when it has no `format` field).
        found: String,
    },
    /// A value is out of range or inconsistent.
    #[error("calibration: {0}")]
    Invalid(String),
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use std::f64::consts::FRAC_PI_2;

    pub(crate) fn camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 1024,
            height: 1024,
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        }
    }

    /// A head with the left camera at 1.5 m looking along +x, right camera 0.5 m to its right.
    pub(crate) fn level_head() -> HeadModel {
        // Camera frame (x right, y down, z forward) → S (x forward, y left, z up).
        let site_from_camera_axes = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        HeadModel {
            camera: camera(),
            left_from_right: Isometry3::translation(0.5, 0.0, 0.0),
            site_from_left_at_zero: Isometry3::from_parts(
                Translation3::new(0.1, 0.25, 1.5),
                UnitQuaternion::from_rotation_matrix(&site_from_camera_axes),
            ),
            tilt_axis: TiltAxis {
                direction: Vector3::y_axis(),
                point: Point3::new(0.0, 0.0, 1.5),
            },
            head_height_m: 1.5,
        }
    }

    #[test]
    fn positive_pan_turns_the_view_left_and_positive_tilt_looks_down() {
        let head = level_head();
        let forward = |pan, tilt| head.site_from_left(pan, tilt).rotation * Vector3::z();
        let f0 = forward(0.0, 0.0);
        assert!((f0 - Vector3::x()).norm() < 1e-12);
        let f_pan = forward(0.3, 0.0);
        assert!(f_pan.y > 0.29, "pan left gives +y component, got {f_pan}");
        let f_tilt = forward(0.0, 0.3);
        assert!(
            f_tilt.z < -0.29,
            "tilt down gives −z component, got {f_tilt}"
        );
        // The camera centre moves on a circle about the tilt axis.
        let c = head.site_from_left(0.0, FRAC_PI_2).translation.vector;
        assert!(
            (c - Vector3::new(0.0, 0.25, 1.5 - 0.1)).norm() < 1e-12,
            "{c}"
        );
    }

    #[test]
    fn projection_round_trips_through_ray() {
        let head = level_head();
        let p = Point3::new(6.0, 0.4, 0.1);
        let m = head.project_left(0.05, 0.2, &p).unwrap();
        let ray_left = head.site_from_left(0.05, 0.2).rotation * head.camera.ray(&m).into_inner();
        let to_p =
            (p - Point3::from(head.site_from_left(0.05, 0.2).translation.vector)).normalize();
        assert!((ray_left - to_p).norm() < 1e-12);
    }

    #[test]
    fn fundamental_matrix_vanishes_on_projected_points() {
        let mut head = level_head();
        head.left_from_right = Isometry3::from_parts(
            Translation3::new(0.49, 0.01, 0.02),
            UnitQuaternion::from_euler_angles(0.01, -0.17, 0.02),
        );
        let f = head.fundamental_left_right();
        let scale = f.norm();
        for p in [Point3::new(5.0, -1.0, 0.0), Point3::new(9.0, 0.7, 0.3)] {
            let ml = head.project_left(0.0, 0.1, &p).unwrap();
            let mr = head.project_right(0.0, 0.1, &p).unwrap();
            let r = ml.to_homogeneous().dot(&(f * mr.to_homogeneous())) / scale;
            assert!(r.abs() < 1e-12, "epipolar residual {r}");
        }
    }

    #[test]
    fn canonical_site_frame_is_invariant_to_a_gauge_change() {
        let head = level_head().in_canonical_site_frame().unwrap();
        // Move the whole model by a rotation about z and a shift along z: same canonical form.
        let gauge = Isometry3::translation(0.0, 0.0, 0.7) * pan_rotation(0.4);
        let moved = HeadModel {
            site_from_left_at_zero: gauge * head.site_from_left_at_zero,
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(gauge.rotation * *head.tilt_axis.direction),
                point: gauge * head.tilt_axis.point,
            },
            ..head.clone()
        };
        let back = moved.in_canonical_site_frame().unwrap();
        let a = back.site_from_left(0.2, 0.3);
        let b = head.site_from_left(0.2, 0.3);
        assert!((a.to_homogeneous() - b.to_homogeneous()).amax() < 1e-12);
    }
}
