//! Image downlink on the ground side (DESIGN section 4): the selective-repeat policy.
//!
//! The archive holds what has arrived (its chunk rows); this module decides *when* to ask for
//! what is missing, and *which* of the missing chunks may be asked for. A chunk that is still on
//! its way must not be asked for: the lander would send it twice, and every duplicate is link
//! time lost (issue 8's useful-byte share). The link keeps order (the lander sends resends
//! before new chunks, both in index order; the emulator reorders about 1 % of frames by a
//! fraction of a second, which the grace below covers), so:
//!
//! * On the first pass only the gaps *below* the highest chunk that arrived are lost; the chunks
//!   above it are still coming. The whole image is fair game once the pass is over: its last
//!   chunk arrived, the lander announced it again (it has sent all of it and waits for the
//!   ground), or the transfer resumed after a restart.
//! * Chunks of a request not yet served are in flight and are not asked for again. A request is
//!   served when its closing chunk (its last) arrives: whatever it asked for that is still
//!   missing was lost again. A re-announcement made by the lander after it acknowledged the
//!   request (the packet times say so) also means the request went out: its chunks were sent
//!   ahead of the manifest.
//!
//! A request goes out, a short grace after its trigger so that a merely reordered chunk is not
//! asked for,
//!
//! * when the image's last chunk arrives on the first pass,
//! * when the closing chunk of the last request arrives,
//! * when the lander announces the image again and no request is in flight,
//! * when nothing arrived for the transfer for `nak_idle` after its first chunk: the request or
//!   its closing chunk was lost (its chunks may be asked for again), or the lander stopped
//!   sending the image (after two quiet spells the pass counts as over). Each quiet spell that
//!   was not ended by a chunk of the request doubles the wait, up to [`MAX_QUIET_BACKOFF`]
//!   doublings, so a stalled link is not flooded with requests. A transfer whose first chunk has
//!   not come yet is only waiting its turn in the lander's queue and is never quiet.
//!
//! Time is passed in (`now`, time since the station started) so tests drive it directly.

use std::collections::BTreeSet;
use std::time::Duration;

use protocol::{ChunkRange, MAX_NAK_RANGES, MissionTime};

/// Most doublings of the quiet wait after requests that brought nothing.
pub(crate) const MAX_QUIET_BACKOFF: u32 = 3;
/// Quiet spells without any chunk after which a first pass counts as over.
pub(crate) const QUIET_SPELLS_ENDING_PASS: u32 = 2;

/// Why a transfer wants attention now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Trigger {
    /// A scheduled request is due (after a pass end, a served request or a re-announcement).
    Due,
    /// Nothing arrived for the transfer for its quiet wait.
    Quiet,
}

/// The in-memory state of one image still arriving.
#[derive(Clone, Debug)]
pub(crate) struct Transfer {
    chunk_count: u16,
    /// When a chunk of it last arrived (or a request went out, or a quiet spell was handled).
    pub last_progress: Duration,
    /// The chunk whose arrival means the last request has been served.
    pub closing_index: Option<u16>,
    /// Requests sent for it.
    pub naks_sent: u32,
    /// A request is due at this time (a short grace after its trigger, so that a chunk the
    /// link merely delayed is not asked for again).
    pub nak_due: Option<Duration>,
    /// Whether a chunk of it arrived or a request went out (so quiet time means loss).
    pub started: bool,
    /// Highest chunk index that arrived.
    highest_seen: Option<u16>,
    /// The lander has sent every chunk at least once.
    pass_done: bool,
    /// Chunks asked for and not yet served.
    in_flight: BTreeSet<u16>,
    /// The last request, to match its acknowledgement.
    last_request: Vec<ChunkRange>,
    /// Lander time at which it acknowledged the last request.
    request_acked: Option<MissionTime>,
    /// Quiet spells in a row that no chunk of the transfer ended (the backoff exponent).
    quiet_spells: u32,
}

impl Transfer {
    /// A transfer that starts now; `closing_index` is the last chunk (the first pass).
    pub fn new(chunk_count: u16, now: Duration) -> Self {
        Self {
            chunk_count,
            last_progress: now,
            closing_index: chunk_count.checked_sub(1),
            naks_sent: 0,
            nak_due: None,
            started: false,
            highest_seen: None,
            pass_done: false,
            in_flight: BTreeSet::new(),
            last_request: Vec::new(),
            request_acked: None,
            quiet_spells: 0,
        }
    }

    /// A transfer taken up again from the archive after a restart: nothing is known to be in
    /// flight, so every missing chunk may be asked for as soon as the link is quiet.
    pub fn resumed(chunk_count: u16, now: Duration) -> Self {
        let mut t = Self::new(chunk_count, now);
        t.closing_index = None;
        t.started = true;
        t.pass_done = true;
        t
    }

    /// Notes the arrival of chunk `index`; returns whether a request should go out (after the
    /// grace): the first pass ended, or the last request was served.
    pub fn on_chunk(&mut self, index: u16, now: Duration) -> bool {
        self.last_progress = now;
        self.started = true;
        self.quiet_spells = 0;
        self.highest_seen = Some(self.highest_seen.map_or(index, |h| h.max(index)));
        self.in_flight.remove(&index);
        let ends_pass = !self.pass_done && index.checked_add(1) == Some(self.chunk_count);
        if ends_pass {
            self.pass_done = true;
        }
        let closes = self.closing_index == Some(index);
        if closes {
            // The lander sends a request's chunks in order: the rest of it went out before.
            self.served();
        }
        ends_pass || closes
    }

    /// The lander announced the image again at lander time `sent_at`: it has sent every chunk
    /// and waits. Schedules a request unless one is still being served.
    pub fn on_announce(&mut self, sent_at: MissionTime, now: Duration, grace: Duration) {
        self.pass_done = true;
        if self.request_acked.is_some_and(|acked| sent_at > acked) {
            // Announced after the lander took the request: its chunks went out ahead.
            self.served();
        }
        if self.in_flight.is_empty() {
            self.schedule_request(now, grace);
        }
    }

    /// The lander acknowledged (at lander time `at`) a request for `ranges` of this image.
    pub fn on_request_acknowledged(&mut self, ranges: &[ChunkRange], at: MissionTime) {
        if ranges == self.last_request.as_slice() {
            self.request_acked = Some(at);
        }
    }

    /// The lander refused the request: nothing of it is coming.
    pub fn on_request_refused(&mut self, ranges: &[ChunkRange]) {
        if ranges == self.last_request.as_slice() {
            self.served();
        }
    }

    /// All chunks are wanted again (the reassembled image failed its CRC and was dropped).
    pub fn restart(&mut self) {
        self.served();
        self.pass_done = true;
    }

    fn served(&mut self) {
        self.in_flight.clear();
        self.closing_index = None;
        self.request_acked = None;
    }

    /// Why the transfer wants attention now, if it does.
    pub fn trigger(&self, now: Duration, nak_idle: Duration) -> Option<Trigger> {
        if self.nak_due.is_some_and(|due| now >= due) {
            return Some(Trigger::Due);
        }
        let wait = nak_idle.saturating_mul(1 << self.quiet_spells.min(MAX_QUIET_BACKOFF));
        (self.started && now.saturating_sub(self.last_progress) >= wait).then_some(Trigger::Quiet)
    }

    /// Handles a quiet spell: what was in flight is taken as lost, and after enough spells the
    /// lander has stopped sending the first pass. Restarts the quiet clock.
    pub fn on_quiet(&mut self, now: Duration) {
        self.quiet_spells = self.quiet_spells.saturating_add(1);
        if self.quiet_spells >= QUIET_SPELLS_ENDING_PASS {
            self.pass_done = true;
        }
        self.served();
        self.last_progress = now;
    }

    /// Schedules a request `grace` from now (keeping an earlier one).
    pub fn schedule_request(&mut self, now: Duration, grace: Duration) {
        let due = now + grace;
        self.nak_due = Some(self.nak_due.map_or(due, |d| d.min(due)));
    }

    /// Of the `missing` chunk indices (ascending), those that may be asked for now: not in
    /// flight, and on the first pass only below the highest chunk that arrived.
    pub fn requestable(&self, missing: &[u32]) -> Vec<u32> {
        let below = if self.pass_done {
            u32::MAX
        } else {
            self.highest_seen.map_or(0, u32::from)
        };
        missing
            .iter()
            .copied()
            .filter(|&i| i < below)
            .filter(|&i| u16::try_from(i).is_ok_and(|i| !self.in_flight.contains(&i)))
            .collect()
    }

    /// Records that a request for `ranges` went out now (or that nothing was to be asked for,
    /// when `ranges` is empty: the trigger is spent).
    pub fn on_request(&mut self, ranges: &[ChunkRange], now: Duration) {
        self.nak_due = None;
        if ranges.is_empty() {
            return;
        }
        self.last_progress = now;
        self.naks_sent += 1;
        self.started = true;
        self.in_flight
            .extend(ranges.iter().flat_map(|r| r.indices()));
        self.last_request = ranges.to_vec();
        self.request_acked = None;
        self.closing_index = ranges
            .last()
            .map(|r| r.first.saturating_add(r.count.saturating_sub(1)));
    }
}

/// The missing chunk indices (ascending) as at most [`MAX_NAK_RANGES`] ranges, in order; the
/// rest go in a later request.
pub(crate) fn missing_ranges(missing: &[u32]) -> Vec<ChunkRange> {
    let mut ranges: Vec<ChunkRange> = Vec::new();
    for &index in missing {
        let Ok(index) = u16::try_from(index) else {
            break;
        };
        match ranges.last_mut() {
            Some(r) if u32::from(r.first) + u32::from(r.count) == u32::from(index) => {
                r.count += 1;
            }
            _ => {
                if ranges.len() == MAX_NAK_RANGES {
                    break;
                }
                ranges.push(ChunkRange {
                    first: index,
                    count: 1,
                });
            }
        }
    }
    ranges
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_chunks_become_ranges_capped_at_the_request_size() {
        let r = missing_ranges(&[0, 1, 2, 5, 7, 8]);
        assert_eq!(
            r,
            vec![
                ChunkRange { first: 0, count: 3 },
                ChunkRange { first: 5, count: 1 },
                ChunkRange { first: 7, count: 2 }
            ]
        );
        let every_other: Vec<u32> = (0..1000).step_by(2).collect();
        assert_eq!(missing_ranges(&every_other).len(), MAX_NAK_RANGES);
    }

    fn range(first: u16, count: u16) -> ChunkRange {
        ChunkRange { first, count }
    }

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    #[test]
    fn request_fires_on_last_chunk_then_on_closing_chunk_or_quiet() {
        let mut t = Transfer::new(10, ms(0));
        assert!(!t.on_chunk(3, ms(1)));
        assert!(t.on_chunk(9, ms(2)));
        t.on_request(&[range(4, 2)], ms(3));
        assert!(!t.on_chunk(4, ms(4)));
        assert!(t.on_chunk(5, ms(5)));
        let idle = ms(100);
        assert_eq!(t.trigger(ms(50), idle), None);
        assert_eq!(t.trigger(ms(105), idle), Some(Trigger::Quiet));
    }

    #[test]
    fn first_pass_asks_only_for_gaps_below_the_highest_chunk_that_arrived() {
        let mut t = Transfer::new(10, ms(0));
        for i in [0, 1, 3, 4] {
            t.on_chunk(i, ms(1));
        }
        let missing: Vec<u32> = vec![2, 5, 6, 7, 8, 9];
        // 5..9 are still coming: only 2 was lost.
        assert_eq!(t.requestable(&missing), vec![2]);
        // After the last chunk, everything missing was lost.
        assert!(t.on_chunk(9, ms(2)));
        assert_eq!(t.requestable(&[2, 5, 6, 7, 8]), vec![2, 5, 6, 7, 8]);
    }

    #[test]
    fn chunks_in_flight_are_not_asked_for_again_until_the_request_is_served() {
        let mut t = Transfer::new(10, ms(0));
        assert!(t.on_chunk(9, ms(1)));
        t.on_request(&[range(2, 3), range(6, 1)], ms(2));
        // A re-announcement made before the lander took the request changes nothing.
        t.on_announce(MissionTime::from_micros(5), ms(3), ms(10));
        assert_eq!(t.trigger(ms(50), ms(100)), None);
        assert!(t.requestable(&[2, 3, 4, 6]).is_empty());
        // 2 and 4 arrive, 3 was lost again; the closing chunk 6 serves the request.
        assert!(!t.on_chunk(2, ms(20)));
        assert!(!t.on_chunk(4, ms(21)));
        assert!(t.on_chunk(6, ms(22)));
        assert_eq!(t.requestable(&[3]), vec![3]);
    }

    #[test]
    fn re_announcement_after_the_lander_took_the_request_means_it_was_served() {
        let mut t = Transfer::new(10, ms(0));
        assert!(t.on_chunk(9, ms(1)));
        t.on_request(&[range(2, 1)], ms(2));
        t.on_request_acknowledged(&[range(2, 1)], MissionTime::from_micros(100));
        t.on_announce(MissionTime::from_micros(90), ms(3), ms(10));
        assert_eq!(
            t.trigger(ms(20), ms(1000)),
            None,
            "announced before the request"
        );
        t.on_announce(MissionTime::from_micros(200), ms(30), ms(10));
        assert_eq!(t.trigger(ms(40), ms(1000)), Some(Trigger::Due));
        assert_eq!(t.requestable(&[2]), vec![2]);
    }

    #[test]
    fn quiet_spells_back_off_and_end_a_stalled_first_pass() {
        let idle = ms(100);
        let mut t = Transfer::new(10, ms(0));
        t.on_chunk(4, ms(0));
        t.on_request(&[range(1, 1)], ms(0));
        assert_eq!(t.trigger(ms(100), idle), Some(Trigger::Quiet));
        t.on_quiet(ms(100));
        // The request is taken as lost; the chunks above 4 are still coming.
        assert_eq!(t.requestable(&[1, 5, 6]), vec![1]);
        t.on_request(&[range(1, 1)], ms(100));
        // Twice the wait now.
        assert_eq!(t.trigger(ms(250), idle), None);
        assert_eq!(t.trigger(ms(300), idle), Some(Trigger::Quiet));
        t.on_quiet(ms(300));
        // Two quiet spells: the lander is not sending this image any more.
        assert_eq!(t.requestable(&[1, 5, 6]), vec![1, 5, 6]);
        // A chunk ends the backoff.
        t.on_chunk(5, ms(310));
        assert_eq!(t.trigger(ms(410), idle), Some(Trigger::Quiet));
    }

    #[test]
    fn transfer_waiting_for_its_first_chunk_is_never_quiet() {
        let mut t = Transfer::new(10, ms(0));
        assert_eq!(t.trigger(Duration::from_secs(3600), ms(100)), None);
        t.schedule_request(Duration::from_secs(1), ms(10));
        assert_eq!(t.trigger(ms(1010), ms(100)), Some(Trigger::Due));
    }

    #[test]
    fn refused_request_and_crc_failure_make_every_missing_chunk_requestable() {
        let mut t = Transfer::new(4, ms(0));
        t.on_chunk(1, ms(0));
        t.on_request(&[range(0, 1)], ms(1));
        t.on_request_refused(&[range(0, 1)]);
        assert_eq!(t.requestable(&[0, 2, 3]), vec![0]);
        t.restart();
        assert_eq!(t.requestable(&[0, 1, 2, 3]), vec![0, 1, 2, 3]);
    }
}
