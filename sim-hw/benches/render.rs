//! Render benchmark (BENCHMARKS.md, "Simulator rendering (issue 3)").
//!
//! `cargo bench -p sim-hw --bench render` measures, in one run:
//! 1. a full 1024 × 1024 default-scene image (far and middle ring), rayon over rows versus the
//!    same renderer on one thread;
//! 2. ray–terrain intersection alone for one 1024 × 64 band of the far ring's rays: the
//!    max-mipmap traversal with the exact in-cell root versus a naive 1 cm fixed-step march with
//!    bisection (the peer), with their largest disagreement in range.

use std::time::Instant;

use nalgebra::{Point3, Vector3};
use sim_hw::render::{RenderOptions, render};
use sim_hw::{Heightfield, Scene, Side, World};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// CPU seconds used by this process so far (user + system, from /proc; 0 where unavailable).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which is in parentheses): utime is the 12th, stime the 13th.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) / 100.0
}

fn time<R>(f: impl FnOnce() -> R) -> (f64, R) {
    let t = Instant::now();
    let r = f();
    (t.elapsed().as_secs_f64(), r)
}

/// The peer: march in fixed 1 cm steps, then bisect the bracketing step.
fn naive_march(hf: &Heightfield, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
    const STEP: f64 = 0.01;
    let mut t = 0.0;
    while t < t_max {
        let p = o + d * (t + STEP);
        if !hf.contains(p.x, p.y) {
            return None;
        }
        if p.z <= hf.height(p.x, p.y) {
            let (mut lo, mut hi) = (t, t + STEP);
            for _ in 0..30 {
                let m = 0.5 * (lo + hi);
                let q = o + d * m;
                if q.z <= hf.height(q.x, q.y) {
                    hi = m
                } else {
                    lo = m
                }
            }
            return Some(hi);
        }
        t += STEP;
    }
    None
}

fn main() {
    let scene = Scene::default();
    let (build_s, world) = time(|| World::new(&scene).expect("default scene builds"));
    println!(
        "world build (terrain {} m, {} m cells): {build_s:.3} s",
        2.0 * scene.terrain.half_extent_m,
        scene.terrain.cell_m
    );
    let threads = rayon::current_num_threads();
    for (ring, tilt_deg) in [("far ring", 16.1f64), ("middle ring", 33.3)] {
        let tilt = tilt_deg.to_radians();
        let par = RenderOptions {
            noise_key: Some(1),
            parallel: true,
        };
        let ser = RenderOptions {
            noise_key: Some(1),
            parallel: false,
        };
        let mut tp = Vec::new();
        let mut ts = Vec::new();
        let mut images = Vec::new();
        let cpu0 = cpu_seconds();
        for _ in 0..5 {
            let (t, img) = time(|| render(&world, Side::Left, 0.0, tilt, &par));
            tp.push(t);
            images.push(img);
        }
        let cpu_par = (cpu_seconds() - cpu0) / 5.0;
        let cpu1 = cpu_seconds();
        for _ in 0..3 {
            let (t, img) = time(|| render(&world, Side::Left, 0.0, tilt, &ser));
            ts.push(t);
            assert_eq!(img, images[0], "serial and parallel renders must agree");
        }
        let cpu_ser = (cpu_seconds() - cpu1) / 3.0;
        let (p, s) = (median(tp), median(ts));
        println!(
            "1024x1024 {ring} (tilt {tilt_deg} deg): wall median rayon {threads} threads {p:.3} s, \
             one thread {s:.3} s, speed-up {:.2}x; CPU per image {cpu_par:.2} s (rayon), \
             {cpu_ser:.2} s (one thread)",
            s / p
        );
    }

    // Intersection only, same rays for both methods.
    let head = &world.head;
    let pose = head.site_from_left(0.0, 16.1f64.to_radians());
    let origin = Point3::from(pose.translation.vector);
    let rays: Vec<Vector3<f64>> = (0..64)
        .flat_map(|v| (0..1024).map(move |u| (u, v * 16)))
        .map(|(u, v)| {
            (pose.rotation * head.camera.ray_at_unit_depth(f64::from(u), f64::from(v))).normalize()
        })
        .collect();
    let hf = &world.terrain;
    let (t_mip, hits_mip) = time(|| {
        rays.iter()
            .map(|d| hf.intersect(&origin, d, 0.0, 100.0).map(|h| h.t))
            .collect::<Vec<_>>()
    });
    let (t_naive, hits_naive) = time(|| {
        rays.iter()
            .map(|d| naive_march(hf, &origin, d, 100.0))
            .collect::<Vec<_>>()
    });
    let mut diffs = Vec::new();
    let mut disagree = 0;
    for (a, b) in hits_mip.iter().zip(&hits_naive) {
        match (a, b) {
            (Some(a), Some(b)) => diffs.push((a - b).abs()),
            (None, None) => {}
            _ => disagree += 1,
        }
    }
    let over_1cm = diffs.iter().filter(|&&d| d > 0.01).count();
    println!(
        "intersection, {} far-ring rays: max-mipmap {:.3} s, 1 cm march {:.3} s, ratio {:.1}x; \
         median range difference {:.3} mm, {} rays differ by > 1 cm (the march steps over thin \
         rock edges), hit/miss disagreements {}",
        rays.len(),
        t_mip,
        t_naive,
        t_naive / t_mip,
        median(diffs) * 1e3,
        over_1cm,
        disagree
    );
}
