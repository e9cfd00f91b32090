//! The simulator checked against its own ground truth (issue 3, "Checks against ground truth"):
//! the renderer draws where the true chain projects, flat-ground stereo has the disparity the
//! geometry predicts (and the paper's −100…500 px range), seeds are deterministic, the rover
//! closes a square, and the link's statistics match its configuration.

use hal::{DriveStatus, RoverDrive, Tether};
use nalgebra::{Point3, Vector3};
use sim_hw::render::{PixelRect, RenderOptions, render, render_region};
use sim_hw::scene::{LinkConfig, TerrainKind};
use sim_hw::{Glow, GreyImage, LinkEmulator, Scene, Side, World};

fn noise_free(mut s: Scene) -> Scene {
    s.sensor.noise = false;
    s
}

fn small_rocky(size: u32) -> Scene {
    let mut s = noise_free(Scene::default().with_image_size(size));
    s.terrain.half_extent_m = 10.0;
    s.terrain.cell_m = 0.04;
    s
}

/// The sample at column `u`, row `v` (panics outside the image, as the test wants).
fn pixel(img: &GreyImage, u: i64, v: i64) -> u16 {
    img.pixels[v as usize * img.width + u as usize]
}

/// Intensity-weighted centroid of `with − without` within `radius` px of `centre`.
fn blob_centroid(
    with: &GreyImage,
    without: &GreyImage,
    centre: (f64, f64),
    radius: i64,
) -> (f64, f64) {
    let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
    let (cu, cv) = (centre.0.round() as i64, centre.1.round() as i64);
    for v in (cv - radius)..=(cv + radius) {
        for u in (cu - radius)..=(cu + radius) {
            if u < 0 || v < 0 || u >= with.width as i64 || v >= with.height as i64 {
                continue;
            }
            let d = f64::from(pixel(with, u, v)) - f64::from(pixel(without, u, v));
            if d > 0.0 {
                sw += d;
                su += d * u as f64;
                sv += d * v as f64;
            }
        }
    }
    assert!(sw > 100.0, "no marker drawn near {centre:?}");
    (su / sw, sv / sw)
}

#[test]
fn marker_centroid_within_0_05_px_of_the_true_projection() {
    let mut world = World::new(&small_rocky(256)).unwrap();
    let (pan, tilt) = (0.3, 0.45);
    let head = world.head.clone();
    let mut worst: f64 = 0.0;
    for (side, du, dv) in [
        (Side::Left, 0.0, 0.0),
        (Side::Left, -70.3, 41.7),
        (Side::Right, 55.2, -60.9),
        (Side::Right, 3.3, 80.1),
    ] {
        // A point above the ground on the ray through a chosen pixel.
        let pose = head.site_from_camera(side, pan, tilt);
        let ray = (pose.rotation
            * head
                .camera
                .ray_at_unit_depth(head.camera.cx + du, head.camera.cy + dv))
        .normalize();
        let origin = Point3::from(pose.translation.vector);
        let t_ground = world
            .terrain
            .intersect(&origin, &ray, 0.0, 100.0)
            .unwrap()
            .t;
        let p = origin + ray * (0.8 * t_ground);
        let expected = head.project(side, pan, tilt, &p).unwrap();
        let distance = (p - origin).norm();
        // A glow of about 1.2 px (one sigma).
        world.markers = vec![Glow {
            position: p,
            radius_m: 1.2 * distance / head.camera.fx,
            brightness: 0.5,
        }];
        let options = RenderOptions {
            noise_key: None,
            parallel: true,
        };
        let with = render(&world, side, pan, tilt, &options);
        world.markers.clear();
        let without = render(&world, side, pan, tilt, &options);
        let (u, v) = blob_centroid(&with, &without, (expected.x, expected.y), 8);
        let err = ((u - expected.x).powi(2) + (v - expected.y).powi(2)).sqrt();
        worst = worst.max(err);
        assert!(
            err < 0.05,
            "{side:?}: centroid ({u:.3}, {v:.3}) vs projection ({:.3}, {:.3}): {err:.4} px",
            expected.x,
            expected.y
        );
    }
    eprintln!("worst marker centroid error {worst:.4} px");
}

/// Normalised cross-correlation of two equal-size patches.
fn ncc(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt().max(1e-12)
}

fn patch(img: &GreyImage, u0: i64, v0: i64, half: (i64, i64)) -> Vec<f64> {
    let mut out = Vec::new();
    for v in (v0 - half.1)..=(v0 + half.1) {
        for u in (u0 - half.0)..=(u0 + half.0) {
            out.push(f64::from(pixel(img, u, v)));
        }
    }
    out
}

/// Finds the left patch at (ul, vl) in the right image near (ur0, vr0): integer NCC search then a
/// parabola through the neighbours in u and in v. The patch is wide and short because on
/// grazing ground the disparity changes by about 0.3 px per row.
fn match_patch(
    world: &World,
    pan: f64,
    tilt: f64,
    ul: f64,
    vl: f64,
    ur0: f64,
    vr0: f64,
) -> (f64, f64) {
    const HALF: i64 = 15;
    const HALF_V: i64 = 3;
    const SEARCH: i64 = 6;
    let options = RenderOptions {
        noise_key: None,
        parallel: true,
    };
    let span = (2 * (HALF + SEARCH) + 3) as u32;
    let rect = |u: f64, v: f64| PixelRect {
        x: (u.round() as i64 - HALF - SEARCH - 1) as u32,
        y: (v.round() as i64 - HALF - SEARCH - 1) as u32,
        width: span,
        height: span,
    };
    let (lr, rr) = (rect(ul, vl), rect(ur0, vr0));
    let left = render_region(world, Side::Left, pan, tilt, &options, lr);
    let right = render_region(world, Side::Right, pan, tilt, &options, rr);
    let c = HALF + SEARCH + 1;
    let offset_l = (
        ul.round() as i64 - i64::from(lr.x),
        vl.round() as i64 - i64::from(lr.y),
    );
    let reference = patch(&left, offset_l.0, offset_l.1, (HALF, HALF_V));
    let mut scores = vec![vec![-2.0; (2 * SEARCH + 3) as usize]; (2 * SEARCH + 3) as usize];
    let mut best = (0, 0, -2.0);
    for dv in -(SEARCH + 1)..=(SEARCH + 1) {
        for du in -(SEARCH + 1)..=(SEARCH + 1) {
            let s = ncc(&reference, &patch(&right, c + du, c + dv, (HALF, HALF_V)));
            scores[(dv + SEARCH + 1) as usize][(du + SEARCH + 1) as usize] = s;
            if du.abs() <= SEARCH && dv.abs() <= SEARCH && s > best.2 {
                best = (du, dv, s);
            }
        }
    }
    assert!(best.2 > 0.8, "no confident match: NCC {}", best.2);
    let at = |du: i64, dv: i64| scores[(dv + SEARCH + 1) as usize][(du + SEARCH + 1) as usize];
    let parabola = |m: f64, z: f64, p: f64| 0.5 * (m - p) / (m - 2.0 * z + p);
    let su = parabola(at(best.0 - 1, best.1), best.2, at(best.0 + 1, best.1));
    let sv = parabola(at(best.0, best.1 - 1), best.2, at(best.0, best.1 + 1));
    // The patch centre in the right image, in full-frame pixels (plus the left's rounding).
    let ur = f64::from(rr.x) + (c + best.0) as f64 + su + (ul - ul.round());
    let vr = f64::from(rr.y) + (c + best.1) as f64 + sv + (vl - vl.round());
    (ur, vr)
}

#[test]
fn flat_ground_disparity_matches_geometry_and_the_papers_range() {
    let mut scene = noise_free(Scene::default());
    scene.terrain.kind = TerrainKind::Flat;
    scene.terrain.cell_m = 0.5;
    scene.terrain.half_extent_m = 40.0;
    scene.rover.present = false;
    scene.sun.cast_shadows = false;
    let world = World::new(&scene).unwrap();
    let head = &world.head;
    let mut measured = Vec::new();
    for range in [1.9, 3.0, 7.7, 12.0, 20.0] {
        // Aim the rig's bisector at the ground point `range` metres from the rig centre.
        let mut tilt = 0.3;
        let mut point = Point3::origin();
        for _ in 0..20 {
            let (l, r) = (
                head.site_from_left(0.0, tilt),
                head.site_from_right(0.0, tilt),
            );
            let centre = Point3::from(0.5 * (l.translation.vector + r.translation.vector));
            let axis = (l.rotation * Vector3::z() + r.rotation * Vector3::z()).normalize();
            let horizontal = Vector3::new(axis.x, axis.y, 0.0).normalize();
            let ground_distance = (range * range - centre.z * centre.z).sqrt();
            point = Point3::new(centre.x, centre.y, 0.0) + horizontal * ground_distance;
            let dir = (point - centre).normalize();
            tilt += dir.z.asin().abs() - (-axis.z).asin();
        }
        let pl = head.project(Side::Left, 0.0, tilt, &point).unwrap();
        let pr = head.project(Side::Right, 0.0, tilt, &point).unwrap();
        let predicted = pl.x - pr.x;
        // Start the search a few pixels off the prediction so a match is not a given.
        let (ur, vr) = match_patch(&world, 0.0, tilt, pl.x, pl.y, pr.x + 3.0, pr.y - 2.0);
        let disparity = pl.x - ur;
        assert!(
            (disparity - predicted).abs() < 0.5,
            "range {range} m: matched disparity {disparity:.2} px vs geometry {predicted:.2} px"
        );
        assert!(
            (vr - pr.y).abs() < 0.5,
            "range {range} m: matched v {vr:.2} vs {:.2}",
            pr.y
        );
        measured.push((range, disparity));
    }
    eprintln!("disparity by range: {measured:?}");
    let (near, far) = (measured[0].1, measured[measured.len() - 1].1);
    assert!(
        (near - 500.0).abs() < 25.0,
        "disparity at 1.9 m is {near:.1} px, the paper says about 500"
    );
    assert!(
        (far + 100.0).abs() < 10.0,
        "disparity at 20 m is {far:.1} px, the paper says about −100"
    );
}

#[test]
fn same_seed_same_bytes_other_seed_other_terrain() {
    let scene = small_rocky(96);
    let (pan, tilt) = (0.2, 0.5);
    let a = World::new(&scene).unwrap();
    let b = World::new(&scene).unwrap();
    let (la, ra) = sim_hw::render_pair(&a, pan, tilt, 3);
    let (lb, rb) = sim_hw::render_pair(&b, pan, tilt, 3);
    assert_eq!(la.pixels, lb.pixels);
    assert_eq!(ra.pixels, rb.pixels);
    let mut other = scene.clone();
    other.seed = 99;
    let c = World::new(&other).unwrap();
    let probe: Vec<(f64, f64)> = (0..400)
        .map(|k| (-9.0 + 0.045 * k as f64, 2.5 - 0.01 * k as f64))
        .collect();
    let mean_diff = probe
        .iter()
        .map(|&(x, y)| (a.true_height(x, y) - c.true_height(x, y)).abs())
        .sum::<f64>()
        / probe.len() as f64;
    assert!(
        mean_diff > 0.01,
        "another seed must give other terrain: mean |Δz| {mean_diff}"
    );
    let (lc, _) = sim_hw::render_pair(&c, pan, tilt, 3);
    assert_ne!(la.pixels, lc.pixels);
}

#[test]
fn rover_closes_a_square_through_the_hal_and_pays_out_its_path() {
    let mut scene = small_rocky(32);
    scene.rover.slip_fraction = 0.0;
    scene.rover.slip_random = 0.0;
    scene.rover.turn_slip_fraction = 0.0;
    scene.rover.heading_drift_deg = 0.0;
    let (mut hw, _clock, control) = sim_hw::hardware::SimHardware::build(&scene).unwrap();
    let start = control.with(|c| c.world.rover.as_ref().unwrap().pose());
    let payout0 = hw.tether.read().unwrap().payout_m;
    let wait = |hw: &mut sim_hw::hardware::SimHal| {
        for _ in 0..10_000 {
            if hw.drive.status().unwrap() == DriveStatus::Idle {
                return;
            }
            control.advance(1.0);
        }
        panic!("motion never finished");
    };
    for _ in 0..4 {
        hw.drive.start_drive(1.0).unwrap();
        wait(&mut hw);
        hw.drive.start_turn(std::f32::consts::FRAC_PI_2).unwrap();
        wait(&mut hw);
    }
    let end = control.with(|c| c.world.rover.as_ref().unwrap().pose());
    let err = ((end.x - start.x).powi(2) + (end.y - start.y).powi(2)).sqrt();
    assert!(err < 1e-3, "square closes within {err} m");
    let path = control.with(|c| c.world.rover.as_ref().unwrap().path_length_m());
    let payout = f64::from(hw.tether.read().unwrap().payout_m - payout0);
    assert!(
        (path - 4.0).abs() < 1e-6 && (payout - path).abs() < 1e-4,
        "path {path}, payout {payout}"
    );
}

#[test]
fn link_statistics_over_10000_packets_match_the_configuration() {
    let config = LinkConfig {
        downlink_bps: 100_000.0,
        latency_s: 2.0,
        loss: 0.05,
        bit_error_rate: 1e-5,
        duplication: 0.01,
        reorder: 0.0,
        queue_bytes: 10_000_000,
        ..LinkConfig::default()
    };
    let mut link = LinkEmulator::new(&config, 11);
    let ch = &mut link.downlink;
    let (n, len) = (10_000usize, 200usize);
    for k in 0..n {
        let mut packet = vec![0u8; len];
        packet[..8].copy_from_slice(&(k as u64).to_le_bytes());
        assert!(ch.send_packet(&packet, 0.0));
    }
    let mut copies = std::collections::HashMap::<u64, u32>::new();
    let (mut corrupted, mut last_arrival) = (0usize, 0.0f64);
    let mut t = 0.0;
    while t < 170.0 {
        t += 0.01;
        while let Some(p) = ch.recv_packet(t) {
            let id = u64::from_le_bytes(p[..8].try_into().unwrap());
            if p[8..].iter().any(|&b| b != 0) || id >= n as u64 {
                corrupted += 1;
            } else {
                *copies.entry(id).or_default() += 1;
            }
            last_arrival = t;
        }
    }
    let stats = ch.stats();
    let loss = stats.lost as f64 / n as f64;
    // Binomial standard deviations; allow four of them.
    let tol = |p: f64, m: f64| 4.0 * (p * (1.0 - p) / m).sqrt();
    assert!((loss - 0.05).abs() < tol(0.05, n as f64), "loss {loss}");
    let p_corrupt = 1.0 - (1.0f64 - 1e-5).powi((8 * len) as i32);
    let delivered = stats.delivered as f64;
    let corrupt_rate = stats.corrupted as f64 / delivered;
    assert!(
        (corrupt_rate - p_corrupt).abs() < tol(p_corrupt, delivered),
        "corruption {corrupt_rate} vs {p_corrupt}"
    );
    // Corruption we can see in the payload (the id may be hit too) is at most what was counted.
    assert!(corrupted as u64 <= stats.corrupted);
    let dup_rate = stats.duplicated as f64 / (n as f64 - stats.lost as f64);
    assert!(
        (dup_rate - 0.01).abs() < tol(0.01, n as f64),
        "duplication {dup_rate}"
    );
    // Throughput: all packets were queued at t = 0, so the last one arrives after the whole
    // transmission time plus the latency (plus one packet time for a trailing duplicate).
    let airtime = (n * len * 8) as f64 / 100_000.0;
    assert!(
        (last_arrival - (airtime + 2.0)).abs() < 0.03,
        "last arrival {last_arrival} vs {}",
        airtime + 2.0
    );
    let throughput = stats.delivered_bytes as f64 * 8.0 / (last_arrival - 2.0);
    let expected = 100_000.0 * (1.0 - 0.05) * (1.0 + 0.01);
    assert!(
        (throughput / expected - 1.0).abs() < 0.02,
        "throughput {throughput} vs {expected}"
    );
}

#[test]
fn delivery_time_follows_bandwidth_and_latency() {
    let config = LinkConfig {
        loss: 0.0,
        bit_error_rate: 0.0,
        duplication: 0.0,
        reorder: 0.0,
        latency_s: 1.3,
        ..LinkConfig::default()
    };
    let mut link = LinkEmulator::new(&config, 1);
    // Idle link: a 1000-byte packet at 8 kbit/s (uplink) takes 1 s on air, then the latency.
    assert!(link.uplink.send_packet(&[7u8; 1000], 10.0));
    assert!(link.uplink.recv_packet(10.0 + 1.0 + 1.3 - 1e-6).is_none());
    assert!(link.uplink.recv_packet(10.0 + 1.0 + 1.3 + 1e-6).is_some());
    // Back to back: the second waits for the first to leave the transmitter.
    assert!(link.uplink.send_packet(&[1u8; 500], 20.0));
    assert!(link.uplink.send_packet(&[2u8; 500], 20.0));
    assert_eq!(
        link.uplink
            .next_arrival_s()
            .map(|t| (t * 1e6).round() / 1e6),
        Some(20.0 + 0.5 + 1.3)
    );
    let _ = link.uplink.recv_packet(21.81);
    assert_eq!(
        link.uplink
            .next_arrival_s()
            .map(|t| (t * 1e6).round() / 1e6),
        Some(20.0 + 1.0 + 1.3)
    );
}

#[test]
fn lit_leds_appear_where_the_true_chain_projects_them() {
    use hal::{PanTilt, PanTiltUnit, RoverLeds, StereoCamera};
    let mut scene = small_rocky(256);
    scene.rover.start_x_m = 3.0;
    scene.rover.start_y_m = 0.3;
    scene.rover.dead_leds = vec![3];
    let (mut hw, _clock, control) = sim_hw::hardware::SimHardware::build(&scene).unwrap();
    // Point the head at the rover.
    let (x, y, z) = control.with(|c| {
        let p = c.world.rover.as_ref().unwrap().pose();
        (p.x, p.y, p.z)
    });
    let tilt = ((1.6 - z) / (x * x + y * y).sqrt()).atan() as f32;
    hw.pan_tilt
        .command(PanTilt {
            pan: y.atan2(x) as f32,
            tilt,
        })
        .unwrap();
    control.advance(20.0);
    assert!(hw.pan_tilt.is_settled().unwrap());
    let f = hw.camera.format();
    let capture = |hw: &mut sim_hw::hardware::SimHal| {
        let mut l = vec![0u16; f.pixels()];
        hw.camera
            .capture(hal::CameraSide::Left, f.full_frame(), &mut l)
            .unwrap();
        GreyImage {
            width: usize::from(f.width),
            height: usize::from(f.height),
            bits: f.bits,
            pixels: l,
        }
    };
    hw.leds.all_off().unwrap();
    let dark = capture(&mut hw);
    hw.leds.all_on().unwrap();
    let lit = capture(&mut hw);
    let (leds, (pan, tilt)) = control.with(|c| {
        (
            c.world.rover.as_ref().unwrap().leds_in_site(),
            c.pan_tilt.true_angles(c.now_s()),
        )
    });
    let head = control.with(|c| c.world.head.clone());
    for (i, p) in leds.iter().enumerate() {
        let px = head.project(Side::Left, pan, tilt, p).unwrap();
        let (cu, cv) = (px.x.round() as i64, px.y.round() as i64);
        let gain = f64::from(pixel(&lit, cu, cv)) - f64::from(pixel(&dark, cu, cv));

        if i == 3 {
            assert!(
                gain.abs() < 20.0,
                "dead LED 3 must stay dark, brightened by {gain}"
            );
        } else {
            assert!(
                gain > 60.0,
                "LED {i} at ({:.1}, {:.1}) brightened by only {gain}",
                px.x,
                px.y
            );
            let (u, v) = blob_centroid(&lit, &dark, (px.x, px.y), 3);
            let err = ((u - px.x).powi(2) + (v - px.y).powi(2)).sqrt();
            // Sensor noise differs between the two captures, so a looser bound than the marker's.
            assert!(
                err < 0.3,
                "LED {i}: centroid {err:.3} px from its projection"
            );
        }
    }
}
