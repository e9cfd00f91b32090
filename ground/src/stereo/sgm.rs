//! Semi-global matching (Hirschmüller, "Stereo processing by semiglobal matching and mutual
//! information", PAMI 2008) over a census cost.
//!
//! Costs are aggregated along 5 or 8 one-dimensional paths with the smoothness penalties P1 (a
//! disparity step of one) and P2 (a larger jump, lowered where the image has an edge along the
//! path, so that depth discontinuities may follow intensity edges).
//!
//! Layout and speed: nothing holds the whole W × H × D cost volume. The image is cut into
//! horizontal strips, one per worker, each started a few rows early so that its vertical and
//! diagonal paths have warmed up by its first row. A strip sweeps down row by row; for every pixel
//! the costs and path sums over the disparities sit contiguous in `i16`, so the recurrence over the
//! disparity axis is a straight loop the compiler turns into SIMD min/add (i16 because SSE2 has a
//! signed 16-bit min and no unsigned one). The five paths that come from above and from the sides
//! (←, →, ↖, ↑, ↗) are complete after a single downward sweep, as in OpenCV's `MODE_SGBM`; the
//! eight-path mode stores those sums and adds ↙, ↓, ↘ in an upward sweep.

use std::ops::Range;

use rayon::prelude::*;

use super::StereoError;
use super::census::{CensusWindow, census_transform, hamming_cost_row};
use super::plane::{IntensityPlane, mirror_rows};
use super::select::{RowSelection, select_row};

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
        }
    }
}

/// Sentinel beyond the disparity range in path buffers: large, yet far from overflowing `i16`
/// when P1 is added.
const BEYOND_RANGE: i16 = 8000;

/// Everything a strip needs to know about the pair.
struct PairContext<'a> {
    census_left: &'a [u64],
    census_right: &'a [u64],
    left: &'a IntensityPlane,
    width: usize,
    min_disp: i32,
    /// Disparities searched.
    nd: usize,
    /// Disparities stored per pixel: `nd` padded to a multiple of [`LANES`].
    stride: usize,
    params: SgmParams,
    outside_cost: i16,
}

impl PairContext<'_> {
    #[inline(always)]
    fn cost_row(&self, v: usize, cost: &mut [i16]) {
        let w = self.width;
        hamming_cost_row(
            &self.census_left[v * w..(v + 1) * w],
            &self.census_right[v * w..(v + 1) * w],
            self.min_disp,
            self.nd,
            self.stride,
            self.outside_cost,
            cost,
        );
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

/// Left and right disparities (both sub-pixel) before consistency checks and filtering. The right
/// ones come from a second, independent match of the mirrored pair, so that the left-right check
/// compares two genuinely different estimates.
pub fn sgm_disparities(
    left: &IntensityPlane,
    right: &IntensityPlane,
    min_disp: i32,
    nd: usize,
    params: SgmParams,
    uniqueness_percent: u32,
) -> Result<(Vec<f32>, Vec<f32>), StereoError> {
    if !params.census.is_valid() {
        return Err(StereoError::BadParameter(format!(
            "census window {}x{} must be odd and have at most 64 neighbours",
            params.census.width, params.census.height
        )));
    }
    let disp_left = reference_disparities(left, right, min_disp, nd, params, uniqueness_percent);
    let mut disp_right = reference_disparities(
        &right.mirrored(),
        &left.mirrored(),
        min_disp,
        nd,
        params,
        uniqueness_percent,
    );
    mirror_rows(left.width(), &mut disp_right);
    Ok((disp_left, disp_right))
}

/// Disparities of the reference (`left`) image against `right`.
fn reference_disparities(
    left: &IntensityPlane,
    right: &IntensityPlane,
    min_disp: i32,
    nd: usize,
    params: SgmParams,
    uniqueness_percent: u32,
) -> Vec<f32> {
    let census_left = census_transform(left, params.census);
    let census_right = census_transform(right, params.census);
    let ctx = PairContext {
        census_left: &census_left,
        census_right: &census_right,
        left,
        width: left.width(),
        min_disp,
        nd,
        stride: nd.next_multiple_of(LANES),
        params,
        outside_cost: params.census.bits() as i16,
    };
    let stride = ctx.stride;
    let (w, h) = (left.width(), left.height());
    let mut disp = vec![f32::NAN; w * h];
    let strips = rayon::current_num_threads().clamp(1, h);
    let strip_rows = h.div_ceil(strips);
    let sel = RowSelection {
        min_disp,
        nd,
        stride,
        uniqueness_percent,
    };
    let select = |sums: &[i16], v0: usize, v: usize, out: &mut [f32]| {
        select_row(sums, sel, &mut out[(v - v0) * w..(v - v0 + 1) * w]);
    };
    match params.paths {
        SgmPaths::Five => {
            disp.par_chunks_mut(strip_rows * w)
                .enumerate()
                .for_each(|(i, out)| {
                    let v0 = i * strip_rows;
                    let rows = v0..(v0 + strip_rows).min(h);
                    let warm = v0.saturating_sub(params.strip_overlap);
                    downward_sweep_fastest(&ctx, rows, warm, |v, sums| select(sums, v0, v, out));
                });
        }
        SgmPaths::Eight => {
            let row_len = w * stride;
            let mut partial = vec![0i16; row_len * h];
            partial
                .par_chunks_mut(strip_rows * row_len)
                .enumerate()
                .for_each(|(i, part)| {
                    let v0 = i * strip_rows;
                    let rows = v0..(v0 + strip_rows).min(h);
                    let warm = v0.saturating_sub(params.strip_overlap);
                    downward_sweep_fastest(&ctx, rows, warm, |v, sums| {
                        part[(v - v0) * row_len..(v - v0 + 1) * row_len].copy_from_slice(sums);
                    });
                });
            disp.par_chunks_mut(strip_rows * w)
                .zip(partial.par_chunks_mut(strip_rows * row_len))
                .enumerate()
                .for_each(|(i, (out, part))| {
                    let v0 = i * strip_rows;
                    let rows = v0..(v0 + strip_rows).min(h);
                    let warm = (rows.end + params.strip_overlap).min(h);
                    upward_sweep_fastest(&ctx, rows, warm, |v, sums| {
                        let full = &mut part[(v - v0) * row_len..(v - v0 + 1) * row_len];
                        for (f, &s) in full.iter_mut().zip(sums) {
                            *f += s;
                        }
                        select(full, v0, v, out);
                    });
                });
        }
    }
    disp
}

/// Path costs of one direction for a whole row: `prev` holds the previous row's, `cur` receives
/// this row's; each pixel has `nd + 2` entries with a sentinel at both ends.
struct PathRows {
    prev: Vec<i16>,
    cur: Vec<i16>,
    prev_min: Vec<i16>,
    cur_min: Vec<i16>,
}

impl PathRows {
    fn new(width: usize, stride: usize) -> Self {
        Self {
            prev: vec![BEYOND_RANGE; width * stride],
            cur: vec![BEYOND_RANGE; width * stride],
            prev_min: vec![0; width],
            cur_min: vec![0; width],
        }
    }

    fn advance(&mut self) {
        std::mem::swap(&mut self.prev, &mut self.cur);
        std::mem::swap(&mut self.prev_min, &mut self.cur_min);
    }

    /// Extends the path into pixel `u` of the current row from pixel `from` of the previous row,
    /// or starts it there when `from` is `None`.
    #[inline(always)]
    fn extend(
        &mut self,
        u: usize,
        from: Option<usize>,
        cost: &[i16],
        penalties: (i16, i16),
        sums: &mut [i16],
    ) {
        let stride = cost.len() + 2;
        let out = &mut self.cur[u * stride..(u + 1) * stride];
        self.cur_min[u] = match from {
            Some(f) => path_step(
                cost,
                &self.prev[f * stride..(f + 1) * stride],
                self.prev_min[f],
                penalties,
                out,
                sums,
            ),
            None => path_start(cost, out, sums),
        };
    }
}

/// Disparities are processed in blocks of this many `i16`: one AVX2 register, two SSE2 ones. The
/// disparity axis is padded to a multiple of it so that every loop below is a fixed-width block
/// the compiler vectorises.
pub const LANES: usize = 16;

/// The SGM recurrence for one pixel: `L(p, d) = C(p, d) + min(L(p−r, d), L(p−r, d±1) + P1,
/// min L(p−r) + P2) − min L(p−r)`, added into `sums`; returns min over d of L(p).
#[inline(always)]
fn path_step(
    cost: &[i16],
    prev: &[i16],
    prev_min: i16,
    (p1, p2): (i16, i16),
    out: &mut [i16],
    sums: &mut [i16],
) -> i16 {
    let n = cost.len();
    let jump = prev_min + p2;
    let mut mins = [i16::MAX; LANES];
    let blocks = out[1..n + 1]
        .chunks_exact_mut(LANES)
        .zip(sums.chunks_exact_mut(LANES))
        .zip(cost.chunks_exact(LANES))
        .zip(prev[..n].chunks_exact(LANES))
        .zip(prev[1..n + 1].chunks_exact(LANES))
        .zip(prev[2..n + 2].chunks_exact(LANES));
    for (((((o, s), c), below), same), above) in blocks {
        for i in 0..LANES {
            let best = same[i].min(below[i].min(above[i]) + p1).min(jump);
            let l = c[i] + best - prev_min;
            o[i] = l;
            s[i] += l;
            mins[i] = mins[i].min(l);
        }
    }
    block_min(&mins)
}

/// The first pixel of a path: its path cost is its matching cost.
#[inline(always)]
fn path_start(cost: &[i16], out: &mut [i16], sums: &mut [i16]) -> i16 {
    let n = cost.len();
    let mut mins = [i16::MAX; LANES];
    let blocks = out[1..n + 1]
        .chunks_exact_mut(LANES)
        .zip(sums.chunks_exact_mut(LANES))
        .zip(cost.chunks_exact(LANES));
    for ((o, s), c) in blocks {
        for i in 0..LANES {
            o[i] = c[i];
            s[i] += c[i];
            mins[i] = mins[i].min(c[i]);
        }
    }
    block_min(&mins)
}

/// Path costs of pixel `from` of the previous row, or the all-zero start of a path.
#[inline(always)]
fn predecessor<'a>(
    prev: &'a [i16],
    prev_min: &[i16],
    from: Option<usize>,
    zeros: &'a [i16],
) -> (&'a [i16], i16) {
    let stride = zeros.len();
    match from {
        Some(f) => (&prev[f * stride..(f + 1) * stride], prev_min[f]),
        None => (zeros, 0),
    }
}

/// Four paths at once for one pixel: the recurrence of [`path_step`] for each predecessor, with
/// the four path costs summed straight into `sums` (overwritten, not added), so the cost and the
/// sums of a disparity block are loaded and stored once for all four.
#[inline(always)]
fn fused_step(
    cost: &[i16],
    prev: [&[i16]; 4],
    prev_min: [i16; 4],
    p1: i16,
    p2: [i16; 4],
    out: [&mut [i16]; 4],
    sums: &mut [i16],
) -> [i16; 4] {
    let n = cost.len();
    let jump = [0, 1, 2, 3].map(|i| prev_min[i] + p2[i]);
    let mut mins = [[i16::MAX; LANES]; 4];
    let [o0, o1, o2, o3] = out;
    let mut outs = [o0, o1, o2, o3];
    let outs = &mut outs;
    for start in (0..n).step_by(LANES) {
        let c = &cost[start..start + LANES];
        let mut s = [0i16; LANES];
        for d in 0..4 {
            let p = &prev[d][start..start + LANES + 2];
            let o = &mut outs[d][start + 1..start + 1 + LANES];
            let m = &mut mins[d];
            for i in 0..LANES {
                let best = p[i + 1].min(p[i].min(p[i + 2]) + p1).min(jump[d]);
                let l = c[i] + best - prev_min[d];
                o[i] = l;
                s[i] += l;
                m[i] = m[i].min(l);
            }
        }
        sums[start..start + LANES].copy_from_slice(&s);
    }
    mins.map(|m| block_min(&m))
}

#[inline(always)]
fn block_min(mins: &[i16; LANES]) -> i16 {
    mins.iter().copied().fold(i16::MAX, i16::min)
}

/// A horizontal path through one row, left to right or right to left; `p2[u]` is the P2 between
/// pixels u − 1 and u.
#[inline(always)]
fn horizontal_path(
    ctx: &PairContext<'_>,
    p2: &[i16],
    cost: &[i16],
    sums: &mut [i16],
    order: impl Iterator<Item = usize>,
    bufs: &mut [Vec<i16>; 2],
) {
    let nd = ctx.stride;
    let mut prev_min = 0;
    let mut last: Option<usize> = None;
    for u in order {
        let c = &cost[u * nd..(u + 1) * nd];
        let s = &mut sums[u * nd..(u + 1) * nd];
        let [prev, cur] = bufs;
        prev_min = match last {
            Some(l) => path_step(c, prev, prev_min, (ctx.params.p1, p2[u.max(l)]), cur, s),
            None => path_start(c, cur, s),
        };
        bufs.swap(0, 1);
        last = Some(u);
    }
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
}

/// Runs `downward_sweep` compiled for AVX2 when the CPU has it (twice the SIMD width of the SSE2
/// baseline that a portable build targets), else the baseline build of the same code.
///
/// This is the one `unsafe` of the matcher: calling a `#[target_feature]` function is unsafe
/// because it would be undefined on a CPU without the feature, and the runtime check just before
/// the call is exactly that precondition. No intrinsics are used; the compiler vectorises the same
/// safe loops for the wider registers.
#[allow(unsafe_code)]
fn downward_sweep_fastest(
    ctx: &PairContext<'_>,
    rows: Range<usize>,
    warm: usize,
    emit: impl FnMut(usize, &[i16]),
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
    {
        #[target_feature(enable = "avx2,popcnt")]
        fn avx2(
            ctx: &PairContext<'_>,
            rows: Range<usize>,
            warm: usize,
            emit: impl FnMut(usize, &[i16]),
        ) {
            downward_sweep(ctx, rows, warm, emit);
        }
        // SAFETY: AVX2 and POPCNT support was detected at run time just above.
        unsafe { avx2(ctx, rows, warm, emit) };
        return;
    }
    downward_sweep(ctx, rows, warm, emit);
}

/// `upward_sweep` for AVX2 when available; see [`downward_sweep_fastest`] for the `unsafe`.
#[allow(unsafe_code)]
fn upward_sweep_fastest(
    ctx: &PairContext<'_>,
    rows: Range<usize>,
    warm: usize,
    emit: impl FnMut(usize, &[i16]),
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
    {
        #[target_feature(enable = "avx2,popcnt")]
        fn avx2(
            ctx: &PairContext<'_>,
            rows: Range<usize>,
            warm: usize,
            emit: impl FnMut(usize, &[i16]),
        ) {
            upward_sweep(ctx, rows, warm, emit);
        }
        // SAFETY: AVX2 and POPCNT support was detected at run time just above.
        unsafe { avx2(ctx, rows, warm, emit) };
        return;
    }
    upward_sweep(ctx, rows, warm, emit);
}

/// Downward sweep over rows `warm..rows.end`, aggregating ←, →, ↖, ↑, ↗ and handing the summed
/// path costs of each row in `rows` to `emit`.
#[inline(always)]
fn downward_sweep(
    ctx: &PairContext<'_>,
    rows: Range<usize>,
    warm: usize,
    mut emit: impl FnMut(usize, &[i16]),
) {
    let (w, nd) = (ctx.width, ctx.stride);
    let stride = nd + 2;
    let mut cost = vec![0i16; w * nd];
    let mut sums = vec![0i16; w * nd];
    let mut diag_left = PathRows::new(w, stride);
    let mut vertical = PathRows::new(w, stride);
    let mut diag_right = PathRows::new(w, stride);
    let mut horiz = [vec![BEYOND_RANGE; stride], vec![BEYOND_RANGE; stride]];
    // A path's first pixel is a step from an all-zero predecessor: L = C.
    let zeros = vec![0i16; stride];
    let mut p2 = RowPenalties::new(w);
    let p1 = ctx.params.p1;
    for v in warm..rows.end {
        ctx.cost_row(v, &mut cost);
        let row = ctx.left.row(v);
        let before = (v > warm).then(|| ctx.left.row(v - 1));
        p2.compute(ctx, row, before);
        // →, ↖, ↑, ↗ in one pass over the row (each cost and sum block is touched once), then ←.
        let (mut h_prev, mut h_cur) = (horiz[0].clone(), horiz[1].clone());
        let mut h_min = 0;
        for u in 0..w {
            let c = &cost[u * nd..(u + 1) * nd];
            let has_before = before.is_some();
            let (t, t_min) = predecessor(
                &vertical.prev,
                &vertical.prev_min,
                Some(u).filter(|_| has_before),
                &zeros,
            );
            let (tl, tl_min) = predecessor(
                &diag_left.prev,
                &diag_left.prev_min,
                u.checked_sub(1).filter(|_| has_before),
                &zeros,
            );
            let (tr, tr_min) = predecessor(
                &diag_right.prev,
                &diag_right.prev_min,
                (u + 1 < w && has_before).then_some(u + 1),
                &zeros,
            );
            let (h, h_min_prev) = if u == 0 {
                (&zeros[..], 0)
            } else {
                (&h_prev[..], h_min)
            };
            let mins = fused_step(
                c,
                [h, t, tl, tr],
                [h_min_prev, t_min, tl_min, tr_min],
                p1,
                [
                    p2.along_row[u],
                    p2.vertical[u],
                    p2.diag_left[u],
                    p2.diag_right[u],
                ],
                [
                    &mut h_cur[..],
                    &mut vertical.cur[u * stride..(u + 1) * stride],
                    &mut diag_left.cur[u * stride..(u + 1) * stride],
                    &mut diag_right.cur[u * stride..(u + 1) * stride],
                ],
                &mut sums[u * nd..(u + 1) * nd],
            );
            h_min = mins[0];
            vertical.cur_min[u] = mins[1];
            diag_left.cur_min[u] = mins[2];
            diag_right.cur_min[u] = mins[3];
            std::mem::swap(&mut h_prev, &mut h_cur);
        }
        horizontal_path(
            ctx,
            &p2.along_row,
            &cost,
            &mut sums,
            (0..w).rev(),
            &mut horiz,
        );
        diag_left.advance();
        vertical.advance();
        diag_right.advance();
        if v >= rows.start {
            emit(v, &sums);
        }
    }
}

/// Upward sweep over rows `warm−1` down to `rows.start`, aggregating ↙, ↓, ↘ and handing the
/// summed path costs of each row in `rows` to `emit`.
#[inline(always)]
fn upward_sweep(
    ctx: &PairContext<'_>,
    rows: Range<usize>,
    warm: usize,
    mut emit: impl FnMut(usize, &[i16]),
) {
    let (w, nd) = (ctx.width, ctx.stride);
    let stride = nd + 2;
    let mut cost = vec![0i16; w * nd];
    let mut sums = vec![0i16; w * nd];
    let mut diag_left = PathRows::new(w, stride);
    let mut vertical = PathRows::new(w, stride);
    let mut diag_right = PathRows::new(w, stride);
    let mut p2 = RowPenalties::new(w);
    let p1 = ctx.params.p1;
    for v in (rows.start..warm).rev() {
        ctx.cost_row(v, &mut cost);
        sums.fill(0);
        let row = ctx.left.row(v);
        let before = (v + 1 < warm).then(|| ctx.left.row(v + 1));
        p2.compute(ctx, row, before);
        for u in 0..w {
            let c = &cost[u * nd..(u + 1) * nd];
            let s = &mut sums[u * nd..(u + 1) * nd];
            if before.is_none() {
                vertical.extend(u, None, c, (p1, 0), s);
                diag_left.extend(u, None, c, (p1, 0), s);
                diag_right.extend(u, None, c, (p1, 0), s);
            } else {
                vertical.extend(u, Some(u), c, (p1, p2.vertical[u]), s);
                diag_left.extend(u, u.checked_sub(1), c, (p1, p2.diag_left[u]), s);
                let right = (u + 1 < w).then_some(u + 1);
                diag_right.extend(u, right, c, (p1, p2.diag_right[u]), s);
            }
        }
        diag_left.advance();
        vertical.advance();
        diag_right.advance();
        if v < rows.end {
            emit(v, &sums);
        }
    }
}
