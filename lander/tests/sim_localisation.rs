//! LED localisation against sim-hw's ground truth: sim-hw renders the rover (body, LED discs,
//! occlusion, sensor noise) through its true perturbed head; the lander's localisation activity
//! runs on sim-hw's devices with that true calibration, and its fix is compared with the rover
//! pose sim-hw reports.

use hal::PanTilt;
mod sim_head;

use lander::localise::{Localisation, LocaliseOutcome};
use nalgebra::Point3;
use sim_hw::Scene;
use sim_hw::hardware::SimHardware;

/// Localises the rover placed at (range, bearing, heading); returns (position error m, heading
/// error rad) against sim-hw's truth.
fn localise(range: f64, bearing: f64, heading: f64) -> (f32, f32) {
    let scene = Scene::default();
    let (mut hal, _clock, control) = SimHardware::build(&scene).unwrap();
    let (head, truth) = control.with(|core| {
        let world = &mut core.world;
        let terrain = &world.terrain;
        let rover = world.rover.as_mut().unwrap();
        rover.place(
            range * bearing.cos(),
            range * bearing.sin(),
            heading,
            terrain,
        );
        let head = sim_head::lander_head(&world.head);
        (head, rover.pose())
    });
    let mut config = lander::LanderConfig::new(lander::config::default_layout().unwrap());
    config.localise.search_radius_m = 0.35;
    let target = Point3::new(
        truth.x as f32 + 0.1,
        truth.y as f32 - 0.1,
        truth.z as f32 + 0.126,
    );
    let mut activity = Localisation::new(target, Some(heading as f32 + 0.4));
    let mut scratch = vec![0u16; 4 * 620 * 620];
    for _ in 0..2000 {
        let outcome = activity.poll(
            Some(&head),
            &config.localise,
            &mut hal.pan_tilt,
            &mut hal.camera,
            &mut hal.leds,
            &mut scratch,
            control.now(),
        );
        match outcome {
            LocaliseOutcome::Busy => control.advance(0.05),
            LocaliseOutcome::Fixed(fix, _angles) => {
                let dx = fix.position.x - truth.x as f32;
                let dy = fix.position.y - truth.y as f32;
                let dh = lander::path::wrap_angle(fix.heading - truth.heading as f32);
                return ((dx * dx + dy * dy).sqrt(), dh.abs());
            }
            LocaliseOutcome::Failed(e) => panic!("no fix at {range} m, heading {heading}: {e:?}"),
            other => panic!("unexpected {other:?}"),
        }
    }
    let _ = PanTilt::default();
    panic!("localisation did not finish");
}

// Bounds per pose at 3x the worst of scene seeds 1-5 (this test runs seed 1, the default; a
// seed changes the terrain, the head's perturbation and the noise). Measured position / heading
// error: 3 m 0.75 / 0.34 / 0.51 / 0.90 / 0.59 mm, 0.101 / 0.005 / 0.021 / 0.062 / 0.021°; 7 m
// 1.91 / 1.22 / 2.10 / 1.48 / 2.19 mm, 0.025 / 0.025 / 0.012 / 0.002 / 0.031°; 19.5 m 3.14 /
// 2.77 / 7.56 / 1.85 / 3.30 mm, 0.146 / 0.244 / 0.026 / 0.092 / 0.214°. The 5 m pose varies
// more and is not understood: 0.74 mm on seed 1, 1.01 on seed 4, 6.44 mm on seed 5, and on
// seeds 2 and 3 no fix at all (TooFewLeds, none matched): its position bound stays 1 cm
// (heading 3x the worst, 0.027°). On seed 2 the rover sits on a rock (pitch 38°, roll −25°)
// and two LEDs have no line of sight to the head, so no fix is right; on seed 3 it is rolled
// −14° and `World::visible_from_head` sees all four LEDs, yet none is matched (seed 5: roll
// −6°, 6.4 mm; seeds 1 and 4 within 7°: about 1 mm).
#[test]
fn sim_led_pose_within_millimetres_and_tenths_of_a_degree_at_3_to_7m() {
    for (range, bearing, heading, max_position, max_heading_deg) in [
        (3.0, -0.3, 0.5, 0.0027, 0.30),
        (5.0, 0.2, -1.2, 0.01, 0.08),
        (7.0, 0.5, 2.5, 0.0066, 0.093),
    ] {
        let (dp, dh) = localise(range, bearing, heading);
        println!(
            "sim-hw {range} m: position error {dp:.5} m, heading error {:.4}°",
            dh.to_degrees()
        );
        assert!(dp <= max_position, "{range} m: {dp} m over {max_position}");
        assert!(
            dh.to_degrees() <= max_heading_deg,
            "{range} m: {}° over {max_heading_deg}",
            dh.to_degrees()
        );
    }
}

#[test]
fn sim_led_pose_within_23mm_and_0_75deg_at_20m() {
    let (dp, dh) = localise(19.5, 0.1, 1.0);
    println!(
        "sim-hw 19.5 m: position error {dp:.5} m, heading error {:.4}°",
        dh.to_degrees()
    );
    // 3x the worst of seeds 1-5 (7.56 mm, 0.244°); were 3 cm and 5°.
    assert!(dp <= 0.023, "{dp} m");
    assert!(dh.to_degrees() <= 0.75, "{}°", dh.to_degrees());
}
