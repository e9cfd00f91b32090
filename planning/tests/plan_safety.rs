//! Safety of returned paths on rocky scenes: the planner plans on a measured DEM (the truth at
//! 2 cm plus 3 mm of height noise) and every path it returns is driven on the *true* terrain (the
//! scene's height function, no raster) by an independent judge written in this test from the
//! rover's geometry (`rover_placement`: rigid tracks, rest plane, tip-over, step, clearance; not
//! the planner's `simulate_path`); none may exceed the rover's tilt, step, tip-over or clearance
//! limits. The scenes are rockier than `sim-hw`'s default (1 rock/m², 15–90 cm) so that driving
//! the straight line between the same pairs breaks a limit on the true terrain in a measured
//! share of the pairs (asserted: the control shows the judge and the scenes can fail a path).
//! The measured DEM carries its sigma raster (3 mm), from which the simulation keeps its tilt
//! margin for DEM error ([`planning::rover::RoverLimits::tilt_sigma_k`]).

mod plan_scene;
mod rover_placement;

use formats::dem_raster::GridGeometry;
use plan_scene::{RockyScene, SceneParams};
use planning::rover::{RoverLimits, RoverModel};
use planning::{PlanarPose, Planner, PlannerConfig, SearchMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rover_placement::Placement;

/// Whether the judge's worst placement breaks one of the rover's limits (the limits themselves,
/// without the planner's DEM-error margin: this is the truth). Clearance is allowed the judge's
/// own resolution below the limit ([`CLEARANCE_RESOLUTION_M`]).
fn breaks(p: &Placement, limits: &RoverLimits) -> bool {
    p.tilt_rad > limits.max_tilt_rad
        || p.step_m > limits.max_step_m
        || p.tip_margin_rad < limits.min_tip_margin_rad
        || p.clearance_m < limits.min_clearance_m - CLEARANCE_RESOLUTION_M
}

/// What the judge cannot tell from touching, metres: its belly samples are 1 cm apart and its
/// rest plane's slope is found to 8·10⁻⁴ (0.14 mm over the rover's half length). A belly
/// grazing a rock top between two samples reads a few tenths of a millimetre either side of 0
/// (measured: −0.02 mm on scene 3, the least of the 88 paths).
const CLEARANCE_RESOLUTION_M: f64 = 0.001;

/// The scene's true height function tabulated every 5 mm (4x finer than the planner's DEM) over
/// its bounds plus 0.3 m, read bilinearly: the judge makes ~10^5 placements of ~500 heights each,
/// and the function (32 sines and every rock) costs 0.6 µs a height.
struct TrueTerrain {
    x0: f64,
    y0: f64,
    n: usize,
    z: Vec<f64>,
}

impl TrueTerrain {
    const CELL_M: f64 = 0.005;

    fn sample(scene: &RockyScene, bounds: [f64; 4]) -> Self {
        let (x0, y0) = (bounds[0] - 0.3, bounds[2] - 0.3);
        let side = (bounds[1] - bounds[0]).max(bounds[3] - bounds[2]) + 0.6;
        let n = (side / Self::CELL_M).ceil() as usize + 1;
        let z = (0..n * n)
            .into_par_iter()
            .map(|i| {
                let (c, r) = (i % n, i / n);
                scene.height(x0 + c as f64 * Self::CELL_M, y0 + r as f64 * Self::CELL_M)
            })
            .collect();
        Self { x0, y0, n, z }
    }

    fn height(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = ((x - self.x0) / Self::CELL_M, (y - self.y0) / Self::CELL_M);
        let (c, r) = (fx.floor(), fy.floor());
        assert!(
            c >= 0.0 && r >= 0.0 && (c as usize) + 1 < self.n && (r as usize) + 1 < self.n,
            "the judge left the tabulated truth at ({x:.2}, {y:.2})"
        );
        let (tx, ty) = (fx - c, fy - r);
        let i = r as usize * self.n + c as usize;
        let (z00, z10, z01, z11) = (
            self.z[i],
            self.z[i + 1],
            self.z[i + self.n],
            self.z[i + self.n + 1],
        );
        (z00 * (1.0 - tx) + z10 * tx) * (1.0 - ty) + (z01 * (1.0 - tx) + z11 * tx) * ty
    }
}

/// Least share of the 100 straight-line controls that must break a limit (see the assertion).
const CONTROL_MIN: usize = 25;

#[test]
fn no_returned_path_breaks_slope_step_or_tip_over_limits_on_true_terrain() {
    let bounds = [1.0, 5.0, -2.0, 2.0];
    let params = SceneParams {
        rock_density_per_m2: 1.0,
        rock_d_min_m: 0.15,
        relief_rms_m: 0.08,
        relief_wavelength_m: 8.0,
        crater_count: 3,
        ..Default::default()
    };
    // The default limits, with their one-sigma tilt margin for DEM error (`tilt_sigma_k`) from
    // the measured DEM's sigma raster: without it (k = 0) the worst true tilt was 24.9°.
    let config = PlannerConfig {
        max_replans: 10,
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(100);
    let (mut planned, mut refused, mut tried, mut straight_unsafe) = (0, 0, 0, 0);
    let mut worst_tilt: f64 = 0.0;
    let mut worst_step: f64 = 0.0;
    let mut worst_margin = f64::INFINITY;
    let mut worst_clearance = f64::INFINITY;
    let mut placements = 0;
    for seed in 0..4 {
        let scene = RockyScene::new(seed, bounds, params);
        let mut pairs = Vec::new();
        let measured = scene
            .measured(
                GridGeometry::new(1.0, -2.0, 0.02, 200, 200).unwrap(),
                0.003,
                seed + 50,
            )
            .with_sigma(vec![0.003; 200 * 200])
            .unwrap();
        let planner = Planner::new(&measured, config.clone());
        let map = planner.cost_map();
        let g = *map.grid();
        let passable: Vec<(f64, f64)> = (0..g.len())
            .filter(|&i| {
                map.blocked()[i] == 0
                    && planner
                        .lattice()
                        .inside(g.width, g.height, i % g.width, i / g.width)
            })
            .map(|i| g.cell_centre(i % g.width, i / g.width))
            .collect();
        assert!(
            passable.len() > g.len() / 3,
            "scene {seed} is mostly impassable"
        );
        for _ in 0..25 {
            let pick = |rng: &mut ChaCha8Rng| {
                let (x, y) = passable[rng.gen_range(0..passable.len())];
                PlanarPose {
                    x,
                    y,
                    heading: rng.gen_range(-3.1..3.1),
                }
            };
            let start = pick(&mut rng);
            let mut goal = pick(&mut rng);
            while (goal.x - start.x).hypot(goal.y - start.y) < 1.0 {
                goal = pick(&mut rng);
            }
            tried += 1;
            // Control: the straight line between the two, driven blind.
            let straight = [
                [start.x, start.y, start.heading],
                [goal.x, goal.y, goal.heading],
            ];
            let plan = planner.plan(start, goal, SearchMode::Hierarchical).ok();
            let poses = plan.map(|plan| {
                plan.poses
                    .iter()
                    .map(|p| [p.pose.x, p.pose.y, p.pose.heading])
                    .collect::<Vec<[f64; 3]>>()
            });
            pairs.push((straight, poses));
        }
        // Judged on the true height function (not `simulate_path`, not the planner's DEM).
        let truth = TrueTerrain::sample(&scene, bounds);
        let z = |x: f64, y: f64| truth.height(x, y);
        let judged: Vec<_> = pairs
            .par_iter()
            .map(|(straight, poses)| {
                (
                    rover_placement::drive(&z, &config.rover, straight),
                    poses
                        .as_ref()
                        .map(|poses| (rover_placement::drive(&z, &config.rover, poses), poses)),
                )
            })
            .collect();
        for (blind, on_truth) in judged {
            if breaks(&blind, &config.limits) {
                straight_unsafe += 1;
            }
            let Some((on_truth, poses)) = on_truth else {
                refused += 1;
                continue;
            };
            planned += 1;
            assert!(
                !breaks(&on_truth, &config.limits),
                "scene {seed}: path {:?} → {:?} breaks on the true terrain: {on_truth:?}",
                poses.first(),
                poses.last()
            );
            worst_tilt = worst_tilt.max(on_truth.tilt_rad);
            worst_step = worst_step.max(on_truth.step_m);
            worst_margin = worst_margin.min(on_truth.tip_margin_rad);
            worst_clearance = worst_clearance.min(on_truth.clearance_m);
            placements += on_truth.placements;
        }
    }
    eprintln!(
        "{planned}/{tried} planned ({refused} without path; {straight_unsafe} straight lines unsafe); judged on the true terrain ({placements} placements): max tilt {:.1}° (limit {:.1}°), max step {:.3} m (limit {:.3}), min tip margin {:.1}° (limit {:.1}°), min clearance {:.3} m (limit {:.3})",
        worst_tilt.to_degrees(),
        config.limits.max_tilt_rad.to_degrees(),
        worst_step,
        config.limits.max_step_m,
        worst_margin.to_degrees(),
        config.limits.min_tip_margin_rad.to_degrees(),
        worst_clearance,
        config.limits.min_clearance_m,
    );
    assert_eq!(tried, 100);
    assert!(
        planned >= 60,
        "only {planned} of {tried} pairs got a path: the test would say little"
    );
    // The control (fixed seeds, deterministic): 34 of the 100 straight lines break a limit on
    // the true terrain (35 on the height function itself, 27 by `simulate_path` on a 1 cm raster).
    assert!(
        straight_unsafe >= CONTROL_MIN,
        "only {straight_unsafe} of {tried} straight lines break a limit on the true terrain: the scenes (or the judge) no longer test anything"
    );
}

/// The judge itself against known answers: a plane tilted 20°, a 5 cm ledge, a flat floor.
#[test]
fn placement_judge_reads_tilt_step_and_clearance_of_known_terrain() {
    let rover = RoverModel::default();
    let t = 20f64.to_radians().tan();
    for heading in [0.0, 0.7, 2.0] {
        let slope = |x: f64, _y: f64| t * x;
        let p = rover_placement::place(&slope, &rover, 1.0, 0.0, heading);
        // Tilt is exact for a plane but for the slope search's step (8e-4 in tan, 0.05°).
        assert!(
            (p.tilt_rad.to_degrees() - 20.0).abs() < 0.1,
            "tilt {:.3}° at heading {heading}",
            p.tilt_rad.to_degrees()
        );
        assert!(p.clearance_m > rover.belly_height_m - 1e-3);
    }
    // Flat floor: no tilt, no step, the belly at its height, the static tip angle sideways.
    let flat = |_x: f64, _y: f64| 0.0;
    let p = rover_placement::place(&flat, &rover, 0.0, 0.0, 0.3);
    assert!(p.tilt_rad < 1e-3 && p.step_m < 1e-12);
    assert!((p.clearance_m - rover.belly_height_m).abs() < 1e-3);
    let sideways = (0.5 * rover.width_m).atan2(rover.com_height_m);
    assert!((p.tip_margin_rad - sideways).abs() < 1e-3);
    // A 5 cm ledge across the track at x = 0.05: the step is the ledge.
    let ledge = |x: f64, _y: f64| if x > 0.05 { 0.05 } else { 0.0 };
    let p = rover_placement::place(&ledge, &rover, 0.0, 0.0, 0.0);
    assert!((p.step_m - 0.05).abs() < 1e-12, "step {}", p.step_m);
    // A 6 cm rock under the belly between the tracks: clearance 3 − 6 = −3 cm.
    let rock = |x: f64, y: f64| if x.hypot(y) < 0.03 { 0.06 } else { 0.0 };
    let p = rover_placement::place(&rock, &rover, 0.0, 0.0, 0.0);
    assert!(
        (p.clearance_m + 0.03).abs() < 1e-3,
        "clearance {}",
        p.clearance_m
    );
}
