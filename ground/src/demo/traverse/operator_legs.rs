//! The traverse in `--operator` mode (issue 17, item 3): instead of planning the mission's points
//! of reference itself, the demo waits for the operator to click a goal on the console and
//! approve the plan, then uplinks and drives it, once per point of reference of the mission.

use std::sync::Arc;
use std::time::Duration;

use formats::dem_raster::ElevationMap;
use planning::{PlanarPose, PlannerConfig};
use station::daemon::RunningDaemon;
use station::mission::{MissionFile, PorSpec};

use super::super::error::DemoError;
use super::super::sim_lander::SimLander;
use super::super::stages::Stages;
use super::{LegRecord, execute_leg};
use crate::operator::{MissionConsole, PlanContext};

/// Longest wait for the operator's approval of one leg.
const APPROVAL_WAIT: Duration = Duration::from_secs(1800);

/// What the operator's plans start from: the planning window and the tether paid out.
pub(super) fn context(
    window: &ElevationMap,
    config: &PlannerConfig,
    from: PlanarPose,
    paid_out: f64,
) -> PlanContext {
    let mut config = config.clone();
    config.tether.paid_out_at_start_m = Some(paid_out);
    PlanContext {
        dem: Arc::new(window.clone()),
        config,
        from,
    }
}

/// Drives one operator-approved leg per point of reference of the mission; returns the legs and
/// why the traverse stopped early, if it did.
pub(super) fn drive(
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    mission: &MissionFile,
    console: &MissionConsole,
    (window, config): (&ElevationMap, &PlannerConfig),
    (start, mut paid_out): (PlanarPose, f64),
    stages: &mut Stages,
) -> Result<(Vec<LegRecord>, Option<String>), DemoError> {
    let mut legs = Vec::new();
    let mut from = start;
    for k in 0..mission.pors.len() {
        tracing::info!(
            leg = k + 1,
            "waiting for the operator to approve a plan on the console"
        );
        let ctx = context(window, config, from, paid_out);
        let Some((proposal, plan)) = console.approved.next(ctx, APPROVAL_WAIT) else {
            return Ok((
                legs,
                Some(format!("no plan approved for leg {} in time", k + 1)),
            ));
        };
        let por = PorSpec {
            x_m: proposal.goal[0],
            y_m: proposal.goal[1],
        };
        let last = plan.poses.last().map_or(from, |p| p.pose);
        let mut leg = LegRecord::planned(k, &por, from, last, &plan, 0.0);
        execute_leg(daemon, lander, &mut leg, &plan, stages)?;
        paid_out += plan.length_m;
        from = last;
        let outcome = leg.outcome.clone();
        legs.push(leg);
        if outcome != "Completed" {
            return Ok((legs, Some(format!("leg {} ended {outcome}", k + 1))));
        }
    }
    // After the last leg the console still previews plans from where the rover stopped.
    console
        .planner
        .set_context(context(window, config, from, paid_out));
    Ok((legs, None))
}
