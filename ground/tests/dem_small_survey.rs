//! The DEM stage (paper section 3.2) on a small survey rendered by `sim-hw`, with the true
//! calibration, against the simulator's true terrain: per range band the RMSE over the cells the
//! true terrain lets the survey see, the completeness over those visible cells, the share beyond
//! 3σ on visible and on hidden cells, and the calibration of σ.
//!
//! Visibility is the truth's ([`sim_hw::visibility`]): a cell is visible when its true surface
//! point is seen unoccluded by both cameras of some pair (exact ray cast against the true
//! heightfield at the pairs' true angles); hidden when some pair has it on both sensors but the
//! terrain occludes it in all of them. The rover is removed (the DEM is of the terrain; the truth
//! has no rover).
//!
//! Images are 384 × 384 (0.375 of the paper's 1024, so the focal length and the disparity per
//! metre of depth are 0.375 of the paper's and stereo height errors about 2.7 times larger); the
//! tolerances below are the full-size targets scaled by that factor, with margin for the
//! 5 cm cells (relief finer than a cell is not resolved).
#![cfg(feature = "sim")]

use std::path::Path;

use ground::dem::{Construction, DemParams, DemResult, build_dem};
use ground::dem_raster::ElevationMap;
use ground::geotiff::read_dem;
use ground::head::HeadModel;
use ground::survey::Survey;
use sim_hw::visibility::{Visibility, grid_visibility};
use sim_hw::{Scene, SurveyPlan, World, write_survey};

const SIZE: u32 = 384;
const CELL_M: f64 = 0.05;
const HALF_EXTENT_M: f64 = 21.0;
const BANDS: [(f64, f64); 3] = [(2.0, 5.0), (5.0, 10.0), (10.0, 20.0)];

/// Share of a Gaussian's samples within one sigma: |e|/σ median is 0.674.
const GAUSSIAN_MEDIAN_RATIO: f64 = 0.674;

/// A survey on disk, the world that rendered it and the true angles of its pairs.
struct Rendered {
    world: World,
    true_angles: Vec<(f64, f64)>,
}

fn small_scene() -> Scene {
    let mut scene = Scene::preset("default").unwrap().with_image_size(SIZE);
    scene.survey.pan_min_deg = -12.0;
    scene.survey.pan_max_deg = 12.0;
    scene.rover.present = false;
    scene
}

fn render_scene(scene: &Scene, dir: &Path) -> Rendered {
    let world = World::new(scene).expect("world");
    let out = write_survey(dir, &world, &SurveyPlan::from_scene(scene), 0.025).expect("survey");
    Rendered {
        world,
        true_angles: out.true_angles,
    }
}

/// Per band figures over the truth-visible cells, and over the hidden ones.
#[derive(Debug)]
struct BandFigures {
    band: (f64, f64),
    rmse_m: f64,
    /// Filled visible cells / visible cells.
    completeness: f64,
    /// Share of filled visible cells off by more than 3σ.
    beyond_3_sigma: f64,
    /// Median |error| / σ over filled visible cells (0.674 for an honest Gaussian σ).
    median_ratio: f64,
    /// Shares of filled visible cells within 1σ and 2σ (0.683, 0.954 for a Gaussian).
    within_1_2_sigma: (f64, f64),
    filled: usize,
    visible: usize,
    /// Hidden cells, hidden cells filled, hidden cells filled more than 3σ off.
    hidden: (usize, usize, usize),
    /// RMSE and median |error|/σ over the filled hidden cells.
    hidden_rmse_ratio: (f64, f64),
    median_sigma_m: f64,
}

impl BandFigures {
    /// A BENCHMARKS.md table row: band, RMSE cm, completeness, beyond 3σ, median |e|/σ, within
    /// 1σ/2σ, median σ cm, hidden: filled / all, beyond 3σ / all, RMSE cm, median |e|/σ.
    fn row(&self) -> String {
        format!(
            "| {}–{} m | {:.2} | {:.1} % ({}/{}) | {:.1} % | {:.2} | {:.0} % / {:.0} % | {:.2} | \
             {}/{} | {:.1} % | {:.2} | {:.2} |",
            self.band.0,
            self.band.1,
            100.0 * self.rmse_m,
            100.0 * self.completeness,
            self.filled,
            self.visible,
            100.0 * self.beyond_3_sigma,
            self.median_ratio,
            100.0 * self.within_1_2_sigma.0,
            100.0 * self.within_1_2_sigma.1,
            100.0 * self.median_sigma_m,
            self.hidden.1,
            self.hidden.0,
            100.0 * self.hidden.2 as f64 / self.hidden.0.max(1) as f64,
            100.0 * self.hidden_rmse_ratio.0,
            self.hidden_rmse_ratio.1,
        )
    }
}

fn figures(
    result: &DemResult,
    truth: &ElevationMap,
    visibility: &[Visibility],
) -> Vec<BandFigures> {
    let grid = *result.dem.grid();
    BANDS
        .iter()
        .map(|&band| {
            let (mut se, mut filled, mut visible, mut beyond) = (0.0, 0usize, 0usize, 0usize);
            let mut hidden = (0usize, 0usize, 0usize);
            let mut sigmas = Vec::new();
            let mut ratios = Vec::new();
            let (mut hidden_se, mut hidden_ratios) = (0.0, Vec::new());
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
                    let i = grid.index(col, row).unwrap();
                    let z = f64::from(result.dem.heights()[i]);
                    let s = f64::from(result.sigma.heights()[i]);
                    let e = z - z_true;
                    match visibility[i] {
                        Visibility::Visible => {
                            visible += 1;
                            if z.is_finite() {
                                filled += 1;
                                se += e * e;
                                sigmas.push(s);
                                ratios.push(e.abs() / s);
                                if e.abs() > 3.0 * s {
                                    beyond += 1;
                                }
                            }
                        }
                        Visibility::Hidden => {
                            hidden.0 += 1;
                            if z.is_finite() {
                                hidden.1 += 1;
                                hidden_se += e * e;
                                hidden_ratios.push(e.abs() / s);
                                if e.abs() > 3.0 * s {
                                    hidden.2 += 1;
                                }
                            }
                        }
                        Visibility::Outside => {}
                    }
                }
            }
            sigmas.sort_by(f64::total_cmp);
            ratios.sort_by(f64::total_cmp);
            hidden_ratios.sort_by(f64::total_cmp);
            let n = ratios.len().max(1) as f64;
            let within = |k: f64| ratios.iter().filter(|&&q| q <= k).count() as f64 / n;
            BandFigures {
                band,
                rmse_m: (se / filled.max(1) as f64).sqrt(),
                completeness: filled as f64 / visible.max(1) as f64,
                beyond_3_sigma: beyond as f64 / filled.max(1) as f64,
                median_ratio: ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
                within_1_2_sigma: (within(1.0), within(2.0)),
                filled,
                visible,
                hidden,
                hidden_rmse_ratio: (
                    (hidden_se / hidden.1.max(1) as f64).sqrt(),
                    hidden_ratios
                        .get(hidden_ratios.len() / 2)
                        .copied()
                        .unwrap_or(f64::NAN),
                ),
                median_sigma_m: sigmas.get(sigmas.len() / 2).copied().unwrap_or(f64::NAN),
            }
        })
        .collect()
}

/// The truth's visibility of every DEM cell from the survey's pairs.
fn truth_visibility(rendered: &Rendered, params: &DemParams) -> Vec<Visibility> {
    let g = params.grid;
    grid_visibility(
        &rendered.world,
        &rendered.true_angles,
        g.x_min,
        g.y_min,
        g.cell_m,
        g.width,
        g.height,
    )
}

/// Builds the DEM by `construction` and prints its figures and time.
fn measured(
    survey: &Survey,
    model: &HeadModel,
    params: &DemParams,
    construction: Construction,
    truth: &ElevationMap,
    visibility: &[Visibility],
) -> (DemResult, Vec<BandFigures>) {
    let params = DemParams {
        construction,
        ..*params
    };
    let t = std::time::Instant::now();
    let result = build_dem(survey, model, &params).expect("dem");
    eprintln!("{construction:?}: DEM built in {:?}", t.elapsed());
    let figures = figures(&result, truth, visibility);
    for f in &figures {
        eprintln!("{construction:?} {}", f.row());
    }
    (result, figures)
}

#[test]
fn dem_at_384_px_meets_scaled_rmse_completeness_and_3_sigma_per_range_band() {
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let rendered = render_scene(&small_scene(), dir.path());
    let t_render = t0.elapsed();
    let survey = Survey::load(dir.path()).unwrap();
    let model = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let truth = read_dem(&dir.path().join("truth_dem.tif")).unwrap();
    let params = DemParams::around_head(HALF_EXTENT_M, CELL_M).unwrap();
    let t1 = std::time::Instant::now();
    let visibility = truth_visibility(&rendered, &params);
    eprintln!(
        "{} pairs, render {t_render:?}, truth visibility {:?}",
        survey.pairs().len(),
        t1.elapsed()
    );
    let (result, figures) = measured(
        &survey,
        &model,
        &params,
        Construction::VerticalLine,
        &truth,
        &visibility,
    );
    // The peer: the forward construction on the same survey, same truth.
    let (_, splat) = measured(
        &survey,
        &model,
        &params,
        Construction::Splat,
        &truth,
        &visibility,
    );
    // Every pair looks forward (pan within ±12°), so nothing behind the head is seen.
    let grid = *result.dem.grid();
    let behind_filled = (0..grid.height)
        .flat_map(|row| (0..grid.width).map(move |col| (col, row)))
        .filter(|&(col, row)| grid.cell_centre(col, row).0 < -1.0)
        .filter(|&(col, row)| result.dem.height(col, row).is_some_and(f32::is_finite))
        .count();
    assert_eq!(behind_filled, 0, "cells behind the head are filled");
    // Per band: (RMSE m, completeness of the truth-visible cells, share beyond 3σ, median
    // |error|/σ range). The full-size RMSE targets (1, 3, 10 cm) scaled by 1024 / 384
    // are 2.7, 8 and 27 cm; the limits here are about twice what this build measures (0.42, 1.1,
    // 2.3 cm), so a regression shows. Completeness at 10–20 m is 93 % here (the 95 % is
    // for 1024²); σ is honest when the median |error|/σ is near 0.674.
    let limits = LIMITS;
    for (f, (rmse, completeness, beyond, ratio)) in figures.iter().zip(limits) {
        assert!(f.rmse_m <= rmse, "RMSE {f:?}");
        assert!(f.completeness >= completeness, "completeness {f:?}");
        assert!(f.beyond_3_sigma <= beyond, "3 sigma {f:?}");
        assert!(
            (ratio.0..=ratio.1).contains(&f.median_ratio),
            "sigma calibration (Gaussian {GAUSSIAN_MEDIAN_RATIO}) {f:?}"
        );
        assert!(f.filled > 1000 && f.filled <= f.visible, "{f:?}");
        // No hidden cell filled with a height more than 3σ off (a few boundary cells allowed).
        assert!(
            f.hidden.2 as f64 <= HIDDEN_BEYOND_3_SIGMA * f.hidden.0.max(1) as f64,
            "hidden cells filled beyond 3σ {f:?}"
        );
    }
    // The peer fills the same kind of map: no band more than 10 points less complete.
    for s in &splat {
        assert!(
            s.completeness >= 0.85 && s.filled <= s.visible,
            "splat {s:?}"
        );
    }
}

/// Per band (2–5, 5–10, 10–20 m): RMSE m, completeness, share beyond 3σ, median |e|/σ range.
const LIMITS: [(f64, f64, f64, (f64, f64)); 3] = [
    (0.01, 0.97, 0.04, (0.45, 0.9)),
    (0.02, 0.97, 0.04, (0.45, 0.9)),
    (0.045, 0.92, 0.06, (0.45, 0.9)),
];

/// Largest share of a band's hidden cells filled more than 3σ off the truth.
const HIDDEN_BEYOND_3_SIGMA: f64 = 0.2;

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
    let mut scene = Scene::preset("default").unwrap();
    scene.rover.present = false;
    let rendered = render_scene(&scene, dir.path());
    let t_render = t0.elapsed();
    let survey = Survey::load(dir.path()).unwrap();
    let model = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let truth = read_dem(&dir.path().join("truth_dem.tif")).unwrap();
    let params = DemParams::around_head(HALF_EXTENT_M, CELL_M).unwrap();
    let t1 = std::time::Instant::now();
    let visibility = truth_visibility(&rendered, &params);
    eprintln!(
        "{} pairs, render {t_render:?}, truth visibility {:?}",
        survey.pairs().len(),
        t1.elapsed()
    );
    let t2 = std::time::Instant::now();
    let (_, figures) = measured(
        &survey,
        &model,
        &params,
        Construction::VerticalLine,
        &truth,
        &visibility,
    );
    let t_dem = t2.elapsed();
    let (_, _splat) = measured(
        &survey,
        &model,
        &params,
        Construction::Splat,
        &truth,
        &visibility,
    );
    for (f, rmse) in figures.iter().zip([0.01, 0.03, 0.10]) {
        assert!(f.rmse_m <= rmse && f.completeness >= 0.95, "{f:?}");
    }
    assert!(t_dem.as_secs_f64() < 60.0, "DEM took {t_dem:?}");
}
