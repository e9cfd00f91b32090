//! Link protocol throughput (BENCHMARKS.md, "Link protocol (issue 2)").
//!
//! Encode and decode of a housekeeping telemetry packet and of a full image chunk (an
//! MTU-sized packet), COBS framing and streaming deframing of that chunk, each against two
//! peers measured in the same run over the same bytes: a plain `memcpy` (the floor: touching
//! the bytes once) and the CRC-16 alone (the one pass every decode must make). Also prints the
//! framing overhead of a full chunk.
//!
//! Run: `cargo bench -p protocol --bench link` (medians in
//! `target/criterion/link_*/*/new/estimates.json`).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocol::packet::PACKET_CRC;
use protocol::*;

fn housekeeping() -> Telemetry {
    Telemetry::Housekeeping(Housekeeping {
        mode: Mode::Surveying,
        encoder: PanTilt {
            pan: 0.785,
            tilt: 0.35,
        },
        tether_payout_m: 3.25,
        tether_tension_n: 1.5,
        free_memory_bytes: 250_000_000,
        images_stored: 12,
        commands_accepted: 40,
        commands_rejected: 2,
        frames_dropped: 1,
        frames_unauthenticated: 0,
        packets_sent: 1234,
        last_command_counter: 41,
        last_activity: None,
    })
}

/// A full chunk of compressed-looking bytes (xorshift noise: zeros as often as in real codec
/// output, about one in 256, so COBS pays its typical, not its best, cost).
fn full_chunk() -> Telemetry {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let data: Vec<u8> = (0..IMAGE_CHUNK_LEN)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 32) as u8
        })
        .collect();
    Telemetry::ImageChunk(ImageChunk::new(4_000_000, 1000, &data).unwrap())
}

fn bench_message(c: &mut Criterion, name: &str, tm: &Telemetry) {
    let time = MissionTime::from_micros(123_456_789);
    let mut packet = vec![0u8; MTU];
    let len = encode_telemetry(
        77,
        time,
        1,
        tm,
        &AuthKey::test_key().telemetry_key(),
        &mut packet,
    )
    .unwrap();
    packet.truncate(len);
    let mut group = c.benchmark_group(format!("link_{name}"));
    group.throughput(Throughput::Bytes(len as u64));
    let mut out = vec![0u8; MTU];
    group.bench_function("encode", |b| {
        b.iter(|| {
            encode_telemetry(
                77,
                time,
                1,
                black_box(tm),
                &AuthKey::test_key().telemetry_key(),
                &mut out,
            )
            .unwrap()
        })
    });
    group.bench_function("decode", |b| {
        b.iter(|| {
            parse_telemetry(black_box(&packet), &AuthKey::test_key().telemetry_key()).unwrap()
        })
    });
    group.bench_function("peer_memcpy", |b| {
        b.iter(|| {
            out[..len].copy_from_slice(black_box(&packet));
            black_box(&out);
        })
    });
    group.bench_function("peer_crc16", |b| {
        b.iter(|| PACKET_CRC.checksum(black_box(&packet)))
    });
    let mut framed = vec![0u8; MAX_FRAME_LEN];
    let flen = frame_packet(&packet, &mut framed).unwrap();
    framed.truncate(flen);
    let mut frame_out = vec![0u8; MAX_FRAME_LEN];
    group.bench_function("frame", |b| {
        b.iter(|| frame_packet(black_box(&packet), &mut frame_out).unwrap())
    });
    let mut deframer = Deframer::<MTU>::new();
    group.bench_function("deframe", |b| {
        b.iter(|| {
            let mut n = 0;
            deframer.feed(black_box(&framed), |e| {
                if let DeframeEvent::Frame(f) = e {
                    n += f.len();
                }
            });
            n
        })
    });
    group.finish();
    println!(
        "{name}: packet {len} B, framed {flen} B, COBS framing overhead {:.2} %",
        100.0 * (flen - len) as f64 / len as f64
    );
}

fn link(c: &mut Criterion) {
    bench_message(c, "housekeeping", &housekeeping());
    let chunk = full_chunk();
    bench_message(c, "image_chunk", &chunk);
    let mut packet = vec![0u8; MTU];
    let len = encode_telemetry(
        0,
        MissionTime::default(),
        1,
        &chunk,
        &AuthKey::test_key().telemetry_key(),
        &mut packet,
    )
    .unwrap();
    let mut framed = vec![0u8; MAX_FRAME_LEN];
    let flen = frame_packet(&packet[..len], &mut framed).unwrap();
    println!(
        "image chunk at the MTU: {IMAGE_CHUNK_LEN} image bytes -> {len} B packet -> {flen} B on \
         the wire: framing {:.2} %, headers + CRC + framing {:.2} % of the image bytes; \
         worst case (no zero byte) framing {:.2} %",
        100.0 * (flen - len) as f64 / len as f64,
        100.0 * (flen - IMAGE_CHUNK_LEN) as f64 / IMAGE_CHUNK_LEN as f64,
        100.0 * (max_framed_len(MTU) - MTU) as f64 / MTU as f64
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    targets = link
}
criterion_main!(benches);
