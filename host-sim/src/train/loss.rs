//! The training loss of one batch: raw head -> decode -> MINCO -> costs -> scalar.
//!
//! ```text
//! L = mean_n,k( J_nk / mean_k(J_nk) * max(score_nk, 1e-3) )         generation (score, mean detached)
//!   + rank_weight   * mean_n CE(score_n., argmin_k [J_nk + Lambda collide_nk])
//!   + inner_weight  * mean_{collision-free}(x2 - clamp(|g_n| - 1, -1, 0))^2
//!   + radius_weight * mean( w |y - mu| / b + ln b ),  w = 3 if mu > y else 1
//! ```
//!
//! * Per-image mean normalisation (`J / mean_k J`, the mean detached) makes hazardous and
//!   benign images contribute equally.
//! * Ranking: the target is the cheapest collision-free candidate; colliding candidates rank
//!   behind every feasible one (`Lambda` infinite: a lexicographic order), so when all collide
//!   the least-bad one is the target. The softplus scores are the logits.
//! * Inner-waypoint regulariser: pulls the inner radius offset `x2` of collision-free
//!   candidates to `|g_n| - 1` (`g_n` the normalised goal of the observation), i.e. the inner
//!   waypoint to half the goal distance.
//! * Corridor: label `y_k = 1 - exp(-max(d, 0) / lambda)` with `d` the SDF at `t_k = k/10
//!   (T0 + T1)`, `k = 1..10`, snapped to the nearest of the 30 samples; warped asymmetric
//!   Laplace NLL.
use burn::tensor::activation::log_softmax;
use burn::tensor::Tensor;
use glam::Vec3;
use yopo_core::config::{PlannerConfig, CORRIDOR_BALLS, N_ANCHORS};

use super::cost::{trajectory_costs, Context, CostConfig, Costs};
use super::diff::{decode, konst, rollout, sample_times, values, SAMPLES};
use super::env::{CostField, Sample};

/// Loss configuration (upstream defaults via [`Default`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossConfig {
    /// Decode configuration (training speed).
    pub planner: PlannerConfig,
    /// Per-trajectory cost weights.
    pub cost: CostConfig,
    /// Weight of the ranking cross-entropy.
    pub rank_weight: f32,
    /// Weight of the inner-waypoint regulariser.
    pub inner_reg_weight: f32,
    /// Weight of the corridor radius NLL.
    pub radius_weight: f32,
    /// Weight of over-estimation (`mu > y`) in the corridor NLL.
    pub radius_over_weight: f32,
    /// Lower clamp of the detached score in the generation loss.
    pub score_floor: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        let planner = PlannerConfig::UPSTREAM;
        LossConfig {
            planner,
            cost: CostConfig::upstream(&planner),
            rank_weight: 1.0,
            inner_reg_weight: 3.0,
            radius_weight: 1.0,
            radius_over_weight: 3.0,
            score_floor: 1e-3,
        }
    }
}

/// Every term of a batch loss as plain numbers, for the loss log. Cost terms are the batch
/// means of the unweighted per-trajectory costs.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossParts {
    /// The scalar loss.
    pub total: f32,
    /// Score-weighted, mean-normalised generation loss.
    pub generation: f32,
    /// Ranking cross-entropy.
    pub rank: f32,
    /// Inner-waypoint regulariser (unweighted).
    pub inner_reg: f32,
    /// Corridor radius NLL (unweighted).
    pub radius: f32,
    /// Mean weighted trajectory cost `J`.
    pub cost: f32,
    /// Mean safety cost.
    pub safety: f32,
    /// Mean `int |jerk|^2`.
    pub jerk: f32,
    /// Mean `int |acc|^2`.
    pub acc: f32,
    /// Mean duration `T0 + T1` (s).
    pub time: f32,
    /// Mean goal cost (m).
    pub goal: f32,
    /// Mean feasibility cost.
    pub feasible: f32,
    /// Fraction of candidates whose free-ball chain fails.
    pub collision_rate: f32,
    /// Fraction of images whose ranking target (the cheapest collision-free candidate)
    /// collides, i.e. all 15 candidates collide.
    pub all_collide_rate: f32,
}

fn mean(v: &[f32]) -> f32 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f32>() / v.len() as f32
    }
}

/// The ranking target of each image: the cheapest collision-free candidate, else the
/// cheapest. `cost` `N * 15` values, `collided` per candidate.
pub fn rank_targets(cost: &[f32], collided: &[bool]) -> Vec<usize> {
    cost.chunks(N_ANCHORS)
        .zip(collided.chunks(N_ANCHORS))
        .map(|(c, k)| {
            (0..c.len())
                .min_by(|&i, &j| {
                    (k[i], c[i])
                        .partial_cmp(&(k[j], c[j]))
                        .unwrap_or(std::cmp::Ordering::Equal)
                })
                .unwrap_or(0)
        })
        .collect()
}

/// Corridor labels `[B, 10]` on the warped scale from the SDF at the samples (`B * 30`) and
/// the durations.
pub fn corridor_labels(sdf: &[f32], t0: &[f32], t1: &[f32], lambda: f32) -> Vec<f32> {
    let b = t0.len();
    let mut out = vec![0.0f32; b * CORRIDOR_BALLS];
    for t in 0..b {
        let times = sample_times(t0[t], t1[t]);
        let total = t0[t] + t1[t];
        for k in 0..CORRIDOR_BALLS {
            let tk = (k + 1) as f32 / CORRIDOR_BALLS as f32 * total;
            let nearest = (0..SAMPLES)
                .min_by(|&i, &j| {
                    (times[i] - tk)
                        .abs()
                        .partial_cmp(&(times[j] - tk).abs())
                        .unwrap_or(std::cmp::Ordering::Equal)
                })
                .unwrap_or(SAMPLES - 1);
            let d = sdf[t * SAMPLES + nearest].max(0.0);
            out[t * CORRIDOR_BALLS + k] = 1.0 - (-d / lambda).exp();
        }
    }
    out
}

/// Warped asymmetric Laplace NLL, mean over all balls: `w |y - mu| / b + ln b`,
/// `w = over_weight` where `mu > y`. `labels` `[B, 10]` values.
pub fn corridor_nll(mu: Tensor<2>, b: Tensor<2>, labels: Vec<f32>, over_weight: f32) -> Tensor<1> {
    let dims = mu.dims();
    let y = konst(labels, dims, &mu.device());
    let err = mu.clone() - y;
    let over = err.clone().detach().greater_elem(0.0);
    let w = err.clone().ones_like().mask_fill(over, over_weight);
    (w * err.abs() / b.clone() + b.log()).mean()
}

/// Score-weighted, per-image mean-normalised generation loss: `mean(J / mean_k(J) *
/// max(score, floor))`, the normaliser and the score detached. `j`, `score`: `[N, 15]`.
pub fn generation_loss(j: Tensor<2>, score: Tensor<2>, floor: f32) -> Tensor<1> {
    let norm = j.clone().detach().mean_dim(1).clamp_min(1e-6);
    let weight = score.detach().clamp_min(floor);
    (j / norm * weight).mean()
}

/// Ranking cross-entropy of the scores `[N, 15]` (logits) against one target per image.
pub fn rank_loss(score: Tensor<2>, targets: &[usize]) -> Tensor<1> {
    let [n, k] = score.dims();
    let mut onehot = vec![0.0f32; n * k];
    for (img, &t) in targets.iter().enumerate() {
        onehot[img * k + t] = 1.0;
    }
    let onehot = konst(onehot, [n, k], &score.device());
    (log_softmax(score, 1) * onehot).sum_dim(1).mean().neg()
}

/// Inner-waypoint regulariser `mean_{free}(x2 - target)^2` over the candidates flagged
/// `free` (0 when none is); `x2` `[B, 1]`, `target` `B` values.
pub fn inner_regulariser(x2: Tensor<2>, target: Vec<f32>, free: &[bool]) -> Tensor<1> {
    let device = x2.device();
    let b = free.len();
    let on: Vec<f32> = free.iter().map(|&f| if f { 1.0 } else { 0.0 }).collect();
    let n_free: f32 = on.iter().sum();
    let diff = x2 - konst(target, [b, 1], &device);
    (diff.clone() * diff * konst(on, [b, 1], &device)).sum() / n_free.max(1.0)
}

/// Batch loss from the raw head.
///
/// * `head`: raw head `[N, 35, 3, 5]` (the model's output, any burn device; on an autodiff
///   device the loss is differentiable w.r.t. it).
/// * `batch`: the `N` samples the head was computed from, in order.
/// * `indices`: their indices in the dataset (`CostField::goal_cost` is keyed by them).
/// * `field`: signed distance and goal cost-to-go (queried on the CPU).
///
/// Returns the scalar loss (`[1]`) and its parts as plain numbers.
pub fn batch_loss(
    head: Tensor<4>,
    batch: &[&Sample],
    indices: &[usize],
    field: &dyn CostField,
    cfg: &LossConfig,
) -> (Tensor<1>, LossParts) {
    let n = batch.len();
    assert_eq!(head.dims()[0], n, "one raw head per sample");
    assert_eq!(indices.len(), n, "one dataset index per sample");
    let device = head.device();
    let b = n * N_ANCHORS;
    let ctx: Vec<Context> = batch
        .iter()
        .zip(indices)
        .map(|(s, &i)| Context {
            sample: s,
            index: i,
        })
        .collect();
    let per_traj = |f: &dyn Fn(&Sample) -> [f32; 3]| -> Tensor<2> {
        let v: Vec<f32> = (0..b).flat_map(|t| f(batch[t / N_ANCHORS])).collect();
        konst(v, [b, 3], &device)
    };
    let d = decode(head, &cfg.planner);
    let r = rollout(&d, per_traj(&|s| s.vel), per_traj(&|s| s.acc));
    let costs = trajectory_costs(&d, &r, &ctx, field, &cfg.cost);
    let Costs {
        total: j,
        failures,
        sdf,
        ..
    } = &costs;
    let collided: Vec<bool> = failures.iter().map(Option::is_some).collect();

    let jm = j.clone().reshape([n, N_ANCHORS]);
    let score = d.score.clone().reshape([n, N_ANCHORS]);
    let generation = generation_loss(jm, score.clone(), cfg.score_floor);

    let j_vals = values(j);
    let targets = rank_targets(&j_vals, &collided);
    let rank = rank_loss(score, &targets);

    let mut target = vec![0.0f32; b];
    for (t, tg) in target.iter_mut().enumerate() {
        let g = Vec3::from(ctx[t / N_ANCHORS].goal(cfg.planner.goal_length));
        let gn = g.length() / g.length().max(cfg.planner.goal_length);
        *tg = (gn - 1.0).clamp(-1.0, 0.0);
    }
    let free: Vec<bool> = collided.iter().map(|c| !c).collect();
    let inner_reg = inner_regulariser(d.inner_radius_offset.clone(), target, &free);

    // Corridor radius NLL.
    let (t0, t1) = (values(&d.t0), values(&d.t1));
    let labels = corridor_labels(sdf, &t0, &t1, cfg.planner.radius_warp_lambda);
    let radius = corridor_nll(
        d.corridor_mu.clone(),
        d.corridor_b.clone(),
        labels,
        cfg.radius_over_weight,
    );

    let total = generation.clone()
        + rank.clone() * cfg.rank_weight
        + inner_reg.clone() * cfg.inner_reg_weight
        + radius.clone() * cfg.radius_weight;

    let scalar = |t: &Tensor<1>| values(t).first().copied().unwrap_or(f32::NAN);
    let parts = LossParts {
        total: scalar(&total),
        generation: scalar(&generation),
        rank: scalar(&rank),
        inner_reg: scalar(&inner_reg),
        radius: scalar(&radius),
        cost: mean(&j_vals),
        safety: mean(&values(&costs.safety)),
        jerk: mean(&values(&costs.jerk)),
        acc: mean(&values(&costs.acc)),
        time: mean(&values(&costs.time)),
        goal: mean(&values(&costs.goal)),
        feasible: mean(&values(&costs.feasible)),
        collision_rate: collided.iter().filter(|&&c| c).count() as f32 / b.max(1) as f32,
        all_collide_rate: targets
            .iter()
            .enumerate()
            .filter(|(img, k)| collided[img * N_ANCHORS + **k])
            .count() as f32
            / n.max(1) as f32,
    };
    (total, parts)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop, clippy::type_complexity)]
mod tests {
    use super::*;
    use crate::train::cost::testkit::{check_grad, fd_noise, sample, sums, SphereWorld};
    use crate::train::cost::{trajectory_costs, Context};
    use burn::tensor::Device;
    use yopo_core::config::{GRID_COLS, GRID_ROWS, HEAD_CHANNELS};

    #[test]
    fn rank_target_is_the_cheapest_collision_free_candidate() {
        let mut cost = vec![5.0f32; 2 * N_ANCHORS];
        let mut coll = vec![false; 2 * N_ANCHORS];
        cost[3] = 1.0; // cheapest, but collides
        coll[3] = true;
        cost[8] = 2.0;
        // Image 1: everything collides -> the least bad.
        for c in coll[N_ANCHORS..].iter_mut() {
            *c = true;
        }
        cost[N_ANCHORS + 11] = 4.0;
        assert_eq!(rank_targets(&cost, &coll), vec![8, 11]);
    }

    #[test]
    fn corridor_labels_snap_to_the_nearest_sample() {
        let sdf: Vec<f32> = (0..SAMPLES).map(|i| 0.1 * i as f32 - 0.5).collect();
        // T0 = T1 = 1: t_k = 0.2 k; samples at s/15 and 1 + s/15.
        let y = corridor_labels(&sdf, &[1.0], &[1.0], 2.0);
        let warp = |d: f32| 1.0 - (-d.max(0.0) / 2.0).exp();
        assert_eq!(y[0], warp(sdf[2]), "t = 0.2 s -> sample 3/15 (index 2)");
        assert_eq!(y[4], warp(sdf[14]), "t = 1.0 s -> end of piece 0");
        assert_eq!(y[9], warp(sdf[29]));
        assert_eq!(warp(sdf[2]), 0.0, "negative distance -> 0");
        // Unequal pieces: T0 = 0.3, T1 = 2.7, t_1 = 0.3 -> index 14; t_2 = 0.6 -> 0.3 + 2.7 s/15
        // nearest at s = 2 (0.66), index 16.
        let y = corridor_labels(&sdf, &[0.3], &[2.7], 2.0);
        assert_eq!(y[0], warp(sdf[14]));
        assert_eq!(y[1], warp(sdf[16]));
    }

    #[test]
    fn corridor_nll_value_and_gradient() {
        let dev = Device::flex();
        let mu = konst(vec![0.5, 0.2], [1, 2], &dev);
        let b = konst(vec![0.1, 0.4], [1, 2], &dev);
        let v = values(&corridor_nll(mu, b, vec![0.3, 0.6], 3.0))[0];
        // Over-estimate: 3 * 0.2 / 0.1 + ln 0.1; under: 0.4 / 0.4 + ln 0.4; mean of two.
        let want = ((6.0 + 0.1f32.ln()) + (1.0 + 0.4f32.ln())) / 2.0;
        assert!((v - want).abs() < 1e-5);
        let g = check_grad(vec![0.5, 0.2], [1, 2], 1e-3, 2e-3, |m| {
            corridor_nll(
                m,
                konst(vec![0.1, 0.4], [1, 2], &Device::flex()),
                vec![0.3, 0.6],
                3.0,
            )
            .reshape([1, 1])
        });
        assert!((g[0] - 15.0).abs() < 1e-3 && (g[1] + 1.25).abs() < 1e-4);
        check_grad(vec![0.1, 0.4], [1, 2], 1e-4, 3e-3, |bb| {
            let mu = konst(vec![0.5, 0.2], [1, 2], &Device::flex());
            corridor_nll(mu, bb, vec![0.3, 0.6], 3.0).reshape([1, 1])
        });
    }

    fn head_values(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed;
        (0..n * HEAD_CHANNELS * N_ANCHORS)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                ((s >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 1.5
            })
            .collect()
    }

    #[allow(non_snake_case)]
    fn SHAPE(n: usize) -> [usize; 4] {
        [n, HEAD_CHANNELS, GRID_ROWS, GRID_COLS]
    }

    #[test]
    fn batch_loss_parts_are_consistent() {
        let world = SphereWorld {
            ground: true,
            ..SphereWorld::new([6.0, 0.5, 1.5], 1.2)
        };
        let s0 = sample(
            [4.0, 0.3, 0.0],
            [0.5, 0.0, 0.0],
            [10.0, 1.0, 0.0],
            [0.0, 0.0, 1.5],
            0.0,
        );
        let s1 = sample(
            [1.0, 0.0, 0.2],
            [0.0, 0.5, 0.0],
            [3.0, -4.0, 0.5],
            [1.0, -1.0, 2.0],
            0.3,
        );
        let batch = [&s0, &s1];
        let dev = Device::flex();
        let cfg = LossConfig::default();
        let head = konst(head_values(2, 1), SHAPE(2), &dev);
        let (loss, p) = batch_loss(head, &batch, &[0, 1], &world, &cfg);
        let total = values(&loss)[0];
        assert!(total.is_finite() && (total - p.total).abs() < 1e-5);
        let recombined = p.generation + p.rank + 3.0 * p.inner_reg + p.radius;
        assert!((recombined - p.total).abs() < 1e-4 * p.total.abs().max(1.0));
        assert!(p.generation > 0.0 && p.rank > 0.0 && p.radius.is_finite());
        assert!(
            (0.0..=1.0).contains(&p.collision_rate) && p.collision_rate > 0.0,
            "{p:?}"
        );
        assert!(p.time > 0.2 && p.jerk > 0.0 && p.acc > 0.0 && p.goal > 0.0);
    }

    #[test]
    fn trajectory_cost_gradient_matches_finite_differences() {
        // The whole chain raw head -> decode -> MINCO -> field lookups -> J, against central
        // differences. Open world with a sphere in reach but no collision flips under the
        // steps; the curvature cap is off here because its detached curvature is by design
        // not the finite difference (tested on its own in `cost`).
        let world = SphereWorld::new([7.0, 2.5, 0.0], 1.0);
        let s0 = sample(
            [3.0, 0.5, 0.0],
            [0.5, -0.2, 0.1],
            [10.0, 2.0, 0.5],
            [0.0, 0.0, 1.5],
            0.2,
        );
        let ctx = [Context {
            sample: &s0,
            index: 0,
        }];
        let mut cfg = LossConfig::default();
        cfg.cost.lat_acc_weight = 0.0;
        let x = head_values(1, 5);
        let j = |head: Tensor<4>| {
            let dev = head.device();
            let d = decode(head, &cfg.planner);
            let hv = konst(s0.vel.repeat(N_ANCHORS), [N_ANCHORS, 3], &dev);
            let ha = konst(s0.acc.repeat(N_ANCHORS), [N_ANCHORS, 3], &dev);
            let r = rollout(&d, hv, ha);
            trajectory_costs(&d, &r, &ctx, &world, &cfg.cost)
        };
        let plain = Device::flex();
        let base = j(konst(x.clone(), SHAPE(1), &plain));
        let safe: Vec<usize> = (0..N_ANCHORS)
            .filter(|&k| base.failures[k].is_none())
            .collect();
        assert!(safe.len() >= 2, "some free candidates");
        let ad = Device::flex().autodiff();
        let xt = konst(x.clone(), SHAPE(1), &ad).require_grad();
        let g = values(&xt.grad(&j(xt.clone()).total.sum().backward()).unwrap());
        let eval = |v: Vec<f32>| sums(&j(konst(v, SHAPE(1), &plain)).total);
        // Every trajectory channel of two collision-free anchors (NCHW index ch * 15 + k).
        for &k in &safe[..2] {
            for ch in 0..14 {
                let i = ch * N_ANCHORS + k;
                let h = 1e-3f32;
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[i] += h;
                xm[i] -= h;
                let ((fp, ap), (fm, am)) = (eval(xp), eval(xm));
                let fd = ((fp - fm) / (2.0 * h as f64)) as f32;
                let allowed = 5e-3 * fd.abs().max(1.0) + fd_noise(ap + am, h);
                assert!(
                    (g[i] - fd).abs() <= allowed,
                    "anchor {k} ch {ch}: {} vs {fd} ({allowed})",
                    g[i]
                );
            }
            for ch in 14..HEAD_CHANNELS {
                assert_eq!(
                    g[ch * N_ANCHORS + k],
                    0.0,
                    "score and corridor do not enter J"
                );
            }
        }
    }

    #[test]
    fn generation_loss_value_and_gradient() {
        let dev = Device::flex();
        let j = konst(vec![1.0, 3.0], [1, 2], &dev);
        let s = konst(vec![0.5, 0.0], [1, 2], &dev);
        // mean J = 2: (0.5 * 0.5 + 1.5 * 0.001) / 2.
        let v = values(&generation_loss(j, s, 1e-3))[0];
        assert!((v - (0.25 + 0.0015) / 2.0).abs() < 1e-6);
        // d/dJ_k = w_k / (mean J) / count, normaliser and score detached.
        let ad = Device::flex().autodiff();
        let jt = konst(vec![1.0, 3.0], [1, 2], &ad).require_grad();
        let st = konst(vec![0.5, 0.0], [1, 2], &ad).require_grad();
        let grads = generation_loss(jt.clone(), st.clone(), 1e-3).backward();
        let gj = values(&jt.grad(&grads).unwrap());
        assert!((gj[0] - 0.125).abs() < 1e-6 && (gj[1] - 0.00025).abs() < 1e-7);
        assert!(st
            .grad(&grads)
            .is_none_or(|g| values(&g).iter().all(|x| *x == 0.0)));
    }

    #[test]
    fn rank_loss_value_and_gradient() {
        let dev = Device::flex();
        let s = vec![0.2, 1.0, 0.5, 2.0, 0.0, 0.1];
        let v = values(&rank_loss(konst(s.clone(), [2, 3], &dev), &[1, 0]))[0];
        let lse = |a: &[f32]| a.iter().map(|x| x.exp()).sum::<f32>().ln();
        let want = ((lse(&s[..3]) - 1.0) + (lse(&s[3..]) - 2.0)) / 2.0;
        assert!((v - want).abs() < 1e-5);
        // Gradient (softmax - onehot) / N.
        let g = check_grad(s.clone(), [2, 3], 1e-3, 2e-3, |x| {
            rank_loss(x, &[1, 0]).reshape([1, 1])
        });
        let z: f32 = s[..3].iter().map(|x| x.exp()).sum();
        assert!((g[1] - (1.0f32.exp() / z - 1.0) / 2.0).abs() < 1e-4);
    }

    #[test]
    fn inner_regulariser_value_and_gradient() {
        let dev = Device::flex();
        let x2 = vec![0.5, -0.2, 0.9];
        let tg = vec![0.0, -0.5, -1.0];
        let free = [true, true, false];
        let v = values(&inner_regulariser(
            konst(x2.clone(), [3, 1], &dev),
            tg.clone(),
            &free,
        ))[0];
        assert!((v - (0.25 + 0.09) / 2.0).abs() < 1e-6);
        let g = check_grad(x2, [3, 1], 1e-3, 2e-3, |x| {
            inner_regulariser(x, tg.clone(), &free).reshape([1, 1])
        });
        assert!((g[0] - 0.5).abs() < 1e-4 && g[2] == 0.0);
        let none = inner_regulariser(konst(vec![0.5], [1, 1], &dev), vec![0.0], &[false]);
        assert_eq!(values(&none)[0], 0.0);
    }

    #[test]
    fn colliding_trajectories_get_no_goal_gradient() {
        // Inside a huge sphere: every trajectory collides (at its first sample).
        let world = SphereWorld::new([0.0, 0.0, 0.0], 30.0);
        let s0 = sample([3.0, 0.0, 0.0], [0.0; 3], [10.0, 0.0, 0.0], [0.0; 3], 0.0);
        let ctx = [Context {
            sample: &s0,
            index: 0,
        }];
        let cfg = LossConfig::default();
        let ad = Device::flex().autodiff();
        let xt = konst(head_values(1, 9), SHAPE(1), &ad).require_grad();
        let d = decode(xt.clone(), &cfg.planner);
        let hv = konst([3.0, 0.0, 0.0].repeat(N_ANCHORS), [N_ANCHORS, 3], &ad);
        let r = rollout(&d, hv, Tensor::zeros([N_ANCHORS, 3], &ad));
        let costs = trajectory_costs(&d, &r, &ctx, &world, &cfg.cost);
        assert!(costs.failures.iter().all(Option::is_some));
        assert!(values(&costs.goal).iter().all(|g| *g > 0.0));
        let grads = costs.goal.sum().backward();
        assert!(xt
            .grad(&grads)
            .is_none_or(|g| values(&g).iter().all(|x| *x == 0.0)));
    }

    #[test]
    fn smoothness_and_time_gradients_match_finite_differences() {
        let cfg = LossConfig::default();
        let x = head_values(1, 3);
        let hv = [2.0f32, 0.5, 0.0].repeat(N_ANCHORS);
        let ha = [0.5f32, -0.5, 0.2].repeat(N_ANCHORS);
        // Only channels that move the trajectory and its timing (0..14) of anchor 4.
        let f = |head: Tensor<4>| {
            let dev = head.device();
            let d = decode(head, &cfg.planner);
            let r = rollout(
                &d,
                konst(hv.clone(), [N_ANCHORS, 3], &dev),
                konst(ha.clone(), [N_ANCHORS, 3], &dev),
            );
            (r.jerk_energy * cfg.cost.ws + r.acc_energy * cfg.cost.wa + (d.t0 + d.t1) * cfg.cost.wt)
                .narrow(0, 4, 1)
        };
        let g = check_grad(x, SHAPE(1), 3e-3, 5e-3, f);
        assert!(g.iter().any(|v| v.abs() > 1e-3));
    }
}
