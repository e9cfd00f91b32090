//! Every `hal` trait on one simulated world, in simulated time (issue 3; DESIGN section 2).
//!
//! The devices are separate handles (the lander borrows each one separately through
//! `hal::Hardware`) onto one shared [`SimCore`]: the camera renders what the pan-tilt unit points
//! at, with the rover where its drive has taken it and its LEDs as last switched. Time moves only
//! when the test or demo harness says so, through [`SimControl::advance`] or
//! [`SimControl::set_time`]; every device reads the same clock, and the rover's motion is
//! integrated up to it lazily on each access. The ground end of the emulated link is on
//! [`SimControl`] too.
//!
//! Errors are [`hal::ErrorKind`]s: `OutOfRange` for a bad angle or ROI, `Stalled` for a stalled
//! pan-tilt unit, `Full` / `NotFound` / `Busy` from the mass memory.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use hal::{
    CameraSide, Clock, DriveFault, DriveStatus, EncoderCounts, EncoderScale, ErrorKind, ErrorType,
    ImageFormat, Instant, Link, MassMemory, ObjectId, PanTilt, PanTiltLimits, PanTiltUnit, Roi,
    RoverDrive, RoverLeds, StereoCamera, Tether, TetherReading,
};

use crate::SimError;
use crate::head::Side;
use crate::link::LinkEmulator;
use crate::pan_tilt::PanTiltSim;
use crate::render::{PixelRect, RenderOptions, render_region};
use crate::rover::RoverActivity;
use crate::scene::Scene;
use crate::world::World;

/// Capacity of the simulated mass memory, bytes (256 MiB).
pub const MASS_MEMORY_BYTES: u32 = 256 * 1024 * 1024;

/// The shared state of all simulated devices.
#[derive(Debug)]
pub struct SimCore {
    /// The site, including the rover.
    pub world: World,
    /// The pan-tilt unit.
    pub pan_tilt: PanTiltSim,
    /// The link between the lander (these devices) and the ground ([`SimControl`]).
    pub link: LinkEmulator,
    now_s: f64,
    rover_time_s: f64,
    captures: u64,
}

impl SimCore {
    /// Simulated time, seconds.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Brings the rover's motion up to the current time.
    fn update(&mut self) {
        let dt = self.now_s - self.rover_time_s;
        if dt > 0.0 {
            if let Some(rover) = self.world.rover.as_mut() {
                rover.advance(dt, &self.world.terrain);
            }
            self.rover_time_s = self.now_s;
        }
    }
}

type Shared = Arc<Mutex<SimCore>>;

fn lock(core: &Shared) -> MutexGuard<'_, SimCore> {
    // A panic while holding the lock leaves plain data behind; keep using it.
    core.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The `hal` bundle of simulated devices.
pub type SimHal = hal::Hardware<
    SimPanTilt,
    SimCamera,
    SimLeds,
    SimDrive,
    SimTether,
    SimMemory,
    crate::SimNvMemory,
    SimLink,
>;

/// Builds the simulated devices of a scene.
pub struct SimHardware;

impl SimHardware {
    /// The devices, the clock they share, and the harness's control handle, at time zero.
    pub fn build(scene: &Scene) -> Result<(SimHal, SimClock, SimControl), SimError> {
        let world = World::new(scene)?;
        Ok(Self::from_world(world))
    }

    /// The same from an already built world (to place markers or move the rover first).
    pub fn from_world(world: World) -> (SimHal, SimClock, SimControl) {
        let scene = world.scene.clone();
        let core = Arc::new(Mutex::new(SimCore {
            pan_tilt: PanTiltSim::new(&scene),
            link: LinkEmulator::new(&scene.link, scene.seed),
            world,
            now_s: 0.0,
            rover_time_s: 0.0,
            captures: 0,
        }));
        let hal = hal::Hardware::new(
            SimPanTilt { core: core.clone() },
            SimCamera { core: core.clone() },
            SimLeds { core: core.clone() },
            SimDrive { core: core.clone() },
            SimTether { core: core.clone() },
            SimMemory::new(MASS_MEMORY_BYTES),
            crate::SimNvMemory::default(),
            SimLink { core: core.clone() },
        );
        (hal, SimClock { core: core.clone() }, SimControl { core })
    }
}

/// The harness's handle: time, truth, faults and the ground end of the link.
#[derive(Debug, Clone)]
pub struct SimControl {
    core: Shared,
}

impl SimControl {
    /// Simulated time.
    pub fn now(&self) -> Instant {
        Instant::from_micros((lock(&self.core).now_s * 1e6).round() as u64)
    }

    /// Moves simulated time forward by `dt` seconds.
    pub fn advance(&self, dt_s: f64) {
        let mut core = lock(&self.core);
        core.now_s += dt_s.max(0.0);
        core.update();
    }

    /// Sets simulated time (never backwards).
    pub fn set_time(&self, now: Instant) {
        let mut core = lock(&self.core);
        core.now_s = core.now_s.max(now.as_secs_f64());
        core.update();
    }

    /// Runs `f` on the shared state (truth queries, fault injection, the link's statistics).
    pub fn with<R>(&self, f: impl FnOnce(&mut SimCore) -> R) -> R {
        let mut core = lock(&self.core);
        core.update();
        f(&mut core)
    }

    /// Ground side: bytes the uplink will accept now.
    pub fn ground_writable(&self) -> usize {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.link.uplink.writable(now)
    }

    /// Ground side: sends telecommand bytes; returns how many were taken.
    pub fn ground_write(&self, bytes: &[u8]) -> usize {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.link.uplink.write(bytes, now)
    }

    /// Ground side: receives telemetry bytes that have arrived; returns how many.
    pub fn ground_read(&self, buf: &mut [u8]) -> usize {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.link.downlink.read(buf, now)
    }
}

/// The shared simulated clock.
#[derive(Debug, Clone)]
pub struct SimClock {
    core: Shared,
}

impl Clock for SimClock {
    fn now(&mut self) -> Instant {
        Instant::from_micros((lock(&self.core).now_s * 1e6).round() as u64)
    }
}

/// The simulated pan-tilt unit.
#[derive(Debug, Clone)]
pub struct SimPanTilt {
    core: Shared,
}

impl ErrorType for SimPanTilt {
    type Error = ErrorKind;
}

impl PanTiltUnit for SimPanTilt {
    fn command(&mut self, target: PanTilt) -> Result<(), ErrorKind> {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.pan_tilt
            .command(f64::from(target.pan), f64::from(target.tilt), now)
            .map_err(|_| ErrorKind::OutOfRange)
    }

    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        let core = lock(&self.core);
        if core.pan_tilt.stalled() && !core.pan_tilt.is_settled(core.now_s).unwrap_or(false) {
            return Err(ErrorKind::Stalled);
        }
        core.pan_tilt
            .is_settled(core.now_s)
            .map_err(|_| ErrorKind::Stalled)
    }

    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        let mut core = lock(&self.core);
        let now = core.now_s;
        let (pan, tilt) = core.pan_tilt.read_counts(now);
        Ok(EncoderCounts { pan, tilt })
    }

    fn scale(&self) -> EncoderScale {
        let q = lock(&self.core).pan_tilt.rad_per_count() as f32;
        EncoderScale {
            pan_rad_per_count: q,
            tilt_rad_per_count: q,
        }
    }

    fn limits(&self) -> PanTiltLimits {
        let core = lock(&self.core);
        let c = core.pan_tilt.config();
        PanTiltLimits {
            pan_min: c.pan_min_deg.to_radians() as f32,
            pan_max: c.pan_max_deg.to_radians() as f32,
            tilt_min: c.tilt_min_deg.to_radians() as f32,
            tilt_max: c.tilt_max_deg.to_radians() as f32,
        }
    }

    fn stop(&mut self) -> Result<(), ErrorKind> {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.pan_tilt.stop(now);
        Ok(())
    }
}

/// The simulated stereo camera pair: renders at the pan-tilt unit's true angles now.
#[derive(Debug, Clone)]
pub struct SimCamera {
    core: Shared,
}

impl SimCamera {
    fn expose(
        &mut self,
        side: CameraSide,
        roi: Roi,
        out: &mut [u16],
        key: u64,
    ) -> Result<(), ErrorKind> {
        let core = lock(&self.core);
        let format = camera_format(&core);
        if !roi.fits(&format) || out.len() < roi.pixels() {
            return Err(ErrorKind::OutOfRange);
        }
        let (pan, tilt) = core.pan_tilt.true_angles(core.now_s);
        let side = match side {
            CameraSide::Left => Side::Left,
            CameraSide::Right => Side::Right,
        };
        let rect = PixelRect {
            x: u32::from(roi.x),
            y: u32::from(roi.y),
            width: u32::from(roi.width),
            height: u32::from(roi.height),
        };
        let options = RenderOptions {
            noise_key: Some(key),
            parallel: true,
        };
        let image = render_region(&core.world, side, pan, tilt, &options, rect);
        out[..image.pixels.len()].copy_from_slice(&image.pixels);
        Ok(())
    }

    fn next_key(&mut self) -> u64 {
        let mut core = lock(&self.core);
        core.captures += 1;
        // Keys from 1 << 32 up, apart from the survey writer's pair ids.
        (1 << 32) + core.captures
    }
}

fn camera_format(core: &SimCore) -> ImageFormat {
    let k = core.world.head.camera;
    ImageFormat {
        width: u16::try_from(k.width).unwrap_or(u16::MAX),
        height: u16::try_from(k.height).unwrap_or(u16::MAX),
        bits: core.world.scene.camera.bits,
    }
}

impl ErrorType for SimCamera {
    type Error = ErrorKind;
}

impl StereoCamera for SimCamera {
    fn format(&self) -> ImageFormat {
        camera_format(&lock(&self.core))
    }

    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), ErrorKind> {
        let key = self.next_key();
        {
            let mut core = lock(&self.core);
            core.update();
        }
        self.expose(CameraSide::Left, roi, left, key)?;
        self.expose(CameraSide::Right, roi, right, key)
    }

    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), ErrorKind> {
        let key = self.next_key();
        {
            let mut core = lock(&self.core);
            core.update();
        }
        self.expose(side, roi, out, key)
    }
}

/// The rover's LEDs.
#[derive(Debug, Clone)]
pub struct SimLeds {
    core: Shared,
}

impl ErrorType for SimLeds {
    type Error = ErrorKind;
}

impl RoverLeds for SimLeds {
    fn count(&self) -> u8 {
        lock(&self.core)
            .world
            .rover
            .as_ref()
            .map_or(0, |r| r.leds_in_rover().len() as u8)
    }

    fn set(&mut self, mask: u8) -> Result<(), ErrorKind> {
        let mut core = lock(&self.core);
        core.update();
        let rover = core.world.rover.as_mut().ok_or(ErrorKind::NotFound)?;
        rover.set_leds(mask);
        Ok(())
    }
}

/// The rover's tracks.
#[derive(Debug, Clone)]
pub struct SimDrive {
    core: Shared,
}

impl ErrorType for SimDrive {
    type Error = ErrorKind;
}

impl SimDrive {
    fn with_rover(&mut self, f: impl FnOnce(&mut crate::rover::RoverSim)) -> Result<(), ErrorKind> {
        let mut core = lock(&self.core);
        core.update();
        let rover = core.world.rover.as_mut().ok_or(ErrorKind::NotFound)?;
        f(rover);
        Ok(())
    }
}

impl RoverDrive for SimDrive {
    fn start_turn(&mut self, angle: f32) -> Result<(), ErrorKind> {
        if !angle.is_finite() {
            return Err(ErrorKind::OutOfRange);
        }
        self.with_rover(|r| r.start_turn(f64::from(angle)))
    }

    fn start_drive(&mut self, distance: f32) -> Result<(), ErrorKind> {
        if !distance.is_finite() {
            return Err(ErrorKind::OutOfRange);
        }
        self.with_rover(|r| r.start_drive(f64::from(distance)))
    }

    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        let mut core = lock(&self.core);
        core.update();
        let rover = core.world.rover.as_ref().ok_or(ErrorKind::NotFound)?;
        Ok(match rover.activity() {
            RoverActivity::Idle => DriveStatus::Idle,
            RoverActivity::Moving(remaining) => DriveStatus::Moving {
                remaining: remaining as f32,
            },
            RoverActivity::Blocked => DriveStatus::Faulted(DriveFault::Stuck),
        })
    }

    fn stop(&mut self) -> Result<(), ErrorKind> {
        self.with_rover(|r| r.stop())
    }
}

/// The tether sensors.
#[derive(Debug, Clone)]
pub struct SimTether {
    core: Shared,
}

impl ErrorType for SimTether {
    type Error = ErrorKind;
}

impl Tether for SimTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        let mut core = lock(&self.core);
        core.update();
        let rover = core.world.rover.as_ref().ok_or(ErrorKind::NotFound)?;
        Ok(TetherReading {
            payout_m: rover.tether_payout_m() as f32,
            tension_n: rover.tether_tension_n() as f32,
        })
    }

    fn max_length_m(&self) -> f32 {
        lock(&self.core).world.scene.tether.max_length_m as f32
    }
}

/// The lander end of the emulated link.
#[derive(Debug, Clone)]
pub struct SimLink {
    core: Shared,
}

impl ErrorType for SimLink {
    type Error = ErrorKind;
}

impl Link for SimLink {
    fn writable(&mut self) -> usize {
        let mut core = lock(&self.core);
        let now = core.now_s;
        core.link.downlink.writable(now)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<usize, ErrorKind> {
        let mut core = lock(&self.core);
        let now = core.now_s;
        Ok(core.link.downlink.write(bytes, now))
    }

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let mut core = lock(&self.core);
        let now = core.now_s;
        Ok(core.link.uplink.read(buf, now))
    }
}

/// A stored object.
#[derive(Debug, Clone)]
struct StoredObject {
    data: Vec<u8>,
    reserved: u32,
    sealed: bool,
}

/// Simulated mass memory: objects with reserved capacity, kept until deleted.
#[derive(Debug, Clone)]
pub struct SimMemory {
    objects: BTreeMap<ObjectId, StoredObject>,
    capacity: u32,
}

impl SimMemory {
    /// An empty store of `capacity` bytes.
    pub fn new(capacity: u32) -> SimMemory {
        SimMemory {
            objects: BTreeMap::new(),
            capacity,
        }
    }

    fn reserved(&self) -> u64 {
        self.objects.values().map(|o| u64::from(o.reserved)).sum()
    }
}

impl ErrorType for SimMemory {
    type Error = ErrorKind;
}

impl MassMemory for SimMemory {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), ErrorKind> {
        if self.objects.contains_key(&id) {
            return Err(ErrorKind::Busy);
        }
        if self.reserved() + u64::from(capacity) > u64::from(self.capacity) {
            return Err(ErrorKind::Full);
        }
        self.objects.insert(
            id,
            StoredObject {
                data: Vec::new(),
                reserved: capacity,
                sealed: false,
            },
        );
        Ok(())
    }

    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        let o = self.objects.get_mut(&id).ok_or(ErrorKind::NotFound)?;
        if o.sealed || o.data.len() + data.len() > o.reserved as usize {
            return Err(ErrorKind::Full);
        }
        o.data.extend_from_slice(data);
        Ok(())
    }

    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        let o = self.objects.get_mut(&id).ok_or(ErrorKind::NotFound)?;
        o.reserved = o.data.len() as u32;
        o.sealed = true;
        Ok(())
    }

    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let o = self.objects.get(&id).ok_or(ErrorKind::NotFound)?;
        let start = (offset as usize).min(o.data.len());
        let n = buf.len().min(o.data.len() - start);
        buf[..n].copy_from_slice(&o.data[start..start + n]);
        Ok(n)
    }

    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        self.objects
            .get(&id)
            .map(|o| o.data.len() as u32)
            .ok_or(ErrorKind::NotFound)
    }

    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.objects
            .remove(&id)
            .map(|_| ())
            .ok_or(ErrorKind::NotFound)
    }

    fn free_bytes(&mut self) -> u32 {
        (u64::from(self.capacity).saturating_sub(self.reserved())) as u32
    }

    fn capacity_bytes(&self) -> u32 {
        self.capacity
    }

    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        let next = match after {
            None => self.objects.keys().next(),
            Some(id) => self
                .objects
                .range((std::ops::Bound::Excluded(id), std::ops::Bound::Unbounded))
                .map(|(k, _)| k)
                .next(),
        };
        Ok(next.copied())
    }
}

#[cfg(test)]
mod tests;
