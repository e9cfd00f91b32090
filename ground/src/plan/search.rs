//! A* over the (x, y, heading) state lattice (paper section 4.2.2), restricted to a region of the
//! cost map (the corridor, or the whole map for the full-resolution search).
//!
//! The heuristic is the exact cost-to-go of a relaxed problem: a Dijkstra search backwards from
//! the goal over cells only, whose moves are the lattice's one-unit translations (every operator's
//! translation is a chain of them at exactly the same cost) at their full cost
//! (evaluation points, energy, passability) and which ignores heading, turning and the tether. Every
//! lattice operator projects onto one such move (or none, for a turn in place) at no more cost, so
//! the heuristic is admissible and consistent and A* returns a cheapest path of the lattice; the
//! tether term adds `tether_per_m · max(0, r_goal − r)`, also a lower bound.
//!
//! The tether length is a hard limit on the path length: a state is pruned when the length of its
//! path plus the straight distance to the goal exceeds the budget. (The budget is checked along
//! the cheapest path to each state, so a longer but cheaper route can hide a shorter feasible
//! one; the search then reports the goal out of tether reach rather than return a path that is
//! too long.)

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::cost_map::TravelCostMap;
use super::lattice::{HEADING_COUNT, Operator, StateLattice, heading_angle, wrap_angle};

/// A lattice state: a cell of the cost map and a heading index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LatticeState {
    /// Column of the cell.
    pub col: usize,
    /// Row of the cell (row 0 at the largest y).
    pub row: usize,
    /// Heading index, 0..16.
    pub heading: usize,
}

/// The part of the cost map a search may use: a window and an optional mask inside it.
#[derive(Debug, Clone)]
pub struct SearchRegion {
    /// First column of the window.
    pub col0: usize,
    /// First row of the window.
    pub row0: usize,
    /// Window columns.
    pub width: usize,
    /// Window rows.
    pub height: usize,
    /// Cells of the window the search may enter (row-major over the window); `None` = all.
    pub allowed: Option<Vec<bool>>,
}

impl SearchRegion {
    /// The whole map.
    pub fn whole(map: &TravelCostMap) -> Self {
        Self {
            col0: 0,
            row0: 0,
            width: map.grid().width,
            height: map.grid().height,
            allowed: None,
        }
    }

    /// The bounding window of a map-sized mask, with the mask cut to it; `None` if it is empty.
    pub fn from_mask(map: &TravelCostMap, mask: &[bool]) -> Option<Self> {
        let w = map.grid().width;
        let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
        for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
            let (c, r) = (i % w, i / w);
            (c0, c1, r0, r1) = (c0.min(c), c1.max(c), r0.min(r), r1.max(r));
        }
        if c0 == usize::MAX {
            return None;
        }
        let (width, height) = (c1 - c0 + 1, r1 - r0 + 1);
        let mut allowed = vec![false; width * height];
        for r in 0..height {
            for c in 0..width {
                allowed[r * width + c] = mask[(r + r0) * w + c + c0];
            }
        }
        Some(Self {
            col0: c0,
            row0: r0,
            width,
            height,
            allowed: Some(allowed),
        })
    }

    /// Window index of map cell (col, row), if the search may enter it.
    #[inline]
    pub fn cell(&self, col: i64, row: i64) -> Option<usize> {
        let (c, r) = (col - self.col0 as i64, row - self.row0 as i64);
        if c < 0 || r < 0 || c >= self.width as i64 || r >= self.height as i64 {
            return None;
        }
        let i = r as usize * self.width + c as usize;
        match &self.allowed {
            Some(a) if !a[i] => None,
            _ => Some(i),
        }
    }

    /// Number of cells the search may enter.
    pub fn cell_count(&self) -> usize {
        match &self.allowed {
            Some(a) => a.iter().filter(|x| **x).count(),
            None => self.width * self.height,
        }
    }
}

/// Tether limits for one search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TetherLimit {
    /// Tether anchor in map cells (continuous col, row of its position).
    pub anchor_cell: (f64, f64),
    /// Longest path allowed, metres.
    pub budget_m: f64,
}

/// One step of a found path: the operator that led to `state`, and its cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathStep {
    /// The state reached.
    pub state: LatticeState,
    /// The operator applied (from the previous state), `None` for the start.
    pub operator: Option<Operator>,
    /// Cost of that operator.
    pub cost: f64,
    /// Length driven by it, metres.
    pub length_m: f64,
}

/// What a successful search found.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOutcome {
    /// The steps, start first.
    pub steps: Vec<PathStep>,
    /// Total cost.
    pub cost: f64,
    /// Total length driven, metres.
    pub length_m: f64,
    /// States expanded.
    pub expanded: usize,
}

/// Why the search found nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchFailure {
    /// Start or goal lies outside the region or where an operator would leave the map.
    OutsideRegion,
    /// No path within the region at all.
    Unreachable,
    /// Paths exist but none within the tether budget was found.
    BeyondTether,
}

const NO_PARENT: u32 = u32::MAX;

/// Open-list key: smallest f first and, among equal f, the largest g (the deepest state), which
/// keeps A* from widening over the plateaus of equal f. Non-negative floats order as their bits.
#[inline]
fn heap_key(f: f32, g: f32) -> u64 {
    (u64::from(f.to_bits()) << 32) | u64::from(u32::MAX - g.to_bits())
}

/// A* from `start` to `goal` inside `region` (paper section 4.2.2).
pub fn lattice_a_star(
    map: &TravelCostMap,
    lattice: &StateLattice,
    region: &SearchRegion,
    start: LatticeState,
    goal: LatticeState,
    tether: &TetherLimit,
) -> Result<SearchOutcome, SearchFailure> {
    let g_map = map.grid();
    let (mw, mh) = (g_map.width, g_map.height);
    let (Some(sc), Some(gc)) = (
        region.cell(start.col as i64, start.row as i64),
        region.cell(goal.col as i64, goal.row as i64),
    ) else {
        return Err(SearchFailure::OutsideRegion);
    };
    if !lattice.inside(mw, mh, start.col, start.row) || !lattice.inside(mw, mh, goal.col, goal.row)
    {
        return Err(SearchFailure::OutsideRegion);
    }
    let cell_m = g_map.cell_m;
    let tether_w = lattice.config.tether_per_m as f32;
    let radius = |col: usize, row: usize| {
        ((col as f64 - tether.anchor_cell.0).hypot(row as f64 - tether.anchor_cell.1) * cell_m)
            as f32
    };
    let r_goal = radius(goal.col, goal.row);
    let mut cache = CostCache::new(map, lattice, region);
    let h2d = relaxed_cost_to_go(&mut cache, region, goal);
    let n_states = region.width * region.height * HEADING_COUNT;
    let mut g = vec![f32::INFINITY; n_states];
    let mut len = vec![0f32; n_states];
    let mut parent = vec![NO_PARENT; n_states];
    let mut parent_op = vec![0u8; n_states];
    let mut closed = vec![false; n_states];
    let state_index = |cell: usize, heading: usize| cell * HEADING_COUNT + heading;
    let s0 = state_index(sc, start.heading);
    let goal_index = state_index(gc, goal.heading);
    // Any path turns at least the net angle to the goal heading, at no less than turn_per_rad.
    let turn_w = lattice.config.turn_per_rad as f32;
    let goal_theta = heading_angle(goal.heading);
    let turn_lb: [f32; HEADING_COUNT] =
        std::array::from_fn(|k| turn_w * wrap_angle(goal_theta - heading_angle(k)).abs() as f32);
    let weight = lattice.config.heuristic_weight.max(1.0) as f32;
    let h = |cell: usize, col: usize, row: usize, k: usize| {
        weight * (h2d[cell] + turn_lb[k] + tether_w * (r_goal - radius(col, row)).max(0.0))
    };
    if !h2d[sc].is_finite() {
        return Err(SearchFailure::Unreachable);
    }
    let to_goal_m = |col: usize, row: usize| {
        ((col as f64 - goal.col as f64).hypot(row as f64 - goal.row as f64) * cell_m) as f32
    };
    let budget = tether.budget_m as f32 + 1e-4;
    g[s0] = 0.0;
    let mut open = BinaryHeap::new();
    open.push(Reverse((
        heap_key(h(sc, start.col, start.row, start.heading), 0.0),
        s0 as u32,
    )));
    let mut expanded = 0usize;
    let mut pruned_by_tether = false;
    while let Some(Reverse((_, s))) = open.pop() {
        let s = s as usize;
        if closed[s] {
            continue;
        }
        closed[s] = true;
        expanded += 1;
        if s == goal_index {
            return Ok(reconstruct(
                lattice, region, &g, &parent, &parent_op, s, expanded,
            ));
        }
        let cell = s / HEADING_COUNT;
        let heading = s % HEADING_COUNT;
        let col = region.col0 + cell % region.width;
        let row = region.row0 + cell / region.width;
        let r_here = radius(col, row);
        for (oi, op) in lattice.operators[heading].iter().enumerate() {
            let (mut cost, mut dcol, mut drow, mut dlen) = (0f32, 0i32, 0i32, 0f32);
            if let Some(ri) = op.rotation {
                cost += cache.rotation(col, row, ri);
            }
            if let Some(ti) = op.translation {
                let t = &lattice.translations[ti];
                cost += cache.translation(cell, col, row, ti);
                (dcol, drow, dlen) = (t.dcol, t.drow, t.length_m as f32);
            }
            if !cost.is_finite() {
                continue;
            }
            let (nc, nr) = (col as i64 + i64::from(dcol), row as i64 + i64::from(drow));
            let Some(ncell) = region.cell(nc, nr) else {
                continue;
            };
            let (nc, nr) = (nc as usize, nr as usize);
            if !lattice.inside(mw, mh, nc, nr) {
                continue;
            }
            let ns = state_index(ncell, op.to_heading);
            if closed[ns] {
                continue;
            }
            let nlen = len[s] + dlen;
            if nlen + to_goal_m(nc, nr) > budget {
                pruned_by_tether = true;
                continue;
            }
            let ng = g[s] + cost + tether_w * (radius(nc, nr) - r_here).max(0.0);
            if ng < g[ns] {
                let hn = h(ncell, nc, nr, op.to_heading);
                if !hn.is_finite() {
                    continue;
                }
                g[ns] = ng;
                len[ns] = nlen;
                parent[ns] = s as u32;
                parent_op[ns] = oi as u8;
                open.push(Reverse((heap_key(ng + hn, ng), ns as u32)));
            }
        }
    }
    Err(if pruned_by_tether {
        SearchFailure::BeyondTether
    } else {
        SearchFailure::Unreachable
    })
}

fn reconstruct(
    lattice: &StateLattice,
    region: &SearchRegion,
    g: &[f32],
    parent: &[u32],
    parent_op: &[u8],
    goal: usize,
    expanded: usize,
) -> SearchOutcome {
    let state_of = |s: usize| {
        let cell = s / HEADING_COUNT;
        LatticeState {
            col: region.col0 + cell % region.width,
            row: region.row0 + cell / region.width,
            heading: s % HEADING_COUNT,
        }
    };
    let mut steps = Vec::new();
    let mut s = goal;
    while parent[s] != NO_PARENT {
        let p = parent[s] as usize;
        let op = lattice.operators[p % HEADING_COUNT][usize::from(parent_op[s])];
        let length_m = op
            .translation
            .map_or(0.0, |t| lattice.translations[t].length_m);
        steps.push(PathStep {
            state: state_of(s),
            operator: Some(op),
            cost: f64::from(g[s] - g[p]),
            length_m,
        });
        s = p;
    }
    steps.push(PathStep {
        state: state_of(s),
        operator: None,
        cost: 0.0,
        length_m: 0.0,
    });
    steps.reverse();
    let length_m = steps.iter().map(|p| p.length_m).sum();
    SearchOutcome {
        steps,
        cost: f64::from(g[goal]),
        length_m,
        expanded,
    }
}

/// Operator costs over a region, computed on first use and kept: the heuristic's Dijkstra and
/// the A* evaluate the same moves from the same cells, and every move is scored from the cost of
/// the rover standing at its samples, which neighbouring moves share.
struct CostCache<'a> {
    map: &'a TravelCostMap,
    lattice: &'a StateLattice,
    /// The pose-cost window: the region grown by the lattice's reach, clipped to the map.
    col0: usize,
    row0: usize,
    width: usize,
    /// Pose-window cells × headings: cost of the rover standing there (NaN = not computed).
    pose: Vec<f32>,
    /// Region cells × translations: cost (NaN = not computed, infinite = impassable).
    trans: Vec<f32>,
}

impl<'a> CostCache<'a> {
    fn new(map: &'a TravelCostMap, lattice: &'a StateLattice, region: &SearchRegion) -> Self {
        let g = map.grid();
        let (rc0, rc1, rr0, rr1) = lattice.reach;
        let col0 = (region.col0 as i64 + i64::from(rc0)).max(0) as usize;
        let row0 = (region.row0 as i64 + i64::from(rr0)).max(0) as usize;
        let col1 =
            ((region.col0 + region.width) as i64 + i64::from(rc1)).min(g.width as i64) as usize;
        let row1 =
            ((region.row0 + region.height) as i64 + i64::from(rr1)).min(g.height as i64) as usize;
        let width = col1 - col0;
        Self {
            map,
            lattice,
            col0,
            row0,
            width,
            pose: vec![f32::NAN; width * (row1 - row0) * HEADING_COUNT],
            trans: vec![f32::NAN; region.width * region.height * lattice.translations.len()],
        }
    }

    /// Cost of the rover standing at map cell (col, row) with heading k; the caller guarantees
    /// the cell is at least the rover's reach inside the map (hence inside the pose window).
    #[inline]
    fn pose_cost(&mut self, col: usize, row: usize, k: usize) -> f32 {
        let i = ((row - self.row0) * self.width + (col - self.col0)) * HEADING_COUNT + k;
        let c = self.pose[i];
        if !c.is_nan() {
            return c;
        }
        let w = self.map.grid().width;
        let c = StateLattice::points_cost(self.map, w, row * w + col, &self.lattice.pose_points[k]);
        self.pose[i] = c;
        c
    }

    #[inline]
    fn translation(&mut self, cell: usize, col: usize, row: usize, t: usize) -> f32 {
        let i = cell * self.lattice.translations.len() + t;
        let c = self.trans[i];
        if !c.is_nan() {
            return c;
        }
        let lattice = self.lattice;
        let tr = &lattice.translations[t];
        let g = self.map.grid();
        let passable = lattice.inside(g.width, g.height, col, row)
            && tr.centre_cells.iter().all(|&(dc, dr)| {
                let j = (row as i64 + i64::from(dr)) as usize * g.width
                    + (col as i64 + i64::from(dc)) as usize;
                self.map.blocked()[j] == 0
            });
        let c = if passable {
            StateLattice::translation_cost_from(tr, |(dc, dr)| {
                self.pose_cost(
                    (col as i64 + i64::from(dc)) as usize,
                    (row as i64 + i64::from(dr)) as usize,
                    tr.heading,
                )
            })
        } else {
            f32::INFINITY
        };
        self.trans[i] = c;
        c
    }

    #[inline]
    fn rotation(&mut self, col: usize, row: usize, r: usize) -> f32 {
        let g = self.map.grid();
        if !self.lattice.inside(g.width, g.height, col, row) {
            return f32::INFINITY;
        }
        let lattice = self.lattice;
        lattice.rotation_cost_from(&lattice.rotations[r], |k| self.pose_cost(col, row, k))
    }
}

/// Cost-to-go from every region cell to the goal cell over the translations alone (the relaxed
/// problem of the heuristic); infinite where the goal cannot be reached.
fn relaxed_cost_to_go(
    cache: &mut CostCache<'_>,
    region: &SearchRegion,
    goal: LatticeState,
) -> Vec<f32> {
    let lattice = cache.lattice;
    let mut d = vec![f32::INFINITY; region.width * region.height];
    let Some(gc) = region.cell(goal.col as i64, goal.row as i64) else {
        return d;
    };
    d[gc] = 0.0;
    let mut open = BinaryHeap::new();
    open.push(Reverse((0f32.to_bits(), gc as u32)));
    while let Some(Reverse((bits, b))) = open.pop() {
        let b = b as usize;
        let db = f32::from_bits(bits);
        if db > d[b] {
            continue;
        }
        let bc = (region.col0 + b % region.width) as i64;
        let br = (region.row0 + b / region.width) as i64;
        for ti in lattice.unit_moves.clone() {
            let t = &lattice.translations[ti];
            let (ac, ar) = (bc - i64::from(t.dcol), br - i64::from(t.drow));
            let Some(a) = region.cell(ac, ar) else {
                continue;
            };
            let da = db + cache.translation(a, ac as usize, ar as usize, ti);
            if da < d[a] {
                d[a] = da;
                open.push(Reverse((da.to_bits(), a as u32)));
            }
        }
    }
    d
}
