//! Dense stereo on rectified pairs (paper, section 3.1).
//!
//! Two matchers, selectable: the paper's NCC windows with dynamic programming after Cox
//! ([`Matcher::NccDp`]) and Hirschmüller's semi-global matching over a census cost
//! ([`Matcher::Sgm`], the default: it scores better on the Middlebury Cones pair, see
//! BENCHMARKS.md). Both give left→right and right→left disparities; the left-right consistency
//! check marks occlusions and mismatches as NaN, and the left disparities are sub-pixel.
//!
//! Convention: the left pixel (u, v) with disparity d matches the right pixel (u − d, v); the
//! search covers the integer disparities `min_disp ..= max_disp`.

mod census;
mod disparity;
mod fill;
mod filter;
mod ncc_dp;
mod paths;
mod plane;
mod select;
mod sgm;

pub use census::CensusWindow;
pub use disparity::DisparityMap;

use formats::image::{GreyImage, ImageError};
pub use ncc_dp::NccDpParams;
use plane::IntensityPlane;
pub use sgm::{RightMap, SgmParams, SgmPaths};

/// Largest number of disparities a search may span.
pub const MAX_DISPARITIES: usize = 1024;

/// Errors of the stereo stage and of its image files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StereoError {
    /// An image has no pixels.
    #[error("image has no pixels")]
    EmptyImage,
    /// A buffer or image does not have the size it should.
    #[error("{what}: expected {expected} values, found {found}")]
    SizeMismatch {
        /// What was being sized.
        what: &'static str,
        /// Expected count.
        expected: usize,
        /// Actual count.
        found: usize,
    },
    /// The two images of a pair differ in size.
    #[error("left image is {left_w}x{left_h} but right image is {right_w}x{right_h}")]
    PairSizeMismatch {
        /// Left width.
        left_w: usize,
        /// Left height.
        left_h: usize,
        /// Right width.
        right_w: usize,
        /// Right height.
        right_h: usize,
    },
    /// The disparity range is empty or too wide.
    #[error(
        "disparity range {min}..={max} is invalid (need min <= max and at most {MAX_DISPARITIES} disparities)"
    )]
    BadRange {
        /// Requested least disparity.
        min: i32,
        /// Requested largest disparity.
        max: i32,
    },
    /// A matcher parameter is out of its domain.
    #[error("bad matcher parameter: {0}")]
    BadParameter(String),
    /// An image file could not be read or written.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// A TIFF could not be read or written.
    #[error("TIFF {path}")]
    Tiff {
        /// The file.
        path: String,
        /// Why.
        source: tiff::TiffError,
    },
    /// A disparity TIFF does not hold float32 samples.
    #[error("{path}: expected a float32 single-band TIFF")]
    NotFloat32 {
        /// The file.
        path: String,
    },
    /// A file could not be opened or created.
    #[error("{path}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Which dense matcher to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Matcher {
    /// Semi-global matching with census cost (Hirschmüller).
    #[default]
    Sgm,
    /// NCC windows along the scan line with Cox's dynamic programming (the paper's).
    NccDp,
}

/// Everything that controls a dense-stereo run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoParams {
    /// Least disparity searched, pixels.
    pub min_disp: i32,
    /// Largest disparity searched, pixels (inclusive).
    pub max_disp: i32,
    /// Which matcher.
    pub matcher: Matcher,
    /// Semi-global matcher settings.
    pub sgm: SgmParams,
    /// NCC + dynamic-programming settings.
    pub ncc_dp: NccDpParams,
    /// Uniqueness margin in percent (SGM only).
    pub uniqueness_percent: u32,
    /// Largest left/right disagreement accepted by the consistency check, pixels.
    pub lr_tolerance: f32,
    /// Apply a 3 × 3 median to the left disparities.
    pub median: bool,
    /// Regions smaller than this many pixels are removed (0: off).
    pub speckle_area: usize,
    /// Largest disparity step inside one speckle region, pixels.
    pub speckle_step: f32,
    /// Treat blank areas (all-zero 3 × 3 neighbourhoods, the fill that rectification writes
    /// outside the original image) as no data: with SGM a disparity landing on fill costs about
    /// a true match, and disparities of pixels in or within a census window of the fill are made
    /// unknown in both maps before the left-right check.
    pub mask_fill: bool,
}

impl StereoParams {
    /// Defaults for a search over `min_disp ..= max_disp`.
    pub fn new(min_disp: i32, max_disp: i32) -> Self {
        Self {
            min_disp,
            max_disp,
            matcher: Matcher::default(),
            sgm: SgmParams::default(),
            ncc_dp: NccDpParams::default(),
            uniqueness_percent: 5,
            lr_tolerance: 1.5,
            median: true,
            speckle_area: 100,
            speckle_step: 2.0,
            mask_fill: true,
        }
    }

    /// Number of disparities searched.
    pub fn disparity_count(&self) -> usize {
        (i64::from(self.max_disp) - i64::from(self.min_disp) + 1).max(0) as usize
    }
}

/// Left and right disparity maps of one rectified pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoDisparities {
    /// For each left pixel, the disparity of its match in the right image (sub-pixel).
    pub left: DisparityMap,
    /// For each right pixel, the disparity of its match in the left image (integer for SGM).
    pub right: DisparityMap,
}

/// Dense stereo on a rectified pair: left→right and right→left disparities, consistency-checked,
/// NaN where occluded or unreliable.
pub fn match_pair(
    left: &GreyImage,
    right: &GreyImage,
    params: &StereoParams,
) -> Result<StereoDisparities, StereoError> {
    if (left.width, left.height) != (right.width, right.height) {
        return Err(StereoError::PairSizeMismatch {
            left_w: left.width,
            left_h: left.height,
            right_w: right.width,
            right_h: right.height,
        });
    }
    if left.width == 0 || left.height == 0 {
        return Err(StereoError::EmptyImage);
    }
    let nd = params.disparity_count();
    if nd == 0 || nd > MAX_DISPARITIES {
        return Err(StereoError::BadRange {
            min: params.min_disp,
            max: params.max_disp,
        });
    }
    let w = left.width;
    let (fill_left, fill_right) = if params.mask_fill {
        let r = params.sgm.census.width.max(params.sgm.census.height) / 2;
        rayon::join(
            || fill::fill_mask(&left.pixels, w, r),
            || fill::fill_mask(&right.pixels, w, r),
        )
    } else {
        (None, None)
    };
    let (left, right) = (
        IntensityPlane::from_grey(left),
        IntensityPlane::from_grey(right),
    );
    let (left, right) = (&left, &right);
    let (mut dl, mut dr) = match params.matcher {
        Matcher::Sgm => sgm::sgm_disparities(
            left,
            right,
            params.min_disp,
            nd,
            params.sgm,
            params.uniqueness_percent,
            (fill_left.as_deref(), fill_right.as_deref()),
        )?,
        Matcher::NccDp => {
            ncc_dp::ncc_dp_disparities(left, right, params.min_disp, nd, params.ncc_dp)
        }
    };
    fill::clear_masked(&mut dl, fill_left.as_deref());
    fill::clear_masked(&mut dr, fill_right.as_deref());
    if params.median {
        rayon::join(
            || filter::median3(w, &mut dl),
            || filter::median3(w, &mut dr),
        );
    }
    filter::left_right_check(w, &mut dl, &mut dr, params.lr_tolerance);
    let (area, step) = (params.speckle_area, params.speckle_step);
    rayon::join(
        || filter::remove_speckles(w, &mut dl, area, step),
        || filter::remove_speckles(w, &mut dr, area, step),
    );
    Ok(StereoDisparities {
        left: DisparityMap::new(w, left.height(), dl)?,
        right: DisparityMap::new(w, left.height(), dr)?,
    })
}
