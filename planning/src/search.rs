//! A* over the (x, y, heading) state lattice (paper section 4.2.2), restricted to a region of the
//! cost map (the corridor, or the whole map for the full-resolution search).
//!
//! The heuristic rests on the exact cost-to-go of a relaxed problem ([`HeuristicKind`]): a
//! Dijkstra search backwards from the goal over cells only, whose moves are the lattice's
//! translations at their full cost (evaluation points, energy, passability) and which ignores
//! heading, turning and the tether; every lattice operator is a rotation (cost ≥ 0) and one such
//! translation. Per state it is looked at one translation ahead with the least turning a path
//! starting with that translation needs to end at the goal heading (see `HeadingHeuristic`), so
//! a state facing away from its way out costs what turning around costs. It is admissible and
//! consistent, and A* returns a cheapest path of the lattice; the tether term adds
//! `tether_per_m · max(0, r_goal − r)`, also a lower bound. The Euclidean variant replaces the
//! relaxed cost-to-go by straight distance × least cost per metre (the textbook reference).
//! The heading-aware variant (the corridor search's default) is the exact cost-to-go of the
//! lattice relaxed to one-unit steps and one-heading turns, a Dijkstra over (cell, heading) that
//! prices turning too; it is so close to the lattice's cost that A* expands little more than the
//! path, and its cost is 16 × the region's cells, which a corridor keeps small. By default its
//! Dijkstra stops at the start state's own cost-to-go B and the states it has not settled get B
//! ([`super::lattice::LatticeConfig::heuristic_stop`]; still admissible and consistent).
//!
//! The open list is a radix heap (`radix_queue.rs`): keys are f = g + h as `f32` bits.
//!
//! The tether length is a hard limit on the path length: a state is pruned when the length of its
//! path plus the straight distance to the goal exceeds the budget. (The budget is checked along
//! the cheapest path to each state, so a longer but cheaper route can hide a shorter feasible
//! one; the search then reports the goal out of tether reach rather than return a path that is
//! too long.)

use super::cost_map::TravelCostMap;
use super::lattice::{
    HEADING_COUNT, HeuristicKind, Operator, StateLattice, heading_angle, wrap_angle,
};
use super::radix_queue::RadixQueue;
use super::region_costs::{RegionCosts, StateCosts};
pub use super::search_region::SearchRegion;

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
    /// States the heading-aware heuristic's Dijkstra settled before the A* (0 for the other
    /// heuristics): with `expanded`, a deterministic measure of the search's work.
    pub heuristic_settled: usize,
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

/// Parent of the start state (states never reached have parent 0; others store parent + 1).
const ROOT: u32 = u32::MAX;

/// Open-list key: smallest f first and, among equal f, the largest g (the deepest state), which
/// keeps A* from widening over the plateaus of equal f. Non-negative floats order as their bits.
#[inline]
fn heap_key(f: f32, g: f32) -> u64 {
    (u64::from(f.to_bits()) << 32) | u64::from(u32::MAX - g.to_bits())
}

/// The operators of one heading as the search applies them: turns in place, and for every
/// (rotation, unit move) a chain of unit moves with the operators that stop along it.
struct HeadingProgram {
    /// (rotation, heading after, operator index) of each turn in place.
    turns: Vec<(usize, usize, u8)>,
    /// The translating operators, grouped by their rotation and unit move.
    chains: Vec<Chain>,
}

struct Chain {
    rotation: Option<usize>,
    to_heading: usize,
    /// Unit move index (into the region's unit-move table).
    unit: usize,
    /// (units driven, operator index), by units.
    stops: Vec<(u32, u8)>,
}

fn compile(lattice: &StateLattice) -> Vec<HeadingProgram> {
    let unit_of = |heading: usize, reverse: bool| {
        lattice.translations[lattice.unit_moves.clone()]
            .iter()
            .position(|u| u.heading == heading && u.reverse == reverse)
    };
    (0..HEADING_COUNT)
        .map(|k| {
            let mut turns = Vec::new();
            let mut chains: Vec<Chain> = Vec::new();
            for (oi, op) in lattice.operators[k].iter().enumerate() {
                let oi = oi as u8;
                match (op.rotation, op.translation) {
                    (Some(r), None) => turns.push((r, op.to_heading, oi)),
                    (rotation, Some(ti)) => {
                        let t = &lattice.translations[ti];
                        let Some(unit) = unit_of(t.heading, t.reverse) else {
                            continue;
                        };
                        let units = t.samples.len() as u32;
                        match chains
                            .iter_mut()
                            .find(|c| c.rotation == rotation && c.unit == unit)
                        {
                            Some(c) => c.stops.push((units, oi)),
                            None => chains.push(Chain {
                                rotation,
                                to_heading: op.to_heading,
                                unit,
                                stops: vec![(units, oi)],
                            }),
                        }
                    }
                    (None, None) => {}
                }
            }
            for c in &mut chains {
                c.stops.sort_unstable();
            }
            HeadingProgram { turns, chains }
        })
        .collect()
}

/// A* from `start` to `goal` inside `region` (paper section 4.2.2), with the heuristic the
/// lattice's configuration names ([`super::lattice::HeuristicKind`]) times its weight.
pub fn lattice_a_star(
    map: &TravelCostMap,
    lattice: &StateLattice,
    region: &SearchRegion,
    start: LatticeState,
    goal: LatticeState,
    tether: &TetherLimit,
) -> Result<SearchOutcome, SearchFailure> {
    let kind = lattice.config.heuristic;
    lattice_a_star_with(map, lattice, region, start, goal, tether, kind)
}

/// [`lattice_a_star`] with the heuristic `kind` instead of the lattice configuration's (the
/// weight is still the configuration's).
pub fn lattice_a_star_with(
    map: &TravelCostMap,
    lattice: &StateLattice,
    region: &SearchRegion,
    start: LatticeState,
    goal: LatticeState,
    tether: &TetherLimit,
    kind: HeuristicKind,
) -> Result<SearchOutcome, SearchFailure> {
    let g_map = map.grid();
    let (mw, mh) = (g_map.width, g_map.height);
    if region.cell(start.col as i64, start.row as i64).is_none()
        || region.cell(goal.col as i64, goal.row as i64).is_none()
        || !lattice.inside(mw, mh, start.col, start.row)
        || !lattice.inside(mw, mh, goal.col, goal.row)
    {
        return Err(SearchFailure::OutsideRegion);
    }
    let ends = [(start.col, start.row), (goal.col, goal.row)];
    let costs = RegionCosts::new(map, lattice, region, ends);
    let (Some(sc), Some(gc)) = (
        costs.cell(start.col, start.row),
        costs.cell(goal.col, goal.row),
    ) else {
        return Err(SearchFailure::OutsideRegion);
    };
    let cell_m = g_map.cell_m;
    let config = &lattice.config;
    let tether_w = config.tether_per_m as f32;
    let radius = window_distances_m(&costs, sc, cell_m, tether.anchor_cell);
    let to_goal_m = window_distances_m(&costs, sc, cell_m, (goal.col as f64, goal.row as f64));
    let r_goal = radius[gc];
    let ends = SearchEnds {
        start_cell: sc,
        goal_cell: gc,
        start,
        goal,
    };
    let mut heuristic = Heuristic::new(kind, lattice, &costs, &ends, &to_goal_m);
    let heuristic_settled = heuristic.settled();
    if !heuristic.at(&costs, sc, start.heading).is_finite() {
        return Err(SearchFailure::Unreachable);
    }
    let weight = config.heuristic_weight.max(1.0) as f32;
    let tether_lb: Vec<f32> = radius
        .iter()
        .map(|r| tether_w * (r_goal - r).max(0.0))
        .collect();
    let program = compile(lattice);
    let n_states = costs.len() * HEADING_COUNT;
    // Zeroed tables are allocated lazily by the system: only the states the search touches cost.
    let mut g = vec![0f32; n_states];
    let mut len = vec![0f32; n_states];
    let mut parent = vec![0u32; n_states];
    let mut parent_op = vec![0u8; n_states];
    let mut closed = vec![false; n_states];
    let s0 = sc * HEADING_COUNT + start.heading;
    let goal_index = gc * HEADING_COUNT + goal.heading;
    let budget = tether.budget_m as f32 + 1e-4;
    parent[s0] = ROOT;
    let mut open = RadixQueue::new();
    let h0 = weight * (heuristic.at(&costs, sc, start.heading) + tether_lb[sc]);
    open.push(heap_key(h0, 0.0), s0 as u32);
    let mut expanded = 0usize;
    let mut pruned_by_tether = false;
    let mut rotation_cost = vec![0f32; lattice.rotations.len()];
    while let Some((_, s)) = open.pop() {
        let s = s as usize;
        if closed[s] {
            continue;
        }
        closed[s] = true;
        expanded += 1;
        if s == goal_index {
            return Ok(reconstruct(
                lattice, &costs, &g, &parent, &parent_op, s, expanded,
            ))
            .map(|o| SearchOutcome {
                heuristic_settled,
                ..o
            });
        }
        let (cell, heading) = (s / HEADING_COUNT, s % HEADING_COUNT);
        let (g_here, len_here, r_here) = (g[s], len[s], radius[cell]);
        let stand = &costs.pose[cell * HEADING_COUNT..(cell + 1) * HEADING_COUNT];
        let plane_len = costs.len();
        let prog = &program[heading];
        score_rotations(lattice, prog, stand, &mut rotation_cost);
        let mut relax = |n: usize, to: usize, cost: f32, dlen: f32, op: u8| {
            let ns = n * HEADING_COUNT + to;
            if closed[ns] {
                return;
            }
            let nlen = len_here + dlen;
            if nlen + to_goal_m[n] > budget {
                pruned_by_tether = true;
                return;
            }
            let ng = g_here + cost + tether_w * (radius[n] - r_here).max(0.0);
            if parent[ns] == 0 || ng < g[ns] {
                let hn = weight * (heuristic.at(&costs, n, to) + tether_lb[n]);
                if !hn.is_finite() {
                    return;
                }
                g[ns] = ng;
                len[ns] = nlen;
                parent[ns] = s as u32 + 1;
                parent_op[ns] = op;
                open.push(heap_key(ng + hn, ng), ns as u32);
            }
        };
        for &(ri, to, oi) in &prog.turns {
            relax(cell, to, rotation_cost[ri], 0.0, oi);
        }
        for c in &prog.chains {
            let turn = c.rotation.map_or(0.0, |ri| rotation_cost[ri]);
            let (mut at, mut acc, mut units) = (cell, turn, 0u32);
            for &(stop, oi) in &c.stops {
                while units < stop {
                    let u = costs.unit[c.unit * plane_len + at];
                    if u <= 0.0 {
                        break;
                    }
                    acc += u;
                    at = (at as isize + costs.unit_step[c.unit]) as usize;
                    units += 1;
                }
                if units < stop {
                    break;
                }
                relax(
                    at,
                    c.to_heading,
                    acc,
                    units as f32 * costs.unit_m[c.unit],
                    oi,
                );
            }
        }
    }
    Err(if pruned_by_tether {
        SearchFailure::BeyondTether
    } else {
        SearchFailure::Unreachable
    })
}

/// Scores the rotations `prog` uses from one cell (whose per-heading standing costs are
/// `stand`), each once per expansion, into `rotation_cost`.
#[inline]
fn score_rotations(
    lattice: &StateLattice,
    prog: &HeadingProgram,
    stand: &[f32],
    rotation_cost: &mut [f32],
) {
    for &(ri, _, _) in &prog.turns {
        rotation_cost[ri] = lattice.rotation_cost_from(&lattice.rotations[ri], |k| stand[k]);
    }
    for c in &prog.chains {
        if let Some(ri) = c.rotation {
            rotation_cost[ri] = lattice.rotation_cost_from(&lattice.rotations[ri], |k| stand[k]);
        }
    }
}

/// Distances in metres from a point (col, row) of the map to every cell of the search window,
/// whose cell `sc` is the start.
fn window_distances_m(
    costs: &RegionCosts,
    sc: usize,
    cell_m: f64,
    (pc, pr): (f64, f64),
) -> Vec<f32> {
    let (c0, r0) = costs.col_row(sc);
    let (c0, r0) = (
        c0 as f64 - (sc % costs.width) as f64,
        r0 as f64 - (sc / costs.width) as f64,
    );
    (0..costs.len())
        .map(|w| {
            let (c, r) = (c0 + (w % costs.width) as f64, r0 + (w / costs.width) as f64);
            ((c - pc).hypot(r - pr) * cell_m) as f32
        })
        .collect()
}

/// The start and goal of one search: their window cells and lattice states.
struct SearchEnds {
    start_cell: usize,
    goal_cell: usize,
    start: LatticeState,
    goal: LatticeState,
}

/// The search's heuristic per state, without the tether term and the weight.
enum Heuristic {
    /// A cell-only relaxation seen one translation ahead.
    LookAhead(Box<HeadingHeuristic>),
    /// The heading-aware relaxation's cost-to-go per window cell × heading.
    Exact(StateCosts),
}

impl Heuristic {
    /// States the heuristic's own Dijkstra settled (0 for the look-ahead relaxations).
    fn settled(&self) -> usize {
        match self {
            Heuristic::Exact(d) => d.settled(),
            Heuristic::LookAhead(_) => 0,
        }
    }

    /// The heuristic `kind` towards `ends.goal` over the window `costs`; `to_goal_m` is each
    /// window cell's distance to the goal.
    fn new(
        kind: HeuristicKind,
        lattice: &StateLattice,
        costs: &RegionCosts,
        ends: &SearchEnds,
        to_goal_m: &[f32],
    ) -> Self {
        let config = &lattice.config;
        let (gc, heading) = (ends.goal_cell, ends.goal.heading);
        match kind {
            HeuristicKind::RelaxedDijkstra => Heuristic::LookAhead(Box::new(
                HeadingHeuristic::new(lattice, costs, costs.cost_to_go(gc), gc, heading),
            )),
            HeuristicKind::Euclidean => {
                let per_m = costs.least_cost_per_m(config.energy_per_m as f32);
                let h2d = to_goal_m.iter().map(|d| d * per_m).collect();
                Heuristic::LookAhead(Box::new(HeadingHeuristic::new(
                    lattice, costs, h2d, gc, heading,
                )))
            }
            HeuristicKind::HeadingDijkstra => {
                let stop = (config.heuristic_stop >= 0.0).then(|| {
                    (
                        ends.start_cell * HEADING_COUNT + ends.start.heading,
                        config.heuristic_stop as f32,
                    )
                });
                Heuristic::Exact(costs.heading_cost_to_go(lattice, gc, heading, stop))
            }
        }
    }

    #[inline]
    fn at(&mut self, costs: &RegionCosts, n: usize, k: usize) -> f32 {
        match self {
            Self::LookAhead(h) => h.at(costs, n, k),
            Self::Exact(d) => d.get(n * HEADING_COUNT + k),
        }
    }
}

/// The heuristic per state: the relaxed cost-to-go seen one translation ahead, plus the least
/// turning of a path that starts with that translation and ends at the goal heading:
/// `h(n, k) = min_t [turn(k → head(t)) + turn(head(t) → goal) + cost(n, t) + h2d(n + t)]`,
/// over every translation t of the lattice (forward or reverse at heading head(t)), turning
/// priced at `turn_per_rad` per radian (at the goal cell, also just the turn to the goal
/// heading). A path from (n, k) must rotate to some heading, drive a first translation from n at
/// it and later reach the goal heading, so h is admissible; it is consistent by the triangle
/// inequality of angles and the relaxation's Bellman inequality. Every cell's 16 values are
/// computed on its first visit.
struct HeadingHeuristic {
    /// Relaxed cost-to-go per cell.
    h2d: Vec<f32>,
    /// turn(k → j) + turn(j → goal), weighted by turn_per_rad, for heading k then j.
    turns: [[f32; HEADING_COUNT]; HEADING_COUNT],
    goal_cell: usize,
    /// Per cell × heading, valid where `ready`.
    value: Vec<f32>,
    ready: Vec<bool>,
}

impl HeadingHeuristic {
    fn new(
        lattice: &StateLattice,
        costs: &RegionCosts,
        h2d: Vec<f32>,
        goal_cell: usize,
        goal_heading: usize,
    ) -> Self {
        let turn_w = lattice.config.turn_per_rad as f32;
        let ang = |a: usize, b: usize| wrap_angle(heading_angle(b) - heading_angle(a)).abs() as f32;
        let turns = std::array::from_fn(|k| {
            std::array::from_fn(|j| turn_w * (ang(k, j) + ang(j, goal_heading)))
        });
        Self {
            h2d,
            turns,
            goal_cell,
            value: vec![0f32; costs.len() * HEADING_COUNT],
            ready: vec![false; costs.len()],
        }
    }

    /// h at cell `n`, heading `k`, without the tether term and the weight.
    #[inline]
    fn at(&mut self, costs: &RegionCosts, n: usize, k: usize) -> f32 {
        if !self.ready[n] {
            self.fill(costs, n);
        }
        self.value[n * HEADING_COUNT + k]
    }

    fn fill(&mut self, costs: &RegionCosts, n: usize) {
        let mut best = [f32::INFINITY; HEADING_COUNT];
        if n == self.goal_cell {
            // Turning in place to the goal heading: turns[k][goal] = turn(k → goal).
            for (k, b) in best.iter_mut().enumerate() {
                *b = self.turns[k].iter().copied().fold(f32::INFINITY, f32::min);
            }
        }
        for &(d, units, _, j) in &costs.translations {
            let Some((c, end)) = costs.chain(n, d, units) else {
                continue;
            };
            let q = c + self.h2d[end];
            for (k, b) in best.iter_mut().enumerate() {
                *b = b.min(self.turns[k][j] + q);
            }
        }
        self.value[n * HEADING_COUNT..(n + 1) * HEADING_COUNT].copy_from_slice(&best);
        self.ready[n] = true;
    }
}

fn reconstruct(
    lattice: &StateLattice,
    costs: &RegionCosts,
    g: &[f32],
    parent: &[u32],
    parent_op: &[u8],
    goal: usize,
    expanded: usize,
) -> SearchOutcome {
    let state_of = |s: usize| {
        let (col, row) = costs.col_row(s / HEADING_COUNT);
        LatticeState {
            col,
            row,
            heading: s % HEADING_COUNT,
        }
    };
    let mut steps = Vec::new();
    let mut s = goal;
    // A parent chain is at most one step per state.
    for _ in 0..parent.len() {
        if parent[s] == ROOT || parent[s] == 0 {
            break;
        }
        let p = parent[s] as usize - 1;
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
        heuristic_settled: 0,
    }
}
