//! Per-trajectory costs (the report's "Focused Differentiable Safety Cost", "Dynamic
//! Feasibility", goal guidance, with the upstream YOPO-MINCO
//! loss weights).
//!
//! ```text
//! J = ws int|j|^2 + wa int|a|^2 + wc Safety + wg Goal + wf Feasible + wt (T0 + T1)
//! ```
//!
//! Every function here takes tensors in the layout of [`super::diff`] (`[B, 1]` per
//! trajectory, `[B, 3, 30]` per sample, body FLU frame of the image) and returns `[B, 1]`.
//!
//! ## Fields outside the graph
//!
//! The signed distance and the geodesic cost-to-go are looked up on the CPU ([`CostField`],
//! world frame) at the *values* of the samples; each sample's body-frame point is taken to the
//! world with its image's pose, and the world gradient is rotated back. Value and gradient
//! then enter the graph to first order, `d + sum(grad * (p - p.detach()))`: the forward
//! value is `d`, the backward gradient `grad`.
//!
//! ## Terms
//!
//! * **Safety.** Barrier `c(d) = relu(exp(-(d - d0)/r) - exp(-(d_safe - d0)/r))`. Free-ball
//!   chain over the 30 samples, on the distances less the collision margin `m` (upstream 0: the
//!   drone a point; the simulator's drone is a 0.25 m ball): sample `i` fails if `d_i <= m`;
//!   the segment `i -> i+1` fails (at `i + 1`) if `|p_{i+1} - p_i| > (d_i - m) + (d_{i+1} - m)`.
//!   A trajectory that fails is colliding for the costs and for the ranking. Collision-free:
//!   LogSumExp soft maximum `(logsumexp(beta c) - ln 30) / beta`. Colliding: `c` of the sample
//!   just before the first failure (sample 0 if the first sample fails).
//! * **Smoothness.** `ws int|j|^2 + wa int|a|^2` in closed form.
//! * **Time.** `wt (T0 + T1)`.
//! * **Feasible** (times `wf`): peak hinges `max relu(|v| - v_max) + max relu(|a| - a_max) +
//!   (a_max/j_max) max relu(|j| - j_max)`; curvature cap `lat_acc_weight * mean relu(|v| -
//!   v_cap)` with `v_cap = sqrt(a_soft / kappa)` clamped to `[0.5, v_max]`, `kappa = |v x a| /
//!   max(|v|, 0.5)^3` *detached*, `a_soft = rho a_max`; heading-gated cap `yaw_vlim_weight *
//!   mean relu(|v| - v_lim)`, `v_lim = sqrt(a_soft d / (2 sin theta))` (theta between the head
//!   velocity and the goal direction, `sin theta := 1` when the goal is behind, off below
//!   0.5 m/s); near-goal stop `tail_stop_weight |v_tail|` when `|g| / L < 0.9`.
//! * **Goal** (times `wg`): the geodesic cost-to-go at the tail position where
//!   [`CostField::goal_cost`] has one, else upstream's smooth-L1 of the tail error split along
//!   the start->goal ray, `huber(e_par) + 0.3 huber(|e_perp|)`, goal clipped to `L = 10 m` as
//!   the network sees it. Its gradient is detached for colliding trajectories.
use burn::tensor::{Bool, Tensor, TensorData};
use glam::{Quat, Vec3};
use yopo_core::config::{PlannerConfig, N_ANCHORS};
use yopo_core::observe::clip_goal;

use super::diff::{konst, values, Decoded, Rollout, SAMPLES};
use super::env::{CostField, Sample};

/// Cost weights and limits (upstream `traj_opt.yaml` defaults via [`Default`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostConfig {
    /// Weight of `int |jerk|^2 dt`.
    pub ws: f32,
    /// Weight of `int |acc|^2 dt`.
    pub wa: f32,
    /// Weight of the safety cost.
    pub wc: f32,
    /// Weight of the goal cost.
    pub wg: f32,
    /// Weight of the feasibility cost.
    pub wf: f32,
    /// Weight of the total duration (1/s).
    pub wt: f32,
    /// Speed limit (m/s).
    pub vel_max: f32,
    /// Acceleration limit (m/s^2).
    pub acc_max: f32,
    /// Jerk limit (m/s^3).
    pub jerk_max: f32,
    /// Normal-acceleration budget ratio `rho`, `a_soft = rho a_max`.
    pub lat_acc_ratio: f32,
    /// Weight of the curvature-dependent speed cap.
    pub lat_acc_weight: f32,
    /// Weight of the heading-gated lateral speed cap.
    pub yaw_vlim_weight: f32,
    /// Head speed below which the heading-gated cap is off (m/s).
    pub yaw_vlim_min_speed: f32,
    /// Weight of the near-goal tail stop.
    pub tail_stop_weight: f32,
    /// The tail stop is on when `|goal| / goal_length` is below this.
    pub tail_stop_ratio: f32,
    /// Barrier offset `d0` (m).
    pub d0: f32,
    /// Barrier length `r` (m).
    pub r: f32,
    /// Barrier cut-off distance `d_safe` (m): `c(d_safe) = 0`.
    pub d_safe: f32,
    /// LogSumExp sharpness `beta` (1).
    pub safety_beta: f32,
    /// Weight of the perpendicular part of the Euclidean goal error.
    pub goal_perp_weight: f32,
    /// Goal clipping length `L` (m), as the observation.
    pub goal_length: f32,
    /// Collision margin `m` (m): the free-ball chain runs on `d - m`, so a trajectory passing
    /// nearer than `m` to an obstacle counts as colliding. Upstream 0.
    #[serde(default)]
    pub collision_margin: f32,
}

impl Default for CostConfig {
    fn default() -> Self {
        Self::upstream(&PlannerConfig::UPSTREAM)
    }
}

/// Signed distances below this (m) are clamped before the exponential barrier so that deep
/// penetrations cannot overflow `f32`; only colliding trajectories ever see them, and those
/// are charged at a sample before the first failure.
pub const SDF_FLOOR: f32 = -5.0;

impl CostConfig {
    /// Upstream weights with the limits of `planner` (training speed: 6 m/s, 6 m/s^2).
    pub fn upstream(planner: &PlannerConfig) -> Self {
        CostConfig {
            ws: 0.002,
            wa: 0.002,
            wc: 1.0,
            wg: 0.6,
            wf: 1.5,
            wt: 1.5,
            vel_max: planner.vel_max(),
            acc_max: planner.acc_max(),
            jerk_max: 60.0,
            lat_acc_ratio: 0.8,
            lat_acc_weight: 1.0,
            yaw_vlim_weight: 0.2,
            yaw_vlim_min_speed: 0.5,
            tail_stop_weight: 1.0,
            tail_stop_ratio: 0.9,
            d0: 1.2,
            r: 0.6,
            d_safe: 2.0,
            safety_beta: 4.0,
            goal_perp_weight: 0.3,
            goal_length: planner.goal_length,
            collision_margin: 0.0,
        }
    }

    /// `a_soft = rho a_max` (m/s^2).
    pub fn a_soft(&self) -> f32 {
        self.lat_acc_ratio * self.acc_max
    }
}

/// What the costs need to know about the image a trajectory was planned from.
#[derive(Clone, Copy, Debug)]
pub struct Context<'a> {
    /// The sample (state, goal, pose, world).
    pub sample: &'a Sample,
    /// Its index in the dataset (what [`CostField::goal_cost`] is keyed by).
    pub index: usize,
}

impl Context<'_> {
    fn attitude(&self) -> Quat {
        let q = self.sample.attitude;
        Quat::from_xyzw(q[0], q[1], q[2], q[3]).normalize()
    }

    /// Body-frame point to the world frame.
    pub fn to_world(&self, p: [f32; 3]) -> [f32; 3] {
        (Vec3::from(self.sample.position) + self.attitude() * Vec3::from(p)).to_array()
    }

    /// World-frame vector (a gradient) to the body frame.
    pub fn to_body(&self, g: [f32; 3]) -> [f32; 3] {
        (self.attitude().inverse() * Vec3::from(g)).to_array()
    }

    /// The goal as the network sees it: body frame, clipped to `goal_length` (m).
    pub fn goal(&self, goal_length: f32) -> [f32; 3] {
        clip_goal(self.sample.goal, goal_length)
    }
}

/// `sqrt(sum over dim 1 of x^2 + eps)`: a norm whose gradient is finite at 0.
pub fn norm<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    (x.clone() * x).sum_dim(1).add_scalar(1e-12).sqrt()
}

/// Norms of sampled vectors `[B, 3, S]` -> `[B, S]`.
pub fn sample_norm(x: Tensor<3>) -> Tensor<2> {
    let [b, _, s] = x.dims();
    norm(x).reshape([b, s])
}

/// `value + sum_axis(grad * (p - p.detach()))`: a field looked up outside the graph, put back
/// into it to first order. `p`: `[B, 3, S]`; `value`: `B * S` values; `grad`: `B * 3 * S`
/// values in `p`'s layout. Returns `[B, S]`.
pub fn first_order(p: Tensor<3>, value: Vec<f32>, grad: Vec<f32>) -> Tensor<2> {
    let [b, _, s] = p.dims();
    let device = p.device();
    let delta = p.clone() - p.detach();
    let lin = (konst(grad, [b, 3, s], &device) * delta)
        .sum_dim(1)
        .reshape([b, s]);
    konst(value, [b, s], &device) + lin
}

/// Signed distance at every sample, in the graph (`[B, S]`, m), and its values.
pub fn sdf_samples(
    pos: &Tensor<3>,
    ctx: &[Context],
    field: &dyn CostField,
) -> (Tensor<2>, Vec<f32>) {
    let [b, _, s] = pos.dims();
    let p = values(pos);
    let mut d = vec![0.0f32; b * s];
    let mut g = vec![0.0f32; b * 3 * s];
    for traj in 0..b {
        let c = &ctx[traj / N_ANCHORS];
        for i in 0..s {
            let at = |ax: usize| (traj * 3 + ax) * s + i;
            let pw = c.to_world([p[at(0)], p[at(1)], p[at(2)]]);
            let (dist, grad) = field.sdf(c.sample.world, pw);
            let gb = c.to_body(grad);
            d[traj * s + i] = dist;
            for ax in 0..3 {
                g[at(ax)] = gb[ax];
            }
        }
    }
    (first_order(pos.clone(), d.clone(), g), d)
}

/// First failure of the free-ball chain of one trajectory: `positions` `3 x S` (axis-major),
/// `sdf` `S`, obstacles grown by `margin` (m). `None` when the chain holds.
pub fn first_failure(positions: &[f32], sdf: &[f32], margin: f32) -> Option<usize> {
    let s = sdf.len();
    let p = |i: usize| Vec3::new(positions[i], positions[s + i], positions[2 * s + i]);
    let d = |i: usize| sdf[i] - margin;
    (0..s).find(|&i| d(i) <= 0.0 || (i > 0 && p(i).distance(p(i - 1)) > d(i - 1) + d(i)))
}

/// First failures of every trajectory of a batch (`pos` `[B, 3, S]`, `sdf` its `B * S`
/// values), obstacles grown by `margin` (m).
pub fn failures(pos: &Tensor<3>, sdf: &[f32], margin: f32) -> Vec<Option<usize>> {
    let [b, _, s] = pos.dims();
    let p = values(pos);
    (0..b)
        .map(|t| {
            first_failure(
                &p[t * 3 * s..(t + 1) * 3 * s],
                &sdf[t * s..(t + 1) * s],
                margin,
            )
        })
        .collect()
}

/// The exponential barrier `c(d)`, elementwise.
pub fn barrier<const D: usize>(d: Tensor<D>, cfg: &CostConfig) -> Tensor<D> {
    let cut = (-(cfg.d_safe - cfg.d0) / cfg.r).exp();
    (d.clamp_min(SDF_FLOOR).sub_scalar(cfg.d0) * (-1.0 / cfg.r))
        .exp()
        .sub_scalar(cut)
        .clamp_min(0.0)
}

/// `[B, 1]` Bool mask from per-trajectory flags.
pub fn mask(flags: &[bool], device: &burn::tensor::Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(flags.to_vec(), [flags.len(), 1]), device)
}

/// Safety cost (unweighted) from the barrier values `c` `[B, S]` and the chain failures:
/// LogSumExp for collision-free trajectories, the sample before the first failure otherwise.
pub fn safety(c: Tensor<2>, failures: &[Option<usize>], cfg: &CostConfig) -> Tensor<2> {
    let [b, s] = c.dims();
    let device = c.device();
    let beta = cfg.safety_beta;
    let z = c.clone() * beta;
    let m = z.clone().max_dim(1).detach();
    let lse = ((z - m.clone()).exp().sum_dim(1).log() + m).sub_scalar((s as f32).ln()) / beta;
    let mut pick = vec![0.0f32; b * s];
    for (t, f) in failures.iter().enumerate() {
        if let Some(f) = f {
            pick[t * s + f.saturating_sub(1)] = 1.0;
        }
    }
    let picked = (c * konst(pick, [b, s], &device)).sum_dim(1);
    let collided: Vec<bool> = failures.iter().map(Option::is_some).collect();
    lse.mask_where(mask(&collided, &device), picked)
}

/// Peak hinge `max_i relu(|x_i| - limit)` over samples `[B, 3, S]` -> `[B, 1]`.
pub fn peak_hinge(x: Tensor<3>, limit: f32) -> Tensor<2> {
    sample_norm(x).sub_scalar(limit).clamp_min(0.0).max_dim(1)
}

/// Curvature-dependent speed cap `mean_i relu(|v_i| - v_cap_i)` (unweighted), curvature
/// detached.
pub fn curvature_speed(vel: Tensor<3>, acc: Tensor<3>, cfg: &CostConfig) -> Tensor<2> {
    let [b, _, s] = vel.dims();
    let speed = sample_norm(vel.clone());
    let (v, a) = (vel.detach(), acc.detach());
    let cross = sample_norm(v.clone().cross(a, 1));
    let denom = sample_norm(v).clamp_min(0.5).powi_scalar(3);
    let kappa = (cross / denom).clamp_min(1e-9);
    let cap = (kappa.recip() * cfg.a_soft())
        .sqrt()
        .clamp(0.5, cfg.vel_max.max(0.5));
    debug_assert_eq!(cap.dims(), [b, s]);
    (speed - cap).clamp_min(0.0).mean_dim(1)
}

/// The heading-gated lateral speed limit `v_lim = sqrt(a_soft d / (2 sin theta))` of one
/// image (m/s), or `None` when the gate is off (head speed below the threshold, or no goal).
pub fn heading_speed_limit(head_vel: [f32; 3], goal: [f32; 3], cfg: &CostConfig) -> Option<f32> {
    let (v, g) = (Vec3::from(head_vel), Vec3::from(goal));
    let (sv, d) = (v.length(), g.length());
    if sv < cfg.yaw_vlim_min_speed || d <= 1e-6 {
        return None;
    }
    let sin = if v.dot(g) < 0.0 {
        1.0
    } else {
        (v.cross(g).length() / (sv * d)).max(1e-6)
    };
    Some((cfg.a_soft() * d / (2.0 * sin)).sqrt())
}

/// Heading-gated cap `mean_i relu(|v_i| - v_lim)` (unweighted); `limits[b]` per trajectory
/// (`None` = off).
pub fn heading_speed(vel: Tensor<3>, limits: &[Option<f32>]) -> Tensor<2> {
    let device = vel.device();
    let b = limits.len();
    let lim: Vec<f32> = limits.iter().map(|l| l.unwrap_or(f32::MAX)).collect();
    let on: Vec<f32> = limits
        .iter()
        .map(|l| if l.is_some() { 1.0 } else { 0.0 })
        .collect();
    let speed = sample_norm(vel);
    (speed - konst(lim, [b, 1], &device))
        .clamp_min(0.0)
        .mean_dim(1)
        * konst(on, [b, 1], &device)
}

/// Near-goal stop `|v_tail|` (unweighted) where `near[b]`, else 0.
pub fn tail_stop(tail_vel: Tensor<2>, near: &[bool]) -> Tensor<2> {
    let device = tail_vel.device();
    let on: Vec<f32> = near.iter().map(|&n| if n { 1.0 } else { 0.0 }).collect();
    norm(tail_vel) * konst(on, [near.len(), 1], &device)
}

/// Smooth L1 (Huber, beta 1) of `x >= 0` given `x^2` (so that the gradient at 0 is finite).
fn huber_sq(x2: Tensor<2>) -> Tensor<2> {
    let small = x2.clone().detach().lower_elem(1.0);
    let lin = x2.clone().add_scalar(1e-12).sqrt().sub_scalar(0.5);
    lin.mask_where(small, x2 * 0.5)
}

/// Upstream's Euclidean goal term (unweighted): `huber(e_par) + w_perp huber(|e_perp|)` of the
/// tail error `e = tail - goal` split along the unit start->goal ray. `goals` `[B, 3]`.
pub fn euclidean_goal(tail_pos: Tensor<2>, goals: &[[f32; 3]], cfg: &CostConfig) -> Tensor<2> {
    let device = tail_pos.device();
    let b = goals.len();
    let dirs: Vec<f32> = goals
        .iter()
        .flat_map(|g| Vec3::from(*g).try_normalize().unwrap_or(Vec3::X).to_array())
        .collect();
    let g = konst(goals.iter().flatten().copied().collect(), [b, 3], &device);
    let u = konst(dirs, [b, 3], &device);
    let e = tail_pos - g;
    let par = (e.clone() * u.clone()).sum_dim(1);
    let perp = e - u * par.clone();
    huber_sq(par.clone() * par) + huber_sq((perp.clone() * perp).sum_dim(1)) * cfg.goal_perp_weight
}

/// Goal term (unweighted) at the tail positions `[B, 3]`: geodesic where the field has it
/// (value and gradient put into the graph to first order), Euclidean elsewhere.
pub fn goal(
    tail_pos: Tensor<2>,
    ctx: &[Context],
    field: &dyn CostField,
    cfg: &CostConfig,
) -> Tensor<2> {
    let [b, _] = tail_pos.dims();
    let device = tail_pos.device();
    let p = values(&tail_pos);
    let goals: Vec<[f32; 3]> = (0..b)
        .map(|t| ctx[t / N_ANCHORS].goal(cfg.goal_length))
        .collect();
    let mut geo_v = vec![0.0f32; b];
    let mut geo_g = vec![0.0f32; b * 3];
    let mut has = vec![false; b];
    for t in 0..b {
        let c = &ctx[t / N_ANCHORS];
        let pw = c.to_world([p[t * 3], p[t * 3 + 1], p[t * 3 + 2]]);
        if let Some((v, g)) = field.goal_cost(c.index, pw) {
            has[t] = true;
            geo_v[t] = v;
            geo_g[t * 3..t * 3 + 3].copy_from_slice(&c.to_body(g));
        }
    }
    let euclid = euclidean_goal(tail_pos.clone(), &goals, cfg);
    if !has.iter().any(|&h| h) {
        return euclid;
    }
    let geo = first_order(tail_pos.reshape([b, 3, 1]), geo_v, geo_g);
    euclid.mask_where(mask(&has, &device), geo)
}

/// Every cost of every trajectory of a batch, `[B, 1]` each, unweighted, plus what the loss
/// needs from the field lookups.
#[derive(Clone, Debug)]
pub struct Costs {
    /// Safety (barrier units).
    pub safety: Tensor<2>,
    /// `int |jerk|^2 dt`.
    pub jerk: Tensor<2>,
    /// `int |acc|^2 dt`.
    pub acc: Tensor<2>,
    /// `T0 + T1` (s).
    pub time: Tensor<2>,
    /// Goal (m), gradient detached for colliding trajectories.
    pub goal: Tensor<2>,
    /// Feasibility sum (already including its inner weights).
    pub feasible: Tensor<2>,
    /// Weighted total `J`.
    pub total: Tensor<2>,
    /// First failure of the free-ball chain, per trajectory.
    pub failures: Vec<Option<usize>>,
    /// SDF values at the samples, `B * 30` (m).
    pub sdf: Vec<f32>,
}

/// Evaluates all costs. `ctx` has one entry per image; `head_vel` per image (body, m/s).
pub fn trajectory_costs(
    d: &Decoded,
    r: &Rollout,
    ctx: &[Context],
    field: &dyn CostField,
    cfg: &CostConfig,
) -> Costs {
    let b = d.len();
    debug_assert_eq!(ctx.len(), d.images);
    let (dist, sdf) = sdf_samples(&r.pos, ctx, field);
    let fails = failures(&r.pos, &sdf, cfg.collision_margin);
    let safety = safety(barrier(dist, cfg), &fails, cfg);

    let limits: Vec<Option<f32>> = (0..b)
        .map(|t| {
            let c = &ctx[t / N_ANCHORS];
            heading_speed_limit(c.sample.vel, c.goal(cfg.goal_length), cfg)
        })
        .collect();
    let near: Vec<bool> = (0..b)
        .map(|t| {
            let g = Vec3::from(ctx[t / N_ANCHORS].goal(cfg.goal_length));
            g.length() / cfg.goal_length < cfg.tail_stop_ratio
        })
        .collect();
    let feasible = peak_hinge(r.vel.clone(), cfg.vel_max)
        + peak_hinge(r.acc.clone(), cfg.acc_max)
        + peak_hinge(r.jerk.clone(), cfg.jerk_max) * (cfg.acc_max / cfg.jerk_max)
        + curvature_speed(r.vel.clone(), r.acc.clone(), cfg) * cfg.lat_acc_weight
        + heading_speed(r.vel.clone(), &limits) * cfg.yaw_vlim_weight
        + tail_stop(d.tail_vel.clone(), &near) * cfg.tail_stop_weight;

    let collided: Vec<bool> = fails.iter().map(Option::is_some).collect();
    let g = goal(d.tail_pos.clone(), ctx, field, cfg);
    let g = g
        .clone()
        .mask_where(mask(&collided, &g.device()), g.detach());
    let time = d.t0.clone() + d.t1.clone();
    let total = r.jerk_energy.clone() * cfg.ws
        + r.acc_energy.clone() * cfg.wa
        + safety.clone() * cfg.wc
        + g.clone() * cfg.wg
        + feasible.clone() * cfg.wf
        + time.clone() * cfg.wt;
    debug_assert_eq!(sdf.len(), b * SAMPLES);
    Costs {
        safety,
        jerk: r.jerk_energy.clone(),
        acc: r.acc_energy.clone(),
        time,
        goal: g,
        feasible,
        total,
        failures: fails,
        sdf,
    }
}

/// Test support shared by the train tests: an analytic world and a gradient checker.
#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) mod testkit {
    use super::*;
    use burn::tensor::Device;

    /// A sphere of radius `r` at `c` above the ground plane `z = 0`; the goal cost-to-go is
    /// the straight distance to `geo_goal` for dataset indices in `geo` (a stand-in for a
    /// geodesic field), `None` elsewhere.
    pub struct SphereWorld {
        pub c: [f32; 3],
        pub r: f32,
        pub ground: bool,
        pub geo: Vec<usize>,
        pub geo_goal: [f32; 3],
    }

    impl SphereWorld {
        pub fn new(c: [f32; 3], r: f32) -> Self {
            SphereWorld {
                c,
                r,
                ground: false,
                geo: vec![],
                geo_goal: [10.0, 0.0, 0.0],
            }
        }
    }

    impl CostField for SphereWorld {
        fn sdf(&self, _world: u32, p: [f32; 3]) -> (f32, [f32; 3]) {
            let d = Vec3::from(p) - Vec3::from(self.c);
            let ds = d.length() - self.r;
            let gs = d.try_normalize().unwrap_or(Vec3::X).to_array();
            if self.ground && p[2] < ds {
                (p[2], [0.0, 0.0, 1.0])
            } else {
                (ds, gs)
            }
        }

        fn goal_cost(&self, sample: usize, p: [f32; 3]) -> Option<(f32, [f32; 3])> {
            if !self.geo.contains(&sample) {
                return None;
            }
            let d = Vec3::from(p) - Vec3::from(self.geo_goal);
            Some((d.length(), d.try_normalize().unwrap_or(Vec3::X).to_array()))
        }
    }

    /// A sample at `position` with yaw `yaw` (rad) about world z.
    pub fn sample(
        vel: [f32; 3],
        acc: [f32; 3],
        goal: [f32; 3],
        position: [f32; 3],
        yaw: f32,
    ) -> Sample {
        let q = Quat::from_rotation_z(yaw);
        Sample {
            depth: vec![],
            vel,
            acc,
            goal,
            position,
            attitude: [q.x, q.y, q.z, q.w],
            world: 0,
        }
    }

    /// f64 sum and sum of magnitudes of a tensor's f32 values.
    pub fn sums<const E: usize>(t: &Tensor<E>) -> (f64, f64) {
        values(t).iter().fold((0.0, 0.0), |(s, a), &v| {
            (s + v as f64, a + (v as f64).abs())
        })
    }

    /// Allowed f32 evaluation noise of a central difference with step `h` of functions whose
    /// values sum to `mag` in magnitude (both evaluations).
    pub fn fd_noise(mag: f64, h: f32) -> f32 {
        (8.0 * f32::EPSILON as f64 * mag / (2.0 * h as f64)) as f32
    }

    /// Gradient of `sum(f(x))` at `x` by autodiff vs central finite differences (plain f32
    /// device, step `h`, sums in f64): `|g - fd| <= tol * max(1, |fd|) + noise` for every
    /// entry, `noise` the f32 rounding of the evaluations ([`fd_noise`]). Returns the
    /// autodiff gradient.
    pub fn check_grad<const D: usize, const E: usize>(
        x: Vec<f32>,
        shape: [usize; D],
        h: f32,
        tol: f32,
        f: impl Fn(Tensor<D>) -> Tensor<E>,
    ) -> Vec<f32> {
        let ad = Device::flex().autodiff();
        let xt = konst(x.clone(), shape, &ad).require_grad();
        let y = f(xt.clone()).sum();
        let grads = y.backward();
        let g = values(&xt.grad(&grads).expect("gradient"));
        let plain = Device::flex();
        let eval = |v: Vec<f32>| sums(&f(konst(v, shape, &plain)));
        for i in 0..x.len() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[i] += h;
            xm[i] -= h;
            let ((fp, ap), (fm, am)) = (eval(xp), eval(xm));
            let fd = ((fp - fm) / (2.0 * h as f64)) as f32;
            let allowed = tol * fd.abs().max(1.0) + fd_noise(ap + am, h);
            assert!(
                (g[i] - fd).abs() <= allowed,
                "entry {i}: autodiff {} vs finite difference {fd} (allowed {allowed})",
                g[i]
            );
        }
        g
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop, clippy::type_complexity)]
mod tests {
    use super::testkit::*;
    use super::*;
    use burn::tensor::Device;

    fn cfg() -> CostConfig {
        CostConfig::default()
    }

    fn scalar<const D: usize>(t: Tensor<D>) -> f32 {
        values(&t)[0]
    }

    #[test]
    fn barrier_value_and_gradient() {
        let c = cfg();
        let dev = Device::flex();
        let d = konst(vec![2.0, 1.2, 3.0, 0.3, -10.0], [5], &dev);
        let v = values(&barrier(d, &c));
        let cut = (-(2.0f32 - 1.2) / 0.6).exp();
        assert!(v[0].abs() < 1e-6, "c(d_safe) = 0");
        assert!((v[1] - (1.0 - cut)).abs() < 1e-6, "c(d0) = 1 - cut");
        assert_eq!(v[2], 0.0, "cut off beyond d_safe");
        assert!((v[3] - ((0.9f32 / 0.6).exp() - cut)).abs() < 1e-5);
        assert!(
            (v[4] - ((6.2f32 / 0.6).exp() - cut)).abs() < 1.0,
            "floored at -5 m"
        );
        // d/dd = -exp(-(d - d0)/r)/r where active.
        let g = check_grad(vec![0.4, 1.0, 1.9], [3], 1e-3, 2e-3, |d| barrier(d, &c));
        assert!((g[1] + (0.2f32 / 0.6).exp() / 0.6).abs() < 1e-4);
    }

    #[test]
    fn free_ball_chain() {
        // Straight line along x, spacing 1 m.
        let s = 5;
        let mut p = vec![0.0f32; 3 * s];
        for i in 0..s {
            p[i] = i as f32;
        }
        assert_eq!(first_failure(&p, &[1.0; 5], 0.0), None);
        assert_eq!(first_failure(&p, &[1.0, 1.0, -0.1, 1.0, 1.0], 0.0), Some(2));
        assert_eq!(
            first_failure(&p, &[1.0, 1.0, 0.0, 1.0, 1.0], 0.0),
            Some(2),
            "d = 0 fails"
        );
        // Balls of 0.4 and 0.5 m do not cover the 1 m segment 1 -> 2.
        assert_eq!(first_failure(&p, &[1.0, 0.4, 0.5, 1.0, 1.0], 0.0), Some(2));
        assert_eq!(first_failure(&p, &[-1.0, 1.0, 1.0, 1.0, 1.0], 0.0), Some(0));
        // A 0.3 m margin: 0.25 m from the obstacle fails, and balls of 0.9 m less the margin
        // (0.6 + 0.6) cover the 1 m segments while 0.7 m ones (0.4 + 0.4) do not.
        assert_eq!(first_failure(&p, &[1.0, 1.0, 0.25, 1.0, 1.0], 0.3), Some(2));
        assert_eq!(first_failure(&p, &[1.0, 1.0, 0.25, 1.0, 1.0], 0.0), None);
        assert_eq!(first_failure(&p, &[0.9; 5], 0.3), None);
        assert_eq!(first_failure(&p, &[0.7; 5], 0.3), Some(1));
        assert_eq!(first_failure(&p, &[0.7; 5], 0.0), None);
    }

    #[test]
    fn safety_value_and_gradient() {
        let c = cfg();
        let dev = Device::flex();
        // Equal barrier values: the LogSumExp mean is that value.
        let cc = konst(vec![0.7; 2 * SAMPLES], [2, SAMPLES], &dev);
        let v = values(&safety(cc, &[None, Some(5)], &c));
        assert!((v[0] - 0.7).abs() < 1e-5);
        assert!((v[1] - 0.7).abs() < 1e-6);
        // Colliding: exactly the sample before the first failure.
        let vals: Vec<f32> = (0..2 * SAMPLES)
            .map(|i| 0.1 * (i % SAMPLES) as f32)
            .collect();
        let v = values(&safety(
            konst(vals.clone(), [2, SAMPLES], &dev),
            &[Some(7), Some(0)],
            &c,
        ));
        assert!((v[0] - 0.6).abs() < 1e-6);
        assert_eq!(v[1], 0.0, "first sample fails: charge sample 0");
        // One dominant sample: close to its value (soft maximum), above the mean.
        let mut one = vec![0.0f32; SAMPLES];
        one[3] = 3.0;
        let v = scalar(safety(konst(one, [1, SAMPLES], &dev), &[None], &c));
        let want = ((3.0f32 * 4.0).exp() + 29.0).ln() / 4.0 - (30.0f32).ln() / 4.0;
        assert!((v - want).abs() < 1e-5 && v > 2.0);
        // Gradients: softmax weights for the free trajectory, one-hot for the colliding one.
        let g = check_grad(vals, [2, SAMPLES], 1e-3, 2e-3, |x| {
            safety(x, &[None, Some(4)], &c)
        });
        let total: f32 = g[..SAMPLES].iter().sum();
        assert!((total - 1.0).abs() < 1e-4, "softmax weights sum to 1");
        for (i, gi) in g[SAMPLES..].iter().enumerate() {
            assert_eq!(*gi, if i == 3 { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn sdf_lookup_is_first_order_in_the_body_frame() {
        // A rotated, translated pose: the gradient w.r.t. body-frame samples must be the
        // world gradient rotated back (checked by finite differences through the lookup).
        let world = SphereWorld::new([4.0, 3.0, 1.0], 1.0);
        let s = sample([0.0; 3], [0.0; 3], [10.0, 0.0, 0.0], [1.0, 2.0, 0.5], 0.7);
        let ctx = [Context {
            sample: &s,
            index: 0,
        }];
        let pos: Vec<f32> = (0..3 * SAMPLES).map(|i| 0.05 * i as f32 - 1.0).collect();
        let dev = Device::flex();
        let (d, dv) = sdf_samples(&konst(pos.clone(), [1, 3, SAMPLES], &dev), &ctx, &world);
        let dd = values(&d);
        for i in 0..SAMPLES {
            let pb = [pos[i], pos[SAMPLES + i], pos[2 * SAMPLES + i]];
            let want = world.sdf(0, ctx[0].to_world(pb)).0;
            assert!((dd[i] - want).abs() < 1e-6 && dv[i] == dd[i]);
        }
        check_grad(pos, [1, 3, SAMPLES], 1e-3, 3e-3, |p| {
            sdf_samples(&p, &ctx, &world).0
        });
    }

    #[test]
    fn safety_through_the_field_gradient() {
        // Samples passing 0.3-1.8 m from a sphere: the whole safety chain, FD through lookups.
        let c = cfg();
        let world = SphereWorld::new([5.0, 1.5, 0.0], 0.5);
        let s = sample([0.0; 3], [0.0; 3], [10.0, 0.0, 0.0], [0.0; 3], 0.0);
        let ctx = [Context {
            sample: &s,
            index: 0,
        }];
        let mut pos = vec![0.0f32; 3 * SAMPLES];
        for i in 0..SAMPLES {
            pos[i] = 10.0 * (i + 1) as f32 / SAMPLES as f32;
            pos[SAMPLES + i] = 0.2 * (i as f32 * 0.3).sin();
        }
        let dev = Device::flex();
        let p = konst(pos.clone(), [1, 3, SAMPLES], &dev);
        let (_, dv) = sdf_samples(&p, &ctx, &world);
        assert_eq!(failures(&p, &dv, 0.0), vec![None]);
        let f = |p: Tensor<3>| {
            let (d, dv) = sdf_samples(&p, &ctx, &world);
            let fl = failures(&p, &dv, 0.0);
            safety(barrier(d, &c), &fl, &c)
        };
        assert!(scalar(f(p)) > 0.05, "the barrier is active");
        check_grad(pos, [1, 3, SAMPLES], 1e-3, 5e-3, f);
    }

    #[test]
    fn peak_hinges_value_and_gradient() {
        let dev = Device::flex();
        // Speeds 5, 7, 6.5 (along x/y): peak violation 1 at sample 1.
        let v = vec![5.0, 0.0, 6.5, 0.0, 7.0, 0.0, 0.0, 0.0, 0.0];
        assert!((scalar(peak_hinge(konst(v.clone(), [1, 3, 3], &dev), 6.0)) - 1.0).abs() < 1e-5);
        assert_eq!(
            scalar(peak_hinge(konst(v.clone(), [1, 3, 3], &dev), 8.0)),
            0.0
        );
        let g = check_grad(v, [1, 3, 3], 1e-3, 2e-3, |x| peak_hinge(x, 6.0));
        // Only the peak sample moves, along its direction.
        assert!((g[4] - 1.0).abs() < 1e-4 && g[1].abs() < 1e-6 && g[2].abs() < 1e-6);
    }

    #[test]
    fn curvature_cap_value_and_detached_gradient() {
        let c = cfg();
        let dev = Device::flex();
        // Sample 0: v = (6, 0, 0), a = (0, 9.6, 0): kappa = 9.6/36, cap = 6 sqrt(4.8/9.6).
        // Sample 1: straight (a parallel to v): cap = v_max, speed 5 -> inactive.
        let v = vec![6.0, 5.0, 0.0, 0.0, 0.0, 0.0];
        let a = vec![0.0, 1.0, 9.6, 0.0, 0.0, 0.0];
        let val = scalar(curvature_speed(
            konst(v.clone(), [1, 3, 2], &dev),
            konst(a.clone(), [1, 3, 2], &dev),
            &c,
        ));
        let want = (6.0 - 6.0 * 0.5f32.sqrt()) / 2.0;
        assert!((val - want).abs() < 1e-4, "{val} vs {want}");
        // Gradient flows only through the speed: d/dv = v/|v| / S on active samples, none
        // through the acceleration (the curvature is detached).
        let ad = Device::flex().autodiff();
        let vt = konst(v, [1, 3, 2], &ad).require_grad();
        let at = konst(a, [1, 3, 2], &ad).require_grad();
        let grads = curvature_speed(vt.clone(), at.clone(), &c).sum().backward();
        let gv = values(&vt.grad(&grads).unwrap());
        assert!((gv[0] - 0.5).abs() < 1e-5 && gv[1].abs() < 1e-6 && gv[2].abs() < 1e-6);
        assert!(at
            .grad(&grads)
            .is_none_or(|g| values(&g).iter().all(|x| *x == 0.0)));
    }

    #[test]
    fn heading_cap_value_and_gradient() {
        let c = cfg();
        // Goal 90 deg to the side at 10 m: v_lim = sqrt(4.8 * 10 / 2).
        let l = heading_speed_limit([3.0, 0.0, 0.0], [0.0, 10.0, 0.0], &c).unwrap();
        assert!((l - 24.0f32.sqrt()).abs() < 1e-5);
        // Behind: sin := 1; ahead: off (huge); slow: off.
        let behind = heading_speed_limit([3.0, 0.0, 0.0], [-10.0, 0.1, 0.0], &c).unwrap();
        let d = (100.0f32 + 0.01).sqrt();
        assert!((behind - (4.8 * d / 2.0).sqrt()).abs() < 1e-5);
        assert!(heading_speed_limit([3.0, 0.0, 0.0], [10.0, 0.0, 0.0], &c).unwrap() > 100.0);
        assert_eq!(
            heading_speed_limit([0.4, 0.0, 0.0], [0.0, 10.0, 0.0], &c),
            None
        );
        let dev = Device::flex();
        let v = vec![6.0, 3.0, 0.0, 0.0, 0.0, 0.0];
        let val = scalar(heading_speed(konst(v.clone(), [1, 3, 2], &dev), &[Some(l)]));
        assert!((val - (6.0 - l) / 2.0).abs() < 1e-5);
        assert_eq!(
            scalar(heading_speed(konst(v.clone(), [1, 3, 2], &dev), &[None])),
            0.0
        );
        check_grad(
            vec![6.0, 3.0, 0.5, 1.0, 0.2, -0.3],
            [1, 3, 2],
            1e-3,
            2e-3,
            |x| heading_speed(x, &[Some(l)]),
        );
    }

    #[test]
    fn tail_stop_value_and_gradient() {
        let dev = Device::flex();
        let v = vec![3.0, 4.0, 0.0, 1.0, 1.0, 1.0];
        let val = values(&tail_stop(konst(v.clone(), [2, 3], &dev), &[true, false]));
        assert!((val[0] - 5.0).abs() < 1e-5 && val[1] == 0.0);
        check_grad(v, [2, 3], 1e-3, 2e-3, |x| tail_stop(x, &[true, false]));
    }

    #[test]
    fn euclidean_goal_value_and_gradient() {
        let c = cfg();
        let dev = Device::flex();
        // Goal 10 m ahead; tail at (8, 0.5, 0): e_par = -2 -> 1.5, e_perp = 0.5 -> 0.125.
        let goals = [[10.0, 0.0, 0.0], [0.0, 6.0, 8.0]];
        let tails = vec![8.0, 0.5, 0.0, 0.3, 6.6, 8.8];
        let v = values(&euclidean_goal(
            konst(tails.clone(), [2, 3], &dev),
            &goals,
            &c,
        ));
        assert!((v[0] - (1.5 + 0.3 * 0.125)).abs() < 1e-5, "{}", v[0]);
        // Second: e = (0.3, 0.6, 0.8), u = (0, 0.6, 0.8): e_par = 1.0 -> 0.5; e_perp = 0.3 -> 0.045.
        assert!((v[1] - (0.5 + 0.3 * 0.045)).abs() < 1e-4, "{}", v[1]);
        check_grad(tails, [2, 3], 1e-3, 2e-3, |x| euclidean_goal(x, &goals, &c));
    }

    #[test]
    fn geodesic_goal_value_gradient_and_fallback() {
        let c = cfg();
        let mut world = SphereWorld::new([50.0, 0.0, 0.0], 1.0);
        world.geo = vec![3];
        world.geo_goal = [12.0, 4.0, 1.0];
        let s = sample([0.0; 3], [0.0; 3], [10.0, 0.0, 0.0], [1.0, 1.0, 0.0], 0.4);
        // Two images: the first has a geodesic field (index 3), the second does not.
        let ctx = [
            Context {
                sample: &s,
                index: 3,
            },
            Context {
                sample: &s,
                index: 4,
            },
        ];
        let mut tails = vec![0.0f32; 2 * N_ANCHORS * 3];
        for (i, t) in tails.iter_mut().enumerate() {
            *t = 8.0 * ((i % 3 == 0) as i32 as f32) + 0.1 * (i as f32).sin();
        }
        let dev = Device::flex();
        let v = values(&goal(
            konst(tails.clone(), [2 * N_ANCHORS, 3], &dev),
            &ctx,
            &world,
            &c,
        ));
        let e = values(&euclidean_goal(
            konst(tails.clone(), [2 * N_ANCHORS, 3], &dev),
            &[[10.0, 0.0, 0.0]; 2 * N_ANCHORS],
            &c,
        ));
        for t in 0..2 * N_ANCHORS {
            let p = [tails[3 * t], tails[3 * t + 1], tails[3 * t + 2]];
            if t < N_ANCHORS {
                let want = world.goal_cost(3, ctx[0].to_world(p)).unwrap().0;
                assert!((v[t] - want).abs() < 1e-5);
            } else {
                assert!((v[t] - e[t]).abs() < 1e-6);
            }
        }
        check_grad(tails, [2 * N_ANCHORS, 3], 1e-3, 3e-3, |x| {
            goal(x, &ctx, &world, &c)
        });
    }
}
