//! The DEM stage (paper section 3.2) by hand, against the simulator's truth (set-up and figures
//! in [`dem_survey`]): the targets on the full-size default survey (1024², every ring and
//! segment), the shadow pass on another scene seed and at 2 cm cells, vertical-line settings
//! compared, and the σ model's terms as CSV for its fit. Every test here is `#[ignore]`d: each
//! takes minutes on the shared 2-core machine. The CI test at 384² is `dem_small_survey.rs`.

mod dem_survey;

use dem_survey::*;
use formats::dem_raster::ElevationMap;
use sim_hw::World;
use sim_hw::visibility::{Visibility, grid_visibility};
use vision::dem::{
    Construction, DemParams, DemResult, Refusal, build_dem, combine_candidates, eyes_of,
    pair_line_outcomes, sigma_passes,
};

/// The full-size default survey (1024², every ring and segment): figures and time of the whole
/// DEM by both constructions, against the targets (RMSE 1 / 3 / 10 cm, completeness
/// ≥ 95 % of the truth-visible cells, DEM < 60 s), and against what session 5 measured for the
/// hidden cells and the σ tail (hidden beyond 3σ 0.0 / 0.03 / 0.3 %, visible σ over 5 cm 0.49 /
/// 1.43 / 3.61 %: limits 0.5 / 0.5 / 0.6 % and 1 / 3 / 5 %). Heavy (minutes on the shared 2-core
/// machine): run by hand,
/// `cargo test --release -p vision --test dem_full_survey full_size -- --ignored --nocapture`.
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
    for (f, (hidden, over)) in figures
        .iter()
        .zip([(0.005, 0.01), (0.005, 0.03), (0.006, 0.05)])
    {
        let share = f.sigma_tail.0;
        assert!(
            f.hidden.2 as f64 <= hidden * f.hidden.0 as f64,
            "hidden beyond 3σ {f:?}"
        );
        assert!(share <= over, "σ over 5 cm on {share} of {f:?}");
    }
    assert!(seconds < 60.0, "DEM took {seconds:.1} s");
}

/// The σ passes' figures (with their peer, the DEM without them, from the same matched pairs) on
/// the small survey of scene seed `DEM_SEED` (default 2: the CI test renders seed 1, on which
/// the passes' defaults were chosen), 384² or `DEM_SIZE`, held to the CI test's limit on hidden
/// cells. By hand:
/// `cargo test --release -p vision --test dem_full_survey another_scene_seed -- --ignored --nocapture`.
#[test]
#[ignore]
fn shadow_pass_figures_on_another_scene_seed() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = small_scene_of_another_seed();
    if let Some(size) = std::env::var("DEM_SIZE").ok().and_then(|s| s.parse().ok()) {
        scene = scene.with_image_size(size);
    }
    let p = prepare(&scene, dir.path());
    let (_, figures, _) = measured(&p, Construction::VerticalLine);
    // The CI test's limit on the hidden cells, on a seed nothing was chosen on.
    for f in &figures {
        assert!(
            f.hidden.2 as f64 <= HIDDEN_BEYOND_3_SIGMA * f.hidden.0.max(1) as f64,
            "hidden beyond 3σ {f:?}"
        );
    }
}

/// The shadow pass's time and figures on the full-size survey at `ground dem`'s default 2 cm
/// cells (the figures above are at 5 cm), against the build without it. By hand (reuses
/// DEM_FULL_SURVEY_DIR when set):
/// `cargo test --release -p vision --test dem_full_survey pass_time_at_2_cm -- --ignored --nocapture`.
#[test]
#[ignore]
fn shadow_pass_time_at_2_cm_cells() {
    let temp = tempfile::tempdir().unwrap();
    let p = prepare(&full_scene(), &full_survey_dir(temp.path()));
    let params = DemParams {
        shadow: None,
        crease_divisor: None,
        ..DemParams::around_head(HALF_EXTENT_M, 0.02).unwrap()
    };
    let t = std::time::Instant::now();
    let plain = build_dem(&p.survey, &p.model, &params).expect("dem");
    let build = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let passes = DemParams::around_head(HALF_EXTENT_M, 0.02).unwrap();
    let eyes = eyes_of(&p.survey, &p.model);
    let sigma = sigma_passes(plain.dem.heights(), plain.sigma.heights(), &passes, &eyes);
    let pass = t.elapsed().as_secs_f64();
    let raised = sigma
        .iter()
        .zip(plain.sigma.heights())
        .filter(|(a, b)| a > b)
        .count();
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
/// when set): `cargo test --release -p vision --test dem_full_survey settings -- --ignored --nocapture`.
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
/// `DEM_SIGMA_CSV=/tmp/terms.csv cargo test --release -p vision --test dem_full_survey sigma_terms -- --ignored --nocapture`.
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
    let mut best: Vec<Option<vision::dem::LineHeight>> = vec![None; params.grid.len()];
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
