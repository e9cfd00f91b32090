//! COBS framing (Cheshire & Baker, "Consistent Overhead Byte Stuffing", IEEE/ACM ToN 1999) with
//! a 0x00 delimiter after each frame, for packets on a byte stream (DESIGN section 4).
//!
//! COBS removes every zero from the packet at a cost of at most one byte per 254, so the
//! delimiter is unambiguous and a receiver resynchronises at the next zero whatever garbage
//! came before. The encoder and decoder are written here (about 60 lines) rather than taken
//! from a crate because the streaming [`Deframer`](crate::Deframer) decodes in place byte by
//! byte with its own drop accounting, and both halves must agree on the exact rules below; the
//! tests pin them to the paper's examples.
//!
//! Encoding: the packet is cut at each zero (and after each run of 254 non-zero bytes); each
//! piece is written as a code byte `n` (1 ..= 255) followed by its `n - 1` bytes; a code below
//! 255 stands for the piece plus the zero that ended it, except for the last piece.
#![deny(clippy::indexing_slicing)]

use crate::Error;

/// The frame delimiter.
pub const DELIMITER: u8 = 0x00;

/// Longest encoded frame, delimiter included, for a packet of `len` bytes.
pub const fn max_framed_len(len: usize) -> usize {
    len + len / 254 + 1 + 1
}

/// Writes COBS(`packet`) followed by the 0x00 delimiter into `out`; returns the bytes used.
pub fn frame_packet(packet: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    let capacity = out.len();
    let full = Error::BufferTooSmall { capacity };
    let mut code_at = 0usize;
    let mut write = 1usize;
    let mut code: u8 = 1;
    for &byte in packet {
        if byte == 0 {
            *out.get_mut(code_at).ok_or(full)? = code;
            code_at = write;
            write += 1;
            code = 1;
            continue;
        }
        *out.get_mut(write).ok_or(full)? = byte;
        write += 1;
        code += 1;
        if code == 0xFF {
            *out.get_mut(code_at).ok_or(full)? = code;
            code_at = write;
            write += 1;
            code = 1;
        }
    }
    *out.get_mut(code_at).ok_or(full)? = code;
    *out.get_mut(write).ok_or(full)? = DELIMITER;
    Ok(write + 1)
}

/// Decodes one COBS frame (without its delimiter; a trailing delimiter is tolerated) into
/// `out`; returns the decoded length.
///
/// [`Error::MalformedFrame`] if the frame contains a zero or a block runs past its end,
/// [`Error::FrameTooLarge`] if the result does not fit `out`.
pub fn unframe(frame: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    let frame = match frame.split_last() {
        Some((&DELIMITER, rest)) => rest,
        _ => frame,
    };
    let mut decoder = CobsDecoder::new();
    let mut len = 0usize;
    for &byte in frame {
        match decoder.feed(byte)? {
            Decoded::Nothing => {}
            Decoded::Byte(b) => {
                *out.get_mut(len).ok_or(Error::FrameTooLarge)? = b;
                len += 1;
            }
            Decoded::Zero => {
                *out.get_mut(len).ok_or(Error::FrameTooLarge)? = 0;
                len += 1;
            }
        }
    }
    decoder.finish()?;
    Ok(len)
}

/// What one encoded byte contributes to the decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decoded {
    /// A code byte that starts a block: nothing yet.
    Nothing,
    /// One data byte.
    Byte(u8),
    /// A code byte that closes the previous block with its implied zero.
    Zero,
}

/// Byte-at-a-time COBS decoder state, shared by [`unframe`] and the [`Deframer`](crate::Deframer).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CobsDecoder {
    /// Data bytes still to come in the current block.
    remaining: u8,
    /// Whether the current block's end implies a zero (its code was below 255).
    zero_pending: bool,
    /// Whether any block has started.
    started: bool,
}

impl CobsDecoder {
    pub(crate) const fn new() -> Self {
        Self {
            remaining: 0,
            zero_pending: false,
            started: false,
        }
    }

    /// Feeds one non-delimiter byte.
    pub(crate) fn feed(&mut self, byte: u8) -> Result<Decoded, Error> {
        if byte == DELIMITER {
            return Err(Error::MalformedFrame);
        }
        if self.remaining > 0 {
            self.remaining -= 1;
            return Ok(Decoded::Byte(byte));
        }
        // A code byte: the previous block (if any) is complete, and not the last one.
        let implied_zero = self.started && self.zero_pending;
        self.started = true;
        self.remaining = byte - 1;
        self.zero_pending = byte != 0xFF;
        Ok(if implied_zero {
            Decoded::Zero
        } else {
            Decoded::Nothing
        })
    }

    /// The delimiter arrived: the frame is valid only if the last block is complete.
    pub(crate) fn finish(&self) -> Result<(), Error> {
        if self.remaining == 0 {
            Ok(())
        } else {
            Err(Error::MalformedFrame)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(packet: &[u8], expected_frame: &[u8]) {
        let mut framed = [0u8; 600];
        let n = frame_packet(packet, &mut framed).unwrap();
        assert_eq!(&framed[..n], expected_frame);
        assert!(n <= max_framed_len(packet.len()));
        let mut out = [0u8; 600];
        let m = unframe(&framed[..n], &mut out).unwrap();
        assert_eq!(&out[..m], packet);
    }

    #[test]
    fn encodes_the_reference_examples() {
        // Examples from the COBS paper / its common test set, with our trailing delimiter.
        roundtrip(&[], &[0x01, 0x00]);
        roundtrip(&[0x00], &[0x01, 0x01, 0x00]);
        roundtrip(&[0x00, 0x00], &[0x01, 0x01, 0x01, 0x00]);
        roundtrip(
            &[0x11, 0x22, 0x00, 0x33],
            &[0x03, 0x11, 0x22, 0x02, 0x33, 0x00],
        );
        roundtrip(
            &[0x11, 0x22, 0x33, 0x44],
            &[0x05, 0x11, 0x22, 0x33, 0x44, 0x00],
        );
        roundtrip(
            &[0x11, 0x00, 0x00, 0x00],
            &[0x02, 0x11, 0x01, 0x01, 0x01, 0x00],
        );
    }

    #[test]
    fn long_runs_split_every_254_bytes() {
        let run: [u8; 254] = core::array::from_fn(|i| i as u8 + 1);
        let mut expected = [0u8; 257];
        expected[0] = 0xFF;
        expected[1..255].copy_from_slice(&run);
        expected[255] = 0x01;
        expected[256] = 0x00;
        roundtrip(&run, &expected);
        let run255: [u8; 255] = core::array::from_fn(|i| (i % 255) as u8 + 1);
        let mut expected = [0u8; 258];
        expected[0] = 0xFF;
        expected[1..255].copy_from_slice(&run255[..254]);
        expected[255] = 0x02;
        expected[256] = run255[254];
        roundtrip(&run255, &expected[..258]);
    }

    #[test]
    fn rejects_block_past_end_and_embedded_zero() {
        let mut out = [0u8; 16];
        assert_eq!(
            unframe(&[0x05, 0x11, 0x22], &mut out),
            Err(Error::MalformedFrame)
        );
        assert_eq!(
            unframe(&[0x03, 0x00, 0x22], &mut out),
            Err(Error::MalformedFrame)
        );
        assert_eq!(
            unframe(&[0x05, 1, 2, 3, 4], &mut [0u8; 3]),
            Err(Error::FrameTooLarge)
        );
    }

    #[test]
    fn small_output_buffer_is_an_error() {
        assert_eq!(
            frame_packet(&[1, 2, 3], &mut [0u8; 4]),
            Err(Error::BufferTooSmall { capacity: 4 })
        );
    }
}
