//! The LOCO-I context model shared by the encoder and the decoder (ITU-T T.87, JPEG-LS, lossless
//! case NEAR = 0, annex A): the gradient contexts, the median edge detector (MED) predictor with
//! per-context bias correction, the adaptive Golomb–Rice parameter, and the run mode with its two
//! run-interruption contexts.
//!
//! Encoder and decoder hold one `ContextModel` each and call exactly the same updates in the same
//! order, so their states never diverge; the decoder also replays the encoder's bookkeeping over a
//! row stored raw (see `encoder::code_row`).

use super::MAX_BITS;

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

/// Parameters fixed by the bit depth (T.87 A.2 and C.2.4.1.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CodingParams {
    /// Largest sample value, 2^bits − 1.
    pub maxval: i32,
    /// Number of sample values, 2^bits.
    pub range: i32,
    /// Bits per sample value (qbpp).
    pub qbpp: u32,
    /// Longest code word in bits (LIMIT = 2 · (bpp + max(8, bpp))).
    pub limit: u32,
    t1: i32,
    t2: i32,
    t3: i32,
}

impl CodingParams {
    /// Parameters for `bits`-bit samples; `bits` must already be validated to 2..=16.
    pub(crate) const fn new(bits: u8) -> Self {
        let bits = bits as u32;
        let maxval = (1i32 << bits) - 1;
        let limit = 2 * (bits + if bits > 8 { bits } else { 8 });
        // Default thresholds of T.87 C.2.4.1.1.1 with NEAR = 0.
        let (t1, t2, t3) = if maxval >= 128 {
            let factor = ((if maxval < 4095 { maxval } else { 4095 }) + 128) >> 8;
            let t1 = clamp(factor + 2, 1, maxval);
            let t2 = clamp(factor * 4 + 3, t1, maxval);
            let t3 = clamp(factor * 17 + 4, t2, maxval);
            (t1, t2, t3)
        } else {
            let factor = 256 / (maxval + 1);
            let t1 = clamp(max(2, 3 / factor), 1, maxval);
            let t2 = clamp(max(3, 7 / factor), t1, maxval);
            let t3 = clamp(max(4, 21 / factor), t2, maxval);
            (t1, t2, t3)
        };
        Self {
            maxval,
            range: maxval + 1,
            qbpp: bits,
            limit,
            t1,
            t2,
            t3,
        }
    }

    /// Quantises one local gradient into −4..=4 (T.87 A.3.3).
    #[inline(always)]
    fn quantize(&self, d: i32) -> i32 {
        if d <= -self.t3 {
            -4
        } else if d <= -self.t2 {
            -3
        } else if d <= -self.t1 {
            -2
        } else if d < 0 {
            -1
        } else if d == 0 {
            0
        } else if d < self.t1 {
            1
        } else if d < self.t2 {
            2
        } else if d < self.t3 {
            3
        } else {
            4
        }
    }

    /// Brings a prediction error into [−range/2, range/2) (T.87 A.4.5, modulo reduction).
    #[inline(always)]
    pub(crate) fn reduce(&self, errval: i32) -> i32 {
        // range is a power of two, so this is (errval + range/2) mod range − range/2.
        let half = self.range >> 1;
        ((errval + half) & (self.range - 1)) - half
    }

    /// A prediction plus an error, modulo the range: the decoder's reconstruction.
    #[inline(always)]
    pub(crate) fn wrap(&self, value: i32) -> i32 {
        value & self.maxval
    }
}

const fn clamp(v: i32, lo: i32, hi: i32) -> i32 {
    if v < lo {
        lo
    } else if v > hi {
        hi
    } else {
        v
    }
}

const fn max(a: i32, b: i32) -> i32 {
    if a > b { a } else { b }
}

/// Where a regular-mode sample falls: its context index (1..=364) and whether the gradients
/// were negated to fold the context (then the error is coded with the opposite sign).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Context {
    pub index: usize,
    pub negative: bool,
}

impl Context {
    /// `v`, negated in a negative context.
    #[inline(always)]
    pub(crate) fn apply_sign(self, v: i32) -> i32 {
        let mask = -i32::from(self.negative);
        (v ^ mask) - mask
    }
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

    /// MED prediction corrected by the bias and clamped to the sample range (T.87 A.4.1, A.4.2).
    #[inline(always)]
    pub(crate) fn predict(&self, ctx: Context, ra: i32, rb: i32, rc: i32, maxval: i32) -> i32 {
        // MED is the median of a, b and a + b − c (T.87 A.4.1), written without branches.
        let planar = ra + rb - rc;
        let med = ra.min(rb).max(ra.max(rb).min(planar));
        (med + ctx.apply_sign(i32::from(self.c))).clamp(0, maxval)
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

/// Gradients at or beyond this magnitude all quantise to ±4 at every bit depth (the largest
/// default T3, 276, is for 12 bits and above), so the quantiser table stops here.
const QUANT_REACH: i32 = 512;
const QUANT_TABLE_LEN: usize = 2 * QUANT_REACH as usize;
/// Samples up to this value have gradients within the table without clamping (9 bits).
pub(crate) const NARROW_MAXVAL: i32 = QUANT_REACH - 1;

/// The adaptive state of one image: per-context error statistics and the run index.
#[derive(Debug, Clone)]
pub(crate) struct ContextModel {
    pub params: CodingParams,
    /// Quantised gradient for d + QUANT_REACH, d clamped to −QUANT_REACH..QUANT_REACH.
    quant: [i8; QUANT_TABLE_LEN],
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
        let mut quant = [0i8; QUANT_TABLE_LEN];
        for (i, q) in quant.iter_mut().enumerate() {
            *q = params.quantize(i as i32 - QUANT_REACH) as i8;
        }
        Self {
            params,
            quant,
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

    /// Table quantiser. `WIDE` is false when the samples are at most [`NARROW_MAXVAL`]: their
    /// gradients are already inside the table and the clamp is skipped (the mask then only
    /// proves the index in bounds).
    #[inline(always)]
    fn quantize<const WIDE: bool>(&self, d: i32) -> i32 {
        let d = if WIDE {
            d.clamp(-QUANT_REACH, QUANT_REACH - 1)
        } else {
            d
        };
        let i = ((d + QUANT_REACH) as usize) & (QUANT_TABLE_LEN - 1);
        i32::from(self.quant[i])
    }

    /// The context of a sample from its neighbours (a left, b above, c above-left, d
    /// above-right); `None` means all gradients are zero and the coder enters run mode.
    /// `WIDE` must be true when `params.maxval` exceeds [`NARROW_MAXVAL`].
    #[inline(always)]
    pub(crate) fn context<const WIDE: bool>(
        &self,
        ra: i32,
        rb: i32,
        rc: i32,
        rd: i32,
    ) -> Option<Context> {
        let q = 81 * self.quantize::<WIDE>(rd - rb)
            + 9 * self.quantize::<WIDE>(rb - rc)
            + self.quantize::<WIDE>(rc - ra);
        if q == 0 {
            None
        } else {
            // |q| ≤ 364; the min only lets the compiler drop the bounds check.
            let index = (q.unsigned_abs() as usize).min(REGULAR_CONTEXTS - 1);
            Some(Context {
                index,
                negative: q < 0,
            })
        }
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
    fn quantiser_table_matches_the_threshold_comparisons() {
        for bits in 2..=16 {
            let model = ContextModel::new(bits);
            for d in -70000..70000 {
                let expected = model.params.quantize(d);
                assert_eq!(model.quantize::<true>(d), expected, "bits {bits} d {d}");
                if d.abs() <= NARROW_MAXVAL {
                    assert_eq!(model.quantize::<false>(d), expected, "bits {bits} d {d}");
                }
            }
        }
    }

    #[test]
    fn default_thresholds_match_t87_for_8_and_12_bits() {
        let p8 = CodingParams::new(8);
        assert_eq!((p8.t1, p8.t2, p8.t3), (3, 7, 21));
        assert_eq!(p8.limit, 32);
        let p12 = CodingParams::new(12);
        assert_eq!((p12.t1, p12.t2, p12.t3), (18, 67, 276));
        assert_eq!(p12.limit, 48);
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
