//! Path execution against the true rover pose: a path over rocky terrain with slip ends within
//! 5 cm of the goal; each fault ends in safe mode with the right event and no further motion.

mod common;

use common::*;
use hal::{ImageFormat, Instant};
use lander::Lander;
use protocol::{
    EventCode, Mode, PathChunk, PathState, PlanarPose, StopReason, Telecommand, Telemetry,
};

const SENSOR: ImageFormat = ImageFormat {
    width: 1024,
    height: 1024,
    bits: 12,
};

const START: RoverTruth = RoverTruth {
    x: 3.0,
    y: 0.5,
    heading: 0.0,
};

fn path() -> Vec<PlanarPose> {
    vec![
        PlanarPose {
            x: 3.0,
            y: 0.5,
            heading: 0.0,
        },
        PlanarPose {
            x: 4.2,
            y: 0.9,
            heading: 0.3,
        },
        PlanarPose {
            x: 5.0,
            y: 0.2,
            heading: -0.5,
        },
    ]
}

/// Runs the path with the given faults; returns the final world, the ground, and the lander's
/// final mode.
fn execute(faults: Faults, slip: f32) -> (Shared, Ground, Mode) {
    let world = World::new(SENSOR, START);
    {
        let mut w = world.borrow_mut();
        w.rocky = true;
        w.faults = faults;
        w.slip = slip;
    }
    let mut hw = hardware(&world, 1_000_000, 1 << 20);
    let mut ground = Ground::new();
    let mut cfg = config();
    cfg.localise.search_radius_m = 0.35;
    cfg.housekeeping_period = hal::Duration::from_secs(1);
    let mut scratch = vec![0u16; 4 * 620 * 620];
    let mut lander = Lander::boot(
        cfg,
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let head = world.borrow().head;
    let now = Instant::from_micros(0);
    ground.send(
        &mut hw.link,
        &Telecommand::SetCalibration(calibration_of(&head, SENSOR)),
        now,
    );
    ground.send(
        &mut hw.link,
        &Telecommand::UploadPathChunk(PathChunk {
            path_id: 5,
            chunk_index: 0,
            total_chunks: 1,
            poses: heapless::Vec::from_slice(&path()).unwrap(),
        }),
        now,
    );
    ground.send(&mut hw.link, &Telecommand::ExecutePath { path_id: 5 }, now);
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        50,
        20_000,
        |l, g| g.acks().len() == 3 && matches!(l.mode(), Mode::Idle | Mode::Safe),
    );
    // Nothing moves once it has stopped.
    let commands = world.borrow().drive_commands;
    let pose = world.borrow().rover;
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        50,
        200,
        |_, _| false,
    );
    assert_eq!(
        world.borrow().drive_commands,
        commands,
        "no motion after the stop"
    );
    assert_eq!(
        (world.borrow().rover.x, world.borrow().rover.y),
        (pose.x, pose.y)
    );
    let mode = lander.mode();
    (world, ground, mode)
}

fn stop_reason(ground: &Ground) -> Option<StopReason> {
    ground.telemetry.iter().rev().find_map(|t| match t {
        Telemetry::PathProgress(p) => match p.state {
            PathState::Stopped(r) => Some(r),
            _ => None,
        },
        _ => None,
    })
}

#[test]
fn path_over_rocky_terrain_with_slip_ends_within_5cm_of_goal() {
    let (world, ground, mode) = execute(Faults::default(), 0.08);
    assert_eq!(mode, Mode::Idle, "{:?}", ground.events());
    assert!(
        ground
            .events()
            .iter()
            .any(|e| e.code == EventCode::PathCompleted)
    );
    let goal = *path().last().unwrap();
    let t = world.borrow().site_from_rover().translation.vector;
    let miss = ((t.x - goal.x).powi(2) + (t.y - goal.y).powi(2)).sqrt();
    assert!(miss < 0.05, "ended {miss} m from the goal");
    let heading_error = lander::path::wrap_angle(world.borrow().rover.heading - goal.heading);
    assert!(heading_error.abs() < 0.05, "heading error {heading_error}");
    assert!(
        ground
            .telemetry
            .iter()
            .filter(|t| matches!(t, Telemetry::PathProgress(_)))
            .count()
            >= 3,
        "progress was reported"
    );
}

#[test]
fn stuck_rover_stops_the_path_in_safe_mode() {
    let (_, ground, mode) = execute(
        Faults {
            rover_stuck: true,
            ..Faults::default()
        },
        0.0,
    );
    assert_eq!(mode, Mode::Safe);
    assert_eq!(stop_reason(&ground), Some(StopReason::DriveFault));
    assert!(
        ground
            .events()
            .iter()
            .any(|e| e.code == EventCode::PathStopped)
    );
}

#[test]
fn tether_snag_stops_the_path_on_tension() {
    let (_, ground, mode) = execute(
        Faults {
            tether_snag_at_m: Some(0.5),
            ..Faults::default()
        },
        0.0,
    );
    assert_eq!(mode, Mode::Safe);
    assert_eq!(stop_reason(&ground), Some(StopReason::TetherTension));
}

#[test]
fn deviation_past_the_limit_stops_the_path() {
    let (_, ground, mode) = execute(
        Faults {
            sideways_drift_per_m: 0.4,
            ..Faults::default()
        },
        0.0,
    );
    assert_eq!(mode, Mode::Safe);
    assert_eq!(stop_reason(&ground), Some(StopReason::Deviation));
}

#[test]
fn dead_leds_end_in_safe_mode_on_lost_fixes() {
    let (_, ground, mode) = execute(
        Faults {
            dead_leds: 0b0011,
            ..Faults::default()
        },
        0.0,
    );
    assert_eq!(mode, Mode::Safe);
    assert_eq!(stop_reason(&ground), Some(StopReason::LostFix));
    assert!(
        ground
            .events()
            .iter()
            .any(|e| e.code == EventCode::RoverFixLost)
    );
}

#[test]
fn pan_tilt_stall_is_a_hardware_fault_and_safe_mode() {
    let (_, ground, mode) = execute(
        Faults {
            pan_tilt_stall: true,
            ..Faults::default()
        },
        0.0,
    );
    assert_eq!(mode, Mode::Safe);
    assert_eq!(stop_reason(&ground), Some(StopReason::HardwareFault));
    assert!(
        ground
            .events()
            .iter()
            .any(|e| e.code == EventCode::PanTiltFault)
    );
}
