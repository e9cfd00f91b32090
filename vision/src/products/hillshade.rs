//! Hillshade: Lambertian shading of the DEM under a distant sun, from Horn's slopes.

use rayon::prelude::*;

use formats::dem_raster::ElevationMap;
use formats::image::GreyImage;

/// A distant light for [`hillshade`]. The azimuth is measured in the xy-plane of S from +x
/// towards +y (counter-clockwise seen from above, the convention of `sim-hw`'s scene sun), the
/// elevation up from the xy-plane; both in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sun {
    /// Azimuth, degrees from +x towards +y of S.
    pub azimuth_deg: f64,
    /// Elevation above the xy-plane of S, degrees.
    pub elevation_deg: f64,
}

impl Default for Sun {
    /// Light from +x/+y (the upper left of a north-up image, the cartographic habit) at 45°.
    fn default() -> Self {
        Self {
            azimuth_deg: 135.0,
            elevation_deg: 45.0,
        }
    }
}

impl Sun {
    /// Unit vector towards the sun in S.
    pub fn direction(&self) -> [f64; 3] {
        let (az, el) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
    }
}

/// The 8-bit hillshade value of a surface with slopes `dz/dx`, `dz/dy` (S axes): nodata is 0,
/// so a valid cell maps `max(0, n·sun)` ∈ [0, 1] to `1 + round(254 · n·sun)` ∈ [1, 255].
pub fn hillshade_value(dz_dx: f64, dz_dy: f64, sun: &[f64; 3]) -> u16 {
    let norm = (dz_dx * dz_dx + dz_dy * dz_dy + 1.0).sqrt();
    let cos = (-dz_dx * sun[0] - dz_dy * sun[1] + sun[2]) / norm;
    1 + (254.0 * cos.clamp(0.0, 1.0)).round() as u16
}

/// Hillshade of a DEM, one 8-bit pixel per cell, north-up like the DEM (row 0 = largest y).
///
/// Slopes are Horn's 3 × 3 weighted differences (`dz/dx = ((c + 2f + i) − (a + 2d + g)) / 8h`
/// with the neighbours `a b c / d e f / g h i`, row `a b c` the northern one). A neighbour that
/// is unseen or outside the grid turns its central difference into a one-sided one through the
/// middle sample of that line, and a line with no difference left drops out of the weighted mean
/// (so borders and hole edges keep the true slope of a plane). Unseen (NaN) cells are 0 (black, nodata); valid cells are 1…255, see
/// [`hillshade_value`].
pub fn hillshade(dem: &ElevationMap, sun: Sun) -> GreyImage {
    let grid = *dem.grid();
    let (w, h) = (grid.width, grid.height);
    let heights = dem.heights();
    let s = sun.direction();
    let mut pixels = vec![0u16; w * h];
    pixels.par_chunks_mut(w).enumerate().for_each(|(row, out)| {
        for (col, px) in out.iter_mut().enumerate() {
            let e = heights[row * w + col];
            if !e.is_finite() {
                continue;
            }
            let (dz_dx, dz_dy) = horn_slopes(heights, w, h, col, row, grid.cell_m);
            *px = hillshade_value(dz_dx, dz_dy, &s);
        }
    });
    GreyImage {
        width: w,
        height: h,
        bits: 8,
        pixels,
    }
}

/// Horn's slopes `(dz/dx, dz/dy)` in S at cell `(col, row)` whose height is finite.
pub(crate) fn horn_slopes(
    heights: &[f32],
    w: usize,
    h: usize,
    col: usize,
    row: usize,
    cell_m: f64,
) -> (f64, f64) {
    let raw = |dc: isize, dr: isize| -> Option<f64> {
        let (c, r) = (col as isize + dc, row as isize + dr);
        if c < 0 || r < 0 || c >= w as isize || r >= h as isize {
            return None;
        }
        let v = heights[r as usize * w + c as usize];
        v.is_finite().then_some(f64::from(v))
    };
    // Horn's slope is the 1-2-1 weighted mean of three central differences; a difference with a
    // missing end becomes one-sided through the middle sample, and a line with no difference
    // drops out of the mean (exact on a plane either way).
    let line = |d: &dyn Fn(isize) -> (isize, isize)| -> Option<f64> {
        let at = |k: isize| {
            let (dc, dr) = d(k);
            raw(dc, dr)
        };
        match (at(-1), at(0), at(1)) {
            (Some(lo), _, Some(hi)) => Some((hi - lo) / 2.0),
            (Some(lo), Some(mid), None) => Some(mid - lo),
            (None, Some(mid), Some(hi)) => Some(hi - mid),
            _ => None,
        }
    };
    let mean = |diffs: [Option<f64>; 3]| -> f64 {
        let (mut sum, mut weight) = (0.0, 0.0);
        for (diff, w) in diffs.into_iter().zip([1.0, 2.0, 1.0]) {
            if let Some(v) = diff {
                sum += w * v;
                weight += w;
            }
        }
        if weight > 0.0 { sum / weight } else { 0.0 }
    };
    // Along +x within rows north (−1), centre, south (+1).
    let dz_dx = mean([-1isize, 0, 1].map(|r| line(&|k| (k, r)))) / cell_m;
    // Along +y = towards row −1, within columns west, centre, east.
    let dz_dy = mean([-1isize, 0, 1].map(|c| line(&|k| (c, -k)))) / cell_m;
    (dz_dx, dz_dy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    fn plane(a: f64, b: f64, nan_cells: &[usize]) -> ElevationMap {
        let grid = GridGeometry::new(-1.0, 2.0, 0.05, 30, 20).unwrap();
        let mut heights = Vec::new();
        for row in 0..grid.height {
            for col in 0..grid.width {
                let (x, y) = grid.cell_centre(col, row);
                heights.push((a * x + b * y + 0.3) as f32);
            }
        }
        for &i in nan_cells {
            heights[i] = f32::NAN;
        }
        ElevationMap::new(grid, heights).unwrap()
    }

    #[test]
    fn hillshade_of_tilted_plane_equals_analytic_within_one_level() {
        for (a, b) in [(0.3, -0.2), (-0.5, 0.1), (0.0, 0.0), (1.2, 0.7)] {
            for sun in [
                Sun::default(),
                Sun {
                    azimuth_deg: 20.0,
                    elevation_deg: 30.0,
                },
            ] {
                let dem = plane(a, b, &[45, 46, 300]);
                let img = hillshade(&dem, sun);
                // Analytic: the plane's normal (−a, −b, 1)/|·| against the sun vector.
                let (az, el) = (sun.azimuth_deg.to_radians(), sun.elevation_deg.to_radians());
                let cos = (-a * el.cos() * az.cos() - b * el.cos() * az.sin() + el.sin())
                    / (a * a + b * b + 1.0).sqrt();
                let want = 1.0 + 254.0 * cos.max(0.0);
                for (i, &px) in img.pixels.iter().enumerate() {
                    if [45, 46, 300].contains(&i) {
                        assert_eq!(px, 0, "nodata cell {i} must be black");
                    } else {
                        assert!(
                            (f64::from(px) - want).abs() <= 1.0,
                            "cell {i}: {px} vs analytic {want:.2} (a {a}, b {b})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn sun_side_slope_is_brighter_than_far_side() {
        // A slope rising to +x, sun in +x: the face looks away from the sun, darker than flat.
        let sun = Sun {
            azimuth_deg: 0.0,
            elevation_deg: 45.0,
        };
        let flat = hillshade(&plane(0.0, 0.0, &[]), sun).pixels[0];
        let away = hillshade(&plane(0.5, 0.0, &[]), sun).pixels[0];
        let towards = hillshade(&plane(-0.5, 0.0, &[]), sun).pixels[0];
        assert!(away < flat && flat < towards, "{away} {flat} {towards}");
    }
}
