//! The privileged baseline: sample candidates in every anchor's frustum, score them with the
//! paper's trajectory costs on the **true** signed distance, fly the cheapest.
//!
//! It sees the whole world (not only the depth frame), so it is an upper bound of what the
//! learned planner can do with the same trajectory family: the ceiling of the benchmark.
//!
//! ## Candidates (body frame at frame time)
//!
//! For each of the 15 anchors (`yopo_core::anchor`, yaw `alpha`, pitch `beta`) and each
//! direction offset `(dy, dp)` in [`BaselineParams::offsets`] (fractions of the anchor
//! half-cones) and each inner radius fraction in [`BaselineParams::inner_fractions`] of the
//! reach `R = tail_radius_max` (10 m):
//!
//! * inner waypoint `r_in (cos p cos y, cos p sin y, sin p)` with `y = alpha + dy 15 deg`,
//!   `p = beta + dp 15 deg` (the network's inner parameterisation),
//! * tails: the goal clipped to the reach, moving at the deploy speed along its direction (through the goal: arrival
//!   is passing within the arrival radius), plus a slower variant at rest on the goal when the
//!   goal is within reach; the straight continuation of the inner direction to `min(2 r_in, R)`
//!   at the deploy speed; and a short tail at rest at `1.5 r_in` (progress when everything
//!   farther is blocked),
//! * within reach of the goal also the direct candidates: inner waypoint half-way to the goal,
//!   tail on the goal at the deploy speed, half of it, or at rest (a privileged shortcut: the
//!   goal may be outside the field of view, e.g. when the drone banks hard),
//! * durations `T0 = r_in / v0`, `T1 = |tail - inner| / v_des`, `v0` the mean of the current
//!   forward speed and the deploy speed (at least half the deploy speed), each at least the
//!   deployed minimum piece duration,
//! * the two-piece MINCO trajectory from the head state `(0, v, a)` (`yopo_core::minco`).
//!
//! ## Cost (the paper's terms, upstream weights)
//!
//! `ws J + wt (T0 + T1) + wc S + wg G + wf F + wk K` with
//!
//! * `J = int |jerk|^2` (closed form),
//! * safety `S`: on `n = 30` samples uniform in time, `c(d) = relu(exp(-(d - d0)/r) -
//!   exp(-(d_safe - d0)/r))` with `d0 = 1.2, r = 0.6, d_safe = 2`, focused by LogSumExp:
//!   `S = (ln sum exp(beta c) - ln n) / beta`, `beta = 4`,
//! * goal `G`: smooth-L1 of the tail's error to the clipped goal, split into the part along the
//!   goal direction and the perpendicular part (weight 0.3), times `reach / |goal|` within
//!   reach (the arrival radius is 1 m: near the goal, hitting it matters more than time),
//! * feasibility `F`: mean plus peak of the hinges of speed over `vel_max` and acceleration
//!   over `acc_max` (deploy-speed limits) on the samples,
//! * continuity `K`: distance (m) between this inner waypoint and the previous plan's, both in
//!   the world frame, divided by the horizon; keeps consecutive plans in one homotopy.
//!
//! A candidate is **rejected** when a sample's clearance falls below
//! [`BaselineParams::reject_clearance`], when two consecutive samples' free balls do not
//! overlap (the segment between them may cross an obstacle), or when it leaves the arena's
//! bounds. If every candidate is rejected, the candidates are checked once more against the
//! tighter [`BaselineParams::tight_clearance`]; if still none passes the plan is a braking
//! trajectory with the braking flag.

use super::planner::{Plan, PlanFlags, Planner, PlannerInput, NO_ANCHOR};
use crate::world::World;
use glam::{Mat3, Vec3};
use yopo_core::anchor::{anchors, Anchor};
use yopo_core::config::{PlannerConfig, N_ANCHORS};
use yopo_core::minco::{Pva, Trajectory};
use yopo_core::plan::Guidance;

/// Weights and sampling of the baseline.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BaselineParams {
    /// Jerk energy weight (upstream `ws`).
    pub ws: f32,
    /// Total time weight (upstream `wt`).
    pub wt: f32,
    /// Safety weight (upstream `wc`).
    pub wc: f32,
    /// Goal weight (upstream `wg`).
    pub wg: f32,
    /// Feasibility weight (upstream `wf`).
    pub wf: f32,
    /// Continuity weight (baseline only).
    pub wk: f32,
    /// Barrier offset `d0` (m).
    pub d0: f32,
    /// Barrier length `r` (m).
    pub r: f32,
    /// LogSumExp focusing `beta`.
    pub beta: f32,
    /// Barrier cut-off distance (m).
    pub d_safe: f32,
    /// Perpendicular weight of the goal error.
    pub goal_perp_weight: f32,
    /// Samples per candidate for safety and feasibility.
    pub samples: usize,
    /// Minimum clearance of the drone centre along a candidate (m); drone radius plus margin.
    pub reject_clearance: f32,
    /// Clearance of the second pass when no candidate keeps [`BaselineParams::reject_clearance`]
    /// (m); the drone radius plus a hair.
    pub tight_clearance: f32,
    /// Inner-direction offsets `(dy, dp)` as fractions of the anchor half-cones.
    pub offsets: Vec<(f32, f32)>,
    /// Inner radius as fractions of the horizon.
    pub inner_fractions: Vec<f32>,
}

impl Default for BaselineParams {
    fn default() -> Self {
        BaselineParams {
            ws: 0.002,
            wt: 1.5,
            wc: 1.0,
            wg: 0.6,
            wf: 1.5,
            wk: 0.5,
            d0: 1.2,
            r: 0.6,
            beta: 4.0,
            d_safe: 2.0,
            goal_perp_weight: 0.3,
            samples: 30,
            reject_clearance: 0.4,
            tight_clearance: 0.27,
            offsets: vec![(0.0, 0.0), (-0.6, 0.0), (0.6, 0.0), (0.0, -0.6), (0.0, 0.6)],
            inner_fractions: vec![0.2, 0.4, 0.65],
        }
    }
}

/// The privileged sampling planner.
pub struct Baseline {
    config: PlannerConfig,
    params: BaselineParams,
    anchors: [Anchor; N_ANCHORS],
    /// Inner waypoint of the previous plan, world frame.
    previous_inner: Option<Vec3>,
    /// Goal-term gain of the current frame: `reach / clamp(|goal|, 1, reach)`.
    goal_gain: f32,
}

/// Cost of one evaluated candidate.
#[derive(Clone, Copy, Debug)]
struct Scored {
    cost: f32,
    anchor: u8,
    trajectory: Trajectory,
    inner_world: Vec3,
}

/// Geometry of the frame: body -> world.
struct Frame<'a> {
    origin: Vec3,
    rot: Mat3,
    world: &'a World,
    lo: Vec3,
    hi: Vec3,
}

impl Frame<'_> {
    fn to_world(&self, p: [f32; 3]) -> Vec3 {
        self.origin + self.rot * Vec3::from_array(p)
    }
}

fn smooth_l1(x: f32) -> f32 {
    let a = x.abs();
    if a < 1.0 {
        0.5 * a * a
    } else {
        a - 0.5
    }
}

fn spherical(yaw: f32, pitch: f32, r: f32) -> Vec3 {
    Vec3::new(
        r * pitch.cos() * yaw.cos(),
        r * pitch.cos() * yaw.sin(),
        r * pitch.sin(),
    )
}

impl Baseline {
    /// Baseline for `config` (deploy speed, limits) with `params`.
    pub fn new(config: PlannerConfig, params: BaselineParams) -> Self {
        Baseline {
            anchors: anchors(&config),
            config,
            params,
            previous_inner: None,
            goal_gain: 1.0,
        }
    }

    /// The candidate of anchor `k` through `inner` to `tail` (position, velocity) with
    /// `durations`, with its SDF-free cost, or `None` if MINCO rejects it.
    #[allow(clippy::too_many_arguments)]
    fn candidate(
        &self,
        k: usize,
        head: &Pva,
        inner: Vec3,
        tail: (Vec3, Vec3),
        durations: [f32; 2],
        goal_c: Vec3,
        f: &Frame<'_>,
    ) -> Option<Scored> {
        let end = Pva {
            p: tail.0.to_array(),
            v: tail.1.to_array(),
            a: [0.0; 3],
        };
        let trajectory = Trajectory::solve(head, inner.to_array(), &end, durations).ok()?;
        let inner_world = f.to_world(inner.to_array());
        let mut cost = self.cheap_cost(&trajectory, tail.0, goal_c);
        if let Some(prev) = self.previous_inner {
            cost += self.params.wk * (inner_world - prev).length() / self.config.tail_radius_max;
        }
        Some(Scored {
            cost,
            anchor: k as u8,
            trajectory,
            inner_world,
        })
    }

    /// Cost terms that need no signed distance: jerk, time, goal, feasibility (all >= 0).
    fn cheap_cost(&self, traj: &Trajectory, tail: Vec3, goal_c: Vec3) -> f32 {
        let p = &self.params;
        let n = p.samples.max(1);
        let total = traj.duration();
        let vmax = self.config.vel_max();
        let amax = self.config.acc_max();
        let (mut feas, mut peak) = (0.0f32, 0.0f32);
        for s in 1..=n {
            let (pva, _) = traj.sample(total * s as f32 / n as f32);
            let v = Vec3::from_array(pva.v).length();
            let a = Vec3::from_array(pva.a).length();
            let h = (v - vmax).max(0.0) + (a - amax).max(0.0);
            feas += h;
            peak = peak.max(h);
        }
        let feas = feas / n as f32 + peak;
        let e = tail - goal_c;
        let u = goal_c.normalize_or(Vec3::X);
        let par = e.dot(u);
        let perp = (e - par * u).length();
        let goal = smooth_l1(par) + p.goal_perp_weight * smooth_l1(perp);
        p.ws * traj.jerk_energy() + p.wt * total + p.wg * goal * self.goal_gain + p.wf * feas
    }

    /// Safety cost of `traj` (LogSumExp-focused barrier, >= 0) or `None` if it is rejected.
    fn safety_cost(&self, traj: &Trajectory, f: &Frame<'_>, margin: f32) -> Option<f32> {
        let p = &self.params;
        let n = p.samples.max(1);
        let total = traj.duration();
        let mut prev = f.origin;
        let mut prev_free = f.world.sdf(prev) - margin;
        let c_cut = (-(p.d_safe - p.d0) / p.r).exp();
        let mut terms = [0.0f32; 64];
        let n = n.min(terms.len());
        for (s, term) in terms.iter_mut().enumerate().take(n) {
            let t = total * (s + 1) as f32 / n as f32;
            let pw = f.to_world(traj.position(t));
            if pw.x < f.lo.x || pw.y < f.lo.y || pw.x > f.hi.x || pw.y > f.hi.y || pw.z > f.hi.z {
                return None;
            }
            let d = f.world.sdf(pw);
            let free = d - margin;
            if free <= 0.0 || (pw - prev).length() > prev_free.max(0.0) + free {
                return None;
            }
            prev = pw;
            prev_free = free;
            *term = p.beta * ((-(d - p.d0) / p.r).exp() - c_cut).max(0.0);
        }
        let terms = &terms[..n];
        let m = terms.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = m + terms.iter().map(|x| (x - m).exp()).sum::<f32>().ln();
        Some(((lse - (n as f32).ln()) / p.beta).max(0.0))
    }
}

impl Planner for Baseline {
    fn name(&self) -> &str {
        "baseline"
    }

    fn needs_depth(&self) -> bool {
        false
    }

    fn reset(&mut self) {
        self.previous_inner = None;
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
        let cfg = &self.config;
        let b = input.world.bounds();
        let f = Frame {
            origin: input.pose.position,
            rot: Mat3::from_quat(input.pose.attitude),
            world: input.world,
            lo: b.min,
            hi: b.max,
        };
        let head = Pva {
            p: [0.0; 3],
            v: input.vel,
            a: input.acc,
        };
        let goal = Vec3::from_array(input.goal);
        let gl = goal.length();
        // Inner radii are fractions of the full reach (as the network's `r_in in [0, 10] m`),
        // not of the goal distance: near the goal the plans stay as long as the speed needs.
        let horizon = cfg.tail_radius_max;
        let goal_c = goal.normalize_or(Vec3::X) * gl.min(cfg.tail_radius_max);
        let goal_within = gl <= cfg.tail_radius_max;
        self.goal_gain = cfg.tail_radius_max / gl.clamp(1.0, cfg.tail_radius_max);
        let v_des = cfg.vel_max();
        let t_min = cfg.min_piece_duration_deployed();
        let half_yaw = cfg.anchor_half_yaw_deg.to_radians();
        let half_pitch = cfg.anchor_half_pitch_deg.to_radians();
        let v_body = Vec3::from_array(input.vel);

        // Every candidate with its SDF-free cost (a lower bound of its total cost).
        let mut cands: Vec<Scored> = Vec::with_capacity(self.anchors.len() * 40);
        for (k, anchor) in self.anchors.iter().enumerate() {
            for &(dy, dp) in &self.params.offsets {
                let dir = spherical(
                    anchor.yaw + dy * half_yaw,
                    anchor.pitch + dp * half_pitch,
                    1.0,
                );
                let v0 = (0.5 * (v_body.dot(dir).max(0.0) + v_des)).max(0.5 * v_des);
                for &frac in &self.params.inner_fractions {
                    let r_in = frac * horizon;
                    let inner = dir * r_in;
                    let t0 = (r_in / v0).max(t_min);
                    let goal_dir = goal_c.normalize_or(Vec3::X);
                    let ext = dir * (2.0 * r_in).min(horizon);
                    // (tail position, tail velocity, time scale of the second piece)
                    // Toward the (clipped) goal at the deploy speed: through the goal when it is
                    // within the horizon (arrival is passing within the arrival radius).
                    let mut tails = vec![(goal_c, goal_dir * v_des, 1.0), (ext, dir * v_des, 1.0)];
                    if goal_within {
                        // Coming to rest at the goal needs time: a slower variant.
                        tails.push((goal_c, Vec3::ZERO, 1.8));
                    }
                    // A short tail that comes to rest in this direction: progress when
                    // everything farther is blocked.
                    tails.push((dir * (1.5 * r_in).min(horizon), Vec3::ZERO, 1.5));
                    for (tail_p, tail_v, scale) in tails {
                        let t1 = (scale * (tail_p - inner).length() / v_des).max(t_min);
                        cands.extend(self.candidate(
                            k,
                            &head,
                            inner,
                            (tail_p, tail_v),
                            [t0, t1],
                            goal_c,
                            &f,
                        ));
                    }
                }
            }
        }
        // Near the goal: straight at it, inner waypoint half-way (labelled with the anchor
        // nearest the goal direction), through it at full or half speed or coming to rest.
        if goal_within {
            let dir = goal_c.normalize_or(Vec3::X);
            let k = self
                .anchors
                .iter()
                .enumerate()
                .max_by(|a, b| {
                    let da = Vec3::from_array(a.1.direction()).dot(dir);
                    let db = Vec3::from_array(b.1.direction()).dot(dir);
                    da.total_cmp(&db)
                })
                .map_or(N_ANCHORS / 2, |(k, _)| k);
            let inner = 0.5 * goal_c;
            let v0 = (0.5 * (v_body.dot(dir).max(0.0) + v_des)).max(0.5 * v_des);
            let t0 = (0.5 * gl / v0).max(t_min);
            // (tail velocity, time scale of piece 0, of piece 1): the slow variants turn
            // within the acceleration limit when the goal is beside the drone.
            for (tail_v, s0, s1) in [
                (dir * v_des, 1.0, 1.0),
                (dir * (0.5 * v_des), 1.0, 1.4),
                (Vec3::ZERO, 1.0, 1.8),
                (Vec3::ZERO, 2.0, 3.0),
                (Vec3::ZERO, 3.0, 4.5),
            ] {
                let t1 = (s1 * 0.5 * gl / v_des).max(t_min);
                cands.extend(self.candidate(
                    k,
                    &head,
                    inner,
                    (goal_c, tail_v),
                    [s0 * t0, t1],
                    goal_c,
                    &f,
                ));
            }
        }
        // Branch and bound: the safety cost is >= 0, so once the next lower bound is no
        // better than the best total, no later candidate can win.
        cands.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        let mut best: Option<Scored> = None;
        // First with the full clearance margin; if nothing passes, once more with the bare
        // drone radius (a tight but collision-free plan beats an obstacle-blind brake).
        for margin in [self.params.reject_clearance, self.params.tight_clearance] {
            for c in &cands {
                if best.is_some_and(|b| c.cost >= b.cost) {
                    break;
                }
                if let Some(safety) = self.safety_cost(&c.trajectory, &f, margin) {
                    let total = c.cost + self.params.wc * safety;
                    if best.is_none_or(|b| total < b.cost) {
                        best = Some(Scored { cost: total, ..*c });
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        match best {
            Some(s) => {
                self.previous_inner = Some(s.inner_world);
                Plan {
                    anchor: s.anchor,
                    trajectory: s.trajectory,
                    score: -s.cost,
                    flags: PlanFlags::default(),
                    guidance: Guidance::TRACK,
                }
            }
            None => {
                self.previous_inner = None;
                let trajectory =
                    Trajectory::braking(&head, cfg.acc_max_train.max(cfg.acc_max()), 2.0 * t_min)
                        .or_else(|_| Trajectory::braking(&Pva::at_rest([0.0; 3]), 1.0, 1.0))
                        .unwrap_or_default();
                Plan {
                    anchor: NO_ANCHOR,
                    trajectory,
                    score: f32::NEG_INFINITY,
                    flags: PlanFlags {
                        braking: true,
                        all_invalid: true,
                        ..PlanFlags::default()
                    },
                    guidance: Guidance::TRACK,
                }
            }
        }
    }
}
