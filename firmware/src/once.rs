//! A static filled once at boot and handed out once as `&'static mut`: the device bus and the
//! `Lander`.
//!
//! Unlike `cortex_m::singleton!`, the value is built with interrupts enabled: the `Lander` reads
//! its record store over the device wire while it boots, and the wire's answers arrive by the
//! UART1 receive interrupt. (Built inside `singleton!`'s critical section, every one of those
//! reads timed out: the board took 8.2 s to boot, and restored nothing.)

use core::cell::UnsafeCell;
use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, Ordering};

/// A value in `.bss`, made once by [`init`](Self::init).
pub struct Once<T> {
    taken: AtomicBool,
    /// Uninitialised until `init` (not an `Option`: `None` of a large `T` is not all zeros, so
    /// the cell would go to `.data` and cost its size in flash; measured 36.8 KB for the
    /// `Lander`).
    value: UnsafeCell<MaybeUninit<T>>,
}

// SAFETY: `init` makes the one reference to the value after winning the atomic flag; no other
// path reaches the cell, so no two references to the value ever exist, whatever the thread or
// interrupt that calls it. `T: Send` because the value may be built in one context and used
// in another.
unsafe impl<T: Send> Sync for Once<T> {}

impl<T> Once<T> {
    /// An empty cell.
    pub const fn new() -> Self {
        Self {
            taken: AtomicBool::new(false),
            value: UnsafeCell::new(MaybeUninit::uninit()),
        }
    }

    /// The first call stores `make()` and returns the one reference to it; every later call
    /// returns `None` without calling `make`. `make` runs with interrupts as they are.
    #[allow(clippy::mut_from_ref)] // a cell: the flag makes the one `&mut` unique
    pub fn init(&'static self, make: impl FnOnce() -> T) -> Option<&'static mut T> {
        if self.taken.swap(true, Ordering::AcqRel) {
            return None;
        }
        // SAFETY: the flag was false and is now true, so this is the only reference to the
        // cell's contents ever made (see `Sync`); `write` initialises it before it is returned.
        let slot = unsafe { &mut *self.value.get() };
        Some(slot.write(make()))
    }
}
