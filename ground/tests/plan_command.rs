//! `ground plan` end to end on a DEM file, and its errors for a start or goal that is unseen,
//! impassable or out of tether reach, and for a goal that cannot be reached.

use formats::dem_raster::{ElevationMap, GridGeometry};
use formats::geotiff::write_dem;
use ground::cli::plan::{PlanArgs, run};
use planning::path_file::{PATH_FORMAT, PathFile};
use planning::{PlanError, PlanarPose, Planner, PlannerConfig, SearchMode};

/// 4 × 4 m of gentle ground at 2 cm; an unseen patch, a steep mound, a walled-in pit.
fn site() -> ElevationMap {
    let g = GridGeometry::new(1.0, -2.0, 0.02, 200, 200).unwrap();
    let mut dem = ElevationMap::filled(g, 0.0);
    for row in 0..200 {
        for col in 0..200 {
            let (x, y) = g.cell_centre(col, row);
            let z = &mut dem.heights_mut()[row * 200 + col];
            *z = (0.02 * (x * 1.3).sin() + 0.015 * (y * 0.9).cos()) as f32;
            if (x - 2.0).hypot(y - 1.2) < 0.3 {
                *z = f32::NAN;
            }
            if (x - 4.0).hypot(y - 1.2) < 0.5 {
                *z += (0.8 * (0.5 - (x - 4.0).hypot(y - 1.2))) as f32;
            }
            let r = (x - 4.0).hypot(y + 1.2);
            if (0.45..0.55).contains(&r) {
                *z += 0.3;
            }
        }
    }
    dem
}

fn pose(x: f64, y: f64, heading: f64) -> PlanarPose {
    PlanarPose { x, y, heading }
}

#[test]
fn plan_command_writes_a_simulated_path_and_the_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    write_dem(&tif, &site()).unwrap();
    let out = dir.path().join("path.json");
    let args = PlanArgs {
        dem: tif,
        start: "1.5,-1.5,0".parse().unwrap(),
        goal: "4.5,0.2,90d".parse().unwrap(),
        out: out.clone(),
        config: None,
        full_resolution: false,
        tether_m: None,
    };
    let summary = run(&args).unwrap();
    let file = PathFile::read(&out).unwrap();
    assert_eq!(file.format, PATH_FORMAT);
    let (first, last) = (file.poses.first().unwrap(), file.poses.last().unwrap());
    // The lattice snaps to the 2 cm cell centre and the nearest of 16 headings.
    assert!((first.x - 1.5).abs() <= 0.011 && (first.y + 1.5).abs() <= 0.011);
    assert!((last.x - 4.5).abs() <= 0.011 && (last.y - 0.2).abs() <= 0.011);
    assert!((last.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    assert!(file.poses.iter().all(|p| p.attitude.is_some()));
    let straight = (3.0f64).hypot(1.7);
    assert!(
        file.length_m >= straight - 0.02 && file.length_m < 1.5 * straight,
        "{}",
        file.length_m
    );
    assert!(dir.path().join("path_cost.png").exists());
    assert!(dir.path().join("path_hillshade.png").exists());
    assert_eq!(summary.written.len(), 3);
}

#[test]
fn plan_refuses_unseen_impassable_out_of_reach_and_unreachable_goals() {
    let dem = site();
    let planner = Planner::new(&dem, PlannerConfig::default());
    let start = pose(1.5, -1.5, 0.0);
    let err = |goal| {
        planner
            .plan(start, goal, SearchMode::Hierarchical)
            .unwrap_err()
    };
    assert!(matches!(
        err(pose(2.0, 1.2, 0.0)),
        PlanError::Unseen { which: "goal", .. }
    ));
    assert!(matches!(
        planner.plan(pose(2.0, 1.2, 0.0), start, SearchMode::Hierarchical),
        Err(PlanError::Unseen { which: "start", .. })
    ));
    match err(pose(4.25, 1.2, 0.0)) {
        PlanError::Impassable {
            which: "goal",
            reasons,
            ..
        } => assert!(reasons.contains("slope"), "{reasons}"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(err(pose(4.0, -1.2, 0.0)), PlanError::Unreachable));
    assert!(matches!(
        err(pose(9.0, 0.0, 0.0)),
        PlanError::OutsideMap { which: "goal", .. }
    ));
    let short = PlannerConfig {
        tether: planning::rover::TetherModel {
            length_m: 2.5,
            ..Default::default()
        },
        ..Default::default()
    };
    let tethered = Planner::new(&dem, short);
    // 1.92 m of tether is out at the start (the anchor is at (0.3, 0)), leaving 0.58 m: a goal
    // 1.1 m away is out of reach.
    assert!(matches!(
        tethered.plan(start, pose(2.5, -1.0, 0.0), SearchMode::Hierarchical),
        Err(PlanError::BeyondTetherReach { .. })
    ));
}
