//! The one grey image type of the ground segment, with loading and saving.
//!
//! Survey images are 8- or 16-bit grey PNGs (DESIGN section 8); benchmarks bring TIFF, PGM and
//! JPEG too. An image of fewer than 16 significant bits (the 12-bit cameras) is written as a
//! 16-bit PNG with its samples scaled to the full range (shifted left, as the PNG standard asks)
//! and an `sBIT` chunk naming the significant bits; reading such a file shifts back, so a
//! round trip keeps `bits` and every sample. This is the one PNG writer of the project: the
//! simulator's survey, the archive's export and the products all use it. Every stage works on [`GreyImage`]: row-major `u16` samples with the number of
//! significant bits, (0, 0) the centre of the top-left pixel (DESIGN section 3).

use std::path::{Path, PathBuf};

/// Why an image could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The file could not be opened or decoded.
    #[error("cannot read image {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        source: image::ImageError,
    },
    /// The file decoded to a colour image where grey was expected.
    #[error("image {path} is {kind:?}, expected 8- or 16-bit grey")]
    NotGrey {
        /// The file.
        path: PathBuf,
        /// The colour type found.
        kind: image::ColorType,
    },
    /// The file could not be written.
    #[error("cannot write image {path}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        source: image::ImageError,
    },
    /// The PNG encoder failed (an image too large for PNG, ...).
    #[error("cannot encode a {width} × {height} PNG")]
    Encode {
        /// Width of the image.
        width: usize,
        /// Height of the image.
        height: usize,
        /// What the encoder said.
        source: png::EncodingError,
    },
    /// The encoded file could not be written.
    #[error("cannot write {path}")]
    WriteFile {
        /// The file.
        path: PathBuf,
        /// What the file system said.
        source: std::io::Error,
    },
    /// A buffer does not match the stated size.
    #[error("image buffer holds {got} samples, {width} × {height} needs {want}")]
    SizeMismatch {
        /// Stated width.
        width: usize,
        /// Stated height.
        height: usize,
        /// Samples needed.
        want: usize,
        /// Samples given.
        got: usize,
    },
}

/// A grey image: row-major samples, each holding `bits` significant bits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GreyImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Significant bits per sample (8 for 8-bit files, up to 16).
    pub bits: u8,
    /// Samples, `width · height`, row by row from the top.
    pub pixels: Vec<u16>,
}

impl GreyImage {
    /// An image from its samples; fails if the buffer size does not match.
    pub fn from_pixels(
        width: usize,
        height: usize,
        bits: u8,
        pixels: Vec<u16>,
    ) -> Result<Self, ImageError> {
        let want = width * height;
        if pixels.len() != want {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                want,
                got: pixels.len(),
            });
        }
        Ok(Self {
            width,
            height,
            bits,
            pixels,
        })
    }

    /// An all-zero image.
    pub fn zeros(width: usize, height: usize, bits: u8) -> Self {
        Self {
            width,
            height,
            bits,
            pixels: vec![0; width * height],
        }
    }

    /// The sample at column `x`, row `y`, or `None` outside the image.
    pub fn get(&self, x: usize, y: usize) -> Option<u16> {
        (x < self.width && y < self.height).then(|| self.pixels[y * self.width + x])
    }

    /// Row `y` as a slice (panics past the last row, like slice indexing).
    pub fn row(&self, y: usize) -> &[u16] {
        &self.pixels[y * self.width..(y + 1) * self.width]
    }

    /// The largest value a sample can hold.
    pub fn max_value(&self) -> u16 {
        ((1u32 << self.bits.clamp(1, 16)) - 1) as u16
    }

    /// Samples scaled to 0…1 as `f32`, row-major.
    pub fn to_f32(&self) -> Vec<f32> {
        let scale = 1.0 / f32::from(self.max_value());
        self.pixels.iter().map(|&p| f32::from(p) * scale).collect()
    }

    /// Samples reduced to 8 bits (the top 8 significant bits), row-major.
    pub fn to_u8(&self) -> Vec<u8> {
        let shift = self.bits.saturating_sub(8);
        self.pixels
            .iter()
            .map(|&p| (p >> shift).min(255) as u8)
            .collect()
    }

    /// Reads a grey PNG, TIFF, PGM or JPEG (8 or 16 bit). A colour file is an error, not a silent
    /// conversion: survey images are grey by contract.
    pub fn load(path: &Path) -> Result<Self, ImageError> {
        let read_err = |source| ImageError::Read {
            path: path.to_path_buf(),
            source,
        };
        // Read once: decoded by the image crate, its sBIT chunk (if a PNG) read from the same bytes.
        let bytes = std::fs::read(path).map_err(|e| read_err(image::ImageError::IoError(e)))?;
        let decoded = image::ImageReader::new(std::io::Cursor::new(&bytes))
            .with_guessed_format()
            .map_err(|e| read_err(image::ImageError::IoError(e)))?
            .decode()
            .map_err(read_err)?;
        let (width, height) = (decoded.width() as usize, decoded.height() as usize);
        match decoded {
            image::DynamicImage::ImageLuma8(img) => Ok(Self {
                width,
                height,
                bits: 8,
                pixels: img.into_raw().into_iter().map(u16::from).collect(),
            }),
            image::DynamicImage::ImageLuma16(img) => {
                let mut image = Self {
                    width,
                    height,
                    bits: 16,
                    pixels: img.into_raw(),
                };
                if let Some(bits) = png_significant_bits(&bytes) {
                    let shift = 16 - u32::from(bits);
                    image.pixels.iter_mut().for_each(|p| *p >>= shift);
                    image.bits = bits;
                }
                Ok(image)
            }
            other => Err(ImageError::NotGrey {
                path: path.to_path_buf(),
                kind: other.color(),
            }),
        }
    }

    /// The image as a grey PNG file in memory: 8-bit when `bits <= 8`, else 16-bit with the
    /// samples scaled to the full range and an `sBIT` chunk when `bits < 16` (module docs).
    pub fn encode_png(&self) -> Result<Vec<u8>, ImageError> {
        let encode_err = |source| ImageError::Encode {
            width: self.width,
            height: self.height,
            source,
        };
        let too_big = |_| encode_err(png::EncodingError::LimitsExceeded);
        let w = u32::try_from(self.width).map_err(too_big)?;
        let h = u32::try_from(self.height).map_err(too_big)?;
        let bits = self.bits.clamp(1, 16);
        let (depth, data): (png::BitDepth, Vec<u8>) = if bits <= 8 {
            let data = self.pixels.iter().map(|&p| p.min(255) as u8).collect();
            (png::BitDepth::Eight, data)
        } else {
            let shift = 16 - u32::from(bits);
            let data = self
                .pixels
                .iter()
                .flat_map(|&p| (p.min(self.max_value()) << shift).to_be_bytes())
                .collect();
            (png::BitDepth::Sixteen, data)
        };
        let mut out = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut out, w, h);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(depth);
            let mut writer = encoder.write_header().map_err(encode_err)?;
            if (9..16).contains(&bits) {
                writer
                    .write_chunk(png::chunk::sBIT, &[bits])
                    .map_err(encode_err)?;
            }
            writer.write_image_data(&data).map_err(encode_err)?;
            writer.finish().map_err(encode_err)?;
        }
        Ok(out)
    }

    /// Writes the image as a grey PNG file ([`encode_png`](Self::encode_png)).
    pub fn save_png(&self, path: &Path) -> Result<(), ImageError> {
        let bytes = self.encode_png()?;
        std::fs::write(path, bytes).map_err(|source| ImageError::WriteFile {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// The significant bits a 16-bit PNG's `sBIT` chunk names, when it names fewer than 16; `None`
/// for bytes that are not a PNG or have no such chunk (the caller has decoded them already, so
/// an unreadable header here leaves the samples as decoded).
fn png_significant_bits(bytes: &[u8]) -> Option<u8> {
    let reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .ok()?;
    let info = reader.info();
    if info.bit_depth != png::BitDepth::Sixteen {
        return None;
    }
    let bits = *info.sbit.as_ref()?.first()?;
    (9..16).contains(&bits).then_some(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_keeps_8_and_16_bit_samples() {
        let dir = tempfile::tempdir().unwrap();
        for bits in [8u8, 16] {
            let max = if bits == 8 { 255u32 } else { 65535 };
            let pixels: Vec<u16> = (0..35u32)
                .map(|i| ((i * 7919) % (max + 1)) as u16)
                .collect();
            let img = GreyImage::from_pixels(7, 5, bits, pixels).unwrap();
            let path = dir.path().join(format!("t{bits}.png"));
            img.save_png(&path).unwrap();
            assert_eq!(GreyImage::load(&path).unwrap(), img);
        }
    }

    #[test]
    fn a_12_bit_image_is_written_full_range_with_sbit_and_read_back_as_12_bit() {
        let dir = tempfile::tempdir().unwrap();
        let pixels: Vec<u16> = (0..35u32).map(|i| ((i * 2963) % 4096) as u16).collect();
        let img = GreyImage::from_pixels(7, 5, 12, pixels).unwrap();
        let path = dir.path().join("t12.png");
        img.save_png(&path).unwrap();
        // Another reader (the image crate) sees the samples at the full 16-bit scale.
        let other = image::open(&path).unwrap().into_luma16();
        let expected: Vec<u16> = img.pixels.iter().map(|&p| p << 4).collect();
        assert_eq!(other.into_raw(), expected);
        assert_eq!(
            png_significant_bits(&std::fs::read(&path).unwrap()),
            Some(12)
        );
        assert_eq!(GreyImage::load(&path).unwrap(), img);
    }

    #[test]
    fn colour_file_is_rejected_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rgb.png");
        image::save_buffer(&path, &[0u8; 12], 2, 2, image::ExtendedColorType::Rgb8).unwrap();
        let err = GreyImage::load(&path).unwrap_err().to_string();
        assert!(err.contains("rgb.png") && err.contains("grey"), "{err}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = GreyImage::load(Path::new("/nonexistent/x.png")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.png"));
    }

    #[test]
    fn size_mismatch_is_an_error() {
        assert!(GreyImage::from_pixels(3, 3, 8, vec![0; 8]).is_err());
    }
}
