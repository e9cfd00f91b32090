//! The link emulator between TCP sockets (issue 3, item 6), so a real ground daemon (or a real
//! lander process) can sit on the other side.
//!
//! A [`TcpLinkEnd`] joins one side of a [`LinkEmulator`] to a non-blocking TCP stream: bytes from
//! the socket enter that side's outgoing channel, bytes the emulator delivers to that side leave
//! on the socket. [`TcpLinkEnd::pump`] does one round; an in-process simulation calls it from its
//! own loop with simulated time, and [`run_relay`] joins two sockets in wall-clock time (the
//! `sim-hw relay` command).

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::link::LinkEmulator;

/// Bytes moved per read or write call.
const CHUNK_BYTES: usize = 4096;
/// Pause between rounds of the wall-clock relay.
const RELAY_TICK: Duration = Duration::from_millis(1);

/// Which side of the link a socket stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkSide {
    /// The lander: its bytes go down the downlink, it receives the uplink.
    Lander,
    /// The ground: its bytes go up the uplink, it receives the downlink.
    Ground,
}

/// One side of the emulated link on a TCP stream.
#[derive(Debug)]
pub struct TcpLinkEnd {
    stream: TcpStream,
    side: LinkSide,
    /// Bytes from the socket the emulator has not accepted yet (its queue was full).
    inbound: Vec<u8>,
    /// Bytes delivered by the emulator not yet written to the socket.
    outbound: Vec<u8>,
    closed: bool,
}

impl TcpLinkEnd {
    /// Wraps a connected stream (made non-blocking).
    pub fn new(stream: TcpStream, side: LinkSide) -> std::io::Result<TcpLinkEnd> {
        stream.set_nonblocking(true)?;
        stream.set_nodelay(true)?;
        Ok(TcpLinkEnd {
            stream,
            side,
            inbound: Vec::new(),
            outbound: Vec::new(),
            closed: false,
        })
    }

    /// Whether the peer has closed the connection.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// One round at simulated time `now_s`: socket → emulator and emulator → socket, without
    /// blocking.
    pub fn pump(&mut self, link: &mut LinkEmulator, now_s: f64) -> std::io::Result<()> {
        let (outgoing, incoming) = match self.side {
            LinkSide::Lander => (&mut link.downlink, &mut link.uplink),
            LinkSide::Ground => (&mut link.uplink, &mut link.downlink),
        };
        let mut buf = [0u8; CHUNK_BYTES];
        // Read only as much as the emulator can take, so TCP flow control pushes back.
        while !self.closed && self.inbound.len() < CHUNK_BYTES {
            match self.stream.read(&mut buf) {
                Ok(0) => self.closed = true,
                Ok(n) => self.inbound.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
        if !self.inbound.is_empty() {
            let taken = outgoing.write(&self.inbound, now_s);
            self.inbound.drain(..taken);
        }
        loop {
            let n = incoming.read(&mut buf, now_s);
            if n == 0 {
                break;
            }
            self.outbound.extend_from_slice(&buf[..n]);
        }
        while !self.outbound.is_empty() {
            match self.stream.write(&self.outbound) {
                Ok(0) => {
                    self.closed = true;
                    break;
                }
                Ok(n) => {
                    self.outbound.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

/// Accepts one connection on `listener` (blocking) as the given side.
pub fn accept(listener: &TcpListener, side: LinkSide) -> std::io::Result<(TcpLinkEnd, SocketAddr)> {
    let (stream, peer) = listener.accept()?;
    Ok((TcpLinkEnd::new(stream, side)?, peer))
}

/// Relays between a lander socket and a ground socket through `link`, in wall-clock time, until
/// either peer closes or `stop` is set.
pub fn run_relay(
    mut lander: TcpLinkEnd,
    mut ground: TcpLinkEnd,
    mut link: LinkEmulator,
    stop: Arc<AtomicBool>,
) -> std::io::Result<()> {
    let start = Instant::now();
    while !stop.load(Ordering::Relaxed) && !lander.is_closed() && !ground.is_closed() {
        let now_s = start.elapsed().as_secs_f64();
        lander.pump(&mut link, now_s)?;
        ground.pump(&mut link, now_s)?;
        std::thread::sleep(RELAY_TICK);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::LinkConfig;

    #[test]
    fn relay_carries_bytes_between_two_sockets_with_the_latency() {
        let config = LinkConfig {
            latency_s: 0.05,
            loss: 0.0,
            bit_error_rate: 0.0,
            duplication: 0.0,
            reorder: 0.0,
            ..LinkConfig::default()
        };
        let link = LinkEmulator::new(&config, 7);
        let lander_listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let ground_listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let (la, ga) = (
            lander_listener.local_addr().unwrap(),
            ground_listener.local_addr().unwrap(),
        );
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let relay = std::thread::spawn(move || {
            let (lander, _) = accept(&lander_listener, LinkSide::Lander).unwrap();
            let (ground, _) = accept(&ground_listener, LinkSide::Ground).unwrap();
            run_relay(lander, ground, link, stop2).unwrap();
        });
        let mut lander = TcpStream::connect(la).unwrap();
        let mut ground = TcpStream::connect(ga).unwrap();
        ground
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        lander
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let sent = Instant::now();
        lander.write_all(b"telemetry\0").unwrap();
        let mut buf = [0u8; 10];
        ground.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"telemetry\0");
        assert!(
            sent.elapsed() >= Duration::from_millis(50),
            "latency must be applied"
        );
        ground.write_all(b"command\0").unwrap();
        let mut buf = [0u8; 8];
        lander.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"command\0");
        stop.store(true, Ordering::Relaxed);
        relay.join().unwrap();
    }
}
