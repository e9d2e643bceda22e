//! Target `memory`: a stream of poses, depth images and trajectories through the obstacle
//! memory ([`yopo_core::memory::ObstacleMemory`]).
//!
//! Input layout (little-endian; missing bytes read as zero):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | configuration: even: the default; odd: every field of the default scaled by `b / 32` (`6 x u8` follow: `keep_s`, `range_m`, `every_s`, `radius_m`, `horizon_s`, `step_s`); validated |
//! | 9 | the image's quantization: scale (`f32`), zero point (`i8`), `max_depth` (`f32`, m) |
//! | then, until the input ends, steps of 66 bytes: | |
//! | 4 | clock step (`i32`, µs; negative steps go back) |
//! | 28 | pose: position (`3 x f32`, m) and attitude quaternion `w, x, y, z` (`4 x f32`), any value |
//! | 2 | depth image: a seed and a level; pixels are `level` plus a pseudo-random spread from the seed |
//! | 32 | trajectory: head velocity, inner waypoint (`3 x f32` each), tail position (`2 x f32`, z = 0 m) |
//!
//! Steps are capped at [`MAX_STEPS`]. Invariants: the configuration is refused with a typed
//! error or accepted; a pose is refused (`BadPose`) exactly when it has a non-finite component or
//! a squared quaternion norm below `1e-6` or not finite, and then nothing changes; a frame adds at most
//! [`CELLS`] points; the ring never holds more than [`MEMORY_POINTS`], the gathered list never
//! more than [`NEAR_POINTS`]; an empty list clears every trajectory; the same calls on a copy
//! give the same answers.
use crate::bytes::{Reader, Writer};
use yopo_core::config::PlannerConfig;
use yopo_core::memory::{
    MemoryConfig, MemoryError, ObstacleMemory, Pose, Quaternion, CELLS, MEMORY_POINTS, NEAR_POINTS,
};
use yopo_core::minco::{Pva, Trajectory};
use yopo_core::nn::graph::QuantParams;
use yopo_core::preprocess::INPUT_PIXELS;

/// Most steps one input runs.
pub const MAX_STEPS: usize = 200;

fn config(r: &mut Reader<'_>) -> MemoryConfig {
    let mut c = MemoryConfig::DEFAULT;
    if r.u8() & 1 == 1 {
        for f in [
            &mut c.keep_s,
            &mut c.range_m,
            &mut c.every_s,
            &mut c.radius_m,
            &mut c.horizon_s,
            &mut c.step_s,
        ] {
            *f *= f32::from(r.u8()) / 32.0;
        }
    }
    c
}

fn image(seed: u8, level: u8) -> Vec<i8> {
    let mut x = u32::from(seed).wrapping_mul(0x9E37_79B9) | 1;
    (0..INPUT_PIXELS)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (level as i8).wrapping_add((x >> 28) as i8)
        })
        .collect()
}

/// Runs the target on one input (panics when an invariant breaks).
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let config = config(&mut r);
    let quant = QuantParams {
        scale: r.f32(),
        zero_point: r.u8() as i8,
    };
    let max_depth = r.f32();
    let planner = PlannerConfig::UPSTREAM;
    let mut memory = match ObstacleMemory::new(config) {
        Ok(m) => m,
        Err(e) => {
            assert_eq!(config.validate(), Err(e));
            assert!(matches!(e, MemoryError::OutOfRange(_)));
            return;
        }
    };
    let mut now = 0u64;
    for _ in 0..MAX_STEPS {
        if r.rest().is_empty() {
            break;
        }
        now = now.saturating_add_signed(i64::from(r.u32() as i32));
        let [px, py, pz, w, x, y, z] = r.f32s::<7>();
        let pose = Pose {
            position: [px, py, pz],
            attitude: Quaternion::new(w, x, y, z),
        };
        let depth = image(r.u8(), r.u8());
        let [vx, vy, vz, ix, iy, iz, tx, ty] = r.f32s::<8>();
        // The link's normalisation decides: finite, squared norm finite and not too small.
        let n2 = Quaternion::new(w, x, y, z).norm();
        let good = [px, py, pz, w, x, y, z].iter().all(|v| v.is_finite())
            && n2.is_finite()
            && n2 >= yopo_core::link::convert::MIN_QUATERNION_NORM_SQ;
        let before = (memory.len(), memory.near().len());
        let twin = memory.clone();
        match memory.remember(now, &pose, &depth, quant, max_depth) {
            Ok(added) => {
                assert!(good, "{pose:?} accepted");
                assert!(added <= CELLS);
            }
            Err(e) => {
                assert_eq!(e, MemoryError::BadPose);
                assert!(!good, "{pose:?} refused");
                assert_eq!((memory.len(), memory.near().len()), before);
            }
        }
        assert!(memory.len() <= MEMORY_POINTS);
        match memory.gather(now, &pose, &planner) {
            Ok(n) => {
                assert!(good);
                assert_eq!(n, memory.near().len());
                assert!(n <= NEAR_POINTS);
            }
            Err(e) => assert_eq!(e, MemoryError::BadPose),
        }
        let head = Pva {
            p: [0.0; 3],
            v: [vx, vy, vz],
            a: [0.0; 3],
        };
        let tail = Pva::at_rest([tx, ty, 0.0]);
        if let Ok(t) = Trajectory::solve(&head, [ix, iy, iz], &tail, [1.0, 1.0]) {
            let clear = memory.clear(&t);
            if memory.near().is_empty() {
                assert!(clear);
            }
            // Deterministic: the copy taken before this step answers the same.
            let mut again = twin;
            let _ = again.remember(now, &pose, &depth, quant, max_depth);
            let _ = again.gather(now, &pose, &planner);
            assert_eq!(again.clear(&t), clear);
            assert_eq!(again.near(), memory.near());
        }
    }
}

/// One seed step: clock step (µs), position (m), yaw (rad), depth seed and level, head
/// velocity (m/s), inner waypoint (m), tail position (m).
pub type SeedStep = (i32, [f32; 3], f32, [u8; 2], [f32; 3], [f32; 3], [f32; 2]);

/// Encodes a seed input: the default configuration, a unit quantization over 20 m, and
/// `steps`.
pub fn input(steps: &[SeedStep]) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0).f32s(&[1.0 / 255.0]).u8(0x80).f32s(&[20.0]);
    for &(dt, p, yaw, [seed, level], v, inner, tail) in steps {
        let (s, c) = (0.5 * yaw).sin_cos();
        w.u32(dt as u32)
            .f32s(&p)
            .f32s(&[c, 0.0, 0.0, s])
            .u8(seed)
            .u8(level)
            .f32s(&v)
            .f32s(&inner)
            .f32s(&tail);
    }
    w.bytes
}
