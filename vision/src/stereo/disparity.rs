//! Disparity maps and their float32 TIFF files.
//!
//! A [`DisparityMap`] holds a disparity in pixels per pixel, NaN where no disparity is known, and is
//! stored as a single-band float32 TIFF so that any benchmark tool can read it.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use tiff::decoder::{Decoder, DecodingResult};
use tiff::encoder::{TiffEncoder, colortype};

use super::StereoError;

/// Disparity in pixels for each pixel of a rectified image, NaN where it is unknown (occluded,
/// ambiguous or outside the search range). For the left image, the match of (u, v) is
/// (u − d, v) in the right image; for the right image, the match of (u, v) is (u + d, v).
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl DisparityMap {
    /// Wraps row-major disparities; fails when the count is not `width * height`.
    pub fn new(width: usize, height: usize, values: Vec<f32>) -> Result<Self, StereoError> {
        check_size(width, height, values.len())?;
        Ok(Self {
            width,
            height,
            values,
        })
    }

    /// A map of the given size with every pixel unknown.
    pub fn unknown(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            values: vec![f32::NAN; width * height],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// All disparities, row-major, NaN where unknown.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// All disparities, mutable.
    pub fn values_mut(&mut self) -> &mut [f32] {
        &mut self.values
    }

    /// The disparity at (u, v), NaN when unknown.
    pub fn at(&self, u: usize, v: usize) -> f32 {
        self.values[v * self.width + u]
    }

    /// Share of pixels with a known disparity.
    pub fn density(&self) -> f64 {
        let known = self.values.iter().filter(|d| d.is_finite()).count();
        known as f64 / self.values.len().max(1) as f64
    }

    /// Writes a single-band float32 TIFF with NaN where unknown.
    pub fn write_tiff(&self, path: &Path) -> Result<(), StereoError> {
        let file = File::create(path).map_err(|source| StereoError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let tiff_error = |source| StereoError::Tiff {
            path: path.display().to_string(),
            source,
        };
        let mut encoder = TiffEncoder::new(BufWriter::new(file)).map_err(tiff_error)?;
        encoder
            .write_image::<colortype::Gray32Float>(
                self.width as u32,
                self.height as u32,
                &self.values,
            )
            .map_err(tiff_error)
    }

    /// Reads a single-band float32 TIFF (as written by [`DisparityMap::write_tiff`], or a
    /// benchmark's ground truth).
    pub fn read_tiff(path: &Path) -> Result<Self, StereoError> {
        let file = File::open(path).map_err(|source| StereoError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let tiff_error = |source| StereoError::Tiff {
            path: path.display().to_string(),
            source,
        };
        let mut decoder = Decoder::new(BufReader::new(file)).map_err(tiff_error)?;
        let (width, height) = decoder.dimensions().map_err(tiff_error)?;
        let values = match decoder.read_image().map_err(tiff_error)? {
            DecodingResult::F32(v) => v,
            _ => {
                return Err(StereoError::NotFloat32 {
                    path: path.display().to_string(),
                });
            }
        };
        Self::new(width as usize, height as usize, values)
    }
}

fn check_size(width: usize, height: usize, found: usize) -> Result<(), StereoError> {
    if width == 0 || height == 0 {
        return Err(StereoError::EmptyImage);
    }
    if found != width * height {
        return Err(StereoError::SizeMismatch {
            what: "pixel buffer",
            expected: width * height,
            found,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disparity_tiff_round_trips_with_nan() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.tif");
        let map = DisparityMap::new(3, 2, vec![1.5, f32::NAN, -2.0, 0.0, 7.25, f32::NAN]).unwrap();
        map.write_tiff(&path).unwrap();
        let back = DisparityMap::read_tiff(&path).unwrap();
        assert_eq!(back.width(), 3);
        assert_eq!(back.values()[0], 1.5);
        assert!(back.values()[1].is_nan());
        assert_eq!(back.values()[4], 7.25);
    }

    #[test]
    fn rejects_wrong_pixel_count() {
        assert!(matches!(
            DisparityMap::new(4, 4, vec![0.0; 15]),
            Err(StereoError::SizeMismatch { .. })
        ));
        assert!(matches!(
            DisparityMap::new(0, 4, vec![]),
            Err(StereoError::EmptyImage)
        ));
    }
}
