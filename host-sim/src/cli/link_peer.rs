//! `yopo link-peer`: either end of the flight-controller link over loopback TCP.
//!
//! Both ends use the core's own transport, [`yopo_core::link::uart::UartLink`], over the
//! socket (through `embedded-io-adapters`), so a TCP peer speaks byte for byte what a UART
//! carries: `0x00`, COBS frame, `0x00` per message.
//!
//! * `--role planner` (the co-processor): listens on `--addr`, accepts one flight controller,
//!   and answers its states. Every `--states-per-frame`-th state it renders a depth frame with
//!   the simulator camera in a generated world, at the position it dead-reckons from the
//!   received body velocities (level flight, yaw 0: body and world axes agree), runs the int8
//!   core planner (`--blob`) and sends the plan. It sends a heartbeat every 100 ms, and a
//!   [`FaultCode::StateTimeout`] and a braking plan when no state came for `--state-timeout-ms`
//!   (repeated every 500 ms while it lasts); states whose timestamps go backwards or jump are
//!   refused (the core's `link::watch::StateWatch` decides both). It ends when the flight
//!   controller disconnects.
//! * `--role fc` (a fake flight controller): connects to `--addr`, sends `--states` states at
//!   `--rate-hz` (level flight along world x at `--vel` m/s, goal 20 m ahead, built with
//!   [`StateMsg::from_world`] from an ENU estimate), a heartbeat every 10 states, prints each
//!   plan with its latency (now - the state's timestamp), then waits up to `--linger-ms` for
//!   the outstanding plans (`--expect-plans`) and disconnects. `--inject-garbage N` writes a
//!   burst of noise before every N-th state, to watch the planner resynchronise.
//!
//! ```sh
//! yopo link-peer --role planner &
//! yopo link-peer --role fc --states 300
//! ```
//!
//! With the shipped `weights/compact-random.blob` (untrained) the plans exercise the
//! pipeline and the link, not flying.
use std::io::{ErrorKind, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use embedded_io_adapters::std::FromStd;
use glam::{Quat, Vec3};
use yopo_core::config::PlannerConfig;
use yopo_core::link::convert::{F32x3, Quaternion, WorldFrame, WorldState};
use yopo_core::link::uart::{UartError, UartLink};
use yopo_core::link::watch::{InferenceWatch, PeerWatch, StateRefusal, StateWatch, WatchConfig};
use yopo_core::link::{
    Fault, FaultCode, Health, Heartbeat, LinkStats, Message, PlanMsg, Role, StateMsg,
    DECODER_BUFFER_LEN,
};
use yopo_core::plan::Manoeuvre;
use yopo_core::recovery::RecoveryConfig;

use super::choice;
use crate::model::arch::resolve;
use crate::sim::planners::{load_blob, Int8Planner, RecoveringPlanner};
use crate::world::camera::{CoreFrame, DepthCamera, SIM_ENCODING};
use crate::world::{MazeKind, World, WorldParams, START};

/// Which end of the link to play.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PeerRole {
    /// The planner co-processor: receives states, sends plans.
    Planner,
    /// A fake flight controller: sends states, prints plans.
    Fc,
}

/// Which protocol the link speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Protocol {
    /// The native link (postcard + CRC-32C + COBS) over TCP.
    Native,
    /// MAVLink 2 over UDP, as a companion of a stock PX4 or ArduPilot (planner role only).
    Mavlink,
}

/// `yopo link-peer` arguments.
#[derive(clap::Args, Clone, Debug)]
pub struct LinkPeerArgs {
    /// Which end to play.
    #[arg(long, value_enum)]
    pub role: PeerRole,
    /// `native` (TCP) or `mavlink` (UDP: the planner reads the autopilot's `ODOMETRY` or
    /// `LOCAL_POSITION_NED` + `ATTITUDE_QUATERNION`, `HEARTBEAT` and a goal, and streams
    /// `SET_POSITION_TARGET_LOCAL_NED` setpoints; see docs/INTEGRATION.md).
    #[arg(long, value_enum, default_value_t = Protocol::Native)]
    pub protocol: Protocol,
    /// MAVLink planner: stop after this long (s), or 3 s after the autopilot's heartbeats stop.
    #[arg(long, default_value_t = 600.0)]
    pub duration_s: f64,
    /// MAVLink planner: plan a depth frame this often (ms).
    #[arg(long, default_value_t = 100)]
    pub frame_ms: u64,
    /// MAVLink planner: write one JSON line per setpoint sent (the plan's sample and pose).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// MAVLink planner: sign every frame and accept only frames signed with this key (a file
    /// of 64 hex digits, as QGroundControl and MAVProxy `signing setup` derive it).
    #[arg(long)]
    pub signing_key_file: Option<PathBuf>,
    /// MAVLink planner: the link id in the planner's signatures.
    #[arg(long, default_value_t = 0)]
    pub link_id: u8,
    /// Planner: address to listen on. FC: address to connect to.
    #[arg(long, default_value = "127.0.0.1:5760")]
    pub addr: SocketAddr,
    /// Planner: int8 model blob.
    #[arg(long, default_value = "weights/compact-random.blob")]
    pub blob: PathBuf,
    /// Planner: maze type of the simulated camera's world.
    #[arg(long, default_value_t = MazeKind::Forest, value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub maze: MazeKind,
    /// Planner: world seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Planner: deploy speed of the planner configuration (m/s).
    #[arg(long, default_value_t = 6.0)]
    pub speed: f32,
    /// Planner: plan on every N-th state (100 Hz states / 10 = a 10 Hz depth camera).
    #[arg(long, default_value_t = 10)]
    pub states_per_frame: u32,
    /// Planner: report a state timeout after this long without a state (ms).
    #[arg(long, default_value_t = 50)]
    pub state_timeout_ms: u64,
    /// Planner: report an inference (preprocessing, network, decoding) longer than this (ms).
    #[arg(long, default_value_t = WatchConfig::DEFAULT.inference_budget_us / 1000)]
    pub inference_budget_ms: u64,
    /// FC: states to send.
    #[arg(long, default_value_t = 100)]
    pub states: u32,
    /// FC: state rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// FC: forward speed of the fake vehicle (m/s, world x, level, yaw 0).
    #[arg(long, default_value_t = 2.0)]
    pub vel: f32,
    /// FC: after the last state, wait this long for plans (ms).
    #[arg(long, default_value_t = 2000)]
    pub linger_ms: u64,
    /// FC: stop lingering once this many plans arrived.
    #[arg(long)]
    pub expect_plans: Option<usize>,
    /// FC: write a burst of noise bytes before every N-th state.
    #[arg(long, value_name = "N")]
    pub inject_garbage: Option<u32>,
    /// Print only the summary.
    #[arg(long)]
    pub quiet: bool,
}

/// What the planner end did.
#[derive(Clone, Debug, Default)]
pub struct PlannerReport {
    /// States received and accepted.
    pub states: u32,
    /// States refused (not finite, timestamp backwards or jumping: `link::watch`).
    pub states_refused: u32,
    /// Plans made from states, in order.
    pub plans: Vec<PlanMsg>,
    /// Braking plans sent because the state went stale.
    pub braking_plans: u32,
    /// Heartbeats received.
    pub heartbeats: u32,
    /// Faults sent.
    pub faults_sent: u32,
    /// Inferences over the budget (`InferenceOverrun` faults sent).
    pub overruns: u32,
    /// The boot self-test's verdict: `false` when it failed and the planner refused to plan.
    pub self_test_passed: bool,
    /// Frames accepted and refused.
    pub stats: LinkStats,
}

/// What the flight-controller end did.
#[derive(Clone, Debug, Default)]
pub struct FcReport {
    /// States sent.
    pub states: u32,
    /// Plans received, in order.
    pub plans: Vec<PlanMsg>,
    /// Plan latency: FC clock at reception minus the plan's state timestamp (µs).
    pub latencies_us: Vec<u64>,
    /// Heartbeats received.
    pub heartbeats: Vec<Heartbeat>,
    /// Faults received.
    pub faults: Vec<Fault>,
    /// Noise bursts written.
    pub garbage_bursts: u32,
    /// Times the planner was declared lost (its heartbeats stopped for 3 periods:
    /// `link::watch::PeerWatch`), counted when it happens after a heartbeat had come.
    pub planner_lost: u32,
    /// Frames accepted and refused.
    pub stats: LinkStats,
}

/// Runs `yopo link-peer`.
pub fn run(args: LinkPeerArgs) -> anyhow::Result<()> {
    if args.protocol == Protocol::Mavlink {
        anyhow::ensure!(
            args.role == PeerRole::Planner,
            "--protocol mavlink: only --role planner (the autopilot is PX4, ArduPilot or pymavlink)"
        );
        return serve_mavlink(&args);
    }
    match args.role {
        PeerRole::Planner => {
            let listener = TcpListener::bind(args.addr)
                .with_context(|| format!("listening on {}", args.addr))?;
            eprintln!("planner: listening on {}", listener.local_addr()?);
            let r = serve(&listener, &args)?;
            println!(
                "planner: {} states ({} refused), {} plans sent (and {} braking for stale states), {} heartbeats in, {} faults sent, {} frames refused",
                r.states,
                r.states_refused,
                r.plans.len(),
                r.braking_plans,
                r.heartbeats,
                r.faults_sent,
                r.stats.rx_errors
            );
        }
        PeerRole::Fc => {
            let stream = TcpStream::connect(args.addr)
                .with_context(|| format!("connecting to the planner at {}", args.addr))?;
            let r = fly(stream, &args)?;
            let mut lat: Vec<u64> = r.latencies_us.clone();
            lat.sort_unstable();
            let med = lat.get(lat.len() / 2).map_or(f64::NAN, |&l| l as f64 / 1e3);
            println!(
                "fc: {} states sent, {} plans (median latency {med:.1} ms), {} heartbeats, {} faults, {} frames refused, planner lost {} times",
                r.states,
                r.plans.len(),
                r.heartbeats.len(),
                r.faults.len(),
                r.stats.rx_errors,
                r.planner_lost
            );
        }
    }
    Ok(())
}

/// The planner as a MAVLink companion on `--addr` (UDP).
fn serve_mavlink(args: &LinkPeerArgs) -> anyhow::Result<()> {
    use crate::sim::companion::{load_key, serve, signing_timestamp_now, CompanionOptions};
    use yopo_core::link::mavlink::{MavlinkConfig, Signing};
    let signing = match &args.signing_key_file {
        Some(path) => Some(Signing {
            key: load_key(path)?,
            link_id: args.link_id,
            initial_timestamp: signing_timestamp_now(),
        }),
        None => None,
    };
    let blob = load_blob(&resolve(&args.blob))?;
    let config = PlannerConfig::at_speed(args.speed);
    let mut planner =
        Int8Planner::new(&blob, config)?.with_recovery(Some(RecoveryConfig::DEFAULT))?;
    planner
        .self_test()
        .map_err(|e| anyhow::anyhow!("planner: {e}; refusing to serve"))?;
    let world = World::generate(&WorldParams::new(args.maze, args.seed));
    let socket = std::net::UdpSocket::bind(args.addr)
        .with_context(|| format!("binding UDP {}", args.addr))?;
    eprintln!(
        "planner: MAVLink 2 companion (system 1, component 191) on udp {}{}",
        socket.local_addr()?,
        if signing.is_some() { ", signed" } else { "" }
    );
    let options = CompanionOptions {
        mavlink: MavlinkConfig {
            signing,
            ..MavlinkConfig::DEFAULT
        },
        frame_period: Duration::from_millis(args.frame_ms.max(1)),
        duration: Duration::from_secs_f64(args.duration_s.max(0.0)),
        autopilot_timeout: Duration::from_secs(3),
        log: args.log.clone(),
    };
    let r = serve(&socket, &mut planner, &world, &options)?;
    println!(
        "planner: {} frames in ({} refused: {} unsigned, {} badly signed, {} replayed): {} estimates, {} goals, {} autopilot heartbeats; {} plans, {} setpoints and {} heartbeats sent",
        r.rx_frames, r.rx_errors, r.rx_unsigned, r.rx_bad_signature, r.rx_replayed, r.estimates, r.goals, r.heartbeats_in, r.plans, r.setpoints, r.heartbeats_out
    );
    Ok(())
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

/// The planner end: accepts one connection on `listener` and serves it until it closes.
pub fn serve(listener: &TcpListener, args: &LinkPeerArgs) -> anyhow::Result<PlannerReport> {
    let blob = load_blob(&resolve(&args.blob))?;
    let config = PlannerConfig::at_speed(args.speed);
    // The planner as the co-processor image runs it: with the dead-end recovery.
    let mut planner =
        Int8Planner::new(&blob, config)?.with_recovery(Some(RecoveryConfig::DEFAULT))?;
    // The boot self-test: a planner whose model fails it answers with `ModelInvalid` faults and
    // `Failed` heartbeats and never plans.
    let self_test = planner.self_test();
    if let Err(e) = &self_test {
        eprintln!("planner: {e}; refusing to plan");
    }
    let world = World::generate(&WorldParams::new(args.maze, args.seed));
    let camera = DepthCamera::upstream();
    let per_frame = args.states_per_frame.max(1);

    let (stream, peer) = listener
        .accept()
        .context("accepting the flight controller")?;
    if !args.quiet {
        eprintln!("planner: flight controller {peer} connected");
    }
    stream.set_nodelay(true)?;
    let timeout = Duration::from_millis(args.state_timeout_ms.max(1));
    stream.set_read_timeout(Some(timeout))?;
    let mut buf = [0u8; DECODER_BUFFER_LEN];
    let mut link = UartLink::new(FromStd::new(stream), &mut buf);

    let t0 = Instant::now();
    let mut report = PlannerReport::default();
    let mut position = START;
    let mut last: Option<StateMsg> = None;
    // Whether the last plan was the recovery's give-up (a `NoWayOn` fault goes out once).
    let mut gave_up = false;
    let watch_config = WatchConfig {
        state_timeout_us: args.state_timeout_ms.max(1) * 1000,
        inference_budget_us: args.inference_budget_ms.saturating_mul(1000),
        ..WatchConfig::DEFAULT
    };
    let mut watch = StateWatch::new(watch_config);
    let mut inference = InferenceWatch::new(watch_config);
    report.self_test_passed = self_test.is_ok();
    let mut last_hb: Option<Instant> = None;
    let (mut hb_seq, mut fault_seq, mut plan_seq) = (0u32, 0u32, 0u32);
    let now_us = |t0: Instant| t0.elapsed().as_micros() as u64;
    // The next fault message, numbered in order and stamped with the planner's clock.
    let mut fault = |code: FaultCode, detail: u32| {
        let f = Fault {
            seq: fault_seq,
            code,
            detail,
            timestamp_us: now_us(t0),
        };
        fault_seq = fault_seq.wrapping_add(1);
        Message::Fault(f)
    };

    loop {
        let received = link.recv();
        let mut send: Vec<Message> = Vec::new();
        match received {
            Ok(Message::State(s)) => match watch.accept(&s, now_us(t0)) {
                Err(refusal) => {
                    report.states_refused += 1;
                    if !args.quiet {
                        eprintln!("planner: refused state {}: {refusal}", s.seq);
                    }
                    if refusal == StateRefusal::NotFinite {
                        send.push(fault(FaultCode::StateInvalid, s.seq));
                    }
                }
                Ok(()) => {
                    report.states += 1;
                    // Dead-reckon the camera position (level, yaw 0: body = world axes).
                    if let Some(p) = last {
                        let dt = s.timestamp_us.saturating_sub(p.timestamp_us) as f32 * 1e-6;
                        position += Vec3::from(p.vel) * dt;
                    }
                    last = Some(s);
                    if report.states % per_frame == 0 && report.self_test_passed {
                        let depth = camera.render(&world, position, Quat::IDENTITY);
                        let frame = CoreFrame::from_raw(&depth, SIM_ENCODING)?;
                        inference.start(now_us(t0));
                        let planned = planner.plan_at(s.timestamp_us, &frame.frame(), &s.state());
                        if let Some(alarm) = inference.finish(now_us(t0)) {
                            report.overruns += 1;
                            send.push(fault(alarm.code, alarm.detail));
                        }
                        match planned {
                            Ok(plan) => {
                                let giving_up = plan.guidance.manoeuvre == Manoeuvre::GiveUp;
                                if giving_up && !gave_up {
                                    send.push(fault(FaultCode::NoWayOn, 0));
                                }
                                gave_up = giving_up;
                                let msg = PlanMsg::from_plan(plan_seq, &s, &plan);
                                plan_seq = plan_seq.wrapping_add(1);
                                report.plans.push(msg);
                                send.push(Message::Plan(msg));
                            }
                            Err(e) => {
                                eprintln!("planner: state {}: {e:#}", s.seq);
                                send.push(fault(FaultCode::PlannerError, s.seq));
                            }
                        }
                    }
                }
            },
            Ok(Message::Heartbeat(_)) => report.heartbeats += 1,
            Ok(Message::Fault(f)) => {
                if !args.quiet {
                    eprintln!("planner: fault from the flight controller: {f:?}");
                }
            }
            Ok(Message::Plan(_)) => {
                eprintln!("planner: ignoring a plan from the flight controller")
            }
            Err(UartError::Frame(e)) => {
                if !args.quiet {
                    eprintln!("planner: refused a frame: {e}");
                }
            }
            // Timeouts are the watch's to judge (below).
            Err(UartError::Io(e)) if is_timeout(&e) => {}
            Err(UartError::Eof) => break,
            Err(UartError::Io(e)) if e.kind() == ErrorKind::ConnectionReset => break,
            Err(UartError::Io(e)) => return Err(e).context("reading from the flight controller"),
        }
        // No state for the timeout: the fault (repeated every 500 ms) and a stop from the last
        // state, so the flight controller is never left with a plan that runs out.
        if let Some(alarm) = watch.poll(now_us(t0)) {
            send.push(fault(alarm.code, alarm.detail));
            if let Some(stop) = watch.braking_plan(plan_seq, &config, now_us(t0)) {
                plan_seq = plan_seq.wrapping_add(1);
                report.braking_plans += 1;
                send.push(Message::Plan(stop));
            }
        }
        if last_hb.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) {
            last_hb = Some(Instant::now());
            let stats = link.stats();
            let health = if !report.self_test_passed {
                Health::Failed
            } else if watch.stale(now_us(t0)) || inference.overran() {
                Health::Degraded
            } else {
                Health::Ok
            };
            if !report.self_test_passed {
                // Detail 1: the boot self-test failed (repeated with every heartbeat).
                send.push(fault(FaultCode::ModelInvalid, 1));
            }
            send.push(Message::Heartbeat(Heartbeat::new(
                hb_seq,
                Role::Planner,
                health,
                t0.elapsed().as_millis() as u32,
                stats,
            )));
            hb_seq = hb_seq.wrapping_add(1);
        }
        for m in &send {
            if matches!(m, Message::Fault(_)) {
                report.faults_sent += 1;
            }
            match link.send(m) {
                Ok(()) => {}
                Err(UartError::Io(e))
                    if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset) =>
                {
                    report.stats = link.stats();
                    return Ok(report);
                }
                Err(e) => anyhow::bail!("sending to the flight controller: {e}"),
            }
        }
    }
    report.stats = link.stats();
    Ok(report)
}

fn v3(v: Vec3) -> F32x3 {
    F32x3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// What the reader thread of the flight controller collects.
#[derive(Default)]
struct FcInbox {
    plans: Vec<PlanMsg>,
    latencies_us: Vec<u64>,
    heartbeats: Vec<Heartbeat>,
    faults: Vec<Fault>,
    peer: PeerWatch,
    stats: LinkStats,
}

/// The flight-controller end over a connected `stream`.
pub fn fly(stream: TcpStream, args: &LinkPeerArgs) -> anyhow::Result<FcReport> {
    stream.set_nodelay(true)?;
    let reader = stream.try_clone()?;
    let t0 = Instant::now();
    let inbox = Arc::new(Mutex::new(FcInbox {
        peer: PeerWatch::new(WatchConfig::DEFAULT),
        ..FcInbox::default()
    }));
    let quiet = args.quiet;
    let rx_thread = {
        let inbox = Arc::clone(&inbox);
        std::thread::spawn(move || -> anyhow::Result<()> {
            let mut buf = [0u8; DECODER_BUFFER_LEN];
            let mut link = UartLink::new(FromStd::new(reader), &mut buf);
            loop {
                let r = link.recv();
                let now = t0.elapsed().as_micros() as u64;
                let mut inbox = inbox
                    .lock()
                    .map_err(|_| anyhow::anyhow!("inbox poisoned"))?;
                inbox.stats = link.stats();
                match r {
                    Ok(Message::Plan(p)) => {
                        let latency = now.saturating_sub(p.state_timestamp_us);
                        if !quiet {
                            print_plan(&p, latency);
                        }
                        inbox.plans.push(p);
                        inbox.latencies_us.push(latency);
                    }
                    Ok(Message::Heartbeat(h)) => {
                        inbox.peer.heartbeat(now);
                        inbox.heartbeats.push(h);
                    }
                    Ok(Message::Fault(f)) => {
                        if !quiet {
                            println!(
                                "fault  {:?} detail {} (planner clock {} µs)",
                                f.code, f.detail, f.timestamp_us
                            );
                        }
                        inbox.faults.push(f);
                    }
                    Ok(Message::State(_)) => eprintln!("fc: ignoring a state from the planner"),
                    Err(UartError::Frame(e)) => eprintln!("fc: refused a frame: {e}"),
                    Err(UartError::Eof) => return Ok(()),
                    Err(UartError::Io(e))
                        if matches!(
                            e.kind(),
                            ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted
                        ) =>
                    {
                        return Ok(())
                    }
                    Err(UartError::Io(e)) => return Err(e).context("reading from the planner"),
                }
            }
        })
    };

    let mut buf = [0u8; DECODER_BUFFER_LEN];
    let mut link = UartLink::new(FromStd::new(stream), &mut buf);
    let mut report = FcReport::default();
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(1e-3));
    let goal = Vec3::new(START.x + 20.0, START.y, START.z);
    let velocity = Vec3::new(args.vel, 0.0, 0.0);
    let level = Quaternion::new(1.0, 0.0, 0.0, 0.0);
    let mut hb_seq = 0u32;
    let mut planner_lost = false;
    let mut noise_state = 0x2545_F491u32;
    let heartbeat = |seq: u32, link: &UartLink<'_, FromStd<TcpStream>>| {
        let s = link.stats();
        Message::Heartbeat(Heartbeat::new(
            seq,
            Role::FlightController,
            Health::Ok,
            t0.elapsed().as_millis() as u32,
            s,
        ))
    };
    for seq in 0..args.states {
        let tick = t0 + period * seq;
        if let Some(wait) = tick.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t = Instant::now().duration_since(t0);
        let position = START + velocity * t.as_secs_f32();
        let state = StateMsg::from_world(
            seq,
            t.as_micros() as u64,
            &WorldState {
                frame: WorldFrame::Enu,
                attitude: level,
                position: v3(position),
                velocity: v3(velocity),
                acceleration: v3(Vec3::ZERO),
                goal: v3(goal + velocity * t.as_secs_f32()),
            },
        )
        .map_err(|e| anyhow::anyhow!("state {seq}: {e}"))?;
        if args
            .inject_garbage
            .is_some_and(|n| n > 0 && seq % n == n - 1)
        {
            let mut junk = [0u8; 24];
            for b in &mut junk {
                noise_state ^= noise_state << 13;
                noise_state ^= noise_state >> 17;
                noise_state ^= noise_state << 5;
                *b = (noise_state as u8) | 1; // no delimiter inside the burst
            }
            link.io_mut().inner_mut().write_all(&junk)?;
            report.garbage_bursts += 1;
        }
        link.send(&Message::State(state))
            .map_err(|e| anyhow::anyhow!("sending state {seq}: {e}"))?;
        report.states += 1;
        let lost = inbox
            .lock()
            .map(|i| !i.heartbeats.is_empty() && i.peer.lost(t.as_micros() as u64))
            .unwrap_or(false);
        if lost && !planner_lost {
            report.planner_lost += 1;
            if !args.quiet {
                eprintln!("fc: planner lost (no heartbeat for 3 periods)");
            }
        }
        planner_lost = lost;
        if seq % 10 == 0 {
            link.send(&heartbeat(hb_seq, &link))
                .map_err(|e| anyhow::anyhow!("sending a heartbeat: {e}"))?;
            hb_seq = hb_seq.wrapping_add(1);
        }
    }

    // Wait for the outstanding plans, heartbeating at 10 Hz.
    let linger_end = Instant::now() + Duration::from_millis(args.linger_ms);
    while Instant::now() < linger_end {
        let have = inbox.lock().map(|i| i.plans.len()).unwrap_or(0);
        if args.expect_plans.is_some_and(|n| have >= n) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        link.send(&heartbeat(hb_seq, &link))
            .map_err(|e| anyhow::anyhow!("sending a heartbeat: {e}"))?;
        hb_seq = hb_seq.wrapping_add(1);
    }
    link.io_mut().inner_mut().shutdown(Shutdown::Write)?;
    rx_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the reader thread panicked"))??;
    let inbox = std::mem::take(
        &mut *inbox
            .lock()
            .map_err(|_| anyhow::anyhow!("inbox poisoned"))?,
    );
    report.plans = inbox.plans;
    report.latencies_us = inbox.latencies_us;
    report.heartbeats = inbox.heartbeats;
    report.faults = inbox.faults;
    report.stats = inbox.stats;
    Ok(report)
}

fn print_plan(p: &PlanMsg, latency_us: u64) {
    let plan = p.plan();
    let end = plan.sample(plan.duration()).0.p;
    println!(
        "plan   #{:<4} state #{:<5} anchor {:>3} flags {:#04x} score {:>7.3} T [{:.3}, {:.3}] s  end ({:.2}, {:.2}, {:.2}) m  latency {:.1} ms",
        p.seq,
        p.state_seq,
        p.anchor,
        p.flags,
        p.score,
        p.durations[0],
        p.durations[1],
        end[0],
        end[1],
        end[2],
        latency_us as f64 / 1e3
    );
}
