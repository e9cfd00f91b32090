//! The image buffers in the board's 16 MB PSRAM (memory.x's `.psram`): the lander's frame
//! scratch and the mass memory's bytes, each a static handed out once.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, Ordering};

/// Largest frame side the scratch holds (the paper's 1024² sensor).
pub const MAX_FRAME_SIDE: usize = 1024;
/// Pixels of the scratch: two full frames, so that both cameras expose at the same instant
/// (`capture_pair`).
pub const SCRATCH_PIXELS: usize = 2 * MAX_FRAME_SIDE * MAX_FRAME_SIDE;
/// Bytes of mass memory: what is left of the PSRAM after the 4 MB scratch, less 1 MB spare.
pub const MASS_MEMORY_BYTES: usize = 11 * 1024 * 1024;

/// A buffer in PSRAM, handed out once as `&'static mut` by [`take`](Self::take). The flag that
/// says whether it was taken lives in `.bss` (zeroed at every boot), not beside the buffer: the
/// PSRAM keeps its contents across a board reset.
pub struct PsramBuffer<T> {
    value: UnsafeCell<T>,
}

// SAFETY: the value is reachable only through the one `&'static mut` that `take` returns,
// guarded by its atomic flag; no shared reference to it ever exists.
unsafe impl<T> Sync for PsramBuffer<T> {}

impl<T> PsramBuffer<T> {
    /// A buffer (its initial value is what the PSRAM holds: the section is not loaded).
    pub const fn new(value: T) -> Self {
        Self {
            value: UnsafeCell::new(value),
        }
    }

    /// The buffer, the first time `taken` is seen false; `None` after.
    #[allow(clippy::mut_from_ref)] // a cell: the flag makes the one `&mut` unique
    pub fn take(&'static self, taken: &'static AtomicBool) -> Option<&'static mut T> {
        if taken.swap(true, Ordering::AcqRel) {
            return None;
        }
        // SAFETY: each buffer has one flag (the statics below pair them) and the flag was
        // false, so this is the only reference ever made (see `Sync`).
        Some(unsafe { &mut *self.value.get() })
    }
}

/// Whether [`SCRATCH`] was taken.
pub static SCRATCH_TAKEN: AtomicBool = AtomicBool::new(false);
/// The lander's frame scratch.
#[unsafe(link_section = ".psram")]
pub static SCRATCH: PsramBuffer<[u16; SCRATCH_PIXELS]> = PsramBuffer::new([0; SCRATCH_PIXELS]);

/// Whether [`MASS_MEMORY`] was taken.
pub static MASS_MEMORY_TAKEN: AtomicBool = AtomicBool::new(false);
/// The mass memory's bytes.
#[unsafe(link_section = ".psram")]
pub static MASS_MEMORY: PsramBuffer<[u8; MASS_MEMORY_BYTES]> =
    PsramBuffer::new([0; MASS_MEMORY_BYTES]);
