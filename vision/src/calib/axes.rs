//! The paper's pan-tilt calibration (section 2.2): the tilt axis from 3-D/3-D alignment of the
//! features triangulated in two pairs of neighbouring rings at one segment, the pan axis from the
//! pose of the cameras of a neighbouring segment against the points triangulated in the first
//! pair, iterated with the encoder readings to remove the small pan in tilt moves and the small
//! tilt in pan moves (the paper found three iterations enough).
//!
//! Everything is written in the left camera frame at encoder zero (L0), where a view's left camera
//! sits at `P(pan) · T(tilt)`; so the measured motion between views A and B,
//! `leftA_from_leftB = T(−t_A) · P(p_B − p_A) · T(t_B)`, gives the tilt screw
//! `T(t_B − t_A) = [T(−t_A) P(Δp) T(t_A)]⁻¹ · leftA_from_leftB` and the pan screw
//! `P(Δp) = T(t_A) · leftA_from_leftB · T(−t_B)` once the other axis is known.

use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;

use super::rigid::{
    PointPair, PoseObservation, depth_sigma, estimate_pose, ransac_rigid, screw_axis,
};
use super::views::{AxesInLeftFrame, Side, StereoPoint, View, ViewMatches};
use formats::head::{CameraIntrinsics, HeadModel, TiltAxis};

/// Iterations of the axis estimate (paper, section 2.2.2).
pub const AXIS_ITERATIONS: usize = 3;

/// Fewest inlying features for a motion between two views to be used.
pub const MIN_MOTION_INLIERS: usize = 12;

/// Matching error assumed for the expected size of triangulation errors, pixels.
const PIXEL_SIGMA: f64 = 0.3;

/// A measured rigid motion between two views.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewMotion {
    /// First view (reference).
    pub a: usize,
    /// Second view.
    pub b: usize,
    /// `leftA_from_leftB`.
    pub motion: Isometry3<f64>,
    /// Features supporting it.
    pub inliers: usize,
    /// Features tried.
    pub candidates: usize,
}

/// The stereo point of a view whose corner on `side` is `corner`.
fn stereo_index(stereo: &[StereoPoint], side: Side) -> std::collections::HashMap<usize, usize> {
    stereo
        .iter()
        .enumerate()
        .map(|(i, s)| (if side == Side::Left { s.left } else { s.right }, i))
        .collect()
}

/// The tilt motion between views `a` and `b` by RANSAC 3-D/3-D alignment of features
/// triangulated in both and matched left-left or right-right.
pub fn measure_tilt_motion(
    a: usize,
    b: usize,
    stereo: &[Vec<StereoPoint>],
    view_matches: &[ViewMatches],
    camera: &CameraIntrinsics,
    baseline_m: f64,
    rng: &mut ChaCha8Rng,
) -> Option<ViewMotion> {
    let mut pairs = Vec::new();
    for vm in view_matches
        .iter()
        .filter(|vm| vm.a == a && vm.b == b && vm.side_a == vm.side_b)
    {
        let ia = stereo_index(&stereo[a], vm.side_a);
        let ib = stereo_index(&stereo[b], vm.side_b);
        for m in &vm.matches {
            let (Some(&i), Some(&j)) = (ia.get(&m.a), ib.get(&m.b)) else {
                continue;
            };
            let (pa, pb) = (stereo[a][i].point, stereo[b][j].point);
            let sigma = depth_sigma(pa.z, camera, baseline_m, PIXEL_SIGMA)
                .hypot(depth_sigma(pb.z, camera, baseline_m, PIXEL_SIGMA))
                .max(1e-4);
            pairs.push(PointPair {
                src: pb,
                dst: pa,
                sigma_m: sigma,
            });
        }
    }
    let (motion, inliers) = ransac_rigid(&pairs, 3.0, 300, rng)?;
    (inliers.len() >= MIN_MOTION_INLIERS).then_some(ViewMotion {
        a,
        b,
        motion,
        inliers: inliers.len(),
        candidates: pairs.len(),
    })
}

/// The pan motion between views `a` and `b`: pose of B's cameras against the points
/// triangulated in A, from the prediction `start` (`leftA_from_leftB`).
#[allow(clippy::too_many_arguments)]
pub fn measure_pan_motion(
    a: usize,
    b: usize,
    stereo: &[Vec<StereoPoint>],
    view_matches: &[ViewMatches],
    start: &Isometry3<f64>,
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    reject_px: f64,
) -> Option<ViewMotion> {
    let mut observations = Vec::new();
    for vm in view_matches.iter().filter(|vm| vm.a == a && vm.b == b) {
        let ia = stereo_index(&stereo[a], vm.side_a);
        for m in &vm.matches {
            let Some(&i) = ia.get(&m.a) else { continue };
            observations.push(PoseObservation {
                point: stereo[a][i].point,
                pixel: m.point_b,
                right: vm.side_b == Side::Right,
            });
        }
    }
    let (motion, inliers) =
        estimate_pose(start, left_from_right, camera, &observations, reject_px)?;
    (inliers.len() >= MIN_MOTION_INLIERS).then_some(ViewMotion {
        a,
        b,
        motion,
        inliers: inliers.len(),
        candidates: observations.len(),
    })
}

/// One line estimate from one motion: direction, point, weight.
type LineSample = (Unit<Vector3<f64>>, Point3<f64>, f64);

/// The weighted mean of lines that are nearly parallel: mean direction, and the mean of their
/// points projected on the plane through the origin perpendicular to it.
fn mean_line(samples: &[LineSample]) -> Option<(Unit<Vector3<f64>>, Point3<f64>)> {
    let first = samples.first()?.0;
    let mut dir = Vector3::zeros();
    for (d, _, w) in samples {
        let sign = if d.dot(&first) < 0.0 { -1.0 } else { 1.0 };
        dir += d.into_inner() * (sign * w);
    }
    let dir = Unit::try_new(dir, 1e-12)?;
    let total: f64 = samples.iter().map(|s| s.2).sum();
    let point = samples.iter().fold(Vector3::zeros(), |acc, (_, p, w)| {
        acc + (p.coords - dir.into_inner() * p.coords.dot(&dir)) * *w
    }) / total;
    Some((dir, Point3::from(point)))
}

/// The screw line of a motion whose rotation should be `expected_angle` right-handed about it.
fn oriented_screw(
    motion: &Isometry3<f64>,
    expected_angle: f64,
) -> Option<(Unit<Vector3<f64>>, Point3<f64>, f64)> {
    let (axis, angle, point) = screw_axis(motion)?;
    let axis = if expected_angle < 0.0 { -axis } else { axis };
    Some((axis, point, angle))
}

/// Result of the paper's iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisEstimate {
    /// The axes in L0.
    pub axes: AxesInLeftFrame,
    /// Mean |measured rotation angle − encoder difference| over the tilt motions, radians.
    pub tilt_angle_residual: f64,
    /// The same over the pan motions.
    pub pan_angle_residual: f64,
}

/// The paper's alternation: tilt axis from the tilt motions (corrected for their small pan with
/// the current pan axis), then the pan axis from the pan motions (corrected with the current
/// tilt axis), [`AXIS_ITERATIONS`] times, starting from `start`.
pub fn estimate_axes(
    views: &[View],
    tilt_motions: &[ViewMotion],
    pan_motions: &[ViewMotion],
    start: &AxesInLeftFrame,
) -> Option<AxisEstimate> {
    let mut axes = *start;
    let (mut tilt_res, mut pan_res) = (0.0, 0.0);
    for iteration in 0..AXIS_ITERATIONS {
        let mut samples = Vec::new();
        tilt_res = 0.0;
        for m in tilt_motions {
            let (va, vb) = (&views[m.a], &views[m.b]);
            let dp = vb.pan - va.pan;
            // The first pass ignores the small pan, as the paper does.
            let corrected = if iteration == 0 {
                m.motion
            } else {
                let pan_part =
                    axes.tilt_motion(-va.tilt) * axes.pan_motion(dp) * axes.tilt_motion(va.tilt);
                pan_part.inverse() * m.motion
            };
            let dt = vb.tilt - va.tilt;
            let (d, p, angle) = oriented_screw(&corrected, dt)?;
            tilt_res += (angle - dt.abs()).abs() / tilt_motions.len() as f64;
            samples.push((d, p, m.inliers as f64));
        }
        let (d, p) = mean_line(&samples)?;
        axes.tilt_direction = d;
        axes.tilt_point = p;

        let mut samples = Vec::new();
        pan_res = 0.0;
        for m in pan_motions {
            let (va, vb) = (&views[m.a], &views[m.b]);
            let dp = vb.pan - va.pan;
            let corrected = axes.tilt_motion(va.tilt) * m.motion * axes.tilt_motion(-vb.tilt);
            let (d, p, angle) = oriented_screw(&corrected, dp)?;
            pan_res += (angle - dp.abs()).abs() / pan_motions.len() as f64;
            samples.push((d, p, m.inliers as f64));
        }
        let (d, p) = mean_line(&samples)?;
        axes.pan_direction = d;
        axes.pan_point = p;
    }
    Some(AxisEstimate {
        axes,
        tilt_angle_residual: tilt_res,
        pan_angle_residual: pan_res,
    })
}

/// The head model of axes in L0 and a relative pose, in the site frame of DESIGN section 3: z along
/// the pan axis, origin `head_height_m` below the point of the pan axis closest to the tilt axis, x
/// along the left optical axis at encoder zero made perpendicular to z.
pub fn head_model_from_axes(
    axes: &AxesInLeftFrame,
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    head_height_m: f64,
) -> Option<HeadModel> {
    let z = axes.pan_direction.into_inner();
    let optical = Vector3::z();
    let x = Unit::try_new(optical - z * optical.dot(&z), 1e-9)?.into_inner();
    let y = z.cross(&x);
    // L0 → S rotation: rows x, y, z.
    let r = nalgebra::Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let rotation = UnitQuaternion::from_matrix(&r);
    // Point of the pan line closest to the tilt line.
    let (p1, d1) = (axes.pan_point.coords, z);
    let (p2, d2) = (axes.tilt_point.coords, axes.tilt_direction.into_inner());
    let w = p1 - p2;
    let (b, d, e) = (d1.dot(&d2), d1.dot(&w), d2.dot(&w));
    let denom = 1.0 - b * b;
    if denom < 1e-9 {
        return None;
    }
    let s = (b * e - d) / denom;
    let closest = p1 + d1 * s;
    let origin = closest - z * head_height_m;
    // site_from_left: p_S = R (p_L0 − origin).
    let site_from_left =
        Isometry3::from_parts(nalgebra::Translation3::from(-(rotation * origin)), rotation);
    Some(HeadModel {
        camera: *camera,
        left_from_right: *left_from_right,
        site_from_left_at_zero: site_from_left,
        tilt_axis: TiltAxis {
            direction: Unit::new_normalize(rotation * d2),
            point: site_from_left * axes.tilt_point,
        },
        head_height_m,
    })
}

/// The axes in L0 of a head model (the inverse of [`head_model_from_axes`]).
pub fn axes_of_model(model: &HeadModel) -> AxesInLeftFrame {
    let left_from_site = model.site_from_left_at_zero.inverse();
    AxesInLeftFrame {
        pan_direction: Unit::new_normalize(left_from_site.rotation * Vector3::z()),
        pan_point: left_from_site * Point3::origin(),
        tilt_direction: Unit::new_normalize(left_from_site.rotation * *model.tilt_axis.direction),
        tilt_point: left_from_site * model.tilt_axis.point,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::head::{HeadModel, TiltAxis};
    use nalgebra::{Matrix3, Rotation3, Translation3};

    fn head() -> HeadModel {
        let base = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let tilt_pert = UnitQuaternion::from_scaled_axis(Vector3::new(0.004, 0.0, -0.006));
        let model = HeadModel {
            camera: CameraIntrinsics {
                width: 1024,
                height: 1024,
                fx: 2517.0,
                fy: 2517.0,
                cx: 511.5,
                cy: 511.5,
            },
            left_from_right: Isometry3::from_parts(
                Translation3::new(0.5, 0.003, -0.01),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.0, -0.17, 0.002)),
            ),
            site_from_left_at_zero: Isometry3::from_parts(
                Translation3::new(0.15, 0.25, 1.6),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.003, 0.008, 0.0))
                    * UnitQuaternion::from_rotation_matrix(&base),
            ),
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(tilt_pert * Vector3::y()),
                point: Point3::new(0.05, 0.0, 1.5),
            },
            head_height_m: 1.5,
        };
        model.in_canonical_site_frame().unwrap()
    }

    #[test]
    fn model_and_axes_round_trip() {
        let model = head();
        let axes = axes_of_model(&model);
        let back = head_model_from_axes(&axes, &model.left_from_right, &model.camera, 1.5).unwrap();
        for (p, t) in [(0.2, 0.3), (-0.4, 0.1)] {
            let diff = back.site_from_left(p, t).to_homogeneous()
                - model.site_from_left(p, t).to_homogeneous();
            assert!(diff.amax() < 1e-9, "{diff}");
        }
    }

    #[test]
    fn alternation_recovers_axes_from_exact_motions_with_encoder_cross_talk() {
        let model = head();
        let truth = axes_of_model(&model);
        // Views on a 3 × 3 grid with small unintended pan in tilt moves and vice versa.
        let angles = [
            (-0.2, 0.25),
            (0.003, 0.251),
            (0.2, 0.248),
            (-0.198, 0.42),
            (0.001, 0.418),
            (0.202, 0.421),
        ];
        let views: Vec<View> = angles
            .iter()
            .enumerate()
            .map(|(i, &(pan, tilt))| View {
                id: i.to_string(),
                ring: (i / 3) as u32,
                segment: (i % 3) as u32,
                pan,
                tilt,
                left: super::super::image_features::ImageFeatures::from_samples(
                    vec![0.0; 64 * 64],
                    64,
                    64,
                    &Default::default(),
                ),
                right: super::super::image_features::ImageFeatures::from_samples(
                    vec![0.0; 64 * 64],
                    64,
                    64,
                    &Default::default(),
                ),
            })
            .collect();
        let motion = |a: usize, b: usize| ViewMotion {
            a,
            b,
            motion: truth.l0_from_left(views[a].pan, views[a].tilt).inverse()
                * truth.l0_from_left(views[b].pan, views[b].tilt),
            inliers: 100,
            candidates: 100,
        };
        let tilt = vec![motion(0, 3), motion(1, 4), motion(2, 5)];
        let pan = vec![motion(0, 1), motion(1, 2), motion(3, 4), motion(4, 5)];
        let start = AxesInLeftFrame::nominal(&model.left_from_right);
        let estimate = estimate_axes(&views, &tilt, &pan, &start).unwrap();
        let tilt_err = estimate.axes.tilt_direction.angle(&truth.tilt_direction);
        let pan_err = estimate.axes.pan_direction.angle(&truth.pan_direction);
        assert!(
            tilt_err.to_degrees() < 0.01,
            "tilt axis off by {}°",
            tilt_err.to_degrees()
        );
        assert!(
            pan_err.to_degrees() < 0.01,
            "pan axis off by {}°",
            pan_err.to_degrees()
        );
    }
}
