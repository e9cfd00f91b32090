//! The crease term of the height σ: a cell across which the terrain steps (a rock's edge, a
//! crater's rim, the edge of a shadow) has a height that is ambiguous by about the step, however
//! well its crossing was measured. The disparity σ and the geometry cannot see this; the DEM's
//! own heights can. For each filled cell, δ is how far its height departs from the line through
//! its two neighbours along a row or a column ([`CREASE_SPAN_M`] away) (where one of them is unseen, from the line
//! through the two cells on the seen side: the last cell before a hole may be an edge), and σ
//! becomes max(σ, δ / divisor). A plane, tilted or not, has δ = 0 wherever a cell has both
//! neighbours, or two seen cells on one side (with only one seen neighbour in all, δ is that
//! neighbour's difference, slope included).

use rayon::prelude::*;

use formats::dem_raster::GridGeometry;

/// Default divisor of the crease term (`DemParams::crease_divisor`): 3σ covers twice the
/// departure. Chosen on the full-size survey of scene seed 1 (BENCHMARKS.md, DEM).
pub const DEFAULT_CREASE_DIVISOR: f64 = 1.5;

/// How far from a cell its neighbours in the crease term are, metres (rounded to whole cells,
/// at least one): the cell size the divisor was chosen at.
pub const CREASE_SPAN_M: f64 = 0.05;

/// The new σ of every cell (NaN where unseen) and how many cells had their σ raised; the term
/// raises no σ above `largest` (the build passes half the relief band: a gross height error
/// must not spread metres of σ to its neighbours). `heights` and `sigma` are row-major on
/// `grid`; returns `sigma` unchanged when they do not match it or `divisor` is not positive.
pub fn crease_sigma(
    heights: &[f32],
    sigma: &[f32],
    grid: &GridGeometry,
    divisor: f64,
    largest: f64,
) -> (Vec<f32>, usize) {
    if heights.len() != grid.len()
        || sigma.len() != grid.len()
        || divisor.is_nan()
        || divisor <= 0.0
    {
        return (sigma.to_vec(), 0);
    }
    let (w, h) = (grid.width, grid.height);
    // Neighbours CREASE_SPAN_M away (at least the next cell), so the term does not shrink on a
    // finer grid, where the matcher's smoothing spreads a step over more cells.
    let span = (CREASE_SPAN_M / grid.cell_m).round().max(1.0) as isize;
    // The height `k` cells from (c, r) along (dc, dr); None off the grid, NaN where unseen.
    let at = |c: usize, r: usize, (dc, dr): (isize, isize), k: isize| {
        let (cc, rr) = (c as isize + k * dc, r as isize + k * dr);
        (cc >= 0 && rr >= 0 && (cc as usize) < w && (rr as usize) < h)
            .then(|| heights[rr as usize * w + cc as usize])
    };
    let out: Vec<f32> = (0..grid.len())
        .into_par_iter()
        .map(|i| {
            let z = heights[i];
            if !z.is_finite() {
                return sigma[i];
            }
            let (c, r) = (i % w, i / w);
            // One side seen and the other not: the line through the seen side's two cells.
            let one_sided =
                |dir: (isize, isize)| match (at(c, r, dir, span), at(c, r, dir, 2 * span)) {
                    (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
                        (z - (2.0 * a - b)).abs()
                    }
                    (Some(a), _) if a.is_finite() => (z - a).abs(),
                    _ => 0.0,
                };
            let departure = [(1, 0), (0, 1)]
                .into_iter()
                .map(|(dc, dr)| {
                    let (ahead, behind) = (at(c, r, (dc, dr), span), at(c, r, (-dc, -dr), span));
                    match (ahead, behind) {
                        (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
                            (z - 0.5 * (a + b)).abs()
                        }
                        // The grid's border tells nothing; an unseen neighbour is an edge.
                        (Some(a), Some(_)) if a.is_finite() => one_sided((dc, dr)),
                        (Some(_), Some(b)) if b.is_finite() => one_sided((-dc, -dr)),
                        _ => 0.0,
                    }
                })
                .fold(0.0f32, f32::max);
            sigma[i].max((departure / divisor as f32).min(largest as f32))
        })
        .collect();
    let raised = out.iter().zip(sigma).filter(|(new, old)| new > old).count();
    (out, raised)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(width: usize, height: usize) -> GridGeometry {
        GridGeometry {
            x_min: 0.0,
            y_min: 0.0,
            cell_m: 0.05,
            width,
            height,
        }
    }

    #[test]
    fn a_tilted_plane_keeps_its_sigma_at_its_border_and_beside_a_hole() {
        // Column 12 unseen.
        let g = grid(20, 10);
        let heights: Vec<f32> = (0..g.len())
            .map(|i| match (i % 20, i / 20) {
                (12, _) => f32::NAN,
                (c, r) => 0.3 * c as f32 * 0.05 - 0.1 * r as f32 * 0.05,
            })
            .collect();
        let sigma: Vec<f32> = heights
            .iter()
            .map(|h| if h.is_nan() { f32::NAN } else { 0.002 })
            .collect();
        let (new, _) = crease_sigma(&heights, &sigma, &g, DEFAULT_CREASE_DIVISOR, 0.5);
        for (n, s) in new.iter().zip(&sigma).filter(|(_, s)| s.is_finite()) {
            assert!((n - s).abs() < 1e-4, "{n} vs {s}");
        }
    }

    #[test]
    fn cells_at_a_step_and_before_a_hole_get_sigma_from_the_step() {
        // A 0.2 m step between columns 9 and 10, and a hole (unseen) at column 15 onwards.
        let g = grid(20, 5);
        let heights: Vec<f32> = (0..g.len())
            .map(|i| match i % 20 {
                c if c >= 15 => f32::NAN,
                c if c >= 10 => 0.2,
                _ => 0.0,
            })
            .collect();
        let sigma: Vec<f32> = heights
            .iter()
            .map(|h| if h.is_nan() { f32::NAN } else { 0.002 })
            .collect();
        let (new, raised) = crease_sigma(&heights, &sigma, &g, 1.5, 0.5);
        let at = |c: usize| new[2 * 20 + c];
        // Either side of the step departs 0.1 m from its neighbours' mean.
        assert!((at(9) - 0.1 / 1.5).abs() < 1e-6 && (at(10) - 0.1 / 1.5).abs() < 1e-6);
        // The last cell before the hole is level with its one neighbour; away from both, σ
        // is untouched; in the hole it stays NaN.
        assert_eq!(at(14), 0.002);
        assert_eq!(at(5), 0.002);
        assert!(at(16).is_nan());
        assert_eq!(raised, 2 * 5);
    }
}
