//! `phasebench dataset ...`

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use phasebench_dataset::fixture::{FIXTURE_OBJECTS, FixtureConfig, write_fixture};
use phasebench_dataset::info::Provenance;
use phasebench_dataset::preview::contact_sheet;
use phasebench_dataset::validate::validate;
use phasebench_dataset::{Dataset, WriterOptions};

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Print what a dataset holds: task, views, image size, splits, provenance.
    Info(DirArgs),
    /// Check a dataset's integrity: schema, versions, rows, images, checksums, episode logs.
    /// Prints one line per problem, naming the file, and exits non-zero if there is any.
    Validate(DirArgs),
    /// Print per-split statistics: episodes, frames, per-phase counts, pixel mean/std.
    Stats(DirArgs),
    /// Write a PNG contact sheet of one episode: views down, phases across.
    Preview(PreviewArgs),
    /// Assemble the slices of a cluster array job (`datagen --shard-index i --num-shards n`)
    /// into one dataset, byte-identical to a single run.
    Merge(MergeArgs),
    /// Write a tiny procedural counting dataset (no physics, no GPU), e.g. the test fixture.
    Fixture(FixtureArgs),
    /// Publish a dataset (or a training run) to object storage under an immutable revision;
    /// the manifest goes last, then the tag (default `latest`) moves.
    Publish(crate::remote_cmd::PublishArgs),
    /// Download URL (or URL@REVISION) into a directory: parallel, verified, resumable.
    Download(crate::remote_cmd::DownloadArgs),
    /// Write a dataset in another format: `--format lerobot`, a LeRobot v3.0 dataset (one
    /// episode per episode, one frame per phase, every view a camera
    /// observation.images.NAME, the phase and count per frame) that LeRobotDataset loads.
    Export(ExportArgs),
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The phasebench dataset directory.
    dir: PathBuf,
    /// The output directory.
    out: PathBuf,
    /// The format to write.
    #[arg(long, value_enum)]
    format: ExportFormat,
    /// Export only these splits (repeatable; default every split: train, val, test, test_ood).
    #[arg(long)]
    split: Vec<String>,
    /// Frames per second in info.json (1: a frame's timestamp is its phase).
    #[arg(long, default_value_t = 1)]
    fps: u32,
    /// Store the cameras as video (one MP4 per camera, encoded by the system's ffmpeg: av1 as
    /// LeRobot records, or h264) instead of lossless PNG images in the data files.
    #[arg(long, value_enum)]
    video: Option<phasebench_dataset::lerobot::video::VideoCodec>,
    /// Replace an existing LeRobot dataset at OUT.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ExportFormat {
    /// LeRobot dataset format v3.0.
    Lerobot,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The slice directories, or URLs (URL@REVISION) of published slices (fetched into the cache).
    #[arg(required = true)]
    slices: Vec<String>,
    /// Output dataset directory.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing dataset at --out.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct PreviewArgs {
    /// The dataset directory.
    dir: PathBuf,
    /// Episode id (default: the first episode of the first split).
    #[arg(long)]
    episode: Option<u64>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Replace --out if it exists.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct DirArgs {
    /// The dataset directory.
    dir: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct FixtureArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Episodes in the train split.
    #[arg(long, default_value_t = FixtureConfig::default().train_episodes,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    train_episodes: u32,
    /// Episodes in the val split.
    #[arg(long, default_value_t = FixtureConfig::default().val_episodes,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    val_episodes: u32,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = FixtureConfig::default().resolution,
          value_parser = clap::value_parser!(u32).range(phasebench_dataset::image::RESOLUTION_ARG_RANGE))]
    resolution: u32,
    /// Master seed.
    #[arg(long, default_value_t = FixtureConfig::default().seed)]
    seed: u64,
    /// Objects per episode (phases: objects + 1); fewer objects are drawn larger.
    #[arg(long, default_value_t = FIXTURE_OBJECTS,
          value_parser = clap::value_parser!(u16).range(1..=i64::from(FIXTURE_OBJECTS)))]
    objects: u16,
    /// Replace an existing dataset at --out.
    #[arg(long)]
    force: bool,
}

/// Writes a report to stdout; a closed pipe (`| head`) is not an error.
fn emit(text: &str) -> Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    match writeln!(stdout, "{text}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// What phasebench records as the writer of a dataset.
pub fn provenance() -> Provenance {
    Provenance {
        phasebench_version: env!("CARGO_PKG_VERSION").to_string(),
        git_commit: env!("PHASEBENCH_GIT_COMMIT").to_string(),
        renderer: None,
    }
}

pub fn run(cmd: DatasetCommand) -> Result<ExitCode> {
    match cmd {
        DatasetCommand::Info(args) => info(&args),
        DatasetCommand::Validate(args) => run_validate(&args),
        DatasetCommand::Stats(args) => stats(&args),
        DatasetCommand::Preview(args) => preview(&args),
        DatasetCommand::Merge(args) => merge(&args),
        DatasetCommand::Fixture(args) => fixture(&args),
        DatasetCommand::Publish(args) => crate::remote_cmd::publish(&args),
        DatasetCommand::Download(args) => crate::remote_cmd::download(&args),
        DatasetCommand::Export(args) => export(&args),
    }
}

fn export(args: &ExportArgs) -> Result<ExitCode> {
    use phasebench_dataset::lerobot::export::{ExportOptions, export};
    let ExportFormat::Lerobot = args.format;
    let ds = Dataset::open(&args.dir)?;
    let episodes: usize = if args.split.is_empty() {
        ds.info().splits.values().map(|s| s.episodes.len()).sum()
    } else {
        args.split
            .iter()
            .filter_map(|s| ds.info().splits.get(s))
            .map(|s| s.episodes.len())
            .sum()
    };
    let bar = indicatif::ProgressBar::new(episodes as u64);
    let options = ExportOptions {
        splits: args.split.clone(),
        fps: args.fps,
        force: args.force,
        video: args.video,
    };
    let summary = export(&ds, &args.out, &options, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    println!(
        "wrote {}: LeRobot v3.0, {} episodes, {} frames, {} data file(s), cameras {}",
        args.out.display(),
        summary.episodes,
        summary.frames,
        summary.data_files,
        summary.cameras.join(", ")
    );
    for (split, range) in &summary.splits {
        println!("  split {split}: episodes {range}");
    }
    Ok(ExitCode::SUCCESS)
}

fn merge(args: &MergeArgs) -> Result<ExitCode> {
    let options = WriterOptions {
        force: args.force,
        provenance: provenance(),
        ..WriterOptions::default()
    };
    let slices = args
        .slices
        .iter()
        .map(|s| crate::remote_cmd::resolve_data(s))
        .collect::<Result<Vec<PathBuf>>>()?;
    let summary = phasebench_dataset::merge::merge_slices(&args.out, &slices, options)?;
    eprintln!(
        "merged {} slices into {}: {} episodes, {} frames, {} files",
        args.slices.len(),
        summary.root.display(),
        summary.episodes,
        summary.frames,
        summary.files
    );
    Ok(ExitCode::SUCCESS)
}

fn preview(args: &PreviewArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dir)?;
    let info = ds.info();
    let episode = match args.episode {
        Some(e) => e,
        None => *info
            .splits
            .values()
            .find_map(|s| s.episodes.first())
            .context("the dataset has no episodes")?,
    };
    let rows = ds.episode_rows(episode).with_context(|| {
        format!(
            "--episode {episode}: no such episode in {}",
            args.dir.display()
        )
    })?;
    let png = contact_sheet(&rows, u16::try_from(info.views.len())?, info.num_phases)?;
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "{}: already exists; pass --force to overwrite it",
            args.out.display()
        );
    }
    phasebench_dataset::fsutil::write_atomic(&args.out, &png)?;
    eprintln!(
        "wrote {}: episode {episode}, {} views x {} phases",
        args.out.display(),
        info.views.len(),
        info.num_phases
    );
    Ok(ExitCode::SUCCESS)
}

#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
fn info(args: &DirArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dir)?;
    let info = ds.info();
    if args.json {
        emit(&serde_json::to_string_pretty(info)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut s = String::new();
    writeln!(s, "dataset      {} {}", info.name, info.version)?;
    writeln!(s, "path         {}", ds.root().display())?;
    writeln!(s, "format       {}", info.format_version)?;
    writeln!(s, "task         {}", info.task)?;
    writeln!(s, "phases       {}", info.num_phases)?;
    writeln!(
        s,
        "image        {}x{} RGB",
        info.image.width, info.image.height
    )?;
    let views: Vec<String> = info
        .views
        .iter()
        .map(|v| {
            if v.is_robot_view {
                format!("{} (robot)", v.name)
            } else {
                v.name.clone()
            }
        })
        .collect();
    writeln!(s, "views        {}: {}", info.views.len(), views.join(", "))?;
    for (name, split) in &info.splits {
        writeln!(
            s,
            "split        {name}: {} episodes, {} frames",
            split.episodes.len(),
            split.episodes.len() * info.frames_per_episode()
        )?;
    }
    let bytes: u64 = ds.manifest().files.iter().map(|f| f.bytes).sum();
    writeln!(
        s,
        "files        {} ({:.1} MiB)",
        ds.manifest().files.len(),
        bytes as f64 / 1048576.0
    )?;
    // The world version the generator simulated (datasets from before it was recorded: 2 or 1).
    let world = info
        .generator
        .config
        .get("world_version")
        .and_then(serde_json::Value::as_u64)
        .map_or_else(
            || "2 or older (not recorded)".to_string(),
            |v| v.to_string(),
        );
    writeln!(
        s,
        "generator    {} (seed {}, world version {world})",
        info.generator.name, info.generator.seed
    )?;
    if let Some(renderer) = &info.provenance.renderer {
        writeln!(s, "rendered by  {renderer}")?;
    }
    write!(
        s,
        "written by   phasebench {} (commit {})",
        info.provenance.phasebench_version, info.provenance.git_commit
    )?;
    emit(&s)?;
    Ok(ExitCode::SUCCESS)
}

fn run_validate(args: &DirArgs) -> Result<ExitCode> {
    let report = validate(&args.dir);
    if args.json {
        /// `--json`: whether it passed, then the report.
        #[derive(serde::Serialize)]
        struct Output<'a> {
            ok: bool,
            #[serde(flatten)]
            report: &'a phasebench_dataset::validate::Report,
        }
        emit(&serde_json::to_string_pretty(&Output {
            ok: report.is_ok(),
            report: &report,
        })?)?;
    } else {
        for p in &report.problems {
            emit(&format!(
                "{}: {}",
                args.dir.join(&p.file).display(),
                p.message
            ))?;
        }
        let verdict = if report.is_ok() { "ok" } else { "FAILED" };
        eprintln!(
            "{verdict}: {} problem(s); {} rows, {} images decoded, {} files checksummed, {} episode logs",
            report.problems.len(),
            report.rows,
            report.images,
            report.files_verified,
            report.episode_logs
        );
    }
    Ok(if report.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn stats(args: &DirArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dir)?;
    let stats = ds.stats()?;
    if args.json {
        emit(&serde_json::to_string_pretty(&stats)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    for (name, split) in &stats.splits {
        emit(&format!(
            "split {name}: {} episodes, {} frames",
            split.episodes, split.frames
        ))?;
        let f = |v: [f64; 3]| format!("[{:.4}, {:.4}, {:.4}]", v[0], v[1], v[2]);
        emit(&format!(
            "  pixel mean (RGB) {}  std {}",
            f(split.pixel_mean),
            f(split.pixel_std)
        ))?;
        emit("  phase  frames  mean count")?;
        for (phase, (frames, count)) in split
            .frames_per_phase
            .iter()
            .zip(&split.mean_count_per_phase)
            .enumerate()
        {
            emit(&format!("  {phase:>5}  {frames:>6}  {count:>10.2}"))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
fn fixture(args: &FixtureArgs) -> Result<ExitCode> {
    let config = FixtureConfig {
        train_episodes: args.train_episodes,
        val_episodes: args.val_episodes,
        resolution: args.resolution,
        seed: args.seed,
        objects: args.objects,
    };
    let options = WriterOptions {
        force: args.force,
        provenance: provenance(),
        ..WriterOptions::default()
    };
    let summary = write_fixture(&args.out, &config, options)?;
    eprintln!(
        "wrote {}: {} episodes, {} frames, {} files, {:.1} KiB",
        summary.root.display(),
        summary.episodes,
        summary.frames,
        summary.files,
        summary.bytes as f64 / 1024.0
    );
    Ok(ExitCode::SUCCESS)
}
