//! The link soak: the closed loop flown through a faulty serial line, for as many link frames
//! as asked.
//!
//! Two ends talk through the core's real transport ([`UartLink`]: leading delimiter, COBS,
//! CRC-32C, the streaming decoder) over two [`Channel`]s, one per direction, each with its
//! own seeded [`FaultModel`]:
//!
//! ```text
//!   flight controller  --states 100 Hz, heartbeats 10 Hz-->  [channel up]    --> co-processor
//!   (quad, 50 Hz PD)   <--plans, heartbeats, faults------   [channel down]  <-- (int8 planner)
//! ```
//!
//! * **The flight controller** sends the vehicle's state (FLU body frame, the last commanded
//!   acceleration, the goal) every 10 ms and a heartbeat every 100 ms. It flies the newest
//!   plan it has received while [`PlanMsg::is_current`], put in the world with the pose it had
//!   at the plan's state stamp. When it has no current plan, or the planner is lost
//!   ([`PeerWatch`]: 3 missed heartbeats) or reports `Failed`, it runs its failsafe: hold the
//!   position where the failsafe began, at zero velocity.
//! * **The co-processor** keeps the newest state its [`StateWatch`] accepts and plans on the
//!   camera's 30 Hz frames at the firmware's timing: one plan at a time, `compute_us` each (the
//!   compact model's M7 budget), frames that arrive while it is busy are dropped. Its
//!   [`InferenceWatch`] times each inference; when states stop it sends the `StateTimeout` fault
//!   and the watch's braking plan. It runs the model's boot self-test when it (re)starts.
//! * **Restarts**: at a given time one end goes silent (the co-processor for its boot and
//!   self-test, [`PLANNER_BOOT_US`]; the flight controller's link task for
//!   [`FC_LINK_RESTART_US`]) and comes back with a fresh decoder, sequence numbers from 0 and
//!   its clock from 0.
//! * **Episodes**: the drone flies from the start to the goal of a generated world; on
//!   arrival, collision or timeout it starts again in the next world (the link runs on).
//!
//! What is checked, frame by frame: every frame either end accepts is bit for bit a frame the
//! other end sent (a corrupted frame that passed the CRC would not be); every plan the flight
//! controller acts on is one the co-processor sent; at every control step the plan flown is
//! within its duration. Recovery times are measured from the end of each noise burst and from
//! each restart to the next accepted state and the next plan acted on.
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::hash::{DefaultHasher, Hash, Hasher};

use anyhow::Result;
use embedded_io::{ErrorType, Read, ReadReady, Write};
use glam::{Mat3, Vec3};
use yopo_core::config::PlannerConfig;
use yopo_core::link::uart::{UartError, UartLink};
use yopo_core::link::watch::{InferenceWatch, PeerWatch, StateRefusal, StateWatch, WatchConfig};
use yopo_core::link::{
    encode, Fault, FaultCode, Health, Heartbeat, LinkError, Message, PlanMsg, Role, StateMsg,
    DECODER_BUFFER_LEN, MAX_ENCODED_FRAME,
};

use super::channel::{Channel, ChannelStats, FaultModel};
use super::control::{acc_command, Gains, RefPoint, CONTROL_DT};
use super::planners::Int8Planner;
use super::quad::{Command, QuadParams, QuadState};
use super::yaw::YawPolicy;
use crate::world::camera::{CoreFrame, DepthCamera, SIM_ENCODING};
use crate::world::{MazeKind, World, WorldParams, GOAL, START};

/// Silence of a restarting co-processor: boot, blob validation and the boot self-test (µs).
pub const PLANNER_BOOT_US: u64 = 250_000;
/// Silence of a restarting flight-controller link task (µs).
pub const FC_LINK_RESTART_US: u64 = 50_000;

const STEP_US: u64 = 1_000;
const STATE_EVERY_US: u64 = 10_000;
const HEARTBEAT_EVERY_US: u64 = 100_000;
const CONTROL_EVERY_US: u64 = 20_000;
/// Camera frames at 30 Hz: frame `k` at `k * 100_000 / 3` µs.
const FRAME_NUM: u64 = 100_000;
const FRAME_DEN: u64 = 3;
/// Speed below which the failsafe's hold counts as reached (m/s).
const HOVER_SPEED: f32 = 0.3;

/// One soak run.
#[derive(Clone, Debug)]
pub struct SoakParams {
    /// Link frames to send, both directions together.
    pub frames: u64,
    /// Seed of the channels and of the worlds.
    pub seed: u64,
    /// Maze of the worlds flown.
    pub maze: MazeKind,
    /// Planner configuration (deploy speed).
    pub config: PlannerConfig,
    /// Flight controller -> co-processor line.
    pub up: FaultModel,
    /// Co-processor -> flight controller line.
    pub down: FaultModel,
    /// Restart the co-processor at this time (s of the soak).
    pub restart_planner_at_s: Option<f64>,
    /// Restart the flight controller's link task at this time (s).
    pub restart_fc_at_s: Option<f64>,
    /// Compute time of one plan on the co-processor (µs).
    pub compute_us: u64,
    /// Watchdog figures of both ends.
    pub watch: WatchConfig,
    /// Episode timeout (s).
    pub episode_timeout_s: f64,
}

/// Count, mean and maximum of a set of durations (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Durations {
    /// How many.
    pub n: u64,
    /// Mean (ms).
    pub mean_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
}

impl Durations {
    fn of(v: &[u64]) -> Durations {
        if v.is_empty() {
            return Durations::default();
        }
        let sum: u64 = v.iter().sum();
        Durations {
            n: v.len() as u64,
            mean_ms: sum as f64 / v.len() as f64 / 1000.0,
            max_ms: v.iter().copied().max().unwrap_or(0) as f64 / 1000.0,
        }
    }
}

/// What one direction of the link carried.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DirectionReport {
    /// Frames the sender sent.
    pub frames_sent: u64,
    /// Frames the receiver accepted.
    pub accepted: u64,
    /// Frames the receiver refused, by reason.
    pub refused: BTreeMap<String, u64>,
    /// Accepted frames that are not bit for bit a frame the sender sent (must be 0).
    pub corrupted_accepted: u64,
    /// What the line did.
    pub channel: ChannelStats,
}

/// What a soak saw.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SoakReport {
    /// Simulated time (s).
    pub seconds: f64,
    /// Flight controller -> co-processor.
    pub up: DirectionReport,
    /// Co-processor -> flight controller.
    pub down: DirectionReport,
    /// States the co-processor's watch accepted.
    pub states_accepted: u64,
    /// States its watch refused, by reason.
    pub states_refused: BTreeMap<String, u64>,
    /// Plans the co-processor made and sent.
    pub plans_sent: u64,
    /// Braking plans it sent because states went stale.
    pub braking_plans_sent: u64,
    /// Camera frames dropped because the co-processor was busy or had no current state.
    pub frames_not_planned: u64,
    /// Plans the flight controller received.
    pub plans_received: u64,
    /// Plans it flew.
    pub plans_acted_on: u64,
    /// Plans it acted on that the co-processor never sent (must be 0).
    pub plans_acted_not_sent: u64,
    /// Plans it refused as no longer current.
    pub plans_refused_stale: u64,
    /// Plans it refused as older than the one it flies.
    pub plans_refused_older: u64,
    /// Plans it refused because it had no pose at their state stamp (e.g. after its restart).
    pub plans_refused_unknown_state: u64,
    /// Control steps that flew a plan past its duration (must be 0).
    pub stale_control_steps: u64,
    /// Control steps in the failsafe (hold).
    pub failsafe_steps: u64,
    /// Times the failsafe began (every episode starts in it, hovering until its first plan).
    pub failsafe_entries: u64,
    /// Of those, entries while moving (faster than 0.3 m/s): a lost planner or plan in flight.
    pub failsafe_in_flight: u64,
    /// From each in-flight entry to a speed below 0.3 m/s, when it got there (ms).
    pub failsafe_to_hover: Durations,
    /// In-flight entries that a new plan ended before the drone had come to a hover.
    pub failsafe_resumed_before_hover: u64,
    /// Times the flight controller declared the planner lost.
    pub planner_lost: u64,
    /// Faults the flight controller received, by code.
    pub faults: BTreeMap<String, u64>,
    /// Episodes flown, and how they ended.
    pub episodes: u64,
    /// Episodes that arrived.
    pub arrived: u64,
    /// Episodes that collided.
    pub collided: u64,
    /// Episodes that timed out.
    pub timed_out: u64,
    /// From the end of each burst on the up line to the next state accepted.
    pub recovery_burst_up: Durations,
    /// From the end of each burst on the down line to the next plan acted on.
    pub recovery_burst_down: Durations,
    /// From the co-processor's restart to the next plan acted on (boot included).
    pub recovery_planner_restart: Durations,
    /// From the flight controller's restart to the next state accepted.
    pub recovery_fc_restart_state: Durations,
    /// From the flight controller's restart to the next plan acted on.
    pub recovery_fc_restart_plan: Durations,
    /// Boot self-tests run by the co-processor, and how many passed.
    pub self_tests: (u64, u64),
}

impl SoakReport {
    /// The checks the soak exists for: no corrupted frame accepted, no plan acted on that was
    /// not sent, no stale plan flown. `Err` lists what failed.
    pub fn verdict(&self) -> Result<(), String> {
        let mut bad = Vec::new();
        if self.up.corrupted_accepted + self.down.corrupted_accepted > 0 {
            bad.push(format!(
                "{} corrupted frames accepted",
                self.up.corrupted_accepted + self.down.corrupted_accepted
            ));
        }
        if self.plans_acted_not_sent > 0 {
            bad.push(format!(
                "{} plans acted on that were never sent",
                self.plans_acted_not_sent
            ));
        }
        if self.stale_control_steps > 0 {
            bad.push(format!(
                "{} control steps flew a stale plan",
                self.stale_control_steps
            ));
        }
        if self.self_tests.0 != self.self_tests.1 {
            bad.push("a boot self-test failed".into());
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(bad.join("; "))
        }
    }
}

/// One end's serial port: bytes in from its channel, bytes out to it.
#[derive(Default)]
struct Port {
    rx: VecDeque<u8>,
    tx: Vec<u8>,
}

impl ErrorType for Port {
    type Error = core::convert::Infallible;
}

impl Read for Port {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error> {
        let n = buf.len().min(self.rx.len());
        for (dst, src) in buf.iter_mut().zip(self.rx.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }
}

impl ReadReady for Port {
    fn read_ready(&mut self) -> Result<bool, Self::Error> {
        Ok(!self.rx.is_empty())
    }
}

impl Write for Port {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.tx.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

fn frame_hash(frame: &[u8]) -> u64 {
    let mut h = DefaultHasher::new();
    frame.hash(&mut h);
    h.finish()
}

/// The frame bytes of `msg` (closing delimiter included, as the sender's `encode`).
fn wire(msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_ENCODED_FRAME];
    match encode(msg, &mut out) {
        Ok(n) => out.get(..n).unwrap_or(&[]).to_vec(),
        Err(_) => Vec::new(),
    }
}

fn refusal_name(e: &LinkError) -> String {
    match e {
        LinkError::Postcard(_) => "Postcard".into(),
        LinkError::BadVersion(_) => "BadVersion".into(),
        LinkError::UnknownMessage(_) => "UnknownMessage".into(),
        other => format!("{other:?}"),
    }
}

/// Sends `msg` on `link` and queues its bytes on `line`; records the frame as sent.
fn send(
    link: &mut UartLink<'_, Port>,
    line: &mut Channel,
    now: u64,
    msg: &Message,
    sent: &mut HashSet<u64>,
    report: &mut DirectionReport,
) {
    if link.send(msg).is_err() {
        return;
    }
    let bytes = std::mem::take(&mut link.io_mut().tx);
    if let Some(frame) = bytes.get(1..) {
        sent.insert(frame_hash(frame));
    }
    report.frames_sent += 1;
    line.send(now, &bytes);
}

/// Receives every frame `link` can close now, each with whether it is bit for bit a frame in
/// `sent` (a frame that is not counts as a corrupted frame accepted).
fn receive(
    link: &mut UartLink<'_, Port>,
    sent: &HashSet<u64>,
    report: &mut DirectionReport,
) -> Vec<(Message, bool)> {
    let mut got = Vec::new();
    loop {
        match link.poll() {
            Ok(Some(m)) => {
                report.accepted += 1;
                let was_sent = sent.contains(&frame_hash(&wire(&m)));
                report.corrupted_accepted += u64::from(!was_sent);
                got.push((m, was_sent));
            }
            Ok(None) => break,
            Err(UartError::Frame(e)) => {
                *report.refused.entry(refusal_name(&e)).or_default() += 1;
            }
            Err(UartError::Io(never)) => match never {},
            Err(UartError::Eof) => break,
        }
    }
    got
}

/// A plan the flight controller flies: the message and the pose it had at its state stamp.
#[derive(Clone, Copy)]
struct Active {
    msg: PlanMsg,
    origin: Vec3,
    rot: Mat3,
}

impl Active {
    fn sample(&self, fc_now: u64) -> RefPoint {
        let plan = self.msg.plan();
        let (p, _) = plan.sample(self.msg.age_s(fc_now));
        RefPoint {
            pos: self.origin + self.rot * Vec3::from(p.p),
            vel: self.rot * Vec3::from(p.v),
            acc: self.rot * Vec3::from(p.a),
            jerk: Vec3::ZERO,
        }
    }
}

/// The flight controller's link state (everything a restart resets).
struct FcLink {
    epoch: u64,
    peer: PeerWatch,
    planner_health: Health,
    active: Option<Active>,
    /// (FC stamp, position, attitude) of the recent states it sent.
    history: VecDeque<(u64, Vec3, Mat3)>,
    seq: u32,
    hb_seq: u32,
    last_state: u64,
    last_hb: u64,
}

impl FcLink {
    fn new(t: u64, watch: WatchConfig) -> FcLink {
        FcLink {
            epoch: t,
            peer: PeerWatch::new(watch),
            planner_health: Health::Starting,
            active: None,
            history: VecDeque::new(),
            seq: 0,
            hb_seq: 0,
            last_state: 0,
            last_hb: 0,
        }
    }

    fn pose_at(&self, stamp: u64) -> Option<(Vec3, Mat3)> {
        let (ts, p, r) = self
            .history
            .iter()
            .min_by_key(|(ts, _, _)| ts.abs_diff(stamp))?;
        (ts.abs_diff(stamp) <= STATE_EVERY_US * 5).then_some((*p, *r))
    }
}

/// The co-processor's state (everything a restart resets).
struct PlannerEnd {
    epoch: u64,
    watch: StateWatch,
    inference: InferenceWatch,
    busy_until: u64,
    pending: Option<(u64, PlanMsg)>,
    seq: u32,
    hb_seq: u32,
    fault_seq: u32,
    last_hb: u64,
    self_test_ok: bool,
}

impl PlannerEnd {
    fn new(t: u64, watch: WatchConfig, self_test_ok: bool) -> PlannerEnd {
        PlannerEnd {
            epoch: t,
            watch: StateWatch::new(watch),
            inference: InferenceWatch::new(watch),
            busy_until: t,
            pending: None,
            seq: 0,
            hb_seq: 0,
            fault_seq: 0,
            last_hb: 0,
            self_test_ok,
        }
    }

    fn fault(&mut self, now: u64, code: FaultCode, detail: u32) -> Message {
        let f = Fault {
            seq: self.fault_seq,
            code,
            detail,
            timestamp_us: now,
        };
        self.fault_seq = self.fault_seq.wrapping_add(1);
        Message::Fault(f)
    }
}

/// The first time in `times` (sorted) at or after `t`, minus `t`.
fn first_after(times: &[u64], t: u64) -> Option<u64> {
    let i = times.partition_point(|&x| x < t);
    times.get(i).map(|&x| x - t)
}

/// Runs a soak; `on_frames(sent)` is called every simulated second (progress).
pub fn run(params: &SoakParams, blob: &[u8], mut on_frames: impl FnMut(u64)) -> Result<SoakReport> {
    params.up.validate()?;
    params.down.validate()?;
    let mut report = SoakReport::default();
    let mut planner = Int8Planner::new(blob, params.config)?;
    let camera = DepthCamera::upstream();
    let quad_params = QuadParams::default();
    let gains = Gains::default();
    let yaw_policy = YawPolicy::default();
    let mut up = Channel::new(params.up, params.seed.wrapping_mul(2).wrapping_add(1));
    let mut down = Channel::new(params.down, params.seed.wrapping_mul(2).wrapping_add(2));
    let (mut sent_up, mut sent_down) = (HashSet::new(), HashSet::new());

    let mut fc_buf = [0u8; DECODER_BUFFER_LEN];
    let mut p_buf = [0u8; DECODER_BUFFER_LEN];
    let mut fc_link = UartLink::new(Port::default(), &mut fc_buf);
    let mut p_link = UartLink::new(Port::default(), &mut p_buf);
    let mut fc = FcLink::new(0, params.watch);
    let self_test = planner.self_test().is_ok();
    report.self_tests = (1, u64::from(self_test));
    let mut co = PlannerEnd::new(0, params.watch, self_test);

    let restart_at = |s: Option<f64>| s.map(|s| (s * 1e6) as u64);
    let planner_restart = restart_at(params.restart_planner_at_s);
    let fc_restart = restart_at(params.restart_fc_at_s);
    let mut planner_offline_until: Option<u64> = None;
    let mut fc_offline_until: Option<u64> = None;

    let mut episode = 0u64;
    let mut world = World::generate(&WorldParams::new(params.maze, params.seed));
    let mut quad = QuadState::hover(START, 0.0);
    let mut episode_start = 0u64;
    let mut cmd = Command {
        acc: Vec3::ZERO,
        yaw: 0.0,
    };
    let mut last_ref_acc = Vec3::ZERO;
    let mut failsafe: Option<(Vec3, u64, bool)> = None;
    let mut hover_times = Vec::new();
    let mut was_lost = true;
    // True times of events, for the recovery figures.
    let (mut state_accepts, mut plan_acts) = (Vec::new(), Vec::new());
    let mut inbox = Vec::new();
    let mut next_frame_k = 0u64;
    let mut last_progress = 0u64;

    let mut t = 0u64;
    while report.up.frames_sent + report.down.frames_sent < params.frames {
        // --- restarts --------------------------------------------------------------------
        if planner_restart == Some(t) {
            planner_offline_until = Some(t + PLANNER_BOOT_US);
        }
        if fc_restart == Some(t) {
            fc_offline_until = Some(t + FC_LINK_RESTART_US);
        }
        if planner_offline_until == Some(t) {
            planner_offline_until = None;
            planner.reset();
            let ok = planner.self_test().is_ok();
            report.self_tests.0 += 1;
            report.self_tests.1 += u64::from(ok);
            co = PlannerEnd::new(t, params.watch, ok);
            p_link = UartLink::new(Port::default(), &mut p_buf);
        }
        if fc_offline_until == Some(t) {
            fc_offline_until = None;
            fc = FcLink::new(t, params.watch);
            fc_link = UartLink::new(Port::default(), &mut fc_buf);
        }
        let planner_online = planner_offline_until.is_none();
        let fc_online = fc_offline_until.is_none();

        // --- the lines deliver -----------------------------------------------------------
        inbox.clear();
        up.recv(t, &mut inbox);
        if planner_online {
            p_link.io_mut().rx.extend(inbox.iter().copied());
        }
        inbox.clear();
        down.recv(t, &mut inbox);
        if fc_online {
            fc_link.io_mut().rx.extend(inbox.iter().copied());
        }

        // --- the flight controller ---------------------------------------------------------
        if fc_online {
            let fc_now = t - fc.epoch;
            for (m, was_sent) in receive(&mut fc_link, &sent_down, &mut report.down) {
                match m {
                    Message::Heartbeat(h) => {
                        fc.peer.heartbeat(fc_now);
                        fc.planner_health = h.health;
                    }
                    Message::Fault(f) => {
                        *report.faults.entry(format!("{:?}", f.code)).or_default() += 1;
                    }
                    Message::Plan(p) => {
                        report.plans_received += 1;
                        if !p.is_current(fc_now) {
                            report.plans_refused_stale += 1;
                        } else if fc
                            .active
                            .is_some_and(|a| p.state_timestamp_us < a.msg.state_timestamp_us)
                        {
                            report.plans_refused_older += 1;
                        } else if let Some((origin, rot)) = fc.pose_at(p.state_timestamp_us) {
                            report.plans_acted_not_sent += u64::from(!was_sent);
                            fc.active = Some(Active {
                                msg: p,
                                origin,
                                rot,
                            });
                            report.plans_acted_on += 1;
                            plan_acts.push(t);
                        } else {
                            report.plans_refused_unknown_state += 1;
                        }
                    }
                    Message::State(_) => {}
                }
            }
            if t >= fc.last_state + STATE_EVERY_US || fc.seq == 0 {
                fc.last_state = t;
                let att = quad.attitude();
                let inv = att.inverse();
                let s = StateMsg {
                    seq: fc.seq,
                    timestamp_us: fc_now,
                    vel: (inv * quad.vel).to_array(),
                    acc: (inv * last_ref_acc).to_array(),
                    goal: (inv * (GOAL - quad.pos)).to_array(),
                    // The soak's planner keeps no obstacle memory: no pose to share.
                    pose: None,
                };
                fc.seq = fc.seq.wrapping_add(1);
                fc.history
                    .push_back((fc_now, quad.pos, Mat3::from_quat(att)));
                while fc.history.len() > 300 {
                    fc.history.pop_front();
                }
                let m = Message::State(s);
                send(&mut fc_link, &mut up, t, &m, &mut sent_up, &mut report.up);
            }
            if t >= fc.last_hb + HEARTBEAT_EVERY_US || fc.hb_seq == 0 {
                fc.last_hb = t;
                let stats = fc_link.stats();
                let hb = Message::Heartbeat(Heartbeat::new(
                    fc.hb_seq,
                    Role::FlightController,
                    Health::Ok,
                    (fc_now / 1000) as u32,
                    stats,
                ));
                fc.hb_seq = fc.hb_seq.wrapping_add(1);
                send(&mut fc_link, &mut up, t, &hb, &mut sent_up, &mut report.up);
            }
        }

        // --- the co-processor --------------------------------------------------------------
        if planner_online {
            let p_now = t - co.epoch;
            let mut out: Vec<Message> = Vec::new();
            for (m, _) in receive(&mut p_link, &sent_up, &mut report.up) {
                if let Message::State(s) = m {
                    match co.watch.accept(&s, p_now) {
                        Ok(()) => {
                            report.states_accepted += 1;
                            state_accepts.push(t);
                        }
                        Err(r) => {
                            let name = match r {
                                StateRefusal::NotFinite => "NotFinite",
                                StateRefusal::Backwards { .. } => "Backwards",
                                StateRefusal::Jump { .. } => "Jump",
                            };
                            *report.states_refused.entry(name.into()).or_default() += 1;
                            if r == StateRefusal::NotFinite {
                                out.push(co.fault(p_now, FaultCode::StateInvalid, s.seq));
                            }
                        }
                    }
                }
            }
            if let Some((ready, msg)) = co.pending {
                if t >= ready {
                    co.pending = None;
                    if let Some(alarm) = co.inference.finish(p_now) {
                        out.push(co.fault(p_now, alarm.code, alarm.detail));
                    }
                    report.plans_sent += 1;
                    out.push(Message::Plan(msg));
                }
            }
            let frame_at = next_frame_k * FRAME_NUM / FRAME_DEN;
            if t >= frame_at {
                next_frame_k += 1;
                let state = co.watch.current(p_now).copied();
                match state {
                    Some(s) if co.self_test_ok && t >= co.busy_until && co.pending.is_none() => {
                        let depth = camera.render(&world, quad.pos, quad.attitude());
                        let frame = CoreFrame::from_raw(&depth, SIM_ENCODING)?;
                        co.inference.start(p_now);
                        match planner.plan(&frame.frame(), &s.state()) {
                            Ok(plan) => {
                                let msg = PlanMsg::from_plan(co.seq, &s, &plan);
                                co.seq = co.seq.wrapping_add(1);
                                co.pending = Some((t + params.compute_us, msg));
                                co.busy_until = t + params.compute_us;
                            }
                            Err(_) => {
                                co.inference.finish(p_now);
                                out.push(co.fault(p_now, FaultCode::PlannerError, s.seq));
                            }
                        }
                    }
                    _ => report.frames_not_planned += 1,
                }
            }
            if let Some(alarm) = co.watch.poll(p_now) {
                out.push(co.fault(p_now, alarm.code, alarm.detail));
                if let Some(stop) = co.watch.braking_plan(co.seq, &params.config, p_now) {
                    co.seq = co.seq.wrapping_add(1);
                    report.braking_plans_sent += 1;
                    out.push(Message::Plan(stop));
                }
            }
            if t >= co.last_hb + HEARTBEAT_EVERY_US || co.hb_seq == 0 {
                co.last_hb = t;
                let stats = p_link.stats();
                let health = if !co.self_test_ok {
                    Health::Failed
                } else if co.watch.stale(p_now) || co.inference.overran() {
                    Health::Degraded
                } else {
                    Health::Ok
                };
                out.push(Message::Heartbeat(Heartbeat::new(
                    co.hb_seq,
                    Role::Planner,
                    health,
                    (p_now / 1000) as u32,
                    stats,
                )));
                co.hb_seq = co.hb_seq.wrapping_add(1);
            }
            for m in &out {
                send(
                    &mut p_link,
                    &mut down,
                    t,
                    m,
                    &mut sent_down,
                    &mut report.down,
                );
            }
        }

        // --- control, 50 Hz ----------------------------------------------------------------
        if t.is_multiple_of(CONTROL_EVERY_US) {
            let fc_now = t - fc.epoch;
            let lost = !fc_online || fc.peer.lost(fc_now) || fc.planner_health == Health::Failed;
            if lost && !was_lost {
                report.planner_lost += 1;
            }
            was_lost = lost;
            let flying = fc
                .active
                .filter(|a| !lost && fc_online && a.msg.is_current(fc_now));
            let r = match flying {
                Some(a) => {
                    if let Some((_, _, false)) = failsafe {
                        report.failsafe_resumed_before_hover += 1;
                    }
                    failsafe = None;
                    let age = fc_now.saturating_sub(a.msg.state_timestamp_us) as f64 * 1e-6;
                    let duration = f64::from(a.msg.durations[0]) + f64::from(a.msg.durations[1]);
                    if age > duration + 1e-6 {
                        report.stale_control_steps += 1;
                    }
                    a.sample(fc_now)
                }
                None => {
                    report.failsafe_steps += 1;
                    let (hold, _, _) = *failsafe.get_or_insert_with(|| {
                        report.failsafe_entries += 1;
                        // Already hovering (an episode's start): nothing to measure.
                        let hovering = quad.vel.length() < HOVER_SPEED;
                        report.failsafe_in_flight += u64::from(!hovering);
                        (quad.pos, t, hovering)
                    });
                    RefPoint {
                        pos: hold,
                        ..RefPoint::default()
                    }
                }
            };
            if let Some((_, since, reached)) = failsafe.as_mut() {
                if !*reached && quad.vel.length() < HOVER_SPEED {
                    *reached = true;
                    hover_times.push(t - *since);
                }
            }
            last_ref_acc = r.acc;
            let yaw = yaw_policy.update(quad.yaw, quad.vel, GOAL - quad.pos, CONTROL_DT);
            cmd = Command {
                acc: acc_command(&gains, &r, quad.pos, quad.vel),
                yaw,
            };
        }

        // --- physics and the episode ---------------------------------------------------------
        quad.step(&quad_params, &cmd, STEP_US as f32 * 1e-6);
        t += STEP_US;
        let collided = world.sdf(quad.pos) < 0.25;
        let arrived = (quad.pos - GOAL).length() < 1.0;
        let timed_out = (t - episode_start) as f64 > params.episode_timeout_s * 1e6;
        if collided || arrived || timed_out {
            report.episodes += 1;
            report.collided += u64::from(collided);
            report.arrived += u64::from(arrived && !collided);
            report.timed_out += u64::from(timed_out && !collided && !arrived);
            episode += 1;
            world = World::generate(&WorldParams::new(
                params.maze,
                params.seed.wrapping_add(episode),
            ));
            quad = QuadState::hover(START, 0.0);
            episode_start = t;
            fc.active = None;
            failsafe = None;
            planner.reset();
        }
        if t >= last_progress + 1_000_000 {
            last_progress = t;
            on_frames(report.up.frames_sent + report.down.frames_sent);
        }
    }

    report.seconds = t as f64 * 1e-6;
    report.up.channel = up.stats();
    report.down.channel = down.stats();
    report.failsafe_to_hover = Durations::of(&hover_times);
    let after = |events: &[u64], starts: &[u64]| -> Durations {
        let v: Vec<u64> = starts
            .iter()
            .filter_map(|&s| first_after(events, s))
            .collect();
        Durations::of(&v)
    };
    report.recovery_burst_up = after(&state_accepts, up.burst_ends());
    report.recovery_burst_down = after(&plan_acts, down.burst_ends());
    let once = |x: Option<u64>| x.filter(|&x| x < t).into_iter().collect::<Vec<_>>();
    report.recovery_planner_restart = after(&plan_acts, &once(planner_restart));
    report.recovery_fc_restart_state = after(&state_accepts, &once(fc_restart));
    report.recovery_fc_restart_plan = after(&plan_acts, &once(fc_restart));
    Ok(report)
}

/// The soak's tables as Markdown.
pub fn markdown(params: &SoakParams, r: &SoakReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let frames = r.up.frames_sent + r.down.frames_sent;
    let _ = writeln!(
        s,
        "Soak: {frames} link frames in {:.0} s of flight ({} episodes: {} arrived, {} collided, {} timed out), seed {}, {:?} worlds.",
        r.seconds, r.episodes, r.arrived, r.collided, r.timed_out, params.seed, params.maze
    );
    let _ = writeln!(
        s,
        "Lines: {} baud, bit error rate {:e}, byte drop {:e}, duplicate {:e}, burst rate {:.3e} per byte ({}-{} bytes), truncation {:e} per frame, stalls {}/s of {} ms.\n",
        params.up.baud,
        params.up.ber,
        params.up.drop,
        params.up.duplicate,
        params.up.burst_rate,
        params.up.burst_bytes.0,
        params.up.burst_bytes.1,
        params.up.truncate,
        params.up.stall_rate,
        params.up.stall_us / 1000
    );
    let _ = writeln!(s, "| | FC -> co-processor | co-processor -> FC |");
    let _ = writeln!(s, "|---|---:|---:|");
    let row = |s: &mut String, name: &str, a: String, b: String| {
        let _ = writeln!(s, "| {name} | {a} | {b} |");
    };
    row(
        &mut s,
        "frames sent",
        r.up.frames_sent.to_string(),
        r.down.frames_sent.to_string(),
    );
    row(
        &mut s,
        "frames accepted",
        r.up.accepted.to_string(),
        r.down.accepted.to_string(),
    );
    let refused = |d: &DirectionReport| {
        let total: u64 = d.refused.values().sum();
        let parts: Vec<String> = d.refused.iter().map(|(k, v)| format!("{k} {v}")).collect();
        format!("{total} ({})", parts.join(", "))
    };
    row(
        &mut s,
        "frames refused (by reason)",
        refused(&r.up),
        refused(&r.down),
    );
    row(
        &mut s,
        "**corrupted frames accepted**",
        format!("**{}**", r.up.corrupted_accepted),
        format!("**{}**", r.down.corrupted_accepted),
    );
    row(
        &mut s,
        "bit errors / dropped / duplicated bytes",
        format!(
            "{} / {} / {}",
            r.up.channel.bit_errors, r.up.channel.dropped, r.up.channel.duplicated
        ),
        format!(
            "{} / {} / {}",
            r.down.channel.bit_errors, r.down.channel.dropped, r.down.channel.duplicated
        ),
    );
    row(
        &mut s,
        "bursts / truncated frames / stalls",
        format!(
            "{} / {} / {}",
            r.up.channel.bursts, r.up.channel.truncated, r.up.channel.stalls
        ),
        format!(
            "{} / {} / {}",
            r.down.channel.bursts, r.down.channel.truncated, r.down.channel.stalls
        ),
    );
    let d = |x: &Durations| {
        if x.n == 0 {
            "-".to_string()
        } else {
            format!(
                "{:.0} ms mean, {:.0} ms max (n = {})",
                x.mean_ms, x.max_ms, x.n
            )
        }
    };
    row(
        &mut s,
        "recovery after a burst (next state accepted / next plan flown)",
        d(&r.recovery_burst_up),
        d(&r.recovery_burst_down),
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "| plans and safety | |");
    let _ = writeln!(s, "|---|---:|");
    let mut kv = |k: &str, v: String| {
        let _ = writeln!(s, "| {k} | {v} |");
    };
    kv(
        "states accepted by the co-processor's watch",
        r.states_accepted.to_string(),
    );
    kv(
        "states refused by its watch",
        format!("{:?}", r.states_refused),
    );
    kv(
        "plans sent (and braking plans of a stale state)",
        format!("{} ({})", r.plans_sent, r.braking_plans_sent),
    );
    kv(
        "plans received / flown",
        format!("{} / {}", r.plans_received, r.plans_acted_on),
    );
    kv(
        "plans refused: not current / older / no pose at their stamp",
        format!(
            "{} / {} / {}",
            r.plans_refused_stale, r.plans_refused_older, r.plans_refused_unknown_state
        ),
    );
    kv(
        "**plans flown that were never sent**",
        format!("**{}**", r.plans_acted_not_sent),
    );
    kv(
        "**control steps that flew a stale plan**",
        format!("**{}**", r.stale_control_steps),
    );
    kv(
        "failsafe entries (of them in flight) / control steps in failsafe",
        format!(
            "{} ({}) / {}",
            r.failsafe_entries, r.failsafe_in_flight, r.failsafe_steps
        ),
    );
    kv(
        "in-flight failsafe entry to hover (< 0.3 m/s)",
        d(&r.failsafe_to_hover),
    );
    kv(
        "in-flight failsafes ended by a new plan before the hover",
        r.failsafe_resumed_before_hover.to_string(),
    );
    kv("planner declared lost", r.planner_lost.to_string());
    kv("faults received by the FC", format!("{:?}", r.faults));
    kv(
        "co-processor restart -> next plan flown",
        d(&r.recovery_planner_restart),
    );
    kv(
        "FC restart -> next state accepted",
        d(&r.recovery_fc_restart_state),
    );
    kv(
        "FC restart -> next plan flown",
        d(&r.recovery_fc_restart_plan),
    );
    kv(
        "boot self-tests run / passed",
        format!("{} / {}", r.self_tests.0, r.self_tests.1),
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::repo_path;

    fn params(frames: u64, line: FaultModel) -> SoakParams {
        SoakParams {
            frames,
            seed: 1,
            maze: MazeKind::Forest,
            config: PlannerConfig::at_speed(3.0),
            up: line,
            down: line,
            restart_planner_at_s: None,
            restart_fc_at_s: None,
            compute_us: 121_600,
            watch: WatchConfig::DEFAULT,
            episode_timeout_s: 20.0,
        }
    }

    fn blob() -> Vec<u8> {
        std::fs::read(repo_path("weights/compact.blob")).unwrap()
    }

    #[test]
    fn a_clean_line_delivers_every_frame_and_every_plan_is_flown() {
        let p = params(2_000, FaultModel::clean(921_600));
        let r = run(&p, &blob(), |_| {}).unwrap();
        r.verdict().unwrap();
        assert!(
            r.up.refused.is_empty() && r.down.refused.is_empty(),
            "{r:?}"
        );
        // Frames still on the line when the soak stops are the only ones not accepted.
        assert!(r.up.frames_sent - r.up.accepted <= 2, "{r:?}");
        assert!(r.down.frames_sent - r.down.accepted <= 3, "{r:?}");
        assert!(r.plans_sent > 80, "{r:?}");
        assert!(r.plans_acted_on + 2 >= r.plans_sent, "{r:?}");
        assert_eq!(r.braking_plans_sent, 0);
        assert_eq!(r.planner_lost, 0, "{r:?}");
        assert_eq!(r.self_tests, (1, 1));
    }

    #[test]
    fn faults_and_restarts_are_survived_and_recovered_from() {
        let line = FaultModel {
            ber: 1e-4,
            drop: 1e-4,
            duplicate: 1e-4,
            burst_rate: 2e-4,
            burst_bytes: (4, 64),
            truncate: 1e-3,
            stall_rate: 0.2,
            stall_us: 80_000,
            ..FaultModel::clean(921_600)
        };
        let mut p = params(5_000, line);
        p.restart_planner_at_s = Some(12.0);
        p.restart_fc_at_s = Some(24.0);
        let r = run(&p, &blob(), |_| {}).unwrap();
        r.verdict().unwrap();
        let refused: u64 = r.up.refused.values().chain(r.down.refused.values()).sum();
        assert!(refused > 20, "faults reached the decoders: {r:?}");
        assert!(r.up.channel.bursts > 0 && r.down.channel.bit_errors > 0);
        assert_eq!(
            r.self_tests,
            (2, 2),
            "the restarted co-processor tested its model"
        );
        // Restarts: the co-processor is back within its boot plus a few plan periods, the
        // flight controller's states are accepted again once the old clock has timed out.
        let pr = r.recovery_planner_restart;
        assert_eq!(pr.n, 1);
        assert!(pr.max_ms < 1_000.0, "{pr:?}");
        let fs = r.recovery_fc_restart_state;
        assert_eq!(fs.n, 1);
        assert!(fs.max_ms < 500.0, "{fs:?}");
        assert!(r.recovery_burst_up.n > 0, "{r:?}");
        assert!(
            r.failsafe_in_flight >= 1,
            "restarts put the FC in its failsafe: {r:?}"
        );
        assert_eq!(
            r.failsafe_in_flight,
            r.failsafe_to_hover.n + r.failsafe_resumed_before_hover,
            "{r:?}"
        );
        let md = markdown(&p, &r);
        assert!(md.contains("corrupted frames accepted"), "{md}");
    }
}
