//! Which episodes of a LeRobot dataset a split holds: the dataset's own `splits` where they
//! name both `train` and `val`, else a seeded rule by episode index.
//!
//! Most LeRobot datasets declare one split, `train`, holding every episode, so a split that
//! training and evaluation can share must usually be made. The rule ([`SplitRule::Seeded`]):
//! the episode indices, sorted, are shuffled by a ChaCha8 generator seeded with
//! `derive_seed(seed, SPLIT_STREAM)`; the first `max(1, round(n / 10))` are `test`, the next as
//! many `val`, the rest `train`. It depends on the seed and the set of episode indices only,
//! so `train`, `eval offline --split` and `progress --split` given the same data and seed
//! agree, and a run records the rule and the episodes it trained on.

use std::collections::BTreeSet;
use std::path::Path;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{INFO_PATH, Info};
use crate::error::{DatasetError, Result};
use crate::seed::derive_seed;

/// The seed of the split rule when none is given.
pub const DEFAULT_SPLIT_SEED: u64 = 0;
/// The split names the seeded rule makes.
pub const SEEDED_SPLITS: [&str; 3] = ["train", "val", "test"];
/// The generator stream of the seeded rule.
pub const SPLIT_STREAM: u64 = u64::MAX - 1;

/// How a dataset's episodes are split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case")]
pub enum SplitRule {
    /// `info.json`'s `splits` (episode ranges `first:end`), which name `train` and `val`.
    Dataset,
    /// The seeded rule of this module's documentation.
    Seeded {
        /// Its seed.
        seed: u64,
    },
}

impl SplitRule {
    /// The rule for a dataset: its own splits where they name `train` and `val`, else seeded.
    pub fn for_dataset(info: &Info, seed: u64) -> Self {
        if info.splits.contains_key("train") && info.splits.contains_key("val") {
            Self::Dataset
        } else {
            Self::Seeded { seed }
        }
    }
}

impl std::fmt::Display for SplitRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Dataset => f.write_str("the dataset's own splits (meta/info.json)"),
            Self::Seeded { seed } => write!(f, "the seeded rule by episode index (seed {seed})"),
        }
    }
}

/// The episodes of `split` among `episodes` (every episode of the dataset at `root`) under
/// `rule`.
pub fn episodes_of(
    root: &Path,
    info: &Info,
    episodes: &BTreeSet<u64>,
    split: &str,
    rule: SplitRule,
) -> Result<BTreeSet<u64>> {
    match rule {
        SplitRule::Dataset => {
            let range = split_range(root, info, split)?;
            Ok(episodes
                .iter()
                .copied()
                .filter(|e| range.contains(e))
                .collect())
        }
        SplitRule::Seeded { seed } => {
            let position = SEEDED_SPLITS
                .iter()
                .position(|s| *s == split)
                .ok_or_else(|| DatasetError::NoSuchSplit {
                    path: root.to_path_buf(),
                    split: split.to_string(),
                    available: format!(
                        "{} (the seeded rule; the dataset's splits name no train and val)",
                        SEEDED_SPLITS.join(", ")
                    ),
                })?;
            let n = episodes.len();
            if n < 3 {
                return Err(DatasetError::invalid(
                    root.join(INFO_PATH).display().to_string(),
                    format!(
                        "{n} episode(s): splitting train / val / test by the seeded rule needs at least 3"
                    ),
                ));
            }
            let mut order: Vec<u64> = episodes.iter().copied().collect();
            order.shuffle(&mut ChaCha8Rng::seed_from_u64(derive_seed(
                seed,
                SPLIT_STREAM,
            )));
            let held = held_out(n);
            let (test, rest) = order.split_at(held);
            let (val, train) = rest.split_at(held);
            Ok([train, val, test][position].iter().copied().collect())
        }
    }
}

/// Episodes in each of `val` and `test` of `n`: a tenth, at least one.
fn held_out(n: usize) -> usize {
    (n.div_ceil(10)).max(1).min(n.saturating_sub(1) / 2)
}

/// The episode range of `split` in `info.json`'s `splits`.
pub(super) fn split_range(root: &Path, info: &Info, split: &str) -> Result<std::ops::Range<u64>> {
    let spec = info
        .splits
        .get(split)
        .ok_or_else(|| DatasetError::NoSuchSplit {
            path: root.to_path_buf(),
            split: split.to_string(),
            available: info.splits.keys().cloned().collect::<Vec<_>>().join(", "),
        })?;
    let parsed = spec
        .split_once(':')
        .and_then(|(a, b)| Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?)));
    match parsed {
        Some((a, b)) if a <= b => Ok(a..b),
        _ => Err(DatasetError::invalid(
            root.join(INFO_PATH).display().to_string(),
            format!("split {split:?} is {spec:?}, not FIRST:END"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(splits: &[(&str, &str)]) -> Info {
        let mut info: Info = serde_json::from_value(serde_json::json!({
            "codebase_version": "v3.0", "fps": 30, "features": {}, "total_episodes": 0,
            "total_frames": 0, "total_tasks": 0, "chunks_size": 1000,
            "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "data_path": "d", "video_path": null
        }))
        .unwrap();
        info.splits = splits
            .iter()
            .map(|(k, v)| ((*k).to_string(), (*v).to_string()))
            .collect();
        info
    }

    #[test]
    fn the_seeded_rule_partitions_every_episode_and_depends_on_the_seed_only() {
        let root = Path::new("/d");
        let info = info(&[("train", "0:40")]);
        let rule = SplitRule::for_dataset(&info, 7);
        assert_eq!(rule, SplitRule::Seeded { seed: 7 });
        let all: BTreeSet<u64> = (0..40).collect();
        let parts: Vec<BTreeSet<u64>> = SEEDED_SPLITS
            .iter()
            .map(|s| episodes_of(root, &info, &all, s, rule).unwrap())
            .collect();
        assert_eq!(
            parts.iter().map(BTreeSet::len).collect::<Vec<_>>(),
            [32, 4, 4]
        );
        let union: BTreeSet<u64> = parts.iter().flatten().copied().collect();
        assert_eq!(union, all);
        // The same seed gives the same split; another seed another one.
        let again = episodes_of(root, &info, &all, "test", rule).unwrap();
        assert_eq!(again, parts[2]);
        let other = episodes_of(root, &info, &all, "test", SplitRule::Seeded { seed: 8 }).unwrap();
        assert_ne!(other, parts[2]);
        // Small datasets keep one episode each held out; fewer than 3 are refused.
        let three: BTreeSet<u64> = [4, 9, 11].into();
        for s in SEEDED_SPLITS {
            assert_eq!(episodes_of(root, &info, &three, s, rule).unwrap().len(), 1);
        }
        let e = episodes_of(root, &info, &[1, 2].into(), "train", rule).unwrap_err();
        assert!(e.to_string().contains("at least 3"), "{e}");
        let e = episodes_of(root, &info, &all, "test_ood", rule).unwrap_err();
        assert!(e.to_string().contains("test_ood"), "{e}");
    }

    #[test]
    fn a_dataset_that_names_train_and_val_keeps_its_own_splits() {
        let root = Path::new("/d");
        let info = info(&[("train", "0:6"), ("val", "6:8"), ("test", "8:10")]);
        let rule = SplitRule::for_dataset(&info, 0);
        assert_eq!(rule, SplitRule::Dataset);
        let all: BTreeSet<u64> = (0..10).collect();
        assert_eq!(
            episodes_of(root, &info, &all, "val", rule).unwrap(),
            [6, 7].into()
        );
        let e = episodes_of(root, &info, &all, "test_ood", rule).unwrap_err();
        assert!(e.to_string().contains("test_ood"), "{e}");
    }
}
