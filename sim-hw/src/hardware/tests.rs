use super::*;
use crate::scene::TerrainKind;

fn small_scene() -> Scene {
    let mut s = Scene::default().with_image_size(64);
    s.terrain.kind = TerrainKind::Flat;
    s.terrain.cell_m = 0.25;
    s.link.loss = 0.0;
    s.link.bit_error_rate = 0.0;
    s.link.duplication = 0.0;
    s.link.reorder = 0.0;
    s
}

#[test]
fn pan_tilt_settles_in_simulated_time_and_encoders_follow() {
    let (mut hw, mut clock, control) = SimHardware::build(&small_scene()).unwrap();
    hw.pan_tilt
        .command(PanTilt {
            pan: 0.2,
            tilt: 0.4,
        })
        .unwrap();
    assert!(!hw.pan_tilt.is_settled().unwrap());
    control.advance(10.0);
    assert!(hw.pan_tilt.is_settled().unwrap());
    let a = hw.pan_tilt.read_angles().unwrap();
    assert!(
        (a.pan - 0.2).abs() < 0.01 && (a.tilt - 0.4).abs() < 0.01,
        "{a:?}"
    );
    assert_eq!(clock.now(), Instant::from_micros(10_000_000));
    assert_eq!(
        hw.pan_tilt.command(PanTilt {
            pan: 9.0,
            tilt: 0.0
        }),
        Err(ErrorKind::OutOfRange)
    );
}

#[test]
fn camera_checks_the_roi_and_fills_the_buffers() {
    let (mut hw, _clock, control) = SimHardware::build(&small_scene()).unwrap();
    hw.pan_tilt
        .command(PanTilt {
            pan: 0.0,
            tilt: 0.5,
        })
        .unwrap();
    control.advance(10.0);
    let f = hw.camera.format();
    let (mut l, mut r) = (vec![0u16; f.pixels()], vec![0u16; f.pixels()]);
    hw.camera
        .capture_pair(f.full_frame(), &mut l, &mut r)
        .unwrap();
    assert!(l.iter().filter(|&&p| p > 0).count() > f.pixels() / 2);
    let bad = Roi {
        x: 60,
        y: 0,
        width: 10,
        height: 1,
    };
    assert_eq!(
        hw.camera.capture(CameraSide::Left, bad, &mut l),
        Err(ErrorKind::OutOfRange)
    );
}

#[test]
fn link_carries_bytes_both_ways_after_the_latency() {
    let (mut hw, _clock, control) = SimHardware::build(&small_scene()).unwrap();
    assert_eq!(hw.link.write(b"tm\0").unwrap(), 3);
    assert_eq!(control.ground_write(b"tc\0"), 3);
    let mut buf = [0u8; 8];
    assert_eq!(control.ground_read(&mut buf), 0);
    control.advance(2.0);
    assert_eq!(control.ground_read(&mut buf), 3);
    assert_eq!(&buf[..3], b"tm\0");
    assert_eq!(hw.link.read(&mut buf).unwrap(), 3);
    assert_eq!(&buf[..3], b"tc\0");
}

#[test]
fn drive_and_tether_follow_simulated_time() {
    let (mut hw, _clock, control) = SimHardware::build(&small_scene()).unwrap();
    let before = hw.tether.read().unwrap();
    hw.drive.start_drive(0.5).unwrap();
    assert!(matches!(
        hw.drive.status().unwrap(),
        DriveStatus::Moving { .. }
    ));
    control.advance(60.0);
    assert_eq!(hw.drive.status().unwrap(), DriveStatus::Idle);
    let after = hw.tether.read().unwrap();
    let travelled = control.with(|c| c.world.rover.as_ref().unwrap().path_length_m());
    assert!((f64::from(after.payout_m - before.payout_m) - travelled).abs() < 1e-4);
    control.with(|c| c.world.rover.as_mut().unwrap().config_mut().fault_stuck = true);
    hw.drive.start_drive(0.5).unwrap();
    control.advance(5.0);
    assert_eq!(
        hw.drive.status().unwrap(),
        DriveStatus::Faulted(DriveFault::Stuck)
    );
}

#[test]
fn memory_reserves_and_frees_space() {
    let mut m = SimMemory::new(100);
    m.create(ObjectId(1), 60).unwrap();
    assert_eq!(m.create(ObjectId(2), 60), Err(ErrorKind::Full));
    assert_eq!(m.create(ObjectId(1), 10), Err(ErrorKind::Busy));
    m.append(ObjectId(1), b"abc").unwrap();
    m.seal(ObjectId(1)).unwrap();
    assert_eq!(m.free_bytes(), 97);
    let mut buf = [0u8; 8];
    assert_eq!(m.read(ObjectId(1), 1, &mut buf).unwrap(), 2);
    assert_eq!(&buf[..2], b"bc");
    m.delete(ObjectId(1)).unwrap();
    assert_eq!(m.len(ObjectId(1)), Err(ErrorKind::NotFound));
}
