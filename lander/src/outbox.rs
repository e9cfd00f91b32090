//! The downlink queue (DESIGN section 4, NASA F Prime's priority downlink): telemetry waits here
//! by priority (acknowledgements and events before housekeeping before image data), is encoded
//! into one CCSDS packet at a time, COBS-framed, and written to the link no faster than the link
//! takes it ([`hal::Link::writable`]). A frame may go out over several polls; the next one starts
//! only when it is through.
//!
//! Queued messages are stored compactly (no image chunk data: chunks are read from mass memory
//! only when the link has room for them), so the queue costs about a hundred bytes a slot.

use hal::Link;
use heapless::Vec;
use protocol::{
    AuthKey, CommandAck, Event, Housekeeping, ImageManifest, MAX_FRAME_LEN, MTU, MissionTime,
    PathProgress, PoseFix, Telemetry, TelemetryCreator, apid, frame_packet,
};

/// Messages waiting for the link.
pub const OUTBOX_CAPACITY: usize = 48;
/// Most packets started in one poll.
pub const MAX_PACKETS_PER_POLL: usize = 16;

/// A telemetry message waiting in the queue (everything but image chunks).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Queued {
    /// Answer to a ping.
    Pong(u32),
    /// Housekeeping sample.
    Housekeeping(Housekeeping),
    /// An event.
    Event(Event),
    /// A command acknowledgement.
    Ack(CommandAck),
    /// An image manifest.
    Manifest(ImageManifest),
    /// A rover pose fix.
    PoseFix(PoseFix),
    /// Path progress.
    Progress(PathProgress),
}

impl Queued {
    fn into_telemetry(self) -> Telemetry {
        match self {
            Self::Pong(token) => Telemetry::Pong { token },
            Self::Housekeeping(h) => Telemetry::Housekeeping(h),
            Self::Event(e) => Telemetry::Event(e),
            Self::Ack(a) => Telemetry::CommandAck(a),
            Self::Manifest(m) => Telemetry::ImageManifest(m),
            Self::PoseFix(p) => Telemetry::PoseFix(p),
            Self::Progress(p) => Telemetry::PathProgress(p),
        }
    }

    fn apid(&self) -> u16 {
        match self {
            Self::Pong(_) => apid::PONG,
            Self::Housekeeping(_) => apid::HOUSEKEEPING,
            Self::Event(_) => apid::EVENT,
            Self::Ack(_) => apid::COMMAND_ACK,
            Self::Manifest(_) => apid::IMAGE_MANIFEST,
            Self::PoseFix(_) => apid::POSE_FIX,
            Self::Progress(_) => apid::PATH_PROGRESS,
        }
    }

    fn priority(&self) -> u8 {
        apid::downlink_priority(self.apid()).unwrap_or(u8::MAX)
    }
}

/// The priority queue and the frame being written.
pub struct Outbox {
    queue: Vec<Queued, OUTBOX_CAPACITY>,
    creator: TelemetryCreator,
    frame: [u8; MAX_FRAME_LEN],
    frame_len: usize,
    frame_sent: usize,
    /// Messages dropped because the queue was full.
    pub overflowed: u32,
    /// Packets fully handed to the link.
    pub packets_sent: u32,
}

impl Outbox {
    /// An empty outbox authenticating under telemetry key `key`, its first packet carrying
    /// telemetry counter `first_counter`.
    pub fn new(key: AuthKey, first_counter: u32) -> Self {
        Self {
            queue: Vec::new(),
            creator: TelemetryCreator::new(key, first_counter),
            frame: [0; MAX_FRAME_LEN],
            frame_len: 0,
            frame_sent: 0,
            overflowed: 0,
            packets_sent: 0,
        }
    }

    /// Queues a message. When the queue is full the message of the lowest priority (this one or
    /// a queued one) is dropped and counted, so acknowledgements and events are never lost to
    /// housekeeping.
    pub fn push(&mut self, message: Queued) {
        if let Err(message) = self.queue.push(message) {
            self.overflowed = self.overflowed.saturating_add(1);
            // The newest lowest-priority entry goes.
            let worst = self
                .queue
                .iter()
                .enumerate()
                .max_by_key(|(i, q)| (q.priority(), *i))
                .map(|(i, q)| (i, q.priority()));
            if let Some((i, p)) = worst
                && p > message.priority()
            {
                self.queue.remove(i);
                let _ = self.queue.push(message);
            }
        }
    }

    /// Whether a housekeeping sample is already waiting (one is enough).
    pub fn has_housekeeping(&self) -> bool {
        self.queue
            .iter()
            .any(|q| matches!(q, Queued::Housekeeping(_)))
    }

    /// Number of messages waiting.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// Whether nothing is waiting and no frame is part-written.
    pub fn is_idle(&self) -> bool {
        self.queue.is_empty() && self.frame_sent >= self.frame_len
    }

    /// The telemetry counter the next packet will carry (`None`: all used).
    pub fn next_counter(&self) -> Option<u32> {
        self.creator.next_counter()
    }

    /// Authenticates from now on under telemetry key `key`, the next packet carrying
    /// `next_counter` (a counter restored at boot, or a confirmed re-keying).
    pub fn rekey(&mut self, key: AuthKey, next_counter: u32) {
        self.creator.rekey(key, next_counter);
    }

    /// Sends what the link takes: first the rest of a part-written frame, then queued messages
    /// by priority, then image chunks from `next_chunk` while the link has room. No packet is
    /// started whose telemetry counter is above `ceiling` (the persisted telemetry-counter
    /// ceiling: `None` while it is unknown, so nothing new goes out).
    ///
    /// Returns the link's error if a write fails.
    pub fn flush<N: Link>(
        &mut self,
        link: &mut N,
        time: MissionTime,
        ceiling: Option<u32>,
        mut next_chunk: impl FnMut() -> Option<Telemetry>,
    ) -> Result<(), N::Error> {
        for _ in 0..MAX_PACKETS_PER_POLL {
            if !self.write_pending(link)? {
                return Ok(());
            }
            let covered = match (self.creator.next_counter(), ceiling) {
                (Some(next), Some(ceiling)) => next <= ceiling,
                _ => false,
            };
            if !covered {
                return Ok(());
            }
            let telemetry = match self.pop() {
                Some(q) => q.into_telemetry(),
                None => match next_chunk() {
                    Some(t) => t,
                    None => return Ok(()),
                },
            };
            self.stage(&telemetry, time);
        }
        Ok(())
    }

    /// Writes as much of the current frame as the link takes; true when it is all through.
    fn write_pending<N: Link>(&mut self, link: &mut N) -> Result<bool, N::Error> {
        if self.frame_sent >= self.frame_len {
            return Ok(true);
        }
        let room = link.writable();
        if room == 0 {
            return Ok(false);
        }
        let end = self.frame_len.min(self.frame_sent.saturating_add(room));
        let Some(bytes) = self.frame.get(self.frame_sent..end) else {
            self.frame_sent = self.frame_len;
            return Ok(true);
        };
        let written = link.write(bytes)?;
        self.frame_sent = self.frame_sent.saturating_add(written.min(bytes.len()));
        let done = self.frame_sent >= self.frame_len;
        if done {
            self.packets_sent = self.packets_sent.saturating_add(1);
        }
        Ok(done)
    }

    /// Encodes and frames one message as the current frame.
    fn stage(&mut self, telemetry: &Telemetry, time: MissionTime) {
        let mut packet = [0u8; MTU];
        // A message that cannot be encoded is a bug in its sizing; it is dropped and counted
        // rather than stopping the downlink.
        let staged = self
            .creator
            .emit(time, telemetry, &mut packet)
            .and_then(|len| frame_packet(packet.get(..len).unwrap_or(&[]), &mut self.frame));
        match staged {
            Ok(len) => {
                self.frame_len = len;
                self.frame_sent = 0;
            }
            Err(_) => self.overflowed = self.overflowed.saturating_add(1),
        }
    }

    /// Removes the oldest message of the highest priority.
    fn pop(&mut self) -> Option<Queued> {
        let best = self
            .queue
            .iter()
            .enumerate()
            .min_by_key(|(i, q)| (q.priority(), *i))
            .map(|(i, _)| i)?;
        Some(self.queue.remove(best))
    }
}
