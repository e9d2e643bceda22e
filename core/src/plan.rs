//! The plan: what the flight controller receives.
//!
//! [`plan_from_head`] runs the decoding half of the pipeline on one raw head output:
//! decode all 15 cells ([`crate::decode`]), select one ([`crate::select`]), and solve its
//! two-piece MINCO trajectory ([`crate::minco`]) from the head state
//! `(p, v, a) = (0, state.vel, state.acc)`.
//!
//! ## Frames and time
//!
//! A [`Plan`] lives in the **body FLU frame at plan time**: the drone is at the origin at
//! `t = 0`, x forward, y left, z up, metres and seconds. The flight-controller side transforms
//! it into its world frame with the pose it had at plan time and samples it with
//! [`Plan::sample`] (or [`Trajectory::sample`]) at `t = now - plan_time`, clamped to the plan's
//! duration.
//!
//! ## What the flags mean
//!
//! | flag | trajectory | what the flight controller should do |
//! |---|---|---|
//! | none | best admitted candidate | fly it |
//! | `braking` only | best *valid* candidate, but its corridor was not admitted | upstream: keep the previous command and yaw towards the goal; do not trust this trajectory's clearance |
//! | `braking` + `all_invalid` | a stop from the current state (rest after `2 |v| / acc_max`), obstacle-blind; `anchor == NO_ANCHOR` | brake |
//! | `braking` + `state_invalid` | hold at the origin (the state was not finite) | brake with its own estimate |
//! | `solve_failed` | as `all_invalid` (the chosen candidate could not be solved) | brake |
//! | `degraded_input` | unchanged; passed through from the caller (e.g. too many invalid depth pixels) | caller's policy |
//! | `continuity` | top-k continuity chose another than the best-scoring candidate | informational |
//! | `invalid_config` | as `all_invalid`, with upstream limits | fix the configuration |
//!
//! ## Guidance
//!
//! [`Plan::guidance`] says how to fly the plan beyond its trajectory. Plans straight from
//! [`plan_from_head`] carry [`Guidance::TRACK`]; the dead-end recovery
//! ([`crate::recovery`]) sets the others:
//!
//! | manoeuvre | trajectory | what the flight controller should do |
//! |---|---|---|
//! | `track` | as the flags say | fly it as the flags say; yaw by its own policy |
//! | `scan` | a stop in place (`braking`) | fly the stop (do not keep the previous plan), turn the heading to `yaw` |
//! | `detour` | as the flags say | as `track`, but turn the heading to `yaw` |
//! | `give_up` | a stop in place (`braking`) | fly the stop and hover; the planner found no way on |
//!
//! `yaw` is a heading about body z at plan time (rad, FLU: positive turns left), reached at
//! the flight controller's own yaw-rate limit.
use crate::config::PlannerConfig;
use crate::decode::{decode_all, Candidate, RawHead};
use crate::minco::{MincoError, Pva, Trajectory};
use crate::observe::State;
use crate::select::{select, select_ranked, Selection};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// `Plan::anchor` when no candidate was chosen (braking from the current state).
pub const NO_ANCHOR: u8 = u8::MAX;

/// Status flags of a plan (see the module docs for what each means to a flight controller).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanFlags {
    /// The trajectory is not a corridor-admitted candidate.
    pub braking: bool,
    /// No candidate was valid; the trajectory stops from the current state.
    pub all_invalid: bool,
    /// The input was degraded (set by the caller, passed through).
    pub degraded_input: bool,
    /// The state (velocity or acceleration) was not finite; the trajectory holds the origin.
    pub state_invalid: bool,
    /// The chosen candidate's MINCO solve failed; the trajectory stops from the current state.
    pub solve_failed: bool,
    /// Top-k continuity chose another candidate than the best-scoring one.
    pub continuity: bool,
    /// The configuration did not validate; upstream limits were used to stop.
    pub invalid_config: bool,
}

impl PlanFlags {
    /// No flag set (the same as `PlanFlags::default()`, usable in `const`).
    pub const NONE: PlanFlags = PlanFlags {
        braking: false,
        all_invalid: false,
        degraded_input: false,
        state_invalid: false,
        solve_failed: false,
        continuity: false,
        invalid_config: false,
    };
    /// Only [`PlanFlags::braking`].
    pub const BRAKING: PlanFlags = PlanFlags {
        braking: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::all_invalid`].
    pub const ALL_INVALID: PlanFlags = PlanFlags {
        all_invalid: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::degraded_input`].
    pub const DEGRADED_INPUT: PlanFlags = PlanFlags {
        degraded_input: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::state_invalid`].
    pub const STATE_INVALID: PlanFlags = PlanFlags {
        state_invalid: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::solve_failed`].
    pub const SOLVE_FAILED: PlanFlags = PlanFlags {
        solve_failed: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::continuity`].
    pub const CONTINUITY: PlanFlags = PlanFlags {
        continuity: true,
        ..PlanFlags::NONE
    };
    /// Only [`PlanFlags::invalid_config`].
    pub const INVALID_CONFIG: PlanFlags = PlanFlags {
        invalid_config: true,
        ..PlanFlags::NONE
    };

    /// Every flag alone with its canonical name (the field name), in the order of their
    /// wire bits ([`crate::link::message::flag_bits`], bit 0 first). The one list printers
    /// name flags from: [`PlanFlags::iter_names`] and the `Display` impl use it.
    pub const NAMES: [(PlanFlags, &'static str); 7] = [
        (PlanFlags::BRAKING, "braking"),
        (PlanFlags::ALL_INVALID, "all_invalid"),
        (PlanFlags::DEGRADED_INPUT, "degraded_input"),
        (PlanFlags::STATE_INVALID, "state_invalid"),
        (PlanFlags::SOLVE_FAILED, "solve_failed"),
        (PlanFlags::CONTINUITY, "continuity"),
        (PlanFlags::INVALID_CONFIG, "invalid_config"),
    ];

    /// Whether every flag set in `other` is also set in `self` (`true` for
    /// [`PlanFlags::NONE`]).
    pub const fn contains(&self, other: PlanFlags) -> bool {
        (self.braking || !other.braking)
            && (self.all_invalid || !other.all_invalid)
            && (self.degraded_input || !other.degraded_input)
            && (self.state_invalid || !other.state_invalid)
            && (self.solve_failed || !other.solve_failed)
            && (self.continuity || !other.continuity)
            && (self.invalid_config || !other.invalid_config)
    }

    /// Whether no flag is set.
    pub const fn is_empty(&self) -> bool {
        PlanFlags::NONE.contains(*self)
    }

    /// The canonical names of the set flags, in [`PlanFlags::NAMES`] order.
    pub fn iter_names(&self) -> impl Iterator<Item = &'static str> {
        let flags = *self;
        PlanFlags::NAMES
            .into_iter()
            .filter(move |(f, _)| flags.contains(*f))
            .map(|(_, name)| name)
    }

    /// The single flag of canonical name `name` (as in [`PlanFlags::NAMES`]); `None` for any
    /// other string.
    pub fn from_name(name: &str) -> Option<PlanFlags> {
        PlanFlags::NAMES
            .into_iter()
            .find(|(_, n)| *n == name)
            .map(|(f, _)| f)
    }
}

/// The set flags' canonical names joined by `|` in [`PlanFlags::NAMES`] order, e.g.
/// `braking|all_invalid`; `none` when no flag is set.
impl core::fmt::Display for PlanFlags {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        for (i, name) in self.iter_names().enumerate() {
            if i > 0 {
                f.write_str("|")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

/// What the flight controller does with a plan beyond tracking its trajectory (see the module
/// docs' guidance table).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Manoeuvre {
    /// Fly the trajectory as the flags say, yaw by the flight controller's own policy.
    #[default]
    Track,
    /// Stop in place and turn the camera to [`Guidance::yaw`] (looking for a way on).
    Scan,
    /// Fly the trajectory (a detour along an obstacle) and turn to [`Guidance::yaw`].
    Detour,
    /// Stop in place and hover: no way on was found.
    GiveUp,
}

impl Manoeuvre {
    /// Every manoeuvre in wire order ([`crate::link::PlanMsg::manoeuvre`]).
    pub const ALL: [Manoeuvre; 4] = [
        Manoeuvre::Track,
        Manoeuvre::Scan,
        Manoeuvre::Detour,
        Manoeuvre::GiveUp,
    ];

    /// The canonical (snake-case) name.
    pub const fn name(self) -> &'static str {
        match self {
            Manoeuvre::Track => "track",
            Manoeuvre::Scan => "scan",
            Manoeuvre::Detour => "detour",
            Manoeuvre::GiveUp => "give_up",
        }
    }

    /// Whether the trajectory is a stop in place the flight controller must fly even though
    /// `braking` is set (instead of keeping its previous plan).
    pub const fn holds(self) -> bool {
        matches!(self, Manoeuvre::Scan | Manoeuvre::GiveUp)
    }
}

/// How to fly a plan beyond its trajectory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Guidance {
    /// The manoeuvre.
    pub manoeuvre: Manoeuvre,
    /// Heading to turn to (rad about body z at plan time, FLU, positive left), for
    /// [`Manoeuvre::Scan`] and [`Manoeuvre::Detour`]; 0 otherwise.
    pub yaw: f32,
}

impl Guidance {
    /// Track the trajectory, the flight controller's own yaw.
    pub const TRACK: Guidance = Guidance {
        manoeuvre: Manoeuvre::Track,
        yaw: 0.0,
    };

    /// The heading to turn to, when the manoeuvre sets one (rad, body z at plan time).
    pub fn yaw_target(&self) -> Option<f32> {
        match self.manoeuvre {
            Manoeuvre::Scan | Manoeuvre::Detour => Some(self.yaw),
            Manoeuvre::Track | Manoeuvre::GiveUp => None,
        }
    }
}

/// One plan: the chosen anchor, its trajectory and score, flags and guidance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Image index `k` of the chosen anchor, or [`NO_ANCHOR`].
    pub anchor: u8,
    /// The trajectory, body FLU frame at plan time (m, s), `t = 0` at plan time.
    pub trajectory: Trajectory,
    /// Score of the chosen candidate (0 without one).
    pub score: f32,
    /// Status flags.
    pub flags: PlanFlags,
    /// How to fly it beyond the trajectory ([`Guidance::TRACK`] unless the recovery set it).
    pub guidance: Guidance,
}

impl Plan {
    /// Position, velocity, acceleration and jerk at `t` seconds after plan time (clamped to
    /// `[0, duration]`), body frame at plan time.
    pub fn sample(&self, t: f32) -> (Pva, [f32; 3]) {
        self.trajectory.sample(t)
    }

    /// Total duration (s).
    pub fn duration(&self) -> f32 {
        self.trajectory.duration()
    }

    /// The inner waypoint (junction of the two pieces), m, body frame at plan time.
    pub fn inner(&self) -> [f32; 3] {
        self.trajectory.position(self.trajectory.durations[0])
    }

    /// The same plan re-timed from deploy configuration `from` to `to`: identical spatial
    /// path, durations times `to.time_scale() / from.time_scale()`.
    pub fn rescaled(&self, from: &PlannerConfig, to: &PlannerConfig) -> Result<Plan, MincoError> {
        let alpha = to.time_scale() / from.time_scale();
        Ok(Plan {
            trajectory: self.trajectory.time_scaled(alpha)?,
            ..*self
        })
    }

    /// A plan that stops from `head` (obstacle-blind), flagged `braking` in addition to
    /// `flags`: at rest after `max(2 |v| / acc_max, 2 x the shortest piece)`.
    pub fn stop(config: &PlannerConfig, head: &Pva, mut flags: PlanFlags) -> Plan {
        flags.braking = true;
        let t_min = 2.0 * config.min_piece_duration_deployed();
        let trajectory = Trajectory::braking(head, config.acc_max(), t_min)
            .or_else(|_| Trajectory::braking(&Pva::default(), 1.0, 0.2))
            .unwrap_or_default();
        Plan {
            anchor: NO_ANCHOR,
            trajectory,
            score: 0.0,
            flags,
            guidance: Guidance::TRACK,
        }
    }
}

/// The MINCO trajectory of candidate `c` from `head`.
pub fn candidate_trajectory(head: &Pva, c: &Candidate) -> Result<Trajectory, MincoError> {
    if !c.valid {
        return Err(MincoError::NonFinite);
    }
    let tail = Pva {
        p: c.tail_pos,
        v: c.tail_vel,
        a: c.tail_acc,
    };
    Trajectory::solve(head, c.inner, &tail, c.durations)
}

/// Builds the plan from already decoded candidates and a selection.
pub fn plan_from_selection(
    config: &PlannerConfig,
    state: &State,
    candidates: &[Candidate],
    selection: &Selection,
    flags_in: PlanFlags,
) -> Plan {
    let mut flags = flags_in;
    let head = Pva {
        p: [0.0; 3],
        v: state.vel,
        a: state.acc,
    };
    if config.validate().is_err() {
        flags.invalid_config = true;
        flags.all_invalid = true;
        return Plan::stop(&PlannerConfig::UPSTREAM, &head, flags);
    }
    if !(head.v.iter().chain(head.a.iter()).all(|x| x.is_finite())) {
        flags.state_invalid = true;
        return Plan::stop(config, &Pva::default(), flags);
    }
    flags.braking |= selection.brake;
    flags.continuity |= selection.continuity;
    let chosen = selection
        .index
        .and_then(|k| candidates.get(k as usize).map(|c| (k, c)));
    let Some((k, c)) = chosen else {
        flags.all_invalid = true;
        return Plan::stop(config, &head, flags);
    };
    match candidate_trajectory(&head, c) {
        Ok(trajectory) => Plan {
            anchor: k,
            trajectory,
            score: c.score,
            flags,
            guidance: Guidance::TRACK,
        },
        Err(_) => {
            flags.solve_failed = true;
            Plan::stop(config, &head, flags)
        }
    }
}

/// Decode, select and solve: one raw head output (HWC, `raw[k * 35 + ch]`) and the state at
/// plan time give the plan. `previous` is the last plan, used for top-k continuity (its inner
/// waypoint is taken as is, i.e. the motion since the previous plan is neglected; callers that
/// know it can call [`select`] with a transformed point). `flags_in` is passed through (set
/// `degraded_input` there).
pub fn plan_from_head(
    config: &PlannerConfig,
    state: &State,
    raw: &RawHead,
    previous: Option<&Plan>,
    flags_in: PlanFlags,
) -> Plan {
    plan_and_admission(config, state, raw, previous, flags_in).0
}

/// [`plan_from_head`], with the selection's admission mask (bit `k` set when candidate `k` was
/// admitted): what the dead-end recovery ([`crate::recovery`]) reads.
pub fn plan_and_admission(
    config: &PlannerConfig,
    state: &State,
    raw: &RawHead,
    previous: Option<&Plan>,
    flags_in: PlanFlags,
) -> (Plan, u16) {
    let candidates = decode_all(config, raw);
    let previous_inner = previous.filter(|p| p.anchor != NO_ANCHOR).map(Plan::inner);
    let selection = select(config, &candidates, previous_inner);
    let plan = plan_from_selection(config, state, &candidates, &selection, flags_in);
    (plan, selection.admitted)
}

/// [`plan_and_admission`] with a veto on the chosen trajectory (the obstacle memory,
/// [`crate::memory::ObstacleMemory::clear`]): the selected candidate's trajectory is offered
/// to `clear`; when it is refused, the other admitted candidates are tried by score
/// (descending, ties to the lower index) and the first one accepted is flown. When every
/// admitted candidate is refused the plan brakes as if none had been admitted (the selected
/// one, flagged `braking`). Returns the plan, the admission mask less the refused candidates,
/// and the refused ones (bit `k` for candidate `k`).
pub fn plan_with_veto(
    config: &PlannerConfig,
    state: &State,
    raw: &RawHead,
    previous: Option<&Plan>,
    flags_in: PlanFlags,
    mut clear: impl FnMut(&Trajectory) -> bool,
) -> (Plan, u16, u16) {
    let candidates = decode_all(config, raw);
    let previous_inner = previous.filter(|p| p.anchor != NO_ANCHOR).map(Plan::inner);
    let (selection, (ranked, n_ranked)) = select_ranked(config, &candidates, previous_inner);
    let Some(chosen) = selection.index.filter(|_| !selection.brake) else {
        let plan = plan_from_selection(config, state, &candidates, &selection, flags_in);
        return (plan, selection.admitted, 0);
    };
    // The chosen one first, then the other admitted ones by score.
    let others = ranked.iter().take(n_ranked).filter(|&&k| k != chosen);
    let order = core::iter::once(&chosen).chain(others);
    let mut refused = 0u16;
    for &k in order {
        let pick = Selection {
            index: Some(k),
            continuity: selection.continuity && k == chosen,
            ..selection
        };
        let plan = plan_from_selection(config, state, &candidates, &pick, flags_in);
        if clear(&plan.trajectory) {
            return (plan, selection.admitted & !refused, refused);
        }
        refused |= 1u16 << k;
    }
    let braking = Selection {
        brake: true,
        continuity: false,
        ..selection
    };
    let plan = plan_from_selection(config, state, &candidates, &braking, flags_in);
    (plan, selection.admitted & !refused, refused)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::RAW_LEN;

    fn state() -> State {
        State {
            vel: [4.0, 0.5, -0.3],
            acc: [0.5, -1.0, 0.2],
            goal: [20.0, 0.0, 0.0],
        }
    }

    #[test]
    fn plan_starts_at_the_state_and_passes_the_chosen_inner_waypoint() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut raw = [0.0f32; RAW_LEN];
        raw[8 * 35 + 14] = 3.0; // cell 8 has the best score
        let plan = plan_from_head(&cfg, &state(), &raw, None, PlanFlags::default());
        assert_eq!(plan.anchor, 8);
        assert_eq!(plan.flags, PlanFlags::default());
        let cands = decode_all(&cfg, &raw);
        assert_eq!(plan.score, cands[8].score);
        let (start, _) = plan.sample(0.0);
        assert_eq!(start.p, [0.0; 3]);
        for ax in 0..3 {
            assert!((start.v[ax] - state().vel[ax]).abs() < 1e-5);
            assert!((start.a[ax] - state().acc[ax]).abs() < 1e-5);
            assert_eq!(plan.inner()[ax], cands[8].inner[ax]);
        }
        let (end, _) = plan.sample(plan.duration());
        for ax in 0..3 {
            assert!((end.p[ax] - cands[8].tail_pos[ax]).abs() < 1e-4);
        }
    }

    #[test]
    fn a_veto_passes_to_the_next_admitted_candidate_by_score_then_brakes() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut raw = [0.0f32; RAW_LEN];
        raw[8 * 35 + 14] = 3.0;
        raw[2 * 35 + 14] = 2.0;
        raw[11 * 35 + 14] = 1.0;
        let (plain, admitted) = plan_and_admission(&cfg, &state(), &raw, None, PlanFlags::NONE);
        assert_eq!(plain.anchor, 8);
        // Accepting everything is the plain plan.
        let (p, a, refused) = plan_with_veto(&cfg, &state(), &raw, None, PlanFlags::NONE, |_| true);
        assert_eq!((p, a, refused), (plain, admitted, 0));
        // Refusing the first two trajectories offered flies the third best.
        let mut offered = 0;
        let (p, a, refused) = plan_with_veto(&cfg, &state(), &raw, None, PlanFlags::NONE, |_| {
            offered += 1;
            offered > 2
        });
        assert_eq!(p.anchor, 11);
        assert_eq!(refused, (1 << 8) | (1 << 2));
        assert_eq!(a, admitted & !refused);
        assert!(!p.flags.braking);
        // Refusing all: the selected candidate, braking, nothing admitted.
        let (p, a, refused) =
            plan_with_veto(&cfg, &state(), &raw, None, PlanFlags::NONE, |_| false);
        assert_eq!(refused, admitted);
        assert_eq!(a, 0);
        assert_eq!(p.anchor, 8);
        assert!(p.flags.braking);
    }

    #[test]
    fn flags_for_braking_all_invalid_state_and_passthrough() {
        let cfg = PlannerConfig::UPSTREAM;
        // Nothing admitted: corridor means far below their scales.
        let mut raw = [0.0f32; RAW_LEN];
        for k in 0..15 {
            for i in 0..10 {
                raw[k * 35 + 15 + i] = -10.0;
            }
        }
        raw[5 * 35 + 14] = 2.0;
        let degraded = PlanFlags {
            degraded_input: true,
            ..PlanFlags::default()
        };
        let plan = plan_from_head(&cfg, &state(), &raw, None, degraded);
        assert_eq!(plan.anchor, 5);
        assert!(plan.flags.braking && !plan.flags.all_invalid && plan.flags.degraded_input);

        // All invalid: stop from the current state.
        let raw = [f32::NAN; RAW_LEN];
        let plan = plan_from_head(&cfg, &state(), &raw, None, PlanFlags::default());
        assert_eq!(plan.anchor, NO_ANCHOR);
        assert!(plan.flags.braking && plan.flags.all_invalid);
        let (start, _) = plan.sample(0.0);
        let (end, _) = plan.sample(plan.duration());
        for ax in 0..3 {
            assert!((start.v[ax] - state().vel[ax]).abs() < 1e-5);
            assert!(end.v[ax].abs() < 1e-4 && end.a[ax].abs() < 1e-4);
        }
        assert!(plan.trajectory.max_acceleration() <= 2.0 * cfg.acc_max());

        // Non-finite state.
        let bad = State {
            vel: [f32::NAN, 0.0, 0.0],
            ..state()
        };
        let plan = plan_from_head(&cfg, &bad, &[0.0; RAW_LEN], None, PlanFlags::default());
        assert!(plan.flags.state_invalid && plan.flags.braking);
        assert_eq!(plan.sample(0.3).0, Pva::default());

        // Invalid configuration.
        let mut bad_cfg = cfg;
        bad_cfg.deploy_speed = 0.0;
        let plan = plan_from_head(
            &bad_cfg,
            &state(),
            &[0.0; RAW_LEN],
            None,
            PlanFlags::default(),
        );
        assert!(plan.flags.invalid_config && plan.flags.braking);
        assert!(plan.sample(1.0).0.p.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn continuity_uses_the_previous_plan() {
        let mut cfg = PlannerConfig::UPSTREAM;
        cfg.topk = 2;
        let mut raw = [0.0f32; RAW_LEN];
        raw[2 * 35 + 14] = 3.0; // best
        raw[4 * 35 + 14] = 2.9; // second
        let first = plan_from_head(&cfg, &state(), &raw, None, PlanFlags::default());
        assert_eq!(first.anchor, 2);
        // The previous plan went through cell 4's waypoint.
        let mut prev = first;
        prev.trajectory =
            candidate_trajectory(&Pva::default(), &decode_all(&cfg, &raw)[4]).unwrap();
        let next = plan_from_head(&cfg, &state(), &raw, Some(&prev), PlanFlags::default());
        assert_eq!(next.anchor, 4);
        assert!(next.flags.continuity);
    }

    #[test]
    fn rescaling_to_another_deploy_speed_keeps_the_path() {
        let cfg6 = PlannerConfig::UPSTREAM;
        let cfg3 = PlannerConfig::at_speed(3.0);
        let mut raw = [0.0f32; RAW_LEN];
        for (i, v) in raw.iter_mut().enumerate() {
            *v = ((i * 37 % 101) as f32 / 50.0) - 1.0;
        }
        let plan = plan_from_head(&cfg6, &state(), &raw, None, PlanFlags::default());
        let slow = plan.rescaled(&cfg6, &cfg3).unwrap();
        assert_eq!(slow.trajectory.control, plan.trajectory.control);
        assert!((slow.duration() - 2.0 * plan.duration()).abs() < 1e-6);
        for s in 0..=20 {
            let t = plan.duration() * s as f32 / 20.0;
            let (a, b) = (plan.sample(t).0.p, slow.sample(2.0 * t).0.p);
            for ax in 0..3 {
                assert!((a[ax] - b[ax]).abs() <= 1e-5 * a[ax].abs().max(1.0));
            }
        }
    }

    #[test]
    fn flag_names_are_one_list() {
        use core::fmt::Write;
        let text = |f: PlanFlags| {
            let mut s = heapless::String::<128>::new();
            write!(s, "{f}").unwrap();
            s
        };
        assert_eq!(text(PlanFlags::NONE), "none");
        assert_eq!(PlanFlags::NONE, PlanFlags::default());
        assert!(PlanFlags::NONE.is_empty() && PlanFlags::NONE.iter_names().next().is_none());
        let fallback = PlanFlags {
            braking: true,
            all_invalid: true,
            degraded_input: true,
            ..PlanFlags::NONE
        };
        assert_eq!(text(fallback), "braking|all_invalid|degraded_input");
        assert!(fallback.contains(PlanFlags::BRAKING) && !fallback.contains(PlanFlags::CONTINUITY));
        // Every flag: alone it names itself, every name parses back, the names are distinct,
        // and all of them together print every name.
        let mut all = PlanFlags::NONE;
        for (i, (flag, name)) in PlanFlags::NAMES.iter().enumerate() {
            assert_eq!(text(*flag), *name);
            assert_eq!(PlanFlags::from_name(name), Some(*flag));
            assert!(!flag.is_empty() && flag.iter_names().eq([*name]));
            for (other, _) in &PlanFlags::NAMES[i + 1..] {
                assert!(!flag.contains(*other) && !other.contains(*flag));
            }
            all = crate::link::message::flags_from_byte(
                crate::link::message::flags_to_byte(&all)
                    | crate::link::message::flags_to_byte(flag),
            );
        }
        assert!(all.iter_names().eq(PlanFlags::NAMES.map(|(_, n)| n)));
        assert_eq!(
            text(all),
            "braking|all_invalid|degraded_input|state_invalid|solve_failed|continuity|invalid_config"
        );
        assert_eq!(PlanFlags::from_name("fallback"), None);
    }

    #[test]
    fn plan_round_trips_through_postcard() {
        let cfg = PlannerConfig::UPSTREAM;
        let plan = plan_from_head(&cfg, &state(), &[0.1; RAW_LEN], None, PlanFlags::default());
        let mut buf = [0u8; 512];
        let bytes = postcard::to_slice(&plan, &mut buf).unwrap();
        let back: Plan = postcard::from_bytes(bytes).unwrap();
        assert_eq!(back, plan);
    }
}
