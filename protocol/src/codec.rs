//! Lossless image codec for grey images of 2 to 16 bits per sample: LOCO-I, the algorithm of
//! JPEG-LS (ITU-T T.87, lossless mode), in a small container of this project's own (not a
//! JPEG-LS file). Decoding gives back the exact samples. No allocation, no panics on any input,
//! streaming row by row so the lander compresses straight from the camera buffer into mass
//! memory in bounded pieces (DESIGN section 4, image transfer; paper section 1.2, survey).
//!
//! # How it works, in one paragraph
//! Each sample is predicted from its left, upper, upper-left neighbours by the median edge
//! detector; the prediction is corrected by a bias learnt in one of 364 contexts chosen by the
//! quantised local gradients; the error is coded with a Golomb–Rice code whose parameter adapts
//! per context; flat stretches are coded as run lengths. A row whose codes would be longer than
//! its raw samples is stored raw instead, which bounds the output (see [`max_encoded_len`]).
//!
//! # Stream layout
//! A 12-byte header ([`ImageHeader`]: magic `RBIC`, [`FORMAT_VERSION`], bits, width, height),
//! then one byte-aligned chunk per row, top to bottom. There is no checksum: the image transfer
//! checks the whole stream.
//!
//! # On the lander: compress row by row
//! ```
//! use protocol::codec::{Encoder, ImageHeader, line_buffer_len, max_row_len};
//! # let camera_rows = [[7u16; 640]; 4];
//! let header = ImageHeader::new(640, 4, 12)?;
//! // Static or stack buffers sized by const fns; nothing is allocated.
//! let mut line = [0u16; line_buffer_len(640)];
//! let mut chunk = [0u8; max_row_len(640, 12)];
//! let mut stored = [0u8; 2048]; // stands for mass memory
//! let mut used = header.emit(&mut stored)?;
//! let mut encoder = Encoder::new(header, &mut line[..])?;
//! for row in &camera_rows {
//!     // `chunk` is max_row_len long, so this cannot run out of space.
//!     let n = encoder.encode_row(row, &mut chunk)?;
//!     stored[used..used + n].copy_from_slice(&chunk[..n]);
//!     used += n;
//! }
//! assert!(encoder.is_complete());
//! # let mut back = [0u16; 640 * 4];
//! # protocol::codec::decode(&stored[..used], &mut back)?;
//! # assert!(back.iter().all(|&s| s == 7));
//! # Ok::<(), protocol::codec::CodecError>(())
//! ```
//! An encoder may also write straight into the free space of a larger buffer; it then fails with
//! [`CodecError::OutputFull`] only if the row really does not fit (the encoder is spent then).
//!
//! # On the ground: decode a whole downlinked image
//! ```
//! use protocol::codec::{ImageHeader, decode, encode, max_encoded_len};
//! # let image: Vec<u8> = (0..64u32 * 48).map(|i| (i % 251) as u8).collect();
//! # let mut stream = vec![0u8; max_encoded_len(64, 48, 8)];
//! # let len = encode(&image, 64, 48, 8, &mut stream)?;
//! # let stream = &stream[..len];
//! let (header, _) = ImageHeader::parse(stream)?; // rejects unknown versions
//! let mut pixels = vec![0u16; header.pixel_count()]; // u8 also works for bits ≤ 8
//! decode(stream, &mut pixels)?;
//! # assert!(pixels.iter().zip(&image).all(|(&a, &b)| a == u16::from(b)));
//! # Ok::<(), protocol::codec::CodecError>(())
//! ```
//! [`Decoder`] decodes row by row the same way as [`Encoder`] encodes.
//!
//! # Limits and costs
//! - Shapes: 1..=[`MAX_WIDTH`] × 1..=[`MAX_HEIGHT`], [`MIN_BITS`]..=[`MAX_BITS`] bits; samples
//!   as `u8` (up to 8 bits) or `u16` ([`Sample`]).
//! - Memory: an [`Encoder`] or [`Decoder`] holds about 5.5 KiB of model plus the caller's line
//!   buffer of [`line_buffer_len`] `u16`s; the whole-image functions put both on the stack.
//! - Output: at most [`max_encoded_len`] (raw size plus a byte a row plus the header); a row
//!   never exceeds [`max_row_len`].
//! - Measured ratio and speed against PNG: BENCHMARKS.md, "Lossless image codec (issue 4)".

mod bits;
mod context;
mod decoder;
mod encoder;
mod header;
mod model;

pub use decoder::Decoder;
pub use encoder::Encoder;
pub use header::ImageHeader;

use core::fmt;

/// Widest image, in samples.
pub const MAX_WIDTH: usize = 4096;
/// Tallest image, in rows.
pub const MAX_HEIGHT: usize = 4096;
/// Fewest bits per sample.
pub const MIN_BITS: u8 = 2;
/// Most bits per sample.
pub const MAX_BITS: u8 = 16;
/// Stream magic, the first four bytes.
pub const MAGIC: [u8; 4] = *b"RBIC";
/// Version of the stream format this code writes and reads; any other is rejected.
pub const FORMAT_VERSION: u8 = 1;
/// Bytes of the stream header.
pub const HEADER_LEN: usize = 12;

/// Samples of the line buffer an [`Encoder`] or [`Decoder`] needs for rows of `width`.
pub const fn line_buffer_len(width: usize) -> usize {
    width + 2
}

/// Longest coded row, in bytes: a flag bit plus the raw samples, rounded up to a byte.
pub const fn max_row_len(width: usize, bits: u8) -> usize {
    width
        .saturating_mul(bits as usize)
        .saturating_add(1)
        .div_ceil(8)
}

/// Longest stream for an image of this shape, header included: the worst case (noise) expands
/// the raw size by at most one byte per row plus the header.
pub const fn max_encoded_len(width: usize, height: usize, bits: u8) -> usize {
    height
        .saturating_mul(max_row_len(width, bits))
        .saturating_add(HEADER_LEN)
}

/// A grey sample type the codec reads and writes: `u8` (up to 8-bit images) or `u16`.
pub trait Sample: Copy + sealed::Sealed {
    /// Bits the type holds.
    const BITS: u8;
    /// The sample as a `u16`.
    fn to_u16(self) -> u16;
    /// A sample from a value that fits in [`Sample::BITS`] bits.
    fn from_u16(value: u16) -> Self;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
}

impl Sample for u8 {
    const BITS: u8 = 8;
    #[inline(always)]
    fn to_u16(self) -> u16 {
        u16::from(self)
    }
    #[inline(always)]
    fn from_u16(value: u16) -> Self {
        value as u8
    }
}

impl Sample for u16 {
    const BITS: u8 = 16;
    #[inline(always)]
    fn to_u16(self) -> u16 {
        self
    }
    #[inline(always)]
    fn from_u16(value: u16) -> Self {
        value
    }
}

/// Why the codec refused or stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CodecError {
    /// Width is 0 or above [`MAX_WIDTH`].
    InvalidWidth {
        /// The width asked for.
        width: usize,
    },
    /// Height is 0 or above [`MAX_HEIGHT`].
    InvalidHeight {
        /// The height asked for.
        height: usize,
    },
    /// Bits per sample outside [`MIN_BITS`]..=[`MAX_BITS`].
    InvalidBitDepth {
        /// The bit depth asked for.
        bits: u8,
    },
    /// A whole-image buffer does not hold width × height samples.
    PixelCountMismatch {
        /// width × height.
        expected: usize,
        /// Samples in the buffer.
        actual: usize,
    },
    /// A row buffer does not hold `width` samples.
    RowLength {
        /// The image width.
        expected: usize,
        /// Samples in the row buffer.
        actual: usize,
    },
    /// A sample is above 2^bits − 1.
    SampleOutOfRange {
        /// Row of the sample.
        row: usize,
        /// Column of the sample.
        column: usize,
        /// The sample.
        value: u16,
        /// Largest value the bit depth allows.
        max: u16,
    },
    /// The output sample type is narrower than the image's samples (`u8` for a 12-bit image).
    SampleTypeTooNarrow {
        /// Bits per sample of the image.
        bits: u8,
        /// Bits of the sample type.
        type_bits: u8,
    },
    /// The line buffer is shorter than [`line_buffer_len`] of the width.
    LineBufferTooShort {
        /// Samples needed.
        needed: usize,
        /// Samples given.
        actual: usize,
    },
    /// The output buffer filled up; what is before `bytes_done` is a valid stream prefix.
    OutputFull {
        /// Rows completely written.
        rows_done: usize,
        /// Bytes of output holding those rows (for [`encode`]: the header too; for
        /// [`Encoder::encode_row`], 0: nothing of the row was kept).
        bytes_done: usize,
    },
    /// Every row of the image has already been coded.
    ImageComplete,
    /// The encoder failed earlier (output full) and cannot continue.
    EncoderFailed,
    /// The decoder failed earlier (truncated or corrupt input) and cannot continue.
    DecoderFailed,
    /// The stream does not start with [`MAGIC`].
    BadMagic,
    /// The stream's format version is not [`FORMAT_VERSION`].
    UnsupportedVersion {
        /// The version in the stream.
        version: u8,
    },
    /// The header's reserved bytes are not zero (a newer or damaged stream).
    ReservedNotZero,
    /// The stream ends inside this row (row 0 also covers a missing header).
    Truncated {
        /// Row being decoded.
        row: usize,
    },
    /// This row holds a code no encoder writes.
    Corrupt {
        /// Row being decoded.
        row: usize,
    },
    /// Bytes follow the last row of a whole-image stream.
    TrailingBytes {
        /// How many.
        count: usize,
    },
}

impl fmt::Display for CodecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::InvalidWidth { width } => write!(f, "image width {width} not in 1..={MAX_WIDTH}"),
            Self::InvalidHeight { height } => {
                write!(f, "image height {height} not in 1..={MAX_HEIGHT}")
            }
            Self::InvalidBitDepth { bits } => {
                write!(f, "{bits} bits per sample not in {MIN_BITS}..={MAX_BITS}")
            }
            Self::PixelCountMismatch { expected, actual } => {
                write!(
                    f,
                    "image buffer holds {actual} samples, width × height is {expected}"
                )
            }
            Self::RowLength { expected, actual } => {
                write!(
                    f,
                    "row buffer holds {actual} samples, image width is {expected}"
                )
            }
            Self::SampleOutOfRange {
                row,
                column,
                value,
                max,
            } => {
                write!(
                    f,
                    "sample {value} at row {row}, column {column} above {max}"
                )
            }
            Self::SampleTypeTooNarrow { bits, type_bits } => {
                write!(
                    f,
                    "{bits}-bit samples do not fit a {type_bits}-bit sample type"
                )
            }
            Self::LineBufferTooShort { needed, actual } => {
                write!(f, "line buffer holds {actual} samples, needs {needed}")
            }
            Self::OutputFull {
                rows_done,
                bytes_done,
            } => {
                write!(f, "output full after {rows_done} rows ({bytes_done} bytes)")
            }
            Self::ImageComplete => f.write_str("every row of the image is already coded"),
            Self::EncoderFailed => f.write_str("encoder failed earlier and cannot continue"),
            Self::DecoderFailed => f.write_str("decoder failed earlier and cannot continue"),
            Self::BadMagic => f.write_str("not an RBIC image stream (bad magic)"),
            Self::UnsupportedVersion { version } => {
                write!(
                    f,
                    "image stream version {version}, only {FORMAT_VERSION} is supported"
                )
            }
            Self::ReservedNotZero => f.write_str("image stream header reserved bytes not zero"),
            Self::Truncated { row } => write!(f, "image stream ends inside row {row}"),
            Self::Corrupt { row } => write!(f, "image stream corrupt in row {row}"),
            Self::TrailingBytes { count } => {
                write!(f, "{count} bytes after the last row of the image stream")
            }
        }
    }
}

impl core::error::Error for CodecError {}

/// Encodes a whole `width` × `height` image (row-major `pixels`) into `out`; returns the stream
/// length. `out` of [`max_encoded_len`] bytes always suffices.
///
/// Uses about 13 KiB of stack (line buffer for [`MAX_WIDTH`] and the model); on the lander
/// prefer [`Encoder`] with a static line buffer.
///
/// # Errors
/// The shape errors of [`ImageHeader::new`], [`CodecError::PixelCountMismatch`],
/// [`CodecError::SampleOutOfRange`], or [`CodecError::OutputFull`] with how far it got.
pub fn encode<S: Sample>(
    pixels: &[S],
    width: usize,
    height: usize,
    bits: u8,
    out: &mut [u8],
) -> Result<usize, CodecError> {
    let header = ImageHeader::new(width, height, bits)?;
    if pixels.len() != header.pixel_count() {
        return Err(CodecError::PixelCountMismatch {
            expected: header.pixel_count(),
            actual: pixels.len(),
        });
    }
    let mut used = header.emit(out)?;
    let mut line = [0u16; line_buffer_len(MAX_WIDTH)];
    let mut encoder = Encoder::new(header, &mut line[..])?;
    for row in pixels.chunks_exact(width) {
        let free = out.get_mut(used..).unwrap_or_default();
        match encoder.encode_row(row, free) {
            Ok(n) => used += n,
            Err(CodecError::OutputFull { rows_done, .. }) => {
                return Err(CodecError::OutputFull {
                    rows_done,
                    bytes_done: used,
                });
            }
            Err(e) => return Err(e),
        }
    }
    Ok(used)
}

/// Decodes a whole stream into `out` (row-major, [`ImageHeader::pixel_count`] samples; read the
/// header first with [`ImageHeader::parse`] to size it) and returns its header.
///
/// Uses about 13 KiB of stack, like [`encode`].
///
/// # Errors
/// The header errors of [`ImageHeader::parse`], [`CodecError::PixelCountMismatch`],
/// [`CodecError::SampleTypeTooNarrow`], [`CodecError::Truncated`], [`CodecError::Corrupt`],
/// or [`CodecError::TrailingBytes`] when bytes follow the last row.
pub fn decode<S: Sample>(input: &[u8], out: &mut [S]) -> Result<ImageHeader, CodecError> {
    let (header, mut rest) = ImageHeader::parse(input)?;
    if out.len() != header.pixel_count() {
        return Err(CodecError::PixelCountMismatch {
            expected: header.pixel_count(),
            actual: out.len(),
        });
    }
    let mut line = [0u16; line_buffer_len(MAX_WIDTH)];
    let mut decoder = Decoder::new(header, &mut line[..])?;
    for row in out.chunks_exact_mut(header.width()) {
        let used = decoder.decode_row(rest, row)?;
        rest = rest.get(used..).unwrap_or_default();
    }
    if rest.is_empty() {
        Ok(header)
    } else {
        Err(CodecError::TrailingBytes { count: rest.len() })
    }
}
