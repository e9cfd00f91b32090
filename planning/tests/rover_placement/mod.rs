//! An independent judge of a path on the true terrain, written here from the rover's geometry and
//! not from `planning::simulate` (which is the planner's own model and must not grade itself).
//!
//! The rover is driven as the lander drives it (`lander::path`): at each pose it turns on the spot
//! to the bearing of the next pose, then drives straight to it; at the last pose it turns to the
//! pose's heading. It is placed every 2 cm of travel and every 2° of turn on the terrain's height
//! *function* (no raster): each track is a rigid plate (its full width, sampled on three lines
//! 1 cm apart along its length), and the rover rests on the lowest plane at the footprint centre
//! that no track contact lies above; that plane is found by a coarse-to-fine search over pitch
//! and roll of the convex function `a(b, c) = max_i (z_i − b·u_i − c·v_i)` (a different method
//! from the planner's triangle enumeration). From the plane: tilt, and the static tip-over margin
//! against the outer rectangle of the tracks; along every track line the largest height change
//! over 4 cm (the step); under the belly the least clearance.
#![allow(dead_code)]

use planning::rover::RoverModel;

/// Spacing of placements along a straight drive, metres.
const DRIVE_SPACING_M: f64 = 0.02;
/// Spacing of placements during a turn on the spot, radians.
const TURN_SPACING_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// Spacing of the contact samples along a track, metres.
const SAMPLE_SPACING_M: f64 = 0.01;
/// Base over which a step is measured (the limit's definition), metres.
const STEP_BASE_M: f64 = 0.04;

/// What the rover meets at its worst along a motion.
#[derive(Debug, Clone, Copy)]
pub struct Placement {
    /// Largest tilt of the rover's z axis from vertical, radians.
    pub tilt_rad: f64,
    /// Largest height change over 4 cm along a track line, metres.
    pub step_m: f64,
    /// Smallest static tip-over margin, radians.
    pub tip_margin_rad: f64,
    /// Smallest belly clearance above the terrain, metres.
    pub clearance_m: f64,
    /// Where the worst tilt was, (x, y) in S.
    pub worst_tilt_at: (f64, f64),
    /// Placements made.
    pub placements: usize,
}

impl Placement {
    fn empty() -> Self {
        Self {
            tilt_rad: 0.0,
            step_m: 0.0,
            tip_margin_rad: f64::INFINITY,
            clearance_m: f64::INFINITY,
            worst_tilt_at: (f64::NAN, f64::NAN),
            placements: 0,
        }
    }

    fn merge(&mut self, o: Placement, at: (f64, f64)) {
        if o.tilt_rad > self.tilt_rad {
            self.tilt_rad = o.tilt_rad;
            self.worst_tilt_at = at;
        }
        self.step_m = self.step_m.max(o.step_m);
        self.tip_margin_rad = self.tip_margin_rad.min(o.tip_margin_rad);
        self.clearance_m = self.clearance_m.min(o.clearance_m);
        self.placements += o.placements;
    }
}

/// Places the rover once at (x, y, heading) on the terrain `z(x, y)`.
pub fn place(
    z: &dyn Fn(f64, f64) -> f64,
    rover: &RoverModel,
    x: f64,
    y: f64,
    heading: f64,
) -> Placement {
    let (s, c) = heading.sin_cos();
    let height = |u: f64, v: f64| z(x + u * c - v * s, y + u * s + v * c);
    let half_l = 0.5 * rover.length_m;
    let half_g = 0.5 * rover.track_gauge_m();
    let half_t = 0.5 * rover.track_width_m;
    let n = (rover.length_m / SAMPLE_SPACING_M).round() as usize;
    let along = |i: usize| -half_l + rover.length_m * i as f64 / n as f64;
    // Three lines across each track: its inner edge, centre line and outer edge.
    let mut lines = Vec::new();
    for side in [1.0, -1.0] {
        for off in [-half_t, 0.0, half_t] {
            lines.push(side * (half_g + off));
        }
    }
    let profiles: Vec<Vec<f64>> = lines
        .iter()
        .map(|&v| (0..=n).map(|i| height(along(i), v)).collect())
        .collect();
    // Only the upper hull of each line can carry the plane: a plane above two contacts of a line
    // is above the chord between them, so a contact under that chord never touches it.
    let contacts: Vec<[f64; 3]> = lines
        .iter()
        .zip(&profiles)
        .flat_map(|(&v, zs)| {
            upper_hull(&(0..=n).map(|i| (along(i), zs[i])).collect::<Vec<_>>())
                .into_iter()
                .map(move |(u, h)| [u, v, h])
        })
        .collect();
    let (a, b, cc) = rest_plane(&contacts);
    // Rover axes in S-aligned rover coordinates (u forward, v left).
    let x_axis = normalize([1.0, 0.0, b]);
    let z_axis = normalize([-b, -cc, 1.0]);
    let y_axis = cross(z_axis, x_axis);
    let tilt_rad = z_axis[2].clamp(-1.0, 1.0).acos();
    // Gravity (0, 0, −1) in the rover's axes; the centre of mass tips over an edge of the tracks'
    // outer rectangle when the gravity line through it leans past the edge.
    let (gx, gy, gz) = (-x_axis[2], -y_axis[2], -z_axis[2]);
    let lean_forward = gx.atan2(-gz);
    let lean_left = gy.atan2(-gz);
    let sideways = (0.5 * rover.width_m).atan2(rover.com_height_m);
    let lengthways = half_l.atan2(rover.com_height_m);
    let tip_margin_rad = (sideways - lean_left.abs()).min(lengthways - lean_forward.abs());
    let lag = (STEP_BASE_M / SAMPLE_SPACING_M).round() as usize;
    let step_m = profiles
        .iter()
        .flat_map(|zs| zs.windows(lag + 1).map(|w| (w[lag] - w[0]).abs()))
        .fold(0.0, f64::max);
    let half_belly = (half_g - half_t).max(0.0);
    let nb = ((2.0 * half_belly / SAMPLE_SPACING_M).round() as usize).max(1);
    let mut clearance_m = f64::INFINITY;
    for i in 0..=n {
        let u = along(i);
        for j in 0..=nb {
            let v = -half_belly + 2.0 * half_belly * j as f64 / nb as f64;
            clearance_m = clearance_m.min(a + b * u + cc * v + rover.belly_height_m - height(u, v));
        }
    }
    Placement {
        tilt_rad,
        step_m,
        tip_margin_rad,
        clearance_m,
        worst_tilt_at: (x, y),
        placements: 1,
    }
}

/// Drives the poses (x, y, heading) as the lander does and returns the worst placement.
pub fn drive(z: &dyn Fn(f64, f64) -> f64, rover: &RoverModel, poses: &[[f64; 3]]) -> Placement {
    let mut worst = Placement::empty();
    let Some(first) = poses.first() else {
        return worst;
    };
    let mut heading = first[2];
    let mut at = |x: f64, y: f64, h: f64, worst: &mut Placement| {
        worst.merge(place(z, rover, x, y, h), (x, y));
    };
    at(first[0], first[1], heading, &mut worst);
    let turn_to = |from: f64,
                   to: f64,
                   x: f64,
                   y: f64,
                   worst: &mut Placement,
                   at: &mut dyn FnMut(f64, f64, f64, &mut Placement)| {
        let d = wrap(to - from);
        let n = (d.abs() / TURN_SPACING_RAD).ceil() as usize;
        for k in 1..=n {
            at(x, y, from + d * k as f64 / n as f64, worst);
        }
    };
    for pair in poses.windows(2) {
        let (q, p) = (pair[0], pair[1]);
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        let d = dx.hypot(dy);
        if d < 1e-6 {
            continue;
        }
        let bearing = dy.atan2(dx);
        turn_to(heading, bearing, q[0], q[1], &mut worst, &mut at);
        heading = bearing;
        let n = (d / DRIVE_SPACING_M).ceil() as usize;
        for k in 1..=n {
            let f = k as f64 / n as f64;
            at(q[0] + f * dx, q[1] + f * dy, heading, &mut worst);
        }
    }
    if let Some(last) = poses.last() {
        turn_to(heading, last[2], last[0], last[1], &mut worst, &mut at);
    }
    worst
}

/// The lowest plane z = a + b·u + c·v at the origin that no contact lies above: minimises the
/// convex `a(b, c) = max_i (z_i − b·u_i − c·v_i)` over slopes within ±1 (45°) on seven 11 × 11
/// grids, each ±2 steps of the previous one around its best (final slope step 8·10⁻⁴, ≈ 0.05°).
fn rest_plane(contacts: &[[f64; 3]]) -> (f64, f64, f64) {
    let a_of = |b: f64, c: f64| {
        contacts
            .iter()
            .map(|p| p[2] - b * p[0] - c * p[1])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let (mut b0, mut c0, mut half, steps) = (0.0, 0.0, 1.0, 10);
    let mut best = (a_of(0.0, 0.0), 0.0, 0.0);
    for _ in 0..7 {
        let step = 2.0 * half / steps as f64;
        for i in 0..=steps {
            for j in 0..=steps {
                let (b, c) = (b0 - half + step * i as f64, c0 - half + step * j as f64);
                let a = a_of(b, c);
                if a < best.0 {
                    best = (a, b, c);
                }
            }
        }
        (b0, c0) = (best.1, best.2);
        half = 2.0 * step;
    }
    best
}

/// Upper convex hull of points sorted by their first coordinate.
fn upper_hull(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    for &p in points {
        while let [.., o, a] = hull[..] {
            if (a.0 - o.0) * (p.1 - o.1) - (a.1 - o.1) * (p.0 - o.0) >= 0.0 {
                hull.pop();
            } else {
                break;
            }
        }
        hull.push(p);
    }
    hull
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}
