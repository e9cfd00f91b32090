//! Re-keying (issue 16, item 9): an authenticated telecommand installs a new key under a key
//! id; the old key is accepted until a telecommand under the new one confirms it, then refused;
//! the key in use and the pending one survive resets; stale key ids and replays are refused.

mod common;

use common::*;
use lander::Lander;
use protocol::{
    AuthKey, CommandStatus, EventCode, EventValue, KEY_LEN, RejectReason, Rekey, Telecommand,
};

/// The bytes of the key this test installs (its own, not the test key).
const NEW_KEY: [u8; KEY_LEN] = {
    let mut k = [0u8; KEY_LEN];
    let mut i = 0;
    while i < KEY_LEN {
        k[i] = 0x5c ^ (i as u8).wrapping_mul(11);
        i += 1;
    }
    k
};

fn new_key() -> AuthKey {
    AuthKey::new(NEW_KEY)
}

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, world: &Shared) -> Lander<'s> {
    // Every boot gets the provisioned key (id 0); the store decides what is in use.
    let now = world.borrow().now;
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

/// Sends `tc` signed by `key` with the next counter; the status of its answer, if any.
fn send(
    lander: &mut Lander<'_>,
    hw: &mut Hw,
    world: &Shared,
    ground: &mut Ground,
    key: [u8; KEY_LEN],
    tc: &Telecommand,
) -> Option<CommandStatus> {
    let counter = ground.creator.next_counter().unwrap();
    ground.use_key(key);
    let now = world.borrow().now;
    ground.send(&mut hw.link, tc, now);
    run(lander, hw, world, ground, 10, 2, |_, _| false);
    ground
        .acks()
        .iter()
        .find(|a| a.counter == counter)
        .map(|a| a.status)
}

fn key_events(ground: &Ground) -> Vec<(u32, u32)> {
    ground
        .events()
        .iter()
        .filter(|e| e.code == EventCode::KeyChanged)
        .filter_map(|e| match e.values.as_slice() {
            [EventValue::U32(id), EventValue::U32(state)] => Some((*id, *state)),
            _ => None,
        })
        .collect()
}

#[test]
fn old_key_works_until_the_new_one_is_confirmed_across_resets() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    const OLD: [u8; KEY_LEN] = TEST_KEY_BYTES;
    let old = AuthKey::test_key();
    let new = new_key();
    let ping = Telecommand::Ping { token: 1 };
    let rekey = Telecommand::Rekey(Rekey {
        key_id: 1,
        wrapped_key: old.wrap_key(1, &new).unwrap(),
    });
    let accepted = Some(CommandStatus::Accepted);
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        assert_eq!(send(l, h, w, g, OLD, &rekey), accepted);
        assert_eq!(key_events(g), [(1, 0)]);
        // Not confirmed yet: the old key still works, and so does the new.
        assert_eq!(send(l, h, w, g, OLD, &ping), accepted);
    }
    // A reset before confirmation: both keys are accepted again; the new one confirms itself.
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        run(l, h, w, g, 10, 2, |_, _| false); // housekeeping: the ground moves above the floor
        assert_eq!(send(l, h, w, g, OLD, &ping), accepted);
        assert_eq!(send(l, h, w, g, NEW_KEY, &ping), accepted);
        assert_eq!(key_events(g), [(1, 0), (1, 1)]);
        // Confirmed: the old key is refused (dropped unanswered, as any forged frame).
        assert_eq!(send(l, h, w, g, OLD, &ping), None);
        assert_eq!(send(l, h, w, g, NEW_KEY, &ping), accepted);
    }
    // After another reset the store's key is in use, not the provisioned one.
    let mut lander = boot(&mut scratch, &mut hw, &world);
    let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
    run(l, h, w, g, 10, 2, |_, _| false);
    assert_eq!(send(l, h, w, g, OLD, &ping), None);
    assert_eq!(send(l, h, w, g, NEW_KEY, &ping), accepted);
    // A key id not above the one in use is refused, with a clear reason.
    let stale = Telecommand::Rekey(Rekey {
        key_id: 1,
        wrapped_key: new.wrap_key(1, &AuthKey::new([9; KEY_LEN])).unwrap(),
    });
    assert_eq!(
        send(l, h, w, g, NEW_KEY, &stale),
        Some(CommandStatus::Rejected(RejectReason::InvalidParameter))
    );
    assert_eq!(l.command_counts().1, 1);
}
