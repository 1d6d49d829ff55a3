//! The training loop: samplers -> TCN -> loss -> Adam, with per-epoch validation, learning
//! curves (`metrics.csv`), checkpoints (latest and best, each with the typed config beside
//! it), exact `--resume` at epoch boundaries, and a clear stop on a non-finite loss.
//!
//! Rooms: the configuration (`config`: [`TrainConfig`] and what it names), the objectives
//! (`objective`: one loss function per sampler family, and the supervised ceiling's), the run
//! directory and checkpoints (`run_dir`), the learning curves (`curves`: `metrics.csv`, its
//! one writer and reader), validation (`validation`), and [`train`] here, the loop that ties
//! them. The run directory's layout: [`crate::run_layout`].

mod config;
mod curves;
mod inputs;
mod objective;
mod run_dir;
mod validation;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use phasebench_dataset::seed::derive_seed;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use config::{DeviceKind, LeRobotData, LrSchedule, Objective, RecordedSplits, TrainConfig};
pub use curves::{EpochMetrics, checkpoint_score, read_metrics, read_metrics_file};
pub use objective::phase_targets;
pub use run_dir::{CheckpointState, RunMode, load_model};
pub use validation::Validation;

use crate::data::PhaseIndex;
use crate::model::Tcn;
use crate::run_layout;
use crate::run_layout::Which;
use config::resolved_config;
use curves::{MetricsWriter, best_score};
use inputs::TrainData;
use objective::step_loss;
use phasebench_metrics::MetricsError;
use run_dir::{RunDir, save_checkpoint};
use validation::Validator;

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
    /// `--resume` on other convolution kernels than the run's checkpoint was trained on.
    #[error(
        "{checkpoint}: trained on the {was} convolution kernels, this process would continue on {now}, whose float rounding differs; resume with PHASEBENCH_KERNELS={was} (if this CPU runs them) or start a new run"
    )]
    KernelsChanged {
        /// The checkpoint's state file.
        checkpoint: PathBuf,
        /// The kernels it recorded.
        was: String,
        /// The kernels this process runs.
        now: String,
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

pub(crate) fn ckpt_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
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

/// The training split's sequences as `config` samples them, refused before any step if the
/// objective cannot draw from them.
fn train_index(config: &TrainConfig, data: &TrainData) -> Result<PhaseIndex, TrainError> {
    let mut index = PhaseIndex::new(&data.train.keys, data.num_phases);
    index.same_view_positives = config.positive_same_view;
    if let Some(time) = data.time {
        index
            .set_time(time)
            .map_err(|e| data.config_error(&config.train_split, &e))?;
    }
    if let Some(view) = data.robot_view {
        index.set_robot_anchors(view, config.robot_anchor_fraction);
    }
    objective::check_split(config, &index)?;
    Ok(index)
}

/// The network a run starts from: drawn on the CPU (flex's generator, seeded) whatever the
/// device, or the `init_from` run's best weights, then moved to `device`: a run starts from
/// the same weights on flex, wgpu or cuda.
fn initial_model(config: &TrainConfig, device: &Device) -> Result<Tcn, TrainError> {
    let host = Device::flex().autodiff();
    host.seed(config.seed);
    let mut model = config.model.init(&host);
    if let Some(from) = &config.init_from {
        // Warm start (e.g. `adjacent` after `random`): weights only, a fresh optimizer.
        model =
            load_model(&run_layout::checkpoint(from, Which::Best), model)?.with_sequential_ids();
    }
    if config.device != DeviceKind::Flex {
        // burn draws a parameter lazily, at its first use, on the device it lives on: the
        // record draws them here, on the host, and loading it into a network on the device
        // moves them (as leaves of the device's graph; `to_device` would make each a node
        // of the host's graph, consumed by the first backward pass).
        model = config.model.init(device).load_record(model.into_record());
    }
    Ok(model)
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
    // Refused before the data is read (a LeRobot dataset's video can take minutes).
    RunDir::check_new(run, mode)?;
    // Data: decoded once, kept in memory.
    let data = TrainData::load(config)?;
    let config = &resolved_config(config, &data.facts())?;
    let train_index = train_index(config, &data)?;
    let dir = RunDir::open(run, mode, config)?;
    let train_split = &data.train;

    let base = config.device.device()?;
    let validator = Validator::new(&data, config, base.clone())?;
    let device = base.autodiff();
    let mut model = initial_model(config, &device)?;
    let mut optim = AdamConfig::new().with_epsilon(config.adam_epsilon).init();
    let (mut start_epoch, mut steps, mut metrics) = (0, 0, Vec::new());
    let kernels = run_dir::kernels_name(config.device);
    if mode == RunMode::Resume
        && let Some(state) = dir.resumable_state(&kernels)?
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
    let mut best_accuracy = best_score(&metrics, config.best_min_voc);
    let mut has_best = dir.best.exists();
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
                train_split,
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
            kernels: Some(kernels.clone()),
        };
        save_checkpoint(&dir.latest, &model, Some(&optim), &state)?;
        // The first trained epoch is the best until one scores higher, so that a run whose
        // score is undefined (NaN: a validation split of one label-free episode) has one.
        let score = m.score(config.best_min_voc);
        if score > best_accuracy || !has_best {
            if !score.is_nan() {
                best_accuracy = score;
            }
            has_best = true;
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
