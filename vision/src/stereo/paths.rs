//! The SGM path recurrence over one row: the four paths that reach a pixel from the row before and
//! from its left (→, ↖, ↑, ↗) in one left-to-right pass, and the path from its right (←) in one
//! right-to-left pass that also picks the disparity.
//!
//! Layout: every pixel keeps its path costs for all disparities contiguous, as
//! `[sentinel, d0 … d(stride−1), sentinel]`, so the recurrence `L(p, d) = C(p, d) + min(L(p−r, d),
//! L(p−r, d±1) + P1, min L(p−r) + P2) − min L(p−r)` runs over blocks of [`LANES`] disparities that
//! the compiler turns into SIMD min/add on `i16` (SSE2 has a signed 16-bit min and no unsigned
//! one).
//!
//! Each direction has a single row of storage, updated in place: a pixel's new costs overwrite the
//! predecessor they were computed from. For ↑ the predecessor sits in the same column; for the
//! diagonals the row is stored skewed, row `n` pixel `u` in slot `(u ∓ n) mod (w + 1)`, which puts
//! the up-left (or up-right) predecessor in the very slot of the pixel. This halves the memory of a
//! previous/current pair of rows, so a strip's working set stays near the per-core L2. Within a
//! pixel, block `b + 1` needs the old cost of the last disparity of block `b` (its d − 1
//! neighbour), so that one is loaded before block `b` is stored.

/// Disparities are processed in blocks of this many `i16`: one AVX2 register, two SSE2 ones. The
/// disparity axis is padded to a multiple of it.
pub const LANES: usize = 16;

/// Sentinel beyond the disparity range in path buffers: large, yet far from overflowing `i16`
/// when P1 is added.
pub const BEYOND_RANGE: i16 = 8000;

type Block = [i16; LANES];

#[inline(always)]
fn load(src: &[i16]) -> Block {
    let mut b = [0; LANES];
    b.copy_from_slice(&src[..LANES]);
    b
}

/// One block of one path at one pixel, in place in `buf` (the pixel's `[sentinel, costs…,
/// sentinel]`). `s0` is the position of the block's first disparity; `below` holds the old costs
/// of the disparities one lower and is replaced by those of the next block.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn step_block(
    buf: &mut [i16],
    s0: usize,
    below: &mut Block,
    cost: &Block,
    p1: i16,
    jump: i16,
    prev_min: i16,
    mins: &mut Block,
) -> Block {
    let same = load(&buf[s0..]);
    let above = load(&buf[s0 + 1..]);
    // Past the last block this reads the trailing padding of the pixel: harmless and branch-free.
    let next = load(&buf[s0 + LANES - 1..]);
    let mut l = [0; LANES];
    for i in 0..LANES {
        let step = below[i].min(above[i]) + p1;
        let best = same[i].min(step).min(jump) - prev_min;
        l[i] = cost[i] + best;
        mins[i] = mins[i].min(l[i]);
    }
    buf[s0..s0 + LANES].copy_from_slice(&l);
    *below = next;
    l
}

#[inline(always)]
fn block_min(b: &Block) -> i16 {
    b.iter().copied().fold(i16::MAX, i16::min)
}

/// Resets one pixel's path costs (`stride` of them after the leading sentinel) to the start of a
/// path (all zero, so that its first step gives `L = C`), keeping the sentinels.
#[inline(always)]
fn restart(buf: &mut [i16], stride: usize) {
    buf[1..=stride].fill(0);
}

/// Entries per pixel in a path row of `stride` disparities: a sentinel, the costs, a sentinel,
/// and padding so that the look-ahead load of the last block stays inside the pixel.
fn pixel_len(stride: usize) -> usize {
    stride + 2 + LANES
}

/// A fresh path row of `slots` pixels of `stride` disparities: zero costs between sentinels.
fn path_row(slots: usize, stride: usize) -> Vec<i16> {
    let pix = pixel_len(stride);
    let mut row = vec![BEYOND_RANGE; slots * pix];
    for p in row.chunks_exact_mut(pix) {
        p[1..=stride].fill(0);
    }
    row
}

/// Smoothness penalties of one pixel along the four forward paths (→, ↖, ↑, ↗).
#[derive(Debug, Clone, Copy)]
pub struct ForwardPenalties {
    /// P1, the same for every path.
    pub p1: i16,
    /// P2 of →, ↖, ↑, ↗.
    pub p2: [i16; 4],
}

/// Storage of the four forward paths of a sweep.
pub struct ForwardPaths {
    width: usize,
    stride: usize,
    pix: usize,
    slots: usize,
    horizontal: Vec<i16>,
    vertical: Vec<i16>,
    diag_left: Vec<i16>,
    diag_right: Vec<i16>,
    min_h: i16,
    min_vertical: Vec<i16>,
    min_diag_left: Vec<i16>,
    min_diag_right: Vec<i16>,
    /// Rows aggregated so far.
    rows: usize,
}

impl ForwardPaths {
    /// Paths for rows of `width` pixels with `stride` disparities each (a multiple of [`LANES`]).
    pub fn new(width: usize, stride: usize) -> Self {
        let pix = pixel_len(stride);
        let slots = width + 1;
        Self {
            width,
            stride,
            pix,
            slots,
            horizontal: path_row(1, stride),
            vertical: path_row(slots, stride),
            diag_left: path_row(slots, stride),
            diag_right: path_row(slots, stride),
            min_h: 0,
            min_vertical: vec![0; slots],
            min_diag_left: vec![0; slots],
            min_diag_right: vec![0; slots],
            rows: 0,
        }
    }

    /// Aggregates the next row of the sweep: `cost[u * stride + k]` is the matching cost, and
    /// `sums` receives the sum over the paths (overwritten). With `HORIZONTAL` false the → path is
    /// left out (for the second sweep of the eight-path mode, which already has it).
    #[inline(always)]
    pub fn row<const HORIZONTAL: bool>(
        &mut self,
        cost: &[i16],
        penalties: impl Fn(usize) -> ForwardPenalties,
        sums: &mut [i16],
    ) {
        let (w, stride, pix, slots) = (self.width, self.stride, self.pix, self.slots);
        let n = self.rows;
        let first_row = n == 0;
        // Slots of pixel 0 in the skewed diagonal rows.
        let mut sl = (slots - n % slots) % slots;
        let mut sr = n % slots;
        for u in 0..w {
            let c = &cost[u * stride..(u + 1) * stride];
            let s = &mut sums[u * stride..(u + 1) * stride];
            let h = &mut self.horizontal[..];
            let v = &mut self.vertical[u * pix..(u + 1) * pix];
            let dl = &mut self.diag_left[sl * pix..(sl + 1) * pix];
            let dr = &mut self.diag_right[sr * pix..(sr + 1) * pix];
            if u == 0 {
                restart(h, stride);
                self.min_h = 0;
            }
            if first_row {
                restart(v, stride);
                self.min_vertical[u] = 0;
            }
            if first_row || u == 0 {
                restart(dl, stride);
                self.min_diag_left[sl] = 0;
            }
            if first_row || u + 1 == w {
                restart(dr, stride);
                self.min_diag_right[sr] = 0;
            }
            let mins = forward_pixel::<HORIZONTAL>(
                c,
                [h, v, dl, dr],
                [
                    self.min_h,
                    self.min_vertical[u],
                    self.min_diag_left[sl],
                    self.min_diag_right[sr],
                ],
                penalties(u),
                s,
            );
            self.min_h = mins[0];
            self.min_vertical[u] = mins[1];
            self.min_diag_left[sl] = mins[2];
            self.min_diag_right[sr] = mins[3];
            sl = if sl + 1 == slots { 0 } else { sl + 1 };
            sr = if sr + 1 == slots { 0 } else { sr + 1 };
        }
        self.rows += 1;
    }
}

/// The four forward paths at one pixel: each buffer is updated in place from its predecessor's
/// costs, and `sums` is overwritten with their sum. Returns each path's least cost.
#[inline(always)]
fn forward_pixel<const HORIZONTAL: bool>(
    cost: &[i16],
    bufs: [&mut [i16]; 4],
    prev_min: [i16; 4],
    pen: ForwardPenalties,
    sums: &mut [i16],
) -> [i16; 4] {
    let [h, v, dl, dr] = bufs;
    let nb = cost.len() / LANES;
    let jump = [
        prev_min[0] + pen.p2[0],
        prev_min[1] + pen.p2[1],
        prev_min[2] + pen.p2[2],
        prev_min[3] + pen.p2[3],
    ];
    let p1 = pen.p1;
    let (mut bh, mut bv, mut bl, mut br) = (load(h), load(v), load(dl), load(dr));
    let [mut mh, mut mv, mut ml, mut mr] = [[i16::MAX; LANES]; 4];
    for b in 0..nb {
        let s0 = 1 + b * LANES;
        let c = load(&cost[b * LANES..]);
        let lv = step_block(v, s0, &mut bv, &c, p1, jump[1], prev_min[1], &mut mv);
        let ll = step_block(dl, s0, &mut bl, &c, p1, jump[2], prev_min[2], &mut ml);
        let lr = step_block(dr, s0, &mut br, &c, p1, jump[3], prev_min[3], &mut mr);
        let mut s = [0; LANES];
        for i in 0..LANES {
            s[i] = lv[i] + ll[i] + lr[i];
        }
        if HORIZONTAL {
            let lh = step_block(h, s0, &mut bh, &c, p1, jump[0], prev_min[0], &mut mh);
            for i in 0..LANES {
                s[i] += lh[i];
            }
        }
        sums[b * LANES..(b + 1) * LANES].copy_from_slice(&s);
    }
    [
        block_min(&mh),
        block_min(&mv),
        block_min(&ml),
        block_min(&mr),
    ]
}

/// Where a pixel's disparities land: the disparity indices that reach into the right image, and
/// the slot of index 0 in the row of right-image candidates.
#[derive(Debug, Clone, Copy)]
pub struct PixelRange {
    /// Least valid disparity index.
    pub k_lo: i16,
    /// Largest valid disparity index (inclusive).
    pub k_hi: i16,
    /// Slot of disparity index 0 in [`RightCandidates`].
    pub right_slot: usize,
}

/// For every right-image pixel, the least aggregated cost over the left pixels that match it and
/// the disparity index that gives it: the right disparities read from the left cost volume along
/// its diagonal `u − d = const` (as OpenCV's StereoSGBM does), with no second match.
pub struct RightCandidates {
    /// Least cost, [`i16::MAX`] where none yet; slot `pad + (w − 1 − x)` for right pixel x.
    pub cost: Vec<i16>,
    /// Disparity index of that cost.
    pub index: Vec<i16>,
    /// Slots of padding on each side, so that a whole block of a border pixel fits.
    pub pad: usize,
}

impl RightCandidates {
    /// Candidates for a row of `width` pixels with `stride` disparity slots per pixel.
    pub fn new(width: usize, stride: usize) -> Self {
        let n = width + 2 * stride;
        Self {
            cost: vec![i16::MAX; n],
            index: vec![0; n],
            pad: stride,
        }
    }
}

/// The best disparity of one pixel from the blocks of the right-to-left pass: least total cost
/// and its first index, `None` when no disparity is valid.
#[derive(Debug, Clone, Copy)]
pub struct PixelBest {
    /// Least total cost over the valid disparities.
    pub cost: i16,
    /// Its disparity index.
    pub index: usize,
}

/// Storage of the ← path.
pub struct BackwardPath {
    buf: Vec<i16>,
    stride: usize,
}

impl BackwardPath {
    /// A path over pixels of `stride` disparities.
    pub fn new(stride: usize) -> Self {
        Self {
            buf: path_row(1, stride),
            stride,
        }
    }

    /// Restarts the path (at the right end of a row).
    pub fn restart(&mut self) -> i16 {
        restart(&mut self.buf, self.stride);
        0
    }

    /// Aggregates ← into pixel `u` (the pixels of a row are visited right to left, after
    /// [`BackwardPath::restart`]), adding it into the pixel's `sums`, which become the totals.
    /// With a `range`, also finds the pixel's best valid disparity and offers every valid
    /// disparity to the right-image candidates.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn pixel(
        &mut self,
        cost: &[i16],
        prev_min: i16,
        p1: i16,
        p2: i16,
        sums: &mut [i16],
        range: Option<PixelRange>,
        right: &mut RightCandidates,
    ) -> (i16, Option<PixelBest>) {
        let buf = &mut self.buf[..];
        let nb = self.stride / LANES;
        let jump = prev_min + p2;
        let mut below = load(buf);
        let mut mins = [i16::MAX; LANES];
        let Some(range) = range else {
            for b in 0..nb {
                let c = load(&cost[b * LANES..]);
                let l = step_block(
                    buf,
                    1 + b * LANES,
                    &mut below,
                    &c,
                    p1,
                    jump,
                    prev_min,
                    &mut mins,
                );
                for (s, l) in sums[b * LANES..(b + 1) * LANES].iter_mut().zip(l) {
                    *s += l;
                }
            }
            return (block_min(&mins), None);
        };
        let mut best = [i16::MAX; LANES];
        let mut best_k = [0i16; LANES];
        let rc = &mut right.cost[range.right_slot..range.right_slot + self.stride];
        let rk = &mut right.index[range.right_slot..range.right_slot + self.stride];
        for b in 0..nb {
            let c = load(&cost[b * LANES..]);
            let l = step_block(
                buf,
                1 + b * LANES,
                &mut below,
                &c,
                p1,
                jump,
                prev_min,
                &mut mins,
            );
            let s = &mut sums[b * LANES..(b + 1) * LANES];
            let k0 = (b * LANES) as i16;
            let mut t = load(s);
            let mut rcb = load(&rc[b * LANES..]);
            let mut rkb = load(&rk[b * LANES..]);
            // Branch-free with bit masks (all ones where true) so that it vectorises.
            let span = (range.k_hi - range.k_lo) as u16;
            for i in 0..LANES {
                let total = t[i] + l[i];
                t[i] = total;
                let k = k0 + i as i16;
                let invalid = -i16::from((k.wrapping_sub(range.k_lo) as u16) > span);
                let masked = total | (invalid & i16::MAX);
                let better = -i16::from(masked < best[i]);
                best_k[i] = (k & better) | (best_k[i] & !better);
                best[i] = best[i].min(masked);
                let better = -i16::from(masked < rcb[i]);
                rkb[i] = (k & better) | (rkb[i] & !better);
                rcb[i] = rcb[i].min(masked);
            }
            s.copy_from_slice(&t);
            rc[b * LANES..(b + 1) * LANES].copy_from_slice(&rcb);
            rk[b * LANES..(b + 1) * LANES].copy_from_slice(&rkb);
        }
        let cost = block_min(&best);
        let mut index = i16::MAX;
        for i in 0..LANES {
            let at_min = -i16::from(best[i] == cost);
            index = index.min((best_k[i] & at_min) | (i16::MAX & !at_min));
        }
        let found = (cost < i16::MAX).then_some(PixelBest {
            cost,
            index: index as usize,
        });
        (block_min(&mins), found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook recurrence on one path, for reference.
    fn reference_path(costs: &[Vec<i16>], p1: i16, p2: i16) -> Vec<Vec<i16>> {
        let mut out: Vec<Vec<i16>> = Vec::new();
        for c in costs {
            let l = match out.last() {
                None => c.clone(),
                Some(prev) => {
                    let m = *prev.iter().min().unwrap();
                    (0..c.len())
                        .map(|d| {
                            let mut best = prev[d].min(m + p2);
                            if d > 0 {
                                best = best.min(prev[d - 1] + p1);
                            }
                            if d + 1 < c.len() {
                                best = best.min(prev[d + 1] + p1);
                            }
                            c[d] + best - m
                        })
                        .collect()
                }
            };
            out.push(l);
        }
        out
    }

    fn costs(w: usize, h: usize, nd: usize) -> Vec<Vec<Vec<i16>>> {
        (0..h)
            .map(|v| {
                (0..w)
                    .map(|u| {
                        (0..nd)
                            .map(|d| ((u * 7 + v * 13 + d * d * 3 + u * d) % 25) as i16)
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn forward_paths_equal_the_textbook_recurrence() {
        // Sum of →, ↖, ↑, ↗ computed with the in-place skewed rows must equal each path computed
        // on its own by the plain recurrence.
        let (w, h, nd) = (9, 6, 32);
        let (p1, p2) = (3, 20);
        let c = costs(w, h, nd);
        let mut paths = ForwardPaths::new(w, nd);
        let mut got = Vec::new();
        for row in &c {
            let flat: Vec<i16> = row.iter().flatten().copied().collect();
            let mut sums = vec![0; w * nd];
            paths.row::<true>(&flat, |_| ForwardPenalties { p1, p2: [p2; 4] }, &mut sums);
            got.push(sums);
        }
        // Each path is a sequence of pixels; accumulate the reference along every path.
        let mut want = vec![vec![0i16; w * nd]; h];
        let mut add_path = |pixels: Vec<(usize, usize)>| {
            let seq: Vec<Vec<i16>> = pixels.iter().map(|&(u, v)| c[v][u].clone()).collect();
            for ((u, v), l) in pixels.into_iter().zip(reference_path(&seq, p1, p2)) {
                for d in 0..nd {
                    want[v][u * nd + d] += l[d];
                }
            }
        };
        for v in 0..h {
            add_path((0..w).map(|u| (u, v)).collect());
        }
        for u in 0..w {
            add_path((0..h).map(|v| (u, v)).collect());
        }
        // ↖ paths start on the top row or the left column; ↗ on the top row or the right column.
        for start in 0..(w + h - 1) {
            let (u0, v0) = if start < w {
                (start, 0)
            } else {
                (0, start - w + 1)
            };
            let n = (w - u0).min(h - v0);
            add_path((0..n).map(|i| (u0 + i, v0 + i)).collect());
            let (u0, v0) = if start < w {
                (start, 0)
            } else {
                (w - 1, start - w + 1)
            };
            let n = (u0 + 1).min(h - v0);
            add_path((0..n).map(|i| (u0 - i, v0 + i)).collect());
        }
        assert_eq!(got, want);
    }
}
