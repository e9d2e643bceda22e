//! End-to-end comparison of two raw head outputs (float reference vs int8) through the
//! planner's own decode, selection and MINCO (`yopo_core::{decode, select, plan}`).

use yopo_core::config::PlannerConfig;
use yopo_core::decode::{decode_all, RawHead};
use yopo_core::minco::Pva;
use yopo_core::observe::State;
use yopo_core::plan::candidate_trajectory;
use yopo_core::select::select;

use crate::model::calib::Sample;

/// One frame's comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameComparison {
    /// Selected anchor with the float head (`None`: no valid candidate).
    pub float_anchor: Option<u8>,
    /// Selected anchor with the int8 head.
    pub int8_anchor: Option<u8>,
    /// Braking (no admitted candidate) with the float / int8 head.
    pub brake: [bool; 2],
    /// Mean over the 15 candidates of |inner waypoint difference| (m).
    pub inner_mean: f32,
    /// Max over the 15 candidates of |inner waypoint difference| (m).
    pub inner_max: f32,
    /// Mean over the 15 candidates of |tail position difference| (m).
    pub tail_mean: f32,
    /// Max |position difference| (m) between the float and int8 trajectories of the
    /// float-selected anchor, each sampled at the same fractions of its own duration (path
    /// difference; durations differ too).
    pub traj_max: f32,
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Decodes both heads for the sample's state and compares them.
pub fn compare(s: &Sample, float: &RawHead, int8: &RawHead) -> FrameComparison {
    let cfg = PlannerConfig::UPSTREAM;
    let [vel, acc, goal] = s.state;
    let state = State { vel, acc, goal };
    let cf = decode_all(&cfg, float);
    let cq = decode_all(&cfg, int8);
    let sf = select(&cfg, &cf, None);
    let sq = select(&cfg, &cq, None);
    let inner: Vec<f32> = cf
        .iter()
        .zip(&cq)
        .map(|(a, b)| dist(a.inner, b.inner))
        .collect();
    let tail: Vec<f32> = cf
        .iter()
        .zip(&cq)
        .map(|(a, b)| dist(a.tail_pos, b.tail_pos))
        .collect();
    let head = Pva {
        p: [0.0; 3],
        v: state.vel,
        a: state.acc,
    };
    let traj_max = sf
        .index
        .and_then(|k| {
            let tf = candidate_trajectory(&head, &cf[k as usize]).ok()?;
            let tq = candidate_trajectory(&head, &cq[k as usize]).ok()?;
            let t_end = tf.duration().min(tq.duration());
            Some(
                (0..=50)
                    .map(|i| t_end * i as f32 / 50.0)
                    .map(|t| dist(tf.position(t), tq.position(t)))
                    .fold(0.0, f32::max),
            )
        })
        .unwrap_or(f32::NAN);
    FrameComparison {
        float_anchor: sf.index,
        int8_anchor: sq.index,
        brake: [sf.brake, sq.brake],
        inner_mean: inner.iter().sum::<f32>() / inner.len() as f32,
        inner_max: inner.iter().copied().fold(0.0, f32::max),
        tail_mean: tail.iter().sum::<f32>() / tail.len() as f32,
        traj_max,
    }
}

/// Prints the agreement over frames.
pub fn print_summary(frames: &[FrameComparison]) {
    let n = frames.len().max(1) as f32;
    let agree = frames
        .iter()
        .filter(|f| f.float_anchor == f.int8_anchor)
        .count();
    let brake = frames.iter().filter(|f| f.brake[0] == f.brake[1]).count();
    let braking = frames.iter().filter(|f| f.brake[0]).count();
    let mean = |g: fn(&FrameComparison) -> f32| {
        frames.iter().map(g).filter(|v| v.is_finite()).sum::<f32>() / n
    };
    let max = |g: fn(&FrameComparison) -> f32| {
        frames
            .iter()
            .map(g)
            .filter(|v| v.is_finite())
            .fold(0.0, f32::max)
    };
    println!(
        "selected anchor agrees on {agree}/{} frames; braking flag agrees on {brake}/{} (float brakes on {braking})",
        frames.len(),
        frames.len()
    );
    println!(
        "decoded waypoints, int8 vs float (all 15 candidates): inner mean {:.3} m (max {:.3} m), tail mean {:.3} m",
        mean(|f| f.inner_mean),
        max(|f| f.inner_max),
        mean(|f| f.tail_mean)
    );
    println!(
        "path of the float-selected anchor (same duration fractions): max position difference mean {:.3} m, worst {:.3} m",
        mean(|f| f.traj_max),
        max(|f| f.traj_max)
    );
}
