//! Per-APID 14-bit sequence counts (CCSDS 133.0-B, 4.1.3.4.3): the sender's counters and the
//! receiver's gap detector.
//!
//! A gap in the count of one APID means packets of that APID were lost on the link; the ground
//! uses it for link statistics (images have their own selective-repeat bookkeeping in
//! [`crate::image_transfer`]). Both tables are fixed arrays searched linearly: the protocol uses
//! a handful of APIDs.
#![deny(clippy::indexing_slicing)]

use crate::space_packet::{MAX_SEQUENCE_COUNT, SEQUENCE_COUNT_MODULUS};

/// Default number of APIDs a counter table tracks: every APID of [`crate::apid`] fits.
pub const DEFAULT_TRACKED_APIDS: usize = 16;

/// The sender's next sequence count for each APID.
#[derive(Debug, Clone)]
pub struct SequenceCounters<const N: usize = DEFAULT_TRACKED_APIDS> {
    slots: [Option<(u16, u16)>; N],
}

impl<const N: usize> Default for SequenceCounters<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> SequenceCounters<N> {
    /// Every APID starts at count 0.
    pub const fn new() -> Self {
        Self { slots: [None; N] }
    }

    /// Returns the count to put on the next packet of `apid` and advances it (mod 2^14).
    ///
    /// Returns `None` only if the table already tracks `N` other APIDs.
    pub fn next(&mut self, apid: u16) -> Option<u16> {
        let slot = find_or_insert(&mut self.slots, apid)?;
        let count = slot.1;
        slot.1 = (count + 1) & MAX_SEQUENCE_COUNT;
        Some(count)
    }

    /// The count the next packet of `apid` will carry, without advancing it.
    pub fn peek(&self, apid: u16) -> u16 {
        self.slots
            .iter()
            .flatten()
            .find(|(a, _)| *a == apid)
            .map_or(0, |(_, c)| *c)
    }
}

/// What one received packet's sequence count says about the packets before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceCheck {
    /// First packet seen on this APID.
    First,
    /// The expected next count.
    InOrder,
    /// `lost` packets of this APID are missing before this one.
    Gap {
        /// Number of packets skipped.
        lost: u16,
    },
    /// A count at or behind the last one seen (duplicate, reordering or a sender restart);
    /// the expected count is resynchronised to follow this packet.
    Behind {
        /// How many counts behind the expected one this packet is.
        by: u16,
    },
    /// The table already tracks `N` other APIDs; this packet was not checked.
    Untracked,
}

/// Statistics a [`SequenceGapDetector`] keeps over all APIDs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SequenceStats {
    /// Packets observed.
    pub packets: u32,
    /// Gaps seen.
    pub gaps: u32,
    /// Packets missing in those gaps.
    pub lost: u32,
    /// Packets that arrived behind the expected count.
    pub behind: u32,
}

/// The receiver's expected next count for each APID.
#[derive(Debug, Clone)]
pub struct SequenceGapDetector<const N: usize = DEFAULT_TRACKED_APIDS> {
    slots: [Option<(u16, u16)>; N],
    stats: SequenceStats,
}

impl<const N: usize> Default for SequenceGapDetector<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> SequenceGapDetector<N> {
    /// Nothing seen yet.
    pub const fn new() -> Self {
        Self {
            slots: [None; N],
            stats: SequenceStats {
                packets: 0,
                gaps: 0,
                lost: 0,
                behind: 0,
            },
        }
    }

    /// Records a packet of `apid` with sequence count `count` and says how it follows the last.
    ///
    /// A forward jump of less than half the count space is a gap; anything else is "behind".
    pub fn observe(&mut self, apid: u16, count: u16) -> SequenceCheck {
        let count = count & MAX_SEQUENCE_COUNT;
        let next = (count + 1) & MAX_SEQUENCE_COUNT;
        let existing = self.slots.iter_mut().flatten().find(|(a, _)| *a == apid);
        let check = match existing {
            Some(slot) => {
                let delta = (u32::from(count) + SEQUENCE_COUNT_MODULUS - u32::from(slot.1))
                    % SEQUENCE_COUNT_MODULUS;
                slot.1 = next;
                if delta == 0 {
                    SequenceCheck::InOrder
                } else if delta < SEQUENCE_COUNT_MODULUS / 2 {
                    SequenceCheck::Gap { lost: delta as u16 }
                } else {
                    SequenceCheck::Behind {
                        by: (SEQUENCE_COUNT_MODULUS - delta) as u16,
                    }
                }
            }
            None => match self.slots.iter_mut().find(|s| s.is_none()) {
                Some(free) => {
                    *free = Some((apid, next));
                    SequenceCheck::First
                }
                None => SequenceCheck::Untracked,
            },
        };
        self.stats.packets = self.stats.packets.saturating_add(1);
        match check {
            SequenceCheck::Gap { lost } => {
                self.stats.gaps = self.stats.gaps.saturating_add(1);
                self.stats.lost = self.stats.lost.saturating_add(u32::from(lost));
            }
            SequenceCheck::Behind { .. } => {
                self.stats.behind = self.stats.behind.saturating_add(1);
            }
            _ => {}
        }
        check
    }

    /// Counters over everything observed so far.
    pub const fn stats(&self) -> SequenceStats {
        self.stats
    }
}

fn find_or_insert(slots: &mut [Option<(u16, u16)>], apid: u16) -> Option<&mut (u16, u16)> {
    let index = slots
        .iter()
        .position(|s| matches!(s, Some((a, _)) if *a == apid))
        .or_else(|| slots.iter().position(Option::is_none))?;
    let slot = slots.get_mut(index)?;
    Some(slot.get_or_insert((apid, 0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_are_per_apid_and_wrap_at_14_bits() {
        let mut c = SequenceCounters::<2>::new();
        assert_eq!(c.next(5), Some(0));
        assert_eq!(c.next(5), Some(1));
        assert_eq!(c.next(6), Some(0));
        assert_eq!(c.next(7), None, "table of two is full");
        for _ in 2..=MAX_SEQUENCE_COUNT {
            c.next(5);
        }
        assert_eq!(c.next(5), Some(0), "wraps after 0x3FFF");
        assert_eq!(c.peek(6), 1);
    }

    #[test]
    fn detector_reports_gaps_and_reordering() {
        let mut d = SequenceGapDetector::<4>::new();
        assert_eq!(d.observe(1, 10), SequenceCheck::First);
        assert_eq!(d.observe(1, 11), SequenceCheck::InOrder);
        assert_eq!(d.observe(1, 14), SequenceCheck::Gap { lost: 2 });
        assert_eq!(
            d.observe(2, 0),
            SequenceCheck::First,
            "APIDs are independent"
        );
        assert_eq!(d.observe(1, 14), SequenceCheck::Behind { by: 1 });
        assert_eq!(d.observe(1, 15), SequenceCheck::InOrder);
        let s = d.stats();
        assert_eq!((s.packets, s.gaps, s.lost, s.behind), (6, 1, 2, 1));
    }

    #[test]
    fn detector_follows_the_wrap() {
        let mut d = SequenceGapDetector::<1>::new();
        d.observe(3, MAX_SEQUENCE_COUNT);
        assert_eq!(d.observe(3, 0), SequenceCheck::InOrder);
        assert_eq!(d.observe(3, 2), SequenceCheck::Gap { lost: 1 });
        assert_eq!(d.observe(4, 0), SequenceCheck::Untracked);
    }
}
