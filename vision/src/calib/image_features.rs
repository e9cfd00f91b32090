//! One image ready for matching (its samples and described Harris corners), and the two ways the
//! calibration searches for a corner's partner: a window around a predicted position, and a band
//! around the epipolar line once the epipolar geometry is known.

use nalgebra::{Matrix3, Point2};

use super::harris::{HarrisConfig, detect_corners};
use super::ncc::{
    Features, Match, MatchConfig, PredictedWindow, Samples, SearchRegion, match_features,
};
use formats::image::GreyImage;

/// An image's samples (scaled to 0…1) with its described corners.
#[derive(Clone, Debug)]
pub struct ImageFeatures {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major samples.
    pub pixels: Vec<f32>,
    /// Described Harris corners.
    pub features: Features,
}

impl ImageFeatures {
    /// Detects and describes the corners of a grey image.
    pub fn new(image: &GreyImage, config: &HarrisConfig) -> ImageFeatures {
        Self::from_samples(image.to_f32(), image.width, image.height, config)
    }

    /// The same from samples already scaled.
    pub fn from_samples(
        pixels: Vec<f32>,
        width: usize,
        height: usize,
        config: &HarrisConfig,
    ) -> ImageFeatures {
        let corners = detect_corners(&pixels, width, height, config);
        let samples = Samples {
            width,
            height,
            pixels: &pixels,
        };
        let features = Features::new(&samples, &corners);
        ImageFeatures {
            width,
            height,
            pixels,
            features,
        }
    }

    /// The samples as a borrowed view.
    pub fn samples(&self) -> Samples<'_> {
        Samples {
            width: self.width,
            height: self.height,
            pixels: &self.pixels,
        }
    }

    /// Matches this image's corners into `other` inside a window of half-sizes `(half_u,
    /// half_v)` around `predict`'s position.
    pub fn match_predicted<P>(
        &self,
        other: &ImageFeatures,
        predict: P,
        half_u: f64,
        half_v: f64,
        config: &MatchConfig,
    ) -> Vec<Match>
    where
        P: Fn(&Point2<f64>) -> Option<Point2<f64>> + Sync,
    {
        let region = PredictedWindow {
            predict,
            half_u,
            half_v,
        };
        match_features(
            &self.features,
            &other.features,
            &other.samples(),
            &region,
            config,
        )
    }

    /// Matches this (left) image's corners into the `other` (right) image within `band_px` of the
    /// epipolar line of `m_leftᵀ F m_right = 0`, and within `half_u` columns of `offset_u` from
    /// the left position.
    pub fn match_epipolar(
        &self,
        other: &ImageFeatures,
        f: &Matrix3<f64>,
        band_px: f64,
        offset_u: f64,
        half_u: f64,
        config: &MatchConfig,
    ) -> Vec<Match> {
        let region = EpipolarBand {
            f: *f,
            band_px,
            offset_u,
            half_u,
        };
        match_features(
            &self.features,
            &other.features,
            &other.samples(),
            &region,
            config,
        )
    }
}

/// Candidates near the epipolar line, within a column range.
struct EpipolarBand {
    f: Matrix3<f64>,
    band_px: f64,
    offset_u: f64,
    half_u: f64,
}

impl EpipolarBand {
    /// The line in the right image, normalised so (a, b) is a unit vector.
    fn line(&self, left: &Point2<f64>) -> Option<nalgebra::Vector3<f64>> {
        let l = self.f.transpose() * left.to_homogeneous();
        let n = l.xy().norm();
        (n > 1e-300).then(|| l / n)
    }
}

impl SearchRegion for EpipolarBand {
    fn bounds(&self, a: &Point2<f64>) -> Option<[f64; 4]> {
        let l = self.line(a)?;
        let (u0, u1) = (
            a.x + self.offset_u - self.half_u,
            a.x + self.offset_u + self.half_u,
        );
        // v on the line at both ends of the column range (a nearly horizontal line).
        if l.y.abs() < 1e-3 {
            return None;
        }
        let v_at = |u: f64| -(l.x * u + l.z) / l.y;
        let (va, vb) = (v_at(u0), v_at(u1));
        let slack = self.band_px / l.y.abs();
        Some([u0, u1, va.min(vb) - slack, va.max(vb) + slack])
    }

    fn admits(&self, a: &Point2<f64>, b: &Point2<f64>) -> bool {
        self.line(a)
            .is_some_and(|l| l.dot(&b.to_homogeneous()).abs() <= self.band_px)
            && (b.x - a.x - self.offset_u).abs() <= self.half_u
    }
}
