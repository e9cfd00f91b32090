//! No encoder ever produces a packet larger than the MTU: the largest instance of every message
//! type encodes into at most `MTU` bytes, parses back unchanged, and frames into at most
//! `MAX_FRAME_LEN` bytes.

mod common;

use std::collections::BTreeSet;

use protocol::*;

const TIME_MAX: MissionTime = MissionTime::from_micros(u64::MAX);

#[test]
fn catalogues_cover_every_message_type() {
    let tc: BTreeSet<u8> = common::largest_telecommands()
        .iter()
        .map(Telecommand::message_type)
        .collect();
    assert_eq!(tc, (0..Telecommand::MESSAGE_TYPES as u8).collect());
    let tm: BTreeSet<u8> = common::largest_telemetry()
        .iter()
        .map(Telemetry::message_type)
        .collect();
    assert_eq!(tm, (0..Telemetry::MESSAGE_TYPES as u8).collect());
    let samples_tc: BTreeSet<u8> = common::sample_telecommands()
        .iter()
        .map(|(_, m)| m.message_type())
        .collect();
    assert_eq!(samples_tc, tc);
    let samples_tm: BTreeSet<u8> = common::sample_telemetry()
        .iter()
        .map(|(_, m)| m.message_type())
        .collect();
    assert_eq!(samples_tm, tm);
}

#[test]
fn message_type_is_the_first_payload_byte() {
    let mut buf = [0u8; MTU];
    for tm in common::largest_telemetry() {
        encode_telemetry(
            0,
            TIME_MAX,
            1,
            &tm,
            &AuthKey::test_key().telemetry_key(),
            &mut buf,
        )
        .unwrap();
        assert_eq!(buf[19], tm.message_type(), "{}", tm.name());
    }
    for tc in common::largest_telecommands() {
        encode_telecommand(0, TIME_MAX, 0, &tc, &AuthKey::test_key(), &mut buf).unwrap();
        assert_eq!(buf[19], tc.message_type(), "{}", tc.name());
    }
}

#[test]
fn largest_telemetry_fits_the_mtu() {
    // A buffer far larger than the MTU: the encoder itself must stop at the MTU.
    let mut buf = vec![0u8; 4 * MTU];
    let mut framed = vec![0u8; 2 * MAX_FRAME_LEN];
    for tm in common::largest_telemetry() {
        let len = encode_telemetry(
            0x3FFF,
            TIME_MAX,
            1,
            &tm,
            &AuthKey::test_key().telemetry_key(),
            &mut buf,
        )
        .unwrap_or_else(|e| panic!("{} does not encode: {e}", tm.name()));
        assert!(len <= MTU, "{} encodes to {len} > {MTU}", tm.name());
        let (_, back) = parse_telemetry(&buf[..len], &AuthKey::test_key().telemetry_key()).unwrap();
        assert_eq!(back, tm);
        let flen = frame_packet(&buf[..len], &mut framed).unwrap();
        assert!(flen <= MAX_FRAME_LEN, "{} frames to {flen}", tm.name());
    }
}

#[test]
fn largest_image_chunk_fills_the_mtu_exactly() {
    let mut buf = vec![0u8; 4 * MTU];
    let chunk = common::largest_telemetry()
        .into_iter()
        .find(|m| matches!(m, Telemetry::ImageChunk(_)))
        .unwrap();
    let len = encode_telemetry(
        0,
        TIME_MAX,
        1,
        &chunk,
        &AuthKey::test_key().telemetry_key(),
        &mut buf,
    )
    .unwrap();
    assert_eq!(len, MTU, "IMAGE_CHUNK_LEN is sized to fill the MTU");
}

#[test]
fn largest_telecommands_fit_the_mtu() {
    let key = AuthKey::test_key();
    let mut buf = vec![0u8; 4 * MTU];
    for tc in common::largest_telecommands() {
        let len = encode_telecommand(0x3FFF, TIME_MAX, u32::MAX, &tc, &key, &mut buf)
            .unwrap_or_else(|e| panic!("{} does not encode: {e}", tc.name()));
        assert!(len <= MTU, "{} encodes to {len} > {MTU}", tc.name());
        let mut verifier = TelecommandVerifier::new(AuthKey::test_key());
        let (header, back) = parse_telecommand(&buf[..len], &mut verifier).unwrap();
        assert_eq!(back, tc);
        assert_eq!(header.counter, u32::MAX);
    }
}

#[test]
fn overfull_chunk_is_refused_not_truncated() {
    // One byte more than a chunk holds cannot even be built.
    assert!(ImageChunk::new(0, 0, &[0u8; IMAGE_CHUNK_LEN + 1]).is_err());
}

#[test]
fn framing_overhead_of_a_full_chunk_is_under_3_percent() {
    // Worst case for COBS: a packet without a single zero byte.
    let worst = max_framed_len(MTU) - MTU;
    let framing = worst as f64 / MTU as f64;
    assert!(framing < 0.03, "COBS + delimiter {:.2} %", 100.0 * framing);
    // Everything the link adds to a chunk's image bytes: headers, CRC, postcard, COBS.
    let total = (max_framed_len(MTU) - IMAGE_CHUNK_LEN) as f64 / IMAGE_CHUNK_LEN as f64;
    assert!(total < 0.03, "link overhead {:.2} %", 100.0 * total);
    let chunk = Telemetry::ImageChunk(ImageChunk::new(1, 1, &[0xA5; IMAGE_CHUNK_LEN]).unwrap());
    let mut packet = [0u8; MTU];
    let len = encode_telemetry(
        1,
        MissionTime::default(),
        1,
        &chunk,
        &AuthKey::test_key().telemetry_key(),
        &mut packet,
    )
    .unwrap();
    let mut framed = [0u8; MAX_FRAME_LEN];
    let flen = frame_packet(&packet[..len], &mut framed).unwrap();
    assert!(flen <= max_framed_len(len));
}
