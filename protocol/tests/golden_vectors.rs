//! Golden vectors: every telecommand and telemetry message on the wire, in
//! `protocol/tests/vectors/`, each `<name>.bin` with a `<name>.json` beside it that states the
//! plain values (header fields, secondary header, payload, tag, CRC, whether COBS-framed).
//!
//! The test decodes every binary and checks (1) that the description it prints from the decoded
//! packet is exactly the JSON file's text, (2) that the payload read from the JSON equals the
//! decoded payload, and (3) that re-encoding from the JSON's values reproduces the binary byte
//! for byte. Telecommands use `AuthKey::test_key()` (bytes 0..=31, test only).
//!
//! Telemetry uses that key's telemetry key. The vectors are written by a separate generator,
//! never by this test; after a deliberate wire change (and a bump of `PROTOCOL_VERSION`):
//!
//! ```text
//! cargo run --release -p protocol --example generate_vectors
//! ```

mod common;
mod vector_format;

use std::fs;

use protocol::*;
use vector_format::*;

fn check_reencode_tm(v: &Vector<Telemetry>, file: &[u8]) {
    let mut buf = vec![0u8; MTU];
    let len = encode_telemetry(
        v.primary_header.sequence_count,
        MissionTime::from_micros(v.secondary_header.time_us),
        v.secondary_header.counter.unwrap(),
        &v.payload,
        &AuthKey::test_key().telemetry_key(),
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
