//! The messages of the device wire, version 1 (the non-volatile memory requests were appended
//! to it: every earlier message encodes as before): one [`Request`] per `hal` device operation that
//! can fail or take time, and the [`Response`] that answers it. The constant properties of the
//! devices (sensor format, encoder scale, limits, LED count, tether length) come in one
//! [`DeviceDescription`] at boot, so the `hal` methods that cannot fail (`format`, `scale`, ...)
//! never touch the wire.
//!
//! Units and frames are the `hal`'s: radians, metres, newtons; pixels row-major from the top left.

use serde::{Deserialize, Serialize};

/// Longest host path of a [`FrameFile`], bytes.
pub const MAX_PATH_LEN: usize = 96;

/// Most bytes of non-volatile memory one [`Request::NvRead`] or [`Request::NvWrite`] moves
/// (one record-store slot, `hal::nv_store::SLOT_LEN`).
pub const MAX_NV_CHUNK: usize = 64;

/// A chunk of non-volatile memory on the wire.
pub type NvChunk = heapless::Vec<u8, MAX_NV_CHUNK>;

/// A request from the firmware to the device server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Request {
    /// The devices' constant properties; answered with [`Response::Description`].
    Describe,
    /// Starts a pan-tilt slew to (pan, tilt), radians, encoder angles.
    PanTiltCommand {
        /// Pan, radians, positive to the left.
        pan: f32,
        /// Tilt, radians, positive looking down.
        tilt: f32,
    },
    /// Whether the last slew has settled; answered with [`Response::Settled`].
    PanTiltSettled,
    /// The raw encoder counts; answered with [`Response::Counts`].
    PanTiltCounts,
    /// Stops the pan-tilt unit.
    PanTiltStop,
    /// Exposes both cameras and writes the region of each (left then right) to one file;
    /// answered with [`Response::Frame`].
    CapturePair(WireRoi),
    /// Exposes one camera and writes the region to a file; answered with [`Response::Frame`].
    Capture(WireSide, WireRoi),
    /// Switches the rover's LEDs (bit i lights LED i).
    LedsSet(u8),
    /// Starts a turn in place, radians, positive counter-clockwise from above.
    DriveTurn(f32),
    /// Starts a straight drive, metres, positive forward.
    DriveStraight(f32),
    /// What the drive is doing; answered with [`Response::Drive`].
    DriveStatus,
    /// Stops the rover at once.
    DriveStop,
    /// Reads the tether sensors; answered with [`Response::Tether`].
    TetherRead,
    /// Reads `len` (at most [`MAX_NV_CHUNK`]) bytes of the board's non-volatile memory from
    /// `offset`; answered with [`Response::NvData`].
    NvRead {
        /// First byte.
        offset: u32,
        /// Bytes to read.
        len: u8,
    },
    /// Writes `data` to the board's non-volatile memory at `offset`.
    NvWrite {
        /// First byte.
        offset: u32,
        /// The bytes.
        data: NvChunk,
    },
}

impl Request {
    /// The request's name, for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Describe => "Describe",
            Request::PanTiltCommand { .. } => "PanTiltCommand",
            Request::PanTiltSettled => "PanTiltSettled",
            Request::PanTiltCounts => "PanTiltCounts",
            Request::PanTiltStop => "PanTiltStop",
            Request::CapturePair(_) => "CapturePair",
            Request::Capture(..) => "Capture",
            Request::LedsSet(_) => "LedsSet",
            Request::DriveTurn(_) => "DriveTurn",
            Request::DriveStraight(_) => "DriveStraight",
            Request::DriveStatus => "DriveStatus",
            Request::DriveStop => "DriveStop",
            Request::TetherRead => "TetherRead",
            Request::NvRead { .. } => "NvRead",
            Request::NvWrite { .. } => "NvWrite",
        }
    }
}

/// The device server's answer to one [`Request`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Response {
    /// The devices' constant properties.
    Description(DeviceDescription),
    /// The request was carried out.
    Done,
    /// Whether the pan-tilt unit has settled.
    Settled(bool),
    /// Raw encoder counts.
    Counts {
        /// Pan encoder, counts.
        pan: i32,
        /// Tilt encoder, counts.
        tilt: i32,
    },
    /// Where the captured pixels are.
    Frame(FrameFile),
    /// What the drive is doing.
    Drive(DriveState),
    /// The tether sensors.
    Tether {
        /// Cable paid out, metres.
        payout_m: f32,
        /// Tension at the reel, newtons.
        tension_n: f32,
    },
    /// The device refused or failed.
    Failed(WireErrorKind),
    /// Bytes read from the non-volatile memory.
    NvData(NvChunk),
}

/// A region of interest on the wire (`hal::Roi`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireRoi {
    /// Left column.
    pub x: u16,
    /// Top row.
    pub y: u16,
    /// Width, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
}

/// Which camera (`hal::CameraSide`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum WireSide {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

/// Where the server wrote a capture: `pixels` little-endian `u16`s (a pair: the left region,
/// then the right) in the host file `path`, whose bytes have CRC-32 `crc32`
/// ([`protocol::image_crc32`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameFile {
    /// Pixels in the file.
    pub pixels: u32,
    /// CRC-32 of the file's bytes.
    pub crc32: u32,
    /// The host path (semihosting `open`).
    pub path: heapless::String<MAX_PATH_LEN>,
}

/// The devices' constant properties, read once at boot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DeviceDescription {
    /// Sensor width, pixels.
    pub width: u16,
    /// Sensor height, pixels.
    pub height: u16,
    /// Bits per pixel used.
    pub bits: u8,
    /// Radians per pan encoder count.
    pub pan_rad_per_count: f32,
    /// Radians per tilt encoder count.
    pub tilt_rad_per_count: f32,
    /// Pan range, radians: [min, max].
    pub pan_range: [f32; 2],
    /// Tilt range, radians: [min, max].
    pub tilt_range: [f32; 2],
    /// LEDs on the rover.
    pub led_count: u8,
    /// The tether's length, metres.
    pub tether_length_m: f32,
}

/// What the drive is doing (`hal::DriveStatus`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum DriveState {
    /// Not moving.
    Idle,
    /// Moving, with this much of the motion left (radians or metres).
    Moving(f32),
    /// Stopped: the tracks are stuck.
    Stuck,
    /// Stopped: motor overload.
    Overload,
    /// Stopped: the rover does not answer over the tether.
    NoResponse,
}

/// Why a device refused or failed (`hal::ErrorKind`, which a version of the wire may extend).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum WireErrorKind {
    /// Did not finish in time.
    Timeout,
    /// Busy with an earlier request.
    Busy,
    /// A value outside what the device can do.
    OutOfRange,
    /// A mechanism is blocked.
    Stalled,
    /// A sensor reports an impossible value.
    SensorFault,
    /// Storage full.
    Full,
    /// No such object (or no rover in the scene).
    NotFound,
    /// Any other failure, or a request this device server does not serve.
    Other,
}

impl From<hal::Roi> for WireRoi {
    fn from(r: hal::Roi) -> Self {
        Self {
            x: r.x,
            y: r.y,
            width: r.width,
            height: r.height,
        }
    }
}

impl From<WireRoi> for hal::Roi {
    fn from(r: WireRoi) -> Self {
        Self {
            x: r.x,
            y: r.y,
            width: r.width,
            height: r.height,
        }
    }
}

impl From<hal::CameraSide> for WireSide {
    fn from(s: hal::CameraSide) -> Self {
        match s {
            hal::CameraSide::Left => Self::Left,
            hal::CameraSide::Right => Self::Right,
        }
    }
}

impl From<WireSide> for hal::CameraSide {
    fn from(s: WireSide) -> Self {
        match s {
            WireSide::Left => Self::Left,
            WireSide::Right => Self::Right,
        }
    }
}

impl From<hal::DriveStatus> for DriveState {
    fn from(s: hal::DriveStatus) -> Self {
        match s {
            hal::DriveStatus::Idle => Self::Idle,
            hal::DriveStatus::Moving { remaining } => Self::Moving(remaining),
            hal::DriveStatus::Faulted(hal::DriveFault::Stuck) => Self::Stuck,
            hal::DriveStatus::Faulted(hal::DriveFault::Overload) => Self::Overload,
            hal::DriveStatus::Faulted(_) => Self::NoResponse,
        }
    }
}

impl From<DriveState> for hal::DriveStatus {
    fn from(s: DriveState) -> Self {
        match s {
            DriveState::Idle => Self::Idle,
            DriveState::Moving(remaining) => Self::Moving { remaining },
            DriveState::Stuck => Self::Faulted(hal::DriveFault::Stuck),
            DriveState::Overload => Self::Faulted(hal::DriveFault::Overload),
            DriveState::NoResponse => Self::Faulted(hal::DriveFault::NoResponse),
        }
    }
}

impl From<hal::ErrorKind> for WireErrorKind {
    fn from(k: hal::ErrorKind) -> Self {
        match k {
            hal::ErrorKind::Timeout => Self::Timeout,
            hal::ErrorKind::Busy => Self::Busy,
            hal::ErrorKind::OutOfRange => Self::OutOfRange,
            hal::ErrorKind::Stalled => Self::Stalled,
            hal::ErrorKind::SensorFault => Self::SensorFault,
            hal::ErrorKind::Full => Self::Full,
            hal::ErrorKind::NotFound => Self::NotFound,
            _ => Self::Other,
        }
    }
}

impl From<WireErrorKind> for hal::ErrorKind {
    fn from(k: WireErrorKind) -> Self {
        match k {
            WireErrorKind::Timeout => Self::Timeout,
            WireErrorKind::Busy => Self::Busy,
            WireErrorKind::OutOfRange => Self::OutOfRange,
            WireErrorKind::Stalled => Self::Stalled,
            WireErrorKind::SensorFault => Self::SensorFault,
            WireErrorKind::Full => Self::Full,
            WireErrorKind::NotFound => Self::NotFound,
            WireErrorKind::Other => Self::Other,
        }
    }
}

impl DeviceDescription {
    /// The sensor format.
    pub fn format(&self) -> hal::ImageFormat {
        hal::ImageFormat {
            width: self.width,
            height: self.height,
            bits: self.bits,
        }
    }

    /// The encoder scale.
    pub fn scale(&self) -> hal::EncoderScale {
        hal::EncoderScale {
            pan_rad_per_count: self.pan_rad_per_count,
            tilt_rad_per_count: self.tilt_rad_per_count,
        }
    }

    /// The pan-tilt limits.
    pub fn limits(&self) -> hal::PanTiltLimits {
        hal::PanTiltLimits {
            pan_min: self.pan_range[0],
            pan_max: self.pan_range[1],
            tilt_min: self.tilt_range[0],
            tilt_max: self.tilt_range[1],
        }
    }
}
