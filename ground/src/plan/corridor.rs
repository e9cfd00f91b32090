//! The first stage of the hierarchical planner (paper section 4.2.1): a low-resolution travel cost
//! map with cells larger than the rover, a 4-connected A* (forward, backward, left, right) across
//! it, and the path widened into the corridor that the refinement stage may search.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

use super::cost_map::TravelCostMap;
use super::lattice::HeuristicKind;

/// Shape of the corridor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorridorConfig {
    /// Side of a low-resolution cell, metres (larger than the rover).
    pub cell_m: f64,
    /// A low-resolution cell is impassable when less than this fraction of it is passable.
    pub min_passable_fraction: f64,
    /// Low-resolution cells added on every side of the path.
    pub margin_cells: usize,
    /// Energy cost per metre in the low-resolution search (the soft cost is added to it).
    pub energy_per_m: f64,
    /// The heuristic of the lattice search inside the corridor (the full-resolution search uses
    /// the lattice's own, [`super::lattice::LatticeConfig::heuristic`]): the corridor is small,
    /// so the heading-aware relaxation, 16 × its cells, is affordable there.
    pub heuristic: HeuristicKind,
}

impl Default for CorridorConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.4,
            min_passable_fraction: 0.5,
            margin_cells: 1,
            energy_per_m: 1.0,
            heuristic: HeuristicKind::HeadingDijkstra,
        }
    }
}

/// The corridor: a mask over the full-resolution map, and the low-resolution path it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Corridor {
    /// Full-resolution cells inside the corridor (row-major over the map).
    pub mask: Vec<bool>,
    /// The low-resolution path, (block col, block row), start first.
    pub blocks: Vec<(usize, usize)>,
    /// Fine cells per low-resolution cell side.
    pub block: usize,
}

/// Finds the corridor between two full-resolution cells; `None` when the low-resolution map has
/// no 4-connected path between them.
pub fn find_corridor(
    map: &TravelCostMap,
    start: (usize, usize),
    goal: (usize, usize),
    config: &CorridorConfig,
    margin_cells: usize,
) -> Option<Corridor> {
    let g = map.grid();
    let block = ((config.cell_m / g.cell_m).round() as usize).max(1);
    let (bw, bh) = (g.width.div_ceil(block), g.height.div_ceil(block));
    // Low-resolution cost: mean soft cost of the passable cells, infinite when too few are.
    let mut sum = vec![0f64; bw * bh];
    let mut passable = vec![0usize; bw * bh];
    let mut total = vec![0usize; bw * bh];
    for row in 0..g.height {
        for col in 0..g.width {
            let i = row * g.width + col;
            let b = (row / block) * bw + col / block;
            total[b] += 1;
            if map.blocked()[i] == 0 {
                passable[b] += 1;
                sum[b] += f64::from(map.costs()[i]);
            }
        }
    }
    let to_block = |(c, r): (usize, usize)| (c / block, r / block);
    let (sb, gb) = (to_block(start), to_block(goal));
    let block_m = block as f64 * g.cell_m;
    let step_cost: Vec<f64> = (0..bw * bh)
        .map(|b| {
            let frac = passable[b] as f64 / total[b].max(1) as f64;
            let is_end = b == sb.1 * bw + sb.0 || b == gb.1 * bw + gb.0;
            if passable[b] == 0 || (frac < config.min_passable_fraction && !is_end) {
                f64::INFINITY
            } else {
                block_m * (config.energy_per_m + sum[b] / passable[b] as f64)
            }
        })
        .collect();
    let path = grid_a_star(&step_cost, bw, bh, sb, gb, block_m * config.energy_per_m)?;
    let mut in_corridor = vec![false; bw * bh];
    let m = margin_cells as i64;
    for &(c, r) in &path {
        for dr in -m..=m {
            for dc in -m..=m {
                let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                if cc >= 0 && rr >= 0 && (cc as usize) < bw && (rr as usize) < bh {
                    in_corridor[rr as usize * bw + cc as usize] = true;
                }
            }
        }
    }
    let mask = (0..g.len())
        .map(|i| in_corridor[((i / g.width) / block) * bw + (i % g.width) / block])
        .collect();
    Some(Corridor {
        mask,
        blocks: path,
        block,
    })
}

/// 4-connected A* over a grid of per-cell entry costs, Manhattan heuristic times the least cost
/// of a step.
fn grid_a_star(
    cost: &[f64],
    w: usize,
    h: usize,
    start: (usize, usize),
    goal: (usize, usize),
    min_step: f64,
) -> Option<Vec<(usize, usize)>> {
    let idx = |(c, r): (usize, usize)| r * w + c;
    let heuristic =
        |(c, r): (usize, usize)| (c.abs_diff(goal.0) + r.abs_diff(goal.1)) as f64 * min_step;
    let mut g = vec![f64::INFINITY; w * h];
    let mut parent = vec![usize::MAX; w * h];
    let mut open = BinaryHeap::new();
    g[idx(start)] = 0.0;
    open.push(Reverse((heuristic(start).to_bits(), idx(start))));
    while let Some(Reverse((_, i))) = open.pop() {
        let here = (i % w, i / w);
        if here == goal {
            let mut path = vec![goal];
            let mut j = i;
            while parent[j] != usize::MAX {
                j = parent[j];
                path.push((j % w, j / w));
            }
            path.reverse();
            return Some(path);
        }
        let moves: [(i64, i64); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
        for (dc, dr) in moves {
            let (c, r) = (here.0 as i64 + dc, here.1 as i64 + dr);
            if c < 0 || r < 0 || c as usize >= w || r as usize >= h {
                continue;
            }
            let n = (c as usize, r as usize);
            let ng = g[i] + cost[idx(n)];
            if ng < g[idx(n)] {
                g[idx(n)] = ng;
                parent[idx(n)] = i;
                open.push(Reverse(((ng + heuristic(n)).to_bits(), idx(n))));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem_raster::GridGeometry;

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
        let c = find_corridor(&map, (5, 5), (5, 55), &CorridorConfig::default(), 1).unwrap();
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
}
