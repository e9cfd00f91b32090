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
//! accepted beside it again, so a reset at any point leaves a key the ground holds. Key bytes
//! copied for a record are wiped after the write; `Debug` never prints a key.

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
    /// the verifier).
    pub(crate) fn restore_keys<N: NonVolatileMemory>(&mut self, nv: &mut N) {
        if let Some((id, key)) = load_key(nv, ACTIVE_KEY_RECORD)
            && id > self.verifier.key_id()
        {
            self.verifier = TelecommandVerifier::with_key_id(key, id);
        }
        if let Some((id, key)) = load_key(nv, PENDING_KEY_RECORD) {
            // Refused (and wiped) when it is not above the key in use: it was confirmed.
            let _ = self.verifier.set_pending(id, key);
        }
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
        if rekey.key_id <= floor {
            return Err(RejectReason::InvalidParameter);
        }
        let key = self
            .verifier
            .active_key()
            .unwrap_key(rekey.key_id, &rekey.wrapped_key)
            .map_err(|_| RejectReason::InvalidParameter)?;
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

    /// After an accepted telecommand: when it was the first under the pending key (the key id
    /// changed from `key_id_before`), stores that key as the one in use.
    pub(crate) fn persist_confirmed_key<B: Board>(&mut self, hw: &mut B, key_id_before: u16) {
        let id = self.verifier.key_id();
        if id == key_id_before {
            return;
        }
        // A failed write leaves the key pending in the store: after a reset both keys are
        // accepted again until the next telecommand under the new one.
        let _ = store_key(hw.nv(), ACTIVE_KEY_RECORD, id, self.verifier.active_key());
        self.event(
            Severity::Info,
            EventCode::KeyChanged,
            &[EventValue::U32(u32::from(id)), EventValue::U32(1)],
        );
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

/// The key in `record`, if one was stored whole.
fn load_key<N: NonVolatileMemory>(nv: &mut N, record: RecordId) -> Option<(u16, AuthKey)> {
    let mut payload = [0u8; KEY_RECORD_LEN];
    let loaded = RecordStore::new(nv).load(record, &mut payload);
    let result = match loaded {
        Ok(Some(KEY_RECORD_LEN)) => {
            let [a, b, rest @ ..] = payload;
            Some((u16::from_le_bytes([a, b]), AuthKey::new(rest)))
        }
        _ => None,
    };
    payload.zeroize();
    result
}
