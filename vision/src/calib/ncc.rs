//! Normalised cross-correlation matching of Harris corners (paper, section 2.1.1).
//!
//! Each corner carries a zero-mean, unit-norm patch sampled (bilinearly) at its sub-pixel
//! position, so the NCC of two corners is a dot product. A corner of image A is compared only with
//! the corners of image B inside a search window around a predicted position (the nominal head
//! geometry, or the epipolar line once it is known); a match must be the best of A's candidates
//! and A must be the best of B's, its NCC must pass a floor, and the runner-up must be clearly
//! worse (a ratio test on patch distances) so repetitive texture does not produce confident
//! mistakes. A match is then refined to sub-pixel precision in B by a quadratic fit of the NCC
//! around it, with A's patch fixed at A's corner.

use nalgebra::Point2;
use rayon::prelude::*;

use super::harris::Corner;

/// Half size of the correlation window: patches are `(2 r + 1)²` samples.
pub const PATCH_RADIUS: usize = 5;
const PATCH_SIDE: usize = 2 * PATCH_RADIUS + 1;
const PATCH_LEN: usize = PATCH_SIDE * PATCH_SIDE;

/// A grey image borrowed as `f32` samples, row-major.
#[derive(Clone, Copy, Debug)]
pub struct Samples<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width · height` samples.
    pub pixels: &'a [f32],
}

impl Samples<'_> {
    /// Bilinear sample at (u, v); `None` outside the image.
    fn bilinear(&self, u: f64, v: f64) -> Option<f32> {
        if u < 0.0 || v < 0.0 {
            return None;
        }
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let p = self.pixels;
        let top = p[i] + fx * (p[i + 1] - p[i]);
        let bottom = p[i + self.width] + fx * (p[i + self.width + 1] - p[i + self.width]);
        Some(top + fy * (bottom - top))
    }

    /// The zero-mean unit-norm patch centred at (u, v), or `None` near the border or on a flat
    /// patch.
    pub fn patch(&self, u: f64, v: f64) -> Option<Patch> {
        let mut values = [0.0f32; PATCH_LEN];
        let r = PATCH_RADIUS as f64;
        for (j, row) in values.chunks_exact_mut(PATCH_SIDE).enumerate() {
            for (i, value) in row.iter_mut().enumerate() {
                *value = self.bilinear(u - r + i as f64, v - r + j as f64)?;
            }
        }
        let mean = values.iter().sum::<f32>() / PATCH_LEN as f32;
        values.iter_mut().for_each(|x| *x -= mean);
        let norm = values.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm < 1e-6 {
            return None;
        }
        values.iter_mut().for_each(|x| *x /= norm);
        Some(Patch(values))
    }
}

/// A zero-mean unit-norm correlation window.
#[derive(Clone, Debug)]
pub struct Patch([f32; PATCH_LEN]);

impl Patch {
    /// Normalised cross-correlation with another patch, in −1…1.
    pub fn ncc(&self, other: &Patch) -> f32 {
        self.0.iter().zip(other.0.iter()).map(|(a, b)| a * b).sum()
    }
}

/// Corners of one image with their patches (corners too close to the border are dropped).
#[derive(Clone, Debug)]
pub struct Features {
    /// Sub-pixel positions.
    pub points: Vec<Point2<f64>>,
    /// The patch at each position.
    pub patches: Vec<Patch>,
    grid: Grid,
}

impl Features {
    /// Describes the corners of an image.
    pub fn new(image: &Samples<'_>, corners: &[Corner]) -> Features {
        let described: Vec<(Point2<f64>, Patch)> = corners
            .par_iter()
            .filter_map(|c| image.patch(c.u, c.v).map(|p| (Point2::new(c.u, c.v), p)))
            .collect();
        let (points, patches): (Vec<_>, Vec<_>) = described.into_iter().unzip();
        let grid = Grid::new(&points, image.width, image.height);
        Features {
            points,
            patches,
            grid,
        }
    }

    /// Number of described corners.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Bucket index of points for window queries.
#[derive(Clone, Debug)]
struct Grid {
    cell: f64,
    cols: usize,
    rows: usize,
    buckets: Vec<Vec<usize>>,
}

impl Grid {
    const CELL_PX: f64 = 16.0;

    fn new(points: &[Point2<f64>], width: usize, height: usize) -> Grid {
        let cell = Self::CELL_PX;
        let cols = (width as f64 / cell).ceil().max(1.0) as usize;
        let rows = (height as f64 / cell).ceil().max(1.0) as usize;
        let mut buckets = vec![Vec::new(); cols * rows];
        for (i, p) in points.iter().enumerate() {
            let cx = ((p.x / cell).max(0.0) as usize).min(cols - 1);
            let cy = ((p.y / cell).max(0.0) as usize).min(rows - 1);
            buckets[cy * cols + cx].push(i);
        }
        Grid {
            cell,
            cols,
            rows,
            buckets,
        }
    }

    /// Indices of the points whose cell meets the box [u0, u1] × [v0, v1].
    fn query(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> impl Iterator<Item = usize> + '_ {
        let clamp_x = |u: f64| ((u / self.cell).max(0.0) as usize).min(self.cols - 1);
        let clamp_y = |v: f64| ((v / self.cell).max(0.0) as usize).min(self.rows - 1);
        let (x0, x1, y0, y1) = (clamp_x(u0), clamp_x(u1), clamp_y(v0), clamp_y(v1));
        let empty = u1 < 0.0 || v1 < 0.0;
        (y0..=y1)
            .flat_map(move |y| (x0..=x1).map(move |x| y * self.cols + x))
            .filter(move |_| !empty)
            .flat_map(move |c| self.buckets[c].iter().copied())
    }
}

/// Where to look in image B for a corner of image A.
pub trait SearchRegion: Sync {
    /// The candidate test for a B position, given the A position: `Some(box)` gives the
    /// axis-aligned box `[u0, u1, v0, v1]` to query, and [`SearchRegion::admits`] filters
    /// candidates inside it. `None` skips the A corner.
    fn bounds(&self, a: &Point2<f64>) -> Option<[f64; 4]>;
    /// Whether the B position is an admissible match for A.
    fn admits(&self, a: &Point2<f64>, b: &Point2<f64>) -> bool;
}

/// A box of half-sizes `(half_u, half_v)` around a predicted position.
pub struct PredictedWindow<F: Fn(&Point2<f64>) -> Option<Point2<f64>> + Sync> {
    /// Predicts A's position in B.
    pub predict: F,
    /// Half width of the window, pixels.
    pub half_u: f64,
    /// Half height of the window, pixels.
    pub half_v: f64,
}

impl<F: Fn(&Point2<f64>) -> Option<Point2<f64>> + Sync> SearchRegion for PredictedWindow<F> {
    fn bounds(&self, a: &Point2<f64>) -> Option<[f64; 4]> {
        let c = (self.predict)(a)?;
        Some([
            c.x - self.half_u,
            c.x + self.half_u,
            c.y - self.half_v,
            c.y + self.half_v,
        ])
    }
    fn admits(&self, a: &Point2<f64>, b: &Point2<f64>) -> bool {
        (self.predict)(a)
            .is_some_and(|c| (b.x - c.x).abs() <= self.half_u && (b.y - c.y).abs() <= self.half_v)
    }
}

/// Settings of the matcher.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchConfig {
    /// Smallest NCC accepted.
    pub min_ncc: f32,
    /// Largest ratio of best to second-best patch distance (`√(2 − 2 NCC)`).
    pub max_distance_ratio: f32,
    /// Candidates closer than this to the best are not counted as its rivals, pixels.
    pub rival_exclusion_px: f64,
    /// Refine B's position by a quadratic fit of the NCC.
    pub refine: bool,
}

impl Default for MatchConfig {
    fn default() -> Self {
        MatchConfig {
            min_ncc: 0.75,
            max_distance_ratio: 0.85,
            rival_exclusion_px: 3.0,
            refine: true,
        }
    }
}

/// A correspondence between corner `a` of image A and corner `b` of image B.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Index into A's features.
    pub a: usize,
    /// Index into B's features.
    pub b: usize,
    /// Position in A (A's corner).
    pub point_a: Point2<f64>,
    /// Position in B (refined when asked for).
    pub point_b: Point2<f64>,
    /// NCC of the two patches.
    pub ncc: f32,
}

/// Mutual-best NCC matching of A's corners into B within a search region.
pub fn match_features(
    a: &Features,
    b: &Features,
    image_b: &Samples<'_>,
    region: &dyn SearchRegion,
    config: &MatchConfig,
) -> Vec<Match> {
    // Every evaluated (a, b, ncc) with a's best and runner-up.
    struct Scan {
        best: Option<(usize, f32)>,
        rival: f32,
        scored: Vec<(usize, f32)>,
    }
    let scans: Vec<Scan> = (0..a.len())
        .into_par_iter()
        .map(|ia| {
            let pa = &a.points[ia];
            let mut scan = Scan {
                best: None,
                rival: -1.0,
                scored: Vec::new(),
            };
            let Some([u0, u1, v0, v1]) = region.bounds(pa) else {
                return scan;
            };
            for ib in b.grid.query(u0, u1, v0, v1) {
                let pb = &b.points[ib];
                if pb.x < u0 || pb.x > u1 || pb.y < v0 || pb.y > v1 || !region.admits(pa, pb) {
                    continue;
                }
                let s = a.patches[ia].ncc(&b.patches[ib]);
                scan.scored.push((ib, s));
            }
            if let Some(&(ib, s)) = scan.scored.iter().max_by(|x, y| x.1.total_cmp(&y.1)) {
                scan.best = Some((ib, s));
                let pb = b.points[ib];
                scan.rival = scan
                    .scored
                    .iter()
                    .filter(|(j, _)| (b.points[*j] - pb).norm() > config.rival_exclusion_px)
                    .map(|x| x.1)
                    .fold(-1.0, f32::max);
            }
            scan
        })
        .collect();

    // B's best A among the pairs scored.
    let mut best_for_b: Vec<Option<(usize, f32)>> = vec![None; b.len()];
    for (ia, scan) in scans.iter().enumerate() {
        for &(ib, s) in &scan.scored {
            if best_for_b[ib].is_none_or(|(_, t)| s > t) {
                best_for_b[ib] = Some((ia, s));
            }
        }
    }

    scans
        .par_iter()
        .enumerate()
        .filter_map(|(ia, scan)| {
            let (ib, s) = scan.best?;
            if s < config.min_ncc || best_for_b[ib].map(|x| x.0) != Some(ia) {
                return None;
            }
            let distance = |ncc: f32| (2.0 - 2.0 * ncc).max(0.0).sqrt();
            if scan.rival > -1.0 && distance(s) > config.max_distance_ratio * distance(scan.rival) {
                return None;
            }
            let point_b = if config.refine {
                refine_position(&a.patches[ia], image_b, &b.points[ib])?
            } else {
                b.points[ib]
            };
            Some(Match {
                a: ia,
                b: ib,
                point_a: a.points[ia],
                point_b,
                ncc: s,
            })
        })
        .collect()
}

/// Largest distance the sub-pixel refinement may move a match from B's corner, pixels.
const MAX_REFINEMENT_PX: f64 = 1.5;

/// Sub-pixel position in B that best explains A's patch: Gauss–Newton on
/// `Σ (a_i − gain · B(x_i + d) − bias)²` over the shift d and an affine brightness change (the
/// least-squares form of maximising the NCC), started at B's corner. `None` if it leaves the image
/// or wanders off the corner.
pub fn refine_position(
    patch_a: &Patch,
    image_b: &Samples<'_>,
    b: &Point2<f64>,
) -> Option<Point2<f64>> {
    let r = PATCH_RADIUS as f64;
    let (mut du, mut dv, mut gain, mut bias) = (0.0f64, 0.0f64, 1.0f64, 0.0f64);
    let mut first = true;
    for _ in 0..6 {
        let mut jtj = nalgebra::Matrix4::<f64>::zeros();
        let mut jtr = nalgebra::Vector4::<f64>::zeros();
        let mut values = [0.0f64; PATCH_LEN];
        for j in 0..PATCH_SIDE {
            for i in 0..PATCH_SIDE {
                let (u, v) = (b.x + du - r + i as f64, b.y + dv - r + j as f64);
                values[j * PATCH_SIDE + i] = f64::from(image_b.bilinear(u, v)?);
            }
        }
        if first {
            // Initial gain and bias by linear regression of A on B.
            let mean = values.iter().sum::<f64>() / PATCH_LEN as f64;
            let var = values.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
            if var <= 1e-20 {
                return None;
            }
            let cov: f64 = values
                .iter()
                .zip(patch_a.0.iter())
                .map(|(x, a)| (x - mean) * f64::from(*a))
                .sum();
            gain = cov / var;
            bias = -gain * mean;
            first = false;
        }
        for j in 0..PATCH_SIDE {
            for i in 0..PATCH_SIDE {
                let (u, v) = (b.x + du - r + i as f64, b.y + dv - r + j as f64);
                let gx = f64::from(image_b.bilinear(u + 0.5, v)? - image_b.bilinear(u - 0.5, v)?);
                let gy = f64::from(image_b.bilinear(u, v + 0.5)? - image_b.bilinear(u, v - 0.5)?);
                let k = j * PATCH_SIDE + i;
                let residual = gain * values[k] + bias - f64::from(patch_a.0[k]);
                let jac = nalgebra::Vector4::new(gain * gx, gain * gy, values[k], 1.0);
                jtj += jac * jac.transpose();
                jtr += jac * residual;
            }
        }
        let step = jtj.cholesky()?.solve(&(-jtr));
        du += step[0];
        dv += step[1];
        gain += step[2];
        bias += step[3];
        if du.abs() > MAX_REFINEMENT_PX || dv.abs() > MAX_REFINEMENT_PX || !gain.is_finite() {
            return None;
        }
        if step[0].abs() < 1e-3 && step[1].abs() < 1e-3 {
            break;
        }
    }
    Some(Point2::new(b.x + du, b.y + dv))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::harris::{HarrisConfig, detect_corners};

    fn texture(w: usize, h: usize, shift: (f64, f64)) -> Vec<f32> {
        // Smooth pseudo-random texture from a sum of sines, shifted by a sub-pixel amount.
        let mut out = vec![0.0f32; w * h];
        let waves = [
            (0.31, 0.17, 0.0),
            (-0.23, 0.29, 1.0),
            (0.11, -0.37, 2.0),
            (0.41, 0.07, 3.0),
        ];
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f64 - shift.0, y as f64 - shift.1);
                let val: f64 = waves
                    .iter()
                    .map(|(a, b, p)| (a * u + b * v + p).sin() * (0.7 * a * v - 0.5 * b * u).cos())
                    .sum();
                out[y * w + x] = val as f32;
            }
        }
        out
    }

    #[test]
    fn recovers_a_subpixel_shift_within_a_twentieth_of_a_pixel() {
        let (w, h) = (160, 160);
        let shift = (3.3, -1.6);
        let img_a = texture(w, h, (0.0, 0.0));
        let img_b = texture(w, h, shift);
        let sa = Samples {
            width: w,
            height: h,
            pixels: &img_a,
        };
        let sb = Samples {
            width: w,
            height: h,
            pixels: &img_b,
        };
        let config = HarrisConfig::default();
        let fa = Features::new(&sa, &detect_corners(&img_a, w, h, &config));
        let fb = Features::new(&sb, &detect_corners(&img_b, w, h, &config));
        let region = PredictedWindow {
            predict: |p: &Point2<f64>| Some(*p),
            half_u: 8.0,
            half_v: 8.0,
        };
        let matches = match_features(&fa, &fb, &sb, &region, &MatchConfig::default());
        assert!(matches.len() > 20, "{} matches", matches.len());
        let mut errors: Vec<f64> = matches
            .iter()
            .map(|m| {
                ((m.point_b.x - m.point_a.x - shift.0).powi(2)
                    + (m.point_b.y - m.point_a.y - shift.1).powi(2))
                .sqrt()
            })
            .collect();
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(median < 0.05, "median error {median} px");
    }
}
