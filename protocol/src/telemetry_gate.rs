//! The ground's telemetry gate (issue 16, item 8): every telemetry packet carries a tag under
//! the telemetry key and a telemetry counter the lander persists across resets
//! ([`crate::packet`]); the [`TelemetryVerifier`] checks the tag and that the counter is fresh,
//! so forged telemetry and a replayed old packet are refused, and a packet the link reordered
//! within [`TELEMETRY_REPLAY_WINDOW`] is still accepted once.
#![deny(clippy::indexing_slicing)]

use crate::auth::AuthKey;
use crate::packet::{TELEMETRY_REPLAY_WINDOW, TelemetryHeader, open_telemetry};
use crate::{Error, Telemetry};

/// The ground's telemetry gate: the telemetry key (and, after a re-keying, the next one) and a
/// sliding window over the telemetry counters accepted (RFC 4303's anti-replay window): a
/// counter above the highest is accepted, one within [`TELEMETRY_REPLAY_WINDOW`] below it once
/// (a packet the link reordered), a repeated one is [`Error::ReplayedCounter`] and an older one
/// [`Error::OldCounter`]. A packet is recorded as accepted only when it parsed whole.
#[derive(Debug)]
pub struct TelemetryVerifier {
    key: AuthKey,
    next: Option<AuthKey>,
    highest: Option<u32>,
    /// Bit `i`: counter `highest - i` was accepted.
    seen: u64,
}

impl TelemetryVerifier {
    /// A verifier under telemetry key `key` that has accepted nothing yet.
    pub const fn new(key: AuthKey) -> Self {
        Self {
            key,
            next: None,
            highest: None,
            seen: 0,
        }
    }

    /// A verifier resuming after `highest` (what the ground persisted): every counter at or
    /// below it is refused.
    pub const fn resume(key: AuthKey, highest: u32) -> Self {
        Self {
            key,
            next: None,
            highest: Some(highest),
            seen: u64::MAX,
        }
    }

    /// Accepts telemetry under `key` too (the telemetry key of a re-keyed telecommand key): the
    /// first packet that verifies under it makes it the key, and starts a new counter window
    /// (no packet under a new key was ever recorded).
    pub fn set_next_key(&mut self, key: AuthKey) {
        self.next = Some(key);
    }

    /// The highest telemetry counter accepted under the key in use, if any.
    pub const fn highest(&self) -> Option<u32> {
        self.highest
    }

    /// Parses `bytes`, checks its tag and that its counter is fresh, and records it.
    pub fn verify(&mut self, bytes: &[u8]) -> Result<(TelemetryHeader, Telemetry), Error> {
        let tm = open_telemetry(bytes)?;
        let under_next = match self.key.verify(tm.signed, tm.tag) {
            Ok(()) => false,
            Err(Error::BadTag) => match &self.next {
                Some(next) => next.verify(tm.signed, tm.tag).map(|()| true)?,
                None => return Err(Error::BadTag),
            },
            Err(e) => return Err(e),
        };
        if !under_next {
            self.check_counter(tm.counter)?;
        }
        let parsed = tm.decode()?;
        if under_next && let Some(next) = self.next.take() {
            self.key = next;
            self.highest = None;
            self.seen = 0;
        }
        self.record(tm.counter);
        Ok(parsed)
    }

    /// Whether `counter` would be accepted now.
    pub fn check_counter(&self, counter: u32) -> Result<(), Error> {
        let Some(highest) = self.highest else {
            return Ok(());
        };
        if counter > highest {
            return Ok(());
        }
        let behind = highest - counter;
        if behind >= TELEMETRY_REPLAY_WINDOW {
            return Err(Error::OldCounter {
                counter,
                last_accepted: highest,
            });
        }
        if self.seen & (1u64 << behind) != 0 {
            return Err(Error::ReplayedCounter { counter });
        }
        Ok(())
    }

    fn record(&mut self, counter: u32) {
        match self.highest {
            Some(highest) if counter <= highest => {
                let behind = highest - counter;
                if behind < TELEMETRY_REPLAY_WINDOW {
                    self.seen |= 1u64 << behind;
                }
            }
            Some(highest) => {
                let ahead = counter - highest;
                self.seen = if ahead >= 64 { 0 } else { self.seen << ahead };
                self.seen |= 1;
                self.highest = Some(counter);
            }
            None => {
                self.seen = 1;
                self.highest = Some(counter);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MTU, MissionTime, TelemetryCreator};
    extern crate std;
    use std::vec::Vec;

    fn packets(key: &AuthKey, first: u32, n: u32) -> Vec<Vec<u8>> {
        let mut creator = TelemetryCreator::new(key.telemetry_key(), first);
        (0..n)
            .map(|i| {
                let mut buf = [0u8; MTU];
                let tm = Telemetry::Pong { token: i };
                let len = creator.emit(MissionTime::from_micros(u64::from(i)), &tm, &mut buf);
                buf[..len.unwrap()].to_vec()
            })
            .collect()
    }

    #[test]
    fn replayed_and_too_old_telemetry_is_refused_and_reordered_is_accepted_once() {
        let key = AuthKey::test_key();
        let p = packets(&key, 100, 80);
        let mut v = TelemetryVerifier::new(key.telemetry_key());
        // Counters 100..=179; 110 and 112 held back by the link.
        for (i, packet) in p.iter().enumerate() {
            if i != 10 && i != 12 {
                v.verify(packet).unwrap();
            }
        }
        assert_eq!(v.highest(), Some(179));
        // 110 is 69 behind: outside the window of 64.
        assert_eq!(
            v.verify(&p[10]).map(|_| ()),
            Err(Error::OldCounter {
                counter: 110,
                last_accepted: 179
            })
        );
        let mut w = TelemetryVerifier::new(key.telemetry_key());
        for (i, packet) in p.iter().enumerate().take(40) {
            if i != 12 {
                w.verify(packet).unwrap();
            }
        }
        // 112 arrives late (27 behind 139): accepted once, then a replay.
        let (header, _) = w.verify(&p[12]).unwrap();
        assert_eq!(header.counter, 112);
        assert_eq!(
            w.verify(&p[12]).map(|_| ()),
            Err(Error::ReplayedCounter { counter: 112 })
        );
        assert_eq!(
            w.verify(&p[39]).map(|_| ()),
            Err(Error::ReplayedCounter { counter: 139 })
        );
    }

    #[test]
    fn forged_telemetry_is_refused_and_a_next_key_takes_over() {
        let key = AuthKey::test_key();
        let other = AuthKey::new([0x5a; crate::KEY_LEN]);
        let mut v = TelemetryVerifier::new(key.telemetry_key());
        // Under the telecommand key itself, or another key: forged.
        let mut wrong = TelemetryCreator::new(AuthKey::test_key(), 1);
        let mut buf = [0u8; MTU];
        let len = wrong
            .emit(
                MissionTime::default(),
                &Telemetry::Pong { token: 1 },
                &mut buf,
            )
            .unwrap();
        assert_eq!(v.verify(&buf[..len]).map(|_| ()), Err(Error::BadTag));
        let under_other = packets(&other, 1, 2);
        assert_eq!(v.verify(&under_other[0]).map(|_| ()), Err(Error::BadTag));
        // A flipped payload bit with the CRC recomputed: the tag fails.
        let mut good = packets(&key, 1, 1).remove(0);
        let payload_at = crate::packet::TM_OVERHEAD - crate::TAG_LEN - crate::packet::CRC_LEN;
        good[payload_at + 1] ^= 1;
        let n = good.len();
        let crc = crate::packet::PACKET_CRC.checksum(&good[..n - 2]);
        good[n - 2..].copy_from_slice(&crc.to_be_bytes());
        assert_eq!(v.verify(&good).map(|_| ()), Err(Error::BadTag));
        // After a re-keying the next key is accepted and starts its own window.
        v.verify(&packets(&key, 500, 1)[0]).unwrap();
        v.set_next_key(other.telemetry_key());
        v.verify(&under_other[0]).unwrap();
        assert_eq!(v.highest(), Some(1));
        assert_eq!(
            v.verify(&packets(&key, 501, 1)[0]).map(|_| ()),
            Err(Error::BadTag)
        );
    }

    #[test]
    fn a_resumed_verifier_refuses_everything_up_to_its_floor() {
        let key = AuthKey::test_key();
        let p = packets(&key, 10, 3);
        let mut v = TelemetryVerifier::resume(key.telemetry_key(), 11);
        assert_eq!(
            v.verify(&p[0]).map(|_| ()),
            Err(Error::ReplayedCounter { counter: 10 })
        );
        assert_eq!(
            v.verify(&p[1]).map(|_| ()),
            Err(Error::ReplayedCounter { counter: 11 })
        );
        v.verify(&p[2]).unwrap();
    }
}
