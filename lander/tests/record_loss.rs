//! A damaged non-volatile record is not a first boot (review of issue 16, items B1 and B2).
//! When the anti-replay ceiling cannot be trusted (both slots fail their CRC, or the record has
//! the wrong length), a recorded session replayed into the lander must change nothing, a
//! critical event must name the record, and the ground must be able to re-establish it: the
//! lander accepts only `Rekey`, and the first telecommand under the new key rewrites the record
//! (every telecommand recorded before is under the old key, so it can never pass again).

mod common;

use common::*;
use hal::{NonVolatileMemory, RecordStore, SLOT_LEN};
use lander::Lander;
use lander::persistence::{ACTIVE_KEY_RECORD, COUNTER_RECORD};
use protocol::{
    AuthKey, CommandStatus, EventCode, EventValue, KEY_LEN, RejectReason, Rekey, SafetyLimits,
    Severity, Telecommand,
};

const NEW_KEY: [u8; KEY_LEN] = [0x3c; KEY_LEN];

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, world: &Shared) -> Lander<'s> {
    let now = world.borrow().now;
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

fn limits() -> Telecommand {
    Telecommand::SetLimits(SafetyLimits {
        max_deviation_m: 0.5,
        ..lander::config::DEFAULT_LIMITS
    })
}

/// A session of three commands; their frames, as an eavesdropper recorded them.
fn record_session(world: &Shared, hw: &mut Hw, ground: &mut Ground) -> Vec<Vec<u8>> {
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = boot(&mut scratch, hw, world);
    let mut recorded = Vec::new();
    for tc in [
        limits(),
        Telecommand::SetHousekeepingPeriod { period_ms: 500 },
        Telecommand::Ping { token: 1 },
    ] {
        let frame = ground.frame(&tc, world.borrow().now);
        hw.link.up.extend(&frame);
        recorded.push(frame);
        run(&mut lander, hw, world, ground, 10, 3, |_, _| false);
    }
    assert_eq!(lander.command_counts(), (3, 0));
    recorded
}

/// Critical `RecordCorrupt` events: (record id, 1 found corrupt / 0 re-established).
fn record_events(ground: &Ground) -> Vec<(u32, u32)> {
    ground
        .events()
        .iter()
        .filter(|e| e.code == EventCode::RecordCorrupt && e.severity == Severity::Critical)
        .filter_map(|e| match e.values.as_slice() {
            [EventValue::U32(record), EventValue::U32(state)] => Some((*record, *state)),
            _ => None,
        })
        .collect()
}

/// Replays `recorded` into a lander booted on the damaged store and checks nothing changed,
/// then re-establishes the record with a re-keying; returns the statuses of the replays.
fn replay_then_rekey(world: &Shared, hw: &mut Hw, ground: &mut Ground, recorded: &[Vec<u8>]) {
    let mut scratch = vec![0u16; 4 * 64 * 48];
    ground.telemetry.clear();
    let mut lander = boot(&mut scratch, hw, world);
    for frame in recorded {
        hw.link.up.extend(frame);
    }
    run(&mut lander, hw, world, ground, 10, 4, |_, _| false);
    let acks = ground.acks();
    assert_eq!(acks.len(), recorded.len(), "{acks:?}");
    assert!(
        acks.iter()
            .all(|a| a.status == CommandStatus::Rejected(RejectReason::RecordsLost)),
        "{acks:?}"
    );
    assert_eq!(lander.config().limits, lander::config::DEFAULT_LIMITS);
    assert_eq!(
        lander.config().housekeeping_period,
        lander::config::DEFAULT_HOUSEKEEPING_PERIOD
    );
    assert_eq!(record_events(ground), [(u32::from(COUNTER_RECORD.0), 1)]);

    // A fresh command under the key in use is refused too: only Rekey passes.
    let now = world.borrow().now;
    ground.send(&mut hw.link, &limits(), now);
    run(&mut lander, hw, world, ground, 10, 2, |_, _| false);
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Rejected(RejectReason::RecordsLost)
    );
    let rekey = Telecommand::Rekey(Rekey {
        key_id: 1,
        wrapped_key: AuthKey::test_key()
            .wrap_key(1, &AuthKey::new(NEW_KEY))
            .unwrap(),
    });
    ground.send(&mut hw.link, &rekey, now);
    run(&mut lander, hw, world, ground, 10, 2, |_, _| false);
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Accepted
    );
    // The first command under the new key confirms it and re-establishes the record.
    ground.use_key(NEW_KEY);
    ground.send(&mut hw.link, &limits(), now);
    run(&mut lander, hw, world, ground, 10, 3, |_, _| false);
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Accepted
    );
    assert_eq!(lander.config().limits.max_deviation_m, 0.5);
    assert_eq!(
        record_events(ground),
        [
            (u32::from(COUNTER_RECORD.0), 1),
            (u32::from(COUNTER_RECORD.0), 0)
        ]
    );
    let mut buf = [0u8; 4];
    let stored = RecordStore::new(&mut hw.nv).load(COUNTER_RECORD, &mut buf);
    assert_eq!(stored, Ok(Some(4)), "the ceiling is written again");
    drop(lander);

    // After another reset the old recording is under a retired key: dropped unanswered.
    let mut lander = boot(&mut scratch, hw, world);
    let before = ground.acks().len();
    for frame in recorded {
        hw.link.up.extend(frame);
    }
    run(&mut lander, hw, world, ground, 10, 4, |_, _| false);
    assert_eq!(ground.acks().len(), before);
    assert_eq!(lander.command_counts(), (0, 0));
}

#[test]
fn a_counter_record_with_both_slots_corrupt_is_lost_until_a_new_key_is_confirmed() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let recorded = record_session(&world, &mut hw, &mut ground);
    // One payload byte flipped in each of the counter record's two slots.
    let base = u32::from(COUNTER_RECORD.0) * 2 * SLOT_LEN as u32;
    for slot in [base, base + SLOT_LEN as u32] {
        let mut byte = [0u8; 1];
        hw.nv.read(slot + 8, &mut byte).unwrap();
        hw.nv.write(slot + 8, &[byte[0] ^ 0x40]).unwrap();
    }
    replay_then_rekey(&world, &mut hw, &mut ground, &recorded);
}

#[test]
fn a_counter_record_of_the_wrong_length_is_lost_and_recoverable() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let recorded = record_session(&world, &mut hw, &mut ground);
    // A valid record of 8 bytes where a 4-byte ceiling belongs.
    RecordStore::new(&mut hw.nv)
        .store(COUNTER_RECORD, &[0x11; 8])
        .unwrap();
    replay_then_rekey(&world, &mut hw, &mut ground, &recorded);
}

/// Review of session 7: a lander never re-keyed whose active-key record is damaged (an erased
/// slot with a flipped bit) is not locked out: the provisioned key was never retired, so a
/// `Rekey` under it passes and the new key confirms and re-establishes the record. (While a
/// re-keying had begun, the same damage lets only the pending key through: the key in use may be
/// a retired one.)
#[test]
fn a_damaged_active_key_record_of_a_lander_never_rekeyed_is_recovered_by_a_rekey() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let base = u32::from(ACTIVE_KEY_RECORD.0) * 2 * SLOT_LEN as u32;
    hw.nv.write(base + 8, &[0xbf]).unwrap();
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let mut lander = boot(&mut scratch, &mut hw, &world);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 2, |_, _| {
        false
    });
    let now = world.borrow().now;
    ground.send(&mut hw.link, &limits(), now);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 2, |_, _| {
        false
    });
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Rejected(RejectReason::RecordsLost)
    );
    let rekey = Telecommand::Rekey(Rekey {
        key_id: 1,
        wrapped_key: AuthKey::test_key()
            .wrap_key(1, &AuthKey::new(NEW_KEY))
            .unwrap(),
    });
    ground.send(&mut hw.link, &rekey, now);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 2, |_, _| {
        false
    });
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Accepted,
        "locked out"
    );
    ground.use_key(NEW_KEY);
    ground.send(&mut hw.link, &limits(), now);
    run(&mut lander, &mut hw, &world, &mut ground, 10, 3, |_, _| {
        false
    });
    assert_eq!(
        ground.acks().last().unwrap().status,
        CommandStatus::Accepted
    );
    assert_eq!(lander.config().limits.max_deviation_m, 0.5);
    assert_eq!(
        record_events(&ground),
        [
            (u32::from(ACTIVE_KEY_RECORD.0), 1),
            (u32::from(ACTIVE_KEY_RECORD.0), 0)
        ]
    );
}
