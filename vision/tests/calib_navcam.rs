//! Real images (issue 5, item 6): Harris + NCC matching and the robust fundamental matrix on the
//! MSL Curiosity Navcam pair (raw, unrectified, 45° field of view, 42.4 cm baseline).
//!
//! There is no ground truth for these images, so the measure is the point-to-epipolar-line
//! distance of the inliers; OpenCV's MAGSAC++ keeps about 1,300 Harris + NCC matches at about
//! 0.3 px there.

use std::path::Path;

use formats::image::GreyImage;
use vision::calib::epipolar::{
    Correspondence, RansacConfig, epipolar_distances, fresh_rng, ransac_fundamental,
};
use vision::calib::harris::HarrisConfig;
use vision::calib::image_features::ImageFeatures;
use vision::calib::ncc::MatchConfig;

fn fixture(name: &str) -> GreyImage {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../ground/tests/fixtures/msl_navcam")
        .join(name);
    GreyImage::load(&path).expect("navcam fixture")
}

#[test]
fn navcam_pair_median_epipolar_distance_under_a_quarter_pixel_also_on_held_out_matches() {
    let left = fixture("NLB_524534514EDR_F0562034NCAM00280M_.jpeg");
    let right = fixture("NRB_524534514EDR_F0562034NCAM00280M_.jpeg");
    let harris = HarrisConfig::default();
    let (fl, fr) = rayon::join(
        || ImageFeatures::new(&left, &harris),
        || ImageFeatures::new(&right, &harris),
    );
    let config = MatchConfig::default();
    // No head model for the Navcam: a wide window first, then the epipolar band.
    let coarse = fl.match_predicted(&fr, |p| Some(*p), 300.0, 60.0, &config);
    let pooled: Vec<Correspondence> = coarse
        .iter()
        .map(|m| Correspondence {
            left: m.point_a,
            right: m.point_b,
        })
        .collect();
    let fit = ransac_fundamental(&pooled, &RansacConfig::default(), &mut fresh_rng(1)).expect("F");
    let guided = fl.match_epipolar(&fr, &fit.model, 2.0, 0.0, 300.0, &config);
    let pooled: Vec<Correspondence> = guided
        .iter()
        .map(|m| Correspondence {
            left: m.point_a,
            right: m.point_b,
        })
        .collect();
    let fit = ransac_fundamental(&pooled, &RansacConfig::default(), &mut fresh_rng(2)).expect("F");
    let mut distances: Vec<f64> = fit
        .inliers
        .iter()
        .map(|&i| {
            let (dl, dr) = epipolar_distances(&fit.model, &pooled[i]);
            0.5 * (dl.abs() + dr.abs())
        })
        .collect();
    distances.sort_by(f64::total_cmp);
    let median = distances[distances.len() / 2];
    eprintln!(
        "navcam: {} + {} corners, {} coarse matches, {} guided matches, {} inliers, median epipolar distance {:.3} px",
        fl.features.len(),
        fr.features.len(),
        coarse.len(),
        guided.len(),
        fit.inliers.len(),
        median
    );
    // Measured (fixed seeds): 1,260 inliers of 1,271 guided matches, median 0.079 px; bounds a
    // third and 3x (were 300 inliers and 0.5 px).
    assert!(fit.inliers.len() >= 420, "{} inliers", fit.inliers.len());
    assert!(median < 0.25, "median epipolar distance {median} px");

    // Held out: the median over RANSAC's own inliers is taken on the points it chose. Fit F on
    // the even-numbered guided matches only and measure it on every odd-numbered one, inlier or
    // not (the median tolerates the outliers among them).
    let (even, odd): (Vec<_>, Vec<_>) = pooled.iter().enumerate().partition(|(i, _)| i % 2 == 0);
    let even: Vec<Correspondence> = even.into_iter().map(|(_, c)| *c).collect();
    let held_fit =
        ransac_fundamental(&even, &RansacConfig::default(), &mut fresh_rng(3)).expect("F");
    let mut held: Vec<f64> = odd
        .iter()
        .map(|(_, c)| {
            let (dl, dr) = epipolar_distances(&held_fit.model, c);
            0.5 * (dl.abs() + dr.abs())
        })
        .collect();
    held.sort_by(f64::total_cmp);
    let held_median = held[held.len() / 2];
    eprintln!(
        "navcam held out: F from {} even matches, median epipolar distance {held_median:.3} px over all {} odd ones",
        even.len(),
        held.len()
    );
    // Measured 0.082 px over 635 (the inliers' own median was 0.079: the selection flatters it
    // by 4 %); bound 3x.
    assert!(
        held_median < 0.25,
        "held-out median epipolar distance {held_median} px"
    );
}
