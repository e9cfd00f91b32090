//! Survey faults that must not cost the survey or the memory (issue 16, item 10): one pixel
//! past the sensor's full scale, a mass memory that fails mid-image, a memory that cannot say
//! whether an image id is taken.

mod common;

use std::cell::Cell;
use std::rc::Rc;

use common::*;
use hal::{
    CameraSide, ErrorKind, ErrorType, Hardware, ImageFormat, Instant, MassMemory, ObjectId, Roi,
    StereoCamera,
};
use lander::Lander;
use protocol::{AuthKey, CameraSelection, CaptureAt, EventCode, Mode, PanTilt, Telecommand};

/// A camera that writes one pixel past full scale into every frame when told to.
struct GlitchCamera {
    inner: MockCamera,
    glitch: Rc<Cell<bool>>,
}
impl ErrorType for GlitchCamera {
    type Error = ErrorKind;
}
impl StereoCamera for GlitchCamera {
    fn format(&self) -> ImageFormat {
        self.inner.format()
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
        self.inner.capture(side, roi, out)?;
        if self.glitch.get() {
            out[7] = u16::MAX;
        }
        Ok(())
    }
}

/// Mass memory whose appends fail after `appends_left`, and whose `len` of `unreadable`
/// fails with a timeout (it cannot say whether the id is taken).
struct FlakyMemory {
    inner: MockMemory,
    appends_left: Rc<Cell<u32>>,
    unreadable: Option<u32>,
}
impl ErrorType for FlakyMemory {
    type Error = ErrorKind;
}
impl MassMemory for FlakyMemory {
    fn create(&mut self, id: ObjectId, capacity: u32) -> Result<(), ErrorKind> {
        self.inner.create(id, capacity)
    }
    fn append(&mut self, id: ObjectId, data: &[u8]) -> Result<(), ErrorKind> {
        let left = self.appends_left.get();
        if left == 0 {
            return Err(ErrorKind::Timeout);
        }
        self.appends_left.set(left - 1);
        self.inner.append(id, data)
    }
    fn seal(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.inner.seal(id)
    }
    fn read(&mut self, id: ObjectId, offset: u32, buf: &mut [u8]) -> Result<usize, ErrorKind> {
        self.inner.read(id, offset, buf)
    }
    fn len(&mut self, id: ObjectId) -> Result<u32, ErrorKind> {
        if self.unreadable == Some(id.0) {
            return Err(ErrorKind::Timeout);
        }
        self.inner.len(id)
    }
    fn delete(&mut self, id: ObjectId) -> Result<(), ErrorKind> {
        self.inner.delete(id)
    }
    fn free_bytes(&mut self) -> u32 {
        self.inner.free_bytes()
    }
    fn next_object(&mut self, after: Option<ObjectId>) -> Result<Option<ObjectId>, ErrorKind> {
        self.inner.next_object(after)
    }
    fn capacity_bytes(&self) -> u32 {
        self.inner.capacity_bytes()
    }
}

type SurveyHw = Hardware<
    MockPanTilt,
    GlitchCamera,
    MockLeds,
    MockDrive,
    MockTether,
    FlakyMemory,
    sim_hw::SimNvMemory,
    MockLink,
>;

fn survey_hardware(
    world: &Shared,
    glitch: bool,
    appends: u32,
    unreadable: Option<u32>,
) -> SurveyHw {
    let mock = hardware(world, 1 << 22, 1 << 20);
    Hardware::new(
        mock.pan_tilt,
        GlitchCamera {
            inner: mock.camera,
            glitch: Rc::new(Cell::new(glitch)),
        },
        mock.leds,
        mock.drive,
        mock.tether,
        FlakyMemory {
            inner: mock.memory,
            appends_left: Rc::new(Cell::new(appends)),
            unreadable,
        },
        mock.nv,
        mock.link,
    )
}

/// Boots, sends one left-camera capture, and polls (100 ms apart) until the capture ends.
fn capture(
    hw: &mut SurveyHw,
    world: &Shared,
    after_boot: impl FnOnce(&mut SurveyHw),
) -> (Mode, Ground) {
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut lander = Lander::boot(
        config(),
        AuthKey::test_key(),
        &mut scratch,
        hw,
        Instant::from_micros(0),
    );
    after_boot(hw);
    let tc = Telecommand::CaptureAt(CaptureAt {
        pan_tilt: PanTilt {
            pan: 0.2,
            tilt: 0.3,
        },
        cameras: CameraSelection::Left,
    });
    ground.send(&mut hw.link, &tc, Instant::from_micros(0));
    for _ in 0..100 {
        let now = world.borrow().now;
        lander.poll(hw, now);
        ground.receive(&mut hw.link, now);
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(100);
    }
    (lander.mode(), ground)
}

fn world() -> Shared {
    World::new(
        TINY_FORMAT,
        RoverTruth {
            x: 5.0,
            y: 0.0,
            heading: 0.0,
        },
    )
}

#[test]
fn one_pixel_past_full_scale_is_saturated_not_a_failed_capture() {
    let world = world();
    let mut hw = survey_hardware(&world, true, u32::MAX, None);
    let (mode, ground) = capture(&mut hw, &world, |_| {});
    assert_eq!(mode, Mode::Idle);
    let codes: Vec<EventCode> = ground.events().iter().map(|e| e.code).collect();
    assert!(!codes.contains(&EventCode::CaptureFailed), "{codes:?}");
    // The image came down and decodes to the frame with the glitch at full scale (4095).
    assert_eq!(ground.images.len(), 1, "{codes:?}");
    let (_, bytes) = ground.images.values().next().unwrap();
    let mut pixels = vec![0u16; TINY_FORMAT.pixels()];
    protocol::codec::decode(bytes, &mut pixels).unwrap();
    let mut truth = world.borrow().frames[0].1.clone();
    truth[7] = 4095;
    assert_eq!(pixels, truth);
}

#[test]
fn a_capture_that_fails_mid_image_leaves_no_unsealed_object() {
    let world = world();
    // The header and 10 rows go in, then the memory stops taking data.
    let mut hw = survey_hardware(&world, false, 11, None);
    let (mode, _) = capture(&mut hw, &world, |_| {});
    assert_eq!(mode, Mode::Safe, "a memory timeout is a memory fault");
    let unsealed: Vec<u32> = hw
        .memory
        .inner
        .objects
        .iter()
        .filter(|(_, (_, _, sealed))| !sealed)
        .map(|(id, _)| *id)
        .collect();
    assert!(unsealed.is_empty(), "unsealed objects left: {unsealed:?}");
}

#[test]
fn an_id_whose_lookup_fails_is_not_taken_as_free() {
    let world = world();
    let mut hw = survey_hardware(&world, false, u32::MAX, Some(1));
    // Object 1 appears after boot (an image being written by another path) and its lookup
    // times out: the capture must take another id, not overwrite or collide with it.
    let (mode, ground) = capture(&mut hw, &world, |hw| {
        hw.memory.inner.objects.insert(1, (vec![1, 2, 3], 3, true));
    });
    assert_eq!(mode, Mode::Idle, "{:?}", ground.events());
    assert_eq!(
        hw.memory.inner.objects.get(&1).map(|o| o.0.clone()),
        Some(vec![1, 2, 3])
    );
    assert_eq!(ground.images.len(), 1);
    assert!(
        !ground.images.contains_key(&1),
        "{:?}",
        ground.images.keys()
    );
}

#[test]
fn an_abort_mid_image_leaves_no_unsealed_object() {
    let world = world();
    let mut hw = survey_hardware(&world, false, u32::MAX, None);
    let mut ground = Ground::new();
    let mut scratch = vec![0u16; TINY_FORMAT.pixels()];
    let mut cfg = config();
    cfg.rows_per_poll = 2; // 48 rows: the image is open for 24 polls
    let mut lander = Lander::boot(
        cfg,
        AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    let tc = Telecommand::CaptureAt(CaptureAt {
        pan_tilt: PanTilt {
            pan: 0.2,
            tilt: 0.3,
        },
        cameras: CameraSelection::Left,
    });
    ground.send(&mut hw.link, &tc, Instant::from_micros(0));
    let mut aborted = false;
    for _ in 0..200 {
        let now = world.borrow().now;
        lander.poll(&mut hw, now);
        ground.receive(&mut hw.link, now);
        let open = hw
            .memory
            .inner
            .objects
            .values()
            .any(|(_, _, sealed)| !sealed);
        if open && !aborted {
            ground.send(&mut hw.link, &Telecommand::Abort, now);
            aborted = true;
        }
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(100);
    }
    assert!(aborted, "the capture opened an image");
    assert_eq!(lander.mode(), Mode::Idle);
    let unsealed = hw
        .memory
        .inner
        .objects
        .values()
        .filter(|(_, _, sealed)| !sealed)
        .count();
    assert_eq!(unsealed, 0, "unsealed objects left after the abort");
}
