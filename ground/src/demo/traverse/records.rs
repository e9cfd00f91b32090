//! The traverse's records for the report: poses, legs and the whole traverse.

use protocol::PoseFix;
use serde::Serialize;

use super::super::track::{Deviation, RoverMask};
use planning::{PlanarPose, PlannedPath};
use station::mission::PorSpec;

/// A planar pose for the report.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct PoseRecord {
    /// x in S, metres.
    pub x_m: f64,
    /// y in S, metres.
    pub y_m: f64,
    /// Heading, degrees counter-clockwise from +x.
    pub heading_deg: f64,
}

impl PoseRecord {
    /// The record of a pose in S with its heading in radians.
    pub(super) fn new(x: f64, y: f64, heading: f64) -> Self {
        Self {
            x_m: x,
            y_m: y,
            heading_deg: heading.to_degrees(),
        }
    }

    /// The record of a pose fix.
    pub(super) fn of_fix(fix: &PoseFix) -> Self {
        Self::new(
            f64::from(fix.pose.x),
            f64::from(fix.pose.y),
            f64::from(fix.pose.heading),
        )
    }
}

/// One leg: its plan, its execution and how the two compare.
#[derive(Clone, Debug, Serialize)]
pub struct LegRecord {
    /// Path identifier on the uplink.
    pub path_id: u16,
    /// The point of reference, (x, y) in S.
    pub por_m: (f64, f64),
    /// Where the leg starts (planned).
    pub start: PoseRecord,
    /// The planner's last pose (the POR on the lattice).
    pub goal: PoseRecord,
    /// Planned poses.
    pub planned_poses: usize,
    /// Waypoints uplinked (planned poses where the track bends).
    pub waypoints: usize,
    /// Path cost.
    pub cost: f64,
    /// Path length, metres.
    pub length_m: f64,
    /// Planner wall time, seconds.
    pub plan_wall_s: f64,
    /// Simulation on the DEM: largest tilt, degrees.
    pub sim_max_tilt_deg: f64,
    /// Simulation on the DEM: smallest tip-over margin, degrees.
    pub sim_min_tip_margin_deg: f64,
    /// Path chunks sent.
    pub chunks: usize,
    /// How the execution ended ("Completed", "Stopped: deviation limit passed", ...).
    pub outcome: String,
    /// Pose fixes received while it ran.
    pub fixes: usize,
    /// Cross-track deviation of the lander's fixes from the planned path.
    pub deviation_fixes: Option<Deviation>,
    /// Cross-track deviation of the true rover track from the planned path.
    pub deviation_truth: Option<Deviation>,
    /// Last fix's distance from the planned goal, metres.
    pub final_error_fix_m: Option<f64>,
    /// True final position's distance from the planned goal, metres.
    pub final_error_truth_m: Option<f64>,
    /// True final heading's difference from the planned goal heading, degrees.
    pub final_heading_error_truth_deg: Option<f64>,
    /// Last fix against the true pose at the end, metres (the localisation error).
    pub fix_vs_truth_m: Option<f64>,
}

/// The whole traverse.
#[derive(Clone, Debug, Serialize)]
pub struct TraverseRecord {
    /// The rover's start pose from its LED fix.
    pub start_fix: PoseRecord,
    /// Its true start pose.
    pub start_truth: PoseRecord,
    /// The rover taken out of the DEM.
    pub rover_mask: Option<RoverMask>,
    /// The legs, in order (a leg that could not be planned ends the list).
    pub legs: Vec<LegRecord>,
    /// Why the traverse stopped early, if it did.
    pub stopped: Option<String>,
}

impl LegRecord {
    /// The record of leg `k` (from 0) to `por` as planned from `from`, ending at `last`; the
    /// execution's fields are filled in when it runs.
    pub(super) fn planned(
        k: usize,
        por: &PorSpec,
        from: PlanarPose,
        last: PlanarPose,
        plan: &PlannedPath,
        plan_wall_s: f64,
    ) -> LegRecord {
        let s = &plan.simulation;
        LegRecord {
            path_id: (k + 1) as u16,
            por_m: (por.x_m, por.y_m),
            start: PoseRecord::new(from.x, from.y, from.heading),
            goal: PoseRecord::new(last.x, last.y, last.heading),
            planned_poses: plan.poses.len(),
            waypoints: 0,
            cost: plan.cost,
            length_m: plan.length_m,
            plan_wall_s,
            sim_max_tilt_deg: s.max_tilt_rad.to_degrees(),
            sim_min_tip_margin_deg: s.min_tip_margin_rad.to_degrees(),
            chunks: 0,
            outcome: "not executed".into(),
            fixes: 0,
            deviation_fixes: None,
            deviation_truth: None,
            final_error_fix_m: None,
            final_error_truth_m: None,
            final_heading_error_truth_deg: None,
            fix_vs_truth_m: None,
        }
    }
}
