//! The joint stage of the calibration (issue 5, item 3): tracks over every view from the
//! stereo matches and the matches between views, the refinement of the whole chain from the
//! paper's axes, then the same again with what the first refinement cannot explain dropped.
//!
//! (Matching between views a second time with the refined chain in a window of 8 px instead of
//! the nominal head's 61 px was tried: it found 7 % more matches between rings on the
//! calibration preset and 3 % fewer on the rocky survey, and made every figure worse, so the
//! window is not what limits the matches between rings.)

use nalgebra::Isometry3;

use super::bundle::{BundleConfig, BundleOutcome, Chain, Observation, refine_chain};
use super::tracks::{build_tracks, reprojection_error};
use super::views::{AxesInLeftFrame, StereoPoint, View, ViewMatches};
use formats::head::CameraIntrinsics;

/// Observations further than this many Huber scales from the first refinement's prediction are
/// dropped before the last.
const DROP_HUBER_SCALES: f64 = 4.0;

/// What the joint stage found.
#[derive(Clone, Debug)]
pub struct JointOutcome {
    /// The last refinement.
    pub bundle: BundleOutcome,
    /// Tracks and observations in the last refinement.
    pub tracks: (usize, usize),
    /// Matches between views within a ring and between rings.
    pub view_matches: (usize, usize),
}

/// Matches within a ring and between rings.
fn count(views: &[View], matches: &[ViewMatches]) -> (usize, usize) {
    matches.iter().fold((0, 0), |(same, across), vm| {
        if views[vm.a].ring == views[vm.b].ring {
            (same + vm.matches.len(), across)
        } else {
            (same, across + vm.matches.len())
        }
    })
}

/// Refines with the given matches, drops what the refinement cannot explain, refines again.
fn refine_twice(
    camera: &CameraIntrinsics,
    views: &[View],
    encoders: &[(f64, f64)],
    stereo: &[Vec<StereoPoint>],
    view_matches: &[ViewMatches],
    start: &Chain,
    config: &BundleConfig,
) -> (BundleOutcome, usize, usize) {
    let (points, observations) = build_tracks(views, stereo, view_matches, &start.axes);
    let first = refine_chain(camera, encoders, start, &points, &observations, config);
    let limit = DROP_HUBER_SCALES * config.huber_px;
    let kept: Vec<Observation> = observations
        .iter()
        .copied()
        .filter(|o| {
            reprojection_error(camera, &first.chain, &first.encoders, &first.points, o) <= limit
        })
        .collect();
    let last = refine_chain(camera, encoders, &first.chain, &first.points, &kept, config);
    (last, points.len(), kept.len())
}

/// The joint stage from the paper's axes and the matches guided by the nominal head.
pub fn joint_refinement(
    camera: &CameraIntrinsics,
    views: &[View],
    stereo: &[Vec<StereoPoint>],
    view_matches: &[ViewMatches],
    paper_axes: &AxesInLeftFrame,
    left_from_right: &Isometry3<f64>,
    config: &BundleConfig,
) -> JointOutcome {
    let encoders: Vec<(f64, f64)> = views.iter().map(|v| (v.pan, v.tilt)).collect();
    let start = Chain {
        left_from_right: *left_from_right,
        axes: *paper_axes,
    };
    let (bundle, tracks, observations) = refine_twice(
        camera,
        views,
        &encoders,
        stereo,
        view_matches,
        &start,
        config,
    );
    JointOutcome {
        bundle,
        tracks: (tracks, observations),
        view_matches: count(views, view_matches),
    }
}
