//! Target `head`: raw head outputs -> decode -> selection -> MINCO -> plan.
//!
//! Input layout (little-endian; missing bytes read as zero):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | configuration: `0` upstream; `1` upstream at a deploy speed (`f32` follows); `2` upstream with top-k (`u8` follows); `3` every field as raw `f32` bits and top-k (`16 x f32 + u8`: mostly invalid configurations); `4` every upstream field scaled by `0.25 + b / 64` (`16 x u8`) and top-k `1 + b % 15` (`u8`) |
//! | 36 | state: velocity, acceleration, goal (`9 x f32`, m/s, m/s^2, m, FLU body frame) |
//! | 1 | bit 0: `degraded_input` passed in |
//! | 2100 | raw head, `525 x f32`, HWC `k * 35 + ch` |
//! | 12 | optional: the previous plan's inner waypoint (`3 x f32`, m) for top-k continuity |
//!
//! Every `f32` bit pattern is fair game (NaN, infinities, subnormals, `f32::MAX`). Invariants:
//! all of [`crate::invariants`].
use crate::bytes::{Reader, Writer};
use crate::invariants::decode_select_plan;
use yopo_core::config::PlannerConfig;
use yopo_core::decode::{RawHead, RAW_LEN};
use yopo_core::observe::State;
use yopo_core::plan::PlanFlags;

/// Reads the configuration selector and its fields.
pub fn read_config(r: &mut Reader<'_>) -> PlannerConfig {
    let mut c = PlannerConfig::UPSTREAM;
    match r.u8() % 5 {
        0 => {}
        1 => c.deploy_speed = r.f32(),
        2 => c.topk = r.u8(),
        mode => {
            let fields: [&mut f32; 16] = [
                &mut c.camera_hfov_deg,
                &mut c.camera_vfov_deg,
                &mut c.anchor_half_yaw_deg,
                &mut c.anchor_half_pitch_deg,
                &mut c.tail_radius_max,
                &mut c.goal_length,
                &mut c.max_depth,
                &mut c.train_speed,
                &mut c.vel_max_train,
                &mut c.acc_max_train,
                &mut c.deploy_speed,
                &mut c.radius_warp_lambda,
                &mut c.radius_b_min,
                &mut c.radius_b_max,
                &mut c.admission_radius,
                &mut c.min_piece_duration,
            ];
            for f in fields {
                *f = if mode == 3 {
                    r.f32()
                } else {
                    *f * (0.25 + f32::from(r.u8()) / 64.0)
                };
            }
            c.topk = if mode == 3 { r.u8() } else { 1 + r.u8() % 15 };
        }
    }
    c
}

/// Reads a state (`9 x f32`).
pub fn read_state(r: &mut Reader<'_>) -> State {
    State {
        vel: r.f32s(),
        acc: r.f32s(),
        goal: r.f32s(),
    }
}

/// Writes a state as [`read_state`] reads it.
pub fn write_state(w: &mut Writer, s: &State) {
    w.f32s(&s.vel).f32s(&s.acc).f32s(&s.goal);
}

/// An input of this target: upstream configuration deployed at `speed` m/s.
pub fn input(
    speed: f32,
    state: &State,
    raw: &RawHead,
    previous_inner: Option<[f32; 3]>,
) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(1).f32s(&[speed]);
    write_state(&mut w, state);
    w.u8(0).f32s(raw);
    if let Some(p) = previous_inner {
        w.f32s(&p);
    }
    w.bytes
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let config = read_config(&mut r);
    let state = read_state(&mut r);
    let flags = PlanFlags {
        degraded_input: r.u8() & 1 == 1,
        ..PlanFlags::default()
    };
    let raw: RawHead = r.f32s::<RAW_LEN>();
    let previous = (!r.rest().is_empty()).then(|| r.f32s::<3>());
    decode_select_plan(&config, &state, &raw, previous, flags);
}
