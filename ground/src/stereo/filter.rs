//! Clean-up of raw disparities: the left-right consistency check that marks occlusions and
//! mismatches, a 3 × 3 median, and the speckle filter that drops small isolated blobs.

use rayon::prelude::*;

/// Marks invalid (NaN) every left disparity whose match in the right image does not point back
/// within `tolerance` pixels, and likewise for the right disparities.
pub fn left_right_check(width: usize, left: &mut [f32], right: &mut [f32], tolerance: f32) {
    if width == 0 {
        return;
    }
    // Rows are independent: each worker checks a row pair against copies of the two rows.
    left.par_chunks_mut(width)
        .zip(right.par_chunks_mut(width))
        .for_each_init(
            || (vec![0f32; width], vec![0f32; width]),
            |(left_in, right_in), (l, r)| {
                left_in.copy_from_slice(l);
                right_in.copy_from_slice(r);
                check_row(l, right_in, 1.0, tolerance);
                check_row(r, left_in, -1.0, tolerance);
            },
        );
}

/// Invalidates each disparity of `out` whose match in `other` (at u − sign · d) does not point
/// back within `tolerance`.
#[inline]
fn check_row(out: &mut [f32], other: &[f32], sign: f32, tolerance: f32) {
    let width = out.len();
    for (u, d) in out.iter_mut().enumerate() {
        let ok = matched_column(u as f32 - sign * *d, width)
            .is_some_and(|j| (other[j] - *d).abs() <= tolerance);
        if !ok {
            *d = f32::NAN;
        }
    }
}

/// The column nearest to `x` (halves rounded up), `None` outside `0..width` or for NaN.
#[inline]
fn matched_column(x: f32, width: usize) -> Option<usize> {
    // Past the check x + 0.5 is positive, so the truncating cast is a floor.
    if x.is_nan() || x <= -0.5 {
        return None;
    }
    let j = (x + 0.5) as usize;
    (j < width).then_some(j)
}

/// 3 × 3 median over the known neighbours of each known pixel (the upper middle one of an even
/// count); unknown pixels stay unknown.
///
/// Unknown and out-of-image neighbours become +∞, a branch-free 25-exchange sorting network (that
/// the compiler vectorises across the row) orders the nine, and the median of the `n` known ones
/// is the sorted value at `n / 2`.
pub fn median3(width: usize, disp: &mut [f32]) {
    if width == 0 {
        return;
    }
    let height = disp.len() / width;
    // Rows padded by one unknown pixel on each side, and one unknown row above and below.
    let pw = width + 2;
    let mut padded = vec![f32::INFINITY; pw * (height + 2)];
    for (dst, src) in padded
        .chunks_exact_mut(pw)
        .skip(1)
        .zip(disp.chunks_exact(width))
    {
        for (d, &s) in dst[1..=width].iter_mut().zip(src) {
            *d = if s.is_finite() { s } else { f32::INFINITY };
        }
    }
    disp.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        let a = &padded[v * pw..(v + 1) * pw];
        let b = &padded[(v + 1) * pw..(v + 2) * pw];
        let c = &padded[(v + 2) * pw..(v + 3) * pw];
        for (u, out) in row.iter_mut().enumerate() {
            let p = [
                a[u],
                a[u + 1],
                a[u + 2],
                b[u],
                b[u + 1],
                b[u + 2],
                c[u],
                c[u + 1],
                c[u + 2],
            ];
            let m = median_of_finite(p);
            *out = if b[u + 1] < f32::INFINITY { m } else { *out };
        }
    });
}

/// Median of the finite values among nine (+∞ marks the unknown ones); +∞ when none is finite.
#[inline(always)]
fn median_of_finite(p: [f32; 9]) -> f32 {
    let known: u32 = p.iter().map(|&x| u32::from(x < f32::INFINITY)).sum();
    let [
        mut p0,
        mut p1,
        mut p2,
        mut p3,
        mut p4,
        mut p5,
        mut p6,
        mut p7,
        mut p8,
    ] = p;
    // Written out with named values (not an indexed loop) so that every exchange is a min/max
    // pair in registers. A 25-comparator sorting network for nine inputs, depth 7.
    macro_rules! exchange {
        ($($a:ident $b:ident),*) => {$(
            let (lo, hi) = if $a > $b { ($b, $a) } else { ($a, $b) };
            $a = lo;
            $b = hi;
        )*};
    }
    exchange!(p0 p3, p1 p7, p2 p5, p4 p8, p0 p7, p2 p4, p3 p8, p5 p6, p0 p2, p1 p3, p4 p5, p7 p8,
        p1 p4, p3 p6, p5 p7, p0 p1, p2 p4, p3 p5, p6 p8, p2 p3, p4 p5, p6 p7, p1 p2, p3 p4, p5 p6);
    let _ = (p0, p5, p6, p7, p8);
    let k = known / 2;
    let mut m = p0;
    m = if k == 1 { p1 } else { m };
    m = if k == 2 { p2 } else { m };
    m = if k == 3 { p3 } else { m };
    if k == 4 { p4 } else { m }
}

/// Median of the known values in the 3 × 3 window around (u, v), the upper one of an even count
/// (the plain definition, to check the network against).
#[cfg(test)]
fn median_of_known(src: &[f32], width: usize, height: usize, u: usize, v: usize) -> f32 {
    let mut window = [0f32; 9];
    let mut n = 0;
    for vv in v.saturating_sub(1)..(v + 2).min(height) {
        for uu in u.saturating_sub(1)..(u + 2).min(width) {
            let d = src[vv * width + uu];
            if d.is_finite() {
                window[n] = d;
                n += 1;
            }
        }
    }
    let known = &mut window[..n];
    known.sort_unstable_by(f32::total_cmp);
    known.get(n / 2).copied().unwrap_or(f32::NAN)
}

/// Removes connected regions (4-neighbours whose disparities differ by at most `max_step`) of
/// fewer than `min_area` pixels: such small islands are almost always mismatches.
pub fn remove_speckles(width: usize, disp: &mut [f32], min_area: usize, max_step: f32) {
    if min_area == 0 || width == 0 {
        return;
    }
    let height = disp.len() / width;
    let mut label = vec![0u32; disp.len()];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    let mut next = 1u32;
    for start in 0..disp.len() {
        if label[start] != 0 || !disp[start].is_finite() {
            continue;
        }
        region.clear();
        stack.push(start);
        label[start] = next;
        while let Some(p) = stack.pop() {
            region.push(p);
            let (u, v) = (p % width, p / width);
            let d = disp[p];
            let mut visit = |q: usize| {
                if label[q] == 0 && disp[q].is_finite() && (disp[q] - d).abs() <= max_step {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if u > 0 {
                visit(p - 1);
            }
            if u + 1 < width {
                visit(p + 1);
            }
            if v > 0 {
                visit(p - width);
            }
            if v + 1 < height {
                visit(p + width);
            }
        }
        if region.len() < min_area {
            for &p in &region {
                disp[p] = f32::NAN;
            }
        }
        next += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inconsistent_match_is_invalidated() {
        // Left pixel 5 says d = 2 (right pixel 3), which says d = 2: consistent.
        // Left pixel 6 says d = 2 (right pixel 4), which says d = 5: occluded.
        let mut left = vec![f32::NAN; 8];
        let mut right = vec![f32::NAN; 8];
        left[5] = 2.0;
        left[6] = 2.0;
        right[3] = 2.0;
        right[4] = 5.0;
        left_right_check(8, &mut left, &mut right, 1.0);
        assert_eq!(left[5], 2.0);
        assert!(left[6].is_nan());
        assert_eq!(right[3], 2.0);
        assert!(right[4].is_nan());
    }

    #[test]
    fn median_network_equals_sorted_median() {
        // Random 3 × 3 windows with ties, and the border/unknown handling against a plain sort.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..2000 {
            let p: [f32; 9] = std::array::from_fn(|_| match next() % 16 {
                0..=2 => f32::INFINITY,
                x => x as f32 * 0.5,
            });
            let mut known: Vec<f32> = p.iter().copied().filter(|x| x.is_finite()).collect();
            known.sort_unstable_by(f32::total_cmp);
            let want = known.get(known.len() / 2).copied().unwrap_or(f32::INFINITY);
            assert_eq!(median_of_finite(p), want, "{p:?}");
        }
        let (w, h) = (13, 7);
        let mut d: Vec<f32> = (0..w * h).map(|_| (next() % 40) as f32 * 0.25).collect();
        for i in [0, 5, 20, 21, 33, 47, 60, 90] {
            d[i] = f32::NAN;
        }
        let mut want = d.clone();
        for v in 0..h {
            for u in 0..w {
                if d[v * w + u].is_finite() {
                    want[v * w + u] = median_of_known(&d, w, h, u, v);
                }
            }
        }
        median3(w, &mut d);
        for (a, b) in d.iter().zip(&want) {
            assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
        }
    }

    #[test]
    fn small_island_is_removed_large_region_kept() {
        let w = 10;
        let mut d = vec![1.0f32; w * 10];
        d[55] = 30.0; // a one-pixel island
        remove_speckles(w, &mut d, 4, 1.0);
        assert!(d[55].is_nan());
        assert_eq!(d.iter().filter(|x| x.is_finite()).count(), 99);
    }
}
