//! The lander surveys and downlinks over the emulated link into the ground daemon's archive;
//! every image the lander stored arrives byte-identical and is acknowledged (and so deleted).

use std::time::Duration;

use tests::{Hil, scene, survey_of};

#[test]
fn survey_downlink_is_byte_identical_and_acknowledged() {
    let scene = scene(96);
    let (survey, positions) = survey_of(&scene, 6);
    let mut hil = Hil::start(&scene);
    let answer = hil.daemon().command(survey).expect("daemon");
    assert_eq!(answer, Some(protocol::CommandStatus::Accepted));
    let images = 2 * positions;
    let done = hil.wait_until(Duration::from_secs(60), |s, l| {
        s.images_acknowledged == images && l.images_stored == 0
    });
    let snapshot = hil.daemon().snapshot().unwrap();
    assert!(
        done,
        "downlink incomplete: {snapshot:?}, lander {:?}",
        hil.lander.view()
    );
    assert_eq!(hil.images_identical(), Ok(images));
    // Bytes of images and telemetry over bytes on the downlink.
    let view = hil.lander.view();
    let useful = snapshot.stats.image_payload_bytes + snapshot.stats.telemetry_payload_bytes;
    eprintln!(
        "useful share {:.3} of {} bytes sent; {:?}",
        useful as f64 / view.downlink_sent_bytes as f64,
        view.downlink_sent_bytes,
        snapshot.stats
    );
}

/// Link efficiency at the paper's image size on the default link (1 % loss, 1e-6 bit errors,
/// 1 % reordering), with the demo's speed-up and daemon timing: the useful share of the bytes
/// on the downlink (image bytes counted once plus telemetry payload) must reach 95 %, i.e. the
/// daemon asks for next to no chunk that is still in flight. Hand-run: about a minute.
#[test]
#[ignore = "hand-run link efficiency benchmark at 1024 px (about a minute)"]
fn full_size_downlink_useful_share_at_least_95_percent() {
    let positions: usize = std::env::var("H8_POSITIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(6);
    let scene = scene(1024);
    let (survey, positions) = survey_of(&scene, positions);
    let mut hil = Hil::start_with(
        &scene,
        200.0,
        ground::demo::run::DEMO_DAEMON.station_config(),
    );
    let answer = hil.daemon().command(survey).expect("daemon");
    assert_eq!(answer, Some(protocol::CommandStatus::Accepted));
    let images = 2 * positions;
    let done = hil.wait_until(Duration::from_secs(600), |s, l| {
        s.images_acknowledged == images && l.images_stored == 0
    });
    let snapshot = hil.daemon().snapshot().unwrap();
    assert!(done, "downlink incomplete: {snapshot:?}");
    assert_eq!(hil.images_identical(), Ok(images));
    let view = hil.lander.view();
    let useful = snapshot.stats.image_payload_bytes + snapshot.stats.telemetry_payload_bytes;
    let share = useful as f64 / view.downlink_sent_bytes as f64;
    eprintln!(
        "full size, {images} images: useful share {:.2} % of {} bytes sent in {:.0} s mission; \
         frames lost {} corrupted {}; {:?}",
        100.0 * share,
        view.downlink_sent_bytes,
        view.now_s,
        view.downlink_lost,
        view.downlink_corrupted,
        snapshot.stats
    );
    assert!(share >= 0.95, "useful share {share:.4}");
}
