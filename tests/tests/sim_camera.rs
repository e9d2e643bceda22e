//! The simulated camera produces what the core's network contract expects, in generated worlds
//! and in the shipped map file (`tests/data/maps/grove.ply`, written by trimesh).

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

#[test]
fn the_shipped_map_is_read_and_seen() {
    use yopo_host::world::map::{load, MapOptions};
    use yopo_host::world::{GOAL, SWITCH_GOAL};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/maps/grove.ply");
    let ply = yopo_host::world::ply::load(&path).unwrap();
    assert_eq!((ply.points.len(), ply.faces.len()), (2756, 5328));
    assert!(ply.faces.iter().all(|f| f.len() == 3));
    let world = load(&path, &MapOptions::default(), &[START, GOAL, SWITCH_GOAL]).unwrap();
    assert!(!world.primitives().is_empty());
    // The protocol's points are free, as the map's script promises.
    for q in [START, GOAL, SWITCH_GOAL] {
        assert!(world.sdf(q) >= 2.0, "{q}: {}", world.sdf(q));
    }
    // Something of the map is in view from the start, and something (a trunk, at the latest the
    // first wall at x = 8 m) is in the way, beyond the 2.5 m kept clear around the start.
    let cam = DepthCamera::upstream();
    let raw = cam.render(&world, START, glam::Quat::IDENTITY);
    let hits = raw
        .millimetres
        .iter()
        .filter(|&&mm| mm > 0 && mm < 15_000)
        .count();
    assert!(
        hits * 10 > raw.millimetres.len(),
        "{hits} returns under 15 m"
    );
    let wall = world.raycast(START, glam::Vec3::X, 30.0).unwrap();
    assert!((2.5..8.0).contains(&wall), "{wall}");
}
