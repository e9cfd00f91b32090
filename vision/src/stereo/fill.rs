//! The no-data fill of rectified images: rectification writes 0 wherever a rectified pixel falls
//! outside the original image (`crate::rectify`), so a pair rectified with the ground-plane
//! transform has large blank areas, in the right image wherever the right camera did not see the
//! left camera's terrain.
//!
//! Nothing matches inside the fill, yet the fill looks the same at every disparity: a left pixel
//! whose true match is off the right sensor finds equal costs over the blank area and takes the
//! disparity its neighbours lend it. With the right map read along the cost diagonal, that blank
//! right pixel's best left candidate is the very same left pixel, so the left-right check passes
//! and a gross outlier survives (on rendered survey pairs, 5 % of the valid disparities of a near
//! ring; see `ground/tests/stereo_sim_truth.rs`). Disparities of pixels in or beside the fill are
//! therefore made unknown before the consistency check.

use rayon::prelude::*;

/// Matching cost of a disparity that lands on fill in the other image, as a fraction of the
/// census length (5 × 5: 24 / 6 = 4): about that of a true match, so that a pixel whose true match
/// is off the other sensor settles in the fill (where its disparity is then made unknown) instead
/// of on a wrong match beside it, while a pixel with a true match elsewhere keeps it. Measured on
/// rendered survey pairs (`ground/tests/stereo_sim_truth.rs`, 256² near ring, 5 × 5): a cost of 0
/// leaves 44 % of the pixels valid; 4 gives ≈ 0.06 % gross outliers at 97.0 % valid; 8 the same
/// outliers at 97.5 % but more 1-px errors; the raw census against blank (≈ 12) 0.25 %.
const FILL_COST_DIVISOR: usize = 6;

/// The cost of a disparity landing on fill for census strings of `bits` bits.
pub fn fill_cost(bits: usize) -> i16 {
    (bits / FILL_COST_DIVISOR) as i16
}

/// The fill test: a pixel belongs to the fill when it and its 8 neighbours are exactly 0 (an
/// isolated black pixel of a real image is not fill).
const FILL_CORE_RADIUS: usize = 1;

/// Marks, for each pixel, whether its matching window reaches into the fill: within `radius`
/// pixels (Chebyshev distance) of a fill pixel, a pixel whose 3 × 3 neighbourhood is all 0. `None`
/// when the image has no fill (the common case of an unrectified pair), at the cost of one scan.
pub fn fill_mask(pixels: &[u16], width: usize, radius: usize) -> Option<Vec<bool>> {
    if width == 0 {
        return None;
    }
    let height = pixels.len() / width;
    // Quick test first: real images have few zero samples and no all-zero 3 × 3.
    let blank = |u: isize, v: isize| {
        u < 0
            || v < 0
            || u >= width as isize
            || v >= height as isize
            || pixels[v as usize * width + u as usize] == 0
    };
    let has_core = pixels.iter().enumerate().any(|(i, &p)| {
        p == 0 && {
            let (u, v) = ((i % width) as isize, (i / width) as isize);
            (-1..=1).all(|dv| (-1..=1).all(|du| blank(u + du, v + dv)))
        }
    });
    if !has_core {
        return None;
    }
    let zero: Vec<bool> = pixels.iter().map(|&p| p == 0).collect();
    // Fill core = all-zero 3 × 3 (erosion), then grown by core radius + `radius` (dilation), each
    // separable: along rows, then along columns.
    let core = erode_or_dilate(&zero, width, height, FILL_CORE_RADIUS, true);
    Some(erode_or_dilate(
        &core,
        width,
        height,
        FILL_CORE_RADIUS + radius,
        false,
    ))
}

/// Separable square erosion (`all`: every pixel within `r` set; out-of-image counts as set) or
/// dilation (any pixel within `r` set).
fn erode_or_dilate(mask: &[bool], width: usize, height: usize, r: usize, all: bool) -> Vec<bool> {
    let window = |line: &[bool], i: usize| {
        let (lo, hi) = (i.saturating_sub(r), (i + r + 1).min(line.len()));
        let s = &line[lo..hi];
        if all {
            s.iter().all(|&b| b)
        } else {
            s.iter().any(|&b| b)
        }
    };
    let mut rows = vec![false; mask.len()];
    rows.par_chunks_mut(width)
        .zip(mask.par_chunks(width))
        .for_each(|(out, line)| {
            for (i, o) in out.iter_mut().enumerate() {
                *o = window(line, i);
            }
        });
    let mut out = vec![false; mask.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        let (lo, hi) = (v.saturating_sub(r), (v + r + 1).min(height));
        for (u, o) in row.iter_mut().enumerate() {
            let mut column = (lo..hi).map(|vv| rows[vv * width + u]);
            *o = if all {
                column.all(|b| b)
            } else {
                column.any(|b| b)
            };
        }
    });
    out
}

/// Makes unknown every disparity whose pixel is marked in `mask`.
pub fn clear_masked(disp: &mut [f32], mask: Option<&[bool]>) {
    if let Some(mask) = mask {
        for (d, &m) in disp.iter_mut().zip(mask) {
            if m {
                *d = f32::NAN;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blank_area_and_its_rim_are_masked_isolated_black_pixel_is_not() {
        let (w, h) = (12, 8);
        let mut px = vec![100u16; w * h];
        // A blank band on the left, columns 0..4.
        for v in 0..h {
            for u in 0..4 {
                px[v * w + u] = 0;
            }
        }
        // One isolated black pixel.
        px[4 * w + 9] = 0;
        let mask = fill_mask(&px, w, 2).unwrap();
        for v in 0..h {
            // Columns 0..4 blank, and 2 more beside them.
            for u in 0..w {
                assert_eq!(mask[v * w + u], u < 6, "({u}, {v})");
            }
        }
        assert!(fill_mask(&[5u16, 0, 7, 9], 2, 2).is_none());
    }
}
