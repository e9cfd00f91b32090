//! The hierarchy's value (paper section 4.2), side by side in one run: planning time and path cost
//! of the hierarchical search (corridor, then the lattice inside it) against the full-resolution
//! lattice search without a corridor, on the same cost map, start and goal poses.
//!
//! Terrain: the true DEM of `sim-hw`'s default scene (`Scene::default()`, the heightfield
//! `sim-hw scene` writes), sampled on two grids: a 7 × 7 m area east of the lander at 1 cm cells
//! and a 20 × 20 m area around it at 2 cm, 16 headings. Three references, all admissible and
//! optimal over the whole map: the full search with the heading-aware Dijkstra heuristic (the
//! full-resolution planner's default and the fastest, the goal's reference), with the
//! cell-only relaxed-Dijkstra heuristic (session 2's), and the textbook A* with the Euclidean
//! heuristic (straight distance × least cost per metre). Times are the search only (corridor +
//! tables + heuristic + lattice A*); the cost map is built once per area and timed apart.
//!
//! Run: `cargo bench -p planning --bench plan_hierarchy -- --pairs 8` (`--weight W` weights the
//! hierarchical search's heuristic, default the planner's default; `--margin N` and `--block M`
//! set its corridor's margin in low-resolution cells and their side in metres; `--refine M` and
//! `--refine-margin N` the corridor's second level (0: off); `--no-euclid` skips the slow
//! Euclidean reference, `--no-relaxed` the relaxed-Dijkstra one; `--hier-h
//! heading|relaxed|euclid` picks the hierarchical search's heuristic, default the planner's;
//! `--diagonal` / `--four` make the low-resolution search 8- or 4-connected; `--alt X` adds a
//! second low-resolution route within 1 + X of the first; `--min-passable F` the least passable
//! fraction of a low-resolution cell; `--seed N` other start/goal pairs (default 5, the pairs of
//! BENCHMARKS.md); `--area 0|1` runs one area only;
//! `--hier-only` plans with the hierarchical search only, for profiling).

use std::time::Instant;

use formats::dem_raster::{ElevationMap, GridGeometry};
use planning::lattice::HeuristicKind;
use planning::{PlanarPose, PlannedPath, Planner, PlannerConfig, SearchMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim_hw::Scene;
use sim_hw::terrain::build_terrain;

/// (search seconds, cost, states expanded) of a plan.
type Summary = (f64, f64, usize);

struct Row {
    scene: &'static str,
    hier: (f64, f64, usize),
    /// The goal's reference: the full search with the heading-aware heuristic.
    full: (f64, f64, usize),
    euclid: Option<(f64, f64, usize)>,
    relaxed: Option<(f64, f64, usize)>,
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

fn arg<T: std::str::FromStr>(args: &[String], name: &str) -> Option<T> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
}

/// (search seconds, cost, states expanded) of a plan.
fn summary(p: &PlannedPath) -> (f64, f64, usize) {
    (p.corridor_s + p.refine_s, p.cost, p.expanded)
}

/// The bench's command-line options.
struct Options {
    args: Vec<String>,
    pairs: usize,
    weight: f64,
    euclid: bool,
    run_relaxed: bool,
    diagonal: bool,
    hier_h: HeuristicKind,
    margin: usize,
    block_m: f64,
    only_area: Option<usize>,
    pair_seed: u64,
    hier_only: bool,
}

impl Options {
    fn parse(defaults: &PlannerConfig) -> anyhow::Result<Self> {
        let args: Vec<String> = std::env::args().collect();
        let flag = |name: &str| args.iter().any(|a| a == name);
        Ok(Self {
            pairs: arg(&args, "--pairs").unwrap_or(5),
            weight: arg(&args, "--weight").unwrap_or(defaults.lattice.heuristic_weight),
            euclid: !flag("--no-euclid"),
            run_relaxed: !flag("--no-relaxed"),
            diagonal: (defaults.corridor.diagonal_moves || flag("--diagonal")) && !flag("--four"),
            hier_h: hierarchical_heuristic(&args, defaults)?,
            margin: arg(&args, "--margin").unwrap_or(defaults.corridor.margin_cells),
            block_m: arg(&args, "--block").unwrap_or(defaults.corridor.cell_m),
            only_area: arg(&args, "--area"),
            // Seed of the start/goal pairs (5: the pairs of every table in BENCHMARKS.md).
            pair_seed: arg(&args, "--seed").unwrap_or(5),
            hier_only: flag("--hier-only"),
            args,
        })
    }
}

/// The planners compared on one area, sharing one cost map, and the cells a pair may use.
struct AreaPlanners<'a> {
    hier: Planner<'a>,
    heading_full: Planner<'a>,
    textbook: Planner<'a>,
    relaxed_full: Planner<'a>,
    passable: Vec<(f64, f64)>,
}

fn main() -> anyhow::Result<()> {
    let defaults = PlannerConfig::default();
    let opts = Options::parse(&defaults)?;
    let scene = Scene::default();
    let t0 = Instant::now();
    let terrain = build_terrain(&scene)?;
    println!(
        "sim-hw default scene (seed {}): terrain {:.1} s; hierarchical: heuristic {:?}, weight {}, corridor margin {} × {} m, 8-connected {}",
        scene.seed,
        t0.elapsed().as_secs_f64(),
        opts.hier_h,
        opts.weight,
        opts.margin,
        opts.block_m,
        opts.diagonal
    );
    let areas: [(&'static str, [f64; 4], f64, f64); 2] = [
        ("7x7 m @ 1 cm", [1.0, 8.0, -3.5, 3.5], 0.01, 5.0),
        ("20x20 m @ 2 cm", [-10.0, 10.0, -10.0, 10.0], 0.02, 14.0),
    ];
    let mut rows = Vec::new();
    for (si, (name, b, cell, min_dist)) in areas.into_iter().enumerate() {
        if opts.only_area.is_some_and(|a| a != si) {
            continue;
        }
        let w = ((b[1] - b[0]) / cell).round() as usize;
        let h = ((b[3] - b[2]) / cell).round() as usize;
        let grid = GridGeometry::new(b[0], b[2], cell, w, h)?;
        let dem = ElevationMap::new(grid, terrain.sample_grid(b[0], b[2], cell, w, h))?;
        let planners = area_planners(&dem, &defaults, &opts, name);
        let mut rng = ChaCha8Rng::seed_from_u64(opts.pair_seed + si as u64);
        run_pairs(name, min_dist, &planners, &opts, &mut rng, &mut rows);
    }
    print_table(&rows);
    Ok(())
}

/// Builds the cost map of `dem` once and the planners that share it; prints the area's line.
fn area_planners<'a>(
    dem: &'a ElevationMap,
    defaults: &PlannerConfig,
    opts: &Options,
    name: &str,
) -> AreaPlanners<'a> {
    let mut config = defaults.clone();
    // Long diagonals of the 20 m area need more than the 25 m default tether.
    config.tether.length_m = 100.0;
    // The references are optimal over the whole map (weight 1).
    config.lattice.heuristic_weight = 1.0;
    if let Some(x) = arg::<f64>(&opts.args, "--stop") {
        // Offered to every search alike, the references too.
        config.lattice.heuristic_stop = x;
    }
    let t0 = Instant::now();
    let full = Planner::new(dem, config.clone());
    let cost_map_s = t0.elapsed().as_secs_f64();
    let with = |weight: f64, heuristic: HeuristicKind| {
        let mut c = config.clone();
        c.lattice.heuristic_weight = weight;
        c.lattice.heuristic = heuristic;
        Planner::with_cost_map(dem, full.cost_map().clone(), c)
    };
    let mut hier_config = with(opts.weight, HeuristicKind::HeadingDijkstra)
        .config()
        .clone();
    hier_config.corridor.margin_cells = opts.margin;
    hier_config.corridor.cell_m = opts.block_m;
    hier_config.corridor.heuristic = opts.hier_h;
    hier_config.corridor.diagonal_moves = opts.diagonal;
    apply_refine_args(&mut hier_config, &opts.args);
    let map = full.cost_map();
    let g = *map.grid();
    let passable: Vec<(f64, f64)> = (0..g.len())
        .filter(|&i| {
            map.blocked()[i] == 0
                && full
                    .lattice()
                    .inside(g.width, g.height, i % g.width, i / g.width)
        })
        .map(|i| g.cell_centre(i % g.width, i / g.width))
        .collect();
    println!(
        "{name}: {} x {} cells, cost map {cost_map_s:.2} s, {:.0} % passable",
        g.width,
        g.height,
        100.0 * passable.len() as f64 / g.len() as f64
    );
    AreaPlanners {
        hier: Planner::with_cost_map(dem, full.cost_map().clone(), hier_config),
        heading_full: with(1.0, HeuristicKind::HeadingDijkstra),
        textbook: with(1.0, HeuristicKind::Euclidean),
        relaxed_full: with(1.0, HeuristicKind::RelaxedDijkstra),
        passable,
    }
}

/// Plans `opts.pairs` random start/goal pairs at least `min_dist` apart with every planner and
/// appends a row per pair both searches solved.
fn run_pairs(
    name: &'static str,
    min_dist: f64,
    planners: &AreaPlanners<'_>,
    opts: &Options,
    rng: &mut ChaCha8Rng,
    rows: &mut Vec<Row>,
) {
    let passable = &planners.passable;
    let (mut done, mut tries) = (0, 0);
    while done < opts.pairs && tries < 20 * opts.pairs {
        tries += 1;
        let mut pick = || {
            let (x, y) = passable[rng.gen_range(0..passable.len())];
            PlanarPose {
                x,
                y,
                heading: rng.gen_range(-3.1..3.1),
            }
        };
        let start = pick();
        let goal = pick();
        if (goal.x - start.x).hypot(goal.y - start.y) < min_dist {
            continue;
        }
        let hp = planners.hier.plan(start, goal, SearchMode::Hierarchical);
        if opts.hier_only {
            match &hp {
                Ok(p) => println!(
                    "  hierarchical {:.3} s cost {:.3}",
                    p.corridor_s + p.refine_s,
                    p.cost
                ),
                Err(e) => println!("  hierarchical {e}"),
            }
            done += 1;
            continue;
        }
        let fp = planners
            .heading_full
            .plan(start, goal, SearchMode::FullResolution);
        let (hp, fp) = match (hp, fp) {
            (Ok(hp), Ok(fp)) => (hp, fp),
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
                continue;
            }
        };
        let reference = |on: bool, planner: &Planner<'_>| {
            on.then(|| planner.plan(start, goal, SearchMode::FullResolution).ok())
                .flatten()
                .map(|p| summary(&p))
        };
        let row = Row {
            scene: name,
            hier: summary(&hp),
            full: summary(&fp),
            euclid: reference(opts.euclid, &planners.textbook),
            relaxed: reference(opts.run_relaxed, &planners.relaxed_full),
        };
        print_pair(start, goal, &hp, &fp, &row);
        rows.push(row);
        done += 1;
    }
}

/// `--hier-h heading|relaxed|euclid`: the corridor search's heuristic (the default config's without it).
fn hierarchical_heuristic(
    args: &[String],
    defaults: &PlannerConfig,
) -> anyhow::Result<HeuristicKind> {
    Ok(
        match args
            .iter()
            .position(|a| a == "--hier-h")
            .and_then(|i| args.get(i + 1))
            .map(String::as_str)
        {
            None => defaults.corridor.heuristic,
            Some("heading") => HeuristicKind::HeadingDijkstra,
            Some("relaxed") => HeuristicKind::RelaxedDijkstra,
            Some("euclid") => HeuristicKind::Euclidean,
            Some(other) => anyhow::bail!("--hier-h {other}: expected heading, relaxed or euclid"),
        },
    )
}

/// The refinement and corridor flags (`--refine`, `--refine-margin`, `--slack`, `--min-passable`,
/// `--alt`) applied to the hierarchical planner's configuration.
fn apply_refine_args(hier_config: &mut PlannerConfig, args: &[String]) {
    if let Some(r) = arg::<f64>(args, "--refine") {
        hier_config.corridor.refine_cell_m = r;
    }
    if let Some(m) = arg::<usize>(args, "--refine-margin") {
        hier_config.corridor.refine_margin_cells = m;
    }
    if let Some(x) = arg::<f64>(args, "--slack") {
        hier_config.corridor.refine_slack = x;
    }
    if let Some(f) = arg::<f64>(args, "--min-passable") {
        hier_config.corridor.min_passable_fraction = f;
    }
    if let Some(a) = arg::<f64>(args, "--alt") {
        hier_config.corridor.alternative_within = a;
    }
}

/// One pair's line: the hierarchical and full searches, and the peers that ran.
fn print_pair(start: PlanarPose, goal: PlanarPose, hp: &PlannedPath, fp: &PlannedPath, row: &Row) {
    print!(
        "  ({:.2},{:.2}) → ({:.2},{:.2}) {:.2} m: hierarchical {:.3} s cost {:.3} ({} states, {:?}, {} replans); full {:.3} s cost {:.3} ({} states, {} replans) → {:.1}× faster, cost ×{:.4}",
        start.x,
        start.y,
        goal.x,
        goal.y,
        hp.length_m,
        row.hier.0,
        row.hier.1,
        row.hier.2,
        hp.mode,
        hp.replans,
        row.full.0,
        row.full.1,
        row.full.2,
        fp.replans,
        row.full.0 / row.hier.0,
        row.hier.1 / row.full.1
    );
    for (label, r) in [("euclidean", row.euclid), ("relaxed-dijkstra", row.relaxed)] {
        if let Some(e) = r {
            print!(
                "; {label} {:.3} s cost {:.3} ({} states) → {:.1}×",
                e.0,
                e.1,
                e.2,
                e.0 / row.hier.0
            );
        }
    }
    println!();
}

/// The BENCHMARKS.md table: per area, the hierarchical times, each full search's time and
/// speed-up, and the cost ratio.
fn print_table(rows: &[Row]) {
    println!();
    println!(
        "| area | pairs | hierarchical time (median, max) | full, heading-Dijkstra h (the goal's reference): time (median); speed-up (median, min) | full, relaxed-Dijkstra h | full, Euclidean h | cost ratio hier/full (median, max) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let peer = |r: &[&Row], get: &dyn Fn(&Row) -> Option<Summary>| {
        let t: Vec<f64> = r.iter().filter_map(|x| get(x).map(|e| e.0)).collect();
        if t.is_empty() {
            return "not run".to_string();
        }
        let sp: Vec<f64> = r
            .iter()
            .filter_map(|x| get(x).map(|e| e.0 / x.hier.0))
            .collect();
        format!(
            "{:.3} s; {:.1}×, {:.1}×",
            median(t),
            median(sp.clone()),
            sp.iter().cloned().fold(f64::INFINITY, f64::min)
        )
    };
    for name in ["7x7 m @ 1 cm", "20x20 m @ 2 cm"] {
        let r: Vec<&Row> = rows.iter().filter(|r| r.scene == name).collect();
        let hs: Vec<f64> = r.iter().map(|r| r.hier.0).collect();
        let cr: Vec<f64> = r.iter().map(|r| r.hier.1 / r.full.1).collect();
        println!(
            "| {name} | {} | {:.3} s, {:.3} s | {} | {} | {} | {:.4}, {:.4} |",
            r.len(),
            median(hs.clone()),
            hs.iter().cloned().fold(0.0, f64::max),
            peer(&r, &|x| Some(x.full)),
            peer(&r, &|x| x.relaxed),
            peer(&r, &|x| x.euclid),
            median(cr.clone()),
            cr.iter().cloned().fold(0.0, f64::max),
        );
    }
}
