//! Census transform and its Hamming matching cost (Zabih and Woodfill 1994), the data term of the
//! semi-global matcher.
//!
//! Each pixel becomes a bit string saying which neighbours in a window are darker than it; the cost
//! of matching two pixels is the Hamming distance of their strings. The cost depends only on the
//! order of intensities, so it is robust to the gain and offset differences between the two cameras
//! and to the radiometric changes that bilinear resampling brings.

use super::plane::IntensityPlane;

/// Census window size; the bit string has `width * height - 1` bits (at most 64).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CensusWindow {
    /// Window width in pixels (odd).
    pub width: usize,
    /// Window height in pixels (odd).
    pub height: usize,
}

impl CensusWindow {
    /// The 5 × 5 window: 24 bits. On Middlebury Cones it beats 7 × 7 and 9 × 7 under SGM
    /// (less foreground fattening at depth edges; see the sweep in tests/stereo_cones.rs).
    pub const W5X5: Self = Self {
        width: 5,
        height: 5,
    };

    /// The 9 × 7 window: 62 bits, the largest odd window that fits a `u64`.
    pub const W9X7: Self = Self {
        width: 9,
        height: 7,
    };

    /// Number of bits in a census string, the largest possible matching cost.
    pub fn bits(self) -> usize {
        self.width * self.height - 1
    }

    /// Whether the window is odd-sized and its string fits 64 bits.
    pub fn is_valid(self) -> bool {
        self.width % 2 == 1 && self.height % 2 == 1 && self.width * self.height <= 65
    }
}

/// Census strings of every pixel, row-major; pixels outside the image replicate the border.
pub fn census_transform(image: &IntensityPlane, window: CensusWindow) -> Vec<u64> {
    let (w, h) = (image.width(), image.height());
    let (rx, ry) = (window.width / 2, window.height / 2);
    // Pad once so that the inner loops run without bounds logic and vectorise across x.
    let pw = w + 2 * rx;
    let mut padded = vec![0f32; pw * (h + 2 * ry)];
    for (pv, prow) in padded.chunks_exact_mut(pw).enumerate() {
        let row = image.row((pv.saturating_sub(ry)).min(h - 1));
        prow[rx..rx + w].copy_from_slice(row);
        let (first, last) = (row[0], row[w - 1]);
        prow[..rx].fill(first);
        prow[rx + w..].fill(last);
    }
    let mut codes = vec![0u64; w * h];
    use rayon::prelude::*;
    codes.par_chunks_mut(w).enumerate().for_each(|(v, out)| {
        census_row_fastest(&padded, pw, v, window, out);
    });
    codes
}

/// [`census_row`] compiled for AVX2 when the CPU has it, else the baseline build of the same code
/// (see `sgm::strip_fastest` for why this needs `unsafe`).
#[allow(unsafe_code)]
fn census_row_fastest(padded: &[f32], pw: usize, v: usize, window: CensusWindow, out: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        fn avx2(padded: &[f32], pw: usize, v: usize, window: CensusWindow, out: &mut [u64]) {
            census_row(padded, pw, v, window, out);
        }
        // SAFETY: AVX2 support was detected at run time just above.
        unsafe { avx2(padded, pw, v, window, out) };
        return;
    }
    census_row(padded, pw, v, window, out);
}

/// Census strings of row `v` from the border-padded image (`pw` wide).
#[inline(always)]
fn census_row(padded: &[f32], pw: usize, v: usize, window: CensusWindow, out: &mut [u64]) {
    let w = out.len();
    let (rx, ry) = (window.width / 2, window.height / 2);
    let centre = &padded[(v + ry) * pw + rx..(v + ry) * pw + rx + w];
    out.fill(0);
    for dy in 0..window.height {
        for dx in 0..window.width {
            if dy == ry && dx == rx {
                continue;
            }
            let start = (v + dy) * pw + dx;
            let neighbour = &padded[start..start + w];
            for ((code, &c), &n) in out.iter_mut().zip(centre).zip(neighbour) {
                *code = (*code << 1) | u64::from(n < c);
            }
        }
    }
}

/// Fills `cost[u * stride + k]` with the Hamming cost of left pixel u against right pixel
/// `u − (min_disp + k)` for one row, `k < nd`; `right_reversed` is the right row's census strings
/// in reverse order, so that the right pixels of one left pixel are a forward run. Disparities that
/// fall outside the right image, and the padding `nd..stride`, get `outside`.
#[inline(always)]
pub fn hamming_cost_row(
    left: &[u64],
    right_reversed: &[u64],
    min_disp: i32,
    nd: usize,
    stride: usize,
    outside: i16,
    cost: &mut [i16],
) {
    let w = left.len();
    for (u, (cell, &cl)) in cost.chunks_exact_mut(stride).zip(left).enumerate().take(w) {
        // Valid k: 0 <= u - min_disp - k < w.
        let base = u as i64 - i64::from(min_disp);
        let k_hi = base.min(nd as i64 - 1);
        let k_lo = (base - w as i64 + 1).max(0);
        if k_hi < k_lo {
            cell.fill(outside);
            continue;
        }
        let (k_lo, k_hi) = (k_lo as usize, k_hi as usize);
        cell[..k_lo].fill(outside);
        cell[k_hi + 1..].fill(outside);
        // Right pixel base - k sits at reversed index w - 1 - base + k.
        let j_lo = (w as i64 - 1 - base) as usize + k_lo;
        let run = &right_reversed[j_lo..j_lo + (k_hi - k_lo) + 1];
        for (c, &cr) in cell[k_lo..=k_hi].iter_mut().zip(run) {
            *c = (cl ^ cr).count_ones() as i16;
        }
    }
}

/// Reverses each row of a row-major raster of census strings.
pub fn reverse_rows(width: usize, codes: &mut [u64]) {
    for row in codes.chunks_exact_mut(width) {
        row.reverse();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn census_cost_is_zero_at_true_shift_and_high_elsewhere() {
        // A random texture shifted by 5 px: the cost minimum must sit at disparity 5.
        let tex = |u: usize, v: usize| {
            let h = (u as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (v as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
            ((h ^ (h >> 29)).wrapping_mul(0xBF58_476D_1CE4_E5B9) >> 40) as f32 / (1u64 << 24) as f32
        };
        let left = IntensityPlane::from_fn(64, 16, |u, v| tex(u + 100, v));
        let right = IntensityPlane::from_fn(64, 16, |u, v| tex(u + 105, v));
        let cl = census_transform(&left, CensusWindow::W9X7);
        let mut cr = census_transform(&right, CensusWindow::W9X7);
        reverse_rows(64, &mut cr);
        let nd = 16;
        let mut cost = vec![0i16; 64 * nd];
        let v = 8;
        hamming_cost_row(
            &cl[v * 64..(v + 1) * 64],
            &cr[v * 64..(v + 1) * 64],
            0,
            nd,
            nd,
            62,
            &mut cost,
        );
        let u = 40;
        let cell = &cost[u * nd..(u + 1) * nd];
        assert_eq!(cell[5], 0);
        let others = cell.iter().enumerate().filter(|(k, _)| *k != 5);
        assert!(others.map(|(_, &c)| c).min().unwrap() > 10);
        // Disparities reaching left of the right image are marked outside.
        assert_eq!(cost[3 * nd + 4], 62);
    }
}
