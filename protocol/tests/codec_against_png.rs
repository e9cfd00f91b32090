//! The codec's headline claim in the default suite (BENCHMARKS.md, codec): on the real test
//! images its compression ratio beats PNG's best setting (the `png` crate at
//! `Compression::Best`, every fixed filter and adaptive filtering, the best of the six taken),
//! both coders measured here in the same run and both checked to round-trip exactly.

use std::path::Path;

use protocol::codec::{decode, encode, max_encoded_len};

/// The PNG filter settings tried; `None` is adaptive filtering.
const PNG_FILTERS: [Option<png::FilterType>; 6] = [
    Some(png::FilterType::NoFilter),
    Some(png::FilterType::Sub),
    Some(png::FilterType::Up),
    Some(png::FilterType::Avg),
    Some(png::FilterType::Paeth),
    None,
];

fn png_len(width: usize, height: usize, data: &[u8], filter: Option<png::FilterType>) -> usize {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Best);
    match filter {
        Some(f) => {
            encoder.set_filter(f);
            encoder.set_adaptive_filter(png::AdaptiveFilterType::NonAdaptive);
        }
        None => encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive),
    }
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
    let mut back = vec![0u8; data.len()];
    png::Decoder::new(out.as_slice())
        .read_info()
        .unwrap()
        .next_frame(&mut back)
        .unwrap();
    assert!(back == data, "PNG did not round-trip");
    out.len()
}

/// (codec bytes, best PNG bytes) of an 8-bit grey image file.
fn sizes(path: &Path) -> (usize, usize) {
    let grey = image::open(path)
        .unwrap_or_else(|e| panic!("missing test image {}: {e}", path.display()))
        .to_luma8();
    let (w, h) = (grey.width() as usize, grey.height() as usize);
    let pixels: Vec<u16> = grey.as_raw().iter().map(|&v| u16::from(v)).collect();
    let mut stream = vec![0u8; max_encoded_len(w, h, 8)];
    let len = encode(&pixels, w, h, 8, &mut stream).unwrap();
    let mut back = vec![0u16; w * h];
    decode(&stream[..len], &mut back).unwrap();
    assert!(
        back == pixels,
        "the codec did not round-trip {}",
        path.display()
    );
    let best_png = PNG_FILTERS
        .iter()
        .map(|&f| png_len(w, h, grey.as_raw(), f))
        .min()
        .unwrap();
    (len, best_png)
}

#[test]
fn codec_ratio_beats_the_best_png_on_the_real_images() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let navcam = root.join("ground/tests/fixtures/msl_navcam");
    // (image, codec / best PNG size ratio it must reach). Measured in this test: Kaguya codec
    // 3.292, PNG 2.690 (ratio 1.223); Navcam left 1.520 / 1.387 (1.095); right 1.657 / 1.476
    // (1.123), the same as the bench. The bounds sit half-way between PNG (1.0) and the measured
    // advantage, so losing half the advantage over PNG fails.
    for (path, at_least) in [
        (root.join("sim-hw/assets/kaguya_intensity.pgm"), 1.11),
        (
            navcam.join("NLB_524534514EDR_F0562034NCAM00280M_.jpeg"),
            1.045,
        ),
        (
            navcam.join("NRB_524534514EDR_F0562034NCAM00280M_.jpeg"),
            1.06,
        ),
    ] {
        let (codec, png) = sizes(&path);
        let advantage = png as f64 / codec as f64;
        eprintln!(
            "{}: codec {codec} bytes, best PNG {png} bytes: codec / PNG ratio {advantage:.3}",
            path.file_name().unwrap().to_string_lossy()
        );
        assert!(
            advantage >= at_least,
            "{}: the codec's ratio is {advantage:.3} x the best PNG's, under {at_least}",
            path.display()
        );
    }
}
