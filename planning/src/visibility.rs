//! Visibility of the rover's LEDs from the imaging head (paper section 4.1, "risk of losing visual
//! contact"): a line-of-sight test over the DEM from the head to the LEDs of a rover standing on
//! each cell.

use rayon::prelude::*;

use formats::dem_raster::ElevationMap;

/// Where the head is and how finely visibility is sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadViewpoint {
    /// Head position (x, y, z) in S, metres (default (0, 0, head_height)).
    pub head_m: [f64; 3],
    /// Height of the LEDs above the ground under the rover, metres.
    pub led_height_m: f64,
    /// Terrain within this distance of the rover is the rover's own ground, not an occluder.
    pub own_ground_radius_m: f64,
    /// Visibility is computed once per block of about this side, metres.
    pub block_m: f64,
}

/// For each DEM cell, 1.0 where terrain hides the LEDs of a rover standing there from the head,
/// 0.0 where they are in view; unseen cells along the ray do not occlude (they are usually the
/// shadows behind the rocks that do).
pub fn occlusion_raster(dem: &ElevationMap, view: &HeadViewpoint) -> Vec<f32> {
    let g = *dem.grid();
    let block = ((view.block_m / g.cell_m).round() as usize).max(1);
    let (bw, bh) = (g.width.div_ceil(block), g.height.div_ceil(block));
    let blocks: Vec<f32> = (0..bw * bh)
        .into_par_iter()
        .map(|b| {
            let col = ((b % bw) * block + block / 2).min(g.width - 1);
            let row = ((b / bw) * block + block / 2).min(g.height - 1);
            let (x, y) = g.cell_centre(col, row);
            let z = dem.height(col, row).unwrap_or(f32::NAN);
            if z.is_nan() {
                return 0.0;
            }
            let led = [x, y, f64::from(z) + view.led_height_m];
            if line_of_sight_blocked(dem, led, view) {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut out = vec![0.0; g.len()];
    out.par_chunks_mut(g.width)
        .enumerate()
        .for_each(|(row, line)| {
            for (col, o) in line.iter_mut().enumerate() {
                *o = blocks[(row / block) * bw + col / block];
            }
        });
    out
}

/// True when DEM terrain rises above the straight segment from `led` to the head.
pub fn line_of_sight_blocked(dem: &ElevationMap, led: [f64; 3], view: &HeadViewpoint) -> bool {
    let h = view.head_m;
    let d = [h[0] - led[0], h[1] - led[1], h[2] - led[2]];
    let horizontal = d[0].hypot(d[1]);
    let step = dem.grid().cell_m;
    if horizontal <= view.own_ground_radius_m {
        return false;
    }
    let n = (horizontal / step).ceil() as usize;
    let first = (view.own_ground_radius_m / step).ceil() as usize;
    (first..n).any(|i| {
        let t = i as f64 / n as f64;
        let z_ray = led[2] + t * d[2];
        let z = dem.height_nearest(led[0] + t * d[0], led[1] + t * d[1]);
        !z.is_nan() && f64::from(z) > z_ray
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    #[test]
    fn a_wall_hides_the_cells_behind_it_only() {
        // Flat ground x ∈ [0, 6) m, a 0.5 m wall at x ∈ [3, 3.1): head at the origin, 1.5 m up.
        let g = GridGeometry::new(0.0, -0.5, 0.02, 300, 50).unwrap();
        let mut dem = ElevationMap::filled(g, 0.0);
        for row in 0..50 {
            for col in 150..155 {
                dem.heights_mut()[row * 300 + col] = 0.5;
            }
        }
        let view = HeadViewpoint {
            head_m: [0.0, 0.0, 1.5],
            led_height_m: 0.12,
            own_ground_radius_m: 0.2,
            block_m: 0.02,
        };
        let occ = occlusion_raster(&dem, &view);
        let at = |x: f64| occ[25 * 300 + (x / 0.02) as usize];
        // The shadow of a 0.5 m wall at 3.1 m seen from 1.5 m reaches to where the ray through the
        // wall top comes down to LED height: x = 3.1 · 1.38 / 1.0 ≈ 4.28 m.
        assert_eq!(at(2.5), 0.0);
        assert_eq!(at(3.6), 1.0);
        assert_eq!(at(4.1), 1.0);
        assert_eq!(at(4.5), 0.0);
    }
}
