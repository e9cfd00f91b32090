//! The orthophoto against simulator truth: a small rendered survey, the ortho built on the TRUE
//! DEM with the TRUE calibration, compared with the radiance the renderer computes from its own
//! albedo and sun (albedo × (lit·cos + ambient)) at each cell.

use formats::geotiff::read_dem;
use formats::head::HeadModel;
use formats::survey::Survey;
use nalgebra::Point3;
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::products::{OrthoOptions, orthophoto};

/// Pearson correlation of two equally long series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn orthophoto_on_true_dem_matches_simulator_radiance_and_registers_to_the_cell() {
    let mut scene = Scene::preset("default").unwrap().with_image_size(256);
    scene.rover.present = false;
    scene.terrain.half_extent_m = 6.0;
    scene.survey.pairs_deg = Some(vec![[0.0, 35.0], [100.0, 35.0]]);
    let world = World::new(&scene).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_survey(dir.path(), &world, &SurveyPlan::from_scene(&scene), 0.05).unwrap();
    let survey = Survey::load(dir.path()).unwrap();
    let head = HeadModel::load(&dir.path().join("truth.json")).unwrap();
    let dem = read_dem(&dir.path().join("truth_dem.tif")).unwrap();
    let ortho = orthophoto(
        &dem,
        &survey,
        &head,
        |p| Ok(survey.load_images(p)?),
        &OrthoOptions::default(),
    )
    .unwrap();
    let grid = *dem.grid();
    assert_eq!((ortho.width, ortho.height), (grid.width, grid.height));

    // Predicted radiance per cell, and the set of cells the ortho filled.
    let sun = world.sun_direction();
    let ambient = scene.sun.ambient;
    let predicted: Vec<f64> = (0..grid.len())
        .map(|i| {
            let (x, y) = grid.cell_centre(i % grid.width, i / grid.width);
            let z = world.terrain.height(x, y);
            let n = world.terrain.normal(x, y);
            let p = Point3::new(x, y, z);
            let lit = world.terrain.segment_clear(&p, &(p + sun * 30.0), 0.01);
            let cos = n.dot(&sun).max(0.0);
            world.albedo.at(x, y, grid.cell_m) * (if lit { cos } else { 0.0 } + ambient)
        })
        .collect();
    let filled: Vec<usize> = (0..grid.len()).filter(|&i| ortho.pixels[i] > 0).collect();
    assert!(
        filled.len() > 1000,
        "ortho filled only {} of {} cells",
        filled.len(),
        grid.len()
    );
    // Correlation of ortho with the prediction when the prediction is shifted by (dc, dr) cells.
    let shifted = |dc: isize, dr: isize| {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for &i in &filled {
            let (c, r) = (
                (i % grid.width) as isize + dc,
                (i / grid.width) as isize + dr,
            );
            if c < 0 || r < 0 || c >= grid.width as isize || r >= grid.height as isize {
                continue;
            }
            a.push(f64::from(ortho.pixels[i]));
            b.push(predicted[r as usize * grid.width + c as usize]);
        }
        correlation(&a, &b)
    };
    let at_zero = shifted(0, 0);
    let mut best = (0, 0, at_zero);
    for dr in -3..=3isize {
        for dc in -3..=3isize {
            let c = shifted(dc, dr);
            if c > best.2 {
                best = (dc, dr, c);
            }
        }
    }
    println!(
        "ortho: {} cells filled of {}, correlation with truth radiance {at_zero:.3}, best shift {:?}, \
         one-cell shift {:.3}, three-cell shift {:.3}",
        filled.len(),
        grid.len(),
        (best.0, best.1),
        shifted(1, 0),
        shifted(3, 0)
    );
    assert!(
        at_zero >= 0.8,
        "ortho vs truth radiance correlation {at_zero:.3} < 0.8"
    );
    assert_eq!(
        (best.0, best.1),
        (0, 0),
        "ortho registers best at a shift of {:?} cells (5 cm each), not 0",
        (best.0, best.1)
    );
}
