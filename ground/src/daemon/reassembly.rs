//! Image downlink on the ground side (DESIGN section 4): the selective-repeat policy.
//!
//! The archive holds what has arrived (its chunk rows); this module decides *when* to ask for
//! what is missing. A transfer sends a retransmission request (NAK) for its missing chunks
//!
//! * when the image's last chunk arrives on the first pass (everything below it that is missing
//!   was lost, the link keeps order),
//! * when the chunk that closed the previous request arrives (its retransmissions are through),
//! * when the lander announces it again (it has sent everything and waits for the ground),
//! * when nothing arrived for it for `nak_idle` after its first chunk (the last chunk or a whole
//!   request was lost). A transfer whose first chunk has not come yet is only waiting its turn
//!   in the lander's queue: asking for it then would have it sent twice.
//!
//! Each trigger schedules the request a short grace later, so that a chunk the link merely
//! reordered is not asked for.
//!
//! Time is passed in (`now`, time since the station started) so tests drive it directly.

use std::time::Duration;

use protocol::{ChunkRange, MAX_NAK_RANGES};

/// The in-memory state of one image still arriving.
#[derive(Clone, Debug)]
pub(crate) struct Transfer {
    /// When a chunk of it last arrived (or a request went out).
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
}

impl Transfer {
    /// A transfer that starts now; `closing_index` is the last chunk (the first pass).
    pub fn new(chunk_count: u16, now: Duration) -> Self {
        Self {
            last_progress: now,
            closing_index: chunk_count.checked_sub(1),
            naks_sent: 0,
            nak_due: None,
            started: false,
        }
    }

    /// Notes the arrival of chunk `index`; returns whether a request should go out now.
    pub fn on_chunk(&mut self, index: u16, now: Duration) -> bool {
        self.last_progress = now;
        self.started = true;
        self.closing_index == Some(index)
    }

    /// Whether the transfer has gone quiet long enough to ask again, or a request is due.
    pub fn is_idle(&self, now: Duration, nak_idle: Duration) -> bool {
        (self.started && now.saturating_sub(self.last_progress) >= nak_idle)
            || self.nak_due.is_some_and(|due| now >= due)
    }

    /// Schedules a request `grace` from now (keeping an earlier one).
    pub fn schedule_request(&mut self, now: Duration, grace: Duration) {
        let due = now + grace;
        self.nak_due = Some(self.nak_due.map_or(due, |d| d.min(due)));
    }

    /// Records that a request for `ranges` went out now.
    pub fn on_request(&mut self, ranges: &[ChunkRange], now: Duration) {
        self.last_progress = now;
        self.naks_sent += 1;
        self.nak_due = None;
        self.started = true;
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

    #[test]
    fn request_fires_on_last_chunk_then_on_closing_chunk_or_idle() {
        let t0 = Duration::ZERO;
        let mut t = Transfer::new(10, t0);
        assert!(!t.on_chunk(3, Duration::from_millis(1)));
        assert!(t.on_chunk(9, Duration::from_millis(2)));
        t.on_request(
            &[ChunkRange { first: 4, count: 2 }],
            Duration::from_millis(3),
        );
        assert!(!t.on_chunk(4, Duration::from_millis(4)));
        assert!(t.on_chunk(5, Duration::from_millis(5)));
        let idle = Duration::from_millis(100);
        assert!(!t.is_idle(Duration::from_millis(50), idle));
        assert!(t.is_idle(Duration::from_millis(105), idle));
    }

    #[test]
    fn transfer_waiting_for_its_first_chunk_is_never_idle() {
        let t = Transfer::new(10, Duration::ZERO);
        assert!(!t.is_idle(Duration::from_secs(3600), Duration::from_millis(100)));
        let mut t = t;
        t.schedule_request(Duration::from_secs(1), Duration::from_millis(10));
        assert!(t.is_idle(Duration::from_millis(1010), Duration::from_millis(100)));
    }
}
