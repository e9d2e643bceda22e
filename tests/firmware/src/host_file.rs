//! Files (and FIFOs) of the machine running QEMU, through Arm semihosting, as `embedded-io`
//! byte streams: the test bench's depth channel.
//!
//! The board's UARTs hand the guest one byte per pass of QEMU's main loop (about 13 KB/s
//! here), far too slow for a depth frame per plan; a semihosting `SYS_READ` moves a whole frame
//! in one call. The call blocks the emulated core until the host has written, and virtual time
//! (`-icount`) stands still meanwhile, so waiting for the bench costs the image no instructions.
//! Paths are relative to QEMU's working directory.
use cortex_m_semihosting::{nr, syscall};
use embedded_io::{ErrorKind, ErrorType, Read, Write};

/// A semihosting call failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostError;

impl core::fmt::Display for HostError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("semihosting file call failed")
    }
}

impl core::error::Error for HostError {}

impl embedded_io::Error for HostError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

/// An open host file.
pub struct HostFile {
    handle: usize,
}

impl HostFile {
    /// Opens `path` (NUL-terminated) for reading.
    pub fn open_read(path: &core::ffi::CStr) -> Result<HostFile, HostError> {
        Self::open(path, nr::open::R_BINARY)
    }

    /// Opens `path` (NUL-terminated) for writing (truncated).
    pub fn open_write(path: &core::ffi::CStr) -> Result<HostFile, HostError> {
        Self::open(path, nr::open::W_TRUNC_BINARY)
    }

    fn open(path: &core::ffi::CStr, mode: usize) -> Result<HostFile, HostError> {
        let len = path.to_bytes().len();
        // SAFETY: SYS_OPEN reads `len` bytes (and the NUL after them) from the pointer, which
        // `path` keeps alive for the call.
        let handle = unsafe { syscall!(OPEN, path.as_ptr(), mode, len) };
        if handle as isize == -1 {
            return Err(HostError);
        }
        Ok(HostFile { handle })
    }
}

impl ErrorType for HostFile {
    type Error = HostError;
}

impl Read for HostFile {
    /// Reads what the host has (blocking until it has something); 0 at the end of the file
    /// (a FIFO whose writer closed).
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, HostError> {
        if buf.is_empty() {
            return Ok(0);
        }
        // SAFETY: SYS_READ writes at most `buf.len()` bytes into `buf`, borrowed mutably for
        // the call.
        let not_read = unsafe { syscall!(READ, self.handle, buf.as_mut_ptr(), buf.len()) };
        buf.len().checked_sub(not_read).ok_or(HostError)
    }
}

impl Write for HostFile {
    fn write(&mut self, buf: &[u8]) -> Result<usize, HostError> {
        if buf.is_empty() {
            return Ok(0);
        }
        // SAFETY: SYS_WRITE reads at most `buf.len()` bytes from `buf`, borrowed for the call.
        let not_written = unsafe { syscall!(WRITE, self.handle, buf.as_ptr(), buf.len()) };
        match buf.len().checked_sub(not_written) {
            Some(0) | None => Err(HostError),
            Some(n) => Ok(n),
        }
    }

    fn flush(&mut self) -> Result<(), HostError> {
        Ok(())
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        // SAFETY: SYS_CLOSE takes the handle by value; it is not used again.
        unsafe { syscall!(CLOSE, self.handle) };
    }
}
