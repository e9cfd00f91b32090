//! The device server (issue 15, item 2): the simulated world's devices served over the device
//! wire (`device_wire`) to the lander firmware on the emulated board, whose UART1 is a socket.
//!
//! Each request carries the firmware's mission time; the server first runs its world up to that
//! time ([`SimControl::set_time`], never backwards), so slews, rover motion and tether follow
//! the firmware's clock. A capture renders the region through the same [`SimHal`] the
//! host-linked lander uses, writes its pixels as little-endian `u16`s to the frame file and
//! answers with the file's path, pixel count and CRC-32: the pixels never cross the UART (see
//! `device_wire`). A request that does not decode gets no answer (the firmware times out and
//! says so), and is counted.
//!
//! The board's non-volatile memory (`NvRead`, `NvWrite`) is the server's [`SimNvMemory`]: it
//! outlives a reset of the emulated board, and with [`DeviceServer::with_nv_file`] also the
//! server and QEMU (the bytes are loaded from the file at start and written back after every
//! write), as an FRAM on the board would.

use std::io::{ErrorKind as IoErrorKind, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use device_wire::{
    DeviceDescription, FrameFile, MAX_FRAME_LEN, MAX_NV_CHUNK, MAX_PACKET_LEN, NvChunk, Request,
    RequestFrame, Response, ResponseFrame, WireErrorKind, decode_request, encode_response,
};
use hal::{
    CameraSide, Instant, PanTilt, PanTiltUnit, Roi, RoverDrive, RoverLeds, StereoCamera, Tether,
};
use protocol::{DeframeEvent, Deframer};

use crate::SimError;
use crate::hardware::{SimControl, SimHal};
use crate::nv_memory::{NV_MEMORY_BYTES, SimNvMemory};

/// How often a waiting server looks at its stop flag.
const POLL_INTERVAL: Duration = Duration::from_millis(50);

/// What the server has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Requests answered.
    pub answered: u64,
    /// Frames that did not decode as a request (no answer sent).
    pub rejected: u64,
    /// Captures served.
    pub captures: u64,
    /// Pixels written to the frame file.
    pub pixels: u64,
    /// Requests left unanswered on purpose (a silenced server: a device that stops answering).
    pub ignored: u64,
    /// Answers sent with a wrong checksum on purpose (a corrupting server).
    pub corrupted: u64,
}

/// The devices of one simulated world, answering device-wire requests.
pub struct DeviceServer {
    hal: SimHal,
    control: SimControl,
    frame_path: PathBuf,
    stats: ServeStats,
    silent: Arc<AtomicBool>,
    corrupt: Arc<AtomicBool>,
    delay_ms: Arc<AtomicU64>,
    journal: Arc<Mutex<Vec<&'static str>>>,
    nv_file: Option<PathBuf>,
}

/// Requests the journal keeps (the oldest are dropped past this).
const JOURNAL_LEN: usize = 4096;

impl DeviceServer {
    /// A server for `hal` (driven in time through `control`) that writes captures to
    /// `frame_path` (an absolute path the board can open, at most
    /// [`device_wire::MAX_PATH_LEN`] bytes).
    pub fn new(hal: SimHal, control: SimControl, frame_path: PathBuf) -> Self {
        Self {
            hal,
            control,
            frame_path,
            stats: ServeStats::default(),
            silent: Arc::new(AtomicBool::new(false)),
            corrupt: Arc::new(AtomicBool::new(false)),
            delay_ms: Arc::new(AtomicU64::new(0)),
            journal: Arc::new(Mutex::new(Vec::new())),
            nv_file: None,
        }
    }

    /// Keeps the board's non-volatile memory in `path`: loaded from it now when it exists
    /// (it must hold exactly [`NV_MEMORY_BYTES`] bytes), erased memory otherwise, and written
    /// back (to a temporary file, then renamed) after every `NvWrite`, so the memory outlives
    /// this server and the QEMU process.
    pub fn with_nv_file(mut self, path: PathBuf) -> Result<Self, SimError> {
        let io = |source| SimError::Io {
            path: path.clone(),
            source,
        };
        let memory = match std::fs::read(&path) {
            Ok(bytes) if bytes.len() == NV_MEMORY_BYTES as usize => SimNvMemory::from_bytes(bytes),
            Ok(bytes) => {
                return Err(io(std::io::Error::new(
                    IoErrorKind::InvalidData,
                    format!(
                        "holds {} bytes; the board's non-volatile memory has {NV_MEMORY_BYTES}",
                        bytes.len()
                    ),
                )));
            }
            Err(e) if e.kind() == IoErrorKind::NotFound => SimNvMemory::new(NV_MEMORY_BYTES),
            Err(e) => return Err(io(e)),
        };
        self.hal.nv = memory;
        self.nv_file = Some(path);
        Ok(self)
    }

    /// Writes the non-volatile memory to its file, when it has one.
    fn save_nv(&self) -> Result<(), WireErrorKind> {
        let Some(path) = &self.nv_file else {
            return Ok(());
        };
        let staged = path.with_extension("writing");
        std::fs::write(&staged, self.hal.nv.bytes()).map_err(|_| WireErrorKind::Other)?;
        std::fs::rename(&staged, path).map_err(|_| WireErrorKind::Other)
    }

    /// A flag that, once set, makes the server read requests and answer none: the devices
    /// stop answering (issue 15, "Bad input").
    pub fn silence_flag(&self) -> Arc<AtomicBool> {
        self.silent.clone()
    }

    /// The world's control handle (truth queries, faults).
    pub fn control(&self) -> &SimControl {
        &self.control
    }

    /// Counters so far.
    pub fn stats(&self) -> ServeStats {
        self.stats
    }

    /// A flag that, once set, makes the server answer every request with its CRC's last byte
    /// flipped: a device whose answers arrive damaged (issue 15, "Bad input").
    pub fn corruption_flag(&self) -> Arc<AtomicBool> {
        self.corrupt.clone()
    }

    /// Milliseconds the server waits before sending each answer (0 by default): a device that
    /// answers slowly but in time.
    pub fn delay_flag(&self) -> Arc<AtomicU64> {
        self.delay_ms.clone()
    }

    /// The names of the requests answered so far, oldest first (the last [`JOURNAL_LEN`]).
    pub fn journal(&self) -> Arc<Mutex<Vec<&'static str>>> {
        self.journal.clone()
    }

    /// Answers one request, after running the world to the request's time.
    pub fn answer(&mut self, request: &RequestFrame) -> ResponseFrame {
        self.control.set_time(Instant::from_micros(request.time_us));
        if let Ok(mut journal) = self.journal.lock() {
            if journal.len() >= JOURNAL_LEN {
                journal.remove(0);
            }
            journal.push(request.body.name());
        }
        let body = self
            .serve(request.body.clone())
            .unwrap_or_else(Response::Failed);
        self.stats.answered += 1;
        ResponseFrame {
            sequence: request.sequence,
            body,
        }
    }

    fn serve(&mut self, request: Request) -> Result<Response, WireErrorKind> {
        let hw = &mut self.hal;
        let done = |r: Result<(), hal::ErrorKind>| r.map(|()| Response::Done).map_err(Into::into);
        match request {
            Request::Describe => Ok(Response::Description(describe(hw))),
            Request::PanTiltCommand { pan, tilt } => {
                done(hw.pan_tilt.command(PanTilt { pan, tilt }))
            }
            Request::PanTiltSettled => Ok(Response::Settled(hw.pan_tilt.is_settled()?)),
            Request::PanTiltCounts => {
                let c = hw.pan_tilt.read_counts()?;
                Ok(Response::Counts {
                    pan: c.pan,
                    tilt: c.tilt,
                })
            }
            Request::PanTiltStop => done(hw.pan_tilt.stop()),
            Request::CapturePair(roi) => self.capture(roi.into(), None),
            Request::Capture(side, roi) => self.capture(roi.into(), Some(side.into())),
            Request::LedsSet(mask) => done(hw.leds.set(mask)),
            Request::DriveTurn(angle) => done(hw.drive.start_turn(angle)),
            Request::DriveStraight(distance) => done(hw.drive.start_drive(distance)),
            Request::DriveStatus => Ok(Response::Drive(hw.drive.status()?.into())),
            Request::DriveStop => done(hw.drive.stop()),
            Request::NvRead { offset, len } => {
                let mut buf = [0u8; MAX_NV_CHUNK];
                let buf = buf
                    .get_mut(..usize::from(len))
                    .ok_or(WireErrorKind::OutOfRange)?;
                hal::NonVolatileMemory::read(&mut hw.nv, offset, buf)?;
                NvChunk::from_slice(buf)
                    .map(Response::NvData)
                    .map_err(|_| WireErrorKind::OutOfRange)
            }
            Request::NvWrite { offset, data } => {
                // A torn write (fault injection) keeps its written prefix in the file too.
                let written = hal::NonVolatileMemory::write(&mut hw.nv, offset, &data);
                self.save_nv()?;
                done(written)
            }
            Request::TetherRead => {
                let t = hw.tether.read()?;
                Ok(Response::Tether {
                    payout_m: t.payout_m,
                    tension_n: t.tension_n,
                })
            }
            _ => Err(WireErrorKind::Other),
        }
    }

    /// Exposes one camera (`side`) or both, writes the pixels and names the file.
    fn capture(&mut self, roi: Roi, side: Option<CameraSide>) -> Result<Response, WireErrorKind> {
        let n = roi.pixels();
        let mut pixels = vec![0u16; if side.is_some() { n } else { 2 * n }];
        match side {
            Some(side) => self.hal.camera.capture(side, roi, &mut pixels)?,
            None => {
                let (left, right) = pixels.split_at_mut(n);
                self.hal.camera.capture_pair(roi, left, right)?;
            }
        }
        let bytes: Vec<u8> = pixels.iter().flat_map(|p| p.to_le_bytes()).collect();
        let path = frame_path_on_wire(&self.frame_path)?;
        std::fs::write(&self.frame_path, &bytes).map_err(|_| WireErrorKind::Full)?;
        self.stats.captures += 1;
        self.stats.pixels += pixels.len() as u64;
        Ok(Response::Frame(FrameFile {
            pixels: u32::try_from(pixels.len()).map_err(|_| WireErrorKind::OutOfRange)?,
            crc32: protocol::image_crc32(&bytes),
            path,
        }))
    }

    /// Serves requests from `stream` until it closes or `stop` is set; a read timeout on the
    /// stream lets the flag be seen.
    pub fn serve_stream<S: Read + Write>(
        &mut self,
        stream: &mut S,
        stop: &AtomicBool,
    ) -> std::io::Result<ServeStats> {
        let mut deframer = Deframer::<MAX_PACKET_LEN>::new();
        let mut buf = [0u8; 4096];
        let mut requests = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            let n = match stream.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if matches!(e.kind(), IoErrorKind::WouldBlock | IoErrorKind::TimedOut) => {
                    continue;
                }
                Err(e) if e.kind() == IoErrorKind::Interrupted => continue,
                Err(e) if board_gone(&e) => break,
                Err(e) => return Err(e),
            };
            deframer.feed(&buf[..n], |event| {
                if let DeframeEvent::Frame(packet) = event {
                    requests.push(decode_request(packet));
                }
            });
            for request in requests.drain(..) {
                let Ok(request) = request else {
                    self.stats.rejected += 1;
                    continue;
                };
                if self.silent.load(Ordering::Relaxed) {
                    self.stats.ignored += 1;
                    continue;
                }
                let answer = self.answer(&request);
                let delay = self.delay_ms.load(Ordering::Relaxed);
                if delay > 0 {
                    std::thread::sleep(Duration::from_millis(delay));
                }
                let mut out = [0u8; MAX_FRAME_LEN];
                let len = encode_response(&answer, &mut out).map_err(|e| {
                    std::io::Error::other(format!("device answer does not encode: {e:?}"))
                })?;
                let len = if self.corrupt.load(Ordering::Relaxed) {
                    self.stats.corrupted += 1;
                    corrupt_frame(&mut out, len)
                } else {
                    len
                };
                match stream.write_all(&out[..len]) {
                    Ok(()) => {}
                    Err(e) if board_gone(&e) => return Ok(self.stats),
                    Err(e) => return Err(e),
                }
            }
        }
        Ok(self.stats)
    }

    /// Connects to the board's device UART at `addr` (QEMU's socket server), retrying for up to
    /// `connect_for`, and serves it until it closes or `stop` is set.
    pub fn serve_tcp(
        &mut self,
        addr: &str,
        connect_for: Duration,
        stop: &AtomicBool,
    ) -> std::io::Result<ServeStats> {
        let mut stream = connect_retrying(addr, || TcpStream::connect(addr), connect_for, stop)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(POLL_INTERVAL))?;
        self.serve_stream(&mut stream, stop)
    }

    /// As [`serve_tcp`](Self::serve_tcp), over QEMU's Unix-domain socket server at `path`
    /// (no port to pick, so no race for a free one).
    pub fn serve_unix(
        &mut self,
        path: &Path,
        connect_for: Duration,
        stop: &AtomicBool,
    ) -> std::io::Result<ServeStats> {
        let what = path.display().to_string();
        let mut stream = connect_retrying(
            &what,
            || std::os::unix::net::UnixStream::connect(path),
            connect_for,
            stop,
        )?;
        stream.set_read_timeout(Some(POLL_INTERVAL))?;
        self.serve_stream(&mut stream, stop)
    }
}

/// Calls `connect` until it succeeds, `connect_for` has passed or `stop` is set (QEMU may not
/// listen yet); the error names `what`.
fn connect_retrying<S>(
    what: &str,
    connect: impl Fn() -> std::io::Result<S>,
    connect_for: Duration,
    stop: &AtomicBool,
) -> std::io::Result<S> {
    let start = std::time::Instant::now();
    loop {
        match connect() {
            Ok(s) => return Ok(s),
            Err(e) if start.elapsed() >= connect_for || stop.load(Ordering::Relaxed) => {
                return Err(std::io::Error::new(
                    e.kind(),
                    format!("device UART at {what}: {e}"),
                ));
            }
            Err(_) => std::thread::sleep(POLL_INTERVAL),
        }
    }
}

/// Re-frames the framed answer in `out` (`len` bytes) with the last byte of its CRC flipped;
/// returns the new length.
/// Whether an I/O error means the board closed its end (QEMU stopped or reset its chardev):
/// the end of the service, not a failure of it.
fn board_gone(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        IoErrorKind::ConnectionReset
            | IoErrorKind::ConnectionAborted
            | IoErrorKind::BrokenPipe
            | IoErrorKind::UnexpectedEof
    )
}

fn corrupt_frame(out: &mut [u8; MAX_FRAME_LEN], len: usize) -> usize {
    let mut packet = [0u8; MAX_PACKET_LEN];
    let Ok(n) = protocol::unframe(&out[..len], &mut packet) else {
        return len;
    };
    if let Some(last) = packet[..n].last_mut() {
        *last ^= 0x5a;
    }
    protocol::frame_packet(&packet[..n], out).unwrap_or(len)
}

/// The devices' constant properties.
fn describe(hw: &SimHal) -> DeviceDescription {
    let format = hw.camera.format();
    let scale = hw.pan_tilt.scale();
    let limits = hw.pan_tilt.limits();
    DeviceDescription {
        width: format.width,
        height: format.height,
        bits: format.bits,
        pan_rad_per_count: scale.pan_rad_per_count,
        tilt_rad_per_count: scale.tilt_rad_per_count,
        pan_range: [limits.pan_min, limits.pan_max],
        tilt_range: [limits.tilt_min, limits.tilt_max],
        led_count: hw.leds.count(),
        tether_length_m: hw.tether.max_length_m(),
    }
}

/// The frame file's path as the wire carries it; `OutOfRange` when it is not UTF-8 or too long.
fn frame_path_on_wire(
    path: &Path,
) -> Result<heapless::String<{ device_wire::MAX_PATH_LEN }>, WireErrorKind> {
    let text = path.to_str().ok_or(WireErrorKind::OutOfRange)?;
    heapless::String::try_from(text).map_err(|_| WireErrorKind::OutOfRange)
}

#[cfg(test)]
mod tests;
