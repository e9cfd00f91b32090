//! Joint refinement of the whole kinematic chain (issue 5, item 3): one robust nonlinear least
//! squares over the relative pose of the cameras, the pan axis and the tilt axis (as lines in the
//! left camera frame at encoder zero, L0), a correction of every view's encoder readings, and
//! every feature's 3-D point, minimising the reprojection error of every observation of every
//! view.
//!
//! 13 chain parameters (3 rotation + 2 baseline direction, the baseline length fixed; 4 per axis
//! line) and 2 per view (pan and tilt reading corrections, with a zero-mean prior of the encoder's
//! uncertainty) against thousands of points: Levenberg–Marquardt on the normal equations with the
//! points eliminated by the Schur complement (each point's 3 × 3 block is inverted on its own), a
//! Huber loss by reweighting, chain and encoder derivatives by central differences, point
//! derivatives analytic.
//!
//! Why the encoder corrections: the images are taken at the true angles and only the encoders
//! say where the head was. A reading off by a few thousandths of a degree moves a view by a
//! tenth of a pixel, and with the readings held exact the refinement bends the relative pose and
//! the axes to absorb it (on the calibration preset the relative rotation axis went from 0.005°
//! to 0.034° when it was freed). With the corrections free the only thing the images cannot
//! see is the encoders' common zero, which the prior pins, and, to first order, a tilt (pan)
//! correction linear in pan (tilt), which is the same as tilting the pan (tilt) axis towards the
//! other axis: those the prior and the second-order terms of the motion decide.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, Unit, Vector3};
use rayon::prelude::*;

use super::chain::{CHAIN, PER_VIEW, project, side_index};
pub use super::chain::{Chain, Observation};
use super::lm::huber_loss;
use super::normal_equations::{
    TrackBlock, assemble, eliminate_points, perturbed_transforms, track_block,
};
use formats::head::CameraIntrinsics;

/// Damping trials per iteration before giving up.
const DAMPING_TRIALS: usize = 8;

/// Settings of the refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BundleConfig {
    /// Huber scale on the reprojection error, pixels. The default, 0.3 px, is about three
    /// standard deviations of a good match (median reprojection error 0.09 px); at 1 px the
    /// heavy tail of near-miss matches pulled weakly linked views and the axes with them.
    pub huber_px: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Refine the relative pose of the cameras too (else it is held at its start value and only
    /// the axes, the encoder corrections and the points move).
    pub refine_relative: bool,
    /// Estimate a correction of each view's pan and tilt readings (else the readings are taken
    /// as exact).
    pub refine_encoders: bool,
    /// Standard deviation of an encoder reading, radians: the prior on its correction. The
    /// default, 0.01°, a few counts of a 17-bit encoder, is weak: it mostly pins what the images
    /// cannot see (BENCHMARKS.md, issue 5, compares 0.003°).
    pub encoder_sigma_rad: f64,
    /// Standard deviation of a feature position, pixels: weighs the prior against the images.
    pub pixel_sigma_px: f64,
}

impl Default for BundleConfig {
    fn default() -> Self {
        BundleConfig {
            huber_px: 0.3,
            max_iterations: 30,
            refine_relative: true,
            refine_encoders: true,
            encoder_sigma_rad: 0.01_f64.to_radians(),
            pixel_sigma_px: 0.2,
        }
    }
}

/// Chain parameters of the relative pose (the first five).
const RELATIVE: usize = 5;

/// Outcome of the refinement.
#[derive(Clone, Debug, PartialEq)]
pub struct BundleOutcome {
    /// The refined chain.
    pub chain: Chain,
    /// The refined points in L0.
    pub points: Vec<Point3<f64>>,
    /// Each view's corrected (pan, tilt) readings, radians (the readings given when they are not
    /// refined).
    pub encoders: Vec<(f64, f64)>,
    /// RMS of the encoder corrections, radians.
    pub encoder_correction_rms_rad: f64,
    /// RMS reprojection error before, pixels.
    pub initial_rms_px: f64,
    /// Median reprojection error after, pixels.
    pub median_px: f64,
    /// RMS reprojection error after over observations within 3 Huber scales, pixels.
    pub inlier_rms_px: f64,
    /// Observations within 3 Huber scales after.
    pub inliers: usize,
    /// Iterations done.
    pub iterations: usize,
}

/// Penalty residual for an observation that falls behind its camera.
const BEHIND_PX: f64 = 1e3;

/// The encoder angles with their corrections applied.
fn corrected(encoders: &[(f64, f64)], corrections: &[f64]) -> Vec<(f64, f64)> {
    encoders
        .iter()
        .enumerate()
        .map(|(v, &(pan, tilt))| {
            let c = |j: usize| corrections.get(PER_VIEW * v + j).copied().unwrap_or(0.0);
            (pan + c(0), tilt + c(1))
        })
        .collect()
}

/// Robust reprojection cost plus the prior on the encoder corrections (`prior` pixels per
/// radian of correction).
fn total_cost(
    camera: &CameraIntrinsics,
    transforms: &[[Isometry3<f64>; 2]],
    points: &[Point3<f64>],
    observations: &[Observation],
    huber: f64,
    corrections: &[f64],
    prior: f64,
) -> f64 {
    let images: f64 = observations
        .par_iter()
        .map(|o| {
            let t = &transforms[o.view][side_index(o.side)];
            match project(camera, t, &points[o.track], &o.pixel) {
                Some((r, _)) => huber_loss(r.norm(), huber),
                None => huber_loss(BEHIND_PX, huber),
            }
        })
        .sum();
    images
        + corrections
            .iter()
            .map(|c| 0.5 * (prior * c).powi(2))
            .sum::<f64>()
}

/// Refines the chain, the encoder corrections and the points. `encoders` holds each view's
/// (pan, tilt) readings.
pub fn refine_chain(
    camera: &CameraIntrinsics,
    encoders: &[(f64, f64)],
    start: &Chain,
    start_points: &[Point3<f64>],
    observations: &[Observation],
    config: &BundleConfig,
) -> BundleOutcome {
    let mut chain = *start;
    let mut points = start_points.to_vec();
    let n_points = points.len();
    let huber = config.huber_px;
    let n_encoder = if config.refine_encoders {
        PER_VIEW * encoders.len()
    } else {
        0
    };
    let n = CHAIN + n_encoder;
    let prior = config.pixel_sigma_px / config.encoder_sigma_rad.max(1e-12);
    let mut corrections = vec![0.0; n_encoder];
    let errors = |chain: &Chain, points: &[Point3<f64>], corrections: &[f64]| -> Vec<f64> {
        let transforms = chain.camera_from_l0(&corrected(encoders, corrections));
        observations
            .par_iter()
            .map(|o| {
                project(
                    camera,
                    &transforms[o.view][side_index(o.side)],
                    &points[o.track],
                    &o.pixel,
                )
                .map_or(BEHIND_PX, |(r, _)| r.norm())
            })
            .collect()
    };
    let initial_errors = errors(&chain, &points, &corrections);
    let initial_rms_px = (initial_errors.iter().map(|e| e * e).sum::<f64>()
        / initial_errors.len().max(1) as f64)
        .sqrt();
    let cost_of = |chain: &Chain, points: &[Point3<f64>], corrections: &[f64]| {
        total_cost(
            camera,
            &chain.camera_from_l0(&corrected(encoders, corrections)),
            points,
            observations,
            huber,
            corrections,
            prior,
        )
    };
    let mut cost = cost_of(&chain, &points, &corrections);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let held = if config.refine_relative { 0 } else { RELATIVE };

    // Observations grouped by track for the Schur complement.
    let mut by_track: Vec<Vec<usize>> = vec![Vec::new(); n_points];
    for (i, o) in observations.iter().enumerate() {
        if let Some(list) = by_track.get_mut(o.track) {
            list.push(i);
        }
    }

    for _ in 0..config.max_iterations {
        iterations += 1;
        let now = corrected(encoders, &corrections);
        let base = chain.camera_from_l0(&now);
        let perturbed = perturbed_transforms(&chain, &now);
        let blocks: Vec<TrackBlock> = by_track
            .par_iter()
            .enumerate()
            .map(|(track, obs)| {
                track_block(
                    camera,
                    observations,
                    obs,
                    &points[track],
                    &base,
                    &perturbed,
                    config.refine_encoders,
                    huber,
                )
            })
            .collect();
        let (mut u, mut gt) = assemble(&blocks, n);
        for (i, c) in corrections.iter().enumerate() {
            u[(CHAIN + i, CHAIN + i)] += prior * prior;
            gt[CHAIN + i] += prior * prior * c;
        }

        let mut accepted = false;
        for _ in 0..DAMPING_TRIALS {
            let Some((candidate_chain, candidate_corrections, candidate_points)) = damped_step(
                &blocks,
                &u,
                &gt,
                lambda,
                held,
                &chain,
                &corrections,
                &points,
            ) else {
                lambda *= 10.0;
                continue;
            };
            let new_cost = cost_of(&candidate_chain, &candidate_points, &candidate_corrections);
            if new_cost < cost {
                let decrease = (cost - new_cost) / cost.max(1e-300);
                chain = candidate_chain;
                points = candidate_points;
                corrections = candidate_corrections;
                cost = new_cost;
                lambda = (lambda * 0.3).max(1e-9);
                accepted = true;
                if decrease < 1e-9 {
                    return finish(
                        chain,
                        points,
                        encoders,
                        &corrections,
                        initial_rms_px,
                        iterations,
                        &errors,
                        huber,
                    );
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    finish(
        chain,
        points,
        encoders,
        &corrections,
        initial_rms_px,
        iterations,
        &errors,
        huber,
    )
}

/// Per-observation reprojection errors of a chain, its points and encoder corrections.
type ErrorsOf<'a> = dyn Fn(&Chain, &[Point3<f64>], &[f64]) -> Vec<f64> + 'a;

/// One Levenberg–Marquardt trial at damping `lambda`: the points eliminated from the normal
/// equations `u`, `gt` (Schur complement), the first `held` chain parameters held, the reduced
/// system solved, and the chain, the encoder corrections and the points moved by the step.
/// `None` when the damped system is not positive definite.
#[allow(clippy::too_many_arguments)]
fn damped_step(
    blocks: &[TrackBlock],
    u: &DMatrix<f64>,
    gt: &DVector<f64>,
    lambda: f64,
    held: usize,
    chain: &Chain,
    corrections: &[f64],
    points: &[Point3<f64>],
) -> Option<(Chain, Vec<f64>, Vec<Point3<f64>>)> {
    let n = gt.len();
    let v_inv: Vec<Option<Matrix3<f64>>> = blocks
        .par_iter()
        .map(|b| {
            let mut v = b.v;
            for k in 0..3 {
                v[(k, k)] += lambda * v[(k, k)].max(1e-9);
            }
            v.try_inverse()
        })
        .collect();
    let (reduced, reduced_rhs) = eliminate_points(blocks, &v_inv, n);
    let mut s = u + reduced;
    for k in 0..n {
        s[(k, k)] += lambda * u[(k, k)].max(1e-9);
    }
    let mut rhs = reduced_rhs - gt;
    // A held parameter: its row and column become the identity with a zero right side.
    for k in 0..held {
        for j in 0..n {
            s[(k, j)] = 0.0;
            s[(j, k)] = 0.0;
        }
        s[(k, k)] = 1.0;
        rhs[k] = 0.0;
    }
    let dt = s.cholesky().map(|c| c.solve(&rhs))?;
    let candidate_chain = chain.perturbed(&dt.as_slice()[..CHAIN]);
    let candidate_corrections: Vec<f64> = corrections
        .iter()
        .enumerate()
        .map(|(i, c)| c + dt[CHAIN + i])
        .collect();
    let candidate_points: Vec<Point3<f64>> = points
        .iter()
        .zip(blocks.iter().zip(&v_inv))
        .map(|(p, (b, vi))| match vi {
            Some(vi) => {
                let local = DVector::from_iterator(b.index.len(), b.index.iter().map(|&g| dt[g]));
                let wt_dt = b.w.transpose() * local;
                let step = vi * (-b.gx - Vector3::new(wt_dt[0], wt_dt[1], wt_dt[2]));
                p + step
            }
            None => *p,
        })
        .collect();
    Some((candidate_chain, candidate_corrections, candidate_points))
}

#[allow(clippy::too_many_arguments)]
fn finish(
    chain: Chain,
    points: Vec<Point3<f64>>,
    encoders: &[(f64, f64)],
    corrections: &[f64],
    initial_rms_px: f64,
    iterations: usize,
    errors: &ErrorsOf<'_>,
    huber: f64,
) -> BundleOutcome {
    let mut e = errors(&chain, &points, corrections);
    let inlying: Vec<f64> = e.iter().copied().filter(|x| *x <= 3.0 * huber).collect();
    let inlier_rms_px =
        (inlying.iter().map(|x| x * x).sum::<f64>() / inlying.len().max(1) as f64).sqrt();
    e.sort_by(f64::total_cmp);
    let median_px = e.get(e.len() / 2).copied().unwrap_or(f64::NAN);
    // Keep the axis points canonical: the foot of the perpendicular from the L0 origin.
    let mut chain = chain;
    let foot = |d: &Unit<Vector3<f64>>, p: &Point3<f64>| {
        Point3::from(p.coords - d.into_inner() * p.coords.dot(d))
    };
    chain.axes.tilt_point = foot(&chain.axes.tilt_direction, &chain.axes.tilt_point);
    chain.axes.pan_point = foot(&chain.axes.pan_direction, &chain.axes.pan_point);
    let encoder_correction_rms_rad =
        (corrections.iter().map(|c| c * c).sum::<f64>() / corrections.len().max(1) as f64).sqrt();
    BundleOutcome {
        chain,
        points,
        encoders: corrected(encoders, corrections),
        encoder_correction_rms_rad,
        initial_rms_px,
        median_px,
        inlier_rms_px,
        inliers: inlying.len(),
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::axes::axes_of_model;
    use crate::calib::epipolar::perturb_relative_pose;
    use crate::calib::views::{AxesInLeftFrame, Side};
    use formats::head::{HeadModel, TiltAxis};
    use nalgebra::{Point2, Rotation3, Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};

    #[test]
    fn recovers_the_chain_and_the_encoder_errors_from_noisy_synthetic_views() {
        let base = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let camera = CameraIntrinsics {
            width: 1024,
            height: 1024,
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        };
        let truth = HeadModel {
            camera,
            left_from_right: Isometry3::from_parts(
                Translation3::new(0.498, 0.01, 0.04),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.001, -0.1745, 0.002)),
            ),
            site_from_left_at_zero: Isometry3::from_parts(
                Translation3::new(0.15, 0.25, 1.6),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.003, 0.008, 0.0))
                    * UnitQuaternion::from_rotation_matrix(&base),
            ),
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(Vector3::new(0.004, 1.0, -0.006)),
                point: Point3::new(0.05, 0.0, 1.5),
            },
            head_height_m: 1.5,
        }
        .in_canonical_site_frame()
        .unwrap();
        let axes = axes_of_model(&truth);
        let views: Vec<(f64, f64)> = [0.25, 0.42]
            .iter()
            .flat_map(|&t| [-0.2, 0.0, 0.2].map(|p| (p, t)))
            .collect();
        // The encoders read a few thousandths of a degree off the angles the views were taken at,
        // with no part the images cannot see to first order (a common zero, a tilt error linear
        // in pan, a pan error linear in tilt: each the same as moving an axis).
        let reading_error_deg = [
            (0.002, -0.002),
            (-0.004, 0.004),
            (0.002, -0.002),
            (-0.003, 0.003),
            (0.006, -0.006),
            (-0.003, 0.003),
        ];
        let readings: Vec<(f64, f64)> = views
            .iter()
            .zip(reading_error_deg)
            .map(|(&(p, t), (ep, et))| (p + f64::to_radians(ep), t + f64::to_radians(et)))
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut points = Vec::new();
        let mut observations = Vec::new();
        while points.len() < 1500 {
            let p_site = Point3::new(
                rng.gen_range(2.0..9.0),
                rng.gen_range(-5.0..5.0),
                rng.gen_range(-0.2..0.2),
            );
            let p_l0 = truth.site_from_left_at_zero.inverse() * p_site;
            let track = points.len();
            let mut obs = Vec::new();
            for (vi, &(pan, tilt)) in views.iter().enumerate() {
                for side in [Side::Left, Side::Right] {
                    let m = match side {
                        Side::Left => truth.project_left(pan, tilt, &p_site),
                        Side::Right => truth.project_right(pan, tilt, &p_site),
                    };
                    if let Some(m) = m.filter(|m| camera.contains(m)) {
                        let noisy = Point2::new(
                            m.x + rng.gen_range(-0.2..0.2),
                            m.y + rng.gen_range(-0.2..0.2),
                        );
                        obs.push(Observation {
                            track,
                            view: vi,
                            side,
                            pixel: noisy,
                        });
                    }
                }
            }
            if obs.len() >= 3 {
                points.push(p_l0 + Vector3::new(0.02, -0.01, 0.05));
                observations.extend(obs);
            }
        }
        let start = Chain {
            left_from_right: perturb_relative_pose(
                &truth.left_from_right,
                &DVector::from_vec(vec![0.001, -0.002, 0.001, 0.01, -0.01]),
            ),
            axes: AxesInLeftFrame {
                pan_direction: Unit::new_normalize(
                    axes.pan_direction.into_inner() + Vector3::new(0.005, 0.0, -0.004),
                ),
                tilt_direction: Unit::new_normalize(
                    axes.tilt_direction.into_inner() + Vector3::new(0.0, 0.006, 0.004),
                ),
                ..axes
            },
        };
        let out = refine_chain(
            &camera,
            &readings,
            &start,
            &points,
            &observations,
            &BundleConfig::default(),
        );
        let rms_deg = |a: &[(f64, f64)]| {
            (a.iter()
                .zip(&views)
                .map(|(r, t)| (r.0 - t.0).powi(2) + (r.1 - t.1).powi(2))
                .sum::<f64>()
                / (2 * a.len()) as f64)
                .sqrt()
                .to_degrees()
        };
        let (as_read, corrected) = (rms_deg(&readings), rms_deg(&out.encoders));
        assert!(
            corrected < 0.5 * as_read,
            "encoder error {as_read}° as read, {corrected}° corrected"
        );
        let angle_err = (out.chain.left_from_right.rotation.angle()
            - truth.left_from_right.rotation.angle())
        .abs()
        .to_degrees();
        let tilt_err = out
            .chain
            .axes
            .tilt_direction
            .angle(&axes.tilt_direction)
            .to_degrees();
        let pan_err = out
            .chain
            .axes
            .pan_direction
            .angle(&axes.pan_direction)
            .to_degrees();
        assert!(angle_err < 0.01, "rotation angle off by {angle_err}°");
        assert!(tilt_err < 0.01, "tilt axis off by {tilt_err}°");
        assert!(pan_err < 0.01, "pan axis off by {pan_err}°");
    }
}
