//! The station's half of link security (issue 16, item 8 and the ground's re-keying): every
//! downlinked packet passes the [`TelemetryVerifier`] (tag under the telemetry key, counter
//! fresh within its window) before anything acts on it, and the highest counter accepted is kept
//! in the archive, so a packet replayed after a restart of the ground is refused too. Forged
//! and replayed packets are counted ([`LinkStats`](super::LinkStats)`::telemetry_forged`,
//! `telemetry_replayed`). Since nothing unauthenticated is acted on, the anti-replay counter of
//! the telecommands moves only on the lander's own housekeeping.
//!
//! Re-keying ([`GroundStation::rekey`]): the new key goes up wrapped by the key in use; once the
//! lander accepts it, telecommands are signed with the new key (the first one confirms it on
//! the lander) and telemetry under the new key's telemetry key is accepted (the first such
//! packet retires the old one). The caller keeps the new key (its key file) once
//! [`GroundStation::key_id`] reports it.

use std::time::Duration;

use protocol::{AuthKey, Error, Rekey, Telecommand, Telemetry, TelemetryHeader};

use super::link_stats::StationError;
use super::station::GroundStation;
use super::uplink::CommandTicket;

impl GroundStation {
    /// Checks a downlinked packet's tag and counter, counts a refusal by its kind, and keeps
    /// the highest accepted counter in the archive.
    pub(super) fn verify_telemetry(
        &mut self,
        packet: &[u8],
    ) -> Result<(TelemetryHeader, Telemetry), Error> {
        match self.telemetry.verify(packet) {
            Ok(parsed) => {
                if let Err(e) = self.archive.set_telemetry_floor(self.telemetry.highest()) {
                    tracing::warn!(%e, "telemetry floor not archived");
                }
                Ok(parsed)
            }
            Err(e) => {
                match e {
                    Error::BadTag | Error::TruncatedTag { .. } => {
                        self.stats.telemetry_forged += 1;
                        tracing::warn!(%e, "forged telemetry dropped");
                    }
                    Error::ReplayedCounter { .. } | Error::OldCounter { .. } => {
                        self.stats.telemetry_replayed += 1;
                        tracing::warn!(%e, "replayed telemetry dropped");
                    }
                    _ => {}
                }
                Err(e)
            }
        }
    }

    /// Sends the lander key `key_id` (above every id used before), wrapped by the key in use.
    /// Once the lander accepts it, the station signs with it and accepts telemetry under it.
    pub fn rekey(
        &mut self,
        key_id: u16,
        key: AuthKey,
        now: Duration,
    ) -> Result<CommandTicket, StationError> {
        let wrapped_key =
            self.uplink
                .key()
                .wrap_key(key_id, &key)
                .map_err(|source| StationError::Encode {
                    kind: "Rekey",
                    source,
                })?;
        self.pending_rekey = Some((key_id, key));
        self.send(
            Telecommand::Rekey(Rekey {
                key_id,
                wrapped_key,
            }),
            now,
        )
    }

    /// The id of the key telecommands are signed with (0: the provisioned key).
    pub fn key_id(&self) -> u16 {
        self.key_id
    }

    /// The lander accepted re-keying `key_id`: sign with the new key from now on.
    pub(super) fn on_rekey_accepted(&mut self, key_id: u16) {
        let Some((id, key)) = self.pending_rekey.take() else {
            return;
        };
        if id != key_id {
            self.pending_rekey = Some((id, key));
            return;
        }
        self.telemetry.set_next_key(key.telemetry_key());
        self.uplink.set_key(key);
        self.key_id = key_id;
        tracing::info!(
            key_id,
            "lander accepted the new key: telecommands signed with it"
        );
    }
}
