//! Memory-mapped registers of the AN386 board (ARM AN386 / QEMU `mps2-an386` memory map): the
//! one place in the firmware that dereferences a raw address.

use core::ptr::{read_volatile, write_volatile};

/// A 32-bit device register at a fixed address of the AN386 map. Making one is `unsafe` (its
/// reads and writes are not), so safe code cannot point one at a Rust object: each driver makes
/// its registers once, from a documented base and offset, in a `// SAFETY:` block.
#[derive(Debug, Clone, Copy)]
pub struct Register(usize);

impl Register {
    /// The register at `base + offset`.
    ///
    /// # Safety
    ///
    /// `base + offset` must be the word-aligned address of a memory-mapped register of the
    /// AN386 board (or of the Cortex-M4's system control space) whose reads and writes touch no
    /// memory that Rust code uses: a device register, not RAM.
    pub const unsafe fn at(base: usize, offset: usize) -> Self {
        Self(base + offset)
    }

    /// Reads the register.
    #[inline]
    pub fn read(self) -> u32 {
        // SAFETY: `self.0` is a word-aligned device register address (the contract of `at`, the
        // only constructor); a volatile read of it has no effect on Rust-visible memory.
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
