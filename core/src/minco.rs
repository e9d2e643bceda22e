//! Two-piece minimum-jerk MINCO trajectories (`s = 3`, quintic pieces).
//!
//! A candidate is flown as two quintic polynomial pieces per axis: piece 0 from the head state
//! (position, velocity, acceleration at plan time) to the *inner waypoint* in `T0` seconds,
//! piece 1 from there to the tail state in `T1` seconds. Minimum jerk makes the trajectory
//! continuous up to snap (4th derivative) at the junction; only the junction *position* is
//! prescribed.
//!
//! ## The solve
//!
//! Upstream writes the 12 x 12 linear system of the 12 monomial coefficients per axis (3 head
//! rows, the inner position, 5 continuity rows, 3 tail rows) and inverts it densely. Here the
//! same system is reduced by hand, without heap and without pivoting:
//!
//! * each piece is the quintic Hermite interpolant between its end states, so head, inner
//!   position, tail, and continuity of position, velocity and acceleration hold by
//!   construction;
//! * the junction velocity `vm` and acceleration `am` are the only unknowns left; continuity of
//!   jerk and snap gives a 2 x 2 system per axis, the same matrix for all three axes, with
//!   `u = 1/T0`, `w = 1/T1`:
//!
//! ```text
//! [ 36(w^2 - u^2)      9(u + w)      ] [vm]   [ r1 ]
//! [ -192(u^3 + w^3)    36(u^2 - w^2) ] [am] = [ r2 ]
//!
//! r1 = -60 D0 u^3 + 24 v0 u^2 + 3 a0 u + 60 D1 w^3 - 24 vf w^2 + 3 af w
//! r2 = -360 D0 u^4 + 168 v0 u^3 + 24 a0 u^2 - 360 D1 w^4 + 168 vf w^3 - 24 af w^2
//! ```
//!
//!   with `D0 = pm - p0`, `D1 = pf - pm`. Its determinant is `432 (u + w)^4 > 0` for every pair
//!   of positive durations, so the solve cannot fail for valid durations; Cramer's rule
//!   solves it.
//!
//! Tests check the result against an f64 dense solve of upstream's 12 x 12 system.
//!
//! ## Representation: Bernstein control points
//!
//! Each piece and axis is stored as the 6 Bernstein (Bezier) control points `b_0..b_5` of the
//! quintic in normalised time `s = tau / T`:
//! `p(tau) = sum_i C(5,i) s^i (1-s)^(5-i) b_i`. For a Hermite piece they are the end states
//! themselves: `b0 = p0`, `b1 = p0 + v0 T/5`, `b2 = p0 + 2 v0 T/5 + a0 T^2/20`, and
//! symmetrically at the end. Compared with monomial coefficients in `tau` this matters in f32:
//! a short piece followed by a long one has large junction velocity and acceleration, and the
//! monomial terms `c_k tau^k` then cancel to within a few ULP of the result (merely *rounding*
//! the exact f64 monomial coefficients to f32 already costs >1e-4 m on the test set), while
//! control points are positions near the path and are evaluated by convex combinations
//! (de Casteljau). Control points are purely spatial, so re-timing a trajectory changes only
//! its durations: [`Trajectory::time_scaled`] leaves the path bit-identical.
//! [`Trajectory::monomial`] gives upstream's monomial coefficients for consumers that want
//! them.
//!
//! All evaluation is plain f32 multiply/add (no fused multiply-add), so results are
//! bit-identical on every target.
use serde::{Deserialize, Serialize};

/// Position, velocity and acceleration of one state. Body FLU frame: m, m/s, m/s^2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pva {
    /// Position (m).
    pub p: [f32; 3],
    /// Velocity (m/s).
    pub v: [f32; 3],
    /// Acceleration (m/s^2).
    pub a: [f32; 3],
}

impl Pva {
    /// A state at rest at `p`.
    pub const fn at_rest(p: [f32; 3]) -> Pva {
        Pva {
            p,
            v: [0.0; 3],
            a: [0.0; 3],
        }
    }

    fn is_finite(&self) -> bool {
        self.p
            .iter()
            .chain(self.v.iter())
            .chain(self.a.iter())
            .all(|x| x.is_finite())
    }
}

/// Why a trajectory could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MincoError {
    /// An input position, velocity or acceleration is NaN or infinite.
    NonFinite,
    /// A piece duration is NaN, infinite or outside [`MIN_DURATION`, `MAX_DURATION`].
    Duration,
    /// A time-scale factor (or limit) is NaN, infinite, not positive, or would move a duration
    /// outside [`MIN_DURATION`, `MAX_DURATION`].
    Scale,
    /// The inputs are finite but the control points overflow `f32`.
    Overflow,
}

impl core::fmt::Display for MincoError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MincoError::NonFinite => f.write_str(
                "a trajectory boundary position, velocity or acceleration is NaN or infinite",
            ),
            MincoError::Duration => write!(
                f,
                "a trajectory piece duration is NaN, infinite or outside {MIN_DURATION} s to \
                 {MAX_DURATION} s"
            ),
            MincoError::Scale => write!(
                f,
                "a time-scale factor or limit is NaN, infinite or not positive, or moves a \
                 piece duration outside {MIN_DURATION} s to {MAX_DURATION} s"
            ),
            MincoError::Overflow => {
                f.write_str("the trajectory inputs are finite but its control points overflow f32")
            }
        }
    }
}

impl core::error::Error for MincoError {}

/// Shortest piece duration the solver accepts (s). Decode clamps far above this.
pub const MIN_DURATION: f32 = 1e-3;
/// Longest piece duration the solver accepts (s).
pub const MAX_DURATION: f32 = 1e3;

/// Samples per piece when searching for the maximum speed or acceleration; each local maximum
/// between samples is then refined by bisection on the derivative of the squared norm.
const EXTREMUM_SAMPLES: usize = 16;
const BISECTION_STEPS: usize = 24;

/// A two-piece quintic trajectory in the body frame at plan time.
///
/// `control[piece][axis][i]` is Bernstein control point `b_i` (m) of the piece in normalised
/// time `s = tau / durations[piece]`, `tau` the time since the start of the piece (s). Time
/// `t = 0` is plan time; piece 1 starts at `t = T0`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Bernstein control points `[piece][axis x,y,z][0..=5]` (m).
    pub control: [[[f32; 6]; 3]; 2],
    /// Piece durations `[T0, T1]` (s).
    pub durations: [f32; 2],
}

/// Bernstein control points of the quintic Hermite interpolant on `[0, T]` between
/// `(p0, v0, a0)` and `(p1, v1, a1)`, one axis.
fn hermite(p0: f32, v0: f32, a0: f32, p1: f32, v1: f32, a1: f32, t: f32) -> [f32; 6] {
    let (h, q) = (t / 5.0, t * t / 20.0);
    [
        p0,
        p0 + h * v0,
        p0 + 2.0 * h * v0 + q * a0,
        p1 - 2.0 * h * v1 + q * a1,
        p1 - h * v1,
        p1,
    ]
}

/// de Casteljau evaluation of a Bernstein polynomial with control points `b` at `s` in [0, 1].
fn casteljau<const N: usize>(mut b: [f32; N], s: f32) -> f32 {
    let r = 1.0 - s;
    for level in (1..N).rev() {
        for i in 0..level {
            let next = b.get(i + 1).copied().unwrap_or(0.0);
            if let Some(x) = b.get_mut(i) {
                *x = r * *x + s * next;
            }
        }
    }
    b.first().copied().unwrap_or(0.0)
}

/// Control points of the derivative (hodograph) of a degree `N-1` Bernstein polynomial over a
/// piece of duration `1/u`: `(N-1) u (b_{i+1} - b_i)`. The last entry is unused (zero).
fn hodograph<const N: usize>(b: &[f32; N], u: f32) -> [f32; N] {
    let n = (N.saturating_sub(1)) as f32 * u;
    let mut d = [0.0f32; N];
    for (di, w) in d.iter_mut().zip(b.windows(2)) {
        if let [x, y] = w {
            *di = n * (y - x);
        }
    }
    d
}

/// The first `M` entries of `a`.
fn head_of<const N: usize, const M: usize>(a: &[f32; N]) -> [f32; M] {
    let mut out = [0.0f32; M];
    for (o, x) in out.iter_mut().zip(a.iter()) {
        *o = *x;
    }
    out
}

/// Values of position and its first four derivatives of one piece and axis at `s`.
fn eval_piece(b: &[f32; 6], t: f32, s: f32) -> [f32; 5] {
    let u = 1.0 / t;
    let d1 = hodograph(b, u);
    let d2 = hodograph(&d1, u * 4.0 / 5.0);
    let d3 = hodograph(&d2, u * 3.0 / 5.0);
    let d4 = hodograph(&d3, u * 2.0 / 5.0);
    [
        casteljau(*b, s),
        casteljau::<5>(head_of(&d1), s),
        casteljau::<4>(head_of(&d2), s),
        casteljau::<3>(head_of(&d3), s),
        casteljau::<2>(head_of(&d4), s),
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a[i]`, or 0 out of range (never, for `i < 3`).
fn at(a: &[f32; 3], i: usize) -> f32 {
    a.get(i).copied().unwrap_or(0.0)
}

fn map3(f: impl Fn(usize) -> f32) -> [f32; 3] {
    [f(0), f(1), f(2)]
}

fn duration_ok(t: f32) -> bool {
    t.is_finite() && (MIN_DURATION..=MAX_DURATION).contains(&t)
}

impl Trajectory {
    /// Minimum-jerk two-piece trajectory from `head` through the position `inner` (reached at
    /// `t = T0`) to `tail` (reached at `t = T0 + T1`). All vectors in one frame (body FLU at
    /// plan time); `durations = [T0, T1]` in seconds.
    pub fn solve(
        head: &Pva,
        inner: [f32; 3],
        tail: &Pva,
        durations: [f32; 2],
    ) -> Result<Trajectory, MincoError> {
        if !(head.is_finite() && tail.is_finite() && inner.iter().all(|x| x.is_finite())) {
            return Err(MincoError::NonFinite);
        }
        let [t0, t1] = durations;
        if !(duration_ok(t0) && duration_ok(t1)) {
            return Err(MincoError::Duration);
        }
        let (u, w) = (1.0 / t0, 1.0 / t1);
        let (u2, w2) = (u * u, w * w);
        let (u3, w3) = (u2 * u, w2 * w);
        let (u4, w4) = (u2 * u2, w2 * w2);
        let a11 = 36.0 * (w2 - u2);
        let a12 = 9.0 * (u + w);
        let a21 = -192.0 * (u3 + w3);
        let a22 = 36.0 * (u2 - w2);
        let sum = u + w;
        let det = 432.0 * (sum * sum) * (sum * sum);

        let mut out = Trajectory {
            control: [[[0.0; 6]; 3]; 2],
            durations,
        };
        let [piece0, piece1] = &mut out.control;
        for (axis, (c0, c1)) in piece0.iter_mut().zip(piece1.iter_mut()).enumerate() {
            let (p0, v0, a0) = (at(&head.p, axis), at(&head.v, axis), at(&head.a, axis));
            let pm = at(&inner, axis);
            let (pf, vf, af) = (at(&tail.p, axis), at(&tail.v, axis), at(&tail.a, axis));
            let dd0 = pm - p0;
            let dd1 = pf - pm;
            let r1 = -60.0 * dd0 * u3 + 24.0 * v0 * u2 + 3.0 * a0 * u + 60.0 * dd1 * w3
                - 24.0 * vf * w2
                + 3.0 * af * w;
            let r2 = -360.0 * dd0 * u4 + 168.0 * v0 * u3 + 24.0 * a0 * u2 - 360.0 * dd1 * w4
                + 168.0 * vf * w3
                - 24.0 * af * w2;
            let vm = (r1 * a22 - a12 * r2) / det;
            let am = (a11 * r2 - a21 * r1) / det;
            *c0 = hermite(p0, v0, a0, pm, vm, am, t0);
            *c1 = hermite(pm, vm, am, pf, vf, af, t1);
        }
        out.checked()
    }

    fn checked(self) -> Result<Trajectory, MincoError> {
        if self
            .control
            .iter()
            .flatten()
            .flatten()
            .all(|c| c.is_finite())
        {
            Ok(self)
        } else {
            Err(MincoError::Overflow)
        }
    }

    /// Checks a trajectory that did not come from [`Trajectory::solve`] (e.g. one received
    /// over a link): durations in range, control points finite. The sampler never panics, but
    /// only a valid trajectory samples to finite values.
    pub fn validate(&self) -> Result<(), MincoError> {
        if !self.durations.iter().all(|&t| duration_ok(t)) {
            return Err(MincoError::Duration);
        }
        self.checked().map(|_| ())
    }

    /// A trajectory that brings `head` to rest: one quintic (split into two equal pieces) to a
    /// resting tail at `head.p + head.v T/2 + head.a T^2/12`, with
    /// `T = max(2 |v| / acc_max, t_min)` (s). Used as the braking fallback when no candidate
    /// can be flown. It ignores obstacles.
    pub fn braking(head: &Pva, acc_max: f32, t_min: f32) -> Result<Trajectory, MincoError> {
        if !head.is_finite() {
            return Err(MincoError::NonFinite);
        }
        if !(acc_max.is_finite() && acc_max > 0.0) {
            return Err(MincoError::Scale);
        }
        let speed = libm::sqrtf(dot(head.v, head.v));
        let t = (2.0 * speed / acc_max).max(t_min).min(MAX_DURATION);
        let stop =
            map3(|i| at(&head.p, i) + at(&head.v, i) * (0.5 * t) + at(&head.a, i) * (t * t / 12.0));
        Trajectory::to_rest_at(head, stop, t)
    }

    /// A trajectory that brings `head` to rest at `target` (m, the same frame) after `t`
    /// seconds: the single minimum-jerk quintic between them, split into two equal pieces. It
    /// ignores obstacles.
    pub fn to_rest_at(head: &Pva, target: [f32; 3], t: f32) -> Result<Trajectory, MincoError> {
        if !(head.is_finite() && target.iter().all(|x| x.is_finite())) {
            return Err(MincoError::NonFinite);
        }
        if !duration_ok(0.5 * t) {
            return Err(MincoError::Duration);
        }
        // The single quintic satisfies every continuity condition, so it is the MINCO solution
        // through its own midpoint: build it whole and solve through its midpoint.
        let mid = map3(|i| {
            casteljau(
                hermite(
                    at(&head.p, i),
                    at(&head.v, i),
                    at(&head.a, i),
                    at(&target, i),
                    0.0,
                    0.0,
                    t,
                ),
                0.5,
            )
        });
        Trajectory::solve(head, mid, &Pva::at_rest(target), [0.5 * t, 0.5 * t])
    }

    /// Total duration `T0 + T1` (s).
    pub fn duration(&self) -> f32 {
        self.durations[0] + self.durations[1]
    }

    /// Piece, its duration and normalised time for `t` (s since plan time), clamped to
    /// `[0, duration]`; NaN maps to 0.
    fn locate(&self, t: f32) -> (&[[f32; 6]; 3], f32, f32) {
        let t = if t > 0.0 { t } else { 0.0 };
        let [t0, t1] = self.durations;
        let (piece, dur, tau) = if t < t0 {
            (&self.control[0], t0, t)
        } else {
            (&self.control[1], t1, t - t0)
        };
        let s = tau / dur;
        (piece, dur, if s < 1.0 { s } else { 1.0 })
    }

    /// Derivative `order` (0 = position .. 4 = snap) at `t`, per axis.
    fn derivative(&self, t: f32, order: usize) -> [f32; 3] {
        let (c, dur, s) = self.locate(t);
        c.map(|b| eval_piece(&b, dur, s).get(order).copied().unwrap_or(0.0))
    }

    /// Position at `t` (s since plan time, clamped to `[0, duration]`), m.
    pub fn position(&self, t: f32) -> [f32; 3] {
        let (c, _, s) = self.locate(t);
        c.map(|b| casteljau(b, s))
    }

    /// Velocity at `t` (clamped), m/s.
    pub fn velocity(&self, t: f32) -> [f32; 3] {
        self.derivative(t, 1)
    }

    /// Acceleration at `t` (clamped), m/s^2.
    pub fn acceleration(&self, t: f32) -> [f32; 3] {
        self.derivative(t, 2)
    }

    /// Jerk at `t` (clamped), m/s^3.
    pub fn jerk(&self, t: f32) -> [f32; 3] {
        self.derivative(t, 3)
    }

    /// Snap at `t` (clamped), m/s^4.
    pub fn snap(&self, t: f32) -> [f32; 3] {
        self.derivative(t, 4)
    }

    /// Position, velocity, acceleration and jerk at `t` (clamped): what a flight controller's
    /// trajectory follower samples every control tick.
    pub fn sample(&self, t: f32) -> (Pva, [f32; 3]) {
        let (c, dur, s) = self.locate(t);
        let e = [
            eval_piece(&c[0], dur, s),
            eval_piece(&c[1], dur, s),
            eval_piece(&c[2], dur, s),
        ];
        (
            Pva {
                p: [e[0][0], e[1][0], e[2][0]],
                v: [e[0][1], e[1][1], e[2][1]],
                a: [e[0][2], e[1][2], e[2][2]],
            },
            [e[0][3], e[1][3], e[2][3]],
        )
    }

    /// Integral of `|jerk|^2` over the whole trajectory (m^2/s^5), in closed form.
    ///
    /// Jerk is a quadratic per piece; with its Bernstein coefficients `q0, q1, q2` (third
    /// differences of the control points times `60/T^3`) the integral is
    /// `T [ (q0^2 + q2^2)/5 + (q0 q1 + q1 q2)/5 + q0 q2/15 + 2 q1^2/15 ]` summed over axes, the
    /// Gram matrix of the quadratic Bernstein basis. It equals upstream's monomial formula
    /// `36|c3|^2 T + 144 c3.c4 T^2 + (192|c4|^2 + 240 c3.c5) T^3 + 720 c4.c5 T^4 +
    /// 720|c5|^2 T^5`, with fewer cancellations in f32.
    pub fn jerk_energy(&self) -> f32 {
        let mut e = 0.0;
        for (piece, &t) in self.control.iter().zip(self.durations.iter()) {
            let u = 1.0 / t;
            let mut sum = 0.0;
            for b in piece {
                let d1 = hodograph(b, u);
                let d2 = hodograph(&d1, u * 4.0 / 5.0);
                let d3 = hodograph(&d2, u * 3.0 / 5.0);
                let [q0, q1, q2] = head_of::<6, 3>(&d3);
                sum += (q0 * q0 + q2 * q2) / 5.0
                    + (q0 * q1 + q1 * q2) / 5.0
                    + q0 * q2 / 15.0
                    + 2.0 * q1 * q1 / 15.0;
            }
            e += t * sum;
        }
        e
    }

    /// Largest norm of derivative `order` over both pieces: samples, then bisection on the
    /// derivative of the squared norm wherever it turns from positive to negative between two
    /// samples.
    fn max_norm(&self, order: usize) -> f32 {
        let mut best = 0.0f32;
        for (c, &dur) in self.control.iter().zip(self.durations.iter()) {
            let pair = |s: f32| {
                let e = [
                    eval_piece(&c[0], dur, s),
                    eval_piece(&c[1], dur, s),
                    eval_piece(&c[2], dur, s),
                ];
                let f = e.map(|x| x.get(order).copied().unwrap_or(0.0));
                let df = e.map(|x| x.get(order + 1).copied().unwrap_or(0.0));
                (dot(f, f), dot(f, df))
            };
            let (n0, mut prev_slope) = pair(0.0);
            best = best.max(n0);
            let mut prev_s = 0.0f32;
            for k in 1..=EXTREMUM_SAMPLES {
                let s = k as f32 / EXTREMUM_SAMPLES as f32;
                let (n, slope) = pair(s);
                best = best.max(n);
                if prev_slope > 0.0 && slope < 0.0 {
                    let (mut lo, mut hi) = (prev_s, s);
                    for _ in 0..BISECTION_STEPS {
                        let mid = 0.5 * (lo + hi);
                        if pair(mid).1 > 0.0 {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                    best = best.max(pair(0.5 * (lo + hi)).0);
                }
                prev_s = s;
                prev_slope = slope;
            }
        }
        libm::sqrtf(best)
    }

    /// Maximum speed over the trajectory (m/s).
    pub fn max_speed(&self) -> f32 {
        self.max_norm(1)
    }

    /// Maximum acceleration magnitude over the trajectory (m/s^2).
    pub fn max_acceleration(&self) -> f32 {
        self.max_norm(2)
    }

    /// The same spatial path flown `alpha` times slower (`alpha > 1`) or faster: durations
    /// times `alpha`, control points unchanged, so `scaled.position(alpha * t)` equals
    /// `self.position(t)`, velocities scale by `1/alpha` and accelerations by `1/alpha^2`.
    /// This is how a plan made for one deploy speed is re-timed for another
    /// (`alpha = old_speed / new_speed`).
    pub fn time_scaled(&self, alpha: f32) -> Result<Trajectory, MincoError> {
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(MincoError::Scale);
        }
        let durations = [self.durations[0] * alpha, self.durations[1] * alpha];
        if !(duration_ok(durations[0]) && duration_ok(durations[1])) {
            return Err(MincoError::Scale);
        }
        Ok(Trajectory {
            control: self.control,
            durations,
        })
    }

    /// Upstream's monomial coefficients `[piece][axis][k]`, the coefficient of `tau^k`
    /// (m/s^k), `tau` the time since the start of the piece. Evaluating these in f32 loses
    /// accuracy on short-then-long pieces (see the module docs); prefer the sampler.
    pub fn monomial(&self) -> [[[f32; 6]; 3]; 2] {
        // Power-basis coefficient k in s: C(5,k) * sum_i (-1)^(k-i) C(k,i) b_i.
        const C5: [f32; 6] = [1.0, 5.0, 10.0, 10.0, 5.0, 1.0];
        const BINOM: [[f32; 6]; 6] = [
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, 3.0, 3.0, 1.0, 0.0, 0.0],
            [1.0, 4.0, 6.0, 4.0, 1.0, 0.0],
            [1.0, 5.0, 10.0, 10.0, 5.0, 1.0],
        ];
        let mut out = [[[0.0f32; 6]; 3]; 2];
        for ((op, cp), &dur) in out.iter_mut().zip(self.control.iter()).zip(&self.durations) {
            let u = 1.0 / dur;
            for (oa, b) in op.iter_mut().zip(cp.iter()) {
                let mut scale = 1.0f32;
                for (k, ((o, row), c5)) in oa.iter_mut().zip(&BINOM).zip(&C5).enumerate() {
                    let mut acc = 0.0f32;
                    for (i, (bi, binom)) in b.iter().zip(row.iter()).enumerate().take(k + 1) {
                        let sign = if (k - i) % 2 == 0 { 1.0 } else { -1.0 };
                        acc += sign * binom * bi;
                    }
                    *o = c5 * acc * scale;
                    scale *= u;
                }
            }
        }
        out
    }
}

#[cfg(test)]
#[allow(
    clippy::needless_range_loop,
    clippy::manual_memcpy,
    clippy::excessive_precision
)]
mod tests {
    use super::*;

    /// Small deterministic generator (SplitMix64) so the tests need no RNG dependency.
    pub(crate) struct Rng(u64);
    impl Rng {
        pub(crate) fn new(seed: u64) -> Self {
            Rng(seed)
        }
        pub(crate) fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        /// Uniform in [lo, hi).
        pub(crate) fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
            let x = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
            lo + (hi - lo) * x
        }
        /// Uniform in the ball of radius `r` (rejection sampling).
        fn ball(&mut self, r: f32) -> [f32; 3] {
            loop {
                let v = self.vec(1.0);
                if dot(v, v) <= 1.0 {
                    return map3(|i| v[i] * r);
                }
            }
        }
        fn vec(&mut self, r: f32) -> [f32; 3] {
            [
                self.uniform(-r, r),
                self.uniform(-r, r),
                self.uniform(-r, r),
            ]
        }
    }

    /// Random well-posed problem with states in the training ranges: head at the origin with
    /// |v|, |a| up to 1.2 x the training limits (7.2 m/s, 7.2 m/s^2), durations in
    /// [0.1, 3] s, the inner waypoint within 10 m and reachable at up to 7.2 m/s average speed
    /// (|inner| <= 7.2 T0), the tail likewise from the inner waypoint, tail v, a within the
    /// training limits. (Unreachable waypoints, e.g. 10 m in 0.1 s, are tested separately.)
    fn problem(rng: &mut Rng) -> (Pva, [f32; 3], Pva, [f32; 2]) {
        let head = Pva {
            p: [0.0; 3],
            v: rng.ball(7.2),
            a: rng.ball(7.2),
        };
        let d = [rng.uniform(0.1, 3.0), rng.uniform(0.1, 3.0)];
        let inner = rng.ball((7.2 * d[0]).min(10.0));
        let step = rng.ball((7.2 * d[1]).min(10.0));
        let tail = Pva {
            p: map3(|i| inner[i] + step[i]),
            v: rng.vec(6.0),
            a: rng.vec(6.0),
        };
        (head, inner, tail, d)
    }

    /// Any inputs in the decode ranges: inner and tail anywhere within 10 m whatever the
    /// durations (up to 100 m/s average speed).
    fn wild_problem(rng: &mut Rng) -> (Pva, [f32; 3], Pva, [f32; 2]) {
        let head = Pva {
            p: [0.0; 3],
            v: rng.vec(7.2),
            a: rng.vec(7.2),
        };
        let d = [rng.uniform(0.1, 3.0), rng.uniform(0.1, 3.0)];
        let inner = rng.ball(10.0);
        let tail = Pva {
            p: rng.ball(10.0),
            v: rng.vec(6.0),
            a: rng.vec(6.0),
        };
        (head, inner, tail, d)
    }

    #[test]
    fn boundary_conditions_and_junction_continuity() {
        let mut rng = Rng::new(1);
        for _ in 0..2000 {
            let (head, inner, tail, d) = problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let [c0, c1] = tr.control;
            let (t0, t1) = (d[0], d[1]);
            for ax in 0..3 {
                let start = eval_piece(&c0[ax], t0, 0.0);
                let left = eval_piece(&c0[ax], t0, 1.0);
                let right = eval_piece(&c1[ax], t1, 0.0);
                let end = eval_piece(&c1[ax], t1, 1.0);
                // "Relative" means relative to the size of the terms the m-th derivative is
                // computed from: with control points of magnitude P (>= 1 m) the m-th
                // derivative is a sum of terms of size 5!/(5-m)! P / T^m.
                let p = c0[ax]
                    .iter()
                    .chain(c1[ax].iter())
                    .fold(1.0f32, |m, x| m.max(x.abs()));
                let falling = [1.0, 5.0, 20.0, 60.0, 120.0];
                let scale = |m: i32| falling[m as usize] * p / t0.min(t1).powi(m);
                let checks = [
                    (start[0], head.p[ax], 0),
                    (start[1], head.v[ax], 1),
                    (start[2], head.a[ax], 2),
                    (left[0], inner[ax], 0),
                    (end[0], tail.p[ax], 0),
                    (end[1], tail.v[ax], 1),
                    (end[2], tail.a[ax], 2),
                ];
                for (got, want, m) in checks {
                    assert!(
                        (got - want).abs() <= 1e-5 * scale(m).max(want.abs()),
                        "{got} vs {want} (order {m}) d={d:?}"
                    );
                }
                // Continuity of p, v, a, jerk, snap at the junction.
                for m in 0..5 {
                    let (l, r) = (left[m], right[m]);
                    assert!(
                        (l - r).abs() <= 1e-5 * scale(m as i32).max(l.abs()),
                        "order {m}: {l} vs {r} d={d:?}"
                    );
                }
            }
        }
    }

    /// Dense f64 Gaussian elimination with partial pivoting of upstream's 12 x 12 system.
    fn solve12_f64(head: &Pva, inner: [f32; 3], tail: &Pva, d: [f32; 2]) -> [[[f64; 6]; 3]; 2] {
        let (t0, t1) = (d[0] as f64, d[1] as f64);
        // Row of d^m/dtau^m [1, tau, .., tau^5] at tau.
        let basis = |m: usize, tau: f64| -> [f64; 6] {
            let mut r = [0.0; 6];
            for k in m..6 {
                let mut f = 1.0;
                for j in 0..m {
                    f *= (k - j) as f64;
                }
                r[k] = f * tau.powi((k - m) as i32);
            }
            r
        };
        let mut a = [[0.0f64; 12]; 12];
        for m in 0..3 {
            a[m][..6].copy_from_slice(&basis(m, 0.0));
        }
        a[3][..6].copy_from_slice(&basis(0, t0));
        for m in 0..5 {
            let l = basis(m, t0);
            let r = basis(m, 0.0);
            for k in 0..6 {
                a[4 + m][k] = l[k];
                a[4 + m][6 + k] = -r[k];
            }
        }
        for m in 0..3 {
            a[9 + m][6..].copy_from_slice(&basis(m, t1));
        }
        let mut out = [[[0.0; 6]; 3]; 2];
        for ax in 0..3 {
            let mut m = a;
            let mut b = [0.0f64; 12];
            b[0] = head.p[ax] as f64;
            b[1] = head.v[ax] as f64;
            b[2] = head.a[ax] as f64;
            b[3] = inner[ax] as f64;
            b[9] = tail.p[ax] as f64;
            b[10] = tail.v[ax] as f64;
            b[11] = tail.a[ax] as f64;
            for col in 0..12 {
                let piv = (col..12)
                    .max_by(|&i, &j| m[i][col].abs().partial_cmp(&m[j][col].abs()).unwrap())
                    .unwrap();
                m.swap(col, piv);
                b.swap(col, piv);
                for row in col + 1..12 {
                    let f = m[row][col] / m[col][col];
                    for k in col..12 {
                        m[row][k] -= f * m[col][k];
                    }
                    b[row] -= f * b[col];
                }
            }
            let mut x = [0.0f64; 12];
            for row in (0..12).rev() {
                let mut s = b[row];
                for k in row + 1..12 {
                    s -= m[row][k] * x[k];
                }
                x[row] = s / m[row][row];
            }
            for k in 0..6 {
                out[0][ax][k] = x[k];
                out[1][ax][k] = x[6 + k];
            }
        }
        out
    }

    fn eval_f64(c: &[[[f64; 6]; 3]; 2], d: [f32; 2], t: f64) -> [f64; 3] {
        let (piece, tau) = if t < d[0] as f64 {
            (0, t)
        } else {
            (1, t - d[0] as f64)
        };
        let mut p = [0.0; 3];
        for ax in 0..3 {
            let mut acc = 0.0;
            for k in (0..6).rev() {
                acc = acc * tau + c[piece][ax][k];
            }
            p[ax] = acc;
        }
        p
    }

    #[test]
    fn matches_f64_dense_solve_of_the_12x12_system() {
        let mut rng = Rng::new(2);
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            let (head, inner, tail, d) = problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let reference = solve12_f64(&head, inner, &tail, d);
            let total = (d[0] + d[1]) as f64;
            for s in 0..=64 {
                let t = total * s as f64 / 64.0;
                let want = eval_f64(&reference, d, t);
                let got = tr.position(t as f32);
                for ax in 0..3 {
                    worst = worst.max((got[ax] as f64 - want[ax]).abs());
                }
            }
            // Monomial conversion agrees with upstream's coefficients (in f64 evaluation).
            let mono = tr.monomial();
            for (p, piece) in mono.iter().enumerate() {
                for (ax, c) in piece.iter().enumerate() {
                    for k in 0..6 {
                        let want = reference[p][ax][k];
                        let tol = 1e-3 * (1.0 / (d[p] as f64).powi(k as i32)).max(want.abs());
                        assert!((c[k] as f64 - want).abs() <= tol, "p{p} ax{ax} k{k}");
                    }
                }
            }
        }
        assert!(worst < 1e-4, "worst position error {worst} m");
    }

    #[test]
    fn unreachable_waypoints_stay_finite_and_accurate_relative_to_the_path() {
        let mut rng = Rng::new(7);
        for _ in 0..1000 {
            let (head, inner, tail, d) = wild_problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let reference = solve12_f64(&head, inner, &tail, d);
            let total = (d[0] + d[1]) as f64;
            let (mut err, mut size) = (0.0f64, 1.0f64);
            for s in 0..=64 {
                let t = total * s as f64 / 64.0;
                let want = eval_f64(&reference, d, t);
                let got = tr.position(t as f32);
                for ax in 0..3 {
                    assert!(got[ax].is_finite());
                    err = err.max((got[ax] as f64 - want[ax]).abs());
                    size = size.max(want[ax].abs());
                }
            }
            assert!(
                err <= 1e-5 * size,
                "error {err} m on a path of {size} m, d={d:?}"
            );
        }
    }

    /// Monomial coefficients in `tau` of the control points, computed in f64.
    fn monomial_f64(tr: &Trajectory) -> [[[f64; 6]; 3]; 2] {
        let binom = |n: usize, k: usize| -> f64 {
            (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
        };
        let mut out = [[[0.0; 6]; 3]; 2];
        for p in 0..2 {
            let t = tr.durations[p] as f64;
            for ax in 0..3 {
                for k in 0..6 {
                    let mut acc = 0.0;
                    for i in 0..=k {
                        let sign = if (k - i) % 2 == 0 { 1.0 } else { -1.0 };
                        acc += sign * binom(k, i) * tr.control[p][ax][i] as f64;
                    }
                    out[p][ax][k] = binom(5, k) * acc / t.powi(k as i32);
                }
            }
        }
        out
    }

    /// Gauss-Legendre nodes/weights on [-1, 1], 8 points (exact for degree 15).
    const GL8: [(f64, f64); 8] = [
        (-0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
        (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
        (-0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
        (-0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
        (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
        (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
        (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
        (0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
    ];

    #[test]
    fn closed_form_energy_matches_gauss_legendre() {
        let mut rng = Rng::new(3);
        for _ in 0..2000 {
            let (head, inner, tail, d) = problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let mut numeric = 0.0f64;
            // The polynomial the f32 control points represent, in f64.
            for (piece, &t) in monomial_f64(&tr).iter().zip(d.iter()) {
                let t = t as f64;
                for (x, wgt) in GL8 {
                    let tau = 0.5 * t * (x + 1.0);
                    let mut j2 = 0.0;
                    for c in piece {
                        let j = 6.0 * c[3] + 24.0 * c[4] * tau + 60.0 * c[5] * tau * tau;
                        j2 += j * j;
                    }
                    numeric += 0.5 * t * wgt * j2;
                }
            }
            let closed = tr.jerk_energy() as f64;
            // Upstream's monomial formula on the f64 solve.
            let reference = solve12_f64(&head, inner, &tail, d);
            let mut upstream = 0.0f64;
            for (piece, &t) in reference.iter().zip(d.iter()) {
                let t = t as f64;
                let dot3 =
                    |i: usize, j: usize| (0..3).map(|a| piece[a][i] * piece[a][j]).sum::<f64>();
                upstream += 36.0 * dot3(3, 3) * t
                    + 144.0 * dot3(3, 4) * t.powi(2)
                    + (192.0 * dot3(4, 4) + 240.0 * dot3(3, 5)) * t.powi(3)
                    + 720.0 * dot3(4, 5) * t.powi(4)
                    + 720.0 * dot3(5, 5) * t.powi(5);
            }
            // Looser: includes the f32 solve's error against the f64 solve.
            assert!(
                (closed - upstream).abs() <= 1e-4 * upstream,
                "closed {closed} upstream {upstream} d={d:?}"
            );
            assert!(
                (closed - numeric).abs() <= 1e-5 * numeric,
                "closed {closed} numeric {numeric} d={d:?}"
            );
        }
    }

    #[test]
    fn max_speed_and_acceleration_match_dense_sampling() {
        let mut rng = Rng::new(4);
        for _ in 0..100 {
            let (head, inner, tail, d) = problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let (mut vs, mut as_) = (0.0f32, 0.0f32);
            for s in 0..=20_000 {
                let t = tr.duration() * s as f32 / 20_000.0;
                let v = tr.velocity(t);
                let a = tr.acceleration(t);
                vs = vs.max(libm::sqrtf(dot(v, v)));
                as_ = as_.max(libm::sqrtf(dot(a, a)));
            }
            let (ms, ma) = (tr.max_speed(), tr.max_acceleration());
            // Never below the dense maximum (up to rounding), and not above it either.
            assert!(
                ms >= vs * (1.0 - 1e-5) && ms <= vs * (1.0 + 1e-4),
                "{ms} vs {vs}"
            );
            assert!(
                ma >= as_ * (1.0 - 1e-5) && ma <= as_ * (1.0 + 1e-4),
                "{ma} vs {as_}"
            );
        }
    }

    #[test]
    fn straight_line_at_constant_speed_is_reproduced() {
        let head = Pva {
            p: [0.0; 3],
            v: [2.0, 0.0, 0.0],
            a: [0.0; 3],
        };
        let tail = Pva {
            p: [6.0, 0.0, 0.0],
            v: [2.0, 0.0, 0.0],
            a: [0.0; 3],
        };
        let tr = Trajectory::solve(&head, [2.0, 0.0, 0.0], &tail, [1.0, 2.0]).unwrap();
        for s in 0..=30 {
            let t = 0.1 * s as f32;
            assert!((tr.position(t)[0] - 2.0 * t).abs() < 1e-5);
            assert!((tr.velocity(t)[0] - 2.0).abs() < 1e-5);
        }
        assert!(tr.jerk_energy().abs() < 1e-6);
        assert!((tr.max_speed() - 2.0).abs() < 1e-5);
        assert!(tr.max_acceleration() < 1e-4);
    }

    #[test]
    fn sampling_clamps_time() {
        let mut rng = Rng::new(5);
        let (head, inner, tail, d) = problem(&mut rng);
        let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
        assert_eq!(tr.position(-1.0), tr.position(0.0));
        assert_eq!(tr.position(f32::NAN), tr.position(0.0));
        assert_eq!(tr.position(1e9), tr.position(tr.duration()));
        assert_eq!(tr.position(f32::INFINITY), tr.position(tr.duration()));
        let (pva, j) = tr.sample(0.3);
        assert_eq!(pva.p, tr.position(0.3));
        assert_eq!(pva.v, tr.velocity(0.3));
        assert_eq!(pva.a, tr.acceleration(0.3));
        assert_eq!(j, tr.jerk(0.3));
    }

    #[test]
    fn time_scaling_keeps_the_spatial_path() {
        let mut rng = Rng::new(6);
        for _ in 0..200 {
            let (head, inner, tail, d) = problem(&mut rng);
            let tr = Trajectory::solve(&head, inner, &tail, d).unwrap();
            let alpha = rng.uniform(0.25, 4.0);
            let sc = tr.time_scaled(alpha).unwrap();
            assert!((sc.duration() - alpha * tr.duration()).abs() < 1e-5 * sc.duration());
            assert_eq!(sc.control, tr.control, "control points are purely spatial");
            for s in 0..=50 {
                let t = tr.duration() * s as f32 / 50.0;
                let (a, b) = (tr.position(t), sc.position(alpha * t));
                for ax in 0..3 {
                    assert!(
                        (a[ax] - b[ax]).abs() < 1e-5 * a[ax].abs().max(1.0),
                        "{a:?} {b:?}"
                    );
                }
                let (va, vb) = (tr.velocity(t), sc.velocity(alpha * t));
                for ax in 0..3 {
                    assert!((va[ax] - alpha * vb[ax]).abs() < 1e-3 * va[ax].abs().max(1.0));
                }
            }
        }
        let tr = Trajectory::solve(&Pva::default(), [1.0; 3], &Pva::default(), [1.0; 2]).unwrap();
        assert_eq!(tr.time_scaled(f32::NAN), Err(MincoError::Scale));
        assert_eq!(tr.time_scaled(0.0), Err(MincoError::Scale));
        assert_eq!(tr.time_scaled(1e9), Err(MincoError::Scale));
    }

    #[test]
    fn validate_rejects_foreign_garbage() {
        let good = Trajectory::solve(&Pva::default(), [1.0; 3], &Pva::default(), [1.0; 2]).unwrap();
        assert_eq!(good.validate(), Ok(()));
        let mut bad = good;
        bad.durations[1] = 0.0;
        assert_eq!(bad.validate(), Err(MincoError::Duration));
        let mut bad = good;
        bad.control[1][2][3] = f32::NAN;
        assert_eq!(bad.validate(), Err(MincoError::Overflow));
        // Sampling garbage does not panic.
        let z = Trajectory::default();
        let _ = z.sample(0.5);
        let _ = (z.max_speed(), z.jerk_energy());
    }

    #[test]
    fn rejects_bad_inputs_with_typed_errors() {
        let ok = Pva::default();
        let bad = Pva {
            v: [f32::NAN, 0.0, 0.0],
            ..Pva::default()
        };
        assert_eq!(
            Trajectory::solve(&bad, [0.0; 3], &ok, [1.0, 1.0]),
            Err(MincoError::NonFinite)
        );
        assert_eq!(
            Trajectory::solve(&ok, [f32::INFINITY, 0.0, 0.0], &ok, [1.0, 1.0]),
            Err(MincoError::NonFinite)
        );
        for t in [0.0, -1.0, f32::NAN, f32::INFINITY, 1e-6, 1e6] {
            assert_eq!(
                Trajectory::solve(&ok, [0.0; 3], &ok, [1.0, t]),
                Err(MincoError::Duration)
            );
        }
        assert_eq!(
            Trajectory::solve(&ok, [f32::MAX, 0.0, 0.0], &ok, [0.001, 0.001]),
            Err(MincoError::Overflow)
        );
    }

    #[test]
    fn braking_stops_from_the_current_state() {
        let head = Pva {
            p: [0.0; 3],
            v: [5.0, -1.0, 0.5],
            a: [1.0, 0.0, -2.0],
        };
        let tr = Trajectory::braking(&head, 6.0, 0.2).unwrap();
        let (start, _) = tr.sample(0.0);
        for ax in 0..3 {
            assert!((start.v[ax] - head.v[ax]).abs() < 1e-5);
            assert!((start.a[ax] - head.a[ax]).abs() < 1e-5);
        }
        let (end, _) = tr.sample(tr.duration());
        for ax in 0..3 {
            assert!(end.v[ax].abs() < 1e-4 && end.a[ax].abs() < 1e-4);
        }
        let rest = Trajectory::braking(&Pva::default(), 6.0, 0.2).unwrap();
        assert!((rest.duration() - 0.2).abs() < 1e-6);
        assert_eq!(rest.max_speed(), 0.0);
        assert_eq!(Trajectory::braking(&head, 0.0, 0.2), Err(MincoError::Scale));
    }
}
