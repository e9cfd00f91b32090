//! Clean-up of raw disparities: the left-right consistency check that marks occlusions and
//! mismatches, a 3 × 3 median, and the speckle filter that drops small isolated blobs.

use rayon::prelude::*;

/// Marks invalid (NaN) every left disparity whose match in the right image does not point back
/// within `tolerance` pixels, and likewise for the right disparities.
pub fn left_right_check(width: usize, left: &mut [f32], right: &mut [f32], tolerance: f32) {
    let right_in = right.to_vec();
    let left_in = left.to_vec();
    left.par_chunks_mut(width)
        .zip(right_in.par_chunks(width))
        .for_each(|(l, r)| {
            for (u, d) in l.iter_mut().enumerate() {
                let j = (u as f32 - *d).round();
                let ok =
                    j >= 0.0 && (j as usize) < width && (r[j as usize] - *d).abs() <= tolerance;
                if !ok {
                    *d = f32::NAN;
                }
            }
        });
    right
        .par_chunks_mut(width)
        .zip(left_in.par_chunks(width))
        .for_each(|(r, l)| {
            for (j, d) in r.iter_mut().enumerate() {
                let u = (j as f32 + *d).round();
                let ok =
                    u >= 0.0 && (u as usize) < width && (l[u as usize] - *d).abs() <= tolerance;
                if !ok {
                    *d = f32::NAN;
                }
            }
        });
}

/// 3 × 3 median over the known neighbours of each known pixel; unknown pixels stay unknown.
pub fn median3(width: usize, disp: &mut [f32]) {
    let height = disp.len() / width.max(1);
    let src = disp.to_vec();
    disp.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        let mut window = [0f32; 9];
        for (u, out) in row.iter_mut().enumerate() {
            if !out.is_finite() {
                continue;
            }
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
            *out = known[n / 2];
        }
    });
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
    fn small_island_is_removed_large_region_kept() {
        let w = 10;
        let mut d = vec![1.0f32; w * 10];
        d[55] = 30.0; // a one-pixel island
        remove_speckles(w, &mut d, 4, 1.0);
        assert!(d[55].is_nan());
        assert_eq!(d.iter().filter(|x| x.is_finite()).count(), 99);
    }
}
