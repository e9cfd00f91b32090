//! The golden vectors' JSON form and how a packet is described in it: shared by the test
//! that checks the vectors (`golden_vectors.rs`) and the generator that writes them
//! (`examples/generate_vectors.rs`), so the test never writes what it checks.
#![allow(dead_code)]

use std::path::PathBuf;

use protocol::*;
use serde::{Deserialize, Serialize};

use crate::common;

pub const FORMAT: &str = "robust-protocol-vector/1";
pub const KEY_NOTE: &str =
    "telecommand tags use the TEST-ONLY key whose 32 bytes are 0x00, 0x01, ..., 0x1f";
/// The key note of telemetry vectors.
pub const TM_KEY_NOTE: &str = "telemetry tags use the telemetry key derived from the TEST-ONLY key 0x00, 0x01, ..., 0x1f (AuthKey::telemetry_key)";
/// Vectors also written COBS-framed (a 0x00 delimiter after the frame).
pub const FRAMED: [&str; 2] = ["tc_ping", "tm_image_chunk"];

#[derive(Debug, Serialize, Deserialize)]
pub struct PrimaryJson {
    pub version: u8,
    pub packet_type: u8,
    pub packet_type_name: String,
    pub secondary_header_flag: u8,
    pub apid: u16,
    pub sequence_flags: u8,
    pub sequence_count: u16,
    pub data_length: u16,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct SecondaryJson {
    pub protocol_version: u8,
    pub time_us: u64,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub counter: Option<u32>,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Vector<P> {
    pub format: String,
    pub file: String,
    pub framed: bool,
    pub file_len: usize,
    pub packet_len: usize,
    pub primary_header: PrimaryJson,
    pub secondary_header: SecondaryJson,
    pub message_type: u8,
    pub message: String,
    pub payload: P,
    pub payload_hex: String,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub auth_tag_hex: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub key: Option<String>,
    pub crc_hex: String,
}

pub fn vectors_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vectors")
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn primary_json(p: &PrimaryHeader) -> PrimaryJson {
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
pub fn packet_of(file: &[u8], framed: bool) -> Vec<u8> {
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

pub fn framed_file(packet: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; MAX_FRAME_LEN];
    let n = frame_packet(packet, &mut out).unwrap();
    out.truncate(n);
    out
}

pub fn describe_tm(file_name: &str, file: &[u8], framed: bool) -> Vector<Telemetry> {
    let packet = packet_of(file, framed);
    let (header, tm) = parse_telemetry(&packet, &AuthKey::test_key().telemetry_key()).unwrap();
    let payload = &packet[19..packet.len() - 18];
    let tag = &packet[packet.len() - 18..packet.len() - 2];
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
        message_type: tm.message_type(),
        message: tm.name().into(),
        payload: tm,
        payload_hex: hex(payload),
        auth_tag_hex: Some(hex(tag)),
        key: Some(TM_KEY_NOTE.into()),
        crc_hex: hex(&packet[packet.len() - 2..]),
    }
}

pub fn describe_tc(file_name: &str, file: &[u8], framed: bool) -> Vector<Telecommand> {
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

pub fn to_json<T: Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap() + "\n"
}

/// Every vector stem the catalogue defines, with whether it is a telecommand.
pub fn stems() -> Vec<(String, bool)> {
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
