//! The DEM stage (paper section 3.2) on a small survey rendered by `sim-hw`, with the true
//! calibration, against the simulator's true terrain: RMSE per range band, completeness over the
//! footprint of the pairs, and the share of cells off by more than 3σ.
//!
//! Images are 384 × 384 (0.375 of the paper's 1024, so the focal length and the disparity per
//! metre of depth are 0.375 of the paper's and stereo height errors about 2.7 times larger); the
//! tolerances below are the full-size targets scaled by that factor, with margin for the
//! 5 cm cells (relief finer than a cell is not resolved).
#![cfg(feature = "sim")]

use std::path::Path;

use ground::dem::{DemParams, DemResult, build_dem};
use ground::dem_raster::ElevationMap;
use ground::geotiff::read_dem;
use ground::head::HeadModel;
use ground::survey::Survey;
use nalgebra::Point3;
use sim_hw::{Scene, SurveyPlan, World, write_survey};

const SIZE: u32 = 384;
const CELL_M: f64 = 0.05;
const HALF_EXTENT_M: f64 = 21.0;
const BANDS: [(f64, f64); 3] = [(2.0, 5.0), (5.0, 10.0), (10.0, 20.0)];

fn render(dir: &Path) {
    let mut scene = Scene::preset("default").unwrap().with_image_size(SIZE);
    scene.survey.pan_min_deg = -12.0;
    scene.survey.pan_max_deg = 12.0;
    render_scene(&scene, dir);
}

fn render_scene(scene: &Scene, dir: &Path) {
    let scene = scene.clone();
    let world = World::new(&scene).expect("world");
    write_survey(dir, &world, &SurveyPlan::from_scene(&scene), 0.025).expect("survey");
}

/// Per band: (RMSE m, completeness, share beyond 3σ, filled cells, footprint cells, median σ).
#[derive(Debug)]
struct BandFigures {
    band: (f64, f64),
    rmse_m: f64,
    completeness: f64,
    beyond_3_sigma: f64,
    filled: usize,
    footprint: usize,
    median_sigma_m: f64,
}

fn in_footprint(model: &HeadModel, survey: &Survey, p: &Point3<f64>) -> bool {
    survey.pairs().iter().any(|pair| {
        let inside =
            |q: Option<nalgebra::Point2<f64>>| q.is_some_and(|q| model.camera.contains(&q));
        inside(model.project_left(pair.pan_rad, pair.tilt_rad, p))
            && inside(model.project_right(pair.pan_rad, pair.tilt_rad, p))
    })
}

fn figures(
    result: &DemResult,
    truth: &ElevationMap,
    model: &HeadModel,
    survey: &Survey,
) -> Vec<BandFigures> {
    let grid = *result.dem.grid();
    BANDS
        .iter()
        .map(|&band| {
            let (mut se, mut filled, mut footprint, mut beyond) = (0.0, 0usize, 0usize, 0usize);
            let mut sigmas = Vec::new();
            let mut ratios = Vec::new();
            for row in 0..grid.height {
                for col in 0..grid.width {
                    let (x, y) = grid.cell_centre(col, row);
                    let r = x.hypot(y);
                    if r < band.0 || r >= band.1 {
                        continue;
                    }
                    let z_true = truth.height_bilinear(x, y);
                    if !z_true.is_finite() {
                        continue;
                    }
                    let seen = in_footprint(model, survey, &Point3::new(x, y, z_true));
                    let z = f64::from(result.dem.height(col, row).unwrap());
                    if seen {
                        footprint += 1;
                    }
                    if z.is_finite() && seen {
                        filled += 1;
                        let e = z - z_true;
                        se += e * e;
                        let s = f64::from(result.sigma.height(col, row).unwrap());
                        sigmas.push(s);
                        ratios.push(e.abs() / s);
                        if e.abs() > 3.0 * s {
                            beyond += 1;
                        }
                    }
                }
            }
            sigmas.sort_by(f64::total_cmp);
            ratios.sort_by(f64::total_cmp);
            let q = |f: f64| {
                ratios
                    .get((f * ratios.len() as f64) as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            eprintln!(
                "band {band:?}: |e|/σ quantiles 50% {:.2} 90% {:.2} 99% {:.2}",
                q(0.5),
                q(0.9),
                q(0.99)
            );
            BandFigures {
                band,
                rmse_m: (se / filled.max(1) as f64).sqrt(),
                completeness: filled as f64 / footprint.max(1) as f64,
                beyond_3_sigma: beyond as f64 / filled.max(1) as f64,
                filled,
                footprint,
                median_sigma_m: sigmas.get(sigmas.len() / 2).copied().unwrap_or(f64::NAN),
            }
        })
        .collect()
}

#[test]
fn dem_at_384_px_meets_scaled_rmse_completeness_and_3_sigma_per_range_band() {
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    render(dir.path());
    let t_render = t0.elapsed();
    let survey = Survey::load(dir.path()).unwrap();
    let model = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let truth = read_dem(&dir.path().join("truth_dem.tif")).unwrap();
    let params = DemParams::around_head(HALF_EXTENT_M, CELL_M).unwrap();
    let t1 = std::time::Instant::now();
    let result = build_dem(&survey, &model, &params).expect("dem");
    let t_dem = t1.elapsed();
    eprintln!(
        "{} pairs, render {t_render:?}, DEM {t_dem:?}\n{:#?}",
        survey.pairs().len(),
        result.pairs
    );
    // Every pair looks forward (pan within ±12°), so nothing behind the head is seen.
    let grid = *result.dem.grid();
    let behind_filled = (0..grid.height)
        .flat_map(|row| (0..grid.width).map(move |col| (col, row)))
        .filter(|&(col, row)| grid.cell_centre(col, row).0 < -1.0)
        .filter(|&(col, row)| result.dem.height(col, row).is_some_and(f32::is_finite))
        .count();
    assert_eq!(behind_filled, 0, "cells behind the head are filled");
    let figures = figures(&result, &truth, &model, &survey);
    for f in &figures {
        eprintln!("{f:?}");
    }
    // Per band: (RMSE m, completeness, share beyond 3σ). The full-size RMSE targets
    // (1, 3, 10 cm) scaled by 1024 / 384 are 2.7, 8 and 27 cm; the limits here are tighter, about
    // twice what this build measures (0.75, 1.1, 2.5 cm), so a regression shows. The far band's
    // sigma is known to be optimistic (median |error| / σ ≈ 1.1 instead of 0.67): matching
    // windows smooth relief over a long, foreshortened ground footprint, which the sigma model
    // does not include, so its 3σ limit is looser.
    let limits = [(0.015, 0.93, 0.05), (0.025, 0.95, 0.05), (0.05, 0.90, 0.15)];
    for (f, (rmse, completeness, beyond)) in figures.iter().zip(limits) {
        assert!(f.rmse_m <= rmse, "{f:?}");
        assert!(f.completeness >= completeness, "{f:?}");
        assert!(f.beyond_3_sigma <= beyond, "{f:?}");
        assert!(
            f.filled > 1000 && f.filled <= f.footprint,
            "band {:?}: {f:?}",
            f.band
        );
        assert!(f.median_sigma_m > 0.0, "{f:?}");
    }
}

#[test]
fn dem_parameters_with_a_non_positive_cell_are_rejected_naming_the_cell() {
    let message = DemParams::around_head(10.0, 0.0)
        .expect_err("zero cell")
        .to_string();
    assert!(message.contains("cell 0 m"), "{message}");
    let mut params = DemParams::around_head(10.0, 0.05).unwrap();
    params.relief_m = (0.5, -0.5);
    let dir = tempfile::tempdir().unwrap();
    let mut scene = Scene::preset("default").unwrap().with_image_size(64);
    scene.survey.pairs_deg = Some(vec![[0.0, 20.0]]);
    let world = World::new(&scene).expect("world");
    write_survey(dir.path(), &world, &SurveyPlan::from_scene(&scene), 0.5).expect("survey");
    let survey = Survey::load(dir.path()).unwrap();
    let model = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let message = build_dem(&survey, &model, &params)
        .expect_err("inverted relief band")
        .to_string();
    assert!(message.contains("relief (0.5, -0.5)"), "{message}");
}

/// The full-size default survey (1024², every ring and segment): figures and time of the whole
/// DEM, against the targets. Heavy (minutes on the shared 2-core machine): run by hand,
/// `cargo test --release -p ground --test dem_small_survey -- --ignored --nocapture`.
#[test]
#[ignore]
fn dem_of_the_full_size_default_survey_figures_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    render_scene(&Scene::preset("default").unwrap(), dir.path());
    let t_render = t0.elapsed();
    let survey = Survey::load(dir.path()).unwrap();
    let model = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let truth = read_dem(&dir.path().join("truth_dem.tif")).unwrap();
    let params = DemParams::around_head(HALF_EXTENT_M, CELL_M).unwrap();
    let t1 = std::time::Instant::now();
    let result = build_dem(&survey, &model, &params).expect("dem");
    let t_dem = t1.elapsed();
    eprintln!(
        "{} pairs, render {t_render:?}, DEM {t_dem:?}",
        survey.pairs().len()
    );
    let figures = figures(&result, &truth, &model, &survey);
    for f in &figures {
        eprintln!("{f:?}");
    }
    for (f, rmse) in figures.iter().zip([0.01, 0.03, 0.10]) {
        assert!(f.rmse_m <= rmse && f.completeness >= 0.95, "{f:?}");
    }
    assert!(t_dem.as_secs_f64() < 60.0, "DEM took {t_dem:?}");
}
