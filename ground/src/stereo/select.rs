//! Winner-takes-all disparity selection from aggregated costs, with the uniqueness test and
//! sub-pixel refinement.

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

/// Selects one row: `costs[u * stride + k]` is the aggregated cost of left pixel u at disparity
/// `min_disp + k`. Writes the sub-pixel disparity, NaN when ambiguous or when no disparity lands
/// inside the right image.
#[inline(always)]
pub fn select_row(costs: &[i16], sel: RowSelection, left: &mut [f32]) {
    let w = left.len();
    let nd = sel.nd;
    let u_pct = i64::from(sel.uniqueness_percent.min(100));
    for (u, cell) in costs.chunks_exact(sel.stride).enumerate().take(w) {
        left[u] = f32::NAN;
        let base = u as i64 - i64::from(sel.min_disp);
        let k_hi = base.min(nd as i64 - 1);
        let k_lo = (base - w as i64 + 1).max(0);
        if k_hi < k_lo {
            continue;
        }
        let (k_lo, k_hi) = (k_lo as usize, k_hi as usize);
        let valid = &cell[k_lo..=k_hi];
        let min = valid.iter().copied().fold(i16::MAX, i16::min);
        let Some(kb) = valid.iter().position(|&s| s == min) else {
            continue;
        };
        let others = valid[..kb.saturating_sub(1)]
            .iter()
            .chain(valid.get(kb + 2..).unwrap_or(&[]))
            .copied()
            .fold(i16::MAX, i16::min);
        if i64::from(others) * (100 - u_pct) < i64::from(min) * 100 {
            continue;
        }
        let offset = if kb > 0 && kb + 1 < valid.len() {
            parabola_offset(valid[kb - 1], min, valid[kb + 1])
        } else {
            0.0
        };
        left[u] = sel.min_disp as f32 + (kb + k_lo) as f32 + offset;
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
        select_row(&costs, sel, &mut left);
        assert_eq!(left[10], 3.0);
        assert!(left[11].is_nan());
    }
}
