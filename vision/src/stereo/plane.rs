//! The matchers' working form of an image: intensities as `f32` in [0, 1], whatever the bit depth
//! of the [`GreyImage`] they came from, so that penalties and thresholds mean the same for 8- and
//! 16-bit pairs.

use formats::image::GreyImage;

/// Row-major `f32` intensities in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct IntensityPlane {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl IntensityPlane {
    /// Intensities of a grey image scaled by its largest sample value.
    pub fn from_grey(image: &GreyImage) -> Self {
        Self {
            width: image.width,
            height: image.height,
            values: image.to_f32(),
        }
    }

    /// A plane from a function of the pixel position (u, v).
    #[cfg(test)]
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> f32) -> Self {
        let values = (0..height)
            .flat_map(|v| (0..width).map(move |u| (u, v)))
            .map(|(u, v)| f(u, v))
            .collect();
        Self {
            width,
            height,
            values,
        }
    }

    /// The plane mirrored left to right: matching the mirrored right image against the mirrored
    /// left one gives the right image's disparities with the same sign convention.
    pub fn mirrored(&self) -> Self {
        let values = self
            .values
            .chunks_exact(self.width)
            .flat_map(|row| row.iter().rev().copied())
            .collect();
        Self {
            width: self.width,
            height: self.height,
            values,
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

    /// One row.
    pub fn row(&self, v: usize) -> &[f32] {
        &self.values[v * self.width..(v + 1) * self.width]
    }

    /// The value at (u, v) with coordinates clamped into the plane (replicated border).
    pub fn at_clamped(&self, u: isize, v: isize) -> f32 {
        let u = u.clamp(0, self.width as isize - 1) as usize;
        let v = v.clamp(0, self.height as isize - 1) as usize;
        self.values[v * self.width + u]
    }
}

/// Mirrors each row of a row-major raster in place.
pub fn mirror_rows(width: usize, values: &mut [f32]) {
    for row in values.chunks_exact_mut(width) {
        row.reverse();
    }
}
