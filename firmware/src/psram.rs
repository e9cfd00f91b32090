//! The image buffers in the board's 16 MB PSRAM (memory.x's `.psram`): the lander's frame
//! scratch and the mass memory's bytes, each handed out once.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, Ordering};

/// Largest frame side the scratch holds (the paper's 1024² sensor).
pub const MAX_FRAME_SIDE: usize = 1024;
/// Pixels of the scratch: two full frames, so that both cameras expose at the same instant
/// (`capture_pair`).
pub const SCRATCH_PIXELS: usize = 2 * MAX_FRAME_SIDE * MAX_FRAME_SIDE;
/// Bytes of mass memory: what is left of the PSRAM after the 4 MB scratch, less 1 MB spare.
pub const MASS_MEMORY_BYTES: usize = 11 * 1024 * 1024;

/// The storage of a buffer in PSRAM. Private to this module: only its [`PsramBuffer`] reaches it.
struct Storage<T>(UnsafeCell<T>);

// SAFETY: the storage is reached only through its one `PsramBuffer`, which hands out a single
// `&'static mut` (see there); no shared reference to the contents ever exists.
unsafe impl<T> Sync for Storage<T> {}

/// A buffer in PSRAM, handed out once as `&'static mut` by [`take`](Self::take). It lives in
/// `.bss` (its flag is zeroed at every boot) and points at its storage in `.psram`, which keeps
/// its contents across a board reset and so cannot hold the flag. Each storage has exactly one
/// `PsramBuffer` (the statics below), so one flag guards it.
pub struct PsramBuffer<T: 'static> {
    taken: AtomicBool,
    storage: &'static Storage<T>,
}

impl<T> PsramBuffer<T> {
    const fn new(storage: &'static Storage<T>) -> Self {
        Self {
            taken: AtomicBool::new(false),
            storage,
        }
    }

    /// The buffer, the first time; `None` after.
    pub fn take(&self) -> Option<&'static mut T> {
        if self.taken.swap(true, Ordering::AcqRel) {
            return None;
        }
        // SAFETY: this buffer is the only one pointing at its storage (the storage statics are
        // private and each is named by one buffer below) and its flag was false, so this is the
        // only reference to the contents ever made.
        Some(unsafe { &mut *self.storage.0.get() })
    }
}

#[unsafe(link_section = ".psram")]
static SCRATCH_STORAGE: Storage<[u16; SCRATCH_PIXELS]> =
    Storage(UnsafeCell::new([0; SCRATCH_PIXELS]));
#[unsafe(link_section = ".psram")]
static MASS_MEMORY_STORAGE: Storage<[u8; MASS_MEMORY_BYTES]> =
    Storage(UnsafeCell::new([0; MASS_MEMORY_BYTES]));

/// The lander's frame scratch.
pub static SCRATCH: PsramBuffer<[u16; SCRATCH_PIXELS]> = PsramBuffer::new(&SCRATCH_STORAGE);
/// The mass memory's bytes.
pub static MASS_MEMORY: PsramBuffer<[u8; MASS_MEMORY_BYTES]> =
    PsramBuffer::new(&MASS_MEMORY_STORAGE);
