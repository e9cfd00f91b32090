//! The refinement search without a corridor is optimal over its state lattice: on random cost maps
//! it returns the same cost as an independent Dijkstra over the same lattice (the oracle below,
//! written separately from the planner's A*: no heuristic, f64 costs, its own tether term).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use formats::dem_raster::GridGeometry;
use planning::cost_map::TravelCostMap;
use planning::lattice::{HEADING_COUNT, HeuristicKind, LatticeConfig, StateLattice};
use planning::rover::RoverModel;
use planning::search::{
    LatticeState, SearchRegion, TetherLimit, lattice_a_star, lattice_a_star_with,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(PartialEq)]
struct Entry(f64, usize);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0)
    }
}

/// Plain Dijkstra over (col, row, heading) with the lattice's operators; `None` if unreachable.
fn dijkstra_oracle(
    map: &TravelCostMap,
    lattice: &StateLattice,
    start: LatticeState,
    goal: LatticeState,
    anchor: (f64, f64),
) -> Option<f64> {
    let g = map.grid();
    let (w, h) = (g.width, g.height);
    let idx = |c: usize, r: usize, k: usize| (r * w + c) * HEADING_COUNT + k;
    let radius = |c: usize, r: usize| (c as f64 - anchor.0).hypot(r as f64 - anchor.1) * g.cell_m;
    let mut dist = vec![f64::INFINITY; w * h * HEADING_COUNT];
    let s = idx(start.col, start.row, start.heading);
    dist[s] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Entry(0.0, s));
    while let Some(Entry(d, i)) = heap.pop() {
        if d > dist[i] {
            continue;
        }
        let (k, cell) = (i % HEADING_COUNT, i / HEADING_COUNT);
        let (c, r) = (cell % w, cell / w);
        if (c, r, k) == (goal.col, goal.row, goal.heading) {
            return Some(d);
        }
        for op in &lattice.operators[k] {
            let mut cost = 0.0f64;
            let (mut nc, mut nr) = (c as i64, r as i64);
            if let Some(ri) = op.rotation {
                match lattice.rotation_cost(map, &lattice.rotations[ri], c, r) {
                    Some(x) => cost += f64::from(x),
                    None => continue,
                }
            }
            if let Some(ti) = op.translation {
                let t = &lattice.translations[ti];
                match lattice.translation_cost(map, t, c, r) {
                    Some(x) => cost += f64::from(x),
                    None => continue,
                }
                nc += i64::from(t.dcol);
                nr += i64::from(t.drow);
            }
            if nc < 0 || nr < 0 || nc as usize >= w || nr as usize >= h {
                continue;
            }
            let (nc, nr) = (nc as usize, nr as usize);
            if !lattice.inside(w, h, nc, nr) {
                continue;
            }
            cost += lattice.config.tether_per_m * (radius(nc, nr) - radius(c, r)).max(0.0);
            let j = idx(nc, nr, op.to_heading);
            if d + cost < dist[j] {
                dist[j] = d + cost;
                heap.push(Entry(d + cost, j));
            }
        }
    }
    None
}

fn random_map(rng: &mut ChaCha8Rng, n: usize) -> TravelCostMap {
    let g = GridGeometry::new(0.0, 0.0, 0.02, n, n).unwrap();
    // Smooth-ish random costs (blocks of 4 cells) with 12 % impassable blocks.
    let bw = n.div_ceil(4);
    let block_cost: Vec<f32> = (0..bw * bw).map(|_| rng.gen_range(0.0..3.0)).collect();
    let block_bad: Vec<bool> = (0..bw * bw).map(|_| rng.gen_bool(0.12)).collect();
    let mut cost = vec![0.0; g.len()];
    let mut blocked = vec![0u8; g.len()];
    for r in 0..n {
        for c in 0..n {
            let b = (r / 4) * bw + c / 4;
            cost[r * n + c] = block_cost[b] + rng.gen_range(0.0..0.5);
            if block_bad[b] {
                blocked[r * n + c] = 2;
            }
        }
    }
    TravelCostMap::from_costs(g, cost, blocked).unwrap()
}

fn random_passable_state(
    rng: &mut ChaCha8Rng,
    map: &TravelCostMap,
    lattice: &StateLattice,
) -> LatticeState {
    let g = map.grid();
    loop {
        let (c, r) = (rng.gen_range(0..g.width), rng.gen_range(0..g.height));
        if map.blocked()[r * g.width + c] == 0 && lattice.inside(g.width, g.height, c, r) {
            return LatticeState {
                col: c,
                row: r,
                heading: rng.gen_range(0..HEADING_COUNT),
            };
        }
    }
}

/// The planner's default: the heading-aware heuristic with its Dijkstra stopped at the start's
/// cost-to-go.
#[test]
fn refinement_without_corridor_matches_dijkstra_oracle_on_random_cost_maps() {
    compare_with_oracle(None, None);
}

/// The heading-aware relaxation over the whole region (its Dijkstra not stopped) is admissible
/// and consistent: over the whole map it returns the oracle's cost too.
#[test]
fn heading_aware_heuristic_search_matches_dijkstra_oracle_on_random_cost_maps() {
    compare_with_oracle(Some(HeuristicKind::HeadingDijkstra), Some(-1.0));
}

/// The heading-aware heuristic capped where its Dijkstra stopped, at 5 % above the start's
/// cost-to-go, is still admissible.
#[test]
fn stopped_heading_dijkstra_search_matches_dijkstra_oracle_on_random_cost_maps() {
    compare_with_oracle(Some(HeuristicKind::HeadingDijkstra), Some(0.05));
}

/// The cell-only relaxed-Dijkstra heuristic (session 2's) is admissible too.
#[test]
fn relaxed_dijkstra_heuristic_search_matches_dijkstra_oracle_on_random_cost_maps() {
    compare_with_oracle(Some(HeuristicKind::RelaxedDijkstra), None);
}

/// A* over the whole map (the configured heuristic, or `kind`; the configured Dijkstra stop, or
/// `stop`) against the oracle on 6 random maps × 3 pose pairs.
fn compare_with_oracle(kind: Option<HeuristicKind>, stop: Option<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let rover = RoverModel::default();
    let mut config = LatticeConfig::default();
    if let Some(x) = stop {
        config.heuristic_stop = x;
    }
    let mut compared = 0;
    let mut unreachable_agreed = 0;
    for _ in 0..6 {
        let map = random_map(&mut rng, 72);
        let lattice = StateLattice::new(&rover, &config, map.grid().cell_m);
        for _ in 0..3 {
            let s = random_passable_state(&mut rng, &map, &lattice);
            let goal = random_passable_state(&mut rng, &map, &lattice);
            let anchor = (-10.0, 36.0);
            let tether = TetherLimit {
                anchor_cell: anchor,
                budget_m: 1e6,
            };
            let region = SearchRegion::whole(&map);
            let astar = match kind {
                None => lattice_a_star(&map, &lattice, &region, s, goal, &tether),
                Some(k) => lattice_a_star_with(&map, &lattice, &region, s, goal, &tether, k),
            };
            let oracle = dijkstra_oracle(&map, &lattice, s, goal, anchor);
            match (astar, oracle) {
                (Ok(found), Some(best)) => {
                    let rel = (found.cost - best).abs() / best.max(1e-9);
                    assert!(
                        rel < 1e-4,
                        "A* {} vs Dijkstra {best} ({s:?} → {goal:?})",
                        found.cost
                    );
                    // The returned path is a chain of lattice operators whose costs add up.
                    let sum: f64 = found.steps.iter().map(|p| p.cost).sum();
                    assert!((sum - found.cost).abs() < 1e-3 * found.cost.max(1.0));
                    assert_eq!(found.steps.first().unwrap().state, s);
                    assert_eq!(found.steps.last().unwrap().state, goal);
                    compared += 1;
                }
                (Err(_), None) => unreachable_agreed += 1,
                (a, o) => panic!("A* {a:?} but oracle {o:?} for {s:?} → {goal:?}"),
            }
        }
    }
    assert!(
        compared >= 12,
        "only {compared} reachable pairs ({unreachable_agreed} unreachable)"
    );
}
