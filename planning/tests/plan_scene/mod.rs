//! A synthetic rocky site with known ground truth for the planner's tests and benchmark.
//!
//! `sim-hw` was not committed with a heightfield API when these tests were written, so the scene
//! is generated here with the statistics of `sim-hw`'s default `TerrainConfig`: fractal relief
//! (RMS 8 cm, longest wavelength 8 m, amplitude ratio 0.5 per octave), rocks with a power-law size
//! distribution N(>D) ∝ D^−2 between 6 and 90 cm (half-buried ellipsoids), a few craters with rims,
//! and a clear disc of 1 m around the lander. The surface is a continuous function, so the true
//! terrain can be sampled on any grid.
#![allow(dead_code)]

use formats::dem_raster::{ElevationMap, GridGeometry};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Knobs of the scene.
#[derive(Debug, Clone, Copy)]
pub struct SceneParams {
    pub relief_rms_m: f64,
    pub relief_wavelength_m: f64,
    pub rock_density_per_m2: f64,
    pub rock_d_min_m: f64,
    pub rock_d_max_m: f64,
    pub crater_count: usize,
    pub clear_radius_m: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            relief_rms_m: 0.08,
            relief_wavelength_m: 8.0,
            rock_density_per_m2: 0.12,
            rock_d_min_m: 0.06,
            rock_d_max_m: 0.9,
            crater_count: 6,
            clear_radius_m: 1.0,
        }
    }
}

struct Wave {
    kx: f64,
    ky: f64,
    phase: f64,
    amp: f64,
}

struct Rock {
    x: f64,
    y: f64,
    radius: f64,
    height: f64,
}

struct Crater {
    x: f64,
    y: f64,
    radius: f64,
    depth: f64,
}

/// The true terrain: z(x, y) in S.
pub struct RockyScene {
    waves: Vec<Wave>,
    rocks: Vec<Rock>,
    craters: Vec<Crater>,
}

impl RockyScene {
    /// A scene covering [x0, x1] × [y0, y1] (rocks and craters are placed there).
    pub fn new(seed: u64, bounds: [f64; 4], p: SceneParams) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let [x0, x1, y0, y1] = bounds;
        let mut waves = Vec::new();
        let mut amp = 1.0;
        let mut sum_sq = 0.0;
        let mut wavelength = p.relief_wavelength_m;
        while wavelength > 0.05 {
            for _ in 0..4 {
                let dir: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                let k = std::f64::consts::TAU / wavelength * rng.gen_range(0.8..1.25);
                waves.push(Wave {
                    kx: k * dir.cos(),
                    ky: k * dir.sin(),
                    phase: rng.gen_range(0.0..std::f64::consts::TAU),
                    amp,
                });
                sum_sq += amp * amp / 2.0;
            }
            amp *= 0.5;
            wavelength *= 0.5;
        }
        let norm = p.relief_rms_m / sum_sq.sqrt();
        for w in &mut waves {
            w.amp *= norm;
        }
        let area = (x1 - x0) * (y1 - y0);
        let n_rocks = (p.rock_density_per_m2 * area).round() as usize;
        let k = 2.0;
        let ratio = (p.rock_d_min_m / p.rock_d_max_m).powf(k);
        let mut rocks = Vec::new();
        while rocks.len() < n_rocks {
            let (x, y) = (rng.gen_range(x0..x1), rng.gen_range(y0..y1));
            let u: f64 = rng.r#gen();
            let d = p.rock_d_min_m * (1.0 - u * (1.0 - ratio)).powf(-1.0 / k);
            if x.hypot(y) < p.clear_radius_m + d {
                continue;
            }
            rocks.push(Rock {
                x,
                y,
                radius: 0.5 * d,
                height: d * rng.gen_range(0.25..0.5),
            });
        }
        let mut craters = Vec::new();
        while craters.len() < p.crater_count {
            let (x, y) = (rng.gen_range(x0..x1), rng.gen_range(y0..y1));
            let radius = rng.gen_range(0.5..2.5) * ((x1 - x0).min(y1 - y0) / 20.0).clamp(0.3, 1.0);
            if x.hypot(y) < p.clear_radius_m + 1.5 * radius {
                continue;
            }
            craters.push(Crater {
                x,
                y,
                radius,
                depth: 0.12 * radius,
            });
        }
        Self {
            waves,
            rocks,
            craters,
        }
    }

    /// True height at (x, y).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let mut z: f64 = self
            .waves
            .iter()
            .map(|w| w.amp * (w.kx * x + w.ky * y + w.phase).sin())
            .sum();
        for c in &self.craters {
            let r = (x - c.x).hypot(y - c.y) / c.radius;
            if r < 1.0 {
                z += c.depth * (r * r - 0.7);
            } else if r < 1.6 {
                let t = (r - 1.0) / 0.6;
                z += 0.3 * c.depth * (1.0 - t) * (1.0 - t);
            }
        }
        let base = z;
        for rk in &self.rocks {
            let d2 = ((x - rk.x).powi(2) + (y - rk.y).powi(2)) / (rk.radius * rk.radius);
            if d2 < 1.0 {
                z = z.max(base + rk.height * (1.0 - d2).sqrt());
            }
        }
        z
    }

    /// The true terrain sampled at the cell centres of a grid.
    pub fn sample(&self, grid: GridGeometry) -> ElevationMap {
        let heights: Vec<f32> = (0..grid.len())
            .into_par_iter()
            .map(|i| {
                let (x, y) = grid.cell_centre(i % grid.width, i / grid.width);
                self.height(x, y) as f32
            })
            .collect();
        ElevationMap::new(grid, heights).unwrap()
    }

    /// A "measured" DEM: the truth on `grid` plus Gaussian height noise of `sigma_m`.
    pub fn measured(&self, grid: GridGeometry, sigma_m: f64, seed: u64) -> ElevationMap {
        let mut dem = self.sample(grid);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for z in dem.heights_mut() {
            // Box–Muller.
            let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.r#gen());
            let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            *z += (sigma_m * n) as f32;
        }
        dem
    }
}
