//! Application process identifiers (11-bit APIDs) of the ROBUST link.
//!
//! One APID for all telecommands, one per telemetry message type, so that the lander's downlink
//! queue can send by priority per APID (F Prime style: one packet per credit the radio grants)
//! and the ground can count sequence gaps per kind. Values are grouped by hundreds of hex:
//! 0x1xx uplink, 0x2xx real-time telemetry, 0x3xx bulk (images). 0x7FF is CCSDS's idle APID and
//! is never used.

/// Every telecommand.
pub const TELECOMMAND: u16 = 0x100;

/// Command acknowledgements.
pub const COMMAND_ACK: u16 = 0x200;
/// Events.
pub const EVENT: u16 = 0x201;
/// Pongs.
pub const PONG: u16 = 0x202;
/// Rover pose fixes.
pub const POSE_FIX: u16 = 0x203;
/// Path progress.
pub const PATH_PROGRESS: u16 = 0x204;
/// Housekeeping.
pub const HOUSEKEEPING: u16 = 0x205;
/// Image manifests.
pub const IMAGE_MANIFEST: u16 = 0x300;
/// Image chunks.
pub const IMAGE_CHUNK: u16 = 0x301;

/// Every telemetry APID, highest downlink priority first.
pub const TELEMETRY_BY_PRIORITY: [u16; 8] = [
    COMMAND_ACK,
    EVENT,
    PONG,
    POSE_FIX,
    PATH_PROGRESS,
    HOUSEKEEPING,
    IMAGE_MANIFEST,
    IMAGE_CHUNK,
];

/// Downlink priority of a telemetry APID: 0 is sent first; `None` if not a telemetry APID.
pub fn downlink_priority(apid: u16) -> Option<u8> {
    TELEMETRY_BY_PRIORITY
        .iter()
        .position(|a| *a == apid)
        .map(|p| p as u8)
}

/// Whether `apid` is one the lander sends telemetry on.
pub fn is_telemetry(apid: u16) -> bool {
    downlink_priority(apid).is_some()
}
