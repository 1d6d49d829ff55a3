//! `phasebench site build ...` and `phasebench figure ...`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use phasebench_benchmarks::leaderboard::{self, DEFAULT_RESAMPLES, Options};
use phasebench_site::figures::{self, Curve, Inputs};

#[derive(Debug, Subcommand)]
pub enum SiteCommand {
    /// Render the static site (leaderboard, figures, embedder pages, dataset cards) into a
    /// directory that opens from file:// with no network.
    Build(SiteArgs),
}

#[derive(Debug, Args)]
pub struct SiteArgs {
    /// Result directories (results*.parquet, offline*.json; searched recursively).
    #[arg(long, num_args = 1.., required = true)]
    results: Vec<PathBuf>,
    /// Datasets to describe (a card and a contact sheet each).
    #[arg(long, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Training runs whose curves to draw (tcn:RUN embedders' runs are found on their own).
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Directories of re-run records that mark rows as re-run; default: the repository's own,
    /// lab/results/reruns. Records among the --results are never read.
    #[arg(long, num_args = 1..)]
    reruns: Option<Vec<PathBuf>>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Bootstrap resamples of the leaderboard.
    #[arg(long, default_value_t = DEFAULT_RESAMPLES)]
    resamples: usize,
    /// Rebuild over an existing site.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct FigureArgs {
    /// Figure: count-error, pouring-error, pouring-tilted, distance-to-go, learning-curves,
    /// confusion, phase-accuracy, embedders, or all.
    name: String,
    /// Result directories (results*.parquet, offline*.json).
    #[arg(long, num_args = 1..)]
    results: Vec<PathBuf>,
    /// Training metrics (metrics.csv of runs, or lab/experiments/*.csv) for learning-curves;
    /// each labelled by its file stem (or its run directory's name for metrics.csv).
    #[arg(long, num_args = 1..)]
    metrics: Vec<PathBuf>,
    /// Training runs of your own that embedders are named by in legends (their directory
    /// name), matched by checkpoint digest; the shipped models under models/ always are.
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Output directory: NAME.png and NAME.svg.
    #[arg(long)]
    out: PathBuf,
    /// With `all`: skip (and name) the figures the inputs hold nothing for, instead of failing.
    #[arg(long)]
    skip_missing: bool,
    /// Replace existing NAME.png / NAME.svg.
    #[arg(long)]
    force: bool,
}

pub fn run(cmd: &SiteCommand) -> Result<ExitCode> {
    match cmd {
        SiteCommand::Build(args) => build(args),
    }
}

fn build(args: &SiteArgs) -> Result<ExitCode> {
    let inputs = phasebench_site::SiteInputs {
        results: args.results.clone(),
        datasets: args.data.clone(),
        runs: args.runs.clone(),
        reruns: args.reruns.clone(),
        options: Options {
            resamples: args.resamples,
            ..Options::default()
        },
    };
    let pages = phasebench_site::build(&inputs, &args.out, args.force)?;
    eprintln!(
        "wrote {} pages into {}; open {}",
        pages.len(),
        args.out.display(),
        file_url(&args.out.join("index.html"))
    );
    Ok(ExitCode::SUCCESS)
}

/// `file://` URL of a path.
pub fn file_url(p: &Path) -> String {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    format!("file://{}", abs.display())
}

/// The label of a metrics file: its stem, or its run directory's name for `metrics.csv`.
fn label(p: &Path) -> String {
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    if stem == "metrics" {
        p.parent()
            .and_then(Path::file_name)
            .map_or(stem, |n| n.to_string_lossy().to_string())
    } else {
        stem
    }
}

pub fn figure(args: &FigureArgs) -> Result<ExitCode> {
    let names: Vec<&str> = if args.name == "all" {
        figures::NAMES.to_vec()
    } else if figures::NAMES.contains(&args.name.as_str()) {
        vec![args.name.as_str()]
    } else {
        anyhow::bail!(
            "figure {:?}: not one of {} (or all)",
            args.name,
            figures::NAMES.join(", ")
        );
    };
    let loaded = if args.results.is_empty() {
        leaderboard::ResultSet::default()
    } else {
        leaderboard::load(&args.results)?.with_runs(&args.runs)
    };
    // The leaderboard (and its refusal to mix suites or datasets) only for the figure drawn
    // from it.
    let board = if names.contains(&"embedders")
        && (!loaded.trials.is_empty() || !loaded.offline.is_empty())
    {
        Some(leaderboard::build_from(&loaded, Options::default())?)
    } else {
        None
    };
    let curves: Vec<Curve> = args
        .metrics
        .iter()
        .map(|p| Curve::read(p, &label(p)))
        .collect::<Result<_, _>>()?;
    let inputs = Inputs {
        trials: &loaded.trials,
        goals: loaded.goals(),
        offline: &loaded.offline,
        curves: &curves,
        leaderboard: board.as_ref(),
        runs: Some(&loaded.runs),
    };
    phasebench_dataset::fsutil::create_dir_all(&args.out)?;
    for name in names {
        let fig = figures::build(name, &inputs);
        if fig.is_none() && args.skip_missing {
            eprintln!("skipped {name}: it needs {}", needs(name));
            continue;
        }
        let fig = fig.with_context(|| {
            format!(
                "figure {name}: nothing to draw it from in {} (it needs {})",
                args.results
                    .iter()
                    .chain(&args.metrics)
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                needs(name)
            )
        })?;
        for ext in ["png", "svg"] {
            let p = args.out.join(format!("{}.{ext}", fig.name));
            if p.exists() && !args.force {
                anyhow::bail!(
                    "{}: already exists; pass --force to replace it",
                    p.display()
                );
            }
        }
        for p in fig.write(&args.out)? {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn needs(name: &str) -> &'static str {
    match name {
        "count-error" => "counting suite results",
        "pouring-error" => "pouring-v2 results",
        "pouring-tilted" => "pouring-tilted-v2 results",
        "distance-to-go" => "closed-loop results or offline reports",
        "learning-curves" => "--metrics files",
        "confusion" | "phase-accuracy" => "offline reports",
        _ => "result files",
    }
}
