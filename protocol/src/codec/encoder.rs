//! The row-by-row encoder: one call per camera row, output in bounded pieces.
//!
//! Each row is coded as one flag bit and then either the LOCO-I codes of its samples (flag 0)
//! or, when those would be longer, the samples themselves in `bits` bits each (flag 1), padded
//! with zeros to a byte boundary. The raw fallback is what bounds a row by [`max_row_len`]
//! whatever the input; the context model is updated the same way in both cases.

use super::bits::{BitSink, BitWriter, golomb_code};
use super::context::{CONTEXT_BLOCK, Context};
use super::model::{CodingState, ContextModel, med};
use super::{CodecError, ImageHeader, Sample};

/// Flag bit that opens a row of LOCO-I codes.
pub(crate) const ROW_CODED: u32 = 0;
/// Flag bit that opens a row stored raw.
pub(crate) const ROW_RAW: u32 = 1;

/// Streaming encoder of one image.
///
/// `L` is the line buffer that keeps the previous row: `&mut [u16]`, `[u16; N]` or anything
/// else that derefs to a `[u16]` of at least [`line_buffer_len`](super::line_buffer_len)`(width)` samples. The
/// encoder itself holds about 5.5 KiB of context statistics and never allocates.
///
/// Write the header first ([`ImageHeader::emit`]), then call [`Encoder::encode_row`] once per
/// row, top to bottom; the concatenated outputs are the stream.
#[derive(Debug)]
pub struct Encoder<L> {
    state: CodingState<L>,
}

impl<L: AsMut<[u16]>> Encoder<L> {
    /// An encoder for an image of shape `header`, keeping its previous row in `line`.
    ///
    /// # Errors
    /// [`CodecError::LineBufferTooShort`] when `line` holds fewer than
    /// [`line_buffer_len`](super::line_buffer_len)`(width)` samples.
    pub fn new(header: ImageHeader, line: L) -> Result<Self, CodecError> {
        Ok(Self {
            state: CodingState::new(header, line)?,
        })
    }

    /// The shape being encoded.
    pub fn header(&self) -> ImageHeader {
        self.state.header
    }

    /// Rows encoded so far.
    pub fn rows_done(&self) -> usize {
        self.state.rows_done
    }

    /// Whether every row has been encoded.
    pub fn is_complete(&self) -> bool {
        self.state.is_complete()
    }

    /// Encodes the next row into the start of `out` and returns the bytes written.
    ///
    /// With `out` at least [`ImageHeader::max_row_len`] bytes long this cannot fail for a row
    /// of the right length and range. With a shorter `out` it succeeds when the coded row fits.
    ///
    /// # Errors
    /// - [`CodecError::RowLength`], [`CodecError::SampleOutOfRange`]: the row is rejected and
    ///   the encoder is unchanged (fix the row and call again).
    /// - [`CodecError::ImageComplete`]: every row has already been encoded.
    /// - [`CodecError::OutputFull`]: the coded row did not fit in `out`. The model has already
    ///   taken the row in, so the encoder is spent: later calls return
    ///   [`CodecError::EncoderFailed`]. The stream so far (`rows_done` rows) stays valid.
    pub fn encode_row<S: Sample>(
        &mut self,
        row: &[S],
        out: &mut [u8],
    ) -> Result<usize, CodecError> {
        self.state
            .check_next_row(row.len(), CodecError::EncoderFailed)?;
        let header = self.state.header;
        let max_sample = header.max_sample();
        // A maximum first: it vectorises, and the search runs only on a bad row.
        if row.iter().map(|s| s.to_u16()).max().unwrap_or(0) > max_sample {
            let column = row
                .iter()
                .position(|s| s.to_u16() > max_sample)
                .unwrap_or(0);
            let value = row.get(column).map_or(0, |s| s.to_u16());
            return Err(CodecError::SampleOutOfRange {
                row: self.state.rows_done,
                column,
                value,
                max: max_sample,
            });
        }
        let (model, line) = self.state.parts(CodecError::EncoderFailed)?;
        let raw_len = header.max_row_len();
        let coded_cap = out.len().min(raw_len);
        let mut writer = BitWriter::new(&mut out[..coded_cap]);
        writer.put_bits(u64::from(ROW_CODED), 1);
        let writer = code_row(model, line, row, writer);
        let coded_len = writer.padded_len();
        let written = if coded_len <= raw_len && writer.fitted() {
            writer.finish()
        } else if coded_len > raw_len && out.len() >= raw_len {
            write_raw_row(row, header.bits(), out)
        } else {
            self.state.row_failed();
            return Err(CodecError::OutputFull {
                rows_done: self.state.rows_done,
                bytes_done: 0,
            });
        };
        self.state.row_done(row);
        Ok(written)
    }
}

/// Stores a row raw: the flag, then each sample in `bits` bits.
fn write_raw_row<S: Sample>(row: &[S], bits: u8, out: &mut [u8]) -> usize {
    let mut writer = BitWriter::new(out);
    writer.put_bits(u64::from(ROW_RAW), 1);
    for s in row {
        writer.put_bits(u64::from(s.to_u16()), u32::from(bits));
    }
    writer.finish()
}

/// Codes one row with the LOCO-I model (regular mode and run mode, T.87 A.3 to A.7) into
/// `sink`, updating `model`. `line` is the previous row as laid out by `model::shift_line`. The
/// decoder calls this too, with a sink that drops the bits, to replay a raw row.
///
/// The sink goes in and comes back by value so that, inlined, its state stays in registers.
pub(crate) fn code_row<S: Sample, W: BitSink>(
    model: &mut ContextModel,
    line: &[u16],
    row: &[S],
    sink: W,
) -> W {
    if model.wide() {
        code_row_with::<S, W, true>(model, line, row, sink)
    } else {
        code_row_with::<S, W, false>(model, line, row, sink)
    }
}

/// [`code_row`] for one gradient width (see [`super::context::Quantizer`]).
///
/// A row goes in blocks of [`CONTEXT_BLOCK`] samples: first the contexts and MED predictions
/// of the whole block, in loops with no data-dependent branch that the compiler vectorises (in
/// the lossless case they depend on sample values only); then the adaptive statistics and the
/// codes, sample by sample. A run is coded where it starts, and may take the coder past the end
/// of the block.
fn code_row_with<S: Sample, W: BitSink, const WIDE: bool>(
    model: &mut ContextModel,
    line: &[u16],
    row: &[S],
    mut sink: W,
) -> W {
    let w = row.len();
    let Some(line) = line.get(..w + 2) else {
        return sink;
    };
    let mut contexts = [0i16; CONTEXT_BLOCK];
    let mut predictions = [0i32; CONTEXT_BLOCK];
    let mut x = 0;
    // Each pass of either loop codes at least one sample, so both end within w passes.
    while x < w {
        let start = x;
        let end = w.min(start + CONTEXT_BLOCK);
        let n = end - start;
        let (Some(samples), Some(above)) = (row.get(start..end), line.get(start..end + 2)) else {
            break;
        };
        model
            .quantizer
            .row_contexts::<S, WIDE>(line, row, start, &mut contexts[..n]);
        med_block(above, row, start, &mut predictions[..n]);
        let mut i = 0;
        while i < n {
            // Regular samples up to the next run or the end of the block.
            let first = i;
            for ((&q, &med), s) in contexts[first..n]
                .iter()
                .zip(&predictions[first..n])
                .zip(&samples[first..n])
            {
                let Some(ctx) = Context::from_signed(i32::from(q)) else {
                    break;
                };
                let (value, len) = regular_code(model, ctx, med, i32::from(s.to_u16()));
                sink.put_code(value, len);
                i += 1;
            }
            if i == n {
                break;
            }
            // A run at start + i: Ra is the sample to its left (the one above for column 0).
            let at = start + i;
            let ra = match at.checked_sub(1) {
                Some(left) => row.get(left).map_or(0, |s| i32::from(s.to_u16())),
                None => i32::from(line[1]),
            };
            x = code_run(model, line, row, at, ra, &mut sink);
            i = x - start;
        }
        x = x.max(end);
    }
    sink
}

/// The MED predictions (T.87 A.4.1) of samples `x0..x0 + out.len()` of `row` into `out`, with
/// `above` the previous row from column `x0` on (`line[x0..]`, laid out as `model::shift_line`
/// says: Rc, Rb of sample x0 + i are `above[i]`, `above[i + 1]`). Ra is the sample to the left,
/// or the one above for column 0.
#[inline(always)]
fn med_block<S: Sample>(above: &[u16], row: &[S], x0: usize, out: &mut [i32]) {
    // Column 0 has no left neighbour: T.87 A.2.1 takes the one above.
    let (out, skip) = match (x0, out.split_first_mut(), above.get(..2)) {
        (0, Some((first, rest)), Some(&[rc, rb])) => {
            *first = med(i32::from(rb), i32::from(rb), i32::from(rc));
            (rest, 1)
        }
        _ => (out, 0),
    };
    let n = out.len();
    let Some(left_start) = (x0 + skip).checked_sub(1) else {
        return;
    };
    let (Some(left), Some(c), Some(b)) = (
        row.get(left_start..left_start + n),
        above.get(skip..skip + n),
        above.get(skip + 1..skip + 1 + n),
    ) else {
        return;
    };
    for (((p, a), &c), &b) in out.iter_mut().zip(left).zip(c).zip(b) {
        *p = med(i32::from(a.to_u16()), i32::from(b), i32::from(c));
    }
}

/// The code of a regular-mode sample `ix` with MED prediction `med` (T.87 A.4.2 to A.6),
/// updating its context; as a value and length for [`BitSink::put_code`].
#[inline(always)]
fn regular_code(model: &mut ContextModel, ctx: Context, med: i32, ix: i32) -> (u64, u32) {
    let params = model.params;
    let stats = model.stats(ctx);
    let px = stats.predict(ctx, med, params.maxval);
    let errval = params.reduce(ctx.apply_sign(ix - px));
    let k = stats.golomb_k();
    let mapped = stats.map_error(k, errval);
    stats.update(errval);
    golomb_code(mapped, k, params.limit, params.qbpp)
}

/// Codes the run of samples equal to `ra` that starts at `x` and the sample that interrupts
/// it, if the row does not end first (T.87 A.7); returns the column after them.
#[inline(always)]
fn code_run<S: Sample, W: BitSink>(
    model: &mut ContextModel,
    line: &[u16],
    row: &[S],
    x: usize,
    ra: i32,
    sink: &mut W,
) -> usize {
    let w = row.len();
    let rest = row.get(x..).unwrap_or_default();
    let run = rest
        .iter()
        .take_while(|s| i32::from(s.to_u16()) == ra)
        .count();
    let mut remaining = run;
    // Full blocks, a one each; at most w of them.
    while remaining >= model.run_block() {
        sink.put_bits(1, 1);
        remaining -= model.run_block();
        model.grow_run();
    }
    let x = x + run;
    let (Some(interrupting), Some(&above)) = (row.get(x), line.get(x + 1)) else {
        // The row ends inside the run: a one for the partial block.
        if remaining > 0 {
            sink.put_bits(1, 1);
        }
        return w;
    };
    let order = model.run_order();
    sink.put_bits(remaining as u64, order + 1);
    // The interruption sample: Ra is the run value, Rb the sample above.
    code_interruption(
        model,
        i32::from(interrupting.to_u16()),
        ra,
        i32::from(above),
        sink,
    );
    model.shrink_run();
    x + 1
}

/// Codes the sample that ends a run (T.87 A.7.2).
#[inline(always)]
fn code_interruption<W: BitSink>(
    model: &mut ContextModel,
    ix: i32,
    ra: i32,
    rb: i32,
    sink: &mut W,
) {
    let params = model.params;
    let ri_type = usize::from(ra == rb);
    let (px, flip) = if ri_type == 1 {
        (ra, false)
    } else {
        (rb, ra > rb)
    };
    let signed = if flip { px - ix } else { ix - px };
    let errval = params.reduce(signed);
    let k = model.interruption_k(ri_type);
    let mapped = model.map_interruption(ri_type, k, errval);
    sink.put_golomb(mapped, k, model.interruption_limit(), params.qbpp);
    model.update_interruption(ri_type, errval, mapped);
}
