//! The rover the planner plans for: its dimensions, its limits and its tether (paper section 4).
//!
//! The defaults describe the Nanokhod as the simulator builds it (`sim-hw` `RoverConfig` and
//! `TetherConfig` defaults): a 0.34 m × 0.26 m tracked rover, LEDs 0.126 m above the ground on
//! the payload cab, a 25 m tether leaving the lander at (0.3, 0) in S.

use serde::{Deserialize, Serialize};

/// Rover dimensions, in the rover frame R (x forward, y left, z up, origin at the centre of the
/// footprint on the ground).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverModel {
    /// Length of the tracks' ground contact along x, metres.
    pub length_m: f64,
    /// Overall width across both tracks, metres.
    pub width_m: f64,
    /// Width of one track, metres.
    pub track_width_m: f64,
    /// Height of the centre of mass above the track contact plane, metres.
    pub com_height_m: f64,
    /// Height of the body's underside (between the tracks) above the contact plane, metres.
    pub belly_height_m: f64,
    /// Height of the LEDs above the contact plane, metres (what the head must see).
    pub led_height_m: f64,
    /// Safety margin added around the footprint where costs are evaluated, metres.
    pub safety_margin_m: f64,
}

impl Default for RoverModel {
    fn default() -> Self {
        Self {
            length_m: 0.34,
            width_m: 0.26,
            track_width_m: 0.06,
            com_height_m: 0.05,
            belly_height_m: 0.03,
            led_height_m: 0.126,
            safety_margin_m: 0.02,
        }
    }
}

impl RoverModel {
    /// Distance between the two track centre lines, metres.
    pub fn track_gauge_m(&self) -> f64 {
        self.width_m - self.track_width_m
    }

    /// Radius of the circle around the footprint centre that holds the whole footprint plus the
    /// safety margin at any heading, metres.
    pub fn footprint_radius_m(&self) -> f64 {
        0.5 * self.length_m.hypot(self.width_m) + self.safety_margin_m
    }

    /// The static tip-over angle on a plane, the smaller of sideways and lengthways, radians: the
    /// tilt at which the centre of mass passes over a track's centre line (sideways) or the
    /// end of the tracks (lengthways).
    pub fn static_tip_angle_rad(&self) -> f64 {
        let sideways = (0.5 * self.track_gauge_m()).atan2(self.com_height_m);
        let lengthways = (0.5 * self.length_m).atan2(self.com_height_m);
        sideways.min(lengthways)
    }
}

/// What the rover must never exceed; the path simulation refuses a path that breaks one, and the
/// travel cost map keeps a margin inside them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverLimits {
    /// Largest tilt of the rover (angle between its z axis and z of S), radians.
    pub max_tilt_rad: f64,
    /// Largest terrain step under a track, metres.
    pub max_step_m: f64,
    /// Smallest tip-over stability margin (angle), radians.
    pub min_tip_margin_rad: f64,
    /// Smallest clearance between the belly and the terrain, metres.
    pub min_clearance_m: f64,
    /// Margin for DEM error in the simulation's tilt check, in standard deviations: a pose is
    /// refused when its tilt on the DEM exceeds `max_tilt_rad − k · σ_tilt`, with σ_tilt =
    /// atan(√2 · σ_z / track gauge) the tilt error of a rest plane whose two tracks' heights
    /// are each σ_z off (σ_z: the DEM's sigma at the footprint centre; no margin where the DEM
    /// has no sigma raster), at most `simulate::MAX_TILT_MARGIN_SHARE` of the limit. 0: no
    /// margin; default 1.
    pub tilt_sigma_k: f64,
}

impl Default for RoverLimits {
    fn default() -> Self {
        Self {
            max_tilt_rad: 25f64.to_radians(),
            max_step_m: 0.06,
            min_tip_margin_rad: 20f64.to_radians(),
            min_clearance_m: 0.0,
            // One sigma: on the safety test's scenes (3 mm DEM noise) the worst true tilt of a
            // returned path falls from 24.9° to 23.4° at the same share of planned pairs.
            tilt_sigma_k: 1.0,
        }
    }
}

/// The tether: where it leaves the lander and how much of it there is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TetherModel {
    /// Where the tether leaves the lander, (x, y) in S, metres.
    pub anchor_m: [f64; 2],
    /// Total tether length, metres.
    pub length_m: f64,
    /// Tether already paid out when the rover is at the start pose, metres; `None` = the straight
    /// distance from the anchor to the start (the least it can be).
    pub paid_out_at_start_m: Option<f64>,
}

impl Default for TetherModel {
    fn default() -> Self {
        Self {
            anchor_m: [0.3, 0.0],
            length_m: 25.0,
            paid_out_at_start_m: None,
        }
    }
}

impl TetherModel {
    /// Tether paid out with the rover at (x, y) at the start.
    pub fn paid_out_at(&self, x: f64, y: f64) -> f64 {
        self.paid_out_at_start_m
            .unwrap_or_else(|| (x - self.anchor_m[0]).hypot(y - self.anchor_m[1]))
    }

    /// Path length the tether leaves for a path starting at (x, y), metres.
    pub fn budget_from(&self, x: f64, y: f64) -> f64 {
        self.length_m - self.paid_out_at(x, y)
    }
}
