//! The 12-byte stream header: what the decoder needs before the first row, and the version
//! check that lets it reject a stream it does not understand.
//!
//! | bytes | field | value |
//! |---|---|---|
//! | 0..4 | magic | `b"RBIC"` (ROBUST image codec) |
//! | 4 | format version | [`FORMAT_VERSION`] |
//! | 5 | bits per sample | [`MIN_BITS`]..=[`MAX_BITS`] |
//! | 6..8 | width, big-endian | 1..=[`MAX_WIDTH`] |
//! | 8..10 | height, big-endian | 1..=[`MAX_HEIGHT`] |
//! | 10..12 | reserved | zero |

use super::{
    CodecError, FORMAT_VERSION, HEADER_LEN, MAGIC, MAX_BITS, MAX_HEIGHT, MAX_WIDTH, MIN_BITS,
    max_encoded_len, max_row_len,
};

/// Byte ranges of the header fields.
mod field {
    use core::ops::Range;
    pub(super) const MAGIC: Range<usize> = 0..4;
    pub(super) const VERSION: usize = 4;
    pub(super) const BITS: usize = 5;
    pub(super) const WIDTH: Range<usize> = 6..8;
    pub(super) const HEIGHT: Range<usize> = 8..10;
    pub(super) const RESERVED: Range<usize> = 10..12;
}

/// The shape of a coded image: width, height and bits per sample, all validated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ImageHeader {
    width: u16,
    height: u16,
    bits: u8,
}

impl ImageHeader {
    /// A header for a `width` × `height` image of `bits`-bit grey samples.
    ///
    /// # Errors
    /// [`CodecError::InvalidWidth`], [`CodecError::InvalidHeight`] or
    /// [`CodecError::InvalidBitDepth`] when a value is outside the limits in the module doc.
    pub fn new(width: usize, height: usize, bits: u8) -> Result<Self, CodecError> {
        if width == 0 || width > MAX_WIDTH {
            return Err(CodecError::InvalidWidth { width });
        }
        if height == 0 || height > MAX_HEIGHT {
            return Err(CodecError::InvalidHeight { height });
        }
        if !(MIN_BITS..=MAX_BITS).contains(&bits) {
            return Err(CodecError::InvalidBitDepth { bits });
        }
        // Both fit: MAX_WIDTH and MAX_HEIGHT are below 2^16.
        Ok(Self {
            width: width as u16,
            height: height as u16,
            bits,
        })
    }

    /// Columns per row.
    pub fn width(&self) -> usize {
        usize::from(self.width)
    }

    /// Rows.
    pub fn height(&self) -> usize {
        usize::from(self.height)
    }

    /// Bits per sample.
    pub fn bits(&self) -> u8 {
        self.bits
    }

    /// Samples in the image (width × height).
    pub fn pixel_count(&self) -> usize {
        self.width() * self.height()
    }

    /// Largest sample value, 2^bits − 1.
    pub fn max_sample(&self) -> u16 {
        ((1u32 << self.bits) - 1) as u16
    }

    /// Upper bound of one coded row; see [`max_row_len`].
    pub fn max_row_len(&self) -> usize {
        max_row_len(self.width(), self.bits)
    }

    /// Upper bound of the whole stream, header included; see [`max_encoded_len`].
    pub fn max_encoded_len(&self) -> usize {
        max_encoded_len(self.width(), self.height(), self.bits)
    }

    /// Writes the header into the first [`HEADER_LEN`] bytes of `out`.
    ///
    /// # Errors
    /// [`CodecError::OutputFull`] (nothing written) when `out` is shorter than [`HEADER_LEN`].
    pub fn emit(&self, out: &mut [u8]) -> Result<usize, CodecError> {
        let Some(bytes) = out.get_mut(..HEADER_LEN) else {
            return Err(CodecError::OutputFull {
                rows_done: 0,
                bytes_done: 0,
            });
        };
        bytes[field::MAGIC].copy_from_slice(&MAGIC);
        bytes[field::VERSION] = FORMAT_VERSION;
        bytes[field::BITS] = self.bits;
        bytes[field::WIDTH].copy_from_slice(&self.width.to_be_bytes());
        bytes[field::HEIGHT].copy_from_slice(&self.height.to_be_bytes());
        bytes[field::RESERVED].fill(0);
        Ok(HEADER_LEN)
    }

    /// Reads a header from the start of `input`; returns it and the bytes after it (the rows).
    ///
    /// # Errors
    /// [`CodecError::Truncated`] (row 0) when `input` is shorter than the header,
    /// [`CodecError::BadMagic`], [`CodecError::UnsupportedVersion`],
    /// [`CodecError::ReservedNotZero`], or the errors of [`ImageHeader::new`] for the shape.
    pub fn parse(input: &[u8]) -> Result<(Self, &[u8]), CodecError> {
        let (Some(bytes), Some(rest)) = (input.get(..HEADER_LEN), input.get(HEADER_LEN..)) else {
            return Err(CodecError::Truncated { row: 0 });
        };
        if bytes[field::MAGIC] != MAGIC {
            return Err(CodecError::BadMagic);
        }
        let version = bytes[field::VERSION];
        if version != FORMAT_VERSION {
            return Err(CodecError::UnsupportedVersion { version });
        }
        if bytes[field::RESERVED].iter().any(|&b| b != 0) {
            return Err(CodecError::ReservedNotZero);
        }
        let width = u16::from_be_bytes([bytes[field::WIDTH.start], bytes[field::WIDTH.start + 1]]);
        let height =
            u16::from_be_bytes([bytes[field::HEIGHT.start], bytes[field::HEIGHT.start + 1]]);
        let header = Self::new(usize::from(width), usize::from(height), bytes[field::BITS])?;
        Ok((header, rest))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_golden_bytes_round_trip() {
        let header = ImageHeader::new(1024, 768, 12).unwrap();
        let mut buf = [0xffu8; HEADER_LEN + 3];
        assert_eq!(header.emit(&mut buf), Ok(HEADER_LEN));
        assert_eq!(buf[..HEADER_LEN], *b"RBIC\x01\x0c\x04\x00\x03\x00\x00\x00");
        let (parsed, rest) = ImageHeader::parse(&buf).unwrap();
        assert_eq!(parsed, header);
        assert_eq!(rest.len(), 3);
    }

    #[test]
    fn header_rejects_unknown_version_magic_and_shape() {
        let mut buf = [0u8; HEADER_LEN];
        ImageHeader::new(3, 5, 8).unwrap().emit(&mut buf).unwrap();
        let mut v2 = buf;
        v2[field::VERSION] = 2;
        assert_eq!(
            ImageHeader::parse(&v2),
            Err(CodecError::UnsupportedVersion { version: 2 })
        );
        let mut bad = buf;
        bad[0] = b'X';
        assert_eq!(ImageHeader::parse(&bad), Err(CodecError::BadMagic));
        let mut reserved = buf;
        reserved[11] = 1;
        assert_eq!(
            ImageHeader::parse(&reserved),
            Err(CodecError::ReservedNotZero)
        );
        let mut zero_width = buf;
        zero_width[field::WIDTH].fill(0);
        assert_eq!(
            ImageHeader::parse(&zero_width),
            Err(CodecError::InvalidWidth { width: 0 })
        );
        let mut deep = buf;
        deep[field::BITS] = 17;
        assert_eq!(
            ImageHeader::parse(&deep),
            Err(CodecError::InvalidBitDepth { bits: 17 })
        );
        assert_eq!(
            ImageHeader::parse(&buf[..7]),
            Err(CodecError::Truncated { row: 0 })
        );
        assert_eq!(
            ImageHeader::new(MAX_WIDTH + 1, 1, 8),
            Err(CodecError::InvalidWidth {
                width: MAX_WIDTH + 1
            })
        );
    }
}
