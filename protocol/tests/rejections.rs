//! Each way a packet can be wrong is rejected with its own typed error: wrong key, replayed and
//! old counters, truncated tag, truncated packet, bad CRC, and every header and payload fault.
//! Faults behind the CRC (or the tag) are made by editing a valid packet and resealing it, so
//! that the check under test is the one that fires.

use protocol::packet::PACKET_CRC;
use protocol::*;

const T: MissionTime = MissionTime::from_micros(1_000_000);

fn tc_packet(counter: u32, tc: &Telecommand) -> Vec<u8> {
    let mut buf = [0u8; MTU];
    let n = encode_telecommand(5, T, counter, tc, &AuthKey::test_key(), &mut buf).unwrap();
    buf[..n].to_vec()
}

fn tm_packet(tm: &Telemetry) -> Vec<u8> {
    let mut buf = [0u8; MTU];
    let n = encode_telemetry(5, T, 1, tm, &AuthKey::test_key().telemetry_key(), &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Fixes the data length field, then the tag (under the telecommand key or the telemetry key)
/// and the CRC.
fn reseal(packet: &mut [u8], telecommand: bool) {
    let data_length = (packet.len() - 7) as u16;
    packet[4..6].copy_from_slice(&data_length.to_be_bytes());
    let n = packet.len();
    if n >= 6 + 13 + 16 + 2 {
        let key = if telecommand {
            AuthKey::test_key()
        } else {
            AuthKey::test_key().telemetry_key()
        };
        let tag = key.tag(&packet[..n - 18]).unwrap();
        packet[n - 18..n - 2].copy_from_slice(&tag);
    }
    let crc = PACKET_CRC.checksum(&packet[..n - 2]);
    packet[n - 2..].copy_from_slice(&crc.to_be_bytes());
}

fn verifier() -> TelecommandVerifier {
    TelecommandVerifier::new(AuthKey::test_key())
}

#[test]
fn rejects_wrong_key_with_bad_tag() {
    let packet = tc_packet(1, &Telecommand::Abort);
    let mut other = TelecommandVerifier::new(AuthKey::new([0xA5; KEY_LEN]));
    assert_eq!(parse_telecommand(&packet, &mut other), Err(Error::BadTag));
    assert_eq!(other.last_accepted(), None, "nothing accepted");
}

#[test]
fn rejects_altered_telecommand_with_bad_tag() {
    let mut packet = tc_packet(1, &Telecommand::ExecutePath { path_id: 1 });
    packet[20] ^= 0x02; // path id 1 -> 3, CRC resealed but not the tag
    let n = packet.len();
    let crc = PACKET_CRC.checksum(&packet[..n - 2]);
    packet[n - 2..].copy_from_slice(&crc.to_be_bytes());
    assert_eq!(
        parse_telecommand(&packet, &mut verifier()),
        Err(Error::BadTag)
    );
}

#[test]
fn rejects_replayed_telecommand() {
    let packet = tc_packet(7, &Telecommand::Abort);
    let mut v = verifier();
    assert!(parse_telecommand(&packet, &mut v).is_ok());
    assert_eq!(
        parse_telecommand(&packet, &mut v),
        Err(Error::ReplayedCounter { counter: 7 })
    );
}

#[test]
fn rejects_old_counter() {
    let mut v = verifier();
    parse_telecommand(&tc_packet(10, &Telecommand::Abort), &mut v).unwrap();
    assert_eq!(
        parse_telecommand(&tc_packet(9, &Telecommand::Abort), &mut v),
        Err(Error::OldCounter {
            counter: 9,
            last_accepted: 10
        })
    );
    let mut resumed = TelecommandVerifier::resume(AuthKey::test_key(), 100);
    assert!(matches!(
        parse_telecommand(&tc_packet(50, &Telecommand::Abort), &mut resumed),
        Err(Error::OldCounter { .. })
    ));
}

#[test]
fn rejects_truncated_tag() {
    // An Abort (1-byte payload) whose tag lost 8 bytes, header and CRC made consistent.
    let mut packet = tc_packet(1, &Telecommand::Abort);
    let n = packet.len();
    packet.drain(n - 10..n - 2);
    reseal(&mut packet, false);
    assert_eq!(
        parse_telecommand(&packet, &mut verifier()),
        Err(Error::TruncatedTag { len: 9 })
    );
}

#[test]
fn rejects_truncated_packet() {
    let packet = tc_packet(1, &Telecommand::Ping { token: 3 });
    for cut in 1..packet.len() {
        let short = &packet[..packet.len() - cut];
        assert!(
            matches!(
                parse_telecommand(short, &mut verifier()),
                Err(Error::TruncatedPacket { .. })
            ),
            "cut {cut}"
        );
    }
    let tm = tm_packet(&Telemetry::Pong { token: 3 });
    assert_eq!(
        parse_telemetry(&tm[..tm.len() - 1], &AuthKey::test_key().telemetry_key()),
        Err(Error::TruncatedPacket {
            needed: tm.len(),
            got: tm.len() - 1
        })
    );
}

#[test]
fn rejects_bad_crc() {
    let mut tm = tm_packet(&Telemetry::Pong { token: 3 });
    let n = tm.len();
    tm[n - 1] ^= 0x40;
    assert_eq!(
        parse_telemetry(&tm, &AuthKey::test_key().telemetry_key()),
        Err(Error::BadCrc)
    );
}

#[test]
fn rejects_trailing_bytes_and_oversize() {
    let mut tm = tm_packet(&Telemetry::Pong { token: 3 });
    let n = tm.len();
    tm.push(0);
    assert_eq!(
        parse_telemetry(&tm, &AuthKey::test_key().telemetry_key()),
        Err(Error::TrailingBytes {
            expected: n,
            got: n + 1
        })
    );
    let mut big = vec![0u8; MTU + 1];
    big[..6].copy_from_slice(&tm[..6]);
    reseal(&mut big, false);
    assert_eq!(
        parse_telemetry(&big, &AuthKey::test_key().telemetry_key()),
        Err(Error::PacketTooLarge { len: MTU + 1 })
    );
}

#[test]
fn rejects_header_faults_each_with_its_error() {
    let good = tm_packet(&Telemetry::Pong { token: 3 });
    type Edit = fn(&mut Vec<u8>);
    let cases: [(Edit, Error); 6] = [
        (|p| p[0] |= 0x20, Error::UnsupportedCcsdsVersion(1)),
        (|p| p[0] |= 0x10, Error::WrongPacketType),
        (|p| p[0] &= !0x08, Error::MissingSecondaryHeader),
        (|p| p[2] &= 0x3F, Error::SegmentedPacket(0)),
        (|p| p[1] = 0x77, Error::UnknownApid(0x277)),
        (
            |p| p[6] = PROTOCOL_VERSION + 1,
            Error::UnknownProtocolVersion(PROTOCOL_VERSION + 1),
        ),
    ];
    for (edit, expected) in cases {
        let mut p = good.clone();
        edit(&mut p);
        reseal(&mut p, false);
        assert_eq!(
            parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
            Err(expected)
        );
    }
    // A telemetry packet is not a telecommand.
    assert_eq!(
        parse_telecommand(&good, &mut verifier()),
        Err(Error::WrongPacketType)
    );
}

#[test]
fn rejects_message_on_the_wrong_apid() {
    let mut p = tm_packet(&Telemetry::Pong { token: 3 });
    let housekeeping = apid::HOUSEKEEPING.to_be_bytes();
    p[0] = (p[0] & 0xF8) | housekeeping[0];
    p[1] = housekeeping[1];
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::ApidMismatch {
            apid: apid::HOUSEKEEPING,
            expected: apid::PONG
        })
    );
}

#[test]
fn rejects_payload_faults_each_with_its_error() {
    // Unknown message type, behind a valid tag: the counter is not consumed.
    let mut p = tc_packet(20, &Telecommand::Ping { token: 3 });
    p[19] = 99;
    reseal(&mut p, true);
    let mut v = verifier();
    assert_eq!(
        parse_telecommand(&p, &mut v),
        Err(Error::UnknownMessageType(99))
    );
    assert_eq!(v.last_accepted(), None);
    assert!(parse_telecommand(&tc_packet(20, &Telecommand::Abort), &mut v).is_ok());

    // Trailing payload bytes.
    let mut p = tm_packet(&Telemetry::Pong { token: 3 });
    p.insert(p.len() - 18, 0xAB);
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::TrailingPayloadBytes { extra: 1 })
    );

    // Payload cut inside a field: Pong's token varint loses its end.
    let mut p = tm_packet(&Telemetry::Pong { token: 300 });
    p.remove(p.len() - 19);
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::MalformedPayload(PayloadFault::UnexpectedEnd))
    );

    // An overlong varint (token 0 as 0x80 0x00) decodes in postcard but is not canonical.
    let mut p = tm_packet(&Telemetry::Pong { token: 0 });
    let at = p.len() - 19;
    p[at] = 0x80;
    p.insert(at + 1, 0x00);
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::MalformedPayload(PayloadFault::NonCanonical))
    );

    // Empty payload.
    let mut p = tm_packet(&Telemetry::Pong { token: 3 });
    p.drain(19..p.len() - 18);
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::EmptyPayload)
    );

    // An enum inside the message out of range (Housekeeping's mode).
    let mut p = tm_packet(&Telemetry::Housekeeping(Housekeeping {
        mode: Mode::Idle,
        encoder: PanTilt::default(),
        tether_payout_m: 0.0,
        tether_tension_n: 0.0,
        free_memory_bytes: 0,
        images_stored: 0,
        commands_accepted: 0,
        commands_rejected: 0,
        frames_dropped: 0,
        frames_unauthenticated: 0,
        packets_sent: 0,
        last_command_counter: 0,
        last_activity: None,
    }));
    p[20] = 50;
    reseal(&mut p, false);
    assert_eq!(
        parse_telemetry(&p, &AuthKey::test_key().telemetry_key()),
        Err(Error::MalformedPayload(PayloadFault::OutOfRange))
    );
}

#[test]
fn reject_reasons_follow_the_errors() {
    assert_eq!(RejectReason::from(Error::BadTag), RejectReason::BadTag);
    assert_eq!(
        RejectReason::from(Error::ReplayedCounter { counter: 1 }),
        RejectReason::Replayed
    );
    assert_eq!(
        RejectReason::from(Error::TruncatedTag { len: 3 }),
        RejectReason::TruncatedTag
    );
    assert_eq!(
        RejectReason::from(Error::TruncatedPacket { needed: 9, got: 3 }),
        RejectReason::BadLength
    );
}
