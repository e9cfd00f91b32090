//! The calibration pipeline from a survey to a head model (paper, section 2), stage by stage with
//! timings: features, stereo matching and the pooled relative pose (both routes), matching between
//! neighbouring views, the paper's axis iteration, and the joint refinement.

use std::time::Instant;

use nalgebra::Isometry3;
use rayon::prelude::*;

use super::axes::{
    AxisEstimate, ViewMotion, estimate_axes, head_model_from_axes, measure_pan_motion,
    measure_tilt_motion,
};
use super::bundle::{BundleConfig, BundleOutcome};
use super::epipolar::{RansacConfig, fresh_rng};
use super::harris::HarrisConfig;
use super::image_features::ImageFeatures;
use super::joint::joint_refinement;
use super::ncc::MatchConfig;
use super::views::{AxesInLeftFrame, Side, StereoPoint, View, ViewMatches, match_between_views};
use super::{CalibrationError, Stage};

mod relative;

use formats::head::{CameraIntrinsics, HeadModel};
use formats::survey::Survey;
pub use relative::RelativePose;

/// Settings of the whole calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationConfig {
    /// Corner detector.
    pub harris: HarrisConfig,
    /// Matcher.
    pub matching: MatchConfig,
    /// Robust epipolar estimates.
    pub ransac: RansacConfig,
    /// Half width of the first, unguided stereo search, as a fraction of the image width (covers
    /// the vergence and the disparity range).
    pub coarse_half_u: f64,
    /// Half height of the first stereo search, fraction of the image height.
    pub coarse_half_v: f64,
    /// Half width of the band around the epipolar line in the guided stereo search, pixels.
    pub epipolar_band_px: f64,
    /// Half size of the search window between views around the predicted position, fraction of
    /// the image width (covers the landing perturbation of the axes).
    pub view_window: f64,
    /// Farthest triangulated point kept, metres.
    pub max_depth_m: f64,
    /// Reprojection threshold of the pan pose estimate, pixels.
    pub pose_reject_px: f64,
    /// Joint refinement.
    pub bundle: BundleConfig,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            harris: HarrisConfig::default(),
            matching: MatchConfig::default(),
            ransac: RansacConfig::default(),
            coarse_half_u: 0.6,
            coarse_half_v: 0.06,
            epipolar_band_px: 1.5,
            view_window: 0.06,
            max_depth_m: 200.0,
            pose_reject_px: 1.5,
            bundle: BundleConfig::default(),
        }
    }
}

/// What a survey gives the calibration: intrinsics, known lengths and each pair's encoder angles
/// with its images.
#[derive(Clone, Debug)]
pub struct CalibrationInput {
    /// Intrinsics of both cameras.
    pub camera: CameraIntrinsics,
    /// Known baseline, metres.
    pub baseline_m: f64,
    /// Head height, metres.
    pub head_height_m: f64,
    /// The views, features not yet detected.
    pub pairs: Vec<PairImages>,
}

/// One stereo pair's metadata and samples.
#[derive(Clone, Debug)]
pub struct PairImages {
    /// Pair id.
    pub id: String,
    /// Ring.
    pub ring: u32,
    /// Segment.
    pub segment: u32,
    /// Pan encoder, radians.
    pub pan: f64,
    /// Tilt encoder, radians.
    pub tilt: f64,
    /// Left samples, row-major, 0…1.
    pub left: Vec<f32>,
    /// Right samples.
    pub right: Vec<f32>,
}

impl CalibrationInput {
    /// Loads every pair of a survey (in parallel).
    pub fn from_survey(survey: &Survey) -> Result<CalibrationInput, CalibrationError> {
        let pairs = survey
            .pairs()
            .par_iter()
            .map(|p| {
                let (l, r) = survey.load_images(p)?;
                Ok(PairImages {
                    id: p.id.clone(),
                    ring: p.ring,
                    segment: p.segment,
                    pan: p.pan_rad,
                    tilt: p.tilt_rad,
                    left: l.to_f32(),
                    right: r.to_f32(),
                })
            })
            .collect::<Result<Vec<_>, CalibrationError>>()?;
        Ok(CalibrationInput {
            camera: *survey.camera(),
            baseline_m: survey.file.baseline_m,
            head_height_m: survey.file.head_height_m,
            pairs,
        })
    }
}

/// Timing of one stage.
#[derive(Clone, Debug, PartialEq)]
pub struct StageTime {
    /// The stage.
    pub stage: Stage,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Everything the calibration found, for the report and the file.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The default result: the joint refinement.
    pub joint: HeadModel,
    /// The paper's method (relative pose, then the axis iteration).
    pub paper: HeadModel,
    /// Corners per image, (left, right) per view.
    pub corners: Vec<(usize, usize)>,
    /// Stereo matches kept per view.
    pub stereo_matches: Vec<usize>,
    /// The paper's relative route.
    pub relative_paper: RelativePose,
    /// The direct route.
    pub relative_direct: RelativePose,
    /// Which route the rest used.
    pub relative_chosen: &'static str,
    /// Tilt motions measured.
    pub tilt_motions: Vec<ViewMotion>,
    /// Pan motions measured.
    pub pan_motions: Vec<ViewMotion>,
    /// The axis iteration's residuals.
    pub axis_estimate: AxisEstimate,
    /// Joint refinement statistics.
    pub bundle: BundleOutcome,
    /// Tracks and observations in the refinement.
    pub tracks: (usize, usize),
    /// Matches between views within a ring and between rings.
    pub view_matches: (usize, usize),
    /// Pairs left out for too little texture.
    pub skipped_pairs: Vec<String>,
    /// Stage timings.
    pub timings: Vec<StageTime>,
}

/// Fewest pooled stereo matches for a relative pose.
pub const MIN_STEREO_MATCHES: usize = 50;
/// Margin added on each side of the disparity range of the unguided matches, fraction of the
/// image width.
const DISPARITY_MARGIN: f64 = 0.04;
/// Views within this many fields of view in pan and in tilt (and in the same or neighbouring
/// rings) are matched with each other.
const NEIGHBOUR_SPAN: f64 = 1.0;
/// A ring-to-ring pair measures a tilt motion when its pans differ by less than this many fields
/// of view.
const TILT_PAIR_PAN_SPAN: f64 = 0.3;
/// Fewest corners an image must have.
pub const MIN_CORNERS: usize = 30;

/// Runs the whole calibration, calling `progress` as each stage starts: features, the relative
/// pose ([`relative::relative_calibration`]), matching between neighbouring views, the paper's
/// axes and the joint refinement, each a function of its own below.
pub fn calibrate(
    input: &CalibrationInput,
    config: &CalibrationConfig,
    progress: &(dyn Fn(Stage) + Sync),
) -> Result<Calibration, CalibrationError> {
    let camera = input.camera;
    camera
        .validate()
        .map_err(|e| CalibrationError::Input(e.to_string()))?;
    if input.pairs.len() < 2 {
        return Err(CalibrationError::Input(format!(
            "the survey has {} stereo pair(s); the pan-tilt calibration needs overlapping pairs of two rings and two segments",
            input.pairs.len()
        )));
    }
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut timings = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |stage: Stage, timings: &mut Vec<StageTime>| {
        timings.push(StageTime {
            stage,
            seconds: clock.elapsed().as_secs_f64(),
        });
        clock = Instant::now();
    };

    // 1. Features.
    progress(Stage::Features);
    let Features {
        views,
        skipped,
        corners,
    } = detect_features(input, config, w, h)?;
    lap(Stage::Features, &mut timings);

    // 2. Stereo matching, pooled epipolar geometry (section 2.1).
    progress(Stage::Relative);
    let relative = relative::relative_calibration(&views, input, config, w, h)?;
    let left_from_right = relative.left_from_right;
    lap(Stage::Relative, &mut timings);

    // 3. Matching between neighbouring views.
    progress(Stage::ViewMatching);
    let neighbours =
        match_neighbouring_views(&views, &relative.stereo, &left_from_right, input, config, w);
    lap(Stage::ViewMatching, &mut timings);

    // 4. The paper's axes (section 2.2).
    progress(Stage::Axes);
    let PaperAxes {
        tilt_motions,
        pan_motions,
        axis_estimate,
        paper,
    } = paper_axes(
        &views,
        &relative.stereo,
        &neighbours,
        &left_from_right,
        input,
        config,
    )?;
    lap(Stage::Axes, &mut timings);

    // 5. Joint refinement over every observation.
    progress(Stage::Joint);
    let outcome = joint_refinement(
        &camera,
        &views,
        &relative.stereo,
        &neighbours.view_matches,
        &axis_estimate.axes,
        &left_from_right,
        &config.bundle,
    );
    let bundle = outcome.bundle;
    let joint = head_model_from_axes(
        &bundle.chain.axes,
        &bundle.chain.left_from_right,
        &camera,
        input.head_height_m,
    )
    .ok_or(CalibrationError::RelativePose(
        "the refined pan and tilt axes are parallel".into(),
    ))?;
    lap(Stage::Joint, &mut timings);

    Ok(Calibration {
        joint,
        paper,
        corners,
        stereo_matches: relative.stereo_matches,
        relative_paper: relative.relative_paper,
        relative_direct: relative.relative_direct,
        relative_chosen: relative.relative_chosen,
        tilt_motions,
        pan_motions,
        axis_estimate,
        bundle,
        tracks: outcome.tracks,
        view_matches: outcome.view_matches,
        skipped_pairs: skipped,
        timings,
    })
}

/// What stage 1 found: the views with enough corners, the ids of those left out, and the corner
/// counts (left, right) per kept view.
struct Features {
    views: Vec<View>,
    skipped: Vec<String>,
    corners: Vec<(usize, usize)>,
}

/// Stage 1: the corners of every pair (in parallel); a pair with too little texture (sky, shadow)
/// is left out rather than failing the survey.
fn detect_features(
    input: &CalibrationInput,
    config: &CalibrationConfig,
    w: usize,
    h: usize,
) -> Result<Features, CalibrationError> {
    let views: Vec<View> = input
        .pairs
        .par_iter()
        .map(|p| {
            let (left, right) = rayon::join(
                || ImageFeatures::from_samples(p.left.clone(), w, h, &config.harris),
                || ImageFeatures::from_samples(p.right.clone(), w, h, &config.harris),
            );
            View {
                id: p.id.clone(),
                ring: p.ring,
                segment: p.segment,
                pan: p.pan,
                tilt: p.tilt,
                left,
                right,
            }
        })
        .collect();
    // A pair with too little texture (sky, shadow) is left out rather than failing the survey.
    let (views, poor): (Vec<View>, Vec<View>) = views.into_iter().partition(|v| {
        v.left.features.len() >= MIN_CORNERS && v.right.features.len() >= MIN_CORNERS
    });
    let skipped: Vec<String> = poor.iter().map(|v| v.id.clone()).collect();
    if views.len() < 2 {
        let worst = poor
            .iter()
            .map(|v| {
                (
                    v.id.clone(),
                    v.left.features.len().min(v.right.features.len()),
                )
            })
            .min_by_key(|x| x.1)
            .unwrap_or_default();
        return Err(CalibrationError::TooFewFeatures {
            image: format!("pair {}", worst.0),
            found: worst.1,
            needed: MIN_CORNERS,
        });
    }
    let corners = views
        .iter()
        .map(|v| (v.left.features.len(), v.right.features.len()))
        .collect();
    Ok(Features {
        views,
        skipped,
        corners,
    })
}

/// What stage 3 found: the neighbouring view pairs, the field of view they were chosen by, the
/// nominal axes the search windows were predicted with, and the matches of every job.
struct Neighbours {
    neighbours: Vec<(usize, usize)>,
    fov: f64,
    nominal: AxesInLeftFrame,
    view_matches: Vec<ViewMatches>,
}

/// Stage 3: matches between neighbouring views, both cameras of each against both of the other.
fn match_neighbouring_views(
    views: &[View],
    stereo: &[Vec<StereoPoint>],
    left_from_right: &Isometry3<f64>,
    input: &CalibrationInput,
    config: &CalibrationConfig,
    w: usize,
) -> Neighbours {
    let camera = input.camera;
    let nominal = AxesInLeftFrame::nominal(left_from_right);
    // Neighbours by angle, not by index: rings can hold different numbers of segments, so
    // segment j of one ring need not sit above segment j of the next.
    let fov = 2.0 * (0.5 * w as f64 / camera.fx).atan();
    let mut neighbours = Vec::new();
    for a in 0..views.len() {
        for b in a + 1..views.len() {
            let dr = views[a].ring.abs_diff(views[b].ring);
            let dpan = (views[a].pan - views[b].pan).abs();
            let dtilt = (views[a].tilt - views[b].tilt).abs();
            if dr <= 1 && dpan < NEIGHBOUR_SPAN * fov && dtilt < NEIGHBOUR_SPAN * fov {
                neighbours.push((a, b));
            }
        }
    }
    let window = config.view_window * w as f64;
    let jobs: Vec<(usize, Side, usize, Side)> = neighbours
        .iter()
        .flat_map(|&(a, b)| {
            [
                (Side::Left, Side::Left),
                (Side::Right, Side::Right),
                (Side::Left, Side::Right),
                (Side::Right, Side::Left),
            ]
            .map(|(sa, sb)| (a, sa, b, sb))
        })
        .collect();
    let readings: Vec<(f64, f64)> = views.iter().map(|v| (v.pan, v.tilt)).collect();
    let view_matches: Vec<ViewMatches> = jobs
        .par_iter()
        .map(|&(a, sa, b, sb)| {
            match_between_views(
                views,
                &readings,
                stereo,
                a,
                sa,
                b,
                sb,
                &nominal,
                left_from_right,
                &camera,
                window,
                &config.matching,
            )
        })
        .collect();
    Neighbours {
        neighbours,
        fov,
        nominal,
        view_matches,
    }
}

/// What stage 4 found: the measured view motions, the axis iteration and its head model.
struct PaperAxes {
    tilt_motions: Vec<ViewMotion>,
    pan_motions: Vec<ViewMotion>,
    axis_estimate: AxisEstimate,
    paper: HeadModel,
}

/// Stage 4, the paper's axes (section 2.2): tilt motions between rings, pan motions within a
/// ring, and the axis iteration over them.
fn paper_axes(
    views: &[View],
    stereo: &[Vec<StereoPoint>],
    found: &Neighbours,
    left_from_right: &Isometry3<f64>,
    input: &CalibrationInput,
    config: &CalibrationConfig,
) -> Result<PaperAxes, CalibrationError> {
    let camera = input.camera;
    let (neighbours, fov, nominal, view_matches) = (
        &found.neighbours,
        found.fov,
        &found.nominal,
        &found.view_matches,
    );
    // Tilt motions: neighbouring rings at nearly the same pan (the correction removes the rest).
    let tilt_pairs: Vec<(usize, usize)> = neighbours
        .iter()
        .copied()
        .filter(|&(a, b)| {
            views[a].ring.abs_diff(views[b].ring) == 1
                && (views[a].pan - views[b].pan).abs() < TILT_PAIR_PAN_SPAN * fov
        })
        .collect();
    let pan_pairs: Vec<(usize, usize)> = neighbours
        .iter()
        .copied()
        .filter(|&(a, b)| views[a].ring == views[b].ring)
        .collect();
    if tilt_pairs.is_empty() {
        return Err(CalibrationError::NoOverlap(
            "no two pairs of neighbouring rings at one segment (needed for the tilt axis)".into(),
        ));
    }
    if pan_pairs.is_empty() {
        return Err(CalibrationError::NoOverlap(
            "no two pairs of neighbouring segments in one ring (needed for the pan axis)".into(),
        ));
    }
    let tilt_motions: Vec<ViewMotion> = tilt_pairs
        .par_iter()
        .filter_map(|&(a, b)| {
            let mut rng = fresh_rng(config.ransac.seed + 10 + (a * 31 + b) as u64);
            measure_tilt_motion(
                a,
                b,
                stereo,
                view_matches,
                &camera,
                input.baseline_m,
                &mut rng,
            )
        })
        .collect();
    let pan_motions: Vec<ViewMotion> = pan_pairs
        .par_iter()
        .filter_map(|&(a, b)| {
            let start = nominal.l0_from_left(views[a].pan, views[a].tilt).inverse()
                * nominal.l0_from_left(views[b].pan, views[b].tilt);
            measure_pan_motion(
                a,
                b,
                stereo,
                view_matches,
                &start,
                left_from_right,
                &camera,
                config.pose_reject_px,
            )
        })
        .collect();
    if tilt_motions.is_empty() {
        return Err(CalibrationError::NoOverlap(format!(
            "none of the {} ring-to-ring pairs shares enough features to measure a tilt motion",
            tilt_pairs.len()
        )));
    }
    if pan_motions.is_empty() {
        return Err(CalibrationError::NoOverlap(format!(
            "none of the {} segment-to-segment pairs shares enough features to measure a pan motion",
            pan_pairs.len()
        )));
    }
    let axis_estimate = estimate_axes(views, &tilt_motions, &pan_motions, nominal).ok_or(
        CalibrationError::NoOverlap("the view motions give no consistent axes".into()),
    )?;
    let paper = head_model_from_axes(
        &axis_estimate.axes,
        left_from_right,
        &camera,
        input.head_height_m,
    )
    .ok_or(CalibrationError::RelativePose(
        "the estimated pan and tilt axes are parallel".into(),
    ))?;
    Ok(PaperAxes {
        tilt_motions,
        pan_motions,
        axis_estimate,
        paper,
    })
}
