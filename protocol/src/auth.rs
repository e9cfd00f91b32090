//! Telecommand authentication: HMAC-SHA-256 (RFC 2104, FIPS 180-4) truncated to its first
//! 16 bytes (RFC 2104 section 5 allows truncation to half the output), over the primary header,
//! secondary header and payload, with a pre-shared 32-byte key; and a strictly increasing
//! 32-bit anti-replay counter in the secondary header.
//!
//! The counter is authenticated with the rest, so a [`TelecommandVerifier`] that remembers the
//! last accepted counter rejects every replayed ([`Error::ReplayedCounter`]) and every older
//! ([`Error::OldCounter`]) telecommand. The lander keeps a ceiling of the accepted counters in
//! non-volatile memory and resumes from it after a reset ([`TelecommandVerifier::skip_to`]); the
//! counter runs on across re-keying.
//!
//! Keys (issue 16, item 9): an [`AuthKey`] is wiped (`zeroize`) when dropped and never printed.
//! Re-keying uplinks a new key under a key id, wrapped by the key in use
//! ([`AuthKey::wrap_key`]); the verifier then accepts telecommands under either key until the
//! first one under the new key confirms it, and drops the old one
//! ([`TelecommandVerifier::set_pending`]). The test key exists only for tests (`cfg(test)` or
//! the `test-keys` feature).
#![deny(clippy::indexing_slicing)]

use hmac::digest::KeyInit;
use hmac::{Hmac, Mac};
use sha2::Sha256;
use zeroize::Zeroize;

use crate::Error;

/// Length of the truncated authentication tag in bytes.
pub const TAG_LEN: usize = 16;
/// Length of the pre-shared key in bytes (the SHA-256 block size would allow 64; 32 is the
/// hash length, the RFC 2104 minimum recommendation).
pub const KEY_LEN: usize = 32;

type HmacSha256 = Hmac<Sha256>;

/// Domain-separation label of the key-wrapping keystream.
const KEY_WRAP_LABEL: &[u8] = b"ROBUST key wrap v1";

/// Domain-separation label of the telemetry key derived from a telecommand key.
const TELEMETRY_KEY_LABEL: &[u8] = b"ROBUST telemetry key v1";

/// A pre-shared telecommand key. `Debug` does not print it; dropping it wipes it. It is not
/// `Clone` (one copy of a key, moved where it is used); equality is constant-time.
pub struct AuthKey([u8; KEY_LEN]);

impl PartialEq for AuthKey {
    /// Constant-time: every byte is compared whatever the first difference.
    fn eq(&self, other: &Self) -> bool {
        let mut diff = 0u8;
        for (a, b) in self.0.iter().zip(other.0.iter()) {
            diff |= a ^ b;
        }
        core::hint::black_box(diff) == 0
    }
}

impl Eq for AuthKey {}

impl Drop for AuthKey {
    fn drop(&mut self) {
        self.0.zeroize();
    }
}

impl core::fmt::Debug for AuthKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("AuthKey(<secret>)")
    }
}

impl AuthKey {
    /// A key from its 32 bytes.
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// TEST ONLY, NEVER FLY IT: the key whose bytes are 0, 1, 2, ..., 31, for the golden
    /// vectors and the tests. Compiled only for this crate's tests and with the `test-keys`
    /// feature, which only dev-dependencies enable.
    #[cfg(any(test, feature = "test-keys"))]
    pub const fn test_key() -> Self {
        Self([
            0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23,
            24, 25, 26, 27, 28, 29, 30, 31,
        ])
    }

    /// The key's bytes, for a key store only (the lander writing a re-keyed key to
    /// non-volatile memory, the ground writing its key file); wipe any copy made of them.
    /// Compiled only with the `key-store` feature (and for this crate's tests).
    #[cfg(any(test, feature = "key-store"))]
    pub fn expose_secret(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// The key that authenticates telemetry under this telecommand key: HMAC-SHA-256(this key,
    /// "ROBUST telemetry key v1"), so one pre-shared key serves both directions and a tag of
    /// one direction never verifies in the other.
    pub fn telemetry_key(&self) -> AuthKey {
        let mut mac = self.hmac();
        mac.update(TELEMETRY_KEY_LABEL);
        let mut full = mac.finalize().into_bytes();
        let mut key = [0u8; KEY_LEN];
        for (k, f) in key.iter_mut().zip(full.iter()) {
            *k = *f;
        }
        full.as_mut_slice().zeroize();
        AuthKey(key)
    }

    /// `new` wrapped for uplink as key `key_id` under this key: XOR with the keystream
    /// HMAC-SHA-256(this key, label ‖ key_id), HMAC as a PRF (the flight crates carry SHA-2 only,
    /// not AES key wrap). Key ids only increase, so no keystream is used twice; the re-keying
    /// telecommand's own tag protects the wrapped bytes.
    pub fn wrap_key(&self, key_id: u16, new: &AuthKey) -> Result<[u8; KEY_LEN], Error> {
        let mut wrapped = self.keystream(key_id)?;
        for (w, k) in wrapped.iter_mut().zip(new.0.iter()) {
            *w ^= *k;
        }
        Ok(wrapped)
    }

    /// The key `key_id` from its wrapped bytes (the inverse of [`wrap_key`](Self::wrap_key)).
    pub fn unwrap_key(&self, key_id: u16, wrapped: &[u8; KEY_LEN]) -> Result<AuthKey, Error> {
        let mut key = AuthKey(self.keystream(key_id)?);
        for (k, w) in key.0.iter_mut().zip(wrapped.iter()) {
            *k ^= *w;
        }
        Ok(key)
    }

    fn keystream(&self, key_id: u16) -> Result<[u8; KEY_LEN], Error> {
        let mut mac = self.mac()?;
        mac.update(KEY_WRAP_LABEL);
        mac.update(&key_id.to_be_bytes());
        let mut full = mac.finalize().into_bytes();
        let mut stream = [0u8; KEY_LEN];
        for (s, f) in stream.iter_mut().zip(full.iter()) {
            *s = *f;
        }
        full.as_mut_slice().zeroize();
        Ok(stream)
    }

    fn mac(&self) -> Result<HmacSha256, Error> {
        Ok(self.hmac())
    }

    /// HMAC-SHA-256 keyed by this key: the key zero-padded to the 64-byte block is exactly the
    /// key RFC 2104 uses for a shorter key, so no fallible key-length path is needed.
    fn hmac(&self) -> HmacSha256 {
        let mut block = [0u8; 64];
        for (b, k) in block.iter_mut().zip(self.0.iter()) {
            *b = *k;
        }
        let mac = <HmacSha256 as KeyInit>::new(&block.into());
        block.zeroize();
        mac
    }

    /// The 16-byte tag of `message`.
    pub fn tag(&self, message: &[u8]) -> Result<[u8; TAG_LEN], Error> {
        let mut mac = self.mac()?;
        mac.update(message);
        let full = mac.finalize().into_bytes();
        let mut tag = [0u8; TAG_LEN];
        for (t, f) in tag.iter_mut().zip(full.iter()) {
            *t = *f;
        }
        Ok(tag)
    }

    /// Checks `tag` against `message` in constant time.
    ///
    /// A tag shorter than [`TAG_LEN`] is [`Error::TruncatedTag`]; a wrong one [`Error::BadTag`].
    pub fn verify(&self, message: &[u8], tag: &[u8]) -> Result<(), Error> {
        if tag.len() != TAG_LEN {
            return Err(Error::TruncatedTag { len: tag.len() });
        }
        let mut mac = self.mac()?;
        mac.update(message);
        mac.verify_truncated_left(tag).map_err(|_| Error::BadTag)
    }
}

/// Which of the verifier's keys authenticated a telecommand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum KeyUsed {
    /// The key in use.
    Active,
    /// The uplinked key waiting for confirmation.
    Pending,
}

/// The lander's telecommand gate: the key in use (with its id), a re-keyed key waiting for
/// confirmation, and the last accepted anti-replay counter.
#[derive(Debug)]
pub struct TelecommandVerifier {
    key: AuthKey,
    key_id: u16,
    pending: Option<(u16, AuthKey)>,
    last_accepted: Option<u32>,
}

impl TelecommandVerifier {
    /// A verifier with the provisioned key (key id 0) that has accepted nothing yet.
    pub const fn new(key: AuthKey) -> Self {
        Self::with_key_id(key, 0)
    }

    /// A verifier with key `key_id` (restored after a re-keying) that has accepted nothing yet.
    pub const fn with_key_id(key: AuthKey, key_id: u16) -> Self {
        Self {
            key,
            key_id,
            pending: None,
            last_accepted: None,
        }
    }

    /// A verifier resuming after `last_accepted` (restored from non-volatile memory).
    pub const fn resume(key: AuthKey, last_accepted: u32) -> Self {
        Self {
            key,
            key_id: 0,
            pending: None,
            last_accepted: Some(last_accepted),
        }
    }

    /// The id of the key in use (0: the provisioned key).
    pub const fn key_id(&self) -> u16 {
        self.key_id
    }

    /// The key in use, for unwrapping a re-keyed key and for the key store.
    pub const fn active_key(&self) -> &AuthKey {
        &self.key
    }

    /// The id of the key waiting for confirmation, if any.
    pub fn pending_key_id(&self) -> Option<u16> {
        self.pending.as_ref().map(|(id, _)| *id)
    }

    /// The key waiting for confirmation and its id, for the key store and to recognise a
    /// re-keying sent again.
    pub fn pending_key(&self) -> Option<(u16, &AuthKey)> {
        self.pending.as_ref().map(|(id, key)| (*id, key))
    }

    /// Accepts `key` as key `key_id` beside the key in use, until a telecommand authenticated
    /// by it confirms it (then the old key is dropped and wiped). Key ids only increase: a
    /// `key_id` not above the key in use and any pending one is
    /// [`Error::StaleKeyId`](Error::StaleKeyId).
    pub fn set_pending(&mut self, key_id: u16, key: AuthKey) -> Result<(), Error> {
        let floor = self
            .pending_key_id()
            .unwrap_or(self.key_id)
            .max(self.key_id);
        if key_id <= floor {
            return Err(Error::StaleKeyId { key_id });
        }
        self.pending = Some((key_id, key));
        Ok(())
    }

    /// Checks `tag` over `signed` with the key in use, then the pending key.
    pub(crate) fn authenticate(&self, signed: &[u8], tag: &[u8]) -> Result<KeyUsed, Error> {
        match self.key.verify(signed, tag) {
            Ok(()) => Ok(KeyUsed::Active),
            Err(Error::BadTag) => match &self.pending {
                Some((_, pending)) => pending.verify(signed, tag).map(|()| KeyUsed::Pending),
                None => Err(Error::BadTag),
            },
            Err(e) => Err(e),
        }
    }

    /// The pending key authenticated an accepted telecommand
    /// ([`TelecommandHeader::key_used`](crate::TelecommandHeader::key_used)): it becomes the
    /// key in use, and the old one is dropped (wiped). The lander calls it once it has stored
    /// the new key as the one in use, so a reset never brings the old key back.
    pub fn confirm_pending(&mut self) {
        if let Some((id, key)) = self.pending.take() {
            self.key = key;
            self.key_id = id;
        }
    }

    /// Raises the floor to `last_accepted` (restored from non-volatile memory at boot): every
    /// counter at or below it is refused from now on. Never lowers it.
    pub fn skip_to(&mut self, last_accepted: u32) {
        self.last_accepted = Some(
            self.last_accepted
                .map_or(last_accepted, |l| l.max(last_accepted)),
        );
    }

    /// The last counter accepted, if any.
    pub const fn last_accepted(&self) -> Option<u32> {
        self.last_accepted
    }

    /// Whether `counter` would be fresh: strictly above the last accepted one.
    pub fn check_counter(&self, counter: u32) -> Result<(), Error> {
        match self.last_accepted {
            Some(last) if counter == last => Err(Error::ReplayedCounter { counter }),
            Some(last) if counter < last => Err(Error::OldCounter {
                counter,
                last_accepted: last,
            }),
            _ => Ok(()),
        }
    }

    /// Records `counter` as accepted (after its telecommand verified and decoded).
    pub(crate) fn accept(&mut self, counter: u32) {
        self.last_accepted = Some(counter);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_matches_rfc4231_case_2() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let mut mac = <HmacSha256 as Mac>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        let full = mac.finalize().into_bytes();
        assert_eq!(
            full[..TAG_LEN],
            [
                0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95,
                0x75, 0xc7
            ]
        );
    }

    #[test]
    fn verify_distinguishes_bad_and_truncated_tags() {
        let key = AuthKey::test_key();
        let tag = key.tag(b"abc").unwrap();
        assert_eq!(key.verify(b"abc", &tag), Ok(()));
        assert_eq!(key.verify(b"abd", &tag), Err(Error::BadTag));
        assert_eq!(
            key.verify(b"abc", &tag[..8]),
            Err(Error::TruncatedTag { len: 8 })
        );
        let other = AuthKey::new([7; KEY_LEN]);
        assert_eq!(other.verify(b"abc", &tag), Err(Error::BadTag));
    }

    #[test]
    fn wrapped_key_unwraps_only_under_its_key_and_id() {
        let old = AuthKey::test_key();
        let new = AuthKey::new([0xa5; KEY_LEN]);
        let wrapped = old.wrap_key(3, &new).unwrap();
        assert_ne!(&wrapped, new.expose_secret(), "sent in the clear");
        assert_eq!(old.unwrap_key(3, &wrapped).unwrap(), new);
        assert_ne!(old.unwrap_key(4, &wrapped).unwrap(), new);
        assert_ne!(
            AuthKey::new([7; KEY_LEN]).unwrap_key(3, &wrapped).unwrap(),
            new
        );
        // Two ids give unrelated keystreams: 0 equal bytes of 32 expected about 0.1.
        let other = old.wrap_key(4, &new).unwrap();
        let equal = wrapped
            .iter()
            .zip(other.iter())
            .filter(|(a, b)| a == b)
            .count();
        assert!(equal <= 2, "{equal} equal bytes");
    }

    #[test]
    fn old_key_is_accepted_until_the_new_one_is_confirmed() {
        let old = AuthKey::test_key();
        let new = AuthKey::new([0x42; KEY_LEN]);
        let mut v = TelecommandVerifier::new(AuthKey::test_key());
        v.set_pending(1, AuthKey::new([0x42; KEY_LEN])).unwrap();
        let under_old = old.tag(b"m").unwrap();
        let under_new = new.tag(b"m").unwrap();
        assert_eq!(v.authenticate(b"m", &under_old), Ok(KeyUsed::Active));
        assert_eq!(v.authenticate(b"m", &under_new), Ok(KeyUsed::Pending));
        assert_eq!((v.key_id(), v.pending_key_id()), (0, Some(1)));
        v.confirm_pending();
        assert_eq!((v.key_id(), v.pending_key_id()), (1, None));
        assert_eq!(v.authenticate(b"m", &under_new), Ok(KeyUsed::Active));
        assert_eq!(v.authenticate(b"m", &under_old), Err(Error::BadTag));
        // Key ids only increase.
        assert_eq!(
            v.set_pending(1, AuthKey::test_key()),
            Err(Error::StaleKeyId { key_id: 1 })
        );
        v.set_pending(5, AuthKey::test_key()).unwrap();
        assert_eq!(v.set_pending(4, old), Err(Error::StaleKeyId { key_id: 4 }));
    }

    /// Compiles only while `AuthKey` is not `Clone` (two candidate impls make the path
    /// ambiguous when it is): a key has one copy.
    #[test]
    fn auth_key_is_not_clone() {
        trait AmbiguousIfClone<A> {
            fn check() {}
        }
        impl<T: ?Sized> AmbiguousIfClone<()> for T {}
        struct IsClone;
        impl<T: Clone> AmbiguousIfClone<IsClone> for T {}
        <AuthKey as AmbiguousIfClone<_>>::check();
    }

    #[test]
    fn keys_compare_by_every_byte_and_telemetry_key_differs() {
        let mut bytes = [9u8; KEY_LEN];
        let a = AuthKey::new(bytes);
        for i in [0, KEY_LEN / 2, KEY_LEN - 1] {
            bytes = [9u8; KEY_LEN];
            bytes[i] = 8;
            assert!(a != AuthKey::new(bytes), "differs at byte {i}");
        }
        assert!(a == AuthKey::new([9u8; KEY_LEN]));
        let tm = a.telemetry_key();
        assert!(tm != a);
        assert!(tm == AuthKey::new([9u8; KEY_LEN]).telemetry_key());
    }

    #[test]
    fn verifier_rejects_replayed_and_old_counters() {
        let mut v = TelecommandVerifier::new(AuthKey::test_key());
        assert_eq!(v.check_counter(0), Ok(()));
        v.accept(10);
        assert_eq!(
            v.check_counter(10),
            Err(Error::ReplayedCounter { counter: 10 })
        );
        assert_eq!(
            v.check_counter(9),
            Err(Error::OldCounter {
                counter: 9,
                last_accepted: 10
            })
        );
        assert_eq!(v.check_counter(11), Ok(()));
    }
}
