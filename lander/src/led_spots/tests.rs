use super::*;

/// Deterministic pseudo-random noise (xorshift), roughly uniform in ±amp.
fn noise(state: &mut u32, amp: f32) -> f32 {
    *state ^= *state << 13;
    *state ^= *state >> 17;
    *state ^= *state << 5;
    (*state as f32 / u32::MAX as f32 * 2.0 - 1.0) * amp
}

fn render(
    width: u16,
    height: u16,
    spots: &[(f32, f32, f32)],
    seed: u32,
) -> [std::vec::Vec<u16>; 2] {
    let mut s = seed;
    let mut on = std::vec::Vec::new();
    let mut off = std::vec::Vec::new();
    for y in 0..height {
        for x in 0..width {
            let background = 800.0 + 200.0 * ((x as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
            let mut led = 0.0;
            for &(u, v, a) in spots {
                let r2 = (x as f32 - u).powi(2) + (y as f32 - v).powi(2);
                led += a * (-r2 / (2.0 * 0.9f32.powi(2))).exp();
            }
            off.push((background + noise(&mut s, 3.0)).round() as u16);
            on.push((background + led + noise(&mut s, 3.0)).round() as u16);
        }
    }
    [on, off]
}

extern crate std;

#[test]
fn finds_gaussian_spots_within_a_twentieth_of_a_pixel() {
    let roi = Roi {
        x: 100,
        y: 50,
        width: 64,
        height: 48,
    };
    let truth = [
        (10.3, 12.7, 900.0),
        (40.55, 30.2, 600.0),
        (55.9, 40.05, 300.0),
    ];
    let [on, off] = render(roi.width, roi.height, &truth, 7);
    let found = find_spots(&on, &off, roi, &SpotParams::default(), 0.0, 4095).unwrap();
    assert_eq!(found.spots.len(), 3, "{found:?}");
    // Uniform ±3 noise, difference of two: σ = 3·√(2/3) ≈ 2.45.
    assert!(
        (found.noise_sigma - 2.45).abs() < 0.4,
        "{}",
        found.noise_sigma
    );
    for (spot, (u, v, _)) in found.spots.iter().zip(truth.iter()) {
        let du = spot.u - (u + 100.0);
        let dv = spot.v - (v + 50.0);
        assert!(du.abs() < 0.05 && dv.abs() < 0.05, "{spot:?} vs {u},{v}");
        assert!(spot.sigma_px < 0.05);
    }
}

#[test]
fn a_static_hot_pixel_cancels_and_a_constant_scene_has_no_spots() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 32,
        height: 32,
    };
    let [mut on, mut off] = render(32, 32, &[], 3);
    on[100] = 4095;
    off[100] = 4095;
    let found = find_spots(&on, &off, roi, &SpotParams::default(), 0.0, 4095).unwrap();
    assert!(found.spots.is_empty());
}

#[test]
fn a_changed_scene_is_cluttered_not_a_panic() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 200,
        height: 20,
    };
    let pixels = roi.pixels();
    let off = std::vec![0u16; pixels];
    // A checkerboard of lit pixels: many separate components.
    let on: std::vec::Vec<u16> = (0..pixels)
        .map(|i| {
            if (i / 200 + i % 200) % 2 == 0 && (i / 200) % 3 == 0 {
                1000
            } else {
                0
            }
        })
        .collect();
    assert_eq!(
        find_spots(&on, &off, roi, &SpotParams::default(), 0.0, 4095),
        Err(SpotError::Cluttered)
    );
    assert_eq!(
        find_spots(&on[..10], &off, roi, &SpotParams::default(), 0.0, 4095),
        Err(SpotError::BufferTooShort)
    );
    // A region of no width or no height has no spots (and is no panic).
    for (width, height) in [(0, 5), (5, 0)] {
        let empty = Roi {
            x: 0,
            y: 0,
            width,
            height,
        };
        let found = find_spots(&on, &off, empty, &SpotParams::default(), 0.0, 4095).unwrap();
        assert!(found.spots.is_empty());
    }
}

#[test]
fn two_leds_three_pixels_apart_are_split_at_their_peaks() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 40,
        height: 20,
    };
    let truth = [(18.2, 9.6, 400.0), (21.6, 9.9, 380.0)];
    let [on, off] = render(roi.width, roi.height, &truth, 11);
    // 3.8 σ apart, unsaturated: farther than the merge radius of their image size.
    let found = find_spots(&on, &off, roi, &SpotParams::default(), 0.9, 4095).unwrap();
    assert_eq!(found.spots.len(), 2, "{found:?}");
    let mut us: std::vec::Vec<f32> = found.spots.iter().map(|s| s.u).collect();
    us.sort_by(f32::total_cmp);
    assert!(
        (us[0] - 18.2).abs() < 0.15 && (us[1] - 21.6).abs() < 0.15,
        "{us:?}"
    );
}

#[test]
fn a_saturated_plateau_is_one_spot() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 30,
        height: 30,
    };
    let mut on = std::vec![100u16; 900];
    let off = std::vec![100u16; 900];
    for y in 0..30 {
        for x in 0..30 {
            let r2 = (x as f32 - 14.3f32).powi(2) + (y as f32 - 15.0f32).powi(2);
            if r2 < 25.0 {
                on[y * 30 + x] = 4095;
            }
        }
    }
    let found = find_spots(&on, &off, roi, &SpotParams::default(), 0.0, 4095).unwrap();
    assert_eq!(found.spots.len(), 1, "{found:?}");
}

#[test]
fn a_u_shaped_spot_merges_into_one_component() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 8,
        height: 4,
    };
    // Two arms, separate runs for three rows, joined by the bottom row (one peak there).
    #[rustfmt::skip]
    let on: [u16; 32] = [
        0, 20, 0, 0, 0, 20, 0, 0,
        0, 35, 0, 0, 0, 35, 0, 0,
        0, 50, 0, 0, 0, 50, 0, 0,
        0, 0, 60, 70, 60, 0, 0, 0,
    ];
    let off = [0u16; 32];
    let found = find_spots(&on, &off, roi, &SpotParams::default(), 0.0, 4095).unwrap();
    assert_eq!(found.spots.len(), 1);
    assert_eq!(found.spots[0].pixels, 9);
    assert!((found.spots[0].u - 3.0).abs() < 1e-4);
}

/// An 8-bit on/off pair of saturating LEDs (Gaussian glow of standard deviation `sigma`,
/// peak 1.5 × full scale) over a background of 120 left of column `step` − 3, a lit edge of
/// 160 up to `step` and 20 right of it (the rover's edge), with noise of about 2 grey
/// levels in each image.
fn render_saturated(
    size: u16,
    leds: &[(f32, f32)],
    sigma: f32,
    step: u16,
    seed: u32,
) -> [std::vec::Vec<u16>; 2] {
    let mut s = seed;
    let mut on = std::vec::Vec::new();
    let mut off = std::vec::Vec::new();
    for y in 0..size {
        for x in 0..size {
            let background = if x + 3 < step {
                120.0
            } else if x < step {
                160.0
            } else {
                20.0
            };
            let mut led = 0.0;
            for &(u, v) in leds {
                let r2 = (x as f32 - u).powi(2) + (y as f32 - v).powi(2);
                led += 1.5 * 255.0 * (-r2 / (2.0 * sigma * sigma)).exp();
            }
            let n = |s: &mut u32| noise(s, 2.0) + noise(s, 2.0) + noise(s, 2.0);
            off.push((background + n(&mut s)).round().clamp(0.0, 255.0) as u16);
            on.push((background + led + n(&mut s)).round().clamp(0.0, 255.0) as u16);
        }
    }
    [on, off]
}

#[test]
fn a_saturated_led_across_a_background_step_is_one_spot_at_the_led_size() {
    let roi = Roi {
        x: 10,
        y: 20,
        width: 60,
        height: 60,
    };
    let params = SpotParams::default();
    // 6 mm LED at 3.4 m, f = 2517 px: σ ≈ 4.5 px.
    let sigma = led_image_sigma_px(&params, 2517.0, 3.4);
    assert!((sigma - 4.48).abs() < 0.02, "{sigma}");
    let (mut split, mut far) = (0, 0.0f32);
    for seed in 1..=20 {
        let [on, off] = render_saturated(60, &[(30.3, 29.6)], 4.4, 31, seed);
        let peer = find_spots(&on, &off, roi, &params, 0.0, 255).unwrap();
        split += usize::from(peer.spots.len() > 1);
        let found = find_spots(&on, &off, roi, &params, sigma, 255).unwrap();
        assert_eq!(found.spots.len(), 1, "seed {seed}: {found:?}");
        let spot = found.spots[0];
        far = far.max(libm::hypotf(spot.u - 40.3, spot.v - 49.6));
    }
    // Without the LED's size the noise and the step split the spot (the peer).
    assert!(split >= 10, "{split} of 20 split without merging");
    // The saturated core weighs the darker side more: the centroid is biased by about a
    // pixel towards it.
    assert!(far < 1.5, "{far}");
}

#[test]
fn two_saturated_leds_farther_apart_than_the_merge_radius_stay_two_spots() {
    let roi = Roi {
        x: 0,
        y: 0,
        width: 70,
        height: 50,
    };
    let params = SpotParams::default();
    let sigma = led_image_sigma_px(&params, 2517.0, 3.4);
    for seed in 1..=10 {
        // 20 px apart: their glows join above the threshold. Each split centroid is
        // pulled up to about 1.4 px by the other's tail (3.8 px with the PSF-wide window).
        let leds = [(24.0, 25.0), (44.0, 26.0)];
        let [on, off] = render_saturated(70, &leds, 4.4, 100, seed);
        let on = on
            .chunks(70)
            .take(50)
            .flatten()
            .copied()
            .collect::<std::vec::Vec<_>>();
        let off = off
            .chunks(70)
            .take(50)
            .flatten()
            .copied()
            .collect::<std::vec::Vec<_>>();
        let found = find_spots(&on, &off, roi, &params, sigma, 255).unwrap();
        assert_eq!(found.spots.len(), 2, "seed {seed}: {found:?}");
        let mut us: std::vec::Vec<f32> = found.spots.iter().map(|s| s.u).collect();
        us.sort_by(f32::total_cmp);
        assert!(
            (us[0] - 24.0).abs() < 1.5 && (us[1] - 44.0).abs() < 1.5,
            "seed {seed}: {us:?}"
        );
    }
}
