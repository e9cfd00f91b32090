//! The hierarchical planner through a gap narrower than its low-resolution cells: the corridor
//! map, which refuses cells less than half passable, has no route, and the planner still plans
//! through the gap inside a corridor (it retries the corridor with every partly passable cell)
//! instead of calling the goal unreachable.

use formats::dem_raster::{ElevationMap, GridGeometry};
use planning::corridor::{CorridorConfig, find_corridor};
use planning::cost_map::TravelCostMap;
use planning::{PlanarPose, Planner, PlannerConfig, SearchMode};

#[test]
fn hierarchical_plan_passes_a_gap_the_low_resolution_map_closes() {
    let n = 150;
    let grid = GridGeometry::new(0.0, 0.0, 0.02, n, n).unwrap();
    let dem = ElevationMap::new(grid, vec![0.0; n * n]).unwrap();
    // A 40 cm thick wall across the map (rows 60..80, y 1.4..1.8 m) with an 8 cm gap at
    // x 1.52..1.60 m: its 0.4 m block is 20 % passable.
    let mut blocked = vec![0u8; n * n];
    for row in 60..80 {
        for col in (0..76).chain(80..n) {
            blocked[row * n + col] = 2;
        }
    }
    let map = TravelCostMap::from_costs(grid, vec![0.1; n * n], blocked).unwrap();
    let config = PlannerConfig::default();
    let (s, g) = ((70, 25), (70, 124));
    assert!(
        find_corridor(&map, s, g, &config.corridor, 1).is_none(),
        "the low-resolution map must have no route for this test to bite"
    );
    let any = CorridorConfig {
        min_passable_fraction: 0.0,
        ..config.corridor.clone()
    };
    assert!(find_corridor(&map, s, g, &any, 1).is_some());

    let planner = Planner::with_cost_map(&dem, map, config);
    let down = -std::f64::consts::FRAC_PI_2;
    let start = PlanarPose {
        x: 1.41,
        y: 2.49,
        heading: down,
    };
    let goal = PlanarPose {
        x: 1.41,
        y: 0.51,
        heading: down,
    };
    let hier = planner.plan(start, goal, SearchMode::Hierarchical).unwrap();
    let full = planner
        .plan(start, goal, SearchMode::FullResolution)
        .unwrap();
    assert_eq!(hier.mode, SearchMode::Hierarchical);
    assert!(
        hier.cost <= full.cost * 1.05,
        "hierarchical {} vs full {}",
        hier.cost,
        full.cost
    );
    // The path crosses the wall's rows inside the gap.
    let in_wall: Vec<_> = hier
        .poses
        .iter()
        .filter(|p| p.pose.y > 1.4 && p.pose.y < 1.8)
        .collect();
    assert!(!in_wall.is_empty());
    assert!(
        in_wall.iter().all(|p| p.pose.x > 1.52 && p.pose.x < 1.6),
        "a pose in the wall outside the gap"
    );
}
