//! Path planning (paper section 4; DESIGN section 6.6): from a DEM and a start and goal pose of
//! the rover to an ordered list of rover poses that is safe, cheap and within the tether, checked
//! by simulation on the DEM before it is uplinked.
//!
//! 1. [`cost_map`]: the travel cost map, named weighted layers and hard limits (section 4.1);
//! 2. [`corridor`]: low-resolution A* (4- or 8-connected) and the corridor around its path (4.2.1),
//!    narrowed by a second, finer level searched inside the first's corridor;
//! 3. [`lattice`] and [`search`]: A* over (x, y, heading) with rotate-then-translate operators
//!    scored at the rover's cost evaluation points, inside the corridor (4.2.2);
//! 4. [`simulate`]: the rover placed on the DEM at every pose, refusing a path that breaks a limit;
//! 5. [`path_file`] and [`render`]: the `robust-path/1` file and the PNGs; `ground plan` is in the `ground` binary.
//!
//! When the simulation refuses a path, the planner blocks the refused place in its cost map and
//! plans again (at most `max_replans` times), so what it returns has passed the simulation.
#![warn(missing_docs)]

pub mod corridor;
mod corridor_config;
pub mod cost_map;
pub mod lattice;
mod low_resolution;
pub mod path_file;
mod radix_queue;
mod region_costs;
pub mod render;
pub mod rover;
pub mod search;
mod search_region;
pub mod simulate;
pub mod visibility;
pub mod window_stats;

use std::borrow::Cow;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use corridor::{Corridor, CorridorConfig, find_corridor};
use cost_map::{BlockReasons, CostMapConfig, TravelCostMap};
use formats::dem_raster::ElevationMap;
pub use formats::path_file::{PlanarPose, SearchMode};
use lattice::{LatticeConfig, StateLattice, heading_angle, nearest_heading};
use rover::{RoverLimits, RoverModel, TetherModel};
use search::{
    LatticeState, SearchFailure, SearchOutcome, SearchRegion, TetherLimit, lattice_a_star,
    lattice_a_star_with,
};
use simulate::{Attitude, LimitBreach, PathSimulation, simulate_path};

/// Everything that configures the planner (a TOML file for `ground plan --config`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// The rover's dimensions.
    pub rover: RoverModel,
    /// The rover's limits (checked by the simulation).
    pub limits: RoverLimits,
    /// The tether.
    pub tether: TetherModel,
    /// The travel cost map.
    pub cost_map: CostMapConfig,
    /// The refinement lattice and its cost weights.
    pub lattice: LatticeConfig,
    /// The corridor stage.
    pub corridor: CorridorConfig,
    /// Re-plans allowed after the simulation refuses a path.
    pub max_replans: usize,
}

/// One pose of a planned path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannedPose {
    /// The pose (on the lattice: a cell centre and a lattice heading).
    pub pose: PlanarPose,
    /// True when the move to this pose drives backwards.
    pub reverse: bool,
    /// Cost of the operator that led here.
    pub step_cost: f64,
    /// Cost of the path up to here.
    pub cost_so_far: f64,
    /// Tether paid out here, metres.
    pub tether_used_m: f64,
    /// The simulated attitude here.
    pub attitude: Option<Attitude>,
}

/// What the planner returns: a path that passed the simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    /// Poses, start first.
    pub poses: Vec<PlannedPose>,
    /// Total cost.
    pub cost: f64,
    /// Length driven, metres.
    pub length_m: f64,
    /// States expanded by the last lattice search.
    pub expanded: usize,
    /// States its heuristic's Dijkstra settled (see [`search::SearchOutcome::heuristic_settled`]).
    pub heuristic_settled: usize,
    /// Wall time of the corridor stage(s), seconds.
    pub corridor_s: f64,
    /// Wall time of the lattice search(es), seconds.
    pub refine_s: f64,
    /// Re-plans after a refused simulation.
    pub replans: usize,
    /// The search that produced the path (a hierarchical plan falls back to the full search when
    /// no corridor holds a path).
    pub mode: SearchMode,
    /// The corridor used, if any.
    pub corridor: Option<Corridor>,
    /// The simulation of the returned path.
    pub simulation: PathSimulation,
}

/// Why no path is returned. Every variant says what and where.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PlanError {
    /// The start or the goal is not on the DEM, or too close to its edge for the rover.
    #[error("{which} ({x:.3}, {y:.3}) is outside the DEM or within the rover's reach of its edge")]
    OutsideMap {
        /// "start" or "goal".
        which: &'static str,
        /// x in S.
        x: f64,
        /// y in S.
        y: f64,
    },
    /// The start or the goal is on terrain the DEM did not see.
    #[error("{which} ({x:.3}, {y:.3}) is on unseen terrain")]
    Unseen {
        /// "start" or "goal".
        which: &'static str,
        /// x in S.
        x: f64,
        /// y in S.
        y: f64,
    },
    /// The start or the goal breaks a hard limit.
    #[error("{which} ({x:.3}, {y:.3}) is impassable: {reasons}")]
    Impassable {
        /// "start" or "goal".
        which: &'static str,
        /// x in S.
        x: f64,
        /// y in S.
        y: f64,
        /// The limits broken.
        reasons: String,
    },
    /// The goal is farther than the tether allows, even in a straight line.
    #[error("goal is {distance_m:.2} m from the start but only {budget_m:.2} m of tether is left")]
    BeyondTetherReach {
        /// Straight distance start to goal, metres.
        distance_m: f64,
        /// Tether left at the start, metres.
        budget_m: f64,
    },
    /// Paths exist, but none the search found is within the tether.
    #[error("no path to the goal within the {budget_m:.2} m of tether left")]
    NoPathWithinTether {
        /// Tether left at the start, metres.
        budget_m: f64,
    },
    /// No path at all between start and goal.
    #[error("the goal cannot be reached from the start over passable terrain")]
    Unreachable,
    /// Every path the planner found was refused by the simulation.
    #[error("the simulation refused the path: {breach}")]
    RefusedBySimulation {
        /// The first breach of the last path tried.
        breach: LimitBreach,
    },
}

/// The planner over one DEM: its travel cost map and lattice, built once, planned on many times.
pub struct Planner<'a> {
    dem: &'a ElevationMap,
    map: TravelCostMap,
    lattice: StateLattice,
    config: PlannerConfig,
}

impl<'a> Planner<'a> {
    /// Builds the travel cost map of the DEM and the lattice.
    pub fn new(dem: &'a ElevationMap, config: PlannerConfig) -> Self {
        let map = TravelCostMap::build(dem, &config.rover, &config.limits, &config.cost_map);
        Self::with_cost_map(dem, map, config)
    }

    /// A planner over a given cost map (of the DEM's grid).
    pub fn with_cost_map(dem: &'a ElevationMap, map: TravelCostMap, config: PlannerConfig) -> Self {
        let lattice = StateLattice::new(&config.rover, &config.lattice, map.grid().cell_m);
        Self {
            dem,
            map,
            lattice,
            config,
        }
    }

    /// The travel cost map.
    pub fn cost_map(&self) -> &TravelCostMap {
        &self.map
    }

    /// The state lattice.
    pub fn lattice(&self) -> &StateLattice {
        &self.lattice
    }

    /// The configuration.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The lattice state of a pose, checked: on the map, away from its edge, seen, passable.
    pub fn snap(&self, which: &'static str, p: PlanarPose) -> Result<LatticeState, PlanError> {
        let g = self.map.grid();
        let outside = PlanError::OutsideMap {
            which,
            x: p.x,
            y: p.y,
        };
        let (col, row) = g.cell_of(p.x, p.y).ok_or(outside.clone())?;
        if !self.lattice.inside(g.width, g.height, col, row) {
            return Err(outside);
        }
        let reasons = BlockReasons(self.map.blocked()[row * g.width + col]);
        if self.dem.height_nearest(p.x, p.y).is_nan() {
            return Err(PlanError::Unseen {
                which,
                x: p.x,
                y: p.y,
            });
        }
        if !reasons.is_passable() {
            return Err(PlanError::Impassable {
                which,
                x: p.x,
                y: p.y,
                reasons: reasons.describe(),
            });
        }
        Ok(LatticeState {
            col,
            row,
            heading: nearest_heading(p.heading),
        })
    }

    /// Plans from `start` to `goal`, simulates the path and re-plans around refused places.
    pub fn plan(
        &self,
        start: PlanarPose,
        goal: PlanarPose,
        mode: SearchMode,
    ) -> Result<PlannedPath, PlanError> {
        let s = self.snap("start", start)?;
        let g = self.snap("goal", goal)?;
        let tether = &self.config.tether;
        let budget_m = tether.budget_from(start.x, start.y);
        let distance_m = (goal.x - start.x).hypot(goal.y - start.y);
        if distance_m > budget_m {
            return Err(PlanError::BeyondTetherReach {
                distance_m,
                budget_m,
            });
        }
        let grid = *self.map.grid();
        let (ac, ar) = grid.grid_coords(tether.anchor_m[0], tether.anchor_m[1]);
        let limit = TetherLimit {
            anchor_cell: (ac - 0.5, ar - 0.5),
            budget_m,
        };
        let mut map = Cow::Borrowed(&self.map);
        let mut corridor_s = 0.0;
        let mut refine_s = 0.0;
        let mut last_breach = None;
        for replans in 0..=self.config.max_replans {
            let (outcome, used_mode, corridor) =
                self.search(&map, s, g, &limit, mode, &mut corridor_s, &mut refine_s)?;
            let poses = self.poses_of(&outcome);
            let pose_array: Vec<[f64; 3]> = poses
                .iter()
                .map(|p| [p.pose.x, p.pose.y, p.pose.heading])
                .collect();
            let simulation = simulate_path(
                self.dem,
                &self.config.rover,
                &self.config.limits,
                tether,
                &pose_array,
            );
            if let Some(b) = simulation.breaches.first().copied() {
                last_breach = Some(b);
                let at_end = |c: LatticeState| {
                    let (x, y) = grid.cell_centre(c.col, c.row);
                    (x - b.x).hypot(y - b.y) < 2.0 * grid.cell_m
                };
                if at_end(s) || at_end(g) || b.limit == simulate::LimitKind::Tether {
                    break;
                }
                map.to_mut().block_disc(
                    b.x,
                    b.y,
                    (0.05f64).max(2.0 * grid.cell_m),
                    BlockReasons::REFUSED_BY_SIMULATION,
                );
                continue;
            }
            let poses = poses
                .into_iter()
                .zip(simulation.attitudes.iter().zip(&simulation.tether_used_m))
                .map(|(mut p, (a, t))| {
                    p.attitude = *a;
                    p.tether_used_m = *t;
                    p
                })
                .collect();
            return Ok(PlannedPath {
                poses,
                cost: outcome.cost,
                length_m: outcome.length_m,
                expanded: outcome.expanded,
                heuristic_settled: outcome.heuristic_settled,
                corridor_s,
                refine_s,
                replans,
                mode: used_mode,
                corridor,
                simulation,
            });
        }
        match last_breach {
            Some(breach) => Err(PlanError::RefusedBySimulation { breach }),
            None => Err(PlanError::Unreachable),
        }
    }

    /// One search (no simulation): the corridor and lattice stages, or the full lattice search.
    #[allow(clippy::too_many_arguments)]
    fn search(
        &self,
        map: &TravelCostMap,
        s: LatticeState,
        g: LatticeState,
        limit: &TetherLimit,
        mode: SearchMode,
        corridor_s: &mut f64,
        refine_s: &mut f64,
    ) -> Result<(SearchOutcome, SearchMode, Option<Corridor>), PlanError> {
        let failure = |f: SearchFailure| match f {
            SearchFailure::BeyondTether => PlanError::NoPathWithinTether {
                budget_m: limit.budget_m,
            },
            SearchFailure::OutsideRegion | SearchFailure::Unreachable => PlanError::Unreachable,
        };
        if mode == SearchMode::Hierarchical {
            let base = self.config.corridor.margin_cells;
            let mut config = self.config.corridor.clone();
            let refine_m = config.refine_cell_m;
            // Wider corridors when the search inside one finds no path: first without the
            // second level (when it is on), then with wider margins.
            let attempts = [
                (base, refine_m),
                (base, 0.0),
                (base + 1, 0.0),
                (base + 3, 0.0),
            ];
            let skip = usize::from(refine_m <= 0.0);
            // The margin of an attempt whose second level fell back to the first level's
            // corridor: the same margin without the second level would repeat it.
            let mut unrefined_margin = None;
            for &(margin, refine_cell_m) in &attempts[skip..] {
                if refine_cell_m <= 0.0 && unrefined_margin == Some(margin) {
                    continue;
                }
                config.refine_cell_m = refine_cell_m;
                let t0 = Instant::now();
                let ends = ((s.col, s.row), (g.col, g.row));
                let mut corridor = find_corridor(map, ends.0, ends.1, &config, margin);
                if corridor.is_none() && config.min_passable_fraction > 0.0 {
                    // The low-resolution cells are coarser than the gaps the rover fits through:
                    // let in every cell with a passable fine cell.
                    config.min_passable_fraction = 0.0;
                    corridor = find_corridor(map, ends.0, ends.1, &config, margin);
                }
                *corridor_s += t0.elapsed().as_secs_f64();
                // No low-resolution route even so, or an empty corridor: the full search decides.
                let Some(corridor) = corridor else {
                    break;
                };
                if corridor.refined.is_none() {
                    unrefined_margin = Some(margin);
                }
                let Some(region) = SearchRegion::from_mask(map, &corridor.mask) else {
                    break;
                };
                let t0 = Instant::now();
                let kind = self.config.corridor.heuristic;
                let r = lattice_a_star_with(map, &self.lattice, &region, s, g, limit, kind);
                *refine_s += t0.elapsed().as_secs_f64();
                if let Ok(outcome) = r {
                    return Ok((outcome, SearchMode::Hierarchical, Some(corridor)));
                }
            }
        }
        let t0 = Instant::now();
        let r = lattice_a_star(map, &self.lattice, &SearchRegion::whole(map), s, g, limit);
        *refine_s += t0.elapsed().as_secs_f64();
        r.map(|o| (o, SearchMode::FullResolution, None))
            .map_err(failure)
    }

    fn poses_of(&self, outcome: &SearchOutcome) -> Vec<PlannedPose> {
        let grid = self.map.grid();
        let mut so_far = 0.0;
        outcome
            .steps
            .iter()
            .map(|step| {
                so_far += step.cost;
                let (x, y) = grid.cell_centre(step.state.col, step.state.row);
                let reverse = step
                    .operator
                    .and_then(|o| o.translation)
                    .is_some_and(|t| self.lattice.translations[t].reverse);
                PlannedPose {
                    pose: PlanarPose {
                        x,
                        y,
                        heading: heading_angle(step.state.heading),
                    },
                    reverse,
                    step_cost: step.cost,
                    cost_so_far: so_far,
                    tether_used_m: 0.0,
                    attitude: None,
                }
            })
            .collect()
    }
}
