//! What the launcher provisions the board with at boot, through its semihosting command line
//! (QEMU `-semihosting-config arg=...`): the telecommand key file (`key=PATH`, never compiled
//! in, never logged), in the ground's format: 32 raw bytes, or 64 hexadecimal digits with
//! surrounding whitespace.

use protocol::{AuthKey, KEY_LEN};

use crate::semihost::{self, HostFile};

/// Why the board has no key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProvisionError {
    /// The host passed no command line.
    NoCommandLine,
    /// The command line has no `key=PATH`.
    NoKeyArgument,
    /// The key file could not be opened.
    KeyFileMissing,
    /// The key file is neither 32 bytes nor 64 hex digits.
    KeyFileFormat,
}

impl ProvisionError {
    /// What to tell the operator.
    pub fn message(self) -> &'static str {
        match self {
            Self::NoCommandLine => "provisioning: no semihosting command line (arg=key=PATH)",
            Self::NoKeyArgument => "provisioning: the command line names no key=PATH",
            Self::KeyFileMissing => "provisioning: the key file cannot be opened",
            Self::KeyFileFormat => "provisioning: the key file is not 32 bytes or 64 hex digits",
        }
    }
}

/// The value of `name=VALUE` on the command line.
pub fn argument<'a>(line: &'a str, name: &str) -> Option<&'a str> {
    line.split_ascii_whitespace()
        .filter_map(|token| token.split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// The watchdog period, seconds: `watchdog_s=N` (1 ..= the default) on the command line, or the
/// default [`crate::watchdog::PERIOD_S`].
pub fn watchdog_period_s() -> u32 {
    let mut line = [0u8; 256];
    semihost::command_line(&mut line)
        .ok()
        .and_then(|line| argument(line, "watchdog_s"))
        .and_then(|v| v.parse::<u32>().ok())
        .filter(|s| (1..=crate::watchdog::PERIOD_S).contains(s))
        .unwrap_or(crate::watchdog::PERIOD_S)
}

/// The housekeeping period, milliseconds, when the command line sets one: `housekeeping_ms=N`
/// (at least `lander::config::MIN_HOUSEKEEPING_PERIOD_MS`, at most 10 minutes); `None` keeps
/// the lander's default (10 s). The tests shorten it so their counters arrive in a second.
pub fn housekeeping_period_ms() -> Option<u32> {
    let mut line = [0u8; 256];
    semihost::command_line(&mut line)
        .ok()
        .and_then(|line| argument(line, "housekeeping_ms"))
        .and_then(|v| v.parse::<u32>().ok())
        .filter(|ms| (lander::config::MIN_HOUSEKEEPING_PERIOD_MS..=600_000).contains(ms))
}

/// Reads the telecommand key named on the command line.
pub fn telecommand_key() -> Result<AuthKey, ProvisionError> {
    let mut line = [0u8; 256];
    let line = semihost::command_line(&mut line).map_err(|_| ProvisionError::NoCommandLine)?;
    let path = argument(line, "key").ok_or(ProvisionError::NoKeyArgument)?;
    let mut file = HostFile::open(path).map_err(|_| ProvisionError::KeyFileMissing)?;
    let mut bytes = [0u8; 2 * KEY_LEN + 8];
    let n = file.read(&mut bytes);
    parse_key(bytes.get(..n).unwrap_or_default()).ok_or(ProvisionError::KeyFileFormat)
}

/// 32 raw bytes, or 64 hex digits with surrounding ASCII whitespace.
fn parse_key(bytes: &[u8]) -> Option<AuthKey> {
    let mut key = [0u8; KEY_LEN];
    if bytes.len() == KEY_LEN {
        key.copy_from_slice(bytes);
        return Some(AuthKey::new(key));
    }
    let text = bytes.trim_ascii();
    if text.len() != 2 * KEY_LEN {
        return None;
    }
    for (byte, pair) in key.iter_mut().zip(text.chunks_exact(2)) {
        let s = core::str::from_utf8(pair).ok()?;
        *byte = u8::from_str_radix(s, 16).ok()?;
    }
    Some(AuthKey::new(key))
}
