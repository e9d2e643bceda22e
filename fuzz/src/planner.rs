//! Target `planner`: the whole planner, frame and state in, plan out. It plans with a lean
//! seeded network of the full contract (`nn::synth::lean_model`, 3.3 M MACs): the planner's
//! paths do not depend on the weights, and the shipped network (38.6 M MACs, covered bit for
//! bit by the golden tests) would spend ten times as long per execution in its convolutions.
//! `YOPO_FUZZ_SHIPPED_MODEL=1` plans with the shipped `weights/compact.blob` instead.
//!
//! Input layout: the configuration selector of [`crate::head`], the state (`9 x f32`), then a
//! frame as [`crate::preprocess`] reads it (geometry, flags, optional stride, pixel bytes).
//!
//! Invariants:
//! - the planner answers `Ok` exactly when the configuration validates, the camera (if the
//!   frame names one) is accepted as `Reprojection::new` accepts it, preprocessing accepts the
//!   frame ([`crate::preprocess::expected_error_of`]) and the state can be observed; otherwise
//!   the error names the stage that refused;
//! - a plan is what decoding its own head output gives ([`crate::invariants`], all of them),
//!   with `degraded_input` from the frame's statistics; the head is finite;
//! - planning the same frame again gives the same head bit for bit, and the plan of that head
//!   with the first plan as the previous one (top-k continuity);
//! - an arena one byte short is [`PlannerError::ArenaTooSmall`].
use crate::bytes::{Reader, Writer};
use crate::head::{read_config, read_state, write_state};
use crate::invariants::{decode_select_plan, plan_bytes};
use crate::preprocess::{expected_error_of, read_frame, write_frame};
use std::sync::OnceLock;
use yopo_core::blob::Model;
use yopo_core::camera::Reprojection;
use yopo_core::nn::synth::{lean_model, TINY_WEIGHTS_BYTES};
use yopo_core::observe::{observation_map, State};
use yopo_core::plan::{PlanFlags, NO_ANCHOR};
use yopo_core::planner::{Planner, PlannerError};
use yopo_core::preprocess::{DepthEncoding, PreprocessConfig};

/// The shipped int8 model.
pub static BLOB: &[u8] = include_bytes!("../../weights/compact.blob");

/// The model the target plans with (see the module documentation).
pub fn model() -> &'static Model<'static> {
    static LEAN: OnceLock<Vec<u8>> = OnceLock::new();
    static MODEL: OnceLock<Model<'static>> = OnceLock::new();
    MODEL.get_or_init(|| {
        if std::env::var_os("YOPO_FUZZ_SHIPPED_MODEL").is_some_and(|v| v != "0") {
            return Model::from_bytes(BLOB).expect("the shipped blob validates");
        }
        let bytes = LEAN.get_or_init(|| {
            let mut weights = vec![0u8; TINY_WEIGHTS_BYTES];
            let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
            let n = lean_model(1, &mut weights, &mut blob).expect("the lean model builds");
            blob.truncate(n);
            blob
        });
        Model::from_bytes(bytes).expect("the lean model validates")
    })
}

/// An input of this target: upstream configuration, `state`, a frame of a supported size.
pub fn input(state: &State, size: u8, encoding: DepthEncoding, pixels: &[u8]) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0);
    write_state(&mut w, state);
    write_frame(&mut w, size, encoding, false, pixels);
    w.bytes
}

/// An input of this target with a bounded camera (`crate::preprocess::read_camera` fields)
/// and a `16UC1` frame tiled from `pixels`.
pub fn camera_input(
    state: &State,
    size: (u16, u16),
    fields: [u8; 6],
    min_depth: bool,
    pixels: &[u8],
) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0);
    write_state(&mut w, state);
    w.u8(6);
    crate::preprocess::write_camera(&mut w, size.0, size.1, fields, min_depth);
    w.u8(4).raw(pixels);
    w.bytes
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let config = read_config(&mut r);
    let state = read_state(&mut r);
    let owned = read_frame(&mut r);
    let frame = owned.view();
    let model = model().clone();

    let mut planner = match Planner::new(config, model) {
        Ok(p) => p,
        Err(e) => {
            assert!(
                config.validate().is_err(),
                "valid configuration refused: {e:?}"
            );
            assert!(matches!(e, PlannerError::Config(_)), "{e:?}");
            return;
        }
    };
    assert!(config.validate().is_ok(), "invalid configuration accepted");
    let mut pre = PreprocessConfig::from_planner(&config);
    if let Some((camera, resample)) = owned.camera {
        pre.resample = resample;
        planner = match planner.with_camera(&camera) {
            Ok(p) => p.with_preprocess(pre),
            Err(e) => {
                let want = Reprojection::new(&camera).err().map(PlannerError::Camera);
                assert_eq!(Some(e), want, "camera refused by the planner only");
                return;
            }
        };
    }
    let need = planner.arena_bytes();
    let mut arena = vec![0u8; need];
    let short = planner.plan(&mut arena[..need - 1], &frame, &state);
    assert_eq!(
        short.err(),
        Some(PlannerError::ArenaTooSmall {
            need,
            have: need - 1
        })
    );

    let sized = owned.camera.is_none();
    let expected = match expected_error_of(&frame, &pre, planner.model().depth_quant(), sized) {
        Some(e) => Some(PlannerError::Preprocess(e)),
        None => observation_map(&config, &state)
            .err()
            .map(PlannerError::Observe),
    };
    let first = planner.plan(&mut arena, &frame, &state);
    let first = match (first, expected) {
        (Err(e), Some(x)) => {
            assert_eq!(e, x);
            return;
        }
        (Ok(_), Some(x)) => panic!("accepted, but expected {x:?}"),
        (Err(e), None) => panic!("refused a valid frame and state: {e:?}"),
        (Ok(report), None) => report,
    };
    assert!(first.head.iter().all(|v| v.is_finite()), "non-finite head");
    let stats = first.depth.expect("plan reports the depth statistics");
    let flags = PlanFlags {
        degraded_input: stats.degraded,
        ..PlanFlags::default()
    };
    let expect = decode_select_plan(&config, &state, &first.head, None, flags);
    assert_eq!(
        plan_bytes(&first.plan),
        plan_bytes(&expect),
        "plan != decode of its head"
    );

    let second = planner
        .plan(&mut arena, &frame, &state)
        .expect("the same frame and state again");
    let bits = |h: &[f32]| h.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&first.head),
        bits(&second.head),
        "network not deterministic"
    );
    let previous = (first.plan.anchor != NO_ANCHOR).then(|| first.plan.inner());
    let expect = decode_select_plan(&config, &state, &second.head, previous, flags);
    assert_eq!(
        plan_bytes(&second.plan),
        plan_bytes(&expect),
        "continuity plan differs"
    );
}
