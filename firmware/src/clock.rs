//! Mission time from the CMSDK APB timer 0 (ARM DDI 0479, section 4.2) counting down from
//! 2³² − 1 at the 25 MHz peripheral clock. It wraps every 172 s and [`now`] counts the wraps,
//! so it must be read at least that often: every poll and every device wait reads it, and the
//! watchdog resets a poll that takes longer.

use core::cell::RefCell;

use cortex_m::interrupt::{self, Mutex};

use crate::mmio::Register;

/// Peripheral clock of the AN386 board, Hz (QEMU's `SYSCLK_FRQ`).
pub const PCLK_HZ: u32 = 25_000_000;
/// Timer ticks per microsecond.
const TICKS_PER_US: u64 = (PCLK_HZ / 1_000_000) as u64;

const TIMER0: usize = 0x4000_0000;
const CTRL: usize = 0x00;
const VALUE: usize = 0x04;
const RELOAD: usize = 0x08;
const CTRL_ENABLE: u32 = 1 << 0;
// SAFETY (all three): timer 0's control, value and reload registers (AN386 map: CMSDK timer 0
// at 0x4000_0000; DDI 0479 section 4.2), device registers, not RAM.
const TIMER_CTRL: Register = unsafe { Register::at(TIMER0, CTRL) };
const TIMER_VALUE: Register = unsafe { Register::at(TIMER0, VALUE) };
const TIMER_RELOAD: Register = unsafe { Register::at(TIMER0, RELOAD) };

/// The wrap count of the timer.
struct Ticks {
    last_value: u32,
    total: u64,
}

static TICKS: Mutex<RefCell<Ticks>> = Mutex::new(RefCell::new(Ticks {
    last_value: u32::MAX,
    total: 0,
}));

/// Starts timer 0 free-running; mission time zero is now.
pub fn start() {
    TIMER_CTRL.write(0);
    TIMER_RELOAD.write(u32::MAX);
    TIMER_VALUE.write(u32::MAX);
    TIMER_CTRL.write(CTRL_ENABLE);
}

/// Ticks of the 25 MHz clock since [`start`].
pub fn ticks() -> u64 {
    interrupt::free(|cs| {
        let Ok(mut t) = TICKS.borrow(cs).try_borrow_mut() else {
            return 0;
        };
        let value = TIMER_VALUE.read();
        // The timer counts down; a wrap shows as a value above the last one.
        t.total = t
            .total
            .wrapping_add(u64::from(t.last_value.wrapping_sub(value)));
        t.last_value = value;
        t.total
    })
}

/// Mission time now.
pub fn now() -> hal::Instant {
    hal::Instant::from_micros(ticks() / TICKS_PER_US)
}
