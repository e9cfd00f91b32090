//! Rigid-motion geometry for the pan-tilt calibration (paper, section 2.2.1): triangulation of a
//! stereo correspondence, 3-D/3-D alignment (Kabsch, inside RANSAC), camera pose estimation
//! against known 3-D points (robust LM on reprojection error), and the screw axis of a rigid
//! motion, from which the pan and tilt axes are read.

use nalgebra::{
    DVector, Isometry3, Matrix3, Point2, Point3, Translation3, Unit, UnitQuaternion, Vector3,
};
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use super::epipolar::depths;
use super::lm::{LmConfig, minimise};
use formats::head::CameraIntrinsics;

/// The 3-D point (left camera frame) of a stereo correspondence by least-squares ray
/// intersection, if it lies in front of both cameras.
pub fn triangulate(
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    left: &Point2<f64>,
    right: &Point2<f64>,
) -> Option<Point3<f64>> {
    let k_inv = camera.k_inverse();
    let xl = k_inv * left.to_homogeneous();
    let xr = k_inv * right.to_homogeneous();
    let r = left_from_right.rotation.to_rotation_matrix().into_inner();
    let t = left_from_right.translation.vector;
    let (dl, dr) = depths(&r, &t, &xl, &xr)?;
    if dl <= 0.0 || dr <= 0.0 {
        return None;
    }
    // Midpoint of the closest points of the two rays.
    let on_left = xl * dl;
    let on_right = r * (xr * dr) + t;
    Some(Point3::from(0.5 * (on_left + on_right)))
}

/// The rigid motion `dst ≈ T · src` minimising the weighted squared distances (Kabsch).
pub fn align_rigid(
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    weights: &[f64],
) -> Option<Isometry3<f64>> {
    if src.len() < 3 || src.len() != dst.len() || weights.len() != src.len() {
        return None;
    }
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let mean = |pts: &[Point3<f64>]| {
        pts.iter()
            .zip(weights)
            .fold(Vector3::zeros(), |a, (p, w)| a + p.coords * *w)
            / total
    };
    let (cs, cd) = (mean(src), mean(dst));
    let mut h = Matrix3::zeros();
    for ((s, d), w) in src.iter().zip(dst).zip(weights) {
        h += *w * (s.coords - cs) * (d.coords - cd).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut correction = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        correction[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * correction * u.transpose();
    let rotation = UnitQuaternion::from_matrix(&r);
    let t = cd - rotation * cs;
    Some(Isometry3::from_parts(Translation3::from(t), rotation))
}

/// A pair of 3-D points of one feature triangulated in two views, with the expected size of its
/// error (metres), which grows with the square of the depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointPair {
    /// In the source view.
    pub src: Point3<f64>,
    /// In the destination view.
    pub dst: Point3<f64>,
    /// One-sigma error of the pair, metres.
    pub sigma_m: f64,
}

/// Expected depth error of a triangulated point at `depth` for a matching error of `pixel_sigma`.
pub fn depth_sigma(
    depth: f64,
    camera: &CameraIntrinsics,
    baseline_m: f64,
    pixel_sigma: f64,
) -> f64 {
    depth * depth * pixel_sigma / (camera.fx * baseline_m)
}

/// `dst ≈ T · src` by RANSAC over three-point Kabsch samples, inliers within `k_sigma` of their
/// expected error, refit on the inliers with inverse-variance weights.
pub fn ransac_rigid(
    pairs: &[PointPair],
    k_sigma: f64,
    iterations: usize,
    rng: &mut ChaCha8Rng,
) -> Option<(Isometry3<f64>, Vec<usize>)> {
    let n = pairs.len();
    if n < 3 {
        return None;
    }
    let inliers_of = |t: &Isometry3<f64>| -> Vec<usize> {
        (0..n)
            .filter(|&i| (t * pairs[i].src - pairs[i].dst).norm() <= k_sigma * pairs[i].sigma_m)
            .collect()
    };
    let fit = |idx: &[usize]| {
        let src: Vec<_> = idx.iter().map(|&i| pairs[i].src).collect();
        let dst: Vec<_> = idx.iter().map(|&i| pairs[i].dst).collect();
        let w: Vec<_> = idx
            .iter()
            .map(|&i| 1.0 / pairs[i].sigma_m.powi(2))
            .collect();
        align_rigid(&src, &dst, &w)
    };
    let mut best: Option<(Isometry3<f64>, Vec<usize>)> = None;
    for _ in 0..iterations {
        let idx: Vec<usize> = sample(rng, n, 3).into_vec();
        let Some(t) = fit(&idx) else { continue };
        let inliers = inliers_of(&t);
        if best.as_ref().is_none_or(|b| inliers.len() > b.1.len()) {
            best = Some((t, inliers));
        }
    }
    let (mut t, mut inliers) = best?;
    for _ in 0..3 {
        let Some(refit) = fit(&inliers) else { break };
        let refit_inliers = inliers_of(&refit);
        if refit_inliers.len() < inliers.len() {
            break;
        }
        t = refit;
        inliers = refit_inliers;
    }
    Some((t, inliers))
}

/// An observation of a known 3-D point in one camera of a posed stereo head.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseObservation {
    /// The point, in the reference frame.
    pub point: Point3<f64>,
    /// Its pixel.
    pub pixel: Point2<f64>,
    /// Seen by the right camera (else the left).
    pub right: bool,
}

/// The pose `reference_from_left` of a stereo head whose cameras see known points (pose
/// estimation, paper section 2.2.1), by robust LM on the reprojection error from `start`, twice
/// with observations beyond `reject_px` dropped in between. Returns the pose and the inliers.
pub fn estimate_pose(
    start: &Isometry3<f64>,
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    observations: &[PoseObservation],
    reject_px: f64,
) -> Option<(Isometry3<f64>, Vec<usize>)> {
    let right_from_left = left_from_right.inverse();
    let pose_of = |base: &Isometry3<f64>, p: &DVector<f64>| {
        Isometry3::from_parts(
            Translation3::new(p[3], p[4], p[5]) * base.translation,
            UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2])) * base.rotation,
        )
    };
    let reprojection = |pose: &Isometry3<f64>, o: &PoseObservation| -> Option<Vector3<f64>> {
        let left_from_reference = pose.inverse();
        let p_left = left_from_reference * o.point;
        let p_cam = if o.right {
            right_from_left * p_left
        } else {
            p_left
        };
        let m = camera.project(&p_cam)?;
        Some(Vector3::new(m.x - o.pixel.x, m.y - o.pixel.y, 0.0))
    };
    let mut pose = *start;
    let mut used: Vec<usize> = (0..observations.len()).collect();
    for round in 0..3 {
        if used.len() < 6 {
            return None;
        }
        let base = pose;
        let subset: Vec<PoseObservation> = used.iter().map(|&i| observations[i]).collect();
        let residuals = |p: &DVector<f64>| {
            let candidate = pose_of(&base, p);
            let mut r = DVector::zeros(2 * subset.len());
            for (k, o) in subset.iter().enumerate() {
                let e = reprojection(&candidate, o).unwrap_or(Vector3::new(1e3, 1e3, 0.0));
                r[2 * k] = e.x;
                r[2 * k + 1] = e.y;
            }
            r
        };
        let scale = if round == 0 { 4.0 * reject_px } else { 1.0 };
        let config = LmConfig {
            huber_scale: scale,
            max_iterations: 40,
            ..LmConfig::default()
        };
        pose = pose_of(
            &base,
            &minimise(DVector::zeros(6), residuals, &config).params,
        );
        let threshold = if round == 0 {
            4.0 * reject_px
        } else {
            reject_px
        };
        used = (0..observations.len())
            .filter(|&i| {
                reprojection(&pose, &observations[i]).is_some_and(|e| e.norm() <= threshold)
            })
            .collect();
    }
    Some((pose, used))
}

/// The screw axis of a rigid motion: unit direction, rotation angle (0…π, right-handed about the
/// direction), and the point of the axis closest to the origin. `None` for a near-pure
/// translation.
pub fn screw_axis(motion: &Isometry3<f64>) -> Option<(Unit<Vector3<f64>>, f64, Point3<f64>)> {
    let (axis, angle) = motion.rotation.axis_angle()?;
    if angle < 1e-6 {
        return None;
    }
    // Points on the axis satisfy (I − R) p = t − (t·a) a; solve in the plane ⟂ a through 0.
    let t = motion.translation.vector;
    let t_perp = t - axis.into_inner() * t.dot(&axis);
    let r = motion.rotation.to_rotation_matrix().into_inner();
    let a = Matrix3::identity() - r + axis.into_inner() * axis.transpose();
    let p = a.lu().solve(&t_perp)?;
    Some((
        axis,
        angle,
        Point3::from(p - axis.into_inner() * p.dot(&axis)),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::head::rotation_about_line;

    #[test]
    fn screw_axis_recovers_a_rotation_about_an_offset_line() {
        let d = Unit::new_normalize(Vector3::new(0.1, 1.0, -0.05));
        let p = Point3::new(0.3, -0.2, 1.4);
        let motion = rotation_about_line(&p, &d, 0.2);
        let (axis, angle, point) = screw_axis(&motion).unwrap();
        assert!((axis.into_inner() - d.into_inner()).norm() < 1e-12);
        assert!((angle - 0.2).abs() < 1e-12);
        // The point lies on the line.
        let off = (point - p) - d.into_inner() * (point - p).dot(&d);
        assert!(off.norm() < 1e-9, "{off}");
    }

    #[test]
    fn kabsch_recovers_a_motion_exactly() {
        let motion = Isometry3::from_parts(
            Translation3::new(0.1, -0.3, 2.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 0.3)),
        );
        let src: Vec<Point3<f64>> = (0..10)
            .map(|i| Point3::new(f64::from(i), f64::from(i * i % 7), f64::from(i % 3) + 4.0))
            .collect();
        let dst: Vec<Point3<f64>> = src.iter().map(|p| motion * p).collect();
        let fit = align_rigid(&src, &dst, &[1.0; 10]).unwrap();
        assert!((fit.to_homogeneous() - motion.to_homogeneous()).amax() < 1e-9);
    }
}
