//! The first stage of the hierarchical planner (paper section 4.2.1): a low-resolution travel cost
//! map with cells larger than the rover, an A* across it — the paper's 4 moves (forward,
//! backward, left, right), and by default also the 4 diagonals ([`CorridorConfig::diagonal_moves`])
//! — and the path widened into the corridor that the refinement stage may search, optionally
//! joined by a second route ([`CorridorConfig::alternative_within`]).
//!
//! By default a second level ([`CorridorConfig::refine_cell_m`]) narrows it: the same search
//! again at 0.1 m cells (each priced by the terrain around it, about the rover's footprint),
//! allowed only inside the first level's corridor, and its path widened by 2 of its cells. The
//! first level picks the way around obstacles; the second places the path inside it, so the
//! corridor is 0.5 m wide instead of 1.2 m and the lattice search inside it, whose heuristic's
//! cost grows with the corridor's area, about twice as fast.

pub use super::corridor_config::CorridorConfig;
use super::cost_map::TravelCostMap;
use super::low_resolution::{BlockGrid, BlockPath, grid_a_star, grid_distances};

/// The corridor: a mask over the full-resolution map, and the low-resolution path it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Corridor {
    /// Full-resolution cells inside the corridor (row-major over the map).
    pub mask: Vec<bool>,
    /// The low-resolution path, (block col, block row), start first (then the alternative
    /// route's, if one joined).
    pub blocks: Vec<(usize, usize)>,
    /// Fine cells per low-resolution cell side.
    pub block: usize,
    /// The second level's cell side (fine cells) and path, when it ran
    /// ([`CorridorConfig::refine_cell_m`]); with a second route, both routes' paths one after
    /// the other. The mask is then these cells widened.
    pub refined: Option<(usize, Vec<(usize, usize)>)>,
}

/// Finds the corridor between two full-resolution cells; `None` when the low-resolution map has
/// no path between them.
pub fn find_corridor(
    map: &TravelCostMap,
    start: (usize, usize),
    goal: (usize, usize),
    config: &CorridorConfig,
    margin_cells: usize,
) -> Option<Corridor> {
    let g = map.grid();
    let block = ((config.cell_m / g.cell_m).round() as usize).max(1);
    let coarse = BlockGrid::new(map, block, config, [start, goal]);
    let (sb, gb) = (coarse.block_of(start), coarse.block_of(goal));
    let (bw, bh) = (coarse.width, coarse.height);
    let step_cost = &coarse.cost;
    let path = grid_a_star(
        step_cost,
        bw,
        bh,
        sb,
        gb,
        coarse.min_step,
        config.diagonal_moves,
    )?;
    let mut in_corridor = vec![false; bw * bh];
    let m = margin_cells as i64;
    mark_corridor(&path, m, bw, bh, &mut in_corridor);
    let mut blocks = path.clone();
    // The first level's corridor of each route (the union is `in_corridor`).
    let mut routes = vec![in_corridor.clone()];
    if config.alternative_within > 0.0 {
        // A second route outside the first one's corridor (but for near the ends): when the
        // low-resolution costs cannot tell the two apart, the fine search chooses.
        // Priced as `grid_a_star` prices it: a diagonal step costs √2 × its entry cost.
        let route_cost = |p: &[(usize, usize)]| {
            p.windows(2)
                .map(|s| {
                    let ((c0, r0), (c, r)) = (s[0], s[1]);
                    let diagonal = c0 != c && r0 != r;
                    let factor = if diagonal {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                    factor * step_cost[r * bw + c]
                })
                .sum::<f64>()
        };
        let first = route_cost(&path);
        let near_end = |c: usize, r: usize| {
            let d = |b: (usize, usize)| c.abs_diff(b.0).max(r.abs_diff(b.1)) as i64;
            d(sb) <= m + 1 || d(gb) <= m + 1
        };
        let mut other = step_cost.clone();
        for (b, x) in other.iter_mut().enumerate() {
            if in_corridor[b] && !near_end(b % bw, b / bw) {
                *x = f64::INFINITY;
            }
        }
        let second = grid_a_star(
            &other,
            bw,
            bh,
            sb,
            gb,
            coarse.min_step,
            config.diagonal_moves,
        );
        if let Some(second) = second
            && route_cost(&second) <= (1.0 + config.alternative_within) * first
        {
            let mut own = vec![false; bw * bh];
            mark_corridor(&second, m, bw, bh, &mut own);
            for (u, o) in in_corridor.iter_mut().zip(&own) {
                *u |= *o;
            }
            routes.push(own);
            blocks.extend(second);
        }
    }
    let coarse_at =
        |blocks: &[bool], i: usize| blocks[((i / g.width) / block) * bw + (i % g.width) / block];
    let fine_block = ((config.refine_cell_m / g.cell_m).round() as usize).max(1);
    let refined = if config.refine_cell_m > 0.0 && fine_block < block {
        // Every route narrowed inside its own first-level corridor; when one has no route at
        // the finer cells, the first level's corridor is used.
        let mut fine = BlockGrid::new(map, fine_block, config, [start, goal]);
        // At cells smaller than the rover, price each by the terrain under the rover around it.
        fine.smooth();
        routes
            .iter()
            .map(|route| refine(map, &fine, config, [start, goal], &|i| coarse_at(route, i)))
            .collect::<Option<Vec<_>>>()
    } else {
        None
    };
    let (mask, refined) = match refined {
        Some(levels) => {
            let mut mask = vec![false; g.len()];
            let mut path = Vec::new();
            for (p, m) in levels {
                for (u, x) in mask.iter_mut().zip(m) {
                    *u |= x;
                }
                path.extend(p);
            }
            (mask, Some((fine_block, path)))
        }
        None => (
            (0..g.len()).map(|i| coarse_at(&in_corridor, i)).collect(),
            None,
        ),
    };
    Some(Corridor {
        mask,
        blocks,
        block,
        refined,
    })
}

/// The second level of the corridor: the low-resolution search again over the finer cells of
/// `fine`, allowed only where the first level's corridor is (`inside` of a map cell), and its
/// path widened by `refine_margin_cells`; (its path, the map-sized mask), `None` when it finds
/// no route.
fn refine(
    map: &TravelCostMap,
    fine: &BlockGrid,
    config: &CorridorConfig,
    ends: [(usize, usize); 2],
    inside: &dyn Fn(usize) -> bool,
) -> Option<(BlockPath, Vec<bool>)> {
    let g = map.grid();
    let block = fine.block;
    let (bw, bh) = (fine.width, fine.height);
    let mut grid = BlockGrid {
        cost: fine.cost.clone(),
        ..*fine
    };
    for (b, cost) in grid.cost.iter_mut().enumerate() {
        // The block's centre cell decides whether it is inside the first level's corridor.
        let col = ((b % bw) * block + block / 2).min(g.width - 1);
        let row = ((b / bw) * block + block / 2).min(g.height - 1);
        if !inside(row * g.width + col) {
            *cost = f64::INFINITY;
        }
    }
    let (sb, gb) = (grid.block_of(ends[0]), grid.block_of(ends[1]));
    let path = grid_a_star(
        &grid.cost,
        bw,
        bh,
        sb,
        gb,
        grid.min_step,
        config.diagonal_moves,
    )?;
    let mut in_corridor = vec![false; bw * bh];
    mark_corridor(
        &path,
        config.refine_margin_cells as i64,
        bw,
        bh,
        &mut in_corridor,
    );
    if config.refine_slack > 0.0 {
        // Where another way is nearly as cheap (a rock passed on either side), both stay.
        let diagonal = config.diagonal_moves;
        let from_start = grid_distances(&grid.cost, bw, bh, sb, diagonal, false);
        let to_goal = grid_distances(&grid.cost, bw, bh, gb, diagonal, true);
        let best = from_start[gb.1 * bw + gb.0] * (1.0 + config.refine_slack);
        for (b, inside) in in_corridor.iter_mut().enumerate() {
            if from_start[b] + to_goal[b] <= best {
                *inside = true;
            }
        }
    }
    let mask = (0..g.len())
        .map(|i| in_corridor[((i / g.width) / block) * bw + (i % g.width) / block])
        .collect();
    Some((path, mask))
}

/// Marks the low-resolution cells of `path`, widened by `m` on every side, in `in_corridor`.
fn mark_corridor(path: &[(usize, usize)], m: i64, bw: usize, bh: usize, in_corridor: &mut [bool]) {
    // A diagonal step passes the corner of its two side blocks: keep them when there is no margin.
    if m == 0 {
        for w in path.windows(2) {
            let ((c0, r0), (c1, r1)) = (w[0], w[1]);
            if c0 != c1 && r0 != r1 {
                in_corridor[r0 * bw + c1] = true;
                in_corridor[r1 * bw + c0] = true;
            }
        }
    }
    for &(c, r) in path {
        for dr in -m..=m {
            for dc in -m..=m {
                let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                if cc >= 0 && rr >= 0 && (cc as usize) < bw && (rr as usize) < bh {
                    in_corridor[rr as usize * bw + cc as usize] = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    #[test]
    fn corridor_goes_around_a_wall_and_holds_both_ends() {
        let g = GridGeometry::new(0.0, 0.0, 0.1, 60, 60).unwrap();
        let mut blocked = vec![0u8; g.len()];
        // A wall across the middle with a gap at the right.
        for col in 0..50 {
            for row in 28..32 {
                blocked[row * 60 + col] = 2;
            }
        }
        let map = TravelCostMap::from_costs(g, vec![0.1; g.len()], blocked).unwrap();
        // The paper's corridor: 0.4 m cells, 4-connected.
        let config = CorridorConfig {
            cell_m: 0.4,
            diagonal_moves: false,
            refine_cell_m: 0.0,
            alternative_within: 0.0,
            ..CorridorConfig::default()
        };
        let c = find_corridor(&map, (5, 5), (5, 55), &config, 1).unwrap();
        assert!(c.mask[5 * 60 + 5] && c.mask[55 * 60 + 5]);
        assert!(
            c.mask[30 * 60 + 55],
            "the corridor must pass through the gap"
        );
        // The low-resolution path crosses the wall's block row only in the gap (block col ≥ 12).
        assert!(c.blocks.iter().any(|b| b.1 == 7));
        assert!(
            c.blocks.iter().filter(|b| b.1 == 7).all(|b| b.0 >= 12),
            "{:?}",
            c.blocks
        );
    }

    #[test]
    fn diagonal_moves_take_the_straight_way_across_open_ground() {
        let g = GridGeometry::new(0.0, 0.0, 0.1, 60, 60).unwrap();
        let map = TravelCostMap::from_costs(g, vec![0.1; g.len()], vec![0; g.len()]).unwrap();
        let config = |diagonal_moves| CorridorConfig {
            cell_m: 0.4,
            diagonal_moves,
            refine_cell_m: 0.0,
            alternative_within: 0.0,
            ..CorridorConfig::default()
        };
        // Blocks (1, 1) → (13, 13): 12 diagonal steps, or 24 staircase steps with 4 moves.
        let eight = find_corridor(&map, (5, 5), (55, 55), &config(true), 0).unwrap();
        let four = find_corridor(&map, (5, 5), (55, 55), &config(false), 0).unwrap();
        assert_eq!(eight.blocks.len(), 13, "{:?}", eight.blocks);
        assert_eq!(four.blocks.len(), 25);
        assert!(eight.blocks.iter().all(|b| b.0 == b.1));
        // Without a margin the side blocks of each diagonal step stay in the corridor.
        let side = (3 * 4 + 1) * 60 + 2 * 4 + 1;
        assert!(eight.mask[side], "side block of the step (2,2) → (3,3)");
    }

    /// 4 × 4 m at 2 cm (200 × 200 cells), cost 0.1 everywhere, the cells where `blocked(col,
    /// row)` impassable.
    fn flat_4_m_map(blocked: impl Fn(usize, usize) -> bool) -> TravelCostMap {
        let n = 200;
        let g = GridGeometry::new(0.0, 0.0, 0.02, n, n).unwrap();
        let cells = (0..g.len())
            .map(|i| if blocked(i % n, i / n) { 2 } else { 0 })
            .collect();
        TravelCostMap::from_costs(g, vec![0.1; g.len()], cells).unwrap()
    }

    #[test]
    fn second_level_narrows_the_corridor_and_keeps_the_gap_and_both_ends() {
        // 4 × 4 m at 2 cm; a 0.8 m wall across the middle (rows 80..120) with a 0.3 m gap.
        let n = 200;
        let map = flat_4_m_map(|col, row| (80..120).contains(&row) && !(130..145).contains(&col));
        let config = |refine_cell_m| CorridorConfig {
            refine_cell_m,
            refine_margin_cells: 2,
            alternative_within: 0.0,
            ..CorridorConfig::default()
        };
        let (s, e) = ((30, 20), (40, 180));
        let one = find_corridor(&map, s, e, &config(0.0), 1).unwrap();
        let two = find_corridor(&map, s, e, &config(0.1), 1).unwrap();
        assert!(one.refined.is_none());

        let (fine, path) = two.refined.clone().unwrap();
        assert_eq!(fine, 5);
        let count = |c: &Corridor| c.mask.iter().filter(|m| **m).count();
        assert!(
            count(&two) * 2 < count(&one),
            "second level {} cells vs first {}",
            count(&two),
            count(&one)
        );
        for (col, row) in [s, e, (137, 100)] {
            assert!(two.mask[row * n + col], "({col}, {row}) left out");
        }
        // The second level's path stays inside the first level's corridor and crosses the
        // wall's rows in the gap.
        for &(c, r) in &path {
            let (col, row) = (c * fine + 2, r * fine + 2);
            assert!(
                one.mask[row * n + col],
                "block ({c}, {r}) outside the first corridor"
            );
            if (80..120).contains(&row) {
                assert!((130..145).contains(&col), "block ({c}, {r}) in the wall");
            }
        }
    }

    #[test]
    fn second_level_slack_keeps_both_sides_of_a_rock_that_cost_the_same() {
        // 4 × 4 m at 2 cm; a 0.4 m rock (cells 90..110 both ways) between start and goal; the
        // first level (0.4 m cells, each at most a quarter rock) goes straight over it.
        let n = 200;
        let map = flat_4_m_map(|col, row| (90..110).contains(&row) && (90..110).contains(&col));
        let config = |refine_slack| CorridorConfig {
            refine_cell_m: 0.1,
            refine_margin_cells: 2,
            refine_slack,
            alternative_within: 0.0,
            ..CorridorConfig::default()
        };
        let sides = |c: &Corridor| (c.mask[100 * n + 86], c.mask[100 * n + 113]);
        let tight = find_corridor(&map, (100, 20), (100, 180), &config(0.0), 1).unwrap();
        let slack = find_corridor(&map, (100, 20), (100, 180), &config(0.05), 1).unwrap();
        let (l, r) = sides(&tight);
        assert!(l != r, "one side without slack: {:?}", sides(&tight));
        assert_eq!(sides(&slack), (true, true));
    }

    #[test]
    fn an_alternative_route_adds_the_other_gap_of_a_wall() {
        let g = GridGeometry::new(0.0, 0.0, 0.1, 60, 60).unwrap();
        let mut blocked = vec![0u8; g.len()];
        // A wall across the middle with a gap near each side; start and goal in the middle.
        for col in (8..52).chain(0..2).chain(58..60) {
            for row in 28..32 {
                blocked[row * 60 + col] = 2;
            }
        }
        let map = TravelCostMap::from_costs(g, vec![0.1; g.len()], blocked).unwrap();
        let config = |alternative_within| CorridorConfig {
            cell_m: 0.4,
            diagonal_moves: true,
            alternative_within,
            refine_cell_m: 0.0,
            ..CorridorConfig::default()
        };
        let gaps = |c: &Corridor| (c.mask[30 * 60 + 4], c.mask[30 * 60 + 55]);
        let one = find_corridor(&map, (30, 5), (30, 55), &config(0.0), 1).unwrap();
        let two = find_corridor(&map, (30, 5), (30, 55), &config(0.3), 1).unwrap();
        let (l, r) = gaps(&one);
        assert!(l != r, "one route passes one gap: {:?}", gaps(&one));
        assert_eq!(gaps(&two), (true, true));
        // With the second level, each route is narrowed inside its own corridor: both gaps stay.
        let narrowed = CorridorConfig {
            refine_cell_m: 0.1,
            ..config(0.3)
        };
        let three = find_corridor(&map, (30, 5), (30, 55), &narrowed, 1).unwrap();
        let count = |c: &Corridor| c.mask.iter().filter(|m| **m).count();
        assert!(three.refined.is_some() && count(&three) < count(&two));
        let in_gap =
            |cols: std::ops::Range<usize>| cols.into_iter().any(|c| three.mask[30 * 60 + c]);
        assert!(in_gap(2..8) && in_gap(52..58), "a gap left out");
    }
}
