//! The tracked rover (the Nanokhod, paper section 1.1) and its tether (issue 3, item 5).
//!
//! The rover turns in place and drives straight, in simulated time, with systematic and random
//! slip and heading drift. Its pose on the terrain comes from the paper's simple gravity model
//! (section 5): the body rests on the highest ground under the front and rear of each track, which
//! gives z, pitch and roll. LEDs sit at fixed points of the body frame R. The tether is laid along
//! the travelled path, so its payout grows with the path length; it drags, it has a maximum
//! length, and it can snag.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::heightfield::Heightfield;
use crate::scene::{RoverConfig, Scene, TetherConfig};
use crate::{RngStream, rng_for};

/// Integration step of rover motion, seconds of simulated time.
const MOTION_STEP_S: f64 = 0.05;
/// Time a blocked drive tries before it reports the fault, seconds.
const STALL_DETECT_S: f64 = 1.0;
/// Points sampled along each track for the gravity model.
const TRACK_SAMPLES: usize = 7;

/// The full rover pose in S: planar pose plus z, pitch and roll from the terrain.
///
/// `site_from_rover` = translation(x, y, z) · Rz(heading) · Ry(pitch) · Rx(roll), all
/// right-handed (so positive pitch is nose down, positive roll is the left side up).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoverPose {
    /// Position x in S, metres.
    pub x: f64,
    /// Position y in S, metres.
    pub y: f64,
    /// Height of the footprint centre, metres.
    pub z: f64,
    /// Heading, counter-clockwise from +x, radians.
    pub heading: f64,
    /// Rotation about R's y axis, radians (positive nose down).
    pub pitch: f64,
    /// Rotation about R's x axis, radians (positive left side up).
    pub roll: f64,
}

impl RoverPose {
    /// The transform from the rover frame R to S.
    pub fn site_from_rover(&self) -> Isometry3<f64> {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.heading)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.roll);
        Isometry3::from_parts(Translation3::new(self.x, self.y, self.z), r)
    }
}

/// A motion being executed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Turn in place by `total` radians.
    Turn { total: f64, odometry: f64 },
    /// Drive straight by `total` metres.
    Drive {
        total: f64,
        odometry: f64,
        slip: f64,
    },
}

/// What the drive reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RoverActivity {
    /// Not moving.
    Idle,
    /// Moving; what is left by odometry (radians or metres).
    Moving(f64),
    /// Stopped because the tracks are blocked (stuck rover, taut or snagged tether).
    Blocked,
}

/// The rover and its tether, in simulated time.
#[derive(Debug, Clone)]
pub struct RoverSim {
    config: RoverConfig,
    tether: TetherConfig,
    pose: RoverPose,
    motion: Option<Motion>,
    blocked_for_s: f64,
    blocked: bool,
    leds_on: u8,
    path_length_m: f64,
    initial_payout_m: f64,
    rng: ChaCha8Rng,
}

impl RoverSim {
    /// The rover at its configured start pose, settled on the terrain.
    pub fn new(scene: &Scene, terrain: &Heightfield) -> RoverSim {
        let c = &scene.rover;
        let t = &scene.tether;
        let mut rover = RoverSim {
            config: c.clone(),
            tether: t.clone(),
            pose: RoverPose {
                x: c.start_x_m,
                y: c.start_y_m,
                heading: c.start_heading_deg.to_radians(),
                ..RoverPose::default()
            },
            motion: None,
            blocked_for_s: 0.0,
            blocked: false,
            leds_on: 0,
            path_length_m: 0.0,
            initial_payout_m: ((c.start_x_m - t.anchor_x_m).powi(2)
                + (c.start_y_m - t.anchor_y_m).powi(2))
            .sqrt(),
            rng: rng_for(scene.seed, RngStream::Rover),
        };
        rover.settle(terrain);
        rover
    }

    /// The true pose.
    pub fn pose(&self) -> RoverPose {
        self.pose
    }

    /// Moves the rover to a planar pose (for test set-up) and settles it on the terrain.
    pub fn place(&mut self, x: f64, y: f64, heading: f64, terrain: &Heightfield) {
        self.pose.x = x;
        self.pose.y = y;
        self.pose.heading = heading;
        self.motion = None;
        self.settle(terrain);
    }

    /// The configuration (body size, LEDs, slip).
    pub fn config(&self) -> &RoverConfig {
        &self.config
    }

    /// Mutable configuration, to inject faults (`fault_stuck`, `dead_leds`) or change slip.
    pub fn config_mut(&mut self) -> &mut RoverConfig {
        &mut self.config
    }

    /// Mutable tether configuration, to inject a snag.
    pub fn tether_config_mut(&mut self) -> &mut TetherConfig {
        &mut self.tether
    }

    /// LED positions in R, metres.
    pub fn leds_in_rover(&self) -> &[[f64; 3]] {
        &self.config.leds_m
    }

    /// LED positions in S at the true pose, metres.
    pub fn leds_in_site(&self) -> Vec<Point3<f64>> {
        let site_from_rover = self.pose.site_from_rover();
        self.config
            .leds_m
            .iter()
            .map(|p| site_from_rover * Point3::new(p[0], p[1], p[2]))
            .collect()
    }

    /// Switches LEDs: bit i lights LED i (dead LEDs stay dark).
    pub fn set_leds(&mut self, mask: u8) {
        self.leds_on = mask;
    }

    /// Whether LED `i` is emitting (switched on and not dead).
    pub fn led_lit(&self, i: usize) -> bool {
        i < self.config.leds_m.len()
            && i < 8
            && self.leds_on & (1 << i) != 0
            && !self.config.dead_leds.contains(&(i as u8))
    }

    /// Starts a turn in place by `angle` radians (counter-clockwise positive).
    pub fn start_turn(&mut self, angle: f64) {
        self.motion = Some(Motion::Turn {
            total: angle,
            odometry: 0.0,
        });
        self.blocked = false;
        self.blocked_for_s = 0.0;
    }

    /// Starts a straight drive by `distance` metres (forward positive).
    pub fn start_drive(&mut self, distance: f64) {
        let random: f64 = self.rng.sample(StandardNormal);
        let slip = self.config.slip_fraction
            + self.config.slip_random * random / distance.abs().max(0.01).sqrt();
        self.motion = Some(Motion::Drive {
            total: distance,
            odometry: 0.0,
            slip: slip.clamp(-0.5, 0.95),
        });
        self.blocked = false;
        self.blocked_for_s = 0.0;
    }

    /// Stops at once.
    pub fn stop(&mut self) {
        self.motion = None;
    }

    /// What the drive is doing.
    pub fn activity(&self) -> RoverActivity {
        match self.motion {
            _ if self.blocked => RoverActivity::Blocked,
            None => RoverActivity::Idle,
            Some(Motion::Turn { total, odometry }) => {
                RoverActivity::Moving((total.abs() - odometry).max(0.0))
            }
            Some(Motion::Drive {
                total, odometry, ..
            }) => RoverActivity::Moving((total.abs() - odometry).max(0.0)),
        }
    }

    /// The length of the travelled path, metres (true, not odometry).
    pub fn path_length_m(&self) -> f64 {
        self.path_length_m
    }

    /// Cable paid out, metres: the straight line from the anchor to the start plus the path.
    pub fn tether_payout_m(&self) -> f64 {
        self.initial_payout_m + self.path_length_m
    }

    /// Cable tension at the reel, newtons.
    pub fn tether_tension_n(&self) -> f64 {
        if self.tether_held() {
            self.tether.taut_tension_n
        } else {
            self.tether.drag_n_per_m * self.tether_payout_m()
        }
    }

    /// Whether the cable is at its end or snagged (the rover cannot go further).
    fn tether_held(&self) -> bool {
        let payout = self.tether_payout_m();
        payout >= self.tether.max_length_m - 1e-9
            || self.tether.snag_at_m.is_some_and(|s| payout >= s - 1e-9)
    }

    /// Advances the motion by `dt` seconds of simulated time.
    pub fn advance(&mut self, dt: f64, terrain: &Heightfield) {
        let mut left = dt;
        while left > 0.0 {
            let step = left.min(MOTION_STEP_S);
            left -= step;
            if !self.step(step) {
                break;
            }
        }
        self.settle(terrain);
    }

    /// One integration step; false when there is nothing more to do.
    fn step(&mut self, dt: f64) -> bool {
        let Some(motion) = self.motion else {
            return false;
        };
        if self.blocked {
            return false;
        }
        let held = self.tether_held();
        if self.config.fault_stuck || (held && matches!(motion, Motion::Drive { .. })) {
            self.blocked_for_s += dt;
            if self.blocked_for_s >= STALL_DETECT_S {
                self.blocked = true;
                self.motion = None;
            }
            return !self.blocked;
        }
        match motion {
            Motion::Turn { total, odometry } => {
                let rate = self.config.turn_rate_deg_s.to_radians();
                let d = (rate * dt).min(total.abs() - odometry);
                self.pose.heading += total.signum() * d * (1.0 - self.config.turn_slip_fraction);
                let odometry = odometry + d;
                self.motion = if odometry >= total.abs() - 1e-12 {
                    None
                } else {
                    Some(Motion::Turn { total, odometry })
                };
            }
            Motion::Drive {
                total,
                odometry,
                slip,
            } => {
                let mut d = (self.config.speed_m_s * dt).min(total.abs() - odometry);
                let mut true_d = d * (1.0 - slip);
                // The cable end or a snag stops the rover where it is reached.
                let room = (self
                    .tether
                    .max_length_m
                    .min(self.tether.snag_at_m.unwrap_or(f64::INFINITY))
                    - self.tether_payout_m())
                .max(0.0);
                if true_d > room {
                    true_d = room;
                    d = room / (1.0 - slip).max(1e-6);
                }
                let s = total.signum();
                self.pose.x += s * true_d * self.pose.heading.cos();
                self.pose.y += s * true_d * self.pose.heading.sin();
                self.path_length_m += true_d;
                if self.config.heading_drift_deg > 0.0 && true_d > 0.0 {
                    let n: f64 = self.rng.sample(StandardNormal);
                    self.pose.heading +=
                        self.config.heading_drift_deg.to_radians() * true_d.sqrt() * n;
                }
                let odometry = odometry + d;
                self.motion = if odometry >= total.abs() - 1e-12 {
                    None
                } else {
                    Some(Motion::Drive {
                        total,
                        odometry,
                        slip,
                    })
                };
            }
        }
        self.motion.is_some()
    }

    /// The simple gravity model: the body rests on the highest ground under the front half and
    /// the rear half of each track; z, pitch and roll follow from those four supports.
    fn settle(&mut self, terrain: &Heightfield) {
        let c = &self.config;
        let (s, co) = self.pose.heading.sin_cos();
        let half_len = 0.5 * c.length_m;
        let track_y = 0.5 * c.width_m - 0.03_f64.min(0.25 * c.width_m);
        let support = |side: f64, front: bool| {
            (0..TRACK_SAMPLES)
                .map(|k| {
                    let f = k as f64 / (TRACK_SAMPLES - 1) as f64;
                    let along = if front { f * half_len } else { -f * half_len };
                    let (lx, ly) = (along, side * track_y);
                    terrain.height(
                        self.pose.x + co * lx - s * ly,
                        self.pose.y + s * lx + co * ly,
                    )
                })
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (fl, fr) = (support(1.0, true), support(-1.0, true));
        let (rl, rr) = (support(1.0, false), support(-1.0, false));
        self.pose.z = 0.25 * (fl + fr + rl + rr);
        // Supports act about half a half-length from the centre.
        let lever = 0.5 * half_len + 0.5 * half_len;
        self.pose.pitch = -((0.5 * (fl + fr) - 0.5 * (rl + rr)) / lever).atan();
        self.pose.roll = ((0.5 * (fl + rl) - 0.5 * (fr + rr)) / (2.0 * track_y)).atan();
    }

    /// The body as boxes in R: (centre, half extents, albedo) — two tracks and the payload cab.
    pub fn body_boxes(&self) -> [(Vector3<f64>, Vector3<f64>, f64); 3] {
        let c = &self.config;
        let track_w = 0.06_f64.min(0.5 * c.width_m);
        let track_h = 0.6 * c.height_m;
        let cab_w = 0.5 * c.width_m - track_w;
        [
            (
                Vector3::new(0.0, 0.5 * c.width_m - 0.5 * track_w, 0.5 * track_h),
                Vector3::new(0.5 * c.length_m, 0.5 * track_w, 0.5 * track_h),
                0.12,
            ),
            (
                Vector3::new(0.0, -0.5 * c.width_m + 0.5 * track_w, 0.5 * track_h),
                Vector3::new(0.5 * c.length_m, 0.5 * track_w, 0.5 * track_h),
                0.12,
            ),
            (
                Vector3::new(0.0, 0.0, 0.55 * c.height_m),
                Vector3::new(0.4 * c.length_m, cab_w, 0.45 * c.height_m),
                0.3,
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> Heightfield {
        Heightfield::new(-10.0, -10.0, 0.5, 41, 41, vec![0.0; 41 * 41]).unwrap()
    }

    fn run(rover: &mut RoverSim, terrain: &Heightfield) {
        let mut n = 0;
        while matches!(rover.activity(), RoverActivity::Moving(_)) && n < 1_000_000 {
            rover.advance(0.5, terrain);
            n += 1;
        }
    }

    fn zero_slip_scene() -> Scene {
        let mut s = Scene::default();
        s.rover.slip_fraction = 0.0;
        s.rover.slip_random = 0.0;
        s.rover.turn_slip_fraction = 0.0;
        s.rover.heading_drift_deg = 0.0;
        s
    }

    #[test]
    fn closed_square_with_zero_slip_returns_within_1mm_and_pays_out_its_length() {
        let terrain = flat();
        let mut rover = RoverSim::new(&zero_slip_scene(), &terrain);
        let start = rover.pose();
        let payout0 = rover.tether_payout_m();
        for _ in 0..4 {
            rover.start_drive(1.5);
            run(&mut rover, &terrain);
            rover.start_turn(std::f64::consts::FRAC_PI_2);
            run(&mut rover, &terrain);
        }
        let end = rover.pose();
        let err = ((end.x - start.x).powi(2) + (end.y - start.y).powi(2)).sqrt();
        assert!(err < 1e-3, "returned {err} m from the start");
        assert!(
            (rover.path_length_m() - 6.0).abs() < 1e-9,
            "{}",
            rover.path_length_m()
        );
        assert!((rover.tether_payout_m() - payout0 - 6.0).abs() < 1e-9);
    }

    #[test]
    fn systematic_slip_shortens_the_drive() {
        let terrain = flat();
        let mut s = zero_slip_scene();
        s.rover.slip_fraction = 0.1;
        let mut rover = RoverSim::new(&s, &terrain);
        let x0 = rover.pose().x;
        rover.start_drive(1.0);
        run(&mut rover, &terrain);
        assert!((rover.pose().x - x0 - 0.9).abs() < 1e-9);
    }

    #[test]
    fn snagged_tether_blocks_the_drive_with_high_tension() {
        let terrain = flat();
        let mut s = zero_slip_scene();
        let rover0 = RoverSim::new(&s, &terrain);
        s.tether.snag_at_m = Some(rover0.tether_payout_m() + 0.5);
        let mut rover = RoverSim::new(&s, &terrain);
        rover.start_drive(2.0);
        run(&mut rover, &terrain);
        assert_eq!(rover.activity(), RoverActivity::Blocked);
        assert!((rover.path_length_m() - 0.5).abs() < 1e-6);
        assert_eq!(rover.tether_tension_n(), s.tether.taut_tension_n);
    }

    #[test]
    fn pose_follows_a_slope() {
        // z = 0.2 x: pitch nose-up when heading +x, i.e. negative pitch.
        let h: Vec<f32> = (0..41 * 41)
            .map(|k| (0.2 * (-10.0 + 0.5 * (k % 41) as f64)) as f32)
            .collect();
        let terrain = Heightfield::new(-10.0, -10.0, 0.5, 41, 41, h).unwrap();
        let rover = RoverSim::new(&zero_slip_scene(), &terrain);
        let p = rover.pose();
        assert!((p.pitch + 0.2_f64.atan()).abs() < 1e-6, "{}", p.pitch);
        assert!(p.roll.abs() < 1e-9);
        assert!((p.z - 0.2 * p.x).abs() < 0.05);
    }
}
