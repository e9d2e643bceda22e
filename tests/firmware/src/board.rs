//! Counters and exit of the QEMU board.
//!
//! **Instructions.** QEMU does not model cycles (DWT.CYCCNT reads 0). With `-icount shift=0`
//! virtual time advances 1 ns per guest instruction, and SysTick clocked from the MPS2 core
//! clock (25 MHz) ticks once per 40 ns, so one SysTick tick is [`INSTRUCTIONS_PER_TICK`]
//! instructions. SysTick is a 24-bit down-counter: [`Counter`] runs it free from `0xFF_FFFF`
//! and counts the wraps in the SysTick exception, so spans of any length are measured (the
//! resolution is one tick, 40 instructions). Without `-icount`, SysTick follows host time and
//! the numbers mean nothing; `run-qemu.sh` always passes it.
//!
//! **Stack.** cortex-m-rt's `paint-stack` fills the stack area (from `_stack_end`, the end of
//! `.uninit`, up to `_stack_start`, the top of RAM) with [`cortex_m_rt::STACK_PAINT_VALUE`]
//! before `main`; [`stack_high_water`] scans up from the bottom for the first word that was
//! overwritten.

use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::exception;
use cortex_m_semihosting::debug;

/// Guest instructions per SysTick tick under `-icount shift=0` on MPS2 (25 MHz SYSCLK).
pub const INSTRUCTIONS_PER_TICK: u64 = 40;

const RELOAD: u32 = 0x00FF_FFFF;

static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// The free-running SysTick as a 64-bit tick counter.
pub struct Counter {
    syst: SYST,
}

impl Counter {
    /// Starts SysTick on the core clock, reload `0xFF_FFFF`, wrap interrupt on.
    pub fn start(mut syst: SYST) -> Self {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        // The first reload happens on the first tick; until then VAL reads 0.
        while SYST::get_current() == 0 {}
        Counter { syst }
    }

    /// Ticks since [`Counter::start`].
    pub fn ticks(&self) -> u64 {
        loop {
            let before = WRAPS.load(Ordering::Relaxed);
            let current = SYST::get_current();
            let after = WRAPS.load(Ordering::Relaxed);
            if before == after {
                let period = u64::from(RELOAD) + 1;
                // VAL counts RELOAD..=0, and the wrap exception fires on the step to 0: at 0
                // the wrap of this period is already counted.
                return if current == 0 {
                    (u64::from(before) * period).saturating_sub(1)
                } else {
                    u64::from(before) * period + u64::from(RELOAD - current.min(RELOAD))
                };
            }
        }
    }

    /// Instructions since [`Counter::start`] (ticks x [`INSTRUCTIONS_PER_TICK`]).
    pub fn instructions(&self) -> u64 {
        self.ticks() * INSTRUCTIONS_PER_TICK
    }

    /// Gives SysTick back.
    pub fn free(self) -> SYST {
        self.syst
    }
}

extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

/// `(high-water mark, stack area)` in bytes: how much of the stack area (top of RAM down to
/// the end of `.uninit`) has been written since reset.
pub fn stack_high_water() -> (usize, usize) {
    let paint = cortex_m_rt::STACK_PAINT_VALUE;
    // The two linker symbols bound the stack area, which is always mapped RAM.
    let (bottom, top) = (
        core::ptr::addr_of!(_stack_end) as usize,
        core::ptr::addr_of!(_stack_start) as usize,
    );
    let mut p = bottom;
    while p < top {
        // SAFETY: `p` is 4-aligned (cortex-m-rt asserts it for both symbols) and in the area.
        let w = unsafe { core::ptr::read_volatile(p as *const u32) };
        if w != paint {
            break;
        }
        p += 4;
    }
    (top - p, top - bottom)
}

/// Paints the unused part of the stack area again (from `_stack_end` up to 256 bytes below
/// the current stack pointer), so that a later [`stack_high_water`] measures only what runs
/// after this call (plus what already ran above the current stack pointer).
pub fn repaint_stack() {
    let bottom = core::ptr::addr_of!(_stack_end) as usize;
    let sp = cortex_m::register::msp::read() as usize;
    let top = sp.saturating_sub(256) & !3;
    let mut p = bottom;
    while p < top {
        // SAFETY: [bottom, top) lies below the stack pointer inside the stack area: no live
        // data is there (an exception taken meanwhile pushes below `sp`, and what it writes is
        // real stack use). `p` is 4-aligned.
        unsafe { core::ptr::write_volatile(p as *mut u32, cortex_m_rt::STACK_PAINT_VALUE) };
        p += 4;
    }
}

/// Leaves QEMU with exit code 0 (`true`) or 1.
pub fn exit(success: bool) -> ! {
    debug::exit(if success {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::bkpt();
    }
}
