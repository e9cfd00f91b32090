//! Honest σ for cells in the sight shadow of an occluder (paper, section 3.2, the shadow curve).
//!
//! Every pair sees from (nearly) the pan axis, so a cell behind a crest nearer the camera is
//! hidden in all of them; the matcher smooths the silhouette's disparity step, and the vertical
//! line then meets the sight line passing over the crest: the cell is filled with a height
//! between the crest's tangent and the ground beyond, an upper bound of the true height, with the
//! σ of a well-seen cell. This post-pass, run on the built DEM, walks the sight from each camera
//! of the pair looking at the cell ([`Viewpoints`]) to each filled cell over the reconstructed
//! DEM; when some point nearer the camera (more than [`ShadowParams::gap_m`] before the cell; the
//! highest of the 2 × 2 cells around it, [`ShadowParams::corner_cells`]) comes within
//! [`ShadowParams::clearance_sigmas`] σ of the sight line to the cell's own height, the cell may
//! lie in that point's shadow, and its σ is raised to cover the distance down to the local
//! ground: σ = max(σ, (h − h_ground) / [`ShadowParams::sigmas_to_ground`]). The local ground is
//! the lowest of:
//! - the lowest filled height within [`ShadowParams::ground_window_m`];
//! - where the sight passes an unseen hole within [`ShadowParams::hole_walk_m`] of the cell, the
//!   hole's possible floor: a hidden hollow is filled only at its edges, with heights smoothed
//!   from its visible rim, and its floor is taken as deep as a slope of
//!   [`ShadowParams::hole_slope`] allows over half the hole's length;
//! - the ground behind the occluder: from the point where the shadow begins (the farthest back
//!   the sight grazes), falling at [`ShadowParams::crest_slope`] past its first
//!   [`ShadowParams::crest_free_m`].
//!
//! Heights are never changed and no cell is removed.

use rayon::prelude::*;

use formats::dem_raster::GridGeometry;

use super::sight::Summits;
pub use super::sight::Viewpoints;

/// Settings of the shadow test ([`shadow_sigma`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowParams {
    /// Points of the sight closer than this to the cell (horizontally) are not tested, metres
    /// (at least one cell): they are the cell's own surface.
    pub gap_m: f64,
    /// A point occludes when the sight line to the cell passes less than this many of the cell's
    /// σ above it.
    pub clearance_sigmas: f64,
    /// Half side of the square window whose lowest filled height is the local ground, metres.
    pub ground_window_m: f64,
    /// A shadowed cell's σ becomes at least (height − local ground) / this.
    pub sigmas_to_ground: f64,
    /// Points nearer the eye than this are not tested, metres (no terrain is reconstructed
    /// under the head).
    pub near_m: f64,
    /// Test the highest of the 2 × 2 cells around each point of the sight instead of the cell
    /// containing it (default true: a sight passing between the cells of a crest is caught).
    pub corner_cells: bool,
    /// How far from a shadowed cell, both ways along the sight, the pass looks for an unseen
    /// hole in the DEM, metres (0: not at all). A hidden hollow is filled only at its edges,
    /// with heights smoothed from the visible rim; its ground can be far below them.
    pub hole_walk_m: f64,
    /// Steepest slope (rise over run) the hidden ground of a hole is assumed to have: the hole's
    /// ground lies at most this × half its length (along the sight, at most
    /// [`ShadowParams::hole_length_cap_m`]) below the filled cell at its edge.
    pub hole_slope: f64,
    /// Longest hole length used in the bound of [`ShadowParams::hole_slope`], metres.
    pub hole_length_cap_m: f64,
    /// Steepest slope the ground behind an occluder is assumed to fall at: a shadowed cell's
    /// ground may lie this × its distance from where the shadow begins below the occluding
    /// point (0: not used).
    pub crest_slope: f64,
    /// The first metres behind where a shadow begins that [`ShadowParams::crest_slope`] leaves
    /// out (a sight grazing the terrain just before a visible cell is no occluder).
    pub crest_free_m: f64,
    /// The lowest ground the pass assumes, metres of S (the DEM's relief band's floor:
    /// `DemParams::relief_m.0` when the DEM build runs the pass).
    pub ground_floor_m: f64,
}

impl Default for ShadowParams {
    fn default() -> Self {
        Self {
            gap_m: DEFAULT_GAP_M,
            clearance_sigmas: DEFAULT_CLEARANCE_SIGMAS,
            ground_window_m: DEFAULT_GROUND_WINDOW_M,
            sigmas_to_ground: DEFAULT_SIGMAS_TO_GROUND,
            near_m: DEFAULT_NEAR_M,
            corner_cells: true,
            hole_walk_m: DEFAULT_HOLE_WALK_M,
            hole_slope: DEFAULT_HOLE_SLOPE,
            hole_length_cap_m: DEFAULT_HOLE_LENGTH_CAP_M,
            crest_slope: DEFAULT_CREST_SLOPE,
            crest_free_m: DEFAULT_CREST_FREE_M,
            ground_floor_m: DEFAULT_GROUND_FLOOR_M,
        }
    }
}

impl ShadowParams {
    /// Whether the settings can be used: every distance, slope and share finite and not
    /// negative, the divisor positive, the floor finite; the error names the first that is not.
    pub fn validate(&self) -> Result<(), String> {
        let non_negative = [
            ("gap_m", self.gap_m),
            ("clearance_sigmas", self.clearance_sigmas),
            ("ground_window_m", self.ground_window_m),
            ("near_m", self.near_m),
            ("hole_walk_m", self.hole_walk_m),
            ("hole_slope", self.hole_slope),
            ("hole_length_cap_m", self.hole_length_cap_m),
            ("crest_slope", self.crest_slope),
            ("crest_free_m", self.crest_free_m),
        ];
        if let Some((name, v)) = non_negative
            .into_iter()
            .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        {
            return Err(format!(
                "shadow pass {name} {v}: must be finite and not negative"
            ));
        }
        if !(self.sigmas_to_ground.is_finite() && self.sigmas_to_ground > 0.0) {
            return Err(format!(
                "shadow pass sigmas_to_ground {}: must be positive and finite",
                self.sigmas_to_ground
            ));
        }
        if !self.ground_floor_m.is_finite() {
            return Err(format!(
                "shadow pass ground_floor_m {}: must be finite",
                self.ground_floor_m
            ));
        }
        Ok(())
    }
}

/// Default [`ShadowParams::gap_m`].
pub const DEFAULT_GAP_M: f64 = 0.05;
/// Default [`ShadowParams::clearance_sigmas`].
pub const DEFAULT_CLEARANCE_SIGMAS: f64 = 2.0;
/// Default [`ShadowParams::ground_window_m`].
pub const DEFAULT_GROUND_WINDOW_M: f64 = 0.3;
/// Default [`ShadowParams::sigmas_to_ground`].
pub const DEFAULT_SIGMAS_TO_GROUND: f64 = 2.0;
/// Default [`ShadowParams::near_m`].
pub const DEFAULT_NEAR_M: f64 = 1.0;
/// Default [`ShadowParams::hole_walk_m`].
pub const DEFAULT_HOLE_WALK_M: f64 = 0.5;
/// Default [`ShadowParams::hole_slope`].
pub const DEFAULT_HOLE_SLOPE: f64 = 0.5;
/// Default [`ShadowParams::crest_slope`].
pub const DEFAULT_CREST_SLOPE: f64 = 0.0;
/// Default [`ShadowParams::ground_floor_m`]: the default relief band's floor.
pub const DEFAULT_GROUND_FLOOR_M: f64 = -0.5;
/// Default [`ShadowParams::crest_free_m`].
pub const DEFAULT_CREST_FREE_M: f64 = 0.3;
/// Default [`ShadowParams::hole_length_cap_m`].
pub const DEFAULT_HOLE_LENGTH_CAP_M: f64 = 2.0;

/// The new σ of every cell (NaN where unseen) and how many cells were found in a shadow and had
/// their σ raised. `heights` and `sigma` are row-major on `grid`; `eyes` are the cameras the
/// survey saw from.
pub fn shadow_sigma(
    heights: &[f32],
    sigma: &[f32],
    grid: &GridGeometry,
    eyes: &Viewpoints,
    params: &ShadowParams,
) -> (Vec<f32>, usize) {
    let shadow = occluders(heights, sigma, grid, eyes, params);
    // Empty (nothing filled, or inputs that do not match the grid): σ as it was.
    if shadow.len() != grid.len() {
        return (sigma.to_vec(), 0);
    }
    // No wider than the grid (a huge window must not overflow the index arithmetic).
    let widest = grid.width.max(grid.height) as f64;
    let window = (params.ground_window_m / grid.cell_m)
        .round()
        .clamp(0.0, widest) as usize;
    let lowest = lowest_around(heights, grid, window);
    let out: Vec<f32> = (0..grid.len())
        .into_par_iter()
        .map(|i| {
            let Some((back, crest)) = shadow[i] else {
                return sigma[i];
            };
            let (col, row) = (i % grid.width, i / grid.width);
            // (−∞, +∞) where no point reaches the sight: +∞, no bound.
            let below_crest =
                (crest - params.crest_slope * (back - params.crest_free_m).max(0.0)) as f32;
            let ground = lowest[i]
                .min(hole_ground(heights, grid, (col, row), params))
                .min(below_crest)
                .max(params.ground_floor_m as f32);
            let inflated = (heights[i] - ground) / params.sigmas_to_ground as f32;
            // A NaN bound (no ground found) leaves σ as it was.
            if inflated > sigma[i] {
                inflated
            } else {
                sigma[i]
            }
        })
        .collect();
    let raised = out.iter().zip(sigma).filter(|(new, old)| new > old).count();
    (out, raised)
}

/// Per cell, whether the shadow test of [`shadow_sigma`] finds the filled cell in the sight
/// shadow of a DEM point nearer the eye (false where unseen); empty when `heights` or `sigma`
/// do not match `grid`, its cell size is not positive or nothing is filled.
pub fn shadow_mask(
    heights: &[f32],
    sigma: &[f32],
    grid: &GridGeometry,
    eyes: &Viewpoints,
    params: &ShadowParams,
) -> Vec<bool> {
    occluders(heights, sigma, grid, eyes, params)
        .iter()
        .map(Option::is_some)
        .collect()
}

/// Per cell, the [`occluder`] of the filled cell's sight from either camera (the one where the
/// shadow begins farther back; None where unseen or clear); empty when `heights` or `sigma` do
/// not match `grid`, its cell size is not positive or nothing is filled.
fn occluders(
    heights: &[f32],
    sigma: &[f32],
    grid: &GridGeometry,
    eyes: &Viewpoints,
    params: &ShadowParams,
) -> Vec<Option<(f64, f64)>> {
    if heights.len() != grid.len()
        || sigma.len() != grid.len()
        || grid.cell_m.is_nan()
        || grid.cell_m <= 0.0
    {
        return Vec::new();
    }
    let summits = Summits::new(heights, grid);
    if !summits.top.is_finite() {
        return Vec::new();
    }
    (0..grid.len())
        .into_par_iter()
        .map(|i| {
            let (h, s) = (heights[i], sigma[i]);
            let (x, y) = grid.cell_centre(i % grid.width, i / grid.width);
            if !(h.is_finite() && s.is_finite()) {
                return None;
            }
            let [left, right] = eyes.towards(x, y);
            let from = |eye| occluder(heights, grid, eye, (x, y, h, s), &summits, params);
            let left = from(left);
            // Only the crest bound needs where the shadow begins; without it one camera's
            // finding is enough.
            if left.is_some() && params.crest_slope <= 0.0 {
                return left;
            }
            match (left, from(right)) {
                (Some(l), Some(r)) => Some(if r.0 > l.0 { r } else { l }),
                (l, r) => l.or(r),
            }
        })
        .collect()
}

/// Whether the sight from `eye` to the cell at `(x, y)` of height `h` and σ `s` passes within
/// the clearance of a DEM point nearer the eye (`None` when it is clear), and where its shadow
/// begins: of the points the sight passes through or touches (the terrain reaches the sight
/// line; grazing within the clearance is not enough, or flat ground seen at a shallow angle
/// would be a shadow), the one nearest the eye, as (its distance back from the cell, its
/// height), metres; (−∞, +∞) when there is none or with [`ShadowParams::crest_slope`] 0,
/// which needs no more.
fn occluder(
    heights: &[f32],
    grid: &GridGeometry,
    eye: [f64; 3],
    (x, y, h, s): (f64, f64, f32, f32),
    summits: &Summits,
    params: &ShadowParams,
) -> Option<(f64, f64)> {
    let (dx, dy) = (x - eye[0], y - eye[1]);
    let r = dx.hypot(dy);
    let (h, s) = (f64::from(h), f64::from(s));
    let gap = params.gap_m.max(grid.cell_m);
    if r - gap <= params.near_m {
        return None;
    }
    let (ux, uy) = (dx / r, dy / r);
    let step = 0.5 * grid.cell_m;
    let tol = params.clearance_sigmas * s;
    let mut d = r - gap;
    let mut grazed = false;
    let mut crest = (f64::NEG_INFINITY, f64::INFINITY);
    let top = f64::from(summits.top);
    // Below the eye the sight rises towards it, so a stretch under which every cell lies more
    // than the clearance below the sight can be stepped over whole.
    let rising = h < eye[2];
    let stride = (Summits::BLOCK - 2) as f64 * grid.cell_m;
    // Walk from the cell towards the eye; the sight rises towards the eye (the eye is above the
    // terrain), so the walk ends once it clears the highest point of the DEM.
    while d > params.near_m {
        let line = eye[2] + (h - eye[2]) * d / r;
        if line - top > tol {
            break;
        }
        let (px, py) = (eye[0] + ux * d, eye[1] + uy * d);
        if rising && line - f64::from(summits.around(grid, px, py)) > tol {
            d -= stride;
            continue;
        }
        let hp = sight_point_height(heights, grid, px, py, params);
        if hp.is_finite() && line - hp < tol {
            grazed = true;
            if params.crest_slope <= 0.0 {
                break;
            }
            if hp >= line {
                crest = (r - d, hp);
            }
        }
        d -= step;
    }
    grazed.then_some(crest)
}

/// The DEM height under the sight at (x, y): the containing cell's, or with
/// [`ShadowParams::corner_cells`] the highest of the 2 × 2 cells around the point (NaN where
/// none is filled).
fn sight_point_height(
    heights: &[f32],
    grid: &GridGeometry,
    x: f64,
    y: f64,
    params: &ShadowParams,
) -> f64 {
    if !params.corner_cells {
        return grid
            .cell_of(x, y)
            .map_or(f64::NAN, |(c, r)| f64::from(heights[r * grid.width + c]));
    }
    let (gc, gr) = grid.grid_coords(x, y);
    let (c0, r0) = ((gc - 0.5).floor(), (gr - 0.5).floor());
    let mut high = f64::NAN;
    for (dc, dr) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
        let (c, r) = (c0 + dc, r0 + dr);
        if c >= 0.0 && r >= 0.0 && (c as usize) < grid.width && (r as usize) < grid.height {
            let h = f64::from(heights[r as usize * grid.width + c as usize]);
            if h.is_finite() && (high.is_nan() || h > high) {
                high = h;
            }
        }
    }
    high
}

/// The lowest ground a hidden hole near the cell `(col, row)` allows: walking both ways along
/// the line from the pan axis through the cell up to [`ShadowParams::hole_walk_m`], at the first unseen cell, the last filled
/// height before it less [`ShadowParams::hole_slope`] × half the unseen run's length (infinite
/// when no hole is met).
fn hole_ground(
    heights: &[f32],
    grid: &GridGeometry,
    (col, row): (usize, usize),
    params: &ShadowParams,
) -> f32 {
    let (x, y) = grid.cell_centre(col, row);
    // The sight's direction from the pan axis (the cameras are a baseline apart about it).
    let (dx, dy) = (x, y);
    let r = dx.hypot(dy);
    if r <= 0.0 || params.hole_walk_m <= 0.0 {
        return f32::INFINITY;
    }
    let step = grid.cell_m;
    let height_at = |d: f64| {
        grid.cell_of(x + dx / r * d, y + dy / r * d)
            .map(|(c, rw)| heights[rw * grid.width + c])
    };
    let mut low = f32::INFINITY;
    for sign in [1.0, -1.0] {
        let mut edge = heights[row * grid.width + col];
        let mut walked = step;
        while walked <= params.hole_walk_m && r + sign * walked > params.near_m {
            match height_at(sign * walked) {
                None => break,
                Some(h) if h.is_finite() => edge = h,
                Some(_) => {
                    let start = walked;
                    while walked - start < params.hole_length_cap_m
                        && matches!(height_at(sign * walked), Some(h) if h.is_nan())
                    {
                        walked += step;
                    }
                    // A hole has a far rim: an unseen run that leaves the grid or the cap is
                    // the edge of the data, not a hollow.
                    if matches!(height_at(sign * walked), Some(h) if h.is_finite()) {
                        let drop = params.hole_slope * 0.5 * (walked - start);
                        low = low.min(edge - drop as f32);
                    }
                    break;
                }
            }
            walked += step;
        }
    }
    low
}

/// Per cell, the lowest filled height in the square window of half side `window` cells around
/// it (+∞ where none is filled), row-major on `grid`: a minimum along the rows, then along the
/// columns, so the cost grows with the window's side, not its area.
fn lowest_around(heights: &[f32], grid: &GridGeometry, window: usize) -> Vec<f32> {
    let (w, h) = (grid.width, grid.height);
    if heights.len() != w * h || w == 0 {
        return vec![f32::INFINITY; heights.len()];
    }
    // `v < low` is false for NaN: unseen cells are skipped.
    let lower = |low: f32, v: f32| if v < low { v } else { low };
    let mut row_minimum = vec![f32::INFINITY; w * h];
    row_minimum
        .par_chunks_mut(w)
        .zip(heights.par_chunks(w))
        .for_each(|(out, line)| {
            for (col, o) in out.iter_mut().enumerate() {
                let span = &line[col.saturating_sub(window)..=(col + window).min(w - 1)];
                *o = span.iter().copied().fold(f32::INFINITY, lower);
            }
        });
    let mut out = vec![f32::INFINITY; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(row, line)| {
        for r in row.saturating_sub(window)..=(row + window).min(h - 1) {
            for (o, &v) in line.iter_mut().zip(&row_minimum[r * w..(r + 1) * w]) {
                *o = lower(*o, v);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests;
