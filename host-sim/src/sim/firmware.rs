//! The real co-processor image as a planner: firmware in the loop.
//!
//! [`FirmwarePlanner`] starts QEMU (`mps2-an500`, Cortex-M7, `-icount shift=0`) with the
//! `coprocessor` image of `tests/firmware` and flies it:
//!
//! ```text
//!  simulator                                       QEMU: coprocessor image
//!  ---------                                       -----------------------
//!  StateMsg (seq n)  --- fc.sock = UART0 ------->  link: UartLink over the CMSDK UART
//!  Frame (state n)   --- bench.in (FIFO) ------->  waits for state n, Planner::plan
//!                    <-- fc.sock = UART0 --------  PlanMsg (or a PlannerError fault)
//!                    <-- bench.out (FIFO) -------  Report: instructions per stage
//! ```
//!
//! The flight-controller link is the product's own (`yopo_core::link` over the board's
//! UART); the depth channel is the test bench's ([`yopo_core::link::bench`], over semihosting
//! FIFOs, because QEMU's UART moves one byte per main-loop pass). Beside the image, the host
//! core plans the same frame and state ([`Int8Planner`]); every plan the image sends must
//! equal it bit for bit, and [`FirmwareTally`] counts those that do not. The plan flown is the
//! image's, made active after the instructions the image itself counted for it
//! ([`crate::sim::planner::Planner::instructions`]), at the timing model's clock.
//!
//! QEMU is killed when the planner is dropped, and on every error.
use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use embedded_io_adapters::std::FromStd;
use yopo_core::config::PlannerConfig;
use yopo_core::link::bench::{self, FrameHeader, Kind, Outcome, Ready, Report};
use yopo_core::link::uart::{UartError, UartLink};
use yopo_core::link::{encode, Message, PlanMsg, StateMsg, DECODER_BUFFER_LEN, MAX_ENCODED_FRAME};
use yopo_core::memory::MemoryConfig;

use super::planner::{Plan, PlannerInput};
use super::planners::{
    failed_plan, sim_frame, sim_pose, sim_state, Int8Planner, RecoveringPlanner,
};

/// Where the co-processor image is built (relative to the repository root).
pub const IMAGE: &str = "tests/firmware/target/thumbv7em-none-eabihf/release/coprocessor";

/// What the firmware run measured, over every planner sharing it.
#[derive(Clone, Debug, Default)]
pub struct FirmwareTally {
    /// Frames the image planned (a `PlanMsg` came back).
    pub plans: u64,
    /// Frames the image refused (a fault came back), and the host core refused too.
    pub refused: u64,
    /// Frames whose answer differs from the host core's (plan bytes, or refused by one only).
    pub mismatches: u64,
    /// Instructions of each plan, as the image counted them (frame received -> plan sent).
    pub instructions: Vec<u64>,
    /// Heartbeats and faults received from the image.
    pub heartbeats: u64,
    /// See [`FirmwareTally::heartbeats`].
    pub faults: u64,
    /// QEMU processes started.
    pub images: u64,
    /// The first few mismatches, described.
    pub mismatch_notes: Vec<String>,
}

/// Options of the firmware planner.
#[derive(Clone, Debug)]
pub struct FirmwareOptions {
    /// The `coprocessor` ELF.
    pub image: PathBuf,
    /// The QEMU binary.
    pub qemu: String,
    /// How long QEMU may take to connect the image's UART0 (wall time).
    pub connect_timeout: Duration,
    /// How long one answer of the image may take (wall time).
    pub answer_timeout: Duration,
}

impl FirmwareOptions {
    /// `image` under `qemu-system-arm`, 20 s to connect, 60 s per answer.
    pub fn new(image: PathBuf) -> FirmwareOptions {
        FirmwareOptions {
            image,
            qemu: "qemu-system-arm".into(),
            connect_timeout: Duration::from_secs(20),
            answer_timeout: Duration::from_secs(60),
        }
    }
}

/// Builds the `coprocessor` image of `tests/firmware` under `root` with `blob` embedded, and
/// returns its path. Cargo does nothing when it is up to date.
pub fn build_image(root: &Path, blob: &Path) -> Result<PathBuf> {
    let blob = std::fs::canonicalize(blob)
        .with_context(|| format!("the model blob {}", blob.display()))?;
    eprintln!(
        "building the co-processor image (tests/firmware, thumbv7em-none-eabihf) with {}",
        blob.display()
    );
    let mut cargo = Command::new("cargo");
    cargo
        .args(["build", "--release", "--quiet", "--bin", "coprocessor"])
        .current_dir(root.join("tests/firmware"));
    // The image's default is the shipped blob: leave the variable unset then, so a build by
    // `tests/firmware/run-qemu.sh` is reused as it is.
    let default = std::fs::canonicalize(root.join("weights/compact.blob")).ok();
    if default.as_ref() == Some(&blob) {
        cargo.env_remove("YOPO_FW_BLOB");
    } else {
        cargo.env("YOPO_FW_BLOB", &blob);
    }
    let status = cargo
        // The host build's flags and wrappers are not the firmware's.
        .env_remove("RUSTFLAGS")
        .env_remove("RUSTC_WORKSPACE_WRAPPER")
        .env_remove("CARGO_TARGET_DIR")
        .status()
        .context("running cargo for the firmware image")?;
    if !status.success() {
        bail!(
            "building the co-processor image failed ({status}); it needs the thumbv7em-none-eabihf \
             target (`rustup target add thumbv7em-none-eabihf`)"
        );
    }
    Ok(root.join(IMAGE))
}

/// A scratch directory of one QEMU run, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Result<Scratch> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let dir = std::env::temp_dir().join(format!(
            "yopo-fw-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Scratch(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn mkfifo(path: &Path) -> Result<()> {
    let status = Command::new("mkfifo")
        .arg(path)
        .status()
        .context("running mkfifo")?;
    if !status.success() {
        bail!("mkfifo {} failed", path.display());
    }
    Ok(())
}

/// What the link reader thread hands over.
enum LinkEvent {
    Message(Message),
    Closed(String),
}

/// A running QEMU and its scratch directory. Dropping it waits up to 2 s for QEMU to exit,
/// then kills it, and removes the directory.
struct Qemu {
    child: Child,
    scratch: Scratch,
}

impl Qemu {
    /// The end of QEMU's output (the image's semihosting console).
    fn log(&self) -> String {
        let text = std::fs::read_to_string(self.scratch.0.join("qemu.log")).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(20)..].join("\n")
    }

    /// An error when QEMU has exited while this end waits for `what`.
    fn exited(&mut self, what: &str) -> Result<()> {
        match self.child.try_wait()? {
            Some(status) => bail!("QEMU exited ({status}) before {what}:\n{}", self.log()),
            None => Ok(()),
        }
    }

    /// The next item from a reader thread, waiting at most `timeout` while QEMU runs.
    fn next<T>(&mut self, rx: &Receiver<T>, timeout: Duration, what: &str) -> Result<T> {
        let deadline = Instant::now() + timeout;
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(x) => return Ok(x),
                Err(RecvTimeoutError::Disconnected) => {
                    bail!("the image's channel closed before {what}\n{}", self.log())
                }
                Err(RecvTimeoutError::Timeout) => {}
            }
            self.exited(what)?;
            if Instant::now() > deadline {
                bail!("no {what} within {timeout:?}:\n{}", self.log());
            }
        }
    }

    /// The image's connection to UART0.
    fn accept(&mut self, listener: &UnixListener, timeout: Duration) -> Result<UnixStream> {
        listener.set_nonblocking(true)?;
        let deadline = Instant::now() + timeout;
        loop {
            match listener.accept() {
                Ok((s, _)) => {
                    s.set_nonblocking(false)?;
                    return Ok(s);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) => return Err(e).context("accepting QEMU's UART0 connection"),
            }
            self.exited("connecting UART0")?;
            if Instant::now() > deadline {
                bail!(
                    "QEMU did not connect UART0 within {timeout:?}:\n{}",
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        // A bench.out reader still blocked in its open (the image never opened the FIFO) is
        // released by a writer that opens and closes at once; `O_NONBLOCK` (Linux's value)
        // makes that open fail instead of wait when no reader is there.
        use std::os::unix::fs::OpenOptionsExt;
        let _ = OpenOptions::new()
            .write(true)
            .custom_flags(0o4000)
            .open(self.scratch.0.join("bench.out"));
    }
}

/// One running image. Fields drop in order: closing `bench_in` ends the image, then `qemu`
/// waits for it (or kills it).
struct Session {
    link_tx: UnixStream,
    link_rx: Receiver<LinkEvent>,
    bench_in: File,
    bench_rx: Receiver<Result<(Kind, Vec<u8>), String>>,
    answer_timeout: Duration,
    qemu: Qemu,
}

impl Session {
    fn start(options: &FirmwareOptions) -> Result<Session> {
        if !options.image.exists() {
            bail!(
                "no co-processor image at {} (build it with `cargo build --release --bin \
                 coprocessor` in tests/firmware)",
                options.image.display()
            );
        }
        let scratch = Scratch::new()?;
        let sock = scratch.0.join("fc.sock");
        let listener = UnixListener::bind(&sock)
            .with_context(|| format!("listening on {}", sock.display()))?;
        for f in ["bench.in", "bench.out"] {
            mkfifo(&scratch.0.join(f))?;
        }
        // Read-write: opening never blocks, and the image's reader sees the end of the file only
        // when this handle is dropped.
        let bench_in = OpenOptions::new()
            .read(true)
            .write(true)
            .open(scratch.0.join("bench.in"))
            .context("opening bench.in")?;
        let log = File::create(scratch.0.join("qemu.log")).context("creating qemu.log")?;
        let child = Command::new(&options.qemu)
            .args(["-cpu", "cortex-m7", "-machine", "mps2-an500", "-nographic"])
            .args(["-monitor", "none", "-icount", "shift=0"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .arg("-kernel")
            .arg(std::fs::canonicalize(&options.image)?)
            .arg("-chardev")
            .arg(format!("socket,id=fc,path={}", sock.display()))
            .args(["-serial", "chardev:fc"])
            .current_dir(&scratch.0)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| {
                format!(
                    "starting {} (apt-get install qemu-system-arm)",
                    options.qemu
                )
            })?;
        let mut qemu = Qemu { child, scratch };
        let stream = qemu.accept(&listener, options.connect_timeout)?;
        let link_tx = stream.try_clone()?;
        let (tx, link_rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut buf = [0u8; DECODER_BUFFER_LEN];
            let mut link = UartLink::new(FromStd::new(stream), &mut buf);
            loop {
                let event = match link.recv() {
                    Ok(m) => LinkEvent::Message(m),
                    // A refused frame: the link resynchronises.
                    Err(UartError::Frame(_)) => continue,
                    Err(UartError::Eof) => LinkEvent::Closed("the image closed UART0".into()),
                    Err(UartError::Io(e)) => LinkEvent::Closed(format!("UART0: {e}")),
                };
                let closed = matches!(event, LinkEvent::Closed(_));
                if tx.send(event).is_err() || closed {
                    return;
                }
            }
        });
        // bench.out: the open returns once the image has opened it for writing; it reads the end
        // of the file when QEMU exits.
        let out_path = qemu.scratch.0.join("bench.out");
        let (tx, bench_rx) = mpsc::channel();
        std::thread::spawn(move || {
            let file = match File::open(&out_path) {
                Ok(f) => f,
                Err(e) => {
                    let _ = tx.send(Err(format!("opening bench.out: {e}")));
                    return;
                }
            };
            let mut io = FromStd::new(file);
            let mut buf = vec![0u8; 4096];
            loop {
                let r = bench::read_frame(&mut io, &mut buf)
                    .map(|(k, p)| (k, p.to_vec()))
                    .map_err(|e| format!("bench.out: {e}"));
                let end = r.is_err();
                if tx.send(r).is_err() || end {
                    return;
                }
            }
        });
        Ok(Session {
            link_tx,
            link_rx,
            bench_in,
            bench_rx,
            answer_timeout: options.answer_timeout,
            qemu,
        })
    }

    fn send_link(&mut self, msg: &Message) -> Result<()> {
        let mut wire = [0u8; MAX_ENCODED_FRAME + 1];
        let n = encode(msg, &mut wire[1..]).context("encoding a link frame")?;
        // A leading delimiter, as the core's UART transport sends.
        self.link_tx
            .write_all(&wire[..n + 1])
            .context("writing to the image's UART0")
    }

    fn send_bench(&mut self, kind: Kind, msg: &impl serde::Serialize, tail: &[u8]) -> Result<()> {
        let mut io = FromStd::new(&mut self.bench_in);
        bench::write_message(&mut io, kind, msg, tail).context("writing bench.in")
    }

    /// The next bench frame from the image, which must be of `kind`.
    fn bench_answer<T: serde::de::DeserializeOwned>(&mut self, kind: Kind) -> Result<T> {
        let what = format!("a {kind:?} from the image");
        let (k, payload) = self
            .qemu
            .next(&self.bench_rx, self.answer_timeout, &what)?
            .map_err(|e| anyhow::anyhow!("{e}\n{}", self.qemu.log()))?;
        if k != kind {
            bail!("the image answered {k:?}, expected {kind:?}");
        }
        bench::message::<T, ()>(&payload)
            .map_err(|_| anyhow::anyhow!("{what} that does not decode"))
    }

    /// Link messages up to the first that `stop` takes; counts heartbeats and faults.
    fn link_until(
        &mut self,
        tally: &mut FirmwareTally,
        mut stop: impl FnMut(&Message) -> bool,
    ) -> Result<Message> {
        let deadline = Instant::now() + self.answer_timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.qemu.next(&self.link_rx, left, "an answer on UART0")? {
                LinkEvent::Message(m) => {
                    match m {
                        Message::Heartbeat(_) => tally.heartbeats += 1,
                        Message::Fault(_) => tally.faults += 1,
                        _ => {}
                    }
                    if stop(&m) {
                        return Ok(m);
                    }
                }
                LinkEvent::Closed(why) => bail!("{why}\n{}", self.qemu.log()),
            }
        }
    }
}

/// The co-processor image flying the simulator, with the host core beside it.
pub struct FirmwarePlanner<'b> {
    session: Session,
    host: Int8Planner<'b>,
    config: PlannerConfig,
    tally: Arc<Mutex<FirmwareTally>>,
    state_seq: u32,
    frame_seq: u32,
    last_instructions: Option<u64>,
    errors: u32,
    /// The bench failed (QEMU gone, a channel closed): every later frame gets a failed plan.
    broken: bool,
}

impl<'b> FirmwarePlanner<'b> {
    /// Starts QEMU with the image, checks that it embeds `blob`, and configures its planner.
    /// With `memory` the states carry the estimated pose, so the image plans with its obstacle
    /// memory (the image's default configuration: `memory` must be
    /// [`MemoryConfig::DEFAULT`]).
    pub fn start(
        options: &FirmwareOptions,
        blob: &'b [u8],
        config: PlannerConfig,
        memory: Option<MemoryConfig>,
        tally: Arc<Mutex<FirmwareTally>>,
    ) -> Result<Self> {
        if let Some(m) = memory {
            anyhow::ensure!(
                m == MemoryConfig::DEFAULT,
                "the image's obstacle memory has the default configuration, not {m:?}"
            );
        }
        let mut session = Session::start(options)?;
        session.send_bench(Kind::Configure, &config, &[])?;
        let ready: Ready = session.bench_answer(Kind::Ready)?;
        let crc = blob
            .get(16..20)
            .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        if ready.model_bytes as usize != blob.len() || ready.model_crc != crc {
            bail!(
                "the image embeds another model ({} bytes, CRC {:08x}) than the blob flown ({} \
                 bytes, CRC {crc:08x}): rebuild it with YOPO_FW_BLOB",
                ready.model_bytes,
                ready.model_crc,
                blob.len()
            );
        }
        if !ready.self_test_passed {
            bail!("the image's boot self-test failed:\n{}", session.qemu.log());
        }
        if !ready.configured {
            bail!("the image refused the planner configuration {config:?}");
        }
        // The image runs the recovery and the memory with their default configurations; so
        // does the host.
        let host = Int8Planner::new(blob, config)?
            .with_recovery(Some(yopo_core::recovery::RecoveryConfig::DEFAULT))?
            .with_memory(memory)?;
        {
            let mut t = tally
                .lock()
                .map_err(|_| anyhow::anyhow!("tally poisoned"))?;
            t.images += 1;
        }
        Ok(FirmwarePlanner {
            session,
            host,
            config,
            tally,
            state_seq: 0,
            frame_seq: 0,
            last_instructions: None,
            errors: 0,
            broken: false,
        })
    }

    /// Plans one frame on the image and on the host core; the image's plan (`None` when it
    /// refused) and whether the two agree.
    fn plan_both(&mut self, input: &PlannerInput<'_>) -> Result<Option<Plan>> {
        let state = StateMsg {
            seq: self.state_seq,
            timestamp_us: (f64::from(input.time) * 1e6).round() as u64,
            vel: input.vel,
            acc: input.acc,
            goal: input.goal,
            pose: self.host.remembers().then(|| sim_pose(input).into()),
        };
        self.state_seq = self.state_seq.wrapping_add(1);
        let frame = sim_frame(input)?;
        let frame = frame.frame();
        let header = FrameHeader::of(self.frame_seq, state.seq, &frame);
        self.frame_seq = self.frame_seq.wrapping_add(1);
        self.session.send_link(&Message::State(state))?;
        self.session.send_bench(Kind::Frame, &header, frame.data)?;
        let report: Report = self.session.bench_answer(Kind::Report)?;
        let mut tally = FirmwareTally::default();
        let answer = match report.outcome {
            Outcome::Planned => {
                let seq = report.plan_seq;
                match self.session.link_until(
                    &mut tally,
                    |m| matches!(m, Message::Plan(p) if p.seq == seq),
                )? {
                    Message::Plan(p) => Some(p),
                    _ => None,
                }
            }
            _ => None,
        };
        let host = self.host.plan_posed(
            state.timestamp_us,
            &frame,
            &sim_state(input),
            state.pose().as_ref(),
        );
        let note = match (&answer, &host) {
            (Some(fw), Ok(h)) => {
                let want = PlanMsg::from_plan(fw.seq, &state, h);
                (*fw != want).then(|| format!("frame {}: plan {fw:?}, host {want:?}", header.seq))
            }
            (None, Err(_)) => None,
            (Some(_), Err(e)) => Some(format!(
                "frame {}: planned, the host refused: {e}",
                header.seq
            )),
            (None, Ok(_)) => Some(format!(
                "frame {}: {:?}, the host planned",
                header.seq, report.outcome
            )),
        };
        match &answer {
            Some(_) => {
                tally.plans += 1;
                tally.instructions.push(report.total);
            }
            None if note.is_none() => tally.refused += 1,
            None => {}
        }
        if let Some(n) = note {
            tally.mismatches += 1;
            if tally.mismatch_notes.len() < 5 {
                tally.mismatch_notes.push(n);
            }
        }
        self.last_instructions = answer.is_some().then_some(report.total);
        let mut shared = self
            .tally
            .lock()
            .map_err(|_| anyhow::anyhow!("tally poisoned"))?;
        merge(&mut shared, tally);
        Ok(answer.map(|p| p.plan()))
    }
}

/// Adds `b` (one plan's counts) into `a`.
fn merge(a: &mut FirmwareTally, b: FirmwareTally) {
    a.plans += b.plans;
    a.refused += b.refused;
    a.mismatches += b.mismatches;
    a.instructions.extend(b.instructions);
    a.heartbeats += b.heartbeats;
    a.faults += b.faults;
    a.images += b.images;
    for n in b.mismatch_notes {
        if a.mismatch_notes.len() < 5 {
            a.mismatch_notes.push(n);
        }
    }
}

impl crate::sim::planner::Planner for FirmwarePlanner<'_> {
    fn name(&self) -> &str {
        "firmware"
    }
    fn needs_depth(&self) -> bool {
        true
    }
    fn reset(&mut self) {
        // One episode per image: a new episode starts a new planner.
        self.host.reset();
    }
    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
        let result = if self.broken {
            Err(anyhow::anyhow!("the bench failed earlier in this episode"))
        } else {
            self.plan_both(input)
        };
        match result {
            Ok(Some(p)) => p,
            Ok(None) => {
                self.last_instructions = None;
                failed_plan(
                    "firmware",
                    &mut self.errors,
                    &self.config,
                    &sim_state(input),
                    &anyhow::anyhow!("the image refused the frame"),
                )
            }
            Err(e) => {
                // The bench itself failed: a failed plan, and the run ends with the error.
                self.last_instructions = None;
                let first = !self.broken;
                self.broken = true;
                if let (true, Ok(mut t)) = (first, self.tally.lock()) {
                    t.mismatches += 1;
                    if t.mismatch_notes.len() < 5 {
                        t.mismatch_notes.push(format!("bench failure: {e:#}"));
                    }
                }
                failed_plan(
                    "firmware",
                    &mut self.errors,
                    &self.config,
                    &sim_state(input),
                    &e,
                )
            }
        }
    }
    fn instructions(&self) -> Option<u64> {
        self.last_instructions
    }
}

/// Minimum, mean, median, 95th percentile and maximum.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Smallest.
    pub min: f64,
    /// Mean.
    pub mean: f64,
    /// Median (nearest rank).
    pub p50: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// Of `v` (all zero when empty).
    pub fn of(v: &[f64]) -> Spread {
        if v.is_empty() {
            return Spread::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Spread {
            min: s[0],
            mean: s.iter().sum::<f64>() / s.len() as f64,
            p50: rank(0.5),
            p95: rank(0.95),
            max: s[s.len() - 1],
        }
    }
}

/// The figures of one firmware-in-the-loop run, beside the timing model's.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FirmwareSummary {
    /// Episodes flown, arrived, and the success rate with its 95 % Wilson interval.
    pub episodes: usize,
    /// See [`FirmwareSummary::episodes`].
    pub arrived: usize,
    /// See [`FirmwareSummary::episodes`].
    pub success_rate: f32,
    /// See [`FirmwareSummary::episodes`].
    pub ci95: [f32; 2],
    /// Frames the image planned.
    pub plans: u64,
    /// Frames the image and the host core both refused.
    pub refused: u64,
    /// Frames where the image and the host core disagree (must be 0).
    pub mismatches: u64,
    /// Heartbeats and faults the image sent.
    pub heartbeats: u64,
    /// See [`FirmwareSummary::heartbeats`].
    pub faults: u64,
    /// Instructions per plan as the image counted them.
    pub instructions: Spread,
    /// The same as compute time at the timing model's clock and CPI (ms).
    pub compute_ms: Spread,
    /// Timing model (`m7-480`, ...), its instructions per plan and compute time (ms).
    pub model: String,
    /// See [`FirmwareSummary::model`].
    pub model_instructions: u64,
    /// See [`FirmwareSummary::model`].
    pub model_compute_ms: f64,
    /// `(mean measured - model) / model`, and the same for the largest plan (%).
    pub mean_vs_model_pct: f64,
    /// See [`FirmwareSummary::mean_vs_model_pct`].
    pub max_vs_model_pct: f64,
    /// Mean time between plans and from state to active plan over the episodes (ms).
    pub plan_period_ms: f32,
    /// See [`FirmwareSummary::plan_period_ms`].
    pub latency_ms: f32,
    /// Wall time of the run (s) and QEMU processes started.
    pub wall_s: f32,
    /// See [`FirmwareSummary::wall_s`].
    pub images: u64,
}

impl FirmwareSummary {
    /// The summary of `tally` from a suite flown with `timing`.
    pub fn new(
        tally: &FirmwareTally,
        timing: &super::timing::Timing,
        result: &super::suite::SuiteResult,
    ) -> FirmwareSummary {
        let (model, instructions, per_instruction_s) = match timing {
            super::timing::Timing::Coprocessor(c) => {
                (c.name.to_string(), c.instructions, c.cpi / c.clock_hz)
            }
            super::timing::Timing::Host { .. } => ("host".to_string(), 0, 1.0 / 480e6),
        };
        let counts: Vec<f64> = tally.instructions.iter().map(|&n| n as f64).collect();
        let ms: Vec<f64> = counts.iter().map(|n| n * per_instruction_s * 1e3).collect();
        let spread = Spread::of(&counts);
        let pct = |x: f64| {
            if instructions == 0 {
                0.0
            } else {
                (x - instructions as f64) / instructions as f64 * 100.0
            }
        };
        let o = &result.overall;
        FirmwareSummary {
            episodes: o.episodes,
            arrived: o.arrived,
            success_rate: o.success_rate,
            ci95: o.ci95,
            plans: tally.plans,
            refused: tally.refused,
            mismatches: tally.mismatches,
            heartbeats: tally.heartbeats,
            faults: tally.faults,
            instructions: spread,
            compute_ms: Spread::of(&ms),
            model,
            model_instructions: instructions,
            model_compute_ms: instructions as f64 * per_instruction_s * 1e3,
            mean_vs_model_pct: pct(spread.mean),
            max_vs_model_pct: pct(spread.max),
            plan_period_ms: o.plan_period_s * 1e3,
            latency_ms: o.latency_s * 1e3,
            wall_s: result.wall_s,
            images: tally.images,
        }
    }

    /// The summary as text.
    pub fn text(&self) -> String {
        let c = &self.compute_ms;
        format!(
            "firmware in the loop: {} episodes, {} arrived ({:.1} %, 95 % CI {:.1}-{:.1} %), \
             {} QEMU runs, {:.0} s wall\n  \
             plans from the image {}, refused by both {}, MISMATCHES with the host core {}; \
             heartbeats {}, faults {}\n  \
             instructions per plan (the image's own count): min {:.2} M, mean {:.2} M, p50 {:.2} M, \
             p95 {:.2} M, max {:.2} M\n  \
             compute at the {} clock: min {:.1} ms, mean {:.1} ms, p50 {:.1} ms, p95 {:.1} ms, \
             max {:.1} ms\n  \
             timing model {}: {:.2} M instructions = {:.1} ms per plan; measured mean {:+.1} %, \
             max {:+.1} %\n  \
             plan period {:.0} ms, state to active plan {:.0} ms (episode means)\n",
            self.episodes,
            self.arrived,
            self.success_rate * 100.0,
            self.ci95[0] * 100.0,
            self.ci95[1] * 100.0,
            self.images,
            self.wall_s,
            self.plans,
            self.refused,
            self.mismatches,
            self.heartbeats,
            self.faults,
            self.instructions.min / 1e6,
            self.instructions.mean / 1e6,
            self.instructions.p50 / 1e6,
            self.instructions.p95 / 1e6,
            self.instructions.max / 1e6,
            self.model,
            c.min,
            c.mean,
            c.p50,
            c.p95,
            c.max,
            self.model,
            self.model_instructions as f64 / 1e6,
            self.model_compute_ms,
            self.mean_vs_model_pct,
            self.max_vs_model_pct,
            self.plan_period_ms,
            self.latency_ms,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_use_nearest_ranks() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        let s = Spread::of(&v);
        assert_eq!((s.min, s.p50, s.p95, s.max), (1.0, 10.0, 19.0, 20.0));
        assert_eq!(s.mean, 10.5);
        assert_eq!(Spread::of(&[]), Spread::default());
        assert_eq!(Spread::of(&[7.0]).p95, 7.0);
    }

    fn script(dir: &Path, name: &str, body: &str) -> String {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join(name);
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        p.display().to_string()
    }

    fn options(qemu: String) -> FirmwareOptions {
        FirmwareOptions {
            qemu,
            connect_timeout: Duration::from_millis(500),
            // Any existing file stands for the image: these QEMUs never load it.
            ..FirmwareOptions::new(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"))
        }
    }

    #[test]
    fn bench_failures_are_clear_errors_and_qemu_is_stopped() {
        let dir = Scratch::new().unwrap();
        let err = |o: &FirmwareOptions| format!("{:#}", Session::start(o).err().unwrap());

        let missing = FirmwareOptions::new(dir.0.join("no-such.elf"));
        assert!(
            err(&missing).contains("no co-processor image"),
            "{}",
            err(&missing)
        );

        let e = err(&options(dir.0.join("no-qemu").display().to_string()));
        assert!(e.contains("apt-get install qemu-system-arm"), "{e}");

        let exits = script(&dir.0, "exits", "echo cannot load the image; exit 3");
        let e = err(&options(exits));
        assert!(
            e.contains("QEMU exited") && e.contains("cannot load the image"),
            "{e}"
        );

        // A QEMU that never connects: the error names the timeout, and the process is gone.
        let pid_file = dir.0.join("pid");
        let hangs = script(
            &dir.0,
            "hangs",
            &format!("echo $$ > {}; exec sleep 30", pid_file.display()),
        );
        let t0 = Instant::now();
        let e = err(&options(hangs));
        assert!(e.contains("did not connect UART0"), "{e}");
        assert!(t0.elapsed() < Duration::from_secs(10));
        let pid = std::fs::read_to_string(&pid_file).unwrap();
        assert!(
            !Path::new(&format!("/proc/{}", pid.trim())).exists(),
            "QEMU (pid {pid}) still runs"
        );
    }
}
