//! `ground dem` end to end on a small rendered survey: every product is written, the DEM reads
//! back from its GeoTIFF with the grid asked for, and its heights agree with the simulator's true
//! terrain.

use std::path::Path;

use formats::dem_raster::ElevationMap;
use formats::geotiff::read_dem;
use ground::cli::dem::DemArgs;
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::dem::Construction;

#[test]
fn dem_command_writes_every_product_and_matches_truth_within_5_cm() {
    let survey_dir = render_survey();
    let out = tempfile::tempdir().unwrap();
    let args = DemArgs {
        survey: survey_dir.path().to_path_buf(),
        calib: survey_dir.path().join("truth.json"),
        cell: 0.1,
        half_extent: 12.0,
        construction: Construction::default(),
        no_shadow_pass: false,
        shadow_crest_slope: None,
        shadow_crest_free: None,
        out: out.path().to_path_buf(),
    };
    let summary = args.run().expect("ground dem runs");
    assert_products_written(out.path(), survey_dir.path(), &summary);

    let dem = read_dem(&out.path().join("dem.tif")).expect("dem.tif reads back");
    let grid = dem.grid();
    assert_eq!((grid.width, grid.height), (240, 240));
    assert!((grid.cell_m - 0.1).abs() < 1e-9 && (grid.x_min + 12.0).abs() < 1e-9);

    assert_heights_match_truth(&dem, survey_dir.path(), &summary);

    let sigma = assert_no_shadow_pass_keeps_heights(&args, &dem, out.path());

    assert_shadow_crest_flags(args, &dem, &sigma);
}

/// Renders the small survey the command runs on (256 px, pans ±12°) with its truth files.
fn render_survey() -> tempfile::TempDir {
    let survey_dir = tempfile::tempdir().unwrap();
    let mut scene = Scene::preset("default").unwrap().with_image_size(256);
    scene.survey.pan_min_deg = -12.0;
    scene.survey.pan_max_deg = 12.0;
    let world = World::new(&scene).expect("world");
    write_survey(
        survey_dir.path(),
        &world,
        &SurveyPlan::from_scene(&scene),
        0.025,
    )
    .expect("survey");
    survey_dir
}

/// Every product file, one disparity PNG per pair, the ranges file and a glTF mesh.
fn assert_products_written(out: &Path, survey_dir: &Path, summary: &str) {
    for file in [
        "dem.tif",
        "dem.json",
        "sigma.tif",
        "hillshade.png",
        "ortho.png",
        "mesh.glb",
    ] {
        assert!(out.join(file).is_file(), "{file} missing: {summary}");
    }
    let pairs = formats::survey::Survey::load(survey_dir)
        .unwrap()
        .pairs()
        .len();
    for k in 0..pairs {
        let png = out.join(format!("disparity/pair_{k}.png"));
        assert!(png.is_file(), "{} missing: {summary}", png.display());
    }
    assert!(out.join("disparity/ranges.json").is_file());
    let glb = std::fs::read(out.join("mesh.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
}

/// Heights against the true terrain at the cell centres, over the filled cells 2–12 m out.
fn assert_heights_match_truth(dem: &ElevationMap, survey_dir: &Path, summary: &str) {
    let grid = dem.grid();
    let truth = read_dem(&survey_dir.join("truth_dem.tif")).expect("truth DEM");
    let (mut sum_sq, mut n) = (0.0f64, 0usize);
    for row in 0..grid.height {
        for col in 0..grid.width {
            let (x, y) = grid.cell_centre(col, row);
            let range = x.hypot(y);
            let Some(h) = dem.height(col, row).filter(|h| h.is_finite()) else {
                continue;
            };
            let t = truth.height_bilinear(x, y);
            if !(2.0..12.0).contains(&range) || !t.is_finite() {
                continue;
            }
            sum_sq += (f64::from(h) - t).powi(2);
            n += 1;
        }
    }
    assert!(n > 2000, "only {n} filled cells 2–12 m out: {summary}");
    let rmse = (sum_sq / n as f64).sqrt();
    println!("ground dem at 256 px, 10 cm cells: {n} cells 2–12 m, RMSE {rmse:.4} m; {summary}");
    assert!(rmse < 0.05, "RMSE {rmse:.3} m over {n} cells");
}

/// `--no-shadow-pass`: the same heights; the shadow pass only ever raises σ, somewhere.
/// Returns the σ map of the run with the pass.
fn assert_no_shadow_pass_keeps_heights(
    args: &DemArgs,
    dem: &ElevationMap,
    out: &Path,
) -> ElevationMap {
    let grid = dem.grid();
    let plain = tempfile::tempdir().unwrap();
    DemArgs {
        no_shadow_pass: true,
        out: plain.path().to_path_buf(),
        ..args.clone()
    }
    .run()
    .expect("ground dem --no-shadow-pass runs");
    let plain_dem = read_dem(&plain.path().join("dem.tif")).unwrap();
    let sigma = read_dem(&out.join("sigma.tif")).unwrap();
    let plain_sigma = read_dem(&plain.path().join("sigma.tif")).unwrap();
    let (mut raised, mut filled) = (0usize, 0usize);
    for row in 0..grid.height {
        for col in 0..grid.width {
            let same = |a: Option<f32>, b: Option<f32>| a.map(f32::to_bits) == b.map(f32::to_bits);
            assert!(same(dem.height(col, row), plain_dem.height(col, row)));
            let (Some(s), Some(p)) = (sigma.height(col, row), plain_sigma.height(col, row)) else {
                continue;
            };
            if s.is_finite() && p.is_finite() {
                filled += 1;
                assert!(s >= p, "σ {s} below {p} without the pass at ({col}, {row})");
                raised += usize::from(s > p);
            }
        }
    }
    println!("shadow pass raised σ in {raised} of {filled} cells");
    assert!(raised > 0 && raised < filled, "{raised} of {filled}");
    sigma
}

/// `--shadow-crest-slope`: a negative slope is refused naming the flag; a positive one keeps
/// every height and σ at least the pass's without it (0).
fn assert_shadow_crest_flags(args: DemArgs, dem: &ElevationMap, sigma: &ElevationMap) {
    let grid = dem.grid();
    let message = DemArgs {
        shadow_crest_slope: Some(-0.1),
        ..args.clone()
    }
    .run()
    .expect_err("negative crest slope")
    .to_string();
    assert!(message.contains("--shadow-crest-slope -0.1"), "{message}");
    let message = DemArgs {
        shadow_crest_free: Some(f64::NAN),
        ..args.clone()
    }
    .run()
    .expect_err("NaN crest free zone")
    .to_string();
    assert!(message.contains("--shadow-crest-free NaN m"), "{message}");
    let steep = tempfile::tempdir().unwrap();
    DemArgs {
        shadow_crest_slope: Some(1.0),
        out: steep.path().to_path_buf(),
        ..args
    }
    .run()
    .expect("ground dem --shadow-crest-slope 1 runs");
    let steep_sigma = read_dem(&steep.path().join("sigma.tif")).unwrap();
    let steep_dem = read_dem(&steep.path().join("dem.tif")).unwrap();
    let mut steeper = 0usize;
    for row in 0..grid.height {
        for col in 0..grid.width {
            let bits = |h: Option<f32>| h.map(f32::to_bits);
            assert_eq!(bits(dem.height(col, row)), bits(steep_dem.height(col, row)));
            let (Some(s), Some(d)) = (steep_sigma.height(col, row), sigma.height(col, row)) else {
                continue;
            };
            if s.is_finite() && d.is_finite() {
                assert!(
                    s >= d,
                    "σ {s} below the pass's without the crest slope {d} at ({col}, {row})"
                );
                steeper += usize::from(s > d);
            }
        }
    }
    println!("crest slope 1 raised σ further in {steeper} cells");
    assert!(steeper > 0, "crest slope 1 changed no σ");
}
