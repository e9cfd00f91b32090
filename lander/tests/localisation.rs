//! LED rover localisation against ground truth (paper section 1.2): the rover pose from the
//! lander's fix versus the true pose the images were rendered from, with the true calibration
//! uplinked; in every orientation, at 3–7 m and at 20 m, and with a reflection and a dead LED.

mod common;

use common::*;
use hal::{ImageFormat, Instant};
use lander::Lander;
use protocol::{Mode, PlanarPose, Telecommand};

const SENSOR: ImageFormat = ImageFormat {
    width: 1024,
    height: 1024,
    bits: 12,
};

/// Result of one localisation: position error (m), heading error (rad), reported σ (m).
struct Trial {
    position_error: f32,
    heading_error: f32,
    sigma: f32,
    leds_used: u8,
}

fn localise(range: f32, bearing: f32, heading: f32, faults: Faults) -> Option<Trial> {
    localise_seeded(range, bearing, heading, faults, 0).0
}

/// [`localise`] with the sensor noise's seed mixed with `seed`; also the events the ground got.
fn localise_seeded(
    range: f32,
    bearing: f32,
    heading: f32,
    faults: Faults,
    seed: u64,
) -> (Option<Trial>, Vec<protocol::Event>) {
    let truth = RoverTruth {
        x: range * bearing.cos(),
        y: range * bearing.sin(),
        heading,
    };
    let world = World::new(SENSOR, truth);
    world.borrow_mut().rocky = true;
    world.borrow_mut().faults = faults;
    world.borrow_mut().rng =
        Rng(0x5eed ^ (range.to_bits() as u64) ^ ((heading.to_bits() as u64) << 20) ^ (seed << 52));
    let mut hw = hardware(&world, 1_000_000, 1 << 20);
    let mut ground = Ground::new();
    let mut cfg = config();
    cfg.localise.search_radius_m = 0.35;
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
    // The ground's prediction is 15 cm and 30° off (the symmetric LED rectangle needs the
    // heading to within ±90°).
    ground.send(
        &mut hw.link,
        &Telecommand::LocaliseRover {
            predicted: PlanarPose {
                x: truth.x + 0.1,
                y: truth.y - 0.11,
                heading: heading + 0.5,
            },
        },
        now,
    );
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        50,
        400,
        |l, g| {
            !g.fixes().is_empty()
                || (l.mode() == Mode::Idle && g.acks().len() == 2 && g.events().len() > 4)
        },
    );
    let events = ground.events();
    let Some(&fix) = ground.fixes().first() else {
        return (None, events);
    };
    let site_from_rover = world.borrow().site_from_rover();
    let t = site_from_rover.translation.vector;
    let position_error = ((fix.pose.x - t.x).powi(2) + (fix.pose.y - t.y).powi(2)).sqrt();
    let heading_error = lander::path::wrap_angle(fix.pose.heading - heading).abs();
    let trial = Trial {
        position_error,
        heading_error,
        sigma: fix.covariance[0].sqrt(),
        leds_used: fix.leds_used,
    };
    (Some(trial), events)
}

/// Eight orientations at `range`, each with the noise seeds `seeds`; every fix within the bounds.
fn sweep(range: f32, seeds: u64, max_position: f32, max_heading_deg: f32) -> (f32, f32, f32) {
    let mut worst = (0.0f32, 0.0f32, 0.0f32);
    for (k, seed) in (0..8).flat_map(|k| (0..seeds).map(move |s| (k, s))) {
        let heading = -3.0 + 0.8 * k as f32;
        let bearing = -0.6 + 0.17 * k as f32;
        let trial = localise_seeded(range, bearing, heading, Faults::default(), seed)
            .0
            .unwrap_or_else(|| panic!("no fix at {range} m heading {heading} seed {seed}"));
        if std::env::var_os("LOCALISATION_TRIALS").is_some() {
            println!(
                "  {range} m heading {heading:.1} seed {seed}: position error {:.5} m, heading error {:.4}°, σ {:.5} m",
                trial.position_error,
                trial.heading_error.to_degrees(),
                trial.sigma
            );
        }
        assert!(
            trial.position_error <= max_position,
            "{range} m, heading {heading}: position error {} m",
            trial.position_error
        );
        assert!(
            trial.heading_error.to_degrees() <= max_heading_deg,
            "{range} m, heading {heading}: heading error {}°",
            trial.heading_error.to_degrees()
        );
        // Seen end-on, two LEDs can merge into one spot; three are enough for the fix.
        assert!(
            trial.leds_used.count_ones() >= 3,
            "{:#06b}",
            trial.leds_used
        );
        worst.0 = worst.0.max(trial.position_error);
        worst.1 = worst.1.max(trial.heading_error.to_degrees());
        worst.2 = worst.2.max(trial.sigma);
    }
    println!(
        "range {range} m, 8 orientations x {seeds} seeds: worst position error {:.6} m, worst heading error {:.4}°, largest reported σ {:.5} m",
        worst.0, worst.1, worst.2
    );
    worst
}

/// Bounds at 3x the worst of 8 orientations x 5 noise seeds (LOCALISATION_TRIALS=1 prints each
/// fix). Measured worst: 3 m 0.037 mm, 0.0036°; 5 m 0.19 mm, 0.0117°; 7 m 0.60 mm, 0.0298°
/// (rendered by the tests' own world through the lander's head model: sim_localisation.rs is
/// the check against sim-hw's renderer). Was 1 cm and 1°.
#[test]
fn led_pose_within_a_fraction_of_a_millimetre_and_0_1_deg_at_3_to_7m_in_any_orientation() {
    for (range, max_position, max_heading_deg) in [
        (3.0, 0.000_11, 0.011),
        (5.0, 0.000_6, 0.035),
        (7.0, 0.001_8, 0.09),
    ] {
        sweep(range, 5, max_position, max_heading_deg);
    }
}

/// At 20 m the depth error is pixel noise times range² over focal length and baseline, so the
/// error is random from seed to seed: over 8 orientations x 5 seeds the position error runs
/// from 0.6 mm to 40.5 mm (median about 9 mm; the old 3 cm bound held on seed 0 alone, by the
/// draw), the heading error to 0.56°. Bounds 1.5x and 2.7x those worst values (6 cm, 1.5°; were
/// 3 cm and 5°): a tail this long needs more than 40 samples to pin at 3x the spread.
#[test]
fn led_pose_within_6cm_and_1_5deg_at_20m_in_any_orientation() {
    sweep(20.0, 5, 0.06, 1.5);
}

#[test]
fn a_reflection_beside_an_led_is_rejected_by_the_layout_fit() {
    let faults = Faults {
        // A bright glint 6 cm below and in front of LED 0 (on a rock), lit with the LEDs.
        reflection: Some(nalgebra::Vector3::new(0.06, 0.02, -0.07)),
        ..Faults::default()
    };
    let trial = localise(5.0, 0.2, 0.7, faults).expect("a fix despite the reflection");
    assert!(trial.position_error < 0.01, "{}", trial.position_error);
    assert!(trial.heading_error.to_degrees() < 1.0);
    assert_eq!(trial.leds_used, 0b1111, "the glint is not taken for an LED");
}

#[test]
fn one_dead_led_still_gives_a_fix_from_the_other_three() {
    let faults = Faults {
        dead_leds: 0b0100,
        ..Faults::default()
    };
    let trial = localise(5.0, -0.3, 2.0, faults).expect("a fix from three LEDs");
    assert_eq!(
        trial.leds_used, 0b1011,
        "heading error {} position error {}",
        trial.heading_error, trial.position_error
    );
    assert!(trial.position_error < 0.01, "{}", trial.position_error);
    assert!(trial.heading_error.to_degrees() < 1.5);
}

#[test]
fn two_dead_leds_give_no_fix_and_an_event() {
    let faults = Faults {
        dead_leds: 0b0110,
        ..Faults::default()
    };
    let (trial, events) = localise_seeded(5.0, 0.0, 0.0, faults, 0);
    assert!(trial.is_none(), "a fix from two LEDs");
    let lost: Vec<_> = events
        .iter()
        .filter(|e| e.code == protocol::EventCode::RoverFixLost)
        .collect();
    assert_eq!(lost.len(), 1, "one RoverFixLost event expected: {events:?}");
    // Its value is the localisation error's code: the fit had too few LEDs. (protocol's
    // `EventCode::RoverFixLost` documents "consecutive misses"; the lander sends the code.)
    let fit_failed = lander::localise_code(lander::localise::LocaliseError::Fit(
        lander::rover_fix::FixError::TooFewLeds { matched: 2 },
    ));
    assert_eq!(
        lost[0].values.first(),
        Some(&protocol::EventValue::U32(fit_failed)),
        "{:?}",
        lost[0]
    );
}
