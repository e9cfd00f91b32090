use super::*;
use nalgebra::UnitQuaternion;

fn layout() -> LedLayout {
    LedLayout::new(&[
        Point3::new(0.15, 0.10, 0.12),
        Point3::new(0.15, -0.10, 0.12),
        Point3::new(-0.15, 0.10, 0.16),
        Point3::new(-0.15, -0.10, 0.10),
    ])
    .unwrap()
}

fn candidates_at(
    layout: &LedLayout,
    rot: UnitQuaternion<f32>,
    t: Vector3<f32>,
) -> std::vec::Vec<Candidate> {
    layout
        .leds
        .iter()
        .enumerate()
        .map(|(i, p)| Candidate {
            site: Point3::from(rot * p.coords + t),
            left_spot: i as u8,
            right_spot: i as u8,
            sigma_m: 0.002,
            sigma_lateral_m: 0.001,
            line_of_sight: Vector3::x(),
        })
        .collect()
}

extern crate std;

#[test]
fn exact_candidates_give_the_exact_pose_in_any_orientation() {
    let l = layout();
    for k in 0..12 {
        let heading = -3.0 + k as f32 * 0.5;
        let rot = UnitQuaternion::from_euler_angles(0.08, -0.05, heading);
        let t = Vector3::new(4.0, -2.0, 0.1);
        let fix = fit_rover(&l, &candidates_at(&l, rot, t), &FitParams::default(), None).unwrap();
        assert!((fix.position.coords - t).norm() < 1e-4, "{fix:?}");
        let dh = libm::remainderf(fix.heading - heading, core::f32::consts::TAU);
        assert!(dh.abs() < 1e-3, "heading {} vs {heading}", fix.heading);
        assert!((fix.roll - 0.08).abs() < 1e-3 && (fix.pitch + 0.05).abs() < 1e-3);
        assert_eq!(fix.leds_used, 0b1111);
    }
}

#[test]
fn rejects_a_reflection_and_a_second_bright_spot() {
    let l = layout();
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0);
    let t = Vector3::new(6.0, 1.0, 0.0);
    let mut c = candidates_at(&l, rot, t);
    // A reflection 4 cm below LED 0 (shares no spot), and a bright rock 1 m away.
    let reflection = Candidate {
        site: c[0].site + Vector3::new(0.03, 0.0, -0.04),
        left_spot: 5,
        right_spot: 5,
        sigma_m: 0.002,
        sigma_lateral_m: 0.001,
        line_of_sight: Vector3::x(),
    };
    let rock = Candidate {
        site: Point3::new(7.0, 1.5, 0.05),
        left_spot: 6,
        right_spot: 6,
        sigma_m: 0.002,
        sigma_lateral_m: 0.001,
        line_of_sight: Vector3::x(),
    };
    c.insert(0, reflection);
    c.push(rock);
    let fix = fit_rover(&l, &c, &FitParams::default(), None).unwrap();
    assert!((fix.position.coords - t).norm() < 1e-3, "{fix:?}");
    assert!(fix.residual_rms_m < 1e-3);
}

#[test]
fn a_displaced_led_is_dropped_as_an_outlier() {
    let l = layout();
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, -2.0);
    let t = Vector3::new(3.0, 3.0, 0.0);
    let mut c = candidates_at(&l, rot, t);
    c[2].site.z += 0.09;
    let fix = fit_rover(&l, &c, &FitParams::default(), None).unwrap();
    assert_eq!(fix.leds_used, 0b1011);
    assert!((fix.position.coords - t).norm() < 1e-3);
}

#[test]
fn two_leds_are_not_a_fix() {
    let l = layout();
    let c = candidates_at(&l, UnitQuaternion::identity(), Vector3::new(5.0, 0.0, 0.0));
    assert!(matches!(
        fit_rover(&l, &c[..2], &FitParams::default(), None),
        Err(FixError::TooFewLeds { .. })
    ));
    assert!(matches!(
        fit_rover(&l, &[], &FitParams::default(), None),
        Err(FixError::TooFewLeds { matched: 0 })
    ));
}

#[test]
fn layout_must_not_be_collinear() {
    let line = [
        Point3::new(0.0, 0.0, 0.1),
        Point3::new(0.1, 0.0, 0.1),
        Point3::new(0.2, 0.0, 0.1),
    ];
    assert_eq!(LedLayout::new(&line), Err(LayoutError::Collinear));
    assert_eq!(LedLayout::new(&line[..2]), Err(LayoutError::TooFewLeds));
}
