//! Bounded maths on hostile input (issue 16, item 5): the uplinked calibration's rotations and
//! the rover fit's 3 × 3 SVD must return, with a value or an error, for NaN, infinite, huge,
//! zero and rank-deficient input. nalgebra's `UnitQuaternion::from_matrix` and `Matrix3::svd`
//! iterate until convergence with no cap; NaN never converges, so a `SetCalibration` or a
//! fix on a NaN candidate could hang the lander.
//!
//! Each call runs on a worker thread and must answer within [`DEADLINE`]: a hang fails the test
//! instead of hanging it.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use lander::head_model::{isometry_from_parts, quaternion_from_rotation};
use lander::rover_fix::{Candidate, FitParams, FixError, LedLayout, fit_rover};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

/// Longest a single call may take. Measured: every call here answers in under 0.1 ms in
/// release; a hang on the old code never answers.
const DEADLINE: Duration = Duration::from_secs(2);

/// Runs `f` on its own thread and returns its answer, or fails if none comes within DEADLINE.
fn within_deadline<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    let start = Instant::now();
    match rx.recv_timeout(DEADLINE) {
        Ok(v) => v,
        Err(_) => panic!("{what}: no answer after {:?}", start.elapsed()),
    }
}

/// Values that break iterative maths.
const HOSTILE: [f32; 8] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    -f32::MAX,
    1e30,
    f32::MIN_POSITIVE,
    0.0,
];

fn hostile() -> impl Strategy<Value = f32> {
    prop_oneof![
        prop::sample::select(HOSTILE.to_vec()),
        -10.0f32..10.0,
        any::<f32>(),
    ]
}

fn layout() -> LedLayout {
    lander::config::default_layout().unwrap()
}

fn candidate(site: Point3<f32>, spot: u8) -> Candidate {
    Candidate {
        site,
        left_spot: spot,
        right_spot: spot,
        sigma_m: 0.002,
        sigma_lateral_m: 0.0005,
        line_of_sight: Vector3::x(),
    }
}

/// The default layout's LEDs placed at (x, 0, 0), then `bad` written into candidate `which`'s
/// coordinate `axis`.
fn candidates_with(bad: f32, which: usize, axis: usize) -> Vec<Candidate> {
    let mut c: Vec<Candidate> = layout()
        .leds
        .iter()
        .enumerate()
        .map(|(i, p)| candidate(Point3::new(p.x + 5.0, p.y, p.z), i as u8))
        .collect();
    c[which % 4].site[axis % 3] = bad;
    c
}

/// Asserts a fit is an error or a fix with every value finite.
fn assert_finite_or_error(result: Result<lander::rover_fix::RoverFix, FixError>, what: &str) {
    if let Ok(fix) = result {
        assert!(fix.is_finite(), "{what}: non-finite fix {fix:?}");
    }
}

#[test]
fn rover_fit_returns_on_every_hostile_coordinate() {
    for bad in HOSTILE {
        for which in 0..4 {
            for axis in 0..3 {
                let c = candidates_with(bad, which, axis);
                let what = format!("candidate {which} axis {axis} = {bad}");
                let r = within_deadline(&what, move || {
                    fit_rover(&layout(), &c, &FitParams::default(), Some(0.0))
                });
                assert_finite_or_error(r, &what);
            }
        }
    }
}

#[test]
fn rover_fit_refuses_all_nan_all_zero_and_collinear_candidates() {
    let cases: [(&str, Vec<Candidate>); 3] = [
        (
            "all NaN",
            (0..4)
                .map(|i| candidate(Point3::new(f32::NAN, f32::NAN, f32::NAN), i))
                .collect(),
        ),
        (
            "all at one point",
            (0..4).map(|i| candidate(Point3::origin(), i)).collect(),
        ),
        (
            "on one line (rank-deficient)",
            (0..4)
                .map(|i| candidate(Point3::new(0.1 * f32::from(i), 0.0, 0.0), i))
                .collect(),
        ),
    ];
    for (what, c) in cases {
        let r = within_deadline(what, move || {
            fit_rover(&layout(), &c, &FitParams::default(), None)
        });
        assert!(r.is_err(), "{what}: {r:?}");
    }
}

#[test]
fn rotation_conversion_returns_on_every_hostile_matrix() {
    // The conversion itself must be bounded, not only the guards before it: nalgebra's
    // `from_matrix`, which it replaces, never returns for a NaN, infinite, 3.4e38 or 1e30
    // entry (probed: all four hang past 2 s), nor for a matrix of them.
    for bad in HOSTILE {
        let one = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, bad, 0.0, 0.0, 0.0, 1.0);
        let full = nalgebra::Matrix3::from_element(bad);
        for m in [one, full] {
            let what = format!("{m:?}");
            let q = within_deadline(&what, move || quaternion_from_rotation(&m));
            if let Some(q) = q {
                assert!(q.coords.iter().all(|v| v.is_finite()), "{what}");
            }
        }
    }
}

#[test]
fn calibration_rotation_returns_on_hostile_and_near_rotations() {
    // A hostile entry anywhere: refused, never a hang.
    for bad in HOSTILE {
        for k in 0..9 {
            let mut r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            r[k / 3][k % 3] = bad;
            let what = format!("entry {k} = {bad}");
            let out = within_deadline(&what, move || isometry_from_parts(r, [0.0; 3]));
            if let Ok(iso) = out {
                assert!(iso.rotation.coords.iter().all(|v| v.is_finite()), "{what}");
            }
        }
    }
    // Zero and rank-deficient matrices are not rotations.
    for r in [
        [[0.0f32; 3]; 3],
        [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    ] {
        let out = within_deadline("rank-deficient", move || isometry_from_parts(r, [0.0; 3]));
        assert!(out.is_err(), "{r:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Any 3 × 3 matrix and translation: an answer within the deadline; an accepted one is a
    /// unit quaternion whose matrix is within 2e-3 of the input in every entry (the input was
    /// within ROTATION_TOLERANCE = 1e-3 of a rotation).
    #[test]
    fn calibration_rotation_is_bounded(
        m in prop::array::uniform9(hostile()),
        t in prop::array::uniform3(hostile()),
    ) {
        let r = [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]];
        let out = within_deadline("matrix", move || isometry_from_parts(r, t));
        if let Ok(iso) = out {
            let q = iso.rotation.to_rotation_matrix();
            for i in 0..3 {
                for j in 0..3 {
                    prop_assert!((q[(i, j)] - r[i][j]).abs() < 2e-3, "{r:?} → {q:?}");
                }
            }
        }
    }

    /// Rotations perturbed by up to the accepted tolerance: accepted, close, and quick.
    #[test]
    fn near_rotations_are_accepted_and_close(
        axis in prop::array::uniform3(-1.0f32..1.0),
        angle in -3.1f32..3.1,
        noise in prop::array::uniform9(-3e-4f32..3e-4),
    ) {
        let axis = Vector3::from(axis);
        prop_assume!(axis.norm() > 0.1);
        let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
        let mut r = [[0.0f32; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = rot[(i, j)] + noise[3 * i + j];
            }
        }
        let iso = within_deadline("near rotation", move || isometry_from_parts(r, [0.0; 3]));
        let iso = iso.map_err(|e| TestCaseError::fail(format!("{e:?}")))?;
        let err = iso.rotation.angle_to(&nalgebra::UnitQuaternion::from_rotation_matrix(&rot));
        // Measured over 20,000 such cases: worst 7.7e-4 rad from the unperturbed rotation,
        // worst entry difference from the perturbed matrix 1.2e-3.
        prop_assert!(err < 2e-3, "{err}");
    }

    /// Any four candidates: a fit or an error within the deadline, never a non-finite fix.
    #[test]
    fn rover_fit_is_bounded(coords in prop::array::uniform12(hostile())) {
        let c: Vec<Candidate> = (0..4)
            .map(|i| candidate(Point3::new(coords[3 * i], coords[3 * i + 1], coords[3 * i + 2]), i as u8))
            .collect();
        let r = within_deadline("random candidates", move || {
            fit_rover(&layout(), &c, &FitParams::default(), None)
        });
        assert_finite_or_error(r, "random candidates");
    }
}
