//! Window statistics over a north-up raster, in O(1) per cell: box sums from summed-area tables
//! and sliding maxima/minima (used by the travel cost map, paper section 4.1).

use rayon::prelude::*;

/// A summed-area table of one quantity over a `width × height` raster.
pub struct SummedArea {
    width: usize,
    height: usize,
    /// (width + 1) × (height + 1) prefix sums, row-major.
    table: Vec<f64>,
}

impl SummedArea {
    /// The table of `value(col, row)` (0 where the value does not count).
    pub fn new(width: usize, height: usize, value: impl Fn(usize, usize) -> f64 + Sync) -> Self {
        let w1 = width + 1;
        let mut table = vec![0.0; w1 * (height + 1)];
        // Row prefix sums in parallel, then the running sum down the columns.
        table[w1..]
            .par_chunks_mut(w1)
            .enumerate()
            .for_each(|(row, out)| {
                let mut acc = 0.0;
                for col in 0..width {
                    acc += value(col, row);
                    out[col + 1] = acc;
                }
            });
        for row in 1..=height {
            let (above, here) = table.split_at_mut(row * w1);
            let above = &above[(row - 1) * w1..];
            for (h, a) in here[..w1].iter_mut().zip(above) {
                *h += a;
            }
        }
        Self {
            width,
            height,
            table,
        }
    }

    /// Sum over the window of half-side `k` cells centred on `(col, row)`, clipped to the raster.
    pub fn window(&self, col: usize, row: usize, k: usize) -> f64 {
        let c0 = col.saturating_sub(k);
        let r0 = row.saturating_sub(k);
        let c1 = (col + k + 1).min(self.width);
        let r1 = (row + k + 1).min(self.height);
        let w1 = self.width + 1;
        let t = &self.table;
        t[r1 * w1 + c1] - t[r0 * w1 + c1] - t[r1 * w1 + c0] + t[r0 * w1 + c0]
    }
}

/// Sliding maximum over a square window of half-side `k` (clipped at the edges), ignoring NaN;
/// NaN where the whole window is NaN.
pub fn window_max(values: &[f32], width: usize, k: usize) -> Vec<f32> {
    window_extreme(values, width, k, f32::max)
}

/// Sliding minimum over a square window of half-side `k`, ignoring NaN.
pub fn window_min(values: &[f32], width: usize, k: usize) -> Vec<f32> {
    window_extreme(values, width, k, f32::min)
}

fn window_extreme(values: &[f32], width: usize, k: usize, pick: fn(f32, f32) -> f32) -> Vec<f32> {
    if width == 0 {
        return Vec::new();
    }
    let height = values.len() / width;
    // `f32::max`/`min` return the other operand for NaN, so NaN never wins.
    let mut rows = vec![f32::NAN; values.len()];
    rows.par_chunks_mut(width)
        .zip(values.par_chunks(width))
        .for_each(|(out, line)| sliding_line(line, out, k, pick));
    let mut cols_t = vec![f32::NAN; values.len()];
    // Transpose, slide along rows again, transpose back: keeps the inner loop contiguous.
    let transposed = transpose(&rows, width, height);
    cols_t
        .par_chunks_mut(height)
        .zip(transposed.par_chunks(height))
        .for_each(|(out, line)| sliding_line(line, out, k, pick));
    transpose(&cols_t, height, width)
}

/// van Herk / Gil–Werman sliding extreme over a window of 2k+1, O(1) per sample. The line is
/// padded with k NaN on each side so that every window is exactly 2k+1 wide.
fn sliding_line(line: &[f32], out: &mut [f32], k: usize, pick: fn(f32, f32) -> f32) {
    let w = 2 * k + 1;
    let mut padded = vec![f32::NAN; line.len() + 2 * k];
    padded[k..k + line.len()].copy_from_slice(line);
    let n = padded.len();
    let mut fwd = vec![f32::NAN; n];
    let mut bwd = vec![f32::NAN; n];
    for i in 0..n {
        fwd[i] = if i % w == 0 {
            padded[i]
        } else {
            pick(fwd[i - 1], padded[i])
        };
    }
    for i in (0..n).rev() {
        bwd[i] = if i % w == w - 1 || i == n - 1 {
            padded[i]
        } else {
            pick(bwd[i + 1], padded[i])
        };
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = pick(bwd[i], fwd[i + 2 * k]);
    }
}

fn transpose(values: &[f32], width: usize, height: usize) -> Vec<f32> {
    let mut out = vec![0.0; values.len()];
    out.par_chunks_mut(height)
        .enumerate()
        .for_each(|(col, dst)| {
            for (row, d) in dst.iter_mut().enumerate() {
                *d = values[row * width + col];
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(values: &[f32], width: usize, k: usize, col: usize, row: usize) -> f32 {
        let height = values.len() / width;
        let mut m = f32::NAN;
        for r in row.saturating_sub(k)..(row + k + 1).min(height) {
            for c in col.saturating_sub(k)..(col + k + 1).min(width) {
                m = m.max(values[r * width + c]);
            }
        }
        m
    }

    #[test]
    fn window_max_matches_brute_force_with_holes() {
        let (w, h) = (13, 9);
        let mut v: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 101) as f32).collect();
        v[17] = f32::NAN;
        v[40] = f32::NAN;
        for k in [1, 2, 4] {
            let m = window_max(&v, w, k);
            for row in 0..h {
                for col in 0..w {
                    assert_eq!(
                        m[row * w + col],
                        brute(&v, w, k, col, row),
                        "k {k} ({col},{row})"
                    );
                }
            }
        }
    }

    #[test]
    fn summed_area_window_matches_brute_force() {
        let (w, h) = (11, 7);
        let s = SummedArea::new(w, h, |c, r| (c * 3 + r * 5) as f64);
        let mut sum = 0.0;
        for r in 0..4 {
            for c in 1..6 {
                sum += (c * 3 + r * 5) as f64;
            }
        }
        assert_eq!(s.window(3, 1, 2), sum);
    }
}
