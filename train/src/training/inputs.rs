//! The data a run trains and validates on, decoded once and kept in memory: a phasebench
//! dataset's splits, or the cameras of a LeRobot dataset ([`super::LeRobotData`]) as
//! time-indexed sequences.

use phasebench_dataset::lerobot::read::{ImportOptions, Imported, load_cameras};
use phasebench_dataset::{Dataset, DecodedSplit};

use super::config::{DataFacts, LeRobotData, RecordedSplits};
use super::{TrainConfig, TrainError};
use crate::data::{Normalization, TimeIndexError, TimeSampling};

/// The decoded splits and what sampling and validation need to know of them.
pub(crate) struct TrainData {
    /// The training split.
    pub train: DecodedSplit,
    /// The validation split.
    pub val: DecodedSplit,
    /// A phasebench dataset's phases; for time-indexed sequences the longest episode's
    /// frames.
    pub num_phases: u16,
    /// The view validation scores (a LeRobot dataset's: view 0, the first camera).
    pub robot_view: Option<u16>,
    /// Time-indexed (label-free) sequences.
    pub time: Option<TimeSampling>,
    /// The training split's per-channel pixel statistics, for the input normalization.
    pub pixel_stats: Normalization,
    /// A LeRobot run's split rule and episodes.
    pub recorded: Option<RecordedSplits>,
    /// Each validation episode's task (LeRobot data): the ordering and the alignment compare
    /// episodes of one task only, as `eval offline` does.
    pub val_tasks: std::collections::BTreeMap<u64, String>,
    /// What the data is called in errors.
    pub name: String,
}

impl TrainData {
    /// Reads the splits `config` names.
    pub(crate) fn load(config: &TrainConfig) -> Result<Self, TrainError> {
        match &config.lerobot {
            None => Self::native(config),
            Some(lerobot) => Self::lerobot(config, lerobot),
        }
    }

    fn native(config: &TrainConfig) -> Result<Self, TrainError> {
        let dataset = Dataset::open(&config.data)?;
        let train = dataset.load_split(&config.train_split)?;
        let val = dataset.load_split(&config.val_split)?;
        let stats = dataset.stats()?;
        let split = stats.splits.get(&config.train_split).ok_or_else(|| {
            TrainError::Config(format!(
                "{}: no split {:?}",
                config.data.display(),
                config.train_split
            ))
        })?;
        #[expect(
            clippy::cast_possible_truncation,
            reason = "pixel statistics in [0, 1]"
        )]
        let f = |v: [f64; 3]| v.map(|x| x as f32);
        Ok(Self {
            train,
            val,
            num_phases: dataset.info().num_phases,
            robot_view: dataset
                .info()
                .views
                .iter()
                .find(|v| v.is_robot_view)
                .map(|v| v.index),
            time: None,
            pixel_stats: Normalization {
                mean: f(split.pixel_mean),
                std: f(split.pixel_std).map(|s| s.max(1e-3)),
            },
            recorded: None,
            val_tasks: std::collections::BTreeMap::new(),
            name: config.data.display().to_string(),
        })
    }

    fn lerobot(config: &TrainConfig, lerobot: &LeRobotData) -> Result<Self, TrainError> {
        lerobot.time.check().map_err(TrainError::Config)?;
        let read = |split: &str| -> Result<Imported, TrainError> {
            Ok(load_cameras(
                &config.data,
                &ImportOptions {
                    cameras: lerobot.cameras.clone(),
                    split: Some(split.to_string()),
                    split_seed: lerobot.split_seed,
                    resize: lerobot.resize,
                },
            )?)
        };
        let train = read(&config.train_split)?;
        let val = read(&config.val_split)?;
        let name = format!("lerobot:{}", config.data.display());
        let longest = train
            .frames
            .keys
            .iter()
            .chain(&val.frames.keys)
            .map(|k| usize::from(k.phase) + 1)
            .max()
            .unwrap_or(0);
        let num_phases = u16::try_from(longest).map_err(|_| {
            TrainError::Config(format!("{name}: an episode longer than 65535 frames"))
        })?;
        let episodes = |i: &Imported| -> Vec<u64> {
            let mut e: Vec<u64> = i.frames.keys.iter().map(|k| k.episode).collect();
            e.dedup();
            e
        };
        let recorded = RecordedSplits {
            rule: train.split_rule.expect("read with a split"),
            cameras: train.cameras.clone(),
            train: episodes(&train),
            val: episodes(&val),
        };
        if let Some(e) = recorded.train.iter().find(|e| recorded.val.contains(e)) {
            return Err(TrainError::Config(format!(
                "{name}: episode {e} is in both {:?} and {:?}",
                config.train_split, config.val_split
            )));
        }
        Ok(Self {
            pixel_stats: pixel_stats(&train.frames),
            val_tasks: val.tasks,
            train: train.frames,
            val: val.frames,
            num_phases,
            robot_view: Some(0),
            time: Some(lerobot.time),
            recorded: Some(recorded),
            name,
        })
    }

    /// What the configuration's checks need to know of the data.
    pub(crate) fn facts(&self) -> DataFacts<'_> {
        DataFacts {
            name: &self.name,
            image: [self.train.width, self.train.height],
            label_free: self.time.is_some(),
            pixel_stats: self.pixel_stats,
            recorded: self.recorded.as_ref(),
        }
    }

    /// A time-indexed split that cannot be sampled, as a configuration error naming the data
    /// and the split.
    pub(crate) fn config_error(&self, split: &str, e: &TimeIndexError) -> TrainError {
        TrainError::Config(format!("{} split {split:?}: {e}", self.name))
    }
}

/// Per-channel mean and standard deviation of `split`'s pixels in [0, 1].
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_precision_loss,
    reason = "pixel statistics in [0, 1]; pixel counts far below 2^52"
)]
fn pixel_stats(split: &DecodedSplit) -> Normalization {
    let (mut sum, mut sq) = ([0f64; 3], [0f64; 3]);
    for px in split.images.chunks_exact(3) {
        for c in 0..3 {
            let v = f64::from(px[c]) / 255.0;
            sum[c] += v;
            sq[c] += v * v;
        }
    }
    let n = (split.images.len() / 3).max(1) as f64;
    let mean = sum.map(|s| s / n);
    let std = [0, 1, 2].map(|c| (sq[c] / n - mean[c] * mean[c]).max(0.0).sqrt());
    Normalization {
        mean: mean.map(|m| m as f32),
        std: std.map(|s| (s as f32).max(1e-3)),
    }
}
