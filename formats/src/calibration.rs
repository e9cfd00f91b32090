//! The calibration file "robust-calibration/1" (DESIGN section 8): the f64 head model of
//! [`crate::head`] as JSON, with the checks a file read from disk needs.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

use crate::head::{CALIBRATION_FORMAT, CameraIntrinsics, HeadModel, HeadModelError, TiltAxis};

/// Largest deviation from orthonormality accepted for a rotation read from a file.
const ROTATION_TOLERANCE: f64 = 1e-6;

/// Largest relative disagreement accepted between `baseline_m` and the length of the
/// translation of `left_from_right` in a calibration file.
const BASELINE_TOLERANCE: f64 = 0.01;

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
    use crate::head::tests::level_head;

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
