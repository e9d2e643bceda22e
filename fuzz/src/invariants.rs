//! The invariants of the decoding half, checked on any decoder output: what [`crate::head`]
//! and [`crate::planner`] assert after every input.
//!
//! 1. **Candidates** ([`candidates`]): each is [`Candidate::INVALID`] exactly, or valid with
//!    every field finite; a cell whose 35 raw values are all finite decodes to a valid
//!    candidate (under a configuration that validates); the inner waypoint lies inside its
//!    anchor's frustum (yaw and pitch within the half-cones, radius within the reach); the tail
//!    inside the camera's field of view; durations at least the deployed minimum; score
//!    `>= 0`; corridor means in `[0, 1]`, scales in `[b_min, b_max]`.
//! 2. **Selection** ([`selection`]): recomputed from scratch. Some candidate admitted: no
//!    braking flag, and the choice is the best-scoring admitted one (lowest index on ties), or
//!    with top-k continuity one of the `k` best admitted. None admitted: braking, and the
//!    choice is the best-scoring valid candidate, or none when no candidate is valid.
//! 3. **Plan** ([`plan`]): every control point and duration finite, durations positive; the
//!    flags say why when it is not the selected candidate; a plan of a candidate starts at the
//!    state (`p = 0`, `v`, `a`) and passes through its inner waypoint at `T0`; its link message
//!    encodes and decodes to the same bytes.
use yopo_core::anchor::{anchors, Anchor};
use yopo_core::config::{PlannerConfig, HEAD_CHANNELS, N_ANCHORS};
use yopo_core::decode::{decode_all, Candidate, RawHead};
use yopo_core::link::{self, Message, PlanMsg, StateMsg};
use yopo_core::minco::Trajectory;
use yopo_core::observe::State;
use yopo_core::plan::{plan_from_head, plan_from_selection, Plan, PlanFlags, NO_ANCHOR};
use yopo_core::select::{is_admitted, select, Selection};

fn deg(rad: f32) -> f32 {
    rad * (180.0 / core::f32::consts::PI)
}

/// Angle difference wrapped to `(-180, 180]` degrees.
fn wrapped_deg(a: f32, b: f32) -> f32 {
    let d = deg(a - b) % 360.0;
    if d > 180.0 {
        d - 360.0
    } else if d <= -180.0 {
        d + 360.0
    } else {
        d
    }
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Checks `p` against a cone of half-angles `(half_yaw, half_pitch)` deg around
/// `(yaw, pitch)` rad, radius at most `reach` (m). Directions are not defined at the apex and
/// yaw is not defined at the poles: those checks need a radius well above rounding.
fn inside_cone(p: [f32; 3], yaw: f32, pitch: f32, half: (f32, f32), reach: f32, what: &str) {
    let r = norm(p);
    assert!(r.is_finite(), "{what}: radius {r}");
    assert!(r <= reach * (1.0 + 1e-5), "{what}: radius {r} > {reach}");
    if r <= 1e-4 * reach || r < 1e-20 {
        return;
    }
    let tol = 1e-3; // deg: f32 rounding of the round trip through atan2/asin
    let p_pitch = (p[2] / r).clamp(-1.0, 1.0).asin();
    assert!(
        wrapped_deg(p_pitch, pitch).abs() <= half.1 + tol,
        "{what}: pitch {} vs {} +- {}",
        deg(p_pitch),
        deg(pitch),
        half.1
    );
    if (p[0] * p[0] + p[1] * p[1]).sqrt() > 1e-3 * r {
        let p_yaw = p[1].atan2(p[0]);
        assert!(
            wrapped_deg(p_yaw, yaw).abs() <= half.0 + tol,
            "{what}: yaw {} vs {} +- {}",
            deg(p_yaw),
            deg(yaw),
            half.0
        );
    }
}

fn all_finite(c: &Candidate) -> bool {
    let score = [c.score];
    c.inner
        .iter()
        .chain(&c.tail_pos)
        .chain(&c.tail_vel)
        .chain(&c.tail_acc)
        .chain(&c.durations)
        .chain(&c.corridor_mu)
        .chain(&c.corridor_b)
        .chain(&score)
        .all(|v| v.is_finite())
}

/// Invariant 1 for one candidate decoded from `raw` with `anchor`.
pub fn candidate(config: &PlannerConfig, anchor: &Anchor, raw: &[f32], c: &Candidate) {
    assert!(all_finite(c), "non-finite candidate {c:?}");
    if !c.valid {
        assert_eq!(
            *c,
            Candidate::INVALID,
            "an invalid candidate carries values"
        );
        assert!(
            config.validate().is_err() || raw.iter().any(|x| !x.is_finite()),
            "finite raw values {raw:?} decoded to an invalid candidate"
        );
        return;
    }
    assert!(
        raw.iter().all(|x| x.is_finite()),
        "valid from non-finite raw"
    );
    let reach = config.tail_radius_max;
    inside_cone(
        c.inner,
        anchor.yaw,
        anchor.pitch,
        (config.anchor_half_yaw_deg, config.anchor_half_pitch_deg),
        reach,
        "inner waypoint",
    );
    inside_cone(
        c.tail_pos,
        0.0,
        0.0,
        (0.5 * config.camera_hfov_deg, 0.5 * config.camera_vfov_deg),
        reach,
        "tail",
    );
    let (vmax, amax) = (config.vel_max(), config.acc_max());
    assert!(c.tail_vel.iter().all(|v| v.abs() <= vmax), "{c:?}");
    assert!(c.tail_acc.iter().all(|a| a.abs() <= amax), "{c:?}");
    let t_min = config.min_piece_duration_deployed();
    assert!(c.durations.iter().all(|&t| t >= t_min), "{c:?}");
    assert!(c.score >= 0.0, "{c:?}");
    assert!(c.corridor_mu.iter().all(|m| (0.0..=1.0).contains(m)));
    let (b_min, b_max) = (config.radius_b_min, config.radius_b_max);
    // b = b_min + (b_max - b_min) s rounds at most an ulp outside when s is 0 or 1.
    let slack = 1e-6 * b_max;
    assert!(c
        .corridor_b
        .iter()
        .all(|b| *b >= b_min - slack && *b <= b_max + slack));
}

/// Invariant 1 for the 15 candidates of `raw`; returns them.
pub fn candidates(config: &PlannerConfig, raw: &RawHead) -> [Candidate; N_ANCHORS] {
    let cands = decode_all(config, raw);
    let anchors = anchors(config);
    for (k, c) in cands.iter().enumerate() {
        let cell = &raw[k * HEAD_CHANNELS..(k + 1) * HEAD_CHANNELS];
        candidate(config, &anchors[k], cell, c);
    }
    cands
}

/// Invariant 2: `s` is what the selection rule gives for `cands`.
pub fn selection(config: &PlannerConfig, cands: &[Candidate; N_ANCHORS], s: &Selection) {
    let admitted: Vec<usize> = (0..N_ANCHORS)
        .filter(|&k| is_admitted(config, &cands[k]))
        .collect();
    let mask = admitted.iter().fold(0u16, |m, &k| m | 1 << k);
    assert_eq!(s.admitted, mask, "admission mask");
    // Best first; equal scores keep index order.
    let rank = |ks: &mut Vec<usize>| ks.sort_by(|&a, &b| cands[b].score.total_cmp(&cands[a].score));
    if !admitted.is_empty() {
        let mut ranked = admitted.clone();
        rank(&mut ranked);
        assert!(!s.brake && !s.all_invalid, "{s:?} with admitted candidates");
        let chosen = s.index.expect("a candidate was admitted") as usize;
        let k = (config.topk as usize).clamp(1, ranked.len());
        assert!(
            ranked[..k].contains(&chosen),
            "chose {chosen}, the best admitted are {:?}",
            &ranked[..k]
        );
        if !s.continuity {
            assert_eq!(chosen, ranked[0], "not the best-scoring admitted candidate");
        }
    } else {
        assert!(s.brake, "nothing admitted but no braking flag: {s:?}");
        let mut valid: Vec<usize> = (0..N_ANCHORS).filter(|&k| cands[k].valid).collect();
        rank(&mut valid);
        assert_eq!(s.all_invalid, valid.is_empty());
        assert_eq!(s.index.map(usize::from), valid.first().copied());
    }
}

/// Invariant 3: `plan` is well formed for `state` and consistent with the selection `s`.
pub fn plan(
    config: &PlannerConfig,
    state: &State,
    cands: &[Candidate],
    s: &Selection,
    plan: &Plan,
) {
    let t = &plan.trajectory;
    trajectory_finite(t);
    let f = &plan.flags;
    let state_ok = state.vel.iter().chain(&state.acc).all(|x| x.is_finite());
    if config.validate().is_err() {
        assert!(
            f.invalid_config && f.braking && plan.anchor == NO_ANCHOR,
            "{f:?}"
        );
        return;
    }
    if !state_ok {
        assert!(
            f.state_invalid && f.braking && plan.anchor == NO_ANCHOR,
            "{f:?}"
        );
        return;
    }
    assert_eq!(
        f.braking,
        s.brake || plan.anchor == NO_ANCHOR,
        "{f:?} {s:?}"
    );
    if plan.anchor == NO_ANCHOR {
        assert!(
            f.all_invalid || f.solve_failed,
            "no anchor without a reason: {f:?}"
        );
        assert_eq!(f.all_invalid, s.index.is_none());
        return;
    }
    let k = plan.anchor as usize;
    assert_eq!(
        Some(plan.anchor),
        s.index,
        "flew another candidate than selected"
    );
    assert!(!f.all_invalid && !f.solve_failed, "{f:?}");
    let c = &cands[k];
    assert_eq!(plan.score.to_bits(), c.score.to_bits());
    assert_eq!(t.durations, c.durations);
    // Where the state is physical, the trajectory starts at it and passes the inner waypoint.
    let physical = state.vel.iter().chain(&state.acc).all(|x| x.abs() <= 100.0);
    if physical {
        let (start, _) = plan.sample(0.0);
        assert_eq!(start.p, [0.0; 3], "the plan does not start at the drone");
        for ax in 0..3 {
            let tol_v = 1e-4 * (1.0 + state.vel[ax].abs() + norm(c.inner) / c.durations[0]);
            assert!((start.v[ax] - state.vel[ax]).abs() <= tol_v, "v0 {start:?}");
            let tol_a = 1e-3
                * (1.0 + state.acc[ax].abs() + norm(c.inner) / (c.durations[0] * c.durations[0]));
            assert!((start.a[ax] - state.acc[ax]).abs() <= tol_a, "a0 {start:?}");
        }
        let inner = plan.inner();
        for ax in 0..3 {
            let tol = 1e-4 * (1.0 + norm(c.inner));
            assert!(
                (inner[ax] - c.inner[ax]).abs() <= tol,
                "inner {inner:?} vs {:?}",
                c.inner
            );
        }
    }
}

/// Control points and durations finite, durations positive; samples finite.
pub fn trajectory_finite(t: &Trajectory) {
    assert!(
        t.control.iter().flatten().flatten().all(|x| x.is_finite()),
        "{t:?}"
    );
    assert!(
        t.durations.iter().all(|d| d.is_finite() && *d > 0.0),
        "{t:?}"
    );
    let total = t.duration();
    assert!(total.is_finite());
    for i in 0..=4 {
        let (s, j) = t.sample(total * i as f32 / 4.0);
        assert!(
            s.p.iter()
                .chain(&s.v)
                .chain(&s.a)
                .chain(&j)
                .all(|x| x.is_finite()),
            "{s:?}"
        );
    }
}

/// The plan's wire bytes (a [`PlanMsg`]: every field, bit for bit), checked to decode and
/// re-encode to the same bytes.
pub fn plan_bytes(plan: &Plan) -> Vec<u8> {
    let wire = crate::link::wire(&Message::Plan(PlanMsg::from_plan(
        0,
        &StateMsg::default(),
        plan,
    )));
    let back = link::decode(&wire[..wire.len() - 1]).expect("a plan frame decodes");
    assert_eq!(
        crate::link::wire(&back),
        wire,
        "a plan message does not round-trip"
    );
    wire
}

/// All three invariants for one raw head output, stage by stage (decode, select with
/// `previous_inner`, plan); without a previous waypoint the plan must also equal
/// [`plan_from_head`]'s. Returns the plan.
pub fn decode_select_plan(
    config: &PlannerConfig,
    state: &State,
    raw: &RawHead,
    previous_inner: Option<[f32; 3]>,
    flags_in: PlanFlags,
) -> Plan {
    let cands = candidates(config, raw);
    let s = select(config, &cands, previous_inner);
    selection(config, &cands, &s);
    let p = plan_from_selection(config, state, &cands, &s, flags_in);
    plan(config, state, &cands, &s, &p);
    assert_eq!(p.flags.degraded_input, flags_in.degraded_input);
    let bytes = plan_bytes(&p);
    if previous_inner.is_none() {
        let q = plan_from_head(config, state, raw, None, flags_in);
        assert_eq!(bytes, plan_bytes(&q), "plan_from_head differs");
    }
    p
}

#[cfg(test)]
mod tests {
    //! The checks bite: each invariant rejects a hand-broken output.
    use super::*;
    use yopo_core::decode::RAW_LEN;

    fn raw() -> RawHead {
        let mut raw = [0.0f32; RAW_LEN];
        for (i, v) in raw.iter_mut().enumerate() {
            *v = ((i * 37 % 101) as f32 / 50.0) - 1.0;
        }
        raw
    }

    /// `raw` with every cell's corridor means and scales at these raw values.
    fn with_corridors(mut raw: RawHead, mu: f32, b: f32) -> RawHead {
        for cell in raw.chunks_exact_mut(HEAD_CHANNELS) {
            cell[15..25].fill(mu);
            cell[25..35].fill(b);
        }
        raw
    }

    fn state() -> State {
        State {
            vel: [3.0, 0.2, 0.0],
            acc: [0.1, 0.0, 0.0],
            goal: [10.0, 0.0, 0.0],
        }
    }

    #[test]
    fn a_decoded_head_passes_every_check() {
        let cfg = PlannerConfig::UPSTREAM;
        let p = decode_select_plan(&cfg, &state(), &raw(), None, PlanFlags::default());
        assert_ne!(p.anchor, NO_ANCHOR);
    }

    #[test]
    #[should_panic(expected = "inner waypoint: yaw")]
    fn an_inner_waypoint_outside_its_frustum_is_caught() {
        let cfg = PlannerConfig::UPSTREAM;
        let raw = raw();
        let mut c = decode_all(&cfg, &raw)[0];
        // Mirror the waypoint to the other side of the image.
        c.inner[1] = -c.inner[1];
        candidate(&cfg, &anchors(&cfg)[0], &raw[..HEAD_CHANNELS], &c);
    }

    #[test]
    #[should_panic(expected = "the best admitted are")]
    fn choosing_another_admitted_candidate_is_caught() {
        let cfg = PlannerConfig::UPSTREAM;
        // Means near 1, scales near b_min: every candidate admitted.
        let raw = with_corridors(raw(), 5.0, -5.0);
        let cands = decode_all(&cfg, &raw);
        let mut s = select(&cfg, &cands, None);
        assert!(
            s.admitted.count_ones() >= 2,
            "the test needs two admitted candidates"
        );
        let other = (0..N_ANCHORS as u8)
            .find(|&k| s.admitted & (1 << k) != 0 && Some(k) != s.index)
            .unwrap();
        s.index = Some(other);
        selection(&cfg, &cands, &s);
    }

    #[test]
    #[should_panic(expected = "nothing admitted but no braking flag")]
    fn a_missing_braking_flag_is_caught() {
        let cfg = PlannerConfig::UPSTREAM;
        // Means near 0, far below their scales: nothing admitted.
        let raw = with_corridors(raw(), -10.0, 0.0);
        let cands = decode_all(&cfg, &raw);
        let mut s = select(&cfg, &cands, None);
        assert_eq!(s.admitted, 0);
        s.brake = false;
        selection(&cfg, &cands, &s);
    }

    #[test]
    #[should_panic(expected = "does not start at the drone")]
    fn a_plan_that_does_not_start_at_the_drone_is_caught() {
        let cfg = PlannerConfig::UPSTREAM;
        let raw = raw();
        let cands = decode_all(&cfg, &raw);
        let s = select(&cfg, &cands, None);
        let mut p = plan_from_head(&cfg, &state(), &raw, None, PlanFlags::default());
        for axis in &mut p.trajectory.control[0] {
            axis[0] += 0.5;
        }
        plan(&cfg, &state(), &cands, &s, &p);
    }
}
