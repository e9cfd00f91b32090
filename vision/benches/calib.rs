//! Benchmark of the calibration (issue 5, item 5): the paper's synthetic experiment (section 2.3)
//! on the `sim-hw` calibration preset (flat ground with planetary texture, nine pairs as three
//! rings × three segments, 1024 × 1024, 10° relative rotation about y), and the same on the
//! default rocky terrain, each compared with the truth in the paper's metrics, with the time per
//! stage.
//!
//! `cargo bench -p vision --bench calib` (optionally `-- SIZE` for another image size, or
//! `-- --dir SURVEY_DIR` to calibrate an existing survey against its truth.json, or
//! `-- --harris RUNS IMAGE...` to time the corner stage per image for
//! `scripts/bench_calib_peer.py`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use formats::head::HeadModel;
use formats::image::GreyImage;
use formats::survey::Survey;
use sim_hw::{Scene, SurveyPlan, World, write_survey};
use vision::calib::harris::{HarrisConfig, detect_corners, harris_response};
use vision::calib::image_features::ImageFeatures;
use vision::calib::pipeline::{CalibrationConfig, CalibrationInput, calibrate};
use vision::calib::report::{compare, summary};

/// The paper's figures (section 2.3), degrees.
const PAPER: [f64; 4] = [0.0252, 0.093, 0.138, 0.618];

fn render(scene: &Scene, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let world = World::new(scene)?;
    let plan = SurveyPlan::from_scene(scene);
    write_survey(dir, &world, &plan, 0.5)?;
    Ok(())
}

fn run(name: &str, dir: &Path) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let survey = Survey::load(dir)?;
    let input = CalibrationInput::from_survey(&survey)?;
    let load_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let calibration = calibrate(&input, &CalibrationConfig::default(), &|_| {})?;
    let calib_s = t1.elapsed().as_secs_f64();
    let truth = HeadModel::load(&dir.join("truth.json"))?;
    println!("== {name}: {}", dir.display());
    print!("{}", summary(&calibration));
    println!("load {load_s:.2} s, calibrate {calib_s:.2} s");
    println!(
        "| method | rotation axis (°) | rotation angle (°) | tilt axis (°) | pan axis (°) | baseline dir (°) |"
    );
    println!("|---|---|---|---|---|---|");
    println!(
        "| paper (2.3) | {} | {} | {} | {} | – |",
        PAPER[0], PAPER[1], PAPER[2], PAPER[3]
    );
    for (label, model) in [
        ("ours, paper's method", &calibration.paper),
        ("ours, joint refinement", &calibration.joint),
    ] {
        let e = compare(model, &truth);
        println!(
            "| {label} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            e.rotation_axis_deg,
            e.rotation_angle_deg,
            e.tilt_axis_deg,
            e.pan_axis_deg,
            e.baseline_direction_deg
        );
    }
    encoder_check(&input, &calibration, dir)?;
    // The joint refinement with the relative pose held, and with the encoder readings taken as
    // exact (the defect of session 1), beside the default.
    let sigma = CalibrationConfig::default().bundle.encoder_sigma_rad;
    // Session 1's robust scale, with the default encoder corrections.
    {
        let mut variant = CalibrationConfig::default();
        variant.bundle.huber_px = 1.0;
        let e = compare(&calibrate(&input, &variant, &|_| {})?.joint, &truth);
        println!(
            "| ours, joint, Huber 1 px (default 0.3 px) | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            e.rotation_axis_deg,
            e.rotation_angle_deg,
            e.tilt_axis_deg,
            e.pan_axis_deg,
            e.baseline_direction_deg
        );
    }
    for (label, refine_relative, refine_encoders, encoder_sigma_rad) in [
        (
            "joint, encoder prior 0.003° (default 0.01°)",
            true,
            true,
            0.003_f64.to_radians(),
        ),
        ("joint, relative pose held", false, true, sigma),
        (
            "joint, encoders as read, relative held",
            false,
            false,
            sigma,
        ),
        ("joint, encoders as read, relative free", true, false, sigma),
    ] {
        let mut variant = CalibrationConfig::default();
        variant.bundle.refine_relative = refine_relative;
        variant.bundle.refine_encoders = refine_encoders;
        variant.bundle.encoder_sigma_rad = encoder_sigma_rad;
        let other = calibrate(&input, &variant, &|_| {})?;
        let e = compare(&other.joint, &truth);
        println!(
            "| ours, {label} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            e.rotation_axis_deg,
            e.rotation_angle_deg,
            e.tilt_axis_deg,
            e.pan_axis_deg,
            e.baseline_direction_deg
        );
    }
    seed_spread(&input, &truth)?;
    for r in [&calibration.relative_paper, &calibration.relative_direct] {
        let as_model = HeadModel {
            left_from_right: r.left_from_right,
            ..truth.clone()
        };
        let e = compare(&as_model, &truth);
        println!(
            "| relative only: {} | {:.4} | {:.4} | – | – | {:.4} |",
            r.method, e.rotation_axis_deg, e.rotation_angle_deg, e.baseline_direction_deg
        );
    }
    Ok(())
}

/// RANSAC seeds of the spread run (the default seed is the first).
const SEEDS: usize = 5;

/// The default calibration again with other RANSAC seeds: how far the figures move when only the
/// random samples change (median and worst over the seeds, per metric).
fn seed_spread(input: &CalibrationInput, truth: &HeadModel) -> anyhow::Result<()> {
    let mut rows: Vec<[f64; 4]> = Vec::new();
    for k in 0..SEEDS as u64 {
        let mut config = CalibrationConfig::default();
        config.ransac.seed += 1000 * k;
        let c = calibrate(input, &config, &|_| {})?;
        let e = compare(&c.joint, truth);
        rows.push([
            e.rotation_axis_deg,
            e.rotation_angle_deg,
            e.tilt_axis_deg,
            e.pan_axis_deg,
        ]);
    }
    let stat = |m: usize, worst: bool| {
        let mut v: Vec<f64> = rows.iter().map(|r| r[m]).collect();
        v.sort_by(f64::total_cmp);
        if worst {
            v[v.len() - 1]
        } else {
            v[v.len() / 2]
        }
    };
    for (label, worst) in [("median", false), ("worst", true)] {
        println!(
            "| ours, joint (default), {label} of {SEEDS} RANSAC seeds | {:.4} | {:.4} | {:.4} | {:.4} | – |",
            stat(0, worst),
            stat(1, worst),
            stat(2, worst),
            stat(3, worst)
        );
    }
    Ok(())
}

/// The joint refinement's encoder corrections against the true angles the images were taken at
/// (`truth.json`, `pairs_true`): RMS of reading − truth before and after.
fn encoder_check(
    input: &CalibrationInput,
    calibration: &vision::calib::pipeline::Calibration,
    dir: &Path,
) -> anyhow::Result<()> {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json"))?)?;
    let Some(pairs_true) = truth["pairs_true"].as_array() else {
        return Ok(());
    };
    let true_of = |id: &str| {
        pairs_true
            .iter()
            .find(|p| p["id"].to_string().trim_matches('"') == id)
            .and_then(|p| Some((p["pan_rad"].as_f64()?, p["tilt_rad"].as_f64()?)))
    };
    let kept = input
        .pairs
        .iter()
        .filter(|p| !calibration.skipped_pairs.contains(&p.id));
    let (mut before, mut after, mut n) = (0.0, 0.0, 0usize);
    for (pair, corrected) in kept.zip(&calibration.bundle.encoders) {
        let Some((pan, tilt)) = true_of(&pair.id) else {
            continue;
        };
        if std::env::var_os("CALIB_BENCH_VIEWS").is_some() {
            println!(
                "view {} ring {} segment {}: pan {:+.4}° corrected by {:+.4}° (truth {:+.4}°), tilt {:+.4}° by {:+.4}° (truth {:+.4}°)",
                pair.id,
                pair.ring,
                pair.segment,
                pair.pan.to_degrees(),
                (corrected.0 - pair.pan).to_degrees(),
                (pan - pair.pan).to_degrees(),
                pair.tilt.to_degrees(),
                (corrected.1 - pair.tilt).to_degrees(),
                (tilt - pair.tilt).to_degrees()
            );
        }
        before += (pair.pan - pan).powi(2) + (pair.tilt - tilt).powi(2);
        after += (corrected.0 - pan).powi(2) + (corrected.1 - tilt).powi(2);
        n += 2;
    }
    if n > 0 {
        println!(
            "encoder readings vs the true angles: RMS {:.4}° as read, {:.4}° corrected",
            (before / n as f64).sqrt().to_degrees(),
            (after / n as f64).sqrt().to_degrees()
        );
    }
    Ok(())
}

/// Times the corner stage on each image (median of `runs`): the Harris response alone, the
/// detector (response, maxima, grid spread, sub-pixel refinement) and the whole feature stage
/// (detector and patch descriptors). One JSON line per image, read by
/// `scripts/bench_calib_peer.py`.
fn time_harris(runs: usize, images: &[String]) -> anyhow::Result<()> {
    let config = HarrisConfig::default();
    for path in images {
        let image = GreyImage::load(Path::new(path))?;
        let (w, h) = (image.width, image.height);
        let samples = image.to_f32();
        let median_ms = |f: &dyn Fn() -> usize| -> (f64, usize) {
            let mut times = Vec::with_capacity(runs);
            let mut count = 0;
            for _ in 0..runs.max(1) {
                let t = Instant::now();
                count = f();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            (times[times.len() / 2], count)
        };
        let (response_ms, _) = median_ms(&|| harris_response(&samples, w, h, &config).len());
        let (detect_ms, corners) = median_ms(&|| detect_corners(&samples, w, h, &config).len());
        let (features_ms, _) = median_ms(&|| {
            ImageFeatures::from_samples(samples.clone(), w, h, &config)
                .features
                .len()
        });
        println!(
            "{}",
            serde_json::json!({
                "image": path,
                "width": w,
                "height": h,
                "threads": rayon::current_num_threads(),
                "response_ms": response_ms,
                "detect_ms": detect_ms,
                "features_ms": features_ms,
                "corners": corners,
            })
        );
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    if let Some(i) = args.iter().position(|a| a == "--harris") {
        let runs: usize = args
            .get(i + 1)
            .ok_or_else(|| anyhow::anyhow!("--harris needs RUNS IMAGE..."))?
            .parse()?;
        return time_harris(runs, &args[i + 2..]);
    }
    if let Some(i) = args.iter().position(|a| a == "--dir") {
        let dir = PathBuf::from(
            args.get(i + 1)
                .ok_or_else(|| anyhow::anyhow!("--dir needs a path"))?,
        );
        return run("given survey", &dir);
    }
    let size: u32 = args.first().map(|s| s.parse()).transpose()?.unwrap_or(1024);
    let root = std::env::temp_dir().join(format!("ground-calib-bench-{size}"));
    for (name, scene) in [
        (
            "calibration preset (flat, paper 2.3)",
            Scene::preset("calibration")?.with_image_size(size),
        ),
        (
            "default rocky terrain",
            Scene::default().with_image_size(size),
        ),
    ] {
        let dir = root.join(name.split_whitespace().next().unwrap_or("survey"));
        if !dir.join("survey.json").exists() {
            let t = Instant::now();
            render(&scene, &dir)?;
            println!("rendered {name} in {:.1} s", t.elapsed().as_secs_f64());
        }
        run(name, &dir)?;
    }
    Ok(())
}
