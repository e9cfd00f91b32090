//! The planetary site's heightfield (issue 3, item 2): seeded fractal relief, craters with raised
//! rims, scattered rocks of a power-law size distribution, a flat mode (the paper's planar
//! calibration experiment, section 2.3), or heights loaded from a float32 TIFF.

use std::path::Path;

use rand::Rng;
use rayon::prelude::*;

use crate::heightfield::Heightfield;
use crate::noise::fractal;
use crate::scene::{Scene, TerrainKind};
use crate::{RngStream, SimError, rng_for};

/// Builds the heightfield a scene describes.
pub fn build_terrain(scene: &Scene) -> Result<Heightfield, SimError> {
    let t = &scene.terrain;
    match t.kind {
        TerrainKind::Flat => {
            let n = ((2.0 * t.half_extent_m / t.cell_m).ceil() as usize).max(1) + 1;
            let x0 = -0.5 * (n - 1) as f64 * t.cell_m;
            Heightfield::new(x0, x0, t.cell_m, n, n, vec![0.0; n * n])
        }
        TerrainKind::Rocky => Ok(rocky(scene)?),
        TerrainKind::Tiff => {
            let path = t.tiff_path.as_deref().ok_or_else(|| {
                SimError::Scene("terrain.tiff_path is required for kind = \"tiff\"".into())
            })?;
            load_tiff(path, t.cell_m)
        }
    }
}

fn rocky(scene: &Scene) -> Result<Heightfield, SimError> {
    let t = &scene.terrain;
    let n = ((2.0 * t.half_extent_m / t.cell_m).ceil() as usize) + 1;
    let cell = t.cell_m;
    let x0 = -0.5 * (n - 1) as f64 * cell;
    let seed = scene.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x7E44;
    // Fractal relief, then scaled to the configured RMS.
    let mut heights: Vec<f32> = (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (i, j) = (k % n, k / n);
            let (x, y) = (x0 + i as f64 * cell, x0 + j as f64 * cell);
            fractal(
                seed,
                x,
                y,
                t.relief_wavelength_m,
                2.0 * cell,
                t.relief_roughness,
                0.0,
            ) as f32
        })
        .collect();
    let mean = heights.iter().map(|&h| f64::from(h)).sum::<f64>() / heights.len() as f64;
    let rms = (heights
        .iter()
        .map(|&h| (f64::from(h) - mean).powi(2))
        .sum::<f64>()
        / heights.len() as f64)
        .sqrt();
    let gain = if rms > 0.0 { t.relief_rms_m / rms } else { 0.0 };
    for h in &mut heights {
        *h = ((f64::from(*h) - mean) * gain) as f32;
    }
    let mut grid = Grid {
        x0,
        cell,
        n,
        heights,
    };
    let mut rng = rng_for(scene.seed, RngStream::Terrain);
    let half = t.half_extent_m;
    let rover_start = (scene.rover.start_x_m, scene.rover.start_y_m);
    let keep_clear = |x: f64, y: f64, r: f64| {
        (x * x + y * y).sqrt() < t.clear_radius_m + r
            || (scene.rover.present
                && ((x - rover_start.0).powi(2) + (y - rover_start.1).powi(2)).sqrt() < 0.4 + r)
    };
    for _ in 0..t.crater_count {
        let radius = rng.gen_range(t.crater_radius_min_m..=t.crater_radius_max_m);
        let (cx, cy) = (rng.gen_range(-half..half), rng.gen_range(-half..half));
        if keep_clear(cx, cy, 1.5 * radius) {
            continue;
        }
        grid.stamp_crater(cx, cy, radius);
    }
    let area = (2.0 * half).powi(2);
    let count = (t.rock_density_per_m2 * area).round() as usize;
    let ratio = (t.rock_diameter_min_m / t.rock_diameter_max_m).powf(t.rock_size_exponent);
    for k in 0..count {
        // Truncated power law N(>D) ∝ D^−k by inverse transform.
        let u: f64 = rng.r#gen();
        let diameter =
            t.rock_diameter_min_m * (1.0 - u * (1.0 - ratio)).powf(-1.0 / t.rock_size_exponent);
        let (cx, cy) = (rng.gen_range(-half..half), rng.gen_range(-half..half));
        let rock = Rock {
            x: cx,
            y: cy,
            semi_a: 0.5 * diameter * rng.gen_range(0.8..1.2),
            semi_b: 0.5 * diameter * rng.gen_range(0.6..1.0),
            angle: rng.gen_range(0.0..std::f64::consts::PI),
            height: diameter * rng.gen_range(0.25..0.55),
            burial: rng.gen_range(0.1..0.35),
            seed: seed ^ (k as u64).wrapping_mul(0x9E37),
        };
        if keep_clear(cx, cy, rock.semi_a) {
            continue;
        }
        grid.stamp_rock(&rock);
    }
    Heightfield::new(x0, x0, cell, n, n, grid.heights)
}

struct Grid {
    x0: f64,
    cell: f64,
    n: usize,
    heights: Vec<f32>,
}

struct Rock {
    x: f64,
    y: f64,
    semi_a: f64,
    semi_b: f64,
    angle: f64,
    height: f64,
    burial: f64,
    seed: u64,
}

impl Grid {
    /// Vertex index range covering [c − r, c + r].
    fn span(&self, c: f64, r: f64) -> std::ops::Range<usize> {
        let lo = ((c - r - self.x0) / self.cell).floor().max(0.0) as usize;
        let hi = (((c + r - self.x0) / self.cell).ceil() as usize + 1).min(self.n);
        lo.min(hi)..hi
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        let i = (((x - self.x0) / self.cell).round().max(0.0) as usize).min(self.n - 1);
        let j = (((y - self.x0) / self.cell).round().max(0.0) as usize).min(self.n - 1);
        f64::from(self.heights[j * self.n + i])
    }

    /// A bowl 0.18 R deep with a rim 0.04 R high that falls off as (R/r)³ outside.
    fn stamp_crater(&mut self, cx: f64, cy: f64, radius: f64) {
        let (depth, rim) = (0.18 * radius, 0.04 * radius);
        let reach = 3.0 * radius;
        for j in self.span(cy, reach) {
            for i in self.span(cx, reach) {
                let (x, y) = (
                    self.x0 + i as f64 * self.cell,
                    self.x0 + j as f64 * self.cell,
                );
                let r = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() / radius;
                let dz = if r < 1.0 {
                    depth * (r * r - 1.0) + rim
                } else {
                    rim / (r * r * r)
                };
                // Fade to zero at the edge of the stamp so there is no step.
                let fade = ((3.0 - r) / 0.5).clamp(0.0, 1.0);
                self.heights[j * self.n + i] += (dz * fade) as f32;
            }
        }
    }

    /// A partly buried super-ellipsoid with a little surface noise, merged by max().
    fn stamp_rock(&mut self, rock: &Rock) {
        let base = self.at(rock.x, rock.y) - rock.burial * rock.height;
        let reach = rock.semi_a.max(rock.semi_b) * 1.3;
        let (s, c) = rock.angle.sin_cos();
        for j in self.span(rock.y, reach) {
            for i in self.span(rock.x, reach) {
                let (x, y) = (
                    self.x0 + i as f64 * self.cell,
                    self.x0 + j as f64 * self.cell,
                );
                let (dx, dy) = (x - rock.x, y - rock.y);
                let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
                let wobble = 1.0
                    + 0.25
                        * crate::noise::value_noise(
                            rock.seed,
                            3.0 * lx / rock.semi_a,
                            3.0 * ly / rock.semi_a,
                        );
                let q = ((lx / rock.semi_a).powi(2) + (ly / rock.semi_b).powi(2)).sqrt() / wobble;
                if q >= 1.0 {
                    continue;
                }
                let z = base + rock.height * (1.0 - q.powf(3.0)).powf(0.45);
                let h = &mut self.heights[j * self.n + i];
                *h = h.max(z as f32);
            }
        }
    }
}

/// Loads heights from a one-band float TIFF, `cell` metres apart, centred on the pan axis. Row 0
/// of the file is the largest y (north-up, the DEM convention of DESIGN section 3).
pub fn load_tiff(path: &Path, cell: f64) -> Result<Heightfield, SimError> {
    let (w, h, samples) = formats::geotiff::read_float_tiff(path)?;
    let bad = |what: String| SimError::Terrain(format!("{}: {what}", path.display()));
    // Flip to rows of increasing y.
    let mut heights = Vec::with_capacity(w * h);
    for row in (0..h).rev() {
        heights.extend_from_slice(&samples[row * w..(row + 1) * w]);
    }
    let x0 = -0.5 * (w - 1) as f64 * cell;
    let y0 = -0.5 * (h - 1) as f64 * cell;
    Heightfield::new(x0, y0, cell, w, h, heights).map_err(|e| bad(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Scene {
        let mut s = Scene::default();
        s.terrain.half_extent_m = 6.0;
        s.terrain.cell_m = 0.04;
        s.terrain.rock_density_per_m2 = 0.5;
        s
    }

    #[test]
    fn a_terrain_tiff_loads_north_up_and_centred_and_an_integer_one_is_refused() {
        use formats::dem_raster::GridGeometry;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("terrain.tif");
        // 3 columns × 2 rows; file row 0 is the north (largest y) row.
        let grid = GridGeometry::new(0.0, 0.0, 1.0, 3, 2).unwrap();
        let samples = [10.0f32, 11.0, 12.0, 20.0, 21.0, 22.0];
        formats::geotiff::write_raster(&path, &grid, &samples).unwrap();
        let hf = load_tiff(&path, 0.5).unwrap();
        // Centred on the pan axis: x in {-0.5, 0, 0.5}, y in {-0.25, 0.25}.
        assert_eq!(hf.height(-0.5, 0.25), 10.0, "north-west corner");
        assert_eq!(hf.height(0.5, -0.25), 22.0, "south-east corner");
        let ints = dir.path().join("ints.tif");
        let file = std::fs::File::create(&ints).unwrap();
        tiff::encoder::TiffEncoder::new(file)
            .unwrap()
            .write_image::<tiff::encoder::colortype::Gray16>(2, 2, &[1, 2, 3, 4])
            .unwrap();
        let err = load_tiff(&ints, 0.5).unwrap_err().to_string();
        assert!(err.contains("ints.tif") && err.contains("float32"), "{err}");
    }

    #[test]
    fn rocky_terrain_has_the_configured_relief_and_rocks() {
        let hf = build_terrain(&small()).unwrap();
        let (lo, hi) = hf.z_range();
        assert!(hi > 0.1, "rocks should stand out: max {hi}");
        assert!(lo < -0.05, "relief and craters go below zero: min {lo}");
        // The lander's surroundings are clear of rocks: only the gentle relief there.
        assert!(hf.height(0.3, 0.2).abs() < 0.3);
    }

    #[test]
    fn same_seed_same_terrain_other_seed_other_terrain() {
        let a = build_terrain(&small()).unwrap();
        let b = build_terrain(&small()).unwrap();
        let mut other = small();
        other.seed = 2;
        let c = build_terrain(&other).unwrap();
        let probe = |hf: &Heightfield| {
            (0..200)
                .map(|k| hf.height(-5.0 + 0.05 * k as f64, 1.3))
                .collect::<Vec<_>>()
        };
        assert_eq!(probe(&a), probe(&b));
        let diff: f64 = probe(&a)
            .iter()
            .zip(probe(&c))
            .map(|(x, y)| (x - y).abs())
            .sum::<f64>()
            / 200.0;
        assert!(diff > 0.01, "different seeds must differ: {diff}");
    }
}
