//! The stereo camera pair on the head (paper section 1.1: two 1024 × 1024 CCDs).
//!
//! Images are grey, row-major, one `u16` per pixel holding the sensor's `bits` least significant
//! bits, pixel (0, 0) at the top left (DESIGN section 3). A capture writes into a caller-provided
//! buffer, optionally only a region of interest (used for LED differencing).

use crate::ErrorType;

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CameraSide {
    /// The left camera: the reference camera of every frame.
    Left,
    /// The right camera, at `left_from_right` in the left camera's frame.
    Right,
}

/// The pixel format of both cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageFormat {
    /// Image width in pixels.
    pub width: u16,
    /// Image height in pixels.
    pub height: u16,
    /// Bits per pixel actually used (8 to 16).
    pub bits: u8,
}

impl ImageFormat {
    /// Number of pixels in a full frame.
    pub const fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The largest pixel value, `2^bits − 1` (a saturated pixel).
    pub const fn full_scale(&self) -> u16 {
        if self.bits >= 16 {
            u16::MAX
        } else {
            (1u16 << self.bits) - 1
        }
    }

    /// The whole sensor as a region of interest.
    pub const fn full_frame(&self) -> Roi {
        Roi {
            x: 0,
            y: 0,
            width: self.width,
            height: self.height,
        }
    }
}

/// A rectangular region of interest, pixels, inclusive of `(x, y)`, exclusive of
/// `(x + width, y + height)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    /// Left column.
    pub x: u16,
    /// Top row.
    pub y: u16,
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
}

impl Roi {
    /// Number of pixels in the region.
    pub const fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether the region lies inside an image of `format` and is not empty.
    pub const fn fits(&self, format: &ImageFormat) -> bool {
        self.width > 0
            && self.height > 0
            && self.x as u32 + self.width as u32 <= format.width as u32
            && self.y as u32 + self.height as u32 <= format.height as u32
    }
}

/// A stereo camera pair.
pub trait StereoCamera: ErrorType {
    /// The pixel format of both cameras.
    fn format(&self) -> ImageFormat;

    /// Exposes both cameras at the same instant and reads `roi` of each into `left` and `right`
    /// (row-major, `roi.width` pixels a row).
    ///
    /// Fails with [`ErrorKind::OutOfRange`](crate::ErrorKind::OutOfRange) when `roi` does not fit
    /// the sensor or a buffer is shorter than `roi.pixels()`.
    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), Self::Error>;

    /// Exposes one camera and reads `roi` into `out`; same rules as
    /// [`capture_pair`](Self::capture_pair).
    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), Self::Error>;
}

impl<T: StereoCamera + ?Sized> StereoCamera for &mut T {
    fn format(&self) -> ImageFormat {
        T::format(self)
    }
    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), Self::Error> {
        T::capture_pair(self, roi, left, right)
    }
    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), Self::Error> {
        T::capture(self, side, roi, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_fits_only_inside_the_sensor() {
        let f = ImageFormat {
            width: 1024,
            height: 1024,
            bits: 12,
        };
        assert!(f.full_frame().fits(&f));
        let past = Roi {
            x: 1000,
            y: 0,
            width: 25,
            height: 10,
        };
        assert!(!past.fits(&f));
        let empty = Roi {
            x: 0,
            y: 0,
            width: 0,
            height: 10,
        };
        assert!(!empty.fits(&f));
        let edge = Roi {
            x: 65535,
            y: 65535,
            width: 65535,
            height: 65535,
        };
        assert!(!edge.fits(&f));
    }
}
