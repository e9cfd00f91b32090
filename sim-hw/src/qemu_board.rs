//! The emulated lander board (issue 15): QEMU's `mps2-an386` running the lander firmware, with
//! its UART0 (the space link), UART1 (the device wire) and its monitor as Unix-domain socket
//! servers in the board's directory, the device server of this crate on UART1, and the
//! telecommand key passed by semihosting. The ground reaches the space link over TCP: the
//! board holds a loopback listener on a port the system picked (bound before QEMU starts and
//! kept, so no other process can take it in between) and relays each ground connection to
//! UART0's socket.
//!
//! QEMU waits at start for a client on each UART (`wait=on`, UART0 first), and the relay
//! connects to UART0 only when the ground connects, so the boot event is not lost before the
//! ground is there: start the board, connect the ground to [`QemuBoard::link_addr`], and the
//! board boots once the device server has connected too.

use std::net::{TcpListener, TcpStream};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::SimError;
use crate::device_server::{DeviceServer, ServeStats};
use crate::hardware::{SimControl, SimHardware};
use crate::scene::Scene;

/// The QEMU binary.
pub const QEMU: &str = "qemu-system-arm";
/// The board's non-volatile memory in its directory, unless [`BoardOptions::nv_memory`] says.
pub const NV_MEMORY_FILE: &str = "nv-memory.bin";
/// How long the device server keeps trying to reach the board's UART1.
const CONNECT_FOR: Duration = Duration::from_secs(60);

/// How to run the board.
#[derive(Debug, Clone, Default)]
pub struct BoardOptions {
    /// Run under QEMU's `-icount shift=0,sleep=off`: the board's clock advances one nanosecond
    /// per guest instruction (a timer tick, 40 ns, is 40 instructions, so the board's own poll
    /// figures are instruction counts) and jumps over idle time. Waits for the devices then cost
    /// board time at the guest's instruction rate, so a mission runs slower than on the host's
    /// clock.
    pub icount: bool,
    /// More `NAME=VALUE` words for the board's semihosting command line (`watchdog_s=N`).
    pub boot_args: Vec<String>,
    /// The file that holds the board's non-volatile memory (the device server's
    /// [`DeviceServer::with_nv_file`]); `None`: `nv-memory.bin` in the board's directory, so a
    /// board started again in the same directory finds what the last one stored.
    pub nv_memory: Option<PathBuf>,
}

/// A running emulated board and its device server.
pub struct QemuBoard {
    qemu: Child,
    link_addr: String,
    monitor_socket: PathBuf,
    control: SimControl,
    stop: Arc<AtomicBool>,
    silent: Arc<AtomicBool>,
    corrupt: Arc<AtomicBool>,
    delay_ms: Arc<AtomicU64>,
    journal: Arc<Mutex<Vec<&'static str>>>,
    devices: Option<JoinHandle<std::io::Result<ServeStats>>>,
    log: PathBuf,
}

impl QemuBoard {
    /// Boots `firmware` (the ELF) on the world of `scene`, with the key file `key` (an
    /// absolute path), in `dir` (the frame file and QEMU's log go there). The board's clock
    /// follows the host's.
    pub fn start(firmware: &Path, scene: &Scene, key: &Path, dir: &Path) -> Result<Self, SimError> {
        Self::start_with(firmware, scene, key, dir, &BoardOptions::default())
    }

    /// As [`start`](Self::start), with `options`.
    pub fn start_with(
        firmware: &Path,
        scene: &Scene,
        key: &Path,
        dir: &Path,
        options: &BoardOptions,
    ) -> Result<Self, SimError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| SimError::Io { path, source }
        };
        let (hal, _clock, control) = SimHardware::build(scene)?;
        let link_socket = dir.join("uart0.sock");
        let device_socket = dir.join("uart1.sock");
        let monitor_socket = dir.join("monitor.sock");
        for socket in [&link_socket, &device_socket, &monitor_socket] {
            // A socket file left by an earlier board in this directory.
            let _ = std::fs::remove_file(socket);
        }
        let listener = TcpListener::bind("127.0.0.1:0").map_err(io(dir))?;
        let link_addr = listener.local_addr().map_err(io(dir))?.to_string();
        let log = dir.join("qemu.log");
        let log_file = std::fs::File::create(&log).map_err(io(&log))?;
        let stderr = log_file.try_clone().map_err(io(&log))?;
        let mut boot_args = format!(
            "enable=on,target=native,arg=lander,arg=key={}",
            key.display()
        );
        for arg in &options.boot_args {
            boot_args.push_str(",arg=");
            boot_args.push_str(arg);
        }
        let qemu = Command::new(QEMU)
            .args(["-M", "mps2-an386", "-nographic", "-nodefaults"])
            .args(if options.icount {
                &["-icount", "shift=0,align=off,sleep=off"][..]
            } else {
                &[][..]
            })
            .arg("-monitor")
            .arg(unix_server(&monitor_socket, "wait=off"))
            .arg("-serial")
            .arg(unix_server(&link_socket, "wait=on"))
            .arg("-serial")
            .arg(unix_server(&device_socket, "wait=on"))
            .args(["-semihosting-config", &boot_args])
            .arg("-kernel")
            .arg(firmware)
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(log_file)
            .stderr(stderr)
            .spawn()
            .map_err(io(Path::new(QEMU)))?;
        let stop = Arc::new(AtomicBool::new(false));
        let nv_file = options
            .nv_memory
            .clone()
            .unwrap_or_else(|| dir.join(NV_MEMORY_FILE));
        let mut server =
            DeviceServer::new(hal, control.clone(), dir.join("frame.bin")).with_nv_file(nv_file)?;
        let silent = server.silence_flag();
        let corrupt = server.corruption_flag();
        let delay_ms = server.delay_flag();
        let journal = server.journal();
        let flag = stop.clone();
        let devices =
            std::thread::spawn(move || server.serve_unix(&device_socket, CONNECT_FOR, &flag));
        let flag = stop.clone();
        std::thread::spawn(move || relay_link(&listener, &link_socket, &flag));
        Ok(Self {
            qemu,
            link_addr,
            monitor_socket,
            control,
            stop,
            silent,
            corrupt,
            delay_ms,
            journal,
            devices: Some(devices),
            log,
        })
    }

    /// The space link's address (a TCP server on loopback, relayed to UART0): the ground
    /// connects here, one connection at a time.
    pub fn link_addr(&self) -> &str {
        &self.link_addr
    }

    /// QEMU's human monitor (a Unix-domain socket server), for `system_reset`.
    pub fn monitor_socket(&self) -> &Path {
        &self.monitor_socket
    }

    /// The simulated world behind the devices (truth, faults).
    pub fn control(&self) -> &SimControl {
        &self.control
    }

    /// From now on the devices answer nothing (a device that stops answering).
    pub fn silence_devices(&self) {
        self.silent.store(true, Ordering::Relaxed);
    }

    /// From now on every device answer arrives with a wrong checksum.
    pub fn corrupt_device_answers(&self) {
        self.corrupt.store(true, Ordering::Relaxed);
    }

    /// From now on every device answer is sent `delay` late (a slow device that still answers).
    pub fn delay_device_answers(&self, delay: Duration) {
        let ms = u64::try_from(delay.as_millis()).unwrap_or(u64::MAX);
        self.delay_ms.store(ms, Ordering::Relaxed);
    }

    /// The names of the device requests the board made so far, oldest first.
    pub fn device_requests(&self) -> Vec<&'static str> {
        self.journal.lock().map(|j| j.clone()).unwrap_or_default()
    }

    /// Resets the emulated board (QEMU monitor `system_reset`), as a power glitch would.
    /// Returns once the monitor has carried the command out (its next prompt), 5 s at most.
    pub fn reset(&self) -> std::io::Result<()> {
        use std::io::Write;
        let mut monitor = connect_monitor(&self.monitor_socket)?;
        // The banner's prompt first: the monitor is ready for a command.
        wait_for_prompt(&mut monitor, 1)?;
        monitor.write_all(b"system_reset\n")?;
        // The prompt after the command: it was carried out.
        wait_for_prompt(&mut monitor, 1)
    }

    /// What the board has logged so far (semihosting output, QEMU's messages).
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Stops QEMU and the device server; returns the server's counters.
    pub fn stop(mut self) -> Option<ServeStats> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Option<ServeStats> {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
        self.devices
            .take()
            .and_then(|h| h.join().ok())
            .and_then(Result::ok)
    }
}

impl Drop for QemuBoard {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The monitor's prompt.
const MONITOR_PROMPT: &[u8] = b"(qemu) ";
/// Longest wait for the monitor.
const MONITOR_TIMEOUT: Duration = Duration::from_secs(5);

fn connect_monitor(path: &Path) -> std::io::Result<UnixStream> {
    let monitor = UnixStream::connect(path)?;
    monitor.set_read_timeout(Some(Duration::from_millis(100)))?;
    Ok(monitor)
}

/// Reads the monitor until it has printed its prompt `count` more times.
fn wait_for_prompt(monitor: &mut impl std::io::Read, count: usize) -> std::io::Result<()> {
    let deadline = std::time::Instant::now() + MONITOR_TIMEOUT;
    let mut seen = Vec::new();
    let mut buf = [0u8; 512];
    loop {
        let prompts = seen
            .windows(MONITOR_PROMPT.len())
            .filter(|w| *w == MONITOR_PROMPT)
            .count();
        if prompts >= count {
            return Ok(());
        }
        if std::time::Instant::now() >= deadline {
            return Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!(
                    "QEMU monitor: no prompt in {MONITOR_TIMEOUT:?}; it said {:?}",
                    String::from_utf8_lossy(&seen)
                ),
            ));
        }
        match monitor.read(&mut buf) {
            Ok(0) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "QEMU monitor closed before its prompt",
                ));
            }
            Ok(n) => seen.extend_from_slice(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(e),
        }
    }
}

/// QEMU's chardev for a Unix-domain socket server at `path`.
fn unix_server(path: &Path, wait: &str) -> std::ffi::OsString {
    let mut spec = std::ffi::OsString::from("unix:");
    spec.push(path.as_os_str());
    spec.push(",server=on,");
    spec.push(wait);
    spec
}

/// Relays each ground connection on `listener` to the space link's socket `uart0` (QEMU's UART0
/// server), one at a time, until `stop` is set.
fn relay_link(listener: &TcpListener, uart0: &Path, stop: &AtomicBool) {
    if listener.set_nonblocking(true).is_err() {
        return;
    }
    while !stop.load(Ordering::Relaxed) {
        let ground = match listener.accept() {
            Ok((ground, _)) => ground,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(RELAY_POLL);
                continue;
            }
            Err(_) => return,
        };
        let Ok(board) = connect_uart0(uart0, stop) else {
            return;
        };
        pump_both_ways(ground, board);
    }
}

/// How often the relay looks for a ground connection or at the stop flag.
const RELAY_POLL: Duration = Duration::from_millis(20);

/// Connects to UART0's socket, retrying while QEMU is not yet listening (60 s at most).
fn connect_uart0(path: &Path, stop: &AtomicBool) -> std::io::Result<UnixStream> {
    let start = std::time::Instant::now();
    loop {
        match UnixStream::connect(path) {
            Ok(s) => return Ok(s),
            Err(e) if start.elapsed() >= CONNECT_FOR || stop.load(Ordering::Relaxed) => {
                return Err(e);
            }
            Err(_) => std::thread::sleep(RELAY_POLL),
        }
    }
}

/// Copies bytes between the ground and the board until either side closes; then closes both.
fn pump_both_ways(ground: TcpStream, board: UnixStream) {
    use std::net::Shutdown;
    let (Ok(ground_up), Ok(board_up)) = (ground.try_clone(), board.try_clone()) else {
        return;
    };
    let _ = ground.set_nonblocking(false);
    let _ = ground.set_nodelay(true);
    let uplink = std::thread::spawn(move || {
        let (mut from, mut to) = (ground_up, board_up);
        let _ = std::io::copy(&mut from, &mut to);
        let _ = to.shutdown(Shutdown::Both);
        let _ = from.shutdown(Shutdown::Both);
    });
    let (mut from, mut to) = (board, ground);
    let _ = std::io::copy(&mut from, &mut to);
    let _ = to.shutdown(Shutdown::Both);
    let _ = from.shutdown(Shutdown::Both);
    let _ = uplink.join();
}
