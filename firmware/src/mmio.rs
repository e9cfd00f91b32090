//! Memory-mapped registers of the AN386 board (ARM AN386 / QEMU `mps2-an386` memory map): the
//! one place in the firmware that dereferences a raw address.

use core::ptr::{read_volatile, write_volatile};

/// A 32-bit device register at a fixed address of the AN386 map. Only the constants and
/// constructors of this crate's drivers make one, each from a documented base and offset.
#[derive(Debug, Clone, Copy)]
pub struct Register(usize);

impl Register {
    /// The register at `base + offset`.
    pub const fn at(base: usize, offset: usize) -> Self {
        Self(base + offset)
    }

    /// Reads the register.
    #[inline]
    pub fn read(self) -> u32 {
        // SAFETY: `self.0` is a word-aligned register address of an AN386 APB peripheral (UART,
        // timer, watchdog), built only from the board's memory map; a volatile read of it has no
        // effect on Rust-visible memory.
        unsafe { read_volatile(self.0 as *const u32) }
    }

    /// Writes the register.
    #[inline]
    pub fn write(self, value: u32) {
        // SAFETY: as for `read`; the peripherals' registers are not Rust objects, so the write
        // aliases nothing the compiler knows of.
        unsafe { write_volatile(self.0 as *mut u32, value) }
    }
}
