//! The DEM survey tests' shared set-up: a survey rendered by `sim-hw` (or one on disk reused),
//! loaded with the true calibration, and the DEM's figures per range band against the
//! simulator's true terrain and visibility. Used by `dem_small_survey` (the CI test at 384²) and
//! `dem_full_survey` (the by-hand runs at full size); each uses a part of it.
//!
//! Visibility is the truth's ([`sim_hw::visibility`]): a cell is visible when its true surface
//! point is seen unoccluded by both cameras of some pair (exact ray cast against the true
//! heightfield at the pairs' true angles); hidden when some pair has it on both sensors but the
//! terrain occludes it in all of them. The rover is removed (the DEM is of the terrain; the truth
//! has no rover).
#![allow(dead_code)]

use std::path::Path;

use formats::dem_raster::ElevationMap;
use formats::geotiff::read_dem;
use formats::head::HeadModel;
use formats::survey::Survey;
use sim_hw::visibility::{Visibility, grid_visibility};
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::dem::{
    Construction, DemParams, DemResult, ShadowParams, build_dem, eyes_of, shadow_mask, sigma_passes,
};

pub const SIZE: u32 = 384;
pub const CELL_M: f64 = 0.05;
pub const HALF_EXTENT_M: f64 = 21.0;
pub const BANDS: [(f64, f64); 3] = [(2.0, 5.0), (5.0, 10.0), (10.0, 20.0)];

/// Largest share of a band's hidden cells filled more than 3σ off the truth (the issue asks for
/// none; with the shadow pass and the crease term measured 0.0 / 0.4 / 0.5 % on seed 1, 7.8 /
/// 12.4 / 7.2 % without them, see BENCHMARKS.md DEM; 1.4 / 0.3 / 0.1 % on seed 2): about four
/// times the worst band, a few cells of the near band's 218, so a regression shows. The CI test
/// (`dem_small_survey`) and the seed check (`dem_full_survey`) hold to it.
pub const HIDDEN_BEYOND_3_SIGMA: f64 = 0.02;

/// Share of a Gaussian's samples within one sigma: |e|/σ median is 0.674.
pub const GAUSSIAN_MEDIAN_RATIO: f64 = 0.674;

/// A survey on disk, the world that rendered it and the true angles of its pairs.
pub struct Rendered {
    pub world: World,
    pub true_angles: Vec<(f64, f64)>,
}

pub fn small_scene() -> Scene {
    let mut scene = Scene::preset("default").unwrap().with_image_size(SIZE);
    scene.survey.pan_min_deg = -12.0;
    scene.survey.pan_max_deg = 12.0;
    scene.rover.present = false;
    scene
}

/// The small scene with the seed `DEM_SEED` (default 2: not the seed 1 the CI test checks and
/// the defaults were chosen on).
pub fn small_scene_of_another_seed() -> Scene {
    let mut scene = small_scene();
    scene.seed = std::env::var("DEM_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    scene
}

pub fn render_scene(scene: &Scene, dir: &Path) -> Rendered {
    let world = World::new(scene).expect("world");
    let out = write_survey(dir, &world, &SurveyPlan::from_scene(scene), 0.025).expect("survey");
    Rendered {
        world,
        true_angles: out.true_angles,
    }
}

/// [`render_scene`] into `dir`, or, when `dir` already holds a survey of this scene (its
/// truth.json seed matches), the world and the true angles read back from its truth.json.
pub fn render_or_reuse(scene: &Scene, dir: &Path) -> Rendered {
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
pub struct BandFigures {
    pub band: (f64, f64),
    pub rmse_m: f64,
    /// Filled visible cells / visible cells.
    pub completeness: f64,
    /// Share of filled visible cells off by more than 3σ.
    pub beyond_3_sigma: f64,
    /// Median |error| / σ over filled visible cells (0.674 for an honest Gaussian σ).
    pub median_ratio: f64,
    /// Shares of filled visible cells within 1σ and 2σ (0.683, 0.954 for a Gaussian).
    pub within_1_2_sigma: (f64, f64),
    pub filled: usize,
    pub visible: usize,
    /// Hidden cells, hidden cells filled, hidden cells filled more than 3σ off.
    pub hidden: (usize, usize, usize),
    /// Of the hidden cells filled more than 3σ off, those above the truth (an occluder's shadow
    /// read as terrain gives a height above the hidden ground).
    pub hidden_beyond_above: usize,
    /// RMSE and median |error|/σ over the filled hidden cells.
    pub hidden_rmse_ratio: (f64, f64),
    pub median_sigma_m: f64,
    /// Over the filled visible cells: the share with σ over 5 cm, and the largest σ, metres.
    pub sigma_tail: (f64, f64),
}

impl BandFigures {
    /// A BENCHMARKS.md table row: band, RMSE cm, completeness, beyond 3σ, median |e|/σ, within
    /// 1σ/2σ, median σ cm, hidden: filled / all, beyond 3σ / all, RMSE cm, median |e|/σ.
    pub fn row(&self) -> String {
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

pub fn figures(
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
                sigma_tail: (
                    sigmas.iter().filter(|&&s| s > 0.05).count() as f64
                        / sigmas.len().max(1) as f64,
                    sigmas.last().copied().unwrap_or(f64::NAN),
                ),
            }
        })
        .collect()
}

/// A rendered survey loaded for the DEM, with its truth: heights and visibility of every cell.
pub struct Prepared {
    pub survey: Survey,
    pub model: HeadModel,
    pub truth: ElevationMap,
    pub params: DemParams,
    pub visibility: Vec<Visibility>,
}

/// Renders `scene` into `dir` (or reuses the survey there, [`render_or_reuse`]) and loads it
/// with the true calibration, the true DEM and the truth's visibility of every DEM cell from the
/// pairs at their true angles.
pub fn prepare(scene: &Scene, dir: &Path) -> Prepared {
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
pub fn full_survey_dir(temp: &Path) -> std::path::PathBuf {
    std::env::var_os("DEM_FULL_SURVEY_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| temp.to_owned())
}

pub fn full_scene() -> Scene {
    let mut scene = Scene::preset("default").unwrap();
    scene.rover.present = false;
    scene
}

/// Builds the DEM by `construction` and prints its figures and time; the σ post-passes (the
/// shadow pass, `DemParams::shadow`, then the crease term, `DemParams::crease_divisor`, both on
/// by default) are timed on their own and their peer, the DEM without them, is printed from the
/// same matched pairs, with the count of truth-visible cells whose σ they raised. With
/// `DEM_SHADOW_SWEEP` set, shadow settings around the default are printed too (crest slopes;
/// ground windows × divisors).
pub fn measured(p: &Prepared, construction: Construction) -> (DemResult, Vec<BandFigures>, f64) {
    let params = DemParams {
        construction,
        shadow: None,
        crease_divisor: None,
        ..p.params
    };
    let t = std::time::Instant::now();
    let plain = build_dem(&p.survey, &p.model, &params).expect("dem");
    let seconds_plain = t.elapsed().as_secs_f64();
    let shadow = p.params.shadow.expect("shadow pass on by default");
    let eyes = &eyes_of(&p.survey, &p.model);
    let with_shadow = |shadow: &ShadowParams| {
        let passes = DemParams {
            shadow: Some(*shadow),
            ..p.params
        };
        let sigma = sigma_passes(plain.dem.heights(), plain.sigma.heights(), &passes, eyes);
        let before = plain.sigma.heights();
        let raised = sigma.iter().zip(before).filter(|(a, b)| a > b).count();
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
        "{construction:?}: DEM built in {seconds:.1} s (σ passes {seconds_shadow:.2} s, \
         {raised} cells' σ raised, cameras at {:.2?} and {:.2?} m at pan 0)",
        eyes.left, eyes.right
    );
    let plain_figures = figures(&plain, &p.truth, &p.visibility);
    for f in &plain_figures {
        eprintln!("{construction:?} no σ passes {}", f.row());
    }
    let figures = figures(&result, &p.truth, &p.visibility);
    for f in &figures {
        eprintln!("{construction:?} {}", f.row());
    }
    for (label, all) in [("no σ passes", &plain_figures), ("with them", &figures)] {
        for f in all {
            let (share, high) = f.sigma_tail;
            eprintln!(
                "{construction:?} {}–{} m, {label}: σ over 5 cm on {:.2} % of the filled visible \
                 cells, largest σ {high:.3} m",
                f.band.0,
                f.band.1,
                100.0 * share
            );
        }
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
        // The crest slope (session 4), then the ground window and the divisor (session 5).
        let crest = [0.0, 0.5, 1.0].map(|crest_slope| ShadowParams {
            crest_slope,
            ..shadow
        });
        let windows = [0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.6]
            .into_iter()
            .flat_map(|w| {
                [2.0, 1.5, 1.0, 0.5].map(|k| ShadowParams {
                    ground_window_m: w,
                    sigmas_to_ground: k,
                    ..shadow
                })
            });
        for s in crest.into_iter().chain(windows) {
            let (r, _) = with_shadow(&s);
            let raised = raised_visible(&plain, &r, &p.visibility);
            for (f, n) in figures_of(&r, p).iter().zip(raised) {
                eprintln!(
                    "sweep crest {} window {} divisor {} raised {n} hidden beyond {} tail \
                     {:.2} % max {:.3} {}",
                    s.crest_slope,
                    s.ground_window_m,
                    s.sigmas_to_ground,
                    f.hidden.2,
                    100.0 * f.sigma_tail.0,
                    f.sigma_tail.1,
                    f.row()
                );
            }
        }
    }
    (result, figures, seconds)
}

pub fn figures_of(result: &DemResult, p: &Prepared) -> Vec<BandFigures> {
    figures(result, &p.truth, &p.visibility)
}

/// Per band, the filled truth-visible cells whose σ is larger in `after` than in `before`.
pub fn raised_visible(
    before: &DemResult,
    after: &DemResult,
    visibility: &[Visibility],
) -> Vec<usize> {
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
pub fn hidden_beyond_by_shadow(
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
        &eyes_of(&p.survey, &p.model),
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
