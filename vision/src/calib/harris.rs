//! Harris corners with sub-pixel refinement, spread over the image (paper, section 2.1.1).
//!
//! The response is the classic `det M − k · trace² M` of the Gaussian-smoothed structure tensor
//! [Harris and Stephens 1988]. Corners are 3 × 3 local maxima of the response; to spread them over
//! the image (a well-conditioned epipolar estimate needs matches everywhere, not only on the most
//! textured rock) the image is cut into a grid and each cell keeps only its strongest corners.
//! The position is refined to sub-pixel precision by fitting a quadratic to the 3 × 3 response.

use rayon::prelude::*;

/// Settings of the detector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HarrisConfig {
    /// Harris `k` (sensitivity to edges); 0.04 is the usual value.
    pub k: f32,
    /// Standard deviation of the Gaussian that integrates the structure tensor, pixels.
    pub sigma: f32,
    /// Side of a grid cell, pixels; each cell keeps at most `per_cell` corners.
    pub cell_px: usize,
    /// Corners kept per grid cell.
    pub per_cell: usize,
    /// A corner's response must exceed this fraction of the image's reference response: its
    /// strongest response, but at most `reference_cap` times the `reference_quantile` of the
    /// response over the image, so one sharp shadow edge does not silence the fine texture of
    /// the rest of the image (on the rocky survey a rock's shadow made the strongest response
    /// 4,000 times the 99.9th percentile and left 35 corners in an image of fine regolith).
    pub relative_threshold: f32,
    /// Quantile of the response the reference is capped against, 0…1. When it falls on flat
    /// ground (an almost blank frame with one textured patch) the quantile of the positive,
    /// corner-like responses is used instead, so such a frame is not left without corners.
    pub reference_quantile: f32,
    /// Largest ratio of the reference to that quantile.
    pub reference_cap: f32,
    /// Distance from the image border inside which no corner is reported, pixels (leave room
    /// for the correlation window).
    pub border_px: usize,
}

impl Default for HarrisConfig {
    fn default() -> Self {
        HarrisConfig {
            k: 0.04,
            sigma: 1.2,
            cell_px: 32,
            per_cell: 4,
            relative_threshold: 1e-4,
            reference_quantile: 0.999,
            reference_cap: 30.0,
            border_px: 10,
        }
    }
}

/// One corner: sub-pixel position and Harris response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column, pixels (0 = centre of the first pixel).
    pub u: f64,
    /// Row, pixels.
    pub v: f64,
    /// Harris response at the integer maximum.
    pub response: f32,
}

/// Detects Harris corners in a row-major grey image of `width × height` samples.
///
/// Returns corners sorted by row then column; an image smaller than the border yields none.
pub fn detect_corners(
    pixels: &[f32],
    width: usize,
    height: usize,
    config: &HarrisConfig,
) -> Vec<Corner> {
    let border = config.border_px.max(2);
    if width <= 2 * border || height <= 2 * border || pixels.len() != width * height {
        return Vec::new();
    }
    let response = harris_response(pixels, width, height, config);
    let max_response = response.par_iter().cloned().reduce(|| 0.0, f32::max);
    let reference = max_response
        .min(config.reference_cap * response_quantile(&response, config.reference_quantile));
    if reference <= 0.0 {
        return Vec::new();
    }
    let threshold = config.relative_threshold * reference;

    // Local maxima per row, in parallel.
    let maxima: Vec<(usize, usize, f32)> = (border..height - border)
        .into_par_iter()
        .flat_map_iter(|y| {
            let response = &response;
            (border..width - border).filter_map(move |x| {
                let r = response[y * width + x];
                if r <= threshold {
                    return None;
                }
                for dy in [-1isize, 0, 1] {
                    for dx in [-1isize, 0, 1] {
                        if dx == 0 && dy == 0 {
                            continue;
                        }
                        let n = response
                            [(y as isize + dy) as usize * width + (x as isize + dx) as usize];
                        // Ties go to the earlier pixel so a plateau yields one corner.
                        if n > r || (n == r && (dy < 0 || (dy == 0 && dx < 0))) {
                            return None;
                        }
                    }
                }
                Some((x, y, r))
            })
        })
        .collect();

    // Spread: keep the strongest `per_cell` in each grid cell.
    let cell = config.cell_px.max(1);
    let cells_x = width.div_ceil(cell);
    let cells_y = height.div_ceil(cell);
    let mut buckets: Vec<Vec<(usize, usize, f32)>> = vec![Vec::new(); cells_x * cells_y];
    for m in maxima {
        buckets[(m.1 / cell) * cells_x + m.0 / cell].push(m);
    }
    let mut corners: Vec<Corner> = buckets
        .into_par_iter()
        .flat_map_iter(|mut bucket| {
            bucket.sort_by(|a, b| b.2.total_cmp(&a.2));
            bucket.truncate(config.per_cell);
            let response = &response;
            bucket.into_iter().map(move |(x, y, r)| {
                let (du, dv) = gradient_offset(pixels, width, height, x, y)
                    .unwrap_or_else(|| subpixel_offset(response, width, x, y));
                Corner {
                    u: x as f64 + du,
                    v: y as f64 + dv,
                    response: r,
                }
            })
        })
        .collect();
    corners.sort_by(|a, b| a.v.total_cmp(&b.v).then(a.u.total_cmp(&b.u)));
    corners
}

/// Every this many-th response sample enters the reference quantile (a 1024² image gives
/// 65,536). On a 1024-wide image that samples every 16th column only; a stride of 17, which
/// spreads the samples over all columns, was measured (BENCHMARKS.md, calibration) and moved the
/// rocky survey's corner count by 0.4 % but its calibration figures by up to 4×, so the stride
/// stays until the calibration is made robust to such small changes of the feature set.
const QUANTILE_STRIDE: usize = 16;

/// The `q` quantile of a subsample of the response; when that is not positive (an image that is
/// almost all flat, whose quantile falls on the flat part), the `q` quantile of the subsample's
/// positive responses instead (0 when none is positive).
fn response_quantile(response: &[f32], q: f32) -> f32 {
    let mut sample: Vec<f32> = response.iter().step_by(QUANTILE_STRIDE).copied().collect();
    let quantile = |sample: &mut Vec<f32>| {
        if sample.is_empty() {
            return 0.0;
        }
        let at = ((sample.len() - 1) as f32 * q.clamp(0.0, 1.0)).round() as usize;
        let (_, value, _) = sample.select_nth_unstable_by(at, f32::total_cmp);
        *value
    };
    let all = quantile(&mut sample);
    if all > 0.0 {
        return all;
    }
    sample.retain(|&r| r > 0.0);
    quantile(&mut sample)
}

/// Rows of the response computed together by one task: each band recomputes `2 × radius` rows
/// of gradient products of its neighbours, so larger bands waste less and smaller ones spread
/// better over the cores.
const BAND_ROWS: usize = 64;

/// The Harris response image of a row-major grey image of `width × height` samples (empty when
/// the sizes do not agree): central-difference gradients (zero on the border rows and
/// columns), their products in three planes, a separable Gaussian over row bands in parallel
/// (clamped at the image border), then `det − k · trace²`. The loops run over whole rows of
/// `f32` so the compiler vectorises them.
pub fn harris_response(
    pixels: &[f32],
    width: usize,
    height: usize,
    config: &HarrisConfig,
) -> Vec<f32> {
    if width == 0 || height == 0 || pixels.len() != width * height {
        return Vec::new();
    }
    let kernel = gaussian_kernel(config.sigma);
    let radius = kernel.len() / 2;
    let mut response = vec![0.0f32; width * height];
    response
        .par_chunks_mut(width * BAND_ROWS)
        .enumerate()
        .for_each(|(band, out)| {
            let y0 = band * BAND_ROWS;
            let y1 = (y0 + BAND_ROWS).min(height);
            let lo = y0.saturating_sub(radius);
            let hi = (y1 + radius).min(height);
            // Horizontally blurred products of rows lo..hi, three planes.
            let rows = hi - lo;
            let mut planes = [
                vec![0.0f32; rows * width],
                vec![0.0f32; rows * width],
                vec![0.0f32; rows * width],
            ];
            let mut products = [
                vec![0.0f32; width],
                vec![0.0f32; width],
                vec![0.0f32; width],
            ];
            for y in lo..hi {
                gradient_products(pixels, width, height, y, &mut products);
                let at = (y - lo) * width..(y - lo + 1) * width;
                for (plane, product) in planes.iter_mut().zip(&products) {
                    blur_row(product, &mut plane[at.clone()], &kernel);
                }
            }
            // Vertical blur and the response, one output row at a time.
            let mut acc = [
                vec![0.0f32; width],
                vec![0.0f32; width],
                vec![0.0f32; width],
            ];
            for (y, out_row) in (y0..y1).zip(out.chunks_mut(width)) {
                for a in acc.iter_mut() {
                    a.fill(0.0);
                }
                for (j, &w) in kernel.iter().enumerate() {
                    let yy = (y + j).saturating_sub(radius).min(height - 1) - lo;
                    for (a, plane) in acc.iter_mut().zip(&planes) {
                        let src = &plane[yy * width..(yy + 1) * width];
                        for (o, s) in a.iter_mut().zip(src) {
                            *o += w * s;
                        }
                    }
                }
                let [a, b, c] = &acc;
                for (((r, &a), &b), &c) in out_row.iter_mut().zip(a).zip(b).zip(c) {
                    let det = a * c - b * b;
                    let trace = a + c;
                    *r = det - config.k * trace * trace;
                }
            }
        });
    response
}

/// Gradient products `gx², gx·gy, gy²` of row `y` (zero on the border rows and columns).
fn gradient_products(
    pixels: &[f32],
    width: usize,
    height: usize,
    y: usize,
    out: &mut [Vec<f32>; 3],
) {
    for o in out.iter_mut() {
        o.fill(0.0);
    }
    if y == 0 || y + 1 >= height || width < 3 {
        return;
    }
    let row = &pixels[y * width..(y + 1) * width];
    let up = &pixels[(y - 1) * width..y * width];
    let down = &pixels[(y + 1) * width..(y + 2) * width];
    let [xx, xy, yy] = out;
    let n = width - 2;
    let (xx, xy, yy) = (&mut xx[1..=n], &mut xy[1..=n], &mut yy[1..=n]);
    for i in 0..n {
        let gx = 0.5 * (row[i + 2] - row[i]);
        let gy = 0.5 * (down[i + 1] - up[i + 1]);
        xx[i] = gx * gx;
        xy[i] = gx * gy;
        yy[i] = gy * gy;
    }
}

/// One row convolved with the (odd, centred) kernel, clamping at the ends.
fn blur_row(src: &[f32], out: &mut [f32], kernel: &[f32]) {
    let width = src.len();
    let radius = kernel.len() / 2;
    out.fill(0.0);
    if width > 2 * radius {
        let inner = &mut out[radius..width - radius];
        for (j, &w) in kernel.iter().enumerate() {
            let s = &src[j..j + width - 2 * radius];
            for (o, v) in inner.iter_mut().zip(s) {
                *o += w * v;
            }
        }
    }
    let clamped = |x: usize| {
        kernel
            .iter()
            .enumerate()
            .map(|(j, w)| {
                let xx = (x + j).saturating_sub(radius).min(width - 1);
                w * src[xx]
            })
            .sum::<f32>()
    };
    for x in (0..radius.min(width)).chain(width.saturating_sub(radius).max(radius)..width) {
        out[x] = clamped(x);
    }
}

fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|w| *w /= sum);
    kernel
}

/// Half size of the window of the gradient-based refinement.
const REFINE_RADIUS: isize = 4;

/// Re-weighting rounds of the gradient-based refinement.
const REFINE_ITERATIONS: usize = 4;

/// Sub-pixel corner by the gradient-orthogonality condition (Förstner 1987; OpenCV's
/// `cornerSubPix`): the corner q is the point to which every image gradient g at p in the window
/// is orthogonal, `gᵀ (p − q) = 0`, solved in least squares with Gaussian weights. Exact for ideal
/// L and X junctions, where the quadratic fit of the response is biased. `None` when the system is
/// ill-conditioned or the answer is more than a pixel away.
fn gradient_offset(
    pixels: &[f32],
    width: usize,
    height: usize,
    x: usize,
    y: usize,
) -> Option<(f64, f64)> {
    let r = REFINE_RADIUS;
    if (x as isize) < r + 1
        || (y as isize) < r + 1
        || x as isize + r + 1 >= width as isize
        || y as isize + r + 1 >= height as isize
    {
        return None;
    }
    let sigma2 = (0.5 * r as f64).powi(2);
    let (mut du, mut dv) = (0.0f64, 0.0f64);
    // Re-centre the weights on the estimate: the fixed point is the junction's centre of symmetry.
    for _ in 0..REFINE_ITERATIONS {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
        // The Gaussian weight is separable: one exponential per column and per row.
        let weight_of = |d: isize, centre: f64| {
            let e = d as f64 - centre;
            (-(e * e) / (2.0 * sigma2)).exp()
        };
        let mut column_weight = [0.0f64; (2 * REFINE_RADIUS + 1) as usize];
        for (k, w) in column_weight.iter_mut().enumerate() {
            *w = weight_of(k as isize - r, du);
        }
        for dy in -r..=r {
            let row_weight = weight_of(dy, dv);
            for dx in -r..=r {
                let i = (y as isize + dy) as usize * width + (x as isize + dx) as usize;
                let gx = 0.5 * f64::from(pixels[i + 1] - pixels[i - 1]);
                let gy = 0.5 * f64::from(pixels[i + width] - pixels[i - width]);
                let w = row_weight * column_weight[(dx + r) as usize];
                let (pxx, pxy, pyy) = (w * gx * gx, w * gx * gy, w * gy * gy);
                a11 += pxx;
                a12 += pxy;
                a22 += pyy;
                b1 += pxx * dx as f64 + pxy * dy as f64;
                b2 += pxy * dx as f64 + pyy * dy as f64;
            }
        }
        let det = a11 * a22 - a12 * a12;
        let trace = a11 + a22;
        if det <= 1e-6 * trace * trace || trace <= 0.0 {
            return None;
        }
        du = (a22 * b1 - a12 * b2) / det;
        dv = (a11 * b2 - a12 * b1) / det;
        if du.abs() > 1.0 || dv.abs() > 1.0 {
            return None;
        }
    }
    (du.abs() <= 1.0 && dv.abs() <= 1.0).then_some((du, dv))
}

/// Offset of the maximum of the quadratic through the 3 × 3 response around (x, y), clamped to
/// half a pixel; falls back to per-axis parabolas when the 2-D fit is not a maximum.
fn subpixel_offset(response: &[f32], width: usize, x: usize, y: usize) -> (f64, f64) {
    let r = |dx: isize, dy: isize| {
        f64::from(response[(y as isize + dy) as usize * width + (x as isize + dx) as usize])
    };
    let c = r(0, 0);
    let gx = 0.5 * (r(1, 0) - r(-1, 0));
    let gy = 0.5 * (r(0, 1) - r(0, -1));
    let hxx = r(1, 0) - 2.0 * c + r(-1, 0);
    let hyy = r(0, 1) - 2.0 * c + r(0, -1);
    let hxy = 0.25 * (r(1, 1) - r(1, -1) - r(-1, 1) + r(-1, -1));
    let det = hxx * hyy - hxy * hxy;
    let (du, dv) = if hxx < 0.0 && det > 0.0 {
        ((-hyy * gx + hxy * gy) / det, (hxy * gx - hxx * gy) / det)
    } else {
        let du = if hxx < 0.0 { -gx / hxx } else { 0.0 };
        let dv = if hyy < 0.0 { -gy / hyy } else { 0.0 };
        (du, dv)
    };
    (du.clamp(-0.5, 0.5), dv.clamp(-0.5, 0.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Smooth saddle points (X junctions, as on a checkerboard) at known sub-pixel positions:
    /// symmetric, so the Harris maximum is exactly at the junction.
    fn saddles(width: usize, height: usize, centres: &[(f64, f64)]) -> Vec<f32> {
        let mut img = vec![0.0f32; width * height];
        for y in 0..height {
            for x in 0..width {
                let mut v = 0.0;
                for &(cu, cv) in centres {
                    let (du, dv) = (x as f64 - cu, y as f64 - cv);
                    v += (du / 1.5).tanh()
                        * (dv / 1.5).tanh()
                        * (-(du * du + dv * dv) / 128.0).exp();
                }
                img[y * width + x] = v as f32;
            }
        }
        img
    }

    #[test]
    fn finds_junctions_within_a_twentieth_of_a_pixel() {
        let centres = [(20.3, 30.7), (60.55, 25.2), (40.0, 70.45), (80.8, 80.1)];
        let img = saddles(100, 100, &centres);
        let corners = detect_corners(&img, 100, 100, &HarrisConfig::default());
        for &(cu, cv) in &centres {
            let best = corners
                .iter()
                .map(|c| ((c.u - cu).powi(2) + (c.v - cv).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert!(best < 0.05, "junction at ({cu}, {cv}) found {best} px away");
        }
    }

    /// The response by the textbook route: gradient products as pixel triples, a 2-D separable
    /// blur with clamped indices on every tap.
    fn direct_response(
        pixels: &[f32],
        width: usize,
        height: usize,
        config: &HarrisConfig,
    ) -> Vec<f32> {
        let mut products = vec![[0.0f32; 3]; width * height];
        for y in 1..height - 1 {
            for x in 1..width - 1 {
                let i = y * width + x;
                let gx = 0.5 * (pixels[i + 1] - pixels[i - 1]);
                let gy = 0.5 * (pixels[i + width] - pixels[i - width]);
                products[i] = [gx * gx, gx * gy, gy * gy];
            }
        }
        let kernel = gaussian_kernel(config.sigma);
        let r = (kernel.len() / 2) as isize;
        let at = |x: isize, y: isize| {
            products[y.clamp(0, height as isize - 1) as usize * width
                + x.clamp(0, width as isize - 1) as usize]
        };
        let mut out = vec![0.0f32; width * height];
        for y in 0..height as isize {
            for x in 0..width as isize {
                let mut acc = [0.0f32; 3];
                for (j, wy) in kernel.iter().enumerate() {
                    for (i, wx) in kernel.iter().enumerate() {
                        let p = at(x + i as isize - r, y + j as isize - r);
                        for c in 0..3 {
                            acc[c] += wx * wy * p[c];
                        }
                    }
                }
                let det = acc[0] * acc[2] - acc[1] * acc[1];
                let trace = acc[0] + acc[2];
                out[y as usize * width + x as usize] = det - config.k * trace * trace;
            }
        }
        out
    }

    /// A `w × h` image of uniform noise in [0, 1) from a 64-bit LCG seeded with `seed`.
    fn uniform_noise(w: usize, h: usize, seed: u64) -> Vec<f32> {
        let mut state = seed;
        (0..w * h)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 40) as f32 / (1u64 << 24) as f32
            })
            .collect()
    }

    #[test]
    fn banded_response_equals_the_direct_convolution_at_every_pixel() {
        // Odd sizes, several bands, and borders on all sides.
        let (w, h) = (77, 150);
        let img = uniform_noise(w, h, 99);
        let config = HarrisConfig::default();
        let fast = harris_response(&img, w, h, &config);
        let slow = direct_response(&img, w, h, &config);
        let scale = slow.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = fast
            .iter()
            .zip(&slow)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst <= 1e-4 * scale, "worst difference {worst} of {scale}");
        assert!(harris_response(&img, w, h + 1, &config).is_empty());
    }

    #[test]
    fn spreads_corners_over_the_grid() {
        // Random texture: every 32 × 32 cell must hold at most `per_cell` corners and most cells
        // must hold some.
        let (w, h) = (256, 256);
        let noise = uniform_noise(w, h, 12345);
        let config = HarrisConfig::default();
        let corners = detect_corners(&noise, w, h, &config);
        let mut counts = vec![0usize; 64];
        for c in &corners {
            counts[(c.v as usize / 32).min(7) * 8 + (c.u as usize / 32).min(7)] += 1;
        }
        // Sub-pixel refinement may move a corner half a pixel into the next cell.
        assert!(corners.len() <= 64 * config.per_cell);
        assert!(
            counts.iter().all(|&n| n <= config.per_cell + 2),
            "{counts:?}"
        );
        assert!(
            counts.iter().filter(|&&n| n > 0).count() >= 60,
            "{counts:?}"
        );
    }

    #[test]
    fn finds_the_corner_of_a_patch_on_an_almost_blank_frame() {
        // One saddle with compact support (radius 10 px) in a 1024 × 1024 frame: outside a few
        // pixels around it the response is exactly zero, so over 99.9 % of the samples are flat
        // and the 99.9th percentile of the whole response is zero. The detector must still
        // find the saddle.
        let (w, h) = (1024, 1024);
        let (cu, cv, radius) = (400.4f64, 600.6f64, 10.0f64);
        let mut img = vec![0.5f32; w * h];
        for y in 580..620 {
            for x in 380..420 {
                let (du, dv) = (x as f64 - cu, y as f64 - cv);
                let r2 = (du * du + dv * dv) / (radius * radius);
                if r2 < 1.0 {
                    let v = (du / 1.5).tanh() * (dv / 1.5).tanh() * (1.0 - r2).powi(2);
                    img[y * w + x] += 0.4 * v as f32;
                }
            }
        }
        let config = HarrisConfig::default();
        let response = harris_response(&img, w, h, &config);
        let flat = response.iter().filter(|&&r| r == 0.0).count();
        assert!(flat as f64 > 0.999 * (w * h) as f64, "{flat} flat samples");
        let corners = detect_corners(&img, w, h, &config);
        assert!(
            corners
                .iter()
                .any(|c| (c.u - cu).abs() < 0.1 && (c.v - cv).abs() < 0.1),
            "{corners:?}"
        );
    }
}
