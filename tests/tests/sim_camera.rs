//! The simulated camera produces what the core's network contract expects.

use yopo_core::config::{PlannerConfig, INPUT_HEIGHT, INPUT_WIDTH};
use yopo_core::preprocess::{DepthEncoding, PreprocessConfig};
use yopo_host::world::camera::DepthCamera;
use yopo_host::world::{MazeKind, World, WorldParams, START};

#[test]
fn network_frame_matches_the_core_input_contract() {
    let cfg = PlannerConfig::UPSTREAM;
    let cam = DepthCamera::upstream();
    // The camera's range is the planner's depth normalisation.
    assert_eq!(cam.max_depth, cfg.max_depth);
    for kind in MazeKind::ALL {
        let world = World::generate(&WorldParams::new(kind, 1));
        let raw = cam.render(&world, START, glam::Quat::IDENTITY);
        let pre = PreprocessConfig::from_planner(&cfg);
        let net = raw.network_frame(DepthEncoding::Float32M, &pre).unwrap();
        let net16 = raw.network_frame(DepthEncoding::Mono16Mm, &pre).unwrap();
        assert_eq!(net.len(), INPUT_HEIGHT * INPUT_WIDTH);
        assert!(net.iter().all(|v| (0.0..=1.0).contains(v)), "{kind}");
        // Something near and something far in every world.
        assert!(
            net.iter().any(|&v| v < 0.5) && net.iter().any(|&v| v > 0.5),
            "{kind}"
        );
        // The 16UC1 path differs by at most the millimetre rounding (no return is filled the
        // same way in both encodings, except where 16UC1 cannot tell far from invalid).
        let close = net
            .iter()
            .zip(&net16)
            .filter(|(a, b)| (*a - *b).abs() <= 0.0005 / cfg.max_depth + 1e-6)
            .count();
        assert!(
            close * 10 >= net.len() * 9,
            "{kind}: {close} of {} agree",
            net.len()
        );
    }
}
