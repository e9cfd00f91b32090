//! Path simulation on the DEM (paper section 5: "a simple gravitation model was used to predict
//! the pose of the Nanokhod after a motion"): the rover is placed at each pose from its track
//! contact points, and the path is refused, with the reason and the place, when it breaks a limit.
//!
//! Gravity model: the tracks are rigid and straight; the rover settles on the lowest plane that no
//! track contact point (sampled every 2 cm along each track's centre line) lies above, measured at
//! the footprint centre — the facet of the upper convex hull of the contact points above the
//! centre, resting on three of them. From that plane: pitch, roll and tilt; the outline of the
//! track contacts on that plane gives the tip-over margin, the smallest angle the rover could
//! still tilt about an edge of it before its centre of mass passes over the edge; the belly clearance is
//! the least height of the underside above the terrain between the tracks; the step is the largest
//! height change over 4 cm along a track.

pub use formats::path_file::Attitude;
use serde::{Deserialize, Serialize};

use super::rover::{RoverLimits, RoverModel, TetherModel};
use formats::dem_raster::ElevationMap;

/// Spacing of the contact samples along a track, metres.
const CONTACT_SPACING_M: f64 = 0.02;
/// Distance over which a step is measured along a track, metres.
const STEP_BASE_M: f64 = 0.04;
/// Spacing of the simulated placements between two poses of a path, metres.
const INTERMEDIATE_SPACING_M: f64 = 0.05;

/// Which limit a pose breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitKind {
    /// Tilt above the rover's limit.
    Tilt,
    /// Step under a track above the limit.
    Step,
    /// Tip-over margin below the limit.
    TipOver,
    /// Belly clearance below the limit.
    Clearance,
    /// More tether used than there is.
    Tether,
    /// The DEM has no heights under the tracks.
    Unseen,
}

/// A broken limit and where.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LimitBreach {
    /// What was broken.
    pub limit: LimitKind,
    /// The value found (radians, metres).
    pub value: f64,
    /// The limit (radians, metres).
    pub allowed: f64,
    /// Index of the pose at or after which it happened.
    pub pose_index: usize,
    /// Where, metres in S.
    pub x: f64,
    /// Where, metres in S.
    pub y: f64,
}

impl std::fmt::Display for LimitBreach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (v, a, unit) = match self.limit {
            LimitKind::Tilt | LimitKind::TipOver => {
                (self.value.to_degrees(), self.allowed.to_degrees(), "°")
            }
            _ => (self.value, self.allowed, " m"),
        };
        write!(
            f,
            "{:?} {v:.3}{unit} (limit {a:.3}{unit}) at ({:.2}, {:.2}) m, pose {}",
            self.limit, self.x, self.y, self.pose_index
        )
    }
}

/// The simulation of a whole path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathSimulation {
    /// Attitude at each pose (`None` where the rover could not be placed).
    pub attitudes: Vec<Option<Attitude>>,
    /// Tether paid out at each pose, metres.
    pub tether_used_m: Vec<f64>,
    /// Every limit broken, at poses and between them.
    pub breaches: Vec<LimitBreach>,
    /// Largest tilt along the path (poses and between), radians.
    pub max_tilt_rad: f64,
    /// Smallest tip-over margin, radians.
    pub min_tip_margin_rad: f64,
    /// Smallest belly clearance, metres.
    pub min_clearance_m: f64,
    /// Largest step, metres.
    pub max_step_m: f64,
}

impl PathSimulation {
    /// True when no limit is broken.
    pub fn is_safe(&self) -> bool {
        self.breaches.is_empty()
    }
}

/// Places the rover at (x, y, heading) on the DEM; `None` when fewer than half the contact points
/// have a height.
pub fn place_rover(
    dem: &ElevationMap,
    rover: &RoverModel,
    x: f64,
    y: f64,
    heading: f64,
) -> Option<Attitude> {
    let (s, c) = heading.sin_cos();
    let to_site = |u: f64, v: f64| (x + u * c - v * s, y + u * s + v * c);
    let z_at = |u: f64, v: f64| {
        let (px, py) = to_site(u, v);
        dem.height_bilinear(px, py)
    };
    let half_l = 0.5 * rover.length_m;
    let half_g = 0.5 * rover.track_gauge_m();
    let n = ((rover.length_m / CONTACT_SPACING_M).round() as usize).max(2);
    let mut contacts = Vec::new();
    let mut expected = 0;
    for v in [half_g, -half_g] {
        for i in 0..=n {
            let u = -half_l + rover.length_m * i as f64 / n as f64;
            expected += 1;
            let z = z_at(u, v);
            if !z.is_nan() {
                contacts.push([u, v, z]);
            }
        }
    }
    if contacts.len() * 2 < expected {
        return None;
    }
    let (a, b, cc) = rest_plane(&contacts)?;
    let plane = |u: f64, v: f64| a + b * u + cc * v;
    // The tracks rock onto other contact points long before the rover tips, so it tips only when
    // the centre of mass passes over the outline of all the track contacts (on the rest plane).
    let support: Vec<[f64; 3]> = contacts
        .iter()
        .map(|p| [p[0], p[1], plane(p[0], p[1])])
        .collect();
    let normal = normalize([-b, -cc, 1.0]);
    let com = [
        normal[0] * rover.com_height_m,
        normal[1] * rover.com_height_m,
        a + normal[2] * rover.com_height_m,
    ];
    let tip_margin_rad = tip_margin(&support, com);
    // Belly: between the inner edges of the tracks, every 2 cm.
    let half_belly = (half_g - 0.5 * rover.track_width_m).max(0.0);
    let mut clearance_m = f64::INFINITY;
    let nb = ((2.0 * half_belly / CONTACT_SPACING_M).ceil() as usize).max(1);
    for i in 0..=n {
        let u = -half_l + rover.length_m * i as f64 / n as f64;
        for j in 0..=nb {
            let v = -half_belly + 2.0 * half_belly * j as f64 / nb as f64;
            let z = z_at(u, v);
            if !z.is_nan() {
                clearance_m = clearance_m.min(plane(u, v) + rover.belly_height_m - z);
            }
        }
    }
    let mut step_m: f64 = 0.0;
    let ns = (rover.length_m / 0.01).round() as usize;
    let lag = (STEP_BASE_M / 0.01).round() as usize;
    for v in [half_g, -half_g] {
        let zs: Vec<f64> = (0..=ns)
            .map(|i| z_at(-half_l + rover.length_m * i as f64 / ns as f64, v))
            .collect();
        for i in lag..zs.len() {
            let d = (zs[i] - zs[i - lag]).abs();
            if !d.is_nan() {
                step_m = step_m.max(d);
            }
        }
    }
    Some(Attitude {
        z_m: a,
        pitch_rad: b.atan(),
        roll_rad: cc.atan(),
        tilt_rad: b.hypot(cc).atan(),
        tip_margin_rad,
        clearance_m,
        step_m,
    })
}

/// The lowest plane z = a + b·u + c·v at u = v = 0 that no point lies above, resting on three
/// points whose triangle holds the origin.
fn rest_plane(points: &[[f64; 3]]) -> Option<(f64, f64, f64)> {
    let mut best: Option<(f64, f64, f64)> = None;
    let n = points.len();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let (p, q, r) = (points[i], points[j], points[k]);
                if !triangle_holds_origin(p, q, r) {
                    continue;
                }
                let Some(plane) = plane_through(p, q, r) else {
                    continue;
                };
                if best.is_some_and(|b| plane.0 >= b.0) {
                    continue;
                }
                let above_all = points
                    .iter()
                    .all(|s| s[2] <= plane.0 + plane.1 * s[0] + plane.2 * s[1] + 1e-9);
                if above_all {
                    best = Some(plane);
                }
            }
        }
    }
    best
}

fn triangle_holds_origin(p: [f64; 3], q: [f64; 3], r: [f64; 3]) -> bool {
    let cross = |a: [f64; 3], b: [f64; 3]| a[0] * b[1] - a[1] * b[0];
    let (d1, d2, d3) = (cross(p, q), cross(q, r), cross(r, p));
    let eps = 1e-12;
    (d1 >= -eps && d2 >= -eps && d3 >= -eps) || (d1 <= eps && d2 <= eps && d3 <= eps)
}

fn plane_through(p: [f64; 3], q: [f64; 3], r: [f64; 3]) -> Option<(f64, f64, f64)> {
    // Solve [1 u v] [a b c]ᵀ = z by Cramer's rule.
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let m = [[1.0, p[0], p[1]], [1.0, q[0], q[1]], [1.0, r[0], r[1]]];
    let d = det3(m);
    if d.abs() < 1e-12 {
        return None;
    }
    let z = [p[2], q[2], r[2]];
    let col = |k: usize| {
        let mut mk = m;
        for row in 0..3 {
            mk[row][k] = z[row];
        }
        det3(mk) / d
    };
    Some((col(0), col(1), col(2)))
}

/// Smallest angle about an edge of the support polygon's convex hull between the vertical and
/// the line from the edge to the centre of mass, positive while the centre is inside.
fn tip_margin(support: &[[f64; 3]], com: [f64; 3]) -> f64 {
    let hull = convex_hull(support);
    if hull.len() < 3 {
        return 0.0;
    }
    let centroid = hull.iter().fold([0.0; 3], |a, p| {
        [
            a[0] + p[0] / hull.len() as f64,
            a[1] + p[1] / hull.len() as f64,
            a[2] + p[2] / hull.len() as f64,
        ]
    });
    let mut margin = f64::INFINITY;
    for i in 0..hull.len() {
        let (p, q) = (hull[i], hull[(i + 1) % hull.len()]);
        let e = normalize(sub(q, p));
        let reject = |v: [f64; 3]| sub(v, scale(e, dot(v, e)));
        let l = reject(sub(com, p));
        let up = normalize(reject([0.0, 0.0, 1.0]));
        let mut h = cross(e, up);
        if dot(h, sub(centroid, p)) < 0.0 {
            h = scale(h, -1.0);
        }
        margin = margin.min(dot(l, h).atan2(dot(l, up)));
    }
    margin
}

/// Convex hull in (u, v) of the points, counter-clockwise (Andrew's monotone chain).
fn convex_hull(points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup_by(|a, b| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    if pts.len() < 3 {
        return pts;
    }
    let turn = |o: [f64; 3], a: [f64; 3], b: [f64; 3]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 3]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 3]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && turn(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}

/// Simulates a path of planar poses (x, y, heading) on the DEM: places the rover at every pose and
/// every 5 cm between poses (driving straight at the new heading, as the lander executes it),
/// and lists every limit broken.
pub fn simulate_path(
    dem: &ElevationMap,
    rover: &RoverModel,
    limits: &RoverLimits,
    tether: &TetherModel,
    poses: &[[f64; 3]],
) -> PathSimulation {
    let mut sim = PathSimulation {
        attitudes: Vec::with_capacity(poses.len()),
        tether_used_m: Vec::with_capacity(poses.len()),
        breaches: Vec::new(),
        max_tilt_rad: 0.0,
        min_tip_margin_rad: f64::INFINITY,
        min_clearance_m: f64::INFINITY,
        max_step_m: 0.0,
    };
    let mut used = poses
        .first()
        .map_or(0.0, |p| tether.paid_out_at(p[0], p[1]));
    for (i, p) in poses.iter().enumerate() {
        if i > 0 {
            let q = poses[i - 1];
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            used += d;
            let n = (d / INTERMEDIATE_SPACING_M).ceil() as usize;
            for j in 1..n {
                let f = j as f64 / n as f64;
                let (x, y) = (q[0] + f * (p[0] - q[0]), q[1] + f * (p[1] - q[1]));
                check_pose(&mut sim, dem, rover, limits, i, [x, y, p[2]]);
            }
        }
        let att = check_pose(&mut sim, dem, rover, limits, i, *p);
        sim.attitudes.push(att);
        sim.tether_used_m.push(used);
        if used > tether.length_m + 1e-9 {
            sim.breaches.push(LimitBreach {
                limit: LimitKind::Tether,
                value: used,
                allowed: tether.length_m,
                pose_index: i,
                x: p[0],
                y: p[1],
            });
        }
    }
    sim
}

fn check_pose(
    sim: &mut PathSimulation,
    dem: &ElevationMap,
    rover: &RoverModel,
    limits: &RoverLimits,
    pose_index: usize,
    p: [f64; 3],
) -> Option<Attitude> {
    let mut breach = |limit, value, allowed| {
        sim.breaches.push(LimitBreach {
            limit,
            value,
            allowed,
            pose_index,
            x: p[0],
            y: p[1],
        })
    };
    let Some(a) = place_rover(dem, rover, p[0], p[1], p[2]) else {
        breach(LimitKind::Unseen, 1.0, 0.5);
        return None;
    };
    // The margin takes at most MAX_TILT_MARGIN_SHARE of the limit: a cell whose σ is decimetres
    // (a possible shadow, a crease) must not turn the limit into 0° and refuse every pose on it;
    // the cost map's uncertainty layer prices such cells instead.
    let margin = (limits.tilt_sigma_k * tilt_sigma(dem, rover, p))
        .min(MAX_TILT_MARGIN_SHARE * limits.max_tilt_rad);
    let max_tilt = limits.max_tilt_rad - margin;
    if a.tilt_rad > max_tilt {
        breach(LimitKind::Tilt, a.tilt_rad, max_tilt);
    }
    if a.step_m > limits.max_step_m {
        breach(LimitKind::Step, a.step_m, limits.max_step_m);
    }
    if a.tip_margin_rad < limits.min_tip_margin_rad {
        breach(
            LimitKind::TipOver,
            a.tip_margin_rad,
            limits.min_tip_margin_rad,
        );
    }
    if a.clearance_m < limits.min_clearance_m {
        breach(LimitKind::Clearance, a.clearance_m, limits.min_clearance_m);
    }
    sim.max_tilt_rad = sim.max_tilt_rad.max(a.tilt_rad);
    sim.min_tip_margin_rad = sim.min_tip_margin_rad.min(a.tip_margin_rad);
    sim.min_clearance_m = sim.min_clearance_m.min(a.clearance_m);
    sim.max_step_m = sim.max_step_m.max(a.step_m);
    Some(a)
}

/// Largest share of the tilt limit the DEM-error margin ([`RoverLimits::tilt_sigma_k`]) may
/// take.
pub const MAX_TILT_MARGIN_SHARE: f64 = 0.25;

/// The tilt's uncertainty at pose `p` from the DEM's sigma raster ([`RoverLimits::tilt_sigma_k`]):
/// atan(√2 · σ_z / track gauge), σ_z at the footprint centre; 0 without a sigma raster.
fn tilt_sigma(dem: &ElevationMap, rover: &RoverModel, p: [f64; 3]) -> f64 {
    let sigma_z = dem
        .grid()
        .cell_of(p[0], p[1])
        .and_then(|(c, r)| dem.sigma_at(c, r))
        .filter(|s| s.is_finite())
        .map_or(0.0, f64::from);
    (std::f64::consts::SQRT_2 * sigma_z).atan2(rover.track_gauge_m().max(1e-3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    fn tilted(slope_deg: f64, along_x: bool) -> ElevationMap {
        let g = GridGeometry::new(-1.0, -1.0, 0.01, 200, 200).unwrap();
        let t = slope_deg.to_radians().tan();
        let h = (0..g.len())
            .map(|i| {
                let (x, y) = g.cell_centre(i % 200, i / 200);
                (t * if along_x { x } else { y }) as f32
            })
            .collect();
        ElevationMap::new(g, h).unwrap()
    }

    #[test]
    fn rover_on_a_plane_takes_its_slope_as_pitch_or_roll() {
        let rover = RoverModel::default();
        let a = place_rover(&tilted(10.0, true), &rover, 0.0, 0.0, 0.0).unwrap();
        assert!((a.pitch_rad.to_degrees() - 10.0).abs() < 0.05, "{a:?}");
        assert!(a.roll_rad.abs() < 1e-6);
        let a = place_rover(
            &tilted(10.0, true),
            &rover,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
        )
        .unwrap();
        assert!((a.roll_rad.to_degrees() + 10.0).abs() < 0.05, "{a:?}");
        // Sideways on a 10° plane the margin is the flat-ground margin less 10°.
        let flat = rover.static_tip_angle_rad();
        assert!(
            (a.tip_margin_rad - (flat - 10f64.to_radians())).abs() < 0.01,
            "{a:?}"
        );
        assert!((a.clearance_m - rover.belly_height_m).abs() < 1e-4);
    }

    #[test]
    fn tilt_margin_for_dem_error_refuses_a_slope_just_under_the_limit_where_sigma_is_large() {
        let rover = RoverModel::default();
        let limits = RoverLimits::default();
        let pose = [[0.0, 0.0, std::f64::consts::FRAC_PI_2]];
        let tether = TetherModel::default();
        // A 24° plane, 1° under the 25° limit: it passes without a sigma raster; with σ_z = 3 mm
        // (σ_tilt 1.2°, limit 23.8°) it is refused; with 1 mm (σ_tilt 0.4°) or k = 0 it passes.
        let plane = tilted(24.0, true);
        let n = plane.grid().len();
        let tilt_breach = |dem: &ElevationMap, limits: &RoverLimits| {
            simulate_path(dem, &rover, limits, &tether, &pose)
                .breaches
                .iter()
                .any(|b| b.limit == LimitKind::Tilt)
        };
        assert!(!tilt_breach(&plane, &limits));
        let sigma = |s: f32| plane.clone().with_sigma(vec![s; n]).unwrap();
        assert!(tilt_breach(&sigma(0.003), &limits));
        assert!(!tilt_breach(&sigma(0.001), &limits));
        let no_margin = RoverLimits {
            tilt_sigma_k: 0.0,
            ..limits.clone()
        };
        assert!(!tilt_breach(&sigma(0.003), &no_margin));
        // A σ of decimetres takes at most a quarter of the limit: a 15° plane passes under a
        // 0.5 m σ (uncapped, the limit would be below 0°), a 20° one does not.
        let gentle = tilted(15.0, true);
        let big = |dem: &ElevationMap| dem.clone().with_sigma(vec![0.5; n]).unwrap();
        assert!(!tilt_breach(&big(&gentle), &limits));
        assert!(tilt_breach(&big(&tilted(20.0, true)), &limits));
    }

    #[test]
    fn a_rock_under_one_track_rolls_the_rover_onto_it() {
        let rover = RoverModel::default();
        let mut dem = tilted(0.0, true);
        // A 4 cm box under the left track (y = +gauge/2), 6 cm long, at the middle.
        let g = *dem.grid();
        for row in 0..200 {
            for col in 0..200 {
                let (x, y) = g.cell_centre(col, row);
                if x.abs() < 0.03 && (y - 0.5 * rover.track_gauge_m()).abs() < 0.04 {
                    dem.heights_mut()[row * 200 + col] = 0.04;
                }
            }
        }
        let a = place_rover(&dem, &rover, 0.0, 0.0, 0.0).unwrap();
        // Resting on the rock and the two ends of the right track: the plane is 4 cm up at the
        // left track, 0 at the right: roll atan(0.04 / gauge).
        let expect = (0.04 / rover.track_gauge_m()).atan();
        assert!((a.roll_rad - expect).abs() < 0.03, "{a:?} expect {expect}");
        assert!(a.step_m > 0.035);
        let sim = simulate_path(
            &dem,
            &rover,
            &RoverLimits {
                max_step_m: 0.03,
                ..Default::default()
            },
            &TetherModel::default(),
            &[[0.0, 0.0, 0.0]],
        );
        assert!(sim.breaches.iter().any(|b| b.limit == LimitKind::Step));
    }
}
