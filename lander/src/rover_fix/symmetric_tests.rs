use super::*;
use nalgebra::UnitQuaternion;

#[test]
fn the_prior_heading_decides_between_the_two_fits_of_a_rectangle() {
    let layout = LedLayout::new(&[
        Point3::new(0.10, 0.07, 0.126),
        Point3::new(0.10, -0.07, 0.126),
        Point3::new(-0.10, 0.07, 0.126),
        Point3::new(-0.10, -0.07, 0.126),
    ])
    .unwrap();
    for heading in [2.0f32, -1.0, 0.3] {
        let rot = UnitQuaternion::from_euler_angles(0.03, -0.02, heading);
        let t = Vector3::new(5.0, 1.0, 0.05);
        for visible in [0b1111u8, 0b1011, 0b0111] {
            let candidates: std::vec::Vec<Candidate> = layout
                .leds
                .iter()
                .enumerate()
                .filter(|(i, _)| visible & (1 << i) != 0)
                .map(|(i, p)| Candidate {
                    site: Point3::from(rot * p.coords + t),
                    left_spot: i as u8,
                    right_spot: i as u8,
                    sigma_m: 0.002,
                    sigma_lateral_m: 0.001,
                    line_of_sight: Vector3::x(),
                })
                .collect();
            let fix = fit_rover(
                &layout,
                &candidates,
                &FitParams::default(),
                Some(heading + 0.5),
            )
            .unwrap();
            let dh = libm::remainderf(fix.heading - heading, core::f32::consts::TAU);
            assert!(
                dh.abs() < 1e-3,
                "visible {visible:#06b}: heading {} vs {heading}",
                fix.heading
            );
            assert_eq!(fix.leds_used, visible);
        }
    }
}

extern crate std;
