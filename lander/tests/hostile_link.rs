//! A hostile uplink (issue 16, item 3): frames that fail authentication are dropped and counted,
//! never answered, so a flood of them at the full uplink rate cannot crowd real
//! acknowledgements, events and fixes out of the 48-slot downlink queue. Authentic but stale
//! copies (a recorded frame replayed) are answered at most `STALE_NAKS_PER_POLL` times a poll.
//!
//! Each scenario runs twice on identical simulated hardware: once on a clean link, once with
//! the uplink filled to the lander's whole receive budget every poll with garbage, forged frames
//! (wrong key), damaged copies of real frames and replays. Every event, fix and acknowledgement
//! of the clean run must arrive in the flooded run in the same poll.

mod common;

use common::*;
use hal::{ImageFormat, Instant};
use lander::Lander;
use lander::config::RX_BYTES_PER_POLL;
use protocol::{
    AuthKey, CommandStatus, EventCode, MissionTime, PanTilt, PlanarPose, RejectReason, SurveyPlan,
    SurveyPosition, Telecommand, TelecommandCreator, Telemetry, frame_packet,
};

/// What a flood may put on the uplink.
#[derive(Clone, Copy, PartialEq)]
enum Flood {
    None,
    Hostile,
}

/// Every event, fix and acknowledgement, with the poll it arrived in; and the last
/// housekeeping sample.
#[derive(Debug, Default)]
struct Received {
    timeline: Vec<(usize, String)>,
    stale_naks: usize,
    unauthenticated_events: usize,
    last_housekeeping: Option<protocol::Housekeeping>,
    /// Telecommands accepted and rejected.
    counts: (u32, u32),
}

/// Builds the flood for one poll: `room` bytes of frames that each end in a delimiter.
struct Attacker {
    rng: Rng,
    intruder: TelecommandCreator,
    recorded: Vec<Vec<u8>>,
    /// Frames injected that COBS-decode to a packet (each must count as unauthenticated).
    packets: u32,
    /// Replayed authentic frames injected.
    replays: u32,
}

impl Attacker {
    fn new() -> Self {
        Self {
            rng: Rng(0xbad_5eed),
            intruder: TelecommandCreator::new(AuthKey::new([0x5a; 32]), 1),
            recorded: Vec::new(),
            packets: 0,
            replays: 0,
        }
    }

    fn framed(packet: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; protocol::MAX_FRAME_LEN];
        let n = frame_packet(packet, &mut out).unwrap();
        out.truncate(n);
        out
    }

    /// One frame of the flood, at most `room` bytes.
    fn frame(&mut self, room: usize) -> Option<Vec<u8>> {
        let kind = self.rng.next_u64() % 4;
        let (frame, replay) = match kind {
            // A forged telecommand: a well-formed packet with a wrong key's tag.
            0 => {
                let tc = match self.rng.next_u64() % 3 {
                    0 => Telecommand::Abort,
                    1 => Telecommand::AcknowledgeImage { image_id: 1 },
                    _ => Telecommand::Ping { token: 9 },
                };
                let mut packet = [0u8; protocol::MTU];
                let n = self
                    .intruder
                    .emit(MissionTime::default(), &tc, &mut packet)
                    .unwrap();
                (Self::framed(&packet[..n]), false)
            }
            // A recorded real frame with one byte changed (fails the CRC or the tag).
            1 if !self.recorded.is_empty() => {
                let i = (self.rng.next_u64() as usize) % self.recorded.len();
                let mut packet = decode(&self.recorded[i]);
                let k = (self.rng.next_u64() as usize) % packet.len();
                packet[k] ^= 1 << (self.rng.next_u64() % 8);
                (Self::framed(&packet), false)
            }
            // A recorded real frame replayed as it was.
            2 if !self.recorded.is_empty() => {
                let i = (self.rng.next_u64() as usize) % self.recorded.len();
                (self.recorded[i].clone(), true)
            }
            // Random bytes as a packet of 1..40 bytes (the 2-byte frames of the issue).
            _ => {
                let len = 1 + (self.rng.next_u64() % 40) as usize;
                let packet: Vec<u8> = (0..len).map(|_| self.rng.next_u64() as u8).collect();
                (Self::framed(&packet), false)
            }
        };
        if frame.len() > room {
            return None;
        }
        if replay {
            self.replays += 1;
        } else {
            self.packets += 1;
        }
        Some(frame)
    }

    /// Fills the uplink up to the lander's receive budget for one poll.
    fn flood(&mut self, up: &mut std::collections::VecDeque<u8>) {
        // The real frames of this poll are recorded for replays later.
        let pending: Vec<u8> = up.iter().copied().collect();
        for f in pending.split_inclusive(|&b| b == 0) {
            if f.last() == Some(&0) && f.len() > 2 {
                self.recorded.push(f.to_vec());
            }
        }
        for _ in 0..10_000 {
            let room = RX_BYTES_PER_POLL.saturating_sub(up.len());
            if room < 3 {
                break;
            }
            match self.frame(room) {
                Some(f) => up.extend(f),
                None => {
                    // Fill the rest with the smallest frames: one byte and a delimiter.
                    while RX_BYTES_PER_POLL - up.len() >= 2 {
                        up.extend([0x01 + (self.rng.next_u64() % 0xfe) as u8, 0]);
                        self.packets += 1;
                    }
                }
            }
        }
    }
}

/// The packet inside one COBS frame.
fn decode(frame: &[u8]) -> Vec<u8> {
    let mut deframer: protocol::Deframer = protocol::Deframer::new();
    let mut out = Vec::new();
    deframer.feed(frame, |e| {
        if let protocol::DeframeEvent::Frame(p) = e {
            out = p.to_vec();
        }
    });
    out
}

fn survey_plan() -> Telecommand {
    let mut positions = heapless::Vec::new();
    for segment in 0..3u8 {
        positions
            .push(SurveyPosition {
                ring: 0,
                segment,
                pan_tilt: PanTilt {
                    pan: -0.4 + 0.4 * f32::from(segment),
                    tilt: 0.3,
                },
            })
            .unwrap();
    }
    Telecommand::SurveyPlan(SurveyPlan {
        plan_id: 3,
        positions,
    })
}

/// Runs `polls` polls of 10 ms: the ground sends `script`'s command at its poll, reacts to
/// telemetry (acknowledges images, asks for missing chunks), and the attacker floods.
fn scenario(
    format: ImageFormat,
    scratch_len: usize,
    script: &[(usize, Telecommand)],
    polls: usize,
    flood: Flood,
) -> (Received, Attacker) {
    let (world, mut hw, mut ground) = rover_at_5_m(format, 20_000_000, 1 << 20);
    let mut scratch = vec![0u16; scratch_len];
    let mut cfg = config();
    cfg.housekeeping_period = hal::Duration::from_secs(1);
    cfg.localise.search_radius_m = 0.35;
    let mut lander = Lander::boot(
        cfg,
        AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let mut attacker = Attacker::new();
    let mut received = Received::default();
    // The flood runs for `polls`; then 1.5 s more for a housekeeping sample that counts all of it.
    for poll in 0..polls + 150 {
        let now = world.borrow().now;
        for (_, tc) in script.iter().filter(|(at, _)| *at == poll) {
            ground.send(&mut hw.link, tc, now);
        }
        if flood == Flood::Hostile && poll < polls {
            attacker.flood(&mut hw.link.up);
        }
        lander.poll(&mut hw, now);
        assert!(hw.link.up.is_empty(), "the lander reads its whole budget");
        let before = ground.telemetry.len();
        ground.receive(&mut hw.link, now);
        for tm in &ground.telemetry[before..] {
            match tm {
                Telemetry::Event(e) if e.code == EventCode::UnauthenticatedFrames => {
                    received.unauthenticated_events += 1;
                }
                Telemetry::CommandAck(a)
                    if matches!(
                        a.status,
                        CommandStatus::Rejected(RejectReason::Replayed | RejectReason::OldCounter)
                    ) =>
                {
                    received.stale_naks += 1;
                }
                Telemetry::Event(_) | Telemetry::CommandAck(_) | Telemetry::PoseFix(_) => {
                    received.timeline.push((poll, format!("{tm:?}")));
                }
                Telemetry::Housekeeping(h) => received.last_housekeeping = Some(*h),
                _ => {}
            }
        }
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(10);
    }
    received.counts = lander.command_counts();
    (received, attacker)
}

/// Runs a scenario clean and flooded and checks the flood changed nothing but its counters.
fn flood_changes_nothing(
    format: ImageFormat,
    scratch_len: usize,
    script: &[(usize, Telecommand)],
    polls: usize,
    expect: impl Fn(&Received),
) {
    let (clean, _) = scenario(format, scratch_len, script, polls, Flood::None);
    expect(&clean);
    let (flooded, attacker) = scenario(format, scratch_len, script, polls, Flood::Hostile);
    assert!(
        attacker.packets > 1_000,
        "{} flood packets",
        attacker.packets
    );
    // Every event, fix and ack of the clean run, in the same poll, and nothing else.
    for (i, (c, f)) in clean.timeline.iter().zip(&flooded.timeline).enumerate() {
        assert_eq!(c, f, "item {i} of the timeline");
    }
    assert_eq!(clean.timeline.len(), flooded.timeline.len());
    // One rate-limited event for the whole flood (the run is under a minute).
    assert_eq!(clean.unauthenticated_events, 0);
    assert_eq!(flooded.unauthenticated_events, 1);
    // Every unauthenticated packet counted (frames that do not even deframe are the
    // deframer's), none answered; replays answered at most 4 a poll.
    let hk = flooded.last_housekeeping.expect("housekeeping");
    let dropped = hk.frames_unauthenticated + hk.frames_dropped;
    assert!(
        dropped == attacker.packets,
        "{} + {} dropped of {} injected",
        hk.frames_unauthenticated,
        hk.frames_dropped,
        attacker.packets
    );
    assert!(
        flooded.stale_naks <= 4 * polls,
        "{} stale NAKs",
        flooded.stale_naks
    );
    // Every replay is rejected (answered or not), nothing else is.
    assert!(attacker.replays > 0);
    assert_eq!(
        flooded.counts,
        (clean.counts.0, clean.counts.1 + attacker.replays)
    );
}

#[test]
fn a_flood_of_forged_frames_during_a_survey_delays_no_event_or_ack() {
    let script = [
        (0, survey_plan()),
        (50, Telecommand::Ping { token: 1 }),
        (120, Telecommand::Ping { token: 2 }),
        (300, Telecommand::Ping { token: 3 }),
    ];
    flood_changes_nothing(TINY_FORMAT, TINY_FORMAT.pixels(), &script, 600, |clean| {
        let text: Vec<&str> = clean.timeline.iter().map(|(_, t)| t.as_str()).collect();
        assert!(
            text.iter().any(|t| t.contains("SurveyCompleted")),
            "the survey ends within the run: {text:#?}"
        );
        assert!(text.iter().filter(|t| t.contains("ImageDeleted")).count() >= 6);
    });
}

#[test]
fn a_flood_of_forged_frames_during_a_localisation_delays_no_fix() {
    const SENSOR: ImageFormat = ImageFormat {
        width: 1024,
        height: 1024,
        bits: 12,
    };
    let head = true_head();
    let script = [
        (
            0,
            Telecommand::SetCalibration(calibration_of(&head, SENSOR)),
        ),
        (
            1,
            Telecommand::LocaliseRover {
                predicted: PlanarPose {
                    x: 5.1,
                    y: -0.1,
                    heading: 0.3,
                },
            },
        ),
        (20, Telecommand::Ping { token: 4 }),
    ];
    flood_changes_nothing(SENSOR, 4 * 620 * 620, &script, 400, |clean| {
        assert!(
            clean.timeline.iter().any(|(_, t)| t.starts_with("PoseFix")),
            "a fix within the run: {:#?}",
            clean.timeline
        );
    });
}

/// What one poll costs the lander with its whole receive budget full of forged frames (each
/// has a valid CRC, so its tag is computed: the dearest frame to refuse) and of random bytes,
/// against a clean link, on the same lander in the same run. Heavy: run by hand (BENCHMARKS.md,
/// "Hostile link"):
/// `cargo test --release -p lander --test hostile_link -- --ignored --nocapture poll_cost`
#[test]
#[ignore]
fn poll_cost_under_a_flood() {
    let (world, mut hw, _ground) = rover_at_5_m(TINY_FORMAT, 20_000_000, 1 << 20);
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut cfg = config();
    cfg.housekeeping_period = hal::Duration::from_secs(0);
    let mut lander = Lander::boot(
        cfg,
        AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    // Smallest forged telecommands (a ping, 44 bytes framed) back to back, and random bytes.
    let mut intruder = TelecommandCreator::new(AuthKey::new([0x5a; 32]), 1);
    let mut forged = Vec::new();
    while forged.len() + 64 < RX_BYTES_PER_POLL {
        let mut packet = [0u8; protocol::MTU];
        let n = intruder
            .emit(
                MissionTime::default(),
                &Telecommand::Ping { token: 1 },
                &mut packet,
            )
            .unwrap();
        forged.extend(Attacker::framed(&packet[..n]));
    }
    let mut rng = Rng(7);
    let random: Vec<u8> = (0..RX_BYTES_PER_POLL)
        .map(|_| rng.next_u64() as u8)
        .collect();
    let mut median = |fill: &dyn Fn(&mut std::collections::VecDeque<u8>)| {
        let mut times = Vec::new();
        for _ in 0..201 {
            fill(&mut hw.link.up);
            let now = world.borrow().now;
            let t = std::time::Instant::now();
            lander.poll(&mut hw, now);
            times.push(t.elapsed().as_secs_f64() * 1e6);
            hw.link.down.clear();
            hw.link.credit = 1 << 20;
            let mut w = world.borrow_mut();
            w.now = w.now + hal::Duration::from_millis(10);
        }
        times.sort_by(f64::total_cmp);
        times[100]
    };
    let clean = median(&|_| {});
    let forged_us = median(&|up| up.extend(&forged));
    let random_us = median(&|up| up.extend(&random));
    let frames = forged.iter().filter(|&&b| b == 0).count();
    eprintln!(
        "poll median: clean {clean:.1} µs, {frames} forged frames {forged_us:.1} µs ({:.0}×), \
         {} random bytes {random_us:.1} µs ({:.0}×)",
        forged_us / clean,
        random.len(),
        random_us / clean
    );
}
