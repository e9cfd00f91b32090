//! The CMSDK APB UART (ARM DDI 0479, section 4.3) of the AN386 board: UART0 carries the space
//! link to the ground, UART1 the device wire to the devices.
//!
//! Receiving is interrupt-fed: the RX interrupt moves each byte into a ring that the main loop
//! drains, so no byte is lost while a poll is busy (up to [`RX_RING`] bytes; past that, bytes
//! are dropped and counted). Transmitting goes through a queue: `send` copies bytes into it and
//! starts the transmitter, and the TX interrupt feeds the data register a byte at a time.

use core::cell::RefCell;

use cortex_m::interrupt::{self, Mutex};
use heapless::Deque;

use crate::mmio::Register;

/// Bytes the receive ring holds.
pub const RX_RING: usize = 8192;
/// Bytes the transmit queue holds: more than the largest space-link frame (the outbox hands the
/// link a frame only when it fits).
pub const TX_QUEUE: usize = 8192;
/// Baud divisor: the slowest the CMSDK UART accepts (QEMU refuses to send below 16).
const BAUD_DIVISOR: u32 = 16;

// Register offsets and bits (DDI 0479 table 4-8).
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTCLEAR: usize = 0x0c;
const BAUDDIV: usize = 0x10;
const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
const CTRL_TX_INT: u32 = 1 << 2;
const CTRL_RX_INT: u32 = 1 << 3;
const INT_TX: u32 = 1 << 0;
const INT_RX: u32 = 1 << 1;
/// Bytes moved per interrupt at most (the data register holds one; this bounds the loop).
const BYTES_PER_INTERRUPT: usize = 16;
/// Bytes copied per critical section at most by the main loop's `send` and `receive`: bounds
/// the time interrupts are masked to one copy of 64 bytes (a few hundred cycles) instead of
/// the queue's whole 8 KiB, so the other UART's bytes and the SysTick are never held long.
const BYTES_PER_CRITICAL_SECTION: usize = 64;

/// One of the board's UARTs used here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Port {
    /// UART0 at 0x4000_4000: the space link (RX IRQ 0, TX IRQ 1).
    SpaceLink,
    /// UART1 at 0x4000_5000: the device wire (RX IRQ 2, TX IRQ 3).
    DeviceWire,
}

impl Port {
    const fn base(self) -> usize {
        match self {
            Port::SpaceLink => 0x4000_4000,
            Port::DeviceWire => 0x4000_5000,
        }
    }

    const fn index(self) -> usize {
        match self {
            Port::SpaceLink => 0,
            Port::DeviceWire => 1,
        }
    }

    /// One of the register offsets of this module (`DATA` .. `BAUDDIV`) of this port.
    fn reg(self, offset: usize) -> Register {
        // SAFETY: `base` is UART0's or UART1's base in the AN386 map and the callers pass only
        // the register offsets above (DDI 0479 table 4-8), all below 0x14: device registers.
        unsafe { Register::at(self.base(), offset) }
    }
}

/// What one port's interrupts share with the main loop.
struct Buffers {
    rx: Deque<u8, RX_RING>,
    tx: Deque<u8, TX_QUEUE>,
    rx_dropped: u32,
}

impl Buffers {
    const fn new() -> Self {
        Self {
            rx: Deque::new(),
            tx: Deque::new(),
            rx_dropped: 0,
        }
    }
}

static BUFFERS: [Mutex<RefCell<Buffers>>; 2] = [
    Mutex::new(RefCell::new(Buffers::new())),
    Mutex::new(RefCell::new(Buffers::new())),
];

fn with_buffers<R>(port: Port, f: impl FnOnce(&mut Buffers) -> R) -> Option<R> {
    interrupt::free(|cs| {
        let cell = BUFFERS.get(port.index())?;
        let mut buffers = cell.borrow(cs).try_borrow_mut().ok()?;
        Some(f(&mut buffers))
    })
}

/// Enables the port's transmitter, receiver and both interrupts.
pub fn init(port: Port) {
    port.reg(BAUDDIV).write(BAUD_DIVISOR);
    port.reg(INTCLEAR).write(INT_TX | INT_RX);
    port.reg(CTRL)
        .write(CTRL_TX_EN | CTRL_RX_EN | CTRL_TX_INT | CTRL_RX_INT);
}

/// The RX interrupt: moves received bytes into the ring.
pub fn on_receive(port: Port) {
    port.reg(INTCLEAR).write(INT_RX);
    let _ = with_buffers(port, |b| {
        for _ in 0..BYTES_PER_INTERRUPT {
            if port.reg(STATE).read() & STATE_RX_FULL == 0 {
                break;
            }
            let byte = (port.reg(DATA).read() & 0xff) as u8;
            if b.rx.push_back(byte).is_err() {
                b.rx_dropped = b.rx_dropped.saturating_add(1);
            }
        }
    });
}

/// The TX interrupt: the last byte went out; sends the next one queued.
pub fn on_transmit(port: Port) {
    port.reg(INTCLEAR).write(INT_TX);
    let _ = with_buffers(port, |b| feed_transmitter(port, b));
}

fn feed_transmitter(port: Port, b: &mut Buffers) {
    for _ in 0..BYTES_PER_INTERRUPT {
        if port.reg(STATE).read() & STATE_TX_FULL != 0 {
            return;
        }
        match b.tx.pop_front() {
            Some(byte) => port.reg(DATA).write(u32::from(byte)),
            None => return,
        }
    }
}

/// Queues `bytes` for sending; returns how many fit (a prefix of `bytes`).
pub fn send(port: Port, bytes: &[u8]) -> usize {
    let mut taken = 0;
    // Bounded: one turn per BYTES_PER_CRITICAL_SECTION bytes of `bytes`.
    for chunk in bytes.chunks(BYTES_PER_CRITICAL_SECTION) {
        let queued = with_buffers(port, |b| {
            let mut n = 0;
            for &byte in chunk {
                if b.tx.push_back(byte).is_err() {
                    break;
                }
                n += 1;
            }
            feed_transmitter(port, b);
            n
        })
        .unwrap_or(0);
        taken += queued;
        if queued < chunk.len() {
            break;
        }
    }
    taken
}

/// Queues all of `bytes`, or nothing when the queue lacks room for them all; returns whether
/// it queued them. Only the main loop adds to the queue (the TX interrupt only takes from it),
/// so the room seen first cannot shrink before the bytes are in: a request is never cut short
/// on the wire, where its head would run into the next request's frame and spoil it.
pub fn send_all(port: Port, bytes: &[u8]) -> bool {
    writable(port) >= bytes.len() && send(port, bytes) == bytes.len()
}

/// Free room in the transmit queue, bytes.
pub fn writable(port: Port) -> usize {
    with_buffers(port, |b| TX_QUEUE - b.tx.len()).unwrap_or(0)
}

/// Moves received bytes into `buf`; returns how many.
pub fn receive(port: Port, buf: &mut [u8]) -> usize {
    let mut n = 0;
    // Bounded: one turn per BYTES_PER_CRITICAL_SECTION bytes of `buf`.
    for chunk in buf.chunks_mut(BYTES_PER_CRITICAL_SECTION) {
        let moved = with_buffers(port, |b| {
            let mut moved = 0;
            for slot in chunk.iter_mut() {
                match b.rx.pop_front() {
                    Some(byte) => {
                        *slot = byte;
                        moved += 1;
                    }
                    None => break,
                }
            }
            moved
        })
        .unwrap_or(0);
        n += moved;
        if moved < chunk.len() {
            break;
        }
    }
    n
}

/// Bytes the port's receive ring had no room for since boot (dropped by the RX interrupt).
pub fn rx_dropped(port: Port) -> u32 {
    with_buffers(port, |b| b.rx_dropped).unwrap_or(0)
}

/// Drops everything received so far (a stale answer after a timeout).
pub fn discard_received(port: Port) {
    let _ = with_buffers(port, |b| b.rx.clear());
}

/// The space link on UART0, as the `hal` link.
pub struct SpaceLink;

impl hal::ErrorType for SpaceLink {
    type Error = hal::ErrorKind;
}

impl hal::Link for SpaceLink {
    fn writable(&mut self) -> usize {
        writable(Port::SpaceLink)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<usize, hal::ErrorKind> {
        Ok(send(Port::SpaceLink, bytes))
    }

    fn read(&mut self, buf: &mut [u8]) -> Result<usize, hal::ErrorKind> {
        Ok(receive(Port::SpaceLink, buf))
    }
}
