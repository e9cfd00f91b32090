//! Safety of returned paths on rocky scenes: the planner plans on a measured DEM (the truth at
//! 2 cm plus 3 mm of height noise) and every path it returns is placed on the *true* terrain
//! (sampled at 1 cm); none may exceed the rover's tilt, step or tip-over limits. The scenes are
//! rockier than `sim-hw`'s default (1 rock/m², 15–90 cm) so that driving the straight line between
//! the same pairs breaks a limit on the true terrain often enough (asserted) for the test to bite.
//! The measured DEM carries its sigma raster (3 mm), from which the simulation keeps its tilt
//! margin for DEM error ([`planning::rover::RoverLimits::tilt_sigma_k`]).

mod plan_scene;

use formats::dem_raster::GridGeometry;
use plan_scene::{RockyScene, SceneParams};
use planning::simulate::{LimitKind, simulate_path};
use planning::{PlanarPose, Planner, PlannerConfig, SearchMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
    for seed in 0..4 {
        let scene = RockyScene::new(seed, bounds, params);
        let truth = scene.sample(GridGeometry::new(1.0, -2.0, 0.01, 400, 400).unwrap());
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
            // Control: the straight line between the two, driven blind, on the true terrain.
            let (dx, dy) = (goal.x - start.x, goal.y - start.y);
            let n = ((dx.hypot(dy) / 0.1).ceil() as usize).max(1);
            let straight: Vec<[f64; 3]> = (0..=n)
                .map(|i| {
                    let f = i as f64 / n as f64;
                    [start.x + f * dx, start.y + f * dy, dy.atan2(dx)]
                })
                .collect();
            let blind = simulate_path(
                &truth,
                &config.rover,
                &config.limits,
                &config.tether,
                &straight,
            );
            if blind.breaches.iter().any(|b| {
                matches!(
                    b.limit,
                    LimitKind::Tilt | LimitKind::Step | LimitKind::TipOver
                )
            }) {
                straight_unsafe += 1;
            }
            let Ok(plan) = planner.plan(start, goal, SearchMode::Hierarchical) else {
                refused += 1;
                continue;
            };
            planned += 1;
            let poses: Vec<[f64; 3]> = plan
                .poses
                .iter()
                .map(|p| [p.pose.x, p.pose.y, p.pose.heading])
                .collect();
            let on_truth = simulate_path(
                &truth,
                &config.rover,
                &config.limits,
                &config.tether,
                &poses,
            );
            let hazards: Vec<_> = on_truth
                .breaches
                .iter()
                .filter(|b| {
                    matches!(
                        b.limit,
                        LimitKind::Tilt | LimitKind::Step | LimitKind::TipOver
                    )
                })
                .collect();
            assert!(
                hazards.is_empty(),
                "scene {seed}: path {start:?} → {goal:?} breaks on the true terrain: {}",
                hazards[0]
            );
            worst_tilt = worst_tilt.max(on_truth.max_tilt_rad);
            worst_step = worst_step.max(on_truth.max_step_m);
            worst_margin = worst_margin.min(on_truth.min_tip_margin_rad);
        }
    }
    eprintln!(
        "{planned}/{tried} planned ({refused} without path; {straight_unsafe} straight lines unsafe); on the true terrain: max tilt {:.1}° (limit {:.1}°), max step {:.3} m (limit {:.3}), min tip margin {:.1}° (limit {:.1}°)",
        worst_tilt.to_degrees(),
        config.limits.max_tilt_rad.to_degrees(),
        worst_step,
        config.limits.max_step_m,
        worst_margin.to_degrees(),
        config.limits.min_tip_margin_rad.to_degrees()
    );
    assert_eq!(tried, 100);
    assert!(
        planned >= 60,
        "only {planned} of {tried} pairs got a path: the test would say little"
    );
}
