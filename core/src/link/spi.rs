//! The link over SPI: the flight controller is master, the planner co-processor peripheral.
//!
//! Flight controllers are SPI masters of their sensors, so the co-processor joins the bus as
//! one more peripheral with its own chip select and one extra wire, **data-ready**, that it
//! drives high while it has frames to send (a plan after each depth frame, heartbeats, faults).
//!
//! ## Transaction scheme
//!
//! Every transaction is full duplex and exactly [`SPI_TRANSFER_LEN`] bytes long (chip select
//! low for the whole of it). Each side shifts out its queued frames back to back, each
//! closed by `0x00`, and pads the rest with `0x00`; each side feeds everything it shifted in
//! to its [`Decoder`], for which the padding is just empty frames. So:
//!
//! * the master runs a transaction whenever it has a state to send (100 Hz) **or** sees
//!   data-ready high (a plan is waiting: it does not wait for the next state tick);
//! * a transaction carries at most [`SPI_TRANSFER_LEN`] bytes each way: a plan frame, a
//!   heartbeat and a fault fit together (see the size assertion below);
//! * a frame never spans two transactions, so a transaction lost to a glitch costs only its
//!   own frames, and the decoders resynchronise at the padding.
//!
//! At 10 MHz SCK a transaction takes 205 µs; at 100 Hz states plus about 30 Hz plans that is
//! 2.7 % of the bus.
//!
//! ## The two ends
//!
//! * [`SpiController`] (flight controller): over `embedded-hal` [`SpiDevice`]; [`queue`]
//!   frames, then [`transfer`] (or [`poll`] with the data-ready [`InputPin`]).
//! * [`SpiPeripheral`] (co-processor): SPI peripheral mode has no `embedded-hal` trait, so it
//!   works with the HAL's DMA buffers: [`SpiPeripheral::queue`] stages a frame and raises
//!   data-ready ([`OutputPin`]); [`SpiPeripheral::arm`] copies the staged bytes into the DMA
//!   transmit buffer before the master's next transaction; [`SpiPeripheral::complete`] takes
//!   the received bytes after it, drops what was sent, and lowers data-ready once nothing is
//!   left.
//!
//! [`queue`]: SpiController::queue
//! [`transfer`]: SpiController::transfer
//! [`poll`]: SpiController::poll
use super::frame::{encode, Decoder};
use super::{max_frame_len, LinkError, LinkStats, Message, MessageId};
use core::convert::Infallible;
use embedded_hal::digital::{InputPin, OutputPin};
use embedded_hal::spi::SpiDevice;

/// Bytes of every SPI transaction, each way.
pub const SPI_TRANSFER_LEN: usize = 256;

const _: () = assert!(
    max_frame_len(MessageId::Plan)
        + max_frame_len(MessageId::Heartbeat)
        + max_frame_len(MessageId::Fault)
        <= SPI_TRANSFER_LEN
);

/// Errors of the SPI ends, generic over the bus (`S`) and pin (`P`) errors.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SpiError<S, P> {
    /// The SPI device failed.
    Spi(S),
    /// The data-ready pin failed.
    Pin(P),
    /// The frame does not fit the rest of this transaction: send the queue first.
    QueueFull,
    /// The message could not be encoded.
    Frame(LinkError),
}

/// The bus and pin errors are the HAL's own types, of which `embedded-hal` only promises
/// `Debug` and a generic [`kind`](embedded_hal::spi::Error::kind): the text names the kind,
/// then the HAL's own description of the error.
impl<S: embedded_hal::spi::Error, P: embedded_hal::digital::Error> core::fmt::Display
    for SpiError<S, P>
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SpiError::Spi(e) => write!(f, "SPI transfer failed: {} (HAL error {e:?})", e.kind()),
            SpiError::Pin(e) => write!(
                f,
                "data-ready pin access failed: {} (HAL error {e:?})",
                e.kind()
            ),
            SpiError::QueueFull => f.write_str(
                "the frame does not fit the rest of this SPI transaction: send the queue first",
            ),
            SpiError::Frame(e) => write!(f, "the message could not be framed: {e}"),
        }
    }
}

/// [`SpiError::Frame`] has its [`LinkError`] as source; the HAL errors are not required to
/// implement `Error`, so they are only described.
impl<S: embedded_hal::spi::Error, P: embedded_hal::digital::Error> core::error::Error
    for SpiError<S, P>
{
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            SpiError::Frame(e) => Some(e),
            _ => None,
        }
    }
}

/// Frames staged for the next transaction.
#[derive(Debug)]
struct TxQueue {
    buf: [u8; SPI_TRANSFER_LEN],
    len: usize,
}

impl TxQueue {
    const fn new() -> Self {
        TxQueue {
            buf: [0; SPI_TRANSFER_LEN],
            len: 0,
        }
    }

    fn push<S, P>(&mut self, msg: &Message) -> Result<(), SpiError<S, P>> {
        let free = self.buf.get_mut(self.len..).unwrap_or(&mut []);
        if free.len() < max_frame_len(msg.id()) {
            return Err(SpiError::QueueFull);
        }
        let n = encode(msg, free).map_err(SpiError::Frame)?;
        self.len += n;
        Ok(())
    }

    /// Drops the first `n` bytes (sent), zeroing the tail.
    fn pop(&mut self, n: usize) {
        let n = n.min(self.len);
        self.buf.copy_within(n..self.len, 0);
        let left = self.len - n;
        self.buf.get_mut(left..).unwrap_or(&mut []).fill(0);
        self.len = left;
    }
}

/// The flight-controller end (SPI master).
pub struct SpiController<'b, D> {
    spi: D,
    decoder: Decoder<'b>,
    tx: TxQueue,
    rx: [u8; SPI_TRANSFER_LEN],
    stats: LinkStats,
}

impl<'b, D: SpiDevice> SpiController<'b, D> {
    /// The master end over `spi`, decoding into `buf` (use
    /// [`DECODER_BUFFER_LEN`](super::DECODER_BUFFER_LEN) bytes).
    pub fn new(spi: D, buf: &'b mut [u8]) -> Self {
        SpiController {
            spi,
            decoder: Decoder::new(buf),
            tx: TxQueue::new(),
            rx: [0; SPI_TRANSFER_LEN],
            stats: LinkStats::default(),
        }
    }

    /// Frames accepted and refused so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Stages a message for the next transaction ([`SpiError::QueueFull`] when it does not
    /// fit the rest of it).
    pub fn queue(&mut self, msg: &Message) -> Result<(), SpiError<D::Error, Infallible>> {
        self.tx.push(msg)
    }

    /// Runs one transaction: sends the queue, hands every frame received to `on_message`.
    pub fn transfer(
        &mut self,
        on_message: impl FnMut(Result<Message, LinkError>),
    ) -> Result<(), SpiError<D::Error, Infallible>> {
        self.transfer_inner(on_message).map_err(SpiError::Spi)
    }

    fn transfer_inner(
        &mut self,
        mut on_message: impl FnMut(Result<Message, LinkError>),
    ) -> Result<(), D::Error> {
        self.spi.transfer(&mut self.rx, &self.tx.buf)?;
        self.tx.pop(SPI_TRANSFER_LEN);
        let stats = &mut self.stats;
        self.decoder.feed_all(&self.rx, |r| {
            stats.count(&r);
            on_message(r)
        });
        Ok(())
    }

    /// Runs a transaction if something is queued or data-ready is high; returns whether it
    /// did.
    pub fn poll<P: InputPin>(
        &mut self,
        data_ready: &mut P,
        on_message: impl FnMut(Result<Message, LinkError>),
    ) -> Result<bool, SpiError<D::Error, P::Error>> {
        let ready = data_ready.is_high().map_err(SpiError::Pin)?;
        if self.tx.len == 0 && !ready {
            return Ok(false);
        }
        self.transfer_inner(on_message).map_err(SpiError::Spi)?;
        Ok(true)
    }
}

/// The co-processor end (SPI peripheral), driving data-ready.
pub struct SpiPeripheral<'b, P> {
    data_ready: P,
    decoder: Decoder<'b>,
    tx: TxQueue,
    armed: usize,
    stats: LinkStats,
}

impl<'b, P: OutputPin> SpiPeripheral<'b, P> {
    /// The peripheral end with its data-ready pin (driven low now), decoding into `buf`.
    pub fn new(mut data_ready: P, buf: &'b mut [u8]) -> Result<Self, P::Error> {
        data_ready.set_low()?;
        Ok(SpiPeripheral {
            data_ready,
            decoder: Decoder::new(buf),
            tx: TxQueue::new(),
            armed: 0,
            stats: LinkStats::default(),
        })
    }

    /// Frames accepted and refused so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Stages a message and raises data-ready ([`SpiError::QueueFull`] when it does not fit
    /// the next transaction).
    pub fn queue(&mut self, msg: &Message) -> Result<(), SpiError<Infallible, P::Error>> {
        self.tx.push(msg)?;
        self.data_ready.set_high().map_err(SpiError::Pin)
    }

    /// Bytes staged and not yet sent.
    pub fn staged(&self) -> usize {
        self.tx.len
    }

    /// Copies the staged frames (zero padded) into the DMA transmit buffer of the next
    /// transaction. Frames queued after this wait for the transaction after.
    pub fn arm(&mut self, dma_tx: &mut [u8; SPI_TRANSFER_LEN]) {
        dma_tx.copy_from_slice(&self.tx.buf);
        self.armed = self.tx.len;
    }

    /// After a transaction: `rx` is what the master sent (its frames go to `on_message`);
    /// the armed bytes count as sent. Data-ready stays high while frames are staged.
    pub fn complete(
        &mut self,
        rx: &[u8],
        mut on_message: impl FnMut(Result<Message, LinkError>),
    ) -> Result<(), P::Error> {
        self.tx.pop(self.armed);
        self.armed = 0;
        let stats = &mut self.stats;
        self.decoder.feed_all(rx, |r| {
            stats.count(&r);
            on_message(r)
        });
        if self.tx.len == 0 {
            self.data_ready.set_low()
        } else {
            self.data_ready.set_high()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{Heartbeat, PlanMsg, StateMsg, DECODER_BUFFER_LEN};
    use core::cell::{Cell, RefCell};
    use embedded_hal::spi::{ErrorKind, Operation};

    /// The data-ready wire: the peripheral's output pin and the master's input pin.
    struct Wire<'a>(&'a Cell<bool>);
    impl embedded_hal::digital::ErrorType for Wire<'_> {
        type Error = Infallible;
    }
    impl OutputPin for Wire<'_> {
        fn set_low(&mut self) -> Result<(), Infallible> {
            self.0.set(false);
            Ok(())
        }
        fn set_high(&mut self) -> Result<(), Infallible> {
            self.0.set(true);
            Ok(())
        }
    }
    impl InputPin for Wire<'_> {
        fn is_high(&mut self) -> Result<bool, Infallible> {
            Ok(self.0.get())
        }
        fn is_low(&mut self) -> Result<bool, Infallible> {
            Ok(!self.0.get())
        }
    }

    /// The bus: a transaction arms the peripheral, swaps the bytes (optionally flipping one
    /// received bit at `flip`), and completes it; received plans are collected.
    struct Bus<'a, 'b> {
        peripheral: &'a RefCell<SpiPeripheral<'b, Wire<'a>>>,
        received: &'a RefCell<[Option<Message>; 4]>,
        flip: Option<usize>,
        transactions: usize,
    }
    impl embedded_hal::spi::ErrorType for Bus<'_, '_> {
        type Error = ErrorKind;
    }
    impl SpiDevice for Bus<'_, '_> {
        fn transaction(&mut self, ops: &mut [Operation<'_, u8>]) -> Result<(), ErrorKind> {
            let [Operation::Transfer(read, write)] = ops else {
                return Err(ErrorKind::Other);
            };
            assert_eq!(
                (read.len(), write.len()),
                (SPI_TRANSFER_LEN, SPI_TRANSFER_LEN)
            );
            self.transactions += 1;
            let mut p = self.peripheral.borrow_mut();
            let mut dma = [0u8; SPI_TRANSFER_LEN];
            p.arm(&mut dma);
            let mut mosi = [0u8; SPI_TRANSFER_LEN];
            mosi.copy_from_slice(write);
            if let Some(i) = self.flip.take() {
                mosi[i] ^= 0x10;
            }
            read.copy_from_slice(&dma);
            let mut received = self.received.borrow_mut();
            p.complete(&mosi, |r| {
                if let Ok(m) = r {
                    let slot = received.iter_mut().find(|s| s.is_none()).unwrap();
                    *slot = Some(m);
                }
            })
            .unwrap();
            Ok(())
        }
    }

    fn state(seq: u32) -> Message {
        Message::State(StateMsg {
            seq,
            timestamp_us: u64::from(seq) * 10_000,
            vel: [3.0, 0.1, 0.0],
            acc: [0.0, 0.0, 0.2],
            goal: [30.0, -2.0, 0.5],
            pose: None,
        })
    }

    #[test]
    fn master_sends_states_peripheral_answers_on_data_ready() {
        let ready = Cell::new(false);
        let mut pbuf = [0u8; DECODER_BUFFER_LEN];
        let peripheral = RefCell::new(SpiPeripheral::new(Wire(&ready), &mut pbuf).unwrap());
        let received = RefCell::new([None; 4]);
        let bus = Bus {
            peripheral: &peripheral,
            received: &received,
            flip: None,
            transactions: 0,
        };
        let mut mbuf = [0u8; DECODER_BUFFER_LEN];
        let mut master = SpiController::new(bus, &mut mbuf);
        let mut pin = Wire(&ready);
        let mut got: [Option<Message>; 4] = [None; 4];
        let mut n_got = 0;

        // Nothing queued, data-ready low: no transaction.
        assert!(!master.poll(&mut pin, |_| panic!()).unwrap());

        // State 1 goes over; the peripheral has nothing yet.
        master.queue(&state(1)).unwrap();
        assert!(master.poll(&mut pin, |_| panic!()).unwrap());
        assert_eq!(received.borrow()[0], Some(state(1)));
        assert!(!ready.get());

        // The planner finishes a plan and a heartbeat: data-ready goes high, the master
        // fetches them without a state to send.
        let plan = Message::Plan(PlanMsg {
            seq: 1,
            state_seq: 1,
            state_timestamp_us: 10_000,
            anchor: 7,
            flags: 0b101,
            score: 0.9,
            durations: [0.8, 0.9],
            control: [[[1.5; 6]; 3]; 2],
            manoeuvre: crate::plan::Manoeuvre::Detour,
            yaw: 0.4,
        });
        let hb = Message::Heartbeat(Heartbeat {
            seq: 3,
            ..Heartbeat::default()
        });
        {
            let mut p = peripheral.borrow_mut();
            p.queue(&plan).unwrap();
            p.queue(&hb).unwrap();
            // A third large frame no longer fits this transaction.
            assert_eq!(p.queue(&plan), Err(SpiError::QueueFull));
        }
        assert!(ready.get());
        assert!(master
            .poll(&mut pin, |r| {
                got[n_got] = Some(r.unwrap());
                n_got += 1;
            })
            .unwrap());
        assert_eq!(&got[..2], &[Some(plan), Some(hb)]);
        assert!(!ready.get(), "data-ready drops once everything was sent");
        assert_eq!(peripheral.borrow().staged(), 0);

        // A corrupted state is refused by the peripheral; the next one gets through.
        master.spi.flip = Some(5);
        master.queue(&state(2)).unwrap();
        master.transfer(|_| {}).unwrap();
        master.queue(&state(3)).unwrap();
        master.transfer(|_| {}).unwrap();
        assert_eq!(received.borrow()[1], Some(state(3)));
        assert_eq!(
            peripheral.borrow().stats(),
            LinkStats {
                rx_frames: 2,
                rx_errors: 1
            }
        );
        assert_eq!(master.stats().rx_frames, 2);
        assert_eq!(master.spi.transactions, 4);
    }

    #[test]
    fn frames_queued_around_transactions_arrive_once_and_in_order() {
        // The peripheral queues heartbeats at random moments, also between `arm` and
        // `complete` (the DMA already loaded); the master sees each exactly once, in order.
        let ready = Cell::new(false);
        let mut pbuf = [0u8; DECODER_BUFFER_LEN];
        let mut p = SpiPeripheral::new(Wire(&ready), &mut pbuf).unwrap();
        let mut mbuf = [0u8; DECODER_BUFFER_LEN];
        let mut master_decoder = Decoder::new(&mut mbuf);
        let mut rng = 0x1234_5678u32;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 17;
            rng ^= rng << 5;
            rng
        };
        let (mut queued, mut seen) = (0u32, 0u32);
        let hb = |seq| {
            Message::Heartbeat(Heartbeat {
                seq,
                ..Heartbeat::default()
            })
        };
        for _ in 0..2000 {
            match next() % 4 {
                0 | 1 => {
                    if p.queue(&hb(queued)).is_ok() {
                        queued += 1;
                    }
                }
                _ => {
                    let mut dma = [0u8; SPI_TRANSFER_LEN];
                    p.arm(&mut dma);
                    if next() % 2 == 0 && p.queue(&hb(queued)).is_ok() {
                        queued += 1; // during the transaction
                    }
                    p.complete(&[0u8; SPI_TRANSFER_LEN], |_| {}).unwrap();
                    master_decoder.feed_all(&dma, |r| {
                        let Ok(Message::Heartbeat(h)) = r else {
                            panic!("{r:?}")
                        };
                        assert_eq!(h.seq, seen);
                        seen += 1;
                    });
                    assert_eq!(ready.get(), p.staged() > 0);
                }
            }
        }
        // Drain what is left.
        let mut dma = [0u8; SPI_TRANSFER_LEN];
        p.arm(&mut dma);
        p.complete(&[0u8; SPI_TRANSFER_LEN], |_| {}).unwrap();
        master_decoder.feed_all(&dma, |r| {
            assert!(matches!(r, Ok(Message::Heartbeat(h)) if h.seq == seen));
            seen += 1;
        });
        assert!(!ready.get() && p.staged() == 0);
        assert!(queued > 500);
        assert_eq!(seen, queued);
    }
}
