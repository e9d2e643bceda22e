//! Differentiable decode and two-piece MINCO inside the training graph.
//!
//! The same formulas, channel layout and constants as [`yopo_core::decode`] and
//! [`yopo_core::minco`] (docs/DECODE.md), written with burn tensor operations so that the
//! costs of [`super::cost`] reach the raw head by autodiff. Nothing here names a backend: the
//! tensors live on whatever [`Device`] the head came from (flex CPU, CUDA, wgpu, with or
//! without autodiff).
//!
//! ## Layout
//!
//! The model's raw head is `[N, 35, 3, 5]` (NCHW). Decode flattens it to one row per
//! *trajectory*: `B = N * 15` rows, row `b = n * 15 + k`, `k = r * 5 + c` the anchor in image
//! order (as [`yopo_core::anchor`]). Per-trajectory scalars are `[B, 1]`, vectors `[B, 3]`,
//! sampled quantities `[B, 3, 30]` (axis, then sample). All in the body FLU frame of the
//! image at plan time: m, m/s, m/s^2, m/s^3, s.
//!
//! ## MINCO
//!
//! As in the core: each piece is the quintic Hermite interpolant between its end states; the
//! junction velocity and acceleration come from the 2 x 2 jerk/snap-continuity system per axis
//! (determinant `432 (u + w)^4 > 0`, so the solve never fails). Pieces are kept as Bernstein
//! control points in normalised time `s = tau / T`; because the samples sit at fixed
//! `s = 1/15 .. 15/15` of each piece (`tau = T s / 15`, upstream's 15 samples per piece),
//! sampling p, v, a, j is one constant matrix product per piece, scaled by `T^-order`.
//! Jerk and acceleration energies are the closed-form Gram quadratic forms of the Bernstein
//! derivative coefficients (exactly upstream's monomial formulas).
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use yopo_core::anchor::anchors;
use yopo_core::config::{
    PlannerConfig, CORRIDOR_BALLS, GRID_COLS, GRID_ROWS, HEAD_CHANNELS, N_ANCHORS,
};

/// Samples per MINCO piece (`tau = T s / 15`, `s = 1..=15`).
pub const SAMPLES_PER_PIECE: usize = 15;
/// Samples per trajectory (two pieces).
pub const SAMPLES: usize = 2 * SAMPLES_PER_PIECE;

/// A constant `f32` tensor (no gradient) of `shape` on `device`.
pub fn konst<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// The values of a tensor as `f32`, row-major (a copy to host memory, outside the graph).
pub fn values<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.try_to_vec_as::<f32>().unwrap_or_default()
}

/// `max(x, 0) + log1p(exp(-|x|))`: softplus without overflow (as `yopo_core::decode::softplus`).
pub fn softplus<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    x.clone().clamp_min(0.0) + x.abs().neg().exp().log1p()
}

/// Column `i` of a `[B, C]` tensor as `[B, 1]`.
pub fn col(t: &Tensor<2>, i: usize) -> Tensor<2> {
    t.clone().narrow(1, i, 1)
}

/// `r (cos p cos y, cos p sin y, sin p)` for `[B, 1]` inputs, `[B, 3]` out.
fn spherical(yaw: Tensor<2>, pitch: Tensor<2>, r: Tensor<2>) -> Tensor<2> {
    let (cy, sy) = (yaw.clone().cos(), yaw.sin());
    let (cp, sp) = (pitch.clone().cos(), pitch.sin());
    let rc = r.clone() * cp;
    Tensor::cat(vec![rc.clone() * cy, rc * sy, r * sp], 1)
}

/// The decoded candidates of a batch, one row per trajectory (see the module docs).
#[derive(Clone, Debug)]
pub struct Decoded {
    /// Images in the batch.
    pub images: usize,
    /// Inner waypoint, `[B, 3]` m, inside the anchor's frustum.
    pub inner: Tensor<2>,
    /// Tail position, `[B, 3]` m.
    pub tail_pos: Tensor<2>,
    /// Tail velocity, `[B, 3]` m/s.
    pub tail_vel: Tensor<2>,
    /// Tail acceleration, `[B, 3]` m/s^2.
    pub tail_acc: Tensor<2>,
    /// Piece 0 duration `T0`, `[B, 1]` s.
    pub t0: Tensor<2>,
    /// Piece 1 duration `T1`, `[B, 1]` s.
    pub t1: Tensor<2>,
    /// Score `softplus(raw_14) >= 0`, `[B, 1]`; higher is better.
    pub score: Tensor<2>,
    /// Corridor means on the warped scale, `[B, 10]`, in (0, 1).
    pub corridor_mu: Tensor<2>,
    /// Corridor scales, `[B, 10]`, in `[b_min, b_max]`.
    pub corridor_b: Tensor<2>,
    /// `x2 = tanh(raw_2)`, the inner radius offset in [-1, 1] (the inner-waypoint regulariser
    /// reads it), `[B, 1]`.
    pub inner_radius_offset: Tensor<2>,
}

impl Decoded {
    /// Trajectories in the batch (`images * 15`).
    pub fn len(&self) -> usize {
        self.images * N_ANCHORS
    }

    /// True for an empty batch.
    pub fn is_empty(&self) -> bool {
        self.images == 0
    }
}

/// Decodes a raw head `[N, 35, 3, 5]` exactly as [`yopo_core::decode::decode_cell`] does (at
/// `config`'s deploy speed; training uses the training speed, where the two duration clamps
/// agree).
pub fn decode(head: Tensor<4>, config: &PlannerConfig) -> Decoded {
    let [n, ch, rows, cols] = head.dims();
    debug_assert_eq!((ch, rows, cols), (HEAD_CHANNELS, GRID_ROWS, GRID_COLS));
    let device = head.device();
    let b = n * N_ANCHORS;
    let raw: Tensor<2> = head
        .reshape([n, HEAD_CHANNELS, N_ANCHORS])
        .swap_dims(1, 2)
        .reshape([b, HEAD_CHANNELS]);
    let x = raw.clone().narrow(1, 0, 14).tanh();
    let an = anchors(config);
    let yaw0: Vec<f32> = (0..b).map(|i| an[i % N_ANCHORS].yaw).collect();
    let pitch0: Vec<f32> = (0..b).map(|i| an[i % N_ANCHORS].pitch).collect();
    let yaw0 = konst(yaw0, [b, 1], &device);
    let pitch0 = konst(pitch0, [b, 1], &device);
    let reach = config.tail_radius_max;
    let inner = spherical(
        yaw0 + col(&x, 0) * config.anchor_half_yaw_deg.to_radians(),
        pitch0 + col(&x, 1) * config.anchor_half_pitch_deg.to_radians(),
        (col(&x, 2) + 1.0) * (0.5 * reach),
    );
    let tail_pos = spherical(
        col(&x, 3) * (0.5 * config.camera_hfov_deg).to_radians(),
        col(&x, 4) * (0.5 * config.camera_vfov_deg).to_radians(),
        (col(&x, 5) + 1.0) * (0.5 * reach),
    );
    let tail_vel = x.clone().narrow(1, 6, 3) * config.vel_max();
    let tail_acc = x.clone().narrow(1, 9, 3) * config.acc_max();
    let (t_init, t_min) = (
        config.piece_duration_init(),
        config.min_piece_duration_deployed(),
    );
    let duration = |xi: Tensor<2>| ((xi + 1.0) * t_init).clamp_min(t_min);
    let (b_min, b_max) = (config.radius_b_min, config.radius_b_max);
    Decoded {
        images: n,
        inner,
        tail_pos,
        tail_vel,
        tail_acc,
        t0: duration(col(&x, 12)),
        t1: duration(col(&x, 13)),
        score: softplus(col(&raw, 14)),
        corridor_mu: sigmoid(raw.clone().narrow(1, 15, CORRIDOR_BALLS)),
        corridor_b: sigmoid(raw.narrow(1, 15 + CORRIDOR_BALLS, CORRIDOR_BALLS)) * (b_max - b_min)
            + b_min,
        inner_radius_offset: col(&x, 2),
    }
}

/// `C(n, k)`.
fn binom(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// `order`-th derivative (in `s`) of the quintic Bernstein basis `B_i(s)` at `s`.
fn bernstein5(i: usize, order: usize, s: f64) -> f64 {
    // B_i(s) = sum_{k >= i} C(5, i) C(5 - i, k - i) (-1)^(k - i) s^k
    (i..=5)
        .map(|k| {
            let c = binom(5, i)
                * binom(5 - i, k - i)
                * if (k - i).is_multiple_of(2) { 1.0 } else { -1.0 };
            if k < order {
                0.0
            } else {
                let falling: f64 = (0..order).map(|m| (k - m) as f64).product();
                c * falling * s.powi((k - order) as i32)
            }
        })
        .sum()
}

/// `[6, 4 * 15]`: column `d * 15 + (s - 1)` holds `d^d B_i / ds^d` at `s / 15`, row `i`.
fn sample_basis() -> Vec<f32> {
    let mut out = vec![0.0f32; 6 * 4 * SAMPLES_PER_PIECE];
    for i in 0..6 {
        for d in 0..4 {
            for s in 1..=SAMPLES_PER_PIECE {
                let v = bernstein5(i, d, s as f64 / SAMPLES_PER_PIECE as f64);
                out[i * 4 * SAMPLES_PER_PIECE + d * SAMPLES_PER_PIECE + s - 1] = v as f32;
            }
        }
    }
    out
}

/// `K = D G D^T` (6 x 6) with `D` the `order`-th forward difference of the 6 control points
/// and `G` the Gram matrix of the degree `5 - order` Bernstein basis: `b^T K b` is the
/// energy of the `order`-th derivative up to the factor `(5!/(5-order)!)^2 u^(2 order - 1)`.
fn energy_form(order: usize) -> Vec<f32> {
    let n = 5 - order; // degree of the derivative
    let diff: Vec<Vec<f64>> = (0..=n)
        .map(|j| {
            let mut row = vec![0.0f64; 6];
            for (m, r) in row.iter_mut().enumerate().skip(j).take(order + 1) {
                let k = m - j;
                *r = binom(order, k)
                    * if (order - k).is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    };
            }
            row
        })
        .collect();
    let gram =
        |i: usize, j: usize| binom(n, i) * binom(n, j) / (binom(2 * n, i + j) * (2 * n + 1) as f64);
    let mut k = vec![0.0f32; 36];
    for a in 0..6 {
        for b in 0..6 {
            let mut acc = 0.0;
            for i in 0..=n {
                for j in 0..=n {
                    acc += diff[i][a] * gram(i, j) * diff[j][b];
                }
            }
            k[a * 6 + b] = acc as f32;
        }
    }
    k
}

/// The sampled two-piece trajectories of a batch (see the module docs for the layout).
#[derive(Clone, Debug)]
pub struct Rollout {
    /// Positions `[B, 3, 30]` m; samples 0..15 on piece 0, 15..30 on piece 1.
    pub pos: Tensor<3>,
    /// Velocities `[B, 3, 30]` m/s.
    pub vel: Tensor<3>,
    /// Accelerations `[B, 3, 30]` m/s^2.
    pub acc: Tensor<3>,
    /// Jerks `[B, 3, 30]` m/s^3.
    pub jerk: Tensor<3>,
    /// `int |jerk|^2 dt` over both pieces, `[B, 1]` m^2/s^5.
    pub jerk_energy: Tensor<2>,
    /// `int |acc|^2 dt` over both pieces, `[B, 1]` m^2/s^3.
    pub acc_energy: Tensor<2>,
}

/// Sample times (s since plan time) of trajectory `b` given its durations: piece 0 at
/// `T0 s/15`, piece 1 at `T0 + T1 s/15`, `s = 1..=15`.
pub fn sample_times(t0: f32, t1: f32) -> [f32; SAMPLES] {
    let mut out = [0.0; SAMPLES];
    for (i, o) in out.iter_mut().enumerate() {
        let s = (i % SAMPLES_PER_PIECE + 1) as f32 / SAMPLES_PER_PIECE as f32;
        *o = if i < SAMPLES_PER_PIECE {
            t0 * s
        } else {
            t0 + t1 * s
        };
    }
    out
}

/// Bernstein control points `[B, 3, 6]` of the quintic Hermite piece between two states.
#[allow(clippy::too_many_arguments)]
fn hermite(
    p0: Tensor<2>,
    v0: Tensor<2>,
    a0: Tensor<2>,
    p1: Tensor<2>,
    v1: Tensor<2>,
    a1: Tensor<2>,
    t: &Tensor<2>,
) -> Tensor<3> {
    let h = t.clone() * 0.2;
    let q = t.clone() * t.clone() * 0.05;
    Tensor::stack(
        vec![
            p0.clone(),
            p0.clone() + h.clone() * v0.clone(),
            p0 + h.clone() * v0 * 2.0 + q.clone() * a0,
            p1.clone() - h.clone() * v1.clone() * 2.0 + q * a1,
            p1.clone() - h * v1,
            p1,
        ],
        2,
    )
}

/// Samples p, v, a, j of one piece (`[B, 3, 15]` each) and its jerk and acc energies
/// (`[B, 1]`).
fn sample_piece(
    ctrl: Tensor<3>,
    t: &Tensor<2>,
    basis: &Tensor<2>,
    k3: &Tensor<2>,
    k2: &Tensor<2>,
) -> ([Tensor<3>; 4], Tensor<2>, Tensor<2>) {
    let [b, _, _] = ctrl.dims();
    let flat = ctrl.reshape([b * 3, 6]);
    let all = flat
        .clone()
        .matmul(basis.clone())
        .reshape([b, 3, 4, SAMPLES_PER_PIECE]);
    let u = t.clone().recip(); // [B, 1]
    let u3: Tensor<3> = u.clone().reshape([b, 1, 1]);
    let mut scale: Option<Tensor<3>> = None;
    let orders = [0, 1, 2, 3].map(|d| {
        let x = all
            .clone()
            .narrow(2, d, 1)
            .reshape([b, 3, SAMPLES_PER_PIECE]);
        if d == 0 {
            x
        } else {
            let s = match scale.take() {
                None => u3.clone(),
                Some(s) => s * u3.clone(),
            };
            scale = Some(s.clone());
            x * s
        }
    });
    let quad = |k: &Tensor<2>| -> Tensor<2> {
        (flat.clone().matmul(k.clone()) * flat.clone())
            .sum_dim(1)
            .reshape([b, 3])
            .sum_dim(1)
    };
    let u2 = u.clone() * u.clone();
    let jerk_energy = quad(k3) * (u2.clone() * u2.clone() * u.clone()) * 3600.0;
    let acc_energy = quad(k2) * (u2 * u) * 400.0;
    (orders, jerk_energy, acc_energy)
}

/// Solves and samples the two-piece MINCO of every trajectory: head `(0, head_vel,
/// head_acc)` (`[B, 3]`, the image's body-frame state), through the inner waypoint at `T0`, to
/// the tail state at `T0 + T1`.
pub fn rollout(d: &Decoded, head_vel: Tensor<2>, head_acc: Tensor<2>) -> Rollout {
    let device = d.inner.device();
    let [b, _] = d.inner.dims();
    let (u, w) = (d.t0.clone().recip(), d.t1.clone().recip());
    let (u2, w2) = (u.clone() * u.clone(), w.clone() * w.clone());
    let (u3, w3) = (u2.clone() * u.clone(), w2.clone() * w.clone());
    let (u4, w4) = (u2.clone() * u2.clone(), w2.clone() * w2.clone());
    let a11 = (w2.clone() - u2.clone()) * 36.0;
    let a12 = (u.clone() + w.clone()) * 9.0;
    let a21 = (u3.clone() + w3.clone()) * -192.0;
    let a22 = (u2.clone() - w2.clone()) * 36.0;
    let sum = u.clone() + w.clone();
    let sum2 = sum.clone() * sum;
    let det = sum2.clone() * sum2 * 432.0;
    let pm = d.inner.clone();
    let dd0 = pm.clone(); // head position is the origin
    let dd1 = d.tail_pos.clone() - pm.clone();
    let (v0, a0) = (head_vel, head_acc);
    let (vf, af) = (d.tail_vel.clone(), d.tail_acc.clone());
    let r1 = dd0.clone() * u3.clone() * -60.0
        + v0.clone() * u2.clone() * 24.0
        + a0.clone() * u.clone() * 3.0
        + dd1.clone() * w3.clone() * 60.0
        - vf.clone() * w2.clone() * 24.0
        + af.clone() * w.clone() * 3.0;
    let r2 = dd0 * u4 * -360.0 + v0.clone() * u3 * 168.0 + a0.clone() * u2 * 24.0
        - dd1 * w4 * 360.0
        + vf.clone() * w3 * 168.0
        - af.clone() * w2 * 24.0;
    let vm = (r1.clone() * a22 - a12 * r2.clone()) / det.clone();
    let am = (a11 * r2 - a21 * r1) / det;
    let zero = Tensor::<2>::zeros([b, 3], &device);
    let c0 = hermite(zero, v0, a0, pm.clone(), vm.clone(), am.clone(), &d.t0);
    let c1 = hermite(pm, vm, am, d.tail_pos.clone(), vf, af, &d.t1);

    let basis = konst(sample_basis(), [6, 4 * SAMPLES_PER_PIECE], &device);
    let k3 = konst(energy_form(3), [6, 6], &device);
    let k2 = konst(energy_form(2), [6, 6], &device);
    let (s0, j0, e0) = sample_piece(c0, &d.t0, &basis, &k3, &k2);
    let (s1, j1, e1) = sample_piece(c1, &d.t1, &basis, &k3, &k2);
    let [p0, v0, a0, jk0] = s0;
    let [p1, v1, a1, jk1] = s1;
    Rollout {
        pos: Tensor::cat(vec![p0, p1], 2),
        vel: Tensor::cat(vec![v0, v1], 2),
        acc: Tensor::cat(vec![a0, a1], 2),
        jerk: Tensor::cat(vec![jk0, jk1], 2),
        jerk_energy: j0 + j1,
        acc_energy: e0 + e1,
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop, clippy::type_complexity)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use yopo_core::decode::{decode_all, RawHead, RAW_LEN};
    use yopo_core::minco::{Pva, Trajectory};

    /// A random raw head `[n, 35, 3, 5]` and the same values in the core's HWC layout.
    pub(crate) fn random_head(n: usize, seed: u64, device: &Device) -> (Tensor<4>, Vec<RawHead>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nchw: Vec<f32> = (0..n * HEAD_CHANNELS * N_ANCHORS)
            .map(|_| rng.random_range(-2.5f32..2.5))
            .collect();
        let mut hwc = vec![[0.0f32; RAW_LEN]; n];
        for (img, h) in hwc.iter_mut().enumerate() {
            for ch in 0..HEAD_CHANNELS {
                for k in 0..N_ANCHORS {
                    h[k * HEAD_CHANNELS + ch] = nchw[(img * HEAD_CHANNELS + ch) * N_ANCHORS + k];
                }
            }
        }
        let t = konst(nchw, [n, HEAD_CHANNELS, GRID_ROWS, GRID_COLS], device);
        (t, hwc)
    }

    fn close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= tol, "{what}[{i}]: {x} vs {y}");
        }
    }

    #[test]
    fn decode_matches_the_core() {
        let device = Device::flex();
        let config = PlannerConfig::UPSTREAM;
        let (head, hwc) = random_head(3, 7, &device);
        let d = decode(head, &config);
        let core: Vec<_> = hwc.iter().flat_map(|h| decode_all(&config, h)).collect();
        let pick = |f: &dyn Fn(&yopo_core::decode::Candidate) -> Vec<f32>| -> Vec<f32> {
            core.iter().flat_map(f).collect()
        };
        close(
            &values(&d.inner),
            &pick(&|c| c.inner.to_vec()),
            1e-5,
            "inner",
        );
        close(
            &values(&d.tail_pos),
            &pick(&|c| c.tail_pos.to_vec()),
            1e-5,
            "tail_pos",
        );
        close(
            &values(&d.tail_vel),
            &pick(&|c| c.tail_vel.to_vec()),
            1e-5,
            "tail_vel",
        );
        close(
            &values(&d.tail_acc),
            &pick(&|c| c.tail_acc.to_vec()),
            1e-5,
            "tail_acc",
        );
        close(&values(&d.t0), &pick(&|c| vec![c.durations[0]]), 1e-5, "t0");
        close(&values(&d.t1), &pick(&|c| vec![c.durations[1]]), 1e-5, "t1");
        close(&values(&d.score), &pick(&|c| vec![c.score]), 1e-5, "score");
        close(
            &values(&d.corridor_mu),
            &pick(&|c| c.corridor_mu.to_vec()),
            1e-5,
            "mu",
        );
        close(
            &values(&d.corridor_b),
            &pick(&|c| c.corridor_b.to_vec()),
            1e-5,
            "b",
        );
        assert_eq!(d.len(), 45);
    }

    #[test]
    fn duration_clamp_matches_the_core() {
        let device = Device::flex();
        let config = PlannerConfig::UPSTREAM;
        let mut raw = [0.0f32; RAW_LEN];
        raw[12] = -4.0; // anchor 0, T0 far below the clamp
        let mut nchw = vec![0.0f32; RAW_LEN];
        nchw[12 * N_ANCHORS] = -4.0;
        let d = decode(
            konst(nchw, [1, HEAD_CHANNELS, GRID_ROWS, GRID_COLS], &device),
            &config,
        );
        let core = decode_all(&config, &raw);
        assert_eq!(values(&d.t0)[0], core[0].durations[0]);
        assert_eq!(values(&d.t0)[0], 0.1);
    }

    #[test]
    fn sampled_trajectories_match_the_core_minco() {
        let device = Device::flex();
        let config = PlannerConfig::UPSTREAM;
        let n = 2;
        let (head, hwc) = random_head(n, 11, &device);
        let d = decode(head, &config);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let states: Vec<([f32; 3], [f32; 3])> = (0..n)
            .map(|_| {
                let v = [
                    rng.random_range(0.0..6.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-1.0..1.0),
                ];
                let a = [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-2.0..2.0),
                ];
                (v, a)
            })
            .collect();
        let per_traj = |f: &dyn Fn(&([f32; 3], [f32; 3])) -> [f32; 3]| -> Vec<f32> {
            (0..n * N_ANCHORS)
                .flat_map(|b| f(&states[b / N_ANCHORS]))
                .collect()
        };
        let hv = konst(per_traj(&|s| s.0), [n * N_ANCHORS, 3], &device);
        let ha = konst(per_traj(&|s| s.1), [n * N_ANCHORS, 3], &device);
        let r = rollout(&d, hv, ha);
        let (pos, vel, acc, jerk) = (
            values(&r.pos),
            values(&r.vel),
            values(&r.acc),
            values(&r.jerk),
        );
        let (ej, ea) = (values(&r.jerk_energy), values(&r.acc_energy));
        for (img, h) in hwc.iter().enumerate() {
            let (v, a) = states[img];
            for (k, c) in decode_all(&config, h).iter().enumerate() {
                let b = img * N_ANCHORS + k;
                let traj = Trajectory::solve(
                    &Pva { p: [0.0; 3], v, a },
                    c.inner,
                    &Pva {
                        p: c.tail_pos,
                        v: c.tail_vel,
                        a: c.tail_acc,
                    },
                    c.durations,
                )
                .unwrap();
                let times = sample_times(c.durations[0], c.durations[1]);
                for (s, &t) in times.iter().enumerate() {
                    let (pva, j) = traj.sample(t);
                    for ax in 0..3 {
                        let i = (b * 3 + ax) * SAMPLES + s;
                        // 1e-4 m within 10 m of the start, relative beyond (random heads
                        // include unreachable waypoints, 10 m in 0.1 s).
                        let tol = 1e-4 * (pva.p[ax].abs() / 10.0).max(1.0);
                        assert!(
                            (pos[i] - pva.p[ax]).abs() < tol,
                            "pos b={b} s={s}: {} vs {}",
                            pos[i],
                            pva.p[ax]
                        );
                        let rel = |x: f32, y: f32| (x - y).abs() / y.abs().max(1.0);
                        assert!(rel(vel[i], pva.v[ax]) < 1e-3, "vel b={b} s={s}");
                        assert!(rel(acc[i], pva.a[ax]) < 1e-3, "acc b={b} s={s}");
                        assert!(
                            rel(jerk[i], j[ax]) < 2e-3,
                            "jerk b={b} s={s}: {} vs {}",
                            jerk[i],
                            j[ax]
                        );
                    }
                }
                let want = traj.jerk_energy();
                assert!(
                    (ej[b] - want).abs() <= 1e-3 * want.max(1.0),
                    "jerk energy {b}: {} vs {want}",
                    ej[b]
                );
                // Acceleration energy against 8-point Gauss-Legendre per piece (exact for the
                // degree-6 |a|^2).
                let gl = [
                    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
                    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
                    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
                    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
                    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
                    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
                    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
                    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
                ];
                let mut want = 0.0f64;
                let mut start = 0.0f32;
                for dur in c.durations {
                    for (x, wgt) in gl {
                        // Stay strictly inside the piece so the core picks the right one.
                        let t = start + dur * (0.5 * (x as f32 + 1.0));
                        let acc = traj.acceleration(t);
                        let sq: f32 = acc.iter().map(|q| q * q).sum();
                        want += wgt * 0.5 * dur as f64 * sq as f64;
                    }
                    start += dur;
                }
                let want = want as f32;
                assert!(
                    (ea[b] - want).abs() <= 1e-3 * want.max(1.0),
                    "acc energy {b}: {} vs {want}",
                    ea[b]
                );
            }
        }
    }

    #[test]
    fn energy_forms_match_upstream_monomials() {
        // A single quintic p(t) = t^3 on [0, T]: jerk = 6, int jerk^2 = 36 T;
        // acc = 6 t, int acc^2 = 12 T^3.
        let device = Device::flex();
        let t = 0.7f32;
        // Bernstein control points of t^3 = (sT)^3 on s in [0, 1]: T^3 * [0, 0, 0, 1/10, 4/10, 1].
        let t3 = t * t * t;
        let ctrl: Vec<f32> = [0.0, 0.0, 0.0, 0.1, 0.4, 1.0]
            .iter()
            .map(|x| x * t3)
            .chain(std::iter::repeat_n(0.0, 12))
            .collect();
        let ctrl = konst(ctrl, [1, 3, 6], &device);
        let basis = konst(sample_basis(), [6, 4 * SAMPLES_PER_PIECE], &device);
        let k3 = konst(energy_form(3), [6, 6], &device);
        let k2 = konst(energy_form(2), [6, 6], &device);
        let tt = konst(vec![t], [1, 1], &device);
        let (s, ej, ea) = sample_piece(ctrl, &tt, &basis, &k3, &k2);
        assert!((values(&ej)[0] - 36.0 * t).abs() < 1e-4);
        assert!((values(&ea)[0] - 12.0 * t3).abs() < 1e-4);
        let p = values(&s[0]);
        let j = values(&s[3]);
        for k in 0..SAMPLES_PER_PIECE {
            let tau = t * (k + 1) as f32 / 15.0;
            assert!((p[k] - tau * tau * tau).abs() < 1e-5);
            assert!((j[k] - 6.0).abs() < 1e-3);
        }
    }
}
