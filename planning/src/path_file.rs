//! The path file `robust-path/1` of a planned path (the file itself is `formats::path_file`).

pub use formats::path_file::{
    PATH_FORMAT, PathFile, PathFileError, PathFilePose, SimulationSummary,
};

use super::{PlanarPose, PlannedPath};

impl PlannedPath {
    /// The path file of this path, planned from `start` to `goal` on the DEM file `dem`.
    pub fn to_path_file(&self, start: PlanarPose, goal: PlanarPose, dem: &str) -> PathFile {
        let plan = self;
        let s = &plan.simulation;
        PathFile {
            format: PATH_FORMAT.to_owned(),
            frame: "S".to_owned(),
            poses: plan
                .poses
                .iter()
                .map(|p| PathFilePose {
                    x: p.pose.x,
                    y: p.pose.y,
                    heading: p.pose.heading,
                    reverse: p.reverse,
                    step_cost: p.step_cost,
                    tether_used_m: p.tether_used_m,
                    attitude: p.attitude,
                })
                .collect(),
            cost: plan.cost,
            length_m: plan.length_m,
            requested_start: start,
            requested_goal: goal,
            dem: dem.to_owned(),
            mode: plan.mode,
            replans: plan.replans,
            simulation: SimulationSummary {
                max_tilt_rad: s.max_tilt_rad,
                min_tip_margin_rad: s.min_tip_margin_rad,
                min_clearance_m: s.min_clearance_m,
                max_step_m: s.max_step_m,
                tether_used_m: s.tether_used_m.last().copied().unwrap_or(0.0),
            },
        }
    }
}
