//! The one grey image type of the ground segment, with loading and saving.
//!
//! Survey images are 8- or 16-bit grey PNGs (DESIGN section 8); benchmarks bring TIFF, PGM and
//! JPEG too. Every stage works on [`GreyImage`]: row-major `u16` samples with the number of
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
        let decoded = image::ImageReader::open(path)
            .map_err(|e| read_err(image::ImageError::IoError(e)))?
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
            image::DynamicImage::ImageLuma16(img) => Ok(Self {
                width,
                height,
                bits: 16,
                pixels: img.into_raw(),
            }),
            other => Err(ImageError::NotGrey {
                path: path.to_path_buf(),
                kind: other.color(),
            }),
        }
    }

    /// Writes an 8-bit grey PNG when `bits <= 8`, else a 16-bit one (samples as stored).
    pub fn save_png(&self, path: &Path) -> Result<(), ImageError> {
        let write_err = |source| ImageError::Write {
            path: path.to_path_buf(),
            source,
        };
        let (w, h) = (self.width as u32, self.height as u32);
        if self.bits <= 8 {
            let raw: Vec<u8> = self.pixels.iter().map(|&p| p.min(255) as u8).collect();
            image::save_buffer(path, &raw, w, h, image::ExtendedColorType::L8).map_err(write_err)
        } else {
            let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
                w,
                h,
                self.pixels.clone(),
            )
            .ok_or(ImageError::SizeMismatch {
                width: self.width,
                height: self.height,
                want: self.width * self.height,
                got: self.pixels.len(),
            })?;
            buf.save(path).map_err(write_err)
        }
    }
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
