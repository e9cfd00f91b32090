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
