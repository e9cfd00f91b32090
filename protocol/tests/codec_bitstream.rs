//! The RBIC v1 bitstream is frozen: the ground decodes what the flight encoder wrote, so a faster
//! encoder must write the very same bytes. These digests are of the streams the first (session 1)
//! encoder wrote for a fixed set of images: synthetic ones at every bit depth from 2 to 16 that
//! reach every coding path (regular codes, escapes, run blocks up to the longest, runs that end a
//! row, both kinds of run interruption, raw-row fallback, one-sample rows and the widest rows),
//! and the real Kaguya and MSL Navcam images. Any change to the bytes fails here.

use protocol::codec::{MAX_WIDTH, decode, encode, max_encoded_len};
use sha2::{Digest, Sha256};

mod split_mix;
use split_mix::SplitMix;

/// A test image: shape, depth and samples.
struct Image {
    width: usize,
    height: usize,
    bits: u8,
    pixels: Vec<u16>,
}

fn max_of(bits: u8) -> u64 {
    (1u64 << bits) - 1
}

/// Full-range noise: long codes, escapes and raw rows.
fn noise(width: usize, height: usize, bits: u8, seed: u64) -> Image {
    let mut rng = SplitMix(seed);
    let pixels = (0..width * height)
        .map(|_| rng.below(max_of(bits) + 1) as u16)
        .collect();
    Image {
        width,
        height,
        bits,
        pixels,
    }
}

/// A smooth surface with a little noise: mostly regular codes with small k.
fn smooth(width: usize, height: usize, bits: u8, seed: u64) -> Image {
    let mut rng = SplitMix(seed);
    let max = max_of(bits) as f64;
    let pixels = (0..width * height)
        .map(|i| {
            let (x, y) = ((i % width) as f64, (i / width) as f64);
            let v = 0.5 + 0.3 * (x / 29.0).sin() * (y / 17.0).cos() + 0.1 * (x * 0.05).cos();
            let jitter = (rng.below(7) as f64 - 3.0) * max / 700.0;
            (v * max + jitter).round().clamp(0.0, max) as u16
        })
        .collect();
    Image {
        width,
        height,
        bits,
        pixels,
    }
}

/// Flat patches with sharp steps, single-sample spikes and rows that end inside a run: run
/// mode with both interruption types and runs closed by the row end.
fn patches(width: usize, height: usize, bits: u8, seed: u64) -> Image {
    let mut rng = SplitMix(seed);
    let max = max_of(bits);
    let mut pixels = vec![0u16; width * height];
    let mut value = rng.below(max + 1) as u16;
    for (i, p) in pixels.iter_mut().enumerate() {
        let (x, y) = (i % width, i / width);
        if rng.below(23) == 0 {
            value = rng.below(max + 1) as u16;
        }
        *p = if rng.below(97) == 0 {
            rng.below(max + 1) as u16
        } else if (x / 11 + y / 5) % 3 == 0 {
            // Vertical structure so that Rb differs from Ra at interruptions.
            ((u64::from(value) + (y as u64 % 3)) % (max + 1)) as u16
        } else {
            value
        };
    }
    Image {
        width,
        height,
        bits,
        pixels,
    }
}

/// A flat image: run blocks up to the longest order, across rows.
fn flat(width: usize, height: usize, bits: u8) -> Image {
    Image {
        width,
        height,
        bits,
        pixels: vec![(max_of(bits) / 3) as u16; width * height],
    }
}

/// A planar ramp with wrap-around: the modulo reduction of large errors.
fn ramp(width: usize, height: usize, bits: u8) -> Image {
    let modulus = max_of(bits) as usize + 1;
    let pixels = (0..width * height)
        .map(|i| ((i % width * 7 + i / width * 13) % modulus) as u16)
        .collect();
    Image {
        width,
        height,
        bits,
        pixels,
    }
}

/// Every synthetic image at one bit depth.
fn synthetic_set(bits: u8) -> Vec<Image> {
    let seed = u64::from(bits);
    vec![
        noise(61, 7, bits, 100 + seed),
        smooth(97, 13, bits, 200 + seed),
        patches(83, 17, bits, 300 + seed),
        flat(640, 5, bits),
        ramp(50, 9, bits),
        smooth(1, 20, bits, 400 + seed),
        patches(37, 1, bits, 500 + seed),
        // Noise rows over smooth rows: coded and raw rows alternate in one model.
        {
            let mut mixed = smooth(40, 12, bits, 600 + seed);
            let rough = noise(40, 12, bits, 700 + seed);
            for y in (0..12).step_by(3) {
                mixed.pixels[y * 40..(y + 1) * 40].copy_from_slice(&rough.pixels[y * 40..][..40]);
            }
            mixed
        },
    ]
}

/// The stream of `img`, after checking it decodes back exactly.
fn stream_of(img: &Image) -> Vec<u8> {
    let mut stream = vec![0u8; max_encoded_len(img.width, img.height, img.bits)];
    let len = encode(&img.pixels, img.width, img.height, img.bits, &mut stream).unwrap();
    stream.truncate(len);
    let mut back = vec![0u16; img.pixels.len()];
    decode(&stream, &mut back).unwrap();
    assert!(
        back == img.pixels,
        "{}-bit image did not round-trip",
        img.bits
    );
    stream
}

fn hex_digest(streams: impl IntoIterator<Item = Vec<u8>>) -> String {
    let mut hash = Sha256::new();
    for stream in streams {
        hash.update((stream.len() as u64).to_le_bytes());
        hash.update(&stream);
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn real_image(relative: &str) -> Image {
    let path = format!("{}/../{relative}", env!("CARGO_MANIFEST_DIR"));
    let Ok(img) = image::open(&path) else {
        panic!("missing real test image {path}");
    };
    let grey = img.to_luma8();
    Image {
        width: grey.width() as usize,
        height: grey.height() as usize,
        bits: 8,
        pixels: grey.as_raw().iter().map(|&v| u16::from(v)).collect(),
    }
}

/// SHA-256 of the session-1 streams (each stream's length, then its bytes) of
/// [`synthetic_set`] at bit depths 2 to 16, in order.
const SYNTHETIC_DIGESTS: [&str; 15] = [
    "2bf30ce91707695bc391a0c658162cbae786ee71889a7884ecc02a78b0038ce5",
    "a6a1a411dc225e98c02e25a6ed8c43977957f25cd36c7ac0d2baa01ddd2cea8e",
    "fad6d4b1a406142fabdc16cc72b5a109baa2f73542a8ca1e5a48fe4a3ec0cf9b",
    "125843df4804d67a983b1fb7453eb06f4485c3d66dfe33527cc88240d341ac14",
    "7eaf85d3eb4eb16827d017301115ea7ed35487ceb9be935556004b9f26e9abfa",
    "6bfbc2c764bde8f098dfa7dba775661b27be745c3f06ecec5cbf8b1a833b8840",
    "25a0ef550e0b21cf4dade1c001376de13f54360a40c23c8348bcc220a78366fe",
    "1b007603bc3920fa7b21db50afd5dc35b975ead1598818aff6eb2b0bca521ce0",
    "a0233893c18b4268327dc5ee42abdb66ab769af14b9a7509c8b5090d9f7d40fe",
    "9d66f744307d39bc256fdd7bb815eaf2e1f31d21679b775cc8d34e059cea1b74",
    "1207a13b73f1dd7525f21707455eee1f92463a2fbc86cc4070e803a240b3cd99",
    "1ae734c68dfb0fb86a04caebe247d42a8ea4cbbff6425333051ec89335231b89",
    "133f58a33ae9e0c2be2b9d906736119942649a0b7c2e63c9c65ae82bc2c4be1f",
    "d06b53d78afbc6f13945fcb1d52ca682a7c96fd8cd64201474aa585257861f78",
    "8662178bee2429c17ca94e3032cd171ea473f698161f857c255ee392f373df91",
];

/// SHA-256 of the session-1 streams of the widest rows: smooth and patchy, 8 and 16 bits.
const WIDE_DIGEST: &str = "227f3ba6a59281ac5cd9fba2a0afe1e9d79080918b0bb609452f1156c073a62f";

/// SHA-256 of the session-1 streams of the Kaguya image and the Navcam left and right frames.
const REAL_DIGESTS: [&str; 3] = [
    "9a681a81c685638e522ba234a91b43f5d3341bd4351ff6facf0a4425d9be362a",
    "94e9ddd2ec8bdfe6249a23eeb22a2935d32209d3735a831330dde3d64abd1d91",
    "c0ef04208bdaf3151646cc36c010fb01ad2336fef230d1ab910d894e1697896d",
];

#[test]
fn synthetic_streams_are_byte_identical_to_the_session_1_encoder() {
    let found: Vec<String> = (2..=16u8)
        .map(|bits| hex_digest(synthetic_set(bits).iter().map(stream_of)))
        .collect();
    let wrong: Vec<String> = (2..=16u8)
        .zip(found.iter().zip(SYNTHETIC_DIGESTS))
        .filter(|(_, (f, e))| f != e)
        .map(|(bits, (f, _))| format!("{bits} bits: {f}"))
        .collect();
    assert!(wrong.is_empty(), "streams changed at {wrong:#?}");
}

#[test]
fn widest_row_streams_are_byte_identical_to_the_session_1_encoder() {
    let images = [
        smooth(MAX_WIDTH, 3, 8, 1),
        patches(MAX_WIDTH, 3, 8, 2),
        smooth(MAX_WIDTH, 3, 16, 3),
        patches(MAX_WIDTH, 3, 16, 4),
    ];
    assert_eq!(hex_digest(images.iter().map(stream_of)), WIDE_DIGEST);
}

#[test]
fn real_image_streams_are_byte_identical_to_the_session_1_encoder() {
    let names = [
        "sim-hw/assets/kaguya_intensity.pgm",
        "ground/tests/fixtures/msl_navcam/NLB_524534514EDR_F0562034NCAM00280M_.jpeg",
        "ground/tests/fixtures/msl_navcam/NRB_524534514EDR_F0562034NCAM00280M_.jpeg",
    ];
    let found: Vec<String> = names
        .iter()
        .map(|name| hex_digest([stream_of(&real_image(name))]))
        .collect();
    assert_eq!(found, REAL_DIGESTS, "streams of {names:#?}");
}

#[test]
fn synthetic_set_has_coded_and_raw_rows_at_every_bit_depth() {
    use protocol::codec::{Decoder, ImageHeader, line_buffer_len};
    for bits in 2..=16u8 {
        let (mut coded, mut raw) = (0, 0);
        for img in synthetic_set(bits) {
            let stream = stream_of(&img);
            let (header, mut rest) = ImageHeader::parse(&stream).unwrap();
            let mut line = vec![0u16; line_buffer_len(img.width)];
            let mut decoder = Decoder::new(header, &mut line[..]).unwrap();
            let mut row = vec![0u16; img.width];
            while !decoder.is_complete() {
                // The first bit of a row says raw (1) or coded (0).
                if rest[0] >> 7 == 1 {
                    raw += 1;
                } else {
                    coded += 1;
                }
                let used = decoder.decode_row(rest, &mut row).unwrap();
                rest = &rest[used..];
            }
        }
        assert!(
            coded > 0 && raw > 0,
            "{bits} bits: {coded} coded, {raw} raw rows"
        );
    }
}
