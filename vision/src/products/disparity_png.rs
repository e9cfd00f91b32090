//! Disparity maps as 8-bit PNGs for viewing (the `disparity/` products of `ground dem`).
//!
//! Scale: the finite disparities' range `[min, max]` maps linearly to grey 1…255
//! (`1 + round(254 · (d − min) / (max − min))`, all 255 when `max == min`); unknown (NaN)
//! pixels are 0. The range is returned so a caller can print or store it as the legend; the
//! float32 TIFF ([`crate::stereo::DisparityMap::write_tiff`]) stays the quantitative product.

use std::path::Path;

use super::ProductError;
use crate::stereo::DisparityMap;
use formats::image::GreyImage;

/// The disparity range a PNG's grey levels 1 and 255 stand for, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityRange {
    /// Disparity shown as grey 1.
    pub min: f32,
    /// Disparity shown as grey 255.
    pub max: f32,
}

/// The 8-bit view of a disparity map and its range; `None` range when no pixel is known (then
/// the image is all 0).
pub fn disparity_png(map: &DisparityMap) -> (GreyImage, Option<DisparityRange>) {
    let values = map.values();
    let (min, max) = values
        .iter()
        .filter(|d| d.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &d| {
            (lo.min(d), hi.max(d))
        });
    let range = (min <= max).then_some(DisparityRange { min, max });
    let span = f64::from(max) - f64::from(min);
    let pixels = values
        .iter()
        .map(|&d| {
            if !d.is_finite() {
                0
            } else if span <= 0.0 {
                255
            } else {
                1 + (254.0 * (f64::from(d) - f64::from(min)) / span).round() as u16
            }
        })
        .collect();
    (
        GreyImage {
            width: map.width(),
            height: map.height(),
            bits: 8,
            pixels,
        },
        range,
    )
}

/// Writes [`disparity_png`] of `map` to `path`, returning the range grey 1…255 stands for.
pub fn write_disparity_png(
    path: &Path,
    map: &DisparityMap,
) -> Result<Option<DisparityRange>, ProductError> {
    let (image, range) = disparity_png(map);
    image.save_png(path)?;
    Ok(range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disparity_png_maps_range_to_1_255_and_nan_to_0() {
        let map = DisparityMap::new(4, 1, vec![-10.0, f32::NAN, 30.0, 10.0]).unwrap();
        let (img, range) = disparity_png(&map);
        assert_eq!(img.pixels, vec![1, 0, 255, 128]);
        assert_eq!(
            range,
            Some(DisparityRange {
                min: -10.0,
                max: 30.0
            })
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        write_disparity_png(&path, &map).unwrap();
        assert_eq!(GreyImage::load(&path).unwrap(), img);
    }

    #[test]
    fn all_unknown_disparity_is_black_with_no_range() {
        let (img, range) = disparity_png(&DisparityMap::unknown(3, 2));
        assert!(img.pixels.iter().all(|&p| p == 0));
        assert_eq!(range, None);
    }
}
