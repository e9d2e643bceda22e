//! The two learned planners of the host, shared by `yopo replay` and `yopo sim`.
//!
//! * [`Int8Planner`]: the core planner ([`yopo_core::planner::Planner`]): the depth frame goes
//!   through the core's preprocessing (reprojection into the network's 160x96 camera, clip,
//!   normalise, quantize, hole filling), the int8 network and the decode/MINCO/selection half, in one
//!   caller-owned arena, exactly as on the flight computer.
//! * [`FloatPlanner`]: the host float reference ([`crate::model::float_ref::FloatModel`]) on the same
//!   preprocessing kept in `f32` ([`yopo_core::preprocess::preprocess_f32`]), decoded by the
//!   same [`yopo_core::plan::plan_from_head`].
//!
//! Both keep their own previous plan (top-k continuity), as two vehicles would, and both fly
//! in the simulator through [`crate::sim::planner::Planner`]: they see only what the firmware
//! sees (the camera's raw depth frame and the body-frame velocity, acceleration and goal).
//!
//! The models come from files ([`load_blob`], [`FloatModel::load`]) or from deterministic
//! random weights ([`random_models`]: the `init` and `quantize` code
//! paths of `yopo replay --random-weights`). Random-weight plans mean nothing as flight; they
//! exercise the whole pipeline and the float vs int8 agreement.

use anyhow::Context;
use std::path::Path;
use yopo_core::blob::Model;
use yopo_core::camera::{Camera, Reprojection};
use yopo_core::config::{PlannerConfig, HEAD_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, N_ANCHORS};
use yopo_core::memory::{MemoryConfig, ObstacleMemory, Pose as MemoryPose};
use yopo_core::observe::{observation_map, State};
use yopo_core::plan::{plan_and_admission, plan_from_head, plan_with_veto, Plan, PlanFlags};
use yopo_core::planner::Planner;
use yopo_core::preprocess::{
    preprocess_f32, preprocess_with_f32, DepthFrame, PreprocessConfig, Resample,
};
use yopo_core::recovery::{Recovery, RecoveryConfig};

use crate::model::arch::Arch;
use crate::model::float_ref::FloatModel;
use crate::sim::planner::PlannerInput;
use crate::world::camera::{CoreFrame, SIM_ENCODING};

/// The float reference with its own previous plan.
pub struct FloatPlanner<'m> {
    model: &'m FloatModel,
    config: PlannerConfig,
    preprocess: PreprocessConfig,
    reprojection: Option<Reprojection>,
    previous: Option<Plan>,
    depth: Vec<f32>,
    sim: SimAdapter,
    recovery: Option<Recovery>,
    memory: Option<ObstacleMemory>,
}

impl<'m> FloatPlanner<'m> {
    pub fn new(model: &'m FloatModel, config: PlannerConfig) -> Self {
        FloatPlanner {
            model,
            preprocess: PreprocessConfig::from_planner(&config),
            reprojection: None,
            config,
            previous: None,
            depth: vec![0.0; INPUT_HEIGHT * INPUT_WIDTH],
            sim: SimAdapter::new("float"),
            recovery: None,
            memory: None,
        }
    }

    /// Runs the dead-end recovery ([`yopo_core::recovery`]) around the planner in the
    /// simulator, as the firmware does; `None` flies the bare planner.
    pub fn with_recovery(mut self, config: Option<RecoveryConfig>) -> anyhow::Result<Self> {
        self.recovery = recovery(config, &self.config)?;
        Ok(self)
    }

    /// Keeps an obstacle memory ([`yopo_core::memory`]) in the simulator's estimated pose;
    /// `None` plans without.
    pub fn with_memory(mut self, config: Option<MemoryConfig>) -> anyhow::Result<Self> {
        self.memory = memory(config)?;
        Ok(self)
    }

    /// Plans on frames of `camera`, sampled by `resample` (as [`Int8Planner::with_camera`]);
    /// `None` keeps upstream's resize.
    pub fn with_camera(
        mut self,
        camera: Option<&Camera>,
        resample: Resample,
    ) -> anyhow::Result<Self> {
        if let Some(camera) = camera {
            let r = Reprojection::new(camera).map_err(|e| anyhow::anyhow!("{e}"))?;
            self.reprojection = Some(r);
            self.preprocess.resample = resample;
        }
        Ok(self)
    }

    /// Plans from one frame.
    pub fn plan(&mut self, frame: &DepthFrame<'_>, state: &State) -> anyhow::Result<Plan> {
        self.plan_with_admission(frame, state, None).map(|(p, _)| p)
    }

    /// Forgets the previous plan, the recovery's and the obstacle memory.
    pub fn reset(&mut self) {
        self.previous = None;
        if let Some(r) = self.recovery.as_mut() {
            r.reset();
        }
        if let Some(m) = self.memory.as_mut() {
            m.reset();
        }
    }
}

/// The int8 core planner with its arena.
pub struct Int8Planner<'b> {
    planner: Planner<'b>,
    arena: Vec<u8>,
    sim: SimAdapter,
    recovery: Option<Recovery>,
    memory: Option<ObstacleMemory>,
}

impl<'b> Int8Planner<'b> {
    /// A core planner over the blob's model.
    pub fn new(blob: &'b [u8], config: PlannerConfig) -> anyhow::Result<Self> {
        let model = Model::from_bytes(blob).map_err(|e| anyhow::anyhow!("model blob: {e:?}"))?;
        let planner = Planner::new(config, model).map_err(|e| anyhow::anyhow!("planner: {e}"))?;
        let arena = vec![0u8; planner.arena_bytes()];
        Ok(Int8Planner {
            planner,
            arena,
            sim: SimAdapter::new("int8"),
            recovery: None,
            memory: None,
        })
    }

    /// Runs the dead-end recovery ([`yopo_core::recovery`]) around the planner in the
    /// simulator, as the firmware does; `None` flies the bare planner.
    pub fn with_recovery(mut self, config: Option<RecoveryConfig>) -> anyhow::Result<Self> {
        self.recovery = recovery(config, self.planner.config())?;
        Ok(self)
    }

    /// Keeps an obstacle memory ([`yopo_core::memory`]) in the simulator's estimated pose, as
    /// [`Planner::plan_remembering`]; `None` plans without.
    pub fn with_memory(mut self, config: Option<MemoryConfig>) -> anyhow::Result<Self> {
        self.memory = memory(config)?;
        Ok(self)
    }

    /// Whether it keeps an obstacle memory ([`Int8Planner::with_memory`]); a co-processor
    /// beside it then gets the estimated pose in its states.
    pub fn remembers(&self) -> bool {
        self.memory.is_some()
    }

    /// Plans on frames of `camera` (the core's [`Planner::set_camera`]), sampled by
    /// `resample`; `None` keeps upstream's resize.
    pub fn with_camera(
        mut self,
        camera: Option<&Camera>,
        resample: Resample,
    ) -> anyhow::Result<Self> {
        if let Some(camera) = camera {
            self.planner
                .set_camera(camera)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            self.planner.set_preprocess(PreprocessConfig {
                resample,
                ..PreprocessConfig::from_planner(self.planner.config())
            });
        }
        Ok(self)
    }

    /// Arena bytes the planner uses.
    pub fn arena_bytes(&self) -> usize {
        self.arena.len()
    }

    /// The model's boot self-test ([`Planner::self_test`]) in the planner's arena.
    pub fn self_test(&mut self) -> Result<(), yopo_core::self_test::SelfTestError> {
        self.planner.self_test(&mut self.arena)
    }

    /// Plans from one frame.
    pub fn plan(&mut self, frame: &DepthFrame<'_>, state: &State) -> anyhow::Result<Plan> {
        self.plan_with_admission(frame, state, None).map(|(p, _)| p)
    }

    /// Forgets the previous plan, the recovery's and the obstacle memory.
    pub fn reset(&mut self) {
        self.planner.reset();
        if let Some(r) = self.recovery.as_mut() {
            r.reset();
        }
        if let Some(m) = self.memory.as_mut() {
            m.reset();
        }
    }
}

fn memory(config: Option<MemoryConfig>) -> anyhow::Result<Option<ObstacleMemory>> {
    config
        .map(|c| ObstacleMemory::new(c).map_err(|e| anyhow::anyhow!("{e}")))
        .transpose()
}

fn recovery(
    config: Option<RecoveryConfig>,
    planner: &PlannerConfig,
) -> anyhow::Result<Option<Recovery>> {
    config
        .map(|c| Recovery::new(c, planner).map_err(|e| anyhow::anyhow!("{e}")))
        .transpose()
}

/// A host planner that can run the dead-end recovery around itself, as the co-processor
/// image does ([`Int8Planner::with_recovery`], [`FloatPlanner::with_recovery`]), and keep an
/// obstacle memory ([`Int8Planner::with_memory`]).
pub trait RecoveringPlanner {
    /// The planner's configuration.
    fn planner_config(&self) -> PlannerConfig;
    /// Where its recovery is kept (`None`: it plans bare).
    fn recovery_slot(&mut self) -> &mut Option<Recovery>;
    /// Plans from one frame, with the selection's admission mask; `pose` (the estimate at the
    /// state's time, µs) feeds the obstacle memory when the planner keeps one.
    fn plan_with_admission(
        &mut self,
        frame: &DepthFrame<'_>,
        state: &State,
        pose: Option<(&MemoryPose, u64)>,
    ) -> anyhow::Result<(Plan, u16)>;

    /// Plans from one frame through the recovery, when it has one, at `now_us` (the state's
    /// time): the state is steered, planned from, and the plan passed through the recovery.
    fn plan_at(
        &mut self,
        now_us: u64,
        frame: &DepthFrame<'_>,
        state: &State,
    ) -> anyhow::Result<Plan> {
        self.plan_posed(now_us, frame, state, None)
    }

    /// [`RecoveringPlanner::plan_at`] with the estimated pose for the obstacle memory.
    fn plan_posed(
        &mut self,
        now_us: u64,
        frame: &DepthFrame<'_>,
        state: &State,
        pose: Option<&MemoryPose>,
    ) -> anyhow::Result<Plan> {
        let config = self.planner_config();
        let pose = pose.map(|p| (p, now_us));
        let Some(mut recovery) = self.recovery_slot().take() else {
            return self.plan_with_admission(frame, state, pose).map(|(p, _)| p);
        };
        let out = self
            .plan_with_admission(frame, &recovery.steer(state), pose)
            .map(|(p, admitted)| recovery.update(now_us, &config, state, &p, admitted));
        *self.recovery_slot() = Some(recovery);
        out
    }
}

impl RecoveringPlanner for Int8Planner<'_> {
    fn planner_config(&self) -> PlannerConfig {
        *self.planner.config()
    }
    fn recovery_slot(&mut self) -> &mut Option<Recovery> {
        &mut self.recovery
    }
    fn plan_with_admission(
        &mut self,
        frame: &DepthFrame<'_>,
        state: &State,
        pose: Option<(&MemoryPose, u64)>,
    ) -> anyhow::Result<(Plan, u16)> {
        match (self.memory.as_mut(), pose) {
            (Some(memory), Some((pose, now_us))) => {
                self.planner
                    .plan_remembering(&mut self.arena, frame, state, memory, pose, now_us)
            }
            _ => self.planner.plan(&mut self.arena, frame, state),
        }
        .map(|r| (r.plan, r.admitted))
        .map_err(|e| anyhow::anyhow!("{e}"))
    }
}

impl RecoveringPlanner for FloatPlanner<'_> {
    fn planner_config(&self) -> PlannerConfig {
        self.config
    }
    fn recovery_slot(&mut self) -> &mut Option<Recovery> {
        &mut self.recovery
    }
    fn plan_with_admission(
        &mut self,
        frame: &DepthFrame<'_>,
        state: &State,
        pose: Option<(&MemoryPose, u64)>,
    ) -> anyhow::Result<(Plan, u16)> {
        let stats = match &self.reprojection {
            Some(r) => preprocess_with_f32(frame, r, &self.preprocess, &mut self.depth),
            None => preprocess_f32(frame, &self.preprocess, &mut self.depth),
        }
        .map_err(|e| anyhow::anyhow!("preprocessing: {e}"))?;
        let obs = observation_map(&self.config, state)
            .map_err(|e| anyhow::anyhow!("observation map: {e:?}"))?;
        let memory = match (self.memory.as_mut(), pose) {
            (Some(m), Some((pose, now_us))) => {
                m.remember_normalised(now_us, pose, &self.depth, self.config.max_depth)
                    .and_then(|_| m.gather(now_us, pose, &self.config))
                    .map_err(|e| anyhow::anyhow!("obstacle memory: {e}"))?;
                Some(&*m)
            }
            _ => None,
        };
        let head: [f32; N_ANCHORS * HEAD_CHANNELS] = self.model.forward(&self.depth, &obs)?;
        let flags = PlanFlags {
            degraded_input: stats.degraded,
            ..PlanFlags::default()
        };
        let previous = self.previous.as_ref();
        let (plan, admitted) = match memory {
            Some(m) => {
                let (plan, admitted, _) =
                    plan_with_veto(&self.config, state, &head, previous, flags, |t| m.clear(t));
                (plan, admitted)
            }
            None => plan_and_admission(&self.config, state, &head, previous, flags),
        };
        self.previous = Some(plan);
        Ok((plan, admitted))
    }
}

/// What the simulator side of a learned planner keeps: its name and the errors it met.
struct SimAdapter {
    name: &'static str,
    errors: u32,
}

impl SimAdapter {
    fn new(name: &'static str) -> Self {
        SimAdapter { name, errors: 0 }
    }

    /// The plan of a frame that could not be planned (the camera frame was refused or the
    /// state cannot be observed): every candidate invalid, so a stop from the current state
    /// (flagged `braking` + `all_invalid`, or `state_invalid`).
    fn failed(&mut self, config: &PlannerConfig, state: &State, e: &anyhow::Error) -> Plan {
        failed_plan(self.name, &mut self.errors, config, state, e)
    }
}

/// The plan of a frame that could not be planned: every candidate invalid, so a stop from
/// the current state (flagged `braking` + `all_invalid`, or `state_invalid`). The first error
/// of `name`'s planner is printed; `errors` counts them.
pub(crate) fn failed_plan(
    name: &str,
    errors: &mut u32,
    config: &PlannerConfig,
    state: &State,
    e: &anyhow::Error,
) -> Plan {
    if *errors == 0 {
        eprintln!("{name} planner: {e:#} (braking; further errors not shown)");
    }
    *errors += 1;
    let head = [f32::NAN; N_ANCHORS * HEAD_CHANNELS];
    plan_from_head(config, state, &head, None, PlanFlags::default())
}

/// The core's state of a simulator input (body frame at frame time).
pub(crate) fn sim_state(input: &PlannerInput<'_>) -> State {
    State {
        vel: input.vel,
        acc: input.acc,
        goal: input.goal,
    }
}

/// The estimated pose of a simulator input, for the obstacle memory.
pub(crate) fn sim_pose(input: &PlannerInput<'_>) -> MemoryPose {
    let q = input.estimate.attitude;
    MemoryPose {
        position: input.estimate.position.to_array(),
        attitude: yopo_core::memory::Quaternion::new(q.w, q.x, q.y, q.z),
    }
}

/// The state's time of a simulator input on the co-processor clock (µs): what the firmware
/// reads from the state's timestamp.
pub(crate) fn sim_time_us(input: &PlannerInput<'_>) -> u64 {
    (f64::from(input.time) * 1e6).round() as u64
}

/// The camera frame of a simulator input, packed for the core.
pub(crate) fn sim_frame(input: &PlannerInput<'_>) -> anyhow::Result<CoreFrame> {
    let depth = input
        .depth
        .context("the simulator gave no depth frame (needs_depth is true)")?;
    CoreFrame::from_raw(depth, SIM_ENCODING)
}

impl crate::sim::planner::Planner for Int8Planner<'_> {
    fn name(&self) -> &str {
        self.sim.name
    }
    fn needs_depth(&self) -> bool {
        true
    }
    fn reset(&mut self) {
        Int8Planner::reset(self);
    }
    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
        let state = sim_state(input);
        let now_us = sim_time_us(input);
        let pose = sim_pose(input);
        match sim_frame(input)
            .and_then(|f| self.plan_posed(now_us, &f.frame(), &state, Some(&pose)))
        {
            Ok(p) => p,
            Err(e) => {
                let config = *self.planner.config();
                self.sim.failed(&config, &state, &e)
            }
        }
    }
}

impl crate::sim::planner::Planner for FloatPlanner<'_> {
    fn name(&self) -> &str {
        self.sim.name
    }
    fn needs_depth(&self) -> bool {
        true
    }
    fn reset(&mut self) {
        FloatPlanner::reset(self);
    }
    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
        let state = sim_state(input);
        let now_us = sim_time_us(input);
        let pose = sim_pose(input);
        match sim_frame(input)
            .and_then(|f| self.plan_posed(now_us, &f.frame(), &state, Some(&pose)))
        {
            Ok(p) => p,
            Err(e) => {
                let config = self.config;
                self.sim.failed(&config, &state, &e)
            }
        }
    }
}

/// Reads an int8 model blob (from `yopo quantize`).
pub fn load_blob(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

/// Both models of `arch` from deterministic random (untrained) weights: the float model
/// (`init::random_params`, normalised on 8 synthetic frames) and its int8 blob (min-max
/// calibrated on 32 synthetic frames). Says so on stderr.
pub fn random_models(arch: &Arch, seed: u64) -> anyhow::Result<(Vec<u8>, FloatModel)> {
    let samples = crate::model::calib::synthetic_samples(0, 8);
    let params = crate::model::init::random_params(arch, seed, &samples)?;
    let float = FloatModel::new(arch, &params)?;
    let calib = crate::model::calib::synthetic_samples(0, 32);
    let cal = crate::model::quantize::calibrate(
        &float,
        &calib,
        crate::model::calib::Method::Minmax,
        0.01,
        true,
    )?;
    let q = crate::model::quantize::quantize(&float, &cal)?;
    eprintln!(
        "{}: random weights (seed {seed}), calibrated on {} synthetic frames, blob {} bytes",
        arch.name,
        calib.len(),
        q.blob.len()
    );
    Ok((q.blob, float))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::repo_path;
    use crate::sim::episode::{fly, EpisodeLog, EpisodeSpec, GoalSchedule, SimParams};
    use crate::sim::metrics::Outcome;
    use crate::sim::planner::{Planner as SimPlanner, Pose};
    use crate::world::camera::DepthCamera;
    use crate::world::camera::RawDepth;
    use crate::world::{MazeKind, Primitive, World, WorldParams, GOAL, START};
    use glam::{Mat3, Vec3};
    use yopo_core::preprocess::DepthEncoding;

    /// Flies `planner` for at most 0.6 s towards a wall 8 m ahead (a sparse world), counting the plans.
    fn short_flight(planner: &mut dyn SimPlanner) -> (EpisodeLog, u32) {
        let wall = Primitive::Box {
            center: Vec3::new(8.0, 3.0, 4.0),
            half: Vec3::new(0.2, 2.0, 4.0),
            rot: Mat3::IDENTITY,
        };
        let world = World::from_primitives(WorldParams::new(MazeKind::Walls, 0), vec![wall]);
        let spec = EpisodeSpec {
            start: START,
            start_yaw: 0.0,
            goals: GoalSchedule {
                first: GOAL,
                switch: None,
            },
            timeout: 0.6,
            seed: 0,
        };
        let camera = DepthCamera::upstream();
        let plans = std::cell::Cell::new(0u32);
        let render = |w: &World, pose: Pose, _frame: u64| {
            plans.set(plans.get() + 1);
            camera.render(w, pose.position, pose.attitude)
        };
        let log = fly(&world, planner, &spec, &SimParams::default(), Some(&render));
        (log, plans.get())
    }

    fn well_formed(log: &EpisodeLog, frames: u32) {
        let m = &log.metrics;
        // One rendered frame per plan, at the 30 Hz depth rate until the episode ended
        // (untrained weights may fly into the ground before the timeout).
        assert_eq!(m.frames, frames);
        let expected = m.flight_time * 30.0;
        assert!(
            (frames as f32 - expected).abs() <= 2.0 && frames > 0,
            "{m:?}"
        );
        assert!(m.outcome == Outcome::Timeout || m.outcome == Outcome::Collided);
        assert!(m.planner_us_mean > 0.0 && m.planner_us_max >= m.planner_us_mean);
        assert!(m.path_length.is_finite() && m.min_clearance.is_finite());
        assert!(log.path.iter().flatten().all(|x| x.is_finite()));
        assert!(m.braking_frames <= m.frames);
    }

    /// The int8 core planner and the float reference fly a short episode on a random-weight
    /// compact model through the simulator's interface: a plan every frame, well-formed
    /// results, and the int8 flight reproduces bit for bit.
    #[test]
    fn learned_planners_fly_through_the_simulator() {
        let arch = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
        let (blob, float) = random_models(&arch, 1).unwrap();
        let config = PlannerConfig::at_speed(3.0);
        let mut a = Int8Planner::new(&blob, config).unwrap();
        assert!(a.needs_depth());
        let (log_a, frames_a) = short_flight(&mut a);
        well_formed(&log_a, frames_a);
        assert_eq!(a.sim.errors, 0);
        // Same planner object again (reset per episode) and a fresh one: identical flights.
        let (log_b, _) = short_flight(&mut a);
        let mut c = Int8Planner::new(&blob, config).unwrap();
        let (log_c, _) = short_flight(&mut c);
        assert_eq!(log_a.path, log_b.path);
        assert_eq!(log_a.path, log_c.path);
        assert_eq!(log_a.metrics.outcome, log_c.metrics.outcome);
        assert_eq!(log_a.metrics.braking_frames, log_c.metrics.braking_frames);

        let mut f = FloatPlanner::new(&float, config);
        assert_eq!((f.name(), a.name()), ("float", "int8"));
        let (log_f, frames_f) = short_flight(&mut f);
        well_formed(&log_f, frames_f);
        assert_eq!(f.sim.errors, 0);
    }

    /// The simulator camera packs to a core frame in both encodings.
    #[test]
    fn camera_frames_pack_for_the_core() {
        let d = RawDepth {
            width: 2,
            height: 1,
            metres: vec![1.5, f32::INFINITY],
            millimetres: vec![1500, 0],
        };
        let mm = CoreFrame::from_raw(&d, DepthEncoding::Mono16Mm).unwrap();
        let f = mm.frame();
        assert_eq!((f.width, f.height, f.step), (2, 1, 4));
        assert_eq!(f.data, &[0xdc, 0x05, 0, 0]);
        let m = CoreFrame::from_raw(&d, DepthEncoding::Float32M).unwrap();
        assert_eq!(m.frame().step, 8);
        assert_eq!(&m.frame().data[..4], &1.5f32.to_le_bytes());
    }
}
