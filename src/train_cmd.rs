//! `phasebench train ...`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use phasebench_train::data::SamplerKind;
use phasebench_train::model::{ConvInit, ModelConfig};
use phasebench_train::training::{DeviceKind, EpochMetrics, TrainConfig, TrainProgress, train};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset directory, or URL[@REVISION] (downloaded and verified into the cache).
    #[arg(long)]
    data: String,
    /// Negative sampler: random (the paper), adjacent, semi-hard, hard, npairs.
    #[arg(long, default_value = "random")]
    sampler: SamplerKind,
    /// Network preset: paper, small, fast.
    #[arg(long, default_value = "paper")]
    model: String,
    /// Spatial softmax temperature (overrides the preset's).
    #[arg(long)]
    softmax_temperature: Option<f32>,
    /// Drop the bias of the fully connected layer (the paper's network has one).
    #[arg(long)]
    no_fc_bias: bool,
    /// Convolution initialization: torch (PyTorch's default, the default) or he.
    #[arg(long, value_parser = ["torch", "he"])]
    conv_init: Option<String>,
    /// Epochs.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Optimizer steps per epoch.
    #[arg(long, default_value_t = 100)]
    steps_per_epoch: usize,
    /// Triplets (or pairs) per step.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Triplet margin.
    #[arg(long, default_value_t = 0.2)]
    margin: f32,
    /// Probability of drawing the positive from another episode (else another view).
    #[arg(long, default_value_t = 0.0)]
    positive_other_episode: f64,
    /// Positives from another episode keep the anchor's view.
    #[arg(long)]
    positive_same_view: bool,
    /// Warm start from the best checkpoint of this run (weights only; same --model).
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Brightness/contrast jitter and horizontal flips.
    #[arg(long)]
    augment: bool,
    /// Validation triplets.
    #[arg(long, default_value_t = 512)]
    val_triplets: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training split.
    #[arg(long, default_value = "train")]
    train_split: String,
    /// Validation split.
    #[arg(long, default_value = "val")]
    val_split: String,
    /// Device: flex (CPU), wgpu, cuda (GPU backends need the matching cargo feature).
    #[arg(long, default_value = "flex", value_parser = ["flex", "wgpu", "cuda"])]
    device: String,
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

/// The `--model` preset named `name`.
fn model_preset(name: &str) -> Result<ModelConfig> {
    ModelConfig::preset(name).with_context(|| {
        format!(
            "--model {name:?}: expected one of {:?}",
            ModelConfig::PRESETS
        )
    })
}

pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    let mut model = model_preset(&args.model)?;
    if let Some(t) = args.softmax_temperature {
        anyhow::ensure!(
            t.is_finite() && t > 0.0,
            "--softmax-temperature must be positive, got {t}"
        );
        model.softmax_temperature = t;
    }
    model.fc_bias &= !args.no_fc_bias;
    match args.conv_init.as_deref() {
        Some("he") => model.conv_init = ConvInit::He,
        Some("torch") => model.conv_init = ConvInit::Torch,
        _ => {}
    }
    let data = crate::remote_cmd::resolve_data(&args.data)?;
    let mut config = TrainConfig::new(data, args.sampler);
    config.model = model;
    config.epochs = args.epochs;
    config.steps_per_epoch = args.steps_per_epoch;
    config.batch = args.batch;
    config.lr = args.lr;
    config.margin = args.margin;
    config.positive_other_episode = args.positive_other_episode;
    config.positive_same_view = args.positive_same_view;
    config.init_from.clone_from(&args.init_from);
    config.augment = args.augment;
    config.val_triplets = args.val_triplets;
    config.seed = args.seed;
    config.train_split = args.train_split.clone();
    config.val_split = args.val_split.clone();
    config.device = match args.device.as_str() {
        "wgpu" => DeviceKind::Wgpu,
        "cuda" => DeviceKind::Cuda,
        _ => DeviceKind::Flex,
    };
    let total = (config.epochs * config.steps_per_epoch) as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    eprintln!("{EPOCH_HEADER}");
    let summary = train(&config, &args.out, args.resume, args.force, |p| match p {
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
    #[arg(long, default_value = "paper")]
    model: String,
}

/// `phasebench train-bench`: images/s of a training step (16 triplets = 48 images).
pub fn bench(args: &TrainBenchArgs) -> Result<ExitCode> {
    let model = model_preset(&args.model)?;
    let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    for &r in &args.resolution {
        let t =
            phasebench_train::bench::train_step_benchmark(&model, &burn_device(), r, args.steps, 3);
        println!(
            "phasebench {r}x{r} batch 48 ({} net, flex, {threads} threads): {:.0} ms/step (forward {:.0} ms, backward+update {:.0} ms), {:.1} images/s",
            model.name, t.step_ms, t.forward_ms, t.backward_ms, t.images_per_s
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn burn_device() -> phasebench_train::Device {
    phasebench_train::Device::flex()
}

const EPOCH_HEADER: &str = "epoch  train_loss  val_loss  val_violation  val_1nn_acc  val_1nn_err  val_spread  images/s  epoch_s";

fn epoch_line(m: &EpochMetrics) -> String {
    format!(
        "{:>5}  {:>10.4}  {:>8.4}  {:>13.3}  {:>11.3}  {:>11.3}  {:>10.3}  {:>8.1}  {:>7.1}",
        m.epoch,
        m.train_loss,
        m.val_loss,
        m.val_violation_rate,
        m.val_nn_accuracy,
        m.val_nn_phase_error,
        m.val_spread,
        m.images_per_s,
        m.epoch_s
    )
}
