//! Path execution against sim-hw's ground truth (issue 4): the lander drives sim-hw's rover over
//! the default rocky scene, with its default slip, turn slip and heading drift, localising it
//! from its LEDs rendered through the true perturbed head after every step. The measure is the
//! rover's TRUE pose ([`sim_hw::rover::RoverSim::pose`]), never the lander's own fix.
//!
//! Each fault (stuck rover, dead LEDs, tether snag, pan-tilt stall, deviation past a limit set
//! by telecommand) is injected once the rover is under way; the path must end in safe mode with
//! the specific stop reason and event, and the true rover must not move afterwards.

use hal::Instant;
use lander::Lander;
use protocol::{
    ActivityKind, ActivityOutcome, AuthKey, Calibration, CameraIntrinsics, DeframeEvent, Deframer,
    Event, EventCode, EventValue, Mode, PathChunk, PathState, PlanarPose, RigidTransform,
    SafetyLimits, StopReason, Telecommand, TelecommandCreator, Telemetry, TiltAxis, frame_packet,
    parse_telemetry,
};
use sim_hw::Scene;
use sim_hw::hardware::{SimControl, SimHal, SimHardware};
use sim_hw::rover::{RoverActivity, RoverPose};

/// Simulated time per poll, seconds (the rover drives 4 mm and turns 1° in it).
const STEP_S: f64 = 0.2;
/// Longest simulated run of one path, seconds.
const MAX_RUN_S: f64 = 1500.0;
/// Simulated time watched after a stop for any further motion, seconds.
const WATCH_AFTER_STOP_S: f64 = 60.0;
/// The path's id.
const PATH_ID: u16 = 9;

/// The path: from the rover's default start (3, −1) heading 0, two legs over the rocks, 2.3 m.
fn path() -> Vec<PlanarPose> {
    vec![
        PlanarPose {
            x: 3.0,
            y: -1.0,
            heading: 0.0,
        },
        PlanarPose {
            x: 4.2,
            y: -0.6,
            heading: 0.3,
        },
        PlanarPose {
            x: 5.0,
            y: -1.2,
            heading: -0.5,
        },
    ]
}

/// The ground end of sim-hw's link: authenticates telecommands, decodes telemetry.
struct Ground {
    creator: TelecommandCreator,
    deframer: Deframer,
    telemetry: Vec<Telemetry>,
}

impl Ground {
    fn new() -> Self {
        Self {
            creator: TelecommandCreator::new(AuthKey::test_key(), 1),
            deframer: Deframer::new(),
            telemetry: Vec::new(),
        }
    }

    fn send(&mut self, control: &SimControl, tc: &Telecommand) {
        let mut packet = [0u8; protocol::MTU];
        let time = protocol::MissionTime::from_micros(control.now().micros);
        let n = self.creator.emit(time, tc, &mut packet).unwrap();
        let mut framed = vec![0u8; protocol::MAX_FRAME_LEN];
        let m = frame_packet(&packet[..n], &mut framed).unwrap();
        assert_eq!(control.ground_write(&framed[..m]), m, "uplink full");
    }

    fn receive(&mut self, control: &SimControl) {
        let mut buf = [0u8; 4096];
        loop {
            let n = control.ground_read(&mut buf);
            if n == 0 {
                break;
            }
            let mut packets = Vec::new();
            self.deframer.feed(&buf[..n], |e| {
                if let DeframeEvent::Frame(p) = e {
                    packets.push(p.to_vec());
                }
            });
            for p in packets {
                if let Ok((_, tm)) = parse_telemetry(&p, &AuthKey::test_key().telemetry_key()) {
                    self.telemetry.push(tm);
                }
            }
        }
    }

    fn events(&self) -> Vec<Event> {
        self.telemetry
            .iter()
            .filter_map(|t| match t {
                Telemetry::Event(e) => Some(e.clone()),
                _ => None,
            })
            .collect()
    }

    fn stop_reason(&self) -> Option<StopReason> {
        self.telemetry.iter().rev().find_map(|t| match t {
            Telemetry::PathProgress(p) => match p.state {
                PathState::Stopped(r) => Some(r),
                _ => None,
            },
            _ => None,
        })
    }

    fn last_activity_outcome(&self) -> Option<ActivityOutcome> {
        self.telemetry.iter().rev().find_map(|t| match t {
            Telemetry::Housekeeping(h) => h
                .last_activity
                .filter(|a| a.kind == ActivityKind::Path && a.id == PATH_ID)
                .map(|a| a.outcome),
            _ => None,
        })
    }
}

/// The sim's true head as the uplinked calibration.
fn true_calibration(control: &SimControl) -> Calibration {
    control.with(|core| {
        let h = &core.world.head;
        let rt = |iso: &nalgebra::Isometry3<f64>| {
            let m = iso.rotation.to_rotation_matrix();
            let t = iso.translation.vector;
            RigidTransform {
                rotation: [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)] as f32)),
                translation_m: [t.x as f32, t.y as f32, t.z as f32],
            }
        };
        let d = h.tilt_axis.direction;
        let p = h.tilt_axis.point;
        Calibration {
            camera: CameraIntrinsics {
                width: h.camera.width as u16,
                height: h.camera.height as u16,
                fx: h.camera.fx as f32,
                fy: h.camera.fy as f32,
                cx: h.camera.cx as f32,
                cy: h.camera.cy as f32,
            },
            left_from_right: rt(&h.left_from_right),
            site_from_left_at_zero: rt(&h.site_from_left_at_zero),
            tilt_axis: TiltAxis {
                direction: [d.x as f32, d.y as f32, d.z as f32],
                point_m: [p.x as f32, p.y as f32, p.z as f32],
            },
        }
    })
}

/// A fault injected into the running simulation.
#[derive(Clone, Copy, Debug)]
enum Fault {
    None,
    StuckRover,
    DeadLeds,
    TetherSnag,
    PanTiltStall,
    /// Turn slip that sends the rover off its track, with a tight deviation limit uplinked.
    Deviation,
}

/// What one run gave.
struct Outcome {
    ground: Ground,
    mode: Mode,
    /// True pose at the end.
    truth: RoverPose,
    /// True pose when the lander stopped (entered safe or idle mode).
    at_stop: RoverPose,
    /// Largest true displacement after the stop, metres.
    moved_after_stop_m: f64,
    /// Whether the drive was still commanded to move after the stop.
    moving_after_stop: bool,
}

fn rover_pose(control: &SimControl) -> RoverPose {
    control.with(|c| c.world.rover.as_ref().unwrap().pose())
}

fn poll(lander: &mut Lander<'_>, hal: &mut SimHal, control: &SimControl, ground: &mut Ground) {
    lander.poll(hal, control.now());
    ground.receive(control);
    control.advance(STEP_S);
}

/// Drives the path with `fault` injected once the rover has travelled 0.3 m.
fn execute(fault: Fault) -> Outcome {
    let mut scene = Scene::default();
    // The link is not under test here; the lander copes with loss elsewhere.
    scene.link.loss = 0.0;
    scene.link.bit_error_rate = 0.0;
    scene.link.duplication = 0.0;
    scene.link.reorder = 0.0;
    let (mut hal, _clock, control) = SimHardware::build(&scene).unwrap();
    let mut config = lander::LanderConfig::new(lander::config::default_layout().unwrap());
    config.localise.search_radius_m = 0.35;
    config.housekeeping_period = hal::Duration::from_secs(2);
    config.drive_timeout = hal::Duration::from_secs(90);
    let mut scratch = vec![0u16; 4 * 620 * 620];
    let mut lander = Lander::boot(
        config,
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hal,
        Instant::from_micros(0),
    );
    let mut ground = Ground::new();

    ground.send(
        &control,
        &Telecommand::SetCalibration(true_calibration(&control)),
    );
    if let Fault::Deviation = fault {
        ground.send(
            &control,
            &Telecommand::SetLimits(SafetyLimits {
                max_deviation_m: 0.06,
                ..lander::config::DEFAULT_LIMITS
            }),
        );
    }
    ground.send(
        &control,
        &Telecommand::UploadPathChunk(PathChunk {
            path_id: PATH_ID,
            chunk_index: 0,
            total_chunks: 1,
            poses: heapless::Vec::from_slice(&path()).unwrap(),
        }),
    );
    ground.send(&control, &Telecommand::ExecutePath { path_id: PATH_ID });
    if let Fault::Deviation = fault {
        // The first turn (27°) comes out at half: the drive leaves the track sideways.
        control.with(|c| {
            c.world
                .rover
                .as_mut()
                .unwrap()
                .config_mut()
                .turn_slip_fraction = 0.5
        });
    }

    let start = rover_pose(&control);
    let mut injected = false;
    let mut started = false;
    while control.now().as_secs_f64() < MAX_RUN_S {
        poll(&mut lander, &mut hal, &control, &mut ground);
        started |= lander.mode() == Mode::Driving;
        if started && lander.mode() != Mode::Driving {
            break;
        }
        let travelled = control.with(|c| c.world.rover.as_ref().unwrap().path_length_m());
        if !injected && travelled > 0.3 {
            injected = true;
            control.with(|c| {
                let now = c.now_s();
                let payout = c.world.rover.as_ref().unwrap().tether_payout_m();
                let rover = c.world.rover.as_mut().unwrap();
                match fault {
                    Fault::None | Fault::Deviation => {}
                    Fault::StuckRover => rover.config_mut().fault_stuck = true,
                    Fault::DeadLeds => rover.config_mut().dead_leds = vec![0, 1, 2, 3],
                    Fault::TetherSnag => rover.tether_config_mut().snag_at_m = Some(payout + 0.1),
                    Fault::PanTiltStall => c.pan_tilt.set_stall(true, now),
                }
            });
        }
    }
    assert!(started, "the path never started: {:?}", ground.events());
    let at_stop = rover_pose(&control);
    let mut moved_after_stop_m: f64 = 0.0;
    let mut moving_after_stop = false;
    let watch_until = control.now().as_secs_f64() + WATCH_AFTER_STOP_S;
    while control.now().as_secs_f64() < watch_until {
        poll(&mut lander, &mut hal, &control, &mut ground);
        let p = rover_pose(&control);
        moved_after_stop_m = moved_after_stop_m
            .max(((p.x - at_stop.x).powi(2) + (p.y - at_stop.y).powi(2)).sqrt())
            .max((p.heading - at_stop.heading).abs());
        moving_after_stop |= control.with(|c| {
            matches!(
                c.world.rover.as_ref().unwrap().activity(),
                RoverActivity::Moving(_)
            )
        });
    }
    let truth = rover_pose(&control);
    let travelled = ((truth.x - start.x).powi(2) + (truth.y - start.y).powi(2)).sqrt();
    println!(
        "{fault:?}: mode {:?}, stop {:?}, travelled {travelled:.3} m, t = {:.0} s",
        lander.mode(),
        ground.stop_reason(),
        control.now().as_secs_f64()
    );
    Outcome {
        mode: lander.mode(),
        ground,
        truth,
        at_stop,
        moved_after_stop_m,
        moving_after_stop,
    }
}

fn has_event(ground: &Ground, code: EventCode) -> bool {
    ground.events().iter().any(|e| e.code == code)
}

/// The `PathStopped` event's stop code.
fn stopped_event_code(ground: &Ground) -> Option<u32> {
    ground
        .events()
        .iter()
        .find_map(|e| match (e.code, e.values.get(1)) {
            (EventCode::PathStopped, Some(EventValue::U32(code))) => Some(*code),
            _ => None,
        })
}

/// Safe mode, the stop reason on progress and in housekeeping, and no motion after the stop.
fn assert_safe_stop(o: &Outcome, reason: StopReason) {
    assert_eq!(o.mode, Mode::Safe, "{:?}", o.ground.events());
    assert_eq!(
        o.ground.stop_reason(),
        Some(reason),
        "{:?}",
        o.ground.events()
    );
    assert_eq!(
        o.ground.last_activity_outcome(),
        Some(ActivityOutcome::Stopped(reason)),
        "housekeeping reports how the path ended"
    );
    assert!(
        !o.moving_after_stop && o.moved_after_stop_m < 1e-6,
        "the rover moved {} after the stop (from {:?} to {:?})",
        o.moved_after_stop_m,
        o.at_stop,
        o.truth
    );
}

#[test]
fn sim_path_over_rocky_terrain_with_slip_ends_within_5cm_of_goal() {
    let o = execute(Fault::None);
    assert_eq!(o.mode, Mode::Idle, "{:?}", o.ground.events());
    assert!(has_event(&o.ground, EventCode::PathCompleted));
    assert_eq!(
        o.ground.last_activity_outcome(),
        Some(ActivityOutcome::Completed)
    );
    let goal = *path().last().unwrap();
    let miss =
        ((o.truth.x - f64::from(goal.x)).powi(2) + (o.truth.y - f64::from(goal.y)).powi(2)).sqrt();
    let heading_error =
        lander::path::wrap_angle((o.truth.heading - f64::from(goal.heading)) as f32).abs();
    println!(
        "sim-hw path: true final position {miss:.4} m from the goal, heading error {:.2}°",
        heading_error.to_degrees()
    );
    assert!(miss < 0.05, "ended {miss} m from the goal");
    assert!(
        heading_error.to_degrees() < 3.0,
        "heading error {heading_error} rad"
    );
    assert!(o.moved_after_stop_m < 1e-6, "moved after completion");
}

#[test]
fn sim_stuck_rover_ends_in_safe_mode_on_drive_fault() {
    let o = execute(Fault::StuckRover);
    assert_safe_stop(&o, StopReason::DriveFault);
    assert_eq!(
        stopped_event_code(&o.ground),
        Some(lander::stop_code(StopReason::DriveFault))
    );
}

#[test]
fn sim_dead_leds_end_in_safe_mode_on_lost_fixes() {
    let o = execute(Fault::DeadLeds);
    assert_safe_stop(&o, StopReason::LostFix);
    assert!(has_event(&o.ground, EventCode::RoverFixLost));
    assert_eq!(
        stopped_event_code(&o.ground),
        Some(lander::stop_code(StopReason::LostFix))
    );
}

#[test]
fn sim_tether_snag_ends_in_safe_mode_on_tension() {
    let o = execute(Fault::TetherSnag);
    assert_safe_stop(&o, StopReason::TetherTension);
    assert_eq!(
        stopped_event_code(&o.ground),
        Some(lander::stop_code(StopReason::TetherTension))
    );
}

#[test]
fn sim_pan_tilt_stall_ends_in_safe_mode_with_pan_tilt_fault() {
    let o = execute(Fault::PanTiltStall);
    assert_safe_stop(&o, StopReason::HardwareFault);
    assert!(has_event(&o.ground, EventCode::PanTiltFault));
}

#[test]
fn sim_deviation_past_uplinked_limit_ends_in_safe_mode() {
    let o = execute(Fault::Deviation);
    assert!(has_event(&o.ground, EventCode::LimitsUpdated));
    assert_safe_stop(&o, StopReason::Deviation);
    assert_eq!(
        stopped_event_code(&o.ground),
        Some(lander::stop_code(StopReason::Deviation))
    );
}
