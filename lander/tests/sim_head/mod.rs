//! The lander's head model of sim-hw's true head (the calibration the sim tests localise with).

use lander::head_model::{HeadModel, Intrinsics};

/// sim-hw's true head as the lander's `f32` head model.
pub fn lander_head(h: &sim_hw::head::HeadModel) -> HeadModel {
    HeadModel::new(
        Intrinsics {
            fx: h.camera.fx as f32,
            fy: h.camera.fy as f32,
            cx: h.camera.cx as f32,
            cy: h.camera.cy as f32,
        },
        h.left_from_right.cast::<f32>(),
        h.site_from_left_at_zero.cast::<f32>(),
        h.tilt_axis.direction.into_inner().cast::<f32>(),
        h.tilt_axis.point.cast::<f32>(),
    )
    .unwrap()
}
