//! The calibration pipeline on surveys rendered by `sim-hw` (issue 5): the recovered relative
//! rotation, tilt axis and pan axis against `truth.json`, and clear errors for surveys that cannot
//! be calibrated. Images are 512 × 512 (half the paper's) to keep the test in seconds.

use std::path::Path;

use formats::calibration::CalibrationFile;
use formats::head::HeadModel;
use formats::survey::Survey;
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::calib::CalibrationError;
use vision::calib::pipeline::{CalibrationConfig, CalibrationInput, calibrate};
use vision::calib::report::compare;

fn render(scene: &Scene, dir: &Path) {
    let world = World::new(scene).expect("world");
    write_survey(dir, &world, &SurveyPlan::from_scene(scene), 1.0).expect("survey");
}

fn run(dir: &Path) -> Result<vision::calib::pipeline::Calibration, CalibrationError> {
    let survey = Survey::load(dir)?;
    let input = CalibrationInput::from_survey(&survey)?;
    calibrate(&input, &CalibrationConfig::default(), &|_| {})
}

#[test]
fn paper_preset_at_512_is_at_least_5x_better_than_the_papers_table_and_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    render(
        &Scene::preset("calibration").unwrap().with_image_size(512),
        dir.path(),
    );
    let survey = Survey::load(dir.path()).unwrap();
    let input = CalibrationInput::from_survey(&survey).unwrap();
    let calibration = calibrate(&input, &CalibrationConfig::default(), &|_| {}).unwrap();
    let truth = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let joint = compare(&calibration.joint, &truth);
    let paper = compare(&calibration.paper, &truth);
    eprintln!("joint {joint:?}\npaper {paper:?}");
    // Joint refinement at half the paper's focal length against the paper's table (section 2.3,
    // at full size: 0.0252°, 0.093°, 0.138°, 0.618°): the README's claim of at least 5x better
    // on each, or 3x the worst of five scene seeds where that is tighter. Measured at 512 px,
    // scene seeds 1-5 (this test runs seed 1; the RANSAC seed changes nothing at this size):
    // rotation axis 0.0037 / 0.0037 / 0.0013 / 0.0046 / 0.0031°, rotation angle 0.0009 /
    // 0.0002 / 0.0057 / 0.0110 / 0.0006°, tilt axis 0.0021 / 0.0090 / 0.0023 / 0.0089 /
    // 0.0042°, pan axis 0.0116 / 0.0085 / 0.0124 / 0.0075 / 0.0221°.
    let at_most = [
        ("rotation axis", joint.rotation_axis_deg, 0.0252 / 5.0),
        ("rotation angle", joint.rotation_angle_deg, 0.093 / 5.0),
        ("tilt axis", joint.tilt_axis_deg, 3.0 * 0.0090),
        ("pan axis", joint.pan_axis_deg, 3.0 * 0.0221),
    ];
    for (what, error, bound) in at_most {
        assert!(
            error < bound,
            "joint {what} {error:.5}° over {bound:.5}°: {joint:?}"
        );
    }
    // With the encoder readings taken as exact, freeing the relative pose bends it to absorb
    // their errors: the default (readings corrected) must do better on the rotation.
    let mut as_read = CalibrationConfig::default();
    as_read.bundle.refine_encoders = false;
    let exact = compare(&calibrate(&input, &as_read, &|_| {}).unwrap().joint, &truth);
    eprintln!("encoders as read {exact:?}");
    assert!(
        joint.rotation_angle_deg + joint.rotation_axis_deg
            < exact.rotation_angle_deg + exact.rotation_axis_deg,
        "corrected {joint:?}, as read {exact:?}"
    );
    // The paper's method is coarser: within 3x the worst of the five seeds. Measured: rotation
    // axis 0.0011 / 0.0100 / 0.0021 / 0.0043 / 0.0100°, angle 0.0032 / 0.0036 / 0.0016 / 0.0053 /
    // 0.0139°, tilt axis 0.040 / 0.112 / 0.041 / 0.053 / 0.054°, pan axis 0.013 / 0.038 / 0.040 /
    // 0.024 / 0.060°.
    let at_most = [
        ("rotation axis", paper.rotation_axis_deg, 3.0 * 0.0100),
        ("rotation angle", paper.rotation_angle_deg, 3.0 * 0.0139),
        ("tilt axis", paper.tilt_axis_deg, 3.0 * 0.112),
        ("pan axis", paper.pan_axis_deg, 3.0 * 0.060),
    ];
    for (what, error, bound) in at_most {
        assert!(
            error < bound,
            "paper's method {what} {error:.5}° over {bound:.5}°: {paper:?}"
        );
    }
    // The file written round-trips and carries the residuals.
    let out = dir.path().join("calib.json");
    CalibrationFile::from_model(
        &calibration.joint,
        vision::calib::report::residuals(&calibration),
    )
    .save(&out)
    .unwrap();
    let back = HeadModel::load(&out).unwrap();
    let round_trip = compare(&back, &calibration.joint);
    for (what, error) in [
        ("rotation axis", round_trip.rotation_axis_deg),
        ("rotation angle", round_trip.rotation_angle_deg),
        ("tilt axis", round_trip.tilt_axis_deg),
        ("pan axis", round_trip.pan_axis_deg),
        ("baseline direction", round_trip.baseline_direction_deg),
    ] {
        assert!(error < 1e-6, "{what} changed by {error}° through the file");
    }
}

#[test]
fn survey_with_a_missing_image_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = Scene::preset("calibration").unwrap().with_image_size(128);
    scene.survey.pairs_deg = Some(vec![[0.0, 14.0], [0.0, 24.0]]);
    render(&scene, dir.path());
    let survey: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("survey.json")).unwrap())
            .unwrap();
    let name = survey["pairs"][1]["left"].as_str().unwrap().to_owned();
    std::fs::remove_file(dir.path().join(&name)).unwrap();
    let message = run(dir.path()).expect_err("must fail").to_string();
    assert!(message.contains(&name), "{message}");
}

#[test]
fn survey_of_one_ring_is_rejected_for_want_of_a_tilt_overlap() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = Scene::preset("calibration").unwrap().with_image_size(256);
    scene.survey.pairs_deg = Some(vec![[-12.0, 24.0], [0.0, 24.0], [12.0, 24.0]]);
    render(&scene, dir.path());
    match run(dir.path()) {
        Err(CalibrationError::NoOverlap(why)) => assert!(why.contains("tilt"), "{why}"),
        other => panic!("expected a missing-overlap error, got {other:?}"),
    }
}
