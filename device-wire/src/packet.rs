//! The packet of the device wire and its framing.
//!
//! ```text
//! request:  version (1) | sequence (2, BE) | time µs (8, BE) | postcard Request  | CRC-16 (2, BE)
//! response: version (1) | sequence (2, BE) |                   postcard Response | CRC-16 (2, BE)
//! ```
//!
//! The CRC is the space link's CRC-16/CCITT-FALSE ([`protocol::packet::PACKET_CRC`]) over
//! everything before it; on the byte stream each packet is COBS-framed with a 0x00 delimiter by
//! [`protocol::frame_packet`] and recovered by a [`protocol::Deframer`] of [`MAX_PACKET_LEN`]
//! bytes. A reader checks length, CRC, version and the body in that order and names the first
//! that is wrong.
#![deny(clippy::indexing_slicing)]

use protocol::packet::PACKET_CRC;

use crate::message::{Request, Response};

/// The version of the device wire this crate speaks.
pub const WIRE_VERSION: u8 = 1;
/// Largest packet (decoded, CRC included) on the device wire, bytes.
pub const MAX_PACKET_LEN: usize = 160;
/// Largest framed packet, delimiter included, bytes.
pub const MAX_FRAME_LEN: usize = protocol::max_framed_len(MAX_PACKET_LEN);

/// Byte ranges of the header.
mod field {
    use core::ops::Range;
    pub const VERSION: usize = 0;
    pub const SEQUENCE: Range<usize> = 1..3;
    pub const TIME: Range<usize> = 3..11;
    pub const REQUEST_BODY: usize = 11;
    pub const RESPONSE_BODY: usize = 3;
    pub const CRC_LEN: usize = 2;
}

/// A request with its header.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestFrame {
    /// Sequence number, echoed by the response.
    pub sequence: u16,
    /// The firmware's mission time, microseconds: the server runs its world to this time.
    pub time_us: u64,
    /// The request.
    pub body: Request,
}

/// A response with its header.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseFrame {
    /// The sequence number of the request answered.
    pub sequence: u16,
    /// The response.
    pub body: Response,
}

/// Why a packet could not be written or read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum WireError {
    /// The output buffer is too small for the framed packet.
    BufferTooSmall,
    /// The packet is shorter than its header and CRC (`len` bytes).
    Truncated {
        /// Bytes received.
        len: usize,
    },
    /// The CRC does not match: the packet was corrupted.
    Checksum {
        /// CRC computed over the packet.
        computed: u16,
        /// CRC the packet carries.
        received: u16,
    },
    /// The packet is of a wire version this crate does not speak.
    UnknownVersion(u8),
    /// The body is not a message of this version (unknown variant, bad field).
    Malformed,
    /// Bytes follow the body before the CRC.
    TrailingBytes {
        /// How many.
        extra: usize,
    },
}

/// Writes `request` as a framed packet (COBS, delimiter) into `out`; returns the bytes used.
pub fn encode_request(request: &RequestFrame, out: &mut [u8]) -> Result<usize, WireError> {
    let mut packet = [0u8; MAX_PACKET_LEN];
    let mut header = [0u8; field::REQUEST_BODY];
    header[field::VERSION] = WIRE_VERSION;
    header[field::SEQUENCE].copy_from_slice(&request.sequence.to_be_bytes());
    header[field::TIME].copy_from_slice(&request.time_us.to_be_bytes());
    let len = assemble(&header, &request.body, &mut packet)?;
    frame(&packet, len, out)
}

/// Writes `response` as a framed packet (COBS, delimiter) into `out`; returns the bytes used.
pub fn encode_response(response: &ResponseFrame, out: &mut [u8]) -> Result<usize, WireError> {
    let mut packet = [0u8; MAX_PACKET_LEN];
    let mut header = [0u8; field::RESPONSE_BODY];
    header[field::VERSION] = WIRE_VERSION;
    header[field::SEQUENCE].copy_from_slice(&response.sequence.to_be_bytes());
    let len = assemble(&header, &response.body, &mut packet)?;
    frame(&packet, len, out)
}

/// Reads a request from one deframed packet.
pub fn decode_request(packet: &[u8]) -> Result<RequestFrame, WireError> {
    let (header, body) = checked(packet, field::REQUEST_BODY)?;
    let mut time = [0u8; 8];
    time.copy_from_slice(header.get(field::TIME).unwrap_or(&[0; 8]));
    Ok(RequestFrame {
        sequence: sequence_of(header),
        time_us: u64::from_be_bytes(time),
        body: parse_body(body)?,
    })
}

/// Reads a response from one deframed packet.
pub fn decode_response(packet: &[u8]) -> Result<ResponseFrame, WireError> {
    let (header, body) = checked(packet, field::RESPONSE_BODY)?;
    Ok(ResponseFrame {
        sequence: sequence_of(header),
        body: parse_body(body)?,
    })
}

/// Header, postcard body and CRC into `packet`; returns the packet's length.
fn assemble<T: serde::Serialize>(
    header: &[u8],
    body: &T,
    packet: &mut [u8; MAX_PACKET_LEN],
) -> Result<usize, WireError> {
    let (head, rest) = packet.split_at_mut(header.len());
    head.copy_from_slice(header);
    let room = rest.len().saturating_sub(field::CRC_LEN);
    let body_len = postcard::to_slice(body, rest.get_mut(..room).unwrap_or_default())
        .map_err(|_| WireError::BufferTooSmall)?
        .len();
    let len = header.len() + body_len;
    let crc = PACKET_CRC.checksum(packet.get(..len).unwrap_or_default());
    packet
        .get_mut(len..len + field::CRC_LEN)
        .ok_or(WireError::BufferTooSmall)?
        .copy_from_slice(&crc.to_be_bytes());
    Ok(len + field::CRC_LEN)
}

fn frame(packet: &[u8], len: usize, out: &mut [u8]) -> Result<usize, WireError> {
    protocol::frame_packet(packet.get(..len).unwrap_or_default(), out)
        .map_err(|_| WireError::BufferTooSmall)
}

/// Checks length, CRC and version; returns the header and the body.
fn checked(packet: &[u8], header_len: usize) -> Result<(&[u8], &[u8]), WireError> {
    let len = packet.len();
    if len < header_len + field::CRC_LEN {
        return Err(WireError::Truncated { len });
    }
    let (covered, crc) = packet.split_at(len - field::CRC_LEN);
    let received = match crc {
        [a, b] => u16::from_be_bytes([*a, *b]),
        _ => return Err(WireError::Truncated { len }),
    };
    let computed = PACKET_CRC.checksum(covered);
    if computed != received {
        return Err(WireError::Checksum { computed, received });
    }
    let version = covered.get(field::VERSION).copied().unwrap_or(0);
    if version != WIRE_VERSION {
        return Err(WireError::UnknownVersion(version));
    }
    Ok(covered.split_at(header_len))
}

fn sequence_of(header: &[u8]) -> u16 {
    match header.get(field::SEQUENCE) {
        Some(&[a, b]) => u16::from_be_bytes([a, b]),
        _ => 0,
    }
}

fn parse_body<'a, T: serde::Deserialize<'a>>(body: &'a [u8]) -> Result<T, WireError> {
    let (value, rest) = postcard::take_from_bytes(body).map_err(|_| WireError::Malformed)?;
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes { extra: rest.len() });
    }
    Ok(value)
}
