//! CCSDS Space Packet primary header (CCSDS 133.0-B-2, section 4.1.3), bit-exact.
//!
//! ```text
//!  byte 0        byte 1        byte 2        byte 3        byte 4        byte 5
//! |vvv t s aaa | aaaaaaaa  | ff cccccc  | cccccccc  | llllllll  | llllllll  |
//!  v: packet version number (0), t: type (0 TM, 1 TC), s: secondary header flag,
//!  a: 11-bit APID, f: sequence flags, c: 14-bit sequence count,
//!  l: packet data length = (bytes after the primary header) - 1, big-endian.
//! ```
//!
//! [`SpacePacketReader`] is a zero-copy view: once `new_checked` succeeds, no accessor can fail
//! or panic. [`PrimaryHeader`] is the owned form that the creators fill in and emit.
#![deny(clippy::indexing_slicing)]

use crate::Error;

/// Byte ranges of the primary header fields.
pub mod field {
    use core::ops::Range;

    /// Packet identification: version (3 bits), type (1), secondary header flag (1), APID (11).
    pub const PACKET_ID: Range<usize> = 0..2;
    /// Packet sequence control: sequence flags (2 bits), sequence count (14).
    pub const SEQUENCE_CONTROL: Range<usize> = 2..4;
    /// Packet data length: bytes after the primary header, minus one.
    pub const DATA_LENGTH: Range<usize> = 4..6;
}

/// Length of the primary header in bytes.
pub const PRIMARY_HEADER_LEN: usize = 6;
/// The only packet version number defined by CCSDS 133.0-B (binary 000, "version 1").
pub const CCSDS_VERSION: u8 = 0;
/// Largest APID (11 bits). 0x7FF is reserved by CCSDS for idle packets.
pub const MAX_APID: u16 = 0x07FF;
/// Largest sequence count (14 bits); the count wraps to 0 after it.
pub const MAX_SEQUENCE_COUNT: u16 = 0x3FFF;
/// Number of distinct sequence counts (the modulus of the 14-bit counter).
pub const SEQUENCE_COUNT_MODULUS: u32 = 0x4000;

/// The packet type bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PacketType {
    /// Telemetry, lander to ground (bit value 0).
    Telemetry = 0,
    /// Telecommand, ground to lander (bit value 1).
    Telecommand = 1,
}

/// The two sequence flag bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SequenceFlags {
    /// Continuation segment of user data (0b00).
    Continuation = 0b00,
    /// First segment (0b01).
    First = 0b01,
    /// Last segment (0b10).
    Last = 0b10,
    /// Unsegmented user data (0b11): the only value this protocol emits or accepts.
    Unsegmented = 0b11,
}

impl SequenceFlags {
    /// The flags from their two-bit value (higher bits ignored).
    pub const fn from_bits(bits: u8) -> Self {
        match bits & 0b11 {
            0b00 => Self::Continuation,
            0b01 => Self::First,
            0b10 => Self::Last,
            _ => Self::Unsegmented,
        }
    }
}

/// The primary header as plain values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PrimaryHeader {
    /// Packet version number, 3 bits; always [`CCSDS_VERSION`] when emitted.
    pub version: u8,
    /// Telemetry or telecommand.
    pub packet_type: PacketType,
    /// Whether a secondary header follows; always true in this protocol.
    pub secondary_header: bool,
    /// Application process identifier, 11 bits (see [`crate::apid`]).
    pub apid: u16,
    /// Sequence flags.
    pub sequence_flags: SequenceFlags,
    /// Sequence count, 14 bits, per APID.
    pub sequence_count: u16,
    /// Packet data length field: bytes after the primary header, minus one.
    pub data_length: u16,
}

impl PrimaryHeader {
    /// An unsegmented header with a secondary header for a data field of `data_field_len` bytes.
    ///
    /// Fails with [`Error::UnknownApid`] if `apid` does not fit 11 bits and with
    /// [`Error::MessageTooLarge`] if the data field is empty or longer than 65 536 bytes.
    /// The sequence count is taken modulo 2^14.
    pub fn unsegmented(
        packet_type: PacketType,
        apid: u16,
        sequence_count: u16,
        data_field_len: usize,
    ) -> Result<Self, Error> {
        if apid > MAX_APID {
            return Err(Error::UnknownApid(apid));
        }
        let data_length = data_field_len
            .checked_sub(1)
            .and_then(|l| u16::try_from(l).ok())
            .ok_or(Error::MessageTooLarge)?;
        Ok(Self {
            version: CCSDS_VERSION,
            packet_type,
            secondary_header: true,
            apid,
            sequence_flags: SequenceFlags::Unsegmented,
            sequence_count: sequence_count & MAX_SEQUENCE_COUNT,
            data_length,
        })
    }

    /// Total packet length in bytes that this header announces.
    pub const fn packet_len(&self) -> usize {
        PRIMARY_HEADER_LEN + self.data_length as usize + 1
    }

    /// The six header bytes, big-endian as CCSDS 133.0-B prescribes. Out-of-range field values
    /// are masked to their bit widths.
    pub const fn to_bytes(&self) -> [u8; PRIMARY_HEADER_LEN] {
        let id: u16 = ((self.version as u16 & 0b111) << 13)
            | ((self.packet_type as u16) << 12)
            | ((self.secondary_header as u16) << 11)
            | (self.apid & MAX_APID);
        let seq: u16 =
            ((self.sequence_flags as u16) << 14) | (self.sequence_count & MAX_SEQUENCE_COUNT);
        let id = id.to_be_bytes();
        let seq = seq.to_be_bytes();
        let len = self.data_length.to_be_bytes();
        [id[0], id[1], seq[0], seq[1], len[0], len[1]]
    }

    /// Decodes the six header bytes. Every bit pattern is a valid header.
    pub const fn from_bytes(bytes: &[u8; PRIMARY_HEADER_LEN]) -> Self {
        let id = u16::from_be_bytes([bytes[0], bytes[1]]);
        let seq = u16::from_be_bytes([bytes[2], bytes[3]]);
        Self {
            version: (id >> 13) as u8,
            packet_type: if id & 0x1000 != 0 {
                PacketType::Telecommand
            } else {
                PacketType::Telemetry
            },
            secondary_header: id & 0x0800 != 0,
            apid: id & MAX_APID,
            sequence_flags: SequenceFlags::from_bits((seq >> 14) as u8),
            sequence_count: seq & MAX_SEQUENCE_COUNT,
            data_length: u16::from_be_bytes([bytes[4], bytes[5]]),
        }
    }
}

/// Zero-copy view of one space packet at the start of a buffer.
#[derive(Debug, Clone, Copy)]
pub struct SpacePacketReader<'a> {
    header: &'a [u8; PRIMARY_HEADER_LEN],
    packet: &'a [u8],
    data_field: &'a [u8],
    remainder: &'a [u8],
}

impl<'a> SpacePacketReader<'a> {
    /// Checks that `buf` starts with a primary header and holds the whole packet it announces.
    ///
    /// Bytes after the packet are allowed (use [`Self::remainder`] on a stream of packets);
    /// [`crate::parse_telemetry`] and [`crate::parse_telecommand`] insist on an exact length.
    pub fn new_checked(buf: &'a [u8]) -> Result<Self, Error> {
        let header = buf
            .first_chunk::<PRIMARY_HEADER_LEN>()
            .ok_or(Error::TruncatedPacket {
                needed: PRIMARY_HEADER_LEN,
                got: buf.len(),
            })?;
        let len = PrimaryHeader::from_bytes(header).packet_len();
        let packet = buf.get(..len).ok_or(Error::TruncatedPacket {
            needed: len,
            got: buf.len(),
        })?;
        let data_field = packet.get(PRIMARY_HEADER_LEN..).unwrap_or_default();
        let remainder = buf.get(len..).unwrap_or_default();
        Ok(Self {
            header,
            packet,
            data_field,
            remainder,
        })
    }

    /// The header as plain values.
    pub const fn header(&self) -> PrimaryHeader {
        PrimaryHeader::from_bytes(self.header)
    }

    /// Packet version number (3 bits).
    pub const fn version(&self) -> u8 {
        self.header[0] >> 5
    }

    /// Telemetry or telecommand.
    pub const fn packet_type(&self) -> PacketType {
        self.header().packet_type
    }

    /// Secondary header flag.
    pub const fn has_secondary_header(&self) -> bool {
        self.header[0] & 0x08 != 0
    }

    /// APID (11 bits).
    pub const fn apid(&self) -> u16 {
        u16::from_be_bytes([self.header[0], self.header[1]]) & MAX_APID
    }

    /// Sequence flags.
    pub const fn sequence_flags(&self) -> SequenceFlags {
        SequenceFlags::from_bits(self.header[2] >> 6)
    }

    /// Sequence count (14 bits).
    pub const fn sequence_count(&self) -> u16 {
        u16::from_be_bytes([self.header[2], self.header[3]]) & MAX_SEQUENCE_COUNT
    }

    /// The packet data length field (bytes after the primary header, minus one).
    pub const fn data_length(&self) -> u16 {
        u16::from_be_bytes([self.header[4], self.header[5]])
    }

    /// The whole packet, header included, exactly as long as the header announces.
    pub const fn packet(&self) -> &'a [u8] {
        self.packet
    }

    /// The packet data field: everything after the primary header.
    pub const fn data_field(&self) -> &'a [u8] {
        self.data_field
    }

    /// The bytes of `buf` after this packet (the next packet of a concatenated stream).
    pub const fn remainder(&self) -> &'a [u8] {
        self.remainder
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_bits_match_ccsds_layout() {
        // Hand-assembled: version 0, TC, sec hdr, APID 0x123, unsegmented, count 0x2345,
        // data length 0x0102.
        let h = PrimaryHeader {
            version: 0,
            packet_type: PacketType::Telecommand,
            secondary_header: true,
            apid: 0x123,
            sequence_flags: SequenceFlags::Unsegmented,
            sequence_count: 0x2345,
            data_length: 0x0102,
        };
        let bytes = h.to_bytes();
        assert_eq!(bytes, [0b0001_1001, 0x23, 0b1110_0011, 0x45, 0x01, 0x02]);
        assert_eq!(PrimaryHeader::from_bytes(&bytes), h);
    }

    #[test]
    fn reader_fields_agree_with_owned_header() {
        let h = PrimaryHeader::unsegmented(PacketType::Telemetry, 0x7FE, 0x3FFF, 3).unwrap();
        let mut buf = [0u8; 9];
        buf[..6].copy_from_slice(&h.to_bytes());
        let r = SpacePacketReader::new_checked(&buf).unwrap();
        assert_eq!(r.version(), 0);
        assert_eq!(r.packet_type(), PacketType::Telemetry);
        assert!(r.has_secondary_header());
        assert_eq!(r.apid(), 0x7FE);
        assert_eq!(r.sequence_flags(), SequenceFlags::Unsegmented);
        assert_eq!(r.sequence_count(), 0x3FFF);
        assert_eq!(r.data_length(), 2);
        assert_eq!(r.data_field().len(), 3);
        assert_eq!(r.header(), h);
        assert!(r.remainder().is_empty());
        let mut two = [0u8; 12];
        two[..9].copy_from_slice(&buf);
        two[9..].copy_from_slice(&[7, 8, 9]);
        let r = SpacePacketReader::new_checked(&two).unwrap();
        assert_eq!(r.packet(), &buf[..]);
        assert_eq!(r.remainder(), &[7, 8, 9]);
    }

    #[test]
    fn reader_rejects_short_buffers() {
        assert_eq!(
            SpacePacketReader::new_checked(&[0; 5]).unwrap_err(),
            Error::TruncatedPacket { needed: 6, got: 5 }
        );
        // Header says 4 data bytes, only 3 present.
        let buf = [0x08, 0x01, 0xC0, 0x00, 0x00, 0x03, 1, 2, 3];
        assert_eq!(
            SpacePacketReader::new_checked(&buf).unwrap_err(),
            Error::TruncatedPacket { needed: 10, got: 9 }
        );
    }

    #[test]
    fn creator_rejects_wide_apid_and_empty_data_field() {
        assert_eq!(
            PrimaryHeader::unsegmented(PacketType::Telemetry, 0x800, 0, 1),
            Err(Error::UnknownApid(0x800))
        );
        assert_eq!(
            PrimaryHeader::unsegmented(PacketType::Telemetry, 1, 0, 0),
            Err(Error::MessageTooLarge)
        );
    }
}
