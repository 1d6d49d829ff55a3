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
    /// Paired differences across suites whose trials are the same worlds, goals, starts and
    /// references (a protocol change: averaged references, several looks per decision): for
    /// each pair BASE NEW of result directories (or files), each one embedder on one suite,
    /// every metric as base -> new with the paired bootstrap interval of new - base.
    Compare(CompareArgs),
}

#[derive(Debug, Args)]
struct CompareArgs {
    /// Result directories (searched for results*.parquet) or files, in pairs: BASE NEW [BASE
    /// NEW ...].
    #[arg(num_args = 2.., required = true)]
    pairs: Vec<PathBuf>,
    #[command(flatten)]
    bootstrap: BootstrapArgs,
    /// Also write the comparisons as JSON to this file (refused if it exists, unless --force).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Replace an existing --json file.
    #[arg(long, requires = "json")]
    force: bool,
}

#[derive(Debug, Args)]
struct BuildArgs {
    /// Directories (searched recursively) or files: results*.parquet and offline*.json.
    #[arg(long, num_args = 1.., required = true)]
    results: Vec<PathBuf>,
    /// Training runs of your own that rows may be described by (variant, training data),
    /// matched by checkpoint digest; the shipped models under models/ always are. A row's
    /// `tcn:` path is never read: result files are untrusted.
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Directories of re-run records (`leaderboard verify --rerun N --record DIR`) that mark
    /// rows as re-run; default: the repository's own, lab/results/reruns. Records among
    /// the --results are never read: they are the submitter's word.
    #[arg(long, num_args = 1..)]
    reruns: Option<Vec<PathBuf>>,
    /// Output directory: leaderboard.json, leaderboard.parquet, leaderboard.md.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    #[command(flatten)]
    bootstrap: BootstrapArgs,
    /// Replace an existing leaderboard.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
struct VerifyArgs {
    /// The result file.
    file: PathBuf,
    /// Re-run about N trials and compare. A built-in embedder the file names (oracle, pixels,
    /// random-init) re-runs as it is; a trained or external one only with --embedder: a re-run
    /// never runs, fetches or opens what a result file names.
    #[arg(long)]
    rerun: Option<usize>,
    /// With --rerun: the embedder to re-run, yours, never the file's: tcn:DIR|URL (its
    /// checkpoint and weights digests must equal the file's) or external:CMD (a command you
    /// trust), of the file's kind.
    #[arg(long, requires = "rerun")]
    embedder: Option<String>,
    /// With --rerun: keep what it found as DIR/rerun-SHA256.json (the file's digest), which
    /// the leaderboard and the site read from the directories they are given (the row's
    /// "re-run" mark).
    #[arg(long, requires = "rerun")]
    record: Option<PathBuf>,
    /// Replace an existing record of the same file.
    #[arg(long, requires = "record")]
    force: bool,
}

#[derive(Debug, Args)]
pub struct ScorecardArgs {
    /// Directories (searched recursively) or files: results*.parquet and offline*.json (held
    /// out: offline reports on other splits are listed as left out).
    #[arg(long, num_args = 1.., required = true)]
    results: Vec<PathBuf>,
    /// Training runs of your own that rows are named by (their directory name), matched by
    /// checkpoint digest; the shipped models under models/ always are.
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Output directory: scorecard.json, scorecard.md.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    bootstrap: BootstrapArgs,
    /// Replace an existing scorecard.
    #[arg(long)]
    force: bool,
}

/// The bootstrap's flags, shared by the leaderboard, its comparisons and the scorecard.
#[derive(Debug, Args)]
struct BootstrapArgs {
    /// Bootstrap resamples.
    #[arg(long, default_value_t = DEFAULT_RESAMPLES)]
    resamples: usize,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl BootstrapArgs {
    /// The bootstrap of `--resamples` and `--seed` (at least one resample).
    fn options(&self) -> Result<Options> {
        if self.resamples == 0 {
            anyhow::bail!("--resamples 0: need at least one resample");
        }
        Ok(Options {
            resamples: self.resamples,
            seed: self.seed,
            ..Options::default()
        })
    }
}

/// `phasebench scorecard`: the leaderboard's checks, then every claim on every complete row.
pub fn scorecard(args: &ScorecardArgs) -> Result<ExitCode> {
    let options = args.bootstrap.options()?;
    let loaded = leaderboard::load(&args.results)?.with_runs(&args.runs);
    let card = leaderboard::scorecard::build(&loaded, options)?;
    let paths = card.write(&args.out, args.force)?;
    print!("{}", card.to_markdown());
    for p in paths {
        eprintln!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: &LeaderboardArgs) -> Result<ExitCode> {
    match &args.command {
        Some(LeaderboardCommand::Verify(v)) => verify(v),
        Some(LeaderboardCommand::Compare(c)) => compare(c),
        None => build(&args.build),
    }
}

fn build(args: &BuildArgs) -> Result<ExitCode> {
    let options = args.bootstrap.options()?;
    let loaded = leaderboard::load(&args.results)?
        .with_runs(&args.runs)
        .with_reruns(args.reruns.as_deref())?;
    let board = leaderboard::build_from(&loaded, options)?;
    let out = args.out.as_ref().context("--out is required")?;
    let paths = board.write(out, args.force)?;
    print!("{}", board.to_markdown());
    for p in paths {
        eprintln!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn compare(args: &CompareArgs) -> Result<ExitCode> {
    use leaderboard::compare;
    if !args.pairs.len().is_multiple_of(2) {
        anyhow::bail!(
            "{} result paths: give them in pairs, BASE NEW [BASE NEW ...]",
            args.pairs.len()
        );
    }
    let options = args.bootstrap.options()?;
    if let Some(path) = &args.json
        && path.exists()
        && !args.force
    {
        anyhow::bail!("{}: exists; --force replaces it", path.display());
    }
    let mut comparisons = Vec::new();
    for pair in args.pairs.chunks_exact(2) {
        let base = leaderboard::load(&pair[..1])?.trials;
        let new = leaderboard::load(&pair[1..])?.trials;
        comparisons.push(compare::compare(&base, &new, options).with_context(|| {
            format!("comparing {} with {}", pair[1].display(), pair[0].display())
        })?);
    }
    print!("{}", compare::to_markdown(&comparisons));
    if let Some(path) = &args.json {
        phasebench_dataset::fsutil::write_json_atomic(path, &comparisons)?;
        eprintln!("wrote {}", path.display());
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
        // The verifier's own spec may name a published run (fetched, verified); the file's
        // never is.
        let given = match &args.embedder {
            Some(spec) => Some(crate::eval_cmd::resolve_embedder(spec)?),
            None => None,
        };
        let result = verify::rerun_sample(
            &args.file,
            n,
            given.as_ref().map(|(spec, name)| (name.as_str(), spec)),
            env!("PHASEBENCH_GIT_COMMIT"),
            &scratch,
        );
        let _ = std::fs::remove_dir_all(&scratch);
        let record = match result {
            // A refusal names the file and the command line that re-runs it: said once.
            Err(verify::RerunError::Refused(refused)) => {
                return Err(refused.into());
            }
            other => {
                other.with_context(|| format!("re-running trials of {}", args.file.display()))?
            }
        };
        report.facts.push(format!(
            "re-ran {} trials with {}: {} agree, {} differ",
            record.trials.len(),
            phasebench_dataset::text::printable(record.ran.as_deref().unwrap_or_default()),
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
