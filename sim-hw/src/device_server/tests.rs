//! The device server's own tests: answers by request, the non-volatile file, the stream.

use super::*;
use crate::hardware::SimHardware;
use crate::scene::Scene;
use device_wire::encode_request;

fn server(dir: &Path) -> DeviceServer {
    let mut scene = Scene::default().with_image_size(64);
    scene.link.loss = 0.0;
    let (hal, _clock, control) = SimHardware::build(&scene).unwrap();
    DeviceServer::new(hal, control, dir.join("frame.bin"))
}

fn ask(s: &mut DeviceServer, time_us: u64, body: Request) -> Response {
    s.answer(&RequestFrame {
        sequence: 1,
        time_us,
        body,
    })
    .body
}

#[test]
fn slew_settles_in_the_firmware_s_time_and_captures_match_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = server(dir.path());
    let Response::Description(d) = ask(&mut s, 0, Request::Describe) else {
        panic!("no description")
    };
    assert_eq!((d.width, d.height), (64, 64));
    let slew = Request::PanTiltCommand {
        pan: 0.1,
        tilt: 0.5,
    };
    assert_eq!(ask(&mut s, 0, slew), Response::Done);
    assert_eq!(
        ask(&mut s, 1000, Request::PanTiltSettled),
        Response::Settled(false)
    );
    // Ten seconds later by the firmware's clock the head has settled.
    assert_eq!(
        ask(&mut s, 10_000_000, Request::PanTiltSettled),
        Response::Settled(true)
    );
    let roi = device_wire::WireRoi {
        x: 0,
        y: 0,
        width: 64,
        height: 64,
    };
    let Response::Frame(f) = ask(&mut s, 10_000_000, Request::CapturePair(roi)) else {
        panic!("no frame")
    };
    let bytes = std::fs::read(f.path.as_str()).unwrap();
    assert_eq!(f.pixels, 2 * 64 * 64);
    assert_eq!(bytes.len(), 4 * 64 * 64);
    assert_eq!(protocol::image_crc32(&bytes), f.crc32);
    // The rendered terrain is not blank: most pixels are lit.
    let lit = bytes
        .chunks(2)
        .filter(|b| u16::from_le_bytes([b[0], b[1]]) > 0)
        .count();
    assert!(lit > 2 * 64 * 64 / 2, "{lit} lit pixels");
}

#[test]
fn refuses_an_roi_outside_the_sensor_by_kind() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = server(dir.path());
    let roi = device_wire::WireRoi {
        x: 60,
        y: 0,
        width: 10,
        height: 1,
    };
    assert_eq!(
        ask(&mut s, 0, Request::CapturePair(roi)),
        Response::Failed(WireErrorKind::OutOfRange)
    );
}

#[test]
fn non_volatile_memory_reads_back_what_was_written_and_refuses_past_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = server(dir.path());
    let data = NvChunk::from_slice(&[1, 2, 3, 4]).unwrap();
    let write = Request::NvWrite {
        offset: 100,
        data: data.clone(),
    };
    assert_eq!(ask(&mut s, 0, write), Response::Done);
    assert_eq!(
        ask(
            &mut s,
            0,
            Request::NvRead {
                offset: 100,
                len: 4
            }
        ),
        Response::NvData(data)
    );
    // Erased memory reads 0xff (sim-hw's SimNvMemory).
    assert_eq!(
        ask(
            &mut s,
            0,
            Request::NvRead {
                offset: 104,
                len: 2
            }
        ),
        Response::NvData(NvChunk::from_slice(&[0xff, 0xff]).unwrap())
    );
    let end = crate::nv_memory::NV_MEMORY_BYTES - 1;
    assert_eq!(
        ask(
            &mut s,
            0,
            Request::NvRead {
                offset: end,
                len: 2
            }
        ),
        Response::Failed(WireErrorKind::OutOfRange)
    );
    assert_eq!(
        ask(&mut s, 0, Request::NvRead { offset: 0, len: 65 }),
        Response::Failed(WireErrorKind::OutOfRange)
    );
}

#[test]
fn non_volatile_memory_in_a_file_outlives_the_server_and_a_wrong_size_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("nv-memory.bin");
    let data = NvChunk::from_slice(&[9, 8, 7]).unwrap();
    let mut s = server(dir.path()).with_nv_file(file.clone()).unwrap();
    let write = Request::NvWrite {
        offset: 4000,
        data: data.clone(),
    };
    assert_eq!(ask(&mut s, 0, write), Response::Done);
    drop(s);
    // A new server (a new QEMU run) over the same file reads what the first one stored.
    let mut s = server(dir.path()).with_nv_file(file.clone()).unwrap();
    let read = Request::NvRead {
        offset: 4000,
        len: 3,
    };
    assert_eq!(ask(&mut s, 0, read), Response::NvData(data));
    std::fs::write(&file, [0u8; 100]).unwrap();
    let Err(e) = server(dir.path()).with_nv_file(file) else {
        panic!("a 100-byte file taken as the memory")
    };
    let message = e.to_string();
    assert!(
        message.contains("nv-memory.bin") && message.contains("holds 100 bytes"),
        "{message}"
    );
}

#[test]
fn answers_over_a_stream_and_skips_garbage() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = server(dir.path());
    // A frame that deframes but is no request (two bytes: shorter than any header).
    let mut input = vec![0x03, 0x01, 0x02, 0x00];
    let mut framed = [0u8; MAX_FRAME_LEN];
    let n = encode_request(
        &RequestFrame {
            sequence: 42,
            time_us: 0,
            body: Request::TetherRead,
        },
        &mut framed,
    )
    .unwrap();
    input.extend_from_slice(&framed[..n]);
    let mut stream = Duplex {
        input: std::io::Cursor::new(input),
        output: Vec::new(),
    };
    let stats = s
        .serve_stream(&mut stream, &AtomicBool::new(false))
        .unwrap();
    assert_eq!((stats.answered, stats.rejected), (1, 1));
    let packet = &stream.output[..stream.output.len() - 1];
    let mut decoded = [0u8; MAX_PACKET_LEN];
    let len = protocol::unframe(packet, &mut decoded).unwrap();
    let answer = device_wire::decode_response(&decoded[..len]).unwrap();
    assert_eq!(answer.sequence, 42);
    assert!(matches!(answer.body, Response::Tether { .. }), "{answer:?}");
}

struct Duplex {
    input: std::io::Cursor<Vec<u8>>,
    output: Vec<u8>,
}

impl Read for Duplex {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.input.read(buf)
    }
}

impl Write for Duplex {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.output.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
