//! The state lattice of the refinement stage (paper section 4.2.2): states (cell, heading) at
//! the cost map's full resolution; operators "rotate in place, then translate straight", forward
//! or in reverse, with several step lengths and turn angles.
//!
//! Headings are the 16 directions of the integer vectors (1,0), (2,1), (1,1), (1,2), (0,1), …, so
//! every translation ends exactly on a cell centre and drives exactly along the heading (the
//! angles are 0°, 26.6°, 45°, 63.4°, 90°, …, not quite multiples of 22.5°).
//!
//! An operator's cost is evaluated at the rover's cost evaluation points — the footprint centre,
//! the track centres, the front and rear and the four corners pushed out by the safety margin —
//! placed at each sample of the move (every lattice unit of translation, every heading step of
//! rotation) and at its end: `Σ_points Σ_samples weight · cost(point) · (metres or swept
//! metres)` plus turning (per radian), energy (per metre, more in reverse) and tether (per metre
//! away from the anchor) terms. Every sample of the footprint centre must be on a passable cell
//! (the cost map's hard limits already hold the whole footprint around it).

use serde::{Deserialize, Serialize};

use super::cost_map::TravelCostMap;
use super::rover::RoverModel;

/// Number of headings of the lattice.
pub const HEADING_COUNT: usize = 16;

/// The heading directions as integer (dx, dy) steps in S (x right, y up), counter-clockwise from +x.
pub const HEADING_VECTORS: [(i32, i32); HEADING_COUNT] = [
    (1, 0),
    (2, 1),
    (1, 1),
    (1, 2),
    (0, 1),
    (-1, 2),
    (-1, 1),
    (-2, 1),
    (-1, 0),
    (-2, -1),
    (-1, -1),
    (-1, -2),
    (0, -1),
    (1, -2),
    (1, -1),
    (2, -1),
];

/// Heading of lattice direction `k`, radians counter-clockwise from +x of S, in (−π, π].
pub fn heading_angle(k: usize) -> f64 {
    let (dx, dy) = HEADING_VECTORS[k % HEADING_COUNT];
    f64::from(dy).atan2(f64::from(dx))
}

/// The lattice heading nearest to `heading_rad`.
pub fn nearest_heading(heading_rad: f64) -> usize {
    (0..HEADING_COUNT)
        .min_by(|&a, &b| {
            let da = wrap_angle(heading_angle(a) - heading_rad).abs();
            let db = wrap_angle(heading_angle(b) - heading_rad).abs();
            da.total_cmp(&db)
        })
        .unwrap_or(0)
}

/// An angle wrapped into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

/// The operators and the cost weights of the refinement search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatticeConfig {
    /// Forward step lengths, metres (rounded to whole lattice steps, at least one).
    pub forward_steps_m: Vec<f64>,
    /// Reverse step lengths, metres.
    pub reverse_steps_m: Vec<f64>,
    /// Turns (in heading indices) allowed before a translation.
    pub turns_before_step: Vec<i32>,
    /// Turns in place without translation.
    pub turns_in_place: Vec<i32>,
    /// Energy cost per metre driven forward.
    pub energy_per_m: f64,
    /// Energy cost per metre driven in reverse (the rover drives blind backwards).
    pub reverse_energy_per_m: f64,
    /// Turning cost per radian turned in place.
    pub turn_per_rad: f64,
    /// Tether cost per metre the rover moves away from the tether anchor.
    pub tether_per_m: f64,
    /// Weight of the footprint centre evaluation point.
    pub centre_weight: f64,
    /// Weight of each track-centre point (left, right).
    pub track_weight: f64,
    /// Weight of the front and the rear points.
    pub end_weight: f64,
    /// Weight of each of the four corners.
    pub corner_weight: f64,
    /// Weight of the heuristic in the refinement A* (f = g + w·h): 1 is optimal over the lattice;
    /// w > 1 expands fewer states and returns a path at most w times the optimum.
    pub heuristic_weight: f64,
    /// The heuristic of the refinement A*.
    pub heuristic: HeuristicKind,
    /// The heading-aware heuristic's Dijkstra stops once its key exceeds `(1 + x)` × the start's
    /// cost-to-go, with x this value, and every state it has not settled gets that bound (still
    /// admissible and consistent); negative: it covers the whole search region.
    pub heuristic_stop: f64,
}

/// The admissible heuristic of the refinement A* (each is a lower bound of the cost-to-go; the
/// two cell-only kinds are looked at one translation ahead and add the least turning and the
/// tether term, the heading-aware kind prices turning itself).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeuristicKind {
    /// Exact cost-to-go of the relaxed problem: a Dijkstra from the goal over the search region's
    /// cells with the one-unit moves at their full cost, heading ignored. Costs one area-sized
    /// Dijkstra per search, and confines A* to a band around the path.
    #[default]
    RelaxedDijkstra,
    /// Straight distance to the goal times the least cost per metre of any unit move in the
    /// region (the textbook A* heuristic): free to compute, much weaker.
    Euclidean,
    /// Exact cost-to-go of the lattice relaxed to one-unit steps: a Dijkstra from the goal pose
    /// over the region's (cell, heading) states whose moves are the one-unit translations and the
    /// one-heading turns in place, both at their full cost (terrain, energy, turning, sweep).
    /// Every operator is a chain of these at the same cost, so it is admissible and consistent;
    /// it prices the turning the cell-only relaxation ignores. Costs 16 × the cells of the region,
    /// so it pays inside a corridor.
    HeadingDijkstra,
}

impl Default for LatticeConfig {
    fn default() -> Self {
        Self {
            forward_steps_m: vec![0.05, 0.15],
            reverse_steps_m: vec![0.05],
            turns_before_step: vec![-1, 0, 1],
            turns_in_place: vec![-4, -2, -1, 1, 2, 4],
            energy_per_m: 1.0,
            reverse_energy_per_m: 2.0,
            turn_per_rad: 0.2,
            tether_per_m: 0.2,
            centre_weight: 0.4,
            track_weight: 0.15,
            end_weight: 0.1,
            corner_weight: 0.05,
            heuristic_weight: 1.0,
            // The heading-aware relaxation, as in the corridor: on the default scene the full
            // search is faster with it too (median 0.91 s against 1.16 s at 7 × 7 m).
            heuristic: HeuristicKind::HeadingDijkstra,
            // Stop at the start's own cost-to-go: about the same states expanded (+0 to +2 % on the
            // bench's pairs), less Dijkstra.
            heuristic_stop: 0.0,
        }
    }
}

/// A straight translation along lattice heading `heading`, forward or in reverse.
#[derive(Debug, Clone, PartialEq)]
pub struct Translation {
    /// Heading of the rover during the move.
    pub heading: usize,
    /// True when driving backwards.
    pub reverse: bool,
    /// Displacement in cells (+col, +row; rows grow towards −y).
    pub dcol: i32,
    /// Row displacement.
    pub drow: i32,
    /// Length of the move, metres.
    pub length_m: f64,
    /// Cells (col, row offsets) of the footprint centre at every sample, which must be passable.
    pub centre_cells: Vec<(i32, i32)>,
    /// Footprint-centre cells (offsets) of the cost samples along the move, its end included; the
    /// rover's evaluation points at `heading` are scored around each.
    pub samples: Vec<(i32, i32)>,
    /// Metres of the move each sample stands for.
    pub sample_m: f32,
    /// Cost independent of the terrain (energy).
    pub fixed_cost: f32,
}

/// A rotation in place from one lattice heading to another.
#[derive(Debug, Clone, PartialEq)]
pub struct Rotation {
    /// Heading before.
    pub from: usize,
    /// Heading after.
    pub to: usize,
    /// Angle turned (absolute), radians.
    pub angle_rad: f64,
    /// The headings passed through (after each heading step) and the swept metres of each step:
    /// the terrain cost of the turn is `Σ swept · pose_cost(heading)`.
    pub sweep: Vec<(usize, f32)>,
    /// Cost independent of the terrain (turning).
    pub fixed_cost: f32,
}

/// One operator: an optional rotation, then an optional translation (at least one of the two).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Operator {
    /// Index into [`StateLattice::rotations`], if the operator turns.
    pub rotation: Option<usize>,
    /// Index into [`StateLattice::translations`], if the operator drives.
    pub translation: Option<usize>,
    /// Heading after the operator.
    pub to_heading: usize,
}

/// The operators of every heading, their evaluation points precomputed in cells.
#[derive(Debug, Clone)]
pub struct StateLattice {
    /// All translations.
    pub translations: Vec<Translation>,
    /// All rotations.
    pub rotations: Vec<Rotation>,
    /// Operators available from each heading.
    pub operators: [Vec<Operator>; HEADING_COUNT],
    /// Indices in `translations` of the one-lattice-unit moves (forward, and reverse when the
    /// operators reverse), used by the search's heuristic.
    pub unit_moves: std::ops::Range<usize>,
    /// The cost evaluation points of a rover standing at each heading (unit weights per point).
    pub pose_points: [Vec<(i32, i32, f32)>; HEADING_COUNT],
    /// Cell side, metres.
    pub cell_m: f64,
    /// The weights used.
    pub config: LatticeConfig,
    /// Extent of every operator's cells: (min col, max col, min row, max row) offsets.
    pub reach: (i32, i32, i32, i32),
}

impl StateLattice {
    /// The lattice for a rover on a grid of `cell_m` cells.
    pub fn new(rover: &RoverModel, config: &LatticeConfig, cell_m: f64) -> Self {
        let points = evaluation_points(rover, config);
        let mut translations = Vec::new();
        for heading in 0..HEADING_COUNT {
            let steps = config
                .forward_steps_m
                .iter()
                .map(|s| (*s, false))
                .chain(config.reverse_steps_m.iter().map(|s| (*s, true)));
            for (step_m, reverse) in steps {
                translations.push(translation(heading, step_m, reverse, config, cell_m));
            }
        }
        translations.dedup_by(|a, b| {
            a.heading == b.heading && a.reverse == b.reverse && a.dcol == b.dcol && a.drow == b.drow
        });
        // The one-unit moves, which only the heuristic's relaxation uses: every operator's
        // translation is a chain of them at exactly the same cost.
        let units_start = translations.len();
        for heading in 0..HEADING_COUNT {
            translations.push(translation(heading, 0.0, false, config, cell_m));
            if !config.reverse_steps_m.is_empty() {
                translations.push(translation(heading, 0.0, true, config, cell_m));
            }
        }
        let unit_moves = units_start..translations.len();
        let sweep_radius = rover.footprint_radius_m();
        let mut rotations = Vec::new();
        let mut turns: Vec<i32> = config
            .turns_before_step
            .iter()
            .chain(&config.turns_in_place)
            .copied()
            .filter(|t| *t != 0)
            .collect();
        turns.sort_unstable();
        turns.dedup();
        for from in 0..HEADING_COUNT {
            for &t in &turns {
                rotations.push(rotation(from, t, config, sweep_radius));
            }
        }
        let operators = std::array::from_fn(|from| {
            let mut ops = Vec::new();
            let rot_index = |t: i32| {
                rotations
                    .iter()
                    .position(|r| r.from == from && r.to == turn_heading(from, t))
            };
            for &t in &config.turns_in_place {
                if t != 0 {
                    ops.push(Operator {
                        rotation: rot_index(t),
                        translation: None,
                        to_heading: turn_heading(from, t),
                    });
                }
            }
            for &t in &config.turns_before_step {
                let to = turn_heading(from, t);
                for (i, tr) in translations[..units_start].iter().enumerate() {
                    if tr.heading == to {
                        ops.push(Operator {
                            rotation: if t == 0 { None } else { rot_index(t) },
                            translation: Some(i),
                            to_heading: to,
                        });
                    }
                }
            }
            ops
        });
        let pose_points: [Vec<(i32, i32, f32)>; HEADING_COUNT] = std::array::from_fn(|k| {
            let mut v = Vec::new();
            for &(px, py, w) in &points {
                add_point(&mut v, point_cells(px, py, heading_angle(k), cell_m), w);
            }
            v
        });
        let extent = |cells: &mut dyn Iterator<Item = (i32, i32)>| {
            cells.fold((0, 0, 0, 0), |e: (i32, i32, i32, i32), (c, r)| {
                (e.0.min(c), e.1.max(c), e.2.min(r), e.3.max(r))
            })
        };
        let moves = extent(
            &mut translations
                .iter()
                .flat_map(|t| t.samples.iter().chain(&t.centre_cells).copied()),
        );
        let body = extent(&mut pose_points.iter().flatten().map(|p| (p.0, p.1)));
        let reach = (
            moves.0 + body.0,
            moves.1 + body.1,
            moves.2 + body.2,
            moves.3 + body.3,
        );
        Self {
            translations,
            rotations,
            operators,
            unit_moves,
            pose_points,
            cell_m,
            config: config.clone(),
            reach,
        }
    }

    /// Terrain-dependent cost of a set of evaluation points around cell index `at` of `map`
    /// (caller guarantees every offset is inside the map).
    #[inline]
    pub fn points_cost(
        map: &TravelCostMap,
        width: usize,
        at: usize,
        points: &[(i32, i32, f32)],
    ) -> f32 {
        let costs = map.costs();
        points
            .iter()
            .map(|&(dc, dr, w)| {
                let i = (at as isize + dr as isize * width as isize + dc as isize) as usize;
                w * costs[i]
            })
            .sum()
    }

    /// Cost of translation `t` from cell `(col, row)`, or `None` if a centre sample is impassable
    /// or the move leaves the map. Tether term excluded.
    pub fn translation_cost(
        &self,
        map: &TravelCostMap,
        t: &Translation,
        col: usize,
        row: usize,
    ) -> Option<f32> {
        let g = map.grid();
        if !self.inside(g.width, g.height, col, row) {
            return None;
        }
        let at = row * g.width + col;
        let blocked = map.blocked();
        for &(dc, dr) in &t.centre_cells {
            let i = (at as isize + dr as isize * g.width as isize + dc as isize) as usize;
            if blocked[i] != 0 {
                return None;
            }
        }
        let points = &self.pose_points[t.heading];
        Some(Self::translation_cost_from(t, |(dc, dr)| {
            let i = (at as isize + dr as isize * g.width as isize + dc as isize) as usize;
            Self::points_cost(map, g.width, i, points)
        }))
    }

    /// Cost of translation `t` given the cost of the rover standing at each sample (the one
    /// formula both [`Self::translation_cost`] and the search's cost cache use).
    #[inline]
    pub fn translation_cost_from(
        t: &Translation,
        mut pose_cost: impl FnMut((i32, i32)) -> f32,
    ) -> f32 {
        t.samples
            .iter()
            .fold(t.fixed_cost, |acc, &s| acc + t.sample_m * pose_cost(s))
    }

    /// Cost of rotation `r` at cell `(col, row)`, or `None` if it would sweep off the map.
    pub fn rotation_cost(
        &self,
        map: &TravelCostMap,
        r: &Rotation,
        col: usize,
        row: usize,
    ) -> Option<f32> {
        let g = map.grid();
        if !self.inside(g.width, g.height, col, row) {
            return None;
        }
        let at = row * g.width + col;
        Some(self.rotation_cost_from(r, |k| {
            Self::points_cost(map, g.width, at, &self.pose_points[k])
        }))
    }

    /// Cost of rotation `r` given the cost of the rover standing at each heading (the one formula
    /// both [`Self::rotation_cost`] and the search's cost cache use).
    #[inline]
    pub fn rotation_cost_from(&self, r: &Rotation, mut pose_cost: impl FnMut(usize) -> f32) -> f32 {
        r.sweep
            .iter()
            .fold(r.fixed_cost, |acc, &(k, swept)| acc + swept * pose_cost(k))
    }

    /// Fixed (turning) cost and swept metres of a one-heading turn in place from heading `from`
    /// by `dir` (±1): every rotation of the lattice costs exactly its one-heading turns. `None`
    /// when the lattice has no rotations (it cannot turn in place).
    pub fn heading_step_turn(&self, from: usize, dir: i32) -> Option<(f32, f32)> {
        let to = turn_heading(from, dir);
        let a = wrap_angle(heading_angle(to) - heading_angle(from)).abs();
        // The first step of a rotation from `from` that way sweeps exactly this; else scale the
        // sweep of any rotation's first step by the angle.
        let swept = self
            .rotations
            .iter()
            .find(|r| r.from == from && r.sweep.first().is_some_and(|s| s.0 == to))
            .and_then(|r| r.sweep.first().map(|s| s.1))
            .or_else(|| {
                self.rotations.iter().find_map(|r| {
                    let &(k, swept) = r.sweep.first()?;
                    let b = wrap_angle(heading_angle(k) - heading_angle(r.from)).abs();
                    (b > 0.0).then(|| (f64::from(swept) / b * a) as f32)
                })
            })?;
        Some(((self.config.turn_per_rad * a) as f32, swept))
    }

    /// True when every operator from `(col, row)` stays on a `width × height` map.
    #[inline]
    pub fn inside(&self, width: usize, height: usize, col: usize, row: usize) -> bool {
        let (c, r) = (col as i64, row as i64);
        c + i64::from(self.reach.0) >= 0
            && c + i64::from(self.reach.1) < width as i64
            && r + i64::from(self.reach.2) >= 0
            && r + i64::from(self.reach.3) < height as i64
    }
}

fn turn_heading(from: usize, turn: i32) -> usize {
    (from as i32 + turn).rem_euclid(HEADING_COUNT as i32) as usize
}

/// The cost evaluation points in the rover frame (x forward, y left), metres, with weights.
fn evaluation_points(rover: &RoverModel, config: &LatticeConfig) -> Vec<(f64, f64, f64)> {
    let fx = 0.5 * rover.length_m + rover.safety_margin_m;
    let fy = 0.5 * rover.width_m + rover.safety_margin_m;
    let ty = 0.5 * rover.track_gauge_m();
    vec![
        (0.0, 0.0, config.centre_weight),
        (0.0, ty, config.track_weight),
        (0.0, -ty, config.track_weight),
        (fx, 0.0, config.end_weight),
        (-fx, 0.0, config.end_weight),
        (fx, fy, config.corner_weight),
        (fx, -fy, config.corner_weight),
        (-fx, fy, config.corner_weight),
        (-fx, -fy, config.corner_weight),
    ]
}

/// Rover-frame point at heading `theta` as (col, row) offsets from the footprint centre.
fn point_cells(px: f64, py: f64, theta: f64, cell_m: f64) -> (i32, i32) {
    let (s, c) = theta.sin_cos();
    let x = px * c - py * s;
    let y = px * s + py * c;
    ((x / cell_m).round() as i32, (-y / cell_m).round() as i32)
}

fn add_point(points: &mut Vec<(i32, i32, f32)>, p: (i32, i32), w: f64) {
    if w <= 0.0 {
        return;
    }
    match points.iter_mut().find(|q| q.0 == p.0 && q.1 == p.1) {
        Some(q) => q.2 += w as f32,
        None => points.push((p.0, p.1, w as f32)),
    }
}

fn translation(
    heading: usize,
    step_m: f64,
    reverse: bool,
    config: &LatticeConfig,
    cell_m: f64,
) -> Translation {
    let (vx, vy) = HEADING_VECTORS[heading];
    let unit_m = f64::from(vx).hypot(f64::from(vy)) * cell_m;
    let m = ((step_m / unit_m).round() as i32).max(1);
    let sign = if reverse { -1 } else { 1 };
    let (dcol, drow) = (sign * m * vx, -sign * m * vy);
    let length_m = f64::from(m) * unit_m;
    let (ux, uy) = (sign * vx, -sign * vy);
    // A cost sample at every lattice unit, and every cell the centre passes over (the digital
    // line of each unit), so that an m-unit move costs exactly its m unit moves (the heuristic's
    // relaxation rests on that) and a thin obstacle cannot slip between two samples.
    let samples: Vec<(i32, i32)> = (1..=m).map(|j| (j * ux, j * uy)).collect();
    let per_unit = ux.abs().max(uy.abs());
    let mut centre_cells = Vec::new();
    for j in 0..m {
        for i in 1..=per_unit {
            let f = f64::from(i) / f64::from(per_unit);
            let c = (
                j * ux + (f * f64::from(ux)).round() as i32,
                j * uy + (f * f64::from(uy)).round() as i32,
            );
            if !centre_cells.contains(&c) {
                centre_cells.push(c);
            }
        }
    }
    let per_m = if reverse {
        config.reverse_energy_per_m
    } else {
        config.energy_per_m
    };
    Translation {
        heading,
        reverse,
        dcol,
        drow,
        length_m,
        centre_cells,
        samples,
        sample_m: unit_m as f32,
        fixed_cost: (per_m * unit_m) as f32 * m as f32,
    }
}

fn rotation(from: usize, turn: i32, config: &LatticeConfig, sweep_radius_m: f64) -> Rotation {
    let to = turn_heading(from, turn);
    let mut sweep = Vec::new();
    let mut angle = 0.0;
    let dir = turn.signum();
    let mut k = from;
    for _ in 0..turn.unsigned_abs() {
        let next = turn_heading(k, dir);
        let step = wrap_angle(heading_angle(next) - heading_angle(k)).abs();
        angle += step;
        sweep.push((next, (step * sweep_radius_m) as f32));
        k = next;
    }
    Rotation {
        from,
        to,
        angle_rad: angle,
        sweep,
        fixed_cost: (config.turn_per_rad * angle) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_are_the_directions_of_their_vectors() {
        assert_eq!(nearest_heading(0.0), 0);
        assert_eq!(nearest_heading(std::f64::consts::FRAC_PI_2), 4);
        assert_eq!(nearest_heading(std::f64::consts::PI), 8);
        assert_eq!(nearest_heading(-std::f64::consts::FRAC_PI_4), 14);
        assert!((heading_angle(1) - 0.5f64.atan()).abs() < 1e-12);
    }

    #[test]
    fn translations_end_on_cells_along_their_heading() {
        let lat = StateLattice::new(&RoverModel::default(), &LatticeConfig::default(), 0.01);
        for t in &lat.translations {
            let a = f64::from(-t.drow).atan2(f64::from(t.dcol));
            let expect = if t.reverse {
                wrap_angle(heading_angle(t.heading) + std::f64::consts::PI)
            } else {
                heading_angle(t.heading)
            };
            assert!(wrap_angle(a - expect).abs() < 1e-9);
            let len = f64::from(t.dcol).hypot(f64::from(t.drow)) * 0.01;
            assert!((len - t.length_m).abs() < 1e-9);
        }
        assert_eq!(lat.operators[0].len(), 6 + 3 * 3);
    }
}
