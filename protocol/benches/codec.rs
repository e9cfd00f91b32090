//! Lossless image codec against PNG and raw: compression ratio, encode and decode speed.
//!
//! `cargo bench -p protocol --bench codec` (add `-- --quick` for fewer repeats). Images: the real
//! Kaguya lunar image (8-bit PGM), the two MSL Navcam frames (grey JPEG, decoded with `image`,
//! so their JPEG artefacts are part of the content), and a synthetic planetary terrain rendered
//! here (fractal heights, craters, Lambertian shading under a low sun, cast shadows, camera
//! noise) at 8 and 12 bits, since `sim-hw`'s renderer is not committed yet.
//!
//! PNG is the `png` crate at `Compression::Best` (zlib level 9) with each fixed filter and with
//! adaptive filtering; the PNG peer in the summary is the filter with the best ratio on that
//! image. Raw is the samples packed at their bit depth. A CCSDS 121.0-style Rice coder is sized
//! (not timed) as the alternative design the codec was chosen against. Speeds are MB/s of the
//! image in memory (1 byte a sample up to 8 bits, 2 above), medians over repeated runs in this
//! process, timed in thread CPU time (`/proc/thread-self/schedstat`) because the machine is
//! shared.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use protocol::codec;

/// Repeats of each timed operation (median reported).
const CODEC_RUNS: usize = 11;
const PNG_RUNS: usize = 5;
const QUICK_RUNS: usize = 3;

/// A grey test image.
struct TestImage {
    name: String,
    width: usize,
    height: usize,
    bits: u8,
    pixels: Vec<u16>,
}

impl TestImage {
    fn memory_bytes(&self) -> f64 {
        (self.pixels.len() * if self.bits > 8 { 2 } else { 1 }) as f64
    }
    fn raw_bytes(&self) -> f64 {
        (self.pixels.len() * usize::from(self.bits)) as f64 / 8.0
    }
}

/// Size and timings of one coder on one image.
struct Measurement {
    coder: String,
    bytes: usize,
    encode_s: f64,
    decode_s: f64,
}

fn median(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

/// CPU time of this thread in seconds, from the scheduler's nanosecond counter: the machine is
/// shared with other builds, and wall time would count their time slices too.
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = stat.split_whitespace().next()?.parse().ok()?;
    Some(ns as f64 * 1e-9)
}

/// Shortest timed sample: the scheduler's CPU clock advances in ticks of a few milliseconds.
const MIN_SAMPLE_S: f64 = 0.25;

/// Median seconds per call of `f` over `runs` samples, each sample repeating `f` enough times
/// to last [`MIN_SAMPLE_S`]: thread CPU time where the OS reports it, else wall time.
fn time_runs(runs: usize, mut f: impl FnMut()) -> f64 {
    let probe = Instant::now();
    f();
    let once = probe.elapsed().as_secs_f64().max(1e-6);
    let reps = (MIN_SAMPLE_S / once).ceil().max(1.0) as usize;
    median(
        (0..runs)
            .map(|_| {
                let (cpu, wall) = (thread_cpu_seconds(), Instant::now());
                for _ in 0..reps {
                    f();
                }
                let seconds = match (cpu, thread_cpu_seconds()) {
                    (Some(start), Some(end)) => end - start,
                    _ => wall.elapsed().as_secs_f64(),
                };
                seconds / reps as f64
            })
            .collect(),
    )
}

fn measure_codec(img: &TestImage, runs: usize) -> Measurement {
    let mut stream = vec![0u8; codec::max_encoded_len(img.width, img.height, img.bits)];
    let narrow: Vec<u8> = img.pixels.iter().map(|&v| v as u8).collect();
    let mut len = 0;
    // 8-bit images go in as u8 rows, as from an 8-bit camera buffer.
    let encode_s = time_runs(runs, || {
        len = if img.bits <= 8 {
            codec::encode(
                black_box(&narrow),
                img.width,
                img.height,
                img.bits,
                &mut stream,
            )
        } else {
            codec::encode(
                black_box(&img.pixels),
                img.width,
                img.height,
                img.bits,
                &mut stream,
            )
        }
        .expect("encode");
    });
    let mut back = vec![0u16; img.pixels.len()];
    let mut back8 = vec![0u8; img.pixels.len()];
    let decode_s = time_runs(runs, || {
        if img.bits <= 8 {
            codec::decode(black_box(&stream[..len]), &mut back8).expect("decode");
        } else {
            codec::decode(black_box(&stream[..len]), &mut back).expect("decode");
        }
    });
    let exact = if img.bits <= 8 {
        back8 == narrow
    } else {
        back == img.pixels
    };
    assert!(exact, "codec did not round-trip {}", img.name);
    Measurement {
        coder: "LOCO-I (this codec)".into(),
        bytes: len,
        encode_s,
        decode_s,
    }
}

fn png_encode(img: &TestImage, filter: Option<png::FilterType>, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, img.width as u32, img.height as u32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(if img.bits > 8 {
        png::BitDepth::Sixteen
    } else {
        png::BitDepth::Eight
    });
    encoder.set_compression(png::Compression::Best);
    match filter {
        Some(f) => {
            encoder.set_filter(f);
            encoder.set_adaptive_filter(png::AdaptiveFilterType::NonAdaptive);
        }
        None => encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive),
    }
    let mut writer = encoder.write_header().expect("png header");
    writer.write_image_data(data).expect("png data");
    writer.finish().expect("png finish");
    out
}

fn png_decode(bytes: &[u8], out: &mut [u8]) {
    let decoder = png::Decoder::new(bytes);
    let mut reader = decoder.read_info().expect("png info");
    reader.next_frame(out).expect("png frame");
}

fn measure_png(img: &TestImage, filter: Option<png::FilterType>, runs: usize) -> Measurement {
    // PNG holds samples above 8 bits as 16-bit big-endian.
    let data: Vec<u8> = if img.bits > 8 {
        img.pixels.iter().flat_map(|v| v.to_be_bytes()).collect()
    } else {
        img.pixels.iter().map(|&v| v as u8).collect()
    };
    let mut encoded = Vec::new();
    let encode_s = time_runs(runs, || encoded = png_encode(img, filter, black_box(&data)));
    let mut back = vec![0u8; data.len()];
    let decode_s = time_runs(runs, || png_decode(black_box(&encoded), &mut back));
    assert!(back == data, "png did not round-trip {}", img.name);
    let coder = match filter {
        None => "PNG Best, adaptive filter".to_string(),
        Some(f) => format!("PNG Best, filter {f:?}"),
    };
    Measurement {
        coder,
        bytes: encoded.len(),
        encode_s,
        decode_s,
    }
}

fn load_grey(name: &str, path: &Path) -> Option<TestImage> {
    let img = image::open(path)
        .map_err(|e| eprintln!("skipping {}: {e}", path.display()))
        .ok()?;
    let grey = img.to_luma8();
    Some(TestImage {
        name: name.into(),
        width: grey.width() as usize,
        height: grey.height() as usize,
        bits: 8,
        pixels: grey.as_raw().iter().map(|&v| u16::from(v)).collect(),
    })
}

// ---- CCSDS 121.0-like reference (size only) ------------------------------------------------

/// Samples per CCSDS 121.0 coding block (J).
const CCSDS_BLOCK: usize = 16;

/// Exact length in bytes of a CCSDS 121.0-style Rice coding of the image, as the alternative
/// the codec was chosen against: unit-delay predictor (left neighbour; the sample above for the
/// first column), the standard's prediction-error mapping, blocks of 16 samples each coded with
/// the best of the split-sample options k = 0..bits−2, the second extension and no
/// compression, plus the option identifier. Zero-block runs and reference samples are left out,
/// which can only flatter it. Size only: no bitstream is written, so it is not timed.
fn ccsds121_len(img: &TestImage) -> usize {
    let n = u32::from(img.bits);
    let id_bits: u64 = if n <= 8 { 3 } else { 4 };
    let max = (1i64 << n) - 1;
    let mut mapped = Vec::with_capacity(img.pixels.len());
    for y in 0..img.height {
        for x in 0..img.width {
            let i = y * img.width + x;
            let v = i64::from(img.pixels[i]);
            let pred = match (x, y) {
                (0, 0) => 0,
                (0, _) => i64::from(img.pixels[i - img.width]),
                _ => i64::from(img.pixels[i - 1]),
            };
            let delta = v - pred;
            let theta = pred.min(max - pred);
            let m = if (0..=theta).contains(&delta) {
                2 * delta
            } else if (-theta..0).contains(&delta) {
                2 * delta.abs() - 1
            } else {
                theta + delta.abs()
            };
            mapped.push(m as u64);
        }
    }
    let mut bits: u64 = 0;
    for block in mapped.chunks(CCSDS_BLOCK) {
        let mut best = u64::from(n) * block.len() as u64;
        for k in 0..n.saturating_sub(1) {
            let len: u64 = block.iter().map(|&m| (m >> k) + 1 + u64::from(k)).sum();
            best = best.min(len);
        }
        let second: u64 = block
            .chunks(2)
            .map(|p| {
                let (a, b) = (p[0], p.get(1).copied().unwrap_or(0));
                (a + b) * (a + b + 1) / 2 + b + 1
            })
            .sum();
        bits += id_bits + best.min(second);
    }
    bits.div_ceil(8) as usize
}

// ---- Synthetic planetary terrain ----------------------------------------------------------

#[path = "../tests/split_mix/mod.rs"]
mod split_mix;
use split_mix::SplitMix;

fn lattice(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut h = SplitMix(
        seed ^ (ix as u64).wrapping_mul(0x9e37_79b1) ^ (iy as u64).wrapping_mul(0x85eb_ca77) << 1,
    );
    h.unit() * 2.0 - 1.0
}

/// Smoothly interpolated value noise in −1..1.
fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let top = lattice(ix, iy, seed) * (1.0 - sx) + lattice(ix + 1, iy, seed) * sx;
    let bottom = lattice(ix, iy + 1, seed) * (1.0 - sx) + lattice(ix + 1, iy + 1, seed) * sx;
    top * (1.0 - sy) + bottom * sy
}

/// A 1024 × 1024 shaded planetary surface in `bits` bits, looking down at about 0.5 cm a pixel.
fn synthetic_terrain(size: usize, bits: u8) -> TestImage {
    let mut rng = SplitMix(2026);
    // Heights in pixels: fBm with 8 octaves plus craters of many sizes.
    let mut height = vec![0.0f64; size * size];
    let craters: Vec<(f64, f64, f64)> = (0..60)
        .map(|_| {
            let r = 6.0 * (rng.unit() * 4.0).exp();
            (rng.unit() * size as f64, rng.unit() * size as f64, r)
        })
        .collect();
    for y in 0..size {
        for x in 0..size {
            let (mut amp, mut freq, mut h) = (60.0, 1.0 / 256.0, 0.0);
            for octave in 0..8 {
                h += amp * value_noise(x as f64 * freq, y as f64 * freq, 17 + octave);
                amp *= 0.5;
                freq *= 2.0;
            }
            height[y * size + x] = h;
        }
    }
    for &(cx, cy, r) in &craters {
        // Bowl inside the rim, raised rim out to 1.5 radii.
        let reach = 1.5 * r;
        let (x0, x1) = (
            (cx - reach).max(0.0) as usize,
            ((cx + reach) as usize).min(size - 1),
        );
        let (y0, y1) = (
            (cy - reach).max(0.0) as usize,
            ((cy + reach) as usize).min(size - 1),
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt() / r;
                let h = &mut height[y * size + x];
                if d < 1.0 {
                    *h -= 0.4 * r * (1.0 - d * d);
                } else if d < 1.5 {
                    *h += 0.1 * r * (1.0 - (d - 1.0) * 2.0).powi(2);
                }
            }
        }
    }
    // Sun 25° above the horizon from the west: Lambertian shading with cast shadows.
    let elevation = 25f64.to_radians();
    let sun = (elevation.cos(), 0.0, elevation.sin());
    let slope = elevation.tan();
    let max = f64::from((1u32 << bits) - 1);
    let noise_dn = max / 255.0 * 1.2;
    let mut pixels = vec![0u16; size * size];
    for y in 0..size {
        // March west to east keeping the shadow line height.
        let mut shadow_top = f64::NEG_INFINITY;
        for x in 0..size {
            let h = height[y * size + x];
            shadow_top -= slope;
            let lit = h >= shadow_top;
            if lit {
                shadow_top = h;
            }
            let hx =
                height[y * size + (x + 1).min(size - 1)] - height[y * size + x.saturating_sub(1)];
            let hy =
                height[(y + 1).min(size - 1) * size + x] - height[y.saturating_sub(1) * size + x];
            let n = (-hx / 2.0, -hy / 2.0, 1.0);
            let norm = (n.0 * n.0 + n.1 * n.1 + n.2 * n.2).sqrt();
            let cos = ((n.0 * sun.0 + n.1 * sun.1 + n.2 * sun.2) / norm).max(0.0);
            let albedo = 0.8 + 0.2 * value_noise(x as f64 / 40.0, y as f64 / 40.0, 5);
            let radiance = if lit {
                0.05 + 0.85 * albedo * cos
            } else {
                0.05
            };
            let dn = radiance * max * 0.9 + noise_dn * rng.gauss();
            pixels[y * size + x] = dn.round().clamp(0.0, max) as u16;
        }
    }
    TestImage {
        name: format!("synthetic terrain {bits}-bit"),
        width: size,
        height: size,
        bits,
        pixels,
    }
}

// ---- Report --------------------------------------------------------------------------------

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    // `--codec-only`: skip PNG, for tuning the codec.
    let codec_only = std::env::args().any(|a| a == "--codec-only");
    let (codec_runs, png_runs) = if quick {
        (QUICK_RUNS, QUICK_RUNS)
    } else {
        (CODEC_RUNS, PNG_RUNS)
    };
    // The in-repository copies of the real images, each with its provenance and licence beside it.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let navcam = root.join("ground/tests/fixtures/msl_navcam");
    let mut images = Vec::new();
    images.extend(load_grey(
        "Kaguya (real, 8-bit PGM)",
        &root.join("sim-hw/assets/kaguya_intensity.pgm"),
    ));
    images.extend(load_grey(
        "Navcam left (real, JPEG-decoded)",
        &navcam.join("NLB_524534514EDR_F0562034NCAM00280M_.jpeg"),
    ));
    images.extend(load_grey(
        "Navcam right (real, JPEG-decoded)",
        &navcam.join("NRB_524534514EDR_F0562034NCAM00280M_.jpeg"),
    ));
    images.push(synthetic_terrain(1024, 8));
    images.push(synthetic_terrain(1024, 12));
    // `--only TEXT`: just the images whose name holds TEXT, for profiling one of them.
    let args: Vec<String> = std::env::args().collect();
    if let Some(only) = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
    {
        images.retain(|img| img.name.contains(only.as_str()));
    }

    let filters = [
        None,
        Some(png::FilterType::NoFilter),
        Some(png::FilterType::Sub),
        Some(png::FilterType::Up),
        Some(png::FilterType::Avg),
        Some(png::FilterType::Paeth),
    ];
    let mut summary = Vec::new();
    println!("## Detail (medians of {codec_runs} codec runs, {png_runs} PNG runs)\n");
    println!("| image | coder | bytes | ratio | encode MB/s | decode MB/s |");
    println!("|---|---|---:|---:|---:|---:|");
    for img in &images {
        let mb = img.memory_bytes() / 1e6;
        let row = |m: &Measurement| {
            println!(
                "| {} ({}×{}) | {} | {} | {:.3} | {:.1} | {:.1} |",
                img.name,
                img.width,
                img.height,
                m.coder,
                m.bytes,
                img.raw_bytes() / m.bytes as f64,
                mb / m.encode_s,
                mb / m.decode_s
            )
        };
        let ours = measure_codec(img, codec_runs);
        row(&ours);
        let ccsds = ccsds121_len(img);
        println!(
            "| {} ({}×{}) | CCSDS 121.0-like Rice, unit delay (size only) | {} | {:.3} | – | – |",
            img.name,
            img.width,
            img.height,
            ccsds,
            img.raw_bytes() / ccsds as f64
        );
        let mut best: Option<Measurement> = None;
        for filter in filters.into_iter().filter(|_| !codec_only) {
            let m = measure_png(img, filter, png_runs);
            row(&m);
            if best.as_ref().is_none_or(|b| m.bytes < b.bytes) {
                best = Some(m);
            }
        }
        if let Some(best) = best {
            summary.push((img, ours, best));
        }
    }
    println!("\n## Summary: this codec against the best-ratio PNG filter on each image\n");
    println!(
        "| image | raw bytes | codec ratio | PNG ratio (filter) | ratio vs PNG | codec enc MB/s | PNG enc MB/s | enc speed vs PNG | codec dec MB/s | PNG dec MB/s |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (img, ours, png) in &summary {
        let mb = img.memory_bytes() / 1e6;
        let ratio = img.raw_bytes() / ours.bytes as f64;
        let png_ratio = img.raw_bytes() / png.bytes as f64;
        println!(
            "| {} | {:.0} | {:.3} | {:.3} ({}) | {:.3} | {:.1} | {:.1} | {:.1}× | {:.1} | {:.1} |",
            img.name,
            img.raw_bytes(),
            ratio,
            png_ratio,
            png.coder.trim_start_matches("PNG Best, "),
            ratio / png_ratio,
            mb / ours.encode_s,
            mb / png.encode_s,
            png.encode_s / ours.encode_s,
            mb / ours.decode_s,
            mb / png.decode_s
        );
    }
}
