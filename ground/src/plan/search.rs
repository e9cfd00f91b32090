//! A* over the (x, y, heading) state lattice (paper section 4.2.2), restricted to a region of the
//! cost map (the corridor, or the whole map for the full-resolution search).
//!
//! The heuristic is the exact cost-to-go of a relaxed problem: a Dijkstra search backwards from
//! the goal over cells only, whose moves are the lattice's translations at their full cost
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
use super::lattice::{HEADING_COUNT, Operator, StateLattice};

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
    let h2d = relaxed_cost_to_go(map, lattice, region, goal);
    let n_states = region.width * region.height * HEADING_COUNT;
    let mut g = vec![f32::INFINITY; n_states];
    let mut len = vec![0f32; n_states];
    let mut parent = vec![NO_PARENT; n_states];
    let mut parent_op = vec![0u8; n_states];
    let mut closed = vec![false; n_states];
    let state_index = |cell: usize, heading: usize| cell * HEADING_COUNT + heading;
    let s0 = state_index(sc, start.heading);
    let goal_index = state_index(gc, goal.heading);
    let h = |cell: usize, col: usize, row: usize| {
        h2d[cell] + tether_w * (r_goal - radius(col, row)).max(0.0)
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
        (h(sc, start.col, start.row)).to_bits(),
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
                match lattice.rotation_cost(map, &lattice.rotations[ri], col, row) {
                    Some(c) => cost += c,
                    None => continue,
                }
            }
            if let Some(ti) = op.translation {
                let t = &lattice.translations[ti];
                match lattice.translation_cost(map, t, col, row) {
                    Some(c) => cost += c,
                    None => continue,
                }
                (dcol, drow, dlen) = (t.dcol, t.drow, t.length_m as f32);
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
                let hn = h(ncell, nc, nr);
                if !hn.is_finite() {
                    continue;
                }
                g[ns] = ng;
                len[ns] = nlen;
                parent[ns] = s as u32;
                parent_op[ns] = oi as u8;
                open.push(Reverse(((ng + hn).to_bits(), ns as u32)));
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

/// Cost-to-go from every region cell to the goal cell over the translations alone (the relaxed
/// problem of the heuristic); infinite where the goal cannot be reached.
pub fn relaxed_cost_to_go(
    map: &TravelCostMap,
    lattice: &StateLattice,
    region: &SearchRegion,
    goal: LatticeState,
) -> Vec<f32> {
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
        for t in &lattice.translations {
            let (ac, ar) = (bc - i64::from(t.dcol), br - i64::from(t.drow));
            let Some(a) = region.cell(ac, ar) else {
                continue;
            };
            let Some(c) = lattice.translation_cost(map, t, ac as usize, ar as usize) else {
                continue;
            };
            let da = db + c;
            if da < d[a] {
                d[a] = da;
                open.push(Reverse((da.to_bits(), a as u32)));
            }
        }
    }
    d
}
