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
fn paper_preset_at_512_recovers_rotation_and_axes_within_hundredths_of_a_degree() {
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
    // Joint refinement at half the paper's focal length (the paper's figures at full size:
    // 0.025°, 0.093°, 0.138°, 0.618°).
    assert!(joint.rotation_axis_deg < 0.02, "{joint:?}");
    assert!(joint.rotation_angle_deg < 0.02, "{joint:?}");
    assert!(joint.tilt_axis_deg < 0.02, "{joint:?}");
    assert!(joint.pan_axis_deg < 0.04, "{joint:?}");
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
    // The paper's method is coarser but must land within 2°.
    assert!(
        paper.tilt_axis_deg < 2.0 && paper.pan_axis_deg < 2.0,
        "{paper:?}"
    );
    // The file written round-trips and carries the residuals.
    let out = dir.path().join("calib.json");
    CalibrationFile::from_model(
        &calibration.joint,
        vision::calib::report::residuals(&calibration),
    )
    .save(&out)
    .unwrap();
    let back = HeadModel::load(&out).unwrap();
    assert!(compare(&back, &calibration.joint).pan_axis_deg < 1e-9);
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
