//! The hierarchy's value (paper section 4.2), side by side in one run: planning time and path cost
//! of the hierarchical search (corridor, then the lattice inside it) against the full-resolution
//! lattice search without a corridor, on the same DEMs, start and goal poses.
//!
//! Scenes: the synthetic rocky site of `ground/tests/plan_scene` with `sim-hw`'s default terrain
//! statistics, measured with 3 mm of height noise: a 7 × 7 m area at 1 cm cells and a 20 × 20 m
//! area at 2 cm cells (around the lander), 16 headings. Times are the search only (corridor +
//! lattice A*, including the heuristic's relaxed Dijkstra); the cost map is built once per scene
//! and timed apart.
//!
//! Run: `cargo bench -p ground --bench plan_hierarchy` (add `-- --pairs N` for more pairs,
//! `-- --weight W` to weight the hierarchical search's heuristic).

#[path = "../tests/plan_scene/mod.rs"]
mod plan_scene;

use std::time::Instant;

use ground::dem_raster::GridGeometry;
use ground::plan::{PlanarPose, Planner, PlannerConfig, SearchMode};
use plan_scene::{RockyScene, SceneParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Row {
    scene: &'static str,
    hier_s: f64,
    full_s: f64,
    hier_cost: f64,
    full_cost: f64,
    hier_states: usize,
    full_states: usize,
    length_m: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let pairs = args
        .iter()
        .position(|a| a == "--pairs")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(5usize);
    let weight = args
        .iter()
        .position(|a| a == "--weight")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0f64);
    println!("hierarchical heuristic weight {weight}");
    let scenes: [(&'static str, [f64; 4], f64, f64); 2] = [
        ("7x7 m @ 1 cm", [1.0, 8.0, -3.5, 3.5], 0.01, 5.0),
        ("20x20 m @ 2 cm", [-10.0, 10.0, -10.0, 10.0], 0.02, 14.0),
    ];
    let mut rows = Vec::new();
    for (si, (name, b, cell, min_dist)) in scenes.into_iter().enumerate() {
        let scene = RockyScene::new(11 + si as u64, b, SceneParams::default());
        let w = ((b[1] - b[0]) / cell).round() as usize;
        let h = ((b[3] - b[2]) / cell).round() as usize;
        let dem = scene.measured(
            GridGeometry::new(b[0], b[2], cell, w, h).unwrap(),
            0.003,
            99,
        );
        let mut config = PlannerConfig::default();
        // Long diagonals of the 20 m area need more than the 25 m default tether.
        config.tether.length_m = 100.0;
        let t0 = Instant::now();
        let planner = Planner::new(&dem, config.clone());
        let cost_map_s = t0.elapsed().as_secs_f64();
        // The hierarchical planner may weight its heuristic (`-- --weight W`, default 1: optimal
        // inside the corridor); the reference full-resolution search is always optimal.
        let mut hier_config = config;
        hier_config.lattice.heuristic_weight = weight;
        let hier_planner = Planner::with_cost_map(&dem, planner.cost_map().clone(), hier_config);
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
        println!(
            "{name}: {w} x {h} cells, cost map {cost_map_s:.2} s, {:.0} % passable",
            100.0 * passable.len() as f64 / g.len() as f64
        );
        let mut rng = ChaCha8Rng::seed_from_u64(5 + si as u64);
        let mut done = 0;
        while done < pairs {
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
            if (goal.x - start.x).hypot(goal.y - start.y) < min_dist {
                continue;
            }
            let hier = hier_planner.plan(start, goal, SearchMode::Hierarchical);
            let full = planner.plan(start, goal, SearchMode::FullResolution);
            match (hier, full) {
                (Ok(hp), Ok(fp)) => {
                    let row = Row {
                        scene: name,
                        hier_s: hp.corridor_s + hp.refine_s,
                        full_s: fp.corridor_s + fp.refine_s,
                        hier_cost: hp.cost,
                        full_cost: fp.cost,
                        hier_states: hp.expanded,
                        full_states: fp.expanded,
                        length_m: hp.length_m,
                    };
                    println!(
                        "  ({:.2},{:.2}) → ({:.2},{:.2}) {:.2} m: hierarchical {:.3} s cost {:.2} ({} states, {:?}), full {:.3} s cost {:.2} ({} states) → {:.1}× faster, cost ×{:.4}",
                        start.x,
                        start.y,
                        goal.x,
                        goal.y,
                        row.length_m,
                        row.hier_s,
                        row.hier_cost,
                        row.hier_states,
                        hp.mode,
                        row.full_s,
                        row.full_cost,
                        row.full_states,
                        row.full_s / row.hier_s,
                        row.hier_cost / row.full_cost
                    );
                    rows.push(row);
                    done += 1;
                }
                (h, f) => {
                    println!(
                        "  ({:.2},{:.2}) → ({:.2},{:.2}): skipped, hierarchical {:?}, full {:?}",
                        start.x,
                        start.y,
                        goal.x,
                        goal.y,
                        h.err(),
                        f.err()
                    );
                }
            }
        }
    }
    println!();
    println!(
        "| area | pairs | hierarchical time (median, max) | full-resolution time (median) | speed-up (median, min) | cost ratio hier/full (median, max) |"
    );
    println!("|---|---|---|---|---|---|");
    for name in ["7x7 m @ 1 cm", "20x20 m @ 2 cm"] {
        let r: Vec<&Row> = rows.iter().filter(|r| r.scene == name).collect();
        let hs: Vec<f64> = r.iter().map(|r| r.hier_s).collect();
        let fs: Vec<f64> = r.iter().map(|r| r.full_s).collect();
        let sp: Vec<f64> = r.iter().map(|r| r.full_s / r.hier_s).collect();
        let cr: Vec<f64> = r.iter().map(|r| r.hier_cost / r.full_cost).collect();
        println!(
            "| {name} | {} | {:.3} s, {:.3} s | {:.2} s | {:.1}×, {:.1}× | {:.4}, {:.4} |",
            r.len(),
            median(hs.clone()),
            hs.iter().cloned().fold(0.0, f64::max),
            median(fs),
            median(sp.clone()),
            sp.iter().cloned().fold(f64::INFINITY, f64::min),
            median(cr.clone()),
            cr.iter().cloned().fold(0.0, f64::max),
        );
    }
}
