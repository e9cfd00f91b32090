//! The test world's shared state: the rover's truth, injected faults, and what the devices see.

use super::*;

/// The rover's true state.
#[derive(Debug, Clone, Copy)]
pub struct RoverTruth {
    pub x: f32,
    pub y: f32,
    pub heading: f32,
}

/// Faults a test can inject.
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    pub pan_tilt_stall: bool,
    pub rover_stuck: bool,
    pub dead_leds: u8,
    pub tether_snag_at_m: Option<f32>,
    /// A bright reflection that lights with the LEDs, offset from LED 0 in S.
    pub reflection: Option<Vector3<f32>>,
    /// Extra drift per metre driven, metres sideways (a deviation the lander must catch).
    pub sideways_drift_per_m: f32,
}

/// Everything the devices share.
pub struct World {
    pub now: Instant,
    pub head: HeadModel,
    pub format: ImageFormat,
    pub layout: Vec<Point3<f32>>,
    pub rover: RoverTruth,
    pub rocky: bool,
    pub faults: Faults,
    pub leds_on: u8,
    pub rng: Rng,
    pub noise_sigma: f64,
    pub led_flux: f64,
    /// Pan-tilt: reached angles, target and when the slew ends.
    pub reached: PanTilt,
    pub settle_at: Instant,
    /// Rover motion in progress: kind, amount, end time.
    pub motion: Option<(bool, f32, Instant)>,
    pub drive_fault: Option<DriveFault>,
    pub travelled_m: f32,
    pub slip: f32,
    pub drive_commands: u32,
    /// Full frames captured (side, pixels), for checking the downlinked images.
    pub frames: Vec<(CameraSide, Vec<u16>)>,
}

pub type Shared = Rc<RefCell<World>>;

impl World {
    pub fn new(format: ImageFormat, rover: RoverTruth) -> Shared {
        let layout = lander::config::DEFAULT_LED_LAYOUT
            .iter()
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect();
        Rc::new(RefCell::new(World {
            now: Instant::from_micros(0),
            head: true_head(),
            format,
            layout,
            rover,
            rocky: false,
            faults: Faults::default(),
            leds_on: 0,
            rng: Rng(0x9e37_79b9_7f4a_7c15),
            noise_sigma: 2.0,
            led_flux: 6000.0,
            reached: PanTilt::default(),
            settle_at: Instant::from_micros(0),
            motion: None,
            drive_fault: None,
            travelled_m: 0.0,
            slip: 0.0,
            drive_commands: 0,
            frames: Vec::new(),
        }))
    }

    /// The rover's full true pose: site_from_rover, with z, pitch and roll from the terrain.
    pub fn site_from_rover(&self) -> Isometry3<f32> {
        let r = self.rover;
        let (c, s) = (r.heading.cos(), r.heading.sin());
        let z =
            |dx: f32, dy: f32| terrain_z(r.x + c * dx - s * dy, r.y + s * dx + c * dy, self.rocky);
        // Pitch and roll from the terrain under the track ends (the paper's simple gravity model).
        let pitch = ((z(-0.15, 0.0) - z(0.15, 0.0)) / 0.30).atan();
        let roll = ((z(0.0, -0.1) - z(0.0, 0.1)) / 0.20).atan();
        let rot = UnitQuaternion::from_euler_angles(roll, pitch, r.heading);
        Isometry3::from_parts(Translation3::new(r.x, r.y, z(0.0, 0.0)), rot)
    }

    fn background(&self, side: CameraSide, u: f32, v: f32) -> f64 {
        let k = if side == CameraSide::Left { 0.0 } else { 1.7 };
        let (p, t) = (
            self.reached.pan as f64 * 3000.0,
            self.reached.tilt as f64 * 3000.0,
        );
        let (x, y) = (u as f64 + p + k, v as f64 + t);
        900.0
            + 300.0 * ((x * 0.071).sin() * (y * 0.053).cos())
            + 150.0 * ((x * 0.31 + y * 0.17).sin())
    }

    pub(super) fn render(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) {
        let site_from_left = self.head.site_from_left(self.reached);
        let site_from_rover = self.site_from_rover();
        let mut spots: Vec<(f32, f32, f64)> = Vec::new();
        let mut emitters: Vec<Point3<f32>> = Vec::new();
        for (i, led) in self.layout.iter().enumerate() {
            let lit = self.leds_on & (1 << i) != 0 && self.faults.dead_leds & (1 << i) == 0;
            if lit {
                emitters.push(site_from_rover * led);
            }
        }
        if let (Some(offset), true) = (self.faults.reflection, self.leds_on != 0) {
            emitters.push(site_from_rover * self.layout[0] + offset);
        }
        for p_site in emitters {
            let p_left = site_from_left.inverse_transform_point(&p_site);
            let range = p_left.coords.norm() as f64;
            if let Some((u, v)) = self.head.project(side, &p_left) {
                spots.push((u, v, self.led_flux * (5.0 / range).powi(2).min(4.0)));
            }
        }
        let sigma = 0.8f64;
        let cdf = |x: f64| 0.5 * (1.0 + libm::erf(x / (sigma * std::f64::consts::SQRT_2)));
        let max = ((1u32 << self.format.bits) - 1) as f64;
        for row in 0..roi.height {
            for col in 0..roi.width {
                let (u, v) = (f32::from(roi.x + col), f32::from(roi.y + row));
                let mut value = self.background(side, u, v);
                for &(su, sv, flux) in &spots {
                    let (du, dv) = (u as f64 - su as f64, v as f64 - sv as f64);
                    if du.abs() < 6.0 && dv.abs() < 6.0 {
                        value += flux
                            * (cdf(du + 0.5) - cdf(du - 0.5))
                            * (cdf(dv + 0.5) - cdf(dv - 0.5));
                    }
                }
                value += self.noise_sigma * self.rng.normal();
                out[usize::from(row) * usize::from(roi.width) + usize::from(col)] =
                    value.round().clamp(0.0, max) as u16;
            }
        }
    }

    /// Applies a finished rover motion with slip.
    pub(super) fn finish_motion(&mut self) {
        let Some((is_turn, amount, end)) = self.motion else {
            return;
        };
        if self.now < end {
            return;
        }
        self.motion = None;
        if self.faults.rover_stuck {
            return;
        }
        if is_turn {
            self.rover.heading += amount * (1.0 + 0.5 * self.slip);
        } else {
            let d = amount * (1.0 - self.slip);
            let (c, s) = (self.rover.heading.cos(), self.rover.heading.sin());
            let side = self.slip * 0.3 * amount + self.faults.sideways_drift_per_m * amount;
            self.rover.x += c * d - s * side;
            self.rover.y += s * d + c * side;
            self.travelled_m += d.abs();
        }
    }
}
