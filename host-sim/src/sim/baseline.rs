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
//! horizon `R = clamp(|goal|, 2, tail_radius_max)`:
//!
//! * inner waypoint `r_in (cos p cos y, cos p sin y, sin p)` with `y = alpha + dy 15 deg`,
//!   `p = beta + dp 15 deg` (the network's inner parameterisation),
//! * tails: the goal clipped to the horizon (at rest if the goal is within it, else moving at
//!   the deploy speed toward it), and the straight continuation of the inner direction to
//!   `min(2 r_in, R)` at the deploy speed,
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
//!   goal direction and the perpendicular part (weight 0.3),
//! * feasibility `F`: mean hinge of speed over `vel_max` and acceleration over `acc_max`
//!   (deploy-speed limits),
//! * continuity `K`: distance (m) between this inner waypoint and the previous plan's, both in
//!   the world frame, divided by the horizon; keeps consecutive plans in one homotopy.
//!
//! A candidate is **rejected** when a sample's clearance falls below
//! [`BaselineParams::reject_clearance`], when two consecutive samples' free balls do not
//! overlap (the segment between them may cross an obstacle), or when it leaves the arena's
//! bounds. If every candidate is rejected the plan is a braking trajectory with the braking
//! flag.

use super::planner::{Plan, PlanFlags, Planner, PlannerInput};
use crate::world::World;
use glam::{Mat3, Vec3};
use yopo_core::anchor::{anchors, Anchor};
use yopo_core::config::{PlannerConfig, N_ANCHORS};
use yopo_core::minco::{Pva, Trajectory};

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
            offsets: vec![(0.0, 0.0), (-0.6, 0.0), (0.6, 0.0), (0.0, -0.6), (0.0, 0.6)],
            inner_fractions: vec![0.35, 0.6],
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
        }
    }

    /// Cost of `traj` or `None` if it is rejected.
    fn evaluate(&self, traj: &Trajectory, tail: Vec3, goal_c: Vec3, f: &Frame<'_>) -> Option<f32> {
        let p = &self.params;
        let n = p.samples.max(1);
        let total = traj.duration();
        let vmax = self.config.vel_max();
        let amax = self.config.acc_max();
        let margin = p.reject_clearance;
        let mut prev = f.origin;
        let mut prev_free = f.world.sdf(prev) - margin;
        let c_cut = (-(p.d_safe - p.d0) / p.r).exp();
        let mut lse_terms = Vec::with_capacity(n);
        let mut feas = 0.0;
        for s in 1..=n {
            let t = total * s as f32 / n as f32;
            let (pva, _) = traj.sample(t);
            let pw = f.to_world(pva.p);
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
            let c = ((-(d - p.d0) / p.r).exp() - c_cut).max(0.0);
            lse_terms.push(p.beta * c);
            let v = Vec3::from_array(pva.v).length();
            let a = Vec3::from_array(pva.a).length();
            feas += (v - vmax).max(0.0) + (a - amax).max(0.0);
        }
        let m = lse_terms.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = m + lse_terms.iter().map(|x| (x - m).exp()).sum::<f32>().ln();
        let safety = (lse - (n as f32).ln()) / p.beta;
        let feas = feas / n as f32;
        let e = tail - goal_c;
        let u = goal_c.normalize_or(Vec3::X);
        let par = e.dot(u);
        let perp = (e - par * u).length();
        let goal = smooth_l1(par) + p.goal_perp_weight * smooth_l1(perp);
        Some(p.ws * traj.jerk_energy() + p.wt * total + p.wc * safety + p.wg * goal + p.wf * feas)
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
        let horizon = gl.clamp(2.0, cfg.tail_radius_max);
        let goal_c = goal.normalize_or(Vec3::X) * gl.min(cfg.tail_radius_max);
        let goal_within = gl <= cfg.tail_radius_max;
        let v_des = cfg.vel_max();
        let t_min = cfg.min_piece_duration_deployed();
        let half_yaw = cfg.anchor_half_yaw_deg.to_radians();
        let half_pitch = cfg.anchor_half_pitch_deg.to_radians();
        let v_body = Vec3::from_array(input.vel);

        let mut best: Option<Scored> = None;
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
                    let goal_tail = if goal_within {
                        (goal_c, Vec3::ZERO)
                    } else {
                        (goal_c, goal_c.normalize_or(Vec3::X) * v_des)
                    };
                    let ext = dir * (2.0 * r_in).min(horizon);
                    let ext_tail = (ext, dir * v_des);
                    for (tail_p, tail_v) in [goal_tail, ext_tail] {
                        let t0 = (r_in / v0).max(t_min);
                        let t1 = ((tail_p - inner).length() / v_des).max(t_min);
                        let tail = Pva {
                            p: tail_p.to_array(),
                            v: tail_v.to_array(),
                            a: [0.0; 3],
                        };
                        let Ok(traj) = Trajectory::solve(&head, inner.to_array(), &tail, [t0, t1])
                        else {
                            continue;
                        };
                        let Some(mut cost) = self.evaluate(&traj, tail_p, goal_c, &f) else {
                            continue;
                        };
                        let inner_world = f.to_world(inner.to_array());
                        if let Some(prev) = self.previous_inner {
                            cost += self.params.wk * (inner_world - prev).length() / horizon;
                        }
                        if best.is_none_or(|b| cost < b.cost) {
                            best = Some(Scored {
                                cost,
                                anchor: k as u8,
                                trajectory: traj,
                                inner_world,
                            });
                        }
                    }
                }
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
                }
            }
            None => {
                self.previous_inner = None;
                let trajectory = Trajectory::braking(&head, cfg.acc_max(), 2.0 * t_min)
                    .or_else(|_| Trajectory::braking(&Pva::at_rest([0.0; 3]), 1.0, 1.0))
                    .unwrap_or_default();
                Plan {
                    anchor: (N_ANCHORS / 2) as u8,
                    trajectory,
                    score: f32::NEG_INFINITY,
                    flags: PlanFlags {
                        braking: true,
                        degraded_input: false,
                    },
                }
            }
        }
    }
}
