//! The link over a byte stream: UART (or USB CDC, or a TCP socket on the host) through
//! `embedded-io` [`Read`] + [`Write`].
//!
//! Each [`UartLink::send`] writes `0x00`, the frame and its closing `0x00` in one
//! `write_all`, then flushes: the leading delimiter makes the receiver drop whatever noise it
//! collected before, so a glitch costs at most the frame it hit. [`UartLink::recv`] reads in
//! chunks of [`RX_CHUNK`] bytes and keeps what follows a frame for the next call, so no byte
//! is lost between frames. Where the HAL implements [`ReadReady`], [`UartLink::poll`] never
//! blocks.
//!
//! At 921 600 baud (8N1, 92 160 B/s) a full plan frame (186 B with its leading delimiter:
//! 187 B) takes 2.0 ms; a state frame with its pose (89 B with its leading delimiter) 0.97 ms,
//! so 100 Hz of states use 9.7 % of the line (without a pose: 61 B, 6.6 %).
use super::frame::{encode, Decoder};
use super::{LinkError, LinkStats, Message, MAX_ENCODED_FRAME};
use embedded_io::{Read, ReadReady, Write};

/// Bytes read from the stream per `read` call.
pub const RX_CHUNK: usize = 64;

/// Transport errors of [`UartLink`], generic over the stream's error.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UartError<E> {
    /// The stream failed.
    Io(E),
    /// The stream reached its end (a closed socket; a UART never ends).
    Eof,
    /// A frame arrived but was refused (the link is still usable: call `recv` again).
    Frame(LinkError),
}

/// `embedded-io` errors are `core::error::Error`, so the stream's error is shown by its own
/// `Display`.
impl<E: core::fmt::Display> core::fmt::Display for UartError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            UartError::Io(e) => write!(f, "the byte stream failed: {e}"),
            UartError::Eof => f.write_str("the byte stream ended (the other side closed it)"),
            UartError::Frame(e) => write!(f, "a received frame was refused: {e}"),
        }
    }
}

impl<E: core::error::Error + 'static> core::error::Error for UartError<E> {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            UartError::Io(e) => Some(e),
            UartError::Eof => None,
            UartError::Frame(e) => Some(e),
        }
    }
}

/// One end of the link over a byte stream `T`, with a caller-owned decoder buffer.
pub struct UartLink<'b, T> {
    io: T,
    decoder: Decoder<'b>,
    rx: [u8; RX_CHUNK],
    rx_start: usize,
    rx_end: usize,
    stats: LinkStats,
}

impl<'b, T: Read + Write> UartLink<'b, T> {
    /// A link over `io`, decoding into `buf` (use
    /// [`DECODER_BUFFER_LEN`](super::DECODER_BUFFER_LEN) bytes).
    pub fn new(io: T, buf: &'b mut [u8]) -> Self {
        UartLink {
            io,
            decoder: Decoder::new(buf),
            rx: [0; RX_CHUNK],
            rx_start: 0,
            rx_end: 0,
            stats: LinkStats::default(),
        }
    }

    /// Frames accepted and refused so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The stream.
    pub fn io_mut(&mut self) -> &mut T {
        &mut self.io
    }

    /// Gives the stream back.
    pub fn into_inner(self) -> T {
        self.io
    }

    /// Sends one message (leading delimiter, frame, closing delimiter) and flushes.
    pub fn send(&mut self, msg: &Message) -> Result<(), UartError<T::Error>> {
        let mut out = [0u8; MAX_ENCODED_FRAME + 1];
        let (lead, rest) = out.split_at_mut(1);
        lead.copy_from_slice(&[0]);
        let n = encode(msg, rest).map_err(UartError::Frame)?;
        let bytes = out
            .get(..n + 1)
            .ok_or(UartError::Frame(LinkError::BufferTooSmall))?;
        self.io.write_all(bytes).map_err(UartError::Io)?;
        self.io.flush().map_err(UartError::Io)
    }

    /// Decodes what is buffered; `Some` at the first closed frame.
    fn drain(&mut self) -> Option<Result<Message, LinkError>> {
        let pending = self.rx.get(self.rx_start..self.rx_end).unwrap_or(&[]);
        let (result, rest) = self.decoder.feed(pending);
        self.rx_start = self.rx_end - rest.len();
        if let Some(r) = &result {
            self.stats.count(r);
        }
        result
    }

    fn fill(&mut self) -> Result<(), UartError<T::Error>> {
        let n = self.io.read(&mut self.rx).map_err(UartError::Io)?;
        if n == 0 {
            return Err(UartError::Eof);
        }
        self.rx_start = 0;
        self.rx_end = n.min(RX_CHUNK);
        Ok(())
    }

    /// Blocks until the next frame closes: its message, or [`UartError::Frame`] for a refused
    /// frame (then call again: the decoder has resynchronised).
    pub fn recv(&mut self) -> Result<Message, UartError<T::Error>> {
        loop {
            if let Some(r) = self.drain() {
                return r.map_err(UartError::Frame);
            }
            self.fill()?;
        }
    }
}

impl<T: Read + Write + ReadReady> UartLink<'_, T> {
    /// Like [`UartLink::recv`], but returns `Ok(None)` instead of blocking when no frame has
    /// closed and the stream has no byte ready.
    pub fn poll(&mut self) -> Result<Option<Message>, UartError<T::Error>> {
        loop {
            if let Some(r) = self.drain() {
                return r.map(Some).map_err(UartError::Frame);
            }
            if !self.io.read_ready().map_err(UartError::Io)? {
                return Ok(None);
            }
            self.fill()?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{Fault, FaultCode, Heartbeat, StateMsg, DECODER_BUFFER_LEN};
    use core::convert::Infallible;

    /// An in-memory serial line: `rx` is what the peer sent, read at most `chunk` bytes at a
    /// time; `tx` collects what we send.
    struct Line {
        rx: [u8; 1024],
        rx_len: usize,
        rx_pos: usize,
        chunk: usize,
        tx: [u8; 1024],
        tx_len: usize,
    }

    impl Line {
        fn new(bytes: &[u8], chunk: usize) -> Line {
            let mut l = Line {
                rx: [0; 1024],
                rx_len: bytes.len(),
                rx_pos: 0,
                chunk,
                tx: [0; 1024],
                tx_len: 0,
            };
            l.rx[..bytes.len()].copy_from_slice(bytes);
            l
        }
    }

    impl embedded_io::ErrorType for Line {
        type Error = Infallible;
    }
    impl Read for Line {
        fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
            let n = (self.rx_len - self.rx_pos).min(buf.len()).min(self.chunk);
            buf[..n].copy_from_slice(&self.rx[self.rx_pos..self.rx_pos + n]);
            self.rx_pos += n;
            Ok(n)
        }
    }
    impl ReadReady for Line {
        fn read_ready(&mut self) -> Result<bool, Infallible> {
            Ok(self.rx_pos < self.rx_len)
        }
    }
    impl Write for Line {
        fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
            let n = buf.len().min(1024 - self.tx_len).min(self.chunk);
            self.tx[self.tx_len..self.tx_len + n].copy_from_slice(&buf[..n]);
            self.tx_len += n;
            Ok(n)
        }
        fn flush(&mut self) -> Result<(), Infallible> {
            Ok(())
        }
    }

    fn messages() -> [Message; 3] {
        [
            Message::State(StateMsg {
                seq: 1,
                timestamp_us: 10_000,
                vel: [1.0, 0.0, 0.0],
                acc: [0.0; 3],
                goal: [20.0, 0.0, 1.0],
                pose: None,
            }),
            Message::Heartbeat(Heartbeat {
                seq: 9,
                ..Heartbeat::default()
            }),
            Message::Fault(Fault {
                seq: 2,
                code: FaultCode::LinkErrors,
                detail: 3,
                timestamp_us: 5,
            }),
        ]
    }

    #[test]
    fn sends_and_receives_over_a_line_in_small_chunks() {
        // Send all three through one line (written 7 bytes per write call)...
        let mut buf = [0u8; DECODER_BUFFER_LEN];
        let mut tx = UartLink::new(Line::new(&[], 7), &mut buf);
        for m in &messages() {
            tx.send(m).unwrap();
        }
        let line = tx.into_inner();
        let wire = &line.tx[..line.tx_len];
        assert_eq!(wire[0], 0, "leading delimiter");
        // ...and read them back 5 bytes per read call, with noise in front.
        let mut noisy = [0u8; 1024];
        noisy[..3].copy_from_slice(&[0x55, 0xAA, 0x13]);
        noisy[3..3 + wire.len()].copy_from_slice(wire);
        let mut buf = [0u8; DECODER_BUFFER_LEN];
        let mut rx = UartLink::new(Line::new(&noisy[..3 + wire.len()], 5), &mut buf);
        assert!(matches!(rx.recv(), Err(UartError::Frame(_))), "the noise");
        for m in &messages() {
            assert_eq!(rx.recv().unwrap(), *m);
        }
        assert_eq!(rx.poll(), Ok(None));
        assert_eq!(rx.recv(), Err(UartError::Eof));
        assert_eq!(
            rx.stats(),
            LinkStats {
                rx_frames: 3,
                rx_errors: 1
            }
        );
    }
}
