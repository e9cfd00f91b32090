//! The ground's side of the operator's console (issue 17, item 3): plans a goal the operator
//! clicked with the hierarchical planner on the mission's DEM from the rover's latest pose
//! (the same [`Planner::plan`] call as `ground plan`), keeps the proposal, and on approval hands
//! the planned path to whoever drives the rover (the demo's traverse in `--operator` mode).
//! Only a mission that is waiting for a leg takes an approval; otherwise it is refused and
//! nothing is uplinked.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use formats::dem_raster::ElevationMap;
use operator_console::ProposedPlan;
use planning::{PlanarPose, PlannedPath, Planner, PlannerConfig, SearchMode};

/// What a plan starts from: the DEM to plan on, the planner's configuration and the pose.
#[derive(Clone)]
pub struct PlanContext {
    /// The DEM (the demo's planning window, rover masked).
    pub dem: Arc<ElevationMap>,
    /// The planner's configuration (the tether paid out at the start set).
    pub config: PlannerConfig,
    /// The rover's pose the plan starts from.
    pub from: PlanarPose,
}

/// The heading of a goal the operator clicked: the direction from the start, as the demo's
/// points of reference get.
pub fn goal_pose(from: PlanarPose, goal: [f64; 2]) -> PlanarPose {
    PlanarPose {
        x: goal[0],
        y: goal[1],
        heading: (goal[1] - from.y).atan2(goal[0] - from.x),
    }
}

/// The mission's planner for the console, and the hand-over of approved plans.
pub struct OperatorPlanner {
    context: Mutex<Option<PlanContext>>,
    proposals: Mutex<HashMap<u64, PlannedPath>>,
    waiting: AtomicBool,
    drives: bool,
    approved: Mutex<mpsc::Sender<(ProposedPlan, PlannedPath)>>,
    inputs_dir: Option<std::path::PathBuf>,
}

/// The planning window the operator's plans use, written beside the products so that a plan
/// can be checked by hand: `ground plan --dem operator_window.tif --config operator_planner.toml
/// --start START --goal GOAL` (START and GOAL as the console shows them).
pub const OPERATOR_WINDOW_FILE: &str = "operator_window.tif";
/// The planner configuration of the operator's plans (TOML, `ground plan --config`).
pub const OPERATOR_CONFIG_FILE: &str = "operator_planner.toml";

/// The mission's end of the hand-over.
pub struct ApprovedPlans {
    planner: Arc<OperatorPlanner>,
    receiver: mpsc::Receiver<(ProposedPlan, PlannedPath)>,
}

impl OperatorPlanner {
    /// A planner; `drives`: approvals drive the rover (else every approval is refused: the
    /// mission runs unattended and the console only previews plans).
    /// The planning inputs are written into `inputs_dir` when given.
    pub fn new(drives: bool, inputs_dir: Option<std::path::PathBuf>) -> (Arc<Self>, ApprovedPlans) {
        let (tx, rx) = mpsc::channel();
        let planner = Arc::new(Self {
            context: Mutex::new(None),
            proposals: Mutex::new(HashMap::new()),
            waiting: AtomicBool::new(false),
            drives,
            approved: Mutex::new(tx),
            inputs_dir,
        });
        let approved = ApprovedPlans {
            planner: planner.clone(),
            receiver: rx,
        };
        (planner, approved)
    }

    /// Sets what plans start from.
    pub fn set_context(&self, context: PlanContext) {
        if let Some(dir) = &self.inputs_dir {
            let written = std::fs::create_dir_all(dir)
                .map_err(|e| e.to_string())
                .and_then(|()| {
                    formats::geotiff::write_dem(&dir.join(OPERATOR_WINDOW_FILE), &context.dem)
                        .map(drop)
                        .map_err(|e| e.to_string())
                })
                .and_then(|_| toml::to_string(&context.config).map_err(|e| e.to_string()))
                .and_then(|text| {
                    std::fs::write(dir.join(OPERATOR_CONFIG_FILE), text).map_err(|e| e.to_string())
                });
            if let Err(error) = written {
                tracing::warn!(%error, "operator's planning inputs not written");
            }
        }
        // A plan from the old start is not driven from the new one.
        self.proposals
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
        *self.context.lock().unwrap_or_else(|e| e.into_inner()) = Some(context);
    }
}

impl ApprovedPlans {
    /// Waits up to `timeout` for the operator to approve a plan from `context`.
    pub fn next(
        &self,
        context: PlanContext,
        timeout: Duration,
    ) -> Option<(ProposedPlan, PlannedPath)> {
        self.planner.set_context(context);
        // Approvals made while no leg was awaited were refused; none is queued.
        while self.receiver.try_recv().is_ok() {}
        self.planner.waiting.store(true, Ordering::SeqCst);
        let got = self.receiver.recv_timeout(timeout).ok();
        self.planner.waiting.store(false, Ordering::SeqCst);
        got
    }
}

/// The proposal the console shows for `plan`.
pub fn proposal(
    plan_id: u64,
    goal: [f64; 2],
    from: PlanarPose,
    plan: &PlannedPath,
) -> ProposedPlan {
    ProposedPlan {
        plan_id,
        goal,
        start: [from.x, from.y, from.heading],
        poses: plan
            .poses
            .iter()
            .map(|p| [p.pose.x, p.pose.y, p.pose.heading])
            .collect(),
        cost: plan.cost,
        length_m: plan.length_m,
        max_tilt_deg: plan.simulation.max_tilt_rad.to_degrees(),
    }
}

impl operator_console::Planner for OperatorPlanner {
    fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String> {
        let context = self
            .context
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
            .ok_or("the mission cannot plan yet: the DEM and the rover's start fix come first")?;
        let planner = Planner::new(&context.dem, context.config.clone());
        let path = planner
            .plan(
                context.from,
                goal_pose(context.from, goal),
                SearchMode::Hierarchical,
            )
            .map_err(|e| e.to_string())?;
        let shown = proposal(plan_id, goal, context.from, &path);
        let mut proposals = self.proposals.lock().unwrap_or_else(|e| e.into_inner());
        // Only the newest proposal can be approved (the console refuses the others).
        proposals.retain(|id, _| *id > plan_id);
        proposals.insert(plan_id, path);
        Ok(shown)
    }

    fn approve(&self, plan: &ProposedPlan) -> Result<(), String> {
        if !self.drives {
            return Err(
                "this mission runs unattended: run `ground demo --console ADDR --operator` to \
                 drive approved plans"
                    .into(),
            );
        }
        if !self.waiting.load(Ordering::SeqCst) {
            return Err("the mission is not waiting for a leg now (the rover is driving)".into());
        }
        let path = self
            .proposals
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&plan.plan_id)
            .ok_or_else(|| format!("plan {} is no longer held", plan.plan_id))?;
        // A plan made from an older start (planned while the context changed) is not driven.
        let from = self
            .context
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|c| c.from);
        let [x, y, heading] = plan.start;
        match from {
            Some(from) if from.x == x && from.y == y && from.heading == heading => {}
            Some(from) => {
                return Err(format!(
                    "plan {} starts at ({x:.2}, {y:.2}) m but the rover now stands at ({:.2}, \
                     {:.2}) m: plan again",
                    plan.plan_id, from.x, from.y
                ));
            }
            None => return Err("the mission cannot drive yet: no start".into()),
        }
        self.approved
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .send((plan.clone(), path))
            .map_err(|_| "the mission has ended".to_string())
    }
}

/// The console of a running mission: the server, the planner it plans with, and the approved
/// plans for the mission to drive.
pub struct MissionConsole {
    /// The server.
    pub console: operator_console::Console,
    /// The planner behind it.
    pub planner: Arc<OperatorPlanner>,
    /// Approved plans (driven only when `drives`).
    pub approved: ApprovedPlans,
    /// Whether the mission waits for the operator's approval of each leg.
    pub drives: bool,
}

impl MissionConsole {
    /// Serves the console of the daemon behind `handle` on `runtime` at `addr`, and prints its
    /// address (with the token, for a non-loopback address) once to stdout: never to the log.
    pub fn start(
        runtime: &tokio::runtime::Handle,
        addr: std::net::SocketAddr,
        handle: station::daemon::DaemonHandle,
        archive_dir: &std::path::Path,
        drives: bool,
    ) -> Result<Self, operator_console::ConsoleError> {
        // The demo's products directory (made later, with the DEM).
        let products = archive_dir.parent().map(|p| p.join("products"));
        let (planner, approved) = OperatorPlanner::new(drives, products);
        let console = operator_console::Console::start(
            runtime,
            addr,
            operator_console::Source::Live(handle),
            Some(Box::new(planner.clone())),
            Some(archive_dir),
        )?;
        println!("operator's console: {}", console.url());
        Ok(Self {
            console,
            planner,
            approved,
            drives,
        })
    }
}

/// The planner of `ground serve --console --dem FILE`: `ground plan`'s call on that DEM, from
/// the rover's latest fix on the daemon's feed. It previews plans; driving an approved plan is
/// the mission's (`ground demo --operator`), so approvals are refused here.
pub struct FeedPlanner {
    /// The DEM planned on.
    pub dem: Arc<ElevationMap>,
    /// The planner's configuration.
    pub config: PlannerConfig,
    /// The daemon's feed, for the rover's latest fix.
    pub feed: station::daemon::Feed,
}

impl operator_console::Planner for FeedPlanner {
    fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String> {
        let snapshot = self.feed.snapshot();
        let (_, fix) = snapshot
            .fixes
            .back()
            .ok_or("no rover fix yet: the plan starts from the rover's latest pose fix")?;
        let from = PlanarPose {
            x: f64::from(fix.pose.x),
            y: f64::from(fix.pose.y),
            heading: f64::from(fix.pose.heading),
        };
        let planner = Planner::new(&self.dem, self.config.clone());
        let path = planner
            .plan(from, goal_pose(from, goal), SearchMode::Hierarchical)
            .map_err(|e| e.to_string())?;
        Ok(proposal(plan_id, goal, from, &path))
    }

    fn approve(&self, _: &ProposedPlan) -> Result<(), String> {
        Err(
            "`ground serve --console` previews plans only: nothing was uplinked (drive approved \
             plans with `ground demo --console ADDR --operator`)"
                .into(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planning_inputs_written_read_back_as_ground_plan_reads_them() {
        let dir = tempfile::tempdir().unwrap();
        let (planner, _approved) = OperatorPlanner::new(true, Some(dir.path().to_path_buf()));
        let grid = formats::dem_raster::GridGeometry::new(-1.0, -2.0, 0.05, 40, 60).unwrap();
        let dem = ElevationMap::filled(grid, 0.25);
        let mut config = PlannerConfig::default();
        config.tether.paid_out_at_start_m = Some(1.5);
        planner.set_context(PlanContext {
            dem: Arc::new(dem.clone()),
            config: config.clone(),
            from: PlanarPose {
                x: 0.0,
                y: 0.0,
                heading: 0.0,
            },
        });
        let text = std::fs::read_to_string(dir.path().join(OPERATOR_CONFIG_FILE)).unwrap();
        let back: PlannerConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, config);
        let window = formats::geotiff::read_dem(&dir.path().join(OPERATOR_WINDOW_FILE)).unwrap();
        assert_eq!(window.grid(), dem.grid());
        assert_eq!(window.heights(), dem.heights());
    }
}
