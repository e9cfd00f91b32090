//! The paper's matcher (section 3.1): normalised cross-correlation of a small window shifted along
//! the scan line, with the matching ambiguities resolved by dynamic programming under the ordering
//! constraint, after Cox, Hingorani, Rao and Maggs ("A maximum likelihood stereo algorithm",
//! CVIU 1996).
//!
//! Each scan line is matched on its own: a monotone path through the (left pixel, right pixel)
//! grid, each step either a match costing `1 − NCC` or an occlusion costing a fixed penalty. The
//! path gives a one-to-one, order-preserving matching, so left and right disparities agree by
//! construction and every skipped pixel is an occlusion (NaN). The winning match is refined to
//! sub-pixel by a parabola through the costs of its neighbouring disparities.

use rayon::prelude::*;

use super::plane::IntensityPlane;
use super::select::parabola_offset;

/// Parameters of the NCC + dynamic-programming matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NccDpParams {
    /// Half size of the square correlation window (window side `2 r + 1`).
    pub radius: usize,
    /// Cost of leaving one pixel unmatched (occluded), in units of `1 − NCC`.
    pub occlusion_cost: f32,
    /// Matches whose correlation is below this are reported as unknown.
    pub min_correlation: f32,
}

impl Default for NccDpParams {
    fn default() -> Self {
        Self {
            radius: 2,
            occlusion_cost: 0.8,
            min_correlation: 0.0,
        }
    }
}

/// A match cost that no path may take.
const FORBIDDEN: f32 = f32::INFINITY;

/// Moves of the dynamic programme, stored for the backtrack.
const MOVE_MATCH: u8 = 0;
const MOVE_LEFT_OCCLUDED: u8 = 1;
const MOVE_RIGHT_OCCLUDED: u8 = 2;

/// Left (sub-pixel) and right (integer) disparities of a rectified pair, NaN at occlusions.
pub fn ncc_dp_disparities(
    left: &IntensityPlane,
    right: &IntensityPlane,
    min_disp: i32,
    nd: usize,
    params: NccDpParams,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (left.width(), left.height());
    let stats_left = WindowStats::new(left, params.radius);
    let stats_right = WindowStats::new(right, params.radius);
    let mut disp_left = vec![f32::NAN; w * h];
    let mut disp_right = vec![f32::NAN; w * h];
    disp_left
        .par_chunks_mut(w)
        .zip(disp_right.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            || RowScratch::new(w, nd),
            |scratch, (v, (dl, dr))| {
                let line = ScanLine {
                    left,
                    right,
                    stats_left: &stats_left,
                    stats_right: &stats_right,
                    min_disp,
                    nd,
                    params,
                };
                line.correlate(v, scratch);
                line.dynamic_programme(scratch, dl, dr);
            },
        );
    (disp_left, disp_right)
}

/// Window mean and standard deviation of every pixel (replicated border).
struct WindowStats {
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl WindowStats {
    fn new(image: &IntensityPlane, r: usize) -> Self {
        let (w, h) = (image.width(), image.height());
        let r = r as isize;
        let n = ((2 * r + 1) * (2 * r + 1)) as f64;
        // Separable sums of I and I² in f64: vertical, then horizontal.
        let mut col = vec![(0f64, 0f64); w * h];
        for v in 0..h {
            for u in 0..w {
                let mut s = (0.0, 0.0);
                for dy in -r..=r {
                    let p = f64::from(image.at_clamped(u as isize, v as isize + dy));
                    s.0 += p;
                    s.1 += p * p;
                }
                col[v * w + u] = s;
            }
        }
        let mut mean = vec![0f32; w * h];
        let mut std = vec![0f32; w * h];
        for v in 0..h {
            for u in 0..w {
                let mut s = (0.0, 0.0);
                for dx in -r..=r {
                    let uu = (u as isize + dx).clamp(0, w as isize - 1) as usize;
                    let c = col[v * w + uu];
                    s.0 += c.0;
                    s.1 += c.1;
                }
                let m = s.0 / n;
                mean[v * w + u] = m as f32;
                std[v * w + u] = (s.1 / n - m * m).max(0.0).sqrt() as f32;
            }
        }
        Self { mean, std }
    }
}

/// Per-worker buffers for one scan line.
struct RowScratch {
    /// Column sums of L·R over the window rows, `[u * nd + k]`.
    column: Vec<f32>,
    /// Match cost `1 − NCC`, `[u * nd + k]`, FORBIDDEN outside the right image.
    cost: Vec<f32>,
    /// Right row, padded so that `padded[u + nd − 1 − k]` is the right pixel of (u, k).
    padded: Vec<f32>,
    padded_mean: Vec<f32>,
    padded_std: Vec<f32>,
    /// Dynamic-programming moves, `[u * nd + k]`.
    moves: Vec<u8>,
}

impl RowScratch {
    fn new(w: usize, nd: usize) -> Self {
        Self {
            column: vec![0.0; w * nd],
            cost: vec![0.0; w * nd],
            padded: vec![0.0; w + nd - 1],
            padded_mean: vec![0.0; w + nd - 1],
            padded_std: vec![0.0; w + nd - 1],
            moves: vec![0; w * nd],
        }
    }
}

struct ScanLine<'a> {
    left: &'a IntensityPlane,
    right: &'a IntensityPlane,
    stats_left: &'a WindowStats,
    stats_right: &'a WindowStats,
    min_disp: i32,
    nd: usize,
    params: NccDpParams,
}

impl ScanLine<'_> {
    /// Index into the padded right row of the lowest right pixel (u = 0, k = nd − 1).
    fn padded_origin(&self) -> i64 {
        -(i64::from(self.min_disp) + self.nd as i64 - 1)
    }

    /// Fills `scratch.cost` with `1 − NCC` of every (u, disparity) of row v.
    fn correlate(&self, v: usize, s: &mut RowScratch) {
        let (w, h, nd) = (self.left.width(), self.left.height(), self.nd);
        let r = self.params.radius as isize;
        let n = ((2 * r + 1) * (2 * r + 1)) as f32;
        let origin = self.padded_origin();
        let clamp_u = |i: usize| (i as i64 + origin).clamp(0, w as i64 - 1) as usize;
        s.column.fill(0.0);
        for dy in -r..=r {
            let vv = (v as isize + dy).clamp(0, h as isize - 1) as usize;
            let lrow = self.left.row(vv);
            let rrow = self.right.row(vv);
            for (i, p) in s.padded.iter_mut().enumerate() {
                *p = rrow[clamp_u(i)];
            }
            for (u, col) in s.column.chunks_exact_mut(nd).enumerate() {
                let l = lrow[u];
                let rr = &s.padded[u..u + nd];
                for (c, &rv) in col.iter_mut().zip(rr.iter().rev()) {
                    *c += l * rv;
                }
            }
        }
        let rstats_row = v * w;
        for i in 0..s.padded.len() {
            s.padded_mean[i] = self.stats_right.mean[rstats_row + clamp_u(i)];
            s.padded_std[i] = self.stats_right.std[rstats_row + clamp_u(i)];
        }
        let min_std = 1e-4;
        for u in 0..w {
            let ml = self.stats_left.mean[v * w + u];
            let sl = self.stats_left.std[v * w + u];
            let base = u as i64 - i64::from(self.min_disp);
            let cost = &mut s.cost[u * nd..(u + 1) * nd];
            for (k, c) in cost.iter_mut().enumerate() {
                let j = base - k as i64;
                if j < 0 || j >= w as i64 {
                    *c = FORBIDDEN;
                    continue;
                }
                let pi = u + nd - 1 - k;
                let mut sum = 0.0;
                for dx in -r..=r {
                    let uu = (u as isize + dx).clamp(0, w as isize - 1) as usize;
                    sum += s.column[uu * nd + k];
                }
                let sr = s.padded_std[pi];
                let denom = sl * sr;
                let ncc = if sl < min_std || sr < min_std {
                    0.0
                } else {
                    ((sum / n - ml * s.padded_mean[pi]) / denom).clamp(-1.0, 1.0)
                };
                *c = 1.0 - ncc;
            }
        }
    }

    /// Cox's dynamic programme over the band of disparities, then the backtrack into disparities.
    fn dynamic_programme(&self, s: &mut RowScratch, left_out: &mut [f32], right_out: &mut [f32]) {
        let (w, nd) = (self.left.width(), self.nd);
        let occ = self.params.occlusion_cost;
        // D(u, k): least cost of matching left pixels ..= u with right pixels ..= u − d_k.
        let mut prev = vec![0f32; nd];
        let mut cur = vec![0f32; nd];
        for u in 0..w {
            let cost = &s.cost[u * nd..(u + 1) * nd];
            let moves = &mut s.moves[u * nd..(u + 1) * nd];
            for k in 0..nd {
                let matched = prev[k] + cost[k];
                let left_occluded = if k > 0 { prev[k - 1] + occ } else { FORBIDDEN };
                (cur[k], moves[k]) = if matched <= left_occluded {
                    (matched, MOVE_MATCH)
                } else {
                    (left_occluded, MOVE_LEFT_OCCLUDED)
                };
            }
            for k in (0..nd - 1).rev() {
                let right_occluded = cur[k + 1] + occ;
                if right_occluded < cur[k] {
                    cur[k] = right_occluded;
                    moves[k] = MOVE_RIGHT_OCCLUDED;
                }
            }
            std::mem::swap(&mut prev, &mut cur);
        }
        let mut k = prev
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k);
        left_out.fill(f32::NAN);
        right_out.fill(f32::NAN);
        let mut u = w;
        while u > 0 {
            let i = u - 1;
            match s.moves[i * nd + k] {
                MOVE_MATCH => {
                    let cost = &s.cost[i * nd..(i + 1) * nd];
                    if 1.0 - cost[k] >= self.params.min_correlation {
                        let offset = if k > 0
                            && k + 1 < nd
                            && cost[k - 1].is_finite()
                            && cost[k + 1].is_finite()
                        {
                            parabola_offset(cost[k - 1], cost[k], cost[k + 1])
                        } else {
                            0.0
                        };
                        let d = self.min_disp + k as i32;
                        left_out[i] = d as f32 + offset;
                        let j = i as i64 - i64::from(d);
                        if (0..w as i64).contains(&j) {
                            right_out[j as usize] = d as f32;
                        }
                    }
                    u -= 1;
                }
                MOVE_LEFT_OCCLUDED => {
                    u -= 1;
                    k = k.saturating_sub(1);
                }
                _ => k = (k + 1).min(nd - 1),
            }
        }
    }
}
