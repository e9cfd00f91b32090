//! The traverse (paper section 5, after the DEM): fix the rover's start pose from its LEDs, take
//! the rover out of the DEM, plan each leg to the mission's points of reference with the
//! hierarchical planner (which simulates every path on the DEM), uplink each leg as path chunks,
//! execute it, follow the rover by its pose telemetry, and compare the executed track (the
//! lander's fixes and the simulator's true poses) with the planned path.

use std::path::Path;
use std::time::{Duration, Instant};

use protocol::{
    ActivityKind, ActivityOutcome, CommandStatus, EventCode, MAX_POSES_PER_CHUNK, PathChunk,
    PathState, PoseFix, Telecommand,
};

use super::error::{DemoError, answer_text};

mod operator_legs;
mod records;

pub use records::{LegRecord, PoseRecord, TraverseRecord};

use super::sim_lander::SimLander;
use super::stages::Stages;
use super::track::{crop, deviation, mask_rover, waypoints};
use formats::dem_raster::ElevationMap;
use planning::render::{cost_map_image, path_image, save_png};
use planning::{PlanError, PlanarPose, PlannedPath, Planner, PlannerConfig, SearchMode};
use station::daemon::{RunningDaemon, StationNotice};
use station::mission::MissionFile;

/// Longest wall time of one leg's execution, or of the start fix, before the demo gives up.
const LEG_TIMEOUT: Duration = Duration::from_secs(600);
/// Start fixes tried before the traverse gives up.
const FIX_ATTEMPTS: usize = 3;
/// Uploads of a path tried before the leg gives up.
const UPLOAD_ATTEMPTS: usize = 3;
/// A planned pose is dropped from the uplinked path when the path stays this close, metres.
const WAYPOINT_TOLERANCE_M: f64 = 0.01;
/// Radius around the rover whose DEM cells are its body, not terrain, metres (its half diagonal
/// is 0.21 m; a margin for the fix and the splatted edges).
const ROVER_BODY_M: f64 = 0.3;
/// Radius within which unseen cells are the ground the rover's body hid from the head, metres.
const ROVER_SHADOW_M: f64 = 0.6;
/// Outer radius of the ring the ground plane under the rover is fitted to, metres.
const ROVER_RING_M: f64 = 0.5;
/// Margin of the planning window around the start and the goals, metres.
const PLAN_MARGIN_M: f64 = 1.5;
/// Farthest from a POR the leg's goal may move when the rover cannot stand on the POR itself,
/// metres (under the rover's half length: it still stands over the POR).
const GOAL_SEARCH_M: f64 = 0.15;
/// Rings of eight candidate goals searched out to [`GOAL_SEARCH_M`].
const GOAL_RINGS: u8 = 3;
/// Wall time to wait after a leg ends for its last telemetry, seconds.
const TAIL_WAIT: Duration = Duration::from_millis(500);

fn stage_error(stage: &'static str, why: impl std::fmt::Display) -> DemoError {
    DemoError::Stage {
        stage,
        why: why.to_string(),
    }
}

/// Runs the traverse on `dem` (the full DEM; the rover is masked out of a copy), writing the
/// path files and PNGs into `products`.
pub fn run(
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    mission: &MissionFile,
    dem: &ElevationMap,
    products: &Path,
    stages: &mut Stages,
    console: Option<&crate::operator::MissionConsole>,
) -> Result<TraverseRecord, DemoError> {
    let now = || lander.view().now_s;
    uplink_limits(daemon, lander, mission, stages)?;
    let expected = mission.rover_start();
    stages.begin("localise-rover", 0, now());
    let fix = start_fix(daemon, expected)?;
    let truth0 = lander
        .true_track()
        .last()
        .map(|s| s.pose)
        .unwrap_or_default();
    let start = PlanarPose {
        x: f64::from(fix.pose.x),
        y: f64::from(fix.pose.y),
        heading: f64::from(fix.pose.heading),
    };
    stages.end(
        "localise-rover",
        now(),
        format!(
            "LED fix ({:.3}, {:.3}) m, {:.1}°, {} LEDs used; {:.1} mm from the true pose",
            start.x,
            start.y,
            start.heading.to_degrees(),
            fix.leds_used.count_ones(),
            1000.0 * (start.x - truth0.x).hypot(start.y - truth0.y)
        ),
    );

    stages.begin("plan", mission.pors.len() as u64, now());
    let mut xs = vec![start.x, 0.0];
    let mut ys = vec![start.y, 0.0];
    for p in &mission.pors {
        xs.push(p.x_m);
        ys.push(p.y_m);
    }
    let lo = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min) - PLAN_MARGIN_M;
    let hi = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max) + PLAN_MARGIN_M;
    let mut window = crop(dem, (lo(&xs), hi(&xs)), (lo(&ys), hi(&ys)))
        .ok_or_else(|| stage_error("plan", "the PORs are outside the DEM"))?;
    let rover_mask = mask_rover(
        &mut window,
        (start.x, start.y),
        ROVER_BODY_M,
        ROVER_SHADOW_M,
        ROVER_RING_M,
    );
    let config = PlannerConfig::default();
    let anchor = config.tether.anchor_m;
    let paid_out = (start.x - anchor[0]).hypot(start.y - anchor[1]);
    if let Some(c) = console {
        c.planner
            .set_context(operator_legs::context(&window, &config, start, paid_out));
        if c.drives {
            let (legs, stopped) = operator_legs::drive(
                daemon,
                lander,
                mission,
                c,
                (&window, &config),
                (start, paid_out),
                stages,
            )?;
            return Ok(TraverseRecord {
                start_fix: PoseRecord::of_fix(&fix),
                start_truth: PoseRecord::new(truth0.x, truth0.y, truth0.heading),
                rover_mask,
                legs,
                stopped,
            });
        }
    }
    let (mut legs, plans, mut stopped) = plan_legs(
        &window,
        &config,
        (start, paid_out),
        mission,
        products,
        console,
    )?;
    let summary = legs
        .iter()
        .map(|l| format!("{:.2} m cost {:.1}", l.length_m, l.cost))
        .collect::<Vec<_>>()
        .join("; ");
    stages.end(
        "plan",
        now(),
        format!(
            "{} of {} legs planned and simulated: {summary}",
            legs.len(),
            mission.pors.len()
        ),
    );

    for (leg, plan) in legs.iter_mut().zip(&plans) {
        execute_leg(daemon, lander, leg, plan, stages)?;
        if leg.outcome != "Completed" {
            stopped = Some(format!("leg {} ended {}", leg.path_id, leg.outcome));
            break;
        }
    }
    Ok(TraverseRecord {
        start_fix: PoseRecord::of_fix(&fix),
        start_truth: PoseRecord::new(truth0.x, truth0.y, truth0.heading),
        rover_mask,
        legs,
        stopped,
    })
}

/// The legs planned, their plans, and why planning stopped early, if it did.
type PlannedLegs = (Vec<LegRecord>, Vec<PlannedPath>, Option<String>);

/// Plans each leg through the mission's points of reference on `window`, from `start` (the pose
/// and the tether paid out there), writing each leg's path file and pictures into `products`.
/// The legs and their plans, and why planning stopped early, if it did.
fn plan_legs(
    window: &ElevationMap,
    config: &PlannerConfig,
    start: (PlanarPose, f64),
    mission: &MissionFile,
    products: &Path,
    console: Option<&crate::operator::MissionConsole>,
) -> Result<PlannedLegs, DemoError> {
    let (mut from, mut paid_out) = start;
    let mut legs = Vec::new();
    let mut plans = Vec::new();
    let mut stopped = None;
    for (k, por) in mission.pors.iter().enumerate() {
        let goal = PlanarPose {
            x: por.x_m,
            y: por.y_m,
            heading: (por.y_m - from.y).atan2(por.x_m - from.x),
        };
        let mut leg_config = config.clone();
        leg_config.tether.paid_out_at_start_m = Some(paid_out);
        let t0 = Instant::now();
        let planner = Planner::new(window, leg_config);
        if let Some(c) = console {
            c.console.set_cost_map(planner.cost_map());
        }
        let result = plan_to_por(&planner, from, goal);
        let plan_wall_s = t0.elapsed().as_secs_f64();
        let stem = format!("path_leg{}", k + 1);
        save_png(
            &cost_map_image(planner.cost_map()),
            &products.join(format!("{stem}_cost.png")),
        )
        .map_err(|e| stage_error("plan", e))?;
        save_png(
            &path_image(window, result.as_ref().ok()),
            &products.join(format!("{stem}_hillshade.png")),
        )
        .map_err(|e| stage_error("plan", e))?;
        let plan = match result {
            Ok(p) => p,
            Err(e) => {
                stopped = Some(format!("leg {} to ({}, {}): {e}", k + 1, por.x_m, por.y_m));
                break;
            }
        };
        plan.to_path_file(from, goal, "dem.tif")
            .write(&products.join(format!("{stem}.json")))
            .map_err(|e| stage_error("plan", e))?;
        let last = plan.poses.last().map(|p| p.pose).unwrap_or(goal);
        legs.push(LegRecord::planned(k, por, from, last, &plan, plan_wall_s));
        paid_out += plan.length_m;
        from = last;
        plans.push(plan);
    }
    Ok((legs, plans, stopped))
}

/// Uplinks the mission's safety limits (over the lander's defaults) and checks they are accepted.
fn uplink_limits(
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    mission: &MissionFile,
    stages: &mut Stages,
) -> Result<(), DemoError> {
    let now = || lander.view().now_s;
    stages.begin("uplink-limits", 0, now());
    let limits = mission.limits.over(lander::config::DEFAULT_LIMITS);
    let answer = daemon.command(Telecommand::SetLimits(limits))?;
    if answer != Some(CommandStatus::Accepted) {
        return Err(stage_error(
            "uplink-limits",
            format!(
                "the lander answered {} to SetLimits ({limits})",
                answer_text(answer)
            ),
        ));
    }
    stages.end(
        "uplink-limits",
        now(),
        format!(
            "deviation {} m, heading {:.1}°, tether {} m / {} N, {} lost fixes, step {} m: accepted",
            limits.max_deviation_m,
            limits.max_heading_error_rad.to_degrees(),
            limits.max_tether_payout_m,
            limits.max_tether_tension_n,
            limits.max_lost_fixes,
            limits.max_drive_step_m
        ),
    );
    Ok(())
}

/// Plans from `from` to a POR. A POR marks a place of interest, not a cell: when the rover cannot
/// stand exactly there (a step or an unseen cell under its footprint), the nearest place around
/// it that it can reach will do, within `GOAL_SEARCH_M`.
fn plan_to_por(
    planner: &Planner<'_>,
    from: PlanarPose,
    goal: PlanarPose,
) -> Result<PlannedPath, PlanError> {
    let mut result = planner.plan(from, goal, SearchMode::Hierarchical);
    'around: for ring in 1..=GOAL_RINGS {
        if !matches!(
            result,
            Err(PlanError::Impassable { which: "goal", .. }
                | PlanError::Unseen { which: "goal", .. })
        ) {
            break;
        }
        let r = GOAL_SEARCH_M * f64::from(ring) / f64::from(GOAL_RINGS);
        for k in 0..8 {
            let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
            let nearby = PlanarPose {
                x: goal.x + r * a.cos(),
                y: goal.y + r * a.sin(),
                ..goal
            };
            let attempt = planner.plan(from, nearby, SearchMode::Hierarchical);
            if attempt.is_ok() {
                result = attempt;
                break 'around;
            }
        }
    }
    result
}

/// Uplinks one leg's waypoints, has the lander drive it, and fills in `leg` with the outcome and
/// the deviation of the fixes and of the true track from the plan.
fn execute_leg(
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    leg: &mut LegRecord,
    plan: &PlannedPath,
    stages: &mut Stages,
) -> Result<(), DemoError> {
    let now = || lander.view().now_s;
    let poses: Vec<PlanarPose> = plan.poses.iter().map(|p| p.pose).collect();
    let planned_xy: Vec<(f64, f64)> = poses.iter().map(|p| (p.x, p.y)).collect();
    let wp = waypoints(&poses, WAYPOINT_TOLERANCE_M);
    leg.waypoints = wp.len();
    stages.begin("uplink-path", 0, now());
    leg.chunks = upload_path(daemon, leg.path_id, &wp)?;
    daemon.announce_plan(station::daemon::PlanUplinked {
        path_id: leg.path_id,
        poses: poses.iter().map(|p| [p.x, p.y, p.heading]).collect(),
        cost: plan.cost,
        length_m: plan.length_m,
    });
    stages.end(
        "uplink-path",
        now(),
        format!(
            "leg {}: {} waypoints of {} planned poses in {} chunk(s), accepted",
            leg.path_id, leg.waypoints, leg.planned_poses, leg.chunks
        ),
    );
    let bar = stages.begin("execute", wp.len() as u64, now());
    let t_start = now();
    let run = execute(daemon, leg.path_id, &bar)?;
    std::thread::sleep(TAIL_WAIT);
    let t_end = now();
    let mut fixes = run.fixes;
    fixes.extend(daemon.drain_notices().into_iter().filter_map(|n| match n {
        StationNotice::PoseFix(_, f) => Some(f),
        _ => None,
    }));
    let truth: Vec<_> = lander
        .true_track()
        .into_iter()
        .filter(|s| s.time_s >= t_start - 1.0 && s.time_s <= t_end)
        .collect();
    let goal = (leg.goal.x_m, leg.goal.y_m);
    let fix_xy: Vec<(f64, f64)> = fixes
        .iter()
        .map(|f| (f64::from(f.pose.x), f64::from(f.pose.y)))
        .collect();
    let truth_xy: Vec<(f64, f64)> = truth.iter().map(|s| (s.pose.x, s.pose.y)).collect();
    let dist = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
    leg.outcome = run.outcome;
    leg.fixes = fixes.len();
    leg.deviation_fixes = deviation(&fix_xy, &planned_xy);
    leg.deviation_truth = deviation(&truth_xy, &planned_xy);
    leg.final_error_fix_m = fix_xy.last().map(|p| dist(*p, goal));
    leg.final_error_truth_m = truth_xy.last().map(|p| dist(*p, goal));
    leg.final_heading_error_truth_deg = truth.last().map(|s| {
        planning::lattice::wrap_angle(s.pose.heading - leg.goal.heading_deg.to_radians())
            .to_degrees()
    });
    leg.fix_vs_truth_m = fix_xy
        .last()
        .zip(truth_xy.last())
        .map(|(a, b)| dist(*a, *b));
    stages.end(
        "execute",
        t_end,
        format!(
            "leg {}: {}, {} fixes, deviation max {:.1} cm (truth {:.1} cm), final error {:.1} cm (truth {:.1} cm)",
            leg.path_id,
            leg.outcome,
            leg.fixes,
            100.0 * leg.deviation_fixes.map_or(f64::NAN, |d| d.max_m),
            100.0 * leg.deviation_truth.map_or(f64::NAN, |d| d.max_m),
            100.0 * leg.final_error_fix_m.unwrap_or(f64::NAN),
            100.0 * leg.final_error_truth_m.unwrap_or(f64::NAN),
        ),
    );
    Ok(())
}

/// Asks the lander for the rover's pose near `expected` until a fix comes down.
fn start_fix(
    daemon: &mut RunningDaemon,
    expected: protocol::PlanarPose,
) -> Result<PoseFix, DemoError> {
    // The lander takes an identical activity command soon after the last as a copy and does
    // not run it again, so each retry nudges the heading prior (by a tenth of a degree: the
    // fit's heading prior only resolves the LED layout's symmetry).
    let mut last_report: Option<u32> = None;
    for attempt in 0..FIX_ATTEMPTS {
        daemon.drain_notices();
        let predicted = protocol::PlanarPose {
            heading: expected.heading + 0.002 * attempt as f32,
            ..expected
        };
        let answer = daemon.command(Telecommand::LocaliseRover { predicted })?;
        if answer != Some(CommandStatus::Accepted) {
            return Err(stage_error(
                "localise-rover",
                format!(
                    "the lander answered {} to LocaliseRover",
                    answer_text(answer)
                ),
            ));
        }
        let deadline = Instant::now() + LEG_TIMEOUT;
        let mut over = false;
        while !over && Instant::now() < deadline {
            for n in daemon.drain_notices() {
                match n {
                    StationNotice::PoseFix(_, fix) => return Ok(fix),
                    // A new localisation report without a fix (none found, or its telemetry
                    // lost): try again.
                    StationNotice::Housekeeping(_, hk) => {
                        if let Some(a) = hk.last_activity
                            && a.kind == ActivityKind::Localise
                            && last_report.is_none_or(|s| a.sequence > s)
                        {
                            last_report = Some(a.sequence);
                            over = true;
                        }
                    }
                    _ => {}
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    Err(stage_error(
        "localise-rover",
        format!(
            "no LED fix of the rover near ({:.2}, {:.2}) m, heading {:.1}°, after {FIX_ATTEMPTS} attempts",
            expected.x,
            expected.y,
            expected.heading.to_degrees()
        ),
    ))
}

/// Uplinks `poses` as path `path_id` in chunks; returns the number of chunks.
fn upload_path(
    daemon: &mut RunningDaemon,
    path_id: u16,
    poses: &[PlanarPose],
) -> Result<usize, DemoError> {
    let chunks: Vec<&[PlanarPose]> = poses.chunks(MAX_POSES_PER_CHUNK).collect();
    let total = chunks.len() as u16;
    let mut why = String::new();
    'attempt: for _ in 0..UPLOAD_ATTEMPTS {
        for (i, chunk) in chunks.iter().enumerate() {
            let mut wire = heapless::Vec::new();
            for p in *chunk {
                // `chunks(MAX_POSES_PER_CHUNK)` keeps within the capacity.
                let _ = wire.push(protocol::PlanarPose {
                    x: p.x as f32,
                    y: p.y as f32,
                    heading: p.heading as f32,
                });
            }
            let answer = daemon.command(Telecommand::UploadPathChunk(PathChunk {
                path_id,
                chunk_index: i as u16,
                total_chunks: total,
                poses: wire,
            }))?;
            if answer != Some(CommandStatus::Accepted) {
                // Chunk 0 starts the upload afresh: begin again.
                why = format!(
                    "chunk {i} of path {path_id} answered {}",
                    answer_text(answer)
                );
                continue 'attempt;
            }
        }
        return Ok(chunks.len());
    }
    Err(stage_error("uplink-path", why))
}

/// What one execution brought down.
struct Execution {
    outcome: String,
    fixes: Vec<PoseFix>,
}

/// Starts path `path_id` and follows it by its telemetry until it ends.
fn execute(
    daemon: &mut RunningDaemon,
    path_id: u16,
    bar: &indicatif::ProgressBar,
) -> Result<Execution, DemoError> {
    daemon.drain_notices();
    let answer = daemon.command(Telecommand::ExecutePath { path_id })?;
    if answer != Some(CommandStatus::Accepted) {
        return Err(stage_error(
            "execute",
            format!(
                "the lander answered {} to ExecutePath {path_id}",
                answer_text(answer)
            ),
        ));
    }
    let deadline = Instant::now() + LEG_TIMEOUT;
    let mut fixes = Vec::new();
    let mut outcome = None;
    while outcome.is_none() {
        if Instant::now() > deadline {
            return Err(stage_error(
                "execute",
                format!(
                    "path {path_id} not finished after {} s",
                    LEG_TIMEOUT.as_secs()
                ),
            ));
        }
        for n in daemon.drain_notices() {
            match n {
                StationNotice::PoseFix(_, fix) => {
                    bar.set_message(format!("rover at ({:.2}, {:.2}) m", fix.pose.x, fix.pose.y));
                    fixes.push(fix);
                }
                StationNotice::PathProgress(_, p) if p.path_id == path_id => {
                    bar.set_position(u64::from(p.pose_index));
                    match p.state {
                        PathState::Running => {}
                        PathState::Completed => outcome = Some("Completed".to_string()),
                        PathState::Stopped(r) => outcome = Some(format!("Stopped: {r}")),
                    }
                }
                StationNotice::Event(_, e) if e.code == EventCode::PathCompleted => {
                    outcome.get_or_insert_with(|| "Completed".to_string());
                }
                StationNotice::Event(_, e) if e.code == EventCode::PathStopped => {
                    outcome.get_or_insert_with(|| "Stopped (event)".to_string());
                }
                // A `Completed` acknowledgement of ExecutePath says only that the path ended,
                // not how (a stopped path is acknowledged so too): the outcome comes from the
                // progress report, the event or housekeeping below.
                // The one progress report, event and acknowledgement that say so can all be
                // lost; every housekeeping sample repeats the last finished activity.
                StationNotice::Housekeeping(_, hk) => {
                    if let Some(a) = hk.last_activity
                        && a.kind == ActivityKind::Path
                        && a.id == path_id
                    {
                        outcome.get_or_insert_with(|| match a.outcome {
                            ActivityOutcome::Completed => "Completed".to_string(),
                            ActivityOutcome::Stopped(r) => format!("Stopped: {r}"),
                            other => format!("Ended: {other}"),
                        });
                    }
                }
                _ => {}
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(Execution {
        outcome: outcome.unwrap_or_default(),
        fixes,
    })
}
