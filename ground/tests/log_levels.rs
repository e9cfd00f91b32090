//! `-v` and `-q` set what `ground` logs on stderr, and a stderr that is not a terminal gets no
//! colour escapes. Run on `ground serve` against a port nobody listens on: the daemon logs
//! "ground station ready" at info, then "link not up; retrying" at debug once a second.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A TCP port with nothing listening on it (bound, then released).
fn closed_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Runs `ground [flags] serve ...` until a stderr line contains `until` (or `limit` passes),
/// then `settle` longer, kills it and returns everything it wrote on stderr.
fn serve_stderr(flags: &[&str], until: &str, settle: Duration, limit: Duration) -> String {
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("key.hex");
    std::fs::write(&key, "ab".repeat(32)).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ground"))
        .args(flags)
        .arg("serve")
        .arg("--link")
        .arg(format!("tcp://127.0.0.1:{}", closed_port()))
        .arg("--key")
        .arg(&key)
        .arg("--archive")
        .arg(dir.path().join("archive"))
        .env_remove("RUST_LOG")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut text = String::new();
    let deadline = Instant::now() + limit;
    let mut settle_until = None;
    loop {
        let now = Instant::now();
        let end = settle_until.unwrap_or(deadline);
        if now >= end {
            break;
        }
        match rx.recv_timeout(end - now) {
            Ok(line) => {
                if settle_until.is_none() && line.contains(until) {
                    settle_until = Some(Instant::now() + settle);
                }
                text.push_str(&line);
                text.push('\n');
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    // The daemon retries the link for ever: had it exited (a bad flag, a crash), an empty stderr
    // would pass for a quiet one.
    assert!(
        child.try_wait().unwrap().is_none(),
        "ground {flags:?} serve exited early: {text}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    text
}

const TEN_S: Duration = Duration::from_secs(10);

#[test]
fn verbose_shows_debug_lines_and_no_colour_escapes_off_a_terminal() {
    let text = serve_stderr(&["-v"], "link not up", Duration::ZERO, TEN_S);
    assert!(text.contains("ground station ready"), "{text}");
    assert!(
        text.contains("DEBUG") && text.contains("link not up"),
        "{text}"
    );
    assert!(
        !text.contains('\u{1b}'),
        "colour escape on a pipe: {text:?}"
    );
}

#[test]
fn the_default_level_is_info_and_quiet_keeps_only_warnings() {
    // Two retry periods after "ready": a debug line would have come by then (the -v test shows it
    // comes at once).
    let text = serve_stderr(
        &[],
        "ground station ready",
        Duration::from_millis(2500),
        TEN_S,
    );
    assert!(text.contains("INFO"), "{text}");
    assert!(!text.contains("DEBUG"), "{text}");
    // Quiet: nothing at all in the time the default level wrote its lines.
    let quiet = serve_stderr(
        &["-q"],
        "never printed",
        Duration::ZERO,
        Duration::from_secs(3),
    );
    assert!(
        !quiet.contains("INFO") && !quiet.contains("DEBUG"),
        "{quiet}"
    );
}
