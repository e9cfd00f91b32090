//! The digital elevation map as a raster in the site frame S (DESIGN sections 3 and 8).
//!
//! One type, [`ElevationMap`], is shared by every stage that makes or reads a DEM: the DEM
//! generator (paper section 3.2), the products, the simulator's ground truth and the path planner
//! (section 4). Its geometry is a [`GridGeometry`]: square cells of side `cell_m` metres in S's
//! xy-plane.
//!
//! # Row order (the same in memory and in the GeoTIFF file)
//!
//! The grid is row-major and **north-up**, the GeoTIFF convention: row 0 is the row of largest y
//! (the "north" edge), rows run towards smaller y, and columns run towards larger x. Cell
//! `(col, row)` covers
//! `x ∈ [x_min + col·cell, x_min + (col+1)·cell)` and
//! `y ∈ (y_max − (row+1)·cell, y_max − row·cell]`, with `y_max = y_min + height·cell`,
//! and its centre is at `(x_min + (col+½)·cell, y_max − (row+½)·cell)`. So an image of the heights
//! shown as is has +x to the right and +y up. The sample index of `(col, row)` is
//! `row·width + col`.
//!
//! Heights are f32 metres along z of S; an unseen cell holds NaN. An optional second raster of the
//! same geometry holds the one-sigma height uncertainty per cell, in metres (NaN where unseen).

use thiserror::Error;

/// Where a DEM grid lies in the xy-plane of the site frame S, and how fine it is.
///
/// `x_min`, `y_min` are the outer corner of the grid with the smallest x and y (the south-west
/// corner; with north-up rows this is the lower-left corner of the last row's first cell).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    /// Smallest x of the grid's outer edge, metres in S.
    pub x_min: f64,
    /// Smallest y of the grid's outer edge, metres in S.
    pub y_min: f64,
    /// Side of a square cell, metres.
    pub cell_m: f64,
    /// Number of columns (cells along +x).
    pub width: usize,
    /// Number of rows (cells along −y, row 0 at the largest y).
    pub height: usize,
}

/// Why an elevation map could not be built.
#[derive(Debug, Error, PartialEq)]
#[non_exhaustive]
pub enum ElevationMapError {
    /// The cell size is not a positive finite number of metres.
    #[error("DEM cell size must be a positive finite number of metres, got {0}")]
    BadCellSize(f64),
    /// The grid has no cells or its origin is not finite.
    #[error(
        "DEM grid must have a finite origin and at least one cell, got {width} x {height} at ({x_min}, {y_min})"
    )]
    BadExtent {
        /// Columns requested.
        width: usize,
        /// Rows requested.
        height: usize,
        /// Origin x requested.
        x_min: f64,
        /// Origin y requested.
        y_min: f64,
    },
    /// A raster's sample count does not match the grid.
    #[error("{raster} raster has {got} samples but the {width} x {height} grid needs {}", width * height)]
    SampleCount {
        /// Which raster (heights or sigma).
        raster: &'static str,
        /// Samples given.
        got: usize,
        /// Grid columns.
        width: usize,
        /// Grid rows.
        height: usize,
    },
}

impl GridGeometry {
    /// A grid geometry, checked: positive finite cell, finite origin, at least one cell.
    pub fn new(
        x_min: f64,
        y_min: f64,
        cell_m: f64,
        width: usize,
        height: usize,
    ) -> Result<Self, ElevationMapError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(ElevationMapError::BadCellSize(cell_m));
        }
        if width == 0 || height == 0 || !x_min.is_finite() || !y_min.is_finite() {
            return Err(ElevationMapError::BadExtent {
                width,
                height,
                x_min,
                y_min,
            });
        }
        Ok(Self {
            x_min,
            y_min,
            cell_m,
            width,
            height,
        })
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True when the grid has no cells (never, for a checked geometry).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Largest x of the grid's outer edge, metres in S.
    pub fn x_max(&self) -> f64 {
        self.x_min + self.width as f64 * self.cell_m
    }

    /// Largest y of the grid's outer edge (the top edge of row 0), metres in S.
    pub fn y_max(&self) -> f64 {
        self.y_min + self.height as f64 * self.cell_m
    }

    /// Sample index of cell `(col, row)`, or `None` outside the grid.
    pub fn index(&self, col: usize, row: usize) -> Option<usize> {
        (col < self.width && row < self.height).then(|| row * self.width + col)
    }

    /// Centre of cell `(col, row)` in S (x, y), metres.
    pub fn cell_centre(&self, col: usize, row: usize) -> (f64, f64) {
        (
            self.x_min + (col as f64 + 0.5) * self.cell_m,
            self.y_max() - (row as f64 + 0.5) * self.cell_m,
        )
    }

    /// Continuous grid coordinates of a point of S: `(c, r)` such that cell centres sit at
    /// integer + ½ (so `(c.floor(), r.floor())` is the containing cell).
    pub fn grid_coords(&self, x: f64, y: f64) -> (f64, f64) {
        (
            (x - self.x_min) / self.cell_m,
            (self.y_max() - y) / self.cell_m,
        )
    }

    /// The cell `(col, row)` containing the point (x, y) of S, or `None` outside the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let (c, r) = self.grid_coords(x, y);
        if c >= 0.0 && r >= 0.0 && c < self.width as f64 && r < self.height as f64 {
            Some((c as usize, r as usize))
        } else {
            None
        }
    }
}

/// A digital elevation map in the site frame S: heights (f32 metres, NaN = unseen) on a north-up
/// row-major grid, with an optional per-cell one-sigma height uncertainty raster.
#[derive(Debug, Clone, PartialEq)]
pub struct ElevationMap {
    grid: GridGeometry,
    heights: Vec<f32>,
    sigma: Option<Vec<f32>>,
}

impl ElevationMap {
    /// A map from its geometry and its heights (row-major, north-up, `grid.len()` samples).
    pub fn new(grid: GridGeometry, heights: Vec<f32>) -> Result<Self, ElevationMapError> {
        check_count("heights", &heights, &grid)?;
        Ok(Self {
            grid,
            heights,
            sigma: None,
        })
    }

    /// A map with every cell set to `height` (use `f32::NAN` for an all-unseen map to fill in).
    pub fn filled(grid: GridGeometry, height: f32) -> Self {
        Self {
            grid,
            heights: vec![height; grid.len()],
            sigma: None,
        }
    }

    /// The same map with a one-sigma height uncertainty raster (metres, same geometry).
    pub fn with_sigma(mut self, sigma: Vec<f32>) -> Result<Self, ElevationMapError> {
        check_count("sigma", &sigma, &self.grid)?;
        self.sigma = Some(sigma);
        Ok(self)
    }

    /// The grid geometry.
    pub fn grid(&self) -> &GridGeometry {
        &self.grid
    }

    /// All heights, row-major, north-up (NaN = unseen).
    pub fn heights(&self) -> &[f32] {
        &self.heights
    }

    /// All heights, mutable, for the stage that fills the map in.
    pub fn heights_mut(&mut self) -> &mut [f32] {
        &mut self.heights
    }

    /// The height uncertainty raster, if the map has one.
    pub fn sigma(&self) -> Option<&[f32]> {
        self.sigma.as_deref()
    }

    /// The height uncertainty raster, mutable, if the map has one.
    pub fn sigma_mut(&mut self) -> Option<&mut [f32]> {
        self.sigma.as_deref_mut()
    }

    /// Height of cell `(col, row)`: `None` outside the grid, NaN when unseen.
    pub fn height(&self, col: usize, row: usize) -> Option<f32> {
        self.grid.index(col, row).map(|i| self.heights[i])
    }

    /// One-sigma height uncertainty of cell `(col, row)`, if the map has a sigma raster.
    pub fn sigma_at(&self, col: usize, row: usize) -> Option<f32> {
        let i = self.grid.index(col, row)?;
        self.sigma.as_ref().map(|s| s[i])
    }

    /// Height at the point (x, y) of S from the cell that contains it (NaN when unseen or outside).
    pub fn height_nearest(&self, x: f64, y: f64) -> f32 {
        match self.grid.cell_of(x, y) {
            Some((c, r)) => self.heights[r * self.grid.width + c],
            None => f32::NAN,
        }
    }

    /// Bilinear height at the point (x, y) of S between the four nearest cell centres; NaN when any
    /// of them is unseen or outside the grid (no guessing across holes).
    pub fn height_bilinear(&self, x: f64, y: f64) -> f64 {
        let (c, r) = self.grid.grid_coords(x, y);
        let (c, r) = (c - 0.5, r - 0.5);
        let (c0, r0) = (c.floor(), r.floor());
        if c0 < 0.0 || r0 < 0.0 {
            return f64::NAN;
        }
        let (c0u, r0u) = (c0 as usize, r0 as usize);
        if c0u + 1 >= self.grid.width || r0u + 1 >= self.grid.height {
            return f64::NAN;
        }
        let (fc, fr) = (c - c0, r - r0);
        let w = self.grid.width;
        let z = |cc: usize, rr: usize| f64::from(self.heights[rr * w + cc]);
        let top = z(c0u, r0u) * (1.0 - fc) + z(c0u + 1, r0u) * fc;
        let bottom = z(c0u, r0u + 1) * (1.0 - fc) + z(c0u + 1, r0u + 1) * fc;
        top * (1.0 - fr) + bottom * fr
    }

    /// Fraction of cells that hold a height (not NaN).
    pub fn coverage(&self) -> f64 {
        let seen = self.heights.iter().filter(|h| !h.is_nan()).count();
        seen as f64 / self.heights.len() as f64
    }
}

fn check_count(
    raster: &'static str,
    samples: &[f32],
    grid: &GridGeometry,
) -> Result<(), ElevationMapError> {
    if samples.len() == grid.len() {
        Ok(())
    } else {
        Err(ElevationMapError::SampleCount {
            raster,
            got: samples.len(),
            width: grid.width,
            height: grid.height,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_zero_is_the_largest_y() {
        let g = GridGeometry::new(-1.0, 2.0, 0.5, 4, 3).unwrap();
        assert_eq!(g.y_max(), 3.5);
        assert_eq!(g.cell_centre(0, 0), (-0.75, 3.25));
        assert_eq!(g.cell_centre(3, 2), (0.75, 2.25));
        assert_eq!(g.cell_of(-0.75, 3.25), Some((0, 0)));
        assert_eq!(g.cell_of(0.75, 2.25), Some((3, 2)));
        assert_eq!(g.cell_of(1.01, 2.25), None);
        assert_eq!(g.cell_of(0.0, 1.99), None);
    }

    #[test]
    fn bilinear_reproduces_a_plane_and_refuses_holes() {
        let g = GridGeometry::new(0.0, 0.0, 0.1, 10, 10).unwrap();
        let mut heights = Vec::new();
        for row in 0..10 {
            for col in 0..10 {
                let (x, y) = g.cell_centre(col, row);
                heights.push((0.3 * x - 0.2 * y) as f32);
            }
        }
        let mut dem = ElevationMap::new(g, heights).unwrap();
        let z = dem.height_bilinear(0.437, 0.612);
        assert!((z - (0.3 * 0.437 - 0.2 * 0.612)).abs() < 1e-6, "{z}");
        dem.heights_mut()[g.index(4, 4).unwrap()] = f32::NAN;
        let (x, y) = g.cell_centre(4, 4);
        assert!(dem.height_bilinear(x + 0.02, y + 0.02).is_nan());
    }

    #[test]
    fn rejects_wrong_sample_count() {
        let g = GridGeometry::new(0.0, 0.0, 0.1, 3, 2).unwrap();
        assert!(matches!(
            ElevationMap::new(g, vec![0.0; 5]),
            Err(ElevationMapError::SampleCount { got: 5, .. })
        ));
        assert!(GridGeometry::new(0.0, 0.0, 0.0, 3, 2).is_err());
        assert!(GridGeometry::new(0.0, 0.0, 0.1, 0, 2).is_err());
    }
}
