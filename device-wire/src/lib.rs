//! The device wire (issue 15): how the lander firmware on the emulated board reaches its devices
//! (pan-tilt unit, stereo camera, rover LEDs and drive, tether), which `sim-hw` serves from its
//! simulated world over a second UART.
//!
//! One request, one response: the firmware sends a [`Request`] with a sequence number and its
//! mission time (the device server runs its world up to that time before answering, so the
//! simulated physics follow the firmware's clock), and the server answers with the
//! [`Response`] of the same sequence number. Each message is a small packet
//! (see [`packet`]): a version byte, the header, the postcard-encoded body and a CRC-16 (the
//! space link's [`protocol::packet::PACKET_CRC`]), COBS-framed on the byte stream with
//! [`protocol::frame_packet`] and deframed with [`protocol::Deframer`]: the same framing and
//! checksum as the space link, written once.
//!
//! Bulk pixels never cross the wire. The CMSDK UART of QEMU's `mps2-an386` receives about
//! 28 KB/s (issue 15), so one 1024² frame would take over a minute. A capture is answered with a
//! [`FrameFile`]: where the server wrote the region's pixels, how many, and their CRC-32
//! ([`protocol::image_crc32`]); the firmware pulls the file into its PSRAM buffer with
//! semihosting reads (40 MB/s measured), the way a camera's DMA would fill it, and checks the
//! CRC before the lander sees a pixel. Semihosting rather than the board's LAN9118 and
//! `smoltcp`: it needs no network stack in the image and no second socket, and its one
//! simulation-only assumption (the host file) sits behind the same `StereoCamera` trait a real
//! DMA driver would implement.
//!
//! `no_std`, no allocation, no panics on any input: decoding returns a [`WireError`] that says
//! what was wrong.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod message;
pub mod packet;

pub use message::{
    DeviceDescription, DriveState, FrameFile, MAX_NV_CHUNK, MAX_PATH_LEN, NvChunk, Request,
    Response, WireErrorKind, WireRoi, WireSide,
};
pub use packet::{
    MAX_FRAME_LEN, MAX_PACKET_LEN, RequestFrame, ResponseFrame, WIRE_VERSION, WireError,
    decode_request, decode_response, encode_request, encode_response,
};
