//! Wrong-heading LED fixes on the demo's traverse leg, against sim-hw's truth. The default-scene
//! rover is placed at poses along the leg the demo drives (x 3.0 → 4.6 m, y −1.0 → −0.4 m) at
//! headings 25°, 0° and ±30°; the head is aimed at the predicted rover, sim-hw renders the LED-off
//! and LED-on regions once without noise, and each capture adds sim-hw's sensor noise model (shot
//! and read noise) with its own key before the lander's pipeline
//! ([`lander::localise::locate_rover`]) runs with the prior heading the path executor passes
//! (the commanded heading, a couple of degrees off the truth).
//!
//! Measured (the ignored sweep, 100 keys per pose, 2 000 captures): without merging the
//! fragments of one LED (the peer, an LED image size of zero) the saturated LEDs over the
//! rover's edge and the noise split into 6.7 spots per camera for 4 LEDs; 10.8 % of captures
//! gave no fix (26 % at the worst pose) and 0.45 % of the fixes were 35–72° off the true heading
//! (two LEDs well seen and one stray pairing of fragments, fitted by tilting the rover 10–21°).
//! With the merge at the LED's image size ([`lander::led_spots::LED_MERGE_SIGMAS`]) there are 4.1
//! spots per camera, every capture gives a fix, none is wrong, and every fix is within 0.2° of
//! the true heading and 2.5 mm of the true position (the peer's good fixes: 3.5°, 6.5 cm). A
//! wrong fix is still not repeated by the next capture, and the path executor retakes a fix off
//! the commanded heading before it stops (`lander::path`). Set `FIX_DEBUG=1` to print a wrong
//! fix's candidates.

mod sim_head;

use hal::{CameraSide, PanTiltUnit, RoverLeds, StereoCamera};
use lander::head_model::HeadModel;
use lander::localise::{
    LedImages, LocaliseConfig, RoiPair, capture_spots, led_candidates, locate_rover, plan_rois,
};
use lander::rover_fix::RoverFix;
use nalgebra::Point3;
use sim_hw::Scene;
use sim_hw::hardware::{SimControl, SimHal, SimHardware};
use sim_hw::noise::{mix64, normal_from_key};

/// A fix this far off the true heading counts as wrong, degrees.
const BAD_HEADING_DEG: f32 = 10.0;
/// The prior heading the executor passes is the commanded heading; the rover ends a motion
/// about this far from it, degrees.
const PRIOR_OFFSET_DEG: f32 = 2.0;

/// Fixes of one pose: how many captures, how many gave a fix, how many of those were wrong.
#[derive(Debug, Default, Clone)]
struct Tally {
    captures: u32,
    fixes: u32,
    wrong: u32,
    /// Wrong fixes right after a wrong fix (a retake would not have caught them).
    wrong_twice: u32,
    worst_deg: f32,
    /// Spots found, both cameras, over all captures.
    spots: u32,
    /// Largest distance of a fix from the true position in the xy-plane, metres.
    worst_position_m: f32,
    /// Each fix's error over its own reported σ: |Δx|/σ and |Δy|/σ (σ_position_m is each
    /// axis's σ) and |Δheading|/σ_heading.
    normalised: Vec<[f32; 3]>,
}

impl Tally {
    fn add(&mut self, other: &Tally) {
        self.captures += other.captures;
        self.fixes += other.fixes;
        self.wrong += other.wrong;
        self.wrong_twice += other.wrong_twice;
        self.worst_deg = self.worst_deg.max(other.worst_deg);
        self.spots += other.spots;
        self.worst_position_m = self.worst_position_m.max(other.worst_position_m);
        self.normalised.extend_from_slice(&other.normalised);
    }

    /// Mean spots per camera and capture (four LEDs on the rover).
    fn spots_per_camera(&self) -> f32 {
        self.spots as f32 / (2 * self.captures.max(1)) as f32
    }
}

fn head_of(control: &SimControl) -> HeadModel {
    control.with(|core| sim_head::lander_head(&core.world.head))
}

/// Places the rover at (x, y, heading), aims the head at it and takes `captures` LED fixes,
/// each with fresh sensor noise; returns the tally against sim-hw's true pose. `merge` false
/// is the peer without fragment merging (an LED image size of zero: every dip splits a spot).
fn fixes_at(x: f64, y: f64, heading_deg: f64, captures: u32, merge: bool) -> Tally {
    // sim-hw renders the noise-free images once; each capture adds its own sensor noise.
    let mut scene = Scene::default();
    scene.sensor.noise = false;
    let sensor = Sensor::of(&Scene::default());
    let (mut hal, _clock, control) = SimHardware::build(&scene).unwrap();
    let truth = control.with(|core| {
        let world = &mut core.world;
        let rover = world.rover.as_mut().unwrap();
        rover.place(x, y, heading_deg.to_radians(), &world.terrain);
        rover.pose()
    });
    let head = head_of(&control);
    let lander_config = lander::LanderConfig::new(lander::config::default_layout().unwrap());
    let mut config = lander_config.localise.clone();
    if !merge {
        config.spots.led_radius_m = 0.0;
        config.spots.psf_sigma_px = 0.0;
    }
    let config = &config;
    // Where the path executor would aim: the predicted pose (truth within a few centimetres)
    // at the LED height above the configured ground.
    let target = Point3::new(
        truth.x as f32 + 0.02,
        truth.y as f32 - 0.02,
        lander_config.rover_ground_z_m + 0.126,
    );
    aim(&mut hal, &control, &head, &target);
    let prior = (heading_deg as f32 + PRIOR_OFFSET_DEG).to_radians();
    let mut tally = Tally::default();
    let clean = capture_clean(&mut hal, &head, config, &target);
    let mut noisy = clean.clone();
    let mut last_wrong = false;
    for key in 0..captures {
        tally.captures += 1;
        let salt =
            (x.to_bits() ^ y.to_bits().rotate_left(17) ^ heading_deg.to_bits().rotate_left(33))
                .wrapping_add(u64::from(key) << 8);
        sensor.add_noise(&clean, &mut noisy, salt);
        if let Ok((l, r)) = capture_spots(&head, &noisy.rois, &noisy.led_images(), config) {
            tally.spots += (l.spots.len() + r.spots.len()) as u32;
        }
        let Some(fix) = noisy.fix(&head, config, prior) else {
            // A lost fix: the executor retakes, so the next capture follows this one.
            continue;
        };
        tally.fixes += 1;
        let dh = lander::path::wrap_angle(fix.heading - truth.heading as f32)
            .abs()
            .to_degrees();
        tally.worst_deg = tally.worst_deg.max(dh);
        let dxy = ((f64::from(fix.position.x) - truth.x).hypot(f64::from(fix.position.y) - truth.y))
            as f32;
        tally.worst_position_m = tally.worst_position_m.max(dxy);
        let sp = fix.sigma_position_m.max(f32::MIN_POSITIVE);
        tally.normalised.push([
            (f64::from(fix.position.x) - truth.x).abs() as f32 / sp,
            (f64::from(fix.position.y) - truth.y).abs() as f32 / sp,
            lander::path::wrap_angle(fix.heading - truth.heading as f32).abs()
                / fix.sigma_heading_rad.max(f32::MIN_POSITIVE),
        ]);
        let wrong = dh > BAD_HEADING_DEG;
        if wrong {
            tally.wrong += 1;
            let tilt = (fix.pitch.cos() * fix.roll.cos()).acos().to_degrees();
            println!(
                "wrong fix at ({x:.2}, {y:.2}, {heading_deg}°) key {key}: heading {:.2}° (truth \
                 {:.2}°), position ({:.3}, {:.3}) vs ({:.3}, {:.3}), leds {:#06b}, residual \
                 {:.4} m, tilt {tilt:.1}°",
                fix.heading.to_degrees(),
                truth.heading.to_degrees(),
                fix.position.x,
                fix.position.y,
                truth.x,
                truth.y,
                fix.leds_used,
                fix.residual_rms_m
            );
            if std::env::var_os("FIX_DEBUG").is_some() {
                noisy.print_candidates(&head, config);
            }
            if last_wrong {
                tally.wrong_twice += 1;
            }
        }
        last_wrong = wrong;
    }
    tally
}

fn aim(hal: &mut SimHal, control: &SimControl, head: &HeadModel, target: &Point3<f32>) {
    let angles = head.aim_at(target, &hal.pan_tilt.limits());
    hal.pan_tilt.command(angles).unwrap();
    for _ in 0..2000 {
        if hal.pan_tilt.is_settled().unwrap() {
            return;
        }
        control.advance(0.05);
    }
    panic!("pan-tilt did not settle");
}

/// sim-hw's sensor noise (shot and read noise on the exposure), applied to a noise-free render.
struct Sensor {
    full_well_e: f64,
    read_noise_e: f64,
    full_scale: f64,
}

impl Sensor {
    fn of(scene: &Scene) -> Self {
        Self {
            full_well_e: scene.sensor.full_well_e,
            read_noise_e: scene.sensor.read_noise_e,
            full_scale: ((1u32 << scene.camera.bits) - 1) as f64,
        }
    }

    /// `noisy` = `clean` with independent noise keyed by `salt` in each pixel of each image.
    fn add_noise(&self, clean: &Capture, noisy: &mut Capture, salt: u64) {
        for (image, (from, to)) in clean.images().iter().zip(noisy.images_mut()).enumerate() {
            for (pixel, (c, n)) in from.iter().zip(to.iter_mut()).enumerate() {
                // sim-hw adds the noise before it clips: a pixel the clean render saturated was
                // at or above full scale, and stays there.
                if f64::from(*c) >= self.full_scale {
                    *n = *c;
                    continue;
                }
                let key = mix64(salt ^ ((image as u64) << 56) ^ pixel as u64);
                let signal = f64::from(*c) / self.full_scale;
                let electrons = signal.clamp(0.0, 1.5) * self.full_well_e;
                let sigma = (electrons + self.read_noise_e.powi(2)).sqrt();
                let out = (electrons + sigma * normal_from_key(key)) / self.full_well_e;
                *n = (out * self.full_scale).round().clamp(0.0, self.full_scale) as u16;
            }
        }
    }
}

/// The four regions of one localisation, as the activity's capture step takes them.
#[derive(Clone)]
struct Capture {
    angles: hal::PanTilt,
    rois: RoiPair,
    left_off: Vec<u16>,
    left_on: Vec<u16>,
    right_off: Vec<u16>,
    right_on: Vec<u16>,
    full_scale: u16,
}

impl Capture {
    fn images(&self) -> [&[u16]; 4] {
        [
            &self.left_off,
            &self.left_on,
            &self.right_off,
            &self.right_on,
        ]
    }

    fn images_mut(&mut self) -> [&mut [u16]; 4] {
        [
            &mut self.left_off,
            &mut self.left_on,
            &mut self.right_off,
            &mut self.right_on,
        ]
    }

    fn led_images(&self) -> LedImages<'_> {
        LedImages {
            left_on: &self.left_on,
            left_off: &self.left_off,
            right_on: &self.right_on,
            right_off: &self.right_off,
            full_scale: self.full_scale,
        }
    }

    /// The lander's pipeline on these images.
    fn fix(&self, head: &HeadModel, config: &LocaliseConfig, prior: f32) -> Option<RoverFix> {
        let images = self.led_images();
        locate_rover(head, self.angles, &self.rois, &images, config, Some(prior)).ok()
    }

    /// Prints the fit's input, for a wrong fix.
    fn print_candidates(&self, head: &HeadModel, config: &LocaliseConfig) {
        let images = self.led_images();
        let candidates = led_candidates(head, self.angles, &self.rois, &images, config);
        for c in candidates.iter().flatten() {
            println!(
                "  candidate L{} R{} ({:.3}, {:.3}, {:.3}) m, σ depth {:.4} m",
                c.left_spot, c.right_spot, c.site.x, c.site.y, c.site.z, c.sigma_m
            );
        }
    }
}

/// Captures the LED-off and LED-on regions at the settled head.
fn capture_clean(
    hal: &mut SimHal,
    head: &HeadModel,
    config: &LocaliseConfig,
    target: &Point3<f32>,
) -> Capture {
    let angles = hal.pan_tilt.read_angles().unwrap();
    let rois = plan_rois(
        head,
        angles,
        target,
        config.search_radius_m,
        hal.camera.format(),
        620 * 620,
    )
    .unwrap();
    let (lp, rp) = (rois.left.pixels(), rois.right.pixels());
    let mut c = Capture {
        angles,
        rois,
        left_off: vec![0; lp],
        left_on: vec![0; lp],
        right_off: vec![0; rp],
        right_on: vec![0; rp],
        full_scale: hal.camera.format().full_scale(),
    };
    hal.leds.all_off().unwrap();
    hal.camera
        .capture(CameraSide::Left, rois.left, &mut c.left_off)
        .unwrap();
    hal.camera
        .capture(CameraSide::Right, rois.right, &mut c.right_off)
        .unwrap();
    hal.leds.all_on().unwrap();
    hal.camera
        .capture(CameraSide::Left, rois.left, &mut c.left_on)
        .unwrap();
    hal.camera
        .capture(CameraSide::Right, rois.right, &mut c.right_on)
        .unwrap();
    hal.leds.all_off().unwrap();
    c
}

/// Median and largest of the values.
fn median_max(values: impl Iterator<Item = f32>) -> (f32, f32) {
    let mut v: Vec<f32> = values.collect();
    v.sort_by(f32::total_cmp);
    let max = v.last().copied().unwrap_or(f32::NAN);
    (v.get(v.len() / 2).copied().unwrap_or(f32::NAN), max)
}

/// Poses along the demo's first traverse leg, (x, y) in S, metres.
const LEG: [(f64, f64); 5] = [
    (3.0, -1.0),
    (3.4, -0.85),
    (3.8, -0.7),
    (4.2, -0.55),
    (4.6, -0.4),
];

#[test]
fn led_fixes_on_the_demo_leg_are_95_percent_found_and_within_a_degree_and_a_centimetre() {
    // The pose where the ignored sweep saw wrong fixes first, and three more along the leg.
    let mut total = Tally::default();
    for (x, y, heading) in [
        (3.0, -1.0, 25.0),
        (4.2, -0.55, 25.0),
        (3.8, -0.7, 0.0),
        (4.6, -0.4, -30.0),
    ] {
        let t = fixes_at(x, y, heading, 30, true);
        println!(
            "({x:.2}, {y:.2}) heading {heading}°: {} captures, {} fixes, {} wrong, worst {:.2}°, {:.2} mm; |e|/σ position median {:.2} max {:.2}, heading median {:.2} max {:.2}",
            t.captures,
            t.fixes,
            t.wrong,
            t.worst_deg,
            1000.0 * t.worst_position_m,
            median_max(t.normalised.iter().flat_map(|n| [n[0], n[1]])).0,
            median_max(t.normalised.iter().flat_map(|n| [n[0], n[1]])).1,
            median_max(t.normalised.iter().map(|n| n[2])).0,
            median_max(t.normalised.iter().map(|n| n[2])).1,
        );
        total.add(&t);
    }
    let (pos_median, pos_max) = median_max(total.normalised.iter().flat_map(|n| [n[0], n[1]]));
    let (head_median, head_max) = median_max(total.normalised.iter().map(|n| n[2]));
    println!(
        "all {} fixes: |e|/σ position median {pos_median:.2} max {pos_max:.2}, heading median {head_median:.2} max {head_max:.2}",
        total.fixes
    );
    // The sweep measured 100 % fixes, none wrong, every fix within 0.2° and 2.5 mm (the peer
    // without merging: 89 %, 0.45 % wrong, 3.5° on the good ones); here 1.3 mm at worst.
    assert!(total.fixes * 100 >= total.captures * 95, "{total:?}");
    assert_eq!(total.wrong, 0, "{total:?}");
    assert!(total.worst_deg < 1.0, "{total:?}");
    assert!(total.worst_position_m < 0.01, "{total:?}");
}

#[test]
#[ignore = "sweep (about 6 minutes): cargo test --release -p lander --test sim_fix_heading -- --ignored --nocapture"]
fn sweep_of_the_demo_leg_with_100_noise_keys_per_pose() {
    // Each pose with fragment merging and, as the peer on the same images, without.
    let mut totals = [Tally::default(), Tally::default()];
    for heading in [25.0, 0.0, 30.0, -30.0] {
        for (x, y) in LEG {
            for (merge, total) in [true, false].into_iter().zip(totals.iter_mut()) {
                let t = fixes_at(x, y, heading, 100, merge);
                println!(
                    "({x:.2}, {y:.2}) heading {heading:>5.1}° merge {merge:>5}: {} captures, {} \
                     fixes, {} wrong (> {BAD_HEADING_DEG}°), {} right after a wrong one, worst \
                     {:.2}°, {:.1} cm, {:.1} spots per camera",
                    t.captures,
                    t.fixes,
                    t.wrong,
                    t.wrong_twice,
                    t.worst_deg,
                    100.0 * t.worst_position_m,
                    t.spots_per_camera()
                );
                total.add(&t);
            }
        }
    }
    for (merge, total) in [true, false].into_iter().zip(totals.iter()) {
        println!(
            "total merge {merge}: {total:?}, {:.1} spots per camera",
            total.spots_per_camera()
        );
    }
    // Measured: merged 2 000 of 2 000 fixes, none wrong; unmerged 1 758, 15 wrong.
    let (merged, peer) = (&totals[0], &totals[1]);
    assert!(
        merged.fixes >= merged.captures * 99 / 100
            && merged.wrong == 0
            && merged.fixes >= peer.fixes,
        "merged {merged:?}, peer {peer:?}"
    );
}

/// The reported σ of a fix against its true error (issue 21 item 3): over 15 poses at 3–7 m and
/// three headings, each with 4 noise keys, |Δx|/σ, |Δy|/σ and |Δheading|/σ of the fixes must
/// have a median between 0.5 and 0.9 (0.674 for an honest Gaussian σ) and none beyond 4.
///
/// FAILS today, hence ignored (it is the measurement of a known defect, not a passing check):
/// measured over the 60 fixes, position median 0.69 (honest) but max 5.41 (7 m, heading 100°:
/// 2.6 mm off with σ 0.5 mm), heading median 2.12, max 4.57: the heading σ is about 3× too
/// small. The error of a pose is mostly the same for every noise key (systematic: spot-centroid
/// bias from the rendered LED disc and the rover body, not pixel noise), while the σ is the
/// noise's (`led_spots::MIN_CENTROID_SIGMA_PX` 0.02 px floor); a larger floor would make the
/// position σ pessimistic, so the fix needs a model of that bias per LED, not a constant.
/// About 90 s (sim-hw renders each pose).
#[test]
#[ignore = "known defect (heading σ ~3x small), about 90 s: cargo test --release -p lander --test sim_fix_heading led_fix_sigma -- --ignored --nocapture"]
fn led_fix_sigma_is_honest_at_3_to_7_m() {
    let mut total = Tally::default();
    for (i, range) in [3.0, 4.0, 5.0, 6.0, 7.0].into_iter().enumerate() {
        for (j, heading) in [10.0, 100.0, -170.0].into_iter().enumerate() {
            let bearing = -0.6 + 0.25 * (3 * i + j) as f64 / 3.0;
            let t = fixes_at(
                range * bearing.cos(),
                range * bearing.sin(),
                heading,
                4,
                true,
            );
            let (pm, px) = median_max(t.normalised.iter().flat_map(|n| [n[0], n[1]]));
            let (hm, hx) = median_max(t.normalised.iter().map(|n| n[2]));
            println!(
                "{range} m bearing {bearing:.2} heading {heading}°: {} fixes, worst {:.2} mm {:.3}°; |e|/σ position median {pm:.2} max {px:.2}, heading median {hm:.2} max {hx:.2}",
                t.fixes,
                1000.0 * t.worst_position_m,
                t.worst_deg
            );
            total.add(&t);
        }
    }
    let (pos_median, pos_max) = median_max(total.normalised.iter().flat_map(|n| [n[0], n[1]]));
    let (head_median, head_max) = median_max(total.normalised.iter().map(|n| n[2]));
    println!(
        "all {} fixes: |e|/σ position median {pos_median:.2} max {pos_max:.2}, heading median {head_median:.2} max {head_max:.2}",
        total.fixes
    );
    assert_eq!(total.fixes, total.captures, "{total:?}");
    for (what, median, max) in [
        ("position", pos_median, pos_max),
        ("heading", head_median, head_max),
    ] {
        assert!(
            (0.5..=0.9).contains(&median) && max <= 4.0,
            "{what}: |e|/σ median {median:.2} (honest 0.674), max {max:.2}"
        );
    }
}
