//! What the reset-survival costs at boot (BENCHMARKS.md, "Flight software across resets"):
//! `Lander::boot` with a full image table to rebuild (96 images and their manifest objects)
//! against the same boot with empty mass memory, in the same run. Timing, so ignored by default:
//!
//! ```text
//! cargo test --release -p lander --test boot_cost -- --ignored --nocapture
//! ```

mod common;

use std::time::Instant as WallClock;

use common::*;
use hal::Instant;
use lander::Lander;
use lander::downlink::MAX_STORED_IMAGES;
use lander::persistence::manifest_object;
use protocol::{
    AuthKey, Camera, CodecId, ImageManifest, MANIFEST_RECORD_MAX_LEN, MissionTime,
    encode_manifest_record,
};

/// Puts `count` sealed images of `bytes` bytes with their manifest objects into `hw`'s memory.
fn fill(hw: &mut Hw, count: u32, bytes: u32) {
    for id in 1..=count {
        let manifest = ImageManifest {
            image_id: id,
            pair_id: id,
            camera: Camera::Left,
            ring: 0,
            segment: 0,
            encoder: protocol::PanTilt::default(),
            commanded: protocol::PanTilt::default(),
            captured_at: MissionTime::from_micros(u64::from(id)),
            width: 64,
            height: 48,
            bits_per_pixel: 12,
            codec: CodecId::Lossless,
            byte_len: bytes,
            crc32: 0,
        };
        let mut packet = [0u8; MANIFEST_RECORD_MAX_LEN];
        let n = encode_manifest_record(&manifest, &mut packet).unwrap();
        let objects = &mut hw.memory.objects;
        objects.insert(id, (vec![0x5a; bytes as usize], bytes, true));
        objects.insert(
            manifest_object(id).0,
            (packet[..n].to_vec(), n as u32, true),
        );
    }
}

/// Median wall time of `runs` boots, microseconds.
fn median_boot_us(hw: &mut Hw, expected_images: usize, runs: usize) -> f64 {
    let mut scratch = vec![0u16; 64 * 48];
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let start = WallClock::now();
            let lander = Lander::boot(
                config(),
                AuthKey::test_key(),
                &mut scratch,
                hw,
                Instant::from_micros(0),
            );
            let us = start.elapsed().as_secs_f64() * 1e6;
            assert_eq!(lander.images_stored(), expected_images);
            us
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[runs / 2]
}

#[test]
#[ignore = "timing; run by hand (see the module doc)"]
fn boot_with_a_full_image_table_against_an_empty_one() {
    let runs = 101;
    let (_, mut empty, _) = rover_at_5_m(TINY_FORMAT, 100_000_000, 1 << 20);
    let (_, mut full, _) = rover_at_5_m(TINY_FORMAT, 100_000_000, 1 << 20);
    fill(&mut full, MAX_STORED_IMAGES as u32, 20_000);
    assert_eq!(full.memory.objects.len(), 2 * MAX_STORED_IMAGES);
    let empty_us = median_boot_us(&mut empty, 0, runs);
    let full_us = median_boot_us(&mut full, MAX_STORED_IMAGES, runs);
    println!(
        "boot, median of {runs}: empty memory {empty_us:.1} µs, {MAX_STORED_IMAGES} images {full_us:.1} µs, ratio {:.1}",
        full_us / empty_us
    );
}
