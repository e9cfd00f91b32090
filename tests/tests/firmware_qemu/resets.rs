//! The board across resets: what must stop and what must survive.

use std::time::Duration;

use protocol::{CommandStatus, EventCode, EventValue, Telecommand};
use sim_hw::qemu_board::QemuBoard;
use station::daemon::{StationNotice, write_random_key};
use tests::{scene, survey_of};

use crate::support::*;

/// The anti-replay ceiling survives the board (issue 15 item 4, issue 16 item 1): the record
/// store is the device server's file. An accepted telecommand replayed after a QEMU
/// `system_reset`, and again on a fresh QEMU process and device server over the same file, is
/// refused and counted; a new one is accepted each time.
#[test]
fn a_telecommand_replayed_after_a_reset_or_on_a_new_qemu_is_refused_and_counted() {
    ensure_qemu();
    let firmware = build_firmware();
    let dir = tempfile::tempdir().expect("temporary directory");
    let key_path = dir.path().join("tc.key");
    let key = write_random_key(&key_path).expect("key file");
    let is_replay = |s: Option<CommandStatus>| {
        matches!(
            s,
            Some(CommandStatus::Rejected(
                protocol::RejectReason::OldCounter | protocol::RejectReason::Replayed
            ))
        )
    };
    let ping = framed_telecommand(1, &Telecommand::Ping { token: 41 }, &key);
    // Above the ceiling persisted after counter 1 (1 + issue 16's window of 64).
    let after_reset = framed_telecommand(1000, &Telecommand::Ping { token: 42 }, &key);
    let after_restart = framed_telecommand(2000, &Telecommand::Ping { token: 43 }, &key);

    let board = QemuBoard::start_with(
        &firmware,
        &scene(64),
        &key_path,
        dir.path(),
        &quick_housekeeping(),
    )
    .expect("QEMU starts");
    let mut ground = RawGround::connect(&board, &key);
    assert_eq!(ground.command(&ping, 1), Some(CommandStatus::Accepted));
    board.reset().expect("monitor takes system_reset");
    assert!(ground.booted(), "no boot after the reset:\n{}", board.log());
    let replayed = ground.command(&ping, 1);
    assert!(is_replay(replayed), "replay after the reset: {replayed:?}");
    assert_eq!(
        ground.command(&after_reset, 1000),
        Some(CommandStatus::Accepted)
    );
    drop(ground);
    board.stop();

    // A new QEMU process and device server, over the same directory's non-volatile memory.
    let board = QemuBoard::start_with(
        &firmware,
        &scene(64),
        &key_path,
        dir.path(),
        &quick_housekeeping(),
    )
    .expect("QEMU starts");
    let mut ground = RawGround::connect(&board, &key);
    for (framed, counter) in [(&ping, 1), (&after_reset, 1000)] {
        let replayed = ground.command(framed, counter);
        assert!(
            is_replay(replayed),
            "replay of counter {counter} on a new QEMU: {replayed:?}"
        );
    }
    assert_eq!(
        ground.command(&after_restart, 2000),
        Some(CommandStatus::Accepted)
    );
    // Counted: the first sample after the new command (housekeeping every 0.5 s here).
    let h = ground
        .wait_for(
            Duration::from_secs(10),
            |t| matches!(t, protocol::Telemetry::Housekeeping(h) if h.commands_accepted > 0),
        )
        .and_then(|t| match t {
            protocol::Telemetry::Housekeeping(h) => Some(h),
            _ => None,
        })
        .expect("housekeeping after the restart");
    assert_eq!(
        (
            h.commands_accepted,
            h.commands_rejected,
            h.last_command_counter
        ),
        (1, 2, 2000),
        "{h:?}"
    );
}

/// A reset of the board (QEMU `system_reset`) during the downlink, with the head slewing, the
/// rover driving and its LEDs lit: the firmware boots again, stops every mechanism before
/// anything else (the simulated world shows them stopped and dark) and answers the ground. The
/// anti-replay ceiling across a reset is tested by
/// `a_telecommand_replayed_after_a_reset_or_on_a_new_qemu_is_refused_and_counted`.
#[test]
fn a_reset_during_the_downlink_boots_again_and_stops_every_mechanism_first() {
    let Booted {
        dir: _dir,
        board,
        mut daemon,
        ..
    } = boot();
    let (survey, _) = survey_of(&scene(IMAGE_SIDE), 1);
    let status = daemon.command(survey).expect("daemon answers");
    assert_eq!(status, Some(CommandStatus::Accepted), "survey: {status:?}");
    let first = daemon.wait_for(Duration::from_secs(40), |n| {
        matches!(n, StationNotice::ImageComplete { .. })
    });
    assert!(
        first.is_some(),
        "no image downlinked; board log:\n{}",
        board.log()
    );
    // Mechanisms in motion, as a reset in the middle of a drive would find them.
    let moving = board.control().with(|core| {
        let now = core.now_s();
        let (pan, tilt) = core.pan_tilt.commanded();
        let slew = core.pan_tilt.command(pan + 0.5, tilt, now).is_ok()
            && core.pan_tilt.true_angles(now + 10.0) != core.pan_tilt.true_angles(now);
        let rover = core.world.rover.as_mut().expect("the scene has a rover");
        rover.start_drive(5.0);
        rover.set_leds(0xff);
        slew && matches!(rover.activity(), sim_hw::rover::RoverActivity::Moving(_))
    });
    assert!(moving, "the head or the rover did not start moving");
    let before = board.device_requests().len();
    board.reset().expect("monitor takes system_reset");
    let boot = daemon.wait_for(Duration::from_secs(20), |n| {
        matches!(n, StationNotice::Event(_, e)
            if e.code == EventCode::Boot && e.values.first() == Some(&EventValue::U32(BOARD_ID)))
    });
    assert!(
        boot.is_some(),
        "no boot after the reset; board log:\n{}",
        board.log()
    );
    let requests = board.device_requests();
    let after: Vec<&str> = requests[before..].to_vec();
    let describe = after
        .iter()
        .position(|r| *r == "Describe")
        .expect("the rebooted board describes its devices");
    assert_eq!(
        &after[describe + 1..describe + 4],
        &["DriveStop", "PanTiltStop", "LedsSet"],
        "requests after the reset: {after:?}"
    );
    // The world agrees: the head holds where it is, the rover stands, every LED is dark.
    let (head_stopped, rover_idle, leds_dark) = board.control().with(|core| {
        let now = core.now_s();
        // Stopped: where the head is now is where it will be in 10 s.
        let (cp, ct) = core.pan_tilt.true_angles(now + 10.0);
        let (p, t) = core.pan_tilt.true_angles(now);
        let rover = core.world.rover.as_ref().expect("the scene has a rover");
        let dark = (0..8).all(|i| !rover.led_lit(i));
        (
            (cp - p).abs() < 1e-9 && (ct - t).abs() < 1e-9,
            matches!(rover.activity(), sim_hw::rover::RoverActivity::Idle),
            dark,
        )
    });
    assert!(head_stopped, "the head is still slewing after the boot");
    assert!(rover_idle, "the rover still drives after the boot");
    assert!(leds_dark, "an LED is still lit after the boot");
    let ping = daemon
        .command(Telecommand::Ping { token: 18 })
        .expect("daemon answers");
    assert_eq!(
        ping,
        Some(CommandStatus::Accepted),
        "ping after the reset: {ping:?}"
    );
    assert_eq!(board.log().matches("lander firmware 1 booted").count(), 2);
    // Not checked: the pair's other image. The board's mass memory is PSRAM whose object
    // table is in `.bss`, so an image not yet downlinked is lost at a reset (measured: the second
    // image never arrived in 40 s after the reset; issue 15, open).
}
