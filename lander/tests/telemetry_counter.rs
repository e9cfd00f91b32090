//! Telemetry authentication across a lander reset (issue 16, item 8): every telemetry packet
//! carries a tag and a counter the lander persists, so after a reset the ground accepts every
//! new packet (no counter is used twice) and refuses every packet recorded before it.

mod common;

use common::*;
use lander::Lander;
use lander::persistence::TELEMETRY_COUNTER_WINDOW;
use protocol::{AuthKey, DeframeEvent, Deframer, Error, Telecommand};

fn boot<'s>(scratch: &'s mut [u16], hw: &mut Hw, world: &Shared) -> Lander<'s> {
    let now = world.borrow().now;
    Lander::boot(config(), AuthKey::test_key(), scratch, hw, now)
}

/// The packets in the lander's downlink bytes so far (and clears them).
fn take_packets(hw: &mut Hw) -> Vec<Vec<u8>> {
    let mut deframer: Deframer = Deframer::new();
    let mut packets = Vec::new();
    deframer.feed(&hw.link.down, |e| {
        if let DeframeEvent::Frame(p) = e {
            packets.push(p.to_vec());
        }
    });
    hw.link.down.clear();
    packets
}

fn counter_of(packet: &[u8]) -> u32 {
    u32::from_be_bytes(packet[15..19].try_into().unwrap())
}

#[test]
fn after_a_reset_new_telemetry_is_accepted_and_recorded_telemetry_refused() {
    let (world, mut hw, mut ground) = rover_at_5_m(TINY_FORMAT, 10_000_000, 1 << 20);
    let mut scratch = vec![0u16; 4 * 64 * 48];
    let recorded = {
        let mut lander = boot(&mut scratch, &mut hw, &world);
        for token in 0..20 {
            let now = world.borrow().now;
            let frame = ground.frame(&Telecommand::Ping { token }, now);
            hw.link.up.extend(&frame);
            lander.poll(&mut hw, now);
            world.borrow_mut().now = now + hal::Duration::from_millis(100);
        }
        take_packets(&mut hw)
    };
    // Boot event, 20 acks, 20 pongs, housekeeping: at least 41 packets, counters from 0.
    assert!(recorded.len() >= 41, "{}", recorded.len());
    let highest_before = recorded.iter().map(|p| counter_of(p)).max().unwrap();
    for p in &recorded {
        ground.verify_telemetry(p).unwrap();
    }

    let mut lander = boot(&mut scratch, &mut hw, &world);
    let now = world.borrow().now;
    let frame = ground.frame(&Telecommand::Ping { token: 99 }, now);
    hw.link.up.extend(&frame);
    lander.poll(&mut hw, now);
    let after = take_packets(&mut hw);
    assert!(after.len() >= 3, "{}", after.len());
    // The new counters start above the persisted ceiling, so above every one used before.
    let lowest_after = after.iter().map(|p| counter_of(p)).min().unwrap();
    assert!(
        lowest_after > highest_before,
        "{lowest_after} after {highest_before}"
    );
    assert_eq!(lowest_after, TELEMETRY_COUNTER_WINDOW + 16 + 1);
    for p in &after {
        ground.verify_telemetry(p).unwrap();
    }
    // Every packet recorded before the reset is refused now: too old, or a replay.
    for p in &recorded {
        let refused = ground.verify_telemetry(p).unwrap_err();
        assert!(
            matches!(
                refused,
                Error::OldCounter { .. } | Error::ReplayedCounter { .. }
            ),
            "{refused:?}"
        );
    }
}
