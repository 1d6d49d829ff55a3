//! The training loop: samplers -> TCN -> loss -> Adam, with per-epoch validation, learning
//! curves (`metrics.csv`), checkpoints (latest and best, each with the typed config beside
//! it), exact `--resume` at epoch boundaries, and a clear stop on a non-finite loss.
//!
//! Run directory:
//! ```text
//! RUN/config.json                  TrainConfig (typed, complete)
//! RUN/metrics.csv                  one row per epoch
//! RUN/checkpoints/latest/{model.bpk, optimizer.bpk, state.json}
//! RUN/checkpoints/best/{model.bpk, state.json}
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, OptimizerRecord};
use burn::store::ModuleRecord;
use burn::tensor::{Device, Int, Tensor, TensorData};
use phasebench_dataset::fixture::derive_seed;
use phasebench_dataset::{Dataset, DecodedSplit};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{PhaseIndex, SamplerKind, Triplet, mine};
use crate::loss::{npairs_loss, triplet_loss};
use crate::metrics::{cross_episode_nn, nn_accuracy_and_error, spread, triplet_stats};
use crate::model::{ModelConfig, Tcn};

/// Compute device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
            #[allow(unreachable_patterns)]
            other => Err(TrainError::Config(format!(
                "--device {other:?} needs phasebench built with `--features phasebench-train/{}`",
                format!("{other:?}").to_lowercase()
            ))),
        }
    }
}

/// Everything that determines a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
}

/// Per-channel input normalization.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// RGB mean.
    pub mean: [f32; 3],
    /// RGB standard deviation.
    pub std: [f32; 3],
}

impl Normalization {
    /// No normalization.
    pub const IDENTITY: Self = Self {
        mean: [0.0; 3],
        std: [1.0; 3],
    };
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
        }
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
}

const METRICS_HEADER: &str = "epoch,steps,train_loss,val_loss,val_violation_rate,val_nn_accuracy,val_nn_phase_error,val_spread,images_per_s,epoch_s";

impl EpochMetrics {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.2},{:.3}",
            self.epoch,
            self.steps,
            self.train_loss,
            self.val_loss,
            self.val_violation_rate,
            self.val_nn_accuracy,
            self.val_nn_phase_error,
            self.val_spread,
            self.images_per_s,
            self.epoch_s
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        Some(Self {
            epoch: f.first()?.parse().ok()?,
            steps: f.get(1)?.parse().ok()?,
            train_loss: f.get(2)?.parse().ok()?,
            val_loss: f.get(3)?.parse().ok()?,
            val_violation_rate: f.get(4)?.parse().ok()?,
            val_nn_accuracy: f.get(5)?.parse().ok()?,
            val_nn_phase_error: f.get(6)?.parse().ok()?,
            val_spread: f.get(7)?.parse().ok()?,
            images_per_s: f.get(8)?.parse().ok()?,
            epoch_s: f.get(9)?.parse().ok()?,
        })
    }
}

/// Reads `RUN/metrics.csv`.
pub fn read_metrics(run: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    let path = run.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| ckpt_err(&path, e))?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(EpochMetrics::parse)
        .collect())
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

/// Converts images `[N, H, W, 3]` u8 (selected by `indices`) into `[B, 3, H, W]` floats,
/// normalized per channel, optionally jittered (before normalization).
pub fn batch_tensor(
    split: &DecodedSplit,
    indices: &[usize],
    norm: &Normalization,
    device: &Device,
    augment: Option<&mut ChaCha8Rng>,
) -> Tensor<4> {
    let (h, w) = (split.height as usize, split.width as usize);
    let mut data = vec![0f32; indices.len() * 3 * h * w];
    let mut rng = augment;
    for (b, &i) in indices.iter().enumerate() {
        let img = split.image(i);
        let (gain, bias, flip) = match rng.as_deref_mut() {
            Some(r) => (
                r.random_range(0.8f32..1.2),
                r.random_range(-0.1f32..0.1),
                r.random_bool(0.5),
            ),
            None => (1.0, 0.0, false),
        };
        let out = &mut data[b * 3 * h * w..(b + 1) * 3 * h * w];
        for y in 0..h {
            for x in 0..w {
                let sx = if flip { w - 1 - x } else { x };
                let px = &img[(y * w + sx) * 3..(y * w + sx) * 3 + 3];
                for c in 0..3 {
                    let v = (f32::from(px[c]) / 255.0 * gain + bias).clamp(0.0, 1.0);
                    out[c * h * w + y * w + x] = (v - norm.mean[c]) / norm.std[c];
                }
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [indices.len(), 3, h, w]), device)
}

/// Embeds every image of `split` with `model` (an inference copy), batched: `[N, dim]`.
pub fn embed_split(
    model: &Tcn,
    split: &DecodedSplit,
    norm: &Normalization,
    device: &Device,
    batch: usize,
) -> Vec<f32> {
    let mut out = Vec::new();
    let all: Vec<usize> = (0..split.len()).collect();
    for chunk in all.chunks(batch.max(1)) {
        let e = model.forward(batch_tensor(split, chunk, norm, device, None));
        out.extend(e.into_data().try_to_vec::<f32>().expect("f32 embeddings"));
    }
    out
}

fn int_tensor(values: &[usize], device: &Device) -> Tensor<1, Int> {
    let v: Vec<i64> = values.iter().map(|&i| i as i64).collect();
    Tensor::from_data(TensorData::new(v, [values.len()]), device)
}

/// One optimizer step's loss and images, for the chosen sampler.
fn step_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let b = config.batch;
    let norm = config.normalization.unwrap_or(Normalization::IDENTITY);
    match config.sampler {
        SamplerKind::Random | SamplerKind::Adjacent => {
            let triplets: Vec<Triplet> = (0..b)
                .map(|_| index.triplet(rng, config.sampler, config.positive_other_episode))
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
    optim: Option<&burn::optim::ModuleOptimizer>,
    state: &CheckpointState,
) -> Result<(), TrainError> {
    // Write into a fresh sibling, then swap it in: a checkpoint is never half-written.
    let tmp = dir.with_extension("partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    let model_path = tmp.join("model.bpk");
    model
        .clone()
        .into_record()
        .save(&model_path)
        .map_err(|e| ckpt_err(&model_path, e))?;
    if let Some(optim) = optim {
        let path = tmp.join("optimizer.bpk");
        optim
            .to_record()
            .save(&path)
            .map_err(|e| ckpt_err(&path, e))?;
    }
    let state_path = tmp.join("state.json");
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
    let path = dir.join("model.bpk");
    let record = ModuleRecord::load(&path).map_err(|e| ckpt_err(&path, e))?;
    Ok(model.load_record(record))
}

/// Trains `config` into `run`. With `resume`, continues from `run/checkpoints/latest`.
#[allow(clippy::too_many_lines)] // the loop, in order
pub fn train(
    config: &TrainConfig,
    run: &Path,
    resume: bool,
    force: bool,
    mut progress: impl FnMut(TrainProgress),
) -> Result<TrainSummary, TrainError> {
    let dataset = Dataset::open(&config.data)?;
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
        let f = |v: [f64; 3]| v.map(|x| x as f32);
        config.normalization = Some(Normalization {
            mean: f(split.pixel_mean),
            std: f(split.pixel_std).map(|s| s.max(1e-3)),
        });
    }
    let config = &config;
    let norm = config.normalization.unwrap_or(Normalization::IDENTITY);
    if config.batch == 0 || config.steps_per_epoch == 0 || config.epochs == 0 {
        return Err(TrainError::Config(
            "--batch, --steps-per-epoch and --epochs must be at least 1".into(),
        ));
    }
    let config_path = run.join("config.json");
    let latest = run.join("checkpoints/latest");
    let best = run.join("checkpoints/best");
    let metrics_path = run.join("metrics.csv");
    if resume {
        let stored: TrainConfig = serde_json::from_slice(
            &std::fs::read(&config_path).map_err(|e| ckpt_err(&config_path, e))?,
        )
        .map_err(|e| ckpt_err(&config_path, e))?;
        if &stored != config {
            return Err(TrainError::Config(format!(
                "{}: --resume with a different configuration than the run was started with",
                config_path.display()
            )));
        }
    } else if run.exists()
        && std::fs::read_dir(run)
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        if !force {
            return Err(TrainError::Config(format!(
                "{}: already exists; pass --resume to continue it or --force to start over",
                run.display()
            )));
        }
        std::fs::remove_dir_all(run).map_err(|e| ckpt_err(run, e))?;
    }
    std::fs::create_dir_all(run).map_err(|e| ckpt_err(run, e))?;
    std::fs::write(
        &config_path,
        serde_json::to_vec_pretty(config).expect("plain struct"),
    )
    .map_err(|e| ckpt_err(&config_path, e))?;

    // Data: decoded once, kept in memory.
    let num_phases = dataset.info().num_phases;
    let train_split = dataset.load_split(&config.train_split)?;
    let val_split = dataset.load_split(&config.val_split)?;
    config
        .model
        .check_input(train_split.width as usize, train_split.height as usize)
        .map_err(|e| TrainError::Config(format!("{}: {e}", config.data.display())))?;
    let mut train_index = PhaseIndex::new(&train_split.keys, num_phases);
    train_index.same_view_positives = config.positive_same_view;
    let val_index = PhaseIndex::new(&val_split.keys, num_phases);
    let mut val_rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, u64::MAX));
    let val_triplets: Vec<Triplet> = (0..config.val_triplets)
        .map(|_| {
            val_index.triplet(
                &mut val_rng,
                SamplerKind::Random,
                config.positive_other_episode,
            )
        })
        .collect();

    let base = config.device.device()?;
    let device = base.clone().autodiff();
    device.seed(config.seed);
    let mut model = config.model.init(&device);
    if let Some(from) = &config.init_from {
        // Warm start (e.g. `adjacent` after `random`): weights only, a fresh optimizer.
        model = load_model(&from.join("checkpoints/best"), model)?;
    }
    let mut optim = AdamConfig::new().with_epsilon(config.adam_epsilon).init();
    let mut metrics: Vec<EpochMetrics> = Vec::new();
    let mut start_epoch = 0;
    let mut steps = 0;
    if resume && latest.join("state.json").exists() {
        let state_path = latest.join("state.json");
        let state: CheckpointState = serde_json::from_slice(
            &std::fs::read(&state_path).map_err(|e| ckpt_err(&state_path, e))?,
        )
        .map_err(|e| ckpt_err(&state_path, e))?;
        model = load_model(&latest, model)?;
        let opt_path = latest.join("optimizer.bpk");
        optim = optim
            .load_record(OptimizerRecord::load(&opt_path).map_err(|e| ckpt_err(&opt_path, e))?);
        start_epoch = state.epoch;
        steps = state.steps;
        metrics = read_metrics(run)?
            .into_iter()
            .filter(|m| m.epoch <= state.epoch)
            .collect();
    }
    let mut csv = String::from(METRICS_HEADER);
    csv.push('\n');
    for m in &metrics {
        csv.push_str(&m.csv());
        csv.push('\n');
    }
    std::fs::write(&metrics_path, &csv).map_err(|e| ckpt_err(&metrics_path, e))?;
    let evaluate = |model: &Tcn| {
        let embeddings = embed_split(model, &val_split, &norm, &base, 64);
        let dim = config.model.embedding;
        let (loss, violation) = triplet_stats(&embeddings, dim, &val_triplets, config.margin);
        let nn = cross_episode_nn(&embeddings, dim, &val_split.keys);
        let (accuracy, phase_error) = nn_accuracy_and_error(&nn, &val_split.keys);
        (
            loss,
            violation,
            accuracy,
            phase_error,
            spread(&embeddings, dim),
        )
    };
    if metrics.is_empty() {
        // Epoch 0: the untrained network, the baseline of every learning curve.
        let (val_loss, val_violation_rate, val_nn_accuracy, val_nn_phase_error, val_spread) =
            evaluate(&model.valid());
        let m = EpochMetrics {
            epoch: 0,
            steps: 0,
            train_loss: f64::NAN,
            val_loss,
            val_violation_rate,
            val_nn_accuracy,
            val_nn_phase_error,
            val_spread,
            images_per_s: 0.0,
            epoch_s: 0.0,
        };
        csv.push_str(&m.csv());
        csv.push('\n');
        std::fs::write(&metrics_path, &csv).map_err(|e| ckpt_err(&metrics_path, e))?;
        progress(TrainProgress::Epoch(m.clone()));
        metrics.push(m);
    }
    let mut best_accuracy = metrics
        .iter()
        .filter(|m| m.epoch > 0)
        .map(|m| m.val_nn_accuracy)
        .fold(f64::NEG_INFINITY, f64::max);

    for epoch in start_epoch + 1..=config.epochs {
        // Each epoch's randomness derives from (seed, epoch): resuming replays it exactly.
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, epoch as u64));
        let started = Instant::now();
        let mut images = 0usize;
        let mut loss_sum = 0.0f64;
        for step in 1..=config.steps_per_epoch {
            let (loss, n) = step_loss(
                &model,
                &train_split,
                &train_index,
                config,
                &mut rng,
                &device,
            );
            let value = loss.clone().into_scalar::<f32>();
            if !value.is_finite() {
                return Err(TrainError::NonFinite {
                    epoch,
                    step,
                    value,
                    checkpoint: if latest.exists() {
                        latest.display().to_string()
                    } else {
                        "none yet".into()
                    },
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(config.lr, model, grads);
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
        let (val_loss, val_violation_rate, val_nn_accuracy, val_nn_phase_error, val_spread) =
            evaluate(&model.valid());
        let m = EpochMetrics {
            epoch,
            steps,
            train_loss: loss_sum / config.steps_per_epoch as f64,
            val_loss,
            val_violation_rate,
            val_nn_accuracy,
            val_nn_phase_error,
            val_spread,
            images_per_s: images as f64 / train_time.max(1e-9),
            epoch_s: started.elapsed().as_secs_f64(),
        };
        let state = CheckpointState {
            epoch,
            steps,
            metrics: m.clone(),
        };
        save_checkpoint(&latest, &model, Some(&optim), &state)?;
        if m.val_nn_accuracy > best_accuracy {
            best_accuracy = m.val_nn_accuracy;
            save_checkpoint(&best, &model, None, &state)?;
        }
        csv.push_str(&m.csv());
        csv.push('\n');
        std::fs::write(&metrics_path, &csv).map_err(|e| ckpt_err(&metrics_path, e))?;
        progress(TrainProgress::Epoch(m.clone()));
        metrics.push(m);
    }
    Ok(TrainSummary {
        metrics,
        run: run.to_path_buf(),
    })
}
