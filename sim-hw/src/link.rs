//! The link emulator (issue 3, item 6): a lander side and a ground side joined by two one-way
//! channels in simulated time, with the faults of smoltcp's `FaultInjector` and a radio's
//! physics: bandwidth (a packet occupies the channel for 8·len/bps seconds, in order), one-way
//! latency, packet loss, bit errors, duplication, reordering and outages, all seeded.
//!
//! The emulator moves opaque packets. On the byte interface (what `hal::Link` offers) the stream
//! is cut into packets at each 0x00 byte (the COBS frame delimiter of DESIGN section 4), or every
//! `max_packet_bytes`, and the bytes of delivered packets are concatenated on the other side.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::scene::LinkConfig;
use crate::{RngStream, rng_for};

/// Counters of one channel, for tests and housekeeping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Packets handed to the channel.
    pub sent: u64,
    /// Bytes handed to the channel.
    pub sent_bytes: u64,
    /// Packets lost (random loss or an outage).
    pub lost: u64,
    /// Packets lost because they were sent during an outage.
    pub lost_in_outage: u64,
    /// Packets delivered with at least one flipped bit (each copy counted).
    pub corrupted: u64,
    /// Extra copies delivered.
    pub duplicated: u64,
    /// Packets held back (reordered).
    pub reordered: u64,
    /// Packets delivered (copies included).
    pub delivered: u64,
    /// Bytes delivered.
    pub delivered_bytes: u64,
}

/// A packet in flight.
#[derive(Debug, Clone, PartialEq, Eq)]
struct InFlight {
    arrival_ns: u64,
    order: u64,
    bytes: Vec<u8>,
}

impl Ord for InFlight {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.arrival_ns, self.order).cmp(&(other.arrival_ns, other.order))
    }
}

impl PartialOrd for InFlight {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// One direction of the link.
#[derive(Debug, Clone)]
pub struct LinkChannel {
    config: LinkConfig,
    bps: f64,
    rng: ChaCha8Rng,
    /// When the transmitter finishes what it has accepted so far, seconds.
    busy_until_s: f64,
    /// (transmission end, bytes) of accepted packets, for the queue credit.
    queued: VecDeque<(f64, usize)>,
    /// Bytes written but not yet cut into a packet (no delimiter seen yet).
    partial: Vec<u8>,
    in_flight: BinaryHeap<Reverse<InFlight>>,
    received: VecDeque<u8>,
    order: u64,
    stats: LinkStats,
}

impl LinkChannel {
    /// A channel of `bps` bits per second with the faults of `config`, seeded by `rng`.
    pub fn new(config: &LinkConfig, bps: f64, rng: ChaCha8Rng) -> LinkChannel {
        LinkChannel {
            config: config.clone(),
            bps,
            rng,
            busy_until_s: 0.0,
            queued: VecDeque::new(),
            partial: Vec::new(),
            in_flight: BinaryHeap::new(),
            received: VecDeque::new(),
            order: 0,
            stats: LinkStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Mutable configuration (to change loss or add an outage during a test).
    pub fn config_mut(&mut self) -> &mut LinkConfig {
        &mut self.config
    }

    fn in_outage(&self, t_s: f64) -> bool {
        self.config
            .outages_s
            .iter()
            .any(|o| t_s >= o[0] && t_s < o[1])
    }

    /// Bytes the transmit queue can accept at `now_s`.
    pub fn writable(&mut self, now_s: f64) -> usize {
        while self.queued.front().is_some_and(|(end, _)| *end <= now_s) {
            self.queued.pop_front();
        }
        let used: usize = self.queued.iter().map(|(_, n)| n).sum::<usize>() + self.partial.len();
        self.config.queue_bytes.saturating_sub(used)
    }

    /// Hands one packet to the channel at `now_s`; false (and nothing sent) when the queue has no
    /// room for it.
    pub fn send_packet(&mut self, packet: &[u8], now_s: f64) -> bool {
        if packet.is_empty() || packet.len() > self.writable(now_s) {
            return false;
        }
        self.transmit(packet.to_vec(), now_s);
        true
    }

    fn transmit(&mut self, mut bytes: Vec<u8>, now_s: f64) {
        let start = self.busy_until_s.max(now_s);
        let duration = 8.0 * bytes.len() as f64 / self.bps;
        let end = start + duration;
        self.busy_until_s = end;
        self.queued.push_back((end, bytes.len()));
        self.stats.sent += 1;
        self.stats.sent_bytes += bytes.len() as u64;
        // Draw every fault for every packet, so one fault's probability does not shift the
        // random sequence of another.
        let lost = self.rng.r#gen::<f64>() < self.config.loss;
        let duplicate = self.rng.r#gen::<f64>() < self.config.duplication;
        let reorder = self.rng.r#gen::<f64>() < self.config.reorder;
        let outage = self.in_outage(start) || self.in_outage(end);
        if outage {
            self.stats.lost += 1;
            self.stats.lost_in_outage += 1;
            return;
        }
        if lost {
            self.stats.lost += 1;
            return;
        }
        let mut arrival = end + self.config.latency_s;
        if reorder {
            arrival += self.config.reorder_delay_s;
            self.stats.reordered += 1;
        }
        if duplicate {
            let mut copy = bytes.clone();
            self.flip_bits(&mut copy);
            self.stats.duplicated += 1;
            self.deliver_at(copy, arrival + duration);
        }
        self.flip_bits(&mut bytes);
        self.deliver_at(bytes, arrival);
    }

    fn deliver_at(&mut self, bytes: Vec<u8>, arrival_s: f64) {
        self.order += 1;
        self.in_flight.push(Reverse(InFlight {
            arrival_ns: (arrival_s * 1e9).round() as u64,
            order: self.order,
            bytes,
        }));
    }

    /// Flips each bit with the bit-error rate (geometric gaps between errors).
    fn flip_bits(&mut self, bytes: &mut [u8]) {
        let ber = self.config.bit_error_rate;
        if ber <= 0.0 {
            return;
        }
        let bits = bytes.len() as u64 * 8;
        let log_keep = (1.0 - ber).ln();
        let mut pos = 0u64;
        let mut flipped = false;
        loop {
            let u: f64 = self.rng.r#gen::<f64>().max(1e-300);
            let gap = (u.ln() / log_keep).floor();
            if !gap.is_finite() || gap >= (bits - pos) as f64 {
                break;
            }
            pos += gap as u64;
            bytes[(pos / 8) as usize] ^= 1 << (pos % 8);
            flipped = true;
            pos += 1;
            if pos >= bits {
                break;
            }
        }
        if flipped {
            self.stats.corrupted += 1;
        }
    }

    /// Writes bytes of a stream at `now_s`: cut into packets at each 0x00 (kept at the end of its
    /// packet) or every `max_packet_bytes`. Returns how many bytes were taken (limited by the
    /// queue credit).
    pub fn write(&mut self, bytes: &[u8], now_s: f64) -> usize {
        let take = bytes.len().min(self.writable(now_s));
        for &b in &bytes[..take] {
            self.partial.push(b);
            if b == 0 || self.partial.len() >= self.config.max_packet_bytes {
                let packet = std::mem::take(&mut self.partial);
                self.transmit(packet, now_s);
            }
        }
        take
    }

    fn collect(&mut self, now_s: f64) -> Option<Vec<u8>> {
        let now_ns = (now_s * 1e9).round() as u64;
        if self
            .in_flight
            .peek()
            .is_some_and(|Reverse(p)| p.arrival_ns <= now_ns)
        {
            let Reverse(p) = self.in_flight.pop()?;
            self.stats.delivered += 1;
            self.stats.delivered_bytes += p.bytes.len() as u64;
            return Some(p.bytes);
        }
        None
    }

    /// The next packet that has arrived by `now_s`, if any.
    pub fn recv_packet(&mut self, now_s: f64) -> Option<Vec<u8>> {
        self.collect(now_s)
    }

    /// Moves bytes that have arrived by `now_s` into `buf`; returns how many.
    pub fn read(&mut self, buf: &mut [u8], now_s: f64) -> usize {
        while let Some(p) = self.collect(now_s) {
            self.received.extend(p);
        }
        let n = buf.len().min(self.received.len());
        for (dst, src) in buf.iter_mut().zip(self.received.drain(..n)) {
            *dst = src;
        }
        n
    }

    /// When the next packet arrives, seconds (for event-driven simulation loops).
    pub fn next_arrival_s(&self) -> Option<f64> {
        self.in_flight
            .peek()
            .map(|Reverse(p)| p.arrival_ns as f64 * 1e-9)
    }
}

/// Both directions between the lander and the ground.
#[derive(Debug, Clone)]
pub struct LinkEmulator {
    /// Lander to ground (telemetry).
    pub downlink: LinkChannel,
    /// Ground to lander (telecommands).
    pub uplink: LinkChannel,
}

impl LinkEmulator {
    /// The link of a scene's `[link]` section, seeded by the scene seed.
    pub fn new(config: &LinkConfig, seed: u64) -> LinkEmulator {
        LinkEmulator {
            downlink: LinkChannel::new(
                config,
                config.downlink_bps,
                rng_for(seed, RngStream::Downlink),
            ),
            uplink: LinkChannel::new(config, config.uplink_bps, rng_for(seed, RngStream::Uplink)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clean() -> LinkConfig {
        LinkConfig {
            loss: 0.0,
            bit_error_rate: 0.0,
            duplication: 0.0,
            reorder: 0.0,
            ..LinkConfig::default()
        }
    }

    #[test]
    fn byte_stream_is_cut_at_delimiters_and_arrives_after_latency_and_transmission() {
        let cfg = clean();
        let mut ch = LinkChannel::new(&cfg, 8000.0, rng_for(1, RngStream::Downlink));
        assert_eq!(ch.write(b"hello\0world\0", 0.0), 12);
        assert_eq!(ch.stats().sent, 2);
        let mut buf = [0u8; 32];
        // "hello\0" is 6 bytes = 6 ms at 8 kbit/s, then 1.3 s latency.
        assert_eq!(ch.read(&mut buf, 1.3 + 0.0059), 0);
        assert_eq!(ch.read(&mut buf, 1.3 + 0.0061), 6);
        assert_eq!(&buf[..6], b"hello\0");
        assert_eq!(ch.read(&mut buf, 1.3 + 0.0121), 6);
        assert_eq!(&buf[..6], b"world\0");
    }

    #[test]
    fn outage_drops_what_is_sent_during_it() {
        let mut cfg = clean();
        cfg.outages_s = vec![[10.0, 20.0]];
        let mut ch = LinkChannel::new(&cfg, 1e6, rng_for(1, RngStream::Downlink));
        assert!(ch.send_packet(b"a", 5.0));
        assert!(ch.send_packet(b"b", 15.0));
        assert!(ch.send_packet(b"c", 25.0));
        let got: Vec<_> = std::iter::from_fn(|| ch.recv_packet(100.0)).collect();
        assert_eq!(got, vec![b"a".to_vec(), b"c".to_vec()]);
        assert_eq!(ch.stats().lost_in_outage, 1);
    }

    #[test]
    fn queue_credit_limits_what_is_accepted() {
        let mut cfg = clean();
        cfg.queue_bytes = 100;
        let mut ch = LinkChannel::new(&cfg, 800.0, rng_for(1, RngStream::Downlink));
        assert!(ch.send_packet(&[1; 60], 0.0));
        assert!(!ch.send_packet(&[1; 60], 0.0));
        // 60 bytes take 0.6 s at 800 bit/s; then the credit is back.
        assert_eq!(ch.writable(0.61), 100);
    }
}
