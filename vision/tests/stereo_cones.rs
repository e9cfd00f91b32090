//! Dense stereo against the real Middlebury 2003 Cones ground truth (fixtures/middlebury_cones,
//! see PROVENANCE.md there): bad-2.0 on non-occluded pixels with known truth, over the columns
//! x ≥ 64, missing disparities counted as bad. OpenCV 5.1 StereoSGBM scores 4.60 % there.

use std::path::{Path, PathBuf};

use formats::image::GreyImage;
use vision::stereo::{DisparityMap, Matcher, RightMap, SgmPaths, StereoParams, match_pair};

/// OpenCV StereoSGBM's bad-2.0 on this pair with the README's parameters, measured with
/// `scripts/bench_stereo.py` (4.604 %).
const OPENCV_SGBM_BAD2_PERCENT: f64 = 4.61;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../ground/tests/fixtures/middlebury_cones")
        .join(name)
}

struct Cones {
    left: GreyImage,
    right: GreyImage,
    truth: DisparityMap,
    /// Non-zero where the pixel is visible in both views.
    visible: Vec<u8>,
}

fn cones() -> Cones {
    Cones {
        left: GreyImage::load(&fixture("left.tif")).unwrap(),
        right: GreyImage::load(&fixture("right.tif")).unwrap(),
        truth: DisparityMap::read_tiff(&fixture("disp_left.tif")).unwrap(),
        // A palette PNG, so it goes through the image crate rather than the grey loader.
        visible: image::open(fixture("occlusion.png"))
            .unwrap()
            .to_luma8()
            .into_raw(),
    }
}

/// (bad-2.0 %, share of evaluated pixels left without a disparity %).
fn bad2(c: &Cones, disp: &DisparityMap) -> (f64, f64) {
    let (mut n, mut bad, mut missing) = (0usize, 0usize, 0usize);
    for v in 0..disp.height() {
        for u in 64..disp.width() {
            let t = c.truth.at(u, v);
            if t <= 0.0 || c.visible[v * disp.width() + u] == 0 {
                continue;
            }
            n += 1;
            let d = disp.at(u, v);
            if !d.is_finite() {
                missing += 1;
                bad += 1;
            } else if (d - t).abs() > 2.0 {
                bad += 1;
            }
        }
    }
    (
        100.0 * bad as f64 / n as f64,
        100.0 * missing as f64 / n as f64,
    )
}

#[test]
fn sgm_bad2_on_cones_at_most_opencv_sgbm() {
    let c = cones();
    let params = StereoParams::new(0, 63);
    assert_eq!(params.matcher, Matcher::Sgm, "SGM is the default matcher");
    let disp = match_pair(&c.left, &c.right, &params).unwrap();
    let (bad, missing) = bad2(&c, &disp.left);
    println!("SGM bad-2.0 {bad:.2} % (missing {missing:.2} %)");
    assert!(
        bad <= OPENCV_SGBM_BAD2_PERCENT,
        "bad-2.0 {bad:.2} % > {OPENCV_SGBM_BAD2_PERCENT} %"
    );
}

#[test]
fn sgm_eight_paths_bad2_on_cones_at_most_opencv_sgbm() {
    // The eight-path mode (downward sweep stored, upward sweep added) must be at least as good.
    let c = cones();
    let mut params = StereoParams::new(0, 63);
    params.sgm.paths = SgmPaths::Eight;
    let disp = match_pair(&c.left, &c.right, &params).unwrap();
    let (bad, missing) = bad2(&c, &disp.left);
    println!("SGM 8 paths bad-2.0 {bad:.2} % (missing {missing:.2} %)");
    assert!(
        bad <= OPENCV_SGBM_BAD2_PERCENT,
        "bad-2.0 {bad:.2} % > {OPENCV_SGBM_BAD2_PERCENT} %"
    );
}

#[test]
fn sgm_second_match_check_bad2_on_cones_at_most_opencv_sgbm() {
    // The stricter left-right check against an independent right-referenced match.
    let c = cones();
    let mut params = StereoParams::new(0, 63);
    params.sgm.right_map = RightMap::SecondMatch;
    let disp = match_pair(&c.left, &c.right, &params).unwrap();
    let (bad, missing) = bad2(&c, &disp.left);
    println!("SGM second-match check bad-2.0 {bad:.2} % (missing {missing:.2} %)");
    assert!(
        bad <= OPENCV_SGBM_BAD2_PERCENT,
        "bad-2.0 {bad:.2} % > {OPENCV_SGBM_BAD2_PERCENT} %"
    );
}

#[test]
fn ncc_dp_bad2_on_cones_within_three_times_opencv() {
    // The paper's matcher is kept for comparison; it is expected to be worse than SGM, not broken.
    let c = cones();
    let mut params = StereoParams::new(0, 63);
    params.matcher = Matcher::NccDp;
    let disp = match_pair(&c.left, &c.right, &params).unwrap();
    let (bad, missing) = bad2(&c, &disp.left);
    println!("NCC-DP bad-2.0 {bad:.2} % (missing {missing:.2} %)");
    assert!(bad <= 3.0 * OPENCV_SGBM_BAD2_PERCENT, "bad-2.0 {bad:.2} %");
}

#[test]
fn right_disparities_agree_with_left_on_cones() {
    // The right map, warped to the left through itself, must agree with the left map where both
    // are known: this is the left-right check seen from the outside.
    let c = cones();
    let disp = match_pair(&c.left, &c.right, &StereoParams::new(0, 63)).unwrap();
    let (w, h) = (disp.left.width(), disp.left.height());
    let (mut n, mut agree) = (0, 0);
    for v in 0..h {
        for j in 0..w {
            let d = disp.right.at(j, v);
            if !d.is_finite() {
                continue;
            }
            let u = j + d as usize;
            if u < w && disp.left.at(u, v).is_finite() {
                n += 1;
                if (disp.left.at(u, v) - d).abs() <= 1.5 {
                    agree += 1;
                }
            }
        }
    }
    assert!(n > w * h / 2, "too few right disparities: {n}");
    assert!(agree as f64 / n as f64 > 0.97, "{agree}/{n}");
}

/// Parameter sweep, run by hand: `cargo test --release -p vision --test stereo_cones -- --ignored
/// --nocapture`.
#[test]
#[ignore]
fn sweep_parameters() {
    let c = cones();
    for (cw, ch, p1, p2, gamma) in [
        (9, 7, 12, 150, 12.0),
        (7, 7, 10, 120, 12.0),
        (5, 5, 6, 80, 12.0),
    ] {
        for (uniq, lr, speckle, median) in [
            (5, 1.0, 100, true),
            (5, 1.5, 100, true),
            (5, 1.0, 50, true),
            (5, 1.5, 50, true),
            (0, 1.5, 0, true),
        ] {
            let mut params = StereoParams::new(0, 63);
            params.sgm.p1 = p1;
            params.sgm.p2 = p2;
            params.sgm.p2_gamma = gamma;
            params.sgm.census = vision::stereo::CensusWindow {
                width: cw,
                height: ch,
            };
            params.uniqueness_percent = uniq;
            params.lr_tolerance = lr;
            params.speckle_area = speckle;
            params.median = median;
            let disp = match_pair(&c.left, &c.right, &params).unwrap();
            let (bad, missing) = bad2(&c, &disp.left);
            println!(
                "census {cw}x{ch} p1 {p1} p2 {p2} g {gamma} u {uniq} lr {lr} sp {speckle} med {median}: bad {bad:.2} missing {missing:.2}"
            );
        }
    }
    for occ in [0.3, 0.5, 0.8] {
        for r in [2, 3, 4] {
            for minc in [0.0, 0.3] {
                let mut params = StereoParams::new(0, 63);
                params.matcher = Matcher::NccDp;
                params.ncc_dp.occlusion_cost = occ;
                params.ncc_dp.radius = r;
                params.ncc_dp.min_correlation = minc;
                let disp = match_pair(&c.left, &c.right, &params).unwrap();
                let (bad, missing) = bad2(&c, &disp.left);
                println!("ncc occ {occ} r {r} minc {minc}: bad {bad:.2} missing {missing:.2}");
            }
        }
    }
}
