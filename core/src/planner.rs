//! The planner API: one depth frame and the state in, one [`Plan`] out, in fixed memory.
//!
//! ```text
//! DepthFrame --preprocess--> i8 96x160 --Model::run--> head f32 3x5x35 --plan_from_head--> Plan
//! State -----observation_map--> obs 3x5x9 --^
//! ```
//!
//! All working memory is one caller-owned arena: the first [`DEPTH_BYTES`] bytes hold the
//! quantized depth image, the rest is the model's activation arena
//! ([`Model::arena_bytes`]). [`Planner::arena_bytes`] states the total. The planner keeps the
//! previous plan for top-k continuity ([`PlannerConfig::topk`]).
//!
//! Structural problems (unsupported frame, short arena, non-finite state, invalid
//! configuration) are typed errors; a frame that is mostly invalid still plans, with
//! [`PlanFlags::degraded_input`] set, and the decoding half sets `braking` when no candidate is
//! admitted (see [`crate::plan`]).

use crate::blob::Model;
use crate::camera::{Camera, CameraError, Reprojection};
use crate::config::{ConfigError, PlannerConfig, HEAD_CHANNELS, N_ANCHORS};
use crate::memory::{MemoryError, ObstacleMemory, Pose};
use crate::nn::exec::{Kernels, RunError};
use crate::observe::{observation_map, ObserveError, State};
use crate::plan::{plan_and_admission, plan_with_veto, Plan, PlanFlags};
use crate::preprocess::{
    DepthFrame, DepthStats, PreprocessConfig, PreprocessError, Preprocessor, INPUT_PIXELS,
};
use crate::self_test::SelfTestError;

/// Arena bytes reserved for the quantized depth image (96 x 160, 4-aligned).
pub const DEPTH_BYTES: usize = INPUT_PIXELS.next_multiple_of(4);

/// A stage boundary reported by [`Planner::plan_staged`]: the hook is called with each stage
/// just before it starts, and with [`Stage::Done`] after the last one, so a firmware can read a
/// cycle or instruction counter per stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Depth frame to the quantized 96 x 160 input: sampling through the camera's tables,
    /// validity, conversion ([`crate::preprocess`]).
    Preprocess,
    /// Hole filling of the quantized input (the second half of [`crate::preprocess`]).
    HoleFill,
    /// Observation map and the network ([`Model::run`]).
    Backbone,
    /// Decode, MINCO, scoring and selection ([`crate::plan::plan_from_head`]).
    Decode,
    /// After the last stage.
    Done,
}

/// Why no plan was made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlannerError {
    /// The planner configuration does not validate.
    Config(ConfigError),
    /// The depth frame was rejected.
    Preprocess(PreprocessError),
    /// The state cannot be observed (non-finite or out of range).
    Observe(ObserveError),
    /// The caller's arena is smaller than [`Planner::arena_bytes`].
    ArenaTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        have: usize,
    },
    /// The network failed (cannot happen for a validated model and a large enough arena).
    Run(RunError),
    /// The camera was rejected.
    Camera(CameraError),
    /// The obstacle memory refused the pose.
    Memory(MemoryError),
}

impl core::fmt::Display for PlannerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlannerError::Config(e) => write!(f, "planner configuration rejected: {e}"),
            PlannerError::Preprocess(e) => write!(f, "cannot plan on this frame: {e}"),
            PlannerError::Observe(e) => write!(f, "cannot plan from this state: {e}"),
            PlannerError::ArenaTooSmall { need, have } => {
                write!(f, "planner arena too small: need {need} bytes, have {have}")
            }
            PlannerError::Run(e) => write!(f, "the network failed: {e}"),
            PlannerError::Camera(e) => write!(f, "cannot plan with this camera: {e}"),
            PlannerError::Memory(e) => write!(f, "cannot remember this frame: {e}"),
        }
    }
}

impl core::error::Error for PlannerError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            PlannerError::Config(e) => Some(e),
            PlannerError::Preprocess(e) => Some(e),
            PlannerError::Observe(e) => Some(e),
            PlannerError::ArenaTooSmall { .. } => None,
            PlannerError::Run(e) => Some(e),
            PlannerError::Camera(e) => Some(e),
            PlannerError::Memory(e) => Some(e),
        }
    }
}

/// One planning step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanReport {
    /// The plan for the flight controller (body FLU frame at plan time).
    pub plan: Plan,
    /// What preprocessing found in the frame (`None` for [`Planner::plan_input`]).
    pub depth: Option<DepthStats>,
    /// The raw head output the plan was decoded from (HWC, `k * 35 + ch`).
    pub head: [f32; N_ANCHORS * HEAD_CHANNELS],
    /// Bit `k` set when candidate `k`'s corridor was admitted ([`crate::select`]); what the
    /// dead-end recovery ([`crate::recovery`]) reads as free and blocked directions; less the
    /// candidates the obstacle memory refused.
    pub admitted: u16,
    /// Bit `k` set when candidate `k` was admitted but its trajectory passed a remembered
    /// obstacle ([`Planner::plan_remembering`]; always 0 otherwise).
    pub refused: u16,
}

/// The int8 YOPO-MINCO planner over a validated model.
///
/// Frames are reprojected through the camera given to [`Planner::with_camera`]; without one,
/// every frame must be one of [`crate::preprocess::SUPPORTED_SIZES`] and is resized as
/// upstream does (the reprojection is rebuilt when the frame size changes). The
/// [`Preprocessor`] with its tables is built at configuration and kept.
#[derive(Clone, Debug)]
pub struct Planner<'a> {
    config: PlannerConfig,
    model: Model<'a>,
    previous: Option<Plan>,
    preprocess: PreprocessConfig,
    /// The preprocessor of the last frame's camera; `Err` holds why the preprocessing
    /// parameters were refused (reported at the next plan).
    preprocessor: Result<Preprocessor, PreprocessError>,
    camera: Option<Camera>,
}

impl<'a> Planner<'a> {
    /// A planner with `config` (validated) and the upstream preprocessing at its `max_depth`.
    pub fn new(config: PlannerConfig, model: Model<'a>) -> Result<Self, PlannerError> {
        config.validate().map_err(PlannerError::Config)?;
        let preprocess = PreprocessConfig::from_planner(&config);
        let first = Reprojection::upstream_resize(160, 90).ok_or(PlannerError::Preprocess(
            PreprocessError::UnsupportedSize {
                width: 160,
                height: 90,
            },
        ))?;
        Ok(Planner {
            preprocessor: Preprocessor::new(first, preprocess, model.depth_quant()),
            preprocess,
            config,
            model,
            previous: None,
            camera: None,
        })
    }

    /// Plans on frames of `camera` (validated, tables built once); frames of another size are
    /// rejected with [`PreprocessError::FrameSizeMismatch`].
    pub fn with_camera(mut self, camera: &Camera) -> Result<Self, PlannerError> {
        self.set_camera(camera)?;
        Ok(self)
    }

    /// [`Planner::with_camera`] in place (the planner is not moved: it is several KiB); on an
    /// error the planner keeps its camera.
    pub fn set_camera(&mut self, camera: &Camera) -> Result<(), PlannerError> {
        let reprojection = Reprojection::new(camera).map_err(PlannerError::Camera)?;
        self.camera = Some(*camera);
        self.preprocessor =
            Preprocessor::new(reprojection, self.preprocess, self.model.depth_quant());
        Ok(())
    }

    /// The configured camera (`None`: frames are resized as upstream does).
    pub fn camera(&self) -> Option<&Camera> {
        self.camera.as_ref()
    }

    /// Replaces the preprocessing parameters (checked here; a refusal is reported by the
    /// next plan).
    pub fn with_preprocess(mut self, preprocess: PreprocessConfig) -> Self {
        self.set_preprocess(preprocess);
        self
    }

    /// [`Planner::with_preprocess`] in place.
    pub fn set_preprocess(&mut self, preprocess: PreprocessConfig) {
        self.preprocess = preprocess;
        let reprojection = match &self.preprocessor {
            Ok(p) => Some(*p.reprojection()),
            Err(_) => match &self.camera {
                Some(c) => Reprojection::new(c).ok(),
                None => Reprojection::upstream_resize(160, 90),
            },
        };
        self.preprocessor = reprojection
            .ok_or(PreprocessError::BadConfig)
            .and_then(|r| Preprocessor::new(r, preprocess, self.model.depth_quant()));
    }

    /// The preprocessor for `frame`: the configured camera's, or upstream's resize for the
    /// frame's size (rebuilt when the size changes; out of line, so that rebuilding's stack is
    /// not part of every plan's frame).
    #[inline(never)]
    fn preprocessor_for(&mut self, frame: &DepthFrame<'_>) -> Result<&Preprocessor, PlannerError> {
        let pre = self
            .preprocessor
            .as_mut()
            .map_err(|e| PlannerError::Preprocess(*e))?;
        let cam = pre.reprojection().camera();
        if self.camera.is_none() && (cam.width, cam.height) != (frame.width, frame.height) {
            let r = Reprojection::upstream_resize(frame.width, frame.height).ok_or(
                PlannerError::Preprocess(PreprocessError::UnsupportedSize {
                    width: frame.width,
                    height: frame.height,
                }),
            )?;
            *pre = pre.with_reprojection(r);
        }
        Ok(pre)
    }

    /// Arena bytes [`Planner::plan`] needs: [`DEPTH_BYTES`] plus the model's arena (at most
    /// [`crate::nn::arena::MAX_ARENA_BYTES`], so the sum fits a 32-bit `usize`; saturating
    /// regardless, which a real arena can never satisfy).
    pub fn arena_bytes(&self) -> usize {
        DEPTH_BYTES.saturating_add(self.model.arena_bytes())
    }

    /// The model.
    pub fn model(&self) -> &Model<'a> {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The previous plan (used for top-k continuity).
    pub fn previous(&self) -> Option<&Plan> {
        self.previous.as_ref()
    }

    /// Forgets the previous plan.
    pub fn reset(&mut self) {
        self.previous = None;
    }

    fn split<'b>(&self, arena: &'b mut [u8]) -> Result<(&'b mut [u8], &'b mut [u8]), PlannerError> {
        let need = self.arena_bytes();
        let have = arena.len();
        if have < need {
            return Err(PlannerError::ArenaTooSmall { need, have });
        }
        arena
            .split_at_mut_checked(DEPTH_BYTES)
            .ok_or(PlannerError::ArenaTooSmall { need, have })
    }

    /// Runs the model's boot self-test ([`Model::self_test`], fast kernels) in the planner's
    /// arena (at least [`Planner::arena_bytes`]; its depth part is the scratch). Costs one
    /// inference; does not change the previous plan.
    pub fn self_test(&self, arena: &mut [u8]) -> Result<(), SelfTestError> {
        let have = arena.len();
        let (depth_bytes, model_arena) = self.split(arena).map_err(|_| {
            SelfTestError::Run(RunError::ArenaTooSmall {
                need: self.arena_bytes(),
                have,
            })
        })?;
        let depth: &mut [i8] = bytemuck::must_cast_slice_mut(depth_bytes);
        let depth =
            depth
                .get_mut(..INPUT_PIXELS)
                .ok_or(SelfTestError::Run(RunError::DepthLength {
                    expected: INPUT_PIXELS,
                    found: 0,
                }))?;
        self.model.self_test(Kernels::Fast, model_arena, depth)
    }

    /// Preprocesses `frame`, runs the network and decodes the plan for `state`.
    pub fn plan(
        &mut self,
        arena: &mut [u8],
        frame: &DepthFrame<'_>,
        state: &State,
    ) -> Result<PlanReport, PlannerError> {
        self.plan_staged(arena, frame, state, |_| {})
    }

    /// [`Planner::plan`], calling `on_stage` at every [`Stage`] boundary (not on errors).
    pub fn plan_staged(
        &mut self,
        arena: &mut [u8],
        frame: &DepthFrame<'_>,
        state: &State,
        on_stage: impl FnMut(Stage),
    ) -> Result<PlanReport, PlannerError> {
        self.plan_staged_remembering(arena, frame, state, None, on_stage)
    }

    /// [`Planner::plan`] with the obstacle memory ([`crate::memory`]): the preprocessed frame
    /// is remembered as seen from `pose` (the estimate at the state's time, `now_us`), and a
    /// candidate whose trajectory passes a remembered obstacle the camera no longer sees is
    /// refused ([`crate::plan::plan_with_veto`], [`PlanReport::refused`]).
    pub fn plan_remembering(
        &mut self,
        arena: &mut [u8],
        frame: &DepthFrame<'_>,
        state: &State,
        memory: &mut ObstacleMemory,
        pose: &Pose,
        now_us: u64,
    ) -> Result<PlanReport, PlannerError> {
        self.plan_staged_remembering(arena, frame, state, Some((memory, pose, now_us)), |_| {})
    }

    /// The general form of [`Planner::plan_staged`] and [`Planner::plan_remembering`]: with
    /// the obstacle memory, the pose and the state's time (µs) when `memory` is `Some`,
    /// without it otherwise; `on_stage` is called at every [`Stage`] boundary (the memory's
    /// `remember` and `gather` count to [`Stage::HoleFill`], its veto to [`Stage::Decode`]).
    pub fn plan_staged_remembering(
        &mut self,
        arena: &mut [u8],
        frame: &DepthFrame<'_>,
        state: &State,
        memory: Option<(&mut ObstacleMemory, &Pose, u64)>,
        mut on_stage: impl FnMut(Stage),
    ) -> Result<PlanReport, PlannerError> {
        on_stage(Stage::Preprocess);
        let (depth_bytes, model_arena) = self.split(arena)?;
        let depth: &mut [i8] = bytemuck::must_cast_slice_mut(depth_bytes);
        let depth = depth
            .get_mut(..INPUT_PIXELS)
            .ok_or(PlannerError::Preprocess(PreprocessError::OutputLength {
                found: 0,
            }))?;
        let stats = self
            .preprocessor_for(frame)?
            .run_staged(frame, depth, || on_stage(Stage::HoleFill))
            .map_err(PlannerError::Preprocess)?;
        let flags = PlanFlags {
            degraded_input: stats.degraded,
            ..PlanFlags::default()
        };
        let memory = match memory {
            Some((memory, pose, now_us)) => {
                memory
                    .remember(
                        now_us,
                        pose,
                        depth,
                        self.model.depth_quant(),
                        self.config.max_depth,
                    )
                    .and_then(|_| memory.gather(now_us, pose, &self.config))
                    .map_err(PlannerError::Memory)?;
                Some(&*memory)
            }
            None => None,
        };
        let mut report =
            self.plan_quantized(model_arena, depth, state, flags, memory, &mut on_stage)?;
        report.depth = Some(stats);
        Ok(report)
    }

    /// Runs the network on an already quantized depth image (`Model::depth_quant`, 96 x 160)
    /// and decodes the plan; `flags_in` is passed through (e.g. `degraded_input`). Needs only
    /// [`Model::arena_bytes`] of arena.
    pub fn plan_input(
        &mut self,
        arena: &mut [u8],
        depth_q: &[i8],
        state: &State,
        flags_in: PlanFlags,
    ) -> Result<PlanReport, PlannerError> {
        self.plan_quantized(arena, depth_q, state, flags_in, None, &mut |_| {})
    }

    fn plan_quantized(
        &mut self,
        model_arena: &mut [u8],
        depth_q: &[i8],
        state: &State,
        flags_in: PlanFlags,
        memory: Option<&ObstacleMemory>,
        on_stage: &mut impl FnMut(Stage),
    ) -> Result<PlanReport, PlannerError> {
        on_stage(Stage::Backbone);
        let obs = observation_map(&self.config, state).map_err(PlannerError::Observe)?;
        let mut head = [0f32; N_ANCHORS * HEAD_CHANNELS];
        self.model
            .run(model_arena, depth_q, &obs, &mut head)
            .map_err(|e| match e {
                RunError::ArenaTooSmall { need, have } => PlannerError::ArenaTooSmall {
                    need: need.saturating_add(DEPTH_BYTES),
                    have: have.saturating_add(DEPTH_BYTES),
                },
                other => PlannerError::Run(other),
            })?;
        on_stage(Stage::Decode);
        let previous = self.previous.as_ref();
        let (plan, admitted, refused) = match memory {
            Some(m) => plan_with_veto(&self.config, state, &head, previous, flags_in, |t| {
                m.clear(t)
            }),
            None => {
                let (plan, admitted) =
                    plan_and_admission(&self.config, state, &head, previous, flags_in);
                (plan, admitted, 0)
            }
        };
        self.previous = Some(plan);
        on_stage(Stage::Done);
        Ok(PlanReport {
            plan,
            depth: None,
            head,
            admitted,
            refused,
        })
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
    use crate::plan::{plan_from_head, NO_ANCHOR};
    use crate::preprocess::{preprocess, DepthEncoding};
    use std::vec;
    use std::vec::Vec;

    fn blob() -> Vec<u8> {
        let mut w = vec![0u8; TINY_WEIGHTS_BYTES];
        let mut b = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
        let n = tiny_model(11, 1, &mut w, &mut b).unwrap();
        b.truncate(n);
        b
    }

    /// A 160 x 90 simulator-style frame: a wall at 8 m with a near column on the left.
    fn frame_data(hole_fraction: f32) -> Vec<u8> {
        let mut rng = fastrand::Rng::with_seed(5);
        let mut v = Vec::new();
        for _y in 0..90 {
            for x in 0..160u32 {
                let mm: u16 = if rng.f32() < hole_fraction {
                    0
                } else if (30..50).contains(&x) {
                    1500
                } else {
                    8000 + 10 * x as u16
                };
                v.extend_from_slice(&mm.to_le_bytes());
            }
        }
        v
    }

    fn frame(data: &[u8]) -> DepthFrame<'_> {
        DepthFrame {
            width: 160,
            height: 90,
            encoding: DepthEncoding::Mono16Mm,
            step: 0,
            big_endian: false,
            data,
        }
    }

    const STATE: State = State {
        vel: [3.0, 0.2, 0.0],
        acc: [0.1, 0.0, 0.0],
        goal: [25.0, -3.0, 1.0],
    };

    /// The stage boundaries of one plan, in order.
    const EVERY_STAGE: [Stage; 5] = [
        Stage::Preprocess,
        Stage::HoleFill,
        Stage::Backbone,
        Stage::Decode,
        Stage::Done,
    ];

    #[test]
    fn remembering_plans_as_plain_planning_until_a_point_is_out_of_view() {
        use crate::memory::{MemoryConfig, MemoryError, ObstacleMemory, Pose, Quaternion};
        let blob = blob();
        let model = Model::from_bytes(&blob).unwrap();
        let mut plain = Planner::new(PlannerConfig::UPSTREAM, model.clone()).unwrap();
        let mut remembering = Planner::new(PlannerConfig::UPSTREAM, model).unwrap();
        let mut arena = vec![0u8; plain.arena_bytes()];
        let data = frame_data(0.0);
        let mut memory = ObstacleMemory::new(MemoryConfig::DEFAULT).unwrap();
        let pose = Pose {
            position: [0.0, 0.0, 1.0],
            attitude: Quaternion::IDENTITY,
        };
        let a = plain.plan(&mut arena, &frame(&data), &STATE).unwrap();
        let b = remembering
            .plan_remembering(&mut arena, &frame(&data), &STATE, &mut memory, &pose, 0)
            .unwrap();
        // The near column (1.5 m) was remembered; all of it is in view: nothing refused.
        assert!(!memory.is_empty());
        assert_eq!(b.refused, 0);
        assert_eq!((a.plan, a.admitted), (b.plan, b.admitted));
        let bad = Pose {
            attitude: Quaternion::new(0.0, 0.0, 0.0, 0.0),
            ..pose
        };
        assert_eq!(
            remembering.plan_remembering(&mut arena, &frame(&data), &STATE, &mut memory, &bad, 1),
            Err(PlannerError::Memory(MemoryError::BadPose))
        );
        // The staged form, as the co-processor image calls it: the same plans, every stage
        // boundary in order, and the memory's work inside the preprocessing span.
        let mut staged =
            Planner::new(PlannerConfig::UPSTREAM, Model::from_bytes(&blob).unwrap()).unwrap();
        let mut again = ObstacleMemory::new(MemoryConfig::DEFAULT).unwrap();
        let mut stages = std::vec::Vec::new();
        let c = staged
            .plan_staged_remembering(
                &mut arena,
                &frame(&data),
                &STATE,
                Some((&mut again, &pose, 0)),
                |s| stages.push(s),
            )
            .unwrap();
        assert_eq!(
            (c.plan, c.admitted, c.refused),
            (b.plan, b.admitted, b.refused)
        );
        assert_eq!(again.len(), memory.len());
        assert_eq!(stages, EVERY_STAGE);
        staged.reset();
        let d = staged
            .plan_staged_remembering(&mut arena, &frame(&data), &STATE, None, |_| {})
            .unwrap();
        assert_eq!((d.plan, d.admitted, d.refused), (a.plan, a.admitted, 0));
    }

    #[test]
    fn end_to_end_plan_in_fixed_memory() {
        let blob = blob();
        let model = Model::from_bytes(&blob).unwrap();
        let mut planner = Planner::new(PlannerConfig::UPSTREAM, model.clone()).unwrap();
        let mut arena = vec![0u8; planner.arena_bytes()];
        let data = frame_data(0.02);
        let report = planner.plan(&mut arena, &frame(&data), &STATE).unwrap();
        let stats = report.depth.unwrap();
        assert!(stats.invalid_pixels > 0 && !stats.degraded);
        assert!(!report.plan.flags.degraded_input);
        assert!(report.plan.anchor < 15 || report.plan.anchor == NO_ANCHOR);
        assert!(report.plan.duration() > 0.0);
        let (start, _) = report.plan.sample(0.0);
        assert_eq!(start.p, [0.0; 3]);
        // The same head as running the stages by hand.
        let mut depth = vec![0i8; INPUT_PIXELS];
        preprocess(
            &frame(&data),
            &PreprocessConfig::UPSTREAM,
            model.depth_quant(),
            &mut depth,
        )
        .unwrap();
        let obs = observation_map(&PlannerConfig::UPSTREAM, &STATE).unwrap();
        let mut head = [0f32; 525];
        let mut arena2 = vec![0u8; model.arena_bytes()];
        model.run(&mut arena2, &depth, &obs, &mut head).unwrap();
        assert_eq!(head.map(f32::to_bits), report.head.map(f32::to_bits));
        assert_eq!(
            report.plan,
            plan_from_head(
                &PlannerConfig::UPSTREAM,
                &STATE,
                &head,
                None,
                PlanFlags::default()
            )
        );
        // Deterministic, and the previous plan is kept.
        let mut again = Planner::new(PlannerConfig::UPSTREAM, model).unwrap();
        let r2 = again.plan(&mut arena, &frame(&data), &STATE).unwrap();
        assert_eq!(r2.plan, report.plan);
        assert_eq!(again.previous(), Some(&r2.plan));
        // The staged entry point reports the stages in order and plans the same.
        let mut stages = Vec::new();
        let mut staged =
            Planner::new(PlannerConfig::UPSTREAM, Model::from_bytes(&blob).unwrap()).unwrap();
        let r3 = staged
            .plan_staged(&mut arena, &frame(&data), &STATE, |s| stages.push(s))
            .unwrap();
        assert_eq!(r3, report);
        assert_eq!(stages, EVERY_STAGE);
    }

    #[test]
    fn degraded_frames_still_plan_with_the_flag() {
        // Memory footprint of the planner state (reported in docs/ENGINE.md).
        std::eprintln!(
            "size_of Model {} Planner {} PlanReport {}",
            core::mem::size_of::<Model<'static>>(),
            core::mem::size_of::<Planner<'static>>(),
            core::mem::size_of::<PlanReport>()
        );
        assert_eq!(
            DepthEncoding::from_ros("16UC1"),
            Some(DepthEncoding::Mono16Mm)
        );
        assert_eq!(
            DepthEncoding::from_ros("32FC1"),
            Some(DepthEncoding::Float32M)
        );
        assert_eq!(DepthEncoding::from_ros("bgr8"), None);
        let blob = blob();
        let mut planner =
            Planner::new(PlannerConfig::UPSTREAM, Model::from_bytes(&blob).unwrap()).unwrap();
        let mut arena = vec![0u8; planner.arena_bytes()];
        let data = frame_data(0.8);
        let report = planner.plan(&mut arena, &frame(&data), &STATE).unwrap();
        assert!(report.depth.unwrap().degraded);
        assert!(report.plan.flags.degraded_input);
    }

    #[test]
    fn a_configured_camera_plans_its_frames_and_refuses_others() {
        use crate::camera::{CameraError, CameraField, Intrinsics};
        let blob = blob();
        let model = Model::from_bytes(&blob).unwrap();
        let camera = Camera::new(
            424,
            240,
            Intrinsics {
                fx: 223.0,
                fy: 223.0,
                cx: 212.3,
                cy: 118.9,
            },
        );
        let mut planner = Planner::new(PlannerConfig::UPSTREAM, model.clone())
            .unwrap()
            .with_camera(&camera)
            .unwrap();
        assert_eq!(planner.camera(), Some(&camera));
        let mut arena = vec![0u8; planner.arena_bytes()];
        let data: Vec<u8> = (0..424 * 240)
            .flat_map(|i| (3000u16 + (i % 424) as u16).to_le_bytes())
            .collect();
        let big = DepthFrame {
            width: 424,
            height: 240,
            data: &data,
            ..frame(&data)
        };
        let report = planner.plan(&mut arena, &big, &STATE).unwrap();
        let stats = report.depth.unwrap();
        // 87 deg of the network's 90: a few columns and rows out of view, filled, not degraded.
        assert!(stats.out_of_view_pixels > 0 && !stats.degraded, "{stats:?}");
        let small = frame_data(0.0);
        assert!(matches!(
            planner.plan(&mut arena, &frame(&small), &STATE),
            Err(PlannerError::Preprocess(
                PreprocessError::FrameSizeMismatch { .. }
            ))
        ));
        // A refused camera is a typed error naming the field; the planner keeps its camera.
        let mut bad = camera;
        bad.intrinsics.fy = f32::NAN;
        assert_eq!(
            planner.set_camera(&bad),
            Err(PlannerError::Camera(CameraError::NotFinite {
                field: CameraField::Fy
            }))
        );
        assert_eq!(planner.camera(), Some(&camera));
        assert!(planner.plan(&mut arena, &big, &STATE).is_ok());
    }

    #[test]
    fn errors_are_typed() {
        let blob = blob();
        let model = Model::from_bytes(&blob).unwrap();
        let mut bad_cfg = PlannerConfig::UPSTREAM;
        bad_cfg.topk = 0;
        assert!(matches!(
            Planner::new(bad_cfg, model.clone()),
            Err(PlannerError::Config(_))
        ));
        let mut planner = Planner::new(PlannerConfig::UPSTREAM, model).unwrap();
        let need = planner.arena_bytes();
        let data = frame_data(0.0);
        let mut small = vec![0u8; need - 1];
        assert_eq!(
            planner.plan(&mut small, &frame(&data), &STATE),
            Err(PlannerError::ArenaTooSmall {
                need,
                have: need - 1
            })
        );
        let mut arena = vec![0u8; need];
        let mut f = frame(&data);
        f.height = 100;
        assert!(matches!(
            planner.plan(&mut arena, &f, &STATE),
            Err(PlannerError::Preprocess(
                PreprocessError::UnsupportedSize { .. }
            ))
        ));
        let nan = State {
            vel: [f32::NAN, 0.0, 0.0],
            ..STATE
        };
        assert!(matches!(
            planner.plan(&mut arena, &frame(&data), &nan),
            Err(PlannerError::Observe(_))
        ));
        // plan_input needs only the model arena.
        let depth = vec![0i8; INPUT_PIXELS];
        let model_need = planner.model().arena_bytes();
        let mut model_arena = vec![0u8; model_need];
        planner
            .plan_input(&mut model_arena, &depth, &STATE, PlanFlags::default())
            .unwrap();
        assert!(matches!(
            planner.plan_input(&mut model_arena[1..], &depth, &STATE, PlanFlags::default()),
            Err(PlannerError::ArenaTooSmall { .. })
        ));
    }
}
