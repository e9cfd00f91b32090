//! Telemetry payloads, lander to ground (DESIGN section 4).
//!
//! The payload of a telemetry packet is the postcard encoding of one [`Telemetry`]; its first
//! byte is the variant index ("message type"). Each message type travels on its own APID
//! ([`Telemetry::apid`]), so a downlink queue can prioritise by APID.
//!
//! [`Telemetry`] is not `#[non_exhaustive]` so that the ground's `match` stays complete; the
//! enums of codes and reasons inside it are, because both sides only log or display them.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::apid;
use crate::image_transfer::IMAGE_CHUNK_LEN;
use crate::values::{Camera, MissionTime, PanTilt, PlanarPose};

/// Most typed values one event carries.
pub const MAX_EVENT_VALUES: usize = 4;

/// The lander's top-level mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Mode {
    /// Waiting for commands.
    Idle,
    /// Running a survey plan.
    Surveying,
    /// Running a single capture.
    Capturing,
    /// Localising the rover from its LEDs.
    Localising,
    /// Executing a path.
    Driving,
    /// Stopped after a limit or fault; only commands that do not move anything are accepted.
    Safe,
}

/// Periodic health telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Housekeeping {
    /// Current mode.
    pub mode: Mode,
    /// Pan-tilt encoder readings, radians.
    pub encoder: PanTilt,
    /// Tether payout, metres.
    pub tether_payout_m: f32,
    /// Tether tension, newtons.
    pub tether_tension_n: f32,
    /// Free mass memory, bytes.
    pub free_memory_bytes: u32,
    /// Images held in mass memory (not yet acknowledged).
    pub images_stored: u16,
    /// Telecommands accepted since boot.
    pub commands_accepted: u32,
    /// Telecommands rejected since boot.
    pub commands_rejected: u32,
    /// Uplink frames the deframer dropped since boot.
    pub frames_dropped: u32,
    /// Uplink packets that failed authentication (CRC, header, length or tag) since boot:
    /// dropped and not answered, so a flood of them cannot crowd out real telemetry.
    pub frames_unauthenticated: u32,
    /// Telemetry packets sent since boot.
    pub packets_sent: u32,
    /// Last accepted anti-replay counter (0 before the first).
    pub last_command_counter: u32,
    /// The last activity that ended (`None` before the first): repeated in every sample, so the
    /// ground learns how a survey, capture, localisation or path ended even when the one event
    /// and the [`CommandStatus::Completed`] acknowledgement that said so were lost on the link.
    pub last_activity: Option<ActivityReport>,
}

/// What kind of activity a telecommand started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ActivityKind {
    /// A survey plan (`SurveyPlan`).
    Survey,
    /// A single capture (`CaptureAt`).
    Capture,
    /// A rover localisation (`LocaliseRover`).
    Localise,
    /// A path execution (`ExecutePath`).
    Path,
}

/// How an activity ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ActivityOutcome {
    /// It did everything it was asked (every image stored, a fix sent, the goal reached).
    Completed,
    /// It gave up without a fault: a capture failed or memory filled (survey, capture), or no
    /// fix was found (localisation). The lander is idle again.
    Failed,
    /// It was stopped: by an abort ([`StopReason::Aborted`]), by a path limit, or by a hardware
    /// fault ([`StopReason::HardwareFault`], the lander is in safe mode).
    Stopped(StopReason),
}

/// The end of one activity, as repeated in [`Housekeeping::last_activity`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ActivityReport {
    /// What kind of activity.
    pub kind: ActivityKind,
    /// The survey's plan id or the path's id (0 for a capture or a localisation).
    pub id: u16,
    /// Anti-replay counter of the latest accepted copy of the telecommand that started it (a
    /// resent copy, recognised as the same command, replaces the first copy's counter).
    pub counter: u32,
    /// How it ended.
    pub outcome: ActivityOutcome,
    /// Activities ended since boot, this one included: tells a new report from a repeat.
    pub sequence: u32,
}

/// Event severity (F Prime style).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Severity {
    /// Informational.
    Info,
    /// Something unexpected the lander handled.
    Warning,
    /// An activity failed.
    Error,
    /// Safety: the lander stopped motion.
    Critical,
}

/// What an event reports. The typed values that go with each code are documented here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum EventCode {
    /// The flight software started. Values: none.
    Boot,
    /// The mode changed. Values: [U32 old mode index, U32 new mode index].
    ModeChanged,
    /// A survey started. Values: [U32 plan id, U32 positions].
    SurveyStarted,
    /// A survey finished. Values: [U32 plan id, U32 pairs captured].
    SurveyCompleted,
    /// An image is stored. Values: [U32 image id, U32 compressed bytes].
    ImageStored,
    /// An image was acknowledged and deleted. Values: [U32 image id].
    ImageDeleted,
    /// Mass memory is full. Values: [U32 free bytes].
    StorageFull,
    /// A capture failed. Values: [U32 hal error kind].
    CaptureFailed,
    /// The pan-tilt unit failed or did not settle. Values: [F32 pan, F32 tilt].
    PanTiltFault,
    /// The rover's LEDs were not found. Values: [U32 consecutive misses].
    RoverFixLost,
    /// A path started. Values: [U32 path id, U32 poses].
    PathStarted,
    /// A path finished. Values: [U32 path id].
    PathCompleted,
    /// A path stopped on a limit or fault. Values: [U32 path id, U32 pose index, F32 measured
    /// value, F32 limit].
    PathStopped,
    /// A drive command failed. Values: [U32 hal error kind].
    DriveFault,
    /// A telecommand was rejected. Values: [U32 sequence count].
    CommandRejected,
    /// The calibration was replaced. Values: none.
    CalibrationUpdated,
    /// The safety limits were replaced. Values: none.
    LimitsUpdated,
    /// The tether's sensors failed or read an implausible value. Values: [U32 device index,
    /// U32 hal error kind].
    TetherFault,
    /// The radio link failed. Values: [U32 device index, U32 hal error kind].
    LinkFault,
    /// A mechanism could not be confirmed stopped after every retry (critical: it may still be
    /// moving). Values: [U32 device index, U32 hal error kind, or the drive's state].
    StopUnconfirmed,
    /// Uplink frames failed authentication (CRC, header, length or tag) and were dropped
    /// unanswered; sent at most once per rate-limit period. Values: [U32 such frames since
    /// boot].
    UnauthenticatedFrames,
    /// The telecommand key changed (issue 16, item 9). Values: [U32 key id, U32 0 when a
    /// re-keyed key was stored and is accepted beside the key in use, 1 when a telecommand under
    /// it confirmed it and the old key was dropped].
    KeyChanged,
    /// A record of the non-volatile store is corrupt (both slots fail their CRC, or its
    /// length is wrong): the lander refuses every telecommand but `Rekey` until a telecommand
    /// under a new key re-establishes it. Values: [U32 record id, U32 1 when found corrupt, 0
    /// when re-established].
    RecordCorrupt,
}

/// A typed event argument.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EventValue {
    /// An unsigned integer.
    U32(u32),
    /// A signed integer.
    I32(i32),
    /// A real value in SI units.
    F32(f32),
}

/// An event: severity, code and up to [`MAX_EVENT_VALUES`] typed values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// How serious.
    pub severity: Severity,
    /// What happened.
    pub code: EventCode,
    /// Arguments, as documented on the code.
    pub values: Vec<EventValue, MAX_EVENT_VALUES>,
}

/// Why a telecommand was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum RejectReason {
    /// The CRC did not match.
    BadCrc,
    /// The packet was truncated or its length field inconsistent.
    BadLength,
    /// A header field (version, type, flags, APID) was wrong.
    BadHeader,
    /// The protocol version is unknown.
    UnknownProtocolVersion,
    /// The tag was truncated.
    TruncatedTag,
    /// The authentication tag did not verify.
    BadTag,
    /// The anti-replay counter was already accepted.
    Replayed,
    /// The anti-replay counter is older than the last accepted one.
    OldCounter,
    /// The message type is unknown.
    UnknownMessageType,
    /// The payload did not decode.
    MalformedPayload,
    /// A parameter is out of range (NaN, beyond a limit, bad chunk index, ...).
    InvalidParameter,
    /// The command is not allowed in the current mode.
    WrongMode,
    /// Execution needs a calibration the lander does not have.
    NotCalibrated,
    /// The path named is not completely uploaded.
    PathIncomplete,
    /// The image named is not in mass memory.
    UnknownImage,
    /// A hardware fault prevented execution.
    HardwareFault,
    /// A path chunk differs from the chunk already stored under the same path id and index
    /// (or names another chunk count): a changed path needs a new path id.
    PathConflict,
    /// A record of the lander's non-volatile store (the anti-replay ceiling, a key) is
    /// corrupt, so a replay cannot be told from a fresh command: only `Rekey` is accepted until
    /// a telecommand under the new key re-establishes the records (DESIGN section 4).
    RecordsLost,
}

impl From<crate::Error> for RejectReason {
    fn from(error: crate::Error) -> Self {
        use crate::Error as E;
        match error {
            E::BadCrc => Self::BadCrc,
            E::TruncatedPacket { .. } | E::TrailingBytes { .. } | E::PacketTooLarge { .. } => {
                Self::BadLength
            }
            E::UnknownProtocolVersion(_) => Self::UnknownProtocolVersion,
            E::TruncatedTag { .. } => Self::TruncatedTag,
            E::BadTag => Self::BadTag,
            E::ReplayedCounter { .. } => Self::Replayed,
            E::OldCounter { .. } => Self::OldCounter,
            E::UnknownMessageType(_) => Self::UnknownMessageType,
            E::EmptyPayload | E::MalformedPayload(_) | E::TrailingPayloadBytes { .. } => {
                Self::MalformedPayload
            }
            E::UnsupportedCcsdsVersion(_)
            | E::WrongPacketType
            | E::MissingSecondaryHeader
            | E::SegmentedPacket(_)
            | E::UnknownApid(_)
            | E::ApidMismatch { .. } => Self::BadHeader,
            _ => Self::InvalidParameter,
        }
    }
}

/// How far a telecommand got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CommandStatus {
    /// Accepted and started (or, for instantaneous commands, done).
    Accepted,
    /// A long command (survey, capture, localisation, path) ended having done everything it
    /// was asked ([`ActivityOutcome::Completed`]): sent once, with the starting command's
    /// counter and sequence count, when the activity stops. The outcome is also in
    /// [`Housekeeping::last_activity`], which is repeated.
    Completed,
    /// Rejected; not executed.
    Rejected(RejectReason),
    /// A long command ended without completing: it failed, was aborted, stopped on a limit or
    /// by a hardware fault (the outcome says which). Sent instead of
    /// [`Completed`](Self::Completed), in the same way.
    Ended(ActivityOutcome),
}

/// Acknowledgement of one telecommand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CommandAck {
    /// Sequence count of the telecommand packet (from its primary header, so available even
    /// when the rest of the packet was rejected).
    pub sequence_count: u16,
    /// Its anti-replay counter (0 if the packet was rejected before the counter was verified).
    pub counter: u32,
    /// Outcome.
    pub status: CommandStatus,
}

/// Codec that compressed an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum CodecId {
    /// No compression: pixels row-major, one byte each if `bits_per_pixel <= 8`, otherwise two
    /// bytes little-endian.
    Uncompressed,
    /// The lossless codec of [`crate::codec`].
    Lossless,
}

/// Announces one stored image before its chunks (DESIGN section 5.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageManifest {
    /// Image identifier, unique per mission.
    pub image_id: u32,
    /// Pair identifier: the left and right image of one capture share it.
    pub pair_id: u32,
    /// Which camera.
    pub camera: Camera,
    /// Survey ring, or `u8::MAX` for a capture outside a survey.
    pub ring: u8,
    /// Survey segment, or `u8::MAX` for a capture outside a survey.
    pub segment: u8,
    /// Encoder readings at capture, radians.
    pub encoder: PanTilt,
    /// Commanded angles, radians.
    pub commanded: PanTilt,
    /// Capture time.
    pub captured_at: MissionTime,
    /// Width, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
    /// Significant bits per pixel (8 to 16).
    pub bits_per_pixel: u8,
    /// Compression.
    pub codec: CodecId,
    /// Length of the compressed image in bytes (what the chunks carry).
    pub byte_len: u32,
    /// CRC-32/ISO-HDLC of the compressed bytes ([`crate::image_crc32`]).
    pub crc32: u32,
}

/// One piece of a compressed image. Chunk `i` carries bytes
/// `i * IMAGE_CHUNK_LEN .. min((i + 1) * IMAGE_CHUNK_LEN, byte_len)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageChunk {
    /// Image identifier.
    pub image_id: u32,
    /// Chunk index, from 0.
    pub chunk_index: u16,
    /// The bytes (postcard "bytes": varint length, then the bytes).
    #[serde(with = "crate::image_transfer::chunk_bytes")]
    pub data: Vec<u8, IMAGE_CHUNK_LEN>,
}

/// A rover pose fix from the LEDs, with uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseFix {
    /// Planar pose in S.
    pub pose: PlanarPose,
    /// Height of the rover frame origin in S, metres.
    pub z_m: f32,
    /// Pitch, radians.
    pub pitch: f32,
    /// Roll, radians.
    pub roll: f32,
    /// Covariance of (x m, y m, heading rad), upper triangle row by row:
    /// [xx, xy, xh, yy, yh, hh].
    pub covariance: [f32; 6],
    /// LEDs found and used in the fit.
    pub leds_used: u8,
    /// RMS residual of the fit, metres.
    pub residual_m: f32,
}

/// Why a path stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum StopReason {
    /// An abort telecommand.
    Aborted,
    /// Position deviation limit.
    Deviation,
    /// Heading error limit.
    Heading,
    /// Tether payout limit.
    TetherPayout,
    /// Tether tension limit.
    TetherTension,
    /// Too many failed LED fixes.
    LostFix,
    /// Rover drive fault.
    DriveFault,
    /// Other hardware fault.
    HardwareFault,
}

/// State of a path execution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PathState {
    /// Driving towards `pose_index`.
    Running,
    /// Reached the last pose.
    Completed,
    /// Stopped before the end.
    Stopped(StopReason),
}

/// Progress along an uplinked path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathProgress {
    /// Path identifier.
    pub path_id: u16,
    /// Index of the pose being driven to (or reached last).
    pub pose_index: u16,
    /// Number of poses of the path.
    pub total_poses: u16,
    /// State.
    pub state: PathState,
    /// Distance of the last fix from the planned track, metres.
    pub deviation_m: f32,
    /// Tether payout, metres.
    pub tether_payout_m: f32,
}

/// Every telemetry message of this protocol version. The variant order is the wire's message
/// type: never reorder, only append (with a new protocol version).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(clippy::large_enum_variant)] // no heap to box into: the size is the bounded message
pub enum Telemetry {
    /// Answer to a ping.
    Pong {
        /// The ping's token.
        token: u32,
    },
    /// Periodic health.
    Housekeeping(Housekeeping),
    /// An event.
    Event(Event),
    /// Acknowledgement of a telecommand.
    CommandAck(CommandAck),
    /// An image is ready for downlink.
    ImageManifest(ImageManifest),
    /// A piece of an image.
    ImageChunk(ImageChunk),
    /// A rover pose fix.
    PoseFix(PoseFix),
    /// Path execution progress.
    PathProgress(PathProgress),
}

impl Telemetry {
    /// Number of telemetry message types in this protocol version.
    pub const MESSAGE_TYPES: u32 = 8;

    /// The message type: the variant index, which is the payload's first byte on the wire.
    pub const fn message_type(&self) -> u8 {
        match self {
            Self::Pong { .. } => 0,
            Self::Housekeeping(_) => 1,
            Self::Event(_) => 2,
            Self::CommandAck(_) => 3,
            Self::ImageManifest(_) => 4,
            Self::ImageChunk(_) => 5,
            Self::PoseFix(_) => 6,
            Self::PathProgress(_) => 7,
        }
    }

    /// The APID this message type is sent on.
    pub const fn apid(&self) -> u16 {
        match self {
            Self::Pong { .. } => apid::PONG,
            Self::Housekeeping(_) => apid::HOUSEKEEPING,
            Self::Event(_) => apid::EVENT,
            Self::CommandAck(_) => apid::COMMAND_ACK,
            Self::ImageManifest(_) => apid::IMAGE_MANIFEST,
            Self::ImageChunk(_) => apid::IMAGE_CHUNK,
            Self::PoseFix(_) => apid::POSE_FIX,
            Self::PathProgress(_) => apid::PATH_PROGRESS,
        }
    }

    /// The message type's name, as in the golden vectors' JSON.
    pub const fn name(&self) -> &'static str {
        match self {
            Self::Pong { .. } => "Pong",
            Self::Housekeeping(_) => "Housekeeping",
            Self::Event(_) => "Event",
            Self::CommandAck(_) => "CommandAck",
            Self::ImageManifest(_) => "ImageManifest",
            Self::ImageChunk(_) => "ImageChunk",
            Self::PoseFix(_) => "PoseFix",
            Self::PathProgress(_) => "PathProgress",
        }
    }
}
