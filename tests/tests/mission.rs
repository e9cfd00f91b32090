//! The whole mission at reduced image size, as `ground demo` runs it: survey over the emulated
//! link, downlink into the archive, survey directory exported from the archive, calibration
//! from the downlinked images judged against the simulator's truth, calibration uplinked.

use ground::demo::DemoArgs;

#[test]
fn whole_mission_at_256_px_downlinks_byte_identical_and_calibrates_within_half_a_degree() {
    let dir = tempfile::tempdir().unwrap();
    let args = DemoArgs {
        out: dir.path().to_path_buf(),
        image_size: 256,
        speedup: 200.0,
        max_pairs: None,
    };
    let report = args.run().expect("mission runs");
    assert!(
        report.pairs >= 20,
        "the default survey plan: {} pairs",
        report.pairs
    );
    assert_eq!(report.images, 2 * report.pairs);
    assert!(report.images_byte_identical);
    // The default link loses 1 % of frames and flips 1e-6 of bits: most bytes are still useful.
    assert!(report.link.useful_share > 0.85, "{:?}", report.link);
    let joint = report.calibration_joint.expect("calibration ran");
    assert!(
        joint.tilt_axis_deg < 0.5 && joint.pan_axis_deg < 0.5,
        "{joint:?}"
    );
    assert!(joint.baseline_direction_deg < 0.5, "{joint:?}");
    let uplink = report
        .stages
        .iter()
        .find(|s| s.name == "uplink-calibration")
        .expect("calibration uplinked");
    assert!(uplink.outcome.contains("Accepted"), "{}", uplink.outcome);
    for file in [
        "report.json",
        "report.md",
        "calibration.json",
        "survey/survey.json",
    ] {
        assert!(dir.path().join(file).is_file(), "{file} written");
    }
    ground::survey::Survey::load(&dir.path().join("survey")).expect("exported survey loads");
}
