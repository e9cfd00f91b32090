//! The LOCO-I context model shared by the encoder and the decoder (ITU-T T.87, JPEG-LS, lossless
//! case NEAR = 0, annex A): the gradient contexts, the median edge detector (MED) predictor with
//! per-context bias correction, the adaptive Golomb–Rice parameter, and the run mode with its two
//! run-interruption contexts.
//!
//! Encoder and decoder hold one `ContextModel` each and call exactly the same updates in the same
//! order, so their states never diverge; the decoder also replays the encoder's bookkeeping over a
//! row stored raw (see `encoder::code_row`).

use super::context::{CodingParams, Context, NARROW_MAXVAL, Quantizer, max};
use super::{CodecError, ImageHeader, MAX_BITS, Sample, line_buffer_len};

/// Regular contexts: the 9 × 9 × 9 quantised gradient triples folded by sign, 364 of them, plus
/// index 0 which stands for "all gradients zero" (run mode) and is never used as a regular
/// context.
pub(crate) const REGULAR_CONTEXTS: usize = 365;
/// Run-interruption contexts (T.87 A.7.2): `RItype` 0 (|Ra − Rb| > 0) and 1 (Ra = Rb).
const RUN_CONTEXTS: usize = 2;
/// Counts are halved when they reach this many samples (T.87 default RESET).
const RESET: u32 = 64;
/// Bounds of the bias correction value C (T.87 A.6.2).
const MIN_C: i32 = -128;
const MAX_C: i32 = 127;
/// Upper bound on the Golomb parameter. `A` stays below 2 · RESET · 2^(MAX_BITS − 1) = 2^22 for
/// 16-bit samples, so k never needs to pass 23; the bound keeps the loop provably finite.
pub(crate) const MAX_GOLOMB_K: u32 = MAX_BITS as u32 + 8;
/// Run-length code orders J (T.87 table A.12): a block at run index i holds 2^J[i] samples.
pub(crate) const RUN_ORDER: [u32; 32] = [
    0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 9, 10, 11, 12, 13,
    14, 15,
];
/// Largest run index (last entry of `RUN_ORDER`).
const MAX_RUN_INDEX: usize = RUN_ORDER.len() - 1;

/// The median edge detector (T.87 A.4.1): the median of a, b and a + b − c, without branches.
#[inline(always)]
pub(crate) fn med(ra: i32, rb: i32, rc: i32) -> i32 {
    let planar = ra + rb - rc;
    ra.min(rb).max(ra.max(rb).min(planar))
}

/// Statistics of one regular context (T.87 A.2.1), kept together for locality.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RegularStats {
    /// Sum of |error| (A).
    a: u32,
    /// Sum of errors, kept in (−N, 0] (B).
    b: i32,
    /// Bias correction added to the prediction (C).
    c: i16,
    /// Samples seen (N).
    n: u16,
}

impl RegularStats {
    /// Golomb–Rice parameter k (T.87 A.5.1).
    #[inline(always)]
    pub(crate) fn golomb_k(&self) -> u32 {
        golomb_k(u32::from(self.n), self.a)
    }

    /// The [`med`] prediction corrected by the bias and clamped to the sample range (T.87
    /// A.4.2).
    #[inline(always)]
    pub(crate) fn predict(&self, ctx: Context, med: i32, maxval: i32) -> i32 {
        // max and min rather than clamp, which also checks its bounds.
        (med + ctx.apply_sign(i32::from(self.c))).max(0).min(maxval)
    }

    /// Whether the inverted error mapping of T.87 A.5.2 applies (k = 0 and a negative bias),
    /// which puts the more likely sign first.
    #[inline(always)]
    fn inverted_mapping(&self, k: u32) -> bool {
        k == 0 && 2 * self.b <= -i32::from(self.n)
    }

    /// Maps a reduced error to a non-negative code value (T.87 A.5.2).
    #[inline(always)]
    pub(crate) fn map_error(&self, k: u32, errval: i32) -> u32 {
        // −e − 1 is !e.
        map(errval ^ -i32::from(self.inverted_mapping(k)))
    }

    /// Inverse of [`Self::map_error`]; `mapped` must be below `range`.
    #[inline(always)]
    pub(crate) fn unmap_error(&self, k: u32, mapped: u32) -> i32 {
        unmap(mapped) ^ -i32::from(self.inverted_mapping(k))
    }

    /// Takes in a coded error: statistics and bias correction (T.87 A.6).
    #[inline(always)]
    pub(crate) fn update(&mut self, errval: i32) {
        let (mut a, mut b, mut c, mut n) = (self.a, self.b, i32::from(self.c), u32::from(self.n));
        b += errval;
        a += errval.unsigned_abs();
        if n == RESET {
            a >>= 1;
            b >>= 1; // arithmetic shift: the floor division T.87 asks for
            n >>= 1;
        }
        n += 1;
        // Bias correction, written as selects: the branches are unpredictable.
        let ni = n as i32;
        let low = b <= -ni;
        let high = b > 0;
        c += i32::from(high && c < MAX_C) - i32::from(low && c > MIN_C);
        b = if low {
            (b + ni).max(-ni + 1)
        } else if high {
            (b - ni).min(0)
        } else {
            b
        };
        // The bounds above keep every value in its field's range: n ≤ RESET, |c| ≤ 128.
        *self = Self {
            a,
            b,
            c: c as i16,
            n: n as u16,
        };
    }
}

/// The adaptive state of one image: per-context error statistics and the run index.
#[derive(Debug, Clone)]
pub(crate) struct ContextModel {
    pub params: CodingParams,
    pub quantizer: Quantizer,
    regular: [RegularStats; REGULAR_CONTEXTS],
    run_a: [u32; RUN_CONTEXTS],
    run_n: [u16; RUN_CONTEXTS],
    /// Negative errors seen per run-interruption context (Nn).
    run_nn: [u16; RUN_CONTEXTS],
    run_index: usize,
}

impl ContextModel {
    /// The initial state of T.87 A.2.1.
    pub(crate) fn new(bits: u8) -> Self {
        let params = CodingParams::new(bits);
        let a_init = max(2, (params.range + 32) >> 6) as u32;
        Self {
            params,
            quantizer: Quantizer::new(&params),
            regular: [RegularStats {
                a: a_init,
                b: 0,
                c: 0,
                n: 1,
            }; REGULAR_CONTEXTS],
            run_a: [a_init; RUN_CONTEXTS],
            run_n: [1; RUN_CONTEXTS],
            run_nn: [0; RUN_CONTEXTS],
            run_index: 0,
        }
    }

    /// Whether the samples can exceed [`NARROW_MAXVAL`], the `WIDE` of [`Quantizer`].
    pub(crate) fn wide(&self) -> bool {
        self.params.maxval > NARROW_MAXVAL
    }

    /// The statistics of a regular context.
    #[inline(always)]
    pub(crate) fn stats(&mut self, ctx: Context) -> &mut RegularStats {
        &mut self.regular[ctx.index.min(REGULAR_CONTEXTS - 1)]
    }

    /// Samples in the next full run-length block (2^J[run index]).
    #[inline(always)]
    pub(crate) fn run_block(&self) -> usize {
        1 << self.run_order()
    }

    /// Bits of the remainder of an interrupted run (J[run index]).
    #[inline(always)]
    pub(crate) fn run_order(&self) -> u32 {
        RUN_ORDER.get(self.run_index).copied().unwrap_or(0)
    }

    /// After a full run-length block: longer blocks next time.
    #[inline(always)]
    pub(crate) fn grow_run(&mut self) {
        if self.run_index < MAX_RUN_INDEX {
            self.run_index += 1;
        }
    }

    /// After a run interruption: shorter blocks next time.
    #[inline(always)]
    pub(crate) fn shrink_run(&mut self) {
        self.run_index = self.run_index.saturating_sub(1);
    }

    /// Code length limit of the run-interruption sample (T.87 A.7.2.1: LIMIT − J − 1).
    #[inline(always)]
    pub(crate) fn interruption_limit(&self) -> u32 {
        self.params.limit - self.run_order() - 1
    }

    /// Golomb parameter of a run-interruption context (T.87 A.7.2.1).
    #[inline(always)]
    pub(crate) fn interruption_k(&self, ri_type: usize) -> u32 {
        let a = self.run_a.get(ri_type).copied().unwrap_or(0);
        let n = self.run_n.get(ri_type).copied().unwrap_or(1);
        let temp = if ri_type == 0 {
            a
        } else {
            a + u32::from(n >> 1)
        };
        golomb_k(u32::from(n), temp)
    }

    /// Whether the interruption error mapping swaps signs (`map` is 1 for a positive error).
    #[inline(always)]
    fn interruption_positive_map(&self, ri_type: usize, k: u32) -> bool {
        let n = self.run_n.get(ri_type).copied().unwrap_or(1);
        let nn = self.run_nn.get(ri_type).copied().unwrap_or(0);
        k == 0 && 2 * u32::from(nn) < u32::from(n)
    }

    /// Maps a run-interruption error to its code value EMErrval (T.87 A.7.2.1).
    #[inline(always)]
    pub(crate) fn map_interruption(&self, ri_type: usize, k: u32, errval: i32) -> u32 {
        let positive_map = self.interruption_positive_map(ri_type, k);
        let flag = if errval > 0 {
            positive_map
        } else {
            errval < 0 && !positive_map
        };
        2 * errval.unsigned_abs() - ri_type as u32 - u32::from(flag)
    }

    /// Inverse of [`Self::map_interruption`]; `mapped` must be at most `range`.
    #[inline(always)]
    pub(crate) fn unmap_interruption(&self, ri_type: usize, k: u32, mapped: u32) -> i32 {
        let t = mapped + ri_type as u32;
        let flag = t & 1 == 1;
        let magnitude = ((t + 1) >> 1) as i32;
        if flag == self.interruption_positive_map(ri_type, k) {
            magnitude
        } else {
            -magnitude
        }
    }

    /// Updates a run-interruption context (T.87 A.7.2.2).
    #[inline(always)]
    pub(crate) fn update_interruption(&mut self, ri_type: usize, errval: i32, mapped: u32) {
        let (Some(a), Some(n), Some(nn)) = (
            self.run_a.get(ri_type),
            self.run_n.get(ri_type),
            self.run_nn.get(ri_type),
        ) else {
            return;
        };
        let (mut a, mut n, mut nn) = (*a, u32::from(*n), u32::from(*nn));
        if errval < 0 {
            nn += 1;
        }
        a += (mapped + 1 - ri_type as u32) >> 1;
        if n == RESET {
            a >>= 1;
            n >>= 1;
            nn >>= 1;
        }
        n += 1;
        self.run_a[ri_type] = a;
        self.run_n[ri_type] = n as u16;
        self.run_nn[ri_type] = nn as u16;
    }
}

/// What an encoder and a decoder of one image both keep: the shape, the context model, the
/// previous row and how far they got. [`super::Encoder`] and [`super::Decoder`] wrap it and add
/// the direction, so their set-up and bookkeeping are the same code.
#[derive(Debug)]
pub(crate) struct CodingState<L> {
    pub header: ImageHeader,
    pub model: ContextModel,
    line: L,
    pub rows_done: usize,
    /// Set when a row failed half-way; the model then no longer matches the other side's.
    failed: bool,
}

impl<L: AsMut<[u16]>> CodingState<L> {
    /// The state before the first row of an image of shape `header`, keeping the previous row
    /// in `line`.
    ///
    /// # Errors
    /// [`CodecError::LineBufferTooShort`] when `line` holds fewer than
    /// [`line_buffer_len`]`(width)` samples.
    pub(crate) fn new(header: ImageHeader, mut line: L) -> Result<Self, CodecError> {
        let needed = line_buffer_len(header.width());
        let buffer = line.as_mut();
        let Some(used) = buffer.get_mut(..needed) else {
            return Err(CodecError::LineBufferTooShort {
                needed,
                actual: buffer.len(),
            });
        };
        // The row above the first one is all zeros (T.87 A.2.1).
        used.fill(0);
        Ok(Self {
            header,
            model: ContextModel::new(header.bits()),
            line,
            rows_done: 0,
            failed: false,
        })
    }

    /// Whether every row has been coded.
    pub(crate) fn is_complete(&self) -> bool {
        self.rows_done == self.header.height()
    }

    /// Checks that a row of `row_len` samples can be coded next; `spent` is the error of a
    /// coder that failed earlier.
    ///
    /// # Errors
    /// `spent`, [`CodecError::ImageComplete`] or [`CodecError::RowLength`].
    pub(crate) fn check_next_row(
        &self,
        row_len: usize,
        spent: CodecError,
    ) -> Result<(), CodecError> {
        if self.failed {
            return Err(spent);
        }
        if self.is_complete() {
            return Err(CodecError::ImageComplete);
        }
        let width = self.header.width();
        if row_len != width {
            return Err(CodecError::RowLength {
                expected: width,
                actual: row_len,
            });
        }
        Ok(())
    }

    /// The model and the previous row (`line_buffer_len(width)` samples, laid out as
    /// [`shift_line`] says) for coding the next row.
    ///
    /// # Errors
    /// `spent`, and the state is spent, if the line buffer shrank since [`Self::new`] (only
    /// an `AsMut` that changes its answer can do that).
    pub(crate) fn parts(
        &mut self,
        spent: CodecError,
    ) -> Result<(&mut ContextModel, &mut [u16]), CodecError> {
        let line_len = line_buffer_len(self.header.width());
        match self.line.as_mut().get_mut(..line_len) {
            Some(line) => Ok((&mut self.model, line)),
            None => {
                self.failed = true;
                Err(spent)
            }
        }
    }

    /// Ends a row that was coded in full: it becomes the previous row.
    pub(crate) fn row_done<S: Sample>(&mut self, row: &[S]) {
        let line_len = line_buffer_len(self.header.width());
        if let Some(line) = self.line.as_mut().get_mut(..line_len) {
            shift_line(line, row);
        }
        self.rows_done += 1;
    }

    /// Ends a row that failed half-way: the state is spent.
    pub(crate) fn row_failed(&mut self) {
        self.failed = true;
    }
}

/// Makes `row` the previous row: `line[1..=w]` holds it, `line[0]` the previous row's first
/// sample (the Rc of the next row's first sample, T.87 A.2.1) and `line[w + 1]` a copy of its
/// last sample (the Rd of the next row's last sample).
fn shift_line<S: Sample>(line: &mut [u16], row: &[S]) {
    let w = row.len();
    if line.len() < w + 2 || w == 0 {
        return;
    }
    line[0] = line[1];
    for (slot, s) in line[1..=w].iter_mut().zip(row) {
        *slot = s.to_u16();
    }
    line[w + 1] = line[w];
}

/// Smallest k with n · 2^k ≥ a, at most [`MAX_GOLOMB_K`]; n ≥ 1.
#[inline(always)]
fn golomb_k(n: u32, a: u32) -> u32 {
    if a <= n {
        return 0;
    }
    // Line the top bits up, then one more if that still falls short.
    let k = n.leading_zeros() - a.leading_zeros();
    let k = k + u32::from((n << k) < a);
    k.min(MAX_GOLOMB_K)
}

/// Interleaves signs: 0, −1, 1, −2, 2, … → 0, 1, 2, 3, 4, …
#[inline(always)]
fn map(errval: i32) -> u32 {
    ((errval << 1) ^ (errval >> 31)) as u32
}

#[inline(always)]
fn unmap(mapped: u32) -> i32 {
    ((mapped >> 1) as i32) ^ -((mapped & 1) as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golomb_k_is_the_smallest_k_with_n_shifted_at_least_a() {
        for n in 1..=64u32 {
            for a in 0..5000u32 {
                let k = golomb_k(n, a);
                assert!(n << k >= a, "n {n} a {a} k {k}");
                assert!(k == 0 || n << (k - 1) < a, "n {n} a {a} k {k}");
            }
        }
    }

    #[test]
    fn error_mappings_invert_over_the_whole_range() {
        let mut model = ContextModel::new(4);
        let ctx = Context {
            index: 1,
            negative: false,
        };
        for errval in -8..8 {
            for k in 0..3 {
                let stats = *model.stats(ctx);
                let m = stats.map_error(k, errval);
                assert!(m < 16);
                assert_eq!(stats.unmap_error(k, m), errval);
                for ri_type in 0..2 {
                    if ri_type == 1 && errval == 0 {
                        continue; // an interruption with Ra = Rb never has a zero error
                    }
                    let m = model.map_interruption(ri_type, k, errval);
                    assert!(m <= 16);
                    assert_eq!(model.unmap_interruption(ri_type, k, m), errval);
                }
            }
        }
    }
}
