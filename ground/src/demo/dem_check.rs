//! The demo's DEM against the simulator's true terrain, per range band from the pan axis: RMSE
//! over the filled cells and completeness over the cells the survey could see (the footprint:
//! cells whose true surface point projects into both images of some pair through the true head
//! and is not occluded by the true terrain from either camera of that pair), as
//! `ground/tests/dem_small_survey.rs` measures it with `sim_hw::visibility` (here the sight
//! lines are marched over the true height function, [`SIGHT_STEP_M`]). Cells near the rover,
//! which stood in the survey and is not part of the true terrain, are left out.

use nalgebra::Point3;
use rayon::prelude::*;
use serde::Serialize;

use formats::dem_raster::ElevationMap;
use formats::head::HeadModel;
use formats::survey::Survey;

/// The range bands of the report, metres from the pan axis (the paper's near, mid and far).
pub const RANGE_BANDS_M: [(f64, f64); 3] = [(2.0, 5.0), (5.0, 10.0), (10.0, 20.0)];
/// Checked cells are this far apart along each axis, metres (the footprint test projects each
/// checked cell into every pair; a 10 cm lattice is plenty for the figures).
pub const CHECK_SPACING_M: f64 = 0.1;

/// Horizontal step of the march along a sight line over the true terrain, metres (the truth's
/// heightfield has 2 cm posts).
pub const SIGHT_STEP_M: f64 = 0.02;

/// A sight line may pass this far under the true terrain and still count as clear, metres (the
/// march samples the bilinear surface between posts).
const SIGHT_TOLERANCE_M: f64 = 1e-3;

/// The last stretch of a sight line before its point that is not checked, metres (the surface
/// around the point itself).
const SIGHT_END_MARGIN_M: f64 = 0.02;

/// The DEM's figures in one range band.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DemBandRecord {
    /// Inner radius, metres from the pan axis.
    pub from_m: f64,
    /// Outer radius, metres.
    pub to_m: f64,
    /// Root-mean-square height error over the filled footprint cells, metres.
    pub rmse_m: f64,
    /// Filled share of the footprint cells.
    pub completeness: f64,
    /// Median one-sigma height uncertainty the DEM claims there, metres.
    pub median_sigma_m: f64,
    /// Footprint cells checked.
    pub footprint_cells: usize,
    /// Of them filled.
    pub filled_cells: usize,
}

/// Whether the survey saw the point: it projects into both images of some pair, and the true
/// terrain occludes it from neither camera of that pair.
fn in_footprint(
    truth: &HeadModel,
    survey: &Survey,
    true_height: &(dyn Fn(f64, f64) -> f64 + Sync),
    p: &Point3<f64>,
) -> bool {
    survey.pairs().iter().any(|pair| {
        let (pan, tilt) = (pair.pan_rad, pair.tilt_rad);
        let inside =
            |q: Option<nalgebra::Point2<f64>>| q.is_some_and(|q| truth.camera.contains(&q));
        let centre = |iso: nalgebra::Isometry3<f64>| Point3::from(iso.translation.vector);
        inside(truth.project_left(pan, tilt, p))
            && inside(truth.project_right(pan, tilt, p))
            && sight_clear(&centre(truth.site_from_left(pan, tilt)), p, true_height)
            && sight_clear(&centre(truth.site_from_right(pan, tilt)), p, true_height)
    })
}

/// Whether the segment from the camera centre `from` to the surface point `to` stays above the
/// true terrain (NaN heights, off the terrain, do not occlude), marched every [`SIGHT_STEP_M`]
/// horizontally up to [`SIGHT_END_MARGIN_M`] before `to`.
fn sight_clear(
    from: &Point3<f64>,
    to: &Point3<f64>,
    true_height: &(dyn Fn(f64, f64) -> f64 + Sync),
) -> bool {
    let run = (to.x - from.x).hypot(to.y - from.y);
    if run <= SIGHT_END_MARGIN_M {
        return true;
    }
    let steps = ((run - SIGHT_END_MARGIN_M) / SIGHT_STEP_M).floor() as usize;
    (1..=steps).all(|k| {
        let t = k as f64 * SIGHT_STEP_M / run;
        let q = from + (to - from) * t;
        let ground = true_height(q.x, q.y);
        ground.is_nan() || q.z >= ground - SIGHT_TOLERANCE_M
    })
}

/// The figures of `dem` per [`RANGE_BANDS_M`] against the true terrain `true_height` (NaN where
/// there is none), the footprint judged with the true head `truth`; cells for which `exclude`
/// is true are skipped.
pub fn dem_figures(
    dem: &ElevationMap,
    survey: &Survey,
    truth: &HeadModel,
    true_height: &(dyn Fn(f64, f64) -> f64 + Sync),
    exclude: &(dyn Fn(f64, f64) -> bool + Sync),
) -> Vec<DemBandRecord> {
    let g = *dem.grid();
    let stride = ((CHECK_SPACING_M / g.cell_m).round() as usize).max(1);
    // (band, squared error or None when unfilled, sigma) per checked footprint cell.
    let samples: Vec<(usize, Option<f64>, f64)> = (0..g.height)
        .into_par_iter()
        .step_by(stride)
        .flat_map_iter(|row| {
            (0..g.width).step_by(stride).filter_map(move |col| {
                let (x, y) = g.cell_centre(col, row);
                let r = x.hypot(y);
                let band = RANGE_BANDS_M.iter().position(|b| r >= b.0 && r < b.1)?;
                if exclude(x, y) {
                    return None;
                }
                let z_true = true_height(x, y);
                let p = Point3::new(x, y, z_true);
                if !z_true.is_finite() || !in_footprint(truth, survey, true_height, &p) {
                    return None;
                }
                let z = f64::from(dem.height(col, row)?);
                let sigma = f64::from(dem.sigma_at(col, row).unwrap_or(f32::NAN));
                Some((band, z.is_finite().then(|| (z - z_true).powi(2)), sigma))
            })
        })
        .collect();
    RANGE_BANDS_M
        .iter()
        .enumerate()
        .map(|(b, &(from_m, to_m))| {
            let in_band: Vec<&(usize, Option<f64>, f64)> =
                samples.iter().filter(|s| s.0 == b).collect();
            let errors: Vec<f64> = in_band.iter().filter_map(|s| s.1).collect();
            let mut sigmas: Vec<f64> = in_band
                .iter()
                .filter(|s| s.1.is_some() && s.2.is_finite())
                .map(|s| s.2)
                .collect();
            sigmas.sort_by(f64::total_cmp);
            DemBandRecord {
                from_m,
                to_m,
                rmse_m: (errors.iter().sum::<f64>() / errors.len().max(1) as f64).sqrt(),
                completeness: errors.len() as f64 / in_band.len().max(1) as f64,
                median_sigma_m: sigmas.get(sigmas.len() / 2).copied().unwrap_or(f64::NAN),
                footprint_cells: in_band.len(),
                filled_cells: errors.len(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::dem_raster::GridGeometry;

    /// The default world, a survey of one 64² pair looking ahead (pan 0°, tilt 25°) and the
    /// true head.
    fn one_pair_looking_ahead() -> (sim_hw::World, Survey, HeadModel) {
        let dir = tempfile::tempdir().unwrap();
        let mut scene = sim_hw::Scene::default().with_image_size(64);
        scene.survey.pairs_deg = Some(vec![[0.0, 25.0]]);
        let world = sim_hw::World::new(&scene).unwrap();
        sim_hw::write_survey(
            dir.path(),
            &world,
            &sim_hw::SurveyPlan::from_scene(&scene),
            0.5,
        )
        .unwrap();
        let survey = Survey::load(dir.path()).unwrap();
        let truth = HeadModel::load(&dir.path().join("truth.json")).unwrap();
        (world, survey, truth)
    }

    #[test]
    fn band_figures_count_only_footprint_cells_and_measure_the_error() {
        // One pair looking ahead; a DEM 1 cm above the true terrain, with a hole at 4 m.
        let (world, survey, truth) = one_pair_looking_ahead();
        let g = GridGeometry::new(-6.0, -6.0, 0.05, 240, 240).unwrap();
        let heights = (0..g.len())
            .map(|i| {
                let (x, y) = g.cell_centre(i % g.width, i / g.width);
                if (x - 4.0).hypot(y) < 0.5 {
                    f32::NAN
                } else {
                    (world.true_height(x, y) + 0.01) as f32
                }
            })
            .collect();
        let dem = ElevationMap::new(g, heights).unwrap();
        let truth_z = |x: f64, y: f64| world.true_height(x, y);
        let figures = dem_figures(&dem, &survey, &truth, &truth_z, &|_, _| false);
        let near = figures[0];
        assert!(near.footprint_cells > 50, "{near:?}");
        assert!((near.rmse_m - 0.01).abs() < 1e-4, "{near:?}");
        assert!(
            near.completeness < 0.99 && near.completeness > 0.5,
            "{near:?}"
        );
        // Nothing behind the head is in the footprint of a forward-looking pair.
        let all = dem_figures(&dem, &survey, &truth, &truth_z, &|x, _| x > 0.0);
        assert_eq!(all[0].footprint_cells, 0, "{:?}", all[0]);
    }

    #[test]
    fn a_point_behind_a_wall_is_out_of_the_footprint_and_an_open_one_in() {
        // One pair looking ahead at flat ground, then a 1 m wall at x = 3 m.
        let (_, survey, truth) = one_pair_looking_ahead();
        let flat = |_: f64, _: f64| 0.0;
        let wall = |x: f64, _: f64| if (3.0..3.1).contains(&x) { 1.0 } else { 0.0 };
        let p = Point3::new(4.0, 0.0, 0.0);
        assert!(in_footprint(&truth, &survey, &flat, &p));
        assert!(!in_footprint(&truth, &survey, &wall, &p));
        // In front of the wall the point is seen.
        let q = Point3::new(2.9, 0.0, 0.0);
        assert!(in_footprint(&truth, &survey, &wall, &q));
    }
}
