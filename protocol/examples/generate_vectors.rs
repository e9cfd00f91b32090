//! Writes the golden vectors of `protocol/tests/vectors/` (after a deliberate wire change, with
//! `PROTOCOL_VERSION` bumped); `tests/golden_vectors.rs` checks them and never writes them:
//!
//! ```text
//! cargo run --release -p protocol --example generate_vectors
//! ```

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/vector_format/mod.rs"]
mod vector_format;

use std::fs;

use protocol::*;
use vector_format::*;

fn main() {
    regenerate();
    println!("vectors written to {}", vectors_dir().display());
}

/// Writes every vector and its JSON.
pub fn regenerate() {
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
        let len = encode_telemetry(
            0x3FF0 + i as u16,
            time,
            2000 + i as u32,
            &tm,
            &key.telemetry_key(),
            &mut buf,
        )
        .unwrap();
        write(stem, &buf[..len], false);
    }
}
