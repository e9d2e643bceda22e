//! The shipped model's card metadata (`weights/compact.card.json`) lists every world seed the
//! model has seen, computed from how it was made rather than typed: the worlds of its training
//! datasets (`yopo dataset` master seeds 0, 1 and 3, eight worlds each; docs/TRAINING.md) and the
//! suites its stages and calibration were chosen on (world seeds 0-9). `yopo sim` reads it and
//! refuses to report a suite over any of them.
//!
//! Regenerate after a training run: `UPDATE_CARD=1 cargo test -p yopo-tests --test model_card`.

use std::collections::BTreeSet;

use yopo_host::model::arch::repo_path;
use yopo_host::sim::split::{check_report_seeds, is_eval_seed, ModelSeeds, EVAL_SEEDS};
use yopo_host::train::data::DatasetConfig;

/// `(master seed, worlds)` of each training stage's dataset.
const TRAINING_DATA: [(u64, usize); 3] = [(0, 8), (1, 8), (3, 8)];
/// World seeds of the suites used to choose stages and calibrations.
const SELECTION_SEEDS: std::ops::Range<u64> = 0..10;

fn expected() -> ModelSeeds {
    let train_world_seeds: BTreeSet<u64> = TRAINING_DATA
        .iter()
        .flat_map(|&(seed, worlds)| DatasetConfig::new(seed, worlds, 1).world_seeds())
        .collect();
    ModelSeeds {
        model: "compact".into(),
        train_world_seeds,
        selection_world_seeds: SELECTION_SEEDS.collect(),
    }
}

#[test]
fn the_shipped_card_lists_what_the_model_has_seen() {
    let path = repo_path("weights/compact.card.json");
    let want = expected();
    if std::env::var_os("UPDATE_CARD").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(&want).unwrap() + "\n").unwrap();
    }
    let card = ModelSeeds::load(&path).expect("weights/compact.card.json");
    assert_eq!(
        card, want,
        "regenerate: UPDATE_CARD=1 cargo test -p yopo-tests --test model_card"
    );
    assert_eq!(
        ModelSeeds::card_path(&repo_path("weights/compact.blob")),
        path
    );
    // No seen seed is an evaluation seed, and the default evaluation seeds are allowed.
    assert!(card.seen().iter().all(|s| !is_eval_seed(*s)));
    assert!(check_report_seeds(
        &[EVAL_SEEDS.start, EVAL_SEEDS.start + 1],
        Some(&card),
        false
    )
    .is_ok());
    let seen = *card.train_world_seeds.iter().next().unwrap();
    assert!(check_report_seeds(&[seen], Some(&card), false).is_err());
    assert!(check_report_seeds(&[0], Some(&card), false).is_err());
}
