//! The tables one lattice search reads, built once per search over the cells it may stand on:
//! the cost of the rover standing on each cell at each heading, and the cost of every
//! one-lattice-unit move from each. Every operator of the lattice is a rotation (scored from the
//! standing costs) and a chain of unit moves (every `m`-unit translation costs exactly its `m`
//! unit moves, see [`super::lattice`]), so the search never evaluates a cost map point itself.
//!
//! The tables are flat arrays over the region's window (padded by the longest translation),
//! unit moves plane by plane, so a translation is a strided walk through one plane with no
//! indirection: the window of the whole 7 × 7 m map at 1 cm holds 69 MB of unit-move costs.

use super::cost_map::TravelCostMap;
use super::lattice::{HEADING_COUNT, StateLattice};
use super::radix_queue::RadixQueue;
use super::search_region::SearchRegion;

/// Most unit moves from a cell: forward and reverse at every heading.
pub(crate) const MAX_UNIT_MOVES: usize = 2 * HEADING_COUNT;

/// The cells of a search region and the costs of standing on them and of unit moves from them,
/// indexed by padded window cell.
pub(crate) struct RegionCosts {
    /// First column of the padded window (may be negative).
    col0: i64,
    /// First row of the padded window.
    row0: i64,
    /// Padded window columns.
    pub width: usize,
    /// Padded window rows.
    height: usize,
    /// Window cells the search may stand on.
    pub stands: Vec<bool>,
    /// Window cell × heading: cost of the rover standing there (unit point weights).
    pub pose: Vec<f32>,
    /// Unit move × window cell: its full cost from that cell (at least the least positive
    /// float), 0 when it crosses a blocked cell or ends where the search may not stand. Zero
    /// marks the refused moves so that the table starts as zeroed memory, which the system
    /// hands out lazily: only the pages of the cells the search may stand on cost anything.
    pub unit: Vec<f32>,
    /// Unit moves per cell (16, or 32 with reverse moves).
    pub moves: usize,
    /// Window index step of each unit move.
    pub unit_step: [isize; MAX_UNIT_MOVES],
    /// Length of each unit move, metres.
    pub unit_m: [f32; MAX_UNIT_MOVES],
    /// The lattice's translations as chains: (unit move, units, window step of the whole
    /// translation, rover heading).
    pub translations: Vec<(usize, u32, isize, usize)>,
    /// Unit move index of heading k forward (`[k][0]`) and in reverse (`[k][1]`).
    unit_of: [[Option<usize>; 2]; HEADING_COUNT],
}

impl RegionCosts {
    /// The tables of `region`: every cell the region allows, at least the lattice's reach inside
    /// the map and passable, plus `always` (start and goal) when they are inside the region.
    pub fn new(
        map: &TravelCostMap,
        lattice: &StateLattice,
        region: &SearchRegion,
        always: [(usize, usize); 2],
    ) -> Self {
        let g = map.grid();
        let (mw, mh) = (g.width, g.height);
        // Padding around the region's window: the longest translation reaches this far.
        let pad = lattice
            .translations
            .iter()
            .map(|t| t.dcol.unsigned_abs().max(t.drow.unsigned_abs()) as usize)
            .max()
            .unwrap_or(0)
            + 1;
        let col0 = region.col0 as i64 - pad as i64;
        let row0 = region.row0 as i64 - pad as i64;
        let width = region.width + 2 * pad;
        let height = region.height + 2 * pad;
        let n = width * height;
        let mut stands = vec![false; n];
        // (window cell, map cell) of every cell the search may stand on.
        let mut cells = Vec::new();
        let blocked = map.blocked();
        for r in 0..region.height {
            let row = region.row0 + r;
            for c in 0..region.width {
                let col = region.col0 + c;
                let allowed = region
                    .allowed
                    .as_ref()
                    .is_none_or(|a| a[r * region.width + c]);
                let free = blocked[row * mw + col] == 0 || always.contains(&(col, row));
                if allowed && free && lattice.inside(mw, mh, col, row) {
                    let w = (r + pad) * width + c + pad;
                    stands[w] = true;
                    cells.push((w, row * mw + col));
                }
            }
        }
        let mut pose = vec![0f32; n * HEADING_COUNT];
        for &(w, at) in &cells {
            for (k, points) in lattice.pose_points.iter().enumerate() {
                pose[w * HEADING_COUNT + k] = StateLattice::points_cost(map, mw, at, points);
            }
        }
        let unit_moves = &lattice.translations[lattice.unit_moves.clone()];
        let moves = unit_moves.len().min(MAX_UNIT_MOVES);
        let mut unit_step = [0isize; MAX_UNIT_MOVES];
        let mut unit_m = [0f32; MAX_UNIT_MOVES];
        for (d, t) in unit_moves.iter().take(moves).enumerate() {
            unit_step[d] = t.drow as isize * width as isize + t.dcol as isize;
            unit_m[d] = t.length_m as f32;
        }
        let mut unit = vec![0f32; n * moves];
        for (d, t) in unit_moves.iter().take(moves).enumerate() {
            let plane = &mut unit[d * n..(d + 1) * n];
            for &(w, at) in &cells {
                let end = (w as isize + unit_step[d]) as usize;
                if !stands[end] {
                    continue;
                }
                let clear = t.centre_cells.iter().all(|&(dc, dr)| {
                    blocked[(at as isize + dr as isize * mw as isize + dc as isize) as usize] == 0
                });
                if clear {
                    plane[w] = (t.fixed_cost + t.sample_m * pose[end * HEADING_COUNT + t.heading])
                        .max(f32::MIN_POSITIVE);
                }
            }
        }
        let unit_of = |heading: usize, reverse: bool| {
            unit_moves
                .iter()
                .take(moves)
                .position(|u| u.heading == heading && u.reverse == reverse)
        };
        let unit_of_heading = std::array::from_fn(|k| [unit_of(k, false), unit_of(k, true)]);
        let translations = lattice.translations[..lattice.unit_moves.start]
            .iter()
            .filter_map(|t| {
                let d = unit_of(t.heading, t.reverse)?;
                let step = t.drow as isize * width as isize + t.dcol as isize;
                Some((d, t.samples.len() as u32, step, t.heading))
            })
            .collect();
        Self {
            col0,
            row0,
            width,
            height,
            stands,
            pose,
            unit,
            moves,
            unit_step,
            unit_m,
            translations,
            unit_of: unit_of_heading,
        }
    }

    /// Number of window cells.
    pub fn len(&self) -> usize {
        self.stands.len()
    }

    /// Window cell of map cell (col, row), if the search may stand there.
    pub fn cell(&self, col: usize, row: usize) -> Option<usize> {
        let (c, r) = (col as i64 - self.col0, row as i64 - self.row0);
        if c < 0 || r < 0 || c >= self.width as i64 || r >= self.height as i64 {
            return None;
        }
        let w = r as usize * self.width + c as usize;
        self.stands[w].then_some(w)
    }

    /// Map (col, row) of window cell `w` (of a cell the search may stand on).
    #[inline]
    pub fn col_row(&self, w: usize) -> (usize, usize) {
        (
            (self.col0 + (w % self.width) as i64) as usize,
            (self.row0 + (w / self.width) as i64) as usize,
        )
    }

    /// Cost of `units` unit moves `d` in a row from window cell `w` and the cell it ends on;
    /// `None` when one of them is impassable.
    #[inline]
    pub fn chain(&self, w: usize, d: usize, units: u32) -> Option<(f32, usize)> {
        let plane = &self.unit[d * self.len()..(d + 1) * self.len()];
        let (mut at, mut acc) = (w as isize, 0f32);
        for _ in 0..units {
            let u = plane[at as usize];
            if u <= 0.0 {
                return None;
            }
            acc += u;
            at += self.unit_step[d];
        }
        Some((acc, at as usize))
    }

    /// Cost-to-go from every cell to `goal` over the lattice's translations alone, heading and
    /// turning ignored (the relaxed problem of the search's heuristic: every operator is a
    /// rotation, which costs no less than nothing, and one of these translations); infinite
    /// where the goal cannot be reached.
    pub fn cost_to_go(&self, goal: usize) -> Vec<f32> {
        let mut d = vec![f32::INFINITY; self.len()];
        if goal >= d.len() || !self.stands[goal] {
            return d;
        }
        d[goal] = 0.0;
        let mut done = vec![false; self.len()];
        let mut open = RadixQueue::new();
        open.push(0, goal as u32);
        while let Some((_, b)) = open.pop() {
            let b = b as usize;
            if done[b] {
                continue;
            }
            done[b] = true;
            let db = d[b];
            for &(unit, units, step, _) in &self.translations {
                let a = (b as isize - step) as usize;
                if !self.stands[a] {
                    continue;
                }
                let Some((c, _)) = self.chain(a, unit, units) else {
                    continue;
                };
                let da = db + c;
                if da < d[a] {
                    d[a] = da;
                    open.push(u64::from(da.to_bits()), a as u32);
                }
            }
        }
        d
    }

    /// Cost-to-go from every (window cell, heading), index `cell · 16 + heading`, to the goal
    /// pose over the lattice relaxed to one-unit steps (the heading-aware relaxation): its moves
    /// are every one-unit translation at the heading it faces (forward, and reverse when the
    /// lattice reverses) and every one-heading turn in place, each at its full cost. Every
    /// operator of the lattice is a turn of some heading steps (each costs its steps exactly)
    /// then a chain of unit moves (likewise), so this is a lower bound of the lattice's
    /// cost-to-go and satisfies its Bellman inequality; infinite where the goal is unreachable.
    ///
    /// With `stop = Some((state, x))` the Dijkstra stops once its key exceeds `(1 + x)` × the
    /// cost-to-go of `state` (the search's start) and the states it has not settled get that
    /// bound B instead: `min(d, B)` is still admissible and consistent (B is a lower bound of
    /// every unsettled state's cost-to-go, and a minimum of consistent heuristics is
    /// consistent), and A* expands an unsettled state only when its path from the start plus B
    /// is at most the optimum.
    pub fn heading_cost_to_go(
        &self,
        lattice: &StateLattice,
        goal: usize,
        goal_heading: usize,
        stop: Option<(usize, f32)>,
    ) -> StateCosts {
        let n = self.len();
        let mut d = vec![0u32; n * HEADING_COUNT];
        if goal >= n || !self.stands[goal] || goal_heading >= HEADING_COUNT {
            return StateCosts(d, f32::INFINITY, 0);
        }
        let mut bound = u64::MAX;
        // Turns into heading k: (heading before, fixed cost, swept metres at the pose of k).
        let turns_into: [Vec<(usize, f32, f32)>; HEADING_COUNT] = std::array::from_fn(|k| {
            [1i32, -1]
                .iter()
                .filter_map(|&dir| {
                    let from = (k as i32 - dir).rem_euclid(HEADING_COUNT as i32) as usize;
                    let (fixed, swept) = lattice.heading_step_turn(from, dir)?;
                    Some((from, fixed, swept))
                })
                .collect()
        });
        let mut open = RadixQueue::new();
        let s0 = goal * HEADING_COUNT + goal_heading;
        d[s0] = StateCosts::encode(0.0);
        open.push(0, s0 as u32);
        // Costs are non-negative, so no key is raised by the queue: an entry is stale exactly when
        // its key is not the state's distance any more.
        let mut settled = 0;
        while let Some((key, s)) = open.pop() {
            let s = s as usize;
            if key + 1 != u64::from(d[s]) {
                continue;
            }
            settled += 1;
            if key > bound {
                return StateCosts(d, f32::from_bits(bound as u32), settled);
            }
            if let Some((s_stop, x)) = stop
                && s == s_stop
            {
                bound = u64::from((StateCosts::decode(d[s]) * (1.0 + x)).to_bits());
            }
            let (b, k) = (s / HEADING_COUNT, s % HEADING_COUNT);
            let db = StateCosts::decode(d[s]);
            let mut relax = |a: usize, c: f32| {
                let da = db + c;
                if da < StateCosts::decode(d[a]) {
                    d[a] = StateCosts::encode(da);
                    open.push(u64::from(da.to_bits()), a as u32);
                }
            };
            for &(from, fixed, swept) in &turns_into[k] {
                relax(
                    b * HEADING_COUNT + from,
                    fixed + swept * self.pose[b * HEADING_COUNT + k],
                );
            }
            for unit in self.unit_of[k].iter().flatten() {
                let a = (b as isize - self.unit_step[*unit]) as usize;
                let c = self.unit[unit * n + a];
                if c > 0.0 {
                    relax(a * HEADING_COUNT + k, c);
                }
            }
        }
        StateCosts(d, f32::INFINITY, settled)
    }

    /// The least cost per metre of any unit move of the region (the slope of the Euclidean
    /// heuristic); the energy per metre alone when no move is passable.
    pub fn least_cost_per_m(&self, energy_per_m: f32) -> f32 {
        let n = self.len();
        let mut least = f32::INFINITY;
        for m in 0..self.moves {
            for &u in self.unit[m * n..(m + 1) * n].iter().filter(|u| **u > 0.0) {
                least = least.min(u / self.unit_m[m]);
            }
        }
        if least.is_finite() {
            least
        } else {
            energy_per_m
        }
    }
}

/// Non-negative costs per state, stored as their `f32` bits + 1 with 0 for "not reached"
/// (infinite), so that the table starts as zeroed memory, which the system hands out lazily: a
/// Dijkstra over a corridor pays only for the pages of the states it reaches; and the cap of a
/// stopped Dijkstra (every state's value is at most it); and the states the Dijkstra settled (its
/// work, for [`super::search::SearchOutcome::heuristic_settled`]).
pub(crate) struct StateCosts(Vec<u32>, f32, usize);

impl StateCosts {
    #[inline]
    fn encode(cost: f32) -> u32 {
        cost.to_bits() + 1
    }

    #[inline]
    fn decode(e: u32) -> f32 {
        match e {
            0 => f32::INFINITY,
            e => f32::from_bits(e - 1),
        }
    }

    /// States the Dijkstra settled (popped with their final cost).
    pub fn settled(&self) -> usize {
        self.2
    }

    /// Cost of state `i` (at most the cap), infinite when not reached by a Dijkstra that ran
    /// to the end.
    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        Self::decode(self.0[i]).min(self.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::LatticeConfig;
    use crate::rover::RoverModel;
    use formats::dem_raster::GridGeometry;

    #[test]
    fn translation_chains_cost_what_the_lattice_scores_and_stop_at_blocked_cells() {
        let n = 64;
        let g = GridGeometry::new(0.0, 0.0, 0.02, n, n).unwrap();
        let cost: Vec<f32> = (0..n * n)
            .map(|i| ((i * 7919) % 97) as f32 / 40.0)
            .collect();
        let mut blocked = vec![0u8; n * n];
        for r in 20..44 {
            blocked[r * n + 33] = 2;
        }
        let map = TravelCostMap::from_costs(g, cost, blocked).unwrap();
        let lattice = StateLattice::new(&RoverModel::default(), &LatticeConfig::default(), 0.02);
        let region = SearchRegion::whole(&map);
        let costs = RegionCosts::new(&map, &lattice, &region, [(0, 0); 2]);
        let (mut compared, mut refused) = (0, 0);
        for (row, col) in (14..50)
            .step_by(3)
            .flat_map(|r| (14..50).map(move |c| (r, c)))
        {
            let Some(w) = costs.cell(col, row) else {
                continue;
            };
            for (ti, t) in lattice.translations[..lattice.unit_moves.start]
                .iter()
                .enumerate()
            {
                let (d, units, step, heading) = costs.translations[ti];
                assert_eq!(heading, t.heading);
                let expect = lattice.translation_cost(&map, t, col, row);
                let end = (
                    col as i64 + i64::from(t.dcol),
                    row as i64 + i64::from(t.drow),
                );
                let end_ok = lattice.inside(n, n, end.0 as usize, end.1 as usize);
                match (costs.chain(w, d, units), expect) {
                    (Some((c, at)), Some(e)) => {
                        assert!((c - e).abs() <= 1e-4 * e.max(1.0), "{c} vs {e}");
                        assert_eq!(at as isize, w as isize + step);
                        assert_eq!(costs.col_row(at), (end.0 as usize, end.1 as usize));
                        compared += 1;
                    }
                    (None, Some(_)) => assert!(!end_ok, "a passable move refused"),
                    (None, None) => refused += 1,
                    (Some(_), None) => panic!("a blocked move at ({col}, {row}) was allowed"),
                }
            }
        }
        assert!(compared > 1000 && refused > 20, "{compared} / {refused}");
    }
}
