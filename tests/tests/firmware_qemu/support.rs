//! What the firmware tests share: QEMU and the firmware build, a booted board with the daemon,
//! and a raw ground end of the space link.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use protocol::{CommandStatus, EventCode, EventValue, Telecommand};
use sim_hw::qemu_board::{BoardOptions, QEMU, QemuBoard};
use station::daemon::{LinkSpec, RunningDaemon, StationConfig, StationNotice, write_random_key};
use tests::scene;

/// The board's identity in its boot event ("AN38", firmware/src/main.rs `BOARD_ID`).
pub const BOARD_ID: u32 = u32::from_be_bytes(*b"AN38");
/// Image side for the test: small, so a capture renders and transfers in well under a second.
pub const IMAGE_SIDE: u32 = 128;

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Makes sure QEMU is there, installing it with apt-get (as root) when it is not.
pub fn ensure_qemu() {
    let present = || {
        Command::new(QEMU)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if present() {
        return;
    }
    let status = Command::new("apt-get")
        .args(["install", "-y", "qemu-system-arm"])
        .status();
    assert!(
        status.is_ok_and(|s| s.success()) && present(),
        "{QEMU} is missing and `apt-get install -y qemu-system-arm` did not install it"
    );
}

/// Builds the firmware (README: `cd firmware && cargo build --release`); returns the ELF.
pub fn build_firmware() -> PathBuf {
    build_firmware_in("target", &[])
}

/// Builds the firmware with `args` into `firmware/<target_dir>`; returns the ELF.
pub fn build_firmware_in(target_dir: &str, args: &[&str]) -> PathBuf {
    let dir = repo_root().join("firmware");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--release", "--quiet", "--target-dir", target_dir])
        .args(args)
        .current_dir(&dir)
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "the firmware does not build");
    dir.join(target_dir)
        .join("thumbv7em-none-eabihf/release/lander-firmware")
}

/// A booted board with the ground daemon on its space link.
pub struct Booted {
    pub dir: tempfile::TempDir,
    pub board: QemuBoard,
    pub daemon: RunningDaemon,
    /// The board's boot event.
    pub boot: protocol::Event,
    pub started: Instant,
    pub boot_wall: Duration,
}

/// Starts QEMU with the firmware, the device server and the daemon; waits for the board's boot
/// event.
pub fn boot() -> Booted {
    boot_with(false, IMAGE_SIDE)
}

/// [`boot`] at `side`² pixels, optionally with QEMU's instruction-counting clock
/// (`QemuBoard::start_with`).
pub fn boot_with(icount: bool, side: u32) -> Booted {
    let options = BoardOptions {
        icount,
        ..BoardOptions::default()
    };
    boot_with_options(&options, side)
}

/// [`boot`] at `side`² pixels with `options`.
pub fn boot_with_options(options: &BoardOptions, side: u32) -> Booted {
    ensure_qemu();
    let firmware = build_firmware();
    let dir = tempfile::tempdir().expect("temporary directory");
    let key_path = dir.path().join("tc.key");
    let key = write_random_key(&key_path).expect("key file");
    let started = Instant::now();
    let board = QemuBoard::start_with(&firmware, &scene(side), &key_path, dir.path(), options)
        .expect("QEMU starts");
    let config = StationConfig {
        command_timeout: Duration::from_secs(3),
        ..StationConfig::default()
    };
    let link = LinkSpec::Tcp(board.link_addr().to_string());
    let mut daemon =
        RunningDaemon::start(link, &dir.path().join("archive"), key, config).expect("daemon");
    // The firmware boots and says it is the board build: the second boot event carries the
    // board id, the firmware version, the FPU access bits and the boot time.
    let boot = daemon.wait_for(Duration::from_secs(20), |n| {
        matches!(n, StationNotice::Event(_, e)
            if e.code == EventCode::Boot && e.values.first() == Some(&EventValue::U32(BOARD_ID)))
    });
    let Some(StationNotice::Event(_, boot)) = boot else {
        panic!("no board boot event in 20 s; board log:\n{}", board.log())
    };
    Booted {
        boot_wall: started.elapsed(),
        dir,
        board,
        daemon,
        boot,
        started,
    }
}

/// Board options with housekeeping every 0.5 s (the firmware's `housekeeping_ms` boot
/// argument), so a test reads the lander's counters without waiting 10 s for a sample.
pub fn quick_housekeeping() -> BoardOptions {
    BoardOptions {
        boot_args: vec!["housekeeping_ms=500".into()],
        ..BoardOptions::default()
    }
}

/// Connects to the board's space link as soon as QEMU listens (within 30 s).
pub fn connect_space_link(board: &QemuBoard) -> std::net::TcpStream {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        match std::net::TcpStream::connect(board.link_addr()) {
            Ok(link) => return link,
            Err(e) if Instant::now() > deadline => panic!("space link: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// The ground end of the space link without the daemon: raw bytes in, parsed telemetry out.
pub struct RawGround {
    pub link: std::net::TcpStream,
    pub deframer: protocol::Deframer,
    /// The telemetry key (telemetry is authenticated since protocol 4).
    pub telemetry_key: protocol::AuthKey,
}

impl RawGround {
    /// Connects to the board's space link and waits (20 s at most) for its boot event; telemetry
    /// is verified under `key`'s telemetry key.
    pub fn connect(board: &QemuBoard, key: &protocol::AuthKey) -> Self {
        let link = connect_space_link(board);
        link.set_read_timeout(Some(Duration::from_millis(100)))
            .expect("read timeout");
        let mut ground = Self {
            link,
            deframer: protocol::Deframer::new(),
            telemetry_key: key.telemetry_key(),
        };
        assert!(
            ground.booted(),
            "no boot event; board log:\n{}",
            board.log()
        );
        ground
    }

    /// Waits up to 20 s for the board's boot event.
    pub fn booted(&mut self) -> bool {
        self.wait_for(Duration::from_secs(20), |t| {
            matches!(t, protocol::Telemetry::Event(e)
                if e.code == EventCode::Boot && e.values.first() == Some(&EventValue::U32(BOARD_ID)))
        })
        .is_some()
    }

    /// Sends `framed` bytes up the link.
    pub fn send(&mut self, framed: &[u8]) {
        use std::io::Write;
        self.link.write_all(framed).expect("uplink written");
    }

    /// Sends `framed` (the telecommand with anti-replay counter `counter`) and returns the
    /// status of its acknowledgement (10 s at most).
    pub fn command(&mut self, framed: &[u8], counter: u32) -> Option<CommandStatus> {
        self.send(framed);
        let ack = self.wait_for(
            Duration::from_secs(10),
            |t| matches!(t, protocol::Telemetry::CommandAck(a) if a.counter == counter),
        );
        match ack {
            Some(protocol::Telemetry::CommandAck(a)) => Some(a.status),
            _ => None,
        }
    }

    /// Reads telemetry until `done` accepts one or `timeout` passes; returns it.
    pub fn wait_for(
        &mut self,
        timeout: Duration,
        mut done: impl FnMut(&protocol::Telemetry) -> bool,
    ) -> Option<protocol::Telemetry> {
        use std::io::Read;
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 4096];
        let mut found = None;
        while found.is_none() && Instant::now() < deadline {
            let n = match self.link.read(&mut buf) {
                Ok(0) => return None,
                Ok(n) => n,
                Err(_) => continue,
            };
            self.deframer.feed(&buf[..n], |event| {
                if let protocol::DeframeEvent::Frame(packet) = event
                    && let Ok((_, telemetry)) =
                        protocol::parse_telemetry(packet, &self.telemetry_key)
                    && found.is_none()
                    && done(&telemetry)
                {
                    found = Some(telemetry);
                }
            });
        }
        found
    }
}

/// `telecommand` with anti-replay counter `counter`, authenticated with `key` and framed, after
/// a delimiter (which ends whatever frame came before).
pub fn framed_telecommand(
    counter: u32,
    telecommand: &Telecommand,
    key: &protocol::AuthKey,
) -> Vec<u8> {
    let mut packet = [0u8; protocol::MTU];
    let n = protocol::encode_telecommand(
        0,
        protocol::MissionTime::from_micros(0),
        counter,
        telecommand,
        key,
        &mut packet,
    )
    .expect("telecommand encodes");
    let mut framed = vec![0u8; protocol::MAX_FRAME_LEN + 1];
    let m = protocol::frame_packet(&packet[..n], &mut framed[1..]).expect("telecommand frames");
    framed.truncate(m + 1);
    framed
}
