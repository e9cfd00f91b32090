//! The packet factories (DESIGN section 4): the lander's [`TelemetryCreator`] (telemetry key,
//! telemetry counter, per-APID sequence counts) and the ground's [`TelecommandCreator`] (key,
//! anti-replay counter, sequence count), over [`crate::packet`]'s encoders.
#![deny(clippy::indexing_slicing)]

use crate::auth::AuthKey;
use crate::packet::{encode_telecommand, encode_telemetry};
use crate::sequence::SequenceCounters;
use crate::{Error, MissionTime, Telecommand, Telemetry, apid};

/// The lander's telemetry packet factory: the telemetry key, the next telemetry counter (one
/// per packet) and one sequence count per APID.
#[derive(Debug)]
pub struct TelemetryCreator {
    key: AuthKey,
    next_counter: Option<u32>,
    counters: SequenceCounters,
}

impl TelemetryCreator {
    /// Sequence counts at 0; the first packet carries telemetry counter `first_counter`
    /// (above every counter used before a reset) and is authenticated under `key` (the
    /// telemetry key).
    pub const fn new(key: AuthKey, first_counter: u32) -> Self {
        Self {
            key,
            next_counter: Some(first_counter),
            counters: SequenceCounters::new(),
        }
    }

    /// Writes the next packet for `telemetry` into `out`; returns its length. The counter and
    /// the APID's sequence count advance only when the packet was written.
    pub fn emit(
        &mut self,
        time: MissionTime,
        telemetry: &Telemetry,
        out: &mut [u8],
    ) -> Result<usize, Error> {
        let apid = telemetry.apid();
        let counter = self.next_counter.ok_or(Error::CounterExhausted)?;
        let len = encode_telemetry(
            self.counters.peek(apid),
            time,
            counter,
            telemetry,
            &self.key,
            out,
        )?;
        self.counters.next(apid);
        self.next_counter = counter.checked_add(1);
        Ok(len)
    }

    /// The sequence count the next packet on `apid` will carry.
    pub fn next_sequence_count(&self, apid: u16) -> u16 {
        self.counters.peek(apid)
    }

    /// The telemetry counter the next packet will carry (`None`: exhausted).
    pub const fn next_counter(&self) -> Option<u32> {
        self.next_counter
    }

    /// Authenticates from now on under `key`, counting on from `next_counter` (after a
    /// re-keying is confirmed).
    pub fn rekey(&mut self, key: AuthKey, next_counter: u32) {
        self.key = key;
        self.next_counter = Some(next_counter);
    }
}

/// The ground's telecommand packet factory: holds the key, the next anti-replay counter and
/// the telecommand APID's sequence count.
#[derive(Debug)]
pub struct TelecommandCreator {
    key: AuthKey,
    next_counter: Option<u32>,
    counters: SequenceCounters<1>,
}

impl TelecommandCreator {
    /// A creator whose first telecommand carries `first_counter`, which must be above the last
    /// counter the lander accepted (the ground keeps it in its archive).
    pub const fn new(key: AuthKey, first_counter: u32) -> Self {
        Self {
            key,
            next_counter: Some(first_counter),
            counters: SequenceCounters::new(),
        }
    }

    /// Writes the next telecommand packet into `out`; returns its length. Counter and
    /// sequence count advance only when the packet was written.
    pub fn emit(
        &mut self,
        time: MissionTime,
        telecommand: &Telecommand,
        out: &mut [u8],
    ) -> Result<usize, Error> {
        let counter = self.next_counter.ok_or(Error::CounterExhausted)?;
        let sequence_count = self.counters.peek(apid::TELECOMMAND);
        let len = encode_telecommand(sequence_count, time, counter, telecommand, &self.key, out)?;
        self.next_counter = counter.checked_add(1);
        self.counters.next(apid::TELECOMMAND);
        Ok(len)
    }

    /// The anti-replay counter the next telecommand will carry (`None`: exhausted).
    pub const fn next_counter(&self) -> Option<u32> {
        self.next_counter
    }

    /// The sequence count the next telecommand will carry.
    pub fn next_sequence_count(&self) -> u16 {
        self.counters.peek(apid::TELECOMMAND)
    }
}
