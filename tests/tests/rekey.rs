//! Re-keying from the ground, end to end (issue 16, item 9 and the review's D): the daemon sends
//! `Rekey` to the simulated lander over the emulated link, both ends then work under the new
//! key (telecommands and authenticated telemetry), a daemon restarted with the new key goes on,
//! and one restarted with the old key is neither obeyed nor believed.

use std::time::Duration;

use protocol::{AuthKey, CommandStatus, KEY_LEN, Telecommand};
use tests::{Hil, scene};

/// This test's new key (its own bytes).
const NEW_KEY: [u8; KEY_LEN] = [0x6b; KEY_LEN];

fn ping(hil: &mut Hil, token: u32) -> Option<CommandStatus> {
    hil.daemon()
        .command(Telecommand::Ping { token })
        .expect("daemon")
}

fn write_key_file(hil: &Hil, key: &[u8; KEY_LEN]) {
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::write(hil.dir.path().join("tc.key"), hex).expect("key file");
}

#[test]
fn the_ground_rekeys_the_lander_and_both_ends_go_on_under_the_new_key() {
    let mut hil = Hil::start(&scene(64));
    let old_key = std::fs::read(hil.dir.path().join("tc.key")).expect("key file");
    assert_eq!(ping(&mut hil, 1), Some(CommandStatus::Accepted));
    let answer = hil
        .daemon()
        .rekey(1, AuthKey::new(NEW_KEY))
        .expect("daemon");
    assert_eq!(answer, Some(CommandStatus::Accepted));
    // The first telecommand under the new key confirms it on the lander; its telemetry then
    // comes under the new telemetry key, which the daemon accepts.
    assert_eq!(ping(&mut hil, 2), Some(CommandStatus::Accepted));
    let down = hil
        .daemon()
        .snapshot()
        .expect("snapshot")
        .stats
        .packets_down;
    assert!(
        hil.wait_until(Duration::from_secs(20), |s, _| s.stats.packets_down
            >= down + 3),
        "no telemetry after the re-keying"
    );
    let stats = hil.daemon().snapshot().expect("snapshot").stats;
    assert_eq!(
        (stats.telemetry_forged, stats.telemetry_replayed),
        (0, 0),
        "{stats:?}"
    );
    // A daemon restarted with the new key from its file goes on.
    write_key_file(&hil, &NEW_KEY);
    hil.kill_and_restart_daemon(Duration::from_millis(100));
    assert_eq!(ping(&mut hil, 3), Some(CommandStatus::Accepted));
    // One restarted with the old key: its telecommands are dropped unanswered, and the
    // lander's telemetry (under the new key) is refused as forged.
    std::fs::write(hil.dir.path().join("tc.key"), &old_key).expect("key file");
    hil.kill_and_restart_daemon(Duration::from_millis(100));
    assert_eq!(ping(&mut hil, 4), None);
    let stats = hil.daemon().snapshot().expect("snapshot").stats;
    assert!(stats.telemetry_forged > 0, "{stats:?}");
    assert_eq!(stats.packets_down, 0, "{stats:?}");
}
