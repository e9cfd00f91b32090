//! Exhaustive error detection: every single-bit error and every burst of up to 16 bits inside a
//! packet is rejected, over a telemetry pong, a housekeeping packet and an authenticated
//! telecommand.
//!
//! A burst of length L is any error pattern whose first and last flipped bits are L - 1 bits
//! apart, bits counted most-significant first within each byte (the order in which the
//! CRC-16/CCITT-FALSE register consumes them, and a UART's order after bit reversal). For every
//! start bit the test flips every 16-bit pattern whose first bit is set, so each pattern of span
//! at most 16 is tried exactly once: 2^15 patterns per start bit. The CRC-16's degree-16
//! generator guarantees detection of all of them; the test checks the decoder actually relies on
//! it everywhere, length field and tag included.

mod common;

use protocol::*;

/// Flips `pattern` (bit 0 = first bit) starting at bit `start` of `packet`, MSB first.
fn flip(packet: &mut [u8], start: usize, pattern: u16) {
    let mask = u32::from(pattern.reverse_bits()) << (8 - start % 8);
    let byte = start / 8;
    for (i, m) in mask.to_be_bytes()[1..].iter().enumerate() {
        if let Some(b) = packet.get_mut(byte + i) {
            *b ^= m;
        }
    }
}

/// Tries every burst of span ≤ 16 on `packet`; returns the number of patterns tried.
fn every_burst_is_rejected(packet: &[u8], parse: impl Fn(&[u8]) -> bool) -> u64 {
    let bits = packet.len() * 8;
    let mut work = packet.to_vec();
    let mut tried = 0u64;
    for start in 0..bits {
        for pattern in (1u16..=u16::MAX).step_by(2) {
            let last = 15 - pattern.leading_zeros() as usize;
            if start + last >= bits {
                break;
            }
            flip(&mut work, start, pattern);
            assert!(
                !parse(&work),
                "burst {pattern:#06x} at bit {start} of {} undetected",
                packet.len()
            );
            flip(&mut work, start, pattern);
            tried += 1;
        }
    }
    assert_eq!(work, packet, "every flip undone");
    tried
}

/// Patterns of span ≤ 16 that fit a packet of `bits` bits.
fn expected_patterns(bits: usize) -> u64 {
    (0..bits)
        .map(|start| {
            let span = (bits - start).min(16);
            1u64 << (span - 1)
        })
        .sum()
}

fn telemetry(tm: &Telemetry) -> Vec<u8> {
    let mut buf = [0u8; MTU];
    let n = encode_telemetry(
        100,
        MissionTime::from_micros(5_000_000),
        1,
        tm,
        &AuthKey::test_key().telemetry_key(),
        &mut buf,
    )
    .unwrap();
    buf[..n].to_vec()
}

#[test]
fn flip_addresses_bits_msb_first() {
    let mut p = [0u8; 4];
    flip(&mut p, 0, 1);
    assert_eq!(p, [0x80, 0, 0, 0]);
    flip(&mut p, 0, 1);
    flip(&mut p, 7, 0b11);
    assert_eq!(p, [0x01, 0x80, 0, 0]);
    flip(&mut p, 7, 0b11);
    flip(&mut p, 15, 0x8001);
    assert_eq!(p, [0, 0x01, 0, 0x02]);
}

#[test]
fn every_burst_up_to_16_bits_in_a_pong_is_detected() {
    let packet = telemetry(&Telemetry::Pong { token: 0xC0FFEE });
    assert!(parse_telemetry(&packet, &AuthKey::test_key().telemetry_key()).is_ok());
    let tried = every_burst_is_rejected(&packet, |p| {
        parse_telemetry(p, &AuthKey::test_key().telemetry_key()).is_ok()
    });
    assert_eq!(tried, expected_patterns(packet.len() * 8));
}

#[test]
fn every_burst_up_to_16_bits_in_housekeeping_is_detected() {
    let (_, hk) = common::sample_telemetry()
        .into_iter()
        .find(|(s, _)| *s == "tm_housekeeping")
        .unwrap();
    let packet = telemetry(&hk);
    assert!(parse_telemetry(&packet, &AuthKey::test_key().telemetry_key()).is_ok());
    let tried = every_burst_is_rejected(&packet, |p| {
        parse_telemetry(p, &AuthKey::test_key().telemetry_key()).is_ok()
    });
    assert_eq!(tried, expected_patterns(packet.len() * 8));
}

#[test]
fn every_burst_up_to_16_bits_in_a_telecommand_is_detected() {
    let key = AuthKey::test_key();
    let mut buf = [0u8; MTU];
    let tc = Telecommand::CaptureAt(CaptureAt {
        pan_tilt: PanTilt {
            pan: 0.5,
            tilt: 0.25,
        },
        cameras: CameraSelection::Both,
    });
    let n = encode_telecommand(9, MissionTime::from_micros(1), 77, &tc, &key, &mut buf).unwrap();
    let packet = buf[..n].to_vec();
    let fresh = || TelecommandVerifier::new(AuthKey::test_key());
    drop(key);
    assert!(parse_telecommand(&packet, &mut fresh()).is_ok());
    let tried = every_burst_is_rejected(&packet, |p| parse_telecommand(p, &mut fresh()).is_ok());
    assert_eq!(tried, expected_patterns(packet.len() * 8));
}
