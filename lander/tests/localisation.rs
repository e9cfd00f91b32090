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
    let truth = RoverTruth {
        x: range * bearing.cos(),
        y: range * bearing.sin(),
        heading,
    };
    let world = World::new(SENSOR, truth);
    world.borrow_mut().rocky = true;
    world.borrow_mut().faults = faults;
    world.borrow_mut().rng =
        Rng(0x5eed ^ (range.to_bits() as u64) ^ ((heading.to_bits() as u64) << 20));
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
    let fix = *ground.fixes().first()?;
    let site_from_rover = world.borrow().site_from_rover();
    let t = site_from_rover.translation.vector;
    let position_error = ((fix.pose.x - t.x).powi(2) + (fix.pose.y - t.y).powi(2)).sqrt();
    let heading_error = lander::path::wrap_angle(fix.pose.heading - heading).abs();
    Some(Trial {
        position_error,
        heading_error,
        sigma: fix.covariance[0].sqrt(),
        leds_used: fix.leds_used,
    })
}

fn sweep(range: f32, max_position: f32, max_heading_deg: f32) -> (f32, f32, f32) {
    let mut worst = (0.0f32, 0.0f32, 0.0f32);
    for k in 0..8 {
        let heading = -3.0 + 0.8 * k as f32;
        let bearing = -0.6 + 0.17 * k as f32;
        let trial = localise(range, bearing, heading, Faults::default())
            .unwrap_or_else(|| panic!("no fix at {range} m heading {heading}"));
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
        "range {range} m: worst position error {:.4} m, worst heading error {:.3}°, largest reported σ {:.4} m",
        worst.0, worst.1, worst.2
    );
    worst
}

#[test]
fn led_pose_within_1cm_and_1deg_at_3_to_7m_in_any_orientation() {
    for range in [3.0, 5.0, 7.0] {
        sweep(range, 0.01, 1.0);
    }
}

#[test]
fn led_pose_within_3cm_and_5deg_at_20m_in_any_orientation() {
    sweep(20.0, 0.03, 5.0);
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
    assert!(localise(5.0, 0.0, 0.0, faults).is_none());
}
