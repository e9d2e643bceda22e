//! How two plans of the same recorded frame are compared (int8 core planner against the float
//! reference, in `yopo replay`), and the short texts the replay table prints.
//!
//! * **int8**: the core planner ([`yopo_core::planner::Planner`]): the recorded frame goes
//!   through the core's preprocessing (nearest resampling to 160x96, clip, normalise,
//!   quantize, hole filling), the int8 network and the decode/MINCO/selection half, in one
//!   caller-owned arena, exactly as on the flight computer.
//! * **float**: the host float reference ([`crate::model::float_ref::FloatModel`]) on the same
//!   preprocessing kept in `f32` ([`yopo_core::preprocess::preprocess_f32`]), decoded by the
//!   same [`yopo_core::plan::plan_from_head`].
//!
//! Both keep their own previous plan (top-k continuity), as two vehicles would.

use yopo_core::plan::{Plan, NO_ANCHOR};

/// Anchor index as text (`-` for none).
pub fn anchor_text(p: &Plan) -> String {
    if p.anchor == NO_ANCHOR {
        "-".into()
    } else {
        p.anchor.to_string()
    }
}

/// End point of the plan's trajectory, body frame at plan time, m.
pub fn tail_point(p: &Plan) -> [f32; 3] {
    p.sample(p.trajectory.duration()).0.p
}

/// How far two plans are apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanDiff {
    pub same_anchor: bool,
    /// Largest distance between the two trajectories at 11 equally spaced times over the
    /// shorter duration, m.
    pub max_waypoint_m: f32,
    /// Distance between the end points, m.
    pub tail_m: f32,
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Compares two plans of the same frame.
pub fn compare(a: &Plan, b: &Plan) -> PlanDiff {
    let t_end = a.trajectory.duration().min(b.trajectory.duration());
    let max_waypoint_m = (0..=10)
        .map(|i| {
            let t = t_end * i as f32 / 10.0;
            dist(a.sample(t).0.p, b.sample(t).0.p)
        })
        .fold(0.0, f32::max);
    PlanDiff {
        same_anchor: a.anchor == b.anchor,
        max_waypoint_m,
        tail_m: dist(tail_point(a), tail_point(b)),
    }
}

/// Agreement of the float reference and the int8 planner over a replay.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Agreement {
    pub frames: usize,
    pub same_anchor: usize,
    pub sum_waypoint_m: f64,
    pub max_waypoint_m: f32,
    pub sum_tail_m: f64,
}

impl Agreement {
    pub fn add(&mut self, d: &PlanDiff) {
        self.frames += 1;
        self.same_anchor += usize::from(d.same_anchor);
        self.sum_waypoint_m += f64::from(d.max_waypoint_m);
        self.max_waypoint_m = self.max_waypoint_m.max(d.max_waypoint_m);
        self.sum_tail_m += f64::from(d.tail_m);
    }

    /// Fraction of frames where both chose the same anchor.
    pub fn same_anchor_fraction(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.same_anchor as f64 / self.frames as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::{repo_path, Arch};
    use crate::model::calib::{synthetic_samples, Method};
    use crate::model::float_ref::FloatModel;
    use crate::recording::tiff::read_depth_tiff;
    use crate::recording::{Depth, RecordedFrame};
    use crate::sim::planners::{FloatPlanner, Int8Planner};
    use yopo_core::config::PlannerConfig;
    use yopo_core::observe::State;

    /// Both planners plan a real PCL frame (640x480 16UC1) and the same frame as 32FC1; the
    /// int8 planner is deterministic; a plan compared with itself differs by nothing.
    #[test]
    fn planners_run_on_real_frames() {
        let arch = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
        let params = crate::model::init::random_params(&arch, 1, &synthetic_samples(0, 4)).unwrap();
        let float = FloatModel::new(&arch, &params).unwrap();
        let cal = crate::model::quantize::calibrate(
            &float,
            &synthetic_samples(0, 4),
            Method::Minmax,
            0.01,
            false,
        )
        .unwrap();
        let blob = crate::model::quantize::quantize(&float, &cal).unwrap().blob;
        let config = PlannerConfig::at_speed(6.0);
        let dir = repo_path("tests/data/pcl");
        assert!(dir.is_dir(), "{} missing", dir.display());
        let f = read_depth_tiff(dir.join("frame_20121214T142255.814212_depth.tiff")).unwrap();
        let Depth::Mono16Mm(mm) = &f.depth else {
            panic!()
        };
        let metric = RecordedFrame {
            depth: Depth::Float32M(crate::recording::write::mm_to_m(mm)),
            ..f.clone()
        };
        let state = State {
            vel: [1.0, 0.0, 0.0],
            acc: [0.0; 3],
            goal: [10.0, 0.0, 0.0],
        };
        let (a, b) = (f.core_frame().unwrap(), metric.core_frame().unwrap());
        let mut p1 = Int8Planner::new(&blob, config).unwrap();
        let mut p2 = Int8Planner::new(&blob, config).unwrap();
        let x = p1.plan(&a.frame(), &state).unwrap();
        assert_eq!(x, p2.plan(&a.frame(), &state).unwrap());
        // 16UC1 mm and 32FC1 m of the same frame preprocess to the same network input.
        let mut p3 = Int8Planner::new(&blob, config).unwrap();
        assert_eq!(x, p3.plan(&b.frame(), &state).unwrap());
        let mut fp = FloatPlanner::new(&float, config);
        let y = fp.plan(&a.frame(), &state).unwrap();
        assert!(y.trajectory.duration() > 0.0 && x.trajectory.duration() > 0.0);
        let same = compare(&x, &x);
        assert!(same.same_anchor && same.max_waypoint_m == 0.0 && same.tail_m == 0.0);
        let d = compare(&x, &y);
        assert!(d.max_waypoint_m.is_finite() && d.tail_m.is_finite());
        let mut ag = Agreement::default();
        ag.add(&same);
        ag.add(&d);
        assert_eq!(ag.frames, 2);
        assert!(ag.same_anchor >= 1);
    }
}
