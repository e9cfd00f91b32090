//! What the station and its uplink share, below both: the link's byte and packet counts and the
//! error that stops the station.

use crate::archive::ArchiveError;

/// Why the station could not go on.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The archive failed; nothing more can be acknowledged safely.
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    /// A telecommand could not be encoded (a bug in the caller: too large for the MTU).
    #[error("telecommand {kind} cannot be encoded")]
    Encode {
        /// The message name.
        kind: &'static str,
        /// What the encoder said.
        source: protocol::Error,
    },
}

/// Byte and packet counts of the link, as the ground saw them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Bytes received from the link.
    pub bytes_down: u64,
    /// Bytes sent to the link.
    pub bytes_up: u64,
    /// Telemetry packets that parsed.
    pub packets_down: u64,
    /// Frames or packets that were dropped (deframing, CRC, header, payload).
    pub packets_rejected: u64,
    /// Telecommand packets sent (retries included).
    pub packets_up: u64,
    /// Image bytes carried by new chunks (each byte counted once).
    pub image_payload_bytes: u64,
    /// Payload bytes of telemetry other than image chunks (manifests, acks, housekeeping, ...).
    pub telemetry_payload_bytes: u64,
    /// Image chunks received again (duplicates, or retransmissions of chunks already held).
    pub duplicate_chunks: u64,
    /// Retransmission requests sent.
    pub retransmission_requests: u64,
    /// Chunks asked for again.
    pub chunks_requested: u64,
    /// Telecommand re-sends after a timeout.
    pub command_retries: u64,
    /// Images that failed their CRC-32 after reassembly.
    pub image_crc_failures: u64,
    /// Packets the per-APID sequence counts say were lost.
    pub sequence_gaps: u64,
    /// Telemetry packets dropped because their tag did not verify (forged, or damaged with a
    /// matching CRC); also counted in `packets_rejected`.
    pub telemetry_forged: u64,
    /// Authentic telemetry packets dropped because their counter was seen before or is older
    /// than the window (a replay); also counted in `packets_rejected`.
    pub telemetry_replayed: u64,
}

impl std::fmt::Display for LinkStats {
    /// One line for an operator: bytes and packets each way, then what went wrong.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "link: {} B down in {} packets ({} rejected, {} lost by sequence count), {} B up in \
             {} packets ({} re-sent); image payload {} B, other telemetry {} B; {} duplicate \
             chunks, {} retransmission requests for {} chunks, {} images failed their CRC",
            self.bytes_down,
            self.packets_down,
            self.packets_rejected,
            self.sequence_gaps,
            self.bytes_up,
            self.packets_up,
            self.command_retries,
            self.image_payload_bytes,
            self.telemetry_payload_bytes,
            self.duplicate_chunks,
            self.retransmission_requests,
            self.chunks_requested,
            self.image_crc_failures
        )
    }
}

/// An error and each of its causes, outermost first, joined by ": " — for a log line, where
/// `%error` alone would print only the outermost message.
pub fn error_chain(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}
