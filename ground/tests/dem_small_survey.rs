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
//! CI test's limits ([`LIMITS`]) are set from what this build measures, so that a regression
//! shows, and are not the targets. The issue's own targets are checked on the
//! full-size survey by hand (`--ignored`), with a comparison of vertical-line settings and a
//! count of lost cells by cause, and the σ model's fit data come from another scene seed.
#![cfg(feature = "sim")]

use std::path::Path;

use ground::dem::{
    Construction, DemParams, DemResult, Refusal, ShadowParams, build_dem, combine_candidates,
    eye_of, pair_line_outcomes, shadow_mask, shadow_sigma,
};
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

/// The small scene with the seed `DEM_SEED` (default 2: not the seed 1 the CI test checks and
/// the defaults were chosen on).
fn small_scene_of_another_seed() -> Scene {
    let mut scene = small_scene();
    scene.seed = std::env::var("DEM_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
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

/// [`render_scene`] into `dir`, or, when `dir` already holds a survey of this scene (its
/// truth.json seed matches), the world and the true angles read back from its truth.json.
fn render_or_reuse(scene: &Scene, dir: &Path) -> Rendered {
    let truth: Option<serde_json::Value> = std::fs::read_to_string(dir.join("truth.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    // The same scene: seed, image size and number of pairs (a 384² or partial survey in the
    // directory must not pass for the full-size one).
    let same_scene = |t: &serde_json::Value| {
        t["seed"].as_u64() == Some(scene.seed)
            && t["camera"]["width"].as_u64() == Some(u64::from(scene.camera.width))
            && t["camera"]["height"].as_u64() == Some(u64::from(scene.camera.height))
            && t["pairs_true"].as_array().map(Vec::len)
                == Some(SurveyPlan::from_scene(scene).positions.len())
    };
    if let Some(truth) = truth.filter(same_scene) {
        let true_angles = truth["pairs_true"]
            .as_array()
            .expect("pairs_true")
            .iter()
            .map(|p| {
                (
                    p["pan_rad"].as_f64().unwrap(),
                    p["tilt_rad"].as_f64().unwrap(),
                )
            })
            .collect();
        eprintln!("reusing the survey in {}", dir.display());
        return Rendered {
            world: World::new(scene).expect("world"),
            true_angles,
        };
    }
    std::fs::create_dir_all(dir).unwrap();
    render_scene(scene, dir)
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
    /// Of the hidden cells filled more than 3σ off, those above the truth (an occluder's shadow
    /// read as terrain gives a height above the hidden ground).
    hidden_beyond_above: usize,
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
            let mut hidden_above = 0usize;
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
                                    hidden_above += usize::from(e > 0.0);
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
                hidden_beyond_above: hidden_above,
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

/// A rendered survey loaded for the DEM, with its truth: heights and visibility of every cell.
struct Prepared {
    survey: Survey,
    model: HeadModel,
    truth: ElevationMap,
    params: DemParams,
    visibility: Vec<Visibility>,
}

/// Renders `scene` into `dir` (or reuses the survey there, [`render_or_reuse`]) and loads it
/// with the true calibration, the true DEM and the truth's visibility of every DEM cell from the
/// pairs at their true angles.
fn prepare(scene: &Scene, dir: &Path) -> Prepared {
    let t0 = std::time::Instant::now();
    let rendered = render_or_reuse(scene, dir);
    let t_render = t0.elapsed();
    let survey = Survey::load(dir).unwrap();
    let model = HeadModel::load(&dir.join("truth.json")).unwrap();
    let truth = read_dem(&dir.join("truth_dem.tif")).unwrap();
    let params = DemParams::around_head(HALF_EXTENT_M, CELL_M).unwrap();
    let t1 = std::time::Instant::now();
    let g = params.grid;
    let visibility = grid_visibility(
        &rendered.world,
        &rendered.true_angles,
        g.x_min,
        g.y_min,
        g.cell_m,
        g.width,
        g.height,
    );
    eprintln!(
        "{} pairs, render {t_render:?}, truth visibility {:?}",
        survey.pairs().len(),
        t1.elapsed()
    );
    Prepared {
        survey,
        model,
        truth,
        params,
        visibility,
    }
}

/// The directory of the full-size survey: `DEM_FULL_SURVEY_DIR` when set (kept between runs,
/// rendering takes minutes), else `temp`.
fn full_survey_dir(temp: &Path) -> std::path::PathBuf {
    std::env::var_os("DEM_FULL_SURVEY_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| temp.to_owned())
}

fn full_scene() -> Scene {
    let mut scene = Scene::preset("default").unwrap();
    scene.rover.present = false;
    scene
}

/// Builds the DEM by `construction` and prints its figures and time; the shadow post-pass
/// (`DemParams::shadow`, default on) is timed on its own and its peer, the DEM without it, is
/// printed from the same matched pairs, with the count of truth-visible cells whose σ it raised.
/// With `DEM_SHADOW_SWEEP` set, shadow settings around the default are printed too.
fn measured(p: &Prepared, construction: Construction) -> (DemResult, Vec<BandFigures>, f64) {
    let params = DemParams {
        construction,
        shadow: None,
        ..p.params
    };
    let t = std::time::Instant::now();
    let plain = build_dem(&p.survey, &p.model, &params).expect("dem");
    let seconds_plain = t.elapsed().as_secs_f64();
    let shadow = p.params.shadow.expect("shadow pass on by default");
    let eye = eye_of(&p.survey, &p.model);
    let with_shadow = |shadow: &ShadowParams| {
        let (sigma, raised) = shadow_sigma(
            plain.dem.heights(),
            plain.sigma.heights(),
            &params.grid,
            eye,
            shadow,
        );
        let result = DemResult {
            dem: plain.dem.clone().with_sigma(sigma.clone()).unwrap(),
            sigma: ElevationMap::new(params.grid, sigma).unwrap(),
            pairs: plain.pairs.clone(),
        };
        (result, raised)
    };
    let t = std::time::Instant::now();
    let (result, raised) = with_shadow(&shadow);
    let seconds_shadow = t.elapsed().as_secs_f64();
    let seconds = seconds_plain + seconds_shadow;
    eprintln!(
        "{construction:?}: DEM built in {seconds:.1} s (shadow pass {seconds_shadow:.2} s, \
         {raised} cells' σ raised, eye at {:.3} m)",
        eye[2]
    );
    for f in figures(&plain, &p.truth, &p.visibility) {
        eprintln!("{construction:?} no shadow pass {}", f.row());
    }
    let figures = figures(&result, &p.truth, &p.visibility);
    for f in &figures {
        eprintln!("{construction:?} {}", f.row());
    }
    for (f, n) in figures
        .iter()
        .zip(raised_visible(&plain, &result, &p.visibility))
    {
        eprintln!(
            "{construction:?} {}–{} m: hidden cells beyond 3σ {} above / {} below the truth; \
             σ raised on {n} of {} filled visible cells",
            f.band.0,
            f.band.1,
            f.hidden_beyond_above,
            f.hidden.2 - f.hidden_beyond_above,
            f.filled
        );
    }
    for (band, (raised, flat, missed)) in BANDS
        .iter()
        .zip(hidden_beyond_by_shadow(&plain, &result, p, &shadow))
    {
        eprintln!(
            "{construction:?} {}–{} m: hidden cells still beyond 3σ: {raised} with σ raised (not \
             enough), {flat} in a shadow with no lower ground in the window, {missed} not found \
             in a shadow",
            band.0, band.1
        );
    }
    if std::env::var_os("DEM_SHADOW_SWEEP").is_some() {
        for hole_walk_m in [0.0, 0.5, 1.0] {
            for clearance_sigmas in [1.0, 2.0] {
                for ground_window_m in [0.15, 0.25] {
                    let s = ShadowParams {
                        hole_walk_m,
                        clearance_sigmas,
                        ground_window_m,
                        ..shadow
                    };
                    let (r, _) = with_shadow(&s);
                    let raised = raised_visible(&plain, &r, &p.visibility);
                    for (f, n) in figures_of(&r, p).iter().zip(raised) {
                        eprintln!(
                            "sweep hole {hole_walk_m} clear {clearance_sigmas} win \
                             {ground_window_m} raised {n} {}",
                            f.row()
                        );
                    }
                }
            }
        }
    }
    (result, figures, seconds)
}

fn figures_of(result: &DemResult, p: &Prepared) -> Vec<BandFigures> {
    figures(result, &p.truth, &p.visibility)
}

/// Per band, the filled truth-visible cells whose σ is larger in `after` than in `before`.
fn raised_visible(before: &DemResult, after: &DemResult, visibility: &[Visibility]) -> Vec<usize> {
    let grid = *before.dem.grid();
    BANDS
        .iter()
        .map(|&band| {
            (0..grid.height)
                .flat_map(|row| (0..grid.width).map(move |col| (col, row)))
                .filter(|&(col, row)| {
                    let (x, y) = grid.cell_centre(col, row);
                    let r = x.hypot(y);
                    let i = grid.index(col, row).unwrap();
                    r >= band.0
                        && r < band.1
                        && visibility[i] == Visibility::Visible
                        && after.sigma.heights()[i] > before.sigma.heights()[i]
                })
                .count()
        })
        .collect()
}

/// Per band, the hidden cells still more than 3σ off in `after`: (σ raised by the shadow pass,
/// found in a shadow but σ not raised: no lower ground in the window, not found in a shadow).
fn hidden_beyond_by_shadow(
    before: &DemResult,
    after: &DemResult,
    p: &Prepared,
    shadow: &ShadowParams,
) -> Vec<(usize, usize, usize)> {
    let grid = *before.dem.grid();
    let mask = shadow_mask(
        before.dem.heights(),
        before.sigma.heights(),
        &grid,
        eye_of(&p.survey, &p.model),
        shadow,
    );
    BANDS
        .iter()
        .map(|&band| {
            let mut counts = (0, 0, 0);
            for row in 0..grid.height {
                for col in 0..grid.width {
                    let (x, y) = grid.cell_centre(col, row);
                    let r = x.hypot(y);
                    let i = grid.index(col, row).unwrap();
                    if r < band.0 || r >= band.1 || p.visibility[i] != Visibility::Hidden {
                        continue;
                    }
                    let e = f64::from(after.dem.heights()[i]) - p.truth.height_bilinear(x, y);
                    let s = after.sigma.heights()[i];
                    if e.abs() > 3.0 * f64::from(s) {
                        if s > before.sigma.heights()[i] {
                            counts.0 += 1;
                        } else if mask[i] {
                            counts.1 += 1;
                        } else {
                            counts.2 += 1;
                        }
                    }
                }
            }
            counts
        })
        .collect()
}

#[test]
fn dem_at_384_px_meets_its_rmse_completeness_and_sigma_limits_per_range_band() {
    let dir = tempfile::tempdir().unwrap();
    let p = prepare(&small_scene(), dir.path());
    let (result, figures, _) = measured(&p, Construction::VerticalLine);
    // The peer: the forward construction on the same survey, same truth.
    let (_, splat, _) = measured(&p, Construction::Splat);
    // Every pair looks forward (pan within ±12°), so nothing behind the head is seen.
    let grid = *result.dem.grid();
    let behind_filled = (0..grid.height)
        .flat_map(|row| (0..grid.width).map(move |col| (col, row)))
        .filter(|&(col, row)| grid.cell_centre(col, row).0 < -1.0)
        .filter(|&(col, row)| result.dem.height(col, row).is_some_and(f32::is_finite))
        .count();
    assert_eq!(behind_filled, 0, "cells behind the head are filled");
    for (f, limit) in figures.iter().zip(LIMITS) {
        assert!(f.rmse_m <= limit.rmse_m, "RMSE {f:?}");
        assert!(f.completeness >= limit.completeness, "completeness {f:?}");
        assert!(f.beyond_3_sigma <= limit.beyond_3_sigma, "3 sigma {f:?}");
        assert!(
            (limit.median_ratio.0..=limit.median_ratio.1).contains(&f.median_ratio),
            "sigma calibration (Gaussian {GAUSSIAN_MEDIAN_RATIO}) {f:?}"
        );
        assert!(f.filled > 1000 && f.filled <= f.visible, "{f:?}");
        assert!(
            f.hidden.2 as f64 <= HIDDEN_BEYOND_3_SIGMA * f.hidden.0.max(1) as f64,
            "hidden cells filled beyond 3σ {f:?}"
        );
    }
    // The peer fills at least 85 % of the visible cells in every band (a sanity floor: a
    // broken shared stage, rectification or matching, shows in both constructions).
    for s in &splat {
        assert!(
            s.completeness >= 0.85 && s.filled <= s.visible,
            "splat {s:?}"
        );
    }
}

/// One band's limits in the 384² test.
struct BandLimits {
    /// Largest RMSE, metres.
    rmse_m: f64,
    /// Least completeness over the truth-visible cells.
    completeness: f64,
    /// Largest share of the filled visible cells more than 3σ off.
    beyond_3_sigma: f64,
    /// Range the median |error|/σ must fall in (0.674 for an honest Gaussian σ).
    median_ratio: (f64, f64),
}

/// Per band (2–5, 5–10, 10–20 m), against what this build measures on seed 1 (BENCHMARKS.md,
/// DEM: RMSE 0.45 / 1.05 / 2.27 cm, completeness 99.2 / 99.5 / 92.6 %, beyond 3σ 1.5 / 0.3 /
/// 0.4 %, median |e|/σ 0.62 / 0.60 / 0.76, with the shadow pass; without it beyond 3σ 1.7 / 1.1 /
/// 3.2 % and median |e|/σ 0.64 / 0.67 / 0.80). RMSE: about
/// twice the measured, so a regression shows (the full-size targets scaled by
/// 1024 / 384, 2.7, 8 and 27 cm, are far looser). Completeness: two or three points under the
/// measured (the 95 % is for 1024², met there; the far band at 384² is 92.6 %). Beyond
/// 3σ: about twice the measured. σ calibration:
/// median |error|/σ within ±0.2 of the Gaussian 0.674; the σ model's constants were fitted on
/// scene seed 2 (`sigma_terms_of_the_small_survey_as_csv`) and this test renders seed 1, so the
/// check is not on the data it was fitted to.
const LIMITS: [BandLimits; 3] = [
    BandLimits {
        rmse_m: 0.01,
        completeness: 0.97,
        beyond_3_sigma: 0.04,
        median_ratio: (0.474, 0.874),
    },
    BandLimits {
        rmse_m: 0.02,
        completeness: 0.97,
        beyond_3_sigma: 0.04,
        median_ratio: (0.474, 0.874),
    },
    BandLimits {
        rmse_m: 0.045,
        completeness: 0.90,
        beyond_3_sigma: 0.06,
        median_ratio: (0.474, 0.874),
    },
];

/// Largest share of a band's hidden cells filled more than 3σ off the truth (the issue asks for
/// none; with the shadow pass measured 1.4 / 1.2 / 2.2 % on seed 1, 7.8 / 12.4 / 7.2 % without
/// it, see BENCHMARKS.md DEM): about twice the worst band, so a regression shows.
const HIDDEN_BEYOND_3_SIGMA: f64 = 0.05;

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
/// DEM by both constructions, against the targets (RMSE 1 / 3 / 10 cm, completeness
/// ≥ 95 % of the truth-visible cells, DEM < 60 s). Heavy (minutes on the shared 2-core machine):
/// run by hand, `cargo test --release -p ground --test dem_small_survey full_size -- --ignored --nocapture`.
#[test]
#[ignore]
fn dem_of_the_full_size_default_survey_figures_and_time() {
    let temp = tempfile::tempdir().unwrap();
    let p = prepare(&full_scene(), &full_survey_dir(temp.path()));
    let (_, figures, seconds) = measured(&p, Construction::VerticalLine);
    let _ = measured(&p, Construction::Splat);
    for (f, rmse) in figures.iter().zip([0.01, 0.03, 0.10]) {
        assert!(f.rmse_m <= rmse && f.completeness >= 0.95, "{f:?}");
    }
    assert!(seconds < 60.0, "DEM took {seconds:.1} s");
}

/// The shadow pass's figures (with its peer, the DEM without it, from the same matched pairs) on
/// the 384² small survey of scene seed `DEM_SEED` (default 2: the CI test renders seed 1, on
/// which the pass's defaults were chosen). By hand:
/// `cargo test --release -p ground --test dem_small_survey another_scene_seed -- --ignored --nocapture`.
#[test]
#[ignore]
fn shadow_pass_figures_on_another_scene_seed() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene_of_another_seed();
    let p = prepare(&scene, dir.path());
    let _ = measured(&p, Construction::VerticalLine);
}

/// The shadow pass's time and figures on the full-size survey at `ground dem`'s default 2 cm
/// cells (the figures above are at 5 cm), against the build without it. By hand (reuses
/// DEM_FULL_SURVEY_DIR when set):
/// `cargo test --release -p ground --test dem_small_survey pass_time_at_2_cm -- --ignored --nocapture`.
#[test]
#[ignore]
fn shadow_pass_time_at_2_cm_cells() {
    let temp = tempfile::tempdir().unwrap();
    let p = prepare(&full_scene(), &full_survey_dir(temp.path()));
    let params = DemParams {
        shadow: None,
        ..DemParams::around_head(HALF_EXTENT_M, 0.02).unwrap()
    };
    let t = std::time::Instant::now();
    let plain = build_dem(&p.survey, &p.model, &params).expect("dem");
    let build = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let (sigma, raised) = shadow_sigma(
        plain.dem.heights(),
        plain.sigma.heights(),
        &params.grid,
        eye_of(&p.survey, &p.model),
        &ShadowParams::default(),
    );
    let pass = t.elapsed().as_secs_f64();
    eprintln!(
        "2 cm cells ({} × {}): DEM without the pass {build:.1} s, shadow pass {pass:.2} s, \
         {raised} cells' σ raised",
        params.grid.width, params.grid.height
    );
    // The figures at 2 cm: truth visibility on this grid, from the pairs' true angles.
    let truth_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(full_survey_dir(temp.path()).join("truth.json")).unwrap(),
    )
    .unwrap();
    let true_angles: Vec<(f64, f64)> = truth_json["pairs_true"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| {
            (
                q["pan_rad"].as_f64().unwrap(),
                q["tilt_rad"].as_f64().unwrap(),
            )
        })
        .collect();
    let g = params.grid;
    let world = World::new(&full_scene()).unwrap();
    let visibility = grid_visibility(
        &world,
        &true_angles,
        g.x_min,
        g.y_min,
        g.cell_m,
        g.width,
        g.height,
    );
    let after = DemResult {
        dem: plain.dem.clone().with_sigma(sigma.clone()).unwrap(),
        sigma: ElevationMap::new(g, sigma).unwrap(),
        pairs: Vec::new(),
    };
    for f in figures(&plain, &p.truth, &visibility) {
        eprintln!("2 cm no shadow pass {}", f.row());
    }
    for (f, n) in figures(&after, &p.truth, &visibility)
        .iter()
        .zip(raised_visible(&plain, &after, &visibility))
    {
        eprintln!("2 cm shadow pass {} raised on {n} visible", f.row());
    }
    assert!(
        raised > 0 && pass < 0.1 * build,
        "pass {pass:.2} s of {build:.1} s"
    );
}

/// Vertical-line settings compared on the same matched pairs of the full-size survey, per band:
/// completeness, hidden cells filled and filled more than 3σ off, median |e|/σ, and where the
/// truth-visible cells left unseen are lost (for each such cell the furthest step of the walk
/// any pair reached, [`Refusal`] being ordered by the walk). By hand (reuses DEM_FULL_SURVEY_DIR
/// when set): `cargo test --release -p ground --test dem_small_survey settings -- --ignored --nocapture`.
#[test]
#[ignore]
fn vertical_line_settings_compared_at_full_size() {
    let temp = tempfile::tempdir().unwrap();
    let p = prepare(&full_scene(), &full_survey_dir(temp.path()));
    let (survey, model, truth, base, visibility) =
        (&p.survey, &p.model, &p.truth, p.params, &p.visibility);
    let variant = |name: &str, surface_from_line: bool, min_grazing_rad: f64| {
        let p = DemParams {
            surface_from_line,
            min_grazing_rad,
            ..base
        };
        (name.to_string(), p)
    };
    let variants = [
        variant(
            "session 2 (no surface from the line)",
            false,
            base.min_grazing_rad,
        ),
        variant("default", true, base.min_grazing_rad),
        variant("no grazing test", true, 0.0),
        variant("grazing test 0.04 rad", true, 0.04),
    ];
    let params: Vec<DemParams> = variants.iter().map(|v| v.1).collect();
    let n = base.grid.len();
    let mut furthest = vec![vec![None::<Result<(), Refusal>>; n]; params.len()];
    let mut candidates = vec![Vec::new(); params.len()];
    for pair in survey.pairs() {
        let outcomes = pair_line_outcomes(survey, model, pair, &params).unwrap();
        for (v, outcomes) in outcomes.into_iter().enumerate() {
            for (i, outcome) in outcomes {
                if let Ok(h) = outcome {
                    candidates[v].push(h.candidate(i));
                }
                let slot = &mut furthest[v][i as usize];
                *slot = match (*slot, outcome) {
                    (Some(Ok(())), _) | (_, Ok(_)) => Some(Ok(())),
                    (Some(Err(a)), Err(b)) => Some(Err(a.max(b))),
                    (None, Err(b)) => Some(Err(b)),
                };
            }
        }
    }
    for (v, (name, params)) in variants.iter().enumerate() {
        let (heights, sigma) = combine_candidates(std::mem::take(&mut candidates[v]), n);
        let result = DemResult {
            dem: ElevationMap::new(params.grid, heights).unwrap(),
            sigma: ElevationMap::new(params.grid, sigma).unwrap(),
            pairs: Vec::new(),
        };
        for f in figures(&result, truth, visibility) {
            eprintln!("{name} {}", f.row());
        }
        let grid = params.grid;
        for band in BANDS {
            let mut causes = std::collections::BTreeMap::new();
            for row in 0..grid.height {
                for col in 0..grid.width {
                    let (x, y) = grid.cell_centre(col, row);
                    let r = x.hypot(y);
                    let i = grid.index(col, row).unwrap();
                    if r < band.0 || r >= band.1 || visibility[i] != Visibility::Visible {
                        continue;
                    }
                    let key = match furthest[v][i] {
                        Some(Ok(())) => continue,
                        Some(Err(e)) => format!("{e:?}"),
                        None => "no pair's footprint".to_string(),
                    };
                    *causes.entry(key).or_insert(0usize) += 1;
                }
            }
            eprintln!(
                "{name}: {}–{} m visible cells lost: {causes:?}",
                band.0, band.1
            );
        }
    }
}

/// The two terms of the vertical line's sigma and the error against the truth, per truth-visible
/// or hidden cell (the best-seeing pair's), as CSV for fitting the unresolved-relief model: the 384²
/// small survey of scene seed `DEM_SEED` (default 2, not the seed the CI test checks) into
/// `DEM_SIGMA_CSV`. By hand:
/// `DEM_SIGMA_CSV=/tmp/terms.csv cargo test --release -p ground --test dem_small_survey sigma_terms -- --ignored --nocapture`.
#[test]
#[ignore]
fn sigma_terms_of_the_small_survey_as_csv() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = small_scene_of_another_seed();
    if let Some(size) = std::env::var("DEM_SIZE").ok().and_then(|s| s.parse().ok()) {
        scene = scene.with_image_size(size);
    }
    let Prepared {
        survey,
        model,
        truth,
        params,
        visibility,
    } = prepare(&scene, dir.path());
    let mut best: Vec<Option<ground::dem::LineHeight>> = vec![None; params.grid.len()];
    for pair in survey.pairs() {
        let outcomes = pair_line_outcomes(&survey, &model, pair, &[params]).unwrap();
        for (i, outcome) in outcomes.into_iter().flatten() {
            if let Ok(h) = outcome {
                let slot = &mut best[i as usize];
                if slot.is_none_or(|b| h.sigma < b.sigma) {
                    *slot = Some(h);
                }
            }
        }
    }
    let grid = params.grid;
    let mut csv = String::from("r,error,stereo_sigma,footprint,hidden\n");
    for row in 0..grid.height {
        for col in 0..grid.width {
            let i = grid.index(col, row).unwrap();
            let (x, y) = grid.cell_centre(col, row);
            let z_true = truth.height_bilinear(x, y);
            let hidden = match visibility[i] {
                Visibility::Visible => 0,
                Visibility::Hidden => 1,
                Visibility::Outside => continue,
            };
            if let (Some(h), true) = (best[i], z_true.is_finite()) {
                csv.push_str(&format!(
                    "{:.3},{:.5},{:.5},{:.5},{hidden}\n",
                    x.hypot(y),
                    h.z - z_true,
                    h.stereo_sigma,
                    h.footprint_m
                ));
            }
        }
    }
    let path = std::env::var_os("DEM_SIGMA_CSV").expect("DEM_SIGMA_CSV");
    std::fs::write(path, csv).unwrap();
}
