//! Fuzz the link's receive path: the streaming deframer, the COBS decoder, the primary header
//! reader and both packet parsers. The first input byte picks a mode:
//!
//! * even: the rest is a raw byte stream (fed to the deframer, each frame to both parsers) and
//!   also a bare packet;
//! * odd: the rest is a payload, wrapped in a valid telemetry and a valid, correctly signed
//!   telecommand packet (right length, tag and CRC), so that the fuzzer reaches the payload
//!   decoder behind the CRC and the tag.
//!
//! Anything a parser accepts must re-encode to the same bytes (one wire form per message).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocol::packet::{PACKET_CRC, TC_SECONDARY_HEADER_LEN, TM_SECONDARY_HEADER_LEN};
use protocol::*;

fn check_packet(bytes: &[u8]) {
    let _ = SpacePacketReader::new_checked(bytes);
    let mut out = [0u8; MTU];
    let tm_key = AuthKey::test_key().telemetry_key();
    if let Ok((h, tm)) = parse_telemetry(bytes, &tm_key) {
        let n = encode_telemetry(
            h.primary.sequence_count,
            h.time,
            h.counter,
            &tm,
            &tm_key,
            &mut out,
        )
        .unwrap();
        assert_eq!(&out[..n], bytes, "accepted telemetry is canonical");
    }
    let _ = TelemetryVerifier::new(AuthKey::test_key().telemetry_key()).verify(bytes);
    let key = AuthKey::test_key();
    let mut verifier = TelecommandVerifier::new(AuthKey::test_key());
    if let Ok((h, tc)) = parse_telecommand(bytes, &mut verifier) {
        let n = encode_telecommand(
            h.primary.sequence_count,
            h.time,
            h.counter,
            &tc,
            &key,
            &mut out,
        )
        .unwrap();
        assert_eq!(&out[..n], bytes, "accepted telecommand is canonical");
    }
}

/// A packet around `payload` with every outer check satisfied.
fn wrap(payload: &[u8], packet_type: PacketType) -> Option<Vec<u8>> {
    let (apid, secondary, tag_len) = match packet_type {
        PacketType::Telemetry => (
            payload.first().map_or(apid::PONG, |t| {
                apid::TELEMETRY_BY_PRIORITY[usize::from(*t) % apid::TELEMETRY_BY_PRIORITY.len()]
            }),
            TM_SECONDARY_HEADER_LEN,
            TAG_LEN,
        ),
        PacketType::Telecommand => (apid::TELECOMMAND, TC_SECONDARY_HEADER_LEN, TAG_LEN),
    };
    let total = 6 + secondary + payload.len() + tag_len + 2;
    let header = PrimaryHeader::unsegmented(packet_type, apid, 1, total - 6).ok()?;
    let mut p = header.to_bytes().to_vec();
    p.push(PROTOCOL_VERSION);
    p.extend_from_slice(&42u64.to_be_bytes());
    p.extend_from_slice(&7u32.to_be_bytes());
    p.extend_from_slice(payload);
    let key = match packet_type {
        PacketType::Telemetry => AuthKey::test_key().telemetry_key(),
        PacketType::Telecommand => AuthKey::test_key(),
    };
    let tag = key.tag(&p).ok()?;
    p.extend_from_slice(&tag);
    let crc = PACKET_CRC.checksum(&p);
    p.extend_from_slice(&crc.to_be_bytes());
    Some(p)
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode % 2 == 1 {
        for packet_type in [PacketType::Telemetry, PacketType::Telecommand] {
            if let Some(p) = wrap(rest, packet_type) {
                check_packet(&p);
            }
        }
        return;
    }
    check_packet(rest);
    let mut out = [0u8; MAX_FRAME_LEN];
    let _ = unframe(rest, &mut out);
    let mut deframer = Deframer::<MTU>::new();
    deframer.feed(rest, |event| {
        if let DeframeEvent::Frame(frame) = event {
            check_packet(frame);
        }
    });
});
