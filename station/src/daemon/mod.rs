//! The ground link daemon (issue 8, DESIGN section 6): the ground station on the link to the
//! lander, archiving everything, reassembling images with selective repeat, and sending
//! authenticated telecommands with increasing counters, retried until acknowledged.
//!
//! [`GroundStation`] is the logic, sans-IO and synchronous; [`serve`] is the tokio shell that
//! connects it to a TCP socket or a serial line and hands a [`DaemonHandle`] to whoever runs the
//! mission. tokio is used here and in the operator's console, which serves on the daemon's
//! runtime and follows its live feed ([`feed`]).
//!
//! The telecommand key comes from a file ([`load_key`]); it is held in memory only, never
//! logged (the key type's `Debug` hides it) and never archived.

pub mod blocking;
pub mod feed;
mod link_stats;
mod reassembly;
pub mod serve;
mod station;
mod telemetry_auth;
mod uplink;

use std::path::{Path, PathBuf};

pub use blocking::{RunningDaemon, serve_until_interrupted, serve_until_interrupted_with};
pub use feed::{Feed, FeedSnapshot, PlanUplinked, Sequenced, StationEvent};
pub use link_stats::{LinkStats, StationError, error_chain};
pub use serve::{DaemonError, DaemonHandle, LinkSpec, OperatorAction, Snapshot, spawn};
pub use station::{GroundStation, StationConfig, StationNotice};
pub use uplink::CommandTicket;

/// Why a key file cannot be used. Never carries any of the file's bytes.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// The file could not be read.
    #[error("cannot read key file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file holds neither 32 raw bytes nor 64 hex digits.
    #[error(
        "key file {path} must hold the {len}-byte key as {len} raw bytes or {hex} hex digits \
         (found {found} bytes)",
        len = protocol::KEY_LEN,
        hex = 2 * protocol::KEY_LEN
    )]
    Format {
        /// The file.
        path: PathBuf,
        /// Its length in bytes.
        found: usize,
    },
}

/// Sets up `tracing` output on stderr for the daemon's commands (`RUST_LOG` overrides the
/// default level, info); a no-op if a subscriber is already set.
pub fn init_logging() {
    init_logging_at("info");
}

/// Sets up `tracing` output on stderr at level `default` ("warn", "info", "debug", "trace";
/// `RUST_LOG` overrides it), with colour only when stderr is a terminal; a no-op if a subscriber
/// is already set.
pub fn init_logging_at(default: &str) {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// Reads the pre-shared telecommand key from `path`: exactly 32 raw bytes, or 64 hexadecimal
/// digits (surrounding whitespace ignored).
pub fn load_key(path: &Path) -> Result<protocol::AuthKey, KeyFileError> {
    let bytes = std::fs::read(path).map_err(|source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let format_error = || KeyFileError::Format {
        path: path.to_path_buf(),
        found: bytes.len(),
    };
    let mut key = [0u8; protocol::KEY_LEN];
    if bytes.len() == protocol::KEY_LEN {
        key.copy_from_slice(&bytes);
        return Ok(protocol::AuthKey::new(key));
    }
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| format_error())?
        .trim();
    if text.len() != 2 * protocol::KEY_LEN || !text.is_ascii() {
        return Err(format_error());
    }
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| format_error())?;
    }
    Ok(protocol::AuthKey::new(key))
}

/// Writes a fresh random key to `path` as 64 hex digits (for tests and the simulated demo; a real
/// mission generates its key on the ground segment's key-management host) and returns it.
pub fn write_random_key(path: &Path) -> Result<protocol::AuthKey, KeyFileError> {
    use rand::RngCore;
    let mut key = [0u8; protocol::KEY_LEN];
    rand::rngs::OsRng.fill_bytes(&mut key);
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::write(path, hex).map_err(|source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(protocol::AuthKey::new(key))
}
