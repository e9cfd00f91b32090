//! The planner's headline advantage (BENCHMARKS.md, path planning: hierarchical >= 5x faster
//! than the best full search at <= 5 % higher cost) as a deterministic work ratio in the default
//! suite, not a time: on the bench's fixed map (the true DEM of sim-hw's default scene, the
//! 7 x 7 m area east of the lander at 1 cm, seed 1) and the bench's seeded start/goal pairs, the
//! states each search handles, i.e. the states its heading-aware heuristic's Dijkstra settled plus
//! the states its A* expanded (`PlannedPath::heuristic_settled` + `expanded`), hierarchical
//! (corridor levels, then the lattice search inside the corridor) against the full-resolution
//! search with the same heuristic (the bench's reference). The corridor levels' own searches on
//! 0.4 m and 0.1 m cells are not counted (a few thousand cells; the bench times them at 4 ms).

use formats::dem_raster::{ElevationMap, GridGeometry};
use planning::{PlanarPose, Planner, PlannerConfig, SearchMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim_hw::Scene;
use sim_hw::terrain::build_terrain;

#[test]
fn hierarchical_search_handles_5x_fewer_states_than_the_full_search() {
    let terrain = build_terrain(&Scene::default()).unwrap();
    let (b, cell) = ([1.0, 8.0, -3.5, 3.5], 0.01);
    let (w, h) = (700, 700);
    let grid = GridGeometry::new(b[0], b[2], cell, w, h).unwrap();
    let dem = ElevationMap::new(grid, terrain.sample_grid(b[0], b[2], cell, w, h)).unwrap();
    let mut config = PlannerConfig::default();
    config.tether.length_m = 100.0;
    config.lattice.heuristic_weight = 1.0;
    let planner = Planner::new(&dem, config);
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
    // The bench's pairs of this area (seed 5), the first four.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut ratios = Vec::new();
    let mut cost_ratios = Vec::new();
    let mut tries = 0;
    while ratios.len() < 4 && tries < 80 {
        tries += 1;
        let pick = |rng: &mut ChaCha8Rng| {
            let (x, y) = passable[rng.gen_range(0..passable.len())];
            PlanarPose {
                x,
                y,
                heading: rng.gen_range(-3.1..3.1),
            }
        };
        let start = pick(&mut rng);
        let goal = pick(&mut rng);
        if (goal.x - start.x).hypot(goal.y - start.y) < 5.0 {
            continue;
        }
        let hier = planner.plan(start, goal, SearchMode::Hierarchical);
        let full = planner.plan(start, goal, SearchMode::FullResolution);
        // A pair the full search solves must be solved by the hierarchy too (skipping it would
        // flatter the ratio); a pair neither solves is not a pair of this comparison.
        let (hier, full) = match (hier, full) {
            (Ok(hier), Ok(full)) => (hier, full),
            (Err(e), Ok(_)) => panic!("the hierarchy failed where the full search planned: {e}"),
            _ => continue,
        };
        assert_eq!(
            hier.mode,
            SearchMode::Hierarchical,
            "fell back to the full search"
        );
        assert!(hier.heuristic_settled > 0 && full.heuristic_settled > 0);
        let work = |p: &planning::PlannedPath| (p.heuristic_settled + p.expanded) as f64;
        let ratio = work(&full) / work(&hier);
        eprintln!(
            "({:.2}, {:.2}) → ({:.2}, {:.2}): hierarchical {} settled + {} expanded, full {} + {}: work ratio {ratio:.1}, cost ratio {:.4}",
            start.x,
            start.y,
            goal.x,
            goal.y,
            hier.heuristic_settled,
            hier.expanded,
            full.heuristic_settled,
            full.expanded,
            hier.cost / full.cost
        );
        ratios.push(ratio);
        cost_ratios.push(hier.cost / full.cost);
    }
    assert_eq!(ratios.len(), 4, "only {} pairs planned", ratios.len());
    ratios.sort_by(f64::total_cmp);
    cost_ratios.sort_by(f64::total_cmp);
    let median = 0.5 * (ratios[1] + ratios[2]);
    let cost_median = 0.5 * (cost_ratios[1] + cost_ratios[2]);
    eprintln!(
        "work ratio median {median:.1}, least {:.1}; cost ratio median {cost_median:.4}, worst {:.4}",
        ratios[0], cost_ratios[3]
    );
    // Deterministic (fixed map, pairs and code). Measured: work ratios 7.8, 3.7, 7.4, 7.4 (median
    // 7.4; the bench's time speed-ups on the same 8 pairs: 8.5x median, 4.4x worst, the 3.7 pair
    // being the one where the second route joins), cost ratio median 1.019, worst 1.084. 9 s.
    assert!(median >= 5.0, "work ratio median {median:.2} under 5");
    assert!(
        cost_median <= 1.05,
        "cost ratio median {cost_median:.4} over 1.05"
    );
}
