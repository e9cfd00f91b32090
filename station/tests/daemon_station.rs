//! The ground station's link logic against a scripted lander speaking the real protocol over a
//! seeded lossy channel: images arrive byte-identical through loss and bit errors, a restarted
//! station resumes from its archive, telecommands are retried until answered and their counters
//! never repeat, and the key never reaches the archive.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Duration;

use protocol::{
    AuthKey, Camera, CodecId, CommandAck, CommandStatus as AckStatus, DeframeEvent, Deframer,
    IMAGE_CHUNK_LEN, ImageChunk, ImageManifest, MAX_FRAME_LEN, MTU, MissionTime, PanTilt,
    RejectReason, Telecommand, TelecommandVerifier, Telemetry, TelemetryCreator, frame_packet,
    image_crc32, parse_telecommand,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use station::archive::{Archive, CommandStatus, ImageState};
use station::daemon::{GroundStation, StationConfig, StationNotice, load_key, write_random_key};

/// One direction of a lossy, byte-framed channel: whole frames are lost with `loss`, bits flip
/// with `ber`, each frame arrives `latency` steps later.
struct Channel {
    rng: ChaCha8Rng,
    loss: f64,
    ber: f64,
    in_flight: VecDeque<(u64, Vec<u8>)>,
    latency: u64,
    up: bool,
}

impl Channel {
    fn new(seed: u64, loss: f64, ber: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            loss,
            ber,
            in_flight: VecDeque::new(),
            latency: 2,
            up: true,
        }
    }

    fn send(&mut self, bytes: &[u8], step: u64) {
        for frame in bytes.split_inclusive(|b| *b == 0) {
            if !self.up || self.rng.r#gen::<f64>() < self.loss {
                continue;
            }
            let mut frame = frame.to_vec();
            for byte in frame.iter_mut() {
                for bit in 0..8 {
                    if self.rng.r#gen::<f64>() < self.ber {
                        *byte ^= 1 << bit;
                    }
                }
            }
            self.in_flight.push_back((step + self.latency, frame));
        }
    }

    fn deliver(&mut self, step: u64) -> Vec<u8> {
        let mut out = Vec::new();
        while self.in_flight.front().is_some_and(|(at, _)| *at <= step) {
            out.extend(self.in_flight.pop_front().unwrap().1);
        }
        out
    }
}

/// A lander reduced to its link contract: announces its images, sends their chunks, resends what
/// the ground asks for, deletes on acknowledgement, and answers every telecommand.
struct ScriptedLander {
    verifier: TelecommandVerifier,
    creator: TelemetryCreator,
    deframer: Deframer<MTU>,
    images: BTreeMap<u32, (ImageManifest, Vec<u8>)>,
    queue: VecDeque<Telemetry>,
    executed: Vec<u32>,
    drop_first_commands: usize,
    time: u64,
}

impl ScriptedLander {
    fn new(key: AuthKey, images: &[(u32, Vec<u8>)]) -> Self {
        let mut lander = Self {
            creator: TelemetryCreator::new(key.telemetry_key(), 1),
            verifier: TelecommandVerifier::new(key),
            deframer: Deframer::new(),
            images: BTreeMap::new(),
            queue: VecDeque::new(),
            executed: Vec::new(),
            drop_first_commands: 0,
            time: 0,
        };
        for (id, bytes) in images {
            let manifest = ImageManifest {
                image_id: *id,
                pair_id: id / 2,
                camera: if id % 2 == 0 {
                    Camera::Left
                } else {
                    Camera::Right
                },
                ring: 0,
                segment: (*id / 2) as u8,
                encoder: PanTilt {
                    pan: 0.1,
                    tilt: 0.4,
                },
                commanded: PanTilt {
                    pan: 0.1,
                    tilt: 0.4,
                },
                captured_at: MissionTime::from_micros(1_000_000),
                width: 100,
                height: (bytes.len() / 100) as u16,
                bits_per_pixel: 8,
                codec: CodecId::Uncompressed,
                byte_len: bytes.len() as u32,
                crc32: image_crc32(bytes),
            };
            lander.images.insert(*id, (manifest, bytes.clone()));
            lander.queue.push_back(Telemetry::ImageManifest(manifest));
            for i in 0..bytes.len().div_ceil(IMAGE_CHUNK_LEN) {
                lander.queue.push_back(Telemetry::ImageChunk(
                    ImageChunk::from_image(*id, bytes, i as u16).unwrap(),
                ));
            }
        }
        lander
    }

    /// Handles uplinked bytes; returns downlink bytes for this step (at most `budget` frames).
    fn step(&mut self, uplink: &[u8], budget: usize) -> Vec<u8> {
        self.time += 10_000;
        let mut packets = Vec::new();
        self.deframer.feed(uplink, |e| {
            if let DeframeEvent::Frame(f) = e {
                packets.push(f.to_vec());
            }
        });
        for packet in packets {
            self.on_packet(&packet);
        }
        let mut out = Vec::new();
        for _ in 0..budget {
            let Some(tm) = self.queue.pop_front() else {
                break;
            };
            let mut packet = [0u8; MTU];
            let n = self
                .creator
                .emit(MissionTime::from_micros(self.time), &tm, &mut packet)
                .unwrap();
            let mut frame = [0u8; MAX_FRAME_LEN];
            let m = frame_packet(&packet[..n], &mut frame).unwrap();
            out.extend_from_slice(&frame[..m]);
        }
        out
    }

    fn on_packet(&mut self, packet: &[u8]) {
        let seq = protocol::SpacePacketReader::new_checked(packet)
            .map(|r| r.sequence_count())
            .unwrap_or(0);
        let (header, tc) = match parse_telecommand(packet, &mut self.verifier) {
            Ok(parsed) => parsed,
            Err(e) => {
                let counter = match e {
                    protocol::Error::ReplayedCounter { counter } => counter,
                    _ => 0,
                };
                self.ack(seq, counter, AckStatus::Rejected(RejectReason::from(e)));
                return;
            }
        };
        if self.drop_first_commands > 0 {
            // Executed, but the answer is lost: the ground must retry and see "replayed".
            self.drop_first_commands -= 1;
            self.executed.push(header.counter);
            return;
        }
        self.executed.push(header.counter);
        let status = match tc {
            Telecommand::RequestRetransmission(r) => match self.images.get(&r.image_id) {
                Some((_, bytes)) => {
                    let bytes = bytes.clone();
                    for range in r.missing {
                        for i in range.indices() {
                            if let Ok(c) = ImageChunk::from_image(r.image_id, &bytes, i) {
                                self.queue.push_front(Telemetry::ImageChunk(c));
                            }
                        }
                    }
                    AckStatus::Accepted
                }
                None => AckStatus::Rejected(RejectReason::UnknownImage),
            },
            Telecommand::AcknowledgeImage { image_id } => match self.images.remove(&image_id) {
                Some(_) => AckStatus::Accepted,
                None => AckStatus::Rejected(RejectReason::UnknownImage),
            },
            _ => AckStatus::Accepted,
        };
        self.ack(seq, header.counter, status);
    }

    fn ack(&mut self, sequence_count: u16, counter: u32, status: AckStatus) {
        self.queue.push_front(Telemetry::CommandAck(CommandAck {
            sequence_count,
            counter,
            status,
        }));
    }

    /// Re-announces every image not yet acknowledged (the lander's ack timeout).
    fn reannounce(&mut self) {
        for (manifest, _) in self.images.values() {
            self.queue.push_back(Telemetry::ImageManifest(*manifest));
        }
    }
}

fn random_images(n: u32, len: usize, seed: u64) -> Vec<(u32, Vec<u8>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|id| (id, (0..len).map(|_| rng.r#gen()).collect()))
        .collect()
}

fn config() -> StationConfig {
    StationConfig {
        command_timeout: Duration::from_millis(200),
        command_attempts: 5,
        nak_idle: Duration::from_millis(150),
        nak_grace: Duration::from_millis(20),
        max_orphan_chunks: 1024,
    }
}

const STEP: Duration = Duration::from_millis(10);

/// Runs station and lander for up to `steps` steps or until `done`; returns the last step.
fn run(
    station: &mut GroundStation,
    lander: &mut ScriptedLander,
    down: &mut Channel,
    up: &mut Channel,
    first_step: u64,
    steps: u64,
    done: impl Fn(&GroundStation, &ScriptedLander) -> bool,
) -> u64 {
    for step in first_step..first_step + steps {
        let now = STEP * step as u32;
        station.receive(&down.deliver(step), now).unwrap();
        station.tick(now).unwrap();
        up.send(&station.take_outgoing(), step);
        let tm = lander.step(&up.deliver(step), 4);
        down.send(&tm, step);
        if step % 100 == 99 {
            lander.reannounce();
        }
        while station.next_notice().is_some() {}
        if done(station, lander) {
            return step;
        }
    }
    first_step + steps
}

/// A second copy of a test's key (keys are not `Clone`; the tests copy their bytes).
fn copy(key: &AuthKey) -> AuthKey {
    AuthKey::new(*key.expose_secret())
}

fn open_station(dir: &Path, key: &AuthKey) -> GroundStation {
    GroundStation::new(
        Archive::open(dir).unwrap(),
        copy(key),
        config(),
        Duration::ZERO,
    )
    .unwrap()
}

fn all_acknowledged(archive: &Archive, n: usize) -> bool {
    let images = archive.images().unwrap();
    images.len() == n && images.iter().all(|i| i.state == ImageState::Acknowledged)
}

#[test]
fn images_arrive_byte_identical_through_ten_percent_loss_and_bit_errors() {
    let dir = tempfile::tempdir().unwrap();
    let key = write_random_key(&dir.path().join("tc.key")).unwrap();
    let images = random_images(6, 30_000, 11);
    let mut lander = ScriptedLander::new(copy(&key), &images);
    let mut station = open_station(&dir.path().join("archive"), &key);
    let mut down = Channel::new(1, 0.10, 1e-5);
    let mut up = Channel::new(2, 0.10, 1e-5);
    let last = run(
        &mut station,
        &mut lander,
        &mut down,
        &mut up,
        0,
        20_000,
        |s, l| l.images.is_empty() && all_acknowledged(s.archive(), 6) && s.commands_pending() == 0,
    );
    let states: Vec<_> = station
        .archive()
        .images()
        .unwrap()
        .into_iter()
        .map(|i| (i.manifest.image_id, i.state))
        .collect();
    assert!(
        last < 20_000,
        "downlink did not finish: lander holds {:?}, archive {states:?}, {} commands pending",
        lander.images.keys().collect::<Vec<_>>(),
        station.commands_pending()
    );
    for (id, bytes) in &images {
        assert_eq!(
            &station.archive().image_bytes(*id).unwrap(),
            bytes,
            "image {id}"
        );
    }
    let stats = station.stats();
    assert!(stats.retransmission_requests > 0 && stats.packets_rejected > 0);
    // Every image byte was counted once as useful payload.
    assert_eq!(stats.image_payload_bytes, 6 * 30_000);
}

#[test]
fn restarted_station_resumes_transfers_and_never_reuses_a_counter() {
    let dir = tempfile::tempdir().unwrap();
    let key = write_random_key(&dir.path().join("tc.key")).unwrap();
    let archive_dir = dir.path().join("archive");
    let images = random_images(4, 25_000, 12);
    let mut lander = ScriptedLander::new(copy(&key), &images);
    let mut down = Channel::new(3, 0.10, 0.0);
    let mut up = Channel::new(4, 0.05, 0.0);
    let mut station = open_station(&archive_dir, &key);
    // Stop the first station after two images are acknowledged, mid-way through the rest.
    let step = run(
        &mut station,
        &mut lander,
        &mut down,
        &mut up,
        0,
        20_000,
        |s, _| {
            s.archive()
                .images()
                .unwrap()
                .iter()
                .filter(|i| i.state == ImageState::Acknowledged)
                .count()
                >= 2
        },
    );
    let before = station.archive().images().unwrap();
    assert!(
        before
            .iter()
            .any(|i| matches!(i.state, ImageState::Receiving { .. }))
    );
    drop(station); // no shutdown step: as a killed process leaves it
    let mut station = open_station(&archive_dir, &key);
    assert!(station.transfers_in_progress() >= 1);
    let rejected_before = lander.executed.len();
    run(
        &mut station,
        &mut lander,
        &mut down,
        &mut up,
        step + 1,
        20_000,
        |s, l| l.images.is_empty() && all_acknowledged(s.archive(), 4) && s.commands_pending() == 0,
    );
    for (id, bytes) in &images {
        assert_eq!(
            &station.archive().image_bytes(*id).unwrap(),
            bytes,
            "image {id}"
        );
    }
    // The lander's verifier accepted every telecommand of the second station: no counter reused.
    assert!(lander.executed.len() > rejected_before);
    assert!(lander.executed.windows(2).all(|w| w[0] < w[1]));
    let commands = station.archive().commands().unwrap();
    assert!(
        commands
            .iter()
            .all(|c| c.reason.as_deref() != Some("Replayed")
                && c.reason.as_deref() != Some("OldCounter"))
    );
}

#[test]
fn unanswered_command_is_retried_and_a_replayed_answer_counts_as_delivered() {
    let dir = tempfile::tempdir().unwrap();
    let key = write_random_key(&dir.path().join("tc.key")).unwrap();
    let mut lander = ScriptedLander::new(copy(&key), &[]);
    lander.drop_first_commands = 1;
    let mut station = open_station(&dir.path().join("archive"), &key);
    let mut down = Channel::new(5, 0.0, 0.0);
    let mut up = Channel::new(6, 0.0, 0.0);
    station
        .send(Telecommand::Ping { token: 7 }, Duration::ZERO)
        .unwrap();
    run(
        &mut station,
        &mut lander,
        &mut down,
        &mut up,
        0,
        500,
        |s, _| s.commands_pending() == 0,
    );
    let record = &station.archive().commands().unwrap()[0];
    assert_eq!(record.status, CommandStatus::Accepted);
    assert_eq!(record.attempts, 2);
    assert_eq!(
        lander.executed,
        vec![record.counter],
        "executed exactly once"
    );
}

#[test]
fn command_to_a_silent_lander_times_out_after_every_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let key = write_random_key(&dir.path().join("tc.key")).unwrap();
    let mut station = open_station(&dir.path().join("archive"), &key);
    let ticket = station.send(Telecommand::Abort, Duration::ZERO).unwrap();
    let mut timed_out = false;
    for step in 0..500u32 {
        station.tick(STEP * step).unwrap();
        while let Some(n) = station.next_notice() {
            timed_out |= matches!(n, StationNotice::CommandTimedOut { ticket: t, kind: "Abort", .. } if t == ticket);
        }
    }
    assert!(timed_out);
    let record = &station.archive().commands().unwrap()[0];
    assert_eq!(
        (record.status, record.attempts),
        (CommandStatus::TimedOut, 5)
    );
    assert_eq!(station.stats().packets_up, 5);
}

#[test]
fn key_bytes_appear_nowhere_in_the_archive() {
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("tc.key");
    let key = write_random_key(&key_file).unwrap();
    assert_eq!(load_key(&key_file).unwrap(), key);
    let hex = std::fs::read_to_string(&key_file).unwrap();
    let raw: Vec<u8> = (0..32)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap())
        .collect();
    let archive_dir = dir.path().join("archive");
    let images = random_images(2, 9_000, 13);
    let mut lander = ScriptedLander::new(copy(&key), &images);
    let mut station = open_station(&archive_dir, &key);
    let mut down = Channel::new(7, 0.05, 0.0);
    let mut up = Channel::new(8, 0.05, 0.0);
    run(
        &mut station,
        &mut lander,
        &mut down,
        &mut up,
        0,
        5_000,
        |s, l| l.images.is_empty() && all_acknowledged(s.archive(), 2) && s.commands_pending() == 0,
    );
    assert!(station.stats().packets_up > 0);
    drop(station);
    let mut files = vec![archive_dir.clone()];
    let mut scanned = 0;
    while let Some(path) = files.pop() {
        if path.is_dir() {
            files.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
            continue;
        }
        let bytes = std::fs::read(&path).unwrap();
        scanned += bytes.len();
        // Any 8-byte window of the key, raw or as hex, would be a leak.
        for window in raw.windows(8) {
            assert!(
                !bytes.windows(8).any(|w| w == window),
                "{} holds key bytes",
                path.display()
            );
        }
        let text = String::from_utf8_lossy(&bytes).to_lowercase();
        assert!(
            !text.contains(&hex[..16]),
            "{} holds the hex key",
            path.display()
        );
    }
    assert!(
        scanned > 18_000,
        "the archive was scanned ({scanned} bytes)"
    );
}

#[test]
fn malformed_key_file_is_refused_without_echoing_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.key");
    std::fs::write(&path, "secretsecretsecret").unwrap();
    let err = load_key(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.key") && err.contains("64 hex digits"),
        "{err}"
    );
    assert!(!err.contains("secret"), "{err}");
}
