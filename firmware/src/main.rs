//! The ROBUST lander firmware on QEMU's `mps2-an386` board (Cortex-M4F), issue 15.
//!
//! Boot: start the clock (CMSDK timer 0), the UARTs (UART0: space link, UART1: device wire) and
//! their interrupts, arm the watchdog, read the telecommand key from the provisioning source
//! (the semihosting command line's `key=PATH`), ask the device server for the devices'
//! properties, stop every mechanism, then build the [`Lander`] in a static over the PSRAM
//! scratch and mass memory, and report the board in a second boot event. Then poll forever:
//! feed the watchdog, read the clock, [`Lander::poll`], sleep until the next interrupt or
//! SysTick (1 kHz).
//!
//! A panic logs its message by semihosting and resets the board; so does a hard fault. The
//! watchdog resets a poll that hangs (the `hang-in-poll` feature builds one to test that).
#![no_std]
#![no_main]

mod clock;
mod devices;
mod mass_memory;
mod meter;
mod mmio;
mod nv_memory;
mod once;
mod provision;
mod psram;
mod semihost;
mod uart;
mod watchdog;

use core::cell::RefCell;
use core::fmt::Write as _;

use cortex_m::peripheral::{NVIC, SCB, syst::SystClkSource};
use cortex_m_rt::{ExceptionFrame, entry, exception};
use hal::{Hardware, PanTiltUnit, RoverDrive, RoverLeds};
use lander::{Lander, LanderConfig};
use protocol::EventValue;

use crate::devices::{
    BoardCamera, BoardDrive, BoardLeds, BoardPanTilt, BoardTether, DeviceBus, describe,
};
use crate::mass_memory::PsramMemory;
use crate::nv_memory::BoardNvMemory;
use crate::once::Once;
use crate::uart::{Port, SpaceLink};
use crate::watchdog::Watchdog;

/// The board's identity in its boot event: "AN38" (the AN386 image), so the ground can tell the
/// firmware from the host-linked lander.
pub const BOARD_ID: u32 = u32::from_be_bytes(*b"AN38");
/// Firmware build number reported at boot.
pub const FIRMWARE_VERSION: u32 = 1;
/// Attempts to reach the device server at boot, one per [`devices::CONTROL_TIMEOUT_US`].
const DESCRIBE_ATTEMPTS: u32 = 30;
/// Image rows compressed per poll on this board. With the host default (32) the longest survey
/// poll other than the capture was 10.6 M instructions at 1024² (106 ms at 100 MHz, QEMU
/// `-icount`); with 5 it is 3.6 M (36 ms), of which about 2.4 M do not scale with the rows and
/// are not yet accounted for (BENCHMARKS.md, "Lander firmware on the emulated board").
const ROWS_PER_POLL: usize = 5;
/// SysTick reload for a 1 kHz wake-up at the 25 MHz core clock.
const SYSTICK_RELOAD: u32 = clock::PCLK_HZ / 1000 - 1;
/// Coprocessor access control register (ARMv7-M ARM B3.2.20): CP10/CP11 full access = FPU on.
// SAFETY: CPACR is a register of the Cortex-M4's system control space, not RAM.
const CPACR: mmio::Register = unsafe { mmio::Register::at(0xe000_ed88, 0) };

/// External interrupts of the AN386 used here (QEMU `mps2.c`: UART n RX = 2n, TX = 2n + 1).
#[derive(Debug, Clone, Copy)]
enum Irq {
    Uart0Rx = 0,
    Uart0Tx = 1,
    Uart1Rx = 2,
    Uart1Tx = 3,
}

// SAFETY: each value is an external interrupt number the AN386 has (0..=3 < 32).
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        self as u16
    }
}

/// The device bus, shared by the device drivers (a `RefCell`: used from the main loop only).
static DEVICE_BUS: Once<RefCell<DeviceBus>> = Once::new();
/// The lander.
static LANDER: Once<Lander<'static>> = Once::new();

#[entry]
fn main() -> ! {
    let fpu_access = CPACR.read();
    clock::start();
    uart::init(Port::SpaceLink);
    uart::init(Port::DeviceWire);
    for irq in [Irq::Uart0Rx, Irq::Uart0Tx, Irq::Uart1Rx, Irq::Uart1Tx] {
        // SAFETY: the handlers (DefaultHandler) only touch the UART buffers through critical
        // sections, so unmasking cannot break a critical section of the main loop.
        unsafe { NVIC::unmask(irq) };
    }
    let mut watchdog = Watchdog::arm(provision::watchdog_period_s());
    let Some(mut core) = cortex_m::Peripherals::take() else {
        halt("boot: core peripherals taken twice", &mut watchdog)
    };
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(SYSTICK_RELOAD);
    core.SYST.clear_current();
    core.SYST.enable_counter();
    core.SYST.enable_interrupt();

    let key = match provision::telecommand_key() {
        Ok(key) => key,
        Err(e) => halt(e.message(), &mut watchdog),
    };
    let Some(bus) = DEVICE_BUS.init(|| RefCell::new(DeviceBus::new())) else {
        halt("boot: device bus taken twice", &mut watchdog)
    };
    let bus: &'static RefCell<DeviceBus> = bus;
    let mut description = None;
    for _ in 0..DESCRIBE_ATTEMPTS {
        watchdog.feed();
        if let Ok(d) = describe(bus) {
            description = Some(d);
            break;
        }
    }
    let Some(description) = description else {
        halt(
            "boot: the device server does not answer on UART1",
            &mut watchdog,
        )
    };
    let (Some(scratch), Some(bytes)) = (psram::SCRATCH.take(), psram::MASS_MEMORY.take()) else {
        halt("boot: PSRAM buffers taken twice", &mut watchdog)
    };
    let mut hw = Hardware::new(
        BoardPanTilt { bus, description },
        BoardCamera { bus, description },
        BoardLeds { bus, description },
        BoardDrive { bus },
        BoardTether { bus, description },
        PsramMemory::new(bytes),
        BoardNvMemory { bus },
        SpaceLink,
    );
    // Whatever moved before the reset stops first (issue 15, item 4), whatever the devices
    // describe.
    let _ = hw.drive.stop();
    let _ = hw.pan_tilt.stop();
    let _ = hw.leds.all_off();
    // Then a description the board cannot serve (a sensor larger than the scratch, ranges
    // that are not finite) stops the boot here, with its reason in the log.
    if let Err(reason) = devices::check_description(&description) {
        halt(reason, &mut watchdog)
    }

    let Ok(layout) = lander::config::default_layout() else {
        halt("boot: the default LED layout is invalid", &mut watchdog)
    };
    let mut config = LanderConfig::new(layout);
    config.rows_per_poll = ROWS_PER_POLL;
    if let Some(ms) = provision::housekeeping_period_ms() {
        config.housekeeping_period = hal::Duration::from_millis(u64::from(ms));
    }
    // Two frames (a pair exposed at once) of the sensor's size.
    let pair = 2 * description.format().pixels();
    let scratch: &'static mut [u16] = scratch
        .get_mut(..pair.min(psram::SCRATCH_PIXELS))
        .unwrap_or_default();
    // Built with interrupts on: the lander reads its record store over the device wire.
    let Some(lander) = LANDER.init(|| Lander::boot(config, key, scratch, &mut hw, clock::now()))
    else {
        halt("boot: lander built twice", &mut watchdog)
    };
    let boot_us = clock::now().micros;
    lander.report_board(&[
        EventValue::U32(BOARD_ID),
        EventValue::U32(FIRMWARE_VERSION),
        EventValue::U32(fpu_access),
        EventValue::U32(u32::try_from(boot_us).unwrap_or(u32::MAX)),
    ]);
    log_line(format_args!(
        "lander firmware {FIRMWARE_VERSION} booted in {boot_us} us: camera {}x{}, fpu access {fpu_access:#x}",
        description.width, description.height
    ));

    let mut meter = meter::PollMeter::new();
    let waited = || {
        bus.try_borrow()
            .map_or((0, 0), |b| (b.stats.wait_ticks, b.stats.captures))
    };
    loop {
        watchdog.feed();
        #[cfg(feature = "hang-in-poll")]
        hang_in_poll();
        let (start, waited_before) = (clock::ticks(), waited());
        lander.poll(&mut hw, clock::now());
        let end = clock::ticks();
        let waited_after = waited();
        meter.record(
            lander.mode(),
            end.saturating_sub(start),
            waited_after.0.saturating_sub(waited_before.0),
            waited_after.1 != waited_before.1,
        );
        meter.report_if_due(end);
        cortex_m::asm::wfi();
    }
}

/// The deliberately hung poll of the `hang-in-poll` build: 2⁶⁴ no-ops (never returns in
/// practice; the watchdog resets the board).
#[cfg(feature = "hang-in-poll")]
fn hang_in_poll() {
    let mut spins = 0u64;
    while spins < u64::MAX {
        spins += 1;
        cortex_m::asm::nop();
    }
}

/// Logs `message` and stays put without commanding anything, fed by nobody: the watchdog resets
/// the board and boot is tried again.
fn halt(message: &str, _watchdog: &mut Watchdog) -> ! {
    semihost::log(message);
    semihost::log("\n");
    loop {
        cortex_m::asm::wfi();
    }
}

/// One formatted line to the board log (semihosting).
fn log_line(args: core::fmt::Arguments<'_>) {
    let mut line: heapless::String<200> = heapless::String::new();
    let _ = line.write_fmt(args);
    let _ = line.push('\n');
    semihost::log(&line);
}

// SAFETY (cortex-m-rt's contract for `DefaultHandler`): it is entered only by the hardware, for
// the interrupts unmasked above and the NMI, and touches shared state only in critical sections.
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    match irqn {
        0 => uart::on_receive(Port::SpaceLink),
        1 => uart::on_transmit(Port::SpaceLink),
        2 => uart::on_receive(Port::DeviceWire),
        3 => uart::on_transmit(Port::DeviceWire),
        // The watchdog's first expiry: a poll is hung. Say so; the second expiry resets.
        -14 => semihost::log("watchdog: a poll has not finished in one period\n"),
        _ => {}
    }
}

#[exception]
fn SysTick() {}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    log_line(format_args!(
        "hard fault at pc {:#010x}; resetting",
        frame.pc()
    ));
    SCB::sys_reset()
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    cortex_m::interrupt::disable();
    log_line(format_args!("panic: {info}; resetting"));
    SCB::sys_reset()
}
