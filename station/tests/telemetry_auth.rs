//! The station's telemetry gate (issue 16, item 8): forged telemetry (no key, or another key)
//! changes nothing: it completes no image, answers no telecommand and moves no counter; an
//! authentic packet replayed is refused, one the link reordered within the window is accepted
//! once; a restarted station still refuses what it accepted before; and the command counter's
//! total resync is capped (review B3).

use std::path::Path;
use std::time::Duration;

use protocol::{
    AuthKey, Camera, CodecId, CommandAck, CommandStatus, Housekeeping, IMAGE_CHUNK_LEN, ImageChunk,
    ImageManifest, KEY_LEN, MAX_FRAME_LEN, MTU, MissionTime, Mode, PanTilt, Telecommand, Telemetry,
    TelemetryCreator, frame_packet, image_crc32,
};
use station::archive::{Archive, MAX_COUNTER_RESYNC, MAX_COUNTER_RESYNC_TOTAL};
use station::daemon::{GroundStation, StationConfig};

const KEY: [u8; KEY_LEN] = [0x21; KEY_LEN];

fn station(dir: &Path) -> GroundStation {
    GroundStation::new(
        Archive::open(dir).unwrap(),
        AuthKey::new(KEY),
        StationConfig::default(),
        Duration::ZERO,
    )
    .unwrap()
}

/// Frames `tm` from `creator`.
fn framed(creator: &mut TelemetryCreator, tm: &Telemetry) -> Vec<u8> {
    let mut packet = [0u8; MTU];
    let n = creator
        .emit(MissionTime::from_micros(5_000_000), tm, &mut packet)
        .unwrap();
    let mut out = vec![0u8; MAX_FRAME_LEN];
    let m = frame_packet(&packet[..n], &mut out).unwrap();
    out.truncate(m);
    out
}

fn housekeeping(last_command_counter: u32) -> Telemetry {
    Telemetry::Housekeeping(Housekeeping {
        mode: Mode::Idle,
        encoder: PanTilt::default(),
        tether_payout_m: 0.0,
        tether_tension_n: 0.0,
        free_memory_bytes: 1 << 20,
        images_stored: 0,
        commands_accepted: 0,
        commands_rejected: 0,
        frames_dropped: 0,
        frames_unauthenticated: 0,
        packets_sent: 0,
        last_command_counter,
        last_activity: None,
    })
}

/// The counter the station's next telecommand carries (sends a ping and reads it back).
fn next_counter(station: &mut GroundStation) -> u32 {
    station
        .send(Telecommand::Ping { token: 0 }, Duration::ZERO)
        .unwrap();
    station
        .archive()
        .commands()
        .unwrap()
        .last()
        .unwrap()
        .counter
}

fn image(id: u32, bytes: &[u8]) -> (Telemetry, Vec<Telemetry>) {
    let manifest = ImageManifest {
        image_id: id,
        pair_id: 1,
        camera: Camera::Left,
        ring: 0,
        segment: 0,
        encoder: PanTilt::default(),
        commanded: PanTilt::default(),
        captured_at: MissionTime::from_micros(1),
        width: 100,
        height: (bytes.len() / 100) as u16,
        bits_per_pixel: 8,
        codec: CodecId::Uncompressed,
        byte_len: bytes.len() as u32,
        crc32: image_crc32(bytes),
    };
    let chunks = (0..bytes.len().div_ceil(IMAGE_CHUNK_LEN))
        .map(|i| Telemetry::ImageChunk(ImageChunk::from_image(id, bytes, i as u16).unwrap()))
        .collect();
    (Telemetry::ImageManifest(manifest), chunks)
}

#[test]
fn forged_telemetry_completes_no_image_answers_nothing_and_moves_no_counter() {
    let dir = tempfile::tempdir().unwrap();
    let mut station = station(dir.path());
    let first = next_counter(&mut station);
    // Forgers: one who knows the protocol but no key (the telecommand key itself is not the
    // telemetry key), one with another key.
    let mut forgers = [
        TelemetryCreator::new(AuthKey::new(KEY), 1),
        TelemetryCreator::new(AuthKey::new([0x99; KEY_LEN]).telemetry_key(), 1),
    ];
    let bytes: Vec<u8> = (0..5_000u32).map(|i| (i * 7) as u8).collect();
    let (manifest, chunks) = image(3, &bytes);
    let mut sent = 0;
    for forger in &mut forgers {
        let mut stream = vec![
            housekeeping(first + 900),
            manifest.clone(),
            Telemetry::CommandAck(CommandAck {
                sequence_count: 0,
                counter: first,
                status: CommandStatus::Accepted,
            }),
        ];
        stream.extend(chunks.iter().cloned());
        for tm in &stream {
            station
                .receive(&framed(forger, tm), Duration::ZERO)
                .unwrap();
            sent += 1;
        }
    }
    let stats = station.stats();
    assert_eq!(stats.telemetry_forged, sent, "{stats:?}");
    assert_eq!(stats.packets_down, 0);
    assert!(station.archive().images().unwrap().is_empty());
    assert_eq!(
        station.commands_pending(),
        1,
        "the forged ack answered the ping"
    );
    let mut notices = Vec::new();
    while let Some(n) = station.next_notice() {
        notices.push(n);
    }
    assert!(notices.is_empty(), "{notices:?}");
    // The counter goes on from the last one handed out, not from the forged floor.
    assert_eq!(next_counter(&mut station), first + 1);
}

#[test]
fn replayed_telemetry_is_refused_reordered_accepted_once_also_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let mut lander = TelemetryCreator::new(AuthKey::new(KEY).telemetry_key(), 500);
    let packets: Vec<Vec<u8>> = (0..10)
        .map(|i| framed(&mut lander, &Telemetry::Pong { token: i }))
        .collect();
    {
        let mut station = station(dir.path());
        // 0..=9 with 5 held back by the link until after 9.
        for (i, p) in packets.iter().enumerate() {
            if i != 5 {
                station.receive(p, Duration::ZERO).unwrap();
            }
        }
        station.receive(&packets[5], Duration::ZERO).unwrap();
        assert_eq!(station.stats().packets_down, 10);
        // Replays of an old packet and of the newest one.
        station.receive(&packets[3], Duration::ZERO).unwrap();
        station.receive(&packets[9], Duration::ZERO).unwrap();
        assert_eq!(station.stats().telemetry_replayed, 2);
        assert_eq!(station.stats().packets_down, 10);
    }
    // A restarted station resumes from the archived floor: the old packets are refused.
    let mut station = station(dir.path());
    for p in &packets {
        station.receive(p, Duration::ZERO).unwrap();
    }
    assert_eq!(station.stats().telemetry_replayed, 10);
    assert_eq!(station.stats().packets_down, 0);
    let fresh = framed(&mut lander, &Telemetry::Pong { token: 77 });
    station.receive(&fresh, Duration::ZERO).unwrap();
    assert_eq!(station.stats().packets_down, 1);
}

#[test]
fn the_command_counter_resync_is_capped_in_total() {
    let dir = tempfile::tempdir().unwrap();
    let mut archive = Archive::open(dir.path()).unwrap();
    let mut floor = archive.next_command_counter().unwrap();
    // Housekeeping walking the floor forward by the largest allowed jump, again and again.
    let mut raised = 0u64;
    for _ in 0..200 {
        floor += MAX_COUNTER_RESYNC;
        if archive.raise_command_counter(floor).unwrap() {
            raised += u64::from(MAX_COUNTER_RESYNC);
        }
    }
    // 65,536 / 1024 = 64 jumps are taken, then no more (measured: 64).
    assert_eq!(raised, u64::from(MAX_COUNTER_RESYNC_TOTAL));
    let next = archive.next_command_counter().unwrap();
    assert_eq!(u64::from(next), 1 + raised + 1);
}
