//! Telecommand authentication: HMAC-SHA-256 (RFC 2104, FIPS 180-4) truncated to its first
//! 16 bytes (RFC 2104 section 5 allows truncation to half the output), over the primary header,
//! secondary header and payload, with a pre-shared 32-byte key; and a strictly increasing
//! 32-bit anti-replay counter in the secondary header.
//!
//! The counter is authenticated with the rest, so a [`TelecommandVerifier`] that remembers the
//! last accepted counter rejects every replayed ([`Error::ReplayedCounter`]) and every older
//! ([`Error::OldCounter`]) telecommand. The lander should keep the last accepted counter across
//! restarts (mass memory); after re-keying it starts again from `None`.
#![deny(clippy::indexing_slicing)]

use hmac::{Hmac, Mac};
use sha2::Sha256;

use crate::Error;

/// Length of the truncated authentication tag in bytes.
pub const TAG_LEN: usize = 16;
/// Length of the pre-shared key in bytes (the SHA-256 block size would allow 64; 32 is the
/// hash length, the RFC 2104 minimum recommendation).
pub const KEY_LEN: usize = 32;

type HmacSha256 = Hmac<Sha256>;

/// A pre-shared telecommand key. `Debug` does not print it.
#[derive(Clone, PartialEq, Eq)]
pub struct AuthKey([u8; KEY_LEN]);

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

    /// TEST ONLY, NEVER FLY IT: the key whose bytes are 0, 1, 2, ..., 31. The golden vectors,
    /// the tests and the simulated demo use it; a real mission loads its own secret key.
    pub const fn test_key() -> Self {
        Self([
            0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23,
            24, 25, 26, 27, 28, 29, 30, 31,
        ])
    }

    fn mac(&self) -> Result<HmacSha256, Error> {
        // HMAC accepts keys of any length, so this never fails; map it anyway, no panic paths.
        HmacSha256::new_from_slice(&self.0).map_err(|_| Error::BadTag)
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

/// The lander's telecommand gate: the key and the last accepted anti-replay counter.
#[derive(Debug, Clone)]
pub struct TelecommandVerifier {
    key: AuthKey,
    last_accepted: Option<u32>,
}

impl TelecommandVerifier {
    /// A verifier that has accepted nothing yet (any counter is new).
    pub const fn new(key: AuthKey) -> Self {
        Self {
            key,
            last_accepted: None,
        }
    }

    /// A verifier resuming after `last_accepted` (restored from non-volatile memory).
    pub const fn resume(key: AuthKey, last_accepted: u32) -> Self {
        Self {
            key,
            last_accepted: Some(last_accepted),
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

    /// The key.
    pub const fn key(&self) -> &AuthKey {
        &self.key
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
        let mut mac = HmacSha256::new_from_slice(b"Jefe").unwrap();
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
