//! Calibration of the stereo head from terrain images alone (paper, section 2; DESIGN section 6.1).
//!
//! The pipeline: Harris corners ([`harris`]) matched by NCC ([`ncc`]) within each stereo pair and
//! between overlapping views; the relative pose of the two cameras from all pairs pooled
//! ([`epipolar`] for the paper's F → E → (R, t) → LM route, [`five_point`] for the direct
//! essential-matrix route); the tilt and pan axes from 3-D/3-D alignment and pose estimation
//! between neighbouring views ([`axes`]); and a joint robust refinement of the whole kinematic
//! chain on every correspondence ([`bundle`]).
pub mod axes;
pub mod bundle;
pub mod chain;
pub mod epipolar;
pub mod five_point;
pub mod harris;
pub mod image_features;
pub mod joint;
pub mod lm;
pub mod ncc;
pub mod normal_equations;
pub mod pipeline;
pub mod report;
pub mod rigid;
pub mod views;

use formats::survey::SurveyError;

/// The stages of the calibration, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Loading the survey's images.
    Load,
    /// Harris corners in every image.
    Features,
    /// Stereo matching and the pooled relative pose (both routes).
    Relative,
    /// Matching between neighbouring views.
    ViewMatching,
    /// The paper's pan and tilt axes.
    Axes,
    /// Joint refinement of the whole chain.
    Joint,
}

impl Stage {
    /// A short name for progress and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Stage::Load => "load images",
            Stage::Features => "Harris corners",
            Stage::Relative => "stereo matching + relative pose",
            Stage::ViewMatching => "matching between views",
            Stage::Axes => "pan/tilt axes (paper)",
            Stage::Joint => "joint refinement",
        }
    }
}

/// Why a survey could not be calibrated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// The survey directory could not be read.
    #[error(transparent)]
    Survey(#[from] SurveyError),
    /// The input is unusable as given.
    #[error("calibration input: {0}")]
    Input(String),
    /// An image has too little texture.
    #[error("{image} has {found} usable corners, the calibration needs at least {needed}")]
    TooFewFeatures {
        /// Which image.
        image: String,
        /// Corners found.
        found: usize,
        /// Corners needed.
        needed: usize,
    },
    /// The stereo pairs do not match well enough.
    #[error(
        "only {found} stereo matches over all pairs, the relative calibration needs at least {needed}"
    )]
    TooFewStereoMatches {
        /// Matches found.
        found: usize,
        /// Matches needed.
        needed: usize,
    },
    /// The relative pose could not be estimated.
    #[error("relative calibration failed: {0}")]
    RelativePose(String),
    /// The views do not overlap enough for the axes.
    #[error("too little overlap between views: {0}")]
    NoOverlap(String),
}
pub mod tracks;
