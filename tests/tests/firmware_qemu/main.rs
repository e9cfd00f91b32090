//! The lander firmware on the emulated Cortex-M4 board (issue 15, item 5): QEMU `mps2-an386`
//! boots the cross-built image, the ground daemon talks to its UART0, sim-hw's device server
//! serves its UART1. The firmware must boot and say it is the board build, answer an
//! authenticated telecommand, and capture a survey pair through the device server that reaches
//! the ground's archive byte for byte.
//!
//! Installs `qemu-system-arm` with apt-get when it is missing (CI runs as root) and builds the
//! firmware with `cargo build --release` in `firmware/` (a no-op when CI built it already).

use std::time::{Duration, Instant};

use protocol::{CommandStatus, EventCode, EventValue, Telecommand};
use sim_hw::qemu_board::{BoardOptions, QemuBoard};
use station::daemon::{StationNotice, write_random_key};
use tests::{scene, survey_of};

mod resets;
mod support;

use support::*;

#[test]
fn firmware_boots_in_qemu_acknowledges_and_downlinks_a_pair() {
    let Booted {
        dir,
        board,
        mut daemon,
        boot,
        started,
        boot_wall,
    } = boot();
    let scene = scene(IMAGE_SIDE);
    // CPACR bits 20..23 (CP10, CP11 full access): the FPU is on (measured 0x00f0_0000).
    assert_eq!(boot.values.get(2), Some(&EventValue::U32(0x00f0_0000)));
    let Some(&EventValue::U32(boot_us)) = boot.values.get(3) else {
        panic!("boot event without its boot time: {boot:?}")
    };
    // Boot (clock, UARTs, key, device description, stops, the record store read over the device
    // wire, Lander::boot) measured 0.14 s of board time; 2.15 s when the lander was built with
    // interrupts masked (every NvRead timed out), 8.2 s before the bus's quiet period.
    assert!(
        boot_us < 1_000_000,
        "boot took {boot_us} µs of board time; requests {:?}; board log:\n{}",
        board.device_requests(),
        board.log()
    );
    // An authenticated telecommand is acknowledged over the space link.
    let ping = daemon
        .command(Telecommand::Ping { token: 15 })
        .expect("daemon answers");
    assert_eq!(ping, Some(CommandStatus::Accepted), "ping: {ping:?}");

    // One survey pair through the device server, downlinked to the ground's reassembly.
    let (survey, positions) = survey_of(&scene, 1);
    assert_eq!(positions, 1);
    let status = daemon.command(survey).expect("daemon answers");
    assert_eq!(status, Some(CommandStatus::Accepted), "survey: {status:?}");
    let mut complete = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(40);
    while complete.len() < 2 && Instant::now() < deadline {
        if let Some(StationNotice::ImageComplete { image_id, .. }) = daemon
            .wait_for(Duration::from_secs(1), |n| {
                matches!(n, StationNotice::ImageComplete { .. })
            })
        {
            complete.push(image_id);
        }
    }
    assert_eq!(
        complete.len(),
        2,
        "images complete: {complete:?}; board log:\n{}",
        board.log()
    );

    // The archived images are the pixels the device server rendered for the firmware, byte
    // for byte (the last capture's frame file holds that pair: left, then right).
    let frame = std::fs::read(dir.path().join("frame.bin")).expect("frame file");
    let side = (IMAGE_SIDE * IMAGE_SIDE) as usize;
    assert_eq!(frame.len(), 4 * side);
    let rendered: Vec<u16> = frame
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect();
    let archive = station::archive::Archive::open(&dir.path().join("archive")).expect("archive");
    for id in &complete {
        let record = archive.image(*id).expect("archive").expect("image record");
        let bytes = archive.image_bytes(*id).expect("image bytes");
        let image = station::archive::decode_image(&record, &bytes).expect("decodes");
        let camera = record.manifest.camera.as_str();
        let expected = if camera.eq_ignore_ascii_case("left") {
            &rendered[..side]
        } else {
            &rendered[side..]
        };
        assert_eq!(
            (image.width, image.height),
            (IMAGE_SIDE as usize, IMAGE_SIDE as usize)
        );
        assert!(
            image.pixels == expected,
            "image {id} ({camera}) differs from what the device server rendered"
        );
    }
    let wall = started.elapsed();
    let _ = daemon.stop();
    let stats = board.stop().expect("device server counters");
    // One Describe at boot, the stops at boot, the slew and its settle polls, one capture.
    assert_eq!(stats.captures, 1, "{stats:?}");
    assert_eq!(stats.rejected, 0, "{stats:?}");
    eprintln!(
        "firmware in QEMU: boot event after {:.2} s wall ({boot_us} µs board time), pair downlinked after {:.2} s; {stats:?}",
        boot_wall.as_secs_f64(),
        wall.as_secs_f64()
    );
}

/// Boots, breaks the devices with `fault`, starts a one-pair survey and checks that the slew's
/// failure is a critical pan-tilt fault of `kind` (lander `error_kind_code`) with safe mode, and
/// that the firmware still answers a telecommand; returns the device server's counters.
fn survey_with_broken_devices(
    fault: fn(&QemuBoard),
    kind: u32,
) -> sim_hw::device_server::ServeStats {
    let Booted {
        dir: _dir,
        board,
        mut daemon,
        ..
    } = boot();
    // A first command raises the persisted anti-replay ceiling (a write to the non-volatile
    // memory, which the same device server holds) by a window of 64, so the survey after the
    // fault needs no write and fails at its slew, not at its counter.
    let ping = daemon
        .command(Telecommand::Ping { token: 14 })
        .expect("daemon answers");
    assert_eq!(ping, Some(CommandStatus::Accepted), "ping: {ping:?}");
    fault(&board);
    let (survey, _) = survey_of(&scene(IMAGE_SIDE), 1);
    let status = daemon.command(survey).expect("daemon answers");
    assert_eq!(status, Some(CommandStatus::Accepted), "survey: {status:?}");
    // The fault event and the switch to safe mode (ModeChanged, value 5: `lander::mode_code`
    // of `Mode::Safe`), in either order.
    let (mut fault, mut safe) = (None, false);
    daemon.wait_for(Duration::from_secs(30), |n| {
        if let StationNotice::Event(_, e) = n {
            match e.code {
                EventCode::PanTiltFault => fault = Some(e.clone()),
                EventCode::ModeChanged => safe |= e.values.as_slice() == [EventValue::U32(5)],
                _ => {}
            }
        }
        fault.is_some() && safe
    });
    let Some(fault) = fault else {
        panic!("no pan-tilt fault in 30 s; board log:\n{}", board.log())
    };
    assert!(safe, "no switch to safe mode; board log:\n{}", board.log());
    assert_eq!(fault.severity, protocol::Severity::Critical);
    // Values: device 0 (the pan-tilt unit), the error kind.
    assert_eq!(
        fault.values.as_slice(),
        &[EventValue::U32(0), EventValue::U32(kind)]
    );
    // Still in safe mode: a new survey (two positions: not a resend of the first, which would
    // be answered as a duplicate) is refused for the mode.
    let (survey, _) = survey_of(&scene(IMAGE_SIDE), 2);
    let again = daemon.command(survey).expect("daemon answers");
    assert_eq!(
        again,
        Some(CommandStatus::Rejected(protocol::RejectReason::WrongMode)),
        "survey in safe mode: {again:?}"
    );
    // The firmware has not hung: it still answers a telecommand.
    let ping = daemon
        .command(Telecommand::Ping { token: 16 })
        .expect("daemon answers");
    assert_eq!(
        ping,
        Some(CommandStatus::Accepted),
        "ping after the fault: {ping:?}"
    );
    let _ = daemon.stop();
    let stats = board.stop().expect("device server counters");
    assert_eq!(stats.captures, 0, "{stats:?}");
    stats
}

#[test]
fn a_device_that_stops_answering_is_a_fault_in_safe_mode_not_a_hang() {
    // Kind 0: timeout (each request waits 2 s).
    let stats = survey_with_broken_devices(QemuBoard::silence_devices, 0);
    assert!(stats.ignored >= 1, "{stats:?}");
}

#[test]
fn a_device_answer_with_a_wrong_checksum_is_a_fault_in_safe_mode() {
    // Kind 7: other (the answer did not decode).
    let stats = survey_with_broken_devices(QemuBoard::corrupt_device_answers, 7);
    assert!(stats.corrupted >= 1, "{stats:?}");
}

/// A device that answers slowly but in time (1.5 s an answer, under the 2 s timeout) does not
/// trip a watchdog shorter than the wait (`watchdog_s=1`): the bounded device wait feeds it.
/// (Fed once a poll only, the first expiry came within a second of the first slow answer and
/// a poll with two answers reset the board.)
#[test]
fn a_slow_device_answer_does_not_trip_a_shorter_watchdog() {
    let options = BoardOptions {
        boot_args: vec!["watchdog_s=1".into()],
        ..BoardOptions::default()
    };
    let Booted {
        dir: _dir,
        board,
        daemon,
        ..
    } = boot_with_options(&options, IMAGE_SIDE);
    // A survey: a slew, then settle polls; from its acceptance on, each device answer takes
    // 1.5 s.
    let (survey, _) = survey_of(&scene(IMAGE_SIDE), 1);
    let status = daemon.command(survey).expect("daemon answers");
    assert_eq!(status, Some(CommandStatus::Accepted), "survey: {status:?}");
    board.delay_device_answers(Duration::from_millis(1500));
    let before = board.device_requests().len();
    std::thread::sleep(Duration::from_secs(8));
    let log = board.log();
    let answered = board.device_requests().len() - before;
    assert!(
        answered >= 3,
        "{answered} slow answers in 8 s; board log:\n{log}"
    );
    assert!(!log.contains("watchdog:"), "the watchdog expired:\n{log}");
    assert_eq!(
        log.matches("lander firmware 1 booted").count(),
        1,
        "the board reset:\n{log}"
    );
}

/// A device server describing a camera larger than the PSRAM scratch (2048², the scratch holds
/// two 1024² frames) stops the boot with the reason in the board log, after the stops and
/// before any motion, and the board never reports itself booted.
#[test]
fn an_oversized_camera_description_stops_the_boot_with_its_reason() {
    ensure_qemu();
    let firmware = build_firmware();
    let dir = tempfile::tempdir().expect("temporary directory");
    let key_path = dir.path().join("tc.key");
    write_random_key(&key_path).expect("key file");
    let board =
        QemuBoard::start(&firmware, &scene(2048), &key_path, dir.path()).expect("QEMU starts");
    let _link = connect_space_link(&board);
    let reason = "the camera's sensor is not 1 to 1024 pixels a side";
    let deadline = Instant::now() + Duration::from_secs(20);
    while !board.log().contains(reason) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = board.log();
    assert!(log.contains(reason), "no reason in the board log:\n{log}");
    assert!(!log.contains("booted"), "{log}");
    assert_eq!(
        board.device_requests(),
        ["Describe", "DriveStop", "PanTiltStop", "LedsSet"],
        "{log}"
    );
}

/// The board's own figures under `-icount shift=0` (one tick = 40 instructions): boot, an
/// acknowledged ping (receive with HMAC), a one-pair survey (settle, capture, compression,
/// downlink), then the meter's report. Heavy (the board's clock runs at the guest's
/// instruction rate): `cargo test --release -p tests --test firmware_qemu -- --ignored
/// --nocapture`, at `FIRMWARE_MEASURE_SIDE`² pixels (default 128); the figures are in
/// BENCHMARKS.md.
#[test]
#[ignore]
fn board_measures_its_polls_and_stack_under_icount() {
    let measure_side = std::env::var("FIRMWARE_MEASURE_SIDE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(IMAGE_SIDE);
    let Booted {
        dir: _dir,
        board,
        mut daemon,
        ..
    } = boot_with(true, measure_side);
    let ping = daemon
        .command(Telecommand::Ping { token: 17 })
        .expect("daemon answers");
    assert_eq!(ping, Some(CommandStatus::Accepted), "ping: {ping:?}");
    let (survey, _) = survey_of(&scene(measure_side), 1);
    let status = daemon.command(survey).expect("daemon answers");
    assert_eq!(status, Some(CommandStatus::Accepted), "survey: {status:?}");
    let mut complete = 0;
    let deadline = Instant::now() + Duration::from_secs(900);
    while complete < 2 && Instant::now() < deadline {
        if daemon
            .wait_for(Duration::from_secs(1), |n| {
                matches!(n, StationNotice::ImageComplete { .. })
            })
            .is_some()
        {
            complete += 1;
        }
    }
    assert_eq!(complete, 2, "board log:\n{}", board.log());
    // The meter reports every 10 s of board time; wait for one after the survey.
    let reports_before = board.log().matches("stack high-water").count();
    let deadline = Instant::now() + Duration::from_secs(120);
    while board.log().matches("stack high-water").count() == reports_before
        && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(500));
    }
    let log = board.log();
    let _ = daemon.stop();
    drop(board);
    let report: Vec<&str> = log.lines().filter(|l| l.starts_with("meter:")).collect();
    assert!(!report.is_empty(), "no meter report; board log:\n{log}");
    for line in report.iter().rev().take(8).rev() {
        eprintln!("{line}");
    }
}

/// The watchdog resets a poll that hangs: the `hang-in-poll` build never returns from its first
/// poll; with a 1 s watchdog period (`watchdog_s=1`) the first expiry logs from the NMI and the
/// second resets the board, which boots again (and hangs again).
#[test]
fn the_watchdog_resets_a_poll_that_hangs() {
    ensure_qemu();
    let firmware = build_firmware_in("target/hang-in-poll", &["--features", "hang-in-poll"]);
    let dir = tempfile::tempdir().expect("temporary directory");
    let key_path = dir.path().join("tc.key");
    write_random_key(&key_path).expect("key file");
    let options = BoardOptions {
        boot_args: vec!["watchdog_s=1".into()],
        ..BoardOptions::default()
    };
    let board = QemuBoard::start_with(&firmware, &scene(64), &key_path, dir.path(), &options)
        .expect("QEMU starts");
    // QEMU waits for a client on the space link before it runs the board.
    let deadline = Instant::now() + Duration::from_secs(30);
    let _link = connect_space_link(&board);
    let boots = || board.log().matches("lander firmware 1 booted").count();
    while boots() < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    let log = board.log();
    assert!(boots() >= 2, "no second boot in 30 s; board log:\n{log}");
    assert!(
        log.contains("watchdog: a poll has not finished in one period"),
        "{log}"
    );
}

/// 16 KiB of garbage on the space link (zeros among it, so it splits into many bad frames),
/// then an authenticated ping: the garbage is dropped and counted, the ping answered.
#[test]
fn garbage_on_the_space_link_is_dropped_and_the_next_telecommand_answered() {
    ensure_qemu();
    let firmware = build_firmware();
    let dir = tempfile::tempdir().expect("temporary directory");
    let key_path = dir.path().join("tc.key");
    let key = write_random_key(&key_path).expect("key file");
    let board = QemuBoard::start_with(
        &firmware,
        &scene(64),
        &key_path,
        dir.path(),
        &quick_housekeeping(),
    )
    .expect("QEMU starts");
    let mut ground = RawGround::connect(&board, &key);
    // A fixed pseudo-random stream (64-bit LCG), about one byte in sixteen a zero.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let garbage: Vec<u8> = (0..16 * 1024)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let b = (state >> 56) as u8;
            if b < 16 { 0 } else { b }
        })
        .collect();
    ground.send(&garbage);
    ground.send(&framed_telecommand(
        1,
        &Telecommand::Ping { token: 99 },
        &key,
    ));
    let pong = ground.wait_for(Duration::from_secs(20), |t| {
        matches!(t, protocol::Telemetry::Pong { token: 99 })
    });
    assert!(
        pong.is_some(),
        "no pong after the garbage; board log:\n{}",
        board.log()
    );
    // Housekeeping (every 0.5 s here) counts the dropped frames, in the first sample that has
    // counted the ping (a sample sent before the pong may arrive after it).
    let housekeeping = ground.wait_for(
        Duration::from_secs(10),
        |t| matches!(t, protocol::Telemetry::Housekeeping(h) if h.commands_accepted > 0),
    );
    let Some(protocol::Telemetry::Housekeeping(h)) = housekeeping else {
        panic!("no housekeeping counting the dropped frames")
    };
    // About one zero in sixteen bytes: hundreds of frames, nearly all malformed or unparsable.
    assert!(h.frames_dropped >= 100, "{h:?}");
    assert_eq!(h.commands_accepted, 1, "{h:?}");
}
