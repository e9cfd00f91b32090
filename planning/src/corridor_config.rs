//! The settings of the corridor stage, below both the corridor ([`super::corridor`]) and the
//! low-resolution grid searches it runs ([`super::low_resolution`]).

use serde::{Deserialize, Serialize};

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
    /// Moves of the low-resolution search: `false`, the paper's 4 (forward, backward, left,
    /// right); `true`, also the 4 diagonals at √2 the cost, so that the search's metric is
    /// within 8 % of straight distance and a detour around an obstacle costs what it drives
    /// (with 4 moves every staircase between two blocks costs the same, and the search may pick
    /// the wrong side of a rock field).
    pub diagonal_moves: bool,
    /// When positive, a second low-resolution route outside the first one's corridor joins the
    /// corridor if it costs at most `1 + alternative_within` times the first (0: one route).
    pub alternative_within: f64,
    /// The heuristic of the lattice search inside the corridor (the full-resolution search uses
    /// the lattice's own, [`super::lattice::LatticeConfig::heuristic`]): the corridor is small,
    /// so the heading-aware relaxation, 16 × its cells, is affordable there.
    pub heuristic: HeuristicKind,
    /// When positive, a second level: the low-resolution search again with cells of this side
    /// (metres, smaller than `cell_m`), allowed only inside the first level's corridor, and the
    /// corridor becomes its path widened by `refine_margin_cells` of these cells (each route's
    /// inside its own first-level corridor when a second route joined; the first level's
    /// corridor is used when one finds no route at these cells).
    pub refine_cell_m: f64,
    /// Second-level cells added on every side of the second level's path.
    pub refine_margin_cells: usize,
    /// When positive, the second level's corridor also holds every one of its cells through
    /// which a path costs at most `1 + refine_slack` times its best (at its cells' costs).
    pub refine_slack: f64,
}

impl Default for CorridorConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.4,
            min_passable_fraction: 0.5,
            margin_cells: 1,
            energy_per_m: 1.0,
            heuristic: HeuristicKind::HeadingDijkstra,
            diagonal_moves: true,
            // The narrow second level leaves room for a second route: it cuts the 7 × 7 m worst
            // pair of the bench from +14.5 % to +8.4 % at about 10 % more median time.
            alternative_within: 0.05,
            refine_cell_m: 0.1,
            refine_margin_cells: 2,
            refine_slack: 0.0,
        }
    }
}
