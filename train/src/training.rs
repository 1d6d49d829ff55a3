//! The training loop: samplers -> TCN -> loss -> Adam, with per-epoch validation, learning
//! curves (`metrics.csv`), checkpoints (latest and best, each with the typed config beside
//! it), exact `--resume` at epoch boundaries, and a clear stop on a non-finite loss.
//!
//! The run directory's layout: [`crate::run_layout`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::store::ModuleRecord;
use burn::tensor::{Device, Int, Tensor, TensorData};
use phasebench_dataset::seed::{VALIDATION_STREAM, derive_seed};
use phasebench_dataset::{Dataset, DecodedSplit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{
    NegativeSchedule, Normalization, PhaseIndex, SamplerKind, Triplet, batch_tensor, mine,
};
use crate::inference::{Which, embed_split};
use crate::loss::{npairs_loss, triplet_loss};
use crate::metrics::{
    Embeddings, MetricsError, cross_episode_nn, nn_accuracy_and_error, reference_sequence_nn,
    spread, triplet_stats,
};
use crate::model::{ModelConfig, Tcn};
use crate::run_layout;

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
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(0)),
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
        }
    }
}

impl TrainConfig {
    /// Reads a complete configuration from a TOML file (the fields of a run's `config.json`;
    /// `configs/experiments/` holds the recorded ones). Unknown keys are refused by name.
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

/// Training errors.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad configuration.
    #[error("{0}")]
    Config(String),
    /// Dataset problems.
    #[error(transparent)]
    Dataset(#[from] phasebench_dataset::DatasetError),
    /// The validation split's embeddings do not form complete sequences.
    #[error("validation split: {0}")]
    Validation(MetricsError),
    /// Checkpoint I/O.
    #[error("{path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The loss became NaN or infinite; the last good checkpoint is kept.
    #[error(
        "the loss became {value} at epoch {epoch}, step {step}; stopped. The last good checkpoint ({checkpoint}) is kept: lower --lr or check the data"
    )]
    NonFinite {
        /// Epoch (1-based).
        epoch: usize,
        /// Step within the epoch.
        step: usize,
        /// The value.
        value: f32,
        /// Which checkpoint survives.
        checkpoint: String,
    },
}

fn ckpt_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epoch, 1-based; 0 is the untrained network.
    pub epoch: usize,
    /// Optimizer steps so far.
    pub steps: usize,
    /// Mean training loss of the epoch.
    pub train_loss: f64,
    /// Validation triplet loss.
    pub val_loss: f64,
    /// Fraction of validation triplets violating the margin (the paper's validation error).
    pub val_violation_rate: f64,
    /// Cross-episode 1-NN phase accuracy on the validation split.
    pub val_nn_accuracy: f64,
    /// Mean |phase difference| of the cross-episode 1-NN on the validation split.
    #[serde(default)]
    pub val_nn_phase_error: f64,
    /// Mean squared distance of the validation embeddings to their centroid: 1 for unit
    /// vectors spread evenly, 0 when every image embeds alike (collapse).
    pub val_spread: f64,
    /// Training images per second this epoch.
    pub images_per_s: f64,
    /// Wall-clock seconds of this epoch (training + validation).
    pub epoch_s: f64,
    /// Reference-sequence 1-NN exact-phase accuracy on the validation split: each robot-view
    /// frame against the robot-view sequence of every other episode (the policy's question);
    /// NaN when the dataset marks no robot view (and in runs before this column existed).
    #[serde(default = "nan")]
    pub val_ref_accuracy: f64,
    /// Its mean |phase difference|.
    #[serde(default = "nan")]
    pub val_ref_phase_error: f64,
}

fn nan() -> f64 {
    f64::NAN
}

const METRICS_HEADER: &str = "epoch,steps,train_loss,val_loss,val_violation_rate,val_nn_accuracy,val_nn_phase_error,val_spread,images_per_s,epoch_s,val_ref_accuracy,val_ref_phase_error";

impl EpochMetrics {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.2},{:.3},{:.6},{:.6}",
            self.epoch,
            self.steps,
            self.train_loss,
            self.val_loss,
            self.val_violation_rate,
            self.val_nn_accuracy,
            self.val_nn_phase_error,
            self.val_spread,
            self.images_per_s,
            self.epoch_s,
            self.val_ref_accuracy,
            self.val_ref_phase_error
        )
    }
}

/// The columns of `metrics.csv` that every version of the file has; the others
/// (`val_nn_phase_error`, `val_ref_accuracy`, `val_ref_phase_error`) came later and read as
/// NaN where absent.
const METRICS_REQUIRED: [&str; 9] = [
    "epoch",
    "steps",
    "train_loss",
    "val_loss",
    "val_violation_rate",
    "val_nn_accuracy",
    "val_spread",
    "images_per_s",
    "epoch_s",
];

/// Reads a `metrics.csv` (training's, or a copy such as `docs/experiments/NAME.csv`): columns by
/// their header names, so files written before a column existed still read. The one reader of
/// the format (the site's learning curves use it too); a missing column, a short row or a cell
/// that is not a number is an error naming the file and line.
pub fn read_metrics_file(path: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| ckpt_err(path, e))?;
    let bad = |line: usize, what: String| ckpt_err(path, format!("line {line}: {what}"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| h.trim() == name);
    for name in METRICS_REQUIRED {
        if column(name).is_none() {
            return Err(bad(1, format!("no column {name}")));
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        // The row's cell of column `name`; `None` when the file has no such column.
        let cell = |name: &str| -> Result<Option<&str>, TrainError> {
            column(name)
                .map(|k| {
                    cells
                        .get(k)
                        .map(|c| c.trim())
                        .ok_or_else(|| bad(i + 2, format!("no {name} cell")))
                })
                .transpose()
        };
        let num = |name: &str| -> Result<f64, TrainError> {
            cell(name)?.map_or(Ok(f64::NAN), |c| {
                c.parse()
                    .map_err(|_| bad(i + 2, format!("{name} = {c:?} is not a number")))
            })
        };
        let count = |name: &str| -> Result<usize, TrainError> {
            let c = cell(name)?.expect("a required column");
            c.parse()
                .map_err(|_| bad(i + 2, format!("{name} = {c:?} is not a count")))
        };
        rows.push(EpochMetrics {
            epoch: count("epoch")?,
            steps: count("steps")?,
            train_loss: num("train_loss")?,
            val_loss: num("val_loss")?,
            val_violation_rate: num("val_violation_rate")?,
            val_nn_accuracy: num("val_nn_accuracy")?,
            val_nn_phase_error: num("val_nn_phase_error")?,
            val_spread: num("val_spread")?,
            images_per_s: num("images_per_s")?,
            epoch_s: num("epoch_s")?,
            val_ref_accuracy: num("val_ref_accuracy")?,
            val_ref_phase_error: num("val_ref_phase_error")?,
        });
    }
    Ok(rows)
}

/// Reads `RUN/metrics.csv` ([`read_metrics_file`]).
pub fn read_metrics(run: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    read_metrics_file(&run_layout::metrics(run))
}

/// Checkpoint state beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Epochs completed.
    pub epoch: usize,
    /// Steps completed.
    pub steps: usize,
    /// The epoch's metrics.
    pub metrics: EpochMetrics,
}

#[expect(
    clippy::cast_possible_wrap,
    reason = "sizes and indices far below isize::MAX"
)]
fn int_tensor(values: &[usize], device: &Device) -> Tensor<1, Int> {
    let v: Vec<i64> = values.iter().map(|&i| i as i64).collect();
    Tensor::from_data(TensorData::new(v, [values.len()]), device)
}

/// The fixed regression targets of [`Objective::PhaseRegression`]: phase k of `num_phases` at
/// angle pi k / (num_phases - 1) on the unit half circle of the first two dimensions,
/// `[phases.len(), dim]`.
pub fn phase_targets(phases: &[u16], num_phases: u16, dim: usize) -> Vec<f32> {
    let span = f32::from(num_phases.saturating_sub(1).max(1));
    let mut out = vec![0f32; phases.len() * dim];
    for (i, &k) in phases.iter().enumerate() {
        let angle = std::f32::consts::PI * f32::from(k) / span;
        out[i * dim] = angle.cos();
        if dim > 1 {
            out[i * dim + 1] = angle.sin();
        }
    }
    out
}

/// [`Objective::PhaseRegression`]'s loss on `3 * batch` uniformly drawn images.
fn regression_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let norm = config.normalization.unwrap_or(Normalization::IDENTITY);
    let ids: Vec<usize> = (0..3 * config.batch)
        .map(|_| index.pair(rng, 0.0).anchor)
        .collect();
    let phases: Vec<u16> = ids.iter().map(|&i| split.keys[i].phase).collect();
    let dim = config.model.embedding;
    let targets = Tensor::<2>::from_data(
        TensorData::new(
            phase_targets(&phases, index.num_phases, dim),
            [ids.len(), dim],
        ),
        device,
    );
    let x = batch_tensor(split, &ids, &norm, device, config.augment.then_some(rng));
    let d = model.forward(x) - targets; // [3b, dim]
    ((d.clone() * d).sum_dim(1).mean().reshape([1]), ids.len())
}

/// One optimizer step's loss and images, for the chosen objective and sampler; `progress` is
/// the share of the run done before this step (the curriculum's clock).
fn step_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    progress: f64,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let b = config.batch;
    let norm = config.normalization.unwrap_or(Normalization::IDENTITY);
    if config.objective == Objective::PhaseRegression {
        return regression_loss(model, split, index, config, rng, device);
    }
    match config.sampler {
        SamplerKind::Random
        | SamplerKind::Adjacent
        | SamplerKind::Curriculum
        | SamplerKind::Mixed => {
            let schedule = NegativeSchedule {
                kind: config.sampler,
                num_phases: index.num_phases,
                adjacent_fraction: config.adjacent_fraction,
                curriculum_fraction: config.curriculum_fraction,
            };
            let triplets: Vec<Triplet> = (0..b)
                .map(|_| {
                    let gap = schedule.max_gap(progress, rng);
                    index.triplet(rng, gap, config.positive_other_episode)
                })
                .collect();
            let mut ids: Vec<usize> = triplets.iter().map(|t| t.anchor).collect();
            ids.extend(triplets.iter().map(|t| t.positive));
            ids.extend(triplets.iter().map(|t| t.negative));
            let x = batch_tensor(split, &ids, &norm, device, config.augment.then_some(rng));
            let e = model.forward(x); // [3b, dim]
            let (a, p, n) = (
                e.clone().narrow(0, 0, b),
                e.clone().narrow(0, b, b),
                e.narrow(0, 2 * b, b),
            );
            (triplet_loss(a, p, n, config.margin), 3 * b)
        }
        SamplerKind::SemiHard | SamplerKind::Hard => {
            let pairs: Vec<_> = (0..b)
                .map(|_| index.pair(rng, config.positive_other_episode))
                .collect();
            let mut ids: Vec<usize> = pairs.iter().map(|p| p.anchor).collect();
            ids.extend(pairs.iter().map(|p| p.positive));
            let x = batch_tensor(split, &ids, &norm, device, config.augment.then_some(rng));
            let e = model.forward(x); // [2b, dim]
            let dim = e.dims()[1];
            let values = e
                .clone()
                .detach()
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32");
            let row = |i: usize| &values[i * dim..(i + 1) * dim];
            let phases: Vec<u16> = (0..2 * b).map(|i| pairs[i % b].phase).collect();
            let d: Vec<Vec<f32>> = (0..b)
                .map(|i| {
                    (0..2 * b)
                        .map(|j| crate::metrics::sq_dist(row(i), row(j)))
                        .collect()
                })
                .collect();
            let d_ap: Vec<f32> = (0..b)
                .map(|i| crate::metrics::sq_dist(row(i), row(b + i)))
                .collect();
            let chosen = mine(&d, &phases, &phases[..b], &d_ap, config.sampler);
            let (anchors, negatives): (Vec<usize>, Vec<usize>) = chosen
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.map(|j| (i, j)))
                .unzip();
            let positives: Vec<usize> = anchors.iter().map(|i| b + i).collect();
            let sel = |ids: &[usize]| e.clone().select(0, int_tensor(ids, device));
            let loss = triplet_loss(
                sel(&anchors),
                sel(&positives),
                sel(&negatives),
                config.margin,
            );
            (loss, 2 * b)
        }
        SamplerKind::Npairs => {
            let pairs = index.distinct_phase_pairs(rng, b, config.positive_other_episode);
            let n = pairs.len();
            let mut ids: Vec<usize> = pairs.iter().map(|p| p.anchor).collect();
            ids.extend(pairs.iter().map(|p| p.positive));
            let x = batch_tensor(split, &ids, &norm, device, config.augment.then_some(rng));
            let e = model.forward(x);
            (
                npairs_loss(e.clone().narrow(0, 0, n), e.narrow(0, n, n), 1e-3),
                2 * n,
            )
        }
    }
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Every epoch's metrics (including epochs done before a resume).
    pub metrics: Vec<EpochMetrics>,
    /// Run directory.
    pub run: PathBuf,
}

/// Progress events.
#[derive(Debug, Clone)]
pub enum TrainProgress {
    /// A step finished.
    Step {
        /// Epoch (1-based).
        epoch: usize,
        /// Step within the epoch (1-based).
        step: usize,
        /// Its loss.
        loss: f32,
        /// Images per second so far this epoch.
        images_per_s: f64,
    },
    /// An epoch finished (epoch 0: the untrained baseline was evaluated).
    Epoch(EpochMetrics),
}

fn save_checkpoint(
    dir: &Path,
    model: &Tcn,
    optim: Option<&ModuleOptimizer>,
    state: &CheckpointState,
) -> Result<(), TrainError> {
    // Write into a fresh sibling, then swap it in: a checkpoint is never half-written.
    let tmp = dir.with_extension("partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    let model_path = tmp.join(run_layout::MODEL_FILE);
    model
        .clone()
        .into_record()
        .save(&model_path)
        .map_err(|e| ckpt_err(&model_path, e))?;
    if let Some(optim) = optim {
        let path = tmp.join(run_layout::OPTIMIZER_FILE);
        optim
            .to_record()
            .save(&path)
            .map_err(|e| ckpt_err(&path, e))?;
    }
    let state_path = tmp.join(run_layout::STATE_FILE);
    std::fs::write(
        &state_path,
        serde_json::to_vec_pretty(state).expect("plain struct"),
    )
    .map_err(|e| ckpt_err(&state_path, e))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| ckpt_err(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| ckpt_err(dir, e))
}

/// Loads the weights of a checkpoint directory into `model`.
pub fn load_model(dir: &Path, model: Tcn) -> Result<Tcn, TrainError> {
    let path = dir.join(run_layout::MODEL_FILE);
    let record = ModuleRecord::load(&path).map_err(|e| ckpt_err(&path, e))?;
    Ok(model.load_record(record))
}

/// How [`train`] treats the run directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunMode {
    /// A new run: the directory must be missing or empty.
    New,
    /// Start over: whatever the directory holds is removed first (`--force`).
    Replace,
    /// Continue from `checkpoints/latest` with the configuration the run was started with
    /// (`--resume`); a run with no checkpoint yet starts from the beginning.
    Resume,
}

/// A run directory and the files in it (layout in the module docs).
struct RunDir {
    root: PathBuf,
    config: PathBuf,
    latest: PathBuf,
    best: PathBuf,
    metrics: PathBuf,
}

impl RunDir {
    /// Opens `root` for `mode`, checks it against `config`, and writes `config.json`.
    fn open(root: &Path, mode: RunMode, config: &TrainConfig) -> Result<Self, TrainError> {
        let dir = Self {
            root: root.to_path_buf(),
            config: run_layout::config(root),
            latest: run_layout::checkpoint(root, Which::Latest),
            best: run_layout::checkpoint(root, Which::Best),
            metrics: run_layout::metrics(root),
        };
        let non_empty = std::fs::read_dir(root).is_ok_and(|mut d| d.next().is_some());
        match mode {
            RunMode::Resume => {
                let stored: TrainConfig = read_json(&dir.config)?;
                if &stored != config {
                    return Err(TrainError::Config(format!(
                        "{}: --resume with a different configuration than the run was started with",
                        dir.config.display()
                    )));
                }
            }
            RunMode::New if non_empty => {
                return Err(TrainError::Config(format!(
                    "{}: already exists; pass --resume to continue it or --force to start over",
                    root.display()
                )));
            }
            RunMode::Replace if non_empty => {
                std::fs::remove_dir_all(root).map_err(|e| ckpt_err(root, e))?;
            }
            RunMode::New | RunMode::Replace => {}
        }
        std::fs::create_dir_all(root).map_err(|e| ckpt_err(root, e))?;
        std::fs::write(
            &dir.config,
            serde_json::to_vec_pretty(config).expect("plain struct"),
        )
        .map_err(|e| ckpt_err(&dir.config, e))?;
        Ok(dir)
    }

    /// The state of `checkpoints/latest`, if there is one.
    fn latest_state(&self) -> Result<Option<CheckpointState>, TrainError> {
        let path = self.latest.join(run_layout::STATE_FILE);
        if path.exists() {
            read_json(&path).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The weights and optimizer of `checkpoints/latest` (whose state is `state`), and the
    /// metrics of the epochs it completed.
    fn load_latest(
        &self,
        model: Tcn,
        optim: ModuleOptimizer,
        state: &CheckpointState,
    ) -> Result<(Tcn, ModuleOptimizer, Vec<EpochMetrics>), TrainError> {
        let model = load_model(&self.latest, model)?;
        let path = self.latest.join(run_layout::OPTIMIZER_FILE);
        let optim =
            optim.load_record(OptimizerRecord::load(&path).map_err(|e| ckpt_err(&path, e))?);
        let metrics = read_metrics(&self.root)?
            .into_iter()
            .filter(|m| m.epoch <= state.epoch)
            .collect();
        Ok((model, optim, metrics))
    }

    /// What survives a failure now: the latest checkpoint, or none.
    fn surviving_checkpoint(&self) -> String {
        if self.latest.exists() {
            self.latest.display().to_string()
        } else {
            "none yet".into()
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, TrainError> {
    let bytes = std::fs::read(path).map_err(|e| ckpt_err(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| ckpt_err(path, e))
}

/// `metrics.csv`, rewritten whole after every epoch (a header and one row per epoch).
struct MetricsWriter {
    path: PathBuf,
    csv: String,
}

impl MetricsWriter {
    /// A file holding `previous` (the epochs a resumed run keeps).
    fn create(path: PathBuf, previous: &[EpochMetrics]) -> Result<Self, TrainError> {
        let mut w = Self {
            path,
            csv: format!("{METRICS_HEADER}\n"),
        };
        for m in previous {
            w.csv.push_str(&m.csv());
            w.csv.push('\n');
        }
        w.flush()?;
        Ok(w)
    }

    fn push(&mut self, m: &EpochMetrics) -> Result<(), TrainError> {
        self.csv.push_str(&m.csv());
        self.csv.push('\n');
        self.flush()
    }

    fn flush(&self) -> Result<(), TrainError> {
        std::fs::write(&self.path, &self.csv).map_err(|e| ckpt_err(&self.path, e))
    }
}

/// The validation metrics of one network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    /// Triplet loss on the fixed validation triplets.
    pub loss: f64,
    /// Fraction of them violating the margin.
    pub violation_rate: f64,
    /// Cross-episode 1-NN phase accuracy.
    pub nn_accuracy: f64,
    /// Mean |phase difference| of the cross-episode 1-NN.
    pub nn_phase_error: f64,
    /// Spread of the embeddings around their centroid.
    pub spread: f64,
    /// Reference-sequence 1-NN accuracy in the robot view (NaN without one).
    pub ref_accuracy: f64,
    /// Its mean |phase difference|.
    pub ref_phase_error: f64,
}

/// Evaluates networks on the validation split with fixed triplets.
struct Validator<'a> {
    split: &'a DecodedSplit,
    triplets: Vec<Triplet>,
    norm: Normalization,
    device: Device,
    dim: usize,
    margin: f32,
    num_phases: u16,
    robot_view: Option<u16>,
}

impl<'a> Validator<'a> {
    fn new(
        split: &'a DecodedSplit,
        config: &TrainConfig,
        dataset: &Dataset,
        device: Device,
    ) -> Self {
        let num_phases = dataset.info().num_phases;
        let robot_view = robot_view(dataset);
        let index = PhaseIndex::new(&split.keys, num_phases);
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, VALIDATION_STREAM));
        let triplets = (0..config.val_triplets)
            .map(|_| index.triplet(&mut rng, num_phases - 1, config.positive_other_episode))
            .collect();
        Self {
            split,
            triplets,
            norm: config.normalization.unwrap_or(Normalization::IDENTITY),
            device,
            dim: config.model.embedding,
            margin: config.margin,
            num_phases,
            robot_view,
        }
    }

    /// `model` is an inference copy (`model.valid()`).
    /// A validation split with fewer than two episodes has no reference-sequence score (NaN);
    /// one with an incomplete sequence is an error.
    fn evaluate(&self, model: &Tcn) -> Result<Validation, TrainError> {
        let values = embed_split(model, self.split, &self.norm, &self.device, 64);
        let (loss, violation_rate) = triplet_stats(&values, self.dim, &self.triplets, self.margin);
        let nn = cross_episode_nn(&values, self.dim, &self.split.keys);
        let (nn_accuracy, nn_phase_error) = nn_accuracy_and_error(&nn, &self.split.keys);
        let spread = spread(&values, self.dim);
        let embeddings = Embeddings {
            dim: self.dim,
            values,
            keys: self.split.keys.clone(),
        };
        let (ref_accuracy, ref_phase_error) = match self
            .robot_view
            .map(|v| reference_sequence_nn(&embeddings, self.num_phases, v, v))
        {
            None | Some(Err(MetricsError::TooFewEpisodes(_))) => (f64::NAN, f64::NAN),
            Some(Ok(stats)) => (stats.accuracy, stats.mean_abs_error),
            Some(Err(e)) => return Err(TrainError::Validation(e)),
        };
        Ok(Validation {
            loss,
            violation_rate,
            nn_accuracy,
            nn_phase_error,
            spread,
            ref_accuracy,
            ref_phase_error,
        })
    }
}

impl EpochMetrics {
    fn new(epoch: usize, steps: usize, train_loss: f64, v: Validation) -> Self {
        Self {
            epoch,
            steps,
            train_loss,
            val_loss: v.loss,
            val_violation_rate: v.violation_rate,
            val_nn_accuracy: v.nn_accuracy,
            val_nn_phase_error: v.nn_phase_error,
            val_spread: v.spread,
            images_per_s: 0.0,
            epoch_s: 0.0,
            val_ref_accuracy: v.ref_accuracy,
            val_ref_phase_error: v.ref_phase_error,
        }
    }

    /// What the best checkpoint maximizes: the reference-sequence accuracy where the dataset
    /// has a robot view (the policy's question), else the cross-episode accuracy.
    pub fn score(&self) -> f64 {
        if self.val_ref_accuracy.is_finite() {
            self.val_ref_accuracy
        } else {
            self.val_nn_accuracy
        }
    }
}

/// The configuration `train` runs: `normalization` filled from the training split's
/// statistics when missing; the counts and the image size checked.
fn resolved_config(config: &TrainConfig, dataset: &Dataset) -> Result<TrainConfig, TrainError> {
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
    let image = &dataset.info().image;
    config
        .model
        .check_input(image.width as usize, image.height as usize)
        .map_err(|e| TrainError::Config(format!("{}: {e}", config.data.display())))?;
    let mut config = config.clone();
    if config.normalization.is_none() {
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
        config.normalization = Some(Normalization {
            mean: f(split.pixel_mean),
            std: f(split.pixel_std).map(|s| s.max(1e-3)),
        });
    }
    Ok(config)
}

/// The best validation score of the trained epochs (`-inf` before the first).
fn best_score(metrics: &[EpochMetrics]) -> f64 {
    metrics
        .iter()
        .filter(|m| m.epoch > 0)
        .map(EpochMetrics::score)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The view a dataset marks as the robot's, if any.
fn robot_view(dataset: &Dataset) -> Option<u16> {
    dataset
        .info()
        .views
        .iter()
        .find(|v| v.is_robot_view)
        .map(|v| v.index)
}

/// Trains `config` into the run directory `run`, treated as `mode` says.
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn train(
    config: &TrainConfig,
    run: &Path,
    mode: RunMode,
    mut progress: impl FnMut(TrainProgress),
) -> Result<TrainSummary, TrainError> {
    let dataset = Dataset::open(&config.data)?;
    let config = &resolved_config(config, &dataset)?;
    let dir = RunDir::open(run, mode, config)?;

    // Data: decoded once, kept in memory.
    let train_split = dataset.load_split(&config.train_split)?;
    let val_split = dataset.load_split(&config.val_split)?;
    let num_phases = dataset.info().num_phases;
    let mut train_index = PhaseIndex::new(&train_split.keys, num_phases);
    train_index.same_view_positives = config.positive_same_view;
    if let Some(view) = robot_view(&dataset) {
        train_index.set_robot_anchors(view, config.robot_anchor_fraction);
    }

    let base = config.device.device()?;
    let validator = Validator::new(&val_split, config, &dataset, base.clone());
    let device = base.autodiff();
    device.seed(config.seed);
    let mut model = config.model.init(&device);
    if let Some(from) = &config.init_from {
        // Warm start (e.g. `adjacent` after `random`): weights only, a fresh optimizer.
        model = load_model(&run_layout::checkpoint(from, Which::Best), model)?;
    }
    let mut optim = AdamConfig::new().with_epsilon(config.adam_epsilon).init();
    let (mut start_epoch, mut steps, mut metrics) = (0, 0, Vec::new());
    if mode == RunMode::Resume
        && let Some(state) = dir.latest_state()?
    {
        (model, optim, metrics) = dir.load_latest(model, optim, &state)?;
        (start_epoch, steps) = (state.epoch, state.steps);
    }
    let mut csv = MetricsWriter::create(dir.metrics.clone(), &metrics)?;
    if metrics.is_empty() {
        // Epoch 0: the untrained network, the baseline of every learning curve.
        let m = EpochMetrics::new(0, 0, f64::NAN, validator.evaluate(&model.valid())?);
        csv.push(&m)?;
        progress(TrainProgress::Epoch(m.clone()));
        metrics.push(m);
    }
    let mut best_accuracy = best_score(&metrics);
    let total_steps = config.epochs * config.steps_per_epoch;

    for epoch in start_epoch + 1..=config.epochs {
        // Each epoch's randomness derives from (seed, epoch): resuming replays it exactly.
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, epoch as u64));
        let started = Instant::now();
        let (mut images, mut loss_sum) = (0usize, 0.0f64);
        for step in 1..=config.steps_per_epoch {
            let done = steps as f64 / total_steps.max(1) as f64;
            let (loss, n) = step_loss(
                &model,
                &train_split,
                &train_index,
                config,
                done,
                &mut rng,
                &device,
            );
            let value = loss.clone().into_scalar::<f32>();
            if !value.is_finite() {
                return Err(TrainError::NonFinite {
                    epoch,
                    step,
                    value,
                    checkpoint: dir.surviving_checkpoint(),
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            let lr = config.lr_schedule.lr(config.lr, steps, total_steps);
            model = optim.step(lr, model, grads);
            images += n;
            loss_sum += f64::from(value);
            steps += 1;
            progress(TrainProgress::Step {
                epoch,
                step,
                loss: value,
                images_per_s: images as f64 / started.elapsed().as_secs_f64().max(1e-9),
            });
        }
        let train_time = started.elapsed().as_secs_f64();
        let mut m = EpochMetrics::new(
            epoch,
            steps,
            loss_sum / config.steps_per_epoch as f64,
            validator.evaluate(&model.valid())?,
        );
        m.images_per_s = images as f64 / train_time.max(1e-9);
        m.epoch_s = started.elapsed().as_secs_f64();
        let state = CheckpointState {
            epoch,
            steps,
            metrics: m.clone(),
        };
        save_checkpoint(&dir.latest, &model, Some(&optim), &state)?;
        if m.score() > best_accuracy {
            best_accuracy = m.score();
            save_checkpoint(&dir.best, &model, None, &state)?;
        }
        csv.push(&m)?;
        progress(TrainProgress::Epoch(m.clone()));
        metrics.push(m);
    }
    Ok(TrainSummary {
        metrics,
        run: run.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_files_read_by_header_and_report_bad_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        // A file from before the nn-error and reference-sequence columns, columns reordered.
        std::fs::write(
            &path,
            "steps,epoch,train_loss,val_loss,val_violation_rate,val_nn_accuracy,val_spread,images_per_s,epoch_s\n\
             0,0,NaN,0.2,1.0,0.1,0.0,0.0,0.0\n100,1,0.5,0.15,0.6,0.2,0.3,120.5,50.0\n",
        )
        .unwrap();
        let rows = read_metrics_file(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[1].epoch, rows[1].steps), (1, 100));
        assert!((rows[1].val_nn_accuracy - 0.2).abs() < 1e-12);
        assert!(rows[0].train_loss.is_nan() && rows[1].val_ref_accuracy.is_nan());
        // What training writes reads back exactly (to the printed precision).
        let written = format!("{METRICS_HEADER}\n{}\n", rows[1].csv());
        std::fs::write(&path, written).unwrap();
        let again = read_metrics_file(&path).unwrap();
        assert_eq!(again[0].csv(), rows[1].csv());

        std::fs::write(&path, format!("{METRICS_HEADER}\n1,100,0.5,x\n")).unwrap();
        let err = read_metrics_file(&path).unwrap_err().to_string();
        assert!(
            err.contains("metrics.csv") && err.contains("line 2") && err.contains("val_loss"),
            "{err}"
        );
        std::fs::write(&path, "epoch,steps\n1,100\n").unwrap();
        let err = read_metrics_file(&path).unwrap_err().to_string();
        assert!(err.contains("line 1: no column train_loss"), "{err}");
    }
}
