//! `phasebench leaderboard ...`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use phasebench_benchmarks::leaderboard::{self, DEFAULT_RESAMPLES, Options};

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct LeaderboardArgs {
    #[command(subcommand)]
    command: Option<LeaderboardCommand>,
    #[command(flatten)]
    build: BuildArgs,
}

#[derive(Debug, Subcommand)]
enum LeaderboardCommand {
    /// Check a result file before it joins a leaderboard: schema, suite version and spec
    /// sha256, every trial and seed of its selection, provenance; with --rerun N, re-run about
    /// N of its trials with its embedder and compare.
    Verify(VerifyArgs),
}

#[derive(Debug, Args)]
struct BuildArgs {
    /// Directories (searched recursively) or files: results*.parquet and offline*.json.
    #[arg(long, num_args = 1.., required = true)]
    results: Vec<PathBuf>,
    /// Output directory: leaderboard.json, leaderboard.parquet, leaderboard.md.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = DEFAULT_RESAMPLES)]
    resamples: usize,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Replace an existing leaderboard.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
struct VerifyArgs {
    /// The result file.
    file: PathBuf,
    /// Re-run about N trials with the file's embedder (which must load here) and compare.
    #[arg(long)]
    rerun: Option<usize>,
    /// With --rerun: keep what it found as DIR/rerun-SHA256.json (the file's digest), which
    /// the leaderboard and the site read from the directories they are given (the row's
    /// "re-run" mark).
    #[arg(long, requires = "rerun")]
    record: Option<PathBuf>,
    /// Replace an existing record of the same file.
    #[arg(long, requires = "record")]
    force: bool,
}

pub fn run(args: &LeaderboardArgs) -> Result<ExitCode> {
    match &args.command {
        Some(LeaderboardCommand::Verify(v)) => verify(v),
        None => build(&args.build),
    }
}

fn build(args: &BuildArgs) -> Result<ExitCode> {
    if args.resamples == 0 {
        anyhow::bail!("--resamples 0: need at least one resample");
    }
    let options = Options {
        resamples: args.resamples,
        seed: args.seed,
        ..Options::default()
    };
    let board = leaderboard::build(&args.results, options)?;
    let out = args.out.as_ref().context("--out is required")?;
    let paths = board.write(out, args.force)?;
    print!("{}", board.to_markdown());
    for p in paths {
        eprintln!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn verify(args: &VerifyArgs) -> Result<ExitCode> {
    use phasebench_benchmarks::verify;
    let mut report = verify::check(&args.file)?;
    if let Some(n) = args.rerun
        && report.ok()
    {
        let scratch =
            std::env::temp_dir().join(format!("phasebench-verify-{}", std::process::id()));
        let result = verify::rerun_sample(&args.file, n, env!("PHASEBENCH_GIT_COMMIT"), &scratch);
        let _ = std::fs::remove_dir_all(&scratch);
        let record =
            result.with_context(|| format!("re-running trials of {}", args.file.display()))?;
        report.facts.push(format!(
            "re-ran {} trials with {}: {} agree, {} differ",
            record.trials.len(),
            record.embedder,
            record.agreed(),
            record.differing.len()
        ));
        if let Some(dir) = &args.record {
            let path = record.write(dir, args.force)?;
            report.facts.push(format!("recorded in {}", path.display()));
        }
        report.problems.extend(record.problems);
    }
    println!("{}", args.file.display());
    for f in &report.facts {
        println!("  {f}");
    }
    if report.ok() {
        println!("  ok");
        Ok(ExitCode::SUCCESS)
    } else {
        for p in &report.problems {
            println!("  problem: {p}");
        }
        eprintln!(
            "{}: {} problem(s); the leaderboard would not rank it as it is",
            args.file.display(),
            report.problems.len()
        );
        Ok(ExitCode::FAILURE)
    }
}
