//! The whole mission at reduced image size, as `ground demo` runs it: survey over the emulated
//! link, downlink into the archive, survey directory exported from the archive, calibration
//! from the downlinked images, DEM from that survey and calibration, a plan to each point of
//! reference, path uplink and execution by the lander on sim-hw, and the executed track against
//! the plan — each judged against the simulator's truth.
//!
//! Images are 384 × 384, 3/8 of the paper's 1024: the focal length is 944 px instead of 2517,
//! so stereo height errors are about 2.7× the full-size ones and the lander's LED fix is about
//! 2.7× coarser. The bounds are 3× the worst of three runs at 384 px (2026-12-24, issue 21; the
//! figures beside each). The runs differ: the downlinked images themselves differ from run to
//! run (the MISSION survey digest printed below), because the simulated lander is paced by the
//! wall clock, so the pan-tilt settles and the cameras capture at different simulated instants.
//! At 256 px, 4 of 5 runs passed (2026-12-24); the fifth failed in calibration ("none of the 20
//! ring-to-ring pairs shares enough features to measure a tilt motion"), not on the DEM steps
//! that blocked a leg in 5 of 7 runs on 2026-12-13; so the test stays at 384 px until the
//! lander runs on virtual time (issue 21 item 4). `MISSION_SIZE=256` reruns it at 256 px.

use ground::demo::DemoArgs;
use ground::demo::report::DemoReport;

#[test]
fn whole_mission_at_384_px_surveys_calibrates_maps_plans_and_drives_to_each_por_within_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let args = DemoArgs {
        out: dir.path().to_path_buf(),
        image_size: std::env::var("MISSION_SIZE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(384),
        speedup: 1000.0,
        dem_cell: 0.05,
        max_pairs: None,
        console: None,
        operator: false,
    };
    let report = args.run().expect("mission runs");
    print_figures(&report, dir.path());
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
    // Measured: tilt axis 0.0027 / 0.0088 / 0.0031°, pan axis 0.0302 / 0.0151 / 0.0007°,
    // baseline 0.0076 / 0.0057 / 0.0044° (were bounded at 0.5°).
    let joint = report.calibration_joint.expect("calibration ran");
    assert!(
        joint.tilt_axis_deg < 0.027 && joint.pan_axis_deg < 0.091,
        "{joint:?}"
    );
    assert!(joint.baseline_direction_deg < 0.023, "{joint:?}");
    let uplink = report
        .stages
        .iter()
        .find(|s| s.name == "uplink-calibration")
        .expect("calibration uplinked");
    assert!(
        uplink.outcome == "lander answered accepted",
        "{}",
        uplink.outcome
    );

    // DEM against the true terrain, per band (full-size targets 1, 3, 10 cm RMSE). Measured RMSE
    // 0.71 / 0.66 / 0.70, 1.40 / 1.42 / 1.53, 3.06 / 3.14 / 3.36 cm, completeness 0.992 / 0.993
    // / 0.994, 0.993 / 0.992 / 0.991, 0.895 / 0.892 / 0.879 (were 4 / 8 / 15 cm, 0.9 / 0.9 / 0.7).
    let dem = report.dem.as_ref().expect("DEM built");
    // Completeness bounds at 1 − 3 × the worst run's missing share (band 1 and 2 capped at the
    // 0.97 set before; band 3: 1 − 3 × 0.121).
    let limits = [(0.021, 0.97), (0.046, 0.97), (0.10, 0.64)];
    assert_eq!(dem.bands.len(), limits.len());
    for (band, (rmse, completeness)) in dem.bands.iter().zip(limits) {
        assert!(band.footprint_cells > 1000, "{band:?}");
        assert!(band.rmse_m <= rmse, "{band:?}");
        assert!(band.completeness >= completeness, "{band:?}");
    }

    check_traverse(&report);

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

/// Prints the figures the bounds are set from, one line per run (`--nocapture`), and a digest of
/// the downlinked survey's images (run-to-run differences come from the images or not).
fn print_figures(report: &DemoReport, out: &std::path::Path) {
    let mut digest = std::collections::hash_map::DefaultHasher::new();
    let mut names: Vec<_> = std::fs::read_dir(out.join("survey"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    names.sort();
    for name in &names {
        std::hash::Hash::hash(&std::fs::read(name).unwrap(), &mut digest);
    }
    eprintln!(
        "MISSION survey digest {:016x} over {} images",
        std::hash::Hasher::finish(&digest),
        names.len()
    );
    if let Some(j) = &report.calibration_joint {
        eprintln!(
            "MISSION calibration: tilt axis {:.4}°, pan axis {:.4}°, baseline {:.4}°",
            j.tilt_axis_deg, j.pan_axis_deg, j.baseline_direction_deg
        );
    }
    if let Some(dem) = &report.dem {
        for b in &dem.bands {
            eprintln!(
                "MISSION DEM band: rmse {:.4} m, completeness {:.3}",
                b.rmse_m, b.completeness
            );
        }
    }
    if let Some(t) = &report.traverse {
        eprintln!(
            "MISSION start fix error {:.4} m; stopped {:?}",
            (t.start_fix.x_m - t.start_truth.x_m).hypot(t.start_fix.y_m - t.start_truth.y_m),
            t.stopped
        );
        for leg in &t.legs {
            eprintln!(
                "MISSION leg {}: fixes max {:?} final {:?}; truth max/mean {:?} final {:?}",
                leg.outcome,
                leg.deviation_fixes.map(|d| d.max_m),
                leg.final_error_fix_m,
                leg.deviation_truth.map(|d| (d.max_m, d.mean_m)),
                leg.final_error_truth_m
            );
        }
    }
}

/// The traverse: the start fix, every leg planned, executed to its end and compared.
fn check_traverse(report: &DemoReport) {
    let t = report.traverse.as_ref().expect("traverse ran");
    let start_error =
        (t.start_fix.x_m - t.start_truth.x_m).hypot(t.start_fix.y_m - t.start_truth.y_m);
    // Measured 1.8 / 2.1 / 4.5 mm (was 8 cm).
    assert!(
        start_error < 0.0135,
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
        // ... and in truth within what the 384 px fix can see. Measured, legs 1 / 2 of three
        // runs: off track at most 3.35 / 1.13, 3.35 / 0.99, 3.35 / 1.79 cm, mean 0.74 / 0.46,
        // 1.56 / 0.70, 1.68 / 0.74 cm; from the goal 0.02 / 0.26, 1.14 / 1.65, 0.49 / 1.94 cm
        // (were 12, 8 and 15 cm).
        let truth = leg.deviation_truth.expect("true track recorded");
        assert!(truth.max_m < 0.10 && truth.mean_m < 0.05, "{leg:?}");
        assert!(leg.final_error_truth_m.unwrap() < 0.058, "{leg:?}");
        // The leg ends over its POR (on it, or within the 15 cm the planner may move the goal
        // when the rover cannot stand exactly there, plus the lattice's cell).
        let por_miss = (leg.goal.x_m - leg.por_m.0).hypot(leg.goal.y_m - leg.por_m.1);
        assert!(por_miss < 0.2, "{leg:?}");
    }
    // Consecutive legs join.
    let (a, b) = (&t.legs[0], &t.legs[1]);
    assert!((a.goal.x_m - b.start.x_m).hypot(a.goal.y_m - b.start.y_m) < 1e-9);
}
