//! Stage 2 of the calibration (paper section 2.1): stereo matching, unguided then along the
//! epipolar lines of a first estimate, and the relative pose of the right camera by both routes
//! (the paper's F-RANSAC and the direct five-point one) on the pooled matches.

use nalgebra::Isometry3;
use rayon::prelude::*;

use super::super::epipolar::{
    Correspondence, epipolar_distances, fresh_rng, fundamental_of, pose_from_essential,
    ransac_fundamental, refine_relative_pose, sampson_distance, score_fundamental,
};
use super::super::five_point::ransac_essential;
use super::super::ncc::Match;
use super::super::views::{StereoPoint, View, triangulate_view};
use super::{
    CalibrationConfig, CalibrationError, CalibrationInput, DISPARITY_MARGIN, MIN_STEREO_MATCHES,
};
use formats::head::CameraIntrinsics;

/// One route's relative pose and its quality on the pooled correspondences.
#[derive(Clone, Debug, PartialEq)]
pub struct RelativePose {
    /// "paper: F-RANSAC, E = KᵀFK, LM" or "direct: five-point LO-RANSAC, LM".
    pub method: &'static str,
    /// The estimate (baseline fixed).
    pub left_from_right: Isometry3<f64>,
    /// Pooled correspondences within the threshold.
    pub inliers: usize,
    /// Median point-to-epipolar-line distance of the inliers, pixels.
    pub median_epipolar_px: f64,
    /// MSAC cost over all pooled correspondences (lower is better).
    pub cost: f64,
    /// RANSAC samples drawn.
    pub samples: usize,
}

/// What stage 2 found: both routes' poses, the one the rest uses, and the triangulated stereo
/// points of every view with their counts.
pub(super) struct RelativeCalibration {
    pub(super) relative_paper: RelativePose,
    pub(super) relative_direct: RelativePose,
    pub(super) relative_chosen: &'static str,
    pub(super) left_from_right: Isometry3<f64>,
    pub(super) stereo: Vec<Vec<StereoPoint>>,
    pub(super) stereo_matches: Vec<usize>,
}

/// Stage 2: the pooled stereo matches and the relative pose by both routes, the chosen one's
/// matches triangulated per view.
pub(super) fn relative_calibration(
    views: &[View],
    input: &CalibrationInput,
    config: &CalibrationConfig,
    w: usize,
    h: usize,
) -> Result<RelativeCalibration, CalibrationError> {
    let camera = input.camera;
    let (half_u, half_v) = (
        config.coarse_half_u * w as f64,
        config.coarse_half_v * h as f64,
    );
    let coarse: Vec<Match> = views
        .par_iter()
        .flat_map_iter(|v| {
            v.left
                .match_predicted(&v.right, |p| Some(*p), half_u, half_v, &config.matching)
        })
        .collect();
    if coarse.len() < MIN_STEREO_MATCHES {
        return Err(CalibrationError::TooFewStereoMatches {
            found: coarse.len(),
            needed: MIN_STEREO_MATCHES,
        });
    }
    let mut rng = fresh_rng(config.ransac.seed);
    let first = ransac_fundamental(&correspondences(&coarse), &config.ransac, &mut rng).ok_or(
        CalibrationError::RelativePose(
            "no fundamental matrix from the unguided stereo matches".into(),
        ),
    )?;
    // The disparity range the unguided inliers span, with a margin: along the epipolar line only
    // that stretch holds candidates, which keeps the ambiguity test from rejecting good matches.
    let mut offsets: Vec<f64> = first
        .inliers
        .iter()
        .map(|&i| coarse[i].point_b.x - coarse[i].point_a.x)
        .collect();
    offsets.sort_by(f64::total_cmp);
    let pick = |q: f64| offsets[((offsets.len() - 1) as f64 * q).round() as usize];
    let margin = DISPARITY_MARGIN * w as f64;
    let (lo, hi) = (pick(0.01) - margin, pick(0.99) + margin);
    let guided: Vec<Vec<Match>> = views
        .par_iter()
        .map(|v| {
            let (centre, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            v.left.match_epipolar(
                &v.right,
                &first.model,
                config.epipolar_band_px,
                centre,
                half,
                &config.matching,
            )
        })
        .collect();
    let pooled: Vec<Correspondence> = guided.iter().flat_map(|m| correspondences(m)).collect();
    if pooled.len() < MIN_STEREO_MATCHES {
        return Err(CalibrationError::TooFewStereoMatches {
            found: pooled.len(),
            needed: MIN_STEREO_MATCHES,
        });
    }
    let threshold = config.ransac.threshold_px;
    let k = camera.k_matrix();
    let paper_route = || -> Option<RelativePose> {
        let mut rng = fresh_rng(config.ransac.seed + 1);
        let fit = ransac_fundamental(&pooled, &config.ransac, &mut rng)?;
        let inliers: Vec<Correspondence> = fit.inliers.iter().map(|&i| pooled[i]).collect();
        let e = k.transpose() * fit.model * k;
        let pose = pose_from_essential(&e, &camera, &inliers, input.baseline_m)?;
        let refined = refine_relative_pose(&pose, &camera, &inliers, threshold);
        Some(evaluate(
            "paper: F-RANSAC, E = KᵀFK, LM",
            &refined,
            &pooled,
            &camera,
            threshold,
            fit.iterations,
        ))
    };
    let direct_route = || -> Option<RelativePose> {
        let mut rng = fresh_rng(config.ransac.seed + 2);
        let fit = ransac_essential(&pooled, &camera, input.baseline_m, &config.ransac, &mut rng)?;
        Some(evaluate(
            "direct: five-point LO-RANSAC, LM",
            &fit.model,
            &pooled,
            &camera,
            threshold,
            fit.iterations,
        ))
    };
    let (paper_rel, direct_rel) = rayon::join(paper_route, direct_route);
    let relative_paper = paper_rel.ok_or(CalibrationError::RelativePose(
        "the F-RANSAC route found no pose".into(),
    ))?;
    let relative_direct = direct_rel.ok_or(CalibrationError::RelativePose(
        "the five-point route found no pose".into(),
    ))?;
    // The direct route is the default: on the paper's experiment and the rocky survey it gives
    // the smaller rotation error (BENCHMARKS.md, issue 5); the paper's route is reported beside it.
    let chosen = if relative_direct.inliers >= relative_paper.inliers / 2 {
        &relative_direct
    } else {
        &relative_paper
    };
    let left_from_right = chosen.left_from_right;
    let relative_chosen = chosen.method;
    let f = fundamental_of(&left_from_right, &camera);
    let stereo: Vec<Vec<StereoPoint>> = guided
        .par_iter()
        .map(|ms| {
            let kept: Vec<Match> = ms
                .iter()
                .filter(|m| {
                    sampson_distance(
                        &f,
                        &Correspondence {
                            left: m.point_a,
                            right: m.point_b,
                        },
                    ) < threshold
                })
                .copied()
                .collect();
            triangulate_view(&kept, &left_from_right, &camera, config.max_depth_m)
        })
        .collect();
    let stereo_matches = stereo.iter().map(Vec::len).collect();
    Ok(RelativeCalibration {
        relative_paper,
        relative_direct,
        relative_chosen,
        left_from_right,
        stereo,
        stereo_matches,
    })
}

fn correspondences(matches: &[Match]) -> Vec<Correspondence> {
    matches
        .iter()
        .map(|m| Correspondence {
            left: m.point_a,
            right: m.point_b,
        })
        .collect()
}

fn evaluate(
    method: &'static str,
    pose: &Isometry3<f64>,
    pooled: &[Correspondence],
    camera: &CameraIntrinsics,
    threshold: f64,
    samples: usize,
) -> RelativePose {
    let f = fundamental_of(pose, camera);
    let (cost, inliers) = score_fundamental(&f, pooled, threshold);
    let mut d: Vec<f64> = inliers
        .iter()
        .map(|&i| {
            let (dl, dr) = epipolar_distances(&f, &pooled[i]);
            0.5 * (dl.abs() + dr.abs())
        })
        .collect();
    d.sort_by(f64::total_cmp);
    RelativePose {
        method,
        left_from_right: *pose,
        inliers: inliers.len(),
        median_epipolar_px: d.get(d.len() / 2).copied().unwrap_or(f64::NAN),
        cost,
        samples,
    }
}
