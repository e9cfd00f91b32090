//! A survey over a lossy link delivers every image byte-identical, with the encoder angles in
//! its manifest; images leave mass memory only once acknowledged; housekeeping and acks are not
//! starved by image data.

mod common;

use common::*;
use hal::{CameraSide, ImageFormat, Instant};
use lander::Lander;
use protocol::{Camera, Mode, PanTilt, SurveyPlan, SurveyPosition, Telecommand, Telemetry};

const FORMAT: ImageFormat = ImageFormat {
    width: 160,
    height: 120,
    bits: 12,
};

fn plan() -> Telecommand {
    let mut positions = heapless::Vec::new();
    for ring in 0..2u8 {
        for segment in 0..3u8 {
            positions
                .push(SurveyPosition {
                    ring,
                    segment,
                    pan_tilt: PanTilt {
                        pan: -0.4 + 0.4 * f32::from(segment),
                        tilt: 0.25 + 0.35 * f32::from(ring),
                    },
                })
                .unwrap();
        }
    }
    Telecommand::SurveyPlan(SurveyPlan {
        plan_id: 7,
        positions,
    })
}

#[test]
fn survey_over_lossy_link_delivers_every_image_byte_identical() {
    // ≈ 2.5 kB per 10 ms poll: a few chunks a poll.
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 2500);
    ground.loss = 0.05;
    ground.bit_error = 0.05;
    let mut scratch = vec![0u16; FORMAT.pixels()];
    let mut cfg = config();
    cfg.rows_per_poll = 16;
    cfg.housekeeping_period = hal::Duration::from_secs(1);
    let mut lander = Lander::boot(
        cfg,
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    // The survey command (or its ack) may be lost: resend until the lander surveys; a resend
    // that arrives after the first is accepted again but not run twice (at most once).
    let tc = plan();
    let mut accepted = false;
    for _ in 0..20 {
        ground.send(&mut hw.link, &tc, world.borrow().now);
        run(&mut lander, &mut hw, &world, &mut ground, 10, 5, |_, _| {
            false
        });
        if lander.mode() == Mode::Surveying {
            accepted = true;
            break;
        }
    }
    assert!(accepted, "{:?} {:?}", lander.mode(), ground.events());
    let polls = run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        60_000,
        |l, g| g.images.len() == 12 && l.mode() == Mode::Idle && l.images_stored() == 0,
    );
    assert!(
        polls < 60_000,
        "survey finished: {} images",
        ground.images.len()
    );
    assert!(
        ground.frames_lost >= 5,
        "the link did lose frames ({})",
        ground.frames_lost
    );

    // Every image decodes to exactly the frame the camera captured, with its encoder angles.
    let frames = world.borrow().frames.clone();
    assert_eq!(frames.len(), 12);
    let mut ids: Vec<_> = ground.images.keys().copied().collect();
    ids.sort();
    for (k, id) in ids.iter().enumerate() {
        let (manifest, bytes) = &ground.images[id];
        let mut pixels = vec![0u16; FORMAT.pixels()];
        protocol::codec::decode(bytes, &mut pixels).unwrap();
        let (side, truth) = &frames[k];
        assert_eq!(&pixels, truth, "image {id} is byte-identical");
        let expected_side = if k % 2 == 0 {
            CameraSide::Left
        } else {
            CameraSide::Right
        };
        assert_eq!(*side, expected_side);
        assert_eq!(
            manifest.camera,
            if k % 2 == 0 {
                Camera::Left
            } else {
                Camera::Right
            }
        );
        // Encoder angles, not commands: the mock reaches command + (0.0013, −0.0007).
        let position = k / 2;
        let commanded_pan = -0.4 + 0.4 * (position % 3) as f32;
        assert!((manifest.encoder.pan - (commanded_pan + 0.0013)).abs() < 2e-5);
        assert!((manifest.commanded.pan - commanded_pan).abs() < 1e-6);
        assert_eq!(manifest.ring as usize, position / 3);
    }
    // Acknowledged images are gone from mass memory.
    assert!(hw.memory.objects.is_empty());
    // Housekeeping kept flowing during the image downlink.
    let hk = ground
        .telemetry
        .iter()
        .filter(|t| matches!(t, Telemetry::Housekeeping(_)))
        .count();
    let seconds = polls as f64 * 0.01;
    assert!(
        hk as f64 >= 0.8 * seconds * 0.95,
        "{hk} housekeeping in {seconds} s"
    );
}

#[test]
fn unacknowledged_image_is_announced_a_bounded_number_of_times_then_given_up() {
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 1 << 20);
    let mut scratch = vec![0u16; FORMAT.pixels()];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    ground.send(
        &mut hw.link,
        &Telecommand::CaptureAt(protocol::CaptureAt {
            pan_tilt: PanTilt {
                pan: 0.0,
                tilt: 0.3,
            },
            cameras: protocol::CameraSelection::Left,
        }),
        Instant::from_micros(0),
    );
    // The ground hears everything but never answers (its uplink is cut).
    let mut announcements = 0;
    let mut gave_up = false;
    for _ in 0..3000 {
        let now = world.borrow().now;
        lander.poll(&mut hw, now);
        ground.loss = 0.0;
        let before = ground.telemetry.len();
        ground.receive(&mut hw.link, now);
        hw.link.up.clear();
        for t in &ground.telemetry[before..] {
            match t {
                Telemetry::ImageManifest(_) => announcements += 1,
                Telemetry::Event(e) if e.code == protocol::EventCode::ImageDeleted => {
                    gave_up = true
                }
                _ => {}
            }
        }
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(10);
    }
    assert_eq!(
        announcements,
        lander::config::DEFAULT_MAX_ANNOUNCEMENTS as usize
    );
    assert!(gave_up, "an event says the lander gave up");
    // Given up, but never deleted without an acknowledgement: the image and its manifest
    // object (kept for a reset) are both still there.
    let image = lander::persistence::MANIFEST_OBJECT_BIT - 1;
    let images = hw.memory.objects.keys().filter(|&&id| id <= image).count();
    assert_eq!((images, hw.memory.objects.len()), (1, 2));
}

/// Drops the complete telemetry frames waiting on the downlink for which `lose` says so.
fn lose_frames(link: &mut MockLink, mut lose: impl FnMut(&Telemetry) -> bool) {
    let bytes = std::mem::take(&mut link.down);
    let mut kept = Vec::new();
    let mut frame = Vec::new();
    for b in bytes {
        frame.push(b);
        if b != 0 {
            continue;
        }
        let mut deframer: protocol::Deframer = protocol::Deframer::new();
        let mut packet = None;
        deframer.feed(&frame, |e| {
            if let protocol::DeframeEvent::Frame(p) = e {
                packet = Some(p.to_vec());
            }
        });
        let dropped = packet
            .and_then(|p| {
                protocol::parse_telemetry(&p, &protocol::AuthKey::test_key().telemetry_key()).ok()
            })
            .is_some_and(|(_, tm)| lose(&tm));
        if !dropped {
            kept.extend_from_slice(&frame);
        }
        frame.clear();
    }
    kept.extend_from_slice(&frame);
    link.down = kept;
}

#[test]
fn lost_manifest_and_lost_final_chunks_are_recovered_by_bounded_reannouncement() {
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 2500);
    let mut scratch = vec![0u16; FORMAT.pixels()];
    let mut lander = Lander::boot(
        config(),
        protocol::AuthKey::test_key(),
        &mut scratch,
        &mut hw,
        Instant::from_micros(0),
    );
    ground.send(
        &mut hw.link,
        &Telecommand::CaptureAt(protocol::CaptureAt {
            pan_tilt: PanTilt {
                pan: 0.0,
                tilt: 0.3,
            },
            cameras: protocol::CameraSelection::Left,
        }),
        Instant::from_micros(0),
    );
    // The link loses the first announcement, and the last two chunks both on the first pass
    // and when they are first sent again: the ground cannot ask for what it does not know is
    // missing, so only the lander's re-announcement after its acknowledgement timeout (2 s
    // here) gets the transfer going again.
    let mut manifests = 0;
    let mut sent: std::collections::HashMap<u16, u32> = Default::default();
    let mut chunks = u16::MAX;
    let mut lost = 0;
    let mut polls = 0;
    while polls < 10_000 && !(ground.images.len() == 1 && lander.images_stored() == 0) {
        let now = world.borrow().now;
        lander.poll(&mut hw, now);
        lose_frames(&mut hw.link, |tm| match tm {
            Telemetry::ImageManifest(m) => {
                manifests += 1;
                chunks = m.chunk_count().unwrap();
                manifests == 1
            }
            Telemetry::ImageChunk(c) => {
                let n = sent.entry(c.chunk_index).or_default();
                *n += 1;
                let gone = c.chunk_index + 2 >= chunks && *n <= 2;
                lost += u32::from(gone);
                gone
            }
            _ => false,
        });
        ground.receive(&mut hw.link, now);
        let mut w = world.borrow_mut();
        w.now = w.now + hal::Duration::from_millis(10);
        polls += 1;
    }
    assert_eq!(ground.images.len(), 1, "recovered after {polls} polls");
    assert_eq!(lander.images_stored(), 0, "acknowledged and deleted");
    assert!(hw.memory.objects.is_empty());
    assert!(lost >= 4, "the final chunks were lost twice ({lost})");
    assert!(
        (3..=usize::from(lander::config::DEFAULT_MAX_ANNOUNCEMENTS) + 2).contains(&manifests),
        "{manifests} announcements"
    );
    // Byte-identical to the captured frame.
    let (_, bytes) = ground.images.values().next().unwrap();
    let mut pixels = vec![0u16; FORMAT.pixels()];
    protocol::codec::decode(bytes, &mut pixels).unwrap();
    assert_eq!(pixels, world.borrow().frames[0].1);
    // The lander never gave up on it (its give-up event is ImageDeleted with a 0 flag).
    assert!(
        !ground
            .events()
            .iter()
            .any(|e| e.code == protocol::EventCode::ImageDeleted && e.values.len() == 2)
    );
}
