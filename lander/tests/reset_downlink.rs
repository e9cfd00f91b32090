//! Stored images survive a reset (issue 16, item 2): a reset in the middle of a survey's
//! downlink boots a new lander over the same mass memory, which rebuilds its image table from
//! the objects and their manifests, announces them again and completes every transfer. Each
//! image arrives once, byte-identical to what the camera captured, under the id it was stored
//! with; a new capture after the reset gets an id never used before.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::*;
use hal::ImageFormat;
use lander::Lander;
use protocol::{AuthKey, Mode, PanTilt, SurveyPlan, SurveyPosition, Telecommand, Telemetry};

const FORMAT: ImageFormat = ImageFormat {
    width: 160,
    height: 120,
    bits: 12,
};

fn plan() -> Telecommand {
    let positions = (0..3u8)
        .map(|segment| SurveyPosition {
            ring: 0,
            segment,
            pan_tilt: PanTilt {
                pan: -0.4 + 0.4 * f32::from(segment),
                tilt: 0.3,
            },
        })
        .collect();
    Telecommand::SurveyPlan(SurveyPlan {
        plan_id: 3,
        positions,
    })
}

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, world: &Shared) -> Lander<'s> {
    let now = world.borrow().now;
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

/// Image ids announced in the telemetry so far.
fn announced(ground: &Ground) -> BTreeSet<u32> {
    ground
        .telemetry
        .iter()
        .filter_map(|t| match t {
            Telemetry::ImageManifest(m) => Some(m.image_id),
            _ => None,
        })
        .collect()
}

#[test]
fn reset_mid_downlink_loses_and_duplicates_no_image() {
    // ≈ 2.5 kB a 10 ms poll: an image takes several polls to go down.
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 2500);
    let mut scratch = vec![0u16; FORMAT.pixels()];
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        ground.send(&mut hw.link, &plan(), world.borrow().now);
        // Reset once two images are through and acknowledged and a third is under way.
        let polls = run(
            &mut lander,
            &mut hw,
            &world,
            &mut ground,
            10,
            20_000,
            |_, g| g.images.len() >= 2 && !g.receptions.is_empty(),
        );
        assert!(polls < 20_000, "{} images", ground.images.len());
    }
    let stored_at_reset: BTreeMap<u32, Vec<u8>> = hw
        .memory
        .objects
        .iter()
        .filter(|(id, (_, _, sealed))| **id < lander::persistence::MANIFEST_OBJECT_BIT && *sealed)
        .map(|(id, (bytes, _, _))| (*id, bytes.clone()))
        .collect();
    let received_before: BTreeSet<u32> = ground.images.keys().copied().collect();
    let sealed_before_reset: BTreeSet<u32> = received_before
        .iter()
        .copied()
        .chain(stored_at_reset.keys().copied())
        .collect();
    assert!(
        !stored_at_reset.is_empty(),
        "images were waiting in mass memory at the reset"
    );

    let mut lander = boot(&mut scratch, &mut hw, &world);
    assert_eq!(lander.images_stored(), stored_at_reset.len());
    let polls = run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        60_000,
        |l, g| g.images.len() == sealed_before_reset.len() && l.images_stored() == 0,
    );
    assert!(
        polls < 60_000,
        "after the reset: {} of {} images",
        ground.images.len(),
        sealed_before_reset.len()
    );

    // Every image stored before the reset arrived once, under its own id, and no other id.
    let received: BTreeSet<u32> = ground.images.keys().copied().collect();
    assert_eq!(received, sealed_before_reset);
    assert!(announced(&ground).is_subset(&sealed_before_reset));
    let frames = world.borrow().frames.clone();
    for (id, (manifest, bytes)) in &ground.images {
        if let Some(at_reset) = stored_at_reset.get(id) {
            assert_eq!(bytes, at_reset, "image {id} as stored");
        }
        // Ids are given in capture order from 1: image k is the k-th frame exposed.
        let mut pixels = vec![0u16; FORMAT.pixels()];
        protocol::codec::decode(bytes, &mut pixels).unwrap();
        assert_eq!(
            pixels,
            frames[*id as usize - 1].1,
            "image {id} byte-identical"
        );
        assert_eq!(manifest.image_id, *id);
    }
    // Acknowledged images and their manifests are gone; so is the image cut by the reset.
    assert!(
        hw.memory.objects.is_empty(),
        "{:?}",
        hw.memory.objects.keys()
    );

    // A capture after the reset gets an id above every id used before it.
    let capture = Telecommand::CaptureAt(protocol::CaptureAt {
        pan_tilt: PanTilt {
            pan: 0.0,
            tilt: 0.3,
        },
        cameras: protocol::CameraSelection::Left,
    });
    ground.send(&mut hw.link, &capture, world.borrow().now);
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        2_000,
        |l, g| l.mode() == Mode::Idle && g.images.len() > sealed_before_reset.len(),
    );
    let new_ids: Vec<u32> = ground
        .images
        .keys()
        .filter(|id| !sealed_before_reset.contains(id))
        .copied()
        .collect();
    assert_eq!(new_ids.len(), 1, "{new_ids:?}");
    let highest_before = frames.len() as u32;
    assert!(
        new_ids[0] > highest_before,
        "{new_ids:?} after {highest_before}"
    );
}
