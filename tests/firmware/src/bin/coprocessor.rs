//! The co-processor image: the planner as it runs beside a flight controller, for the
//! simulator to fly (`yopo sim --planner firmware`).
//!
//! * **UART0** (the board's CMSDK APB UART, `yopo_fw::uart`): the flight-controller link
//!   (`yopo_core::link`, postcard + CRC-32C + COBS): states in; plans, heartbeats (10 Hz of the
//!   image's clock, while it is running) and faults out.
//! * **The bench's depth channel** (`yopo_core::link::bench` over the semihosting FIFOs
//!   `bench.in` and `bench.out` in QEMU's working directory, `yopo_fw::host_file`): a planner
//!   configuration starts an episode (answered with `Ready`); a depth frame names the state to
//!   plan it from, which the bench has just sent on UART0. The image waits for that state,
//!   plans, sends the plan (or a `PlannerError` fault) on UART0 and a `Report` with the
//!   instructions it cost on `bench.out`. The image ends (exit code 0) when the bench closes
//!   `bench.in`.
//!
//! Every plan goes through the dead-end recovery (`yopo_core::recovery`, default
//! configuration, clocked by the state's timestamp); when it gives up the image sends a
//! `NoWayOn` fault. A state that carries a pose is planned with the obstacle memory
//! (`yopo_core::memory`, default configuration, `Planner::plan_remembering`); one without is
//! planned without it. A configuration resets both.
//!
//! At boot it validates the embedded model (the `YOPO_FW_BLOB` the image was built with,
//! `weights/compact.blob` by default) and runs its boot self-test; a planner that fails it
//! answers every frame with a `ModelInvalid` fault and says `Failed` in its heartbeats.
//!
//! Time: the image's clock is its instruction count at 480 MHz and one cycle per instruction
//! (the `m7-480` timing model of the simulator), read from SysTick under `-icount shift=0`.
//! The bench sends one state per planned frame rather than 100 Hz, and virtual time stands
//! still while the image waits on `bench.in`, so the state watch runs with a 10 s timeout and
//! tolerance: it still refuses non-finite states and stamps that go backwards.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::link::bench::{self, BenchError, FrameHeader, Kind, Outcome, Ready, Report};
use yopo_core::link::uart::UartLink;
use yopo_core::link::watch::{InferenceWatch, StateWatch, WatchConfig};
use yopo_core::link::{
    Fault, FaultCode, Health, Heartbeat, Message, PlanMsg, Role, StateMsg, DECODER_BUFFER_LEN,
};
use yopo_core::memory::{MemoryConfig, ObstacleMemory};
use yopo_core::plan::Manoeuvre;
use yopo_core::planner::{Planner, PlannerError, Stage};
use yopo_core::recovery::{Recovery, RecoveryConfig};
use yopo_fw::board::{self, Counter};
use yopo_fw::host_file::HostFile;
use yopo_fw::uart::{Uart, UART0};

/// The model in flash.
static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/coprocessor.blob"));

/// The M7's clock the image's time is counted in (Hz).
const CLOCK_HZ: u64 = 480_000_000;
/// The MPS2 UART clock (Hz) and the baud rate programmed (QEMU does not pace bytes by it).
const UART_CLOCK_HZ: u32 = 25_000_000;
const BAUD: u32 = 921_600;
/// How long the image waits for the state a frame names (µs of its clock).
const STATE_WAIT_US: u64 = 2_000_000;

/// The planner arena, as in the golden image (`Planner::arena_bytes` is checked at boot).
const ARENA_BYTES: usize = 115_336;
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];

/// The bench frame buffer in external memory (`FRAME` region), where a camera interface would
/// put a frame: room for an 848 x 480 `32FC1` frame and its header.
const BENCH_BYTES: usize = 848 * 480 * 4 + bench::MAX_MESSAGE;
#[link_section = ".frame"]
static mut BENCH: [u8; BENCH_BYTES] = [0; BENCH_BYTES];

/// Watch figures of the bench (see the module documentation).
const WATCH: WatchConfig = WatchConfig {
    state_timeout_us: 10_000_000,
    clock_tolerance_us: 10_000_000,
    ..WatchConfig::DEFAULT
};

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only references to ARENA and BENCH, taken once, in `main`, which never
    // returns.
    let arena: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(ARENA) };
    let bench_buf: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(BENCH) };
    // SAFETY: UART0 is a CMSDK APB UART on MPS2 AN500, driven only from here.
    let fc = unsafe { Uart::new(UART0, UART_CLOCK_HZ, BAUD) };
    let (Ok(bench_in), Ok(bench_out)) = (
        HostFile::open_read(c"bench.in"),
        HostFile::open_write(c"bench.out"),
    ) else {
        hprintln!("coprocessor: cannot open bench.in / bench.out (run it from `yopo sim --planner firmware`)");
        board::exit(false)
    };
    let mut image = Image::new(&counter);
    let ok = image.serve(arena, bench_buf, fc, bench_in, bench_out);
    board::exit(ok)
}

/// The model, validated, and whether its self-test passed.
fn boot(arena: &mut [u8]) -> (Option<Model<'static>>, bool) {
    let model = match Model::from_bytes(BLOB) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("coprocessor: model rejected: {:?}", e);
            return (None, false);
        }
    };
    let passed = match Planner::new(PlannerConfig::UPSTREAM, model.clone()) {
        Ok(p) if p.arena_bytes() <= arena.len() => p.self_test(arena).is_ok(),
        _ => false,
    };
    (Some(model), passed)
}

/// The co-processor's state between frames.
struct Image<'c> {
    counter: &'c Counter,
    watch: StateWatch,
    inference: InferenceWatch,
    /// The last state received (accepted or not), and whether it was accepted.
    last: Option<(StateMsg, bool)>,
    last_hb_us: Option<u64>,
    hb_seq: u32,
    fault_seq: u32,
    plan_seq: u32,
    /// The recovery of the configured planner.
    recovery: Option<Recovery>,
    /// The obstacle memory (`None` only if its default configuration were refused).
    memory: Option<ObstacleMemory>,
}

impl<'c> Image<'c> {
    fn new(counter: &'c Counter) -> Image<'c> {
        Image {
            counter,
            watch: StateWatch::new(WATCH),
            inference: InferenceWatch::new(WATCH),
            last: None,
            last_hb_us: None,
            hb_seq: 0,
            fault_seq: 0,
            plan_seq: 0,
            recovery: None,
            memory: ObstacleMemory::new(MemoryConfig::DEFAULT).ok(),
        }
    }

    /// The image's clock (µs at [`CLOCK_HZ`]).
    fn now_us(&self) -> u64 {
        self.counter.instructions() * 1_000_000 / CLOCK_HZ
    }

    fn fault(&mut self, code: FaultCode, detail: u32) -> Message {
        let f = Fault {
            seq: self.fault_seq,
            code,
            detail,
            timestamp_us: self.now_us(),
        };
        self.fault_seq = self.fault_seq.wrapping_add(1);
        Message::Fault(f)
    }

    fn serve(
        &mut self,
        arena: &mut [u8],
        bench_buf: &mut [u8],
        fc: Uart,
        mut bench_in: HostFile,
        mut bench_out: HostFile,
    ) -> bool {
        let t0 = self.counter.instructions();
        let (model, self_test_passed) = boot(arena);
        let boot_instructions = self.counter.instructions() - t0;
        hprintln!(
            "coprocessor: model {} bytes, boot self-test {}, boot {} instructions",
            BLOB.len(),
            if self_test_passed { "passed" } else { "FAILED" },
            boot_instructions
        );
        let mut link_buf = [0u8; DECODER_BUFFER_LEN];
        let mut link = UartLink::new(fc, &mut link_buf);
        let mut planner: Option<Planner<'static>> = None;
        loop {
            let (kind, payload) = match bench::read_frame(&mut bench_in, bench_buf) {
                Ok(x) => x,
                Err(BenchError::Eof) => return true,
                Err(e) => {
                    hprintln!("coprocessor: bench: {}", e);
                    return false;
                }
            };
            self.service(&mut link, self_test_passed, planner.is_some());
            let report = match kind {
                Kind::Configure => {
                    planner = match (bench::message::<PlannerConfig, ()>(payload), &model) {
                        (Ok(config), Some(model)) if self_test_passed => {
                            Planner::new(config, model.clone()).ok()
                        }
                        _ => None,
                    };
                    self.recovery = planner
                        .as_ref()
                        .and_then(|p| Recovery::new(RecoveryConfig::DEFAULT, p.config()).ok());
                    if let Some(m) = self.memory.as_mut() {
                        m.reset();
                    }
                    self.watch = StateWatch::new(WATCH);
                    self.last = None;
                    let ready = Ready {
                        configured: planner.is_some(),
                        self_test_passed,
                        arena_bytes: planner.as_ref().map_or(0, |p| p.arena_bytes() as u32),
                        boot_instructions,
                        model_bytes: BLOB.len() as u32,
                        model_crc: BLOB
                            .get(16..20)
                            .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    };
                    bench::write_message(&mut bench_out, Kind::Ready, &ready, &[])
                }
                Kind::Frame => {
                    let Ok((header, data)) = bench::take_message::<FrameHeader, ()>(payload) else {
                        hprintln!("coprocessor: bench: a frame without its header");
                        return false;
                    };
                    let report = match planner.as_mut() {
                        Some(p) if self_test_passed => {
                            self.plan(&mut link, p, arena, &header, data)
                        }
                        _ => {
                            let (code, detail) = if self_test_passed {
                                (FaultCode::Other, 0)
                            } else {
                                (FaultCode::ModelInvalid, 1)
                            };
                            let f = self.fault(code, detail);
                            let _ = link.send(&f);
                            Report {
                                frame_seq: header.seq,
                                outcome: Outcome::NotReady,
                                ..Report::default()
                            }
                        }
                    };
                    bench::write_message(&mut bench_out, Kind::Report, &report, &[])
                }
                Kind::Ready | Kind::Report => {
                    hprintln!("coprocessor: bench: a {:?} from the bench", kind);
                    return false;
                }
            };
            if report.is_err() {
                hprintln!("coprocessor: bench: cannot write bench.out");
                return false;
            }
        }
    }

    /// Takes every frame that has arrived on the flight-controller link, and sends a heartbeat
    /// when one is due.
    fn service(&mut self, link: &mut UartLink<'_, Uart>, self_test_passed: bool, configured: bool) {
        loop {
            match link.poll() {
                Ok(Some(Message::State(s))) => {
                    let accepted = match self.watch.accept(&s, self.now_us()) {
                        Ok(()) => true,
                        Err(refusal) => {
                            if refusal == yopo_core::link::watch::StateRefusal::NotFinite {
                                let f = self.fault(FaultCode::StateInvalid, s.seq);
                                let _ = link.send(&f);
                            }
                            false
                        }
                    };
                    self.last = Some((s, accepted));
                }
                Ok(Some(_)) => {}
                Ok(None) => break,
                // A refused frame is counted in the link's statistics (sent in heartbeats).
                Err(_) => {}
            }
        }
        let now = self.now_us();
        if self
            .last_hb_us
            .is_none_or(|t| now.saturating_sub(t) >= WATCH.heartbeat_period_us)
        {
            self.last_hb_us = Some(now);
            let health = if !self_test_passed {
                Health::Failed
            } else if !configured {
                Health::Starting
            } else if self.inference.overran() {
                Health::Degraded
            } else {
                Health::Ok
            };
            let stats = link.stats();
            let _ = link.send(&Message::Heartbeat(Heartbeat::new(
                self.hb_seq,
                Role::Planner,
                health,
                (now / 1000) as u32,
                stats,
            )));
            self.hb_seq = self.hb_seq.wrapping_add(1);
        }
    }

    /// Waits for the frame's state on the link, plans, and sends the plan (or a fault).
    fn plan(
        &mut self,
        link: &mut UartLink<'_, Uart>,
        planner: &mut Planner<'_>,
        arena: &mut [u8],
        header: &FrameHeader,
        data: &[u8],
    ) -> Report {
        let mut report = Report {
            frame_seq: header.seq,
            state_seq: header.state_seq,
            ..Report::default()
        };
        let waited = self.now_us();
        let state = loop {
            match self.last {
                Some((s, accepted)) if s.seq == header.state_seq => break accepted.then_some(s),
                _ if self.now_us().saturating_sub(waited) > STATE_WAIT_US => break None,
                _ => self.service(link, true, true),
            }
        };
        let Some(state) = state else {
            report.outcome = match self.last {
                Some((s, false)) if s.seq == header.state_seq => Outcome::RefusedState,
                _ => Outcome::NoState,
            };
            return report;
        };
        report.plan_seq = self.plan_seq;
        let frame = header.frame(data);
        let start = self.counter.instructions();
        let mut marks = [start; 5];
        let counter = self.counter;
        self.inference.start(self.now_us());
        let steered = match &self.recovery {
            Some(r) => r.steer(&state.state()),
            None => state.state(),
        };
        let steer_instructions = self.counter.instructions() - start;
        let pose = state.pose();
        let memory = match (self.memory.as_mut(), &pose) {
            (Some(m), Some(p)) => Some((m, p, state.timestamp_us)),
            _ => None,
        };
        let result = planner.plan_staged_remembering(arena, &frame, &steered, memory, |s| {
            let i = match s {
                Stage::Preprocess => 0,
                Stage::HoleFill => 1,
                Stage::Backbone => 2,
                Stage::Decode => 3,
                Stage::Done => 4,
            };
            if let Some(m) = marks.get_mut(i) {
                *m = counter.instructions();
            }
        });
        let overrun = self.inference.finish(self.now_us());
        let message = match result {
            Ok(r) => {
                let t = self.counter.instructions();
                let (plan, gave_up) = match self.recovery.as_mut() {
                    Some(rec) => {
                        let before = rec.phase();
                        let plan = rec.update(
                            state.timestamp_us,
                            planner.config(),
                            &state.state(),
                            &r.plan,
                            r.admitted,
                        );
                        let gave_up =
                            plan.guidance.manoeuvre == Manoeuvre::GiveUp && before != rec.phase();
                        (plan, gave_up.then(|| rec.searched_ms(state.timestamp_us)))
                    }
                    None => (r.plan, None),
                };
                report.recovery = steer_instructions + (self.counter.instructions() - t);
                let msg = PlanMsg::from_plan(self.plan_seq, &state, &plan);
                self.plan_seq = self.plan_seq.wrapping_add(1);
                if let Some(ms) = gave_up {
                    let f = self.fault(FaultCode::NoWayOn, ms);
                    let _ = link.send(&f);
                }
                Message::Plan(msg)
            }
            Err(e) => {
                report.outcome = match e {
                    PlannerError::Preprocess(_) => Outcome::RefusedFrame,
                    PlannerError::Observe(_) => Outcome::RefusedState,
                    _ => Outcome::Refused,
                };
                self.fault(FaultCode::PlannerError, header.seq)
            }
        };
        let _ = link.send(&message);
        report.total = self.counter.instructions() - start;
        report.preprocess = marks[2].saturating_sub(marks[0]);
        report.backbone = marks[3].saturating_sub(marks[2]);
        report.decode = marks[4].saturating_sub(marks[3]);
        if let Some(alarm) = overrun {
            let f = self.fault(alarm.code, alarm.detail);
            let _ = link.send(&f);
        }
        report
    }
}
