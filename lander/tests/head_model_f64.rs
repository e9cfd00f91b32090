//! The lander's `f32` `no_std` head model against the ground's and simulator's `f64` one
//! (`formats::head::HeadModel`, issue 19 item 1): the same true head, converted as the sim tests
//! convert it (`sim_head::lander_head`), must give the same camera poses and the same pixels over
//! the pan-tilt range the survey and the rover tracking use.

use hal::{CameraSide, PanTilt};
use nalgebra::{Point3, Vector3};
use sim_hw::head::{Side, true_head};
use sim_hw::{HeadModel, Scene};

mod sim_head;

/// Pan and tilt angles over the survey's range, radians.
const PANS: [f64; 5] = [-1.2, -0.4, 0.0, 0.5, 1.3];
const TILTS: [f64; 4] = [0.05, 0.3, 0.6, 0.9];
/// Ranges along the left optical axis of the checked points, metres.
const RANGES_M: [f64; 3] = [2.0, 6.0, 18.0];

/// The f32 head's pose at (pan, tilt) as f64, for comparison.
fn lander_pose(
    lander: &lander::head_model::HeadModel,
    pan: f64,
    tilt: f64,
) -> (Vector3<f64>, nalgebra::UnitQuaternion<f64>) {
    let pose = lander.site_from_left(PanTilt {
        pan: pan as f32,
        tilt: tilt as f32,
    });
    (
        pose.translation.vector.cast::<f64>(),
        pose.rotation.cast::<f64>(),
    )
}

fn heads() -> (HeadModel, lander::head_model::HeadModel) {
    let truth = true_head(&Scene::default());
    let lander = sim_head::lander_head(&truth);
    (truth, lander)
}

#[test]
fn camera_poses_agree_with_the_f64_model() {
    let (truth, lander) = heads();
    let (mut worst_m, mut worst_rad) = (0.0f64, 0.0f64);
    for pan in PANS {
        for tilt in TILTS {
            let pose = truth.site_from_left(pan, tilt);
            let (t, r) = lander_pose(&lander, pan, tilt);
            worst_m = worst_m.max((t - pose.translation.vector).norm());
            worst_rad = worst_rad.max((r.inverse() * pose.rotation).angle());
        }
    }
    eprintln!("worst camera centre {worst_m:.2e} m, rotation {worst_rad:.2e} rad");
    // Measured on the default scene: 2.2e-7 m and 1.7e-7 rad (f32 rounding of the angles and the
    // chain). With the tilt's sign flipped in the f32 call the test fails with 0.21 m and 1.8 rad.
    assert!(worst_m < 2e-6, "camera centre differs by {worst_m:.2e} m");
    assert!(
        worst_rad < 2e-6,
        "camera rotation differs by {worst_rad:.2e} rad"
    );
}

#[test]
fn pixels_agree_with_the_f64_model() {
    let (truth, lander) = heads();
    let mut worst_px = 0.0f64;
    let mut checked = 0;
    for pan in PANS {
        for tilt in TILTS {
            let pose = truth.site_from_left(pan, tilt);
            let pose32 = lander.site_from_left(PanTilt {
                pan: pan as f32,
                tilt: tilt as f32,
            });
            for range in RANGES_M {
                // A point on the left optical axis, shifted off it so both images see it off-centre.
                let p_site = pose * Point3::new(0.2 * range / 6.0, -0.1 * range / 6.0, range);
                let p_left32 = pose32.inverse_transform_point(&p_site.cast::<f32>());
                for (side, side32) in [
                    (Side::Left, CameraSide::Left),
                    (Side::Right, CameraSide::Right),
                ] {
                    let want = truth
                        .project(side, pan, tilt, &p_site)
                        .expect("in front (f64)");
                    let (u, v) = lander.project(side32, &p_left32).expect("in front (f32)");
                    let d =
                        ((f64::from(u) - want.x).powi(2) + (f64::from(v) - want.y).powi(2)).sqrt();
                    worst_px = worst_px.max(d);
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, PANS.len() * TILTS.len() * RANGES_M.len() * 2);
    eprintln!("worst projection difference {worst_px:.2e} px");
    // Measured on the default scene: 5.9e-4 px at worst (f32 at f ≈ 2517 px); the lander pairs
    // LED spots with a tolerance of pixels, so this is far inside it.
    assert!(worst_px < 5e-3, "projections differ by {worst_px:.2e} px");
}
