//! The leaderboard: per-trial result files (and offline reports) aggregated into one table per
//! suite, each metric with a stratified bootstrap confidence interval.
//!
//! Inputs are the directories given; every `results*.parquet` (format
//! [`crate::results::RESULTS_FORMAT`]) and every offline report (`offline*.json`, the JSON
//! `phasebench eval offline` writes) under them is read. Closed-loop trials are read with polars
//! (one scan over all files); the per-goal point estimates are a polars group-by.
//!
//! Tables:
//! - one per closed-loop suite: rows are embedders (spec, kind, variant and training data when
//!   the run directory is readable, checkpoint SHA-256); counting columns are the exact-success
//!   rate, mean |n_final - n_goal| and the worst goal (largest mean |error|); pouring columns
//!   are the share within one pour, mean |error| in particles and in % of full, and the worst
//!   level;
//! - one per (task, split) of offline reports: reference-sequence 1-NN accuracy, Kendall's tau
//!   (mean over views), value-order correlation.
//!
//! Confidence intervals are percentile intervals of a stratified bootstrap (as rliable does):
//! each resample draws, within every stratum (goal of a suite; true phase of the offline 1-NN),
//! as many trials as it holds, with replacement, from a ChaCha8 stream seeded by
//! [`Options::seed`]; the number of resamples and the seed are recorded. Kendall's tau and the
//! value-order correlation are reported without an interval: the offline report keeps only
//! their means.
//!
//! Refused (an error naming both files): results of different versions or spec hashes of one
//! suite, full and reduced runs (or reductions of different sizes) of one suite, offline
//! reports on different datasets for one task and split, a trial twice for one embedder, an
//! embedder's trials short of the selection they claim.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::{Path, PathBuf};

use phasebench_eval::offline::OfflineReport;
use polars::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::suite::{Selection, Suite};

/// Version of the leaderboard files (`leaderboard.json`, `leaderboard.parquet`).
pub const LEADERBOARD_FORMAT: &str = "1";
/// Default number of bootstrap resamples.
pub const DEFAULT_RESAMPLES: usize = 2000;

/// Errors building a leaderboard, naming the file(s) at fault.
#[derive(Debug, thiserror::Error)]
pub enum LeaderboardError {
    /// A file could not be read or parsed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Rows that must not be ranked together.
    #[error("refusing to rank together {what}: {a} and {b}; give them to separate leaderboards")]
    Mixed {
        /// What differs.
        what: String,
        /// One side (file and value).
        a: String,
        /// The other.
        b: String,
    },
    /// An embedder's trials are not a complete, duplicate-free selection.
    #[error("{0}")]
    Incomplete(String),
    /// Nothing to aggregate.
    #[error("no result files (results*.parquet) or offline reports (offline*.json) under {0}")]
    Empty(String),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> LeaderboardError {
    LeaderboardError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// How to aggregate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Options {
    /// Bootstrap resamples.
    pub resamples: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
    /// Coverage of the intervals (0.95).
    pub confidence: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            resamples: DEFAULT_RESAMPLES,
            seed: 0,
            confidence: 0.95,
        }
    }
}

/// A point estimate with its interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The value on all trials (NaN where undefined: `null` in JSON).
    #[serde(deserialize_with = "phasebench_eval::metrics::nan_if_null")]
    pub value: f64,
    /// Lower end of the interval (`None`: not available for this metric).
    pub ci_low: Option<f64>,
    /// Upper end.
    pub ci_high: Option<f64>,
    /// What the value refers to, where it is one of several (the worst goal: `n_goal 7`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<String>,
}

/// A column of a table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Metric {
    /// Machine name (`success_rate`).
    pub name: String,
    /// Header (`exact success`).
    pub label: String,
    /// Whether larger is better (ranking and the site's sort order).
    pub higher_is_better: bool,
}

/// Who a row is.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct EmbedderId {
    /// The spec as given to `eval` (`tcn:models/tcn-counting-64`, `pixels`).
    pub spec: String,
    /// Its kind (`tcn`, `pixels`, `oracle`, `supervised`, ...).
    pub kind: String,
    /// SHA-256 of the checkpoint, for trained embedders.
    pub checkpoint_sha256: Option<String>,
    /// The training variant (the negative sampler or objective), when the run is readable.
    pub variant: Option<String>,
    /// The training data, when the run is readable.
    pub training_data: Option<String>,
}

/// A row: one embedder on one suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// 1 = best by the table's first metric.
    pub rank: usize,
    /// The embedder.
    pub embedder: EmbedderId,
    /// Trials (closed loop) or query/reference pairs (offline).
    pub trials: usize,
    /// One estimate per metric of the table, in order.
    pub values: Vec<Estimate>,
    /// The files the row was built from, sorted.
    pub sources: Vec<String>,
}

/// One table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// The suite id (`counting-v2`), or `offline-<task>-<split>`.
    pub id: String,
    /// `closed-loop` or `offline`.
    pub kind: String,
    /// `counting` or `pouring`.
    pub task: String,
    /// Suite version and spec SHA-256 (closed loop).
    pub suite_version: Option<u32>,
    /// SHA-256 of the suite spec.
    pub suite_sha256: Option<String>,
    /// Trials per goal of a reduced run (`None`: the full suite).
    pub tasks_per_goal: Option<u32>,
    /// The dataset and split (offline).
    pub dataset: Option<String>,
    /// The split.
    pub split: Option<String>,
    /// Columns.
    pub metrics: Vec<Metric>,
    /// Rows, by rank.
    pub rows: Vec<Row>,
}

/// A whole leaderboard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leaderboard {
    /// [`LEADERBOARD_FORMAT`].
    pub format: String,
    /// How the intervals were computed.
    pub options: Options,
    /// Tables, sorted by id.
    pub tables: Vec<Table>,
}

/// One closed-loop trial as the leaderboard reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    /// Suite id, version and spec hash.
    pub suite_id: String,
    /// Suite version.
    pub suite_version: u32,
    /// Spec SHA-256.
    pub suite_sha256: String,
    /// Task.
    pub task: String,
    /// Reduced run, and its trials per goal.
    pub reduced: bool,
    /// Trials per goal that ran.
    pub tasks_per_goal: u32,
    /// Trial index in the full suite.
    pub trial: u64,
    /// Goal phase (the stratum) and count.
    pub goal_phase: u32,
    /// Goal count.
    pub goal_count: u32,
    /// `final - goal`.
    pub error: i32,
    /// Pouring: error in % of full.
    pub error_percent: Option<f64>,
    /// Success as the suite defines it.
    pub success: bool,
    /// Embedder spec, kind, checkpoint.
    pub embedder: String,
    /// Kind.
    pub embedder_kind: String,
    /// Checkpoint SHA-256.
    pub checkpoint_sha256: Option<String>,
    /// Per policy step: the embedding distance to the goal frame.
    pub distance_to_goal: Vec<f32>,
    /// The file it came from.
    pub source: String,
}

/// Every file under `dir` (recursively) whose name matches, sorted.
fn find(
    dir: &Path,
    matches: &dyn Fn(&str) -> bool,
    out: &mut Vec<PathBuf>,
) -> Result<(), LeaderboardError> {
    if dir.is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|e| file_err(dir, e))?;
    let mut paths: Vec<PathBuf> = entries
        .map(|e| e.map(|e| e.path()).map_err(|e| file_err(dir, e)))
        .collect::<Result<_, _>>()?;
    paths.sort();
    for p in paths {
        if p.is_dir() {
            find(&p, matches, out)?;
        } else if p.file_name().and_then(|n| n.to_str()).is_some_and(matches) {
            out.push(p);
        }
    }
    Ok(())
}

/// The columns of a result file the leaderboard reads.
pub const COLUMNS: [&str; 16] = [
    "suite_id",
    "suite_version",
    "suite_sha256",
    "task",
    "reduced",
    "tasks_per_goal",
    "trial",
    "goal_phase",
    "goal_count",
    "error",
    "error_percent",
    "success",
    "embedder",
    "embedder_kind",
    "checkpoint_sha256",
    "distance_to_goal",
];

/// Reads the trials of result files into one polars frame (the [`COLUMNS`] and `source`).
pub fn scan(files: &[PathBuf]) -> Result<DataFrame, LeaderboardError> {
    let mut frames = Vec::with_capacity(files.len());
    for path in files {
        // The format-version check of every result reader, before polars reads the rows.
        crate::results::open(path).map_err(
            |crate::results::ResultsError::File { path, message }| LeaderboardError::File {
                path,
                message,
            },
        )?;
        let file = File::open(path).map_err(|e| file_err(path, e))?;
        let df = ParquetReader::new(file)
            .with_columns(Some(COLUMNS.iter().map(|c| (*c).to_string()).collect()))
            .finish()
            .map_err(|e| file_err(path, format!("not a phasebench result file: {e}")))?;
        frames.push(
            df.lazy()
                .with_column(lit(path.display().to_string()).alias("source")),
        );
    }
    concat(frames, UnionArgs::default())
        .and_then(LazyFrame::collect)
        .map_err(|e| LeaderboardError::File {
            path: files
                .first()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            message: e.to_string(),
        })
}

/// The frame's rows as [`TrialRow`]s, in frame order.
pub fn trial_rows(df: &DataFrame) -> PolarsResult<Vec<TrialRow>> {
    let s = |n: &str| df.column(n).and_then(|c| c.str().cloned());
    let u32c = |n: &str| df.column(n).and_then(|c| c.u32().cloned());
    let (suite_id, suite_sha256, task, embedder, kind, ckpt, source) = (
        s("suite_id")?,
        s("suite_sha256")?,
        s("task")?,
        s("embedder")?,
        s("embedder_kind")?,
        s("checkpoint_sha256")?,
        s("source")?,
    );
    let (version, tpg, goal_phase, goal_count) = (
        u32c("suite_version")?,
        u32c("tasks_per_goal")?,
        u32c("goal_phase")?,
        u32c("goal_count")?,
    );
    let reduced = df.column("reduced")?.bool()?.clone();
    let success = df.column("success")?.bool()?.clone();
    let trial = df.column("trial")?.u64()?.clone();
    let error = df.column("error")?.i32()?.clone();
    let pct = df.column("error_percent")?.f64()?.clone();
    let dist = df.column("distance_to_goal")?.list()?.clone();
    let distance = |i: usize| -> PolarsResult<Vec<f32>> {
        Ok(match dist.get_as_series(i) {
            Some(s) => {
                let ca = s.f32()?;
                (0..ca.len()).filter_map(|k| ca.get(k)).collect()
            }
            None => Vec::new(),
        })
    };
    let text = |a: &StringChunked, i: usize| a.get(i).unwrap_or_default().to_string();
    (0..df.height())
        .map(|i| {
            Ok(TrialRow {
                suite_id: text(&suite_id, i),
                suite_version: version.get(i).unwrap_or_default(),
                suite_sha256: text(&suite_sha256, i),
                task: text(&task, i),
                reduced: reduced.get(i).unwrap_or_default(),
                tasks_per_goal: tpg.get(i).unwrap_or_default(),
                trial: trial.get(i).unwrap_or_default(),
                goal_phase: goal_phase.get(i).unwrap_or_default(),
                goal_count: goal_count.get(i).unwrap_or_default(),
                error: error.get(i).unwrap_or_default(),
                error_percent: pct.get(i),
                success: success.get(i).unwrap_or_default(),
                embedder: text(&embedder, i),
                embedder_kind: text(&kind, i),
                checkpoint_sha256: ckpt.get(i).map(str::to_string),
                distance_to_goal: distance(i)?,
                source: text(&source, i),
            })
        })
        .collect()
}

/// Per (suite, embedder, checkpoint, goal): trials, success rate, mean |error|, mean |error %|
/// (a polars group-by; sorted by those keys).
pub fn per_goal(df: &DataFrame) -> PolarsResult<DataFrame> {
    df.clone()
        .lazy()
        .group_by([
            col("suite_id"),
            col("embedder"),
            col("checkpoint_sha256"),
            col("goal_phase"),
            col("goal_count"),
        ])
        .agg([
            len().alias("trials"),
            col("success")
                .cast(DataType::Float64)
                .mean()
                .alias("success_rate"),
            col("error")
                .abs()
                .cast(DataType::Float64)
                .mean()
                .alias("mean_abs_error"),
            col("error_percent")
                .abs()
                .mean()
                .alias("mean_abs_error_percent"),
        ])
        .sort(
            ["suite_id", "embedder", "checkpoint_sha256", "goal_count"],
            SortMultipleOptions::default().with_nulls_last(true),
        )
        .collect()
}

/// Statistics of one stratified sample: `strata[h]` holds the values of stratum `h`.
type Statistic<'a> = dyn Fn(&[Vec<f64>]) -> f64 + 'a;

/// The mean of all values, every trial weighing the same.
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
pub fn pooled_mean(strata: &[Vec<f64>]) -> f64 {
    let n: usize = strata.iter().map(Vec::len).sum();
    strata.iter().flatten().sum::<f64>() / n.max(1) as f64
}

/// The largest stratum mean, and its stratum.
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
pub fn worst_stratum(strata: &[Vec<f64>]) -> (usize, f64) {
    strata
        .iter()
        .enumerate()
        .map(|(h, v)| (h, v.iter().sum::<f64>() / v.len().max(1) as f64))
        .fold(
            (0, f64::NEG_INFINITY),
            |best, x| if x.1 > best.1 { x } else { best },
        )
}

/// Percentile interval of `statistic` under the stratified bootstrap: `resamples` draws, each
/// resampling every stratum to its own size with replacement, from ChaCha8 seeded by `seed`.
/// Returns `(low, high)` at `confidence`.
pub fn stratified_bootstrap(
    strata: &[Vec<f64>],
    statistic: &Statistic<'_>,
    options: Options,
    seed: u64,
) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sample: Vec<Vec<f64>> = strata.iter().map(|v| vec![0.0; v.len()]).collect();
    let mut stats: Vec<f64> = (0..options.resamples)
        .map(|_| {
            for (src, dst) in strata.iter().zip(&mut sample) {
                for d in dst.iter_mut() {
                    *d = src[rng.random_range(0..src.len())];
                }
            }
            statistic(&sample)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let alpha = (1.0 - options.confidence) / 2.0;
    (quantile(&stats, alpha), quantile(&stats, 1.0 - alpha))
}

/// Linear-interpolated quantile of sorted values (numpy's default).
#[expect(clippy::cast_precision_loss, reason = "resample counts far below 2^52")]
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor(), pos.ceil());
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "0 <= pos < len"
    )]
    let (a, b) = (sorted[lo as usize], sorted[hi as usize]);
    a + (b - a) * (pos - lo)
}

/// A seed per (table, row, metric), so that adding a row changes no other row's interval.
fn stream(seed: u64, parts: &[&str]) -> u64 {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(seed.to_le_bytes());
    for p in parts {
        h.update(p.as_bytes());
        h.update([0]);
    }
    u64::from_le_bytes(h.finalize()[..8].try_into().expect("8 bytes"))
}

fn estimate(strata: &[Vec<f64>], stat: &Statistic<'_>, options: Options, seed: u64) -> Estimate {
    let (lo, hi) = stratified_bootstrap(strata, stat, options, seed);
    Estimate {
        value: stat(strata),
        ci_low: Some(lo),
        ci_high: Some(hi),
        at: None,
    }
}

fn metric(name: &str, label: &str, higher_is_better: bool) -> Metric {
    Metric {
        name: name.into(),
        label: label.into(),
        higher_is_better,
    }
}

/// The run directory of a trained embedder: `RUN` of `tcn:RUN` when it is readable here, else
/// the shipped reference model (`models/*/`) whose best checkpoint has the row's SHA-256 (result
/// files name the run as it was when they were written).
pub fn run_dir(spec: &str, checkpoint_sha256: Option<&str>) -> Option<PathBuf> {
    let run = spec.strip_prefix("tcn:")?;
    let run = Path::new(run.strip_suffix("@latest").unwrap_or(run));
    if phasebench_train::run_layout::config(run).is_file() {
        return Some(run.to_path_buf());
    }
    let want = checkpoint_sha256?;
    shipped_models()
        .iter()
        .find(|(sha, _)| sha == want)
        .map(|(_, dir)| dir.clone())
}

/// `(SHA-256 of checkpoints/best/model.bpk, run directory)` of every `models/*/` run here,
/// hashed once per process (every row of every table looks them up).
fn shipped_models() -> &'static [(String, PathBuf)] {
    static MODELS: std::sync::OnceLock<Vec<(String, PathBuf)>> = std::sync::OnceLock::new();
    MODELS.get_or_init(|| {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir("models")
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        dirs.sort();
        dirs.into_iter()
            .filter_map(|dir| {
                let (_, sha) = phasebench_dataset::manifest::hash_file(
                    &dir.join("checkpoints/best/model.bpk"),
                )
                .ok()?;
                Some((sha, dir))
            })
            .collect()
    })
}

/// The variant and training data of a trained embedder whose run is found ([`run_dir`]).
fn run_info(spec: &str, checkpoint_sha256: Option<&str>) -> (Option<String>, Option<String>) {
    let Some(run) = run_dir(spec, checkpoint_sha256) else {
        return (None, None);
    };
    let Ok(text) = std::fs::read_to_string(phasebench_train::run_layout::config(&run)) else {
        return (None, None);
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return (None, None);
    };
    let s = |k: &str| v.get(k).and_then(|x| x.as_str()).map(str::to_string);
    let variant = match s("objective").as_deref() {
        Some(o) if o != "triplet" => Some(o.to_string()),
        _ => s("sampler"),
    };
    (variant, s("data"))
}

/// Everything under some directories that a leaderboard (or a figure) reads.
#[derive(Debug, Default)]
pub struct Loaded {
    /// Closed-loop trials of every result file, in file order.
    pub trials: Vec<TrialRow>,
    /// Their per-goal aggregation ([`per_goal`]).
    pub goals: Option<DataFrame>,
    /// Offline reports, by path.
    pub offline: Vec<(PathBuf, OfflineReport)>,
}

/// Reads every `results*.parquet` and `offline*.json` under `dirs` (files are taken as they
/// are).
pub fn load(dirs: &[PathBuf]) -> Result<Loaded, LeaderboardError> {
    let is_input = |n: &str| {
        (n.starts_with("results") && n.ends_with(".parquet"))
            || (n.starts_with("offline") && n.ends_with(".json"))
    };
    let mut results = Vec::new();
    for dir in dirs {
        if !dir.exists() {
            return Err(file_err(dir, "no such file or directory"));
        }
        find(dir, &is_input, &mut results)?;
    }
    // One walk; then the result files apart from the offline reports.
    let (mut results, mut offline): (Vec<PathBuf>, Vec<PathBuf>) = results
        .into_iter()
        .partition(|p| p.extension().is_some_and(|e| e == "parquet"));
    offline.retain(|p| p.extension().is_some_and(|e| e == "json"));
    results.dedup();
    offline.dedup();
    if results.is_empty() && offline.is_empty() {
        let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
        return Err(LeaderboardError::Empty(names.join(", ")));
    }
    let mut loaded = Loaded::default();
    if !results.is_empty() {
        let df = scan(&results)?;
        loaded.trials = trial_rows(&df).map_err(|e| file_err(&results[0], e))?;
        loaded.goals = Some(per_goal(&df).map_err(|e| file_err(&results[0], e))?);
    }
    for path in offline {
        let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
        let report: OfflineReport = serde_json::from_str(&text)
            .map_err(|e| file_err(&path, format!("not an offline report: {e}")))?;
        loaded.offline.push((path, report));
    }
    Ok(loaded)
}

/// Builds the leaderboard of everything under `dirs`.
pub fn build(dirs: &[PathBuf], options: Options) -> Result<Leaderboard, LeaderboardError> {
    build_from(&load(dirs)?, options)
}

/// Builds the leaderboard of what [`load`] read.
pub fn build_from(loaded: &Loaded, options: Options) -> Result<Leaderboard, LeaderboardError> {
    let mut tables = Vec::new();
    if let Some(goals) = &loaded.goals {
        tables.extend(closed_loop_tables(&loaded.trials, goals, options)?);
    }
    tables.extend(offline_tables(&loaded.offline, options)?);
    tables.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(Leaderboard {
        format: LEADERBOARD_FORMAT.into(),
        options,
        tables,
    })
}

/// `counting-v2` -> `counting`.
fn family(id: &str) -> &str {
    match id.rsplit_once("-v") {
        Some((base, v)) if !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()) => base,
        _ => id,
    }
}

fn describe(r: &TrialRow) -> String {
    format!(
        "{} ({} version {}, spec sha256 {}…{})",
        r.source,
        r.suite_id,
        r.suite_version,
        &r.suite_sha256[..r.suite_sha256.len().min(12)],
        if r.reduced {
            format!(", reduced to {} per goal", r.tasks_per_goal)
        } else {
            String::new()
        }
    )
}

/// Checks that rows of one suite family can be ranked together.
fn check_mixing(rows: &[&TrialRow]) -> Result<(), LeaderboardError> {
    let first = rows[0];
    for r in rows {
        let what = if r.suite_id != first.suite_id || r.suite_version != first.suite_version {
            "different suite versions"
        } else if r.suite_sha256 != first.suite_sha256 {
            "different spec files of one suite version"
        } else if r.reduced != first.reduced
            || (r.reduced && r.tasks_per_goal != first.tasks_per_goal)
        {
            "full and reduced runs (or reductions of different sizes)"
        } else {
            continue;
        };
        return Err(LeaderboardError::Mixed {
            what: what.into(),
            a: describe(first),
            b: describe(r),
        });
    }
    Ok(())
}

/// The number of trials the rows' selection stands for, when their suite is known here.
fn expected_trials(r: &TrialRow) -> Option<usize> {
    let suite = Suite::load(&r.suite_id).ok()?;
    (suite.sha256 == r.suite_sha256).then(|| {
        let selection = Selection {
            tasks_per_goal: r.reduced.then_some(r.tasks_per_goal),
            ..Selection::default()
        };
        suite.trials(selection).map_or(0, |t| t.len())
    })
}

/// Who a closed-loop row is: suite, embedder spec, checkpoint.
struct RowKey<'a> {
    suite: &'a str,
    spec: &'a str,
    checkpoint: Option<&'a str>,
}

/// One embedder's row of a closed-loop table from its (complete) trials.
fn closed_loop_row(
    id: &RowKey<'_>,
    trials: &[&TrialRow],
    goal_keys: &GoalIndex,
    options: Options,
    counting: bool,
) -> Row {
    let mut strata: BTreeMap<u32, Vec<&TrialRow>> = BTreeMap::new();
    for t in trials {
        strata.entry(t.goal_phase).or_default().push(t);
    }
    let column = |f: &dyn Fn(&TrialRow) -> f64| -> Vec<Vec<f64>> {
        strata
            .values()
            .map(|v| v.iter().map(|t| f(t)).collect())
            .collect()
    };
    let success = column(&|t| f64::from(u8::from(t.success)));
    let abs = column(&|t| f64::from(t.error.unsigned_abs()));
    let pct = column(&|t| t.error_percent.unwrap_or(f64::NAN).abs());
    // Not the checkpoint's hash: burn's records carry random parameter ids, so a rerun with
    // byte-identical weights has another hash, and should still get the same intervals.
    let seed = |m: &str| stream(options.seed, &[id.suite, id.spec, m]);
    // Point estimates from the polars aggregation; they must be the plain means the bootstrap
    // resamples around.
    let mean_of = |name: &str, strata: &[Vec<f64>]| {
        let v = goal_keys.pooled(id.suite, id.spec, id.checkpoint, name);
        debug_assert!(
            (v - pooled_mean(strata)).abs() < 1e-9 || v.is_nan(),
            "{name}: polars {v} vs {}",
            pooled_mean(strata)
        );
        v
    };
    let mut sr = estimate(&success, &pooled_mean, options, seed("success_rate"));
    sr.value = mean_of("success_rate", &success);
    let mut mae = estimate(&abs, &pooled_mean, options, seed("mean_abs_error"));
    mae.value = mean_of("mean_abs_error", &abs);
    let worst_stat = |s: &[Vec<f64>]| worst_stratum(s).1;
    let mut worst = estimate(&abs, &worst_stat, options, seed("worst_goal_abs_error"));
    // The goal of the largest mean |error|; on a tie, the smallest goal count.
    let top = worst_stratum(&abs).1;
    let worst_goal = strata
        .values()
        .zip(&abs)
        .filter(|(_, a)| pooled_mean(std::slice::from_ref(a)) == top)
        .map(|(v, _)| v[0].goal_count)
        .min();
    worst.at = worst_goal.map(|g| {
        if counting {
            format!("n_goal {g}")
        } else {
            format!("{g} particles")
        }
    });
    let values = if counting {
        vec![sr, mae, worst]
    } else {
        let mut p = estimate(&pct, &pooled_mean, options, seed("mean_abs_error_percent"));
        p.value = mean_of("mean_abs_error_percent", &pct);
        vec![mae, p, sr, worst]
    };
    let (variant, training_data) = run_info(id.spec, id.checkpoint);
    let sources: BTreeSet<String> = trials.iter().map(|t| t.source.clone()).collect();
    Row {
        rank: 0,
        embedder: EmbedderId {
            spec: id.spec.to_string(),
            kind: trials[0].embedder_kind.clone(),
            checkpoint_sha256: id.checkpoint.map(str::to_string),
            variant,
            training_data,
        },
        trials: trials.len(),
        values,
        sources: sources.into_iter().collect(),
    }
}

fn closed_loop_tables(
    rows: &[TrialRow],
    goals: &DataFrame,
    options: Options,
) -> Result<Vec<Table>, LeaderboardError> {
    let mut families: BTreeMap<&str, Vec<&TrialRow>> = BTreeMap::new();
    for r in rows {
        families.entry(family(&r.suite_id)).or_default().push(r);
    }
    let goal_keys = goal_frame_index(goals).map_err(|e| LeaderboardError::File {
        path: "(per-goal aggregation)".into(),
        message: e.to_string(),
    })?;
    let mut tables = Vec::new();
    for rows in families.values() {
        check_mixing(rows)?;
        let first = rows[0];
        let counting = first.task == "counting";
        let mut by_embedder: BTreeMap<(String, Option<String>), Vec<&TrialRow>> = BTreeMap::new();
        for r in rows {
            by_embedder
                .entry((r.embedder.clone(), r.checkpoint_sha256.clone()))
                .or_default()
                .push(r);
        }
        let metrics = if counting {
            vec![
                metric("success_rate", "exact success", true),
                metric("mean_abs_error", "mean |count error|", false),
                metric("worst_goal_abs_error", "worst n_goal: mean |error|", false),
            ]
        } else {
            vec![
                metric("mean_abs_error", "mean |error| (particles)", false),
                metric("mean_abs_error_percent", "mean |error| (% of full)", false),
                metric("success_rate", "within one pour", true),
                metric("worst_goal_abs_error", "worst level: mean |error|", false),
            ]
        };
        let mut table_rows = Vec::new();
        for ((spec, ckpt), trials) in by_embedder {
            check_complete(&spec, &trials)?;
            let id = RowKey {
                suite: &first.suite_id,
                spec: &spec,
                checkpoint: ckpt.as_deref(),
            };
            table_rows.push(closed_loop_row(&id, &trials, &goal_keys, options, counting));
        }
        rank(&mut table_rows, metrics[0].higher_is_better);
        tables.push(Table {
            id: first.suite_id.clone(),
            kind: "closed-loop".into(),
            task: first.task.clone(),
            suite_version: Some(first.suite_version),
            suite_sha256: Some(first.suite_sha256.clone()),
            tasks_per_goal: first.reduced.then_some(first.tasks_per_goal),
            dataset: None,
            split: None,
            metrics,
            rows: table_rows,
        });
    }
    Ok(tables)
}

/// Sorts rows by their first metric (ties: by embedder) and numbers them.
fn rank(rows: &mut [Row], higher_is_better: bool) {
    rows.sort_by(|a, b| {
        let (x, y) = (a.values[0].value, b.values[0].value);
        let order = if higher_is_better {
            y.total_cmp(&x)
        } else {
            x.total_cmp(&y)
        };
        order.then_with(|| a.embedder.cmp(&b.embedder))
    });
    for (i, r) in rows.iter_mut().enumerate() {
        r.rank = i + 1;
    }
}

fn check_complete(spec: &str, trials: &[&TrialRow]) -> Result<(), LeaderboardError> {
    let mut seen: BTreeMap<u64, &str> = BTreeMap::new();
    for t in trials {
        if let Some(other) = seen.insert(t.trial, &t.source) {
            return Err(LeaderboardError::Incomplete(format!(
                "trial {} of {} with {spec} appears twice: in {other} and in {}",
                t.trial, t.suite_id, t.source
            )));
        }
    }
    if let Some(expected) = expected_trials(trials[0])
        && expected != trials.len()
    {
        let sources: BTreeSet<&str> = trials.iter().map(|t| t.source.as_str()).collect();
        return Err(LeaderboardError::Incomplete(format!(
            "{} with {spec}: {} of the selection's {expected} trials in {} (a shard missing?)",
            trials[0].suite_id,
            trials.len(),
            sources.into_iter().collect::<Vec<_>>().join(", ")
        )));
    }
    Ok(())
}

/// The polars per-goal frame, indexed for the pooled (trial-weighted) means of a row.
struct GoalIndex {
    rows: Vec<GoalRow>,
}

/// One row of the per-goal frame: suite, embedder, checkpoint, trials, the per-goal means.
struct GoalRow {
    suite: String,
    embedder: String,
    checkpoint: Option<String>,
    trials: f64,
    means: BTreeMap<String, f64>,
}

fn goal_frame_index(goals: &DataFrame) -> PolarsResult<GoalIndex> {
    let suite = goals.column("suite_id")?.str()?.clone();
    let emb = goals.column("embedder")?.str()?.clone();
    let ck = goals.column("checkpoint_sha256")?.str()?.clone();
    let n = goals
        .column("trials")?
        .cast(&DataType::Float64)?
        .f64()?
        .clone();
    let names = ["success_rate", "mean_abs_error", "mean_abs_error_percent"];
    let cols: Vec<Float64Chunked> = names
        .iter()
        .map(|c| goals.column(c).and_then(|c| c.f64().cloned()))
        .collect::<PolarsResult<_>>()?;
    let rows = (0..goals.height())
        .map(|i| {
            let values = names
                .iter()
                .zip(&cols)
                .map(|(name, c)| ((*name).to_string(), c.get(i).unwrap_or(f64::NAN)))
                .collect();
            GoalRow {
                suite: suite.get(i).unwrap_or_default().to_string(),
                embedder: emb.get(i).unwrap_or_default().to_string(),
                checkpoint: ck.get(i).map(str::to_string),
                trials: n.get(i).unwrap_or_default(),
                means: values,
            }
        })
        .collect();
    Ok(GoalIndex { rows })
}

impl GoalIndex {
    /// The trial-weighted mean over goals of a per-goal mean.
    fn pooled(&self, suite: &str, embedder: &str, ckpt: Option<&str>, name: &str) -> f64 {
        let (mut sum, mut n) = (0.0, 0.0);
        for r in &self.rows {
            if r.suite == suite && r.embedder == embedder && r.checkpoint.as_deref() == ckpt {
                sum += r.means[name] * r.trials;
                n += r.trials;
            }
        }
        sum / n
    }
}

/// One embedder's row of an offline table.
fn offline_row(path: &Path, r: &OfflineReport, task: &str, split: &str, options: Options) -> Row {
    // One stratum per true phase: its pairs' hits (1) and misses (0), from the
    // confusion matrix.
    let strata: Vec<Vec<f64>> = r
        .reference_sequence
        .confusion
        .iter()
        .enumerate()
        .map(|(truth, counts)| {
            counts
                .iter()
                .enumerate()
                .flat_map(|(pred, &c)| {
                    std::iter::repeat_n(
                        f64::from(u8::from(pred == truth)),
                        usize::try_from(c).expect("pair counts fit in memory"),
                    )
                })
                .collect::<Vec<f64>>()
        })
        .filter(|v| !v.is_empty())
        .collect();
    let name = &r.embedder.name;
    let mut acc = estimate(
        &strata,
        &pooled_mean,
        options,
        stream(options.seed, &["offline", task, split, name]),
    );
    acc.value = r.reference_sequence.accuracy;
    // Views where tau is undefined (too few pairs) do not count.
    let taus: Vec<f64> = r
        .alignment
        .iter()
        .map(|a| a.kendall_tau)
        .filter(|t| t.is_finite())
        .collect();
    let point = |value: f64| Estimate {
        value,
        ci_low: None,
        ci_high: None,
        at: None,
    };
    let (variant, training_data) = run_info(name, r.embedder.checkpoint_sha256.as_deref());
    Row {
        rank: 0,
        embedder: EmbedderId {
            spec: name.clone(),
            kind: r.embedder.kind(),
            checkpoint_sha256: r.embedder.checkpoint_sha256.clone(),
            variant,
            training_data,
        },
        trials: r.reference_sequence.pairs,
        values: vec![
            acc,
            point(if taus.is_empty() {
                f64::NAN
            } else {
                pooled_mean(&[taus])
            }),
            point(r.value_order.voc),
        ],
        sources: vec![path.display().to_string()],
    }
}

fn offline_tables(
    reports: &[(PathBuf, OfflineReport)],
    options: Options,
) -> Result<Vec<Table>, LeaderboardError> {
    let mut groups: BTreeMap<(String, String), Vec<&(PathBuf, OfflineReport)>> = BTreeMap::new();
    for entry in reports {
        let task = if entry.1.dataset.contains("pouring") {
            "pouring"
        } else {
            "counting"
        };
        groups
            .entry((task.to_string(), entry.1.split.clone()))
            .or_default()
            .push(entry);
    }
    let metrics = vec![
        metric("ref_nn_accuracy", "reference-sequence 1-NN accuracy", true),
        metric("kendall_tau", "Kendall's tau", true),
        metric("voc", "value-order correlation", true),
    ];
    let mut tables = Vec::new();
    for ((task, split), reports) in groups {
        let (p0, r0) = &reports[0];
        let mut rows = Vec::new();
        for (path, r) in reports.iter().map(|e| (&e.0, &e.1)) {
            if r.dataset != r0.dataset || r.episodes != r0.episodes {
                return Err(LeaderboardError::Mixed {
                    what: format!("offline reports on different datasets ({task}, split {split})"),
                    a: format!(
                        "{} ({}, {} episodes)",
                        p0.display(),
                        r0.dataset,
                        r0.episodes
                    ),
                    b: format!(
                        "{} ({}, {} episodes)",
                        path.display(),
                        r.dataset,
                        r.episodes
                    ),
                });
            }
            rows.push(offline_row(path, r, &task, &split, options));
        }
        rank(&mut rows, true);
        tables.push(Table {
            id: format!("offline-{task}-{split}"),
            kind: "offline".into(),
            task,
            suite_version: None,
            suite_sha256: None,
            tasks_per_goal: None,
            dataset: Some(r0.dataset.clone()),
            split: Some(split),
            metrics: metrics.clone(),
            rows,
        });
    }
    Ok(tables)
}

/// Decimals a value is shown with: 1 from 10 up, else 3.
fn digits(v: f64) -> usize {
    if v.abs() >= 10.0 { 1 } else { 3 }
}

/// A value as the Markdown table and the site show it (`n/a` where undefined).
pub fn fmt_value(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.*}", digits(v))
    } else {
        "n/a".into()
    }
}

fn fmt_estimate(e: &Estimate) -> String {
    if !e.value.is_finite() {
        return "n/a (undefined)".into();
    }
    let digits = digits(e.value);
    let mut s = fmt_value(e.value);
    if let (Some(lo), Some(hi)) = (e.ci_low, e.ci_high) {
        s += &format!(" [{lo:.digits$}, {hi:.digits$}]");
    }
    if let Some(at) = &e.at {
        s += &format!(" ({at})");
    }
    s
}

impl Leaderboard {
    /// Markdown: one table per suite, with the intervals in brackets.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "<!-- phasebench leaderboard format {}; {:.0} % stratified bootstrap intervals, {} resamples, seed {} -->\n",
            self.format,
            self.options.confidence * 100.0,
            self.options.resamples,
            self.options.seed
        );
        for t in &self.tables {
            out += &format!("\n## {}\n\n{}\n\n", t.id, t.caption());
            out += "| rank | embedder | kind | variant | trials |";
            for m in &t.metrics {
                out += &format!(" {} |", m.label.replace('|', "\\|"));
            }
            out += "\n|---|---|---|---|---|";
            out += &"---|".repeat(t.metrics.len());
            out += "\n";
            for r in &t.rows {
                out += &format!(
                    "| {} | `{}` | {} | {} | {} |",
                    r.rank,
                    r.embedder.spec,
                    r.embedder.kind,
                    r.embedder.variant.as_deref().unwrap_or("-"),
                    r.trials
                );
                for v in &r.values {
                    out += &format!(" {} |", fmt_estimate(v));
                }
                out += "\n";
            }
        }
        out
    }

    /// Long format for Parquet: one row per (table, embedder, metric).
    pub fn to_frame(&self) -> PolarsResult<DataFrame> {
        let mut c: BTreeMap<&str, Vec<Option<String>>> = BTreeMap::new();
        let mut num: BTreeMap<&str, Vec<Option<f64>>> = BTreeMap::new();
        let mut ints: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
        for t in &self.tables {
            for r in &t.rows {
                for (m, v) in t.metrics.iter().zip(&r.values) {
                    let mut push =
                        |k: &'static str, v: Option<String>| c.entry(k).or_default().push(v);
                    push("table", Some(t.id.clone()));
                    push("kind", Some(t.kind.clone()));
                    push("task", Some(t.task.clone()));
                    push("suite_sha256", t.suite_sha256.clone());
                    push("dataset", t.dataset.clone());
                    push("embedder", Some(r.embedder.spec.clone()));
                    push("embedder_kind", Some(r.embedder.kind.clone()));
                    push("checkpoint_sha256", r.embedder.checkpoint_sha256.clone());
                    push("variant", r.embedder.variant.clone());
                    push("training_data", r.embedder.training_data.clone());
                    push("metric", Some(m.name.clone()));
                    push("at", v.at.clone());
                    let mut f = |k: &'static str, v: Option<f64>| num.entry(k).or_default().push(v);
                    f("value", Some(v.value));
                    f("ci_low", v.ci_low);
                    f("ci_high", v.ci_high);
                    let mut i = |k: &'static str, v: u64| ints.entry(k).or_default().push(v);
                    i("rank", r.rank as u64);
                    i("trials", r.trials as u64);
                    i("suite_version", u64::from(t.suite_version.unwrap_or(0)));
                    i("tasks_per_goal", u64::from(t.tasks_per_goal.unwrap_or(0)));
                    i("resamples", self.options.resamples as u64);
                    i("seed", self.options.seed);
                }
            }
        }
        let mut columns: Vec<Column> = Vec::new();
        for (k, v) in c {
            columns.push(Column::new(k.into(), v));
        }
        for (k, v) in num {
            columns.push(Column::new(k.into(), v));
        }
        for (k, v) in ints {
            columns.push(Column::new(k.into(), v));
        }
        DataFrame::new_infer_height(columns)
    }

    /// Writes `leaderboard.json`, `leaderboard.parquet` and `leaderboard.md` into `dir`
    /// (each through a temporary name). Refuses to replace them without `force`.
    pub fn write(&self, dir: &Path, force: bool) -> Result<Vec<PathBuf>, LeaderboardError> {
        let paths =
            ["leaderboard.json", "leaderboard.parquet", "leaderboard.md"].map(|n| dir.join(n));
        if !force && let Some(p) = paths.iter().find(|p| p.exists()) {
            return Err(file_err(p, "already exists; pass --force to replace it"));
        }
        phasebench_dataset::fsutil::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
        phasebench_dataset::fsutil::write_json_atomic(&paths[0], self)
            .map_err(|e| file_err(&paths[0], e))?;
        let tmp = paths[1].with_extension("parquet.tmp");
        let mut df = self.to_frame().map_err(|e| file_err(&paths[1], e))?;
        let file = File::create(&tmp).map_err(|e| file_err(&tmp, e))?;
        ParquetWriter::new(file)
            .finish(&mut df)
            .map_err(|e| file_err(&tmp, e))?;
        std::fs::rename(&tmp, &paths[1]).map_err(|e| file_err(&paths[1], e))?;
        let tmp = paths[2].with_extension("md.tmp");
        std::fs::write(&tmp, self.to_markdown()).map_err(|e| file_err(&tmp, e))?;
        std::fs::rename(&tmp, &paths[2]).map_err(|e| file_err(&paths[2], e))?;
        Ok(paths.to_vec())
    }

    /// Reads a `leaderboard.json`.
    pub fn read(path: &Path) -> Result<Self, LeaderboardError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
        let lb: Self = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
        if lb.format != LEADERBOARD_FORMAT {
            return Err(file_err(
                path,
                format!(
                    "leaderboard format {} (this phasebench reads {LEADERBOARD_FORMAT})",
                    lb.format
                ),
            ));
        }
        Ok(lb)
    }
}

impl Table {
    /// One line on what the table ranks.
    pub fn caption(&self) -> String {
        match self.kind.as_str() {
            "offline" => format!(
                "Offline progress metrics on {} split `{}` (trials = query/reference pairs).",
                self.dataset.as_deref().unwrap_or("?"),
                self.split.as_deref().unwrap_or("?")
            ),
            _ => format!(
                "Closed-loop suite `{}` (version {}, spec sha256 `{}…`){}.",
                self.id,
                self.suite_version.unwrap_or(0),
                &self.suite_sha256.as_deref().unwrap_or("")
                    [..12.min(self.suite_sha256.as_deref().map_or(0, str::len))],
                match self.tasks_per_goal {
                    Some(n) => format!(", reduced to {n} trials per goal"),
                    None => String::new(),
                }
            ),
        }
    }
}

#[cfg(test)]
#[expect(
    clippy::cast_precision_loss,
    clippy::too_many_lines,
    reason = "test arithmetic on counts below 2^10; one scenario per test, checked step by step"
)]
mod tests {
    use super::*;

    /// One embedder's trials of a reduced counting-v2 run: `error(goal_index, j)` per trial.
    struct Run<'a> {
        suite_id: &'a str,
        embedder: &'a str,
        tasks_per_goal: u32,
        error: &'a dyn Fn(usize, usize) -> i32,
    }

    /// Writes a result file as `eval run` does (`results::to_batch`, `results::write`: format
    /// 1 with its version key), one trial per task of the reduced suite.
    fn write_run(dir: &Path, run: &Run<'_>) -> PathBuf {
        use phasebench_eval::harness::{StageTimes, StepRecord, StopReason, TrialRecord};
        let suite = Suite::load(run.suite_id).unwrap();
        let selection = Selection {
            tasks_per_goal: Some(run.tasks_per_goal),
            ..Selection::default()
        };
        let trials = suite.trials(selection).unwrap();
        let per = run.tasks_per_goal as usize;
        let step = |distance_to_goal: f32| StepRecord {
            count: 0,
            nearest: 0,
            distance_to_goal,
            action: "stop".into(),
            robot: [0.0, 0.0],
        };
        let records: Vec<TrialRecord> = trials
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let error = (run.error)(k / per, k % per);
                TrialRecord {
                    spec: *t,
                    initial_count: t.initial_count,
                    final_count: u32::try_from(i64::from(t.goal_count) + i64::from(error))
                        .expect("errors keep counts >= 0"),
                    steps: vec![step(1.0), step(0.5)],
                    path_length_m: 0.0,
                    planner_retries: 0,
                    stop: StopReason::Goal,
                    failure: None,
                    roll: None,
                    times: StageTimes::default(),
                }
            })
            .collect();
        let embedder = phasebench_eval::embedder::EmbedderInfo {
            spec: run.embedder.parse().unwrap(),
            name: run.embedder.to_string(),
            dim: 8,
            checkpoint_sha256: None,
            trained_with_labels: false,
        };
        let provenance = crate::results::Provenance {
            phasebench_version: "test".into(),
            git_commit: "test".into(),
            date: "2026-12-16".into(),
            hardware: "test".into(),
        };
        let reference_seeds: Vec<u64> = (0..64).collect();
        let ctx = crate::results::RunContext {
            suite: &suite,
            selection,
            embedder: &embedder,
            reference_seeds: &reference_seeds,
            provenance: &provenance,
        };
        let path = dir
            .join(format!("{}-{}", run.suite_id, run.embedder))
            .join("results.parquet");
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let batch = crate::results::to_batch(&records, &ctx).unwrap();
        crate::results::write(&path, &batch).unwrap();
        path
    }

    fn spread(g: usize, j: usize) -> i32 {
        // Per goal a different mix of exact hits and misses of either sign; never below the
        // goal's count (goal index g of a counting suite asks for g objects).
        let pattern = [0, 0, 1, -2, 0, 3, -1, 0];
        let e = pattern[(g * 3 + j * 5) % pattern.len()] * i32::try_from(1 + g % 3).unwrap();
        e.max(-i32::try_from(g).unwrap())
    }

    /// Independent of the code above: plain means over the same error pattern, and the
    /// stratified normal-approximation interval (Var = sum_h w_h^2 s_h^2 / n_h, s_h^2 with
    /// divisor n_h as the bootstrap's plug-in) it must approach.
    fn expected(per: usize, f: &dyn Fn(&[i32]) -> Vec<f64>) -> (f64, f64, f64) {
        let strata: Vec<Vec<f64>> = (0..16)
            .map(|g| f(&(0..per).map(|j| spread(g, j)).collect::<Vec<_>>()))
            .collect();
        let n = (16 * per) as f64;
        let mean = strata.iter().flatten().sum::<f64>() / n;
        let var: f64 = strata
            .iter()
            .map(|v| {
                let nh = v.len() as f64;
                let m = v.iter().sum::<f64>() / nh;
                let s2 = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / nh;
                (nh / n).powi(2) * s2 / nh
            })
            .sum();
        let half = 1.959_964 * var.sqrt();
        (mean, mean - half, mean + half)
    }

    #[test]
    fn aggregates_and_intervals_match_an_independent_computation() {
        let dir = tempfile::tempdir().unwrap();
        let per = 8;
        write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 8,
                error: &spread,
            },
        );
        write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "oracle",
                tasks_per_goal: 8,
                error: &|_, _| 0,
            },
        );
        let options = Options {
            resamples: 4000,
            seed: 7,
            confidence: 0.95,
        };
        let board = build(&[dir.path().to_path_buf()], options).unwrap();
        assert_eq!(board.tables.len(), 1);
        let t = &board.tables[0];
        assert_eq!((t.id.as_str(), t.tasks_per_goal), ("counting-v2", Some(8)));
        // Oracle first (every trial exact), then pixels.
        assert_eq!(
            t.rows
                .iter()
                .map(|r| r.embedder.spec.as_str())
                .collect::<Vec<_>>(),
            ["oracle", "pixels"]
        );
        let oracle = &t.rows[0];
        assert_eq!(oracle.trials, 128);
        for v in &oracle.values {
            assert_eq!(
                (v.ci_low, v.ci_high),
                (Some(v.value), Some(v.value)),
                "a constant has no spread"
            );
        }
        let px = &t.rows[1];
        let success = expected(per, &|e| {
            e.iter().map(|x| f64::from(u8::from(*x == 0))).collect()
        });
        let abs = expected(per, &|e| {
            e.iter().map(|x| f64::from(x.unsigned_abs())).collect()
        });
        for (v, (mean, lo, hi)) in [(&px.values[0], success), (&px.values[1], abs)] {
            assert!((v.value - mean).abs() < 1e-12, "{} vs {mean}", v.value);
            let (l, h) = (v.ci_low.unwrap(), v.ci_high.unwrap());
            assert!(l < v.value && v.value < h);
            let width = hi - lo;
            assert!(
                (l - lo).abs() < 0.1 * width && (h - hi).abs() < 0.1 * width,
                "[{l}, {h}] vs [{lo}, {hi}]"
            );
        }
        // The worst goal: the largest per-goal mean |error|, computed by hand.
        // The worst goal: the largest per-goal mean |error| (ties: the smallest goal count).
        let suite = Suite::load("counting-v2").unwrap();
        let means: Vec<(u32, f64)> = (0..16)
            .map(|g| {
                let m = (0..per)
                    .map(|j| f64::from(spread(g, j).unsigned_abs()))
                    .sum::<f64>()
                    / per as f64;
                (suite.goal_count(suite.spec.goal_phases[g]), m)
            })
            .collect();
        let top = means.iter().map(|m| m.1).fold(f64::MIN, f64::max);
        let goal_count = means
            .iter()
            .filter(|m| m.1 == top)
            .map(|m| m.0)
            .min()
            .unwrap();
        assert!((px.values[2].value - top).abs() < 1e-12);
        assert_eq!(
            px.values[2].at.as_deref(),
            Some(format!("n_goal {goal_count}").as_str())
        );
        // Same seed, same intervals; the files round-trip.
        assert_eq!(build(&[dir.path().to_path_buf()], options).unwrap(), board);
        let out = dir.path().join("lb");
        board.write(&out, false).unwrap();
        assert_eq!(
            Leaderboard::read(&out.join("leaderboard.json")).unwrap(),
            board
        );
        assert!(
            board.write(&out, false).is_err(),
            "no overwrite without force"
        );
        let pq = ParquetReader::new(File::open(out.join("leaderboard.parquet")).unwrap())
            .finish()
            .unwrap();
        assert_eq!(pq.height(), 2 * 3);
        let md = std::fs::read_to_string(out.join("leaderboard.md")).unwrap();
        assert!(
            md.contains("| 1 | `oracle` |") && md.contains("4000 resamples, seed 7"),
            "{md}"
        );
    }

    #[test]
    fn mixing_suite_versions_or_reductions_is_refused_naming_both_files() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 2,
                error: &spread,
            },
        );
        let b = write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v3",
                embedder: "oracle",
                tasks_per_goal: 2,
                error: &|_, _| 0,
            },
        );
        let e = build(&[dir.path().to_path_buf()], Options::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("different suite versions"), "{e}");
        assert!(
            e.contains(&a.display().to_string()) && e.contains(&b.display().to_string()),
            "{e}"
        );
        assert!(
            e.contains("counting-v2") && e.contains("counting-v3"),
            "{e}"
        );

        let dir = tempfile::tempdir().unwrap();
        write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 2,
                error: &spread,
            },
        );
        write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "oracle",
                tasks_per_goal: 3,
                error: &|_, _| 0,
            },
        );
        let e = build(&[dir.path().to_path_buf()], Options::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("reduced to 2 per goal") && e.contains("reduced to 3 per goal"),
            "{e}"
        );
    }

    #[test]
    fn duplicate_or_missing_trials_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 2,
                error: &spread,
            },
        );
        let copy = dir.path().join("again/results.parquet");
        std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
        std::fs::copy(&a, &copy).unwrap();
        let e = build(&[dir.path().to_path_buf()], Options::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("appears twice") && e.contains("again/results.parquet"),
            "{e}"
        );

        // Half the trials (a shard's worth) of a selection.
        let dir = tempfile::tempdir().unwrap();
        let p = write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 2,
                error: &spread,
            },
        );
        let half = crate::results::read(&p).unwrap().slice(0, 16);
        crate::results::write(&p, &half).unwrap();
        let e = build(&[dir.path().to_path_buf()], Options::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("16 of the selection's 32 trials"), "{e}");
    }

    /// The leaderboard reads result files through the results module's format check: a
    /// Parquet file with the right columns but no format version is refused by name.
    #[test]
    fn a_file_without_the_format_version_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 2,
                error: &spread,
            },
        );
        let mut df = ParquetReader::new(File::open(&p).unwrap())
            .finish()
            .unwrap();
        ParquetWriter::new(File::create(&p).unwrap())
            .finish(&mut df)
            .unwrap();
        let e = build(&[dir.path().to_path_buf()], Options::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&p.display().to_string()) && e.contains("not a phasebench result file"),
            "{e}"
        );
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
        assert_eq!(quantile(&v, 1.0), 4.0);
    }
}
