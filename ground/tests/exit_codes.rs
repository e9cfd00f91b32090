//! The `ground` binary's exit status: 2 with a usage error naming the argument for a malformed
//! pose, 3 when the planner finds no path, 4 when the DEM file is missing (its OS error printed
//! once).

use std::process::Command;

use formats::dem_raster::{ElevationMap, GridGeometry};
use formats::geotiff::write_dem;

fn ground() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ground"))
}

/// 4 × 4 m of flat ground at 2 cm with a ring wall 0.3 m high around (4, -1.2).
fn walled_pit() -> ElevationMap {
    let g = GridGeometry::new(1.0, -2.0, 0.02, 200, 200).unwrap();
    let mut dem = ElevationMap::filled(g, 0.0);
    for row in 0..200 {
        for col in 0..200 {
            let (x, y) = g.cell_centre(col, row);
            if (0.45..0.55).contains(&(x - 4.0).hypot(y + 1.2)) {
                dem.heights_mut()[row * 200 + col] = 0.3;
            }
        }
    }
    dem
}

#[test]
fn a_malformed_pose_is_a_usage_error_naming_the_argument() {
    let out = ground()
        .args([
            "plan",
            "--dem",
            "missing.tif",
            "--start",
            "1,2",
            "--goal",
            "1,2,0",
        ])
        .args(["--out", "p.json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--start"), "{stderr}");
    assert!(stderr.contains("try '--help'"), "{stderr}");
}

#[test]
fn an_unreachable_goal_exits_with_the_no_path_status() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("dem.tif");
    write_dem(&tif, &walled_pit()).unwrap();
    let out = ground()
        .arg("plan")
        .arg("--dem")
        .arg(&tif)
        .args(["--start", "1.5,-1.5,0", "--goal", "4,-1.2,0", "--out"])
        .arg(dir.path().join("path.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("cannot be reached"), "{stderr}");
}

#[test]
fn a_missing_dem_exits_with_the_io_status() {
    let dir = tempfile::tempdir().unwrap();
    let out = ground()
        .arg("plan")
        .arg("--dem")
        .arg(dir.path().join("missing.tif"))
        .args(["--start", "1.5,-1.5,0", "--goal", "2,-1.2,0", "--out"])
        .arg(dir.path().join("path.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("missing.tif"), "{stderr}");
    // The OS error is printed once, as the cause, not also inside the DEM error's message.
    assert_eq!(stderr.matches("os error").count(), 1, "{stderr}");
}

#[test]
fn help_documents_the_exit_status() {
    let out = ground().arg("--help").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0));
    assert!(stdout.contains("3  no path found"), "{stdout}");
}
