//! Dense stereo against the simulator's true disparity on rendered survey pairs of the default
//! scene: each pair is rendered by `sim-hw` at its true angles, rectified with the ground-plane
//! transform as the DEM stage does (without its blank frame padding), and matched over the DEM
//! stage's search range (`dem::pair_points::search_range`). The
//! true disparity of a rectified left pixel comes from an exact ray cast of its sight line
//! against the true heightfield, the hit projected into the rectified right camera and expressed
//! as a residual of the ground-plane transform. Pixels whose true surface point the right camera
//! does not see (occluded, or off its sensor) have no truth and are counted apart: a valid
//! disparity there is a miss of the left-right check.
//!
//! The figure that matters for the DEM is the share of **gross outliers**, valid disparities more
//! than 3 px off: a forward (splat) DEM turns each into a wrong height.

use nalgebra::{Point2, Point3};

use formats::calibration::CalibrationFile;
use formats::head::HeadModel;
use formats::image::GreyImage;
use sim_hw::{Scene, Side, SurveyPlan, World, render_pair};
use vision::dem::DemParams;
use vision::dem::pair_points::search_range;
use vision::rectify::RectifiedPair;
use vision::stereo::{RightMap, StereoParams, match_pair};

/// A rendered, rectified pair with the true residual disparity of each left pixel.
struct TruthPair {
    pair: RectifiedPair,
    search: (i32, i32),
    /// True residual disparity of each left pixel's surface point; NaN where the pixel shows no
    /// terrain (outside the original left image, or its ray meets no terrain).
    truth: Vec<f64>,
    /// How the right camera sees each left pixel's surface point.
    seen: Vec<Seen>,
}

/// How the right camera sees the surface point of a left pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seen {
    /// The pixel shows no terrain.
    NoTerrain,
    /// Seen: the pixel has a true match.
    Yes,
    /// On the right sensor but hidden by terrain.
    Occluded,
    /// Off the right sensor.
    OffSensor,
}

/// sim-hw renders the one grey image type of `formats`, so this is a copy of it.
fn ground_image(image: &GreyImage) -> GreyImage {
    image.clone()
}

fn truth_pair(world: &World, model: &HeadModel, pan: f64, tilt: f64, capture: u64) -> TruthPair {
    let (l, r) = render_pair(world, pan, tilt, capture);
    let pair =
        RectifiedPair::new(model, pan, tilt, &ground_image(&l), &ground_image(&r), true).unwrap();
    // The search range the DEM stage uses (its default relief and distance bands).
    let params = DemParams::around_head(20.0, 0.05).unwrap();
    let search = search_range(&pair, &params).unwrap().unwrap();
    let rect = &pair.rectification;
    let warp = pair.warp.unwrap();
    let site_from_rect =
        pair.site_from_left.rotation.to_rotation_matrix() * rect.rect_from_left.inverse();
    let origin = Point3::from(pair.site_from_left.translation.vector);
    let (w, h) = (pair.left.width, pair.left.height);
    let mut truth = vec![f64::NAN; w * h];
    let mut seen = vec![Seen::NoTerrain; w * h];
    let boxes = world.body_boxes();
    for v in 0..h {
        for u in 0..w {
            let px = Point2::new(u as f64, v as f64);
            let inside = rect
                .left_original(&px)
                .is_some_and(|o| rect.camera.contains(&o));
            if !inside {
                continue;
            }
            let dir = site_from_rect * rect.left.ray(&px).into_inner();
            let Some(hit) = world.cast(&origin, &dir, &boxes, 200.0) else {
                continue;
            };
            let on_sensor = world
                .head
                .project(Side::Right, pan, tilt, &hit.point)
                .is_some_and(|q| world.head.camera.contains(&q));
            seen[v * w + u] = if !on_sensor {
                Seen::OffSensor
            } else if world.visible_in(Side::Right, pan, tilt, &hit.point) {
                Seen::Yes
            } else {
                Seen::Occluded
            };
            let p_rect =
                rect.rect_from_left * pair.site_from_left.inverse_transform_point(&hit.point);
            let d = rect.disparity_of(&p_rect);
            truth[v * w + u] = warp.residual_disparity(u as f64, v as f64, d);
        }
    }
    TruthPair {
        pair,
        search,
        truth,
        seen,
    }
}

/// Error figures of one matcher over a set of pairs.
#[derive(Debug, Default, Clone, Copy)]
struct Errors {
    /// Pixels with a true match.
    with_truth: usize,
    /// Valid disparities at pixels with a true match.
    valid: usize,
    /// Of those, more than 1 px and more than 3 px off.
    over_1: usize,
    over_3: usize,
    /// Terrain pixels occluded in the right image: all, given a valid disparity, and of those
    /// more than 3 px from the true disparity of the pixel's own (hidden) point.
    occluded: [usize; 3],
    /// Terrain pixels off the right sensor, likewise (the true disparity is the projection of
    /// the pixel's point into the rectified right camera, beyond its image).
    off_sensor: [usize; 3],
}

impl Errors {
    fn add(&mut self, truth: &TruthPair, disparity: &[f32]) {
        for ((&t, &seen), &d) in truth.truth.iter().zip(&truth.seen).zip(disparity) {
            let valid = d.is_finite();
            let off_by = |limit: f64| valid && (f64::from(d) - t).abs() > limit;
            let unmatched = match seen {
                Seen::NoTerrain => continue,
                Seen::Occluded => &mut self.occluded,
                Seen::OffSensor => &mut self.off_sensor,
                Seen::Yes => {
                    self.with_truth += 1;
                    self.valid += usize::from(valid);
                    self.over_1 += usize::from(off_by(1.0));
                    self.over_3 += usize::from(off_by(3.0));
                    continue;
                }
            };
            unmatched[0] += 1;
            unmatched[1] += usize::from(valid);
            unmatched[2] += usize::from(off_by(3.0));
        }
    }

    /// Share of the valid disparities on terrain more than 3 px from the true disparity of their
    /// pixel's point, matched or not: each would become a wrong point of a forward DEM.
    fn gross_share(&self) -> f64 {
        let all = self.valid + self.occluded[1] + self.off_sensor[1];
        (self.over_3 + self.occluded[2] + self.off_sensor[2]) as f64 / all.max(1) as f64
    }

    fn line(&self, name: &str) -> String {
        let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
        let [o, ov, og] = self.occluded;
        let [s, sv, sg] = self.off_sensor;
        format!(
            "| {name} | {:.1} % ({}) | {:.3} % | {:.3} % | {ov} ({og}) / {o} | {sv} ({sg}) / {s} | \
             {:.3} % |",
            pct(self.valid, self.with_truth),
            self.with_truth,
            pct(self.over_1, self.valid),
            pct(self.over_3, self.valid),
            100.0 * self.gross_share(),
        )
    }
}

fn scene(size: u32) -> Scene {
    let mut scene = Scene::preset("default").unwrap().with_image_size(size);
    scene.rover.present = false;
    scene
}

fn true_model(world: &World) -> HeadModel {
    CalibrationFile::from_json(&world.head.calibration_json().unwrap().to_string())
        .unwrap()
        .to_model()
        .unwrap()
}

fn params(search: (i32, i32), right_map: RightMap) -> StereoParams {
    let mut p = StereoParams::new(search.0, search.1);
    p.sgm.right_map = right_map;
    p.mask_fill = std::env::var_os("STEREO_NO_FILL_MASK").is_none();
    if let Ok(v) = std::env::var("STEREO_LR") {
        p.lr_tolerance = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("STEREO_SPECKLE") {
        p.speckle_area = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("STEREO_UNIQ") {
        p.uniqueness_percent = v.parse().unwrap();
    }
    p
}

/// Matches every pair with each right map and returns the errors per right map.
fn measure(pairs: &[TruthPair], maps: &[RightMap]) -> Vec<Errors> {
    maps.iter()
        .map(|&map| {
            let mut e = Errors::default();
            for t in pairs {
                let d = match_pair(&t.pair.left, &t.pair.right, &params(t.search, map)).unwrap();
                e.add(t, d.left.values());
                if std::env::var_os("STEREO_TRUTH_DIAG").is_some() {
                    diagnose(t, d.left.values());
                }
            }
            e
        })
        .collect()
}

/// Where the valid disparities without a true match land (diagnostics by hand).
fn diagnose(t: &TruthPair, disp: &[f32]) {
    let w = t.pair.left.width;
    let (mut on_zero, mut off, mut left_blank_valid, mut left_blank) = (0, 0, 0, 0);
    for (i, (&s, &d)) in t.seen.iter().zip(disp).enumerate() {
        let (u, v) = (i % w, i / w);
        if t.pair.left.pixels[i] == 0 {
            left_blank += 1;
            left_blank_valid += usize::from(d.is_finite());
        }
        if s != Seen::OffSensor
            && d.is_finite()
            && (f64::from(d) - t.truth[i]).abs() > 3.0
            && std::env::var_os("STEREO_TRUTH_PIXELS").is_some()
        {
            println!("  gross {s:?} ({u}, {v}) d {d:.2} true {:.2}", t.truth[i]);
        }
        if s == Seen::OffSensor && d.is_finite() {
            off += 1;
            let x = (u as f32 - d).round() as usize;
            on_zero += usize::from(t.pair.right.pixels[v * w + x.min(w - 1)] == 0);
            if std::env::var_os("STEREO_TRUTH_PIXELS").is_some() {
                let row = &t.pair.right.pixels[v * w..(v + 1) * w];
                let zero_near = (0..w).filter(|&j| row[j] == 0).map(|j| j.abs_diff(x)).min();
                println!(
                    "  ({u}, {v}) d {d:.2} true {:.2} right x {x} nearest zero {zero_near:?}",
                    t.truth[i]
                );
            }
        }
    }
    println!(
        "off-sensor valid {off}, landing on a zero right pixel {on_zero}; zero left pixels {left_blank}, valid {left_blank_valid}"
    );
}

const HEADER: &str = "| right map | valid of matched (pixels) | > 1 px | > 3 px | occluded: valid (> 3 px) \
                      / all | off right sensor: valid (> 3 px) / all | gross: valid > 3 px off |";

#[test]
fn sgm_gross_outliers_under_0_2_percent_on_rendered_near_ring() {
    // The nearest ring of the default survey at 256² (terrain 2–5 m: the band where a splat DEM
    // showed the outliers), two segments. Measured 0.057 % (cost diagonal) and 0.056 % (second match); before the fill
    // of the rectified right image was masked, 5.0 % with the cost-diagonal right map (valid
    // disparities of left pixels whose point is off the right sensor) and 0.055 % with the
    // second match.
    let scene = scene(256);
    let world = World::new(&scene).unwrap();
    let model = true_model(&world);
    let plan = SurveyPlan::from_scene(&scene);
    let near = plan.positions.iter().map(|p| p.ring).max().unwrap();
    let pairs: Vec<TruthPair> = plan
        .positions
        .iter()
        .filter(|p| p.ring == near)
        .take(2)
        .map(|p| truth_pair(&world, &model, p.pan, p.tilt, u64::from(p.id)))
        .collect();
    let maps = [RightMap::CostDiagonal, RightMap::SecondMatch];
    let errors = measure(&pairs, &maps);
    println!("{HEADER}");
    for (map, e) in maps.iter().zip(&errors) {
        println!("{}", e.line(&format!("{map:?}")));
    }
    for (map, e) in maps.iter().zip(&errors) {
        assert!(
            e.valid as f64 > 0.8 * e.with_truth as f64,
            "{map:?}: only {} of {} pixels valid",
            e.valid,
            e.with_truth
        );
        assert!(
            e.gross_share() < 0.002,
            "{map:?}: {:.3} % of valid disparities more than 3 px off",
            100.0 * e.gross_share()
        );
    }
}

/// The middle segment of each ring of the default survey, at 384² and 1024², by hand:
/// `cargo test --release -p vision --test stereo_sim_truth -- --ignored --nocapture`
/// (`STEREO_TRUTH_SIZES=384` for one size; `STEREO_NO_FILL_MASK=1` turns the fill mask off).
#[test]
#[ignore = "a few seconds per pair; run by hand for BENCHMARKS.md"]
fn sgm_errors_against_truth_per_ring_by_hand() {
    let sizes: Vec<u32> = std::env::var("STEREO_TRUTH_SIZES")
        .map(|s| s.split(',').map(|x| x.trim().parse().unwrap()).collect())
        .unwrap_or_else(|_| vec![384, 1024]);
    for size in sizes {
        let scene = scene(size);
        let world = World::new(&scene).unwrap();
        let model = true_model(&world);
        let plan = SurveyPlan::from_scene(&scene);
        let rings = plan.positions.iter().map(|p| p.ring).max().unwrap() + 1;
        for ring in 0..rings {
            let in_ring: Vec<_> = plan.positions.iter().filter(|p| p.ring == ring).collect();
            let p = in_ring[in_ring.len() / 2];
            let pairs = [truth_pair(&world, &model, p.pan, p.tilt, u64::from(p.id))];
            let maps = [RightMap::CostDiagonal, RightMap::SecondMatch];
            let errors = measure(&pairs, &maps);
            println!(
                "{size}², ring {ring} (tilt {:.1}°), search {:?}",
                p.tilt.to_degrees(),
                pairs[0].search
            );
            println!("{HEADER}");
            for (map, e) in maps.iter().zip(&errors) {
                println!("{}", e.line(&format!("{map:?}")));
            }
        }
    }
}
