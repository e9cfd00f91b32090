//! The whole mission at reduced image size, as `ground demo` runs it: survey over the emulated
//! link, downlink into the archive, survey directory exported from the archive, calibration
//! from the downlinked images, DEM from that survey and calibration, a plan to each point of
//! reference, path uplink and execution by the lander on sim-hw, and the executed track against
//! the plan — each judged against the simulator's truth.
//!
//! Images are 384 × 384, 3/8 of the paper's 1024: the focal length is 944 px instead of 2517,
//! so stereo height errors are about 2.7× the full-size ones and the lander's LED fix is about
//! 2.7× coarser. The tolerances were set for 256 px (4×) and are kept. At 256 px the 5 cm DEM's
//! height noise made spurious steps that blocked a leg in 5 of 7 runs (measured 2026-12-13);
//! at 384 px 8 of 8 runs passed, in 21–27 s each.

use ground::demo::DemoArgs;

#[test]
fn whole_mission_at_384_px_surveys_calibrates_maps_plans_and_drives_to_each_por_within_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let args = DemoArgs {
        out: dir.path().to_path_buf(),
        image_size: 384,
        speedup: 1000.0,
        dem_cell: 0.05,
        max_pairs: None,
        console: None,
        operator: false,
    };
    let report = args.run().expect("mission runs");
    assert!(
        report.stages_not_run.is_empty(),
        "{:?}",
        report.stages_not_run
    );

    // Downlink.
    assert!(
        report.pairs >= 20,
        "the default survey plan: {} pairs",
        report.pairs
    );
    assert_eq!(report.images, 2 * report.pairs);
    assert!(report.images_byte_identical);
    // The default link loses 1 % of frames and flips 1e-6 of bits: most bytes are still useful.
    assert!(report.link.useful_share > 0.85, "{:?}", report.link);

    // Calibration from the downlinked images against the true head.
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

    // DEM against the true terrain, per band (full-size targets 1, 3, 10 cm RMSE; here about
    // 4× those, tighter where this build does better: measured 0.8–2.2, 2.0–3.9, 4.8–7.3 cm).
    let dem = report.dem.as_ref().expect("DEM built");
    let limits = [(0.04, 0.90), (0.08, 0.90), (0.15, 0.70)];
    assert_eq!(dem.bands.len(), limits.len());
    for (band, (rmse, completeness)) in dem.bands.iter().zip(limits) {
        assert!(band.footprint_cells > 1000, "{band:?}");
        assert!(band.rmse_m <= rmse, "{band:?}");
        assert!(band.completeness >= completeness, "{band:?}");
    }

    // Traverse: the start fix, every leg planned, executed to its end and compared.
    let t = report.traverse.as_ref().expect("traverse ran");
    let start_error =
        (t.start_fix.x_m - t.start_truth.x_m).hypot(t.start_fix.y_m - t.start_truth.y_m);
    assert!(
        start_error < 0.08,
        "start fix {start_error} m from the truth"
    );
    assert_eq!(t.legs.len(), 2, "{t:?}");
    assert!(t.stopped.is_none(), "{:?}", t.stopped);
    for leg in &t.legs {
        assert_eq!(leg.outcome, "Completed", "{leg:?}");
        assert!(leg.length_m > 0.5 && leg.cost.is_finite(), "{leg:?}");
        assert!(
            leg.waypoints >= 2 && leg.waypoints <= leg.planned_poses,
            "{leg:?}"
        );
        assert!(leg.fixes >= 2, "{leg:?}");
        // By its own fixes the rover kept to the plan and stopped on the goal (the lander's
        // arrival tolerance is 2 cm) ...
        let by_fix = leg.deviation_fixes.expect("fixes came down");
        assert!(by_fix.max_m < 0.05, "{leg:?}");
        assert!(leg.final_error_fix_m.unwrap() < 0.03, "{leg:?}");
        // ... and in truth within what the 256 px fix can see (measured ≤ 5.6 cm off track,
        // ≤ 7.9 cm from the goal).
        let truth = leg.deviation_truth.expect("true track recorded");
        assert!(truth.max_m < 0.12 && truth.mean_m < 0.08, "{leg:?}");
        assert!(leg.final_error_truth_m.unwrap() < 0.15, "{leg:?}");
        // The leg ends over its POR (on it, or within the 15 cm the planner may move the goal
        // when the rover cannot stand exactly there, plus the lattice's cell).
        let por_miss = (leg.goal.x_m - leg.por_m.0).hypot(leg.goal.y_m - leg.por_m.1);
        assert!(por_miss < 0.2, "{leg:?}");
    }
    // Consecutive legs join.
    let (a, b) = (&t.legs[0], &t.legs[1]);
    assert!((a.goal.x_m - b.start.x_m).hypot(a.goal.y_m - b.start.y_m) < 1e-9);

    for file in [
        "report.json",
        "report.md",
        "calibration.json",
        "survey/survey.json",
        "products/dem.tif",
        "products/ortho.png",
        "products/mesh.glb",
        "products/path_leg1.json",
        "products/path_leg2.json",
        "products/path_leg1_hillshade.png",
    ] {
        assert!(dir.path().join(file).is_file(), "{file} written");
    }
    formats::survey::Survey::load(&dir.path().join("survey")).expect("exported survey loads");
    planning::path_file::PathFile::read(&dir.path().join("products/path_leg1.json"))
        .expect("path file reads");
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(!md.contains("Not run"), "{md}");
}
