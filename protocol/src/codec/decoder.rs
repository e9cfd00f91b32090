//! The row-by-row decoder, the mirror of `encoder`: it runs the same context model, so it
//! reads exactly the codes the encoder wrote. Every code it reads is bounded in length and every
//! decoded value is checked against what an encoder can produce, so arbitrary bytes give an
//! error or some image, never a panic or an endless loop.

use super::bits::{BitReader, NullSink};
use super::encoder::{ROW_RAW, code_row, shift_line};
use super::model::{ContextModel, NARROW_MAXVAL};
use super::{CodecError, ImageHeader, Sample, line_buffer_len};

/// Streaming decoder of one image.
///
/// `L` is the line buffer that keeps the previous row, as for [`super::Encoder`]. Parse the
/// header first ([`ImageHeader::parse`]), then call [`Decoder::decode_row`] once per row with
/// the bytes that follow.
#[derive(Debug)]
pub struct Decoder<L> {
    header: ImageHeader,
    model: ContextModel,
    line: L,
    rows_done: usize,
    failed: bool,
}

impl<L: AsMut<[u16]>> Decoder<L> {
    /// A decoder for a stream whose header was `header`, keeping its previous row in `line`.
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
        used.fill(0);
        Ok(Self {
            header,
            model: ContextModel::new(header.bits()),
            line,
            rows_done: 0,
            failed: false,
        })
    }

    /// The shape being decoded.
    pub fn header(&self) -> ImageHeader {
        self.header
    }

    /// Rows decoded so far.
    pub fn rows_done(&self) -> usize {
        self.rows_done
    }

    /// Whether every row has been decoded.
    pub fn is_complete(&self) -> bool {
        self.rows_done == self.header.height()
    }

    /// Decodes the next row from the start of `input` into `row` and returns the bytes of
    /// `input` it used; the next row starts right after them.
    ///
    /// Pass at least [`ImageHeader::max_row_len`] bytes, or everything left of the stream.
    ///
    /// # Errors
    /// - [`CodecError::RowLength`], [`CodecError::SampleTypeTooNarrow`]: `row` cannot hold the
    ///   row; the decoder is unchanged.
    /// - [`CodecError::ImageComplete`]: every row has already been decoded.
    /// - [`CodecError::Truncated`]: the row runs past the end of `input`.
    /// - [`CodecError::Corrupt`]: the bytes are not a row any encoder writes.
    ///
    /// After `Truncated` or `Corrupt` the decoder is spent: later calls return
    /// [`CodecError::DecoderFailed`]. `row` then holds some values in range, not the image.
    pub fn decode_row<S: Sample>(
        &mut self,
        input: &[u8],
        row: &mut [S],
    ) -> Result<usize, CodecError> {
        if self.failed {
            return Err(CodecError::DecoderFailed);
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
        let bits = self.header.bits();
        if S::BITS < bits {
            return Err(CodecError::SampleTypeTooNarrow {
                bits,
                type_bits: S::BITS,
            });
        }
        let line_len = line_buffer_len(width);
        let Some(line) = self.line.as_mut().get_mut(..line_len) else {
            self.failed = true;
            return Err(CodecError::DecoderFailed);
        };
        let this_row = self.rows_done;
        let mut reader = BitReader::new(input);
        let outcome = if reader.get_bits(1) == ROW_RAW {
            for s in row.iter_mut() {
                // `bits` ≤ S::BITS, so the value fits the sample type.
                *s = S::from_u16(reader.get_bits(u32::from(bits)) as u16);
            }
            code_row(&mut self.model, line, row, &mut NullSink);
            Ok(())
        } else {
            decode_coded_row(&mut self.model, line, &mut reader, row)
        };
        let consumed_bits = reader.bits_consumed();
        let padding = ((8 - consumed_bits % 8) % 8) as u32;
        let padding_clean = reader.get_bits(padding) == 0;
        let consumed = consumed_bits.div_ceil(8);
        let result = if consumed > input.len() {
            Err(CodecError::Truncated { row: this_row })
        } else if outcome.is_err() || !padding_clean {
            Err(CodecError::Corrupt { row: this_row })
        } else {
            Ok(consumed)
        };
        match result {
            Ok(_) => {
                shift_line(line, row);
                self.rows_done += 1;
            }
            Err(_) => self.failed = true,
        }
        result
    }
}

/// The mirror of `encoder::code_row`: reads one row of LOCO-I codes. `Err(())` on a code no
/// encoder writes; the caller names the row.
fn decode_coded_row<S: Sample>(
    model: &mut ContextModel,
    line: &[u16],
    reader: &mut BitReader<'_>,
    row: &mut [S],
) -> Result<(), ()> {
    if model.params.maxval > NARROW_MAXVAL {
        decode_coded_row_with::<S, true>(model, line, reader, row)
    } else {
        decode_coded_row_with::<S, false>(model, line, reader, row)
    }
}

/// [`decode_coded_row`] for one gradient width (see `ContextModel::context`).
fn decode_coded_row_with<S: Sample, const WIDE: bool>(
    model: &mut ContextModel,
    line: &[u16],
    reader: &mut BitReader<'_>,
    row: &mut [S],
) -> Result<(), ()> {
    let w = row.len();
    if line.len() < w + 2 {
        return Err(());
    }
    let params = model.params;
    let mut x = 0;
    let mut ra = i32::from(line[1]);
    let (mut rc, mut rb) = (i32::from(line[0]), i32::from(line[1]));
    while x < w {
        let rd = i32::from(line[x + 2]);
        match model.context::<WIDE>(ra, rb, rc, rd) {
            Some(ctx) => {
                let stats = model.stats(ctx);
                let px = stats.predict(ctx, ra, rb, rc, params.maxval);
                let k = stats.golomb_k();
                let mapped = reader.get_golomb(k, params.limit, params.qbpp).ok_or(())?;
                if mapped >= params.range as u32 {
                    return Err(());
                }
                let errval = stats.unmap_error(k, mapped);
                stats.update(errval);
                let ix = params.wrap(px + ctx.apply_sign(errval));
                row[x] = S::from_u16(ix as u16);
                ra = ix;
                (rc, rb) = (rb, rd);
                x += 1;
            }
            None => {
                let run_value = ra;
                let fill = S::from_u16(run_value as u16);
                // Full blocks, each announced by a one; a block never passes the row's end.
                while x < w && reader.get_bits(1) == 1 {
                    let block = model.run_block();
                    let end = w.min(x + block);
                    row[x..end].fill(fill);
                    if end - x == block {
                        model.grow_run();
                    }
                    x = end;
                }
                if x == w {
                    break;
                }
                // A zero: the rest of the run in J bits, then the interruption sample.
                let remaining = reader.get_bits(model.run_order()) as usize;
                if remaining >= w - x {
                    return Err(());
                }
                row[x..x + remaining].fill(fill);
                x += remaining;
                rb = i32::from(line[x + 1]);
                let ri_type = usize::from(run_value == rb);
                let k = model.interruption_k(ri_type);
                let mapped = reader
                    .get_golomb(k, model.interruption_limit(), params.qbpp)
                    .ok_or(())?;
                if mapped > params.range as u32 {
                    return Err(());
                }
                let errval = model.unmap_interruption(ri_type, k, mapped);
                model.update_interruption(ri_type, errval, mapped);
                model.shrink_run();
                let (px, flip) = if ri_type == 1 {
                    (run_value, false)
                } else {
                    (rb, run_value > rb)
                };
                let ix = params.wrap(if flip { px - errval } else { px + errval });
                row[x] = S::from_u16(ix as u16);
                ra = ix;
                (rc, rb) = (rb, i32::from(line[x + 2]));
                x += 1;
            }
        }
    }
    Ok(())
}
