//! The DEM layers the page draws under the rover: hillshade, height σ and the planner's travel
//! cost, each rendered once to PNG when it changes (not per update: an 800 × 800 DEM is a few
//! hundred kB) and fetched by the page when the layer's version moves. One pixel per cell,
//! north-up (row 0 at the largest y), with the grid geometry beside it so the page can map
//! pixels to site-frame coordinates.

use formats::dem_raster::{ElevationMap, GridGeometry};
use image::{ImageFormat, Rgba, RgbaImage};
use planning::cost_map::TravelCostMap;

/// σ at or above this is drawn at the ramp's end, metres (a quarter of the default relief band).
const SIGMA_FULL_SCALE_M: f32 = 0.125;

/// Where a layer lies in S.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LayerGeometry {
    /// Smallest x of the grid's outer edge, metres.
    pub x_min: f64,
    /// Largest y of the grid's outer edge, metres.
    pub y_max: f64,
    /// Cell side, metres.
    pub cell_m: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl From<&GridGeometry> for LayerGeometry {
    fn from(g: &GridGeometry) -> Self {
        Self {
            x_min: g.x_min,
            y_max: g.y_max(),
            cell_m: g.cell_m,
            width: g.width,
            height: g.height,
        }
    }
}

/// One rendered layer.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Its geometry.
    pub geometry: LayerGeometry,
    /// The PNG.
    pub png: Vec<u8>,
    /// Bumped each time the layer changes; the page fetches `?v=VERSION`.
    pub version: u64,
}

/// Why a goal cannot be planned to.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GoalError {
    /// A coordinate is NaN or infinite.
    #[error("goal ({x}, {y}) is not a finite point")]
    NotFinite {
        /// x given.
        x: f64,
        /// y given.
        y: f64,
    },
    /// No DEM has been built yet.
    #[error("no DEM yet: goals can be set once the terrain model is built")]
    NoDem,
    /// Outside the DEM.
    #[error(
        "goal ({x:.3}, {y:.3}) m is off the DEM (x {x_min:.2}..{x_max:.2}, y {y_min:.2}..{y_max:.2})"
    )]
    OffDem {
        /// x given.
        x: f64,
        /// y given.
        y: f64,
        /// The DEM's x range.
        x_min: f64,
        /// The DEM's x range.
        x_max: f64,
        /// The DEM's y range.
        y_min: f64,
        /// The DEM's y range.
        y_max: f64,
    },
    /// In a cell the survey did not see.
    #[error("goal ({x:.3}, {y:.3}) m is in an unseen DEM cell (column {col}, row {row})")]
    Unseen {
        /// x given.
        x: f64,
        /// y given.
        y: f64,
        /// Its column.
        col: usize,
        /// Its row.
        row: usize,
    },
}

/// What the console keeps of the DEM to check goals: the grid and which cells were seen.
#[derive(Clone, Debug)]
pub struct SeenCells {
    grid: GridGeometry,
    seen: Vec<bool>,
}

impl SeenCells {
    /// The cells of `dem` with a finite height.
    pub fn of(dem: &ElevationMap) -> Self {
        Self {
            grid: *dem.grid(),
            seen: dem.heights().iter().map(|h| h.is_finite()).collect(),
        }
    }

    /// Checks a goal: finite, on the DEM, in a seen cell.
    pub fn check(&self, x: f64, y: f64) -> Result<(), GoalError> {
        if !x.is_finite() || !y.is_finite() {
            return Err(GoalError::NotFinite { x, y });
        }
        let g = &self.grid;
        let Some((col, row)) = g.cell_of(x, y) else {
            return Err(GoalError::OffDem {
                x,
                y,
                x_min: g.x_min,
                x_max: g.x_max(),
                y_min: g.y_min,
                y_max: g.y_max(),
            });
        };
        let seen = g
            .index(col, row)
            .and_then(|i| self.seen.get(i).copied())
            .unwrap_or(false);
        if seen {
            Ok(())
        } else {
            Err(GoalError::Unseen { x, y, col, row })
        }
    }
}

fn encode(img: &RgbaImage) -> Vec<u8> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    // Writing a PNG into memory fails only on allocation failure.
    if img.write_to(&mut bytes, ImageFormat::Png).is_err() {
        tracing::warn!("PNG encoding failed");
    }
    bytes.into_inner()
}

/// The hillshade (light from the north-west), unseen cells transparent.
pub fn hillshade_png(dem: &ElevationMap) -> Vec<u8> {
    let g = dem.grid();
    let shade = planning::render::hillshade(dem);
    let heights = dem.heights();
    let img = RgbaImage::from_fn(g.width as u32, g.height as u32, |c, r| {
        let i = r as usize * g.width + c as usize;
        // An unseen cell can have a finite shade from its seen neighbours: its height decides.
        let seen = heights.get(i).is_some_and(|h| h.is_finite());
        match shade.get(i) {
            Some(s) if seen && s.is_finite() => {
                let v = (40.0 + 200.0 * s) as u8;
                Rgba([v, v, v, 255])
            }
            _ => Rgba([0, 0, 0, 0]),
        }
    });
    encode(&img)
}

/// Height σ as a blue (certain) → magenta (uncertain) overlay, `None` when the DEM has no σ.
pub fn sigma_png(dem: &ElevationMap) -> Option<Vec<u8>> {
    let g = dem.grid();
    let sigma = dem.sigma()?;
    let img = RgbaImage::from_fn(g.width as u32, g.height as u32, |c, r| {
        match sigma.get(r as usize * g.width + c as usize) {
            Some(s) if s.is_finite() => {
                let t = (s / SIGMA_FULL_SCALE_M).clamp(0.0, 1.0);
                Rgba([(255.0 * t) as u8, 40, (255.0 * (1.0 - t)) as u8, 170])
            }
            _ => Rgba([0, 0, 0, 0]),
        }
    });
    Some(encode(&img))
}

/// The planner's travel cost map as an overlay (the planning picture's colours).
pub fn cost_png(map: &TravelCostMap) -> Vec<u8> {
    let rgb = planning::render::cost_map_image(map);
    let img = RgbaImage::from_fn(rgb.width(), rgb.height(), |c, r| {
        let p = rgb.get_pixel(c, r).0;
        Rgba([p[0], p[1], p[2], 170])
    });
    encode(&img)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dem() -> ElevationMap {
        let grid = GridGeometry::new(-1.0, -1.0, 0.5, 4, 4).unwrap();
        let mut heights = vec![0.0f32; 16];
        heights[5] = f32::NAN; // column 1, row 1: x in -0.5..0, y in 0..0.5
        ElevationMap::new(grid, heights).unwrap()
    }

    #[test]
    fn goals_are_checked_against_the_dem_and_each_refusal_names_why() {
        let seen = SeenCells::of(&dem());
        assert_eq!(seen.check(0.2, 0.2), Ok(()));
        assert!(matches!(
            seen.check(f64::NAN, 0.0),
            Err(GoalError::NotFinite { .. })
        ));
        assert!(matches!(
            seen.check(1.5, 0.0),
            Err(GoalError::OffDem { .. })
        ));
        assert_eq!(
            seen.check(-0.25, 0.25),
            Err(GoalError::Unseen {
                x: -0.25,
                y: 0.25,
                col: 1,
                row: 1
            })
        );
        let e = seen.check(1.5, 0.0).unwrap_err().to_string();
        assert!(e.contains("off the DEM"), "{e}");
    }

    #[test]
    fn the_hillshade_is_one_pixel_per_cell_with_unseen_cells_transparent() {
        let png = hillshade_png(&dem());
        let img = image::load_from_memory(&png).unwrap().to_rgba8();
        assert_eq!((img.width(), img.height()), (4, 4));
        assert_eq!(img.get_pixel(1, 1).0[3], 0);
        assert_eq!(img.get_pixel(2, 2).0[3], 255);
    }
}
