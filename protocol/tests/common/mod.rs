//! Message catalogue shared by the integration tests and the benchmark: one plausible instance
//! of every telecommand and telemetry variant (the golden vectors) and the largest instance of
//! every variant (the MTU test). Largest means every varint at its widest, every bounded list
//! full and every enum at its last variant.
#![allow(dead_code)]

use protocol::*;

/// Fills a bounded vector to capacity with `f(i)`.
pub fn full<T, const N: usize>(f: impl Fn(usize) -> T) -> heapless::Vec<T, N> {
    let mut v = heapless::Vec::new();
    for i in 0..N {
        let _ = v.push(f(i));
    }
    v
}

pub fn calibration() -> Calibration {
    Calibration {
        camera: CameraIntrinsics {
            width: 1024,
            height: 1024,
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        },
        left_from_right: RigidTransform {
            rotation: [[0.998, 0.0, 0.0628], [0.0, 1.0, 0.0], [-0.0628, 0.0, 0.998]],
            translation_m: [0.5, 0.0, 0.0],
        },
        site_from_left_at_zero: RigidTransform {
            rotation: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
            translation_m: [0.1, 0.25, 1.5],
        },
        tilt_axis: TiltAxis {
            direction: [0.0, 1.0, 0.0],
            point_m: [0.0, 0.0, 1.5],
        },
    }
}

pub fn limits() -> SafetyLimits {
    SafetyLimits {
        max_deviation_m: 0.25,
        max_heading_error_rad: 0.2,
        max_tether_payout_m: 18.5,
        max_tether_tension_n: 40.0,
        max_lost_fixes: 3,
        max_drive_step_m: 1.0,
    }
}

pub fn manifest() -> ImageManifest {
    ImageManifest {
        image_id: 1001,
        pair_id: 500,
        camera: Camera::Right,
        ring: 1,
        segment: 4,
        encoder: PanTilt {
            pan: 0.785,
            tilt: 0.35,
        },
        commanded: PanTilt {
            pan: std::f32::consts::FRAC_PI_4,
            tilt: 0.35,
        },
        captured_at: MissionTime::from_micros(123_456_789),
        width: 1024,
        height: 1024,
        bits_per_pixel: 12,
        codec: CodecId::Lossless,
        byte_len: 700_000,
        crc32: 0xDEAD_BEEF,
    }
}

/// One plausible instance of every telecommand, with its vector file stem.
pub fn sample_telecommands() -> Vec<(&'static str, Telecommand)> {
    let positions = [
        (0u8, 0u8, 0.0f32, 0.35f32),
        (0, 1, 0.4, 0.35),
        (1, 0, 0.0, 0.6),
    ];
    let mut plan = SurveyPlan {
        plan_id: 7,
        positions: heapless::Vec::new(),
    };
    for (ring, segment, pan, tilt) in positions {
        let _ = plan.positions.push(SurveyPosition {
            ring,
            segment,
            pan_tilt: PanTilt { pan, tilt },
        });
    }
    let mut chunk = PathChunk {
        path_id: 3,
        chunk_index: 0,
        total_chunks: 2,
        poses: heapless::Vec::new(),
    };
    for (x, y, heading) in [(2.0, 0.0, 0.0), (3.5, 0.5, 0.3217505)] {
        let _ = chunk.poses.push(PlanarPose { x, y, heading });
    }
    let mut nak = RetransmissionRequest {
        image_id: 1001,
        missing: heapless::Vec::new(),
    };
    let _ = nak.missing.push(ChunkRange { first: 3, count: 1 });
    let _ = nak.missing.push(ChunkRange {
        first: 10,
        count: 5,
    });
    vec![
        ("tc_ping", Telecommand::Ping { token: 0xC0FFEE }),
        ("tc_survey_plan", Telecommand::SurveyPlan(plan)),
        (
            "tc_capture_at",
            Telecommand::CaptureAt(CaptureAt {
                pan_tilt: PanTilt {
                    pan: -1.25,
                    tilt: 0.5,
                },
                cameras: CameraSelection::Both,
            }),
        ),
        (
            "tc_set_calibration",
            Telecommand::SetCalibration(calibration()),
        ),
        ("tc_upload_path_chunk", Telecommand::UploadPathChunk(chunk)),
        ("tc_execute_path", Telecommand::ExecutePath { path_id: 3 }),
        ("tc_abort", Telecommand::Abort),
        ("tc_set_limits", Telecommand::SetLimits(limits())),
        (
            "tc_request_retransmission",
            Telecommand::RequestRetransmission(nak),
        ),
        (
            "tc_acknowledge_image",
            Telecommand::AcknowledgeImage { image_id: 1001 },
        ),
        (
            "tc_set_housekeeping_period",
            Telecommand::SetHousekeepingPeriod { period_ms: 5000 },
        ),
        (
            "tc_localise_rover",
            Telecommand::LocaliseRover {
                predicted: PlanarPose {
                    x: 4.0,
                    y: -1.5,
                    heading: std::f32::consts::FRAC_PI_2,
                },
            },
        ),
        (
            "tc_rekey",
            Telecommand::Rekey(Rekey {
                key_id: 1,
                wrapped_key: core::array::from_fn(|i| (i as u8).wrapping_mul(37)),
            }),
        ),
    ]
}

/// One plausible instance of every telemetry message, with its vector file stem.
pub fn sample_telemetry() -> Vec<(&'static str, Telemetry)> {
    let mut values = heapless::Vec::new();
    let _ = values.push(EventValue::U32(3));
    let _ = values.push(EventValue::U32(12));
    let _ = values.push(EventValue::F32(0.31));
    let _ = values.push(EventValue::F32(0.25));
    let chunk_data: Vec<u8> = (0..64u32).map(|i| (i * 37 % 256) as u8).collect();
    vec![
        ("tm_pong", Telemetry::Pong { token: 0xC0FFEE }),
        (
            "tm_housekeeping",
            Telemetry::Housekeeping(Housekeeping {
                mode: Mode::Surveying,
                encoder: PanTilt {
                    pan: 0.785,
                    tilt: 0.35,
                },
                tether_payout_m: 0.0,
                tether_tension_n: 1.5,
                free_memory_bytes: 250_000_000,
                images_stored: 12,
                commands_accepted: 40,
                commands_rejected: 2,
                frames_dropped: 1,
                frames_unauthenticated: 5,
                packets_sent: 1234,
                last_command_counter: 41,
                last_activity: Some(ActivityReport {
                    kind: ActivityKind::Survey,
                    id: 7,
                    counter: 38,
                    outcome: ActivityOutcome::Completed,
                    sequence: 3,
                }),
            }),
        ),
        (
            "tm_event",
            Telemetry::Event(Event {
                severity: Severity::Critical,
                code: EventCode::PathStopped,
                values,
            }),
        ),
        (
            "tm_command_ack",
            Telemetry::CommandAck(CommandAck {
                sequence_count: 17,
                counter: 41,
                status: CommandStatus::Rejected(RejectReason::Replayed),
            }),
        ),
        ("tm_image_manifest", Telemetry::ImageManifest(manifest())),
        (
            "tm_image_chunk",
            Telemetry::ImageChunk(ImageChunk::new(1001, 2, &chunk_data).unwrap()),
        ),
        (
            "tm_pose_fix",
            Telemetry::PoseFix(PoseFix {
                pose: PlanarPose {
                    x: 3.48,
                    y: 0.52,
                    heading: 0.33,
                },
                z_m: 0.02,
                pitch: 0.01,
                roll: -0.02,
                covariance: [4e-4, 1e-5, 0.0, 4e-4, 0.0, 1e-3],
                leds_used: 4,
                residual_m: 0.004,
            }),
        ),
        (
            "tm_path_progress",
            Telemetry::PathProgress(PathProgress {
                path_id: 3,
                pose_index: 1,
                total_poses: 2,
                state: PathState::Stopped(StopReason::Deviation),
                deviation_m: 0.31,
                tether_payout_m: 3.6,
            }),
        ),
    ]
}

const BIG: f32 = -3.4028235e38;

fn widest_pan_tilt() -> PanTilt {
    PanTilt {
        pan: BIG,
        tilt: BIG,
    }
}

fn widest_pose() -> PlanarPose {
    PlanarPose {
        x: BIG,
        y: BIG,
        heading: BIG,
    }
}

/// The largest instance of every telecommand.
pub fn largest_telecommands() -> Vec<Telecommand> {
    vec![
        Telecommand::Ping { token: u32::MAX },
        Telecommand::SurveyPlan(SurveyPlan {
            plan_id: u16::MAX,
            positions: full(|_| SurveyPosition {
                ring: u8::MAX,
                segment: u8::MAX,
                pan_tilt: widest_pan_tilt(),
            }),
        }),
        Telecommand::CaptureAt(CaptureAt {
            pan_tilt: widest_pan_tilt(),
            cameras: CameraSelection::Both,
        }),
        Telecommand::SetCalibration(Calibration {
            camera: CameraIntrinsics {
                width: u16::MAX,
                height: u16::MAX,
                ..calibration().camera
            },
            ..calibration()
        }),
        Telecommand::UploadPathChunk(PathChunk {
            path_id: u16::MAX,
            chunk_index: u16::MAX,
            total_chunks: u16::MAX,
            poses: full(|_| widest_pose()),
        }),
        Telecommand::ExecutePath { path_id: u16::MAX },
        Telecommand::Abort,
        Telecommand::SetLimits(SafetyLimits {
            max_lost_fixes: u8::MAX,
            ..limits()
        }),
        Telecommand::RequestRetransmission(RetransmissionRequest {
            image_id: u32::MAX,
            missing: full(|_| ChunkRange {
                first: u16::MAX,
                count: u16::MAX,
            }),
        }),
        Telecommand::AcknowledgeImage { image_id: u32::MAX },
        Telecommand::SetHousekeepingPeriod {
            period_ms: u32::MAX,
        },
        Telecommand::LocaliseRover {
            predicted: widest_pose(),
        },
        Telecommand::Rekey(Rekey {
            key_id: u16::MAX,
            wrapped_key: [0xff; KEY_LEN],
        }),
    ]
}

/// The largest instance of every telemetry message.
pub fn largest_telemetry() -> Vec<Telemetry> {
    vec![
        Telemetry::Pong { token: u32::MAX },
        Telemetry::Housekeeping(Housekeeping {
            mode: Mode::Safe,
            encoder: widest_pan_tilt(),
            tether_payout_m: BIG,
            tether_tension_n: BIG,
            free_memory_bytes: u32::MAX,
            images_stored: u16::MAX,
            commands_accepted: u32::MAX,
            commands_rejected: u32::MAX,
            frames_dropped: u32::MAX,
            frames_unauthenticated: u32::MAX,
            packets_sent: u32::MAX,
            last_command_counter: u32::MAX,
            last_activity: Some(ActivityReport {
                kind: ActivityKind::Path,
                id: u16::MAX,
                counter: u32::MAX,
                outcome: ActivityOutcome::Stopped(StopReason::HardwareFault),
                sequence: u32::MAX,
            }),
        }),
        Telemetry::Event(Event {
            severity: Severity::Critical,
            code: EventCode::LimitsUpdated,
            values: full(|_| EventValue::I32(i32::MIN)),
        }),
        Telemetry::CommandAck(CommandAck {
            sequence_count: u16::MAX,
            counter: u32::MAX,
            status: CommandStatus::Rejected(RejectReason::HardwareFault),
        }),
        Telemetry::ImageManifest(ImageManifest {
            image_id: u32::MAX,
            pair_id: u32::MAX,
            ring: u8::MAX,
            segment: u8::MAX,
            encoder: widest_pan_tilt(),
            commanded: widest_pan_tilt(),
            captured_at: MissionTime::from_micros(u64::MAX),
            width: u16::MAX,
            height: u16::MAX,
            bits_per_pixel: u8::MAX,
            codec: CodecId::Lossless,
            byte_len: u32::MAX,
            crc32: u32::MAX,
            ..manifest()
        }),
        Telemetry::ImageChunk(ImageChunk {
            image_id: u32::MAX,
            chunk_index: u16::MAX,
            data: full(|i| i as u8),
        }),
        Telemetry::PoseFix(PoseFix {
            pose: widest_pose(),
            z_m: BIG,
            pitch: BIG,
            roll: BIG,
            covariance: [BIG; 6],
            leds_used: u8::MAX,
            residual_m: BIG,
        }),
        Telemetry::PathProgress(PathProgress {
            path_id: u16::MAX,
            pose_index: u16::MAX,
            total_poses: u16::MAX,
            state: PathState::Stopped(StopReason::HardwareFault),
            deviation_m: BIG,
            tether_payout_m: BIG,
        }),
    ]
}
