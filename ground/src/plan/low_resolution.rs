//! The low-resolution travel cost map of the corridor stage (paper section 4.2.1): the cost map
//! in square blocks of fine cells, each priced by the mean soft cost of its passable cells, for
//! the corridor's grid searches at both levels.

use super::corridor::CorridorConfig;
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
