//! The survey downlink under faults (issue 8, item 5): each case ends with every image the lander
//! stored byte-identical in the archive and acknowledged, or — for a hardware fault — with the
//! lander in safe mode, the reason in the archive, and nothing acknowledged lost.

use std::time::Duration;

use protocol::{CommandStatus, Mode};
use station::archive::{Archive, ImageState};
use tests::{Hil, scene, survey_of, test_station_config};

const SIZE: u32 = 96;
const POSITIONS: usize = 4;

fn run_survey(hil: &mut Hil, positions: usize, scene: &sim_hw::Scene) {
    let (survey, n) = survey_of(scene, positions);
    assert_eq!(n, positions);
    let answer = hil.daemon().command(survey).expect("daemon");
    assert_eq!(answer, Some(CommandStatus::Accepted));
}

fn wait_all_acknowledged(hil: &mut Hil, images: usize, timeout: Duration) {
    let done = hil.wait_until(timeout, |s, l| {
        s.images_acknowledged == images && l.images_stored == 0
    });
    let snapshot = hil.daemon().snapshot().unwrap();
    assert!(
        done,
        "downlink incomplete: {snapshot:?}, lander {:?}",
        hil.lander.view()
    );
}

#[test]
fn ten_percent_loss_with_bit_errors_delivers_every_image_byte_identical() {
    let mut scene = scene(SIZE);
    scene.link.loss = 0.10;
    scene.link.bit_error_rate = 1e-5;
    let mut hil = Hil::start(&scene);
    run_survey(&mut hil, POSITIONS, &scene);
    wait_all_acknowledged(&mut hil, 2 * POSITIONS, Duration::from_secs(90));
    assert_eq!(hil.images_identical(), Ok(2 * POSITIONS));
    let stats = hil.stop_daemon();
    let view = hil.lander.view();
    assert!(
        view.downlink_lost > 0 && view.downlink_corrupted > 0,
        "{view:?}"
    );
    assert!(stats.retransmission_requests > 0, "{stats:?}");
}

#[test]
fn link_outage_during_downlink_is_recovered() {
    let mut scene = scene(SIZE);
    // Nothing gets through, either way, for 40 s of mission time from the first capture on.
    scene.link.outages_s = vec![[4.0, 44.0]];
    let mut hil = Hil::start(&scene);
    run_survey(&mut hil, POSITIONS, &scene);
    wait_all_acknowledged(&mut hil, 2 * POSITIONS, Duration::from_secs(90));
    assert_eq!(hil.images_identical(), Ok(2 * POSITIONS));
    assert!(hil.lander.view().now_s > 44.0);
}

#[test]
fn daemon_killed_and_restarted_mid_downlink_loses_nothing_and_reuses_no_counter() {
    let scene = scene(SIZE);
    let mut hil = Hil::start(&scene);
    run_survey(&mut hil, POSITIONS, &scene);
    let first = hil.wait_until(Duration::from_secs(30), |s, _| s.images_acknowledged >= 2);
    assert!(first, "no image arrived before the kill");
    hil.kill_and_restart_daemon(Duration::from_millis(300));
    wait_all_acknowledged(&mut hil, 2 * POSITIONS, Duration::from_secs(120));
    assert_eq!(hil.images_identical(), Ok(2 * POSITIONS));
    hil.stop_daemon();
    let archive = Archive::open(&hil.archive_dir()).unwrap();
    let commands = archive.commands().unwrap();
    assert!(commands.windows(2).all(|w| w[0].counter < w[1].counter));
    // The lander never saw a counter twice from the two daemons: no command was refused as
    // replayed or old on its first copy.
    for c in &commands {
        if let Some(reason) = &c.reason {
            assert!(
                c.attempts > 1 || !(reason.contains("Replayed") || reason.contains("OldCounter")),
                "command {} ({}) refused: {reason}",
                c.counter,
                c.kind
            );
        }
    }
}

#[test]
fn pan_tilt_stall_puts_lander_in_safe_mode_with_reason_archived_and_keeps_acknowledged_images() {
    let scene = scene(SIZE);
    let mut hil = Hil::start(&scene);
    run_survey(&mut hil, 8, &scene);
    // Stall the head as soon as the first pair is stored, mid-survey.
    let start = std::time::Instant::now();
    while hil.lander.stored_images().len() < 2 {
        assert!(start.elapsed() < Duration::from_secs(30), "no pair stored");
        std::thread::sleep(Duration::from_millis(5));
    }
    hil.change(Box::new(|core| {
        let now = core.now_s();
        core.pan_tilt.set_stall(true, now);
    }));
    let safe = hil.wait_until(Duration::from_secs(60), |_, l| l.mode == Some(Mode::Safe));
    assert!(safe, "lander not in safe mode: {:?}", hil.lander.view());
    // What the lander stored before the stall still comes down.
    let stored = hil.lander.stored_images().len();
    wait_all_acknowledged(&mut hil, stored, Duration::from_secs(60));
    hil.stop_daemon();
    let archive = Archive::open(&hil.archive_dir()).unwrap();
    let events = archive.events().unwrap();
    assert!(
        events
            .iter()
            .any(|(source, _, code, _)| source == "lander" && code == "PanTiltFault"),
        "{events:?}"
    );
    let acknowledged = archive
        .images()
        .unwrap()
        .into_iter()
        .filter(|i| i.state == ImageState::Acknowledged)
        .count();
    assert!((2..16).contains(&acknowledged), "{acknowledged}");
    assert_eq!(hil.images_identical(), Ok(stored));
}

/// A lander that goes silent mid-image for longer than the daemon's quiet wait (the simulation
/// frozen, as a full-size capture on a loaded machine freezes it) must not be asked for the
/// chunks still queued behind the silence: on a clean link the images then come down with no
/// retransmission request and no chunk twice (the link-efficiency fix of issue 8).
#[test]
fn lander_silent_mid_image_is_not_asked_for_the_chunks_it_has_not_sent_yet() {
    let mut scene = scene(512);
    scene.link.loss = 0.0;
    scene.link.bit_error_rate = 0.0;
    scene.link.duplication = 0.0;
    scene.link.reorder = 0.0;
    // A slower downlink (16 kbit/s): an image takes seconds of wall time, so the silence
    // starts in the middle of an image.
    scene.link.downlink_bps = 16_000.0;
    // On a loaded machine the test thread may look again only when the pair is nearly down;
    // the silence must start with image data still queued on the lander (8 kB: seconds of
    // this link), so such a run is not a test of the case, and it is run again (at most 3).
    let mut hil = None;
    for attempt in 1..=3 {
        let mut h = Hil::start(&scene);
        run_survey(&mut h, 1, &scene);
        // A few chunks of the first image are in; most of the pair is still queued.
        let started = h.wait_until(Duration::from_secs(60), |s, _| {
            s.stats.image_payload_bytes > 8_000
        });
        assert!(started, "no image data: {:?}", h.lander.view());
        let before = h.daemon().snapshot().expect("snapshot");
        let stored: u64 = h
            .lander
            .stored_images()
            .values()
            .map(|bytes| bytes.len() as u64)
            .sum();
        if before.transfers_in_progress >= 1 && before.stats.image_payload_bytes + 8_000 <= stored {
            hil = Some((h, before));
            break;
        }
        eprintln!("attempt {attempt}: too late, {stored} bytes stored, {before:?}");
        h.stop_daemon();
    }
    let (mut hil, before) = hil.expect("the silence never started with image data queued");
    let silence = 2 * test_station_config().nak_idle + Duration::from_millis(500);
    hil.change(Box::new(move |_| std::thread::sleep(silence)));
    wait_all_acknowledged(&mut hil, 2, Duration::from_secs(90));
    assert_eq!(hil.images_identical(), Ok(2));
    let stats = hil.stop_daemon();
    eprintln!("after a silence of {silence:?} from {before:?}: {stats:?}");
    assert_eq!(
        (stats.duplicate_chunks, stats.chunks_requested),
        (0, 0),
        "{stats:?}"
    );
}
