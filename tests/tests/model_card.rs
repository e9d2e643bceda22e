//! The shipped models' card metadata (`weights/<model>.card.json`) lists every world seed each
//! model has seen, computed from how it was made rather than typed: the worlds of its training
//! datasets (`yopo dataset` master seeds, eight worlds each; docs/TRAINING.md) and the suites
//! its stages, architecture and calibration were chosen on. `yopo sim` reads it and refuses to
//! report a suite over any of them.
//!
//! * `compact`: datasets 0, 1 and 3; chosen on world seeds 0-9.
//! * `rt-wide`: datasets 0, 1 and 3 (40 % near goals); the architecture chosen against
//!   `rt-deep` on world seeds 300-303, and its deploy-speed gain on the same seeds; its stage 3
//!   kept against two later fourth stages on those and on the walls tuning seeds 120-159.
//!
//! Regenerate after a training run: `UPDATE_CARD=1 cargo test -p yopo-tests --test model_card`.

use std::collections::BTreeSet;

use yopo_host::model::arch::repo_path;
use yopo_host::sim::split::{check_report_seeds, is_eval_seed, ModelSeeds, EVAL_SEEDS};
use yopo_host::train::data::DatasetConfig;

/// A shipped model: name, `(master seed, worlds)` of each training stage's dataset, and the
/// world seeds of the suites used to choose it.
struct Shipped {
    model: &'static str,
    training_data: &'static [(u64, usize)],
    /// `(first, end)`: the seeds `first..end`.
    selection_seeds: &'static [(u64, u64)],
    /// Deploy-speed gain, chosen on the selection seeds.
    speed_gain: f32,
}

/// `compact` flies its deploy speed as it is: 1.25 tied 1.0 (163 of 192 on seeds 300-303) and
/// 1.5 lost (151).
const COMPACT_GAIN: f32 = 1.0;
/// `rt-wide`'s trajectories are slower than `compact`'s at the same deploy speed (2.2 against
/// 3.3 m/s mean at 6 m/s): on seeds 300-303 (192 episodes) gains 1.0, 1.25, 1.5 and 1.75 gave
/// 156, 159, 164 and 162 arrivals.
const RT_WIDE_GAIN: f32 = 1.5;

const SHIPPED: [Shipped; 2] = [
    Shipped {
        model: "compact",
        training_data: &[(0, 8), (1, 8), (3, 8)],
        selection_seeds: &[(0, 10)],
        speed_gain: COMPACT_GAIN,
    },
    Shipped {
        model: "rt-wide",
        training_data: &[(0, 8), (1, 8), (3, 8)],
        selection_seeds: &[(120, 160), (300, 304)],
        speed_gain: RT_WIDE_GAIN,
    },
];

fn expected(m: &Shipped) -> ModelSeeds {
    let train_world_seeds: BTreeSet<u64> = m
        .training_data
        .iter()
        .flat_map(|&(seed, worlds)| DatasetConfig::new(seed, worlds, 1).world_seeds())
        .collect();
    ModelSeeds {
        model: m.model.into(),
        train_world_seeds,
        selection_world_seeds: m.selection_seeds.iter().flat_map(|&(a, b)| a..b).collect(),
        speed_gain: m.speed_gain,
    }
}

#[test]
fn the_shipped_cards_list_what_the_models_have_seen() {
    for m in &SHIPPED {
        let path = repo_path(&format!("weights/{}.card.json", m.model));
        let want = expected(m);
        if std::env::var_os("UPDATE_CARD").is_some() {
            std::fs::write(&path, serde_json::to_string_pretty(&want).unwrap() + "\n").unwrap();
        }
        let card = ModelSeeds::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(
            card, want,
            "regenerate: UPDATE_CARD=1 cargo test -p yopo-tests --test model_card"
        );
        assert_eq!(
            ModelSeeds::card_path(&repo_path(&format!("weights/{}.blob", m.model))),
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
        for &(chosen, _) in m.selection_seeds {
            assert!(check_report_seeds(&[chosen], Some(&card), false).is_err());
        }
    }
}
