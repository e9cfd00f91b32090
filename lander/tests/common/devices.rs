//! The mock devices over the shared [`World`]: pan-tilt, cameras, LEDs, drive, tether, mass
//! memory and the link.

use super::*;

pub struct MockPanTilt(pub Shared);
pub struct MockCamera(pub Shared);
pub struct MockLeds(pub Shared);
pub struct MockDrive(pub Shared);
pub struct MockTether(pub Shared);

impl ErrorType for MockPanTilt {
    type Error = ErrorKind;
}
impl ErrorType for MockCamera {
    type Error = ErrorKind;
}
impl ErrorType for MockLeds {
    type Error = ErrorKind;
}
impl ErrorType for MockDrive {
    type Error = ErrorKind;
}
impl ErrorType for MockTether {
    type Error = ErrorKind;
}

const RAD_PER_COUNT: f32 = 1e-5;
const LIMITS: PanTiltLimits = PanTiltLimits {
    pan_min: -3.1,
    pan_max: 3.1,
    tilt_min: -0.3,
    tilt_max: 1.3,
};

impl PanTiltUnit for MockPanTilt {
    fn command(&mut self, target: PanTilt) -> Result<(), ErrorKind> {
        if !LIMITS.contains(target) {
            return Err(ErrorKind::OutOfRange);
        }
        let mut w = self.0.borrow_mut();
        let slew = (target.pan - w.reached.pan)
            .abs()
            .max((target.tilt - w.reached.tilt).abs());
        // 0.5 rad/s plus 0.3 s of settling; the reached angle misses the command slightly.
        w.settle_at = w.now + hal::Duration::from_micros((slew / 0.5 * 1e6) as u64 + 300_000);
        w.reached = PanTilt {
            pan: target.pan + 0.0013,
            tilt: target.tilt - 0.0007,
        };
        Ok(())
    }
    fn is_settled(&mut self) -> Result<bool, ErrorKind> {
        let w = self.0.borrow();
        if w.faults.pan_tilt_stall {
            return Err(ErrorKind::Stalled);
        }
        Ok(w.now >= w.settle_at)
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, ErrorKind> {
        let w = self.0.borrow();
        Ok(EncoderCounts {
            pan: (w.reached.pan / RAD_PER_COUNT).round() as i32,
            tilt: (w.reached.tilt / RAD_PER_COUNT).round() as i32,
        })
    }
    fn scale(&self) -> EncoderScale {
        EncoderScale {
            pan_rad_per_count: RAD_PER_COUNT,
            tilt_rad_per_count: RAD_PER_COUNT,
        }
    }
    fn limits(&self) -> PanTiltLimits {
        LIMITS
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        Ok(())
    }
}

impl StereoCamera for MockCamera {
    fn format(&self) -> ImageFormat {
        self.0.borrow().format
    }
    fn capture_pair(
        &mut self,
        roi: Roi,
        left: &mut [u16],
        right: &mut [u16],
    ) -> Result<(), ErrorKind> {
        self.capture(CameraSide::Left, roi, left)?;
        self.capture(CameraSide::Right, roi, right)
    }
    fn capture(&mut self, side: CameraSide, roi: Roi, out: &mut [u16]) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        if !roi.fits(&w.format) || out.len() < roi.pixels() {
            return Err(ErrorKind::OutOfRange);
        }
        w.render(side, roi, out);
        if roi == w.format.full_frame() {
            let frame = out[..roi.pixels()].to_vec();
            w.frames.push((side, frame));
        }
        Ok(())
    }
}

impl RoverLeds for MockLeds {
    fn count(&self) -> u8 {
        self.0.borrow().layout.len() as u8
    }
    fn set(&mut self, mask: u8) -> Result<(), ErrorKind> {
        self.0.borrow_mut().leds_on = mask;
        Ok(())
    }
}

impl RoverDrive for MockDrive {
    fn start_turn(&mut self, angle: f32) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        w.drive_commands += 1;
        let end = w.now + hal::Duration::from_micros((angle.abs() / 0.3 * 1e6) as u64 + 1);
        w.motion = Some((true, angle, end));
        Ok(())
    }
    fn start_drive(&mut self, distance: f32) -> Result<(), ErrorKind> {
        let mut w = self.0.borrow_mut();
        w.drive_commands += 1;
        let end = w.now + hal::Duration::from_micros((distance.abs() / 0.1 * 1e6) as u64 + 1);
        w.motion = Some((false, distance, end));
        Ok(())
    }
    fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
        let mut w = self.0.borrow_mut();
        if let Some(f) = w.drive_fault {
            return Ok(DriveStatus::Faulted(f));
        }
        w.finish_motion();
        Ok(match w.motion {
            Some((_, amount, _)) => DriveStatus::Moving { remaining: amount },
            None => DriveStatus::Idle,
        })
    }
    fn stop(&mut self) -> Result<(), ErrorKind> {
        self.0.borrow_mut().motion = None;
        Ok(())
    }
}

impl Tether for MockTether {
    fn read(&mut self) -> Result<TetherReading, ErrorKind> {
        let w = self.0.borrow();
        let start = 3.0;
        let payout = start + w.travelled_m;
        let snagged = w
            .faults
            .tether_snag_at_m
            .is_some_and(|s| w.travelled_m >= s);
        Ok(TetherReading {
            payout_m: payout,
            tension_n: if snagged { 45.0 } else { 2.0 },
        })
    }
    fn max_length_m(&self) -> f32 {
        40.0
    }
}

/// Mass memory backed by a map.
pub struct MockMemory {
    pub objects: HashMap<u32, (Vec<u8>, u32, bool)>,
    pub capacity: u32,
    /// While above 0, each read, length query or directory listing fails with
    /// [`ErrorKind::Timeout`] and counts this down (a transient fault).
    pub failing_reads: u32,
    /// After this many more seals the power is lost: every later change fails (nothing is
    /// written) until a test clears it (the reset).
    pub seals_before_power_off: Option<u32>,
}

impl ErrorType for MockMemory {
    type Error = ErrorKind;
}

impl MockMemory {
    pub fn new(capacity: u32) -> Self {
        Self {
            objects: HashMap::new(),
            capacity,
            failing_reads: 0,
            seals_before_power_off: None,
        }
    }
    fn read_fault(&mut self) -> Result<(), ErrorKind> {
        if self.failing_reads > 0 {
            self.failing_reads -= 1;
            return Err(ErrorKind::Timeout);
        }
        Ok(())
    }
    fn powered(&self) -> Result<(), ErrorKind> {
        match self.seals_before_power_off {
            Some(0) => Err(ErrorKind::Other),
            _ => Ok(()),
        }
    }
    fn used(&self) -> u32 {
        self.objects
            .values()
            .map(|(d, cap, sealed)| if *sealed { d.len() as u32 } else { *cap })
            .sum()
    }
}

impl MassMemory for MockMemory {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), ErrorKind> {
        self.powered()?;
        if self.objects.contains_key(&id.0) {
            return Err(ErrorKind::Busy);
        }
        if self.used() + capacity > self.capacity {
            return Err(ErrorKind::Full);
        }
        self.objects.insert(id.0, (Vec::new(), capacity, false));
        Ok(())
    }
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        self.powered()?;
        let (d, cap, _) = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        if d.len() + data.len() > *cap as usize {
            return Err(ErrorKind::Full);
        }
        d.extend_from_slice(data);
        Ok(())
    }
    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.powered()?;
        let o = self.objects.get_mut(&id.0).ok_or(ErrorKind::NotFound)?;
        o.2 = true;
        if let Some(n) = &mut self.seals_before_power_off {
            *n -= 1;
        }
        Ok(())
    }
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        self.read_fault()?;
        let (d, _, _) = self.objects.get(&id.0).ok_or(ErrorKind::NotFound)?;
        let start = (offset as usize).min(d.len());
        let n = buf.len().min(d.len() - start);
        buf[..n].copy_from_slice(&d[start..start + n]);
        Ok(n)
    }
    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        self.read_fault()?;
        self.objects
            .get(&id.0)
            .map(|o| o.0.len() as u32)
            .ok_or(ErrorKind::NotFound)
    }
    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.powered()?;
        self.objects
            .remove(&id.0)
            .map(|_| ())
            .ok_or(ErrorKind::NotFound)
    }
    fn free_bytes(&mut self) -> u32 {
        self.capacity - self.used()
    }
    fn capacity_bytes(&self) -> u32 {
        self.capacity
    }
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        let above = after.map_or(0, |id| u64::from(id.0) + 1);
        Ok(self
            .objects
            .keys()
            .filter(|&&k| u64::from(k) >= above)
            .min()
            .map(|&k| ObjectId(k)))
    }
}

/// The lander's end of the radio: bytes up and down, with a per-poll downlink credit.
pub struct MockLink {
    pub up: VecDeque<u8>,
    pub down: Vec<u8>,
    pub credit: usize,
    pub credit_per_poll: usize,
}

impl ErrorType for MockLink {
    type Error = ErrorKind;
}

impl Link for MockLink {
    fn writable(&mut self) -> usize {
        self.credit
    }
    fn write(&mut self, bytes: &[u8]) -> Result<usize, ErrorKind> {
        let n = bytes.len().min(self.credit);
        self.down.extend_from_slice(&bytes[..n]);
        self.credit -= n;
        Ok(n)
    }
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        let n = buf.len().min(self.up.len());
        for b in buf.iter_mut().take(n) {
            *b = self.up.pop_front().unwrap();
        }
        Ok(n)
    }
}
