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

/// Invalidates each disparity of `out` whose match in `other` (at u − sign · d, halves rounded
/// up) lies outside the row or does not point back within `tolerance`.
///
/// Branch-free (NaN disparities fail every comparison, and the float-to-integer cast saturates),
/// so that unknown pixels and occlusions cost no mispredicted branches.
#[inline]
fn check_row(out: &mut [f32], other: &[f32], sign: f32, tolerance: f32) {
    let width = out.len();
    let limit = width as f32;
    for (u, d) in out.iter_mut().enumerate() {
        // Column = floor(x + 0.5) for x = u − sign · d, inside when 0 < x + 0.5 < width.
        let x = u as f32 - sign * *d + 0.5;
        let inside = (x > 0.0) & (x < limit);
        let j = (x as usize).min(width - 1);
        let ok = inside & ((other[j] - *d).abs() <= tolerance);
        *d = if ok { *d } else { f32::NAN };
    }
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
///
/// One raster pass of union-find labelling (each known pixel joins its left and upper neighbours
/// when they connect; parents always point to an earlier pixel, roots are their region's first
/// pixel), then a pass counting each root's pixels and one clearing the small regions. About
/// three times faster than a flood fill with a stack, and cache-friendly.
pub fn remove_speckles(width: usize, disp: &mut [f32], min_area: usize, max_step: f32) {
    if min_area == 0 || width == 0 {
        return;
    }
    let n = disp.len();
    // parent[p] == p for a root; NONE for unknown pixels.
    const NONE: u32 = u32::MAX;
    let mut parent = vec![NONE; n];
    let connects = |a: f32, b: f32| (a - b).abs() <= max_step;
    for (v, row) in disp.chunks_exact(width).enumerate() {
        let base = v * width;
        for (u, &d) in row.iter().enumerate() {
            if !d.is_finite() {
                continue;
            }
            let p = base + u;
            // The left pixel's parent is still the root it was given one step ago.
            let left = (u > 0 && connects(d, row[u - 1])).then(|| parent[p - 1]);
            let up = (v > 0 && connects(d, disp[p - width])).then(|| {
                // Usually the same region as the left pixel through the pixel above-left.
                let above = parent[p - width];
                if left == Some(above) {
                    above
                } else {
                    find(&mut parent, p - width)
                }
            });
            parent[p] = match (left, up) {
                (None, None) => p as u32,
                (Some(r), None) | (None, Some(r)) => r,
                (Some(a), Some(b)) => {
                    // Join under the earlier root, so that parents keep pointing backwards.
                    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                    parent[hi as usize] = lo;
                    lo
                }
            };
        }
    }
    // Every parent precedes its child, so one forward pass resolves each pixel to its root.
    // Runs of one root are counted in a register (a memory increment per pixel would chain).
    let mut size = vec![0u32; n];
    let (mut run_root, mut run_len) = (NONE, 0u32);
    for p in 0..n {
        let q = parent[p];
        if q == NONE {
            continue;
        }
        let root = if q as usize == p {
            q
        } else {
            parent[q as usize]
        };
        parent[p] = root;
        if root != run_root {
            if run_root != NONE {
                size[run_root as usize] += run_len;
            }
            (run_root, run_len) = (root, 0);
        }
        run_len += 1;
    }
    if run_root != NONE {
        size[run_root as usize] += run_len;
    }
    let small = |root: u32| root != NONE && (size[root as usize] as usize) < min_area;
    for (d, &root) in disp.iter_mut().zip(&parent) {
        if small(root) {
            *d = f32::NAN;
        }
    }
}

/// The root of `p`'s region, halving the path on the way (NaN-free pixels only).
#[inline]
fn find(parent: &mut [u32], p: usize) -> u32 {
    let mut x = p as u32;
    loop {
        let up = parent[x as usize];
        if up == x {
            return x;
        }
        let grand = parent[up as usize];
        parent[x as usize] = grand;
        x = up;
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

    /// The plain flood fill, to check the labelling against.
    fn remove_speckles_by_flood_fill(width: usize, disp: &mut [f32], min_area: usize, step: f32) {
        let height = disp.len() / width;
        let mut seen = vec![false; disp.len()];
        for start in 0..disp.len() {
            if seen[start] || !disp[start].is_finite() {
                continue;
            }
            let (mut stack, mut region) = (vec![start], Vec::new());
            seen[start] = true;
            while let Some(p) = stack.pop() {
                region.push(p);
                let (u, v) = (p % width, p / width);
                let mut next = Vec::new();
                if u > 0 {
                    next.push(p - 1);
                }
                if u + 1 < width {
                    next.push(p + 1);
                }
                if v > 0 {
                    next.push(p - width);
                }
                if v + 1 < height {
                    next.push(p + width);
                }
                for q in next {
                    if !seen[q] && disp[q].is_finite() && (disp[q] - disp[p]).abs() <= step {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
            if region.len() < min_area {
                for p in region {
                    disp[p] = f32::NAN;
                }
            }
        }
    }

    #[test]
    fn speckle_labelling_equals_flood_fill() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (w, h, area) in [(37, 23, 6), (64, 64, 20), (5, 40, 3), (1, 30, 4)] {
            // Patches of a few levels (steps of 0.5 to 4 px) with holes, so regions meet in
            // U shapes and spirals that force the unions.
            let d: Vec<f32> = (0..w * h)
                .map(|_| match next() % 10 {
                    0 => f32::NAN,
                    x => (x % 4) as f32 * 1.5 + (next() % 3) as f32 * 0.5,
                })
                .collect();
            let (mut a, mut b) = (d.clone(), d);
            remove_speckles(w, &mut a, area, 1.0);
            remove_speckles_by_flood_fill(w, &mut b, area, 1.0);
            for (x, y) in a.iter().zip(&b) {
                assert!(x == y || (x.is_nan() && y.is_nan()), "{w}x{h}: {x} vs {y}");
            }
            assert!(a.iter().any(|x| x.is_nan()) && a.iter().any(|x| x.is_finite()));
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
