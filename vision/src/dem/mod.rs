//! The digital elevation map from a survey (paper, section 3.2).
//!
//! Each stereo pair is rectified (inside a blank border, [`DemParams::frame_padding_px`], so the
//! rectifying rotation loses none of the original frame) with the ground-plane transform of
//! section 3.1 and matched densely
//! (the default matcher of [`crate::stereo`]); its left disparity map then gives one height
//! candidate per DEM cell it sees, by one of two constructions ([`Construction`]):
//!
//! - **vertical line** (the paper's, the default; [`vertical_line`]): the vertical line through
//!   each cell centre is projected into the pair and intersected with the terrain through the
//!   disparity map (the shadow-curve construction); cells whose crossing is not on one continuous
//!   surface, or is seen at grazing incidence, are unseen for that pair. Any cell size.
//! - **splat** (forward; [`pair_points`]): every valid disparity is triangulated, points are
//!   interpolated between neighbouring pixels on continuous surface, and fall into cells.
//!
//! The candidates of all pairs are combined per cell ([`combine`]): the pair that sees the cell
//! best (smallest sigma) wins, and the candidates of other pairs (near ring and segment
//! boundaries) that agree with it within 3σ are merged by inverse-variance weighting. Cells no
//! pair sees are unseen (NaN). Pairs run in parallel (rayon), and within a pair the grid rows.
//! Two post-passes then raise σ where the DEM's own heights show it is too small: the shadow pass
//! ([`shadow`], [`DemParams::shadow`]) for cells the DEM itself puts in the sight shadow of a
//! point nearer the head (their height is only an upper bound), and the crease term ([`crease`],
//! [`DemParams::crease_divisor`]) for cells across a step or an edge.
//!
//! Figures against the simulator's truth (RMSE, completeness over the truth-visible cells, 3σ
//! shares, σ calibration) are in BENCHMARKS.md, "DEM (section 3.2)".

pub mod combine;
pub mod crease;
pub mod pair_points;
pub mod shadow;
mod sight;
pub mod vertical_line;

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::rectify::RectifyError;
use crate::stereo::{DisparityMap, StereoError, StereoParams};
use formats::dem_raster::{ElevationMap, ElevationMapError, GridGeometry};
use formats::head::{HeadModel, pan_rotation};
use formats::survey::{Survey, SurveyError, SurveyPair};

pub use combine::{Candidate, combine_candidates};
pub use crease::crease_sigma;
pub use pair_points::{pair_candidates, pair_line_outcomes};
pub use shadow::{ShadowParams, Viewpoints, shadow_mask, shadow_sigma};
pub use vertical_line::{LineHeight, LineOutcome, Refusal};

/// Default one-sigma disparity uncertainty of the matcher, pixels: fitted with the vertical
/// line's relief law ([`vertical_line::RELIEF_AT_1_M`]) on the small surveys of scene seed 2 at
/// 384² and 1024² (session 2 assumed 0.25 px, which made the near band's σ 1.4× pessimistic).
pub const DISPARITY_SIGMA_PX: f64 = 0.15;

/// Default [`DemParams::frame_padding_px`], pixels.
pub const FRAME_PADDING_PX: usize = 16;

/// How a pair's disparities become heights of DEM cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Construction {
    /// The paper's: the vertical line through each cell centre meets the terrain through the
    /// disparity map ([`vertical_line`]).
    #[default]
    VerticalLine,
    /// Forward: triangulated points (and points interpolated between neighbouring pixels) fall
    /// into cells ([`pair_points`]).
    Splat,
}

/// Everything that controls a DEM build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemParams {
    /// The DEM grid in S (origin, cell size, extent).
    pub grid: GridGeometry,
    /// Heights of S the terrain lies between, metres: sets each pair's disparity search range.
    pub relief_m: (f64, f64),
    /// Least and largest slant distance from the left camera to terrain used, metres.
    pub distance_m: (f64, f64),
    /// One-sigma disparity uncertainty, pixels.
    pub disparity_sigma_px: f64,
    /// Largest disparity step between neighbouring pixels still taken as one surface, pixels.
    pub continuity_px: f32,
    /// Where no disparity is known across rows at a vertical-line crossing, take the surface's
    /// direction (for the grazing test and the footprint) from the line's own samples around the
    /// crossing instead of leaving the cell unseen (default true; false is session 2's).
    pub surface_from_line: bool,
    /// Least angle between the sight and the reconstructed surface at a vertical-line crossing,
    /// radians (default [`vertical_line::MIN_GRAZING_RAD`]).
    pub min_grazing_rad: f64,
    /// Dense-stereo settings; `min_disp` and `max_disp` are replaced per pair.
    pub stereo: StereoParams,
    /// How disparities become cell heights.
    pub construction: Construction,
    /// Blank border added around each original image before rectification, pixels (default
    /// [`FRAME_PADDING_PX`]; 0 is session 2's): the rectifying rotation moves parts of the
    /// original frame outside a rectified frame of the same size, and the far edge of the top
    /// ring lost its cells there. The per-pair disparity maps are this much larger on each side.
    pub frame_padding_px: usize,
    /// The shadow post-pass ([`shadow`]): cells the DEM itself puts in the sight shadow of a
    /// point nearer the head get a σ down to the local ground, their height being only an upper
    /// bound (default on; `None` is the behaviour before it).
    pub shadow: Option<ShadowParams>,
    /// The crease term ([`crease`]), applied after the shadow pass: a cell whose height departs
    /// by δ from the line through its neighbours gets σ ≥ δ / this (default
    /// [`crease::DEFAULT_CREASE_DIVISOR`]; `None` is the behaviour before it).
    pub crease_divisor: Option<f64>,
}

impl DemParams {
    /// A square grid of cells of `cell_m` metres covering |x|, |y| ≤ `half_extent_m` around the
    /// pan axis, with defaults for the rest (relief −0.5…0.5 m, slant distance 1.5…25 m,
    /// [`DISPARITY_SIGMA_PX`]).
    pub fn around_head(half_extent_m: f64, cell_m: f64) -> Result<Self, DemError> {
        if !(cell_m.is_finite() && cell_m > 0.0 && half_extent_m.is_finite() && half_extent_m > 0.0)
        {
            return Err(DemError::BadParams(format!(
                "cell {cell_m} m and half extent {half_extent_m} m must be positive and finite"
            )));
        }
        let n = (2.0 * half_extent_m / cell_m).ceil() as usize;
        Ok(Self {
            grid: GridGeometry {
                x_min: -half_extent_m,
                y_min: -half_extent_m,
                cell_m,
                width: n,
                height: n,
            },
            relief_m: (-0.5, 0.5),
            distance_m: (1.5, 25.0),
            disparity_sigma_px: DISPARITY_SIGMA_PX,
            continuity_px: 1.0,
            surface_from_line: true,
            min_grazing_rad: vertical_line::MIN_GRAZING_RAD,
            stereo: StereoParams::new(0, 1),
            construction: Construction::default(),
            frame_padding_px: FRAME_PADDING_PX,
            shadow: Some(ShadowParams::default()),
            crease_divisor: Some(crease::DEFAULT_CREASE_DIVISOR),
        })
    }

    fn validate(&self) -> Result<(), DemError> {
        let g = &self.grid;
        let ok = g.cell_m.is_finite()
            && g.cell_m > 0.0
            && g.width > 0
            && g.height > 0
            && g.x_min.is_finite()
            && g.y_min.is_finite()
            && self.relief_m.0 < self.relief_m.1
            && self.distance_m.0 < self.distance_m.1
            && self.disparity_sigma_px > 0.0
            && self.disparity_sigma_px.is_finite();
        if !ok {
            return Err(DemError::BadParams(format!(
                "grid {g:?}, relief {:?} m, distances {:?} m, disparity sigma {} px: cells must be \
                 positive, bands increasing, sigma positive",
                self.relief_m, self.distance_m, self.disparity_sigma_px
            )));
        }
        if let Some(d) = self.crease_divisor.filter(|d| !(d.is_finite() && *d > 0.0)) {
            return Err(DemError::BadParams(format!(
                "crease divisor {d}: must be positive and finite (None turns the term off)"
            )));
        }
        match &self.shadow {
            Some(shadow) => shadow.validate().map_err(DemError::BadParams),
            None => Ok(()),
        }
    }
}

/// Why a DEM cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum DemError {
    /// The parameters are unusable.
    #[error("bad DEM parameters: {0}")]
    BadParams(String),
    /// A survey image could not be read.
    #[error(transparent)]
    Survey(#[from] SurveyError),
    /// A pair could not be rectified.
    #[error("pair {pair}")]
    Rectify {
        /// The pair's id.
        pair: String,
        /// Why.
        source: RectifyError,
    },
    /// Dense stereo failed on a pair.
    #[error("pair {pair}")]
    Stereo {
        /// The pair's id.
        pair: String,
        /// Why.
        source: StereoError,
    },
    /// A pair sees no terrain within the relief and distance bands.
    #[error("pair {0} sees no terrain within the relief and distance bands")]
    NoTerrain(String),
    /// The output raster could not be made.
    #[error(transparent)]
    Raster(#[from] ElevationMapError),
    /// A per-pair product could not be written.
    #[error("pair {pair}: {reason}")]
    PairProduct {
        /// The pair's id.
        pair: String,
        /// Why.
        reason: String,
    },
}

/// What one pair contributed.
#[derive(Debug, Clone, PartialEq)]
pub struct PairContribution {
    /// The pair's id.
    pub id: String,
    /// Residual disparity search range after the ground-plane transform, pixels.
    pub search_range: (i32, i32),
    /// Share of left pixels with a valid disparity.
    pub density: f64,
    /// Cells this pair gave a candidate for.
    pub cells: usize,
}

/// A built DEM.
#[derive(Debug, Clone, PartialEq)]
pub struct DemResult {
    /// Heights (NaN unseen), carrying the sigma raster too.
    pub dem: ElevationMap,
    /// One-sigma height uncertainty per cell, metres (NaN unseen).
    pub sigma: ElevationMap,
    /// Per pair, in survey order.
    pub pairs: Vec<PairContribution>,
}

/// Builds the DEM of `survey` with head model `model` (rayon across pairs).
pub fn build_dem(
    survey: &Survey,
    model: &HeadModel,
    params: &DemParams,
) -> Result<DemResult, DemError> {
    build_dem_observed(survey, model, params, &|_, _| Ok(()))
}

/// The viewpoints of the shadow test ([`shadow_sigma`]): the survey's left and right camera
/// centres turned back to pan zero, averaged over its pairs.
pub fn eyes_of(survey: &Survey, model: &HeadModel) -> Viewpoints {
    let pairs = survey.pairs();
    let n = pairs.len().max(1) as f64;
    let mean = |pose: &dyn Fn(f64, f64) -> Isometry3<f64>| {
        let sum = pairs.iter().fold(Vector3::zeros(), |acc, p| {
            acc + pan_rotation(-p.pan_rad) * pose(p.pan_rad, p.tilt_rad).translation.vector
        });
        (sum / n).into()
    };
    Viewpoints {
        left: mean(&|pan, tilt| model.site_from_left(pan, tilt)),
        right: mean(&|pan, tilt| model.site_from_right(pan, tilt)),
    }
}

/// The σ post-passes of a DEM build on the combined heights and σ (row-major on `params.grid`):
/// the shadow pass ([`DemParams::shadow`], its ground no lower than the relief band's floor),
/// then the crease term ([`DemParams::crease_divisor`], at most half the relief band), each
/// when on. Heights are not changed.
pub fn sigma_passes(
    heights: &[f32],
    sigma: &[f32],
    params: &DemParams,
    eyes: &Viewpoints,
) -> Vec<f32> {
    let mut sigma = sigma.to_vec();
    if let Some(shadow) = &params.shadow {
        let shadow = ShadowParams {
            ground_floor_m: params.relief_m.0,
            ..*shadow
        };
        sigma = shadow_sigma(heights, &sigma, &params.grid, eyes, &shadow).0;
    }
    if let Some(divisor) = params.crease_divisor {
        let largest = 0.5 * (params.relief_m.1 - params.relief_m.0);
        sigma = crease_sigma(heights, &sigma, &params.grid, divisor, largest).0;
    }
    sigma
}

/// What [`build_dem_observed`] calls once per pair with its left disparity map (residual
/// disparities on the ground-plane transformed pair), from rayon worker threads; an error stops
/// the build.
pub type PairObserver<'a> = dyn Fn(&SurveyPair, &DisparityMap) -> Result<(), DemError> + Sync + 'a;

/// [`build_dem`], calling `on_pair` with each pair's disparity map as soon as it is matched (to
/// write it, or to show progress).
pub fn build_dem_observed(
    survey: &Survey,
    model: &HeadModel,
    params: &DemParams,
    on_pair: &PairObserver<'_>,
) -> Result<DemResult, DemError> {
    params.validate()?;
    let per_pair: Vec<(PairContribution, Vec<Candidate>)> = survey
        .pairs()
        .par_iter()
        .map(|pair| pair_candidates(survey, model, pair, params, on_pair))
        .collect::<Result<_, _>>()?;
    let mut all = Vec::with_capacity(per_pair.iter().map(|(_, c)| c.len()).sum());
    let mut pairs = Vec::with_capacity(per_pair.len());
    for (contribution, candidates) in per_pair {
        pairs.push(contribution);
        all.extend(candidates);
    }
    let (heights, mut sigma) = combine_candidates(all, params.grid.len());
    // A crossing where the curve barely changes along the line gives metres of σ. Every height
    // was sampled inside the relief band, so half the band already says "anywhere in it"
    // (capped after combining: the candidates keep their own weights).
    let band_sigma = (0.5 * (params.relief_m.1 - params.relief_m.0)) as f32;
    for s in sigma.iter_mut().filter(|s| **s > band_sigma) {
        // (NaN, unseen, stays NaN.)
        *s = band_sigma;
    }
    let sigma = sigma_passes(&heights, &sigma, params, &eyes_of(survey, model));
    let dem = ElevationMap::new(params.grid, heights)?.with_sigma(sigma.clone())?;
    let sigma = ElevationMap::new(params.grid, sigma)?;
    Ok(DemResult { dem, sigma, pairs })
}
