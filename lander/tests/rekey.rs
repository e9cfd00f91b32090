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

fn rekey_to(id: u16, old: &AuthKey, new: &AuthKey) -> Telecommand {
    Telecommand::Rekey(Rekey {
        key_id: id,
        wrapped_key: old.wrap_key(id, new).unwrap(),
    })
}

#[test]
fn a_rekey_sent_again_is_an_accepted_duplicate_and_a_different_key_a_conflict() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = boot(&mut scratch, &mut hw, &world);
    let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
    let rekey = rekey_to(1, &AuthKey::test_key(), &new_key());
    assert_eq!(
        send(l, h, w, g, TEST_KEY_BYTES, &rekey),
        Some(CommandStatus::Accepted)
    );
    // Its acknowledgement was lost: the ground sends it again with a fresh counter.
    assert_eq!(
        send(l, h, w, g, TEST_KEY_BYTES, &rekey),
        Some(CommandStatus::Accepted)
    );
    assert_eq!(key_events(g), [(1, 0)], "stored once");
    let other = rekey_to(1, &AuthKey::test_key(), &AuthKey::new([7; KEY_LEN]));
    assert_eq!(
        send(l, h, w, g, TEST_KEY_BYTES, &other),
        Some(CommandStatus::Rejected(RejectReason::InvalidParameter))
    );
    // The key stored first is the one that confirms.
    let ping = Telecommand::Ping { token: 2 };
    assert_eq!(
        send(l, h, w, g, NEW_KEY, &ping),
        Some(CommandStatus::Accepted)
    );
}

#[test]
fn the_new_key_is_stored_before_its_first_command_is_accepted() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let ping = Telecommand::Ping { token: 3 };
    let status = {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        let rekey = rekey_to(1, &AuthKey::test_key(), &new_key());
        assert_eq!(
            send(l, h, w, g, TEST_KEY_BYTES, &rekey),
            Some(CommandStatus::Accepted)
        );
        // The write of the key in use fails while the first command under the new key runs.
        h.nv.set_failing(true);
        let status = send(l, h, w, g, NEW_KEY, &ping);
        h.nv.set_failing(false);
        // Its answer waits for the store (the telemetry counter); once it answers it is out.
        run(l, h, w, g, 10, 2, |_, _| false);
        status.or_else(|| g.acks().last().map(|a| a.status))
    };
    assert_eq!(
        status,
        Some(CommandStatus::Rejected(RejectReason::HardwareFault)),
        "confirmed without storing the key"
    );
    // Reset: the new key was never reported confirmed, so both are still good; the new one
    // confirms now, and after a further reset the old key stays retired.
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        run(l, h, w, g, 10, 2, |_, _| false);
        assert_eq!(
            send(l, h, w, g, NEW_KEY, &ping),
            Some(CommandStatus::Accepted)
        );
    }
    let mut lander = boot(&mut scratch, &mut hw, &world);
    let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
    run(l, h, w, g, 10, 2, |_, _| false);
    assert_eq!(
        send(l, h, w, g, TEST_KEY_BYTES, &ping),
        None,
        "retired key back"
    );
    assert_eq!(
        send(l, h, w, g, NEW_KEY, &ping),
        Some(CommandStatus::Accepted)
    );
}

#[test]
fn key_records_unreadable_at_boot_are_read_again_before_any_command() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let ping = Telecommand::Ping { token: 4 };
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        let rekey = rekey_to(1, &AuthKey::test_key(), &new_key());
        assert_eq!(
            send(l, h, w, g, TEST_KEY_BYTES, &rekey),
            Some(CommandStatus::Accepted)
        );
        assert_eq!(
            send(l, h, w, g, NEW_KEY, &ping),
            Some(CommandStatus::Accepted)
        );
    }
    // Reset with the store timing out for the boot only: the keys were not read then.
    hw.nv.set_failing(true);
    let mut lander = boot(&mut scratch, &mut hw, &world);
    hw.nv.set_failing(false);
    let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
    run(l, h, w, g, 10, 2, |_, _| false);
    // The provisioned key was retired by the confirmed re-keying: it must not come back.
    assert_eq!(
        send(l, h, w, g, TEST_KEY_BYTES, &ping),
        None,
        "retired key back"
    );
    assert_eq!(
        send(l, h, w, g, NEW_KEY, &ping),
        Some(CommandStatus::Accepted)
    );
}

/// Review of session 7: when the key records are read a poll after the anti-replay ceiling (one
/// read failed at boot), the restored key's verifier keeps the floor: a session recorded under
/// the new key and replayed after the reset changes nothing.
#[test]
fn a_session_replayed_after_a_reset_is_refused_when_the_keys_are_read_late() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut recorded = Vec::new();
    {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
        let rekey = rekey_to(1, &AuthKey::test_key(), &new_key());
        assert_eq!(
            send(l, h, w, g, TEST_KEY_BYTES, &rekey),
            Some(CommandStatus::Accepted)
        );
        g.use_key(NEW_KEY);
        for token in 10..13 {
            let frame = g.frame(&Telecommand::Ping { token }, w.borrow().now);
            h.link.up.extend(&frame);
            recorded.push(frame);
            run(l, h, w, g, 10, 2, |_, _| false);
        }
        let accepted = g
            .acks()
            .iter()
            .filter(|a| a.status == CommandStatus::Accepted)
            .count();
        assert_eq!(accepted, 4, "the re-keying and the three pings");
    }
    // The first read at boot (the key in use) misses; the ceiling is read before the keys.
    hw.nv.fail_next_reads(1);
    let mut lander = boot(&mut scratch, &mut hw, &world);
    let (l, h, w, g) = (&mut lander, &mut hw, &world, &mut ground);
    run(l, h, w, g, 10, 2, |_, _| false);
    g.telemetry.clear();
    for frame in &recorded {
        h.link.up.extend(frame);
    }
    run(l, h, w, g, 10, 4, |_, _| false);
    let acks = g.acks();
    assert_eq!(acks.len(), recorded.len(), "{acks:?}");
    assert!(
        acks.iter().all(|a| matches!(
            a.status,
            CommandStatus::Rejected(RejectReason::Replayed | RejectReason::OldCounter)
        )),
        "replayed session accepted: {acks:?}"
    );
    // The key in use is the new one: a fresh command under it is obeyed.
    assert_eq!(
        send(l, h, w, g, NEW_KEY, &Telecommand::Ping { token: 99 }),
        Some(CommandStatus::Accepted)
    );
}
