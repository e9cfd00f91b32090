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

#[test]
fn sim_led_pose_within_1cm_and_1deg_at_3_to_7m() {
    for (range, bearing, heading) in [(3.0, -0.3, 0.5), (5.0, 0.2, -1.2), (7.0, 0.5, 2.5)] {
        let (dp, dh) = localise(range, bearing, heading);
        println!(
            "sim-hw {range} m: position error {dp:.4} m, heading error {:.3}°",
            dh.to_degrees()
        );
        assert!(dp <= 0.01, "{range} m: {dp} m");
        assert!(dh.to_degrees() <= 1.0, "{range} m: {}°", dh.to_degrees());
    }
}

#[test]
fn sim_led_pose_within_3cm_and_5deg_at_20m() {
    let (dp, dh) = localise(19.5, 0.1, 1.0);
    println!(
        "sim-hw 19.5 m: position error {dp:.4} m, heading error {:.3}°",
        dh.to_degrees()
    );
    assert!(dp <= 0.03, "{dp} m");
    assert!(dh.to_degrees() <= 5.0, "{}°", dh.to_degrees());
}
