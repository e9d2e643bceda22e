//! Target `recovery`: a stream of states, admission masks and clock steps through the dead-end
//! recovery ([`yopo_core::recovery::Recovery`]).
//!
//! Input layout (little-endian; missing bytes read as zero):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | configuration: even: the default; odd: every `f32` field of the default scaled by `b / 32` (`16 x u8` follow), then `side_legs` (`u8`, 0 is refused), `scan_both` from bit 1 of the selector; validated |
//! | 1 | camera field of view: `60 + b` degrees (the planner configuration the recovery checks its lean against) |
//! | then, until the input ends, steps of 29 bytes: | |
//! | 4 | clock step (`i32`, µs; negative steps go back) |
//! | 24 | state: velocity and goal (`6 x f32`, m/s, m, FLU body frame) |
//! | 2 | admission mask (`u16`; bit 15 ignored) |
//!
//! Steps are capped at 2 000. Invariants: the configuration is refused with a typed error or
//! accepted; every plan it returns is the input plan (tracking), a braking stop in place
//! (scan, give-up) or the input plan with a finite heading (detour); a detour's heading keeps
//! the motion within `view_deg` while moving, and otherwise the bearing the next plan is
//! steered to within `lean_deg`; the steered goal keeps the goal's distance and height; the
//! sightings' size never changes.
use crate::bytes::{Reader, Writer};
use yopo_core::config::PlannerConfig;
use yopo_core::minco::Pva;
use yopo_core::observe::State;
use yopo_core::plan::{Manoeuvre, Plan, PlanFlags, NO_ANCHOR};
use yopo_core::recovery::{Recovery, RecoveryConfig, BEARING_BINS};

/// Most steps one input runs.
pub const MAX_STEPS: usize = 2000;

fn config(r: &mut Reader<'_>) -> RecoveryConfig {
    let selector = r.u8();
    let mut c = RecoveryConfig::DEFAULT;
    if selector & 1 == 1 {
        let fields: [&mut f32; 17] = [
            &mut c.stall_s,
            &mut c.side_stall_s,
            &mut c.side_growth,
            &mut c.scan_deg,
            &mut c.scan_step_s,
            &mut c.aligned_deg,
            &mut c.memory_s,
            &mut c.direct_deg,
            &mut c.lean_deg,
            &mut c.view_deg,
            &mut c.moving_mps,
            &mut c.side_s,
            &mut c.side_memory_s,
            &mut c.near_goal_m,
            &mut c.new_goal_m,
            &mut c.arrive_m,
            &mut c.progress_m,
        ];
        for f in fields {
            *f *= f32::from(r.u8()) / 32.0;
        }
        c.side_legs = r.u8();
        c.scan_both = selector & 2 != 0;
        if selector & 4 != 0 {
            // The leave rule off.
            c.progress_m = -c.progress_m;
        }
    }
    c
}

fn wrap(a: f32) -> f32 {
    use std::f32::consts::PI;
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The plan the network would have made: an admitted candidate when the mask has one.
fn network_plan(planner: &PlannerConfig, admitted: u16) -> Plan {
    let stop = Plan::stop(planner, &Pva::default(), PlanFlags::NONE);
    if admitted == 0 {
        stop
    } else {
        Plan {
            anchor: admitted.trailing_zeros() as u8,
            flags: PlanFlags::NONE,
            ..stop
        }
    }
}

/// Runs the target on one input (panics when an invariant breaks).
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let config = config(&mut r);
    let planner = PlannerConfig {
        camera_hfov_deg: 60.0 + f32::from(r.u8()),
        ..PlannerConfig::UPSTREAM
    };
    let mut rec = match Recovery::new(config, &planner) {
        Ok(rec) => rec,
        Err(e) => {
            assert_eq!(config.validate(&planner), Err(e));
            return;
        }
    };
    let rad = |d: f32| d * core::f32::consts::PI / 180.0;
    let mut now = 0u64;
    for _ in 0..MAX_STEPS {
        if r.rest().is_empty() {
            break;
        }
        let step = r.u32() as i32;
        now = now.saturating_add_signed(i64::from(step));
        let [vx, vy, vz, gx, gy, gz] = r.f32s::<6>();
        let state = State {
            vel: [vx, vy, vz],
            acc: [0.0; 3],
            goal: [gx, gy, gz],
        };
        let admitted = r.u16() & 0x7fff;
        let steered = rec.steer(&state);
        // The steered goal: the same distance and height (a turn about body z).
        let len = |g: [f32; 3]| (g[0] * g[0] + g[1] * g[1]).sqrt();
        let (l0, l1) = (len(state.goal), len(steered.goal));
        if l0.is_finite() && l0 < 1e18 {
            assert!((l0 - l1).abs() <= 1e-3 * l0.max(1.0), "{l0} {l1}");
        }
        assert_eq!(steered.goal[2].to_bits(), state.goal[2].to_bits());
        assert_eq!(steered.vel.map(f32::to_bits), state.vel.map(f32::to_bits));
        let input = network_plan(&planner, admitted);
        let out = rec.update(now, &planner, &state, &input, admitted);
        assert_eq!(rec.sightings().len(), BEARING_BINS);
        match out.guidance.manoeuvre {
            Manoeuvre::Track if out != input => {
                // Only the stop at the goal changes a tracked plan: at rest on the goal.
                assert!(rec.arriving());
                let (end, _) = out.sample(out.duration());
                for i in 0..3 {
                    assert!((end.p[i] - state.goal[i]).abs() <= 1e-3, "{end:?}");
                    assert!(end.v[i].abs() <= 1e-3, "{end:?}");
                }
            }
            Manoeuvre::Track => {}
            Manoeuvre::Scan | Manoeuvre::GiveUp => {
                assert!(out.flags.braking && !out.flags.all_invalid);
                assert_eq!(out.anchor, NO_ANCHOR);
                assert!(out.guidance.yaw.is_finite());
            }
            Manoeuvre::Detour => {
                assert_eq!(out.trajectory, input.trajectory);
                assert!(out.guidance.yaw.is_finite());
                // The heading keeps the bearing the next plan is steered to within the lean,
                // or the motion within `view_deg` while moving.
                let next = rec.steer(&state);
                let az = next.goal[1].atan2(next.goal[0]);
                let to_goal = wrap(az - out.guidance.yaw).abs();
                let moving = (vx * vx + vy * vy).sqrt() >= config.moving_mps;
                let to_motion = wrap(vy.atan2(vx) - out.guidance.yaw).abs();
                let (lean, view) = (rad(config.lean_deg) + 1e-3, rad(config.view_deg) + 1e-3);
                if moving {
                    assert!(to_motion <= view, "{to_motion}");
                } else if state.goal.iter().all(|g| g.is_finite() && g.abs() < 1e18) {
                    assert!(to_goal <= lean, "{to_goal}");
                }
            }
        }
    }
}

/// The input of a scripted flight: `(clock step µs, velocity, goal, mask)` per step, under
/// the default configuration and the upstream 90-degree camera.
pub fn input(steps: &[(i32, [f32; 3], [f32; 3], u16)]) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0).u8(30);
    for (dt, v, g, m) in steps {
        w.u32(*dt as u32).f32s(v).f32s(g).u16(*m);
    }
    w.bytes
}
