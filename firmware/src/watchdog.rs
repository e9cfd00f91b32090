//! The CMSDK APB watchdog (ARM DDI 0479, section 4.4), which QEMU's AN386 wires to the NMI and
//! to a system reset: the first expiry raises the NMI, a second one without a feed resets the
//! board. Fed once per poll, so a poll that hangs resets the board within two periods.

use crate::clock::PCLK_HZ;
use crate::mmio::Register;

/// One watchdog period, seconds: longer than the longest device wait (a full-frame capture,
/// [`crate::devices::CAPTURE_TIMEOUT_US`]) so that a slow but answering device never resets
/// the board. The launcher may shorten it (`watchdog_s=N`, see `provision`) for a test.
pub const PERIOD_S: u32 = 40;

const WATCHDOG: usize = 0x4000_8000;
const LOAD: usize = 0x000;
const CTRL: usize = 0x008;
const INTCLR: usize = 0x00c;
const LOCK: usize = 0xc00;
const UNLOCK_KEY: u32 = 0x1acc_e551;
const CTRL_INTEN: u32 = 1 << 0;
const CTRL_RESEN: u32 = 1 << 1;
// SAFETY (all four): the watchdog's load, control, interrupt-clear and lock registers (AN386
// map: CMSDK watchdog at 0x4000_8000; DDI 0479 section 4.4), device registers, not RAM.
const WDOG_LOAD: Register = unsafe { Register::at(WATCHDOG, LOAD) };
const WDOG_CTRL: Register = unsafe { Register::at(WATCHDOG, CTRL) };
const WDOG_INTCLR: Register = unsafe { Register::at(WATCHDOG, INTCLR) };
const WDOG_LOCK: Register = unsafe { Register::at(WATCHDOG, LOCK) };

/// The armed watchdog.
pub struct Watchdog;

impl Watchdog {
    /// Arms the watchdog with a period of `period_s` seconds.
    pub fn arm(period_s: u32) -> Self {
        WDOG_LOCK.write(UNLOCK_KEY);
        WDOG_LOAD.write(PCLK_HZ.saturating_mul(period_s));
        WDOG_CTRL.write(CTRL_INTEN | CTRL_RESEN);
        WDOG_LOCK.write(0);
        Self
    }

    /// Feeds the watchdog: clears a pending first expiry and restarts the period.
    pub fn feed(&mut self) {
        feed();
    }
}

/// Feeds the watchdog from a wait that is bounded by its own deadline (the device bus).
pub fn feed() {
    WDOG_LOCK.write(UNLOCK_KEY);
    WDOG_INTCLR.write(1);
    WDOG_LOCK.write(0);
}
