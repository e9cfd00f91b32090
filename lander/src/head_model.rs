//! The stereo head's geometry as the lander knows it (DESIGN section 3): camera intrinsics, the
//! relative pose of the two cameras and the pan-tilt chain
//! `site_from_left(pan, tilt) = R_pan(pan) · R_tilt(tilt) · site_from_left_at_zero`.
//!
//! The ground computes these from the survey images and uplinks them ("set calibration"); the
//! lander uses them to aim the head at the rover, to pair LED spots across the two images with
//! the epipolar constraint and to triangulate them into the site frame S (paper section 1.2).
//! Everything is `f32`: at 20 m one ulp is a few micrometres, far below the stereo error.

use hal::{PanTilt, PanTiltLimits};
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

/// Iterations of [`HeadModel::aim_at`]; each one roughly squares the pointing error.
pub const AIM_ITERATIONS: usize = 8;

/// Smallest accepted baseline, metres: below it triangulation is meaningless.
pub const MIN_BASELINE_M: f32 = 0.01;

/// Tolerance on the orthonormality of uplinked rotations (max |RᵀR − I| entry).
pub const ROTATION_TOLERANCE: f32 = 1e-3;

/// Pinhole intrinsics of both cameras, pixels; (0, 0) is the centre of the top-left pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f32,
    /// Focal length along v, pixels.
    pub fy: f32,
    /// Principal point u, pixels.
    pub cx: f32,
    /// Principal point v, pixels.
    pub cy: f32,
}

/// Which camera of the pair a pixel belongs to.
pub use hal::CameraSide;

/// Why an uplinked head calibration was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CalibrationError {
    /// A value is NaN or infinite.
    NotFinite,
    /// A focal length is not positive.
    BadFocalLength,
    /// A rotation matrix is not orthonormal with determinant +1.
    NotARotation,
    /// The tilt axis direction has zero length.
    ZeroTiltAxis,
    /// The cameras are closer than [`MIN_BASELINE_M`].
    BaselineTooShort,
}

/// The whole head model: what the lander needs to go from pixels and encoder angles to S.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadModel {
    /// Intrinsics of both cameras (the same model is used for left and right).
    pub intrinsics: Intrinsics,
    /// Pose of the right camera in the left camera's frame.
    pub left_from_right: Isometry3<f32>,
    /// Pose of the left camera in S at encoder zero.
    pub site_from_left_at_zero: Isometry3<f32>,
    /// Tilt axis direction in S at encoder zero (unit).
    pub tilt_axis_direction: Unit<Vector3<f32>>,
    /// A point of the tilt axis in S at encoder zero, metres.
    pub tilt_axis_point: Point3<f32>,
}

/// Builds an isometry from a row-major rotation and a translation, checking both.
pub fn isometry_from_parts(
    rotation_row_major: [[f32; 3]; 3],
    translation: [f32; 3],
) -> Result<Isometry3<f32>, CalibrationError> {
    let all_finite = rotation_row_major.iter().flatten().all(|v| v.is_finite())
        && translation.iter().all(|v| v.is_finite());
    if !all_finite {
        return Err(CalibrationError::NotFinite);
    }
    let r = Matrix3::from_row_iterator(rotation_row_major.iter().flatten().copied());
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
        return Err(CalibrationError::NotARotation);
    }
    let rotation = quaternion_from_rotation(&r).ok_or(CalibrationError::NotARotation)?;
    Ok(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        rotation,
    ))
}

/// Iterations refining [`quaternion_from_rotation`]'s closed form towards the nearest rotation.
pub const ROTATION_REFINE_ITERATIONS: usize = 8;

/// The unit quaternion of a rotation matrix, in closed form (Shepperd's method, from the
/// largest of the trace and the diagonal) refined by at most [`ROTATION_REFINE_ITERATIONS`]
/// steps towards the nearest rotation, or `None` when an entry or the result is not finite.
///
/// Replaces nalgebra's `UnitQuaternion::from_matrix`, which iterates until convergence with no
/// cap and never returns for a NaN, infinite or huge entry. For a matrix within
/// [`ROTATION_TOLERANCE`] of a rotation the result is the nearest rotation to float precision.
pub fn quaternion_from_rotation(r: &Matrix3<f32>) -> Option<UnitQuaternion<f32>> {
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let guess = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    if !guess.coords.iter().all(|v| v.is_finite()) {
        return None;
    }
    // A few capped steps towards the nearest rotation, from the closed form (which is off by
    // up to ~3× the matrix's own error); `max_iter` 0 would mean "until convergence".
    let nearest = Rotation3::from_matrix_eps(
        r,
        f32::EPSILON,
        ROTATION_REFINE_ITERATIONS,
        guess.to_rotation_matrix(),
    );
    let q = UnitQuaternion::from_rotation_matrix(&nearest);
    q.coords.iter().all(|v| v.is_finite()).then_some(q)
}

impl HeadModel {
    /// Checks and assembles a model.
    pub fn new(
        intrinsics: Intrinsics,
        left_from_right: Isometry3<f32>,
        site_from_left_at_zero: Isometry3<f32>,
        tilt_axis_direction: Vector3<f32>,
        tilt_axis_point: Point3<f32>,
    ) -> Result<Self, CalibrationError> {
        let k = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy];
        if !k.iter().all(|v| v.is_finite())
            || !tilt_axis_direction.iter().all(|v| v.is_finite())
            || !tilt_axis_point.iter().all(|v| v.is_finite())
        {
            return Err(CalibrationError::NotFinite);
        }
        if intrinsics.fx <= 0.0 || intrinsics.fy <= 0.0 {
            return Err(CalibrationError::BadFocalLength);
        }
        let direction =
            Unit::try_new(tilt_axis_direction, 1e-6).ok_or(CalibrationError::ZeroTiltAxis)?;
        if left_from_right.translation.vector.norm() < MIN_BASELINE_M {
            return Err(CalibrationError::BaselineTooShort);
        }
        Ok(Self {
            intrinsics,
            left_from_right,
            site_from_left_at_zero,
            tilt_axis_direction: direction,
            tilt_axis_point,
        })
    }

    /// The stereo baseline, metres.
    pub fn baseline_m(&self) -> f32 {
        self.left_from_right.translation.vector.norm()
    }

    /// Pose of the left camera in S at the given encoder angles.
    pub fn site_from_left(&self, angles: PanTilt) -> Isometry3<f32> {
        let pan = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angles.pan),
        );
        let p = self.tilt_axis_point.coords;
        let tilt = Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity())
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&self.tilt_axis_direction, angles.tilt),
            )
            * Isometry3::from_parts(Translation3::from(-p), UnitQuaternion::identity());
        pan * tilt * self.site_from_left_at_zero
    }

    /// Projects a point given in the left camera frame into `side`'s image; `None` behind the
    /// camera.
    pub fn project(&self, side: CameraSide, p_left: &Point3<f32>) -> Option<(f32, f32)> {
        let p = match side {
            CameraSide::Left => *p_left,
            CameraSide::Right => self.left_from_right.inverse_transform_point(p_left),
        };
        if p.z <= 1e-6 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
    }

    /// The viewing ray of pixel `(u, v)` in its own camera's frame (z = 1).
    pub fn ray(&self, u: f32, v: f32) -> Vector3<f32> {
        let k = &self.intrinsics;
        Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)
    }

    /// Distance in right-image pixels from `right` to the epipolar line of `left`.
    pub fn epipolar_distance_px(&self, left: (f32, f32), right: (f32, f32)) -> f32 {
        // Epipolar plane through both camera centres and the left ray, in the left frame.
        let t = self.left_from_right.translation.vector;
        let ray_l = self.ray(left.0, left.1);
        let normal_left = t.cross(&ray_l);
        // The same plane normal expressed in the right frame: n_r = Rᵀ n_l.
        let n = self
            .left_from_right
            .rotation
            .inverse_transform_vector(&normal_left);
        // Line in right pixel coordinates: n · K⁻¹ (u, v, 1) = 0.
        let k = &self.intrinsics;
        let a = n.x / k.fx;
        let b = n.y / k.fy;
        let c = n.z - n.x * k.cx / k.fx - n.y * k.cy / k.fy;
        let norm = libm::sqrtf(a * a + b * b);
        if norm <= f32::MIN_POSITIVE {
            return f32::INFINITY;
        }
        libm::fabsf(a * right.0 + b * right.1 + c) / norm
    }

    /// Triangulates a left/right pixel pair (midpoint of the closest points of the two rays);
    /// returns the point in the left camera frame, or `None` when the rays are parallel or the
    /// point lies behind either camera.
    pub fn triangulate(&self, left: (f32, f32), right: (f32, f32)) -> Option<Point3<f32>> {
        let d1 = self.ray(left.0, left.1);
        let d2 = self.left_from_right.rotation * self.ray(right.0, right.1);
        let o2 = self.left_from_right.translation.vector;
        // Minimise |s·d1 − (o2 + r·d2)| over s, r.
        let a = d1.dot(&d1);
        let b = d1.dot(&d2);
        let c = d2.dot(&d2);
        let d = d1.dot(&o2);
        let e = d2.dot(&o2);
        let den = a * c - b * b;
        if den <= 1e-12 * a * c {
            return None;
        }
        let s = (d * c - b * e) / den;
        let r = (b * d - a * e) / den;
        if s <= 0.0 || r <= 0.0 {
            return None;
        }
        let p1 = d1 * s;
        let p2 = o2 + d2 * r;
        Some(Point3::from((p1 + p2) * 0.5))
    }

    /// Encoder angles that centre `target_site` (a point in S) between the two cameras' views,
    /// clamped to `limits`.
    pub fn aim_at(&self, target_site: &Point3<f32>, limits: &PanTiltLimits) -> PanTilt {
        let mut angles = PanTilt {
            pan: clamp(0.0, limits.pan_min, limits.pan_max),
            tilt: clamp(0.0, limits.tilt_min, limits.tilt_max),
        };
        for _ in 0..AIM_ITERATIONS {
            let p_left = self
                .site_from_left(angles)
                .inverse_transform_point(target_site);
            let p_right = self.left_from_right.inverse_transform_point(&p_left);
            // Mean horizontal and vertical angle off the optical axes of both cameras.
            let h = 0.5 * (libm::atan2f(p_left.x, p_left.z) + libm::atan2f(p_right.x, p_right.z));
            let v = 0.5 * (libm::atan2f(p_left.y, p_left.z) + libm::atan2f(p_right.y, p_right.z));
            if !h.is_finite() || !v.is_finite() {
                break;
            }
            // A target to the right (x > 0) needs less pan; one below (y > 0) needs more tilt.
            angles.pan = clamp(angles.pan - h, limits.pan_min, limits.pan_max);
            angles.tilt = clamp(angles.tilt + v, limits.tilt_min, limits.tilt_max);
        }
        angles
    }
}

/// `value` limited to `[lo, hi]` (NaN becomes `lo`).
pub fn clamp(value: f32, lo: f32, hi: f32) -> f32 {
    if value >= hi {
        hi
    } else if value >= lo {
        value
    } else {
        lo
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The paper's head: f ≈ 2517 px, 0.5 m baseline, toe-in crossing at ≈ 7.7 m, 1.5 m high.
    pub(crate) fn paper_head() -> HeadModel {
        let k = Intrinsics {
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        };
        let toe = libm::atanf(0.25 / 7.7);
        // Right camera 0.5 m to the right (+x in camera frame), rotated by 2·toe about y.
        let left_from_right = Isometry3::from_parts(
            Translation3::new(0.5, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -2.0 * toe),
        );
        // Camera z (forward) → S x; camera x (right) → S −y; camera y (down) → S −z; toe-in to
        // the right about the camera's y axis.
        let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let cam_to_site = UnitQuaternion::from_matrix(&r)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), toe);
        let site_from_left_at_zero =
            Isometry3::from_parts(Translation3::new(0.0, 0.25, 1.5), cam_to_site);
        HeadModel::new(
            k,
            left_from_right,
            site_from_left_at_zero,
            Vector3::y(),
            Point3::new(0.0, 0.0, 1.5),
        )
        .unwrap()
    }

    #[test]
    fn positive_tilt_looks_down_and_positive_pan_looks_left() {
        let head = paper_head();
        let forward = |a: PanTilt| head.site_from_left(a).rotation * Vector3::z();
        let down = forward(PanTilt {
            pan: 0.0,
            tilt: 0.3,
        });
        assert!(down.z < -0.25, "{down:?}");
        let left = forward(PanTilt {
            pan: 0.3,
            tilt: 0.0,
        });
        assert!(left.y > 0.25, "{left:?}");
    }

    #[test]
    fn triangulation_recovers_a_projected_point_within_a_micrometre_per_metre() {
        let head = paper_head();
        for p in [
            Point3::new(0.3, 0.2, 3.0),
            Point3::new(-1.0, 0.5, 7.7),
            Point3::new(2.0, 1.0, 20.0),
        ] {
            let l = head.project(CameraSide::Left, &p).unwrap();
            let r = head.project(CameraSide::Right, &p).unwrap();
            assert!(head.epipolar_distance_px(l, r) < 1e-2);
            let q = head.triangulate(l, r).unwrap();
            assert!(
                (q - p).norm() < 1e-5 * p.coords.norm() * 20.0,
                "{q:?} vs {p:?}"
            );
        }
    }

    #[test]
    fn epipolar_distance_grows_with_vertical_offset() {
        let head = paper_head();
        let p = Point3::new(0.3, 0.2, 5.0);
        let l = head.project(CameraSide::Left, &p).unwrap();
        let r = head.project(CameraSide::Right, &p).unwrap();
        let d = head.epipolar_distance_px(l, (r.0, r.1 + 3.0));
        assert!((d - 3.0).abs() < 0.1, "{d}");
    }

    #[test]
    fn aim_centres_the_target_between_both_views() {
        let head = paper_head();
        let limits = PanTiltLimits {
            pan_min: -3.1,
            pan_max: 3.1,
            tilt_min: -0.5,
            tilt_max: 1.3,
        };
        for target in [Point3::new(5.0, 2.0, 0.0), Point3::new(-3.0, -12.0, 0.1)] {
            let a = head.aim_at(&target, &limits);
            let p_left = head.site_from_left(a).inverse_transform_point(&target);
            let l = head.project(CameraSide::Left, &p_left).unwrap();
            let r = head.project(CameraSide::Right, &p_left).unwrap();
            let mid_u = 0.5 * (l.0 + r.0);
            let mid_v = 0.5 * (l.1 + r.1);
            assert!(
                (mid_u - 511.5).abs() < 1.0 && (mid_v - 511.5).abs() < 1.0,
                "{l:?} {r:?}"
            );
        }
    }

    #[test]
    fn rejects_a_non_rotation() {
        let bad = isometry_from_parts(
            [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]],
            [0.0; 3],
        );
        assert_eq!(bad, Err(CalibrationError::NotARotation));
        let nan = isometry_from_parts(
            [[f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [0.0; 3],
        );
        assert_eq!(nan, Err(CalibrationError::NotFinite));
    }
}
