//! What the board measures of itself (issue 15, item 5): the length of each poll by the mode
//! the lander was in, with the time spent waiting for device answers kept apart (the compute a
//! poll costs is the rest), and the stack's high-water mark (cortex-m-rt paints the stack with
//! `0xcccc_cccc` at reset; the first word from the bottom that is not paint is the deepest the
//! stack has been). Logged every [`REPORT_PERIOD_TICKS`] by semihosting.
//!
//! The stack region is what the statics leave of the 4 MB SRAM (about 1 M words), so the paint
//! is scanned [`SCAN_WORDS_PER_POLL`] words a poll ([`StackScan`]), never all at once: a whole
//! scan in one report stalled that poll by about a million word reads.
//!
//! Under QEMU's `-icount shift=0` one timer tick (40 ns) is 40 guest instructions, so the
//! figures read as instruction counts as well as times.

use core::ptr::{addr_of, read_volatile};

use protocol::Mode;

use crate::clock::PCLK_HZ;

/// Ticks between two reports (10 s of board time).
pub const REPORT_PERIOD_TICKS: u64 = 10 * PCLK_HZ as u64;
/// Modes told apart (indices of `lander::mode_code`).
const MODES: usize = 8;
/// The row of polls that made a capture (whatever the mode), after the modes' rows.
const CAPTURE_ROW: usize = MODES;
/// The paint cortex-m-rt fills the stack with.
const PAINT: u32 = 0xcccc_cccc;
/// Stack words the high-water scan reads per poll (a full pass over the ~1 M-word region takes
/// about a thousand polls, one second at the 1 kHz idle rate).
pub const SCAN_WORDS_PER_POLL: usize = 1024;

unsafe extern "C" {
    /// Bottom of the stack region (end of the statics), from memory.x.
    static _stack_end: u32;
    /// Top of the stack (initial SP), from cortex-m-rt's link.x.
    static _stack_start: u32;
}

/// Per-mode poll figures, in timer ticks.
#[derive(Debug, Clone, Copy, Default)]
struct ModePolls {
    polls: u64,
    longest: u64,
    longest_compute: u64,
    compute: u64,
}

/// The poll meter.
pub struct PollMeter {
    modes: [ModePolls; MODES + 1],
    next_report: u64,
    stack: StackScan,
}

impl PollMeter {
    /// A meter with nothing recorded.
    pub const fn new() -> Self {
        Self {
            modes: [ModePolls {
                polls: 0,
                longest: 0,
                longest_compute: 0,
                compute: 0,
            }; MODES + 1],
            next_report: REPORT_PERIOD_TICKS,
            stack: StackScan::new(),
        }
    }

    /// Records one poll made in `mode` that took `ticks`, `waiting` of them for devices; a
    /// poll that `captured` is counted in its own row (`capture`), not its mode's.
    pub fn record(&mut self, mode: Mode, ticks: u64, waiting: u64, captured: bool) {
        let index = if captured {
            CAPTURE_ROW
        } else {
            lander::mode_code(mode) as usize
        };
        let Some(m) = self.modes.get_mut(index) else {
            return;
        };
        let compute = ticks.saturating_sub(waiting);
        m.polls = m.polls.saturating_add(1);
        m.longest = m.longest.max(ticks);
        m.longest_compute = m.longest_compute.max(compute);
        m.compute = m.compute.saturating_add(compute);
    }

    /// Logs the figures when a report is due at `now` (ticks); advances the stack scan.
    pub fn report_if_due(&mut self, now: u64) {
        self.stack.step();
        if now < self.next_report {
            return;
        }
        self.next_report = now.saturating_add(REPORT_PERIOD_TICKS);
        for (index, m) in self.modes.iter().enumerate().filter(|(_, m)| m.polls > 0) {
            let row = if index == CAPTURE_ROW {
                "capture"
            } else {
                "mode"
            };
            crate::log_line(format_args!(
                "meter: {row} {index} polls {} longest {} ticks, longest compute {} ticks, mean compute {} ticks",
                m.polls,
                m.longest,
                m.longest_compute,
                m.compute / m.polls
            ));
        }
        crate::log_line(format_args!(
            "meter: receive bytes dropped (ring full): space link {}, device wire {}",
            crate::uart::rx_dropped(crate::uart::Port::SpaceLink),
            crate::uart::rx_dropped(crate::uart::Port::DeviceWire)
        ));
        crate::log_line(format_args!(
            "meter: stack high-water {} bytes of {} (scan passes {})",
            self.stack.high_water(),
            stack_size(),
            self.stack.passes
        ));
    }
}

fn stack_bounds() -> (usize, usize) {
    (
        addr_of!(_stack_end) as usize,
        addr_of!(_stack_start) as usize,
    )
}

/// Bytes of the stack region.
pub fn stack_size() -> usize {
    let (bottom, top) = stack_bounds();
    top.saturating_sub(bottom)
}

/// The stack's high-water mark, found a bounded number of words at a time: a cursor walks up
/// from the bottom of the region while the words are paint; a word that is not paint below the
/// mark found so far is the new mark, and the walk starts again from the bottom (the stack
/// only ever grows down into the paint, so a pass that reaches the mark has seen it all).
pub struct StackScan {
    /// Next word to read.
    cursor: usize,
    /// The lowest word found not painted (the top of the region until one is).
    mark: usize,
    /// Passes completed (the figure is at most one pass old).
    pub passes: u32,
}

impl StackScan {
    /// A scan that has seen nothing yet.
    pub const fn new() -> Self {
        Self {
            cursor: 0,
            mark: usize::MAX,
            passes: 0,
        }
    }

    /// Reads up to [`SCAN_WORDS_PER_POLL`] words.
    pub fn step(&mut self) {
        let (bottom, top) = stack_bounds();
        let bottom = (bottom + 3) & !3;
        let mark = self.mark.min(top);
        if self.cursor < bottom || self.cursor >= mark {
            self.cursor = bottom;
        }
        for _ in 0..SCAN_WORDS_PER_POLL {
            if self.cursor >= mark {
                self.passes = self.passes.saturating_add(1);
                self.cursor = bottom;
                return;
            }
            // SAFETY: `cursor` is a word-aligned address inside the stack region (between the
            // linker's `_stack_end` and `_stack_start`, below `mark` <= `_stack_start`), which is
            // RAM painted at reset or written by the stack since: initialised memory; a
            // volatile read of it changes nothing.
            let word = unsafe { read_volatile(self.cursor as *const u32) };
            if word != PAINT {
                self.mark = self.cursor;
                self.passes = self.passes.saturating_add(1);
                self.cursor = bottom;
                return;
            }
            self.cursor += 4;
        }
    }

    /// The deepest the stack has been as far as the scan has seen, bytes.
    pub fn high_water(&self) -> usize {
        let (_, top) = stack_bounds();
        top.saturating_sub(self.mark.min(top))
    }
}
