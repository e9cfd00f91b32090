//! The row-by-row decoder, the mirror of `encoder`: it runs the same context model, so it
//! reads exactly the codes the encoder wrote. Every code it reads is bounded in length and every
//! decoded value is checked against what an encoder can produce, so arbitrary bytes give an
//! error or some image, never a panic or an endless loop.

use super::bits::{BitReader, NullSink};
use super::context::{CONTEXT_BLOCK, Context};
use super::encoder::{ROW_RAW, code_row};
use super::model::{CodingState, ContextModel, med};
use super::{CodecError, ImageHeader, Sample};

/// Streaming decoder of one image.
///
/// `L` is the line buffer that keeps the previous row, as for [`super::Encoder`]. Parse the
/// header first ([`ImageHeader::parse`]), then call [`Decoder::decode_row`] once per row with
/// the bytes that follow.
#[derive(Debug)]
pub struct Decoder<L> {
    state: CodingState<L>,
}

impl<L: AsMut<[u16]>> Decoder<L> {
    /// A decoder for a stream whose header was `header`, keeping its previous row in `line`.
    ///
    /// # Errors
    /// [`CodecError::LineBufferTooShort`] when `line` holds fewer than
    /// [`line_buffer_len`](super::line_buffer_len)`(width)` samples.
    pub fn new(header: ImageHeader, line: L) -> Result<Self, CodecError> {
        Ok(Self {
            state: CodingState::new(header, line)?,
        })
    }

    /// The shape being decoded.
    pub fn header(&self) -> ImageHeader {
        self.state.header
    }

    /// Rows decoded so far.
    pub fn rows_done(&self) -> usize {
        self.state.rows_done
    }

    /// Whether every row has been decoded.
    pub fn is_complete(&self) -> bool {
        self.state.is_complete()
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
        self.state
            .check_next_row(row.len(), CodecError::DecoderFailed)?;
        let bits = self.state.header.bits();
        if S::BITS < bits {
            return Err(CodecError::SampleTypeTooNarrow {
                bits,
                type_bits: S::BITS,
            });
        }
        let this_row = self.state.rows_done;
        let (model, line) = self.state.parts(CodecError::DecoderFailed)?;
        let mut reader = BitReader::new(input);
        let outcome = if reader.get_bits(1) == ROW_RAW {
            for s in row.iter_mut() {
                // `bits` ≤ S::BITS, so the value fits the sample type.
                *s = S::from_u16(reader.get_bits(u32::from(bits)) as u16);
            }
            code_row(model, line, row, NullSink);
            Ok(())
        } else {
            decode_coded_row(model, line, &mut reader, row)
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
            Ok(_) => self.state.row_done(row),
            Err(_) => self.state.row_failed(),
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
    if model.wide() {
        decode_coded_row_with::<S, true>(model, line, reader, row)
    } else {
        decode_coded_row_with::<S, false>(model, line, reader, row)
    }
}

/// [`decode_coded_row`] for one gradient width (see [`super::context::Quantizer`]).
///
/// The part of the contexts that comes from the row above is formed a block at a time, as the
/// encoder forms whole contexts; the left gradient needs the sample just decoded.
fn decode_coded_row_with<S: Sample, const WIDE: bool>(
    model: &mut ContextModel,
    line: &[u16],
    reader: &mut BitReader<'_>,
    row: &mut [S],
) -> Result<(), ()> {
    let w = row.len();
    let Some(line) = line.get(..w + 2) else {
        return Err(());
    };
    let mut upper = [0i16; CONTEXT_BLOCK];
    // Ra of the first sample is the sample above it.
    let mut ra = i32::from(line[1]);
    let mut x = 0;
    // Each pass decodes at least one sample, so this ends within w passes.
    while x < w {
        let start = x;
        let end = w.min(start + CONTEXT_BLOCK);
        let block = &mut upper[..end - start];
        model.quantizer.upper_contexts::<WIDE>(line, start, block);
        while x < end {
            let (rc, rb) = (i32::from(line[x]), i32::from(line[x + 1]));
            let q = model.quantizer.with_left::<WIDE>(block[x - start], rc, ra);
            match Context::from_signed(q) {
                Some(ctx) => {
                    ra = decode_regular(model, ctx, ra, rb, rc, reader)?;
                    row[x] = S::from_u16(ra as u16);
                    x += 1;
                }
                None => {
                    x = decode_run(model, line, row, x, ra, reader)?;
                    match x.checked_sub(1).and_then(|last| row.get(last)) {
                        Some(s) if x < w => ra = i32::from(s.to_u16()),
                        _ => break,
                    }
                }
            }
        }
    }
    Ok(())
}

/// Reads a regular-mode sample (T.87 A.4 to A.6); returns its value.
#[inline(always)]
fn decode_regular(
    model: &mut ContextModel,
    ctx: Context,
    ra: i32,
    rb: i32,
    rc: i32,
    reader: &mut BitReader<'_>,
) -> Result<i32, ()> {
    let params = model.params;
    let stats = model.stats(ctx);
    let px = stats.predict(ctx, med(ra, rb, rc), params.maxval);
    let k = stats.golomb_k();
    let mapped = reader.get_golomb(k, params.limit, params.qbpp).ok_or(())?;
    if mapped >= params.range as u32 {
        return Err(());
    }
    let errval = stats.unmap_error(k, mapped);
    stats.update(errval);
    Ok(params.wrap(px + ctx.apply_sign(errval)))
}

/// Reads a run of samples equal to `run_value` from column `x`, and the sample that
/// interrupts it if the row does not end first (T.87 A.7); returns the column after them.
#[inline(always)]
fn decode_run<S: Sample>(
    model: &mut ContextModel,
    line: &[u16],
    row: &mut [S],
    mut x: usize,
    run_value: i32,
    reader: &mut BitReader<'_>,
) -> Result<usize, ()> {
    let w = row.len();
    let params = model.params;
    let fill = S::from_u16(run_value as u16);
    // Full blocks, each announced by a one; a block never passes the row's end.
    while x < w && reader.get_bits(1) == 1 {
        let block = model.run_block();
        let end = w.min(x + block);
        row.get_mut(x..end).ok_or(())?.fill(fill);
        if end - x == block {
            model.grow_run();
        }
        x = end;
    }
    if x == w {
        return Ok(w);
    }
    // A zero: the rest of the run in J bits, then the interruption sample.
    let remaining = reader.get_bits(model.run_order()) as usize;
    if remaining >= w - x {
        return Err(());
    }
    row.get_mut(x..x + remaining).ok_or(())?.fill(fill);
    x += remaining;
    let rb = i32::from(*line.get(x + 1).ok_or(())?);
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
    *row.get_mut(x).ok_or(())? = S::from_u16(ix as u16);
    Ok(x + 1)
}
