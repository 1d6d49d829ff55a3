//! What determines a training run: [`TrainConfig`] (a TOML file, or a run's `config.json`)
//! and the enums it names, and the checks [`super::train`] runs before any work.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::data::{Normalization, SamplerKind, TimeSampling};
use crate::model::ModelConfig;

/// Compute device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    /// burn's pure-Rust CPU backend.
    Flex,
    /// wgpu (Vulkan/Metal/DX12); needs the `wgpu` cargo feature.
    Wgpu,
    /// CUDA; needs the `cuda` cargo feature.
    Cuda,
}

impl DeviceKind {
    /// The burn device.
    pub fn device(self) -> Result<Device, TrainError> {
        match self {
            Self::Flex => Ok(Device::flex()),
            // The adapter wgpu ranks first (a discrete GPU before an integrated one, else the
            // CPU's: lavapipe or llvmpipe); `CUBECL_WGPU_DEFAULT_DEVICE` (e.g. `Cpu`,
            // `DiscreteGpu(1)`) picks another.
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "cuda")]
            Self::Cuda => Ok(Device::cuda(0)),
            #[cfg_attr(
                all(feature = "wgpu", feature = "cuda"),
                expect(unreachable_patterns, reason = "every device is built in")
            )]
            other => Err(TrainError::Config(format!(
                "--device {other:?} needs phasebench built with `--features phasebench-train/{}`",
                format!("{other:?}").to_lowercase()
            ))),
        }
    }
}

/// Everything that determines a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Dataset directory.
    pub data: PathBuf,
    /// Training split.
    pub train_split: String,
    /// Validation split.
    pub val_split: String,
    /// Architecture.
    pub model: ModelConfig,
    /// Negative sampler.
    pub sampler: SamplerKind,
    /// Triplet margin alpha.
    pub margin: f32,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam epsilon (PyTorch's default 1e-8; burn's is 1e-5).
    pub adam_epsilon: f32,
    /// Triplets (or pairs) per step.
    pub batch: usize,
    /// Epochs.
    pub epochs: usize,
    /// Optimizer steps per epoch.
    pub steps_per_epoch: usize,
    /// Probability that a positive comes from another episode instead of another view.
    pub positive_other_episode: f64,
    /// Positives from another episode keep the anchor's view (validation triplets do not).
    #[serde(default)]
    pub positive_same_view: bool,
    /// Start from the best checkpoint of this run (same architecture) instead of a fresh
    /// initialization.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// The best checkpoint must keep the ordering: an epoch whose validation VOC (robot view,
    /// distance to the goal frame) is below this never beats one at or above it
    /// ([`super::EpochMetrics::score`]). `None`: the best is the highest reference-sequence
    /// 1-NN alone, as before this field existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_min_voc: Option<f64>,
    /// Random brightness/contrast jitter and horizontal flips.
    pub augment: bool,
    /// Fixed validation triplets (random sampler) for loss and violation rate.
    pub val_triplets: usize,
    /// Seed of everything (initialization, sampling, augmentation).
    pub seed: u64,
    /// Device.
    pub device: DeviceKind,
    /// Per-channel input normalization `(x - mean) / std`, pixels in [0, 1]; filled from the
    /// training split's `stats.json` when `None`.
    pub normalization: Option<Normalization>,
    /// What the network is trained to do.
    #[serde(default)]
    pub objective: Objective,
    /// `mixed` sampler: probability of an adjacent negative.
    #[serde(default = "half")]
    pub adjacent_fraction: f64,
    /// `curriculum` sampler: share of the run over which the negatives' window shrinks from
    /// every phase to +-1.
    #[serde(default = "half")]
    pub curriculum_fraction: f64,
    /// Learning-rate schedule over the run.
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Probability that a training anchor is a robot-view image (its negatives then are too;
    /// [`crate::data::PhaseIndex::set_robot_anchors`]). 0: anchors uniform over all views, the
    /// paper's sampling (a quarter robot-view with four views). Validation is unaffected.
    #[serde(default)]
    pub robot_anchor_fraction: f64,
    /// [`Objective::CycleConsistency`] (and [`Objective::TripletCycle`]'s cycle term): the softmax temperature of both soft nearest-neighbour
    /// steps (distances are divided by the embedding width first, as TCC does).
    #[serde(default = "cycle_temperature")]
    pub cycle_temperature: f32,
    /// [`Objective::CycleConsistency`]: the weight of the log-variance term.
    #[serde(default = "cycle_variance_lambda")]
    pub cycle_variance_lambda: f32,
    /// [`Objective::TripletCycle`]: the weight of the cycle-consistency term beside the
    /// triplet loss (weight 1).
    #[serde(default = "one")]
    pub cycle_weight: f32,
    /// [`Objective::PhaseClassification`]: the temperature of the softmax over phases. Two
    /// neighbouring prototypes are 2 sin(pi / 2(P - 1)) apart (0.209 with 16 phases), so at
    /// 0.01 an image on its own prototype leads its neighbours' logits by 4.4.
    #[serde(default = "classification_temperature")]
    pub classification_temperature: f32,
    /// Training on a LeRobot v3.0 dataset (`train --data lerobot:DIR`): `data` is its
    /// directory, read as this says. `None`: a phasebench dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lerobot: Option<LeRobotData>,
}

/// How a LeRobot dataset is read and sampled ([`TrainConfig::lerobot`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeRobotData {
    /// Camera features (`observation.images.NAME` or `NAME`) read as views 0, 1, ...; empty:
    /// every camera. View 0 is the one validation and `progress` score.
    #[serde(default)]
    pub cameras: Vec<String>,
    /// Center-crop every frame to a square and resize it to this side (`None`: as stored;
    /// the cameras must then share one size).
    #[serde(default)]
    pub resize: Option<u32>,
    /// The seed of the seeded split rule (`phasebench_dataset::lerobot::splits`), used when
    /// the dataset's own splits name no `train` and `val`.
    #[serde(default)]
    pub split_seed: u64,
    /// Negatives and single-camera positives by normalized time.
    #[serde(default)]
    pub time: TimeSampling,
    /// What the run trained and validated on, recorded by `train` (not read from a config):
    /// the split rule and each split's episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded: Option<RecordedSplits>,
}

/// The episodes a LeRobot run's splits held.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedSplits {
    /// How they were chosen.
    pub rule: phasebench_dataset::lerobot::splits::SplitRule,
    /// The camera features read, in view order.
    pub cameras: Vec<String>,
    /// The training split's episodes.
    pub train: Vec<u64>,
    /// The validation split's episodes.
    pub val: Vec<u64>,
}

fn classification_temperature() -> f32 {
    0.01
}

fn one() -> f32 {
    1.0
}

fn cycle_temperature() -> f32 {
    0.1
}

fn cycle_variance_lambda() -> f32 {
    0.001
}

fn half() -> f64 {
    0.5
}

/// The training objective.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// Time-contrastive: the triplet (or n-pairs) loss of `sampler`'s draws. Uses the phase
    /// index only to align sequences, as the paper's multi-view positives do.
    #[default]
    Triplet,
    /// Supervised ceiling, *with labels the TCN does not get*: ordinal regression of every
    /// image's phase label onto fixed points of a half circle of the embedding's first two
    /// dimensions (phase k at angle pi k / (P - 1)); the loss is the mean squared distance to
    /// them. Images are drawn uniformly, `3 * batch` per step (the triplet objective's count).
    PhaseRegression,
    /// Supervised ceiling, *with labels*, exact phases asked for: the regression's fixed points
    /// ([`Objective::PhaseRegression`]) as the prototypes of a nearest-prototype classifier. The
    /// loss is the regression's squared distance to the image's own prototype plus the
    /// cross-entropy of the softmax over phases of `-|e - t_k|^2 / classification_temperature`
    /// (which holds the free dimensions at zero and the embedding's scale, and pushes the
    /// images near a boundary between two phases to the right side of it, where the squared
    /// distance alone asks little of an image half a phase off). The reference-sequence 1-NN
    /// between episodes asks exactly that each image lie nearest its own phase.
    PhaseClassification,
    /// Temporal cycle-consistency (Dwibedi et al. 2019, cycle-back regression with the variance
    /// term; [`crate::loss::cycle_back_regression_loss`]): each step draws `max(2, 3 * batch /
    /// num_phases)` complete sequences of distinct episodes (3 with the paper's batch of 16
    /// and 16 phases: the triplet objective's 48 images), each in one view, and aligns every
    /// ordered pair. Self-supervised like the triplet loss: it uses the frames' time order,
    /// which in phase-indexed episodes is the phase order, and never the labels themselves;
    /// unlike it, every term compares two *episodes*, the question the reference-sequence
    /// policy asks. `sampler`, `margin` and the positive options do not apply.
    CycleConsistency,
    /// Both in one step (TCC's paper found the sum better than either): the triplet loss of
    /// `sampler`'s draws plus `cycle_weight` times the cycle-consistency loss of its own
    /// sequences, each on its own images (`3 * batch` + the sequences' frames: 96 with the
    /// paper's batch and 16 phases).
    TripletCycle,
}

impl Objective {
    /// Whether the objective reads the phase labels (a supervised ceiling), which the
    /// time-contrastive and cycle-consistency objectives never do.
    pub fn uses_labels(self) -> bool {
        matches!(self, Self::PhaseRegression | Self::PhaseClassification)
    }
}

/// Learning rate over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// `lr` throughout (the paper).
    #[default]
    Constant,
    /// Cosine decay from `lr` at the first step to 0 after the last.
    Cosine,
}

impl LrSchedule {
    /// The learning rate of step `step` (0-based) of `total`.
    #[expect(
        clippy::cast_precision_loss,
        reason = "step counts far below 2^52, exact as floats"
    )]
    pub fn lr(self, base: f64, step: usize, total: usize) -> f64 {
        match self {
            Self::Constant => base,
            Self::Cosine => {
                let t = step as f64 / total.max(1) as f64;
                base * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

impl TrainConfig {
    /// Defaults for `data`, the paper's network and the given sampler.
    pub fn new(data: PathBuf, sampler: SamplerKind) -> Self {
        Self {
            data,
            train_split: "train".into(),
            val_split: "val".into(),
            model: ModelConfig::paper(),
            sampler,
            margin: 0.2,
            lr: 1e-4,
            adam_epsilon: 1e-8,
            batch: 16,
            epochs: 10,
            steps_per_epoch: 100,
            positive_other_episode: 0.0,
            positive_same_view: false,
            init_from: None,
            best_min_voc: None,
            augment: false,
            val_triplets: 512,
            seed: 0,
            device: DeviceKind::Flex,
            normalization: None,
            objective: Objective::Triplet,
            adjacent_fraction: 0.5,
            curriculum_fraction: 0.5,
            lr_schedule: LrSchedule::Constant,
            robot_anchor_fraction: 0.0,
            cycle_temperature: cycle_temperature(),
            cycle_variance_lambda: cycle_variance_lambda(),
            cycle_weight: one(),
            classification_temperature: classification_temperature(),
            lerobot: None,
        }
    }
}

impl TrainConfig {
    /// Reads a complete configuration from a TOML file (the fields of a run's `config.json`;
    /// `lab/configs/` holds the recorded ones). Unknown keys are refused by name.
    pub fn from_toml_file(path: &Path) -> Result<Self, TrainError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            TrainError::Config(format!(
                "{}: cannot read the training config: {e}",
                path.display()
            ))
        })?;
        toml::from_str(&text).map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))
    }
}

/// What [`resolved_config`] needs to know of the data a run reads.
pub(super) struct DataFacts<'a> {
    /// What the data is called in errors.
    pub name: &'a str,
    /// `[width, height]` of its images.
    pub image: [u32; 2],
    /// Label-free (time-indexed) sequences: no phase labels.
    pub label_free: bool,
    /// The training split's pixel statistics.
    pub pixel_stats: Normalization,
    /// A LeRobot run's split rule and episodes.
    pub recorded: Option<&'a RecordedSplits>,
}

/// The configuration `train` runs: `normalization` filled from the training split's
/// statistics when missing, a LeRobot run's splits recorded; the counts and the image size
/// checked.
pub(super) fn resolved_config(
    config: &TrainConfig,
    data: &DataFacts<'_>,
) -> Result<TrainConfig, TrainError> {
    if config.batch == 0 || config.steps_per_epoch == 0 || config.epochs == 0 {
        return Err(TrainError::Config(
            "--batch, --steps-per-epoch and --epochs must be at least 1".into(),
        ));
    }
    for (key, value) in [
        ("positive_other_episode", config.positive_other_episode),
        ("adjacent_fraction", config.adjacent_fraction),
        ("curriculum_fraction", config.curriculum_fraction),
        ("robot_anchor_fraction", config.robot_anchor_fraction),
    ] {
        if !(0.0..=1.0).contains(&value) {
            return Err(TrainError::Config(format!(
                "{key} = {value}: a probability, in [0, 1]"
            )));
        }
    }
    if let Some(floor) = config.best_min_voc
        && !(-1.0..=1.0).contains(&floor)
    {
        return Err(TrainError::Config(format!(
            "best_min_voc = {floor}: a correlation, in [-1, 1]"
        )));
    }
    if !(config.cycle_temperature > 0.0 && config.cycle_temperature.is_finite()) {
        return Err(TrainError::Config(format!(
            "cycle_temperature = {}: must be positive",
            config.cycle_temperature
        )));
    }
    if !(config.cycle_variance_lambda >= 0.0 && config.cycle_variance_lambda.is_finite()) {
        return Err(TrainError::Config(format!(
            "cycle_variance_lambda = {}: must be at least 0",
            config.cycle_variance_lambda
        )));
    }
    if !(config.classification_temperature > 0.0 && config.classification_temperature.is_finite()) {
        return Err(TrainError::Config(format!(
            "classification_temperature = {}: must be positive",
            config.classification_temperature
        )));
    }
    if !(config.cycle_weight > 0.0 && config.cycle_weight.is_finite()) {
        return Err(TrainError::Config(format!(
            "cycle_weight = {}: must be positive",
            config.cycle_weight
        )));
    }
    if data.label_free && config.objective.uses_labels() {
        return Err(TrainError::Config(format!(
            "{}: objective {:?} learns from phase labels, which a LeRobot dataset does not have; use a label-free one (triplet, cycle-consistency, triplet-cycle)",
            data.name, config.objective
        )));
    }
    config.model.validate().map_err(TrainError::Config)?;
    let [width, height] = data.image;
    config
        .model
        .check_input(width as usize, height as usize)
        .map_err(|e| TrainError::Config(format!("{}: {e}", data.name)))?;
    let mut config = config.clone();
    if config.normalization.is_none() {
        config.normalization = Some(data.pixel_stats);
    }
    if let Some(lerobot) = &mut config.lerobot {
        lerobot.recorded = data.recorded.cloned();
    }
    Ok(config)
}
