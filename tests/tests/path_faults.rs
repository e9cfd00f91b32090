//! Path execution under rover faults (issue 8, item 5), through the ground daemon: a short survey
//! comes down and is acknowledged, the true head calibration and a short path are uplinked,
//! execution starts, and the fault is injected into sim-hw once the rover has its first LED fix.
//! Each case ends either with the path completed within tolerance of sim-hw's true rover pose, or
//! with the lander in safe mode, the stop reason in the archive's events table, the rover not
//! moving any more (sim-hw's true pose), and every image acknowledged before still in the archive,
//! byte-identical.
//!
//! Which limit each fault meets (lander/src/path.rs, lander/src/config.rs defaults):
//! * Slip only shortens a drive along its heading, so it never adds cross-track deviation (limit
//!   0.25 m); the executor re-localises after each step and drives the rest. The limit that slip
//!   meets is the progress check: a drive that moves the rover less than
//!   `MIN_PROGRESS_FRACTION` (20 %) of what was commanded is a stalled drive. So 40 % slip
//!   completes the path within tolerance, and 90 % slip stops it with a drive fault.
//! * One dead LED of four leaves three, the fewest a fix needs (`MIN_LEDS_FOR_FIX`): the path
//!   completes on three-LED fixes. Two dead LEDs leave too few: every fix fails, and after
//!   `max_lost_fixes` (3) retries the path stops with the lost-fix reason.
//! * A snagged tether pulls taut (30 N) past the tension limit (20 N): stop on tether tension.

use std::collections::BTreeMap;
use std::time::Duration;

use formats::calibration::CalibrationFile;
use protocol::{CommandStatus, Mode, PathChunk, PlanarPose, SafetyLimits, StopReason, Telecommand};
use station::archive::{Archive, ImageState};
use station::daemon::StationNotice;
use tests::{Hil, scene, survey_of};

/// Image size: the localisation regions are a quarter of the lander's frame buffer each.
const SIZE: u32 = 256;
/// Survey positions downlinked (and acknowledged) before the path.
const SURVEY_POSITIONS: usize = 2;
const PATH_ID: u16 = 7;
/// Wall time allowed for the whole path (a few minutes of mission time at the test speed-up).
const PATH_TIMEOUT: Duration = Duration::from_secs(240);
/// Tolerance on the true end pose of a completed path: the executor's arrival tolerance (2 cm)
/// plus the error of the last LED fix.
const GOAL_TOLERANCE_M: f64 = 0.05;
/// ... and on its heading: the arrival tolerance (2°) plus the fix error.
const GOAL_HEADING_TOLERANCE_RAD: f64 = 0.07;

/// The path: from the rover's start (sim-hw default (3, −1), heading 0) 0.7 m ahead, then a
/// quarter turn left and 0.4 m, ending facing +y.
fn path() -> Vec<PlanarPose> {
    let pose = |x: f32, y: f32, heading: f32| PlanarPose { x, y, heading };
    vec![
        pose(3.0, -1.0, 0.0),
        pose(3.7, -1.0, 0.0),
        pose(3.7, -0.6, core::f32::consts::FRAC_PI_2),
    ]
}

/// A fault to inject once the rover has its first fix.
type Fault = Box<dyn FnOnce(&mut sim_hw::hardware::SimCore) + Send>;

/// What a finished run leaves for the checks.
struct Outcome {
    hil: Hil,
    /// Images acknowledged before the path started, with the bytes the lander stored.
    acknowledged_before: BTreeMap<u32, Vec<u8>>,
    mode: Mode,
}

/// Survey, calibration and path up, execution started, `fault` injected after the first fix;
/// returns when the lander is idle or in safe mode again.
fn run_path_with(fault: Fault) -> Outcome {
    let scene = scene(SIZE);
    let mut hil = Hil::start(&scene);

    let (survey, positions) = survey_of(&scene, SURVEY_POSITIONS);
    assert_eq!(
        hil.daemon().command(survey).expect("daemon"),
        Some(CommandStatus::Accepted)
    );
    let images = 2 * positions;
    let downlinked = hil.wait_until(Duration::from_secs(90), |s, l| {
        s.images_acknowledged == images && l.images_stored == 0 && l.mode == Some(Mode::Idle)
    });
    assert!(downlinked, "survey not downlinked: {:?}", hil.lander.view());
    let acknowledged_before = hil.lander.stored_images();
    assert_eq!(acknowledged_before.len(), images);

    let truth = CalibrationFile::from_json(&hil.lander.truth_calibration().to_string())
        .and_then(|f| f.to_model())
        .expect("true calibration");
    let calibration = ground::demo::run::uplink_calibration(&truth);
    for command in [
        Telecommand::SetCalibration(calibration),
        Telecommand::UploadPathChunk(PathChunk {
            path_id: PATH_ID,
            chunk_index: 0,
            total_chunks: 1,
            poses: heapless::Vec::from_slice(&path()).expect("short path"),
        }),
        Telecommand::ExecutePath { path_id: PATH_ID },
    ] {
        let name = command.name();
        let answer = hil.daemon().command(command).expect("daemon");
        assert_eq!(answer, Some(CommandStatus::Accepted), "{name}");
    }
    let fixed = hil
        .daemon()
        .wait_for(PATH_TIMEOUT, |n| matches!(n, StationNotice::PoseFix(..)));
    assert!(fixed.is_some(), "no first fix: {:?}", hil.lander.view());
    hil.change(fault);

    let ended = hil.wait_until(PATH_TIMEOUT, |_, l| {
        matches!(l.mode, Some(Mode::Idle | Mode::Safe))
    });
    let view = hil.lander.view();
    assert!(ended, "path still running: {view:?}");
    Outcome {
        hil,
        acknowledged_before,
        mode: view.mode.unwrap_or(Mode::Idle),
    }
}

/// The values of the archived lander events with `code`, oldest first.
fn archived_events(archive: &Archive, code: &str) -> Vec<serde_json::Value> {
    archive
        .events()
        .expect("events")
        .into_iter()
        .filter(|(source, _, c, _)| source == "lander" && c == code)
        .map(|(_, _, _, body)| serde_json::from_str(&body).expect("event body"))
        .collect()
}

/// The archived pose fixes, oldest first, as (x, y, heading, mask of the LEDs used).
fn archived_fixes(archive: &Archive) -> Vec<(f64, f64, f64, u64)> {
    archive
        .telemetry_of_kind("PoseFix")
        .expect("telemetry")
        .into_iter()
        .map(|(_, v)| {
            let f = |k: &str| v["pose"][k].as_f64().expect("pose field");
            (
                f("x"),
                f("y"),
                f("heading"),
                v["leds_used"].as_u64().unwrap_or(0),
            )
        })
        .collect()
}

/// Checks that ends every case: the rover stays where it stopped, and the images acknowledged
/// before the path are still in the archive, acknowledged and byte-identical.
fn check_stopped_and_nothing_lost(outcome: &mut Outcome) -> Archive {
    let hil = &mut outcome.hil;
    let before = hil.rover_pose().expect("rover");
    let t0 = hil.lander.view().now_s;
    // Ten seconds of mission time (half a metre of driving at 0.02 m/s... twice over).
    let waited = hil.wait_until(Duration::from_secs(30), |_, l| l.now_s > t0 + 10.0);
    assert!(waited);
    let after = hil.rover_pose().expect("rover");
    assert_eq!(
        (after.x, after.y, after.heading),
        (before.x, before.y, before.heading),
        "the rover moved after the path ended"
    );
    hil.stop_daemon();
    let archive = Archive::open(&hil.archive_dir()).expect("archive");
    for (id, bytes) in &outcome.acknowledged_before {
        let record = archive.image(*id).expect("archive").expect("image indexed");
        assert_eq!(record.state, ImageState::Acknowledged, "image {id}");
        assert_eq!(
            &archive.image_bytes(*id).expect("image file"),
            bytes,
            "image {id}"
        );
    }
    archive
}

fn goal_miss(hil: &Hil) -> (f64, f64) {
    let goal = *path().last().expect("path");
    let p = hil.rover_pose().expect("rover");
    let miss = (p.x - f64::from(goal.x)).hypot(p.y - f64::from(goal.y));
    let heading = lander::path::wrap_angle((p.heading - f64::from(goal.heading)) as f32);
    (miss, f64::from(heading).abs())
}

fn check_completed(outcome: &mut Outcome) -> Archive {
    assert_eq!(outcome.mode, Mode::Idle, "{:?}", outcome.hil.lander.view());
    let (miss, heading) = goal_miss(&outcome.hil);
    eprintln!(
        "ended {miss:.4} m and {:.2}° from the goal",
        heading.to_degrees()
    );
    assert!(miss < GOAL_TOLERANCE_M, "ended {miss} m from the goal");
    assert!(
        heading < GOAL_HEADING_TOLERANCE_RAD,
        "heading off by {heading} rad"
    );
    let archive = check_stopped_and_nothing_lost(outcome);
    assert_eq!(archived_events(&archive, "PathCompleted").len(), 1);
    assert!(archived_events(&archive, "PathStopped").is_empty());
    archive
}

/// The stop reason codes of the archived `PathStopped` events (second value, see
/// `lander::stop_code`).
fn stop_codes(archive: &Archive) -> Vec<u64> {
    archived_events(archive, "PathStopped")
        .iter()
        .filter_map(|values| values[1]["U32"].as_u64())
        .collect()
}

fn check_safe_with(outcome: &mut Outcome, reason: StopReason) -> Archive {
    assert_eq!(outcome.mode, Mode::Safe, "{:?}", outcome.hil.lander.view());
    let archive = check_stopped_and_nothing_lost(outcome);
    assert_eq!(
        stop_codes(&archive),
        vec![u64::from(lander::stop_code(reason))],
        "expected one stop for {reason:?}: {:?}",
        archive.events()
    );
    assert!(archived_events(&archive, "PathCompleted").is_empty());
    archive
}

fn set_slip(fraction: f64) -> Fault {
    Box::new(move |core| {
        if let Some(rover) = core.world.rover.as_mut() {
            rover.config_mut().slip_fraction = fraction;
        }
    })
}

fn kill_leds(leds: &'static [u8]) -> Fault {
    Box::new(move |core| {
        if let Some(rover) = core.world.rover.as_mut() {
            rover.config_mut().dead_leds = leds.to_vec();
        }
    })
}

#[test]
fn heavy_slip_of_40_percent_still_completes_the_path_within_5cm_of_the_goal() {
    let mut outcome = run_path_with(set_slip(0.4));
    let archive = check_completed(&mut outcome);
    // Each shortened drive needed another fix: more fixes than the 5 of a slip-free run
    // (start, two steps of the first leg, the turn and drive of the second, the final turn).
    let fixes = archived_fixes(&archive);
    assert!(fixes.len() > 5, "{} fixes", fixes.len());
}

#[test]
fn slip_of_90_percent_stops_the_path_in_safe_mode_as_a_stalled_drive() {
    let mut outcome = run_path_with(set_slip(0.9));
    check_safe_with(&mut outcome, StopReason::DriveFault);
}

#[test]
fn one_dead_led_completes_the_path_on_three_led_fixes_that_match_the_truth() {
    let mut outcome = run_path_with(kill_leds(&[0]));
    let archive = check_completed(&mut outcome);
    let fixes = archived_fixes(&archive);
    let &(x, y, _, leds) = fixes.last().expect("fixes");
    // `leds_used` is a mask of the LEDs the fit matched: LED 0 is dark.
    assert_eq!(leds, 0b1110, "the last fix used LEDs {leds:#06b}");
    // The rover has not moved since its last fix: compare it with the truth.
    let truth = outcome.hil.rover_pose().expect("rover");
    let error = (x - truth.x).hypot(y - truth.y);
    assert!(error < 0.03, "three-LED fix {error} m from the true pose");
}

#[test]
fn two_dead_leds_stop_the_path_in_safe_mode_on_lost_fixes() {
    let mut outcome = run_path_with(kill_leds(&[0, 3]));
    let archive = check_safe_with(&mut outcome, StopReason::LostFix);
    let limits: SafetyLimits = lander::config::DEFAULT_LIMITS;
    let lost = archived_events(&archive, "RoverFixLost").len();
    assert_eq!(
        lost,
        usize::from(limits.max_lost_fixes) + 1,
        "lost-fix events"
    );
}

#[test]
fn tether_snag_stops_the_path_in_safe_mode_on_tension() {
    let snag_at = std::sync::Arc::new(std::sync::Mutex::new(None));
    let snag = snag_at.clone();
    let mut outcome = run_path_with(Box::new(move |core| {
        if let Some(rover) = core.world.rover.as_mut() {
            // The cable catches 15 cm further on.
            let at = rover.tether_payout_m() + 0.15;
            rover.tether_config_mut().snag_at_m = Some(at);
            *snag.lock().unwrap() = Some(at);
        }
    }));
    check_safe_with(&mut outcome, StopReason::TetherTension);
    // The rover stopped where the cable caught.
    let snag_at = snag_at.lock().unwrap().expect("fault injected");
    let payout = outcome
        .hil
        .query(|core| core.world.rover.as_ref().map(|r| r.tether_payout_m()))
        .flatten()
        .expect("rover");
    assert!(
        (payout - snag_at).abs() < 0.005,
        "payout {payout} m, snag at {snag_at} m"
    );
}
