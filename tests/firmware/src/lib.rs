//! Board support of the yopo firmware images on QEMU's MPS2 AN500 (Cortex-M7): the
//! instruction counter (SysTick under `-icount shift=0`), the stack high-water mark, the exit
//! code through semihosting and the panic handler. The binaries are `src/main.rs` (golden
//! plans and budgets) and `src/bin/*.rs`.
//!
//! Memory layout and budgets: `memory-an500.x` and `docs/INTEGRATION.md`.
#![no_std]

pub mod board;
pub mod golden;
pub mod host_file;
pub mod uart;

use cortex_m_semihosting::{debug, hprintln};

/// A panic is a failed run: print it and leave QEMU with exit code 1.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    hprintln!("PANIC: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
