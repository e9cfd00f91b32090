//! The telecommand key across resets and re-keying (issue 16, item 9).
//!
//! The lander holds one copy of its key, inside the [`protocol::TelecommandVerifier`]: the
//! provisioned key (key id 0) is moved into [`Lander::boot`] and is not part of the
//! configuration. A [`Telecommand::Rekey`](protocol::Telecommand::Rekey) carries a new key
//! wrapped by the key in use ([`protocol::AuthKey::wrap_key`]); it is unwrapped, written to the
//! non-volatile [`PENDING_KEY_RECORD`] *before* it is accepted, and then telecommands under
//! either key are accepted. The first accepted telecommand under the new key confirms it: the
//! old key is dropped (and wiped) and the new one written to [`ACTIVE_KEY_RECORD`]. At boot a
//! stored active key replaces the provisioned one, and a stored pending key with a higher id is
//! accepted beside it again, so a reset at any point leaves a key the ground holds. The new key
//! is written as the one in use *before* the confirming telecommand is accepted (a failed write
//! refuses it and leaves the key pending), so a reset never brings a retired key back. Key
//! records that cannot be read at boot are read again before any telecommand is accepted; a
//! corrupt one is a lost record ([`crate::persistence`]). A `Rekey` sent again (same key id,
//! same key) is an accepted duplicate. Key bytes copied for a record are wiped after the write;
//! `Debug` never prints a key.

use hal::{Board, NonVolatileMemory, RecordError, RecordId, RecordStore};
use protocol::{
    AuthKey, EventCode, EventValue, KEY_LEN, RejectReason, Rekey, Severity, TelecommandVerifier,
};
use zeroize::Zeroize;

use crate::lander::Lander;
use crate::persistence::{ACTIVE_KEY_RECORD, PENDING_KEY_RECORD};

/// Bytes of a key record: the key id (little-endian) and the key.
const KEY_RECORD_LEN: usize = 2 + KEY_LEN;

impl Lander<'_> {
    /// Restores a re-keyed key from the non-volatile memory (before the counters: it replaces
    /// the verifier). A memory that fails to answer leaves `keys_restored` false: telecommands
    /// are refused until it answers ([`Self::retry_restore`]); a corrupt record is lost.
    pub(crate) fn restore_keys<N: NonVolatileMemory>(&mut self, nv: &mut N) {
        let active = match load_key(nv, ACTIVE_KEY_RECORD) {
            Ok(active) => active,
            Err(RecordError::Corrupt { .. }) => {
                self.record_lost(ACTIVE_KEY_RECORD);
                None
            }
            Err(_) => return,
        };
        let pending = match load_key(nv, PENDING_KEY_RECORD) {
            Ok(pending) => pending,
            Err(RecordError::Corrupt { .. }) => {
                self.record_lost(PENDING_KEY_RECORD);
                None
            }
            Err(_) => return,
        };
        if let Some((id, key)) = active
            && id > self.verifier.key_id()
        {
            // The anti-replay floor goes over to the restored key's verifier: the counter record
            // may have been read before the key records (a read that failed once), and a fresh
            // verifier would accept the whole recorded session again.
            let floor = self.verifier.last_accepted();
            self.verifier = TelecommandVerifier::with_key_id(key, id);
            if let Some(floor) = floor {
                self.verifier.skip_to(floor);
            }
            let next = self.outbox.next_counter().unwrap_or(0);
            self.outbox
                .rekey(self.verifier.active_key().telemetry_key(), next);
        }
        // The pending record is written before any active one: never written, no re-keying
        // ever began and the provisioned key is the genuine one.
        self.never_rekeyed =
            pending.is_none() && self.lost_records & (1 << PENDING_KEY_RECORD.0) == 0;
        if let Some((id, key)) = pending {
            // Refused (and wiped) when it is not above the key in use: it was confirmed.
            let _ = self.verifier.set_pending(id, key);
        }
        self.keys_restored = true;
    }

    /// Executes a re-keying telecommand (authenticated by the key in use).
    pub(crate) fn rekey<B: Board>(
        &mut self,
        hw: &mut B,
        rekey: &Rekey,
    ) -> Result<(), RejectReason> {
        let floor = self
            .verifier
            .pending_key_id()
            .unwrap_or(0)
            .max(self.verifier.key_id());
        let key = self
            .verifier
            .active_key()
            .unwrap_key(rekey.key_id, &rekey.wrapped_key)
            .map_err(|_| RejectReason::InvalidParameter)?;
        if let Some((id, pending)) = self.verifier.pending_key()
            && id == rekey.key_id
        {
            // Sent again because its acknowledgement was lost: the same key is a duplicate,
            // accepted; another key under the same id is a conflict.
            return if *pending == key {
                Ok(())
            } else {
                Err(RejectReason::InvalidParameter)
            };
        }
        if rekey.key_id <= floor {
            return Err(RejectReason::InvalidParameter);
        }
        store_key(hw.nv(), PENDING_KEY_RECORD, rekey.key_id, &key)
            .map_err(|_| RejectReason::HardwareFault)?;
        self.verifier
            .set_pending(rekey.key_id, key)
            .map_err(|_| RejectReason::InvalidParameter)?;
        self.event(
            Severity::Info,
            EventCode::KeyChanged,
            &[EventValue::U32(u32::from(rekey.key_id)), EventValue::U32(0)],
        );
        Ok(())
    }

    /// Before a telecommand authenticated by the pending key takes effect: stores that key as
    /// the one in use, then confirms it (the old key is dropped and wiped), switches telemetry
    /// to its telemetry key and re-establishes lost records. A failed write refuses the
    /// telecommand and leaves the key pending.
    pub(crate) fn confirm_pending_key<B: Board>(&mut self, hw: &mut B) -> Result<(), RejectReason> {
        let Some((id, key)) = self.verifier.pending_key() else {
            return Ok(());
        };
        store_key(hw.nv(), ACTIVE_KEY_RECORD, id, key).map_err(|_| RejectReason::HardwareFault)?;
        self.verifier.confirm_pending();
        let next = self.outbox.next_counter().unwrap_or(0);
        self.outbox
            .rekey(self.verifier.active_key().telemetry_key(), next);
        self.event(
            Severity::Info,
            EventCode::KeyChanged,
            &[EventValue::U32(u32::from(id)), EventValue::U32(1)],
        );
        self.reestablish_records();
        Ok(())
    }
}

/// Writes key `id` to `record`; the copy made for the write is wiped.
fn store_key<N: NonVolatileMemory>(
    nv: &mut N,
    record: RecordId,
    id: u16,
    key: &AuthKey,
) -> Result<(), RecordError> {
    let mut payload = [0u8; KEY_RECORD_LEN];
    let [a, b] = id.to_le_bytes();
    for (dst, src) in payload
        .iter_mut()
        .zip([a, b].iter().chain(key.expose_secret().iter()))
    {
        *dst = *src;
    }
    let result = RecordStore::new(nv).store(record, &payload);
    payload.zeroize();
    result
}

/// The key in `record` (`None`: never written); a record of the wrong length is corrupt.
fn load_key<N: NonVolatileMemory>(
    nv: &mut N,
    record: RecordId,
) -> Result<Option<(u16, AuthKey)>, RecordError> {
    let mut payload = [0u8; KEY_RECORD_LEN];
    let loaded = RecordStore::new(nv).load(record, &mut payload);
    let result = match loaded {
        Ok(Some(KEY_RECORD_LEN)) => {
            let [a, b, rest @ ..] = payload;
            Ok(Some((u16::from_le_bytes([a, b]), AuthKey::new(rest))))
        }
        Ok(None) => Ok(None),
        Ok(Some(_)) | Err(RecordError::BufferTooSmall { .. }) => {
            Err(RecordError::Corrupt { record })
        }
        Err(e) => Err(e),
    };
    payload.zeroize();
    result
}
