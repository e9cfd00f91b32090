//! What the calibration reports: the residuals written into the calibration file, the summary
//! printed on the terminal, and the comparison with a known truth in the paper's metrics
//! (section 2.3), with axes compared in the left camera frame at encoder zero (no gauge).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::pipeline::{Calibration, RelativePose};
use formats::head::HeadModel;

/// The paper's error metrics of an estimate against the truth, degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationErrors {
    /// Angle between the rotation axes of `left_from_right`.
    pub rotation_axis_deg: f64,
    /// Difference of the rotation angles of `left_from_right`.
    pub rotation_angle_deg: f64,
    /// Angle between the tilt axes (left camera frame at encoder zero).
    pub tilt_axis_deg: f64,
    /// Angle between the pan axes (left camera frame at encoder zero).
    pub pan_axis_deg: f64,
    /// Angle between the baseline directions.
    pub baseline_direction_deg: f64,
}

/// Compares an estimate with the truth.
pub fn compare(estimate: &HeadModel, truth: &HeadModel) -> CalibrationErrors {
    let axis_of = |m: &HeadModel| {
        m.left_from_right
            .rotation
            .axis()
            .map_or(Vector3::z(), |a| a.into_inner())
    };
    let angle_between = |a: &Vector3<f64>, b: &Vector3<f64>| {
        (a.dot(b) / (a.norm() * b.norm()))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    };
    CalibrationErrors {
        rotation_axis_deg: angle_between(&axis_of(estimate), &axis_of(truth)),
        rotation_angle_deg: (estimate.left_from_right.rotation.angle()
            - truth.left_from_right.rotation.angle())
        .abs()
        .to_degrees(),
        tilt_axis_deg: angle_between(
            &estimate.tilt_axis_in_left_at_zero(),
            &truth.tilt_axis_in_left_at_zero(),
        ),
        pan_axis_deg: angle_between(
            &estimate.pan_axis_in_left_at_zero(),
            &truth.pan_axis_in_left_at_zero(),
        ),
        baseline_direction_deg: angle_between(
            &estimate.left_from_right.translation.vector,
            &truth.left_from_right.translation.vector,
        ),
    }
}

fn relative_json(r: &RelativePose) -> Value {
    json!({
        "method": r.method,
        "inliers": r.inliers,
        "median_epipolar_px": r.median_epipolar_px,
        "msac_cost": r.cost,
        "samples": r.samples,
        "rotation_deg": r.left_from_right.rotation.angle().to_degrees(),
    })
}

/// The residuals block of the calibration file.
pub fn residuals(c: &Calibration) -> BTreeMap<String, Value> {
    let mut map = BTreeMap::new();
    map.insert(
        "method".into(),
        json!("joint refinement (default: relative pose, axes and encoder corrections) after the paper's axis iteration"),
    );
    map.insert("relative_paper".into(), relative_json(&c.relative_paper));
    map.insert("relative_direct".into(), relative_json(&c.relative_direct));
    map.insert("relative_chosen".into(), json!(c.relative_chosen));
    map.insert(
        "stereo_matches".into(),
        json!(c.stereo_matches.iter().sum::<usize>()),
    );
    map.insert(
        "tilt_motions".into(),
        json!(
            c.tilt_motions
                .iter()
                .map(|m| json!({"a": m.a, "b": m.b, "inliers": m.inliers}))
                .collect::<Vec<_>>()
        ),
    );
    map.insert(
        "pan_motions".into(),
        json!(
            c.pan_motions
                .iter()
                .map(|m| json!({"a": m.a, "b": m.b, "inliers": m.inliers}))
                .collect::<Vec<_>>()
        ),
    );
    map.insert(
        "paper_tilt_angle_residual_deg".into(),
        json!(c.axis_estimate.tilt_angle_residual.to_degrees()),
    );
    map.insert(
        "paper_pan_angle_residual_deg".into(),
        json!(c.axis_estimate.pan_angle_residual.to_degrees()),
    );
    map.insert("joint_tracks".into(), json!(c.tracks.0));
    map.insert("joint_observations".into(), json!(c.tracks.1));
    map.insert(
        "joint_initial_rms_px".into(),
        json!(c.bundle.initial_rms_px),
    );
    map.insert("joint_median_px".into(), json!(c.bundle.median_px));
    map.insert("joint_inlier_rms_px".into(), json!(c.bundle.inlier_rms_px));
    map.insert(
        "joint_encoder_correction_rms_deg".into(),
        json!(c.bundle.encoder_correction_rms_rad.to_degrees()),
    );
    let paper_vs_joint = compare(&c.paper, &c.joint);
    map.insert(
        "paper_vs_joint_deg".into(),
        json!({"tilt_axis": paper_vs_joint.tilt_axis_deg, "pan_axis": paper_vs_joint.pan_axis_deg}),
    );
    map.insert(
        "timings_s".into(),
        Value::Object(
            c.timings
                .iter()
                .map(|t| (t.stage.name().to_owned(), json!(t.seconds)))
                .collect(),
        ),
    );
    map
}

/// A readable summary: inliers per stage, residuals, axes, timings.
pub fn summary(c: &Calibration) -> String {
    let mut s = String::new();
    let corners: usize = c.corners.iter().map(|(l, r)| l + r).sum();
    let _ = writeln!(
        s,
        "features     {corners} corners in {} images",
        2 * c.corners.len()
    );
    let _ = writeln!(
        s,
        "stereo       {} matches kept over {} pairs",
        c.stereo_matches.iter().sum::<usize>(),
        c.stereo_matches.len()
    );
    for r in [&c.relative_paper, &c.relative_direct] {
        let mark = if r.method == c.relative_chosen {
            "*"
        } else {
            " "
        };
        let _ = writeln!(
            s,
            "relative   {mark} {:<36} {:>6} inliers, median epipolar {:.3} px, rotation {:.4}°",
            r.method,
            r.inliers,
            r.median_epipolar_px,
            r.left_from_right.rotation.angle().to_degrees()
        );
    }
    let _ = writeln!(
        s,
        "motions      {} tilt ({} inliers), {} pan ({} inliers)",
        c.tilt_motions.len(),
        c.tilt_motions.iter().map(|m| m.inliers).sum::<usize>(),
        c.pan_motions.len(),
        c.pan_motions.iter().map(|m| m.inliers).sum::<usize>()
    );
    let _ = writeln!(
        s,
        "paper axes   angle residual: tilt {:.4}°, pan {:.4}°",
        c.axis_estimate.tilt_angle_residual.to_degrees(),
        c.axis_estimate.pan_angle_residual.to_degrees()
    );
    let _ = writeln!(
        s,
        "joint        {} tracks, {} observations, reprojection RMS {:.3} → {:.3} px (inliers), median {:.3} px",
        c.tracks.0, c.tracks.1, c.bundle.initial_rms_px, c.bundle.inlier_rms_px, c.bundle.median_px
    );
    let _ = writeln!(
        s,
        "between      {} matches within rings, {} across rings",
        c.view_matches.0, c.view_matches.1
    );
    let _ = writeln!(
        s,
        "encoders     corrections RMS {:.4}° over {} views",
        c.bundle.encoder_correction_rms_rad.to_degrees(),
        c.bundle.encoders.len()
    );
    for (name, m) in [("paper", &c.paper), ("joint", &c.joint)] {
        let t = m.tilt_axis_in_left_at_zero();
        let p = m.pan_axis_in_left_at_zero();
        let _ = writeln!(
            s,
            "axes ({name})  tilt [{:+.5} {:+.5} {:+.5}]  pan [{:+.5} {:+.5} {:+.5}]  (left camera at zero)",
            t.x, t.y, t.z, p.x, p.y, p.z
        );
    }
    let total: f64 = c.timings.iter().map(|t| t.seconds).sum();
    let parts: Vec<String> = c
        .timings
        .iter()
        .map(|t| format!("{} {:.3}", t.stage.name(), t.seconds))
        .collect();
    let _ = writeln!(s, "time         {total:.2} s ({})", parts.join(", "));
    s
}
