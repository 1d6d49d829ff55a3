//! `phasebench train ...`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use phasebench_dataset::source::DataSource;
use phasebench_train::data::SamplerKind;
use phasebench_train::model::{ConvInit, ModelPreset, Pooling};
use phasebench_train::training::{
    DeviceKind, EpochMetrics, LeRobotData, LrSchedule, Objective, RunMode, TrainConfig,
    TrainProgress, train,
};

/// The defaults of every training option: those of [`TrainConfig::new`], not repeated here.
fn defaults() -> TrainConfig {
    TrainConfig::new(PathBuf::new(), SamplerKind::Random)
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A complete training configuration (TOML, the fields of the run's `config.json`; see
    /// `lab/configs/`). Unknown keys are refused. The tuning flags conflict with it;
    /// `--data` overrides its `data`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Dataset directory, or URL (URL@REVISION) downloaded and verified into the cache, or
    /// lerobot:DIR, a LeRobot v3.0 dataset (label-free: the cameras of one timestamp are the
    /// positives, negatives lie a phase of normalized time away; see docs/lerobot.md).
    #[arg(long, required_unless_present = "config")]
    data: Option<String>,
    /// lerobot:DIR: the camera features to train on, as views 0, 1, ... (NAME or
    /// observation.images.NAME; default every camera). View 0 is validated on.
    #[arg(long, value_delimiter = ',')]
    cameras: Vec<String>,
    /// lerobot:DIR: center-crop every frame to a square and resize it to this side.
    #[arg(long, value_parser = clap::value_parser!(u32).range(phasebench_dataset::image::RESOLUTION_ARG_RANGE))]
    resize: Option<u32>,
    /// lerobot:DIR: the seed of the seeded train / val / test rule by episode index (used where
    /// the dataset's own splits name no train and val; the run records it and the episodes).
    #[arg(long)]
    split_seed: Option<u64>,
    /// lerobot:DIR: phases of normalized time per episode; a negative lies at least one
    /// phase's length (ceil(frames / phases)) from its anchor.
    #[arg(long)]
    time_phases: Option<u16>,
    /// lerobot:DIR with one camera: positives within this many phases' length of the anchor.
    #[arg(long)]
    positive_window: Option<f64>,
    /// Negative sampler (random: the paper's).
    #[arg(long, conflicts_with = "config", value_enum, default_value_t = defaults().sampler)]
    sampler: SamplerKind,
    /// Network preset.
    #[arg(long, conflicts_with = "config", value_enum, default_value_t = ModelPreset::Paper)]
    model: ModelPreset,
    /// Spatial softmax temperature (overrides the preset's).
    #[arg(long, conflicts_with = "config")]
    softmax_temperature: Option<f32>,
    /// Pooling before the fully connected layer (overrides the preset's: the paper's spatial
    /// softmax).
    #[arg(long, conflicts_with = "config", value_enum)]
    pooling: Option<Pooling>,
    /// Objective: triplet (time-contrastive), cycle-consistency (TCC: whole sequences of two
    /// episodes aligned, self-supervised), triplet-cycle (both in one step),
    /// phase-regression or phase-classification (supervised ceilings that use the phase labels).
    #[arg(long, conflicts_with = "config", value_enum, default_value_t = defaults().objective)]
    objective: Objective,
    /// `mixed` sampler: probability of an adjacent negative.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().adjacent_fraction)]
    adjacent_fraction: f64,
    /// `curriculum` sampler: share of the run over which the negatives' window shrinks from
    /// every phase to +-1.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().curriculum_fraction)]
    curriculum_fraction: f64,
    /// Learning-rate schedule.
    #[arg(long, conflicts_with = "config", value_enum, default_value_t = defaults().lr_schedule)]
    lr_schedule: LrSchedule,
    /// Drop the bias of the fully connected layer (the paper's network has one).
    #[arg(long, conflicts_with = "config")]
    no_fc_bias: bool,
    /// Convolution initialization (overrides the preset's: torch, PyTorch's default).
    #[arg(long, conflicts_with = "config", value_enum)]
    conv_init: Option<ConvInit>,
    /// Epochs.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().epochs)]
    epochs: usize,
    /// Optimizer steps per epoch.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().steps_per_epoch)]
    steps_per_epoch: usize,
    /// Triplets (or pairs) per step.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().batch)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().lr)]
    lr: f64,
    /// Triplet margin.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().margin)]
    margin: f32,
    /// Probability of drawing the positive from another episode (else another view).
    #[arg(long, conflicts_with = "config", default_value_t = defaults().positive_other_episode)]
    positive_other_episode: f64,
    /// Positives from another episode keep the anchor's view.
    #[arg(long, conflicts_with = "config")]
    positive_same_view: bool,
    /// Probability that an anchor is a robot-view image (its negatives then are too); 0: the
    /// paper's uniform anchors.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().robot_anchor_fraction)]
    robot_anchor_fraction: f64,
    /// Warm start from the best checkpoint of this run (weights only; same --model).
    #[arg(long, conflicts_with = "config")]
    init_from: Option<PathBuf>,
    /// The best checkpoint keeps the ordering: an epoch with validation VOC below this never
    /// beats one at or above it (without it: the highest reference-sequence 1-NN).
    #[arg(long, conflicts_with = "config")]
    best_min_voc: Option<f64>,
    /// Brightness/contrast jitter and horizontal flips.
    #[arg(long, conflicts_with = "config")]
    augment: bool,
    /// Validation triplets.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().val_triplets)]
    val_triplets: usize,
    /// Seed.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().seed)]
    seed: u64,
    /// Training split.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().train_split)]
    train_split: String,
    /// Validation split.
    #[arg(long, conflicts_with = "config", default_value_t = defaults().val_split)]
    val_split: String,
    /// Device (GPU backends need phasebench built with the matching cargo feature); with
    /// --config, replaces the config's `device` (default: the config's, else flex).
    #[arg(long, value_enum)]
    device: Option<DeviceKind>,
    /// Run directory (config, metrics.csv, checkpoints).
    #[arg(long)]
    out: PathBuf,
    /// Continue the run at --out from its latest checkpoint.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Replace an existing run at --out.
    #[arg(long)]
    force: bool,
}

pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    let mut config = match &args.config {
        Some(path) => TrainConfig::from_toml_file(path)?,
        None => config_from_flags(args)?,
    };
    if let Some(data) = &args.data {
        match data.parse::<DataSource>()? {
            DataSource::LeRobot(dir) => {
                config.data = dir;
                config.lerobot.get_or_insert_with(LeRobotData::default);
            }
            DataSource::Phasebench(_) => {
                config.data = crate::remote_cmd::resolve_data(data)?;
                config.lerobot = None;
            }
        }
    }
    apply_lerobot_flags(args, &mut config)?;
    if let Some(device) = args.device {
        config.device = device;
    }
    let mode = RunMode::from_flags(args.force, args.resume);
    let total = (config.epochs * config.steps_per_epoch) as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    eprintln!("{EPOCH_HEADER}");
    let summary = train(&config, &args.out, mode, |p| match p {
        TrainProgress::Step {
            epoch,
            step,
            loss,
            images_per_s,
        } => {
            bar.set_position(((epoch - 1) * config.steps_per_epoch + step) as u64);
            bar.set_message(format!(
                "epoch {epoch}, loss {loss:.4}, {images_per_s:.0} images/s"
            ));
        }
        TrainProgress::Epoch(m) => bar.suspend(|| eprintln!("{}", epoch_line(&m))),
    })?;
    bar.finish_and_clear();
    eprintln!(
        "run: {} (metrics.csv, checkpoints/best, checkpoints/latest)",
        summary.run.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Args)]
pub struct TrainBenchArgs {
    /// Image sizes to measure.
    #[arg(long, value_delimiter = ',', default_values_t = [64usize, 96])]
    resolution: Vec<usize>,
    /// Measured steps per size (after 3 warm-up steps).
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// Network preset.
    #[arg(long, value_enum, default_value_t = ModelPreset::Paper)]
    model: ModelPreset,
    /// Measure inference instead (no autodiff graph): images/s at `--batch`, and the latency
    /// of a batch of one image.
    #[arg(long)]
    inference: bool,
    /// Images per inference batch.
    #[arg(long, default_value_t = 64, requires = "inference")]
    batch: usize,
    /// Compute device (wgpu and cuda need phasebench built with
    /// `--features phasebench-train/wgpu` or `/cuda`).
    #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
    device: DeviceKind,
}

/// The `lerobot:DIR` flags, onto the config's [`LeRobotData`] (refused for phasebench data).
fn apply_lerobot_flags(args: &TrainArgs, config: &mut TrainConfig) -> Result<()> {
    let given = !args.cameras.is_empty()
        || args.resize.is_some()
        || args.split_seed.is_some()
        || args.time_phases.is_some()
        || args.positive_window.is_some();
    let Some(lerobot) = &mut config.lerobot else {
        anyhow::ensure!(
            !given,
            "--cameras, --resize, --split-seed, --time-phases and --positive-window apply to --data lerobot:DIR only"
        );
        return Ok(());
    };
    if !args.cameras.is_empty() {
        lerobot.cameras.clone_from(&args.cameras);
    }
    if args.resize.is_some() {
        lerobot.resize = args.resize;
    }
    if let Some(seed) = args.split_seed {
        lerobot.split_seed = seed;
    }
    if let Some(p) = args.time_phases {
        lerobot.time.phases = p;
    }
    if let Some(w) = args.positive_window {
        lerobot.time.positive_window = w;
    }
    Ok(())
}

fn config_from_flags(args: &TrainArgs) -> Result<TrainConfig> {
    let mut model = args.model.config();
    if let Some(t) = args.softmax_temperature {
        anyhow::ensure!(
            t.is_finite() && t > 0.0,
            "--softmax-temperature must be positive, got {t}"
        );
        model.softmax_temperature = t;
    }
    model.fc_bias &= !args.no_fc_bias;
    if let Some(init) = args.conv_init {
        model.conv_init = init;
    }
    if let Some(pooling) = args.pooling {
        model.pooling = pooling;
    }
    let mut config = TrainConfig::new(PathBuf::new(), args.sampler);
    config.model = model;
    config.epochs = args.epochs;
    config.steps_per_epoch = args.steps_per_epoch;
    config.batch = args.batch;
    config.lr = args.lr;
    config.margin = args.margin;
    config.positive_other_episode = args.positive_other_episode;
    config.positive_same_view = args.positive_same_view;
    config.init_from.clone_from(&args.init_from);
    config.best_min_voc = args.best_min_voc;
    config.augment = args.augment;
    config.val_triplets = args.val_triplets;
    config.seed = args.seed;
    config.train_split = args.train_split.clone();
    config.val_split = args.val_split.clone();
    config.objective = args.objective;
    config.adjacent_fraction = args.adjacent_fraction;
    config.curriculum_fraction = args.curriculum_fraction;
    config.lr_schedule = args.lr_schedule;
    config.robot_anchor_fraction = args.robot_anchor_fraction;
    Ok(config)
}

/// `phasebench train-bench`: images/s of a training step (16 triplets = 48 images), or of
/// inference with `--inference`.
pub fn bench(args: &TrainBenchArgs) -> Result<ExitCode> {
    let model = args.model.config();
    let device = args.device.device()?;
    for &r in &args.resolution {
        let line = if args.inference {
            phasebench_train::throughput::inference_report(
                &model, &device, r, args.batch, args.steps,
            )
        } else {
            phasebench_train::throughput::training_report(&model, &device, r, args.steps)
        };
        println!("{line}");
    }
    Ok(ExitCode::SUCCESS)
}

const EPOCH_HEADER: &str = "epoch  train_loss  val_loss  val_violation  val_1nn_acc  val_1nn_err  val_ref_acc  val_ref_err  val_voc  val_dist_tau  val_align_tau  val_spread  images/s  epoch_s";

fn epoch_line(m: &EpochMetrics) -> String {
    format!(
        "{:>5}  {:>10.4}  {:>8.4}  {:>13.3}  {:>11.3}  {:>11.3}  {:>11.3}  {:>11.3}  {:>7.3}  {:>12.3}  {:>13.3}  {:>10.3}  {:>8.1}  {:>7.1}",
        m.epoch,
        m.train_loss,
        m.val_loss,
        m.val_violation_rate,
        m.val_nn_accuracy,
        m.val_nn_phase_error,
        m.val_ref_accuracy,
        m.val_ref_phase_error,
        m.val_voc,
        m.val_distance_tau,
        m.val_alignment_tau,
        m.val_spread,
        m.images_per_s,
        m.epoch_s
    )
}
