//! `phasebench datagen ...`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use phasebench_datagen::WorldVersion;
use phasebench_datagen::episode::{self, NUM_PHASES, NUM_VIEWS};
use phasebench_datagen::generate::{GenConfig, GenOptions, Slice, generate, open_renderer};
use phasebench_dataset::preview::contact_sheet_rgb;
use phasebench_dataset::{RunMode, Task};

use crate::dataset_cmd::provenance;

/// The defaults of every generation option: those of [`GenConfig::new`], not repeated here.
fn defaults() -> GenConfig {
    GenConfig::new(Task::Counting, 1)
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct DatagenArgs {
    #[command(subcommand)]
    command: Option<DatagenCommand>,
    #[command(flatten)]
    generate: GenerateArgs,
}

#[derive(Debug, Subcommand)]
enum DatagenCommand {
    /// Write a PNG contact sheet (views x phases) of one simulated episode.
    Preview(PreviewArgs),
}

#[derive(Debug, Args)]
struct SceneArgs {
    /// Which task to simulate.
    #[arg(long, value_enum)]
    task: Task,
    /// Image width and height in pixels (16-1024).
    #[arg(long, default_value_t = defaults().resolution)]
    resolution: u32,
    /// Master seed.
    #[arg(long, default_value_t = defaults().seed)]
    seed: u64,
    /// World version to simulate (each supported version is simulated as it was; the newest
    /// by default).
    #[arg(long, default_value_t = defaults().world_version, value_parser = parse_world_version)]
    world_version: WorldVersion,
}

#[derive(Debug, Args)]
struct GenerateArgs {
    /// Which task to simulate.
    #[arg(long, value_enum, required = true)]
    task: Option<Task>,
    /// In-distribution episodes (split into train/val/test).
    #[arg(long, required = true)]
    episodes: Option<u32>,
    /// Additional out-of-distribution episodes (split test_ood): unseen palettes and
    /// patterns, cameras rolled up to 20 degrees.
    #[arg(long, default_value_t = defaults().ood_episodes)]
    ood_episodes: u32,
    /// Image width and height in pixels (16-1024).
    #[arg(long, default_value_t = defaults().resolution)]
    resolution: u32,
    /// Multisampling: 4 or 1 (about twice as fast on a CPU adapter, aliased edges).
    #[arg(long, default_value_t = defaults().msaa)]
    msaa: u32,
    /// Master seed.
    #[arg(long, default_value_t = defaults().seed)]
    seed: u64,
    /// World version to simulate (each supported version is simulated as it was; the newest
    /// by default).
    #[arg(long, default_value_t = defaults().world_version, value_parser = parse_world_version)]
    world_version: WorldVersion,
    /// Fraction of in-distribution episodes in the val split.
    #[arg(long, default_value_t = defaults().val_fraction)]
    val_fraction: f64,
    /// Fraction of in-distribution episodes in the test split.
    #[arg(long, default_value_t = defaults().test_fraction)]
    test_fraction: f64,
    /// Output dataset directory.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Replace an existing dataset at --out.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Continue an interrupted run at --out: finished episodes are kept, the rest generated.
    #[arg(long)]
    resume: bool,
    /// Generate only slice I of --num-shards (episodes with id % N == I), for a cluster array
    /// job; assemble the slices with `phasebench dataset merge`.
    #[arg(long, requires = "num_shards")]
    shard_index: Option<u32>,
    /// Slices in the array job.
    #[arg(long, requires = "shard_index")]
    num_shards: Option<u32>,
    /// Physics worker threads (rendering and writing run beside them). The output does not
    /// depend on it.
    #[arg(long, default_value_t = 2)]
    workers: usize,
}

#[derive(Debug, Args)]
struct PreviewArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Episode id (its seed is derived from --seed and the id, as in a generated dataset).
    #[arg(long, default_value_t = 0)]
    episode: u64,
    /// Use the out-of-distribution appearance preset.
    #[arg(long)]
    ood: bool,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Replace --out if it exists.
    #[arg(long)]
    force: bool,
}

/// `--world-version`: a version this build simulates.
fn parse_world_version(text: &str) -> Result<WorldVersion, String> {
    let n: u32 = text.parse().map_err(|e| format!("{e}"))?;
    WorldVersion::try_from(n)
}

pub fn run(args: DatagenArgs) -> Result<ExitCode> {
    match args.command {
        Some(DatagenCommand::Preview(p)) => preview(&p),
        None => run_generate(&args.generate),
    }
}

#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
fn run_generate(args: &GenerateArgs) -> Result<ExitCode> {
    let config = GenConfig {
        task: args.task.context("--task is required")?,
        episodes: args.episodes.context("--episodes is required")?,
        ood_episodes: args.ood_episodes,
        resolution: args.resolution,
        msaa: args.msaa,
        seed: args.seed,
        val_fraction: args.val_fraction,
        test_fraction: args.test_fraction,
        world_version: args.world_version,
    };
    let out = args.out.as_ref().context("--out is required")?;
    let bar = ProgressBar::new(u64::from(config.total()));
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} episodes, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    let started = std::time::Instant::now();
    let options = GenOptions {
        mode: RunMode::from_flags(args.force, args.resume),
        slice: match (args.shard_index, args.num_shards) {
            (Some(index), Some(count)) => Some(Slice { index, count }),
            _ => None,
        },
        provenance: provenance(),
        workers: args.workers,
    };
    let (summary, timings, adapter) = generate(&config, out, &options, |p| {
        bar.set_position(u64::from(p.done));
        let fps = p.frames as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_message(format!("{} frames, {fps:.0} frames/s", p.frames));
    })?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {}: {} episodes, {} frames, {:.1} MiB in {:.1} s ({:.0} frames/s) on {} ({}, {})",
        summary.root.display(),
        summary.episodes,
        summary.frames,
        summary.bytes as f64 / 1048576.0,
        timings.total_s,
        timings.frames as f64 / timings.total_s.max(1e-9),
        adapter.name,
        adapter.backend,
        adapter.device_type
    );
    eprintln!(
        "time: simulate {:.2} s (summed over workers, {} physics steps), render {:.2} s, encode+write {:.2} s, waiting for physics {:.2} s",
        timings.simulate_s,
        timings.physics_steps,
        timings.render_s,
        timings.write_s,
        timings.wait_s
    );
    Ok(ExitCode::SUCCESS)
}

fn preview(args: &PreviewArgs) -> Result<ExitCode> {
    let scene = &args.scene;
    let config = GenConfig {
        resolution: scene.resolution,
        seed: scene.seed,
        val_fraction: 0.0,
        test_fraction: 0.0,
        world_version: scene.world_version,
        ..GenConfig::new(scene.task, 1)
    };
    config.check()?;
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "{}: already exists; pass --force to overwrite it",
            args.out.display()
        );
    }
    let mut renderer = open_renderer(&config)?;
    let preset = if args.ood {
        phasebench_datagen::appearance::Preset::Ood
    } else {
        phasebench_datagen::appearance::Preset::Train
    };
    let sim = episode::simulate(
        config.task,
        args.episode,
        config.episode_seed(args.episode),
        preset,
        scene.resolution,
        config.world_version,
    );
    let counts: Vec<u32> = sim.phases.iter().map(|p| p.count).collect();
    let episode = episode::render(sim, &mut renderer, "preview")?;
    let tiles: Vec<(u16, u16, Vec<u8>)> = episode
        .frames
        .into_iter()
        .map(|f| (f.view, f.phase, f.rgb))
        .collect();
    let png = contact_sheet_rgb(
        &tiles,
        scene.resolution,
        scene.resolution,
        NUM_VIEWS,
        NUM_PHASES,
    )?;
    phasebench_dataset::fsutil::write_atomic(&args.out, &png)?;
    eprintln!(
        "wrote {}: {} episode {} ({} views x {} phases); ground-truth count per phase: {counts:?}",
        args.out.display(),
        config.task,
        args.episode,
        NUM_VIEWS,
        NUM_PHASES
    );
    Ok(ExitCode::SUCCESS)
}
