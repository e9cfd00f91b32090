//! The one error type of the `protocol` crate boundary.
//!
//! Every decoder in this crate returns one of these for any byte string it cannot accept; none of
//! them panics. Each variant names what is wrong so that a lander can turn it into a
//! [`RejectReason`](crate::RejectReason) for a command NAK and a ground daemon can log it.

use core::fmt;

/// Why a packet, frame, payload or image transfer step was rejected.
///
/// Small and `Copy` so that flight code can store it in telemetry counters and events.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Error {
    /// Fewer bytes than a packet needs: shorter than a primary header, shorter than the length
    /// the primary header states, or too short to hold the secondary header and CRC.
    TruncatedPacket {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// More bytes than the primary header's data length states.
    TrailingBytes {
        /// Length the primary header states.
        expected: usize,
        /// Bytes present.
        got: usize,
    },
    /// The packet is longer than [`MTU`](crate::MTU).
    PacketTooLarge {
        /// Length of the packet in bytes.
        len: usize,
    },
    /// The CRC-16 trailer does not match the packet.
    BadCrc,
    /// The CCSDS packet version number is not 0 (CCSDS 133.0-B version 1).
    UnsupportedCcsdsVersion(u8),
    /// A telemetry packet where a telecommand was expected, or the reverse.
    WrongPacketType,
    /// The secondary header flag is clear; every packet of this protocol has one.
    MissingSecondaryHeader,
    /// The sequence flags are not "unsegmented" (0b11); this protocol never segments packets.
    SegmentedPacket(u8),
    /// The protocol version in the secondary header is not [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION).
    UnknownProtocolVersion(u8),
    /// The APID is not one this protocol assigns (see [`apid`](crate::apid)).
    UnknownApid(u16),
    /// The message type does not belong on the packet's APID.
    ApidMismatch {
        /// APID in the packet header.
        apid: u16,
        /// APID the message type is sent on.
        expected: u16,
    },
    /// A telecommand whose data field is too short to hold the 16-byte authentication tag.
    TruncatedTag {
        /// Bytes available for payload and tag together.
        len: usize,
    },
    /// The authentication tag does not match: wrong key or altered packet.
    BadTag,
    /// The anti-replay counter equals the last accepted one: the telecommand was replayed.
    ReplayedCounter {
        /// Counter of the rejected telecommand.
        counter: u32,
    },
    /// The anti-replay counter is below the last accepted one: an old telecommand.
    OldCounter {
        /// Counter of the rejected telecommand.
        counter: u32,
        /// Last counter the verifier accepted.
        last_accepted: u32,
    },
    /// The telecommand creator has used every anti-replay counter value; re-key.
    CounterExhausted,
    /// A re-keying names a key id not above the key in use or the one waiting for confirmation.
    StaleKeyId {
        /// The key id given.
        key_id: u16,
    },
    /// The payload is empty: no message type.
    EmptyPayload,
    /// The payload's message type (its first varint) is not one this protocol version knows.
    UnknownMessageType(u32),
    /// The payload does not decode as its message type.
    MalformedPayload(PayloadFault),
    /// The payload decoded but bytes are left over after it.
    TrailingPayloadBytes {
        /// Number of bytes left over.
        extra: usize,
    },
    /// The output buffer is too small for what is being written.
    BufferTooSmall {
        /// Capacity of the buffer given.
        capacity: usize,
    },
    /// The message would make a packet larger than [`MTU`](crate::MTU).
    MessageTooLarge,
    /// A COBS frame is malformed: a block runs past the end of the frame.
    MalformedFrame,
    /// A decoded frame would not fit in the buffer.
    FrameTooLarge,
    /// A chunk index is not below the image's chunk count.
    ChunkOutOfRange {
        /// Chunk index given.
        index: u16,
        /// Number of chunks of the image.
        count: u16,
    },
    /// A chunk carries the wrong number of bytes for its index.
    ChunkLength {
        /// Chunk index.
        index: u16,
        /// Bytes expected for that index.
        expected: usize,
        /// Bytes carried.
        got: usize,
    },
    /// A chunk or request names a different image than the transfer in progress.
    WrongImage {
        /// Image id of the transfer.
        expected: u32,
        /// Image id given.
        got: u32,
    },
    /// The image is larger than [`MAX_IMAGE_BYTES`](crate::MAX_IMAGE_BYTES).
    ImageTooLarge {
        /// Byte length of the image.
        len: u32,
    },
    /// Not every chunk of the image has arrived.
    ImageIncomplete {
        /// Distinct chunks received.
        received: u16,
        /// Chunks of the image.
        count: u16,
    },
    /// The reassembled image's CRC-32 does not match its manifest.
    ImageCrcMismatch {
        /// CRC-32 from the manifest.
        expected: u32,
        /// CRC-32 of the reassembled bytes.
        computed: u32,
    },
}

/// What postcard found wrong inside a payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PayloadFault {
    /// The payload ends in the middle of a field.
    UnexpectedEnd,
    /// A varint is longer than its type allows.
    BadVarint,
    /// A boolean byte is neither 0 nor 1.
    BadBool,
    /// An enum encoding postcard itself rejects.
    BadEnum,
    /// An option tag is neither 0 nor 1.
    BadOption,
    /// A value out of its range: an enum variant index inside the message that does not exist,
    /// or a bounded list longer than its capacity.
    OutOfRange,
    /// The payload decodes but is not the encoding this protocol writes (an overlong varint):
    /// rejected so that every message has exactly one wire form.
    NonCanonical,
    /// Any other encoding fault.
    BadEncoding,
}

impl PayloadFault {
    /// Classifies a postcard deserialisation error.
    pub(crate) fn from_postcard(error: &postcard::Error) -> Self {
        match error {
            postcard::Error::DeserializeUnexpectedEnd => Self::UnexpectedEnd,
            postcard::Error::DeserializeBadVarint => Self::BadVarint,
            postcard::Error::DeserializeBadBool => Self::BadBool,
            postcard::Error::DeserializeBadEnum => Self::BadEnum,
            postcard::Error::DeserializeBadOption => Self::BadOption,
            postcard::Error::SerdeDeCustom => Self::OutOfRange,
            _ => Self::BadEncoding,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TruncatedPacket { needed, got } => {
                write!(f, "truncated packet: {got} bytes, {needed} needed")
            }
            Self::TrailingBytes { expected, got } => {
                write!(
                    f,
                    "packet header says {expected} bytes but {got} are present"
                )
            }
            Self::PacketTooLarge { len } => {
                write!(f, "packet of {len} bytes exceeds the MTU of {}", crate::MTU)
            }
            Self::BadCrc => write!(f, "CRC-16 trailer does not match"),
            Self::UnsupportedCcsdsVersion(v) => write!(f, "CCSDS packet version {v} is not 0"),
            Self::WrongPacketType => write!(f, "wrong packet type (telemetry vs telecommand)"),
            Self::MissingSecondaryHeader => write!(f, "secondary header flag is clear"),
            Self::SegmentedPacket(flags) => {
                write!(f, "sequence flags {flags:#04b} are not unsegmented (0b11)")
            }
            Self::UnknownProtocolVersion(v) => write!(
                f,
                "protocol version {v} is unknown (this side speaks {})",
                crate::PROTOCOL_VERSION
            ),
            Self::UnknownApid(a) => write!(f, "APID {a:#05x} is not assigned"),
            Self::ApidMismatch { apid, expected } => {
                write!(
                    f,
                    "message sent on APID {apid:#05x} belongs on {expected:#05x}"
                )
            }
            Self::TruncatedTag { len } => write!(
                f,
                "telecommand has {len} bytes for payload and tag, less than the {}-byte tag",
                crate::TAG_LEN
            ),
            Self::BadTag => write!(
                f,
                "authentication tag does not match (wrong key or altered)"
            ),
            Self::ReplayedCounter { counter } => {
                write!(
                    f,
                    "replayed telecommand: counter {counter} already accepted"
                )
            }
            Self::OldCounter {
                counter,
                last_accepted,
            } => write!(
                f,
                "old telecommand: counter {counter} is below last accepted {last_accepted}"
            ),
            Self::CounterExhausted => write!(f, "anti-replay counter exhausted"),
            Self::StaleKeyId { key_id } => write!(
                f,
                "key id {key_id} is not above the key in use or the one pending"
            ),
            Self::EmptyPayload => write!(f, "empty payload"),
            Self::UnknownMessageType(t) => write!(f, "unknown message type {t}"),
            Self::MalformedPayload(fault) => write!(f, "malformed payload: {fault:?}"),
            Self::TrailingPayloadBytes { extra } => {
                write!(f, "{extra} bytes left over after the payload")
            }
            Self::BufferTooSmall { capacity } => {
                write!(f, "output buffer of {capacity} bytes is too small")
            }
            Self::MessageTooLarge => write!(f, "message does not fit in one MTU-sized packet"),
            Self::MalformedFrame => write!(f, "malformed COBS frame"),
            Self::FrameTooLarge => write!(f, "decoded frame does not fit in the buffer"),
            Self::ChunkOutOfRange { index, count } => {
                write!(f, "chunk {index} out of range: image has {count} chunks")
            }
            Self::ChunkLength {
                index,
                expected,
                got,
            } => write!(f, "chunk {index} carries {got} bytes, {expected} expected"),
            Self::WrongImage { expected, got } => {
                write!(f, "image {got} does not match transfer of image {expected}")
            }
            Self::ImageTooLarge { len } => write!(
                f,
                "image of {len} bytes exceeds the {} bytes one transfer can carry",
                crate::MAX_IMAGE_BYTES
            ),
            Self::ImageIncomplete { received, count } => {
                write!(f, "image incomplete: {received} of {count} chunks received")
            }
            Self::ImageCrcMismatch { expected, computed } => write!(
                f,
                "image CRC-32 {computed:#010x} does not match manifest {expected:#010x}"
            ),
        }
    }
}

impl core::error::Error for Error {}
