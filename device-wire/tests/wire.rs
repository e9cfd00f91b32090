//! The device wire's bytes: golden vectors pin the encoding, round trips cover every message,
//! and mutated or random bytes always give an error, never a panic or a wrong message.

use device_wire::{
    DeviceDescription, DriveState, FrameFile, MAX_FRAME_LEN, MAX_NV_CHUNK, MAX_PACKET_LEN, NvChunk,
    Request, RequestFrame, Response, ResponseFrame, WIRE_VERSION, WireError, WireErrorKind,
    WireRoi, WireSide, decode_request, decode_response, encode_request, encode_response,
};
use proptest::prelude::*;
use protocol::{DeframeEvent, Deframer};

/// Encodes, then deframes the bytes the way a receiver does.
fn packet_of(framed: &[u8]) -> Vec<u8> {
    let mut deframer = Deframer::<MAX_PACKET_LEN>::new();
    let mut packets = Vec::new();
    deframer.feed(framed, |e| {
        if let DeframeEvent::Frame(f) = e {
            packets.push(f.to_vec());
        }
    });
    assert_eq!(packets.len(), 1, "one frame in {framed:02x?}");
    packets.pop().unwrap()
}

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xffff, no reflection, no final xor) bit by bit,
/// written here so the golden vectors do not check the codec's CRC with the codec's own table.
fn crc16_ccitt_false(bytes: &[u8]) -> u16 {
    let mut crc = 0xffffu16;
    for &byte in bytes {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

#[test]
fn the_test_s_own_crc_matches_the_published_check_value() {
    // The catalogue's check value of CRC-16/CCITT-FALSE over "123456789".
    assert_eq!(crc16_ccitt_false(b"123456789"), 0x29b1);
}

/// The packet's last two bytes are the big-endian CRC of the rest, by the test's own CRC.
fn assert_crc(packet: &[u8]) {
    let (covered, crc) = packet.split_at(packet.len() - 2);
    assert_eq!(
        crc,
        crc16_ccitt_false(covered).to_be_bytes(),
        "{packet:02x?}"
    );
}

fn request_packet(r: &RequestFrame) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode_request(r, &mut out).unwrap();
    packet_of(&out[..n])
}

fn response_packet(r: &ResponseFrame) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode_response(r, &mut out).unwrap();
    packet_of(&out[..n])
}

#[test]
fn golden_settled_request_and_answer() {
    let request = RequestFrame {
        sequence: 0x0102,
        time_us: 0x0000_0000_0012_d687, // 1.234567 s
        body: Request::PanTiltSettled,
    };
    let mut framed = [0u8; MAX_FRAME_LEN];
    let n = encode_request(&request, &mut framed).unwrap();
    // version 1, sequence 0x0102, time BE, postcard variant 2 (PanTiltSettled), CRC-16 BE;
    // COBS replaces the five zero bytes of the time field and ends with the delimiter.
    let packet = request_packet(&request);
    assert_eq!(
        &packet[..12],
        &[0x01, 0x01, 0x02, 0, 0, 0, 0, 0, 0x12, 0xd6, 0x87, 0x02]
    );
    // CRC 0x02f9: python3 binascii.crc_hqx(packet[..12], 0xffff), and the test's own CRC.
    assert_eq!(&packet[12..], &[0x02, 0xf9]);
    assert_crc(&packet);
    assert_eq!(
        &framed[..n],
        &[
            0x04, 0x01, 0x01, 0x02, 0x01, 0x01, 0x01, 0x01, 0x07, 0x12, 0xd6, 0x87, 0x02, 0x02,
            0xf9, 0x00
        ][..]
    );
    let answer = ResponseFrame {
        sequence: 0x0102,
        body: Response::Settled(true),
    };
    let packet = response_packet(&answer);
    // version, sequence, variant 2 (Settled), bool true.
    // CRC 0xd5ca (python3 binascii.crc_hqx over those five bytes, 0xffff).
    assert_eq!(&packet, &[0x01, 0x01, 0x02, 0x02, 0x01, 0xd5, 0xca]);
    assert_crc(&packet);
    assert_eq!(decode_response(&packet).unwrap(), answer);
}

#[test]
fn golden_capture_pair_request() {
    let request = RequestFrame {
        sequence: 7,
        time_us: 0,
        body: Request::CapturePair(WireRoi {
            x: 1,
            y: 2,
            width: 300,
            height: 4,
        }),
    };
    let packet = request_packet(&request);
    // variant 5, then the ROI's u16 varints: 1, 2, 300 = 0xac 0x02, 4.
    assert_eq!(
        &packet[11..packet.len() - 2],
        &[0x05, 0x01, 0x02, 0xac, 0x02, 0x04]
    );
    assert_crc(&packet);
    assert_eq!(decode_request(&packet).unwrap(), request);
}

#[test]
fn golden_non_volatile_memory_requests_and_answer() {
    let write = RequestFrame {
        sequence: 7,
        time_us: 0,
        body: Request::NvWrite {
            offset: 300,
            data: NvChunk::from_slice(&[0xaa, 0xbb, 0xcc]).unwrap(),
        },
    };
    let packet = request_packet(&write);
    // Appended variants: NvWrite is 14, then offset 300 = 0xac 0x02, length 3, the bytes.
    assert_eq!(
        &packet[11..packet.len() - 2],
        &[0x0e, 0xac, 0x02, 0x03, 0xaa, 0xbb, 0xcc]
    );
    assert_crc(&packet);
    assert_eq!(decode_request(&packet).unwrap(), write);
    let read = RequestFrame {
        sequence: 8,
        time_us: 0,
        body: Request::NvRead { offset: 5, len: 64 },
    };
    let packet = request_packet(&read);
    // NvRead is 13: offset 5, len 64.
    assert_eq!(&packet[11..packet.len() - 2], &[0x0d, 0x05, 0x40]);
    assert_crc(&packet);
    assert_eq!(decode_request(&packet).unwrap(), read);
    let answer = ResponseFrame {
        sequence: 8,
        body: Response::NvData(NvChunk::from_slice(&[0x01, 0xff]).unwrap()),
    };
    let packet = response_packet(&answer);
    // NvData is response variant 8 (after Failed), length 2, the bytes.
    assert_eq!(&packet[3..packet.len() - 2], &[0x08, 0x02, 0x01, 0xff]);
    assert_crc(&packet);
    assert_eq!(decode_response(&packet).unwrap(), answer);
}

#[test]
fn the_largest_non_volatile_write_fits_the_packet() {
    let frame = RequestFrame {
        sequence: u16::MAX,
        time_us: u64::MAX,
        body: Request::NvWrite {
            offset: u32::MAX,
            data: NvChunk::from_slice(&[0xff; MAX_NV_CHUNK]).unwrap(),
        },
    };
    let packet = request_packet(&frame);
    // 11 header + 1 variant + 5 offset + 1 length + 64 bytes + 2 CRC = 84 bytes of the 160.
    assert_eq!(packet.len(), 84);
    assert_crc(&packet);
    assert_eq!(decode_request(&packet).unwrap(), frame);
}

fn nv_chunk() -> impl Strategy<Value = NvChunk> {
    prop::collection::vec(any::<u8>(), 0..=MAX_NV_CHUNK)
        .prop_map(|v| NvChunk::from_slice(&v).unwrap())
}

#[test]
fn rejects_a_packet_of_another_version_by_name() {
    let mut packet = request_packet(&RequestFrame {
        sequence: 1,
        time_us: 5,
        body: Request::Describe,
    });
    packet[0] = WIRE_VERSION + 1;
    let n = packet.len();
    let crc = protocol::packet::PACKET_CRC.checksum(&packet[..n - 2]);
    packet[n - 2..].copy_from_slice(&crc.to_be_bytes());
    assert_eq!(
        decode_request(&packet),
        Err(WireError::UnknownVersion(WIRE_VERSION + 1))
    );
}

#[test]
fn rejects_short_and_trailing_packets() {
    assert_eq!(
        decode_response(&[1, 0]),
        Err(WireError::Truncated { len: 2 })
    );
    // A valid body followed by one extra byte, with a correct CRC over both.
    let mut packet = response_packet(&ResponseFrame {
        sequence: 3,
        body: Response::Done,
    });
    let n = packet.len();
    packet.insert(n - 2, 0x00);
    let crc = protocol::packet::PACKET_CRC.checksum(&packet[..n - 1]);
    let m = packet.len();
    packet[m - 2..].copy_from_slice(&crc.to_be_bytes());
    assert_eq!(
        decode_response(&packet),
        Err(WireError::TrailingBytes { extra: 1 })
    );
}

#[test]
fn the_largest_message_fits_the_packet() {
    let path: heapless::String<{ device_wire::MAX_PATH_LEN }> =
        core::iter::repeat_n('p', device_wire::MAX_PATH_LEN).collect();
    let frame = ResponseFrame {
        sequence: u16::MAX,
        body: Response::Frame(FrameFile {
            pixels: u32::MAX,
            crc32: u32::MAX,
            path,
        }),
    };
    let packet = response_packet(&frame);
    // 3 header + 1 variant + 5 + 5 + 1 + 96 + 2 CRC = 113 bytes of the 160.
    assert_eq!(packet.len(), 113);
    assert_eq!(decode_response(&packet).unwrap(), frame);
}

fn f32_any() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn roi() -> impl Strategy<Value = WireRoi> {
    (any::<u16>(), any::<u16>(), any::<u16>(), any::<u16>()).prop_map(|(x, y, width, height)| {
        WireRoi {
            x,
            y,
            width,
            height,
        }
    })
}

fn request() -> impl Strategy<Value = Request> {
    prop_oneof![
        Just(Request::Describe),
        (f32_any(), f32_any()).prop_map(|(pan, tilt)| Request::PanTiltCommand { pan, tilt }),
        Just(Request::PanTiltSettled),
        Just(Request::PanTiltCounts),
        Just(Request::PanTiltStop),
        roi().prop_map(Request::CapturePair),
        (any::<bool>(), roi()).prop_map(|(l, r)| Request::Capture(
            if l { WireSide::Left } else { WireSide::Right },
            r
        )),
        any::<u8>().prop_map(Request::LedsSet),
        f32_any().prop_map(Request::DriveTurn),
        f32_any().prop_map(Request::DriveStraight),
        Just(Request::DriveStatus),
        Just(Request::DriveStop),
        Just(Request::TetherRead),
        (any::<u32>(), any::<u8>()).prop_map(|(offset, len)| Request::NvRead { offset, len }),
        (any::<u32>(), nv_chunk()).prop_map(|(offset, data)| Request::NvWrite { offset, data }),
    ]
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        (
            any::<u16>(),
            any::<u16>(),
            any::<u8>(),
            f32_any(),
            f32_any(),
            any::<u8>()
        )
            .prop_map(
                |(width, height, bits, a, b, led_count)| Response::Description(DeviceDescription {
                    width,
                    height,
                    bits,
                    pan_rad_per_count: a,
                    tilt_rad_per_count: b,
                    pan_range: [a, b],
                    tilt_range: [b, a],
                    led_count,
                    tether_length_m: a,
                })
            ),
        Just(Response::Done),
        any::<bool>().prop_map(Response::Settled),
        (any::<i32>(), any::<i32>()).prop_map(|(pan, tilt)| Response::Counts { pan, tilt }),
        (any::<u32>(), any::<u32>(), "[a-z/._0-9]{0,96}").prop_map(|(pixels, crc32, p)| {
            Response::Frame(FrameFile {
                pixels,
                crc32,
                path: heapless::String::try_from(p.as_str()).unwrap(),
            })
        }),
        f32_any().prop_map(|r| Response::Drive(DriveState::Moving(r))),
        Just(Response::Drive(DriveState::Stuck)),
        (f32_any(), f32_any()).prop_map(|(payout_m, tension_n)| Response::Tether {
            payout_m,
            tension_n
        }),
        Just(Response::Failed(WireErrorKind::Timeout)),
        nv_chunk().prop_map(Response::NvData),
    ]
}

/// NaN-tolerant equality: the wire carries the bits.
fn same_bits<T: core::fmt::Debug>(a: &T, b: &T) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

proptest! {
    #[test]
    fn every_request_round_trips(sequence in any::<u16>(), time_us in any::<u64>(), body in request()) {
        let r = RequestFrame { sequence, time_us, body };
        let back = decode_request(&request_packet(&r)).unwrap();
        prop_assert!(same_bits(&back, &r), "{back:?} != {r:?}");
    }

    #[test]
    fn every_response_round_trips(sequence in any::<u16>(), body in response()) {
        let r = ResponseFrame { sequence, body };
        let back = decode_response(&response_packet(&r)).unwrap();
        prop_assert!(same_bits(&back, &r), "{back:?} != {r:?}");
    }

    /// CRC-16 detects every burst of up to 16 bits, so any one corrupted byte is caught.
    #[test]
    fn any_corrupted_byte_is_caught(body in request(), at in any::<prop::sample::Index>(), flip in 1u8..) {
        let mut packet = request_packet(&RequestFrame { sequence: 9, time_us: 77, body });
        let i = at.index(packet.len());
        packet[i] ^= flip;
        prop_assert!(decode_request(&packet).is_err());
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let mut deframer = Deframer::<MAX_PACKET_LEN>::new();
        deframer.feed(&bytes, |e| {
            if let DeframeEvent::Frame(f) = e {
                let _ = decode_request(f);
                let _ = decode_response(f);
            }
        });
        let _ = decode_request(&bytes);
        let _ = decode_response(&bytes);
    }

    /// A frame survives garbage before it: the receiver resynchronises at the delimiter.
    #[test]
    fn resynchronises_after_garbage(garbage in prop::collection::vec(1u8.., 0..300), seq in any::<u16>()) {
        let r = ResponseFrame { sequence: seq, body: Response::Settled(false) };
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode_response(&r, &mut out).unwrap();
        let mut stream = garbage.clone();
        stream.push(0);
        stream.extend_from_slice(&out[..n]);
        let mut deframer = Deframer::<MAX_PACKET_LEN>::new();
        let mut got = Vec::new();
        deframer.feed(&stream, |e| {
            if let DeframeEvent::Frame(f) = e && let Ok(m) = decode_response(f) {
                got.push(m);
            }
        });
        prop_assert_eq!(got.last(), Some(&r));
    }
}
