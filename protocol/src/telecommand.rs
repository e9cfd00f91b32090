//! Telecommand payloads, ground to lander (DESIGN section 4).
//!
//! The payload of a telecommand packet is the postcard encoding of one [`Telecommand`]; its
//! first byte is the variant index ("message type", see [`Telecommand::message_type`]). Every
//! telecommand is acknowledged by a [`CommandAck`](crate::CommandAck) and executed at most once
//! (the anti-replay counter sees to the "once").
//!
//! The enum is deliberately not `#[non_exhaustive]`: the lander's `match` must handle every
//! command, and a new command is a new [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::values::{Calibration, CameraSelection, PanTilt, PlanarPose};

/// Most positions in one survey plan (each ≈ 10 bytes on the wire; fits one MTU).
pub const MAX_SURVEY_POSITIONS: usize = 128;
/// Most poses in one path chunk (each 12 bytes on the wire).
pub const MAX_POSES_PER_CHUNK: usize = 96;
/// Longest path, in poses, the lander stores; a path is uploaded in
/// ceil(poses / [`MAX_POSES_PER_CHUNK`]) chunks.
pub const MAX_PATH_POSES: usize = 768;
/// Most chunk ranges in one retransmission request.
pub const MAX_NAK_RANGES: usize = 128;

/// One stereo survey position (paper section 2: rings by tilt, segments by pan).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurveyPosition {
    /// Ring index (by tilt).
    pub ring: u8,
    /// Segment index within the ring (by pan).
    pub segment: u8,
    /// Commanded pan and tilt, radians.
    pub pan_tilt: PanTilt,
}

/// A whole survey: the lander visits each position in order and captures a stereo pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurveyPlan {
    /// Plan identifier, echoed in events.
    pub plan_id: u16,
    /// Positions in the order to visit them.
    pub positions: Vec<SurveyPosition, MAX_SURVEY_POSITIONS>,
}

/// Capture at one head position, outside a survey.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CaptureAt {
    /// Commanded pan and tilt, radians.
    pub pan_tilt: PanTilt,
    /// Which cameras to capture.
    pub cameras: CameraSelection,
}

/// One chunk of an uplinked path. A path is complete when chunks `0..total_chunks` of the same
/// `path_id` have all arrived; poses are in the site frame S.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathChunk {
    /// Path identifier.
    pub path_id: u16,
    /// Index of this chunk, from 0.
    pub chunk_index: u16,
    /// Number of chunks of the whole path.
    pub total_chunks: u16,
    /// The poses of this chunk, in path order.
    pub poses: Vec<PlanarPose, MAX_POSES_PER_CHUNK>,
}

/// Safety limits for path execution (DESIGN section 5.3); the rover stops and reports when one
/// is passed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyLimits {
    /// Largest distance between the measured and the planned position, metres.
    pub max_deviation_m: f32,
    /// Largest heading error, radians.
    pub max_heading_error_rad: f32,
    /// Largest tether payout, metres.
    pub max_tether_payout_m: f32,
    /// Largest tether tension, newtons.
    pub max_tether_tension_n: f32,
    /// Most consecutive failed (lost, or retaken for a heading off the commanded one) LED
    /// fixes, at most [`MAX_LOST_FIXES_LIMIT`].
    pub max_lost_fixes: u8,
    /// Longest straight drive between two fixes, metres.
    pub max_drive_step_m: f32,
}

/// Largest [`SafetyLimits::max_lost_fixes`] the lander accepts: a path must stop retaking at
/// some point.
pub const MAX_LOST_FIXES_LIMIT: u8 = 20;

/// A run of consecutive image chunks: `first .. first + count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ChunkRange {
    /// First chunk index.
    pub first: u16,
    /// Number of chunks (at least 1).
    pub count: u16,
}

impl ChunkRange {
    /// The chunk indices of the range (clipped at `u16::MAX`).
    pub fn indices(&self) -> impl Iterator<Item = u16> + use<> {
        let end = u32::from(self.first) + u32::from(self.count);
        (u32::from(self.first)..end.min(u32::from(u16::MAX) + 1)).map(|i| i as u16)
    }
}

/// The ground asks for these chunks of one image again (selective repeat).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RetransmissionRequest {
    /// Image whose chunks are missing.
    pub image_id: u32,
    /// The missing chunks.
    pub missing: Vec<ChunkRange, MAX_NAK_RANGES>,
}

/// A new telecommand key (issue 16, item 9), wrapped by the key in use with
/// [`AuthKey::wrap_key`](crate::AuthKey::wrap_key) under `key_id`. The lander accepts
/// telecommands under either key until the first one under the new key confirms it; key ids
/// only increase.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rekey {
    /// Id of the new key (above every key id used before; the provisioned key is 0).
    pub key_id: u16,
    /// The new key XOR the keystream of the key in use for `key_id`.
    pub wrapped_key: [u8; crate::KEY_LEN],
}

/// Every telecommand of this protocol version. The variant order is the wire's message type:
/// never reorder, only append (with a new protocol version).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(clippy::large_enum_variant)] // no heap to box into: the size is the bounded message
pub enum Telecommand {
    /// Liveness check; answered by a [`Telemetry::Pong`](crate::Telemetry::Pong) with the same
    /// token.
    Ping {
        /// Echoed in the pong.
        token: u32,
    },
    /// Run a survey.
    SurveyPlan(SurveyPlan),
    /// Capture one stereo pair (or one image) at a head position.
    CaptureAt(CaptureAt),
    /// Replace the head calibration the lander uses for rover localisation.
    SetCalibration(Calibration),
    /// One chunk of a path upload.
    UploadPathChunk(PathChunk),
    /// Execute a completely uploaded path.
    ExecutePath {
        /// Which path.
        path_id: u16,
    },
    /// Stop whatever is running (survey, capture, drive) and go idle.
    Abort,
    /// Replace the safety limits.
    SetLimits(SafetyLimits),
    /// Resend chunks of an image.
    RequestRetransmission(RetransmissionRequest),
    /// The ground holds this image with a matching CRC-32: the lander may delete it.
    AcknowledgeImage {
        /// Which image.
        image_id: u32,
    },
    /// Change the housekeeping telemetry period.
    SetHousekeepingPeriod {
        /// Period, milliseconds (0 stops housekeeping).
        period_ms: u32,
    },
    /// Point the head at the rover's predicted pose and fix its pose from the LEDs.
    LocaliseRover {
        /// Where the ground expects the rover, in S.
        predicted: PlanarPose,
    },
    /// Install a new telecommand key.
    Rekey(Rekey),
}

impl Telecommand {
    /// Number of telecommand message types in this protocol version.
    pub const MESSAGE_TYPES: u32 = 13;

    /// The message type: the variant index, which is the payload's first byte on the wire.
    pub const fn message_type(&self) -> u8 {
        match self {
            Self::Ping { .. } => 0,
            Self::SurveyPlan(_) => 1,
            Self::CaptureAt(_) => 2,
            Self::SetCalibration(_) => 3,
            Self::UploadPathChunk(_) => 4,
            Self::ExecutePath { .. } => 5,
            Self::Abort => 6,
            Self::SetLimits(_) => 7,
            Self::RequestRetransmission(_) => 8,
            Self::AcknowledgeImage { .. } => 9,
            Self::SetHousekeepingPeriod { .. } => 10,
            Self::LocaliseRover { .. } => 11,
            Self::Rekey(_) => 12,
        }
    }

    /// The message type's name, as in the golden vectors' JSON.
    pub const fn name(&self) -> &'static str {
        match self {
            Self::Ping { .. } => "Ping",
            Self::SurveyPlan(_) => "SurveyPlan",
            Self::CaptureAt(_) => "CaptureAt",
            Self::SetCalibration(_) => "SetCalibration",
            Self::UploadPathChunk(_) => "UploadPathChunk",
            Self::ExecutePath { .. } => "ExecutePath",
            Self::Abort => "Abort",
            Self::SetLimits(_) => "SetLimits",
            Self::RequestRetransmission(_) => "RequestRetransmission",
            Self::AcknowledgeImage { .. } => "AcknowledgeImage",
            Self::SetHousekeepingPeriod { .. } => "SetHousekeepingPeriod",
            Self::LocaliseRover { .. } => "LocaliseRover",
            Self::Rekey(_) => "Rekey",
        }
    }
}
