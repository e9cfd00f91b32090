//! Every decoder on bad input: 100,000 random and mutated frames per run (40,000 random byte
//! strings, 40,000 mutated packets, 20,000 mutated byte streams), fed to the primary header
//! reader, both packet parsers, the COBS decoder and the streaming deframer. None may panic;
//! every rejection is a typed `Error`; anything accepted must be a canonical packet (re-encoding
//! the decoded values gives back the same bytes), so no mutation slips through as a different
//! valid reading of the same bytes.
//!
//! Mutated packets are resealed (length field, tag and CRC recomputed) half of the time so that
//! the checks behind the CRC and the tag (header fields, counter, payload decoder) see the
//! mutations too.

mod common;

use proptest::prelude::*;
use protocol::packet::PACKET_CRC;
use protocol::*;

const RANDOM_CASES: u32 = 40_000;
const MUTATED_CASES: u32 = 40_000;
const STREAM_CASES: u32 = 20_000;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A valid packet of the catalogue, and whether it is a telecommand.
fn pool() -> &'static [(Vec<u8>, bool)] {
    static POOL: std::sync::OnceLock<Vec<(Vec<u8>, bool)>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        let key = AuthKey::test_key();
        let mut out = Vec::new();
        let mut buf = [0u8; MTU];
        let time = MissionTime::from_micros(777_000);
        let tcs = common::sample_telecommands().into_iter().map(|(_, m)| m);
        for (i, tc) in tcs.chain(common::largest_telecommands()).enumerate() {
            let n = encode_telecommand(i as u16, time, 10 + i as u32, &tc, &key, &mut buf).unwrap();
            out.push((buf[..n].to_vec(), true));
        }
        let tms = common::sample_telemetry().into_iter().map(|(_, m)| m);
        for (i, tm) in tms.chain(common::largest_telemetry()).enumerate() {
            let n = encode_telemetry(
                i as u16,
                time,
                1,
                &tm,
                &AuthKey::test_key().telemetry_key(),
                &mut buf,
            )
            .unwrap();
            out.push((buf[..n].to_vec(), false));
        }
        out
    })
}

#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize, u8),
    /// A continuation byte in front of a byte: the overlong-varint forgery.
    Overlong(usize),
    SetByte(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Truncate(usize),
    Duplicate(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::FlipBit(p, b)),
        any::<usize>().prop_map(Mutation::Overlong),
        (any::<usize>(), any::<u8>()).prop_map(|(p, v)| Mutation::SetByte(p, v)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, v)| Mutation::Insert(p, v)),
        any::<usize>().prop_map(Mutation::Delete),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), 1usize..64).prop_map(|(p, n)| Mutation::Duplicate(p, n)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let len = bytes.len().max(1);
    match *m {
        Mutation::FlipBit(p, b) => {
            if let Some(x) = bytes.get_mut(p % len) {
                *x ^= 1 << b;
            }
        }
        Mutation::Overlong(p) => {
            let at = p % len;
            if let Some(x) = bytes.get_mut(at) {
                *x |= 0x80;
                bytes.insert(at + 1, 0x00);
            }
        }
        Mutation::SetByte(p, v) => {
            if let Some(x) = bytes.get_mut(p % len) {
                *x = v;
            }
        }
        Mutation::Insert(p, v) => bytes.insert(p % (bytes.len() + 1), v),
        Mutation::Delete(p) => {
            if !bytes.is_empty() {
                bytes.remove(p % len);
            }
        }
        Mutation::Truncate(p) => bytes.truncate(p % len),
        Mutation::Duplicate(p, n) => {
            let start = p % len;
            let end = (start + n).min(bytes.len());
            let copy: Vec<u8> = bytes.get(start..end).unwrap_or_default().to_vec();
            bytes.extend_from_slice(&copy);
        }
    }
}

/// Recomputes length field, tag (telecommands) and CRC where the packet is long enough.
fn reseal(packet: &mut [u8], telecommand: bool) {
    let n = packet.len();
    if n < 8 {
        return;
    }
    let data_length = (n - 7) as u16;
    packet[4..6].copy_from_slice(&data_length.to_be_bytes());
    if telecommand && n >= 6 + 13 + 16 + 2 {
        let tag = AuthKey::test_key().tag(&packet[..n - 18]).unwrap();
        packet[n - 18..n - 2].copy_from_slice(&tag);
    }
    let crc = PACKET_CRC.checksum(&packet[..n - 2]);
    packet[n - 2..].copy_from_slice(&crc.to_be_bytes());
}

/// Feeds `bytes` to every decoder; panics (fails) only if an accepted packet is not canonical.
fn feed_every_decoder(bytes: &[u8]) {
    if let Ok(reader) = SpacePacketReader::new_checked(bytes) {
        assert!(reader.packet().len() <= bytes.len());
        assert_eq!(reader.data_field().len() + 6, reader.packet().len());
    }
    let mut buf = [0u8; MTU];
    match parse_telemetry(bytes, &AuthKey::test_key().telemetry_key()) {
        Ok((h, tm)) => {
            let n = encode_telemetry(
                h.primary.sequence_count,
                h.time,
                1,
                &tm,
                &AuthKey::test_key().telemetry_key(),
                &mut buf,
            )
            .unwrap();
            assert_eq!(&buf[..n], bytes, "accepted telemetry is canonical");
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
    let mut verifier = TelecommandVerifier::new(AuthKey::test_key());
    match parse_telecommand(bytes, &mut verifier) {
        Ok((h, tc)) => {
            let key = AuthKey::test_key();
            let n = encode_telecommand(
                h.primary.sequence_count,
                h.time,
                h.counter,
                &tc,
                &key,
                &mut buf,
            )
            .unwrap();
            assert_eq!(&buf[..n], bytes, "accepted telecommand is canonical");
            assert_eq!(verifier.last_accepted(), Some(h.counter));
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            assert_eq!(
                verifier.last_accepted(),
                None,
                "a rejected TC consumes no counter"
            );
        }
    }
    let mut decoded = [0u8; MAX_FRAME_LEN];
    if let Ok(n) = unframe(bytes, &mut decoded) {
        assert!(n <= bytes.len());
    }
    let mut deframer = Deframer::<MTU>::new();
    let mut frames = Vec::new();
    deframer.feed(bytes, |e| {
        if let DeframeEvent::Frame(f) = e {
            frames.push(f.to_vec());
        }
    });
    let s = deframer.stats();
    let delimiters = bytes.iter().filter(|&&b| b == 0).count() as u32;
    assert_eq!(s.frames as usize, frames.len());
    assert!(s.frames + s.dropped() + s.empty <= delimiters);
}

proptest! {
    #![proptest_config(config(RANDOM_CASES))]
    #[test]
    fn random_bytes_are_rejected_without_panic(bytes in prop::collection::vec(any::<u8>(), 0..=MTU + 64)) {
        feed_every_decoder(&bytes);
    }
}

proptest! {
    #![proptest_config(config(MUTATED_CASES))]
    #[test]
    fn mutated_packets_are_rejected_or_canonical(
        base in 0usize..1000,
        mutations in prop::collection::vec(mutation(), 1..6),
        resealed in any::<bool>(),
        framed in any::<bool>(),
    ) {
        let (packet, tc) = &pool()[base % pool().len()];
        let mut bytes = packet.clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        if resealed {
            reseal(&mut bytes, *tc);
        }
        if framed {
            let mut out = vec![0u8; max_framed_len(bytes.len())];
            let n = frame_packet(&bytes, &mut out).unwrap();
            out.truncate(n);
            bytes = out;
        }
        feed_every_decoder(&bytes);
    }
}

proptest! {
    #![proptest_config(config(STREAM_CASES))]
    #[test]
    fn deframer_resynchronises_after_garbage(
        picks in prop::collection::vec(0usize..1000, 1..5),
        garbage in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..300), 1..5),
    ) {
        // Garbage (which may contain zeros), a delimiter, then a good frame, repeatedly: every
        // good packet must come out intact, in order.
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for (i, pick) in picks.iter().enumerate() {
            let (packet, _) = &pool()[pick % pool().len()];
            stream.extend_from_slice(&garbage[i % garbage.len()]);
            stream.push(0);
            let mut out = vec![0u8; MAX_FRAME_LEN];
            let n = frame_packet(packet, &mut out).unwrap();
            stream.extend_from_slice(&out[..n]);
            sent.push(packet.clone());
        }
        let mut deframer = Deframer::<MTU>::new();
        let mut received = Vec::new();
        deframer.feed(&stream, |e| {
            if let DeframeEvent::Frame(f) = e {
                received.push(f.to_vec());
            }
        });
        let mut wanted = sent.iter().peekable();
        for frame in &received {
            if wanted.peek().is_some_and(|w| *w == frame) {
                wanted.next();
            }
        }
        prop_assert!(wanted.peek().is_none(), "a good frame after garbage was lost");
        for frame in &received {
            feed_every_decoder(frame);
        }
    }
}

proptest! {
    #![proptest_config(config(2_000))]
    #[test]
    fn chunk_bookkeeping_takes_any_index(count in 0u16..=4096, marks in prop::collection::vec(any::<u16>(), 0..300)) {
        match ChunkBitmap::new(count) {
            Ok(mut bitmap) => {
                for m in &marks {
                    let r = bitmap.mark(*m);
                    prop_assert_eq!(r.is_ok(), *m < count);
                }
                let missing: u32 = bitmap.missing_ranges::<4096>().iter().map(|r| u32::from(r.count)).sum();
                prop_assert_eq!(missing + u32::from(bitmap.received()), u32::from(count));
            }
            Err(e) => prop_assert!(usize::from(count) > MAX_IMAGE_CHUNKS, "{e}"),
        }
    }
}
