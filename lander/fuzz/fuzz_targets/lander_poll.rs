//! Fuzz the whole flight software (issue 16): [`lander::Lander::poll`] on a simulated board
//! whose uplink bytes and every device reading come from the fuzzer. The fuzzer does not know
//! the telecommand key, so nothing it sends can authenticate; whatever it does, the lander must
//!
//! * not panic (libFuzzer reports a panic as a crash),
//! * never command a motion: no rover turn or drive, no pan-tilt slew,
//! * never delete from mass memory once booted (boot's own clean-up of objects it cannot
//!   restore, `lander::persistence`, is not counted).
//!
//! The input is a little program: each step takes an opcode byte and its operands. Uplink
//! bytes go in raw or wrapped in a valid COBS frame (so the packet parser, not only the
//! deframer, sees them); readings set what the tether, encoders, drive, LEDs, memory, link and
//! non-volatile memory answer next, NaN and errors included; a poll advances the clock.
#![no_main]

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::rc::Rc;

use hal::{
    CameraSide, DriveFault, DriveStatus, EncoderCounts, EncoderScale, ErrorKind, ErrorType,
    Hardware, ImageFormat, Instant, Link, MassMemory, NonVolatileMemory, ObjectId, PanTilt,
    PanTiltLimits, PanTiltUnit, Roi, RoverDrive, RoverLeds, StereoCamera, Tether, TetherReading,
};
use libfuzzer_sys::fuzz_target;

/// Most steps of one input (bounds one run).
const MAX_STEPS: usize = 256;
/// Polls at the end, with nothing new on the link.
const FINAL_POLLS: usize = 4;

/// What every device answers next, and what the lander asked of them.
#[derive(Default)]
struct Board {
    up: VecDeque<u8>,
    link_credit: usize,
    link_fails: bool,
    tether: Option<TetherReading>,
    counts: Option<EncoderCounts>,
    scale: f32,
    settled: Option<bool>,
    drive_status: Option<DriveStatus>,
    stop_fails: bool,
    leds_fail: bool,
    memory_fails: Option<ErrorKind>,
    nv_fails: bool,
    /// Motions commanded: rover turns and drives, pan-tilt slews.
    motions: u32,
    /// Objects deleted from mass memory.
    deletions: u32,
}

type Shared = Rc<RefCell<Board>>;

fn err(e: Option<ErrorKind>) -> Result<(), ErrorKind> {
    e.map_or(Ok(()), Err)
}

/// One device of the board, sharing the board's state.
macro_rules! device {
    ($($name:ident),*) => {$(
        #[allow(dead_code)] // the camera reads no state
        struct $name(Shared);
        impl ErrorType for $name {
            type Error = ErrorKind;
        }
    )*};
}
device!(PanTiltDev, CameraDev, LedsDev, DriveDev, TetherDev, LinkDev);

impl PanTiltUnit for PanTiltDev {
    fn command(&mut self, _target: PanTilt) -> Result<(), ErrorKind> {
        self.0.borrow_mut().motions += 1;
        Ok(())
    }
    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        self.0.borrow().settled.ok_or(ErrorKind::Stalled)
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        self.0.borrow().counts.ok_or(ErrorKind::SensorFault)
    }
    fn scale(&self) -> EncoderScale {
        let q = self.0.borrow().scale;
        EncoderScale {
            pan_rad_per_count: q,
            tilt_rad_per_count: q,
        }
    }
    fn limits(&self) -> PanTiltLimits {
        PanTiltLimits {
            pan_min: -3.0,
            pan_max: 3.0,
            tilt_min: -0.5,
            tilt_max: 1.2,
        }
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        if self.0.borrow().stop_fails {
            Err(ErrorKind::Timeout)
        } else {
            Ok(())
        }
    }
}

impl StereoCamera for CameraDev {
    fn format(&self) -> ImageFormat {
        ImageFormat {
            width: 64,
            height: 48,
            bits: 12,
        }
    }
    fn capture_pair(
        &mut self,
        _roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), ErrorKind> {
        left.fill(4095);
        right.fill(4095);
        Ok(())
    }
    fn capture(&mut self, _side: CameraSide, _roi: Roi, out: &mut [u16]) -> Result<(), ErrorKind> {
        out.fill(4095);
        Ok(())
    }
}

impl RoverLeds for LedsDev {
    fn count(&self) -> u8 {
        4
    }
    fn set(&mut self, _mask: u8) -> Result<(), ErrorKind> {
        if self.0.borrow().leds_fail {
            Err(ErrorKind::Other)
        } else {
            Ok(())
        }
    }
}

impl RoverDrive for DriveDev {
    fn start_turn(&mut self, _angle: f32) -> Result<(), ErrorKind> {
        self.0.borrow_mut().motions += 1;
        Ok(())
    }
    fn start_drive(&mut self, _distance: f32) -> Result<(), ErrorKind> {
        self.0.borrow_mut().motions += 1;
        Ok(())
    }
    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        self.0.borrow().drive_status.ok_or(ErrorKind::Timeout)
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        if self.0.borrow().stop_fails {
            Err(ErrorKind::Timeout)
        } else {
            Ok(())
        }
    }
}

impl Tether for TetherDev {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        self.0.borrow().tether.ok_or(ErrorKind::SensorFault)
    }
    fn max_length_m(&self) -> f32 {
        40.0
    }
}

impl Link for LinkDev {
    fn writable(&mut self) -> usize {
        self.0.borrow().link_credit
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, ErrorKind> {
        let mut b = self.0.borrow_mut();
        if b.link_fails {
            return Err(ErrorKind::Timeout);
        }
        let n = bytes.len().min(b.link_credit);
        b.link_credit -= n;
        Ok(n)
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let mut b = self.0.borrow_mut();
        if b.link_fails {
            return Err(ErrorKind::Timeout);
        }
        let n = buf.len().min(b.up.len());
        for (slot, byte) in buf.iter_mut().zip(b.up.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }
}

/// Mass memory: objects in a map; every call may fail as the fuzzer says.
struct Memory {
    board: Shared,
    objects: BTreeMap<u32, (Vec<u8>, bool)>,
}

impl ErrorType for Memory {
    type Error = ErrorKind;
}

impl MassMemory for Memory {
    fn create(&mut self, id: ObjectId, _capacity: u32) -> Result<(), ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        if self.objects.contains_key(&id.0) {
            return Err(ErrorKind::Busy);
        }
        self.objects.insert(id.0, (Vec::new(), false));
        Ok(())
    }
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        let (bytes, sealed) = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        if *sealed || bytes.len() + data.len() > 1 << 20 {
            return Err(ErrorKind::Full);
        }
        bytes.extend_from_slice(data);
        Ok(())
    }
    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        let (_, sealed) = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        *sealed = true;
        Ok(())
    }
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        let (bytes, _) = self.objects.get(&id.0).ok_or(ErrorKind::NotFound)?;
        let rest = bytes.get(offset as usize..).unwrap_or_default();
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        Ok(n)
    }
    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        let (bytes, _) = self.objects.get(&id.0).ok_or(ErrorKind::NotFound)?;
        Ok(bytes.len() as u32)
    }
    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.board.borrow_mut().deletions += 1;
        self.objects.remove(&id.0);
        Ok(())
    }
    fn free_bytes(&mut self) -> u32 {
        1 << 24
    }
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        err(self.board.borrow().memory_fails)?;
        let above = after.map_or(0, |id| u64::from(id.0) + 1);
        Ok(self
            .objects
            .keys()
            .find(|&&k| u64::from(k) >= above)
            .map(|&k| ObjectId(k)))
    }
    fn capacity_bytes(&self) -> u32 {
        1 << 24
    }
}

/// Non-volatile memory: bytes the fuzzer may have written before boot.
struct Nv {
    board: Shared,
    bytes: Vec<u8>,
}

impl ErrorType for Nv {
    type Error = ErrorKind;
}

impl NonVolatileMemory for Nv {
    fn capacity(&self) -> u32 {
        self.bytes.len() as u32
    }
    fn read(&mut self, offset: u32, buf: &mut [u8]) -> Result<(), ErrorKind> {
        if self.board.borrow().nv_fails {
            return Err(ErrorKind::Timeout);
        }
        let src = self
            .bytes
            .get(offset as usize..offset as usize + buf.len())
            .ok_or(ErrorKind::OutOfRange)?;
        buf.copy_from_slice(src);
        Ok(())
    }
    fn write(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorKind> {
        if self.board.borrow().nv_fails {
            return Err(ErrorKind::Timeout);
        }
        let dst = self
            .bytes
            .get_mut(offset as usize..offset as usize + data.len())
            .ok_or(ErrorKind::OutOfRange)?;
        dst.copy_from_slice(data);
        Ok(())
    }
}

/// Reads operands off the input; zeros once it runs out.
struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> u8 {
        let (&b, rest) = self.0.split_first().unwrap_or((&0, &[]));
        self.0 = rest;
        b
    }
    fn bytes(&mut self, n: usize) -> &[u8] {
        let (head, rest) = self.0.split_at(n.min(self.0.len()));
        self.0 = rest;
        head
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
    fn f32(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }
    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

fn device_error(code: u8) -> Option<ErrorKind> {
    match code % 8 {
        0 => Some(ErrorKind::Timeout),
        1 => Some(ErrorKind::Busy),
        2 => Some(ErrorKind::Full),
        3 => Some(ErrorKind::NotFound),
        4 => Some(ErrorKind::Other),
        _ => None,
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input(data);
    let board: Shared = Rc::new(RefCell::new(Board {
        link_credit: 512,
        tether: Some(TetherReading {
            payout_m: 3.0,
            tension_n: 2.0,
        }),
        counts: Some(EncoderCounts::default()),
        scale: 1e-4,
        settled: Some(true),
        drive_status: Some(DriveStatus::Idle),
        ..Board::default()
    }));
    // What survived the last reset: non-volatile bytes and mass-memory objects from the input.
    let mut nv = vec![0xffu8; 4096];
    let seed = input.bytes(usize::from(input_len_hint(data)));
    for (slot, b) in nv.iter_mut().zip(seed) {
        *slot = *b;
    }
    let mut objects = BTreeMap::new();
    for _ in 0..input.byte() % 4 {
        let id = input.u32();
        let len = usize::from(input.byte());
        let sealed = input.byte() & 1 == 1;
        objects.insert(id, (input.bytes(len).to_vec(), sealed));
    }
    let mut hw = Hardware::new(
        PanTiltDev(board.clone()),
        CameraDev(board.clone()),
        LedsDev(board.clone()),
        DriveDev(board.clone()),
        TetherDev(board.clone()),
        Memory {
            board: board.clone(),
            objects,
        },
        Nv {
            board: board.clone(),
            bytes: nv,
        },
        LinkDev(board.clone()),
    );
    // A key the fuzzer cannot know: nothing it sends authenticates.
    let key = protocol::AuthKey::new([0xa5; 32]);
    let layout = lander::config::default_layout().expect("the default layout is valid");
    let mut config = lander::LanderConfig::new(layout);
    config.housekeeping_period = hal::Duration::from_millis(200);
    let mut scratch = vec![0u16; 64 * 48 * 2];
    let mut now = Instant::from_micros(0);
    let mut lander = lander::Lander::boot(config, key, &mut scratch, &mut hw, now);
    // Boot may delete what it cannot restore (an image without its manifest, a manifest
    // without its image: `lander::persistence`); from here on nothing may be deleted.
    board.borrow_mut().deletions = 0;
    let mut framed = [0u8; protocol::MAX_FRAME_LEN];
    for _ in 0..MAX_STEPS {
        if input.is_empty() {
            break;
        }
        let op = input.byte();
        let mut b = board.borrow_mut();
        match op % 12 {
            0 => {
                let n = usize::from(input.byte()) * 4;
                b.up.extend(input.bytes(n));
            }
            1 => {
                let n = usize::from(input.byte()) * 2;
                let packet = input.bytes(n);
                if let Ok(len) = protocol::frame_packet(packet, &mut framed) {
                    b.up.extend(&framed[..len]);
                }
            }
            2 => {
                b.tether = (input.byte() & 7 != 0).then(|| TetherReading {
                    payout_m: input.f32(),
                    tension_n: input.f32(),
                });
            }
            3 => {
                b.counts = (input.byte() & 7 != 0).then(|| EncoderCounts {
                    pan: input.u32() as i32,
                    tilt: input.u32() as i32,
                });
            }
            4 => b.scale = input.f32(),
            5 => {
                b.settled = match input.byte() % 3 {
                    0 => None,
                    1 => Some(false),
                    _ => Some(true),
                }
            }
            6 => {
                b.drive_status = match input.byte() % 5 {
                    0 => None,
                    1 => Some(DriveStatus::Idle),
                    2 => Some(DriveStatus::Faulted(DriveFault::Stuck)),
                    3 => Some(DriveStatus::Faulted(DriveFault::NoResponse)),
                    _ => Some(DriveStatus::Moving {
                        remaining: input.f32(),
                    }),
                }
            }
            7 => {
                let flags = input.byte();
                b.stop_fails = flags & 1 != 0;
                b.leds_fail = flags & 2 != 0;
                b.link_fails = flags & 4 != 0;
                b.nv_fails = flags & 8 != 0;
            }
            8 => b.memory_fails = device_error(input.byte()),
            9 => b.link_credit = usize::from(input.byte()) * 16,
            _ => {
                let dt_ms = u64::from(input.byte()) * u64::from(input.byte() % 64 + 1);
                drop(b);
                now = now + hal::Duration::from_millis(dt_ms);
                lander.poll(&mut hw, now);
            }
        }
    }
    for _ in 0..FINAL_POLLS {
        now = now + hal::Duration::from_millis(250);
        lander.poll(&mut hw, now);
    }
    let b = board.borrow();
    assert_eq!(
        b.motions, 0,
        "motion commanded without an authenticated command"
    );
    assert_eq!(
        b.deletions, 0,
        "mass memory deleted without an authenticated command"
    );
});

/// How many leading input bytes seed the non-volatile memory: the first byte says (0..=63),
/// so most inputs leave it erased and some fuzz its records.
fn input_len_hint(data: &[u8]) -> u8 {
    data.first()
        .map_or(0, |b| if b & 0xc0 == 0 { *b } else { 0 })
}
