//! The low-resolution travel cost map of the corridor stage (paper section 4.2.1): the cost map
//! in square blocks of fine cells, each priced by the mean soft cost of its passable cells, for
//! the corridor's grid searches at both levels, and those searches.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::corridor_config::CorridorConfig;
use super::cost_map::TravelCostMap;

/// A path over low-resolution cells, (block col, block row), start first.
pub(crate) type BlockPath = Vec<(usize, usize)>;

/// A low-resolution cost map: per block of `block` × `block` fine cells, the cost of entering
/// it (its side × (energy per metre + the mean soft cost of its passable cells)), infinite when
/// less than the configured fraction of it is passable (but for the blocks of the two ends).
pub(crate) struct BlockGrid {
    /// Fine cells per block side.
    pub block: usize,
    /// Blocks per row.
    pub width: usize,
    /// Block rows.
    pub height: usize,
    /// Cost of entering each block (row-major), infinite when impassable.
    pub cost: Vec<f64>,
    /// The least cost of a step (energy only), for the search's heuristic.
    pub min_step: f64,
}

impl BlockGrid {
    /// The blocks of `block` × `block` cells of `map`, the blocks holding `ends` passable when
    /// any of their cells is.
    pub fn new(
        map: &TravelCostMap,
        block: usize,
        config: &CorridorConfig,
        ends: [(usize, usize); 2],
    ) -> Self {
        let g = map.grid();
        let (bw, bh) = (g.width.div_ceil(block), g.height.div_ceil(block));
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
        let end_blocks = ends.map(|(c, r)| (r / block) * bw + c / block);
        let block_m = block as f64 * g.cell_m;
        let cost = (0..bw * bh)
            .map(|b| {
                let frac = passable[b] as f64 / total[b].max(1) as f64;
                let is_end = end_blocks.contains(&b);
                if passable[b] == 0 || (frac < config.min_passable_fraction && !is_end) {
                    f64::INFINITY
                } else {
                    block_m * (config.energy_per_m + sum[b] / passable[b] as f64)
                }
            })
            .collect();
        Self {
            block,
            width: bw,
            height: bh,
            cost,
            min_step: block_m * config.energy_per_m,
        }
    }

    /// Each passable block's cost becomes a weighted mean with its passable neighbours, the
    /// centre weighing as the rover's centre point and the 8 neighbours sharing the others.
    pub fn smooth(&mut self) {
        let (bw, bh) = (self.width, self.height);
        let (wc, wn) = (0.4, 0.7 / 8.0);
        let cost = &self.cost;
        let smoothed = (0..bw * bh)
            .map(|b| {
                if !cost[b].is_finite() {
                    return f64::INFINITY;
                }
                let (c, r) = ((b % bw) as i64, (b / bw) as i64);
                let (mut sum, mut w) = (wc * cost[b], wc);
                for dr in -1..=1i64 {
                    for dc in -1..=1i64 {
                        let (cc, rr) = (c + dc, r + dr);
                        if (dr, dc) == (0, 0)
                            || cc < 0
                            || rr < 0
                            || cc >= bw as i64
                            || rr >= bh as i64
                        {
                            continue;
                        }
                        let x = cost[rr as usize * bw + cc as usize];
                        if x.is_finite() {
                            sum += wn * x;
                            w += wn;
                        }
                    }
                }
                sum / w
            })
            .collect();
        self.cost = smoothed;
    }

    /// The block holding map cell (col, row).
    pub fn block_of(&self, (c, r): (usize, usize)) -> (usize, usize) {
        (c / self.block, r / self.block)
    }
}

/// Least path cost from `from` to every cell (`to_cell = false`) or from every cell to `from`
/// (`to_cell = true`) over the moves of [`grid_a_star`], priced as it prices them (a step costs
/// the entry cost of the cell it enters, √2 × for a diagonal); infinite where there is no path.
pub(crate) fn grid_distances(
    cost: &[f64],
    w: usize,
    h: usize,
    from: (usize, usize),
    diagonal: bool,
    to_cell: bool,
) -> Vec<f64> {
    let idx = |(c, r): (usize, usize)| r * w + c;
    let mut d = vec![f64::INFINITY; w * h];
    let mut open = BinaryHeap::new();
    d[idx(from)] = 0.0;
    open.push(Reverse((0f64.to_bits(), idx(from))));
    while let Some(Reverse((key, i))) = open.pop() {
        if key != d[i].to_bits() {
            continue;
        }
        let here = (i % w, i / w);
        for &(dc, dr) in &GRID_MOVES[..if diagonal { 8 } else { 4 }] {
            let (c, r) = (here.0 as i64 + dc, here.1 as i64 + dr);
            if c < 0 || r < 0 || c as usize >= w || r as usize >= h {
                continue;
            }
            let n = (c as usize, r as usize);
            // Backwards, the step n → here enters `here`.
            let entered = if to_cell { i } else { idx(n) };
            let mut step = cost[entered];
            if dc != 0 && dr != 0 {
                let side_a = cost[idx((c as usize, here.1))];
                let side_b = cost[idx((here.0, r as usize))];
                if !side_a.is_finite() && !side_b.is_finite() {
                    continue;
                }
                step *= std::f64::consts::SQRT_2;
            }
            let nd = d[i] + step;
            if nd < d[idx(n)] {
                d[idx(n)] = nd;
                open.push(Reverse((nd.to_bits(), idx(n))));
            }
        }
    }
    d
}

/// The grid searches' moves: the 4 sides, then the 4 diagonals.
const GRID_MOVES: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// 4-connected A* over a grid of per-cell entry costs, Manhattan heuristic times the least cost
/// of a step; with `diagonal`, 8-connected (a diagonal step costs √2 × the entry cost and needs
/// one of its side cells passable), octile heuristic.
pub(crate) fn grid_a_star(
    cost: &[f64],
    w: usize,
    h: usize,
    start: (usize, usize),
    goal: (usize, usize),
    min_step: f64,
    diagonal: bool,
) -> Option<Vec<(usize, usize)>> {
    let idx = |(c, r): (usize, usize)| r * w + c;
    let heuristic = |(c, r): (usize, usize)| {
        let (dc, dr) = (c.abs_diff(goal.0) as f64, r.abs_diff(goal.1) as f64);
        if diagonal {
            (dc.max(dr) - dc.min(dr) + std::f64::consts::SQRT_2 * dc.min(dr)) * min_step
        } else {
            (dc + dr) * min_step
        }
    };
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
        for &(dc, dr) in &GRID_MOVES[..if diagonal { 8 } else { 4 }] {
            let (c, r) = (here.0 as i64 + dc, here.1 as i64 + dr);
            if c < 0 || r < 0 || c as usize >= w || r as usize >= h {
                continue;
            }
            let n = (c as usize, r as usize);
            let step = if dc != 0 && dr != 0 {
                // Through the corner: one of the two side cells must be passable.
                let side_a = cost[idx((c as usize, here.1))];
                let side_b = cost[idx((here.0, r as usize))];
                if !side_a.is_finite() && !side_b.is_finite() {
                    continue;
                }
                std::f64::consts::SQRT_2 * cost[idx(n)]
            } else {
                cost[idx(n)]
            };
            let ng = g[i] + step;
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

    #[test]
    fn distances_to_and_from_agree_with_each_other_and_with_the_grid_search() {
        // Uneven entry costs with impassable cells: the cost to the goal from the start, the
        // cost from the start to the goal and the A* path's cost are one number, and no cell
        // offers a way through it cheaper than that.
        let (w, h) = (30, 24);
        let cost: Vec<f64> = (0..w * h)
            .map(|i| match (i * 7919) % 13 {
                0 => f64::INFINITY,
                k => 0.5 + k as f64 / 7.0,
            })
            .collect();
        let (s, e) = ((1, 2), (27, 21));
        let (si, ei) = (s.1 * w + s.0, e.1 * w + e.0);
        for diagonal in [false, true] {
            let from_start = grid_distances(&cost, w, h, s, diagonal, false);
            let to_goal = grid_distances(&cost, w, h, e, diagonal, true);
            let best = from_start[ei];
            assert!(best.is_finite());
            assert!(
                (to_goal[si] - best).abs() < 1e-9,
                "{} vs {best}",
                to_goal[si]
            );
            let path = grid_a_star(&cost, w, h, s, e, 0.5, diagonal).unwrap();
            let path_cost: f64 = path
                .windows(2)
                .map(|p| {
                    let f = if p[0].0 != p[1].0 && p[0].1 != p[1].1 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                    f * cost[p[1].1 * w + p[1].0]
                })
                .sum();
            assert!((path_cost - best).abs() < 1e-9, "A* {path_cost} vs {best}");
            for b in 0..w * h {
                assert!(from_start[b] + to_goal[b] >= best - 1e-9);
            }
            for &(c, r) in &path {
                let b = r * w + c;
                assert!((from_start[b] + to_goal[b] - best).abs() < 1e-9);
            }
        }
    }
}
