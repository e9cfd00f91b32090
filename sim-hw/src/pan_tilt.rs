//! The pan-tilt unit in simulated time (issue 3, item 4): both axes slew at a set rate towards the
//! commanded angle plus a seeded pointing error (so the reached angle differs from the commanded
//! one), settle for a set time, and report through quantised, noisy encoders. The images are
//! rendered at the true angles; only the encoders say where the head is. Faults: a stall (the
//! head stops where it is and reports it) and a stuck encoder (the reading freezes).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::scene::{PanTiltConfig, Scene};
use crate::{RngStream, rng_for};

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PanTiltRefusal {
    /// The target lies outside the mechanical limits (or is not a number).
    OutOfRange,
}

/// One axis moving at constant rate from `from` (at `start_s`) to `to`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisMotion {
    from: f64,
    to: f64,
    start_s: f64,
}

impl AxisMotion {
    fn at(&self, now_s: f64, rate: f64) -> f64 {
        let travelled = (now_s - self.start_s).max(0.0) * rate;
        let span = self.to - self.from;
        if travelled >= span.abs() {
            self.to
        } else {
            self.from + span.signum() * travelled
        }
    }

    fn arrival_s(&self, rate: f64) -> f64 {
        self.start_s + (self.to - self.from).abs() / rate
    }
}

/// The simulated pan-tilt unit.
#[derive(Debug, Clone)]
pub struct PanTiltSim {
    config: PanTiltConfig,
    pan: AxisMotion,
    tilt: AxisMotion,
    commanded: (f64, f64),
    stall_at: Option<(f64, f64)>,
    stuck_counts: Option<(i32, i32)>,
    rng: ChaCha8Rng,
}

impl PanTiltSim {
    /// The unit at encoder zero, at rest.
    pub fn new(scene: &Scene) -> PanTiltSim {
        let rest = AxisMotion {
            from: 0.0,
            to: 0.0,
            start_s: 0.0,
        };
        let mut sim = PanTiltSim {
            config: scene.pan_tilt.clone(),
            pan: rest,
            tilt: rest,
            commanded: (0.0, 0.0),
            stall_at: None,
            stuck_counts: None,
            rng: rng_for(scene.seed, RngStream::PanTilt),
        };
        if scene.pan_tilt.fault_stuck_encoder {
            sim.stuck_counts = Some((0, 0));
        }
        sim
    }

    /// The configuration.
    pub fn config(&self) -> &PanTiltConfig {
        &self.config
    }

    fn rate(&self) -> f64 {
        self.config.slew_rate_deg_s.to_radians()
    }

    /// Radians per encoder count.
    pub fn rad_per_count(&self) -> f64 {
        std::f64::consts::TAU / f64::from(self.config.encoder_counts_per_rev)
    }

    /// Whether (pan, tilt) lies within the limits.
    pub fn within_limits(&self, pan: f64, tilt: f64) -> bool {
        let c = &self.config;
        (c.pan_min_deg.to_radians()..=c.pan_max_deg.to_radians()).contains(&pan)
            && (c.tilt_min_deg.to_radians()..=c.tilt_max_deg.to_radians()).contains(&tilt)
    }

    /// Commands a slew to (pan, tilt) radians at time `now_s`; the head will stop a seeded
    /// pointing error away from it.
    pub fn command(&mut self, pan: f64, tilt: f64, now_s: f64) -> Result<(), PanTiltRefusal> {
        if !self.within_limits(pan, tilt) {
            return Err(PanTiltRefusal::OutOfRange);
        }
        let (p0, t0) = self.true_angles(now_s);
        let sigma = self.config.pointing_error_deg.to_radians();
        let ep: f64 = self.rng.sample(StandardNormal);
        let et: f64 = self.rng.sample(StandardNormal);
        self.commanded = (pan, tilt);
        if self.config.fault_stall {
            self.stall_at = Some((p0, t0));
        }
        let (p1, t1) = match self.stall_at {
            Some(stop) => stop,
            None => (pan + sigma * ep, tilt + sigma * et),
        };
        self.pan = AxisMotion {
            from: p0,
            to: p1,
            start_s: now_s,
        };
        self.tilt = AxisMotion {
            from: t0,
            to: t1,
            start_s: now_s,
        };
        Ok(())
    }

    /// The last commanded angles, radians.
    pub fn commanded(&self) -> (f64, f64) {
        self.commanded
    }

    /// The true angles at `now_s`, radians: what the renderer uses.
    pub fn true_angles(&self, now_s: f64) -> (f64, f64) {
        let r = self.rate();
        (self.pan.at(now_s, r), self.tilt.at(now_s, r))
    }

    /// When the current slew will have settled, seconds.
    pub fn settled_at_s(&self) -> f64 {
        let r = self.rate();
        self.pan.arrival_s(r).max(self.tilt.arrival_s(r)) + self.config.settle_time_s
    }

    /// Whether the head has arrived and stopped vibrating; `Err` while stalled with a target it
    /// cannot reach.
    pub fn is_settled(&self, now_s: f64) -> Result<bool, PanTiltRefusal> {
        if self.stall_at.is_some() && self.commanded != self.true_angles(now_s) {
            return Ok(false);
        }
        Ok(now_s >= self.settled_at_s())
    }

    /// Whether a stall fault holds the head.
    pub fn stalled(&self) -> bool {
        self.stall_at.is_some()
    }

    /// Stops the motion where it is at `now_s`.
    pub fn stop(&mut self, now_s: f64) {
        let (p, t) = self.true_angles(now_s);
        self.pan = AxisMotion {
            from: p,
            to: p,
            start_s: now_s,
        };
        self.tilt = AxisMotion {
            from: t,
            to: t,
            start_s: now_s,
        };
    }

    /// Injects or clears the stall fault at `now_s`: the head stops where it is.
    pub fn set_stall(&mut self, stalled: bool, now_s: f64) {
        if stalled {
            self.stop(now_s);
            self.stall_at = Some(self.true_angles(now_s));
        } else {
            self.stall_at = None;
        }
        self.config.fault_stall = stalled;
    }

    /// Injects or clears the stuck-encoder fault: the reading freezes at its current value.
    pub fn set_stuck_encoder(&mut self, stuck: bool, now_s: f64) {
        self.stuck_counts = if stuck {
            Some(self.read_counts(now_s))
        } else {
            None
        };
    }

    /// Reads the encoders at `now_s`: true angle plus noise, quantised to counts.
    pub fn read_counts(&mut self, now_s: f64) -> (i32, i32) {
        if let Some(c) = self.stuck_counts {
            return c;
        }
        let (p, t) = self.true_angles(now_s);
        let sigma = self.config.encoder_noise_deg.to_radians();
        let np: f64 = self.rng.sample(StandardNormal);
        let nt: f64 = self.rng.sample(StandardNormal);
        let q = self.rad_per_count();
        (
            ((p + sigma * np) / q).round() as i32,
            ((t + sigma * nt) / q).round() as i32,
        )
    }

    /// Reads the encoders as radians.
    pub fn read_angles(&mut self, now_s: f64) -> (f64, f64) {
        let (p, t) = self.read_counts(now_s);
        let q = self.rad_per_count();
        (f64::from(p) * q, f64::from(t) * q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slews_at_rate_then_settles_off_the_commanded_angle() {
        let scene = Scene::default();
        let mut pt = PanTiltSim::new(&scene);
        pt.command(0.5, 0.3, 10.0).unwrap();
        let rate = 10f64.to_radians();
        let (p, _) = pt.true_angles(10.0 + 1.0);
        assert!((p - rate).abs() < 1e-12, "moves at the slew rate");
        assert!(!pt.is_settled(10.0 + 0.5 / rate).unwrap());
        let done = pt.settled_at_s();
        assert!(pt.is_settled(done).unwrap());
        let (p, t) = pt.true_angles(done);
        assert!(p != 0.5 && (p - 0.5).abs() < 5.0 * 0.05f64.to_radians());
        assert!((t - 0.3).abs() < 5.0 * 0.05f64.to_radians());
        let (ep, et) = pt.read_angles(done);
        assert!((ep - p).abs() < 1e-3 && (et - t).abs() < 1e-3);
        assert!(pt.command(4.0, 0.0, done).is_err());
    }

    #[test]
    fn stall_and_stuck_encoder_faults() {
        let mut pt = PanTiltSim::new(&Scene::default());
        pt.set_stall(true, 0.0);
        pt.command(0.5, 0.0, 0.0).unwrap();
        assert_eq!(pt.true_angles(100.0), (0.0, 0.0));
        assert!(!pt.is_settled(100.0).unwrap());
        pt.set_stall(false, 100.0);
        pt.command(0.5, 0.0, 100.0).unwrap();
        pt.set_stuck_encoder(true, 100.0);
        let before = pt.read_counts(100.0);
        assert_eq!(pt.read_counts(200.0), before);
        assert!(pt.true_angles(200.0).0 > 0.4);
    }
}
