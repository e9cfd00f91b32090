//! What survives a reset (issue 16, item 1): a reset is a new `Lander` booted over the same
//! devices, so the same non-volatile memory and mass memory; a recorded session replayed into
//! it must change nothing, and a power loss in the middle of a non-volatile write must leave the
//! previous high-water mark.

mod common;

use common::*;
use hal::{Instant, RecordStore};
use lander::Lander;
use lander::persistence::{COUNTER_RECORD, COUNTER_WINDOW};
use protocol::{
    AuthKey, CommandStatus, Mode, PathChunk, PlanarPose, SafetyLimits, Telecommand,
    TelecommandCreator,
};

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, now: Instant) -> Lander<'s> {
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

fn poll(lander: &mut Lander<'_>, hw: &mut Hw, world: &Shared, ground: &mut Ground, polls: usize) {
    run(lander, hw, world, ground, 50, polls, |_, _| false);
}

fn now(world: &Shared) -> Instant {
    world.borrow().now
}

/// A session that changes every kind of state a replay could change: calibration, limits, the
/// housekeeping period, a two-chunk path, its execution and an abort, a capture into mass memory.
fn session() -> Vec<Telecommand> {
    let pose = |x: f32| PlanarPose {
        x,
        y: 0.0,
        heading: 0.0,
    };
    let chunk = |index: u16, xs: &[f32]| {
        Telecommand::UploadPathChunk(PathChunk {
            path_id: 9,
            chunk_index: index,
            total_chunks: 2,
            poses: xs.iter().map(|&x| pose(x)).collect(),
        })
    };
    vec![
        Telecommand::SetCalibration(calibration_of(&true_head(), TINY_FORMAT)),
        Telecommand::SetLimits(SafetyLimits {
            max_deviation_m: 0.5,
            ..lander::config::DEFAULT_LIMITS
        }),
        Telecommand::SetHousekeepingPeriod { period_ms: 500 },
        chunk(0, &[5.0, 5.2]),
        chunk(1, &[5.4, 5.6]),
        Telecommand::ExecutePath { path_id: 9 },
        Telecommand::Abort,
        Telecommand::CaptureAt(protocol::CaptureAt {
            pan_tilt: protocol::PanTilt {
                pan: 0.0,
                tilt: 0.5,
            },
            cameras: protocol::CameraSelection::Left,
        }),
        Telecommand::Ping { token: 5 },
    ]
}

#[test]
fn recorded_session_replayed_after_a_reset_is_refused_and_changes_nothing() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut recorded = Vec::new();
    {
        let mut lander = boot(&mut scratch, &mut hw, now(&world));
        for tc in session() {
            let frame = ground.frame(&tc, now(&world));
            hw.link.up.extend(&frame);
            recorded.push(frame);
            poll(&mut lander, &mut hw, &world, &mut ground, 40);
        }
        let accepted = ground
            .acks()
            .iter()
            .filter(|a| a.status == CommandStatus::Accepted)
            .count();
        // The session, and the ground's acknowledgement of the captured image (counter 10).
        assert_eq!(accepted, session().len() + 1, "{:?}", ground.acks());
        assert_eq!(lander.mode(), Mode::Idle);
    }
    let objects_before = hw.memory.objects.len();
    let rover_before = world.borrow().rover;
    let drive_commands_before = world.borrow().drive_commands;
    let frames_before = world.borrow().frames.len();

    // Reset: a new lander over the same devices; the whole recording comes in again.
    ground.telemetry.clear();
    let mut lander = boot(&mut scratch, &mut hw, now(&world));
    for frame in &recorded {
        hw.link.up.extend(frame);
    }
    poll(&mut lander, &mut hw, &world, &mut ground, 40);
    let acks = ground.acks();
    assert!(
        acks.iter().all(|a| a.status != CommandStatus::Accepted),
        "{acks:?}"
    );
    assert_eq!(lander.command_counts(), (0, recorded.len() as u32));
    assert_eq!(lander.mode(), Mode::Idle);
    assert!(lander.head().is_none(), "calibration applied again");
    assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    assert_eq!(
        lander.config().housekeeping_period,
        lander::config::DEFAULT_HOUSEKEEPING_PERIOD
    );
    assert_eq!(hw.memory.objects.len(), objects_before, "captured again");
    let rover_after = world.borrow().rover;
    assert_eq!(
        (rover_after.x, rover_after.y, rover_after.heading),
        (rover_before.x, rover_before.y, rover_before.heading),
        "the rover moved"
    );
    assert_eq!(world.borrow().drive_commands, drive_commands_before);
    assert_eq!(world.borrow().frames.len(), frames_before, "captured again");

    // The ground resumes above the floor the lander reports, and is heard.
    let floor = ground
        .telemetry
        .iter()
        .rev()
        .find_map(|t| match t {
            protocol::Telemetry::Housekeeping(h) => Some(h.last_command_counter),
            _ => None,
        })
        .expect("housekeeping");
    // The session used counters 1..=10; one window was reserved.
    assert_eq!(floor, 1 + COUNTER_WINDOW);
    ground.creator = TelecommandCreator::new(AuthKey::test_key(), floor + 1);
    ground.send(&mut hw.link, &Telecommand::Ping { token: 6 }, now(&world));
    poll(&mut lander, &mut hw, &world, &mut ground, 2);
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Accepted
    );
}

#[test]
fn one_non_volatile_write_per_window_of_commands() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = boot(&mut scratch, &mut hw, now(&world));
    let commands = 3 * COUNTER_WINDOW;
    for token in 0..commands {
        ground.send(&mut hw.link, &Telecommand::Ping { token }, now(&world));
        poll(&mut lander, &mut hw, &world, &mut ground, 1);
    }
    assert_eq!(lander.command_counts(), (commands, 0));
    // Counters 1..=192 in windows of 64: ceilings 65, 130, 195; and one write of the telemetry
    // counter's ceiling (1024 + 16: the ~200 packets sent fit it). Measured: 4 writes.
    assert_eq!(hw.nv.writes(), 4);
}

#[test]
fn torn_ceiling_write_refuses_the_command_and_keeps_the_previous_floor() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut recorded = Vec::new();
    {
        let mut lander = boot(&mut scratch, &mut hw, now(&world));
        // Counters 1..=65 fit the first window (ceiling 65); counter 66 needs a new ceiling.
        for token in 0..=COUNTER_WINDOW {
            let frame = ground.frame(&Telecommand::Ping { token }, now(&world));
            hw.link.up.extend(&frame);
            recorded.push(frame);
            poll(&mut lander, &mut hw, &world, &mut ground, 1);
        }
        assert_eq!(lander.command_counts(), (COUNTER_WINDOW + 1, 0));
        // Power fails 10 bytes into the write of the next ceiling (130).
        hw.nv.tear_next_write(10);
        let limits = Telecommand::SetLimits(SafetyLimits {
            max_deviation_m: 0.5,
            ..lander::config::DEFAULT_LIMITS
        });
        ground.send(&mut hw.link, &limits, now(&world));
        poll(&mut lander, &mut hw, &world, &mut ground, 1);
        assert_eq!(
            ground.acks().last().unwrap().status,
            CommandStatus::Rejected(protocol::RejectReason::HardwareFault)
        );
        assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    }
    let mut buf = [0u8; 4];
    let n = RecordStore::new(&mut hw.nv)
        .load(COUNTER_RECORD, &mut buf)
        .unwrap();
    assert_eq!((n, u32::from_le_bytes(buf)), (Some(4), 1 + COUNTER_WINDOW));

    ground.telemetry.clear();
    let mut lander = boot(&mut scratch, &mut hw, now(&world));
    for frame in &recorded {
        hw.link.up.extend(frame);
    }
    poll(&mut lander, &mut hw, &world, &mut ground, 4);
    assert_eq!(lander.command_counts().0, 0, "{:?}", ground.acks());
}

#[test]
fn unreadable_store_refuses_commands_until_it_answers_again() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    {
        let mut lander = boot(&mut scratch, &mut hw, now(&world));
        ground.send(&mut hw.link, &Telecommand::Ping { token: 1 }, now(&world));
        poll(&mut lander, &mut hw, &world, &mut ground, 1);
    }
    // Reset with the store failing: the floor cannot be read, so nothing may run.
    hw.nv.set_failing(true);
    let mut lander = boot(&mut scratch, &mut hw, now(&world));
    let limits = Telecommand::SetLimits(SafetyLimits {
        max_deviation_m: 0.5,
        ..lander::config::DEFAULT_LIMITS
    });
    ground.creator = TelecommandCreator::new(AuthKey::test_key(), 2 + COUNTER_WINDOW);
    let heard_before = ground.telemetry.len();
    ground.send(&mut hw.link, &limits, now(&world));
    poll(&mut lander, &mut hw, &world, &mut ground, 1);
    assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    // Nor is any telemetry sent: its counter's ceiling is unknown too (the NAK waits).
    assert_eq!(ground.telemetry.len(), heard_before);
    // The store answers again: the floor is read and the next command runs.
    hw.nv.set_failing(false);
    ground.send(&mut hw.link, &limits, now(&world));
    poll(&mut lander, &mut hw, &world, &mut ground, 2);
    let acks = ground.acks();
    let last_two: Vec<_> = acks.iter().rev().take(2).rev().map(|a| a.status).collect();
    assert_eq!(
        last_two,
        [
            CommandStatus::Rejected(protocol::RejectReason::HardwareFault),
            CommandStatus::Accepted
        ]
    );
    assert_eq!(lander.config().limits.max_deviation_m, 0.5);
}
