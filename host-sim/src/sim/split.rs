//! The fixed split of world seeds between tuning and evaluation.
//!
//! Everything that shapes a model (training data, calibration, choosing a model, a threshold
//! or a stage) uses world seeds outside [`EVAL_SEEDS`]; every figure we report is flown on
//! seeds inside it. `yopo dataset` refuses configurations whose worlds fall into the range,
//! and `yopo sim` refuses to report a suite with seeds outside it (`--tuning` flies them and
//! labels the result "tuning, not a report") or with seeds the flown model's card lists as
//! seen ([`ModelSeeds`]).

use std::collections::BTreeSet;
use std::ops::Range;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// World seeds reserved for evaluation. No training run or model choice may use them.
pub const EVAL_SEEDS: Range<u64> = 10_000..1_000_000;

/// Whether `seed` is an evaluation seed.
pub fn is_eval_seed(seed: u64) -> bool {
    EVAL_SEEDS.contains(&seed)
}

/// The world seeds a shipped model has seen (the worlds of its training data and the suites it
/// was chosen on), and its deploy-speed calibration. Read from the model card's metadata
/// (`weights/<name>.card.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelSeeds {
    /// Model name (the blob / safetensors stem).
    pub model: String,
    /// World seeds of every training stage's dataset.
    pub train_world_seeds: BTreeSet<u64>,
    /// World seeds of the suites used to choose stages, calibrations and thresholds.
    pub selection_world_seeds: BTreeSet<u64>,
    /// Deploy-speed gain: to fly at `v` m/s the learned planners are configured with
    /// `deploy_speed = speed_gain * v`. A model whose trajectories are slower than its deploy
    /// speed (the network chooses the piece durations) is calibrated by it; chosen on the
    /// selection seeds. 1 when the card has none.
    #[serde(default = "unit_gain")]
    pub speed_gain: f32,
}

fn unit_gain() -> f32 {
    1.0
}

impl ModelSeeds {
    /// The card file beside a blob or safetensors file: `<dir>/<stem>.card.json`.
    pub fn card_path(weights: &Path) -> std::path::PathBuf {
        let stem = weights
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        weights.with_file_name(format!("{stem}.card.json"))
    }

    /// Reads a card.
    pub fn load(path: &Path) -> Result<ModelSeeds> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the model card metadata {}", path.display()))?;
        let card: ModelSeeds = serde_json::from_str(&text)
            .with_context(|| format!("parsing the model card metadata {}", path.display()))?;
        check_speed_gain(card.speed_gain)
            .with_context(|| format!("the model card metadata {}", path.display()))?;
        Ok(card)
    }

    /// Every seed the model has seen.
    pub fn seen(&self) -> BTreeSet<u64> {
        self.train_world_seeds
            .union(&self.selection_world_seeds)
            .copied()
            .collect()
    }
}

/// Speed gains the simulator accepts: finite, 0.25 to 4.
pub fn check_speed_gain(gain: f32) -> Result<()> {
    if !(0.25..=4.0).contains(&gain) {
        bail!("speed gain {gain} is outside 0.25-4");
    }
    Ok(())
}

/// Checks that a suite over `seeds` may be reported for a model that has seen `seen`: every
/// seed is an evaluation seed and none was seen. With `tuning`, seeds outside the range are
/// allowed (the run is then not a report), seen seeds still are not reported silently.
pub fn check_report_seeds(seeds: &[u64], seen: Option<&ModelSeeds>, tuning: bool) -> Result<()> {
    let outside: Vec<u64> = seeds
        .iter()
        .copied()
        .filter(|s| !is_eval_seed(*s))
        .collect();
    if !outside.is_empty() && !tuning {
        bail!(
            "world seeds {outside:?} are tuning seeds: reported figures fly evaluation seeds \
             {}..{} (give --first-seed {} or more), or pass --tuning to fly them as a tuning run",
            EVAL_SEEDS.start,
            EVAL_SEEDS.end,
            EVAL_SEEDS.start
        );
    }
    if let Some(m) = seen {
        let seen = m.seen();
        let overlap: Vec<u64> = seeds.iter().copied().filter(|s| seen.contains(s)).collect();
        if !overlap.is_empty() && !tuning {
            bail!(
                "model {} has seen world seeds {overlap:?} (training or model choice): \
                 refusing to report a suite over them",
                m.model
            );
        }
    }
    Ok(())
}

/// Checks that training worlds stay out of the evaluation range.
pub fn check_training_seeds(seeds: impl IntoIterator<Item = u64>) -> Result<()> {
    let bad: Vec<u64> = seeds.into_iter().filter(|s| is_eval_seed(*s)).collect();
    if !bad.is_empty() {
        bail!(
            "training world seeds {bad:?} fall into the evaluation range {}..{}; choose another \
             data seed",
            EVAL_SEEDS.start,
            EVAL_SEEDS.end
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlapping_or_tuning_seeds_are_refused() {
        let card = ModelSeeds {
            model: "m".into(),
            train_world_seeds: BTreeSet::from([12_345]),
            selection_world_seeds: BTreeSet::from([0, 1]),
            speed_gain: 1.0,
        };
        assert!(check_report_seeds(&[10_000, 10_001], Some(&card), false).is_ok());
        let e = check_report_seeds(&[0, 10_000], Some(&card), false).unwrap_err();
        assert!(e.to_string().contains("tuning seeds"), "{e}");
        let e = check_report_seeds(&[12_345], Some(&card), false).unwrap_err();
        assert!(e.to_string().contains("has seen"), "{e}");
        assert!(check_report_seeds(&[0, 1], Some(&card), true).is_ok());
        assert!(check_report_seeds(&[10_000], None, false).is_ok());
        assert!(check_training_seeds([5, 1 << 40]).is_ok());
        assert!(check_training_seeds([10_000]).is_err());
    }

    #[test]
    fn a_card_without_a_speed_gain_has_one_and_a_bad_gain_is_refused() {
        let dir = std::env::temp_dir().join(format!("yopo-card-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.card.json");
        let card = r#"{"model": "m", "train_world_seeds": [1], "selection_world_seeds": [2]"#;
        std::fs::write(&path, format!("{card}}}")).unwrap();
        assert_eq!(ModelSeeds::load(&path).unwrap().speed_gain, 1.0);
        std::fs::write(&path, format!("{card}, \"speed_gain\": 1.5}}")).unwrap();
        assert_eq!(ModelSeeds::load(&path).unwrap().speed_gain, 1.5);
        std::fs::write(&path, format!("{card}, \"speed_gain\": 40}}")).unwrap();
        let e = format!("{:#}", ModelSeeds::load(&path).unwrap_err());
        assert!(e.contains("speed gain 40 is outside"), "{e}");
        assert!(check_speed_gain(f32::NAN).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn cards_sit_beside_their_weights() {
        assert_eq!(
            ModelSeeds::card_path(Path::new("weights/compact.blob")),
            Path::new("weights/compact.card.json")
        );
    }
}
