use super::*;

#[test]
fn default_scene_round_trips_through_toml() {
    let text = Scene::default().to_toml().unwrap();
    assert_eq!(Scene::from_toml(&text).unwrap(), Scene::default());
    let cal = Scene::preset("calibration").unwrap();
    assert_eq!(Scene::from_toml(&cal.to_toml().unwrap()).unwrap(), cal);
}

#[test]
fn empty_file_is_the_default_scene() {
    assert_eq!(Scene::from_toml("").unwrap(), Scene::default());
}

#[test]
fn unknown_field_is_named_in_the_error() {
    let err = Scene::from_toml("[camera]\nwidht = 10\n").unwrap_err();
    assert!(err.to_string().contains("widht"), "{err}");
}

#[test]
fn out_of_range_field_is_named_in_the_error() {
    let err = Scene::from_toml("[link]\nloss = 1.5\n").unwrap_err();
    assert!(err.to_string().contains("link.loss"), "{err}");
    let err = Scene::from_toml("[camera]\nbits = 10\n").unwrap_err();
    assert!(err.to_string().contains("camera.bits"), "{err}");
}

#[test]
fn calibration_preset_has_ten_degree_vergence_and_nine_pairs() {
    let s = Scene::preset("calibration").unwrap();
    let half = (0.5 * s.head.baseline_m / s.head.vergence_distance_m).atan();
    assert!((2.0 * half.to_degrees() - 10.0).abs() < 1e-9);
    assert_eq!(s.survey.pairs_deg.as_ref().unwrap().len(), 9);
    assert!(Scene::preset("nope").is_err());
}
