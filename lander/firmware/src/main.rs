//! Firmware image for size measurement: the lander's `poll` loop over register-like devices.
//!
//! The devices read and write atomics standing in for memory-mapped registers, so the optimiser
//! cannot prove any input constant and keeps every code path the real firmware would have.
//! The image scratch (one 256 × 256 survey frame, or four 128 × 128 localisation regions) lives
//! in `.bss`, as the largest static buffer.
#![no_std]
#![no_main]

use core::convert::Infallible;
use core::sync::atomic::{AtomicU32, Ordering};

use hal::{
    CameraSide, DriveStatus, EncoderCounts, EncoderScale, ErrorType, Hardware, ImageFormat,
    Instant, Link, MassMemory, NonVolatileMemory, ObjectId, PanTilt, PanTiltLimits, PanTiltUnit, Roi, RoverDrive,
    RoverLeds, StereoCamera, Tether, TetherReading,
};
use lander::{Lander, LanderConfig};
use protocol::AuthKey;

/// Side of the survey frame this image is sized for.
const FRAME_SIDE: usize = 256;
/// Scratch: one survey frame.
const SCRATCH_PIXELS: usize = FRAME_SIDE * FRAME_SIDE;

static REG: AtomicU32 = AtomicU32::new(0);
static SCRATCH_OWNER: AtomicU32 = AtomicU32::new(0);

fn reg() -> u32 {
    REG.load(Ordering::Relaxed)
}

struct Dev;

impl ErrorType for Dev {
    type Error = Infallible;
}

impl PanTiltUnit for Dev {
    fn command(&mut self, target: PanTilt) -> Result<(), Infallible> {
        REG.store(
            target.pan.to_bits() ^ target.tilt.to_bits(),
            Ordering::Relaxed,
        );
        Ok(())
    }
    fn is_settled(&mut self) -> Result<bool, Infallible> {
        Ok(reg() & 1 == 1)
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, Infallible> {
        Ok(EncoderCounts {
            pan: reg() as i32,
            tilt: (reg() >> 8) as i32,
        })
    }
    fn scale(&self) -> EncoderScale {
        EncoderScale {
            pan_rad_per_count: 1e-5,
            tilt_rad_per_count: 1e-5,
        }
    }
    fn limits(&self) -> PanTiltLimits {
        PanTiltLimits {
            pan_min: -3.1,
            pan_max: 3.1,
            tilt_min: -0.3,
            tilt_max: 1.3,
        }
    }
    fn stop(&mut self) -> Result<(), Infallible> {
        REG.store(0, Ordering::Relaxed);
        Ok(())
    }
}

impl StereoCamera for Dev {
    fn format(&self) -> ImageFormat {
        ImageFormat {
            width: FRAME_SIDE as u16,
            height: FRAME_SIDE as u16,
            bits: 12,
        }
    }
    fn capture_pair(&mut self, roi: Roi, l: &mut [u16], r: &mut [u16]) -> Result<(), Infallible> {
        self.capture(CameraSide::Left, roi, l)?;
        self.capture(CameraSide::Right, roi, r)
    }
    fn capture(&mut self, _side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), Infallible> {
        for p in out.iter_mut().take(roi.pixels()) {
            *p = (reg() & 0x0fff) as u16;
        }
        Ok(())
    }
}

impl RoverLeds for Dev {
    fn count(&self) -> u8 {
        4
    }
    fn set(&mut self, mask: u8) -> Result<(), Infallible> {
        REG.store(u32::from(mask), Ordering::Relaxed);
        Ok(())
    }
}

impl RoverDrive for Dev {
    fn start_turn(&mut self, angle: f32) -> Result<(), Infallible> {
        REG.store(angle.to_bits(), Ordering::Relaxed);
        Ok(())
    }
    fn start_drive(&mut self, distance: f32) -> Result<(), Infallible> {
        REG.store(distance.to_bits(), Ordering::Relaxed);
        Ok(())
    }
    fn status(&mut self) -> Result<DriveStatus, Infallible> {
        Ok(match reg() % 3 {
            0 => DriveStatus::Idle,
            1 => DriveStatus::Moving {
                remaining: f32::from_bits(reg()),
            },
            _ => DriveStatus::Faulted(hal::DriveFault::Stuck),
        })
    }
    fn stop(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

impl Tether for Dev {
    fn read(&mut self) -> Result<TetherReading, Infallible> {
        Ok(TetherReading {
            payout_m: f32::from_bits(reg()),
            tension_n: f32::from_bits(reg() >> 1),
        })
    }
    fn max_length_m(&self) -> f32 {
        40.0
    }
}

impl MassMemory for Dev {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), Infallible> {
        REG.store(id.0 ^ capacity, Ordering::Relaxed);
        Ok(())
    }
    fn append(&mut self, _id: ObjectId, data: &[u8]) -> Result<(), Infallible> {
        for b in data {
            REG.store(u32::from(*b), Ordering::Relaxed);
        }
        Ok(())
    }
    fn seal(&mut self, _id: ObjectId) -> Result<(), Infallible> {
        Ok(())
    }
    fn read(&mut self, _id: ObjectId, _offset: u32, buf: &mut [u8]) -> Result<usize, Infallible> {
        for b in buf.iter_mut() {
            *b = reg() as u8;
        }
        Ok(buf.len())
    }
    fn len(&mut self, _id: ObjectId) -> Result<u32, Infallible> {
        Ok(reg())
    }
    fn delete(&mut self, _id: ObjectId) -> Result<(), Infallible> {
        Ok(())
    }
    fn free_bytes(&mut self) -> u32 {
        reg()
    }
    fn capacity_bytes(&self) -> u32 {
        64 << 20
    }
    fn next_object(&mut self, _after: Option<ObjectId>) -> Result<Option<ObjectId>, Infallible> {
        Ok((reg() != 0).then(|| ObjectId(reg())))
    }
}

impl NonVolatileMemory for Dev {
    fn capacity(&self) -> u32 {
        8 << 10
    }
    fn read(&mut self, _offset: u32, buf: &mut [u8]) -> Result<(), Infallible> {
        for b in buf.iter_mut() {
            *b = reg() as u8;
        }
        Ok(())
    }
    fn write(&mut self, _offset: u32, data: &[u8]) -> Result<(), Infallible> {
        for b in data {
            REG.store(u32::from(*b), Ordering::Relaxed);
        }
        Ok(())
    }
}

impl Link for Dev {
    fn writable(&mut self) -> usize {
        reg() as usize & 0xfff
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, Infallible> {
        for b in bytes {
            REG.store(u32::from(*b), Ordering::Relaxed);
        }
        Ok(bytes.len())
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let n = (reg() as usize).min(buf.len());
        for b in buf.iter_mut().take(n) {
            *b = reg() as u8;
        }
        Ok(n)
    }
}

/// The scratch lives in `.bss`; taken once through a spin flag (no `unsafe`, no allocator).
struct Scratch {
    cell: core::cell::UnsafeCell<[u16; SCRATCH_PIXELS]>,
}

// SAFETY: the buffer is handed out at most once, guarded by `SCRATCH_OWNER`.
unsafe impl Sync for Scratch {}

static SCRATCH: Scratch = Scratch {
    cell: core::cell::UnsafeCell::new([0; SCRATCH_PIXELS]),
};

fn take_scratch() -> Option<&'static mut [u16]> {
    if SCRATCH_OWNER.swap(1, Ordering::AcqRel) != 0 {
        return None;
    }
    // SAFETY: first and only taker, see above.
    Some(unsafe { &mut *SCRATCH.cell.get() })
}

/// The entry point (the reset handler of a real board).
#[unsafe(no_mangle)]
pub extern "C" fn main() -> ! {
    let Some(scratch) = take_scratch() else {
        loop {}
    };
    let Ok(layout) = lander::config::default_layout() else {
        loop {}
    };
    let config = LanderConfig::new(layout);
    // The key comes from the board's provisioning store (here a register), never the image.
    let key = AuthKey::new(core::array::from_fn(|_| reg() as u8));
    let mut hw = Hardware::new(Dev, Dev, Dev, Dev, Dev, Dev, Dev, Dev);
    let mut lander = Lander::boot(config, key, scratch, &mut hw, Instant::from_micros(0));
    let mut now = 0u64;
    loop {
        now = now.wrapping_add(u64::from(reg()));
        lander.poll(&mut hw, Instant::from_micros(now));
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}
