//! The DEM stage (paper section 3.2) on a small survey rendered by `sim-hw`, with the true
//! calibration, against the simulator's true terrain: per range band the RMSE over the cells the
//! true terrain lets the survey see, the completeness over those visible cells, the share beyond
//! 3σ on visible and on hidden cells, and the calibration of σ.
//! Visibility is the truth's (see [`dem_survey`]).
//!
//! Images are 384 × 384 (0.375 of the paper's 1024, so the focal length and the disparity per
//! metre of depth are 0.375 of the paper's and stereo height errors about 2.7 times larger); the
//! CI test's limits ([`LIMITS`]) are set from what this build measures, so that a regression
//! shows, and are not the targets. The issue's own targets are checked on the
//! full-size survey by hand (`dem_full_survey.rs`), with a comparison of vertical-line settings
//! and a count of lost cells by cause, and the σ model's fit data come from another scene seed.

mod dem_survey;

use dem_survey::*;
use formats::head::HeadModel;
use formats::survey::Survey;
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::dem::{Construction, DemParams, build_dem};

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
    // Heights are sampled inside the relief band: no σ of any cell, seen, hidden or out of the
    // bands, says more than "anywhere in it".
    let half_band = (0.5 * (p.params.relief_m.1 - p.params.relief_m.0)) as f32;
    let largest = result
        .sigma
        .heights()
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(0.0f32, f32::max);
    assert!(
        largest > 0.0 && largest <= half_band,
        "largest σ {largest} m"
    );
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
/// DEM: RMSE 0.45 / 1.05 / 2.27 cm, completeness 99.2 / 99.5 / 92.6 %, beyond 3σ 0.1 / 0.1 /
/// 0.1 %, median |e|/σ 0.55 / 0.47 / 0.65, with the shadow pass and the crease term; without
/// them beyond 3σ 1.7 / 1.1 / 3.2 % and median |e|/σ 0.64 / 0.67 / 0.80). RMSE: about
/// twice the measured, so a regression shows (the full-size targets scaled by
/// 1024 / 384, 2.7, 8 and 27 cm, are far looser). Completeness: two or three points under the
/// measured (the 95 % is for 1024², met there; the far band at 384² is 92.6 %). Beyond
/// 3σ: at most 1 % per band (measured 0.1 %, 1.7 / 1.1 / 3.2 % without the σ passes; a Gaussian
/// σ gives 0.27 %). σ calibration: median |error|/σ from 0.4 to 0.2 above the Gaussian 0.674.
/// The lower side is wider: the shadow pass gives every cell that may lie in a shadow (about half
/// the visible cells past 5 m, seen at a grazing angle) a σ whose 2σ reaches the lowest ground
/// within 0.3 m, deliberately pessimistic, so that the hidden cells are covered; under 0.4 σ
/// would be inflated beyond what the shadows need. The σ model's constants were fitted on scene seed 2
/// (`sigma_terms_of_the_small_survey_as_csv`) and this test renders seed 1, so the check is not
/// on the data it was fitted to.
const LIMITS: [BandLimits; 3] = [
    BandLimits {
        rmse_m: 0.01,
        completeness: 0.97,
        beyond_3_sigma: 0.01,
        median_ratio: (0.4, 0.874),
    },
    BandLimits {
        rmse_m: 0.02,
        completeness: 0.97,
        beyond_3_sigma: 0.01,
        median_ratio: (0.4, 0.874),
    },
    BandLimits {
        rmse_m: 0.045,
        completeness: 0.90,
        beyond_3_sigma: 0.01,
        median_ratio: (0.4, 0.874),
    },
];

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
    let params = DemParams {
        crease_divisor: Some(0.0),
        ..DemParams::around_head(10.0, 0.05).unwrap()
    };
    let message = build_dem(&survey, &model, &params)
        .expect_err("zero crease divisor")
        .to_string();
    assert!(message.contains("crease divisor 0"), "{message}");
    let mut params = DemParams::around_head(10.0, 0.05).unwrap();
    if let Some(shadow) = &mut params.shadow {
        shadow.hole_slope = -1.0;
    }
    let message = build_dem(&survey, &model, &params)
        .expect_err("negative hole slope")
        .to_string();
    assert!(message.contains("hole_slope -1"), "{message}");
}
