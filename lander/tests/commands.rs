//! Telecommand handling: authentication, anti-replay, validation, acknowledgement, at-most-once
//! execution, and that no input whatever panics the lander or changes its state.

mod common;

use common::*;
use hal::Instant;
use lander::Lander;
use protocol::{
    AuthKey, CommandStatus, Mode, PanTilt, PlanarPose, RejectReason, SurveyPlan, SurveyPosition,
    Telecommand, TelecommandCreator, frame_packet,
};

fn setup() -> (Shared, Hw, Ground) {
    rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20)
}

fn poll_once(lander: &mut Lander<'_>, hw: &mut Hw, world: &Shared, ground: &mut Ground) {
    run(lander, hw, world, ground, 10, 1, |_, _| false);
}

fn last_status(ground: &Ground) -> CommandStatus {
    ground.acks().last().expect("an ack").status
}

#[test]
fn ping_is_accepted_and_answered() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    ground.send(
        &mut hw.link,
        &Telecommand::Ping { token: 77 },
        Instant::from_micros(0),
    );
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(last_status(&ground), CommandStatus::Accepted);
    assert!(
        ground
            .telemetry
            .iter()
            .any(|t| matches!(t, protocol::Telemetry::Pong { token: 77 }))
    );
    assert_eq!(ground.acks()[0].counter, 1);
}

#[test]
fn rejects_bad_tag_replayed_and_old_counters() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let now = Instant::from_micros(0);

    // Wrong key.
    let mut intruder = TelecommandCreator::new(AuthKey::new([7; 32]), 100);
    let mut packet = [0u8; protocol::MTU];
    let n = intruder
        .emit(
            protocol::MissionTime::default(),
            &Telecommand::Abort,
            &mut packet,
        )
        .unwrap();
    let mut framed = vec![0u8; protocol::MAX_FRAME_LEN];
    let m = frame_packet(&packet[..n], &mut framed).unwrap();
    hw.link.up.extend(&framed[..m]);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    // A wrong key's frame is dropped unanswered (issue 16 item 3) and counted.
    assert!(ground.acks().is_empty(), "{:?}", ground.acks());

    // A valid command (counter 1), then the same bytes again, then an older counter.
    let first = ground.frame(&Telecommand::Ping { token: 1 }, now);
    let _second = ground.frame(&Telecommand::Ping { token: 2 }, now); // counter 2, never sent
    let third = ground.frame(&Telecommand::Ping { token: 3 }, now); // counter 3
    hw.link.up.extend(&third);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(last_status(&ground), CommandStatus::Accepted);
    hw.link.up.extend(&third);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(
        last_status(&ground),
        CommandStatus::Rejected(RejectReason::Replayed)
    );
    hw.link.up.extend(&first);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(
        last_status(&ground),
        CommandStatus::Rejected(RejectReason::OldCounter)
    );
    let pongs = ground
        .telemetry
        .iter()
        .filter(|t| matches!(t, protocol::Telemetry::Pong { .. }))
        .count();
    assert_eq!(pongs, 1, "only the fresh command ran");
    assert_eq!(lander.command_counts(), (1, 2));
}

#[test]
fn validation_rejects_with_specific_reasons_and_keeps_state() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let now = Instant::from_micros(0);
    let plan = |pan: f32, n: usize| {
        let mut positions = heapless::Vec::new();
        for i in 0..n {
            positions
                .push(SurveyPosition {
                    ring: 0,
                    segment: i as u8,
                    pan_tilt: PanTilt { pan, tilt: 0.3 },
                })
                .unwrap();
        }
        Telecommand::SurveyPlan(SurveyPlan {
            plan_id: 1,
            positions,
        })
    };
    let cases: Vec<(Telecommand, RejectReason)> = vec![
        // Pan outside the unit's limits.
        (plan(3.5, 1), RejectReason::InvalidParameter),
        // Localisation before any calibration.
        (
            Telecommand::LocaliseRover {
                predicted: PlanarPose {
                    x: 5.0,
                    y: 0.0,
                    heading: 0.0,
                },
            },
            RejectReason::NotCalibrated,
        ),
        // Executing a path never uploaded.
        (
            Telecommand::ExecutePath { path_id: 9 },
            RejectReason::PathIncomplete,
        ),
        // A second path chunk without the first.
        (
            Telecommand::UploadPathChunk(protocol::PathChunk {
                path_id: 4,
                chunk_index: 1,
                total_chunks: 2,
                poses: heapless::Vec::new(),
            }),
            RejectReason::PathIncomplete,
        ),
        // A pose past the site (and the tether).
        (
            Telecommand::UploadPathChunk(protocol::PathChunk {
                path_id: 4,
                chunk_index: 0,
                total_chunks: 1,
                poses: heapless::Vec::from_slice(&[PlanarPose {
                    x: 50.0,
                    y: 0.0,
                    heading: 0.0,
                }])
                .unwrap(),
            }),
            RejectReason::InvalidParameter,
        ),
        // NaN limits.
        (
            Telecommand::SetLimits(protocol::SafetyLimits {
                max_deviation_m: f32::NAN,
                ..lander::config::DEFAULT_LIMITS
            }),
            RejectReason::InvalidParameter,
        ),
        (
            Telecommand::AcknowledgeImage { image_id: 42 },
            RejectReason::UnknownImage,
        ),
        (
            Telecommand::SetHousekeepingPeriod { period_ms: 5 },
            RejectReason::InvalidParameter,
        ),
    ];
    for (tc, reason) in &cases {
        ground.send(&mut hw.link, tc, now);
        poll_once(&mut lander, &mut hw, &world, &mut ground);
        assert_eq!(
            last_status(&ground),
            CommandStatus::Rejected(*reason),
            "{tc:?}"
        );
        assert_eq!(lander.mode(), Mode::Idle);
    }
    assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    // A plan bigger than the memory: 200 positions × 2 images × 6 KiB raw > 1 MB? Use a
    // small memory instead.
    hw.memory.capacity = 10_000;
    ground.send(&mut hw.link, &plan(0.0, 2), now);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(
        last_status(&ground),
        CommandStatus::Rejected(RejectReason::InvalidParameter)
    );
    assert_eq!(world.borrow().frames.len(), 0, "nothing was captured");
}

#[test]
fn abort_returns_to_idle_from_a_survey_and_stops_it() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let mut positions = heapless::Vec::new();
    for i in 0..5 {
        positions
            .push(SurveyPosition {
                ring: 0,
                segment: i,
                pan_tilt: PanTilt {
                    pan: 0.5 * f32::from(i),
                    tilt: 0.3,
                },
            })
            .unwrap();
    }
    let now = Instant::from_micros(0);
    ground.send(
        &mut hw.link,
        &Telecommand::SurveyPlan(SurveyPlan {
            plan_id: 3,
            positions,
        }),
        now,
    );
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(lander.mode(), Mode::Surveying);
    // A second survey while one runs is refused.
    ground.send(
        &mut hw.link,
        &Telecommand::SurveyPlan(SurveyPlan {
            plan_id: 4,
            positions: heapless::Vec::new(),
        }),
        now,
    );
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(
        last_status(&ground),
        CommandStatus::Rejected(RejectReason::WrongMode)
    );
    ground.send(&mut hw.link, &Telecommand::Abort, now);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(lander.mode(), Mode::Idle);
    let frames = world.borrow().frames.len();
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        100,
        200,
        |_, _| false,
    );
    assert_eq!(
        world.borrow().frames.len(),
        frames,
        "no capture after abort"
    );
}

#[test]
fn no_malformed_or_mutated_telecommand_panics_or_changes_state() {
    let (world, mut hw, mut ground) = setup();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let now = Instant::from_micros(0);
    let valid = ground.frame(
        &Telecommand::SetLimits(protocol::SafetyLimits {
            max_deviation_m: 0.5,
            ..lander::config::DEFAULT_LIMITS
        }),
        now,
    );
    let mut rng = Rng(99);
    for i in 0..20_000 {
        let mut bytes: Vec<u8> = if i % 2 == 0 {
            // Random garbage of random length.
            let len = (rng.next_u64() % 300) as usize;
            (0..len).map(|_| rng.next_u64() as u8).collect()
        } else {
            // The valid frame with 1–4 random byte changes (never a valid tag).
            let mut f = valid.clone();
            for _ in 0..1 + rng.next_u64() % 4 {
                let k = (rng.next_u64() as usize) % (f.len() - 1);
                f[k] ^= 1 + (rng.next_u64() % 255) as u8;
            }
            f
        };
        bytes.push(0);
        hw.link.up.extend(bytes);
        if i % 50 == 0 {
            poll_once(&mut lander, &mut hw, &world, &mut ground);
        }
    }
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        400,
        |_, _| false,
    );
    assert_eq!(lander.mode(), Mode::Idle);
    assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    assert_eq!(lander.command_counts().0, 0, "nothing was accepted");
    assert!(
        ground
            .acks()
            .iter()
            .all(|a| matches!(a.status, CommandStatus::Rejected(_))),
        "every answer is a NAK"
    );
    // The real command still works afterwards.
    hw.link.up.extend(&valid);
    poll_once(&mut lander, &mut hw, &world, &mut ground);
    assert_eq!(lander.config().limits.max_deviation_m, 0.5);
}
