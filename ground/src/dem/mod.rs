//! The digital elevation map from a survey (paper, section 3.2).
//!
//! Each stereo pair is rectified with the ground-plane transform of section 3.1, matched densely
//! (the default matcher of [`crate::stereo`]) and every valid disparity becomes a point of S (see
//! [`pair_points`]). The construction built here is **forward (point-splatting)**, not the paper's
//! shadow-curve construction: points, plus points interpolated between neighbouring pixels on
//! continuous surface so that oblique far-range cells are not skipped, fall into DEM cells, and
//! each pair yields one height candidate per cell it reaches with a one-sigma uncertainty. The
//! candidates of all pairs are then combined per cell ([`combine`]): the pair that sees the cell
//! best (smallest sigma) wins, and the candidates of other pairs (near ring and segment
//! boundaries) that agree with it within 3σ are merged by inverse-variance weighting. Cells no
//! pair reaches are unseen (NaN).
//!
//! Height sigma of one point: the disparity uncertainty [`DemParams::disparity_sigma_px`] moved
//! through the triangulation by numeric differentiation of
//! [`RectifiedPair::point_in_site`](crate::rectify::RectifiedPair::point_in_site), keeping the z
//! part (so σ_z ≈ Z²/(f·B)·σ_d times the sine of the viewing depression). A pair's candidate in a
//! cell adds the spread of that pair's heights inside the cell (relief finer than the cell).

pub mod combine;
pub mod command;
pub mod pair_points;

use rayon::prelude::*;

use crate::dem_raster::{ElevationMap, ElevationMapError, GridGeometry};
use crate::head::HeadModel;
use crate::rectify::RectifyError;
use crate::stereo::{StereoError, StereoParams};
use crate::survey::{Survey, SurveyError};

pub use combine::{Candidate, combine_candidates};
pub use pair_points::pair_candidates;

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
    /// Dense-stereo settings; `min_disp` and `max_disp` are replaced per pair.
    pub stereo: StereoParams,
}

impl DemParams {
    /// A square grid of cells of `cell_m` metres covering |x|, |y| ≤ `half_extent_m` around the
    /// pan axis, with defaults for the rest (relief −0.5…0.5 m, slant distance 1.5…25 m, 0.25 px).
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
            disparity_sigma_px: 0.25,
            continuity_px: 1.0,
            stereo: StereoParams::new(0, 1),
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
        if ok {
            Ok(())
        } else {
            Err(DemError::BadParams(format!(
                "grid {g:?}, relief {:?} m, distances {:?} m, disparity sigma {} px: cells must be \
                 positive, bands increasing, sigma positive",
                self.relief_m, self.distance_m, self.disparity_sigma_px
            )))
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
    #[error("pair {pair}: {source}")]
    Rectify {
        /// The pair's id.
        pair: String,
        /// Why.
        source: RectifyError,
    },
    /// Dense stereo failed on a pair.
    #[error("pair {pair}: {source}")]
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
    params.validate()?;
    let per_pair: Vec<(PairContribution, Vec<Candidate>)> = survey
        .pairs()
        .par_iter()
        .map(|pair| pair_candidates(survey, model, pair, params))
        .collect::<Result<_, _>>()?;
    let mut all = Vec::with_capacity(per_pair.iter().map(|(_, c)| c.len()).sum());
    let mut pairs = Vec::with_capacity(per_pair.len());
    for (contribution, candidates) in per_pair {
        pairs.push(contribution);
        all.extend(candidates);
    }
    let (heights, sigma) = combine_candidates(all, params.grid.len());
    let dem = ElevationMap::new(params.grid, heights)?.with_sigma(sigma.clone())?;
    let sigma = ElevationMap::new(params.grid, sigma)?;
    Ok(DemResult { dem, sigma, pairs })
}
