//! The operator's actions (issue 17, item 3): a goal clicked on the DEM is checked, planned by
//! the mission ([`Planner`], implemented by the ground with the hierarchical planner), shown as
//! a proposal with an id; approving that id hands it to the mission to uplink. Only the newest
//! proposal can be approved, once: a plan replaced by a newer one, or approved already, is
//! refused, and nothing goes to the lander.

use std::sync::Mutex;

use crate::dem::{GoalError, SeenCells};

/// A path the mission planned for the operator, in S.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProposedPlan {
    /// The console's id of this proposal (increasing).
    pub plan_id: u64,
    /// The goal clicked (x, y), metres.
    pub goal: [f64; 2],
    /// The start pose (x, y, heading), the rover's latest fix.
    pub start: [f64; 3],
    /// The poses of the path (x, y, heading).
    pub poses: Vec<[f64; 3]>,
    /// The planner's cost.
    pub cost: f64,
    /// Length, metres.
    pub length_m: f64,
    /// Highest simulated tilt along the path, degrees.
    pub max_tilt_deg: f64,
}

/// What the mission does for the operator. Called on a blocking thread.
pub trait Planner: Send + Sync {
    /// Plans from the rover's latest pose to `goal` (already checked to be on a seen DEM cell);
    /// `plan_id` is the id the proposal will carry. `Err` says why there is no path.
    fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String>;
    /// Uplinks an approved plan (the mission sends it and has the lander drive it). `Err` says
    /// why it could not be taken.
    fn approve(&self, plan: &ProposedPlan) -> Result<(), String>;
}

impl<T: Planner + ?Sized> Planner for std::sync::Arc<T> {
    fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String> {
        (**self).plan(plan_id, goal)
    }
    fn approve(&self, plan: &ProposedPlan) -> Result<(), String> {
        (**self).approve(plan)
    }
}

/// Why an operator request was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OperatorError {
    /// This console only replays an archive.
    #[error("this console replays an archive: it plans and commands nothing")]
    ReadOnly,
    /// The goal is unusable.
    #[error(transparent)]
    Goal(#[from] GoalError),
    /// The mission could not plan (not ready, or no path: the reason and the place).
    #[error("plan refused: {0}")]
    NoPath(String),
    /// No plan has been proposed.
    #[error("plan {0} is unknown: no plan has been proposed")]
    UnknownPlan(u64),
    /// The plan was replaced by a newer one.
    #[error("plan {given} is stale: plan {current} replaced it")]
    Stale {
        /// The id approved.
        given: u64,
        /// The newest proposal.
        current: u64,
    },
    /// The plan was approved already.
    #[error("plan {0} was approved already")]
    AlreadyApproved(u64),
    /// The mission could not take it.
    #[error("the mission refused the plan: {0}")]
    Refused(String),
}

#[derive(Default)]
struct Proposals {
    next_id: u64,
    current: Option<ProposedPlan>,
    approved: bool,
}

/// The proposals and who plans them.
pub struct Desk {
    planner: Option<Box<dyn Planner>>,
    proposals: Mutex<Proposals>,
}

impl Desk {
    /// A desk planning with `planner`; `None`: read-only.
    pub fn new(planner: Option<Box<dyn Planner>>) -> Self {
        Self {
            planner,
            proposals: Mutex::new(Proposals::default()),
        }
    }

    fn proposals(&self) -> std::sync::MutexGuard<'_, Proposals> {
        self.proposals.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The newest proposal and whether it was approved.
    pub fn current(&self) -> Option<(ProposedPlan, bool)> {
        let p = self.proposals();
        p.current.clone().map(|c| (c, p.approved))
    }

    /// Plans to `goal`, checked against `seen` (`None`: no DEM yet). The new proposal replaces
    /// any older one.
    pub fn plan(
        &self,
        goal: [f64; 2],
        seen: Option<&SeenCells>,
    ) -> Result<ProposedPlan, OperatorError> {
        let planner = self.planner.as_ref().ok_or(OperatorError::ReadOnly)?;
        if !goal[0].is_finite() || !goal[1].is_finite() {
            return Err(GoalError::NotFinite {
                x: goal[0],
                y: goal[1],
            }
            .into());
        }
        seen.ok_or(GoalError::NoDem)?.check(goal[0], goal[1])?;
        let plan_id = {
            let mut p = self.proposals();
            p.next_id += 1;
            p.next_id
        };
        let plan = planner.plan(plan_id, goal).map_err(OperatorError::NoPath)?;
        let mut p = self.proposals();
        // A slower plan asked for earlier does not replace a newer one.
        if p.current.as_ref().is_none_or(|c| c.plan_id < plan_id) {
            p.current = Some(plan.clone());
            p.approved = false;
        }
        Ok(plan)
    }

    /// Approves proposal `plan_id`: refused unless it is the newest and not yet approved.
    pub fn approve(&self, plan_id: u64) -> Result<ProposedPlan, OperatorError> {
        let planner = self.planner.as_ref().ok_or(OperatorError::ReadOnly)?;
        let plan = {
            let mut p = self.proposals();
            let current = p
                .current
                .as_ref()
                .ok_or(OperatorError::UnknownPlan(plan_id))?;
            if current.plan_id != plan_id {
                return Err(OperatorError::Stale {
                    given: plan_id,
                    current: current.plan_id,
                });
            }
            if p.approved {
                return Err(OperatorError::AlreadyApproved(plan_id));
            }
            let plan = current.clone();
            p.approved = true;
            plan
        };
        if let Err(why) = planner.approve(&plan) {
            self.proposals().approved = false;
            return Err(OperatorError::Refused(why));
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    struct Straight(Arc<AtomicUsize>);

    impl Planner for Straight {
        fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String> {
            Ok(ProposedPlan {
                plan_id,
                goal,
                start: [0.0; 3],
                poses: vec![[0.0; 3], [goal[0], goal[1], 0.0]],
                cost: 1.0,
                length_m: goal[0].hypot(goal[1]),
                max_tilt_deg: 0.0,
            })
        }
        fn approve(&self, _: &ProposedPlan) -> Result<(), String> {
            self.0.fetch_add(1, Ordering::SeqCst);
            Ok(())
        }
    }

    fn seen() -> SeenCells {
        let grid = formats::dem_raster::GridGeometry::new(-2.0, -2.0, 0.5, 8, 8).unwrap();
        SeenCells::of(&formats::dem_raster::ElevationMap::filled(grid, 0.0))
    }

    #[test]
    fn only_the_newest_plan_is_approved_and_only_once() {
        let uplinked = Arc::new(AtomicUsize::new(0));
        let desk = Desk::new(Some(Box::new(Straight(uplinked.clone()))));
        let first = desk.plan([1.0, 0.0], Some(&seen())).unwrap();
        let second = desk.plan([1.0, 1.0], Some(&seen())).unwrap();
        assert_eq!(
            desk.approve(first.plan_id),
            Err(OperatorError::Stale {
                given: first.plan_id,
                current: second.plan_id
            })
        );
        assert_eq!(uplinked.load(Ordering::SeqCst), 0);
        assert_eq!(desk.approve(second.plan_id), Ok(second.clone()));
        assert_eq!(
            desk.approve(second.plan_id),
            Err(OperatorError::AlreadyApproved(second.plan_id))
        );
        assert_eq!(uplinked.load(Ordering::SeqCst), 1);
    }

    #[test]
    fn bad_goals_and_a_read_only_desk_plan_nothing() {
        let desk = Desk::new(Some(Box::new(Straight(Arc::default()))));
        assert!(matches!(
            desk.plan([f64::INFINITY, 0.0], Some(&seen())),
            Err(OperatorError::Goal(GoalError::NotFinite { .. }))
        ));
        assert!(matches!(
            desk.plan([9.0, 0.0], Some(&seen())),
            Err(OperatorError::Goal(GoalError::OffDem { .. }))
        ));
        assert!(matches!(
            desk.plan([1.0, 0.0], None),
            Err(OperatorError::Goal(GoalError::NoDem))
        ));
        assert_eq!(desk.current(), None);
        let read_only = Desk::new(None);
        assert_eq!(
            read_only.plan([1.0, 0.0], Some(&seen())),
            Err(OperatorError::ReadOnly)
        );
        assert_eq!(read_only.approve(1), Err(OperatorError::ReadOnly));
    }
}
