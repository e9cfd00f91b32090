//! The lander's devices as clients of the device wire on UART1 (`device_wire`): one
//! [`DeviceBus`] that sends a request and waits for its answer with a deadline, and a `hal`
//! device per kind over it. A device that does not answer in time, or answers garbage, is a
//! `hal` error (`Timeout`, `Other`), which the lander turns into safe mode with an event naming
//! the device: never a hang.
//!
//! Captured pixels do not come over the wire: the answer names a host file, which the camera
//! pulls into the PSRAM scratch by semihosting and checks against the answer's CRC-32.

use core::cell::RefCell;

use device_wire::{
    DeviceDescription, FrameFile, MAX_FRAME_LEN, MAX_PACKET_LEN, Request, RequestFrame, Response,
    WireRoi, decode_response, encode_request,
};
use hal::{
    CameraSide, DriveStatus, EncoderCounts, EncoderScale, ErrorKind, ImageFormat, PanTilt,
    PanTiltLimits, Roi, TetherReading,
};
use protocol::{DeframeEvent, Deframer};

use crate::semihost::HostFile;
use crate::uart::{self, Port};
use crate::{clock, semihost, watchdog};

/// Longest wait for an answer to a control request (a slew, a reading), microseconds.
pub const CONTROL_TIMEOUT_US: u64 = 2_000_000;
/// Longest wait for a capture (the server renders the frame), microseconds.
pub const CAPTURE_TIMEOUT_US: u64 = 30_000_000;
/// After a request times out, how long every further request fails at once with `Timeout`
/// instead of waiting again, microseconds. All devices share UART1, so a silent server would
/// otherwise cost a whole timeout per request: the lander's safe stop alone asks three devices
/// up to three times each in one poll (9 × 2 s). One probe per quiet period bounds a poll's
/// waiting to one timeout, so the lander keeps answering the link while the devices are dead.
pub const QUIET_AFTER_TIMEOUT_US: u64 = 1_000_000;

/// Counters of the device wire, for the board's log and measurements.
#[derive(Debug, Clone, Copy, Default)]
pub struct BusStats {
    /// Requests sent.
    pub requests: u32,
    /// Requests that timed out.
    pub timeouts: u32,
    /// Requests refused at once because the bus timed out less than
    /// [`QUIET_AFTER_TIMEOUT_US`] ago.
    pub quiet_refusals: u32,
    /// Answers dropped as corrupt (CRC, version, body).
    pub corrupt: u32,
    /// Answers to an earlier request, ignored.
    pub stale: u32,
    /// Timer ticks spent waiting for answers.
    pub wait_ticks: u64,
    /// Captures pulled into the scratch.
    pub captures: u32,
}

/// The client end of the device wire.
pub struct DeviceBus {
    sequence: u16,
    deframer: Deframer<MAX_PACKET_LEN>,
    /// Board time until which requests fail at once (0: the bus answered last time).
    quiet_until_us: u64,
    /// Counters so far.
    pub stats: BusStats,
}

impl DeviceBus {
    /// A bus with nothing sent yet.
    pub const fn new() -> Self {
        Self {
            sequence: 0,
            deframer: Deframer::new(),
            quiet_until_us: 0,
            stats: BusStats {
                requests: 0,
                timeouts: 0,
                quiet_refusals: 0,
                corrupt: 0,
                stale: 0,
                wait_ticks: 0,
                captures: 0,
            },
        }
    }

    /// Sends `request` and waits up to `timeout_us` for its answer. A refusal comes back as
    /// its `hal` kind; no answer in time is `Timeout`; a corrupt answer is `Other`.
    pub fn call(&mut self, request: Request, timeout_us: u64) -> Result<Response, ErrorKind> {
        if clock::now().micros < self.quiet_until_us {
            self.stats.quiet_refusals = self.stats.quiet_refusals.saturating_add(1);
            return Err(ErrorKind::Timeout);
        }
        let start = clock::ticks();
        let result = self.exchange(request, timeout_us);
        self.quiet_until_us = match result {
            Err(ErrorKind::Timeout) => clock::now().micros.saturating_add(QUIET_AFTER_TIMEOUT_US),
            _ => 0,
        };
        self.stats.wait_ticks = self
            .stats
            .wait_ticks
            .saturating_add(clock::ticks().saturating_sub(start));
        result
    }

    fn exchange(&mut self, request: Request, timeout_us: u64) -> Result<Response, ErrorKind> {
        self.sequence = self.sequence.wrapping_add(1);
        let sent_at = clock::now();
        let frame = RequestFrame {
            sequence: self.sequence,
            time_us: sent_at.micros,
            body: request,
        };
        // A delimiter first: whatever came before on the wire (a frame cut short) ends there
        // and cannot swallow this request.
        let mut out = [0u8; MAX_FRAME_LEN + 1];
        let n = match out.split_first_mut() {
            Some((_, frame_out)) => {
                1 + encode_request(&frame, frame_out).map_err(|_| ErrorKind::Other)?
            }
            None => return Err(ErrorKind::Other),
        };
        // An answer that came after its request timed out must not be taken for this one.
        uart::discard_received(Port::DeviceWire);
        self.deframer = Deframer::new();
        // All or nothing: a request is never left half-sent.
        if !uart::send_all(Port::DeviceWire, out.get(..n).unwrap_or_default()) {
            return Err(ErrorKind::Busy);
        }
        self.stats.requests = self.stats.requests.saturating_add(1);
        let deadline = sent_at.micros.saturating_add(timeout_us);
        let mut bytes = [0u8; 64];
        loop {
            let got = uart::receive(Port::DeviceWire, &mut bytes);
            for &byte in bytes.get(..got).unwrap_or_default() {
                let Some(DeframeEvent::Frame(packet)) = self.deframer.push(byte) else {
                    continue;
                };
                match decode_response(packet) {
                    Ok(r) if r.sequence == self.sequence => {
                        return match r.body {
                            Response::Failed(kind) => Err(kind.into()),
                            body => Ok(body),
                        };
                    }
                    Ok(_) => self.stats.stale = self.stats.stale.saturating_add(1),
                    Err(_) => {
                        self.stats.corrupt = self.stats.corrupt.saturating_add(1);
                        return Err(ErrorKind::Other);
                    }
                }
            }
            // No `wfi` while waiting: under QEMU's `-icount sleep=off` a sleeping guest's clock
            // jumps to the next timer event, so the 30 s capture deadline passed while the host
            // was still rendering a 1024² pair (measured: the capture timed out, safe mode).
            // This wait is bounded by its deadline, so it cannot hang: the watchdog is fed
            // while it lasts, and a slow device (a capture may take 30 s) does not reset the
            // board whatever the watchdog's period (`watchdog_s`). The watchdog guards the
            // unbounded rest: a poll that hangs in computation.
            watchdog::feed();
            if clock::now().micros >= deadline {
                self.stats.timeouts = self.stats.timeouts.saturating_add(1);
                return Err(ErrorKind::Timeout);
            }
        }
    }
}

impl Default for DeviceBus {
    fn default() -> Self {
        Self::new()
    }
}

/// The shared bus, borrowed for one call at a time.
pub type Bus = &'static RefCell<DeviceBus>;

pub(crate) fn call(bus: Bus, request: Request, timeout_us: u64) -> Result<Response, ErrorKind> {
    let mut bus = bus.try_borrow_mut().map_err(|_| ErrorKind::Busy)?;
    bus.call(request, timeout_us)
}

pub(crate) fn expect_done(bus: Bus, request: Request) -> Result<(), ErrorKind> {
    match call(bus, request, CONTROL_TIMEOUT_US)? {
        Response::Done => Ok(()),
        _ => Err(ErrorKind::Other),
    }
}

/// Reads the devices' constant properties.
pub fn describe(bus: Bus) -> Result<DeviceDescription, ErrorKind> {
    match call(bus, Request::Describe, CONTROL_TIMEOUT_US)? {
        Response::Description(d) => Ok(d),
        _ => Err(ErrorKind::Other),
    }
}

/// Why a device description cannot be used: the message names the field and the bound.
pub fn check_description(d: &DeviceDescription) -> Result<(), &'static str> {
    let side = 1..=crate::psram::MAX_FRAME_SIDE;
    if !side.contains(&usize::from(d.width)) || !side.contains(&usize::from(d.height)) {
        return Err(
            "boot: the camera's sensor is not 1 to 1024 pixels a side (the PSRAM scratch holds two 1024x1024 frames)",
        );
    }
    if !(1..=16).contains(&d.bits) {
        return Err("boot: the camera's bits per pixel are not 1 to 16");
    }
    let finite_range = |r: [f32; 2]| r[0].is_finite() && r[1].is_finite() && r[0] < r[1];
    if !finite_range(d.pan_range) || !finite_range(d.tilt_range) {
        return Err("boot: a pan-tilt range is not finite with min < max");
    }
    let scale = |x: f32| x.is_finite() && x > 0.0;
    if !scale(d.pan_rad_per_count) || !scale(d.tilt_rad_per_count) {
        return Err("boot: an encoder scale is not finite and positive");
    }
    if d.led_count > 8 {
        return Err("boot: more than 8 rover LEDs (the LED mask has 8 bits)");
    }
    if !scale(d.tether_length_m) {
        return Err("boot: the tether length is not finite and positive");
    }
    Ok(())
}

/// The pan-tilt unit.
pub struct BoardPanTilt {
    /// The bus.
    pub bus: Bus,
    /// The devices' properties.
    pub description: DeviceDescription,
}

impl hal::ErrorType for BoardPanTilt {
    type Error = ErrorKind;
}

impl hal::PanTiltUnit for BoardPanTilt {
    fn command(&mut self, target: PanTilt) -> Result<(), ErrorKind> {
        if !self.limits().contains(target) {
            return Err(ErrorKind::OutOfRange);
        }
        let request = Request::PanTiltCommand {
            pan: target.pan,
            tilt: target.tilt,
        };
        expect_done(self.bus, request)
    }

    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        match call(self.bus, Request::PanTiltSettled, CONTROL_TIMEOUT_US)? {
            Response::Settled(s) => Ok(s),
            _ => Err(ErrorKind::Other),
        }
    }

    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        match call(self.bus, Request::PanTiltCounts, CONTROL_TIMEOUT_US)? {
            Response::Counts { pan, tilt } => Ok(EncoderCounts { pan, tilt }),
            _ => Err(ErrorKind::Other),
        }
    }

    fn scale(&self) -> EncoderScale {
        self.description.scale()
    }

    fn limits(&self) -> PanTiltLimits {
        self.description.limits()
    }

    fn stop(&mut self) -> Result<(), ErrorKind> {
        expect_done(self.bus, Request::PanTiltStop)
    }
}

/// The stereo camera.
pub struct BoardCamera {
    /// The bus.
    pub bus: Bus,
    /// The devices' properties.
    pub description: DeviceDescription,
}

impl BoardCamera {
    fn frame(&mut self, request: Request) -> Result<FrameFile, ErrorKind> {
        if let Ok(mut bus) = self.bus.try_borrow_mut() {
            bus.stats.captures = bus.stats.captures.wrapping_add(1);
        }
        match call(self.bus, request, CAPTURE_TIMEOUT_US)? {
            Response::Frame(f) => Ok(f),
            _ => Err(ErrorKind::Other),
        }
    }

    fn checked(&self, roi: Roi, buffers: &[usize]) -> Result<(), ErrorKind> {
        let fits = roi.fits(&self.description.format());
        if !fits || buffers.iter().any(|&len| len < roi.pixels()) {
            return Err(ErrorKind::OutOfRange);
        }
        Ok(())
    }
}

/// The frame files' CRC-32 ([`protocol::IMAGE_CRC`]'s algorithm, CRC-32/ISO-HDLC) with
/// slice-by-16 tables (16 KiB of flash) instead of one 1 KiB table: the check of a 1024² pair
/// (4 MiB) is most of the capture poll.
const FRAME_CRC: crc::Crc<u32, crc::Table<16>> =
    crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);

/// Pulls `file` into `outs` (each `pixels` long, in order) and checks its size and CRC-32.
fn pull_frame(
    file: &FrameFile,
    pixels: usize,
    outs: [&mut [u16]; 2],
    count: usize,
) -> Result<(), ErrorKind> {
    if file.pixels as usize != pixels * count {
        return Err(ErrorKind::SensorFault);
    }
    let mut host = HostFile::open(&file.path).map_err(|_| ErrorKind::SensorFault)?;
    let mut digest = FRAME_CRC.digest();
    for out in outs.into_iter().take(count) {
        let out = out.get_mut(..pixels).ok_or(ErrorKind::OutOfRange)?;
        host.read_pixels(out).map_err(|_| ErrorKind::SensorFault)?;
        digest.update(semihost::pixel_bytes(out));
    }
    if digest.finalize() != file.crc32 {
        return Err(ErrorKind::SensorFault);
    }
    Ok(())
}

impl hal::ErrorType for BoardCamera {
    type Error = ErrorKind;
}

impl hal::StereoCamera for BoardCamera {
    fn format(&self) -> ImageFormat {
        self.description.format()
    }

    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), ErrorKind> {
        self.checked(roi, &[left.len(), right.len()])?;
        let file = self.frame(Request::CapturePair(WireRoi::from(roi)))?;
        pull_frame(&file, roi.pixels(), [left, right], 2)
    }

    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), ErrorKind> {
        self.checked(roi, &[out.len()])?;
        let file = self.frame(Request::Capture(side.into(), WireRoi::from(roi)))?;
        pull_frame(&file, roi.pixels(), [out, &mut []], 1)
    }
}

/// The rover's LEDs.
pub struct BoardLeds {
    /// The bus.
    pub bus: Bus,
    /// The devices' properties.
    pub description: DeviceDescription,
}

impl hal::ErrorType for BoardLeds {
    type Error = ErrorKind;
}

impl hal::RoverLeds for BoardLeds {
    fn count(&self) -> u8 {
        self.description.led_count
    }

    fn set(&mut self, mask: u8) -> Result<(), ErrorKind> {
        expect_done(self.bus, Request::LedsSet(mask))
    }
}

/// The rover's drive.
pub struct BoardDrive {
    /// The bus.
    pub bus: Bus,
}

impl hal::ErrorType for BoardDrive {
    type Error = ErrorKind;
}

impl hal::RoverDrive for BoardDrive {
    fn start_turn(&mut self, angle: f32) -> Result<(), ErrorKind> {
        if !angle.is_finite() {
            return Err(ErrorKind::OutOfRange);
        }
        expect_done(self.bus, Request::DriveTurn(angle))
    }

    fn start_drive(&mut self, distance: f32) -> Result<(), ErrorKind> {
        if !distance.is_finite() {
            return Err(ErrorKind::OutOfRange);
        }
        expect_done(self.bus, Request::DriveStraight(distance))
    }

    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        match call(self.bus, Request::DriveStatus, CONTROL_TIMEOUT_US)? {
            Response::Drive(s) => Ok(s.into()),
            _ => Err(ErrorKind::Other),
        }
    }

    fn stop(&mut self) -> Result<(), ErrorKind> {
        expect_done(self.bus, Request::DriveStop)
    }
}

/// The tether sensors.
pub struct BoardTether {
    /// The bus.
    pub bus: Bus,
    /// The devices' properties.
    pub description: DeviceDescription,
}

impl hal::ErrorType for BoardTether {
    type Error = ErrorKind;
}

impl hal::Tether for BoardTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        match call(self.bus, Request::TetherRead, CONTROL_TIMEOUT_US)? {
            Response::Tether {
                payout_m,
                tension_n,
            } => Ok(TetherReading {
                payout_m,
                tension_n,
            }),
            _ => Err(ErrorKind::Other),
        }
    }

    fn max_length_m(&self) -> f32 {
        self.description.tether_length_m
    }
}
