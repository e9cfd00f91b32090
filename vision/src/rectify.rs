//! Rectification of a stereo pair and the ground-plane transform (paper, section 3.1).
//!
//! **Rectification** (Fusiello, Trucco and Verri, "A compact algorithm for rectification of
//! stereo pairs", MVA 2000): both cameras are turned, about their centres, to one orientation
//! whose x axis is the baseline, so that epipolar lines become image rows. Each rectified camera
//! keeps the focal length of the original and its own principal point, chosen so that the
//! original optical axis stays at the image centre; with the head's fixed toe-in that keeps the
//! paper's convention, in which the vergence point has zero disparity and disparities run from
//! about −100 px (20 m) to 500 px (1.9 m).
//!
//! **Ground-plane transform**: the disparity of the plane z = 0 of S is an affine function of the
//! rectified left pixel, `d_plane(u, v) = a u + b v + c`. Resampling the right image at
//! `u (1 − a) − b v − c` instead of `u` gives that plane zero disparity, so the search range only
//! has to cover the relief. A residual disparity d′ found on the transformed pair maps back to
//! the rectified one by `d = d_plane(u, v) + (1 − a) d′`.
//!
//! Convention: left pixel (u, v) and right pixel (u − d, v) see the same point.

use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Vector3};
use rayon::prelude::*;

use formats::head::{CameraIntrinsics, HeadModel};
use formats::image::GreyImage;

/// Why a pair cannot be rectified.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RectifyError {
    /// The baseline is zero or not finite.
    #[error("baseline {0} m cannot be rectified (needs a finite, non-zero camera separation)")]
    DegenerateBaseline(f64),
    /// The baseline runs along the optical axis, so no rectifying rotation keeps the view.
    #[error("baseline is nearly parallel to the optical axis: the pair cannot be rectified")]
    BaselineAlongView,
    /// An image does not have the size of the camera.
    #[error("image is {got_w}x{got_h} but the camera is {want_w}x{want_h}")]
    ImageSize {
        /// Image width.
        got_w: usize,
        /// Image height.
        got_h: usize,
        /// Camera width.
        want_w: u32,
        /// Camera height.
        want_h: u32,
    },
    /// The ground plane is seen edge-on or from below; no transform gives it zero disparity.
    #[error("the plane z = 0 is not below the cameras (height {0} m)")]
    PlaneNotBelow(f64),
}

/// The rectifying rotations and the rectified cameras of one stereo head.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoRectification {
    /// The original camera (both cameras share it).
    pub camera: CameraIntrinsics,
    /// Rectified left camera: focal length f in both axes.
    pub left: CameraIntrinsics,
    /// Rectified right camera: same f and cy as the left, its own cx.
    pub right: CameraIntrinsics,
    /// Rotation from the original left camera frame to the rectified one.
    pub rect_from_left: Rotation3<f64>,
    /// Rotation from the original right camera frame to the rectified one (the same rectified
    /// orientation, expressed from the right camera).
    pub rect_from_right: Rotation3<f64>,
    /// Distance between the camera centres, metres.
    pub baseline_m: f64,
}

impl StereoRectification {
    /// Rectifying rotations for a head whose right camera sits at `left_from_right`.
    pub fn new(
        camera: &CameraIntrinsics,
        left_from_right: &Isometry3<f64>,
    ) -> Result<Self, RectifyError> {
        let baseline = left_from_right.translation.vector;
        let b = baseline.norm();
        if !b.is_finite() || b < 1e-9 {
            return Err(RectifyError::DegenerateBaseline(b));
        }
        // Rows of rect_from_left: new x along the baseline, new y perpendicular to it and to the
        // mean optical axis, new z completing the frame (Fusiello's construction).
        let x = baseline / b;
        let right_axis = left_from_right.rotation * Vector3::z();
        let mean_axis = (Vector3::z() + right_axis).normalize();
        let y = mean_axis.cross(&x);
        if y.norm() < 1e-6 {
            return Err(RectifyError::BaselineAlongView);
        }
        let y = y.normalize();
        let z = x.cross(&y);
        let rect_from_left = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            x.transpose(),
            y.transpose(),
            z.transpose(),
        ]));
        let rect_from_right = rect_from_left * left_from_right.rotation.to_rotation_matrix();
        let f = 0.5 * (camera.fx + camera.fy);
        // Where each original optical axis lands with the principal point at the origin.
        let axis_at = |r: &Rotation3<f64>| {
            let a = r * Vector3::z();
            Point2::new(f * a.x / a.z, f * a.y / a.z)
        };
        let (al, ar) = (axis_at(&rect_from_left), axis_at(&rect_from_right));
        let (cu, cv) = (
            0.5 * (f64::from(camera.width) - 1.0),
            0.5 * (f64::from(camera.height) - 1.0),
        );
        let cy = cv - 0.5 * (al.y + ar.y);
        let rectified = |cx: f64| CameraIntrinsics {
            fx: f,
            fy: f,
            cx,
            cy,
            ..*camera
        };
        Ok(Self {
            camera: *camera,
            left: rectified(cu - al.x),
            right: rectified(cu - ar.x),
            rect_from_left,
            rect_from_right,
            baseline_m: b,
        })
    }

    /// Disparity of a point given in the rectified left frame.
    pub fn disparity_of(&self, p_rect: &Point3<f64>) -> f64 {
        self.left.fx * self.baseline_m / p_rect.z + (self.left.cx - self.right.cx)
    }

    /// The point, in the rectified left frame, seen at rectified left pixel (u, v) with
    /// disparity d (`None` at or beyond infinity).
    pub fn triangulate(&self, u: f64, v: f64, d: f64) -> Option<Point3<f64>> {
        let d_inf = d - (self.left.cx - self.right.cx);
        if d_inf <= 0.0 || !d_inf.is_finite() {
            return None;
        }
        let z = self.left.fx * self.baseline_m / d_inf;
        Some(Point3::new(
            (u - self.left.cx) * z / self.left.fx,
            (v - self.left.cy) * z / self.left.fy,
            z,
        ))
    }

    /// Original left pixel of a rectified left pixel.
    pub fn left_original(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        let ray = self.rect_from_left.inverse() * ray_of(&self.left, p);
        self.camera.project(&Point3::from(ray))
    }

    /// Original right pixel of a rectified right pixel.
    pub fn right_original(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        let ray = self.rect_from_right.inverse() * ray_of(&self.right, p);
        self.camera.project(&Point3::from(ray))
    }

    /// Rectified left pixel of an original left pixel.
    pub fn left_rectified(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        let ray = self.rect_from_left * ray_of(&self.camera, p);
        self.left.project(&Point3::from(ray))
    }

    /// Rectified right pixel of an original right pixel.
    pub fn right_rectified(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        let ray = self.rect_from_right * ray_of(&self.camera, p);
        self.right.project(&Point3::from(ray))
    }

    /// Resamples the left image into the rectified left camera (bilinear; 0 outside).
    pub fn rectify_left(&self, image: &GreyImage) -> Result<GreyImage, RectifyError> {
        self.check_size(image)?;
        Ok(resample(image, |u, v| {
            self.left_original(&Point2::new(u, v))
        }))
    }

    /// Resamples the right image into the rectified right camera and, when `warp` is given,
    /// applies the ground-plane transform in the same pass (one interpolation only).
    pub fn rectify_right(
        &self,
        image: &GreyImage,
        warp: Option<&GroundPlaneWarp>,
    ) -> Result<GreyImage, RectifyError> {
        self.check_size(image)?;
        Ok(resample(image, |u, v| {
            let u_rect = warp.map_or(u, |w| w.rectified_right_u(u, v));
            self.right_original(&Point2::new(u_rect, v))
        }))
    }

    fn check_size(&self, image: &GreyImage) -> Result<(), RectifyError> {
        if image.width != self.camera.width as usize || image.height != self.camera.height as usize
        {
            return Err(RectifyError::ImageSize {
                got_w: image.width,
                got_h: image.height,
                want_w: self.camera.width,
                want_h: self.camera.height,
            });
        }
        Ok(())
    }
}

/// The ground-plane transform of one pair: the disparity of the plane z = 0 of S over the
/// rectified left image, `d_plane(u, v) = a u + b v + c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlaneWarp {
    /// Change of plane disparity per rectified column.
    pub a: f64,
    /// Change of plane disparity per rectified row.
    pub b: f64,
    /// Plane disparity at pixel (0, 0).
    pub c: f64,
}

impl GroundPlaneWarp {
    /// The transform for the plane z = `plane_z` of S, for a pair whose original left camera sits
    /// at `site_from_left`.
    pub fn new(
        rect: &StereoRectification,
        site_from_left: &Isometry3<f64>,
        plane_z: f64,
    ) -> Result<Self, RectifyError> {
        // The plane n · X = h in the rectified left frame (origin at the left centre).
        let site_from_rect_rotation =
            site_from_left.rotation.to_rotation_matrix() * rect.rect_from_left.inverse();
        let n = site_from_rect_rotation.inverse() * Vector3::z();
        let h = plane_z - site_from_left.translation.vector.z;
        if h >= -1e-9 {
            return Err(RectifyError::PlaneNotBelow(-h));
        }
        // d = f B (n · K⁻¹ p) / h + (cxL − cxR), affine in (u, v).
        let (f, cx, cy) = (rect.left.fx, rect.left.cx, rect.left.cy);
        let k = rect.baseline_m / h;
        let a = k * n.x;
        let b = k * n.y;
        let c = k * (f * n.z - n.x * cx - n.y * cy) + (rect.left.cx - rect.right.cx);
        Ok(Self { a, b, c })
    }

    /// Disparity of the plane at rectified left pixel (u, v).
    pub fn plane_disparity(&self, u: f64, v: f64) -> f64 {
        self.a * u + self.b * v + self.c
    }

    /// Column of the rectified right image that the transformed right image shows at (u, v).
    pub fn rectified_right_u(&self, u: f64, v: f64) -> f64 {
        u * (1.0 - self.a) - self.b * v - self.c
    }

    /// Rectified disparity of a residual disparity found at left pixel (u, v) on the transformed
    /// pair.
    pub fn rectified_disparity(&self, u: f64, v: f64, residual: f64) -> f64 {
        self.plane_disparity(u, v) + (1.0 - self.a) * residual
    }

    /// Residual disparity, on the transformed pair, of a rectified disparity at (u, v).
    pub fn residual_disparity(&self, u: f64, v: f64, rectified: f64) -> f64 {
        (rectified - self.plane_disparity(u, v)) / (1.0 - self.a)
    }
}

/// A pair ready for dense stereo: rectified, optionally ground-plane transformed.
#[derive(Debug, Clone)]
pub struct RectifiedPair {
    /// Rectified left image (16-bit samples, so interpolation keeps sub-level precision).
    pub left: GreyImage,
    /// Rectified (and transformed) right image.
    pub right: GreyImage,
    /// The rectification.
    pub rectification: StereoRectification,
    /// The ground-plane transform applied to the right image, if any.
    pub warp: Option<GroundPlaneWarp>,
    /// Pose of the original left camera in S.
    pub site_from_left: Isometry3<f64>,
}

impl RectifiedPair {
    /// Rectifies the pair taken at encoder angles (pan, tilt) with the head `model`; with
    /// `ground_plane`, also applies the transform that gives z = 0 of S zero disparity.
    pub fn new(
        model: &HeadModel,
        pan: f64,
        tilt: f64,
        left: &GreyImage,
        right: &GreyImage,
        ground_plane: bool,
    ) -> Result<Self, RectifyError> {
        let rectification = StereoRectification::new(&model.camera, &model.left_from_right)?;
        let site_from_left = model.site_from_left(pan, tilt);
        let warp = if ground_plane {
            Some(GroundPlaneWarp::new(&rectification, &site_from_left, 0.0)?)
        } else {
            None
        };
        Ok(Self {
            left: rectification.rectify_left(left)?,
            right: rectification.rectify_right(right, warp.as_ref())?,
            rectification,
            warp,
            site_from_left,
        })
    }

    /// Rectified disparity of a disparity measured on this pair at left pixel (u, v).
    pub fn rectified_disparity(&self, u: f64, v: f64, measured: f64) -> f64 {
        self.warp
            .map_or(measured, |w| w.rectified_disparity(u, v, measured))
    }

    /// The point of S seen at rectified left pixel (u, v) with a disparity measured on this pair.
    pub fn point_in_site(&self, u: f64, v: f64, measured: f64) -> Option<Point3<f64>> {
        let d = self.rectified_disparity(u, v, measured);
        let p_rect = self.rectification.triangulate(u, v, d)?;
        let p_left = self.rectification.rect_from_left.inverse() * p_rect;
        Some(self.site_from_left * p_left)
    }
}

/// Disparity ranges of a pair over the terrain between two heights and two horizontal distances
/// from the pan axis, before and after the ground-plane transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityRanges {
    /// (least, largest) rectified disparity, pixels.
    pub rectified: (f64, f64),
    /// (least, largest) residual disparity after the ground-plane transform, pixels.
    pub transformed: (f64, f64),
}

/// Samples the rectified left image every `step` pixels, intersects each ray with the planes
/// z = `heights.0` and z = `heights.1` of S, keeps hits whose distance from the left camera is
/// within `distances` (metres), and returns the disparity ranges they span (`None` if no ray
/// hits). This is how a survey pair's search range follows from the relief it must cover.
pub fn disparity_ranges(
    rect: &StereoRectification,
    site_from_left: &Isometry3<f64>,
    heights: (f64, f64),
    distances: (f64, f64),
    step: usize,
) -> Result<Option<DisparityRanges>, RectifyError> {
    let warp = GroundPlaneWarp::new(rect, site_from_left, 0.0)?;
    let site_from_rect =
        site_from_left.rotation.to_rotation_matrix() * rect.rect_from_left.inverse();
    let origin = site_from_left.translation.vector;
    let mut ranges: Option<DisparityRanges> = None;
    let (w, h) = (rect.left.width as usize, rect.left.height as usize);
    for v in (0..h).step_by(step.max(1)) {
        for u in (0..w).step_by(step.max(1)) {
            let (uf, vf) = (u as f64, v as f64);
            let ray_rect = ray_of(&rect.left, &Point2::new(uf, vf));
            let ray_site = site_from_rect * ray_rect;
            for z in [heights.0, heights.1] {
                // origin + s ray_site hits z: s = (z − origin.z) / ray.z, s > 0.
                if ray_site.z.abs() < 1e-12 {
                    continue;
                }
                let s = (z - origin.z) / ray_site.z;
                if s <= 0.0 {
                    continue;
                }
                let r = s * ray_site.norm();
                if r < distances.0 || r > distances.1 {
                    continue;
                }
                // Depth along the rectified z axis is s · ray_rect.z.
                let d = rect.disparity_of(&Point3::new(0.0, 0.0, s * ray_rect.z));
                let dr = warp.residual_disparity(uf, vf, d);
                let e = ranges.get_or_insert(DisparityRanges {
                    rectified: (d, d),
                    transformed: (dr, dr),
                });
                e.rectified = (e.rectified.0.min(d), e.rectified.1.max(d));
                e.transformed = (e.transformed.0.min(dr), e.transformed.1.max(dr));
            }
        }
    }
    Ok(ranges)
}

/// Ray direction (z = 1) through a pixel of a camera, in that camera's frame.
fn ray_of(camera: &CameraIntrinsics, p: &Point2<f64>) -> Vector3<f64> {
    let n = camera.normalised(p);
    Vector3::new(n.x, n.y, 1.0)
}

/// Builds an image of the same size by sampling `image` bilinearly where `source(u, v)` says each
/// output pixel comes from; outside the source the output is 0. The output has 16-bit samples.
fn resample(
    image: &GreyImage,
    source: impl Fn(f64, f64) -> Option<Point2<f64>> + Sync,
) -> GreyImage {
    let (w, h) = (image.width, image.height);
    let scale = 65535.0 / f64::from(image.max_value());
    let mut out = vec![0u16; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, px) in row.iter_mut().enumerate() {
            if let Some(value) = source(u as f64, v as f64).and_then(|p| bilinear(image, p.x, p.y))
            {
                *px = (value * scale).round().clamp(0.0, 65535.0) as u16;
            }
        }
    });
    GreyImage {
        width: w,
        height: h,
        bits: 16,
        pixels: out,
    }
}

/// Bilinear sample at (x, y), pixel centres at integers; `None` outside the image.
fn bilinear(image: &GreyImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (image.width as f64, image.height as f64);
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let x1 = (x0 + 1).min(image.width - 1);
    let y1 = (y0 + 1).min(image.height - 1);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| f64::from(image.pixels[yy * image.width + xx]);
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}
