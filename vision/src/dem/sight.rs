//! Where the shadow pass ([`super::shadow`]) looks from, and the DEM's summits it steps the
//! sight over.

use formats::dem_raster::GridGeometry;

/// Where the shadow test looks from: the left and right camera centres at pan zero, in S
/// (metres). Every pair turns the head about the pan axis (the z axis of S), so for a cell at
/// azimuth φ the pass turns both centres by φ: the cameras of the pair looking at the cell.
/// A cell is in a shadow when the sight from either camera grazes a nearer point (the DEM
/// needs it seen by both).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewpoints {
    /// The left camera's centre at pan zero.
    pub left: [f64; 3],
    /// The right camera's centre at pan zero.
    pub right: [f64; 3],
}

impl Viewpoints {
    /// One eye on the pan axis at height `z` (both cameras there).
    pub fn on_axis(z: f64) -> Self {
        Self {
            left: [0.0, 0.0, z],
            right: [0.0, 0.0, z],
        }
    }

    /// Both camera centres turned about the pan axis to the azimuth of the point (x, y): an
    /// approximation of the pair that saw the cell, whose pan differs from that azimuth by up to
    /// half the field of view (about 0.1 m in camera position).
    pub(super) fn towards(&self, x: f64, y: f64) -> [[f64; 3]; 2] {
        let (sin, cos) = y.atan2(x).sin_cos();
        [self.left, self.right].map(|[ex, ey, ez]| [cos * ex - sin * ey, sin * ex + cos * ey, ez])
    }
}

/// The highest filled height near each block of the grid, to step the sight over low ground.
pub(super) struct Summits {
    /// Blocks across the grid.
    blocks_wide: usize,
    /// Per block (row-major), the highest filled height in it and its 8 neighbouring blocks
    /// (−∞ where none is filled): every cell within `BLOCK − 1` cells of a point in the block
    /// lies under it.
    around: Vec<f32>,
    /// The highest filled height of the whole DEM (−∞ where none is filled).
    pub(super) top: f32,
}

impl Summits {
    /// Side of a block, cells.
    pub(super) const BLOCK: usize = 8;

    pub(super) fn new(heights: &[f32], grid: &GridGeometry) -> Self {
        let b = Self::BLOCK;
        let (bw, bh) = (grid.width.div_ceil(b), grid.height.div_ceil(b));
        let mut own = vec![f32::NEG_INFINITY; bw * bh];
        for (i, h) in heights.iter().enumerate() {
            if h.is_finite() {
                let k = (i / grid.width / b) * bw + (i % grid.width) / b;
                own[k] = own[k].max(*h);
            }
        }
        let around = (0..bw * bh)
            .map(|k| {
                let (bc, br) = (k % bw, k / bw);
                let mut high = f32::NEG_INFINITY;
                for r in br.saturating_sub(1)..=(br + 1).min(bh - 1) {
                    for c in bc.saturating_sub(1)..=(bc + 1).min(bw - 1) {
                        high = high.max(own[r * bw + c]);
                    }
                }
                high
            })
            .collect();
        let top = own.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        Self {
            blocks_wide: bw,
            around,
            top,
        }
    }

    /// The highest filled height near the point (x, y) of S: within `BLOCK − 1` cells of it
    /// (+∞ outside the grid, so nothing is stepped over there).
    pub(super) fn around(&self, grid: &GridGeometry, x: f64, y: f64) -> f32 {
        grid.cell_of(x, y).map_or(f32::INFINITY, |(c, r)| {
            self.around[(r / Self::BLOCK) * self.blocks_wide + c / Self::BLOCK]
        })
    }
}
