//! The row-by-row encoder: one call per camera row, output in bounded pieces.
//!
//! Each row is coded as one flag bit and then either the LOCO-I codes of its samples (flag 0)
//! or, when those would be longer, the samples themselves in `bits` bits each (flag 1), padded
//! with zeros to a byte boundary. The raw fallback is what bounds a row by [`max_row_len`]
//! whatever the input; the context model is updated the same way in both cases.

use super::bits::{BitSink, BitWriter};
use super::model::{Context, ContextModel, NARROW_MAXVAL};
use super::{CodecError, ImageHeader, Sample, line_buffer_len};

/// Flag bit that opens a row of LOCO-I codes.
pub(crate) const ROW_CODED: u32 = 0;
/// Flag bit that opens a row stored raw.
pub(crate) const ROW_RAW: u32 = 1;

/// Streaming encoder of one image.
///
/// `L` is the line buffer that keeps the previous row: `&mut [u16]`, `[u16; N]` or anything
/// else that derefs to a `[u16]` of at least [`line_buffer_len`]`(width)` samples. The
/// encoder itself holds about 5.5 KiB of context statistics and never allocates.
///
/// Write the header first ([`ImageHeader::emit`]), then call [`Encoder::encode_row`] once per
/// row, top to bottom; the concatenated outputs are the stream.
#[derive(Debug)]
pub struct Encoder<L> {
    header: ImageHeader,
    model: ContextModel,
    line: L,
    rows_done: usize,
    failed: bool,
}

impl<L: AsMut<[u16]>> Encoder<L> {
    /// An encoder for an image of shape `header`, keeping its previous row in `line`.
    ///
    /// # Errors
    /// [`CodecError::LineBufferTooShort`] when `line` holds fewer than
    /// [`line_buffer_len`]`(width)` samples.
    pub fn new(header: ImageHeader, mut line: L) -> Result<Self, CodecError> {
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

    /// The shape being encoded.
    pub fn header(&self) -> ImageHeader {
        self.header
    }

    /// Rows encoded so far.
    pub fn rows_done(&self) -> usize {
        self.rows_done
    }

    /// Whether every row has been encoded.
    pub fn is_complete(&self) -> bool {
        self.rows_done == self.header.height()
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
        if self.failed {
            return Err(CodecError::EncoderFailed);
        }
        if self.is_complete() {
            return Err(CodecError::ImageComplete);
        }
        let width = self.header.width();
        if row.len() != width {
            return Err(CodecError::RowLength {
                expected: width,
                actual: row.len(),
            });
        }
        let max_sample = self.header.max_sample();
        if let Some(column) = row.iter().position(|s| s.to_u16() > max_sample) {
            let value = row.get(column).map_or(0, |s| s.to_u16());
            return Err(CodecError::SampleOutOfRange {
                row: self.rows_done,
                column,
                value,
                max: max_sample,
            });
        }
        let line_len = line_buffer_len(width);
        let Some(line) = self.line.as_mut().get_mut(..line_len) else {
            // Checked in `new`; unreachable unless `AsMut` changes its answer.
            self.failed = true;
            return Err(CodecError::EncoderFailed);
        };

        let raw_len = self.header.max_row_len();
        let coded_cap = out.len().min(raw_len);
        let mut writer = BitWriter::new(&mut out[..coded_cap]);
        writer.put_bits(ROW_CODED, 1);
        code_row(&mut self.model, line, row, &mut writer);
        let coded_len = writer.padded_len();
        let written = if coded_len <= raw_len && writer.fitted() {
            writer.finish()
        } else if coded_len > raw_len && out.len() >= raw_len {
            write_raw_row(row, self.header.bits(), out)
        } else {
            self.failed = true;
            return Err(CodecError::OutputFull {
                rows_done: self.rows_done,
                bytes_done: 0,
            });
        };
        shift_line(line, row);
        self.rows_done += 1;
        Ok(written)
    }
}

/// Stores a row raw: the flag, then each sample in `bits` bits.
fn write_raw_row<S: Sample>(row: &[S], bits: u8, out: &mut [u8]) -> usize {
    let mut writer = BitWriter::new(out);
    writer.put_bits(ROW_RAW, 1);
    for s in row {
        writer.put_bits(u32::from(s.to_u16()), u32::from(bits));
    }
    writer.finish()
}

/// Makes `row` the previous row: `line[1..=w]` holds it, `line[0]` the previous row's first
/// sample (the Rc of the next row's first sample, T.87 A.2.1) and `line[w + 1]` a copy of its
/// last sample (the Rd of the next row's last sample).
pub(crate) fn shift_line<S: Sample>(line: &mut [u16], row: &[S]) {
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

/// Codes one row with the LOCO-I model (regular mode and run mode, T.87 A.3 to A.7) into
/// `sink`, updating `model`. `line` is the previous row as laid out by [`shift_line`]. The
/// decoder calls this too, with a sink that drops the bits, to replay a raw row.
pub(crate) fn code_row<S: Sample, W: BitSink>(
    model: &mut ContextModel,
    line: &[u16],
    row: &[S],
    sink: &mut W,
) {
    if model.params.maxval > NARROW_MAXVAL {
        code_row_with::<S, W, true>(model, line, row, sink);
    } else {
        code_row_with::<S, W, false>(model, line, row, sink);
    }
}

/// [`code_row`] for one gradient width (see `ContextModel::context`).
fn code_row_with<S: Sample, W: BitSink, const WIDE: bool>(
    model: &mut ContextModel,
    line: &[u16],
    row: &[S],
    sink: &mut W,
) {
    let w = row.len();
    if line.len() < w + 2 {
        return;
    }
    let mut x = 0;
    // Ra of the first sample is the sample above it; Rc the one above that.
    let mut ra = i32::from(line[1]);
    let (mut rc, mut rb) = (i32::from(line[0]), i32::from(line[1]));
    while x < w {
        let rd = i32::from(line[x + 2]);
        let ix = i32::from(row[x].to_u16());
        match model.context::<WIDE>(ra, rb, rc, rd) {
            Some(ctx) => {
                code_regular(model, ctx, ix, ra, rb, rc, sink);
                ra = ix;
                (rc, rb) = (rb, rd);
                x += 1;
            }
            None => {
                // Run mode: count the samples equal to Ra, up to the end of the row.
                let run_value = ra;
                let run = row[x..]
                    .iter()
                    .take_while(|s| i32::from(s.to_u16()) == run_value)
                    .count();
                let mut remaining = run;
                while remaining >= model.run_block() {
                    sink.put_bits(1, 1);
                    remaining -= model.run_block();
                    model.grow_run();
                }
                x += run;
                if x == w {
                    if remaining > 0 {
                        sink.put_bits(1, 1);
                    }
                    break;
                }
                let order = model.run_order();
                sink.put_bits(remaining as u32, order + 1);
                // The interruption sample: Ra is the run value, Rb the sample above.
                let ix = i32::from(row[x].to_u16());
                rb = i32::from(line[x + 1]);
                code_interruption(model, ix, run_value, rb, sink);
                model.shrink_run();
                ra = ix;
                (rc, rb) = (rb, i32::from(line[x + 2]));
                x += 1;
            }
        }
    }
}

#[inline(always)]
fn code_regular<W: BitSink>(
    model: &mut ContextModel,
    ctx: Context,
    ix: i32,
    ra: i32,
    rb: i32,
    rc: i32,
    sink: &mut W,
) {
    let params = model.params;
    let stats = model.stats(ctx);
    let px = stats.predict(ctx, ra, rb, rc, params.maxval);
    let errval = params.reduce(ctx.apply_sign(ix - px));
    let k = stats.golomb_k();
    let mapped = stats.map_error(k, errval);
    stats.update(errval);
    sink.put_golomb(mapped, k, params.limit, params.qbpp);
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
