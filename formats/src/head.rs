//! The kinematic model of the stereo head on its pan-tilt unit, and the calibration file.
//!
//! This is the model every ground stage shares (paper, section 2; DESIGN sections 3 and 8): two
//! pinhole cameras with known intrinsics K, the right camera at `left_from_right` in the left
//! camera's frame, and a pan-tilt chain
//!
//! ```text
//! site_from_left(pan, tilt) = R_pan(pan) · R_tilt(tilt) · site_from_left_at_zero
//! ```
//!
//! where `R_pan` rotates about z of the site frame S (the pan axis, through the origin) and
//! `R_tilt` rotates about the tilt axis, a line in S given at encoder zero which the pan rotation
//! carries along. Both rotations are right-handed, so positive pan turns the view to the left and
//! positive tilt (about a tilt axis along +y) looks down.
//!
//! Calibration recovers `site_from_left_at_zero`, the tilt axis and `left_from_right`; the file
//! type [`CalibrationFile`] ("robust-calibration/1") carries them to the other stages and up the
//! link.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point2, Point3, Rotation3, Translation3, Unit, UnitQuaternion,
    Vector3,
};
use serde::{Deserialize, Serialize};

/// The `format` string of the calibration file this module reads and writes.
pub const CALIBRATION_FORMAT: &str = "robust-calibration/1";

/// Largest deviation from orthonormality accepted for a rotation read from a file.
const ROTATION_TOLERANCE: f64 = 1e-6;

/// Largest relative disagreement accepted between `baseline_m` and the length of the
/// translation of `left_from_right` in a calibration file.
const BASELINE_TOLERANCE: f64 = 0.01;

/// Pinhole intrinsics of one camera (both cameras of the head share them), in pixels, with (0, 0)
/// the centre of the top-left pixel. Field names are those of the `camera` object in the survey
/// and calibration files.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, in pixels.
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point, u.
    pub cx: f64,
    /// Principal point, v.
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Square-pixel intrinsics with the principal point at the image centre and the given
    /// horizontal field of view in degrees (23° at 1024 px gives f ≈ 2517 px).
    pub fn from_fov(width: u32, height: u32, fov_deg: f64) -> CameraIntrinsics {
        let fx = 0.5 * f64::from(width) / (0.5 * fov_deg.to_radians()).tan();
        CameraIntrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * (f64::from(width) - 1.0),
            cy: 0.5 * (f64::from(height) - 1.0),
        }
    }

    /// The 3 × 3 calibration matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, 0.0, self.cx, //
            0.0, self.fy, self.cy, //
            0.0, 0.0, 1.0,
        )
    }

    /// K⁻¹ in closed form.
    pub fn k_inverse(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Projects a point given in the camera frame (x right, y down, z forward) to pixels, or
    /// `None` when it is not in front of the camera.
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if p_camera.z <= f64::EPSILON {
            return None;
        }
        Some(Point2::new(
            self.fx * p_camera.x / p_camera.z + self.cx,
            self.fy * p_camera.y / p_camera.z + self.cy,
        ))
    }

    /// Normalised image coordinates (x/z, y/z) of a pixel: the direction of its ray at depth 1.
    pub fn normalised(&self, pixel: &Point2<f64>) -> Point2<f64> {
        Point2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// The viewing direction of pixel (u, v) in the camera frame, with z = 1 (not unit length):
    /// the renderer's ray, without the normalisation of [`CameraIntrinsics::ray`].
    pub fn ray_at_unit_depth(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Unit direction of the ray through a pixel, in the camera frame.
    pub fn ray(&self, pixel: &Point2<f64>) -> Unit<Vector3<f64>> {
        let n = self.normalised(pixel);
        Unit::new_normalize(Vector3::new(n.x, n.y, 1.0))
    }

    /// Whether a pixel position lies inside the image (pixel centres run from 0 to width − 1).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= f64::from(self.width) - 0.5
            && pixel.y <= f64::from(self.height) - 0.5
    }

    /// Checks the values are usable: positive size and focal lengths, finite principal point.
    pub fn validate(&self) -> Result<(), HeadModelError> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite();
        if ok {
            Ok(())
        } else {
            Err(HeadModelError::Invalid(format!(
                "camera intrinsics must have positive size and focal lengths and finite principal \
                 point, got {self:?}"
            )))
        }
    }
}

/// The tilt axis: a line in the site frame S at encoder zero (the pan rotation carries it along).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TiltAxis {
    /// Unit direction of the axis; positive tilt is a right-handed rotation about it.
    pub direction: Unit<Vector3<f64>>,
    /// A point on the axis, in metres in S.
    pub point: Point3<f64>,
}

impl TiltAxis {
    /// The rigid motion of a right-handed rotation by `angle` about this line.
    pub fn rotation(&self, angle: f64) -> Isometry3<f64> {
        rotation_about_line(&self.point, &self.direction, angle)
    }
}

/// A right-handed rotation by `angle` about the line through `point` along `direction`.
pub fn rotation_about_line(
    point: &Point3<f64>,
    direction: &Unit<Vector3<f64>>,
    angle: f64,
) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_axis_angle(direction, angle);
    // x ↦ p + R (x − p): the translation is p − R p.
    let translation = point.coords - rotation * point.coords;
    Isometry3::from_parts(Translation3::from(translation), rotation)
}

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

/// The stereo head on its pan-tilt unit: the complete extrinsic model (DESIGN section 3).
#[derive(Clone, Debug, PartialEq)]
pub struct HeadModel {
    /// Intrinsics shared by both cameras; known and fixed.
    pub camera: CameraIntrinsics,
    /// Pose of the right camera in the left camera's frame; its translation's length is the
    /// baseline.
    pub left_from_right: Isometry3<f64>,
    /// Pose of the left camera in S at encoder zero (pan = tilt = 0).
    pub site_from_left_at_zero: Isometry3<f64>,
    /// The tilt axis at encoder zero, in S.
    pub tilt_axis: TiltAxis,
    /// Height of the head above the nominal ground (defines the origin of S), metres.
    pub head_height_m: f64,
}

/// The name the design documents use for the same model.
pub type PanTiltModel = HeadModel;

impl HeadModel {
    /// Baseline length: the distance between the two camera centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.left_from_right.translation.vector.norm()
    }

    /// The rigid motion of the pan-tilt unit at the given encoder angles, acting on S:
    /// `R_pan(pan) · R_tilt(tilt)`.
    pub fn site_from_head_motion(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        pan_rotation(pan) * self.tilt_axis.rotation(tilt)
    }

    /// Pose of the left camera in S at the given encoder angles (radians).
    pub fn site_from_left(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_head_motion(pan, tilt) * self.site_from_left_at_zero
    }

    /// Pose of the right camera in S at the given encoder angles (radians).
    pub fn site_from_right(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_left(pan, tilt) * self.left_from_right
    }

    /// Pose of either camera in S at the given encoder angles (radians).
    pub fn site_from_camera(&self, side: Side, pan: f64, tilt: f64) -> Isometry3<f64> {
        match side {
            Side::Left => self.site_from_left(pan, tilt),
            Side::Right => self.site_from_right(pan, tilt),
        }
    }

    /// Projects a point of S into one camera at (pan, tilt); `None` behind it. The pixel may lie
    /// off the sensor (check with [`CameraIntrinsics::contains`]). The simulator's projection:
    /// the inverse pose applied to the point, where [`HeadModel::project_left`] uses
    /// `inverse_transform_point` (the two may differ in the last bits).
    pub fn project(
        &self,
        side: Side,
        pan: f64,
        tilt: f64,
        p_site: &Point3<f64>,
    ) -> Option<Point2<f64>> {
        let camera_from_site = self.site_from_camera(side, pan, tilt).inverse();
        self.camera.project(&(camera_from_site * p_site))
    }

    /// Projects a point of S into the left image at the given encoder angles.
    pub fn project_left(&self, pan: f64, tilt: f64, p_site: &Point3<f64>) -> Option<Point2<f64>> {
        let p_left = self
            .site_from_left(pan, tilt)
            .inverse_transform_point(p_site);
        self.camera.project(&p_left)
    }

    /// Projects a point of S into the right image at the given encoder angles.
    pub fn project_right(&self, pan: f64, tilt: f64, p_site: &Point3<f64>) -> Option<Point2<f64>> {
        let p_right = self
            .site_from_right(pan, tilt)
            .inverse_transform_point(p_site);
        self.camera.project(&p_right)
    }

    /// The pan axis (z of S) expressed in the left camera frame at encoder zero: the gauge-free
    /// way to compare it with the truth (DESIGN section 3).
    pub fn pan_axis_in_left_at_zero(&self) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(self.site_from_left_at_zero.rotation.inverse() * Vector3::z())
    }

    /// The tilt axis direction expressed in the left camera frame at encoder zero.
    pub fn tilt_axis_in_left_at_zero(&self) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(
            self.site_from_left_at_zero.rotation.inverse() * *self.tilt_axis.direction,
        )
    }

    /// The essential matrix E with `x_leftᵀ E x_right = 0` for normalised image coordinates of
    /// the same point in the left and right image.
    pub fn essential_left_right(&self) -> Matrix3<f64> {
        let t = self.left_from_right.translation.vector;
        let r = self.left_from_right.rotation.to_rotation_matrix();
        t.cross_matrix() * r.matrix()
    }

    /// The fundamental matrix F with `m_leftᵀ F m_right = 0` for pixel coordinates.
    pub fn fundamental_left_right(&self) -> Matrix3<f64> {
        let k_inv = self.camera.k_inverse();
        k_inv.transpose() * self.essential_left_right() * k_inv
    }

    /// Re-expresses the model in the site frame as DESIGN section 3 defines it: keeps z along the
    /// pan axis, puts the origin `head_height_m` below the point of the pan axis closest to the
    /// tilt axis, and turns x to the left camera's optical axis at encoder zero made
    /// perpendicular to z. An estimate in any frame with z along the pan axis becomes comparable
    /// with the truth after this.
    pub fn in_canonical_site_frame(&self) -> Result<HeadModel, HeadModelError> {
        let d = self.tilt_axis.direction.into_inner();
        let p = self.tilt_axis.point.coords;
        // Closest point on the z axis to the tilt line: minimise |(0,0,s) − p − u d| over s, u.
        let dz = d.z;
        let denom = 1.0 - dz * dz;
        if denom < 1e-9 {
            return Err(HeadModelError::Invalid(
                "the tilt axis is parallel to the pan axis, so the site frame is undefined".into(),
            ));
        }
        let pz_along_d = p.dot(&d);
        let s = (p.z - dz * pz_along_d) / denom;

        let optical_axis = self.site_from_left_at_zero.rotation * Vector3::z();
        let horizontal = Vector3::new(optical_axis.x, optical_axis.y, 0.0);
        if horizontal.norm() < 1e-9 {
            return Err(HeadModelError::Invalid(
                "the left optical axis at encoder zero is along the pan axis, so x of the site \
                 frame is undefined"
                    .into(),
            ));
        }
        let heading = horizontal.y.atan2(horizontal.x);
        // new_from_old: rotate by −heading about z, then shift along z.
        let new_from_old = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.head_height_m - s),
            UnitQuaternion::identity(),
        ) * pan_rotation(-heading);
        Ok(HeadModel {
            camera: self.camera,
            left_from_right: self.left_from_right,
            site_from_left_at_zero: new_from_old * self.site_from_left_at_zero,
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(new_from_old.rotation * d),
                point: new_from_old * self.tilt_axis.point,
            },
            head_height_m: self.head_height_m,
        })
    }
}

/// The pan rotation: right-handed about z of S through its origin.
pub fn pan_rotation(pan: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pan),
    )
}

/// Errors of the head model and its file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HeadModelError {
    /// The file could not be read or written.
    #[error("calibration file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The text is not valid JSON or lacks a field.
    #[error("calibration file: {0}")]
    Json(#[from] serde_json::Error),
    /// The `format` field is missing or names a version this reader does not know.
    #[error(
        "calibration file has format {found:?}, but this reader only knows {CALIBRATION_FORMAT:?}"
    )]
    UnknownFormat {
        /// What the file declares (empty when it has no `format` field).
        found: String,
    },
    /// A value is out of range or inconsistent.
    #[error("calibration: {0}")]
    Invalid(String),
}

/// The tilt axis as the file spells it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TiltAxisRecord {
    /// Direction (need not be unit length in the file; normalised on reading).
    pub direction: [f64; 3],
    /// A point on the axis, metres in S.
    pub point_m: [f64; 3],
}

/// The calibration file "robust-calibration/1" (DESIGN section 8). `sim-hw` writes the truth
/// (`truth.json`) with the same fields; fields this type does not know are ignored on reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// Always [`CALIBRATION_FORMAT`].
    pub format: String,
    /// Intrinsics of both cameras.
    pub camera: CameraIntrinsics,
    /// Baseline length, metres (the length of the translation of `left_from_right`).
    pub baseline_m: f64,
    /// Head height above the nominal ground, metres.
    pub head_height_m: f64,
    /// Row-major 4 × 4 rigid transform.
    pub left_from_right: [[f64; 4]; 4],
    /// Row-major 4 × 4 rigid transform.
    pub site_from_left_at_zero: [[f64; 4]; 4],
    /// The tilt axis at encoder zero.
    pub tilt_axis: TiltAxisRecord,
    /// Residuals and statistics of the estimate (free-form numbers and objects by name).
    #[serde(default)]
    pub residuals: BTreeMap<String, serde_json::Value>,
}

impl CalibrationFile {
    /// The file form of a model, with the given residuals.
    pub fn from_model(
        model: &HeadModel,
        residuals: BTreeMap<String, serde_json::Value>,
    ) -> CalibrationFile {
        CalibrationFile {
            format: CALIBRATION_FORMAT.to_owned(),
            camera: model.camera,
            baseline_m: model.baseline_m(),
            head_height_m: model.head_height_m,
            left_from_right: isometry_to_rows(&model.left_from_right),
            site_from_left_at_zero: isometry_to_rows(&model.site_from_left_at_zero),
            tilt_axis: TiltAxisRecord {
                direction: model.tilt_axis.direction.into_inner().into(),
                point_m: model.tilt_axis.point.coords.into(),
            },
            residuals,
        }
    }

    /// The model this file describes, after checking every value.
    pub fn to_model(&self) -> Result<HeadModel, HeadModelError> {
        check_format(&self.format)?;
        self.camera.validate()?;
        let left_from_right = rows_to_isometry(&self.left_from_right, "left_from_right")?;
        let site_from_left_at_zero =
            rows_to_isometry(&self.site_from_left_at_zero, "site_from_left_at_zero")?;
        let direction = Vector3::from(self.tilt_axis.direction);
        let point = Point3::from(Vector3::from(self.tilt_axis.point_m));
        if !direction.iter().chain(point.iter()).all(|v| v.is_finite()) || direction.norm() < 1e-12
        {
            return Err(HeadModelError::Invalid(format!(
                "tilt_axis must have a finite non-zero direction and a finite point, got {:?}",
                self.tilt_axis
            )));
        }
        if !(self.head_height_m.is_finite() && self.baseline_m.is_finite() && self.baseline_m > 0.0)
        {
            return Err(HeadModelError::Invalid(format!(
                "baseline_m must be positive and head_height_m finite, got {} and {}",
                self.baseline_m, self.head_height_m
            )));
        }
        let length = left_from_right.translation.vector.norm();
        if (length - self.baseline_m).abs() > BASELINE_TOLERANCE * self.baseline_m {
            return Err(HeadModelError::Invalid(format!(
                "baseline_m is {} m but the translation of left_from_right is {length} m long",
                self.baseline_m
            )));
        }
        Ok(HeadModel {
            camera: self.camera,
            left_from_right,
            site_from_left_at_zero,
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(direction),
                point,
            },
            head_height_m: self.head_height_m,
        })
    }

    /// Parses the JSON text of a calibration file, rejecting unknown format versions before
    /// anything else.
    pub fn from_json(text: &str) -> Result<CalibrationFile, HeadModelError> {
        let value: serde_json::Value = serde_json::from_str(text)?;
        let found = value
            .get("format")
            .and_then(|f| f.as_str())
            .unwrap_or_default();
        check_format(found)?;
        let file: CalibrationFile = serde_json::from_value(value)?;
        Ok(file)
    }

    /// Reads and checks a calibration file (or a `truth.json`).
    pub fn load(path: &Path) -> Result<CalibrationFile, HeadModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| HeadModelError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let file = Self::from_json(&text)?;
        file.to_model()?;
        Ok(file)
    }

    /// Writes the file as pretty-printed JSON.
    pub fn save(&self, path: &Path) -> Result<(), HeadModelError> {
        let text = serde_json::to_string_pretty(self)?;
        std::fs::write(path, text + "\n").map_err(|source| HeadModelError::Io {
            path: path.display().to_string(),
            source,
        })
    }
}

impl HeadModel {
    /// The model as the JSON object of a `robust-calibration/1` file with no residuals (the
    /// simulator adds its truth fields to it for `truth.json`).
    pub fn calibration_json(&self) -> Result<serde_json::Value, HeadModelError> {
        Ok(serde_json::to_value(CalibrationFile::from_model(
            self,
            BTreeMap::new(),
        ))?)
    }

    /// Reads a calibration file (or a `truth.json`) straight into a model.
    pub fn load(path: &Path) -> Result<HeadModel, HeadModelError> {
        CalibrationFile::load(path)?.to_model()
    }
}

fn check_format(found: &str) -> Result<(), HeadModelError> {
    if found == CALIBRATION_FORMAT {
        Ok(())
    } else {
        Err(HeadModelError::UnknownFormat {
            found: found.to_owned(),
        })
    }
}

/// Row-major 4 × 4 form of a rigid transform.
pub fn isometry_to_rows(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

/// A rigid transform from its row-major 4 × 4 form, checking the rotation is orthonormal with
/// determinant +1 and the last row is (0, 0, 0, 1). `name` names the field in errors.
pub fn rows_to_isometry(
    rows: &[[f64; 4]; 4],
    name: &str,
) -> Result<Isometry3<f64>, HeadModelError> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(HeadModelError::Invalid(format!(
            "{name} has a non-finite entry"
        )));
    }
    let last = m.row(3);
    if (last - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)).amax() > ROTATION_TOLERANCE {
        return Err(HeadModelError::Invalid(format!(
            "{name}: the last row must be [0, 0, 0, 1], got {last}"
        )));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let orthonormality = (r.transpose() * r - Matrix3::identity()).amax();
    if orthonormality > ROTATION_TOLERANCE || r.determinant() < 0.0 {
        return Err(HeadModelError::Invalid(format!(
            "{name}: the rotation part is not orthonormal with determinant +1 (|RᵀR − I| = \
             {orthonormality:.2e}, det = {:.6})",
            r.determinant()
        )));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(translation, rotation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 1024,
            height: 1024,
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        }
    }

    /// A head with the left camera at 1.5 m looking along +x, right camera 0.5 m to its right.
    fn level_head() -> HeadModel {
        // Camera frame (x right, y down, z forward) → S (x forward, y left, z up).
        let site_from_camera_axes = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        HeadModel {
            camera: camera(),
            left_from_right: Isometry3::translation(0.5, 0.0, 0.0),
            site_from_left_at_zero: Isometry3::from_parts(
                Translation3::new(0.1, 0.25, 1.5),
                UnitQuaternion::from_rotation_matrix(&site_from_camera_axes),
            ),
            tilt_axis: TiltAxis {
                direction: Vector3::y_axis(),
                point: Point3::new(0.0, 0.0, 1.5),
            },
            head_height_m: 1.5,
        }
    }

    #[test]
    fn positive_pan_turns_the_view_left_and_positive_tilt_looks_down() {
        let head = level_head();
        let forward = |pan, tilt| head.site_from_left(pan, tilt).rotation * Vector3::z();
        let f0 = forward(0.0, 0.0);
        assert!((f0 - Vector3::x()).norm() < 1e-12);
        let f_pan = forward(0.3, 0.0);
        assert!(f_pan.y > 0.29, "pan left gives +y component, got {f_pan}");
        let f_tilt = forward(0.0, 0.3);
        assert!(
            f_tilt.z < -0.29,
            "tilt down gives −z component, got {f_tilt}"
        );
        // The camera centre moves on a circle about the tilt axis.
        let c = head.site_from_left(0.0, FRAC_PI_2).translation.vector;
        assert!(
            (c - Vector3::new(0.0, 0.25, 1.5 - 0.1)).norm() < 1e-12,
            "{c}"
        );
    }

    #[test]
    fn projection_round_trips_through_ray() {
        let head = level_head();
        let p = Point3::new(6.0, 0.4, 0.1);
        let m = head.project_left(0.05, 0.2, &p).unwrap();
        let ray_left = head.site_from_left(0.05, 0.2).rotation * head.camera.ray(&m).into_inner();
        let to_p =
            (p - Point3::from(head.site_from_left(0.05, 0.2).translation.vector)).normalize();
        assert!((ray_left - to_p).norm() < 1e-12);
    }

    #[test]
    fn fundamental_matrix_vanishes_on_projected_points() {
        let mut head = level_head();
        head.left_from_right = Isometry3::from_parts(
            Translation3::new(0.49, 0.01, 0.02),
            UnitQuaternion::from_euler_angles(0.01, -0.17, 0.02),
        );
        let f = head.fundamental_left_right();
        let scale = f.norm();
        for p in [Point3::new(5.0, -1.0, 0.0), Point3::new(9.0, 0.7, 0.3)] {
            let ml = head.project_left(0.0, 0.1, &p).unwrap();
            let mr = head.project_right(0.0, 0.1, &p).unwrap();
            let r = ml.to_homogeneous().dot(&(f * mr.to_homogeneous())) / scale;
            assert!(r.abs() < 1e-12, "epipolar residual {r}");
        }
    }

    #[test]
    fn canonical_site_frame_is_invariant_to_a_gauge_change() {
        let head = level_head().in_canonical_site_frame().unwrap();
        // Move the whole model by a rotation about z and a shift along z: same canonical form.
        let gauge = Isometry3::translation(0.0, 0.0, 0.7) * pan_rotation(0.4);
        let moved = HeadModel {
            site_from_left_at_zero: gauge * head.site_from_left_at_zero,
            tilt_axis: TiltAxis {
                direction: Unit::new_normalize(gauge.rotation * *head.tilt_axis.direction),
                point: gauge * head.tilt_axis.point,
            },
            ..head.clone()
        };
        let back = moved.in_canonical_site_frame().unwrap();
        let a = back.site_from_left(0.2, 0.3);
        let b = head.site_from_left(0.2, 0.3);
        assert!((a.to_homogeneous() - b.to_homogeneous()).amax() < 1e-12);
    }

    #[test]
    fn calibration_file_round_trips() {
        let head = level_head();
        let mut residuals = BTreeMap::new();
        residuals.insert("epipolar_median_px".to_owned(), serde_json::json!(0.12));
        let file = CalibrationFile::from_model(&head, residuals);
        let text = serde_json::to_string(&file).unwrap();
        let back = CalibrationFile::from_json(&text).unwrap();
        assert_eq!(back, file);
        let model = back.to_model().unwrap();
        assert!(
            (model.site_from_left(0.3, 0.2).to_homogeneous()
                - head.site_from_left(0.3, 0.2).to_homogeneous())
            .amax()
                < 1e-12
        );
    }

    #[test]
    fn rejects_unknown_format_version_by_name() {
        let file = CalibrationFile::from_model(&level_head(), BTreeMap::new());
        let mut value = serde_json::to_value(&file).unwrap();
        value["format"] = serde_json::json!("robust-calibration/2");
        let err = CalibrationFile::from_json(&value.to_string()).unwrap_err();
        let message = err.to_string();
        assert!(message.contains("robust-calibration/2"), "{message}");
        assert!(message.contains(CALIBRATION_FORMAT), "{message}");
    }

    #[test]
    fn rejects_non_orthonormal_rotation() {
        let mut file = CalibrationFile::from_model(&level_head(), BTreeMap::new());
        file.left_from_right[0][0] = 1.1;
        let err = file.to_model().unwrap_err();
        assert!(err.to_string().contains("left_from_right"), "{err}");
    }
}
