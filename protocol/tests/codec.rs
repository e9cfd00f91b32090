//! Lossless image codec: exact round trips on synthetic and real images at 8, 12 and 16 bits,
//! the streaming API against the whole-image one, the worst-case bound, clean rejection of bad
//! input, and no panic on random or damaged streams.

use protocol::codec::{
    CodecError, Decoder, Encoder, HEADER_LEN, ImageHeader, MAX_WIDTH, decode, encode,
    line_buffer_len, max_encoded_len, max_row_len,
};

mod split_mix;
use split_mix::SplitMix;

fn max_of(bits: u8) -> u32 {
    (1u32 << bits) - 1
}

fn noise(w: usize, h: usize, bits: u8, seed: u64) -> Vec<u16> {
    let mut rng = SplitMix(seed);
    (0..w * h)
        .map(|_| rng.below(u64::from(max_of(bits)) + 1) as u16)
        .collect()
}

/// A smooth surface plus small noise: the statistics of a camera image of terrain.
fn smooth(w: usize, h: usize, bits: u8, seed: u64) -> Vec<u16> {
    let mut rng = SplitMix(seed);
    let max = f64::from(max_of(bits));
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| {
            let (fx, fy) = (x as f64 / 37.0, y as f64 / 23.0);
            let v = 0.5 + 0.3 * fx.sin() * fy.cos() + 0.1 * (fx * 0.3 + fy * 0.7).sin();
            let jitter = (rng.below(5) as f64 - 2.0) * max / 1000.0;
            (v * max + jitter).clamp(0.0, max) as u16
        })
        .collect()
}

fn gradient(w: usize, h: usize, bits: u8) -> Vec<u16> {
    let max = max_of(bits) as usize;
    (0..h)
        .flat_map(|y| (0..w).map(move |x| ((x * 3 + y * 5) % (max + 1)) as u16))
        .collect()
}

fn round_trip(pixels: &[u16], w: usize, h: usize, bits: u8) -> usize {
    let mut stream = vec![0u8; max_encoded_len(w, h, bits)];
    let len = encode(pixels, w, h, bits, &mut stream).unwrap();
    let mut back = vec![0u16; w * h];
    let header = decode(&stream[..len], &mut back).unwrap();
    assert_eq!(
        (header.width(), header.height(), header.bits()),
        (w, h, bits)
    );
    assert!(
        back == pixels,
        "{w}x{h} {bits}-bit image did not round-trip"
    );
    len
}

#[test]
fn round_trips_noise_smooth_and_gradient_images_at_8_12_16_bits() {
    for bits in [8u8, 12, 16] {
        for (w, h) in [(64, 48), (33, 17), (1, 1), (1, 9), (9, 1), (250, 3)] {
            round_trip(&noise(w, h, bits, 1), w, h, bits);
            round_trip(&smooth(w, h, bits, 2), w, h, bits);
            round_trip(&gradient(w, h, bits), w, h, bits);
        }
    }
}

#[test]
fn round_trips_every_bit_depth_from_2_to_16() {
    for bits in 2..=16u8 {
        round_trip(&noise(31, 7, bits, u64::from(bits)), 31, 7, bits);
        round_trip(&smooth(31, 7, bits, 9), 31, 7, bits);
    }
}

#[test]
fn round_trips_the_widest_rows() {
    round_trip(&smooth(MAX_WIDTH, 3, 12, 4), MAX_WIDTH, 3, 12);
    round_trip(&noise(MAX_WIDTH, 2, 16, 4), MAX_WIDTH, 2, 16);
}

#[test]
fn flat_image_compresses_over_500_times() {
    let (w, h) = (512, 512);
    let flat = vec![1234u16; w * h];
    let len = round_trip(&flat, w, h, 12);
    let raw = w * h * 12 / 8;
    // Each row costs at least its byte-aligned run code, one byte.
    assert!(
        raw / len > 500,
        "flat 12-bit image: {len} bytes for {raw} raw"
    );
}

#[test]
fn smooth_image_compresses_over_3_times_and_planar_gradient_over_6() {
    let (w, h) = (256, 256);
    let smooth_len = round_trip(&smooth(w, h, 8, 5), w, h, 8);
    assert!(
        w * h > 3 * smooth_len,
        "smooth: {smooth_len} bytes for {} raw",
        w * h
    );
    let gradient_len = round_trip(&gradient(w, h, 8), w, h, 8);
    // Exactly predicted samples still cost one bit each outside run mode (8x for 8 bits);
    // the wrap-around edges cost more.
    assert!(
        w * h > 6 * gradient_len,
        "gradient: {gradient_len} bytes for {} raw",
        w * h
    );
}

#[test]
fn noise_never_exceeds_the_worst_case_bound() {
    for bits in [2u8, 8, 12, 16] {
        let (w, h) = (97, 13);
        let len = round_trip(&noise(w, h, bits, 7), w, h, bits);
        assert!(len <= max_encoded_len(w, h, bits));
        // Full-range noise is incompressible: the raw fallback keeps it within a byte a row.
        assert!(len <= HEADER_LEN + h * (w * usize::from(bits) / 8 + 2));
    }
}

#[test]
fn u8_and_u16_samples_give_the_same_stream() {
    let (w, h) = (40, 30);
    let wide = smooth(w, h, 8, 3);
    let narrow: Vec<u8> = wide.iter().map(|&v| v as u8).collect();
    let mut a = vec![0u8; max_encoded_len(w, h, 8)];
    let mut b = a.clone();
    let la = encode(&wide, w, h, 8, &mut a).unwrap();
    let lb = encode(&narrow, w, h, 8, &mut b).unwrap();
    assert_eq!(a[..la], b[..lb]);
    let mut back = vec![0u8; w * h];
    decode(&b[..lb], &mut back).unwrap();
    assert_eq!(back, narrow);
}

#[test]
fn streaming_encoder_and_decoder_match_the_whole_image_functions() {
    let (w, h, bits) = (123, 45, 12);
    let image = smooth(w, h, bits, 11);
    let mut whole = vec![0u8; max_encoded_len(w, h, bits)];
    let whole_len = encode(&image, w, h, bits, &mut whole).unwrap();

    let header = ImageHeader::new(w, h, bits).unwrap();
    let mut stream = vec![0u8; HEADER_LEN];
    header.emit(&mut stream).unwrap();
    let mut line = [0u16; line_buffer_len(123)];
    let mut encoder = Encoder::new(header, &mut line[..]).unwrap();
    let mut chunk = vec![0u8; max_row_len(w, bits)];
    for row in image.chunks(w) {
        let n = encoder.encode_row(row, &mut chunk).unwrap();
        stream.extend_from_slice(&chunk[..n]);
    }
    assert!(encoder.is_complete());
    assert_eq!(
        encoder.encode_row(&image[..w], &mut chunk),
        Err(CodecError::ImageComplete)
    );
    assert_eq!(stream, whole[..whole_len]);

    let (header, mut rest) = ImageHeader::parse(&stream).unwrap();
    let mut decoder = Decoder::new(header, vec![0u16; line_buffer_len(w)]).unwrap();
    let mut row = vec![0u16; w];
    for (y, expected) in image.chunks(w).enumerate() {
        let used = decoder.decode_row(rest, &mut row).unwrap();
        rest = &rest[used..];
        assert_eq!(row, expected, "row {y}");
    }
    assert!(rest.is_empty() && decoder.is_complete());
}

#[test]
fn output_full_reports_a_valid_prefix() {
    let (w, h, bits) = (64, 40, 8);
    let image = smooth(w, h, bits, 12);
    let mut full = vec![0u8; max_encoded_len(w, h, bits)];
    let full_len = encode(&image, w, h, bits, &mut full).unwrap();
    let mut short = vec![0u8; full_len / 2];
    let Err(CodecError::OutputFull {
        rows_done,
        bytes_done,
    }) = encode(&image, w, h, bits, &mut short)
    else {
        panic!("half the space must not suffice");
    };
    assert!(rows_done > 0 && rows_done < h && bytes_done <= short.len());
    assert_eq!(short[..bytes_done], full[..bytes_done]);
    // The prefix decodes row by row up to `rows_done`, then reports truncation.
    let (header, mut rest) = ImageHeader::parse(&short[..bytes_done]).unwrap();
    let mut decoder = Decoder::new(header, [0u16; line_buffer_len(64)]).unwrap();
    let mut row = [0u8; 64];
    for expected in image.chunks(w).take(rows_done) {
        let used = decoder.decode_row(rest, &mut row).unwrap();
        rest = &rest[used..];
        assert!(row.iter().zip(expected).all(|(&a, &b)| u16::from(a) == b));
    }
    assert_eq!(
        decoder.decode_row(rest, &mut row),
        Err(CodecError::Truncated { row: rows_done })
    );
    assert_eq!(
        decoder.decode_row(rest, &mut row),
        Err(CodecError::DecoderFailed)
    );
    // Too small for the header: nothing written.
    assert_eq!(
        encode(&image, w, h, bits, &mut [0u8; 5]),
        Err(CodecError::OutputFull {
            rows_done: 0,
            bytes_done: 0
        })
    );
}

#[test]
fn rejects_bad_shapes_samples_and_buffers_with_named_errors() {
    let mut out = [0u8; 256];
    assert_eq!(
        encode(&[0u16; 6], 2, 3, 17, &mut out),
        Err(CodecError::InvalidBitDepth { bits: 17 })
    );
    assert_eq!(
        encode(&[0u16; 0], 0, 3, 8, &mut out),
        Err(CodecError::InvalidWidth { width: 0 })
    );
    assert_eq!(
        encode(&[0u16; 5], 2, 3, 8, &mut out),
        Err(CodecError::PixelCountMismatch {
            expected: 6,
            actual: 5
        })
    );
    assert_eq!(
        encode(&[0u16, 1, 2, 3, 4096, 5], 2, 3, 12, &mut out),
        Err(CodecError::SampleOutOfRange {
            row: 2,
            column: 0,
            value: 4096,
            max: 4095
        })
    );
    let header = ImageHeader::new(8, 2, 10).unwrap();
    assert_eq!(
        Encoder::new(header, [0u16; 9]).err(),
        Some(CodecError::LineBufferTooShort {
            needed: 10,
            actual: 9
        })
    );
    // A rejected row leaves the encoder usable.
    let mut encoder = Encoder::new(header, [0u16; 10]).unwrap();
    assert_eq!(
        encoder.encode_row(&[0u16; 7], &mut out),
        Err(CodecError::RowLength {
            expected: 8,
            actual: 7
        })
    );
    assert!(encoder.encode_row(&[1u16; 8], &mut out).is_ok());

    let mut stream = [0u8; 64];
    let len = encode(&[1000u16; 16], 8, 2, 10, &mut stream).unwrap();
    assert_eq!(
        decode(&stream[..len], &mut [0u8; 16]),
        Err(CodecError::SampleTypeTooNarrow {
            bits: 10,
            type_bits: 8
        })
    );
    assert_eq!(
        decode(&stream[..len + 2], &mut [0u16; 16]),
        Err(CodecError::TrailingBytes { count: 2 })
    );
    assert_eq!(
        decode(&stream[..len - 1], &mut [0u16; 16]),
        Err(CodecError::Truncated { row: 1 })
    );
}

#[test]
fn encoder_and_decoder_state_fit_in_6_kib() {
    // The lander keeps these in static memory; the module doc promises about 5.5 KiB.
    assert!(std::mem::size_of::<Encoder<&mut [u16]>>() < 6 * 1024);
    assert!(std::mem::size_of::<Decoder<&mut [u16]>>() < 6 * 1024);
}

/// Decodes arbitrary bytes; must return an error or an image whose samples fit the bit depth.
fn decode_anything(stream: &[u8]) {
    let Ok((header, _)) = ImageHeader::parse(stream) else {
        return;
    };
    let mut out = vec![0u16; header.pixel_count()];
    if decode(stream, &mut out).is_ok() {
        assert!(out.iter().all(|&s| s <= header.max_sample()));
    }
}

#[test]
fn random_bytes_after_a_valid_header_never_panic() {
    let mut rng = SplitMix(99);
    for trial in 0..400 {
        let bits = 2 + (trial % 15) as u8;
        let (w, h) = (1 + rng.below(70) as usize, 1 + rng.below(20) as usize);
        let mut stream = vec![0u8; HEADER_LEN + rng.below(600) as usize];
        ImageHeader::new(w, h, bits)
            .unwrap()
            .emit(&mut stream)
            .unwrap();
        for byte in &mut stream[HEADER_LEN..] {
            // Mostly zeros in some trials: long unary prefixes and runs.
            *byte = if trial % 3 == 0 {
                (rng.below(4) == 0) as u8
            } else {
                rng.next() as u8
            };
        }
        decode_anything(&stream);
    }
}

#[test]
fn damaged_streams_never_panic_and_mostly_fail_cleanly() {
    let mut rng = SplitMix(5);
    let (w, h, bits) = (48, 20, 12);
    let image = smooth(w, h, bits, 8);
    let mut stream = vec![0u8; max_encoded_len(w, h, bits)];
    let len = encode(&image, w, h, bits, &mut stream).unwrap();
    stream.truncate(len);
    let mut errors = 0;
    for _ in 0..300 {
        let mut damaged = stream.clone();
        let at = HEADER_LEN + rng.below((len - HEADER_LEN) as u64) as usize;
        damaged[at] ^= 1 << rng.below(8);
        decode_anything(&damaged);
        let mut out = vec![0u16; w * h];
        if decode(&damaged, &mut out).is_err() {
            errors += 1;
        }
        decode_anything(&damaged[..rng.below(len as u64) as usize]);
    }
    // Without a checksum some flips still decode, but a Golomb stream desynchronises on most.
    assert!(
        errors > 200,
        "only {errors} of 300 single-bit flips detected"
    );
}

#[test]
fn round_trips_the_real_kaguya_image_exactly() {
    // The in-repository copy, with its provenance and licence in sim-hw/assets/PROVENANCE.md.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../sim-hw/assets/kaguya_intensity.pgm"
    );
    let Ok(img) = image::open(path) else {
        panic!("missing real test image {path}");
    };
    let grey = img.to_luma8();
    let (w, h) = (grey.width() as usize, grey.height() as usize);
    let pixels: Vec<u16> = grey.as_raw().iter().map(|&v| u16::from(v)).collect();
    let len = round_trip(&pixels, w, h, 8);
    // A PNG of this image is about a quarter smaller than raw; LOCO-I must beat raw clearly.
    assert!(
        len * 10 < w * h * 9,
        "kaguya: {len} bytes for {} raw",
        w * h
    );
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    fn image_strategy() -> impl Strategy<Value = (usize, usize, u8, Vec<u16>)> {
        (1usize..48, 1usize..24, 2u8..=16, any::<u64>(), 0u8..3).prop_map(
            |(w, h, bits, seed, kind)| {
                let pixels = match kind {
                    0 => noise(w, h, bits, seed),
                    1 => smooth(w, h, bits, seed),
                    _ => {
                        // Flat patches with rare steps: exercises run mode and interruptions.
                        let mut rng = SplitMix(seed);
                        let mut v = rng.below(u64::from(max_of(bits)) + 1) as u16;
                        (0..w * h)
                            .map(|_| {
                                if rng.below(9) == 0 {
                                    v = rng.below(u64::from(max_of(bits)) + 1) as u16;
                                }
                                v
                            })
                            .collect()
                    }
                };
                (w, h, bits, pixels)
            },
        )
    }

    proptest! {
        #[test]
        fn any_image_round_trips_exactly((w, h, bits, pixels) in image_strategy()) {
            let mut stream = vec![0u8; max_encoded_len(w, h, bits)];
            let len = encode(&pixels, w, h, bits, &mut stream).unwrap();
            let mut back = vec![0u16; w * h];
            decode(&stream[..len], &mut back).unwrap();
            prop_assert_eq!(back, pixels);
        }

        #[test]
        fn any_bytes_decode_without_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400),
                                          w in 1usize..40, h in 1usize..10, bits in 2u8..=16) {
            let mut stream = vec![0u8; HEADER_LEN];
            ImageHeader::new(w, h, bits).unwrap().emit(&mut stream).unwrap();
            stream.extend_from_slice(&bytes);
            decode_anything(&stream);
            decode_anything(&bytes);
        }
    }
}
