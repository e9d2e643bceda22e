//! One closed-loop flight: start hovering, replan at the depth rate, track at 50 Hz, end on
//! arrival, collision or timeout.
//!
//! Timing (integer ticks of the 600 Hz physics clock, so that nothing drifts):
//!
//! * physics every tick (1/600 s), collision check every tick: collided when the signed
//!   distance at the drone centre is below [`SimParams::drone_radius`];
//! * control every 12 ticks (50 Hz): sample the active reference, yaw policy, PD command;
//! * camera frames every 20 ticks (30 Hz). The timing model ([`SimParams::timing`],
//!   [`super::timing`]) says which frames are planned (a co-processor drops the frames that
//!   arrive while it is busy), how old the state is that the plan is made from, and when the
//!   plan becomes active (rounded up to a tick). The plan's trajectory is in the body frame of
//!   that state; it is put in the world with the estimated pose of that instant and sampled at
//!   `t - t_state`, so latency shows as a plan that starts in the past;
//! * sensing ([`SimParams::sensing`], [`super::sensing`]): the depth frame is rendered from the
//!   true pose (with the camera's noise model, seeded by [`EpisodeSpec::seed`] and the frame
//!   number); the planner's velocity, acceleration and goal and the controller's feedback come
//!   from the estimated state.
//!
//! With [`FcLink::Mavlink`] the state and the commands travel as MAVLink bytes instead
//! ([`super::autopilot`]): the plan is made from the latest `ODOMETRY` the co-processor
//! received (so the state's age is the estimate stream's, not [`SimParams::timing`]'s), stays
//! on the co-processor, and the flight controller flies the setpoints it streams.
//!
//! Flags: see [`super::planner`] (a stop is flown as the stop trajectory the plan carries; a
//! valid but unadmitted candidate keeps the previous plan). Before the first plan is
//! active the drone holds its start position. After a plan's end its final state is held.

use super::autopilot::{LinkFigures, MavlinkLoop};
use super::control::{acc_command, Gains, RefPoint, CONTROL_DT};
use super::metrics::{command_jerk, path_length, percentile, EpisodeMetrics, Outcome};
use super::planner::{Plan, Planner, PlannerInput, Pose};
use super::quad::{wrap_angle, Command, QuadParams, QuadState};
use super::sensing::{Estimate, Sensing, StateErrors};
use super::timing::Timing;
use super::yaw::YawPolicy;
use crate::world::camera::RawDepth;
use crate::world::World;
use glam::{Mat3, Vec3};
use std::collections::VecDeque;
use std::time::Instant;
use yopo_core::minco::Trajectory;
use yopo_core::plan::Manoeuvre;

/// Physics rate (Hz).
pub const PHYSICS_HZ: u32 = 600;
/// Physics ticks per control step (50 Hz).
pub const CONTROL_EVERY: u32 = 12;
/// Physics ticks per depth frame (30 Hz).
pub const FRAME_EVERY: u32 = 20;

/// Parameters of the closed loop.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SimParams {
    /// When frames are planned and plans take effect.
    pub timing: Timing,
    /// Depth and state errors.
    pub sensing: Sensing,
    /// Drone radius (m): collision when the clearance of the centre falls below it.
    pub drone_radius: f32,
    /// Arrival when the drone centre is within this distance of the goal (m).
    pub arrival_radius: f32,
    /// Vehicle limits.
    pub quad: QuadParams,
    /// Tracking gains.
    pub gains: Gains,
    /// Yaw policy.
    pub yaw: YawPolicy,
    /// How the planner talks to the flight controller.
    pub fc: FcLink,
}

/// The link between the planner and the flight controller in the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FcLink {
    /// The native link: the plan goes to the flight controller, which samples it itself.
    #[default]
    Native,
    /// MAVLink 2 to a PX4-like autopilot ([`super::autopilot`]).
    Mavlink {
        /// Line rate (bit/s).
        baud: u32,
        /// Both ends sign their frames.
        signed: bool,
    },
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            timing: Timing::HOST,
            sensing: Sensing::Ideal,
            drone_radius: 0.25,
            arrival_radius: 1.0,
            quad: QuadParams::default(),
            gains: Gains::default(),
            yaw: YawPolicy::default(),
            fc: FcLink::Native,
        }
    }
}

/// The goal over time: a first goal, optionally switched to a second at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalSchedule {
    /// Goal from the start (m, world).
    pub first: Vec3,
    /// `(time s, goal m)`: the goal switches at that time.
    pub switch: Option<(f32, Vec3)>,
}

impl GoalSchedule {
    /// Goal active at `t` and whether it is the final one.
    pub fn at(&self, t: f32) -> (Vec3, bool) {
        match self.switch {
            Some((ts, g)) if t >= ts => (g, true),
            Some(_) => (self.first, false),
            None => (self.first, true),
        }
    }
}

/// One episode to fly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSpec {
    /// Start position (m, world), hovering.
    pub start: Vec3,
    /// Start yaw (rad).
    pub start_yaw: f32,
    /// Goals.
    pub goals: GoalSchedule,
    /// Timeout (s).
    pub timeout: f32,
    /// Seed of the episode's sensor and estimate errors.
    pub seed: u64,
}

/// What happened in an episode.
#[derive(Clone, Debug)]
pub struct EpisodeLog {
    /// Metrics.
    pub metrics: EpisodeMetrics,
    /// Positions at the control rate (m, world), ending at the final position.
    pub path: Vec<[f32; 3]>,
    /// The recovery's manoeuvre of the active plan at each point of `path`.
    pub manoeuvres: Vec<Manoeuvre>,
    /// Goals in the order they became active.
    pub goals: Vec<Vec3>,
    /// What the MAVLink line carried ([`FcLink::Mavlink`]).
    pub link: Option<LinkFigures>,
}

/// A reference in the world frame.
#[derive(Clone, Copy)]
enum Reference {
    Hold(Vec3),
    Plan {
        trajectory: Trajectory,
        origin: Vec3,
        rot: Mat3,
        t_frame: f32,
    },
}

impl Reference {
    fn sample(&self, t: f32) -> RefPoint {
        match *self {
            Reference::Hold(p) => RefPoint {
                pos: p,
                ..RefPoint::default()
            },
            Reference::Plan {
                trajectory,
                origin,
                rot,
                t_frame,
            } => {
                let local = t - t_frame;
                if local >= trajectory.duration() {
                    let (end, _) = trajectory.sample(trajectory.duration());
                    return RefPoint {
                        pos: origin + rot * Vec3::from_array(end.p),
                        ..RefPoint::default()
                    };
                }
                let (pva, jerk) = trajectory.sample(local);
                RefPoint {
                    pos: origin + rot * Vec3::from_array(pva.p),
                    vel: rot * Vec3::from_array(pva.v),
                    acc: rot * Vec3::from_array(pva.a),
                    jerk: rot * Vec3::from_array(jerk),
                }
            }
        }
    }
}

/// What the vehicle believed at one physics tick (its estimate, world frame).
#[derive(Clone, Copy)]
struct Belief {
    tick: u32,
    pos: Vec3,
    vel: Vec3,
    attitude: glam::Quat,
    ref_acc: Vec3,
    goal: Vec3,
}

/// Counts of the timing model in one episode.
#[derive(Default)]
struct TimingStats {
    frames: u32,
    dropped: u32,
    plans: u32,
    first_tick: Option<u32>,
    last_tick: u32,
    latency_ticks: u64,
}

impl TimingStats {
    fn planned(&mut self, tick: u32, latency_ticks: u32) {
        self.plans += 1;
        self.first_tick.get_or_insert(tick);
        self.last_tick = tick;
        self.latency_ticks += u64::from(latency_ticks);
    }

    fn mean_period_s(&self, dt: f32) -> f32 {
        match self.first_tick {
            Some(first) if self.plans > 1 => {
                (self.last_tick - first) as f32 * dt / (self.plans - 1) as f32
            }
            _ => 0.0,
        }
    }

    fn mean_latency_s(&self, dt: f32) -> f32 {
        if self.plans == 0 {
            0.0
        } else {
            self.latency_ticks as f32 * dt / self.plans as f32
        }
    }
}

/// Bytes of `plan` on the link to the flight controller (a COBS-framed `PlanMsg`).
pub fn plan_wire_bytes(plan: &Plan) -> usize {
    use yopo_core::link::{encode, Message, PlanMsg, StateMsg, MAX_ENCODED_FRAME};
    let state = StateMsg {
        seq: 0,
        timestamp_us: 0,
        vel: [0.0; 3],
        acc: [0.0; 3],
        goal: [0.0; 3],
        pose: None,
    };
    let msg = Message::Plan(PlanMsg::from_plan(0, &state, plan));
    let mut buf = [0u8; MAX_ENCODED_FRAME];
    encode(&msg, &mut buf).unwrap_or(MAX_ENCODED_FRAME)
}

/// Renders the depth frame seen from a pose (the camera at the body origin); the third argument
/// is the frame number (the noise model's stream).
pub type RenderFn<'a> = dyn Fn(&World, Pose, u64) -> RawDepth + 'a;

/// Flies `spec` in `world` with `planner`. Deterministic except for the planner times.
/// `render` produces the depth frame (metres) when the planner needs one.
pub fn fly(
    world: &World,
    planner: &mut dyn Planner,
    spec: &EpisodeSpec,
    params: &SimParams,
    render: Option<&RenderFn<'_>>,
) -> EpisodeLog {
    planner.reset();
    let dt = 1.0 / PHYSICS_HZ as f32;
    let timeout_ticks = (spec.timeout * PHYSICS_HZ as f32).round() as u32;
    let mut s = QuadState::hover(spec.start, spec.start_yaw);
    let mut active = Reference::Hold(spec.start);
    // Plans waiting to become active: the reference (none: keep the active one) and the
    // recovery's world heading (none: the yaw policy).
    let mut pending: VecDeque<(u32, Option<Reference>, Option<f32>, Manoeuvre)> = VecDeque::new();
    let mut yaw_hint: Option<f32> = None;
    let mut manoeuvre = Manoeuvre::Track;
    // Over MAVLink: plans waiting to become the co-processor's active plan.
    let mut pending_msgs: VecDeque<(u32, yopo_core::link::StateMsg, Plan)> = VecDeque::new();
    let mut previous: Option<Plan> = None;
    let mut cmd = Command {
        acc: Vec3::ZERO,
        yaw: spec.start_yaw,
    };
    let mut last_ref_acc = Vec3::ZERO;
    let mut path = vec![spec.start.to_array()];
    let mut manoeuvres = vec![Manoeuvre::Track];
    let mut ref_accs: Vec<[f32; 3]> = Vec::new();
    let mut goals = vec![spec.goals.first];
    let mut switch_pos: Option<Vec3> = None;
    let mut min_clearance = world.sdf(spec.start);
    let (mut plan_us_sum, mut plan_us_max, mut frames, mut braking_frames) =
        (0.0f64, 0.0f32, 0u32, 0u32);
    let mut timing = TimingStats::default();
    let mut recovery_frames = [0u32; 3];
    let mut free_at = 0u32;
    let mut errors = StateErrors::new(params.sensing, spec.seed);
    let mut est = Estimate::EXACT;
    // What the vehicle believed at each recent tick, for plans made from an aged state.
    let mut history: VecDeque<Belief> = VecDeque::new();
    let mut outcome = Outcome::Timeout;
    let mut tick: u32 = 0;
    let mut frame_no: u64 = 0;
    let mut mavlink = match params.fc {
        FcLink::Native => None,
        FcLink::Mavlink { baud, signed } => Some(MavlinkLoop::new(baud, signed, spec.start)),
    };
    let tick_us = |tick: u32| u64::from(tick) * 1_000_000 / u64::from(PHYSICS_HZ);
    loop {
        let t = tick as f32 * dt;
        let (goal, final_goal) = spec.goals.at(t);
        if final_goal && spec.goals.switch.is_some() && switch_pos.is_none() {
            switch_pos = Some(s.pos);
            goals.push(goal);
        }
        if tick.is_multiple_of(CONTROL_EVERY) {
            est = errors.step(CONTROL_DT);
        }
        if let Some(m) = mavlink.as_mut() {
            let now = tick_us(tick);
            m.deliver(now);
            if tick.is_multiple_of(CONTROL_EVERY) {
                let att = s.attitude() * est.att;
                m.autopilot_sends(now, s.pos + est.pos, s.vel + est.vel, att, goal);
            }
            if tick % CONTROL_EVERY == CONTROL_EVERY / 2 {
                m.coprocessor_sends(now);
            }
        }
        history.push_back(Belief {
            tick,
            pos: s.pos + est.pos,
            vel: s.vel + est.vel,
            attitude: s.attitude() * est.att,
            ref_acc: last_ref_acc,
            goal,
        });
        while history.len() > PHYSICS_HZ as usize + 1 {
            history.pop_front();
        }
        if tick.is_multiple_of(FRAME_EVERY) {
            frame_no += 1;
            timing.frames += 1;
            // The state the plan is made from: the estimate of a few ticks ago (native), or the
            // latest the co-processor received over MAVLink.
            let source = if !params.timing.accepts(tick, free_at) {
                None
            } else if let Some(m) = mavlink.as_mut() {
                m.state().map(|(state, pos, attitude, t)| {
                    let b = Belief {
                        tick: (t * PHYSICS_HZ as f32).round() as u32,
                        pos,
                        vel: Vec3::ZERO,
                        attitude,
                        ref_acc: Vec3::ZERO,
                        goal,
                    };
                    (b, Some(state))
                })
            } else {
                let age = params.timing.delays(PHYSICS_HZ, 0).state_age;
                let back = (age as usize).min(history.len() - 1);
                Some((history[history.len() - 1 - back], None))
            };
            if let Some((b, state)) = source {
                let truth = Pose {
                    position: s.pos,
                    attitude: s.attitude(),
                };
                let inv = b.attitude.inverse();
                let depth = match render {
                    Some(r) if planner.needs_depth() => Some(r(world, truth, frame_no)),
                    _ => None,
                };
                let (vel, acc, goal_body) = match &state {
                    Some(st) => (st.vel, st.acc, st.goal),
                    None => (
                        (inv * b.vel).to_array(),
                        (inv * b.ref_acc).to_array(),
                        (inv * (b.goal - b.pos)).to_array(),
                    ),
                };
                let input = PlannerInput {
                    time: b.tick as f32 * dt,
                    vel,
                    acc,
                    goal: goal_body,
                    depth: depth.as_ref(),
                    previous: previous.as_ref(),
                    estimate: Pose {
                        position: b.pos,
                        attitude: b.attitude,
                    },
                    pose: truth,
                    world,
                };
                let t0 = Instant::now();
                let plan = planner.plan(&input);
                let us = t0.elapsed().as_secs_f32() * 1e6;
                plan_us_sum += us as f64;
                plan_us_max = plan_us_max.max(us);
                frames += 1;
                braking_frames += plan.flags.braking as u32;
                match plan.guidance.manoeuvre {
                    Manoeuvre::Track => {}
                    Manoeuvre::Scan => recovery_frames[0] += 1,
                    Manoeuvre::Detour => recovery_frames[1] += 1,
                    Manoeuvre::GiveUp => recovery_frames[2] += 1,
                }
                // Over MAVLink the plan stays on the co-processor: no plan on the wire.
                let wire = if mavlink.is_some() {
                    0
                } else {
                    plan_wire_bytes(&plan)
                };
                let d = params
                    .timing
                    .with_instructions(planner.instructions())
                    .plus_instructions(planner.extra_instructions())
                    .delays(PHYSICS_HZ, wire);
                free_at = tick + d.busy;
                timing.planned(tick, d.active_after + tick.saturating_sub(b.tick));
                let f = plan.flags;
                let stop = f.all_invalid || f.state_invalid || f.solve_failed || f.invalid_config;
                // A valid but unadmitted candidate: keep flying the previous plan, as upstream
                // (over MAVLink the co-processor applies the same rule); a recovery's stop in
                // place is flown.
                let keep_previous =
                    f.braking && !stop && previous.is_some() && !plan.guidance.manoeuvre.holds();
                let rot = Mat3::from_quat(b.attitude);
                // The recovery's heading, in the world: the plan's body heading plus its yaw.
                let yaw_hint = plan
                    .guidance
                    .yaw_target()
                    .map(|y| wrap_angle(rot.x_axis.y.atan2(rot.x_axis.x) + y));
                if let Some(st) = state {
                    pending_msgs.push_back((tick + d.active_after, st, plan));
                } else {
                    pending.push_back((
                        tick + d.active_after,
                        (!keep_previous).then_some(Reference::Plan {
                            trajectory: plan.trajectory,
                            origin: b.pos,
                            rot,
                            t_frame: b.tick as f32 * dt,
                        }),
                        yaw_hint,
                        plan.guidance.manoeuvre,
                    ));
                }
                previous = Some(plan);
            } else {
                timing.dropped += 1;
            }
        }
        while pending.front().is_some_and(|(at, _, _, _)| *at <= tick) {
            if let Some((_, r, yaw, m)) = pending.pop_front() {
                if let Some(r) = r {
                    active = r;
                }
                yaw_hint = yaw;
                manoeuvre = m;
            }
        }
        while pending_msgs.front().is_some_and(|(at, _, _)| *at <= tick) {
            if let (Some((_, st, plan)), Some(m)) = (pending_msgs.pop_front(), mavlink.as_mut()) {
                m.activate(&st, &plan);
                manoeuvre = plan.guidance.manoeuvre;
            }
        }
        if tick.is_multiple_of(CONTROL_EVERY) {
            // The flight controller flies its estimate: feedback from the estimated state.
            let (pos_est, vel_est) = (s.pos + est.pos, s.vel + est.vel);
            let (r, yaw) = match mavlink.as_mut() {
                None => (
                    active.sample(t),
                    match yaw_hint {
                        // The heading of a recovery manoeuvre, at the yaw-rate limit.
                        Some(psi) => {
                            let step = params.yaw.rate_limit * CONTROL_DT;
                            wrap_angle(s.yaw + wrap_angle(psi - s.yaw).clamp(-step, step))
                        }
                        None => params
                            .yaw
                            .update(s.yaw, vel_est, goal - pos_est, CONTROL_DT),
                    },
                ),
                Some(m) => {
                    let (r, target) = m.autopilot_reference(tick_us(tick), pos_est);
                    let step = params.yaw.rate_limit * CONTROL_DT;
                    let yaw = target.map_or(s.yaw, |psi| {
                        wrap_angle(s.yaw + wrap_angle(psi - s.yaw).clamp(-step, step))
                    });
                    (r, yaw)
                }
            };
            last_ref_acc = r.acc;
            ref_accs.push(r.acc.to_array());
            cmd = Command {
                acc: acc_command(&params.gains, &r, pos_est, vel_est),
                yaw,
            };
            if tick > 0 {
                path.push(s.pos.to_array());
                manoeuvres.push(manoeuvre);
            }
        }
        s.step(&params.quad, &cmd, dt);
        tick += 1;
        let d = world.sdf(s.pos);
        min_clearance = min_clearance.min(d);
        if d < params.drone_radius {
            outcome = Outcome::Collided;
            break;
        }
        if final_goal && (s.pos - goal).length() < params.arrival_radius {
            outcome = Outcome::Arrived;
            break;
        }
        if tick >= timeout_ticks {
            break;
        }
    }
    path.push(s.pos.to_array());
    manoeuvres.push(manoeuvre);
    let flight_time = tick as f32 * dt;
    let length = path_length(&path);
    let path_efficiency = (outcome == Outcome::Arrived).then(|| {
        let last = *goals.last().unwrap_or(&spec.goals.first);
        let ideal = match switch_pos {
            Some(sp) => (sp - spec.start).length() + (last - sp).length(),
            None => (last - spec.start).length(),
        };
        ideal / length.max(1e-6)
    });
    let jerks = command_jerk(&ref_accs, CONTROL_DT);
    EpisodeLog {
        metrics: EpisodeMetrics {
            outcome,
            flight_time,
            path_length: length,
            mean_speed: length / flight_time.max(1e-6),
            path_efficiency,
            jerk_p95: percentile(&jerks, 0.95),
            min_clearance,
            planner_us_mean: if frames == 0 {
                0.0
            } else {
                (plan_us_sum / frames as f64) as f32
            },
            planner_us_max: plan_us_max,
            frames,
            braking_frames,
            scan_frames: recovery_frames[0],
            detour_frames: recovery_frames[1],
            give_up_frames: recovery_frames[2],
            final_goal_distance: (s.pos - *goals.last().unwrap_or(&spec.goals.first)).length(),
            camera_frames: timing.frames,
            dropped_frames: timing.dropped,
            plan_period_s: timing.mean_period_s(dt),
            latency_s: timing.mean_latency_s(dt),
            final_position: s.pos.to_array(),
        },
        path,
        manoeuvres,
        goals,
        link: mavlink.map(|m| m.figures(flight_time)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::baseline::{Baseline, BaselineParams};
    use crate::world::{MazeKind, Primitive, WorldParams, GOAL, START};
    use yopo_core::config::PlannerConfig;

    fn straight(timeout: f32) -> EpisodeSpec {
        EpisodeSpec {
            start: START,
            start_yaw: 0.0,
            goals: GoalSchedule {
                first: GOAL,
                switch: None,
            },
            timeout,
            seed: 0,
        }
    }

    fn world_with(prims: Vec<Primitive>) -> World {
        World::from_primitives(WorldParams::new(MazeKind::Walls, 0), prims)
    }

    fn baseline(speed: f32) -> Baseline {
        Baseline::new(PlannerConfig::at_speed(speed), BaselineParams::default())
    }

    #[test]
    fn baseline_reaches_the_goal_in_an_empty_world() {
        let world = world_with(Vec::new());
        let mut b = baseline(6.0);
        let log = fly(&world, &mut b, &straight(15.0), &SimParams::default(), None);
        let m = &log.metrics;
        assert_eq!(m.outcome, Outcome::Arrived, "{m:?}");
        // 19 m at up to 6 m/s from hover: well under 8 s, almost straight.
        assert!(m.flight_time < 8.0, "{m:?}");
        assert!(m.path_efficiency.unwrap() > 0.95, "{m:?}");
        assert_eq!(m.braking_frames, 0);
        assert!(
            (m.min_clearance - 2.0).abs() < 0.3,
            "ground clearance {m:?}"
        );
        // Deterministic: the same flight again gives the same path.
        let again = fly(&world, &mut b, &straight(15.0), &SimParams::default(), None);
        assert_eq!(again.path, log.path);
    }

    #[test]
    fn baseline_threads_a_gap_in_a_wall_without_collision() {
        // A wall across the flight path at x = 10 (0.4 m thick, 8 m high, y in [-20, 20])
        // with a 3 m gap centred at y = 4.
        let wall = |y0: f32, y1: f32| Primitive::Box {
            center: Vec3::new(10.0, 0.5 * (y0 + y1), 4.0),
            half: Vec3::new(0.2, 0.5 * (y1 - y0), 4.0),
            rot: Mat3::IDENTITY,
        };
        let world = world_with(vec![wall(-20.0, 2.5), wall(5.5, 20.0)]);
        let mut b = baseline(3.0);
        let log = fly(&world, &mut b, &straight(30.0), &SimParams::default(), None);
        let m = &log.metrics;
        assert_ne!(m.outcome, Outcome::Collided, "{m:?}");
        assert_eq!(m.outcome, Outcome::Arrived, "{m:?}");
        assert!(m.min_clearance > SimParams::default().drone_radius);
        // It went through the gap: some point of the path near x = 10 has y in the gap.
        assert!(log
            .path
            .iter()
            .any(|p| (p[0] - 10.0).abs() < 0.5 && p[1] > 2.5 && p[1] < 5.5));
    }

    /// A planner that notes when it was asked, and the state it got.
    struct Clocked {
        inner: Baseline,
        times: Vec<f32>,
    }

    impl Planner for Clocked {
        fn name(&self) -> &str {
            "clocked"
        }
        fn needs_depth(&self) -> bool {
            false
        }
        fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
            self.times.push(input.time);
            self.inner.plan(input)
        }
    }

    fn m7(instructions: u64) -> Timing {
        Timing::Coprocessor(crate::sim::timing::Coprocessor {
            name: "test",
            clock_hz: 480e6,
            cpi: 1.0,
            instructions,
            baud: 460_800,
            state_age_s: 0.010,
        })
    }

    #[test]
    fn a_busy_coprocessor_drops_frames_and_plans_late() {
        let world = world_with(Vec::new());
        let timing = m7(68_500_000);
        let params = SimParams {
            timing,
            ..SimParams::default()
        };
        let mut p = Clocked {
            inner: baseline(3.0),
            times: Vec::new(),
        };
        let log = fly(&world, &mut p, &straight(3.0), &params, None);
        let m = &log.metrics;
        // 142.7 ms per plan: of every five 30 Hz frames, one is planned and four are dropped.
        assert_eq!(m.camera_frames, 90);
        assert_eq!(m.frames, 18);
        assert_eq!(m.dropped_frames, 72);
        assert_eq!(m.frames + m.dropped_frames, m.camera_frames);
        // Period: five frames. Latency: state age + compute + the plan on the wire.
        let tick = 1.0 / PHYSICS_HZ as f32;
        assert!(
            (m.plan_period_s - 5.0 / 30.0).abs() <= tick,
            "{}",
            m.plan_period_s
        );
        let d = timing.delays(
            PHYSICS_HZ,
            plan_wire_bytes(&p.inner.plan(&PlannerInput {
                time: 0.0,
                vel: [0.0; 3],
                acc: [0.0; 3],
                goal: [10.0, 0.0, 0.0],
                depth: None,
                previous: None,
                estimate: Pose {
                    position: START,
                    attitude: glam::Quat::IDENTITY,
                },
                pose: Pose {
                    position: START,
                    attitude: glam::Quat::IDENTITY,
                },
                world: &world,
            })),
        );
        let want = (d.active_after + d.state_age) as f32 * tick;
        assert!(
            (m.latency_s - want).abs() <= tick,
            "{} vs {want}",
            m.latency_s
        );
        assert!((0.150..0.162).contains(&m.latency_s), "{}", m.latency_s);
        // Each plan is made from the state 10 ms (6 ticks) before its frame.
        for (i, t) in p.times.iter().enumerate() {
            let frame = (i * 5 * FRAME_EVERY as usize) as f32 * tick;
            assert!(
                (frame - t - 6.0 * tick).abs() < 1e-4 || (i == 0 && *t == 0.0),
                "{i}: {t}"
            );
        }
    }

    /// A planner that says each plan cost it `instructions`.
    struct Counting {
        inner: Baseline,
        instructions: u64,
    }

    impl Planner for Counting {
        fn name(&self) -> &str {
            "counting"
        }
        fn needs_depth(&self) -> bool {
            false
        }
        fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
            self.inner.plan(input)
        }
        fn instructions(&self) -> Option<u64> {
            Some(self.instructions)
        }
    }

    #[test]
    fn a_planner_that_counts_its_instructions_is_timed_by_them() {
        let world = world_with(Vec::new());
        // The model says 20 M instructions (a plan every second frame); the planner counts
        // 68.5 M for each of its plans, and the flight follows the planner.
        let params = SimParams {
            timing: m7(20_000_000),
            ..SimParams::default()
        };
        let mut p = Counting {
            inner: baseline(3.0),
            instructions: 68_500_000,
        };
        let m = fly(&world, &mut p, &straight(3.0), &params, None).metrics;
        assert_eq!((m.camera_frames, m.frames, m.dropped_frames), (90, 18, 72));
        let mut model = baseline(3.0);
        let m = fly(&world, &mut model, &straight(3.0), &params, None).metrics;
        assert_eq!((m.frames, m.dropped_frames), (45, 45));
        // The host timing ignores the count.
        let mut p = Counting {
            inner: baseline(3.0),
            instructions: 68_500_000,
        };
        let m = fly(&world, &mut p, &straight(1.0), &SimParams::default(), None).metrics;
        assert_eq!(m.dropped_frames, 0);
    }

    #[test]
    fn the_host_timing_plans_every_frame() {
        let world = world_with(Vec::new());
        let log = fly(
            &world,
            &mut baseline(3.0),
            &straight(1.0),
            &SimParams::default(),
            None,
        );
        let m = &log.metrics;
        assert_eq!((m.camera_frames, m.frames, m.dropped_frames), (30, 30, 0));
        assert!((m.plan_period_s - 1.0 / 30.0).abs() < 1e-4);
        assert!((m.latency_s - 0.02).abs() < 1.0 / PHYSICS_HZ as f32);
    }

    #[test]
    fn latency_delays_the_first_plan() {
        // With a 0.3 s latency the drone holds its start for the first 0.3 s.
        let world = world_with(Vec::new());
        let mut b = baseline(6.0);
        let params = SimParams {
            timing: Timing::Host { latency_s: 0.3 },
            ..SimParams::default()
        };
        let log = fly(&world, &mut b, &straight(0.5), &params, None);
        // Path at 50 Hz: sample 10 is t = 0.2 s, still at the start.
        let p = Vec3::from_array(log.path[10]);
        assert!((p - START).length() < 1e-3, "{p:?}");
        let end = Vec3::from_array(*log.path.last().unwrap());
        assert!((end - START).length() > 0.05, "{end:?}");
        assert_eq!(log.metrics.outcome, Outcome::Timeout);
    }

    /// Records the frames it gets and flies the baseline.
    struct Recorder {
        inner: Baseline,
        centre_depths: Vec<f32>,
        sizes: Vec<(usize, usize)>,
    }

    impl Planner for Recorder {
        fn name(&self) -> &str {
            "recorder"
        }
        fn needs_depth(&self) -> bool {
            true
        }
        fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
            if let Some(d) = input.depth {
                self.sizes.push((d.width, d.height));
                self.centre_depths
                    .push(d.metres[(d.height / 2) * d.width + d.width / 2]);
            }
            self.inner.plan(input)
        }
    }

    #[test]
    fn planners_that_need_depth_get_the_camera_frame() {
        // A wall face at x = 9.8 m ahead of the hovering drone.
        let wall = Primitive::Box {
            center: Vec3::new(10.0, 0.0, 4.0),
            half: Vec3::new(0.2, 20.0, 4.0),
            rot: Mat3::IDENTITY,
        };
        let world = world_with(vec![wall]);
        let camera = crate::world::camera::DepthCamera::upstream();
        let render =
            |w: &World, pose: Pose, _frame: u64| camera.render(w, pose.position, pose.attitude);
        let mut rec = Recorder {
            inner: baseline(3.0),
            centre_depths: Vec::new(),
            sizes: Vec::new(),
        };
        let log = fly(
            &world,
            &mut rec,
            &straight(0.1),
            &SimParams::default(),
            Some(&render),
        );
        assert_eq!(rec.sizes.len() as u32, log.metrics.frames);
        assert!(rec.sizes.iter().all(|&s| s == (160, 90)));
        // First frame: level hover at the start, the wall 9.8 m along the optical axis.
        assert!(
            (rec.centre_depths[0] - 9.8).abs() < 0.05,
            "{:?}",
            rec.centre_depths
        );
    }

    #[test]
    fn switching_goal_changes_the_target() {
        let g = GoalSchedule {
            first: GOAL,
            switch: Some((2.5, Vec3::new(10.0, 15.0, 2.0))),
        };
        assert_eq!(g.at(1.0), (GOAL, false));
        assert_eq!(g.at(2.5), (Vec3::new(10.0, 15.0, 2.0), true));
    }
}
