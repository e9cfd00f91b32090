//! Whole packets: secondary header, postcard payload, authentication tag and CRC trailer
//! (DESIGN section 4), as the lander and the ground create and parse them.
//!
//! ```text
//! telemetry:   | primary 6 | ver 1 | time 8 | counter 4 | payload ... | tag 16 | CRC 2 |
//! telecommand: | primary 6 | ver 1 | time 8 | counter 4 | payload ... | tag 16 | CRC 2 |
//! ```
//!
//! * `ver`: [`PROTOCOL_VERSION`], one byte.
//! * `time`: [`MissionTime`] in microseconds, u64 big-endian.
//! * `counter`: u32 big-endian: a telecommand's anti-replay counter; a telemetry packet's
//!   telemetry counter (one per packet, all APIDs, persisted by the lander across resets), which
//!   the ground's [`TelemetryVerifier`](crate::TelemetryVerifier) checks against a window of
//!   [`TELEMETRY_REPLAY_WINDOW`] so a replayed packet is refused and a reordered one is not.
//! * `payload`: postcard encoding of a [`Telemetry`] or [`Telecommand`]; its first byte is the
//!   message type.
//! * `tag`: first 16 bytes of HMAC-SHA-256 over everything before it: under the telecommand key
//!   for telecommands, under its derived telemetry key ([`AuthKey::telemetry_key`]) for
//!   telemetry (issue 16, item 8: only the lander's own bytes complete an image or end a
//!   retransmission).
//! * `CRC`: CRC-16/CCITT-FALSE (`crc::CRC_16_IBM_3740`: poly 0x1021, init 0xFFFF, no reflection,
//!   no final xor) over everything before it, big-endian; so the CRC of the whole packet,
//!   trailer included, is zero, which is what the reader checks.
//!
//! Parsing checks in this order and returns the first failure: length against the primary
//! header ([`Error::TruncatedPacket`], [`Error::TrailingBytes`]), [`MTU`], CRC, primary header
//! fields, secondary header length and protocol version, APID, tag length and tag, anti-replay
//! counter, payload. A packet's counter is recorded as accepted only when the whole
//! packet parsed.
#![deny(clippy::indexing_slicing)]

use crc::{CRC_16_IBM_3740, Crc};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::auth::{AuthKey, KeyUsed, TAG_LEN, TelecommandVerifier};
use crate::space_packet::{
    CCSDS_VERSION, PRIMARY_HEADER_LEN, PacketType, PrimaryHeader, SequenceFlags, SpacePacketReader,
};
use crate::{Error, MissionTime, PayloadFault, Telecommand, Telemetry, apid};

/// Version of this protocol, first byte of every secondary header. Bump it whenever a message
/// layout changes.
pub const PROTOCOL_VERSION: u8 = 4;

/// Largest packet on the link, bytes, primary header to CRC. 2048 makes the fixed per-packet
/// cost (28 bytes of headers, CRC and postcard framing on an image chunk) 1.4 % of the chunk
/// data, keeping COBS framing plus headers under the 3 % goal, while a lander still holds a
/// few packets in a few KiB of RAM and a 1e-6 bit error rate loses only 1.6 % of full packets
/// (selective repeat recovers them).
pub const MTU: usize = 2048;
/// Length of the CRC trailer.
pub const CRC_LEN: usize = 2;
/// Length of the telemetry secondary header: version (1), time (8) and telemetry counter (4).
pub const TM_SECONDARY_HEADER_LEN: usize = 13;
/// Length of the telecommand secondary header: version (1), time (8) and counter (4).
pub const TC_SECONDARY_HEADER_LEN: usize = 13;
/// Bytes a telemetry packet adds around its payload.
pub const TM_OVERHEAD: usize = PRIMARY_HEADER_LEN + TM_SECONDARY_HEADER_LEN + TAG_LEN + CRC_LEN;
/// Telemetry counters below the highest accepted one that the ground still accepts once (a
/// packet the link reordered); older ones are refused as [`Error::OldCounter`].
pub const TELEMETRY_REPLAY_WINDOW: u32 = 64;
/// Bytes a telecommand packet adds around its payload.
pub const TC_OVERHEAD: usize = PRIMARY_HEADER_LEN + TC_SECONDARY_HEADER_LEN + TAG_LEN + CRC_LEN;

/// The CRC-16 of packets.
pub const PACKET_CRC: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// Byte ranges of the secondary header, counted from the start of the packet.
pub mod field {
    use core::ops::Range;

    /// Protocol version.
    pub const PROTOCOL_VERSION: usize = 6;
    /// Mission time, microseconds, u64 big-endian.
    pub const TIME: Range<usize> = 7..15;
    /// Telecommand anti-replay counter or telemetry counter, u32 big-endian.
    pub const COUNTER: Range<usize> = 15..19;
}

/// Header fields of a parsed telemetry packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TelemetryHeader {
    /// The primary header.
    pub primary: PrimaryHeader,
    /// The protocol version (always [`PROTOCOL_VERSION`] once parsed).
    pub protocol_version: u8,
    /// When the lander created the packet.
    pub time: MissionTime,
    /// The telemetry counter (the tag covering it already verified).
    pub counter: u32,
}

/// Header fields of a parsed telecommand packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TelecommandHeader {
    /// The primary header.
    pub primary: PrimaryHeader,
    /// The protocol version (always [`PROTOCOL_VERSION`] once parsed).
    pub protocol_version: u8,
    /// When the ground created the packet (ground's estimate of mission time).
    pub time: MissionTime,
    /// The anti-replay counter.
    pub counter: u32,
    /// The authentication tag (already verified).
    pub tag: [u8; TAG_LEN],
    /// Which key verified it: [`KeyUsed::Pending`] means a re-keyed key not confirmed yet,
    /// which the receiver confirms ([`TelecommandVerifier::confirm_pending`]) once it has
    /// stored it as the key in use.
    pub key_used: KeyUsed,
}

/// Writes one authenticated telemetry packet for `telemetry` with telemetry counter `counter`
/// into `out` and returns its length; `key` is the telemetry key
/// ([`AuthKey::telemetry_key`] of the telecommand key).
///
/// The APID is the message type's ([`Telemetry::apid`]). Never writes more than [`MTU`] bytes:
/// [`Error::MessageTooLarge`] if the message cannot fit, [`Error::BufferTooSmall`] if `out` is
/// shorter than `MTU` and too short.
pub fn encode_telemetry(
    sequence_count: u16,
    time: MissionTime,
    counter: u32,
    telemetry: &Telemetry,
    key: &AuthKey,
    out: &mut [u8],
) -> Result<usize, Error> {
    let mut secondary = [0u8; TM_SECONDARY_HEADER_LEN];
    write_common_secondary(&mut secondary, time);
    if let Some(c) = secondary.get_mut(field::COUNTER.start - PRIMARY_HEADER_LEN..) {
        c.copy_from_slice(&counter.to_be_bytes());
    }
    encode_packet(
        PacketType::Telemetry,
        telemetry.apid(),
        sequence_count,
        &secondary,
        telemetry,
        Some(key),
        out,
    )
}

/// Writes one authenticated telecommand packet into `out` and returns its length.
///
/// Same length rules as [`encode_telemetry`]; the APID is [`apid::TELECOMMAND`].
pub fn encode_telecommand(
    sequence_count: u16,
    time: MissionTime,
    counter: u32,
    telecommand: &Telecommand,
    key: &AuthKey,
    out: &mut [u8],
) -> Result<usize, Error> {
    let mut secondary = [0u8; TC_SECONDARY_HEADER_LEN];
    write_common_secondary(&mut secondary, time);
    if let Some(c) = secondary.get_mut(field::COUNTER.start - PRIMARY_HEADER_LEN..) {
        c.copy_from_slice(&counter.to_be_bytes());
    }
    encode_packet(
        PacketType::Telecommand,
        apid::TELECOMMAND,
        sequence_count,
        &secondary,
        telecommand,
        Some(key),
        out,
    )
}

/// Parses one telemetry packet (exactly `bytes`, no framing) and checks its tag under `key`
/// (the telemetry key). Freshness of its counter is the
/// [`TelemetryVerifier`](crate::TelemetryVerifier)'s business.
pub fn parse_telemetry(bytes: &[u8], key: &AuthKey) -> Result<(TelemetryHeader, Telemetry), Error> {
    let tm = open_telemetry(bytes)?;
    key.verify(tm.signed, tm.tag)?;
    tm.decode()
}

/// A telemetry packet whose envelope checked, before its tag is.
pub(crate) struct OpenTelemetry<'a> {
    primary: PrimaryHeader,
    time: MissionTime,
    pub(crate) counter: u32,
    pub(crate) signed: &'a [u8],
    pub(crate) tag: &'a [u8],
    payload: &'a [u8],
}

impl OpenTelemetry<'_> {
    pub(crate) fn decode(&self) -> Result<(TelemetryHeader, Telemetry), Error> {
        let apid = self.primary.apid;
        let telemetry: Telemetry = decode_payload(self.payload, Telemetry::MESSAGE_TYPES)?;
        if telemetry.apid() != apid {
            return Err(Error::ApidMismatch {
                apid,
                expected: telemetry.apid(),
            });
        }
        let header = TelemetryHeader {
            primary: self.primary,
            protocol_version: PROTOCOL_VERSION,
            time: self.time,
            counter: self.counter,
        };
        Ok((header, telemetry))
    }
}

pub(crate) fn open_telemetry(bytes: &[u8]) -> Result<OpenTelemetry<'_>, Error> {
    let envelope = open_envelope(bytes, PacketType::Telemetry, TM_SECONDARY_HEADER_LEN)?;
    let apid = envelope.primary.apid;
    if !apid::is_telemetry(apid) {
        return Err(Error::UnknownApid(apid));
    }
    let (payload, tag, signed) = split_tag(bytes, envelope.body)?;
    Ok(OpenTelemetry {
        primary: envelope.primary,
        time: envelope.time,
        counter: read_u32(bytes, field::COUNTER.start),
        signed,
        tag,
        payload,
    })
}

/// A packet's payload, tag, and signed bytes (everything before the tag).
type TaggedParts<'a> = (&'a [u8], &'a [u8], &'a [u8]);

/// The payload, the tag, and the signed bytes (everything before the tag) of a packet whose
/// envelope checked.
fn split_tag<'a>(bytes: &'a [u8], body: &'a [u8]) -> Result<TaggedParts<'a>, Error> {
    let payload_len = body
        .len()
        .checked_sub(TAG_LEN)
        .ok_or(Error::TruncatedTag { len: body.len() })?;
    let (payload, tag) = body.split_at_checked(payload_len).ok_or(Error::BadTag)?;
    let tag_start = bytes.len().saturating_sub(CRC_LEN + TAG_LEN);
    let signed = bytes.get(..tag_start).ok_or(Error::BadTag)?;
    Ok((payload, tag, signed))
}

/// Parses and authenticates one telecommand packet (exactly `bytes`, no framing), and on
/// success records its counter in `verifier` so that the same packet is never accepted twice.
/// A telecommand under the verifier's pending key does not confirm that key: the caller does
/// ([`TelecommandHeader::key_used`]).
pub fn parse_telecommand(
    bytes: &[u8],
    verifier: &mut TelecommandVerifier,
) -> Result<(TelecommandHeader, Telecommand), Error> {
    let envelope = open_envelope(bytes, PacketType::Telecommand, TC_SECONDARY_HEADER_LEN)?;
    if envelope.primary.apid != apid::TELECOMMAND {
        return Err(Error::UnknownApid(envelope.primary.apid));
    }
    let (payload, tag, signed) = split_tag(bytes, envelope.body)?;
    let key_used = verifier.authenticate(signed, tag)?;
    let counter = read_u32(bytes, field::COUNTER.start);
    verifier.check_counter(counter)?;
    let telecommand: Telecommand = decode_payload(payload, Telecommand::MESSAGE_TYPES)?;
    verifier.accept(counter);
    let mut tag_bytes = [0u8; TAG_LEN];
    tag_bytes.copy_from_slice(tag);
    let header = TelecommandHeader {
        primary: envelope.primary,
        protocol_version: PROTOCOL_VERSION,
        time: envelope.time,
        counter,
        tag: tag_bytes,
        key_used,
    };
    Ok((header, telecommand))
}

fn write_common_secondary(secondary: &mut [u8], time: MissionTime) {
    if let Some(v) = secondary.first_mut() {
        *v = PROTOCOL_VERSION;
    }
    if let Some(t) = secondary.get_mut(1..9) {
        t.copy_from_slice(&time.micros.to_be_bytes());
    }
}

fn encode_packet(
    packet_type: PacketType,
    apid: u16,
    sequence_count: u16,
    secondary: &[u8],
    payload: &impl Serialize,
    key: Option<&AuthKey>,
    out: &mut [u8],
) -> Result<usize, Error> {
    let capacity = out.len();
    let too_small = || {
        if capacity < MTU {
            Error::BufferTooSmall { capacity }
        } else {
            Error::MessageTooLarge
        }
    };
    let limit = capacity.min(MTU);
    let out = out.get_mut(..limit).ok_or_else(too_small)?;
    let payload_start = PRIMARY_HEADER_LEN + secondary.len();
    let trailer_len = key.map_or(0, |_| TAG_LEN) + CRC_LEN;
    let payload_end_max = limit.checked_sub(trailer_len).ok_or_else(too_small)?;
    let payload_area = out
        .get_mut(payload_start..payload_end_max)
        .ok_or_else(too_small)?;
    let payload_len = match postcard::to_slice(payload, payload_area) {
        Ok(written) => written.len(),
        Err(postcard::Error::SerializeBufferFull) => return Err(too_small()),
        Err(_) => return Err(Error::MalformedPayload(PayloadFault::BadEncoding)),
    };
    let payload_end = payload_start + payload_len;
    let total = payload_end + trailer_len;
    let primary = PrimaryHeader::unsegmented(
        packet_type,
        apid,
        sequence_count,
        total - PRIMARY_HEADER_LEN,
    )?;
    out.get_mut(..PRIMARY_HEADER_LEN)
        .ok_or_else(too_small)?
        .copy_from_slice(&primary.to_bytes());
    out.get_mut(PRIMARY_HEADER_LEN..payload_start)
        .ok_or_else(too_small)?
        .copy_from_slice(secondary);
    let mut crc_start = payload_end;
    if let Some(key) = key {
        let tag = key.tag(out.get(..payload_end).ok_or_else(too_small)?)?;
        out.get_mut(payload_end..payload_end + TAG_LEN)
            .ok_or_else(too_small)?
            .copy_from_slice(&tag);
        crc_start += TAG_LEN;
    }
    let crc = PACKET_CRC.checksum(out.get(..crc_start).ok_or_else(too_small)?);
    out.get_mut(crc_start..total)
        .ok_or_else(too_small)?
        .copy_from_slice(&crc.to_be_bytes());
    Ok(total)
}

/// The checked outside of a packet: header, time, and the bytes between secondary header and
/// CRC (payload, plus tag for telecommands).
struct Envelope<'a> {
    primary: PrimaryHeader,
    time: MissionTime,
    body: &'a [u8],
}

fn open_envelope(
    bytes: &[u8],
    expected_type: PacketType,
    secondary_len: usize,
) -> Result<Envelope<'_>, Error> {
    let reader = SpacePacketReader::new_checked(bytes)?;
    let total = reader.packet().len();
    if bytes.len() > total {
        return Err(Error::TrailingBytes {
            expected: total,
            got: bytes.len(),
        });
    }
    if total > MTU {
        return Err(Error::PacketTooLarge { len: total });
    }
    if PACKET_CRC.checksum(bytes) != 0 {
        return Err(Error::BadCrc);
    }
    let primary = reader.header();
    if primary.version != CCSDS_VERSION {
        return Err(Error::UnsupportedCcsdsVersion(primary.version));
    }
    if primary.packet_type != expected_type {
        return Err(Error::WrongPacketType);
    }
    if !primary.secondary_header {
        return Err(Error::MissingSecondaryHeader);
    }
    if primary.sequence_flags != SequenceFlags::Unsegmented {
        return Err(Error::SegmentedPacket(primary.sequence_flags as u8));
    }
    let body_start = PRIMARY_HEADER_LEN + secondary_len;
    let body_end = total.checked_sub(CRC_LEN).filter(|end| *end >= body_start);
    let body =
        body_end
            .and_then(|end| bytes.get(body_start..end))
            .ok_or(Error::TruncatedPacket {
                needed: body_start + CRC_LEN,
                got: total,
            })?;
    let version = bytes.get(field::PROTOCOL_VERSION).copied().unwrap_or(0);
    if version != PROTOCOL_VERSION {
        return Err(Error::UnknownProtocolVersion(version));
    }
    let mut time = [0u8; 8];
    if let Some(t) = bytes.get(field::TIME) {
        time.copy_from_slice(t);
    }
    Ok(Envelope {
        primary,
        time: MissionTime::from_micros(u64::from_be_bytes(time)),
        body,
    })
}

fn read_u32(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(s) = bytes.get(at..at + 4) {
        b.copy_from_slice(s);
    }
    u32::from_be_bytes(b)
}

/// Decodes a postcard payload whose first varint is the message type.
fn decode_payload<T: DeserializeOwned + Serialize>(
    payload: &[u8],
    message_types: u32,
) -> Result<T, Error> {
    if payload.is_empty() {
        return Err(Error::EmptyPayload);
    }
    let message_type = leading_varint(payload)?;
    if message_type >= message_types {
        return Err(Error::UnknownMessageType(message_type));
    }
    let (value, rest) = postcard::take_from_bytes::<T>(payload)
        .map_err(|e| Error::MalformedPayload(PayloadFault::from_postcard(&e)))?;
    if !rest.is_empty() {
        return Err(Error::TrailingPayloadBytes { extra: rest.len() });
    }
    // postcard also reads overlong varints (0x80 0x00 for 0); accept only the one encoding the
    // encoder writes, so every message has exactly one byte string on the wire.
    let canonical =
        postcard::serialize_with_flavor(&value, CanonicalCheck::new(payload)).unwrap_or(false);
    if !canonical {
        return Err(Error::MalformedPayload(PayloadFault::NonCanonical));
    }
    Ok(value)
}

/// A postcard output flavor that compares what would be written with the received payload,
/// without a buffer; `finalize` says whether they are identical.
struct CanonicalCheck<'a> {
    expected: &'a [u8],
    matches: bool,
}

impl<'a> CanonicalCheck<'a> {
    const fn new(expected: &'a [u8]) -> Self {
        Self {
            expected,
            matches: true,
        }
    }
}

impl postcard::ser_flavors::Flavor for CanonicalCheck<'_> {
    type Output = bool;

    fn try_extend(&mut self, data: &[u8]) -> postcard::Result<()> {
        match self.expected.split_at_checked(data.len()) {
            Some((head, tail)) if head == data => self.expected = tail,
            _ => self.matches = false,
        }
        if self.matches {
            Ok(())
        } else {
            Err(postcard::Error::SerializeBufferFull)
        }
    }

    fn try_push(&mut self, data: u8) -> postcard::Result<()> {
        self.try_extend(&[data])
    }

    fn finalize(self) -> postcard::Result<bool> {
        Ok(self.matches && self.expected.is_empty())
    }
}

/// The unsigned LEB128 varint (postcard's u32 encoding) at the start of `bytes`.
fn leading_varint(bytes: &[u8]) -> Result<u32, Error> {
    let mut value: u32 = 0;
    for (i, byte) in bytes.iter().take(5).enumerate() {
        let bits = u32::from(byte & 0x7F);
        let shift = 7 * i as u32;
        if shift == 28 && bits > 0x0F {
            break;
        }
        value |= bits << shift;
        if byte & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err(Error::MalformedPayload(PayloadFault::BadVarint))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TelecommandCreator;

    #[test]
    fn leading_varint_decodes_leb128() {
        assert_eq!(leading_varint(&[0x05]), Ok(5));
        assert_eq!(leading_varint(&[0x80, 0x01]), Ok(128));
        assert_eq!(
            leading_varint(&[0xFF, 0xFF, 0xFF, 0xFF, 0x0F]),
            Ok(u32::MAX)
        );
        assert!(leading_varint(&[0xFF, 0xFF, 0xFF, 0xFF, 0x1F]).is_err());
        assert!(leading_varint(&[0x80]).is_err());
    }

    #[test]
    fn crc_of_whole_packet_is_zero() {
        let mut buf = [0u8; MTU];
        let len = encode_telemetry(
            3,
            MissionTime::from_micros(7),
            1,
            &Telemetry::Pong { token: 9 },
            &AuthKey::test_key().telemetry_key(),
            &mut buf,
        )
        .unwrap();
        assert_eq!(PACKET_CRC.checksum(&buf[..len]), 0);
        assert_eq!(len, TM_OVERHEAD + 2);
    }

    #[test]
    fn telecommand_roundtrip_and_replay_rejected() {
        let key = AuthKey::test_key();
        let mut creator = TelecommandCreator::new(AuthKey::test_key(), 5);
        let mut buf = [0u8; MTU];
        let tc = Telecommand::AcknowledgeImage { image_id: 42 };
        let len = creator
            .emit(MissionTime::from_micros(1), &tc, &mut buf)
            .unwrap();
        let mut verifier = TelecommandVerifier::new(key);
        let (header, parsed) = parse_telecommand(&buf[..len], &mut verifier).unwrap();
        assert_eq!(parsed, tc);
        assert_eq!(header.counter, 5);
        assert_eq!(header.primary.sequence_count, 0);
        assert_eq!(
            parse_telecommand(&buf[..len], &mut verifier),
            Err(Error::ReplayedCounter { counter: 5 })
        );
        assert_eq!(creator.next_counter(), Some(6));
        assert_eq!(creator.next_sequence_count(), 1);
    }

    #[test]
    fn small_buffer_is_reported_as_such() {
        let mut buf = [0u8; 10];
        assert_eq!(
            encode_telemetry(
                0,
                MissionTime::default(),
                0,
                &Telemetry::Pong { token: 1 },
                &AuthKey::test_key(),
                &mut buf
            ),
            Err(Error::BufferTooSmall { capacity: 10 })
        );
    }
}
