//! Every byte on the ROBUST link (DESIGN section 4): CCSDS space packets, the mission's
//! payloads, telecommand authentication, CRC, COBS framing, image transfer bookkeeping and the
//! lossless image codec. `no_std`, no allocation, no `unsafe`, no panics on any input.
//!
//! # Entry points
//!
//! Lander (sends telemetry, receives telecommands):
//! * [`TelemetryCreator::emit`] — a [`Telemetry`] message into a caller buffer (`[u8; MTU]`),
//!   with per-APID sequence counts; [`frame_packet`] then COBS-frames it for the byte stream.
//! * [`Deframer::push`] — bytes from the link in, decoded packets out (drops counted).
//! * [`parse_telecommand`] with a [`TelecommandVerifier`] — CRC, header, HMAC tag,
//!   anti-replay counter, payload → `(TelecommandHeader, Telecommand)` or a typed [`Error`]
//!   (convert it into a [`RejectReason`] for the NAK with `RejectReason::from`).
//! * [`ImageChunk::from_image`] / [`ImageChunk::new`] and [`chunk_span`] — cutting an image.
//!
//! Ground (sends telecommands, receives telemetry):
//! * [`TelecommandCreator::emit`] — a [`Telecommand`] into a caller buffer, authenticated.
//! * [`TelemetryVerifier::verify`] — a packet → `(TelemetryHeader, Telemetry)`, its tag checked
//!   under the telemetry key and its counter fresh ([`parse_telemetry`] checks the tag only);
//!   [`SequenceGapDetector`] counts lost packets per APID.
//! * [`ImageReception`] — chunk reassembly, [`RetransmissionRequest`] for the gaps, CRC-32
//!   check.
//!
//! Lower level: [`SpacePacketReader`] / [`PrimaryHeader`] (CCSDS 133.0-B primary header),
//! [`encode_telemetry`] / [`encode_telecommand`] with explicit counts, [`unframe`],
//! [`AuthKey`], [`apid`] (APIDs and downlink priorities).
//!
//! Sizes: no packet exceeds [`MTU`] (2048 bytes); a framed packet needs at most
//! [`MAX_FRAME_LEN`] bytes; an image chunk carries [`IMAGE_CHUNK_LEN`] bytes.
//!
//! The golden vectors in `protocol/tests/vectors/` show every message on the wire with its
//! plain values in JSON; see `protocol/tests/golden_vectors.rs` for how to regenerate them.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod apid;
pub mod auth;
pub mod cobs;
// Indexing is denied in flight code (above) except in the image codec: its LOCO-I inner loops
// index line buffers and context tables whose lengths `Encoder::new` / `Decoder::new` check
// against the image header once, and header fields whose length is checked before they are
// read; `get` on every sample would cost the per-pixel loop. Panic-freedom there rests on those
// checks, the codec's property tests and the `deframe_and_parse` fuzz target.
#[allow(clippy::indexing_slicing)]
pub mod codec;
pub mod creator;
pub mod deframer;
pub mod error;
pub mod image_transfer;
pub mod packet;
pub mod sequence;
pub mod space_packet;
pub mod telecommand;
pub mod telemetry;
pub mod telemetry_gate;
pub mod values;
mod words;

pub use auth::{AuthKey, KEY_LEN, KeyUsed, TAG_LEN, TelecommandVerifier};
pub use cobs::{DELIMITER, frame_packet, max_framed_len, unframe};
pub use creator::{TelecommandCreator, TelemetryCreator};
pub use deframer::{DeframeEvent, Deframer, DeframerStats, FrameDrop};
pub use error::{Error, PayloadFault};
pub use image_transfer::{
    ChunkBitmap, IMAGE_CHUNK_LEN, IMAGE_CRC, ImageReception, MANIFEST_RECORD_MAX_LEN,
    MAX_IMAGE_BYTES, MAX_IMAGE_CHUNKS, chunk_count, chunk_span, encode_manifest_record,
    image_crc32, parse_manifest_record,
};
pub use packet::{
    MTU, PROTOCOL_VERSION, TELEMETRY_REPLAY_WINDOW, TelecommandHeader, TelemetryHeader,
    encode_telecommand, encode_telemetry, parse_telecommand, parse_telemetry,
};
pub use sequence::{SequenceCheck, SequenceCounters, SequenceGapDetector, SequenceStats};
pub use space_packet::{PacketType, PrimaryHeader, SequenceFlags, SpacePacketReader};
pub use telecommand::{
    CaptureAt, ChunkRange, MAX_LOST_FIXES_LIMIT, MAX_NAK_RANGES, MAX_PATH_POSES,
    MAX_POSES_PER_CHUNK, MAX_SURVEY_POSITIONS, PathChunk, Rekey, RetransmissionRequest,
    SafetyLimits, SurveyPlan, SurveyPosition, Telecommand,
};
pub use telemetry::{
    ActivityKind, ActivityOutcome, ActivityReport, CodecId, CommandAck, CommandStatus, Event,
    EventCode, EventValue, Housekeeping, ImageChunk, ImageManifest, MAX_EVENT_VALUES, Mode,
    PathProgress, PathState, PoseFix, RejectReason, Severity, StopReason, Telemetry,
};
pub use telemetry_gate::TelemetryVerifier;
pub use values::{
    Calibration, Camera, CameraIntrinsics, CameraSelection, MissionTime, PanTilt, PlanarPose,
    RigidTransform, TiltAxis,
};

/// Largest COBS frame on the link, delimiter included: a framed [`MTU`]-sized packet.
pub const MAX_FRAME_LEN: usize = max_framed_len(MTU);
