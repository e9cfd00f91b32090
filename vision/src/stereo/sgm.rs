//! Semi-global matching (Hirschmüller, "Stereo processing by semiglobal matching and mutual
//! information", PAMI 2008) over a census cost.
//!
//! Costs are aggregated along 5 or 8 one-dimensional paths with the smoothness penalties P1 (a
//! disparity step of one) and P2 (a larger jump, lowered where the image has an edge along the
//! path, so that depth discontinuities may follow intensity edges).
//!
//! Layout and speed: in the five-path mode nothing holds the whole W × H × D cost volume. The
//! image is cut into horizontal strips, one per worker, each started a few rows early so that its
//! vertical and diagonal paths have warmed up by its first row. A strip sweeps down row by row: a
//! left-to-right pass aggregates →, ↖, ↑, ↗ ([`super::paths`]), and a right-to-left pass adds ←,
//! picks each left pixel's disparity and, for every right pixel, keeps the least total cost along
//! the diagonal `u − d = x` of the same costs, which is its disparity (as OpenCV's `MODE_SGBM`:
//! one match gives both maps, so the left-right check costs no second match). The eight-path
//! mode stores the five-path sums of every row (W × H × D `i16`) and adds ↙, ↓, ↘ in an upward
//! sweep.

use std::ops::Range;

use rayon::prelude::*;

use super::StereoError;
use super::census::{CensusWindow, census_transform, hamming_cost_row, reverse_rows};
use super::fill::fill_cost;
use super::paths::{BackwardPath, ForwardPaths, ForwardPenalties, LANES, RightCandidates};
use super::plane::{IntensityPlane, mirror_rows};
use super::select::RowSelection;

/// Which set of aggregation paths to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SgmPaths {
    /// ←, →, ↖, ↑, ↗: one downward sweep, as OpenCV's `MODE_SGBM`.
    Five,
    /// All eight directions: a downward and an upward sweep.
    Eight,
}

/// Parameters of the semi-global matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmParams {
    /// Census window.
    pub census: CensusWindow,
    /// Penalty for a disparity change of one pixel between neighbours along a path.
    pub p1: i16,
    /// Penalty for a larger disparity jump, before the edge adaptation.
    pub p2: i16,
    /// Edge adaptation of P2: `P2 / (1 + ΔI / gamma)` with ΔI the intensity step along the path on
    /// a 0–255 scale, never below P1 + 1. Zero turns the adaptation off.
    pub p2_gamma: f32,
    /// Aggregation paths.
    pub paths: SgmPaths,
    /// Rows each strip runs before its first output row, to warm up the vertical paths.
    pub strip_overlap: usize,
    /// Where the right-image disparities for the left-right check come from.
    pub right_map: RightMap,
}

/// Source of the right-image disparities that the left-right check compares against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RightMap {
    /// Read along the diagonal of the left image's aggregated costs (as OpenCV): no second
    /// match, integer disparities.
    #[default]
    CostDiagonal,
    /// A second, independent match of the mirrored pair (right image as reference): twice the
    /// time, a stricter check where the left costs are ambiguous.
    SecondMatch,
}

impl Default for SgmParams {
    fn default() -> Self {
        Self {
            census: CensusWindow::W5X5,
            p1: 6,
            p2: 80,
            p2_gamma: 12.0,
            paths: SgmPaths::Five,
            strip_overlap: 48,
            right_map: RightMap::CostDiagonal,
        }
    }
}

/// Everything a strip needs to know about the pair.
struct PairContext<'a> {
    census_left: &'a [u64],
    /// Census strings of the right image, each row reversed.
    census_right_reversed: &'a [u64],
    left: &'a IntensityPlane,
    width: usize,
    min_disp: i32,
    /// Disparities searched.
    nd: usize,
    /// Disparities stored per pixel: `nd` padded to a multiple of [`LANES`].
    stride: usize,
    params: SgmParams,
    outside_cost: i16,
    selection: RowSelection,
    /// Fill mask of the matched (non-reference) image, each row reversed as its census strings,
    /// and which rows have any fill; `None` when it has no fill.
    fill_reversed: Option<(Vec<bool>, Vec<bool>)>,
}

impl PairContext<'_> {
    #[inline(always)]
    fn cost_row(&self, v: usize, cost: &mut [i16]) {
        let w = self.width;
        hamming_cost_row(
            &self.census_left[v * w..(v + 1) * w],
            &self.census_right_reversed[v * w..(v + 1) * w],
            self.min_disp,
            self.nd,
            self.stride,
            self.outside_cost,
            cost,
        );
        if let Some((fill, rows)) = &self.fill_reversed
            && rows[v]
        {
            fill_costs(
                &fill[v * w..(v + 1) * w],
                self.min_disp,
                self.nd,
                self.stride,
                fill_cost(self.params.census.bits()),
                cost,
            );
        }
    }

    /// P2 along a path step between two left-image intensities.
    #[inline]
    fn p2(&self, a: f32, b: f32) -> i16 {
        let p = &self.params;
        if p.p2_gamma <= 0.0 {
            return p.p2;
        }
        let step = (a - b).abs() * 255.0;
        let adapted = f32::from(p.p2) / (1.0 + step / p.p2_gamma);
        ((adapted + 0.5) as i16).max(p.p1 + 1)
    }
}

/// Gives every disparity of a row that lands on a masked pixel of the matched image (`fill`: the
/// fill grown by the census radius, see [`super::fill::fill_mask`]; reversed, as the census
/// strings of [`hamming_cost_row`]) the cost `fill_cost`.
fn fill_costs(
    fill: &[bool],
    min_disp: i32,
    nd: usize,
    stride: usize,
    fill_cost: i16,
    cost: &mut [i16],
) {
    let w = fill.len();
    for (u, cell) in cost.chunks_exact_mut(stride).enumerate().take(w) {
        let base = u as i64 - i64::from(min_disp);
        let k_hi = base.min(nd as i64 - 1);
        let k_lo = (base - w as i64 + 1).max(0);
        if k_hi < k_lo {
            continue;
        }
        let (k_lo, k_hi) = (k_lo as usize, k_hi as usize);
        let j_lo = (w as i64 - 1 - base) as usize + k_lo;
        let run = &fill[j_lo..j_lo + (k_hi - k_lo) + 1];
        for (c, &f) in cell[k_lo..=k_hi].iter_mut().zip(run) {
            if f {
                *c = fill_cost;
            }
        }
    }
}

/// Left disparities (sub-pixel) and right disparities before consistency checks and filtering.
/// With [`RightMap::CostDiagonal`] both come from one aggregation over the left image, the right
/// ones (integer) read along the diagonal of the same aggregated costs; with
/// [`RightMap::SecondMatch`] the right ones come from a second match of the mirrored pair.
///
/// `fill` holds the fill masks of the left and right images ([`super::fill`]), if any: a
/// disparity landing on a fill pixel of the matched image costs [`fill_cost`].
pub fn sgm_disparities(
    left: &IntensityPlane,
    right: &IntensityPlane,
    min_disp: i32,
    nd: usize,
    params: SgmParams,
    uniqueness_percent: u32,
    fill: (Option<&[bool]>, Option<&[bool]>),
) -> Result<(Vec<f32>, Vec<f32>), StereoError> {
    let w = left.width();
    let reversed = |mask: Option<&[bool]>| {
        mask.map(|m| {
            let mut m = m.to_vec();
            for row in m.chunks_exact_mut(w) {
                row.reverse();
            }
            m
        })
    };
    let (disp_left, disp_right) = one_match(
        left,
        right,
        min_disp,
        nd,
        params,
        uniqueness_percent,
        reversed(fill.1),
    )?;
    if params.right_map == RightMap::CostDiagonal {
        return Ok((disp_left, disp_right));
    }
    let mut second = one_match(
        &right.mirrored(),
        &left.mirrored(),
        min_disp,
        nd,
        params,
        uniqueness_percent,
        // The mirrored left image's rows reversed are the left image's own.
        fill.0.map(<[bool]>::to_vec),
    )?
    .0;
    mirror_rows(left.width(), &mut second);
    Ok((disp_left, second))
}

/// One aggregation over the reference image `left`: its disparities and the right image's read
/// along the cost diagonal. `right_fill_reversed` is the right image's fill mask with each row
/// reversed.
fn one_match(
    left: &IntensityPlane,
    right: &IntensityPlane,
    min_disp: i32,
    nd: usize,
    params: SgmParams,
    uniqueness_percent: u32,
    right_fill_reversed: Option<Vec<bool>>,
) -> Result<(Vec<f32>, Vec<f32>), StereoError> {
    if !params.census.is_valid() {
        return Err(StereoError::BadParameter(format!(
            "census window {}x{} must be odd and have at most 64 neighbours",
            params.census.width, params.census.height
        )));
    }
    if params.p1 < 0 || params.p2 < params.p1 || params.p2 > MAX_PENALTY {
        return Err(StereoError::BadParameter(format!(
            "SGM penalties must satisfy 0 <= P1 <= P2 <= {MAX_PENALTY}, got P1 {} P2 {}",
            params.p1, params.p2
        )));
    }
    let (census_left, mut census_right) = rayon::join(
        || census_transform(left, params.census),
        || census_transform(right, params.census),
    );
    let (w, h) = (left.width(), left.height());
    reverse_rows(w, &mut census_right);
    let stride = nd.next_multiple_of(LANES);
    let ctx = PairContext {
        census_left: &census_left,
        census_right_reversed: &census_right,
        left,
        width: w,
        min_disp,
        nd,
        stride,
        params,
        outside_cost: params.census.bits() as i16,
        selection: RowSelection {
            min_disp,
            nd,
            stride,
            uniqueness_percent,
        },
        fill_reversed: right_fill_reversed.map(|m| {
            let rows = m.chunks_exact(w).map(|r| r.contains(&true)).collect();
            (m, rows)
        }),
    };
    let strips = strip_bounds(h, rayon::current_num_threads(), params.strip_overlap);
    let mut disp_left = vec![f32::NAN; w * h];
    let mut disp_right = vec![f32::NAN; w * h];
    match params.paths {
        SgmPaths::Five => {
            let mut outs: Vec<_> = split_rows(&mut disp_left, &strips, w)
                .into_iter()
                .zip(split_rows(&mut disp_right, &strips, w))
                .collect();
            outs.par_iter_mut().zip(&strips).for_each(|((l, r), rows)| {
                let warm = rows.start.saturating_sub(params.strip_overlap);
                strip_fastest(&ctx, Strip::Five, rows.clone(), warm, l, r, &mut []);
            });
        }
        SgmPaths::Eight => {
            let row_len = w * stride;
            let mut partial = vec![0i16; row_len * h];
            let mut parts = split_rows(&mut partial, &strips, row_len);
            parts.par_iter_mut().zip(&strips).for_each(|(part, rows)| {
                let warm = rows.start.saturating_sub(params.strip_overlap);
                strip_fastest(
                    &ctx,
                    Strip::EightDown,
                    rows.clone(),
                    warm,
                    &mut [],
                    &mut [],
                    part,
                );
            });
            let mut outs: Vec<_> = split_rows(&mut disp_left, &strips, w)
                .into_iter()
                .zip(split_rows(&mut disp_right, &strips, w))
                .zip(parts)
                .collect();
            outs.par_iter_mut()
                .zip(&strips)
                .for_each(|(((l, r), part), rows)| {
                    let warm = (rows.end + params.strip_overlap).min(h);
                    strip_fastest(&ctx, Strip::EightUp, rows.clone(), warm, l, r, part);
                });
        }
    }
    Ok((disp_left, disp_right))
}

/// Largest P2 accepted: path costs stay below [`BEYOND_RANGE`](super::paths::BEYOND_RANGE) and
/// sums of eight paths within `i16`.
pub const MAX_PENALTY: i16 = 2000;

/// Output rows of each strip, so that every worker does the same number of rows counting the
/// warm-up rows of the strips after the first.
fn strip_bounds(h: usize, workers: usize, overlap: usize) -> Vec<Range<usize>> {
    let n = workers.clamp(1, h);
    let overlap = if n > 1 { overlap.min(h / n) } else { 0 };
    let share = (h + (n - 1) * overlap).div_ceil(n);
    let mut bounds = Vec::with_capacity(n);
    let mut start = 0;
    for i in 0..n {
        let rows = if i == 0 { share } else { share - overlap };
        let end = (start + rows).min(h);
        if end > start {
            bounds.push(start..end);
        }
        start = end;
    }
    bounds
}

/// Cuts a row-major raster into the disjoint row ranges of the strips.
fn split_rows<'a, T>(
    data: &'a mut [T],
    strips: &[Range<usize>],
    row_len: usize,
) -> Vec<&'a mut [T]> {
    let mut rest = data;
    let mut parts = Vec::with_capacity(strips.len());
    for rows in strips {
        let (part, tail) = rest.split_at_mut(rows.len() * row_len);
        parts.push(part);
        rest = tail;
    }
    parts
}

/// What one strip computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Strip {
    /// Five paths in one downward sweep, selecting both disparity maps.
    Five,
    /// The downward sweep of the eight-path mode, storing its five-path sums.
    EightDown,
    /// The upward sweep of the eight-path mode (↙, ↓, ↘) onto the stored sums, then selection.
    EightUp,
}

/// Runs a strip compiled for AVX2 when the CPU has it (twice the SIMD width of the SSE2 baseline
/// that a portable build targets), else the baseline build of the same code.
///
/// This is the one `unsafe` of the matcher: calling a `#[target_feature]` function is unsafe
/// because it would be undefined on a CPU without the feature, and the runtime check just before
/// the call is exactly that precondition. No intrinsics are used; the compiler vectorises the same
/// safe loops for the wider registers.
#[allow(unsafe_code)]
fn strip_fastest(
    ctx: &PairContext<'_>,
    job: Strip,
    rows: Range<usize>,
    warm: usize,
    left: &mut [f32],
    right: &mut [f32],
    sums: &mut [i16],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
    {
        #[target_feature(enable = "avx2,popcnt")]
        fn avx2(
            ctx: &PairContext<'_>,
            job: Strip,
            rows: Range<usize>,
            warm: usize,
            left: &mut [f32],
            right: &mut [f32],
            sums: &mut [i16],
        ) {
            strip(ctx, job, rows, warm, left, right, sums);
        }
        // SAFETY: AVX2 and POPCNT support was detected at run time just above.
        unsafe { avx2(ctx, job, rows, warm, left, right, sums) };
        return;
    }
    strip(ctx, job, rows, warm, left, right, sums);
}

/// P2 of every pixel of a row against its neighbour in the row before along the vertical and the
/// two diagonal paths, and against its left neighbour along the row.
struct RowPenalties {
    along_row: Vec<i16>,
    vertical: Vec<i16>,
    diag_left: Vec<i16>,
    diag_right: Vec<i16>,
}

impl RowPenalties {
    fn new(w: usize) -> Self {
        Self {
            along_row: vec![0; w],
            vertical: vec![0; w],
            diag_left: vec![0; w],
            diag_right: vec![0; w],
        }
    }

    /// `row` is the current row, `before` the previous row along the sweep.
    #[inline(always)]
    fn compute(&mut self, ctx: &PairContext<'_>, row: &[f32], before: Option<&[f32]>) {
        let w = row.len();
        let pair = |out: &mut [i16], a: &[f32], b: &[f32]| {
            for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                *o = ctx.p2(x, y);
            }
        };
        pair(&mut self.along_row[1..], &row[1..], &row[..w - 1]);
        if let Some(b) = before {
            pair(&mut self.vertical, row, b);
            pair(&mut self.diag_left[1..], &row[1..], &b[..w - 1]);
            pair(&mut self.diag_right[..w - 1], &row[..w - 1], &b[1..]);
        }
    }

    #[inline(always)]
    fn forward(&self, p1: i16, u: usize) -> ForwardPenalties {
        ForwardPenalties {
            p1,
            p2: [
                self.along_row[u],
                self.vertical[u],
                self.diag_left[u],
                self.diag_right[u],
            ],
        }
    }
}

/// One strip: rows `warm..rows.end` downward (`Five`, `EightDown`) or `warm−1` down to
/// `rows.start` upward (`EightUp`). `left`/`right` receive the disparities of `rows`; `sums` holds
/// the eight-path mode's stored five-path sums of `rows`.
#[inline(always)]
fn strip(
    ctx: &PairContext<'_>,
    job: Strip,
    rows: Range<usize>,
    warm: usize,
    left: &mut [f32],
    right: &mut [f32],
    sums_store: &mut [i16],
) {
    let (w, stride) = (ctx.width, ctx.stride);
    let p1 = ctx.params.p1;
    let sel = &ctx.selection;
    let mut cost = vec![0i16; w * stride];
    let mut sums = vec![0i16; w * stride];
    let mut forward = ForwardPaths::new(w, stride);
    let mut backward = BackwardPath::new(stride);
    let mut candidates = RightCandidates::new(w, stride);
    let mut pen = RowPenalties::new(w);
    let order: Box<dyn Iterator<Item = usize>> = if job == Strip::EightUp {
        Box::new((rows.start..warm).rev())
    } else {
        Box::new(warm..rows.end)
    };
    let mut before: Option<usize> = None;
    for v in order {
        ctx.cost_row(v, &mut cost);
        pen.compute(ctx, ctx.left.row(v), before.map(|b| ctx.left.row(b)));
        before = Some(v);
        if job == Strip::EightUp {
            forward.row::<false>(&cost, |u| pen.forward(p1, u), &mut sums);
        } else {
            forward.row::<true>(&cost, |u| pen.forward(p1, u), &mut sums);
        }
        if !rows.contains(&v) {
            continue;
        }
        let r = v - rows.start;
        let row_sums = r * w * stride..(r + 1) * w * stride;
        // The eight-path downward sweep has no disparity output (empty slices).
        let outputs = (job != Strip::EightDown).then(|| {
            (
                &mut left[r * w..(r + 1) * w],
                &mut right[r * w..(r + 1) * w],
            )
        });
        match (job, outputs) {
            (Strip::EightUp, Some((out_l, out_r))) => {
                for (s, &p) in sums.iter_mut().zip(&sums_store[row_sums]) {
                    *s += p;
                }
                sel.select_row(&sums, &mut candidates, out_l, out_r);
            }
            (_, outputs) => {
                // ← into the sums, with the selection of both maps in the five-path mode; the
                // eight-path downward sweep stores the sums for the upward one instead.
                let (out_l, out_r) = outputs.unzip();
                backward_row(
                    sel,
                    &cost,
                    &pen.along_row,
                    p1,
                    &mut sums,
                    &mut backward,
                    &mut candidates,
                    out_l,
                );
                match out_r {
                    Some(out_r) => sel.right_row(&mut candidates, out_r),
                    None => sums_store[row_sums].copy_from_slice(&sums),
                }
            }
        }
    }
}

/// The right-to-left pass over one row: adds ← into `sums` and, with `left`, selects each left
/// pixel's disparity and offers every pixel's costs to the right-image candidates.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_row(
    sel: &RowSelection,
    cost: &[i16],
    along_row: &[i16],
    p1: i16,
    sums: &mut [i16],
    path: &mut BackwardPath,
    candidates: &mut RightCandidates,
    mut left: Option<&mut [f32]>,
) {
    let stride = sel.stride;
    let w = along_row.len();
    let mut prev_min = path.restart();
    for u in (0..w).rev() {
        // P2 of the step from u + 1 to u.
        let p2 = along_row.get(u + 1).copied().unwrap_or(0);
        let c = &cost[u * stride..(u + 1) * stride];
        let s = &mut sums[u * stride..(u + 1) * stride];
        match left.as_deref_mut() {
            None => {
                prev_min = path.pixel(c, prev_min, p1, p2, s, None, candidates).0;
            }
            Some(out) => {
                let range = sel.range(u, w, candidates.pad);
                let (m, best) = path.pixel(c, prev_min, p1, p2, s, range, candidates);
                prev_min = m;
                out[u] = match (range, best) {
                    (Some(range), Some(best)) => sel.finish(s, range, best),
                    _ => f32::NAN,
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_cover_every_row_once_with_equal_work() {
        for (h, n, o) in [
            (1024, 2, 48),
            (100, 3, 48),
            (5, 8, 48),
            (1, 2, 0),
            (7, 1, 48),
        ] {
            let b = strip_bounds(h, n, o);
            assert_eq!(b.first().map(|r| r.start), Some(0));
            assert_eq!(b.last().map(|r| r.end), Some(h));
            assert!(b.windows(2).all(|p| p[0].end == p[1].start));
            if (h, n) == (1024, 2) {
                // 536 rows, then 488 + 48 warm-up rows.
                assert_eq!(b, vec![0..536, 536..1024]);
            }
        }
    }
}
