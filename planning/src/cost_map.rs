//! The travel cost map (paper section 4.1): for every DEM cell, the cost of the rover standing
//! there, as a weighted sum of named terrain layers, and which hard limits (if any) make the cell
//! impassable.
//!
//! Layers, each computed over the rover's footprint around the cell (a square window of half-side
//! the footprint radius, so it holds the rover at any heading):
//! - `slope`: angle of the least-squares plane through the heights in the window;
//! - `roughness`: RMS residual of the heights about that plane;
//! - `step`: the largest height difference inside a track-sized window, maximised over the
//!   footprint (a step anywhere under the rover counts);
//! - `uncertainty`: the DEM's one-sigma height error (its sigma raster, or `k · r²` with r the
//!   range from the head when there is none — stereo depth error grows with range squared);
//! - `unseen`: the fraction of the footprint with no height (forbidden or costly, configurable);
//! - `occlusion`: 1 where the head cannot see the rover's LEDs (risk of losing visual contact).
//!
//! The soft cost of a cell is `Σ weight · value / scale`; a cell is impassable when the slope, the
//! step or the tip-over margin passes its hard limit, or (when forbidden) too much is unseen.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::rover::{RoverLimits, RoverModel};
use super::visibility::{HeadViewpoint, occlusion_raster};
use super::window_stats::{SummedArea, window_max, window_min};
use formats::dem_raster::{ElevationMap, GridGeometry};

/// One weighted layer: its contribution to a cell's cost is `weight · value / scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerWeight {
    /// Weight of the layer in the sum.
    pub weight: f64,
    /// Value of the layer (in its own unit) that costs `weight`.
    pub scale: f64,
}

/// What to do with cells the DEM did not see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UnseenPolicy {
    /// A footprint with more than `max_unseen_fraction` unseen is impassable.
    Forbidden,
    /// Unseen cells only cost (the `unseen` layer weight).
    Costly,
}

/// Everything that shapes the travel cost map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostMapConfig {
    /// Slope layer (radians).
    pub slope: LayerWeight,
    /// Roughness layer (metres RMS).
    pub roughness: LayerWeight,
    /// Step layer (metres).
    pub step: LayerWeight,
    /// Height uncertainty layer (metres, one sigma).
    pub uncertainty: LayerWeight,
    /// Unseen layer (fraction of the footprint).
    pub unseen: LayerWeight,
    /// Occlusion layer (1 = LEDs hidden from the head).
    pub occlusion: LayerWeight,
    /// Hard slope limit, radians; kept below the rover's tilt limit for margin.
    pub slope_limit_rad: f64,
    /// Hard step limit, metres; kept below the rover's step limit for margin.
    pub step_limit_m: f64,
    /// Policy for unseen cells.
    pub unseen_policy: UnseenPolicy,
    /// Largest unseen fraction of a footprint that is still passable under `Forbidden`.
    pub max_unseen_fraction: f64,
    /// Side of the window in which a step is measured, metres (about a track's width).
    pub step_window_m: f64,
    /// Height uncertainty per squared metre of range when the DEM has no sigma raster.
    pub sigma_per_range2: f64,
    /// Head position in S, metres (the lander: on the pan axis, head height above z = 0).
    pub head_m: [f64; 3],
    /// Visibility is computed once per block of this side, metres.
    pub visibility_block_m: f64,
}

impl Default for CostMapConfig {
    fn default() -> Self {
        let slope_limit = 18f64.to_radians();
        Self {
            slope: LayerWeight {
                weight: 1.0,
                scale: slope_limit,
            },
            roughness: LayerWeight {
                weight: 1.0,
                scale: 0.02,
            },
            step: LayerWeight {
                weight: 1.0,
                scale: 0.045,
            },
            uncertainty: LayerWeight {
                weight: 0.5,
                scale: 0.02,
            },
            unseen: LayerWeight {
                weight: 4.0,
                scale: 1.0,
            },
            occlusion: LayerWeight {
                weight: 0.5,
                scale: 1.0,
            },
            slope_limit_rad: slope_limit,
            step_limit_m: 0.045,
            unseen_policy: UnseenPolicy::Forbidden,
            max_unseen_fraction: 0.05,
            step_window_m: 0.05,
            // σ_Z ≈ Z² σ_d / (f b) with f ≈ 2517 px, b = 0.5 m, σ_d ≈ 0.2 px.
            sigma_per_range2: 1.6e-4,
            head_m: [0.0, 0.0, 1.5],
            visibility_block_m: 0.05,
        }
    }
}

/// Why a cell is impassable: a set of hard-limit bits (0 = passable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BlockReasons(pub u8);

impl BlockReasons {
    /// No height at the cell, or too much of the footprint unseen.
    pub const UNSEEN: u8 = 1;
    /// Slope over the footprint above the hard limit.
    pub const SLOPE: u8 = 2;
    /// A step under the footprint above the hard limit.
    pub const STEP: u8 = 4;
    /// Tip-over margin below the rover's limit.
    pub const TIP_OVER: u8 = 8;
    /// Blocked after the path simulation refused a pose there.
    pub const REFUSED_BY_SIMULATION: u8 = 16;

    /// True when no limit is broken.
    pub fn is_passable(self) -> bool {
        self.0 == 0
    }

    /// The broken limits in words, e.g. "slope, step".
    pub fn describe(self) -> String {
        let names = [
            (Self::UNSEEN, "unseen terrain"),
            (Self::SLOPE, "slope"),
            (Self::STEP, "step"),
            (Self::TIP_OVER, "tip-over"),
            (Self::REFUSED_BY_SIMULATION, "refused by simulation"),
        ];
        let v: Vec<&str> = names
            .iter()
            .filter(|(bit, _)| self.0 & bit != 0)
            .map(|(_, n)| *n)
            .collect();
        v.join(", ")
    }
}

/// The per-cell layer values (for reports and PNGs).
#[derive(Debug, Clone, PartialEq)]
pub struct CostLayers {
    /// Slope of the footprint plane, radians (NaN where it cannot be fitted).
    pub slope_rad: Vec<f32>,
    /// RMS residual about the footprint plane, metres.
    pub roughness_m: Vec<f32>,
    /// Largest step under the footprint, metres.
    pub step_m: Vec<f32>,
    /// One-sigma height uncertainty, metres.
    pub sigma_m: Vec<f32>,
    /// Unseen fraction of the footprint.
    pub unseen_fraction: Vec<f32>,
    /// 1 where the LEDs are hidden from the head.
    pub occlusion: Vec<f32>,
}

/// The travel cost map: soft cost per cell (finite, ≥ 0) and hard-limit reasons per cell.
#[derive(Debug, Clone, PartialEq)]
pub struct TravelCostMap {
    grid: GridGeometry,
    cost: Vec<f32>,
    blocked: Vec<u8>,
    layers: Option<CostLayers>,
}

impl TravelCostMap {
    /// A cost map from given costs and block bits (for tests and other sources of cost).
    pub fn from_costs(grid: GridGeometry, cost: Vec<f32>, blocked: Vec<u8>) -> Option<Self> {
        (cost.len() == grid.len()
            && blocked.len() == grid.len()
            && cost.iter().all(|c| c.is_finite() && *c >= 0.0))
        .then_some(Self {
            grid,
            cost,
            blocked,
            layers: None,
        })
    }

    /// Builds the cost map of a DEM for a rover (paper section 4.1).
    pub fn build(
        dem: &ElevationMap,
        rover: &RoverModel,
        limits: &RoverLimits,
        config: &CostMapConfig,
    ) -> Self {
        let g = *dem.grid();
        let (w, h) = (g.width, g.height);
        let z = dem.heights();
        let k_fit = ((rover.footprint_radius_m() / g.cell_m).round() as usize).max(1);
        let k_step = ((0.5 * config.step_window_m / g.cell_m).round() as usize).max(1);

        let plane = fit_planes(z, w, h, k_fit, g.cell_m);
        let step = window_max(
            &local_step(z, w, k_step),
            w,
            (k_fit as f64 * 0.9).round() as usize,
        );
        let sigma: Vec<f32> = match dem.sigma() {
            Some(s) => s.to_vec(),
            None => (0..g.len())
                .into_par_iter()
                .map(|i| {
                    let (x, y) = g.cell_centre(i % w, i / w);
                    let hd = config.head_m;
                    let r2 = (x - hd[0]).powi(2) + (y - hd[1]).powi(2) + hd[2].powi(2);
                    (config.sigma_per_range2 * r2) as f32
                })
                .collect(),
        };
        let occlusion = occlusion_raster(
            dem,
            &HeadViewpoint {
                head_m: config.head_m,
                led_height_m: rover.led_height_m,
                own_ground_radius_m: rover.footprint_radius_m(),
                block_m: config.visibility_block_m,
            },
        );
        let tip_angle = rover.static_tip_angle_rad();
        let layer = |lw: &LayerWeight, v: f32| {
            if v.is_nan() || lw.scale <= 0.0 {
                0.0
            } else {
                lw.weight * f64::from(v) / lw.scale
            }
        };
        let (cost, blocked): (Vec<f32>, Vec<u8>) = (0..g.len())
            .into_par_iter()
            .map(|i| {
                let (slope, rough, unseen) = plane[i];
                let mut bits = 0u8;
                if z[i].is_nan() || slope.is_nan() {
                    bits |= BlockReasons::UNSEEN;
                }
                if config.unseen_policy == UnseenPolicy::Forbidden
                    && f64::from(unseen) > config.max_unseen_fraction
                {
                    bits |= BlockReasons::UNSEEN;
                }
                if f64::from(slope) > config.slope_limit_rad {
                    bits |= BlockReasons::SLOPE;
                }
                if f64::from(step[i]) > config.step_limit_m {
                    bits |= BlockReasons::STEP;
                }
                if tip_angle - f64::from(slope) < limits.min_tip_margin_rad {
                    bits |= BlockReasons::TIP_OVER;
                }
                let c = layer(&config.slope, slope)
                    + layer(&config.roughness, rough)
                    + layer(&config.step, step[i])
                    + layer(&config.uncertainty, sigma[i])
                    + layer(&config.unseen, unseen)
                    + layer(&config.occlusion, occlusion[i]);
                (c.max(0.0) as f32, bits)
            })
            .unzip();
        let layers = CostLayers {
            slope_rad: plane.iter().map(|p| p.0).collect(),
            roughness_m: plane.iter().map(|p| p.1).collect(),
            step_m: step,
            sigma_m: sigma,
            unseen_fraction: plane.iter().map(|p| p.2).collect(),
            occlusion,
        };
        Self {
            grid: g,
            cost,
            blocked,
            layers: Some(layers),
        }
    }

    /// The grid (the DEM's).
    pub fn grid(&self) -> &GridGeometry {
        &self.grid
    }

    /// Soft cost per cell, row-major north-up.
    pub fn costs(&self) -> &[f32] {
        &self.cost
    }

    /// Hard-limit bits per cell (0 = passable).
    pub fn blocked(&self) -> &[u8] {
        &self.blocked
    }

    /// The layer values, when the map was built from a DEM.
    pub fn layers(&self) -> Option<&CostLayers> {
        self.layers.as_ref()
    }

    /// Why the cell at (x, y) is impassable; `None` outside the map.
    pub fn reasons_at(&self, x: f64, y: f64) -> Option<BlockReasons> {
        let (c, r) = self.grid.cell_of(x, y)?;
        Some(BlockReasons(self.blocked[r * self.grid.width + c]))
    }

    /// Marks every cell within `radius_m` of (x, y) impassable for `reason`.
    pub fn block_disc(&mut self, x: f64, y: f64, radius_m: f64, reason: u8) {
        let g = self.grid;
        let k = (radius_m / g.cell_m).ceil() as i64;
        let Some((c0, r0)) = g.cell_of(x, y) else {
            return;
        };
        for dr in -k..=k {
            for dc in -k..=k {
                let (c, r) = (c0 as i64 + dc, r0 as i64 + dr);
                if c < 0
                    || r < 0
                    || (dc * dc + dr * dr) as f64 * g.cell_m.powi(2) > radius_m.powi(2)
                {
                    continue;
                }
                if let Some(i) = g.index(c as usize, r as usize) {
                    self.blocked[i] |= reason;
                }
            }
        }
    }
}

/// Per cell: (slope rad, RMS roughness m, unseen fraction) of the least-squares plane over the
/// window of half-side k. Slope is NaN when fewer than a third of the window's cells are seen.
fn fit_planes(z: &[f32], w: usize, h: usize, k: usize, cell: f64) -> Vec<(f32, f32, f32)> {
    let seen = |c: usize, r: usize| !z[r * w + c].is_nan();
    let zv = |c: usize, r: usize| f64::from(z[r * w + c]);
    let sum = |f: &(dyn Fn(usize, usize) -> f64 + Sync)| {
        SummedArea::new(w, h, |c, r| if seen(c, r) { f(c, r) } else { 0.0 })
    };
    let s1 = sum(&|_, _| 1.0);
    let su = sum(&|c, _| c as f64);
    let sv = sum(&|_, r| r as f64);
    let suu = sum(&|c, _| (c * c) as f64);
    let svv = sum(&|_, r| (r * r) as f64);
    let suv = sum(&|c, r| (c * r) as f64);
    let sz = sum(&zv);
    let suz = sum(&|c, r| c as f64 * zv(c, r));
    let svz = sum(&|c, r| r as f64 * zv(c, r));
    let szz = sum(&|c, r| zv(c, r) * zv(c, r));
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (c, r) = (i % w, i / w);
            let cells = ((c + k + 1).min(w) - c.saturating_sub(k))
                * ((r + k + 1).min(h) - r.saturating_sub(k));
            let n = s1.window(c, r, k);
            let unseen = (1.0 - n / cells as f64) as f32;
            if n < (cells as f64 / 3.0).max(3.0) {
                return (f32::NAN, f32::NAN, unseen);
            }
            let mu = su.window(c, r, k) / n;
            let mv = sv.window(c, r, k) / n;
            let mz = sz.window(c, r, k) / n;
            let cuu = suu.window(c, r, k) / n - mu * mu;
            let cvv = svv.window(c, r, k) / n - mv * mv;
            let cuv = suv.window(c, r, k) / n - mu * mv;
            let cuz = suz.window(c, r, k) / n - mu * mz;
            let cvz = svz.window(c, r, k) / n - mv * mz;
            let czz = szz.window(c, r, k) / n - mz * mz;
            let det = cuu * cvv - cuv * cuv;
            if det <= 1e-9 {
                return (f32::NAN, f32::NAN, unseen);
            }
            // Gradient in metres of height per cell, along columns (+x) and rows (−y).
            let b = (cvv * cuz - cuv * cvz) / det;
            let d = (cuu * cvz - cuv * cuz) / det;
            let slope = (b.hypot(d) / cell).atan();
            let residual = (czz - b * cuz - d * cvz).max(0.0);
            (slope as f32, residual.sqrt() as f32, unseen)
        })
        .collect()
}

/// Max minus min of the seen heights in the window of half-side k around each cell.
fn local_step(z: &[f32], w: usize, k: usize) -> Vec<f32> {
    let hi = window_max(z, w, k);
    let lo = window_min(z, w, k);
    hi.iter().zip(&lo).map(|(a, b)| a - b).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_dem(slope_deg: f64) -> ElevationMap {
        let g = GridGeometry::new(0.0, 0.0, 0.02, 80, 60).unwrap();
        let t = slope_deg.to_radians().tan();
        let heights = (0..g.len())
            .map(|i| {
                let (x, y) = g.cell_centre(i % 80, i / 80);
                (t * (0.6 * x + 0.8 * y)) as f32
            })
            .collect();
        ElevationMap::new(g, heights).unwrap()
    }

    #[test]
    fn slope_layer_measures_a_tilted_plane_within_0_1_degree() {
        let dem = plane_dem(12.0);
        let map = TravelCostMap::build(
            &dem,
            &RoverModel::default(),
            &RoverLimits::default(),
            &CostMapConfig::default(),
        );
        let layers = map.layers().unwrap();
        let i = 30 * 80 + 40;
        assert!((f64::from(layers.slope_rad[i]).to_degrees() - 12.0).abs() < 0.1);
        assert!(layers.roughness_m[i] < 1e-4);
        assert!(map.blocked()[i] == 0);
        let steep = TravelCostMap::build(
            &plane_dem(25.0),
            &RoverModel::default(),
            &RoverLimits::default(),
            &CostMapConfig::default(),
        );
        assert_eq!(
            steep.blocked()[i] & BlockReasons::SLOPE,
            BlockReasons::SLOPE
        );
    }

    #[test]
    fn a_rock_blocks_every_cell_whose_footprint_holds_it() {
        let g = GridGeometry::new(0.0, 0.0, 0.02, 80, 80).unwrap();
        let mut dem = ElevationMap::filled(g, 0.0);
        dem.heights_mut()[40 * 80 + 40] = 0.1;
        let rover = RoverModel::default();
        let map = TravelCostMap::build(
            &dem,
            &rover,
            &RoverLimits::default(),
            &CostMapConfig::default(),
        );
        let (rx, ry) = g.cell_centre(40, 40);
        assert_eq!(
            map.reasons_at(rx, ry).unwrap().0 & BlockReasons::STEP,
            BlockReasons::STEP
        );
        // Beyond the footprint radius plus the step window the rock no longer matters.
        let far = rover.footprint_radius_m() + 0.1;
        assert!(map.reasons_at(rx + far, ry).unwrap().is_passable());
        assert!(map.reasons_at(rx, ry - far).unwrap().is_passable());
    }
}
