//! A monotone priority queue for the planner's searches: a radix heap over 64-bit keys (Ahuja,
//! Mehlhorn, Orlin and Tarjan 1990). A* with a consistent heuristic and Dijkstra pop keys that
//! never decrease, so every key pushed is at least the last one popped; the heap then keeps its
//! entries in 65 buckets by the highest bit in which a key differs from the last key popped, and
//! a pop only redistributes the smallest non-empty bucket. Each entry moves to a lower bucket at
//! most 64 times, and in practice once or twice, so a pop costs a few memory moves instead of the
//! binary heap's log₂ n comparisons and cache misses.
//!
//! The search's keys are non-negative `f32` costs in their bit pattern (which orders like the
//! values), so the queue pops keys in the same order as a binary heap on the same keys; only ties
//! may come out in another order. A key below the last one popped (float rounding of f = g + h, a
//! weighted heuristic, or a deeper state of equal f under the search's tie-break) is raised to
//! it and popped among the keys equal to the last popped, not in its own order. Among equal keys
//! the last pushed comes first (a binary heap of `(key, state)` pops the lowest state). Neither
//! difference changes the cost an optimal search returns; it may change which of several
//! equal-cost paths it returns and how many states it expands.

/// Buckets: one for keys equal to the last popped key, one per bit of difference.
const BUCKETS: usize = 65;

/// The radix heap: `(key, item)` entries, smallest key first.
pub(crate) struct RadixQueue {
    buckets: [Vec<(u64, u32)>; BUCKETS],
    /// The last key popped (every queued key is at least this).
    last: u64,
}

impl RadixQueue {
    /// An empty queue.
    pub fn new() -> Self {
        Self {
            buckets: std::array::from_fn(|_| Vec::new()),
            last: 0,
        }
    }

    #[inline]
    fn bucket(&self, key: u64) -> usize {
        (u64::BITS - (key ^ self.last).leading_zeros()) as usize
    }

    /// Queues `item` at `key` (raised to the last key popped if below it).
    #[inline]
    pub fn push(&mut self, key: u64, item: u32) {
        let key = key.max(self.last);
        let b = self.bucket(key);
        self.buckets[b].push((key, item));
    }

    /// The entry with the smallest key (the last pushed among equal keys), or `None` when empty.
    #[inline]
    pub fn pop(&mut self) -> Option<(u64, u32)> {
        if self.buckets[0].is_empty() {
            let b = self.buckets.iter().position(|v| !v.is_empty())?;
            let moved = std::mem::take(&mut self.buckets[b]);
            self.last = moved.iter().map(|e| e.0).min().unwrap_or(self.last);
            for &(key, item) in &moved {
                let to = self.bucket(key);
                self.buckets[to].push((key, item));
            }
            // Hand the emptied vector's allocation back to its bucket for reuse.
            let mut moved = moved;
            moved.clear();
            if self.buckets[b].is_empty() {
                self.buckets[b] = moved;
            }
        }
        self.buckets[0].pop()
    }

    /// Number of queued entries.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.buckets.iter().map(Vec::len).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;

    #[test]
    fn pops_monotone_keys_in_the_order_of_a_binary_heap() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut radix = RadixQueue::new();
        let mut heap = BinaryHeap::new();
        let mut last = 0f32;
        let mut popped = 0;
        for step in 0..20_000u32 {
            // A Dijkstra-like stream: pushes at or above the last popped key, pops in between.
            for _ in 0..rng.gen_range(0..4) {
                let key = u64::from((last + rng.gen_range(0.0f32..5.0)).to_bits());
                radix.push(key, step);
                heap.push(Reverse(key));
            }
            if rng.gen_bool(0.6) {
                match (radix.pop(), heap.pop()) {
                    (Some((k, _)), Some(Reverse(h))) => {
                        assert_eq!(k, h);
                        last = f32::from_bits(k as u32);
                        popped += 1;
                    }
                    (None, None) => {}
                    (r, h) => panic!("radix {r:?} vs heap {h:?}"),
                }
            }
            assert_eq!(radix.len(), heap.len());
        }
        assert!(popped > 5000, "{popped}");
    }

    #[test]
    fn a_key_below_the_last_popped_comes_out_next() {
        let mut q = RadixQueue::new();
        q.push(10, 1);
        q.push(50, 2);
        assert_eq!(q.pop(), Some((10, 1)));
        q.push(3, 3);
        assert_eq!(q.pop(), Some((10, 3)));
        assert_eq!(q.pop(), Some((50, 2)));
        assert_eq!(q.pop(), None);
    }
}
