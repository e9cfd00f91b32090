//! Stored images at boot under memory faults (review of issue 16, items B4 and B5): a mass
//! memory that fails to answer while the image table is rebuilt must delete nothing, and a
//! reset between an image's last byte and its manifest must not lose the image.

mod common;

use common::*;
use hal::ImageFormat;
use lander::Lander;
use lander::persistence::{MANIFEST_OBJECT_BIT, manifest_object};
use protocol::{AuthKey, CameraSelection, PanTilt, Telecommand};

const FORMAT: ImageFormat = ImageFormat {
    width: 64,
    height: 48,
    bits: 12,
};

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, world: &Shared) -> Lander<'s> {
    let now = world.borrow().now;
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

fn capture(cameras: CameraSelection) -> Telecommand {
    Telecommand::CaptureAt(protocol::CaptureAt {
        pan_tilt: PanTilt {
            pan: 0.1,
            tilt: 0.3,
        },
        cameras,
    })
}

/// Image ids in mass memory (not manifests).
fn image_objects(hw: &Hw) -> Vec<u32> {
    let mut ids: Vec<u32> = hw
        .memory
        .objects
        .keys()
        .filter(|id| **id & MANIFEST_OBJECT_BIT == 0)
        .copied()
        .collect();
    ids.sort_unstable();
    ids
}

#[test]
fn a_read_error_at_boot_deletes_no_image_and_the_table_is_rebuilt_later() {
    // The link takes nothing (credit 0): both images stay in mass memory for the reset.
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 0);
    let mut scratch = vec![0u16; FORMAT.pixels()];
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        ground.send(
            &mut hw.link,
            &capture(CameraSelection::Both),
            world.borrow().now,
        );
        run(
            &mut lander,
            &mut hw,
            &world,
            &mut ground,
            10,
            400,
            |l, _| l.images_stored() == 2 && l.mode() == protocol::Mode::Idle,
        );
        assert_eq!(lander.images_stored(), 2);
    }
    let stored = image_objects(&hw);
    assert_eq!(stored.len(), 2, "{stored:?}");
    // Reset while the memory times out on its next 3 reads (a transient fault).
    hw.memory.failing_reads = 3;
    hw.link.credit_per_poll = 1 << 20;
    let mut lander = boot(&mut scratch, &mut hw, &world);
    assert_eq!(
        image_objects(&hw),
        stored,
        "an image was deleted on a read error"
    );
    // The memory answers again: the table is rebuilt and both images go down whole.
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        2_000,
        |_, g| g.images.len() == 2,
    );
    let mut received: Vec<u32> = ground.images.keys().copied().collect();
    received.sort_unstable();
    assert_eq!(received, stored);
}

#[test]
fn a_reset_between_an_image_and_its_manifest_keeps_the_image() {
    let (world, mut hw, mut ground) = rover_at_5_m(FORMAT, 4_000_000, 1 << 20);
    let mut scratch = vec![0u16; FORMAT.pixels()];
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        // Power is lost right after the first seal of the capture: on the old order (seal the
        // image, then write its manifest) the image is sealed with no manifest; on the new one
        // (manifest first) the manifest is sealed and the image is whole but unsealed.
        hw.memory.seals_before_power_off = Some(1);
        ground.send(
            &mut hw.link,
            &capture(CameraSelection::Left),
            world.borrow().now,
        );
        run(
            &mut lander,
            &mut hw,
            &world,
            &mut ground,
            10,
            200,
            |_, _| false,
        );
    }
    let image = image_objects(&hw);
    assert_eq!(image.len(), 1, "the capture's image object: {image:?}");
    let id = image[0];
    // The reset: power is back, a new lander boots over the same memory.
    hw.memory.seals_before_power_off = None;
    let mut lander = boot(&mut scratch, &mut hw, &world);
    assert_eq!(lander.images_stored(), 1, "the image was dropped at boot");
    assert!(hw.memory.objects[&id].2, "sealed at boot");
    run(
        &mut lander,
        &mut hw,
        &world,
        &mut ground,
        10,
        2_000,
        |_, g| g.images.contains_key(&id),
    );
    let (_, bytes) = &ground.images[&id];
    let mut pixels = vec![0u16; FORMAT.pixels()];
    protocol::codec::decode(bytes, &mut pixels).unwrap();
    assert_eq!(
        pixels,
        world.borrow().frames[0].1,
        "image {id} byte-identical"
    );
    // Acknowledged: the image and its manifest are deleted.
    run(&mut lander, &mut hw, &world, &mut ground, 10, 50, |_, _| {
        false
    });
    assert!(!hw.memory.objects.contains_key(&manifest_object(id).0));
    assert!(!hw.memory.objects.contains_key(&id));
}
