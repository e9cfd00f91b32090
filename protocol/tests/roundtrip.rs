//! Every encoder/decoder pair on random valid messages: a random telecommand or telemetry
//! message, with random sequence count, time and counter, is encoded, COBS-framed, fed through
//! the streaming deframer in random-sized pieces, parsed, and must come back equal, with the
//! same header values and within the MTU. The sender's and receiver's sequence bookkeeping is
//! checked on the way.

use proptest::collection::vec as pvec;
use proptest::prelude::*;
use protocol::*;

fn real() -> impl Strategy<Value = f32> {
    prop::num::f32::NORMAL | prop::num::f32::ZERO | prop::num::f32::SUBNORMAL
}

fn pan_tilt() -> impl Strategy<Value = PanTilt> {
    (real(), real()).prop_map(|(pan, tilt)| PanTilt { pan, tilt })
}

fn pose() -> impl Strategy<Value = PlanarPose> {
    (real(), real(), real()).prop_map(|(x, y, heading)| PlanarPose { x, y, heading })
}

fn transform() -> impl Strategy<Value = RigidTransform> {
    (any::<[[u8; 3]; 3]>(), real(), real(), real()).prop_map(|(r, a, b, c)| RigidTransform {
        rotation: r.map(|row| row.map(|v| f32::from(v) / 255.0)),
        translation_m: [a, b, c],
    })
}

fn activity_report() -> impl Strategy<Value = Option<ActivityReport>> {
    let kinds = [
        ActivityKind::Survey,
        ActivityKind::Capture,
        ActivityKind::Localise,
        ActivityKind::Path,
    ];
    let outcomes = [
        ActivityOutcome::Completed,
        ActivityOutcome::Failed,
        ActivityOutcome::Stopped(StopReason::Aborted),
        ActivityOutcome::Stopped(StopReason::HardwareFault),
    ];
    proptest::option::of(
        (
            0usize..4,
            any::<u16>(),
            any::<u32>(),
            0usize..4,
            any::<u32>(),
        )
            .prop_map(move |(k, id, counter, o, sequence)| ActivityReport {
                kind: kinds[k],
                id,
                counter,
                outcome: outcomes[o],
                sequence,
            }),
    )
}

fn bounded<T: core::fmt::Debug, const N: usize>(
    element: impl Strategy<Value = T>,
) -> impl Strategy<Value = heapless::Vec<T, N>> {
    pvec(element, 0..=N).prop_map(|v| v.into_iter().collect())
}

fn telecommand() -> impl Strategy<Value = Telecommand> {
    let calibration = (
        (any::<u16>(), any::<u16>(), real(), real(), real(), real()),
        transform(),
        transform(),
        (real(), real(), real()),
    )
        .prop_map(|((width, height, fx, fy, cx, cy), lr, sl, (a, b, c))| {
            Telecommand::SetCalibration(Calibration {
                camera: CameraIntrinsics {
                    width,
                    height,
                    fx,
                    fy,
                    cx,
                    cy,
                },
                left_from_right: lr,
                site_from_left_at_zero: sl,
                tilt_axis: TiltAxis {
                    direction: [a, b, c],
                    point_m: [c, b, a],
                },
            })
        });
    prop_oneof![
        any::<u32>().prop_map(|token| Telecommand::Ping { token }),
        (
            any::<u16>(),
            bounded((any::<u8>(), any::<u8>(), pan_tilt()).prop_map(
                |(ring, segment, pan_tilt)| SurveyPosition {
                    ring,
                    segment,
                    pan_tilt
                }
            ))
        )
            .prop_map(|(plan_id, positions)| Telecommand::SurveyPlan(SurveyPlan {
                plan_id,
                positions
            })),
        (pan_tilt(), 0u8..3).prop_map(|(pan_tilt, c)| Telecommand::CaptureAt(CaptureAt {
            pan_tilt,
            cameras: [
                CameraSelection::Left,
                CameraSelection::Right,
                CameraSelection::Both
            ][usize::from(c)],
        })),
        calibration,
        (any::<u16>(), any::<u16>(), any::<u16>(), bounded(pose())).prop_map(
            |(path_id, chunk_index, total_chunks, poses)| {
                Telecommand::UploadPathChunk(PathChunk {
                    path_id,
                    chunk_index,
                    total_chunks,
                    poses,
                })
            }
        ),
        any::<u16>().prop_map(|path_id| Telecommand::ExecutePath { path_id }),
        Just(Telecommand::Abort),
        (real(), real(), real(), real(), any::<u8>(), real()).prop_map(|(a, b, c, d, e, f)| {
            Telecommand::SetLimits(SafetyLimits {
                max_deviation_m: a,
                max_heading_error_rad: b,
                max_tether_payout_m: c,
                max_tether_tension_n: d,
                max_lost_fixes: e,
                max_drive_step_m: f,
            })
        }),
        (
            any::<u32>(),
            bounded(
                (any::<u16>(), any::<u16>()).prop_map(|(first, count)| ChunkRange { first, count })
            )
        )
            .prop_map(|(image_id, missing)| Telecommand::RequestRetransmission(
                RetransmissionRequest { image_id, missing }
            )),
        any::<u32>().prop_map(|image_id| Telecommand::AcknowledgeImage { image_id }),
        any::<u32>().prop_map(|period_ms| Telecommand::SetHousekeepingPeriod { period_ms }),
        pose().prop_map(|predicted| Telecommand::LocaliseRover { predicted }),
    ]
}

fn telemetry() -> impl Strategy<Value = Telemetry> {
    let modes = [
        Mode::Idle,
        Mode::Surveying,
        Mode::Capturing,
        Mode::Localising,
        Mode::Driving,
        Mode::Safe,
    ];
    let reasons = [
        RejectReason::BadCrc,
        RejectReason::BadTag,
        RejectReason::Replayed,
        RejectReason::OldCounter,
        RejectReason::WrongMode,
        RejectReason::HardwareFault,
    ];
    let stops = [
        StopReason::Aborted,
        StopReason::Deviation,
        StopReason::TetherTension,
        StopReason::LostFix,
    ];
    let event_value = prop_oneof![
        any::<u32>().prop_map(EventValue::U32),
        any::<i32>().prop_map(EventValue::I32),
        real().prop_map(EventValue::F32),
    ];
    prop_oneof![
        any::<u32>().prop_map(|token| Telemetry::Pong { token }),
        (
            0usize..6,
            pan_tilt(),
            real(),
            real(),
            any::<(u32, u16, u32, u32, u32, u32, u32)>(),
            activity_report(),
        )
            .prop_map(move |(m, encoder, payout, tension, n, last_activity)| {
                Telemetry::Housekeeping(Housekeeping {
                    mode: modes[m],
                    encoder,
                    tether_payout_m: payout,
                    tether_tension_n: tension,
                    free_memory_bytes: n.0,
                    images_stored: n.1,
                    commands_accepted: n.2,
                    commands_rejected: n.3,
                    frames_dropped: n.4,
                    frames_unauthenticated: n.4 / 2,
                    packets_sent: n.5,
                    last_command_counter: n.6,
                    last_activity,
                })
            }),
        (0usize..4, bounded(event_value)).prop_map(|(s, values)| Telemetry::Event(Event {
            severity: [
                Severity::Info,
                Severity::Warning,
                Severity::Error,
                Severity::Critical
            ][s],
            code: EventCode::PathStopped,
            values,
        })),
        (any::<u16>(), any::<u32>(), 0usize..8).prop_map(move |(sequence_count, counter, s)| {
            Telemetry::CommandAck(CommandAck {
                sequence_count,
                counter,
                status: match s {
                    0 => CommandStatus::Accepted,
                    1 => CommandStatus::Completed,
                    k => CommandStatus::Rejected(reasons[k - 2]),
                },
            })
        }),
        (
            any::<(u32, u32, bool, u8, u8)>(),
            pan_tilt(),
            pan_tilt(),
            any::<(u64, u16, u16, u8, bool, u32, u32)>()
        )
            .prop_map(|(a, encoder, commanded, b)| {
                Telemetry::ImageManifest(ImageManifest {
                    image_id: a.0,
                    pair_id: a.1,
                    camera: if a.2 { Camera::Left } else { Camera::Right },
                    ring: a.3,
                    segment: a.4,
                    encoder,
                    commanded,
                    captured_at: MissionTime::from_micros(b.0),
                    width: b.1,
                    height: b.2,
                    bits_per_pixel: b.3,
                    codec: if b.4 {
                        CodecId::Lossless
                    } else {
                        CodecId::Uncompressed
                    },
                    byte_len: b.5,
                    crc32: b.6,
                })
            }),
        (
            any::<u32>(),
            any::<u16>(),
            pvec(any::<u8>(), 0..=IMAGE_CHUNK_LEN)
        )
            .prop_map(|(image_id, chunk_index, data)| {
                Telemetry::ImageChunk(ImageChunk::new(image_id, chunk_index, &data).unwrap())
            }),
        (
            pose(),
            real(),
            real(),
            real(),
            any::<[u8; 6]>(),
            any::<u8>(),
            real()
        )
            .prop_map(|(pose, z_m, pitch, roll, cov, leds_used, residual_m)| {
                Telemetry::PoseFix(PoseFix {
                    pose,
                    z_m,
                    pitch,
                    roll,
                    covariance: cov.map(|c| f32::from(c) * 1e-4),
                    leds_used,
                    residual_m,
                })
            }),
        (any::<(u16, u16, u16)>(), 0usize..6, real(), real()).prop_map(
            move |(ids, s, deviation_m, tether_payout_m)| {
                Telemetry::PathProgress(PathProgress {
                    path_id: ids.0,
                    pose_index: ids.1,
                    total_poses: ids.2,
                    state: match s {
                        0 => PathState::Running,
                        1 => PathState::Completed,
                        k => PathState::Stopped(stops[k - 2]),
                    },
                    deviation_m,
                    tether_payout_m,
                })
            }
        ),
    ]
}

/// Frames `packet`, feeds the frame to `deframer` in pieces of `piece` bytes, returns the
/// single frame that came out.
fn through_the_link(deframer: &mut Deframer, packet: &[u8], piece: usize) -> Vec<u8> {
    let mut framed = vec![0u8; MAX_FRAME_LEN];
    let n = frame_packet(packet, &mut framed).unwrap();
    assert!(n <= max_framed_len(packet.len()));
    let mut frames = Vec::new();
    for part in framed[..n].chunks(piece.max(1)) {
        deframer.feed(part, |e| match e {
            DeframeEvent::Frame(f) => frames.push(f.to_vec()),
            DeframeEvent::Dropped(reason) => panic!("valid frame dropped: {reason:?}"),
        });
    }
    assert_eq!(frames.len(), 1);
    frames.pop().unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn telemetry_survives_encode_frame_deframe_parse(
        messages in pvec(telemetry(), 1..4),
        time in any::<u64>(),
        piece in 1usize..700,
    ) {
        let mut creator = TelemetryCreator::new(AuthKey::test_key().telemetry_key(), 1);
        let mut deframer = Deframer::new();
        let mut gaps = SequenceGapDetector::<16>::new();
        let mut buf = [0u8; MTU];
        for tm in &messages {
            let expected_count = creator.next_sequence_count(tm.apid());
            let len = creator.emit(MissionTime::from_micros(time), tm, &mut buf).unwrap();
            prop_assert!(len <= MTU);
            let frame = through_the_link(&mut deframer, &buf[..len], piece);
            let (header, back) = parse_telemetry(&frame, &AuthKey::test_key().telemetry_key()).unwrap();
            prop_assert_eq!(&back, tm);
            prop_assert_eq!(header.time.micros, time);
            prop_assert_eq!(header.primary.apid, tm.apid());
            prop_assert_eq!(header.primary.sequence_count, expected_count);
            let check = gaps.observe(header.primary.apid, header.primary.sequence_count);
            prop_assert!(matches!(check, SequenceCheck::First | SequenceCheck::InOrder), "{check:?}");
        }
        prop_assert_eq!(deframer.stats().dropped(), 0);
    }

    #[test]
    fn telecommands_survive_encode_frame_deframe_parse(
        messages in pvec(telecommand(), 1..4),
        time in any::<u64>(),
        first_counter in 0u32..u32::MAX - 8,
        piece in 1usize..700,
    ) {
        let key = AuthKey::test_key();
        let mut creator = TelecommandCreator::new(AuthKey::test_key(), first_counter);
        let mut verifier = TelecommandVerifier::new(key);
        let mut deframer = Deframer::new();
        let mut buf = [0u8; MTU];
        for (i, tc) in messages.iter().enumerate() {
            let len = creator.emit(MissionTime::from_micros(time), tc, &mut buf).unwrap();
            prop_assert!(len <= MTU);
            let frame = through_the_link(&mut deframer, &buf[..len], piece);
            let (header, back) = parse_telecommand(&frame, &mut verifier).unwrap();
            prop_assert_eq!(&back, tc);
            prop_assert_eq!(header.counter, first_counter + i as u32);
            prop_assert_eq!(header.primary.sequence_count, i as u16);
            prop_assert_eq!(header.primary.apid, apid::TELECOMMAND);
            prop_assert_eq!(verifier.last_accepted(), Some(header.counter));
        }
    }
}
