//! Golden vectors: every telecommand and telemetry message on the wire, in
//! `protocol/tests/vectors/`, each `<name>.bin` with a `<name>.json` beside it that states the
//! plain values (header fields, secondary header, payload, tag, CRC, whether COBS-framed).
//!
//! The test decodes every binary and checks (1) that the description it prints from the decoded
//! packet is exactly the JSON file's text, (2) that the payload read from the JSON equals the
//! decoded payload, and (3) that re-encoding from the JSON's values reproduces the binary byte
//! for byte. Telecommands use `AuthKey::test_key()` (bytes 0..=31, test only).
//!
//! Regenerate after a deliberate wire change (and bump `PROTOCOL_VERSION`):
//!
//! ```text
//! REGENERATE_VECTORS=1 cargo test --release -p protocol --test golden_vectors
//! ```

mod common;

use std::fs;
use std::path::PathBuf;

use protocol::*;
use serde::{Deserialize, Serialize};

const FORMAT: &str = "robust-protocol-vector/1";
const KEY_NOTE: &str =
    "telecommand tags use the TEST-ONLY key whose 32 bytes are 0x00, 0x01, ..., 0x1f";
/// Vectors also written COBS-framed (a 0x00 delimiter after the frame).
const FRAMED: [&str; 2] = ["tc_ping", "tm_image_chunk"];

#[derive(Debug, Serialize, Deserialize)]
struct PrimaryJson {
    version: u8,
    packet_type: u8,
    packet_type_name: String,
    secondary_header_flag: u8,
    apid: u16,
    sequence_flags: u8,
    sequence_count: u16,
    data_length: u16,
}

#[derive(Debug, Serialize, Deserialize)]
struct SecondaryJson {
    protocol_version: u8,
    time_us: u64,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    counter: Option<u32>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Vector<P> {
    format: String,
    file: String,
    framed: bool,
    file_len: usize,
    packet_len: usize,
    primary_header: PrimaryJson,
    secondary_header: SecondaryJson,
    message_type: u8,
    message: String,
    payload: P,
    payload_hex: String,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    auth_tag_hex: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    key: Option<String>,
    crc_hex: String,
}

fn vectors_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vectors")
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn primary_json(p: &PrimaryHeader) -> PrimaryJson {
    PrimaryJson {
        version: p.version,
        packet_type: p.packet_type as u8,
        packet_type_name: match p.packet_type {
            PacketType::Telemetry => "telemetry".into(),
            PacketType::Telecommand => "telecommand".into(),
        },
        secondary_header_flag: u8::from(p.secondary_header),
        apid: p.apid,
        sequence_flags: p.sequence_flags as u8,
        sequence_count: p.sequence_count,
        data_length: p.data_length,
    }
}

/// The packet inside a vector file: the file itself, or its COBS decoding.
fn packet_of(file: &[u8], framed: bool) -> Vec<u8> {
    if !framed {
        return file.to_vec();
    }
    assert_eq!(file.last(), Some(&0), "framed file ends with the delimiter");
    assert_eq!(
        file.iter().filter(|&&b| b == 0).count(),
        1,
        "one delimiter only"
    );
    let mut out = vec![0u8; MTU];
    let n = unframe(file, &mut out).unwrap();
    out.truncate(n);
    out
}

fn framed_file(packet: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; MAX_FRAME_LEN];
    let n = frame_packet(packet, &mut out).unwrap();
    out.truncate(n);
    out
}

fn describe_tm(file_name: &str, file: &[u8], framed: bool) -> Vector<Telemetry> {
    let packet = packet_of(file, framed);
    let (header, tm) = parse_telemetry(&packet).unwrap();
    let payload = &packet[15..packet.len() - 2];
    Vector {
        format: FORMAT.into(),
        file: file_name.into(),
        framed,
        file_len: file.len(),
        packet_len: packet.len(),
        primary_header: primary_json(&header.primary),
        secondary_header: SecondaryJson {
            protocol_version: header.protocol_version,
            time_us: header.time.micros,
            counter: None,
        },
        message_type: tm.message_type(),
        message: tm.name().into(),
        payload: tm,
        payload_hex: hex(payload),
        auth_tag_hex: None,
        key: None,
        crc_hex: hex(&packet[packet.len() - 2..]),
    }
}

fn describe_tc(file_name: &str, file: &[u8], framed: bool) -> Vector<Telecommand> {
    let packet = packet_of(file, framed);
    let mut verifier = TelecommandVerifier::new(AuthKey::test_key());
    let (header, tc) = parse_telecommand(&packet, &mut verifier).unwrap();
    let payload = &packet[19..packet.len() - 18];
    Vector {
        format: FORMAT.into(),
        file: file_name.into(),
        framed,
        file_len: file.len(),
        packet_len: packet.len(),
        primary_header: primary_json(&header.primary),
        secondary_header: SecondaryJson {
            protocol_version: header.protocol_version,
            time_us: header.time.micros,
            counter: Some(header.counter),
        },
        message_type: tc.message_type(),
        message: tc.name().into(),
        payload: tc,
        payload_hex: hex(payload),
        auth_tag_hex: Some(hex(&header.tag)),
        key: Some(KEY_NOTE.into()),
        crc_hex: hex(&packet[packet.len() - 2..]),
    }
}

fn to_json<T: Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap() + "\n"
}

/// Every vector stem the catalogue defines, with whether it is a telecommand.
fn stems() -> Vec<(String, bool)> {
    let mut out = Vec::new();
    for (stem, _) in common::sample_telecommands() {
        out.push((stem.to_string(), true));
    }
    for (stem, _) in common::sample_telemetry() {
        out.push((stem.to_string(), false));
    }
    for stem in FRAMED {
        out.push((format!("{stem}_framed"), stem.starts_with("tc_")));
    }
    out
}

fn regenerate() {
    let dir = vectors_dir();
    fs::create_dir_all(&dir).unwrap();
    let key = AuthKey::test_key();
    let mut buf = vec![0u8; MTU];
    let write = |stem: &str, packet: &[u8], tc: bool| {
        for (name, framed) in [(stem.to_string(), false), (format!("{stem}_framed"), true)] {
            if framed && !FRAMED.contains(&stem) {
                continue;
            }
            let file = if framed {
                framed_file(packet)
            } else {
                packet.to_vec()
            };
            let bin = format!("{name}.bin");
            let json = if tc {
                to_json(&describe_tc(&bin, &file, framed))
            } else {
                to_json(&describe_tm(&bin, &file, framed))
            };
            fs::write(dir.join(&bin), &file).unwrap();
            fs::write(dir.join(format!("{name}.json")), json).unwrap();
        }
    };
    for (i, (stem, tc)) in common::sample_telecommands().into_iter().enumerate() {
        let i = i as u64;
        let time = MissionTime::from_micros(86_400_000_000 + i * 1_500_000);
        let len =
            encode_telecommand(16 + i as u16, time, 1000 + i as u32, &tc, &key, &mut buf).unwrap();
        write(stem, &buf[..len], true);
    }
    for (i, (stem, tm)) in common::sample_telemetry().into_iter().enumerate() {
        let i = i as u64;
        let time = MissionTime::from_micros(90_000_000_000 + i * 250_000);
        let len = encode_telemetry(0x3FF0 + i as u16, time, &tm, &mut buf).unwrap();
        write(stem, &buf[..len], false);
    }
}

fn check_reencode_tm(v: &Vector<Telemetry>, file: &[u8]) {
    let mut buf = vec![0u8; MTU];
    let len = encode_telemetry(
        v.primary_header.sequence_count,
        MissionTime::from_micros(v.secondary_header.time_us),
        &v.payload,
        &mut buf,
    )
    .unwrap();
    let again = if v.framed {
        framed_file(&buf[..len])
    } else {
        buf[..len].to_vec()
    };
    assert_eq!(again, file, "{}: re-encoding differs", v.file);
}

fn check_reencode_tc(v: &Vector<Telecommand>, file: &[u8]) {
    let mut buf = vec![0u8; MTU];
    let len = encode_telecommand(
        v.primary_header.sequence_count,
        MissionTime::from_micros(v.secondary_header.time_us),
        v.secondary_header.counter.unwrap(),
        &v.payload,
        &AuthKey::test_key(),
        &mut buf,
    )
    .unwrap();
    let again = if v.framed {
        framed_file(&buf[..len])
    } else {
        buf[..len].to_vec()
    };
    assert_eq!(again, file, "{}: re-encoding differs", v.file);
}

#[test]
fn every_vector_decodes_to_its_json_and_reencodes_byte_for_byte() {
    if std::env::var_os("REGENERATE_VECTORS").is_some() {
        regenerate();
    }
    let dir = vectors_dir();
    let mut checked = 0;
    for (stem, tc) in stems() {
        let bin = format!("{stem}.bin");
        let file = fs::read(dir.join(&bin)).unwrap_or_else(|e| panic!("{bin}: {e}"));
        let json = fs::read_to_string(dir.join(format!("{stem}.json"))).unwrap();
        let framed = stem.ends_with("_framed");
        if tc {
            let described = describe_tc(&bin, &file, framed);
            assert_eq!(
                to_json(&described),
                json,
                "{stem}: decoded values differ from JSON"
            );
            let from_json: Vector<Telecommand> = serde_json::from_str(&json).unwrap();
            assert_eq!(from_json.payload, described.payload, "{stem}: payload");
            assert_eq!(from_json.format, FORMAT);
            check_reencode_tc(&from_json, &file);
        } else {
            let described = describe_tm(&bin, &file, framed);
            assert_eq!(
                to_json(&described),
                json,
                "{stem}: decoded values differ from JSON"
            );
            let from_json: Vector<Telemetry> = serde_json::from_str(&json).unwrap();
            assert_eq!(from_json.payload, described.payload, "{stem}: payload");
            assert_eq!(from_json.format, FORMAT);
            check_reencode_tm(&from_json, &file);
        }
        checked += 1;
    }
    let json_files = fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "json")
        })
        .count();
    assert_eq!(
        json_files, checked,
        "every JSON in vectors/ is a checked vector"
    );
}

#[test]
fn vector_header_fields_match_ccsds_bits() {
    // An independent reading of one vector's first six bytes against its JSON.
    let dir = vectors_dir();
    let file = fs::read(dir.join("tc_ping.bin")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.join("tc_ping.json")).unwrap()).unwrap();
    let h = &json["primary_header"];
    let word0 = u16::from_be_bytes([file[0], file[1]]);
    let word1 = u16::from_be_bytes([file[2], file[3]]);
    let word2 = u16::from_be_bytes([file[4], file[5]]);
    assert_eq!(u64::from(word0 >> 13), h["version"].as_u64().unwrap());
    assert_eq!(
        u64::from((word0 >> 12) & 1),
        h["packet_type"].as_u64().unwrap()
    );
    assert_eq!(
        u64::from((word0 >> 11) & 1),
        h["secondary_header_flag"].as_u64().unwrap()
    );
    assert_eq!(u64::from(word0 & 0x7FF), h["apid"].as_u64().unwrap());
    assert_eq!(
        u64::from(word1 >> 14),
        h["sequence_flags"].as_u64().unwrap()
    );
    assert_eq!(
        u64::from(word1 & 0x3FFF),
        h["sequence_count"].as_u64().unwrap()
    );
    assert_eq!(u64::from(word2), h["data_length"].as_u64().unwrap());
    assert_eq!(file.len(), 6 + usize::from(word2) + 1);
}
