//! Where a sample falls in the LOCO-I model (ITU-T T.87, JPEG-LS, lossless case NEAR = 0): the
//! parameters the bit depth fixes (A.2, C.2.4.1.1), the quantisation of the three local
//! gradients (A.3) and the context index they give (A.3.4), 0 for run mode.
//!
//! Speed: the quantiser is a table lookup, and contexts are formed a block of samples at a time
//! in loops over row slices with no data-dependent branch. In the lossless case a context
//! depends only on sample values, so the encoder forms every context of a block before coding it
//! ([`Quantizer::row_contexts`]); the decoder does not know the left neighbour in advance, so it
//! forms the part from the row above ([`Quantizer::upper_contexts`]) a block at a time and adds
//! the left gradient per sample ([`Quantizer::with_left`]).

use super::Sample;

/// Samples whose contexts are formed in one pass before they are coded; a stack buffer of this
/// many `i16`s.
pub(crate) const CONTEXT_BLOCK: usize = 64;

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

    /// Quantises one local gradient into −4..=4 (T.87 A.3.3) by comparisons; the table of
    /// [`Quantizer`] is built from this.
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

/// The larger of two values, in a `const fn`.
pub(crate) const fn max(a: i32, b: i32) -> i32 {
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
    /// The context of a signed context number `q` (81·Q1 + 9·Q2 + Q3, T.87 A.3.4); `None` for
    /// 0, which means run mode.
    #[inline(always)]
    pub(crate) fn from_signed(q: i32) -> Option<Self> {
        if q == 0 {
            None
        } else {
            Some(Self {
                index: q.unsigned_abs() as usize,
                negative: q < 0,
            })
        }
    }

    /// `v`, negated in a negative context.
    #[inline(always)]
    pub(crate) fn apply_sign(self, v: i32) -> i32 {
        let mask = -i32::from(self.negative);
        (v ^ mask) - mask
    }
}

/// Gradients at or beyond this magnitude all quantise to ±4 at every bit depth (the largest
/// default T3, 276, is for 12 bits and above), so the quantiser table stops here.
const QUANT_REACH: i32 = 512;
const QUANT_TABLE_LEN: usize = 2 * QUANT_REACH as usize;
/// Samples up to this value have gradients within the table without clamping (9 bits).
pub(crate) const NARROW_MAXVAL: i32 = QUANT_REACH - 1;

/// Whether the block passes quantise by comparisons in 16-bit lanes ([`quantize_in_lanes`]),
/// which the compiler turns into SIMD on targets that have it (SSE2 is part of x86-64, NEON of
/// AArch64), instead of by table lookups, which cost less where there are no SIMD registers
/// (the lander's Cortex-M4).
const BLOCKS_IN_LANES: bool = cfg!(any(target_arch = "x86_64", target_arch = "aarch64"));

/// The gradient quantiser of one bit depth, as a table and as thresholds, and the context
/// numbers it gives.
///
/// `WIDE` in the methods must be true when the samples can exceed [`NARROW_MAXVAL`]: their
/// gradients are then clamped into the table's reach. For narrow samples the clamp is skipped
/// and the index mask only proves the lookup in bounds.
#[derive(Debug, Clone)]
pub(crate) struct Quantizer {
    /// Quantised gradient for d + QUANT_REACH, d clamped to −QUANT_REACH..QUANT_REACH.
    table: [i8; QUANT_TABLE_LEN],
    /// T1, T2, T3 (all at most 276, so they fit).
    thresholds: [i16; 3],
}

impl Quantizer {
    /// The quantiser for `params`' thresholds.
    pub(crate) fn new(params: &CodingParams) -> Self {
        let mut table = [0i8; QUANT_TABLE_LEN];
        for (i, q) in table.iter_mut().enumerate() {
            *q = params.quantize(i as i32 - QUANT_REACH) as i8;
        }
        Self {
            table,
            thresholds: [params.t1 as i16, params.t2 as i16, params.t3 as i16],
        }
    }

    /// Quantises one gradient into −4..=4.
    #[inline(always)]
    pub(crate) fn quantize<const WIDE: bool>(&self, d: i32) -> i32 {
        let d = if WIDE {
            d.clamp(-QUANT_REACH, QUANT_REACH - 1)
        } else {
            d
        };
        let i = ((d + QUANT_REACH) as usize) & (QUANT_TABLE_LEN - 1);
        i32::from(self.table[i])
    }

    /// The signed context number of a sample from its neighbours (a left, b above, c
    /// above-left, d above-right): in −364..=364, 0 for run mode.
    #[inline(always)]
    fn signed_context<const WIDE: bool, const LANES: bool>(
        &self,
        ra: i32,
        rb: i32,
        rc: i32,
        rd: i32,
    ) -> i16 {
        if LANES {
            let t = self.thresholds;
            let (q1, q2, q3) = (
                quantize_in_lanes(lane_gradient::<WIDE>(rd, rb), t),
                quantize_in_lanes(lane_gradient::<WIDE>(rb, rc), t),
                quantize_in_lanes(lane_gradient::<WIDE>(rc, ra), t),
            );
            // |q| ≤ 364 fits.
            81 * q1 + 9 * q2 + q3
        } else {
            let q = 81 * self.quantize::<WIDE>(rd - rb)
                + 9 * self.quantize::<WIDE>(rb - rc)
                + self.quantize::<WIDE>(rc - ra);
            q as i16
        }
    }

    /// The part of a context number from the row above, 81·Q(Rd − Rb) + 9·Q(Rb − Rc).
    #[inline(always)]
    fn upper_context<const WIDE: bool, const LANES: bool>(&self, rb: i32, rc: i32, rd: i32) -> i16 {
        if LANES {
            let t = self.thresholds;
            81 * quantize_in_lanes(lane_gradient::<WIDE>(rd, rb), t)
                + 9 * quantize_in_lanes(lane_gradient::<WIDE>(rb, rc), t)
        } else {
            // |q| ≤ 360 fits.
            (81 * self.quantize::<WIDE>(rd - rb) + 9 * self.quantize::<WIDE>(rb - rc)) as i16
        }
    }

    /// The signed context numbers of samples `x0..x0 + out.len()` of `row` into `out`, with
    /// `line` the previous row as laid out by `encoder::shift_line` (Rc, Rb, Rd of sample x are
    /// `line[x]`, `line[x + 1]`, `line[x + 2]`; Ra is `row[x − 1]`, or `line[1]` for x = 0, as
    /// T.87 A.2.1 sets the neighbours at the row's edges). Leaves `out` alone if the range
    /// passes the end of `row` or `line`.
    #[inline(always)]
    pub(crate) fn row_contexts<S: Sample, const WIDE: bool>(
        &self,
        line: &[u16],
        row: &[S],
        x0: usize,
        out: &mut [i16],
    ) {
        self.row_contexts_by::<S, WIDE, BLOCKS_IN_LANES>(line, row, x0, out);
    }

    /// [`Self::row_contexts`] by 16-bit lanes (`LANES`) or by table lookups, whichever the
    /// target compiles; the tests run both on the host.
    #[inline(always)]
    fn row_contexts_by<S: Sample, const WIDE: bool, const LANES: bool>(
        &self,
        line: &[u16],
        row: &[S],
        x0: usize,
        out: &mut [i16],
    ) {
        let (x0, out) = if x0 == 0 {
            // The first sample: its left neighbour is the one above.
            let (Some(first), Some(&[rc, rb, rd])) = (out.first_mut(), line.get(..3)) else {
                return;
            };
            *first = self.signed_context::<WIDE, LANES>(
                i32::from(rb),
                i32::from(rb),
                i32::from(rc),
                i32::from(rd),
            );
            (1, &mut out[1..])
        } else {
            (x0, out)
        };
        let n = out.len();
        let (Some(left), Some(above)) = (row.get(x0 - 1..x0 - 1 + n), line.get(x0..x0 + n + 2))
        else {
            return;
        };
        let (c, b, d) = (&above[..n], &above[1..n + 1], &above[2..]);
        for ((((q, a), &c), &b), &d) in out.iter_mut().zip(left).zip(c).zip(b).zip(d) {
            *q = self.signed_context::<WIDE, LANES>(
                i32::from(a.to_u16()),
                i32::from(b),
                i32::from(c),
                i32::from(d),
            );
        }
    }

    /// The part of the context numbers of samples `x0..x0 + out.len()` that comes from the row
    /// above, 81·Q(Rd − Rb) + 9·Q(Rb − Rc), into `out`; `line` as for [`Self::row_contexts`].
    /// Leaves `out` alone if the range passes the end of `line`.
    #[inline(always)]
    pub(crate) fn upper_contexts<const WIDE: bool>(
        &self,
        line: &[u16],
        x0: usize,
        out: &mut [i16],
    ) {
        self.upper_contexts_by::<WIDE, BLOCKS_IN_LANES>(line, x0, out);
    }

    /// [`Self::upper_contexts`] by 16-bit lanes (`LANES`) or by table lookups.
    #[inline(always)]
    fn upper_contexts_by<const WIDE: bool, const LANES: bool>(
        &self,
        line: &[u16],
        x0: usize,
        out: &mut [i16],
    ) {
        let n = out.len();
        let Some(above) = line.get(x0..x0 + n + 2) else {
            return;
        };
        let (c, b, d) = (&above[..n], &above[1..n + 1], &above[2..]);
        for (((q, &c), &b), &d) in out.iter_mut().zip(c).zip(b).zip(d) {
            *q = self.upper_context::<WIDE, LANES>(i32::from(b), i32::from(c), i32::from(d));
        }
    }

    /// The signed context number from its upper part (see [`Self::upper_contexts`]) and the
    /// gradient Rc − Ra to the left neighbour.
    #[inline(always)]
    pub(crate) fn with_left<const WIDE: bool>(&self, upper: i16, rc: i32, ra: i32) -> i32 {
        i32::from(upper) + self.quantize::<WIDE>(rc - ra)
    }
}

/// `a − b` as a 16-bit lane: narrow samples' gradients fit; wide ones are clamped to
/// ±[`QUANT_REACH`], beyond every threshold, which leaves their quantisation unchanged.
#[inline(always)]
fn lane_gradient<const WIDE: bool>(a: i32, b: i32) -> i16 {
    let d = a - b;
    if WIDE {
        d.clamp(-QUANT_REACH, QUANT_REACH) as i16
    } else {
        d as i16
    }
}

/// Quantises a gradient into −4..=4 by counting the thresholds it reaches (T.87 A.3.3 with
/// 1 ≤ T1 ≤ T2 ≤ T3): no branch and no lookup, so a loop of these becomes SIMD.
#[inline(always)]
fn quantize_in_lanes(d: i16, [t1, t2, t3]: [i16; 3]) -> i16 {
    let up = i16::from(d > 0) + i16::from(d >= t1) + i16::from(d >= t2) + i16::from(d >= t3);
    let down = i16::from(d < 0) + i16::from(d <= -t1) + i16::from(d <= -t2) + i16::from(d <= -t3);
    up - down
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiser_table_matches_the_threshold_comparisons() {
        for bits in 2..=16 {
            let params = CodingParams::new(bits);
            let quantizer = Quantizer::new(&params);
            for d in -70000..70000 {
                let expected = params.quantize(d);
                assert_eq!(quantizer.quantize::<true>(d), expected, "bits {bits} d {d}");
                if d.abs() <= NARROW_MAXVAL {
                    assert_eq!(
                        quantizer.quantize::<false>(d),
                        expected,
                        "bits {bits} d {d}"
                    );
                }
            }
        }
    }

    #[test]
    fn quantiser_in_lanes_matches_the_threshold_comparisons() {
        for bits in 2..=16 {
            let params = CodingParams::new(bits);
            let quantizer = Quantizer::new(&params);
            for d in -70000..70000 {
                let expected = params.quantize(d) as i16;
                let wide = quantize_in_lanes(lane_gradient::<true>(d, 0), quantizer.thresholds);
                assert_eq!(wide, expected, "bits {bits} d {d}");
                if d.abs() <= NARROW_MAXVAL {
                    let narrow =
                        quantize_in_lanes(lane_gradient::<false>(d, 0), quantizer.thresholds);
                    assert_eq!(narrow, expected, "bits {bits} d {d}");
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
    fn block_contexts_match_the_per_sample_definition() {
        block_contexts_match::<true>();
    }

    /// The table-lookup path is what the lander's Cortex-M4 compiles: run it here too.
    #[test]
    fn table_block_contexts_match_the_per_sample_definition() {
        block_contexts_match::<false>();
    }

    fn block_contexts_match<const LANES: bool>() {
        const W: usize = 150;
        // Contexts of every sample of a row from the T.87 A.3 definition, against the block
        // passes at every block offset, at a narrow and a wide bit depth.
        for bits in [8u8, 12] {
            let params = CodingParams::new(bits);
            let quantizer = Quantizer::new(&params);
            let mut state = 12345u32;
            let mut sample = || {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                // Small steps around a level, with an occasional jump.
                let v = if state >> 28 == 0 {
                    state >> 8
                } else {
                    600 + ((state >> 16) & 7)
                };
                (v as i32 & params.maxval) as u16
            };
            let mut line = [0u16; W + 2];
            let mut row = [0u16; W];
            line.iter_mut()
                .chain(row.iter_mut())
                .for_each(|s| *s = sample());
            let mut expected = [0i32; W];
            for (x, e) in expected.iter_mut().enumerate() {
                let ra = if x == 0 { line[1] } else { row[x - 1] };
                let (rb, rc, rd) = (line[x + 1], line[x], line[x + 2]);
                let g = |d: i32| params.quantize(d);
                *e = 81 * g(i32::from(rd) - i32::from(rb))
                    + 9 * g(i32::from(rb) - i32::from(rc))
                    + g(i32::from(rc) - i32::from(ra));
            }
            for x0 in [0usize, 1, 37, W - 1] {
                let n = (W - x0).min(CONTEXT_BLOCK);
                let mut full = [0i16; CONTEXT_BLOCK];
                let mut upper = [0i16; CONTEXT_BLOCK];
                quantizer.row_contexts_by::<u16, true, LANES>(&line, &row, x0, &mut full[..n]);
                quantizer.upper_contexts_by::<true, LANES>(&line, x0, &mut upper[..n]);
                // Narrow samples (8 bits) also take the unclamped path the coder uses for them.
                let (mut narrow_full, mut narrow_upper) =
                    ([0i16; CONTEXT_BLOCK], [0i16; CONTEXT_BLOCK]);
                let narrow = params.maxval <= NARROW_MAXVAL;
                if narrow {
                    quantizer.row_contexts_by::<u16, false, LANES>(
                        &line,
                        &row,
                        x0,
                        &mut narrow_full[..n],
                    );
                    quantizer.upper_contexts_by::<false, LANES>(&line, x0, &mut narrow_upper[..n]);
                }
                for i in 0..n {
                    let x = x0 + i;
                    assert_eq!(i32::from(full[i]), expected[x], "bits {bits} x {x}");
                    let ra = i32::from(if x == 0 { line[1] } else { row[x - 1] });
                    let q = quantizer.with_left::<true>(upper[i], i32::from(line[x]), ra);
                    assert_eq!(q, expected[x], "bits {bits} x {x}");
                    if narrow {
                        assert_eq!(i32::from(narrow_full[i]), expected[x], "bits {bits} x {x}");
                        let q =
                            quantizer.with_left::<false>(narrow_upper[i], i32::from(line[x]), ra);
                        assert_eq!(q, expected[x], "bits {bits} x {x}");
                    }
                }
            }
        }
    }
}
