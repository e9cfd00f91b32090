//! The reliable end-of-activity report and duplicate activity commands (issue 4, at-most-once
//! execution): a copy of an activity command that the ground sends again because its
//! acknowledgement was lost is accepted again but not executed again; every accepted copy gets
//! a `Completed` acknowledgement when the activity ends; housekeeping repeats how it ended.

mod common;

use common::*;
use hal::Instant;
use lander::Lander;
use protocol::{
    ActivityKind, ActivityOutcome, ActivityReport, CameraSelection, CaptureAt, CommandStatus,
    EventCode, Mode, PanTilt, StopReason, SurveyPlan, SurveyPosition, Telecommand, Telemetry,
};

fn setup() -> (Shared, Hw, Ground) {
    rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20)
}

fn lander_config() -> lander::LanderConfig {
    let mut c = config();
    c.housekeeping_period = hal::Duration::from_secs(1);
    c
}

fn survey(plan_id: u16, positions: u8) -> Telecommand {
    let mut p = heapless::Vec::new();
    for i in 0..positions {
        p.push(SurveyPosition {
            ring: 0,
            segment: i,
            pan_tilt: PanTilt {
                pan: 0.4 * f32::from(i),
                tilt: 0.3,
            },
        })
        .unwrap();
    }
    Telecommand::SurveyPlan(SurveyPlan {
        plan_id,
        positions: p,
    })
}

fn capture(tilt: f32) -> Telecommand {
    Telecommand::CaptureAt(CaptureAt {
        pan_tilt: PanTilt { pan: 0.1, tilt },
        cameras: CameraSelection::Left,
    })
}

fn statuses_of(ground: &Ground, counter: u32) -> Vec<CommandStatus> {
    ground
        .acks()
        .iter()
        .filter(|a| a.counter == counter)
        .map(|a| a.status)
        .collect()
}

fn last_report(ground: &Ground) -> Option<ActivityReport> {
    ground.telemetry.iter().rev().find_map(|t| match t {
        Telemetry::Housekeeping(h) => Some(h.last_activity),
        _ => None,
    })?
}

fn count_events(ground: &Ground, code: EventCode) -> usize {
    ground.events().iter().filter(|e| e.code == code).count()
}

/// Polls for `seconds` of simulated time in 10 ms steps.
/// Sends a capture at `tilt` and polls until the lander is idle again with its acceptance and
/// completion acknowledged.
fn capture_to_its_end(
    lander: &mut Lander<'_>,
    hw: &mut Hw,
    world: &Shared,
    ground: &mut Ground,
    tilt: f32,
) {
    let now = world.borrow().now;
    ground.send(&mut hw.link, &capture(tilt), now);
    run(lander, hw, world, ground, 10, 100_000, |l, g| {
        l.mode() == Mode::Idle && g.acks().len() >= 2
    });
}

fn run_for(lander: &mut Lander<'_>, hw: &mut Hw, world: &Shared, ground: &mut Ground, s: u64) {
    run(lander, hw, world, ground, 10, (s * 100) as usize, |_, _| {
        false
    });
}

#[test]
fn resent_survey_while_running_is_accepted_again_and_runs_once() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        lander_config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let now = Instant::from_micros(0);
    ground.send(&mut hw.link, &survey(3, 3), now);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 1, |_, _| {
        false
    });
    assert_eq!(lander.mode(), Mode::Surveying);
    // The ground did not hear the acknowledgement and sends the same plan again (counter 2).
    ground.send(&mut hw.link, &survey(3, 3), now);
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        100_000,
        |l, _| l.mode() == Mode::Idle,
    );
    run_for(&mut lander, &mut hw, &world, &mut ground, 2);
    assert_eq!(
        statuses_of(&ground, 1),
        [CommandStatus::Accepted, CommandStatus::Completed]
    );
    assert_eq!(
        statuses_of(&ground, 2),
        [CommandStatus::Accepted, CommandStatus::Completed]
    );
    assert_eq!(count_events(&ground, EventCode::SurveyStarted), 1);
    assert_eq!(count_events(&ground, EventCode::SurveyCompleted), 1);
    assert_eq!(world.borrow().frames.len(), 6, "3 pairs captured, once");
    assert_eq!(
        last_report(&ground),
        Some(ActivityReport {
            kind: ActivityKind::Survey,
            id: 3,
            counter: 2,
            outcome: ActivityOutcome::Completed,
            sequence: 1,
        })
    );
}

#[test]
fn resent_capture_after_it_ended_is_acknowledged_completed_without_capturing() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        lander_config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    capture_to_its_end(&mut lander, &mut hw, &world, &mut ground, 0.3);
    assert_eq!(world.borrow().frames.len(), 1);
    // The copy arrives after the capture ended: accepted, completed at once, not captured.
    // (The ground's image acknowledgements took counters in between.)
    let now = world.borrow().now;
    let copy = ground.creator.next_counter().unwrap();
    ground.send(&mut hw.link, &capture(0.3), now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 3);
    assert_eq!(
        statuses_of(&ground, copy),
        [CommandStatus::Accepted, CommandStatus::Completed]
    );
    assert_eq!(world.borrow().frames.len(), 1, "executed at most once");
    let report = last_report(&ground).unwrap();
    assert_eq!((report.kind, report.counter), (ActivityKind::Capture, copy));
    assert_eq!(report.sequence, 1, "the same activity, not a new one");

    // A different capture is a new command and runs.
    let now = world.borrow().now;
    ground.send(&mut hw.link, &capture(0.4), now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 20);
    assert_eq!(world.borrow().frames.len(), 2);
    assert_eq!(last_report(&ground).unwrap().sequence, 2);

    // The same command well after the window is a deliberate repeat and runs again.
    let window_s = lander.config().duplicate_window.micros / 1_000_000;
    run_for(&mut lander, &mut hw, &world, &mut ground, window_s + 1);
    let now = world.borrow().now;
    ground.send(&mut hw.link, &capture(0.4), now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 20);
    assert_eq!(world.borrow().frames.len(), 3);
    assert_eq!(last_report(&ground).unwrap().sequence, 3);
}

#[test]
fn aborted_survey_is_reported_stopped_in_every_housekeeping_sample() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        lander_config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let now = Instant::from_micros(0);
    ground.send(&mut hw.link, &survey(8, 5), now);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 1, |_, _| {
        false
    });
    ground.send(&mut hw.link, &Telecommand::Abort, now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 5);
    assert_eq!(lander.mode(), Mode::Idle);
    // Its end is not "completed": the ack carries the outcome (issue 16 item 10).
    assert_eq!(
        statuses_of(&ground, 1),
        [
            CommandStatus::Accepted,
            CommandStatus::Ended(ActivityOutcome::Stopped(StopReason::Aborted))
        ]
    );
    let samples: Vec<_> = ground
        .telemetry
        .iter()
        .filter_map(|t| match t {
            Telemetry::Housekeeping(h) => Some(h.last_activity),
            _ => None,
        })
        .collect();
    let after: Vec<_> = samples.iter().skip_while(|r| r.is_none()).collect();
    assert!(after.len() >= 3, "{samples:?}");
    for r in after {
        assert_eq!(
            *r,
            Some(ActivityReport {
                kind: ActivityKind::Survey,
                id: 8,
                counter: 1,
                outcome: ActivityOutcome::Stopped(StopReason::Aborted),
                sequence: 1,
            })
        );
    }
}

#[test]
fn same_capture_after_new_limits_is_a_new_command_and_runs_again() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        lander_config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    capture_to_its_end(&mut lander, &mut hw, &world, &mut ground, 0.3);
    assert_eq!(world.borrow().frames.len(), 1);
    // New limits change what the lander would do: the ended capture's copy window closes.
    let now = world.borrow().now;
    let limits = lander::config::DEFAULT_LIMITS;
    let set = ground.creator.next_counter().unwrap();
    ground.send(&mut hw.link, &Telecommand::SetLimits(limits), now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 2);
    assert_eq!(statuses_of(&ground, set), [CommandStatus::Accepted]);
    let now = world.borrow().now;
    ground.send(&mut hw.link, &capture(0.3), now);
    run_for(&mut lander, &mut hw, &world, &mut ground, 20);
    assert_eq!(
        world.borrow().frames.len(),
        2,
        "the same capture after new limits runs again"
    );
    assert_eq!(last_report(&ground).unwrap().sequence, 2);
}
