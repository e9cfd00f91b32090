//! Streaming COBS deframer with a fixed buffer: bytes in, whole packets out.
//!
//! It decodes in place as bytes arrive, so it needs one buffer of the largest decoded frame
//! (`N`, default [`MTU`]). After garbage, a malformed frame or an over-long frame it discards
//! up to the next 0x00 delimiter and starts afresh there: one bad frame never costs more than
//! itself. Every drop is counted by reason in [`DeframerStats`].
#![deny(clippy::indexing_slicing)]

use crate::MTU;
use crate::cobs::{CobsDecoder, DELIMITER, Decoded};

/// Why the deframer dropped a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FrameDrop {
    /// The decoded frame would exceed the buffer (an over-long frame, or garbage that ran on
    /// without a delimiter).
    Overlong,
    /// A COBS block ran past the delimiter: garbage, or a frame that lost bytes.
    Malformed,
}

/// What a byte completed.
#[derive(Debug, PartialEq, Eq)]
pub enum DeframeEvent<'a> {
    /// A whole decoded frame (a packet, still to be parsed).
    Frame(&'a [u8]),
    /// A frame was dropped.
    Dropped(FrameDrop),
}

/// Counters since the deframer was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeframerStats {
    /// Frames delivered.
    pub frames: u32,
    /// Frames dropped as over-long.
    pub overlong: u32,
    /// Frames dropped as malformed.
    pub malformed: u32,
    /// Empty frames (two delimiters in a row: idle fill), skipped without counting as drops.
    pub empty: u32,
}

impl DeframerStats {
    /// All frames dropped, whatever the reason.
    pub const fn dropped(&self) -> u32 {
        self.overlong.saturating_add(self.malformed)
    }
}

/// Streaming deframer holding at most `N` decoded bytes.
#[derive(Debug, Clone)]
pub struct Deframer<const N: usize = MTU> {
    buf: [u8; N],
    len: usize,
    decoder: CobsDecoder,
    started: bool,
    discarding: Option<FrameDrop>,
    stats: DeframerStats,
}

impl<const N: usize> Default for Deframer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Deframer<N> {
    /// An empty deframer, waiting for the start of a frame.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            decoder: CobsDecoder::new(),
            started: false,
            discarding: None,
            stats: DeframerStats {
                frames: 0,
                overlong: 0,
                malformed: 0,
                empty: 0,
            },
        }
    }

    /// Feeds one byte; returns a frame or a drop when this byte was a delimiter.
    ///
    /// The returned frame borrows the deframer's buffer until the next call.
    pub fn push(&mut self, byte: u8) -> Option<DeframeEvent<'_>> {
        if byte == DELIMITER {
            let discarded = self.discarding.take();
            let started = self.started;
            let complete = self.decoder.finish().is_ok();
            let len = self.len;
            self.reset();
            if let Some(reason) = discarded {
                return Some(self.drop_frame(reason));
            }
            if !started {
                self.stats.empty = self.stats.empty.saturating_add(1);
                return None;
            }
            if !complete {
                return Some(self.drop_frame(FrameDrop::Malformed));
            }
            self.stats.frames = self.stats.frames.saturating_add(1);
            return Some(DeframeEvent::Frame(self.buf.get(..len).unwrap_or_default()));
        }
        if self.discarding.is_some() {
            return None;
        }
        self.started = true;
        match self.decoder.feed(byte) {
            Ok(Decoded::Nothing) => {}
            Ok(Decoded::Byte(b)) => self.store(b),
            Ok(Decoded::Zero) => self.store(0),
            Err(_) => self.discarding = Some(FrameDrop::Malformed),
        }
        None
    }

    /// Feeds many bytes, handing every event to `sink` in order.
    pub fn feed(&mut self, bytes: &[u8], mut sink: impl FnMut(DeframeEvent<'_>)) {
        for &byte in bytes {
            if let Some(event) = self.push(byte) {
                sink(event);
            }
        }
    }

    /// Counters so far.
    pub const fn stats(&self) -> DeframerStats {
        self.stats
    }

    fn store(&mut self, byte: u8) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = byte;
                self.len += 1;
            }
            None => self.discarding = Some(FrameDrop::Overlong),
        }
    }

    fn reset(&mut self) {
        self.len = 0;
        self.decoder = CobsDecoder::new();
        self.started = false;
        self.discarding = None;
    }

    fn drop_frame(&mut self, reason: FrameDrop) -> DeframeEvent<'static> {
        match reason {
            FrameDrop::Overlong => self.stats.overlong = self.stats.overlong.saturating_add(1),
            FrameDrop::Malformed => self.stats.malformed = self.stats.malformed.saturating_add(1),
        }
        DeframeEvent::Dropped(reason)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::cobs::frame_packet;
    use std::vec;
    use std::vec::Vec;

    fn collect<const N: usize>(
        d: &mut Deframer<N>,
        bytes: &[u8],
    ) -> Vec<Result<Vec<u8>, FrameDrop>> {
        let mut events = Vec::new();
        d.feed(bytes, |e| {
            events.push(match e {
                DeframeEvent::Frame(f) => Ok(f.to_vec()),
                DeframeEvent::Dropped(r) => Err(r),
            })
        });
        events
    }

    fn framed(packet: &[u8]) -> Vec<u8> {
        let mut out = [0u8; 600];
        let n = frame_packet(packet, &mut out).unwrap();
        out[..n].to_vec()
    }

    #[test]
    fn delivers_back_to_back_frames() {
        let mut stream = framed(&[1, 0, 2]);
        stream.extend(framed(&[0, 0]));
        stream.push(0); // idle fill
        let mut d = Deframer::<16>::new();
        assert_eq!(
            collect(&mut d, &stream),
            [Ok(vec![1, 0, 2]), Ok(vec![0, 0])]
        );
        assert_eq!(d.stats().frames, 2);
        assert_eq!(d.stats().empty, 1);
    }

    #[test]
    fn resynchronises_after_garbage_and_overlong_frames() {
        let mut d = Deframer::<8>::new();
        // Garbage whose block runs past the delimiter, then a good frame.
        let mut stream = vec![0x09, 0x33, 0x44, 0x00];
        stream.extend(framed(&[7, 7, 7]));
        // A frame too long for 8 bytes, then a good one.
        stream.extend(framed(&[5; 20]));
        stream.extend(framed(&[1, 2]));
        assert_eq!(
            collect(&mut d, &stream),
            [
                Err(FrameDrop::Malformed),
                Ok(vec![7, 7, 7]),
                Err(FrameDrop::Overlong),
                Ok(vec![1, 2])
            ]
        );
        let s = d.stats();
        assert_eq!(
            (s.frames, s.malformed, s.overlong, s.dropped()),
            (2, 1, 1, 2)
        );
    }

    #[test]
    fn a_frame_exactly_filling_the_buffer_is_delivered() {
        let mut d = Deframer::<4>::new();
        assert_eq!(
            collect(&mut d, &framed(&[9, 0, 9, 9])),
            [Ok(vec![9, 0, 9, 9])]
        );
    }
}
