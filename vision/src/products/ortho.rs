//! The orthophoto: each valid DEM cell's ground point sampled in the survey image that sees it
//! best.
//!
//! For every cell with a height, its point `P = (x, y, z)` of S (cell centre, DEM height) is
//! projected into both images of every pair at the pair's encoder angles. Among the views where
//! `P` lands inside the image (bilinear support), faces the camera (the DEM normal, from Horn's
//! slopes, at more than [`MIN_COS_INCIDENCE`] to the view ray) and is not occluded, the one with
//! the smallest ground footprint `range² / cos(incidence)` wins (the finest, most frontal view).
//! Occlusion is checked by marching the ray from `P` towards the camera over the DEM at one-cell
//! steps (bilinear heights, unseen cells never occlude) until the ray rises above the DEM's
//! highest cell; the ray is blocked where the terrain is more than
//! [`OrthoOptions::occlusion_margin_m`] above it. Cells no view sees, and unseen cells, are 0.
//!
//! Pairs are processed one at a time (only one pair's images in memory), rows in parallel.

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use rayon::prelude::*;

use super::ProductError;
use super::hillshade::horn_slopes;
use formats::dem_raster::ElevationMap;
use formats::head::{CameraIntrinsics, HeadModel};
use formats::image::GreyImage;
use formats::survey::{Survey, SurveyPair};

/// Views more grazing than this (cosine between surface normal and view ray) are not used.
pub const MIN_COS_INCIDENCE: f64 = 0.05;
/// Occlusion march starts this many cells away from the point (its own slope is no occluder).
const OCCLUSION_START_CELLS: f64 = 1.5;

/// Options of [`orthophoto`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthoOptions {
    /// Check each chosen view's ray against the DEM (false: nearest in-image view only).
    pub occlusion_check: bool,
    /// How far the DEM must rise above a ray to block it, metres (absorbs DEM noise).
    pub occlusion_margin_m: f64,
}

impl Default for OrthoOptions {
    fn default() -> Self {
        Self {
            occlusion_check: true,
            occlusion_margin_m: 0.02,
        }
    }
}

/// The orthophoto of `dem` from `survey`'s pairs with the calibration `head`, one pixel per
/// cell (north-up like the DEM), with the bit depth of the survey images. `load` gives a pair's
/// (left, right) images, e.g. `|p| Ok(survey.load_images(p)?)`; see the module docs for the
/// view choice.
pub fn orthophoto<F>(
    dem: &ElevationMap,
    survey: &Survey,
    head: &HeadModel,
    mut load: F,
    options: &OrthoOptions,
) -> Result<GreyImage, ProductError>
where
    F: FnMut(&SurveyPair) -> Result<(GreyImage, GreyImage), ProductError>,
{
    if !(options.occlusion_margin_m.is_finite() && options.occlusion_margin_m >= 0.0) {
        return Err(ProductError::BadOption {
            name: "occlusion_margin_m",
            value: options.occlusion_margin_m,
            why: "must be a finite non-negative distance",
        });
    }
    let grid = *dem.grid();
    let (w, h) = (grid.width, grid.height);
    let heights = dem.heights();
    let z_top = heights
        .iter()
        .filter(|z| z.is_finite())
        .fold(f64::NEG_INFINITY, |m, &z| m.max(f64::from(z)));
    let mut best = vec![f64::INFINITY; w * h];
    let mut value = vec![0u16; w * h];
    let mut bits = 8u8;
    for pair in survey.pairs() {
        let (left, right) = load(pair)?;
        bits = left.bits;
        let views = [
            (head.site_from_left(pair.pan_rad, pair.tilt_rad), &left),
            (head.site_from_right(pair.pan_rad, pair.tilt_rad), &right),
        ];
        for (site_from_cam, image) in views {
            let view = View {
                cam_from_site: site_from_cam.inverse(),
                centre: Point3::from(site_from_cam.translation.vector),
                camera: &head.camera,
                image,
            };
            best.par_chunks_mut(w)
                .zip(value.par_chunks_mut(w))
                .enumerate()
                .for_each(|(row, (best_row, value_row))| {
                    for col in 0..w {
                        let z = heights[row * w + col];
                        if !z.is_finite() {
                            continue;
                        }
                        let (x, y) = grid.cell_centre(col, row);
                        let p = Point3::new(x, y, f64::from(z));
                        let (dz_dx, dz_dy) = horn_slopes(heights, w, h, col, row, grid.cell_m);
                        let normal = Vector3::new(-dz_dx, -dz_dy, 1.0).normalize();
                        let Some((score, pixel)) = view.score(&p, &normal) else {
                            continue;
                        };
                        if score >= best_row[col] {
                            continue;
                        }
                        if options.occlusion_check
                            && occluded(dem, &p, &view.centre, z_top, options.occlusion_margin_m)
                        {
                            continue;
                        }
                        best_row[col] = score;
                        value_row[col] = bilinear(view.image, &pixel);
                    }
                });
        }
    }
    Ok(GreyImage {
        width: w,
        height: h,
        bits,
        pixels: value,
    })
}

/// [`orthophoto`] with the survey's own image loader and default options.
pub fn orthophoto_from_survey(
    dem: &ElevationMap,
    survey: &Survey,
    head: &HeadModel,
) -> Result<GreyImage, ProductError> {
    orthophoto(
        dem,
        survey,
        head,
        |p| Ok(survey.load_images(p)?),
        &OrthoOptions::default(),
    )
}

/// One camera at one pose with its image.
struct View<'a> {
    cam_from_site: Isometry3<f64>,
    centre: Point3<f64>,
    camera: &'a CameraIntrinsics,
    image: &'a GreyImage,
}

impl View<'_> {
    /// Footprint score (smaller is better) and pixel of `p`, or `None` when it is not usable.
    fn score(&self, p: &Point3<f64>, normal: &Vector3<f64>) -> Option<(f64, Point2<f64>)> {
        let pixel = self.camera.project(&(self.cam_from_site * p))?;
        let (iw, ih) = (self.image.width as f64, self.image.height as f64);
        if !(pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x <= iw - 1.0 && pixel.y <= ih - 1.0) {
            return None;
        }
        let to_cam = self.centre - p;
        let range = to_cam.norm();
        let cos = normal.dot(&to_cam) / range;
        (cos > MIN_COS_INCIDENCE).then(|| (range * range / cos, pixel))
    }
}

/// Whether the DEM rises more than `margin` above the segment from `p` towards `centre`.
fn occluded(
    dem: &ElevationMap,
    p: &Point3<f64>,
    centre: &Point3<f64>,
    z_top: f64,
    margin: f64,
) -> bool {
    let cell = dem.grid().cell_m;
    let d = centre - p;
    let horizontal = d.x.hypot(d.y);
    if horizontal <= cell {
        return false;
    }
    let steps = (horizontal / cell).ceil() as usize;
    let start = OCCLUSION_START_CELLS.ceil() as usize;
    for k in start..steps {
        let t = k as f64 * cell / horizontal;
        let q = p + d * t;
        if q.z > z_top + margin {
            return false;
        }
        let ground = dem.height_bilinear(q.x, q.y);
        if ground.is_finite() && ground > q.z + margin {
            return true;
        }
    }
    false
}

/// Bilinear sample of `image` at `pixel` (inside `[0, w−1] × [0, h−1]`), rounded.
fn bilinear(image: &GreyImage, pixel: &Point2<f64>) -> u16 {
    let (w, h) = (image.width, image.height);
    let x0 = (pixel.x.floor() as usize).min(w.saturating_sub(2));
    let y0 = (pixel.y.floor() as usize).min(h.saturating_sub(2));
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (pixel.x - x0 as f64, pixel.y - y0 as f64);
    let at = |x: usize, y: usize| f64::from(image.pixels[y * w + x]);
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    (top * (1.0 - fy) + bottom * fy)
        .round()
        .clamp(0.0, f64::from(u16::MAX)) as u16
}
