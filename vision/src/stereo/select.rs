//! Winner-takes-all disparity selection from aggregated costs, with the uniqueness test and
//! sub-pixel refinement, and the right-image disparities read along the diagonal of the same
//! aggregated costs.

use super::paths::{PixelBest, PixelRange, RightCandidates};

/// What the selection needs to know about the disparity axis.
#[derive(Debug, Clone, Copy)]
pub struct RowSelection {
    /// Disparity of index 0.
    pub min_disp: i32,
    /// Number of disparities.
    pub nd: usize,
    /// Costs stored per pixel (at least `nd`).
    pub stride: usize,
    /// A pixel is rejected when a disparity more than one step from the best has a cost within
    /// this percentage of the best (OpenCV's `uniquenessRatio`).
    pub uniqueness_percent: u32,
}

impl RowSelection {
    /// The valid disparity indices of left pixel `u` in a row of `width` (those whose match
    /// `u − d` lies inside the right image), `None` when there is none.
    #[inline(always)]
    pub fn range(&self, u: usize, width: usize, pad: usize) -> Option<PixelRange> {
        let base = u as i64 - i64::from(self.min_disp);
        let k_hi = base.min(self.nd as i64 - 1);
        let k_lo = (base - width as i64 + 1).max(0);
        if k_hi < k_lo {
            return None;
        }
        Some(PixelRange {
            k_lo: k_lo as i16,
            k_hi: k_hi as i16,
            right_slot: (pad as i64 + width as i64 - 1 - base) as usize,
        })
    }

    /// The sub-pixel disparity of a pixel whose least total cost is `best`, NaN when a
    /// disparity more than one step away comes within the uniqueness margin. `totals` holds the
    /// pixel's total costs over all `stride` indices.
    #[inline(always)]
    pub fn finish(&self, totals: &[i16], range: PixelRange, best: PixelBest) -> f32 {
        let (lo, hi) = (range.k_lo as usize, range.k_hi as usize);
        let kb = best.index;
        let min = best.cost;
        // A least cost at either end of the reachable range is not bracketed: the true minimum
        // may lie beyond it (outside the search range, or with its match beyond the image
        // border, where the range is cut), so the pixel is left unknown.
        if kb == lo || kb == hi {
            return f32::NAN;
        }
        let fold = |s: &[i16]| s.iter().copied().fold(i16::MAX, i16::min);
        let below = if kb >= lo + 2 {
            fold(&totals[lo..kb - 1])
        } else {
            i16::MAX
        };
        let above = if kb + 2 <= hi {
            fold(&totals[kb + 2..=hi])
        } else {
            i16::MAX
        };
        let others = below.min(above);
        let u_pct = i64::from(self.uniqueness_percent.min(100));
        if i64::from(others) * (100 - u_pct) < i64::from(min) * 100 {
            return f32::NAN;
        }
        // Bracketed (the ends were refused above), so both neighbours exist.
        let offset = parabola_offset(totals[kb - 1], min, totals[kb + 1]);
        self.min_disp as f32 + kb as f32 + offset
    }

    /// Writes the right-image disparities of a row from its candidates (integer, NaN where no
    /// left pixel matched) and clears the candidates for the next row.
    pub fn right_row(&self, candidates: &mut RightCandidates, right: &mut [f32]) {
        let w = right.len();
        let pad = candidates.pad;
        let cost = &candidates.cost[pad..pad + w];
        let index = &candidates.index[pad..pad + w];
        // Slot w − 1 − x holds right pixel x.
        for ((out, &c), &k) in right.iter_mut().rev().zip(cost).zip(index) {
            *out = if c < i16::MAX {
                (self.min_disp + i32::from(k)) as f32
            } else {
                f32::NAN
            };
        }
        candidates.cost.fill(i16::MAX);
    }

    /// Selects one row from its total costs (`totals[u * stride + k]` for left pixel u at
    /// disparity `min_disp + k`): sub-pixel left disparities, NaN when ambiguous or when no
    /// disparity lands inside the right image, and the right-image disparities.
    pub fn select_row(
        &self,
        totals: &[i16],
        candidates: &mut RightCandidates,
        left: &mut [f32],
        right: &mut [f32],
    ) {
        let w = left.len();
        for (u, cell) in totals.chunks_exact(self.stride).enumerate().take(w) {
            left[u] = f32::NAN;
            let Some(range) = self.range(u, w, candidates.pad) else {
                continue;
            };
            let (lo, hi) = (range.k_lo as usize, range.k_hi as usize);
            let mut best = PixelBest {
                cost: i16::MAX,
                index: lo,
            };
            for (k, &t) in cell.iter().enumerate().take(hi + 1).skip(lo) {
                if t < best.cost {
                    best = PixelBest { cost: t, index: k };
                }
                let slot = range.right_slot + k;
                if t < candidates.cost[slot] {
                    candidates.cost[slot] = t;
                    candidates.index[slot] = k as i16;
                }
            }
            left[u] = self.finish(cell, range, best);
        }
        self.right_row(candidates, right);
    }
}

/// Vertex of the parabola through three costs at −1, 0, +1, in (−0.5, 0.5) when the middle one is
/// the least.
pub fn parabola_offset<T: Into<f32>>(before: T, at: T, after: T) -> f32 {
    let (a, b, c) = (before.into(), at.into(), after.into());
    let denom = a - 2.0 * b + c;
    if denom <= 0.0 {
        return 0.0;
    }
    (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabola_finds_vertex_of_sampled_parabola() {
        // f(x) = (x - 0.3)^2 sampled at -1, 0, 1.
        let f = |x: f32| (x - 0.3) * (x - 0.3);
        assert!((parabola_offset(f(-1.0), f(0.0), f(1.0)) - 0.3).abs() < 1e-6);
    }

    #[test]
    fn ambiguous_pixel_is_rejected_and_clear_one_kept() {
        let sel = RowSelection {
            min_disp: 0,
            nd: 8,
            stride: 8,
            uniqueness_percent: 10,
        };
        // Pixel 0 has no disparity inside the right image except 0; pixels at u = 10, 11.
        let mut costs = vec![100i16; 12 * 8];
        costs[10 * 8 + 3] = 10; // clear minimum at d = 3
        costs[11 * 8 + 2] = 10; // two equal minima at d = 2 and d = 6
        costs[11 * 8 + 6] = 10;
        let mut left = vec![0.0; 12];
        let mut right = vec![0.0; 12];
        let mut cand = RightCandidates::new(12, 8);
        sel.select_row(&costs, &mut cand, &mut left, &mut right);
        assert_eq!(left[10], 3.0);
        assert!(left[11].is_nan());
        // Right pixel 7 = left 10 − 3 is matched by its least-cost left pixel at d = 3.
        assert_eq!(right[7], 3.0);
        // The candidates are cleared for the next row.
        assert!(cand.cost.iter().all(|&c| c == i16::MAX));
    }

    #[test]
    fn right_disparity_is_the_least_cost_along_the_diagonal() {
        let sel = RowSelection {
            min_disp: 2,
            nd: 4,
            stride: 4,
            uniqueness_percent: 0,
        };
        // Right pixel 3 is matched by left 5 (d 2), 6 (d 3), 7 (d 4), 8 (d 5); left 7 is best.
        let w = 10;
        let mut costs = vec![50i16; w * 4];
        costs[5 * 4] = 30;
        costs[6 * 4 + 1] = 20;
        costs[7 * 4 + 2] = 10;
        costs[8 * 4 + 3] = 40;
        let (mut left, mut right) = (vec![0.0; w], vec![0.0; w]);
        let mut cand = RightCandidates::new(w, 4);
        sel.select_row(&costs, &mut cand, &mut left, &mut right);
        assert_eq!(right[3], 4.0);
        // Right pixels w − 2, w − 1 lie beyond every left pixel's reach (u = x + d ≥ w).
        assert!(right[w - 1].is_nan() && right[w - 2].is_nan());
    }
}
