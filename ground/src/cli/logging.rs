//! Log lines on stderr that do not tear the progress bars: every bar is drawn through one
//! [`MultiProgress`], and each log line is written while the bars are hidden
//! ([`MultiProgress::suspend`]), then the bars are drawn again below it. On a stderr that is not a
//! terminal indicatif draws no bars at all, and the lines carry no colour escapes.

use std::io::{IsTerminal, Write};
use std::sync::OnceLock;

use indicatif::MultiProgress;

/// The one set of progress bars of this process; a bar shown on the terminal is added to it.
pub fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// Sets up `tracing` output on stderr at level `default` ("warn", "info", "debug", "trace";
/// `RUST_LOG` overrides it), colour only on a terminal, each line written around the bars. A
/// no-op if a subscriber is already set.
pub fn init(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| BarSafeStderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// Stderr, written with the progress bars suspended. The formatter writes one whole event per
/// `write` call, so a line is never split around a redraw.
struct BarSafeStderr;

impl Write for BarSafeStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        bars().suspend(|| std::io::stderr().lock().write_all(buf))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}
