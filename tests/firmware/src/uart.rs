//! The MPS2 board's CMSDK APB UARTs as `embedded-io` byte streams.
//!
//! The Cortex-M System Design Kit APB UART (Arm DDI 0479C, as QEMU models it) has one byte of
//! buffer each way and five registers:
//!
//! | offset | register | bits used here |
//! |---|---|---|
//! | `0x00` | `DATA` | a write sends a byte, a read takes the received one |
//! | `0x04` | `STATE` | 0 `TXFULL`, 1 `RXFULL`, 2 and 3 overruns (write 1 to clear) |
//! | `0x08` | `CTRL` | 0 TX enable, 1 RX enable |
//! | `0x10` | `BAUDDIV` | core clock / baud rate, at least 16 |
//!
//! The AN500 image maps UART0 at [`UART0`] (UART1..UART4 follow at `0x1000` steps); QEMU
//! connects its first `-serial` option to it. The driver polls: [`Uart::read`] waits for the first byte and
//! then takes only what has already arrived, so a caller that reads in chunks never waits for
//! bytes that are not coming; [`Uart::write`] waits for room byte by byte. An overrun (a byte
//! that arrived before the previous one was read) is counted and cleared; the link's framing
//! (COBS and CRC-32C) refuses the frame it hit.
use core::convert::Infallible;

use embedded_io::{ErrorType, Read, ReadReady, Write, WriteReady};

/// UART0's base address on MPS2 AN500.
pub const UART0: usize = 0x4000_4000;

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;

const TXFULL: u32 = 1 << 0;
const RXFULL: u32 = 1 << 1;
const OVERRUNS: u32 = 0b1100;

/// One CMSDK APB UART, polled.
pub struct Uart {
    base: usize,
    overruns: u32,
}

impl Uart {
    /// Enables the UART at `base` (such as [`UART0`]) for both directions at
    /// `clock_hz / baud`.
    ///
    /// # Safety
    /// `base` is the base address of a CMSDK APB UART, and nothing else drives it while the
    /// returned value lives.
    pub unsafe fn new(base: usize, clock_hz: u32, baud: u32) -> Uart {
        let uart = Uart { base, overruns: 0 };
        uart.write_reg(BAUDDIV, (clock_hz / baud.max(1)).max(16));
        uart.write_reg(STATE, OVERRUNS);
        uart.write_reg(CTRL, 0b11);
        uart
    }

    /// Received bytes lost to an overrun so far.
    pub fn overruns(&self) -> u32 {
        self.overruns
    }

    fn read_reg(&self, offset: usize) -> u32 {
        // SAFETY: `new`'s contract: `base + offset` is a register of this UART, 4-aligned.
        unsafe { core::ptr::read_volatile((self.base + offset) as *const u32) }
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: as in `read_reg`.
        unsafe { core::ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }

    /// The received byte, if one is waiting.
    pub fn try_read_byte(&mut self) -> Option<u8> {
        let state = self.read_reg(STATE);
        if state & OVERRUNS != 0 {
            self.overruns = self.overruns.wrapping_add(1);
            self.write_reg(STATE, state & OVERRUNS);
        }
        (state & RXFULL != 0).then(|| self.read_reg(DATA) as u8)
    }

    /// Sends one byte, waiting for room.
    pub fn write_byte(&mut self, b: u8) {
        while self.read_reg(STATE) & TXFULL != 0 {}
        self.write_reg(DATA, u32::from(b));
    }
}

impl ErrorType for Uart {
    type Error = Infallible;
}

impl Read for Uart {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        if buf.is_empty() {
            return Ok(0);
        }
        let mut n = 0;
        while n < buf.len() {
            match self.try_read_byte() {
                Some(b) => {
                    buf[n] = b;
                    n += 1;
                }
                // Wait only for the first byte.
                None if n == 0 => {}
                None => break,
            }
        }
        Ok(n)
    }
}

impl ReadReady for Uart {
    fn read_ready(&mut self) -> Result<bool, Infallible> {
        Ok(self.read_reg(STATE) & RXFULL != 0)
    }
}

impl Write for Uart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        for &b in buf {
            self.write_byte(b);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        while self.read_reg(STATE) & TXFULL != 0 {}
        Ok(())
    }
}

impl WriteReady for Uart {
    fn write_ready(&mut self) -> Result<bool, Infallible> {
        Ok(self.read_reg(STATE) & TXFULL == 0)
    }
}
