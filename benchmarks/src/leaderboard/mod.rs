//! The leaderboard: per-trial result files (and offline reports) aggregated into one table per
//! suite, each metric with a stratified bootstrap confidence interval.
//!
//! Inputs are the directories given; every `results*.parquet` (format
//! [`crate::results::RESULTS_FORMAT`], read by [`crate::results::read_trials`]) and every
//! offline report (`offline*.json`, the JSON `phasebench eval offline` writes) under them is
//! read ([`load`]). The point estimates are polars group-bys (`aggregate`), the one
//! aggregation engine; the site's per-goal tables and figures read the same [`GoalStats`].
//!
//! Tables:
//! - one per closed-loop suite (`closed_loop`): rows are embedders (spec, kind, variant and
//!   training data when the run directory is readable (`provenance`), checkpoint SHA-256);
//!   counting columns are the exact-success rate, mean |n_final - n_goal| and the worst goal
//!   (largest mean |error|); pouring columns are the share within one pour, mean |error| in
//!   particles and in % of full, and the worst level;
//! - one per (task, split, dataset) of offline reports (`offline`): reference-sequence 1-NN
//!   accuracy, Kendall's tau (mean over views), value-order correlation.
//!
//! Confidence intervals are percentile intervals of a stratified bootstrap (`bootstrap`, as
//! rliable does): each resample draws, within every stratum (goal of a suite), as many trials
//! as it holds, with replacement, from a ChaCha8 stream seeded by [`Options::seed`]; the number
//! of resamples and the seed are recorded. Offline metrics resample query episodes, the unit
//! their pairs share (`offline`: reports before format 4 resample the 1-NN's pairs by true
//! phase, before format 3 give tau and the VOC no interval). [`Leaderboard::write`] writes the tables as `leaderboard.json`,
//! `leaderboard.parquet` (long format) and `leaderboard.md`.
//!
//! [`compare`] pairs rows across suites whose trials are the same (`leaderboard compare`).
//!
//! Refused (an error naming both files): results of different versions or spec hashes of one
//! suite, or of a suite (or spec) this build does not ship; full and reduced runs (or
//! reductions of different sizes) of one suite; offline reports that name one dataset but
//! scored different contents (their digests differ); a trial twice for one embedder; an embedder's trials short of the selection
//! they claim.

mod aggregate;
mod bootstrap;
mod closed_loop;
pub mod compare;
mod offline;
mod provenance;
mod render;
pub mod scorecard;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_eval::offline::OfflineReport;
use serde::{Deserialize, Serialize};

pub use aggregate::GoalStats;
pub use provenance::{KnownRuns, RunInfo};
pub use render::{fmt_value, versus_first_cell, versus_first_label};

use crate::results::TrialRow;
use crate::verify::RerunRecord;
use bootstrap::Units;

/// Version of the leaderboard files (`leaderboard.json`, `leaderboard.parquet`). 2 (issue
/// #24): rows carry the weights digest and their re-run mark ([`RerunMark`]). 3: rows carry
/// their paired difference to rank 1 ([`Row::versus_first`]).
pub const LEADERBOARD_FORMAT: &str = "3";
/// The versions [`Leaderboard::read`] accepts (format 1 reads without the weights digest and
/// the re-run mark, formats 1-2 without the paired difference).
pub const LEADERBOARD_READ_FORMATS: [&str; 3] = ["1", "2", LEADERBOARD_FORMAT];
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
    /// A result file that cannot be read as one.
    #[error(transparent)]
    Results(#[from] crate::results::ResultsError),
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
    #[serde(deserialize_with = "phasebench_metrics::nan_if_null")]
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
    /// The weights digest the rows recorded (result format 2, offline format 3).
    #[serde(default)]
    pub weights_sha256: Option<String>,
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
    /// What spot re-runs of those files found (closed loop; `None`: none re-run).
    #[serde(default)]
    pub rerun: Option<RerunMark>,
    /// This row's first metric minus rank 1's, paired on the units both were scored on (query
    /// episodes offline, trials within their goals in closed loop), with the interval of a
    /// bootstrap that resamples those units (`bootstrap::paired_difference`). Two rows whose own
    /// intervals overlap can still differ beyond doubt when they succeed and fail on the same
    /// units, and the other way round. `None` for rank 1, for offline reports before format 4
    /// (no per-episode values) and in files before leaderboard format 3.
    #[serde(default)]
    pub versus_first: Option<Estimate>,
}

/// The re-run records ([`crate::verify::RerunRecord`]) of a row's files, summed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RerunMark {
    /// Of the row's files, how many have a record.
    pub files: usize,
    /// Trials re-run.
    pub trials: usize,
    /// Of them, how many gave the file's outcome with the file's weights.
    pub agreed: usize,
    /// Who re-ran them: `commit date` per record, sorted.
    pub by: Vec<String>,
}

impl RerunMark {
    /// The mark of the records among `sources` (`None` when none has one).
    fn of(sources: &[String], records: &BTreeMap<String, RerunRecord>) -> Option<Self> {
        let found: Vec<&RerunRecord> = sources.iter().filter_map(|s| records.get(s)).collect();
        if found.is_empty() {
            return None;
        }
        let mut by: Vec<String> = found
            .iter()
            .map(|r| format!("{} {}", r.provenance.git_commit, r.provenance.date))
            .collect();
        by.sort();
        by.dedup();
        Some(Self {
            files: found.len(),
            trials: found.iter().map(|r| r.trials.len()).sum(),
            agreed: found.iter().map(|r| r.agreed()).sum(),
            by,
        })
    }

    /// `16/16 agreed` (or `14/16 agreed`).
    pub fn summary(&self) -> String {
        format!("{}/{} agreed", self.agreed, self.trials)
    }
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

/// Everything under some directories that a leaderboard (or a figure) reads.
#[derive(Debug, Default)]
pub struct ResultSet {
    /// Closed-loop trials of every result file, in file order.
    pub trials: Vec<TrialRow>,
    /// Offline reports, by path.
    pub offline: Vec<(PathBuf, OfflineReport)>,
    /// Re-run records, by the result file (as `TrialRow::source` names it) whose bytes they
    /// are about: only those read with [`ResultSet::with_reruns`].
    pub reruns: BTreeMap<String, RerunRecord>,
    /// The result files read, in order.
    pub result_files: Vec<PathBuf>,
    /// The training runs rows are described by, found by checkpoint digest: the shipped
    /// models, and the runs named with [`ResultSet::with_runs`].
    pub runs: KnownRuns,
    /// The trials' aggregates (`aggregate`).
    aggregates: aggregate::Aggregates,
}

impl ResultSet {
    /// The trials' per-goal statistics, sorted by suite, embedder, checkpoint and goal count.
    pub fn goals(&self) -> &[GoalStats] {
        &self.aggregates.goals
    }

    /// Also describes rows by these training runs (`--runs`: the caller's own), matched by
    /// checkpoint digest as the shipped models are.
    #[must_use]
    pub fn with_runs(mut self, runs: &[PathBuf]) -> Self {
        self.runs = KnownRuns::new(runs);
        self
    }
}

/// The repository's own re-run records (`leaderboard verify --rerun N --record DIR`), read
/// when no other directory of records is given ([`ResultSet::with_reruns`]).
pub const DEFAULT_RERUNS: &str = "lab/results/reruns";

/// Reads every `results*.parquet` and `offline*.json` under `dirs` (files are taken as they
/// are). Re-run records found there are not read: a record beside a submitted file is the
/// submitter's word; records come only from directories given as such
/// ([`ResultSet::with_reruns`]).
pub fn load(dirs: &[PathBuf]) -> Result<ResultSet, LeaderboardError> {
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
    results.dedup();
    offline.dedup();
    if results.is_empty() && offline.is_empty() {
        let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
        return Err(LeaderboardError::Empty(names.join(", ")));
    }
    let mut loaded = ResultSet {
        runs: KnownRuns::new(&[]),
        ..ResultSet::default()
    };
    for path in &results {
        loaded.trials.extend(crate::results::read_trials(path)?);
    }
    loaded.result_files = results.clone();
    loaded.aggregates =
        aggregate::aggregate(&loaded.trials).map_err(|e| LeaderboardError::File {
            path: results
                .first()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            message: format!("aggregating the trials: {e}"),
        })?;
    for path in offline {
        let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
        let report = OfflineReport::from_json(&text)
            .map_err(|e| file_err(&path, format!("not an offline report: {e}")))?;
        loaded.offline.push((path, report));
    }
    Ok(loaded)
}

impl ResultSet {
    /// Reads the re-run records (`rerun-<sha256>.json`) under `dirs`, and joins each to the
    /// result file whose bytes it names; records of files not read are left out. `None`: the
    /// repository's own, [`DEFAULT_RERUNS`], where that directory exists. Only records from
    /// here mark a row as re-run: never one found among the results being ranked.
    pub fn with_reruns(mut self, dirs: Option<&[PathBuf]>) -> Result<Self, LeaderboardError> {
        let default = [PathBuf::from(DEFAULT_RERUNS)];
        let dirs: &[PathBuf] = match dirs {
            Some(d) => d,
            None if default[0].is_dir() => &default,
            None => &[],
        };
        let mut records = Vec::new();
        for dir in dirs {
            if !dir.exists() {
                return Err(file_err(dir, "no such directory of re-run records"));
            }
            find(dir, &crate::verify::is_record_name, &mut records)?;
        }
        records.dedup();
        if records.is_empty() || self.result_files.is_empty() {
            return Ok(self);
        }
        let mut by_digest = BTreeMap::new();
        for path in &self.result_files {
            by_digest.insert(
                crate::verify::file_sha256(path)?,
                path.display().to_string(),
            );
        }
        for path in &records {
            let record = RerunRecord::read(path)?;
            if let Some(source) = by_digest.get(&record.results_sha256) {
                self.reruns.entry(source.clone()).or_insert(record);
            }
        }
        Ok(self)
    }
}

/// Builds the leaderboard of everything under `dirs`.
pub fn build(dirs: &[PathBuf], options: Options) -> Result<Leaderboard, LeaderboardError> {
    build_from(&load(dirs)?, options)
}

/// Builds the leaderboard of what [`load`] read.
pub fn build_from(loaded: &ResultSet, options: Options) -> Result<Leaderboard, LeaderboardError> {
    let mut tables = closed_loop::closed_loop_tables(loaded, options)?;
    tables.extend(offline::offline_tables(
        &loaded.offline,
        &loaded.runs,
        options,
    )?);
    tables.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(Leaderboard {
        format: LEADERBOARD_FORMAT.into(),
        options,
        tables,
    })
}

/// A column of a table.
fn metric(name: &str, label: &str, higher_is_better: bool) -> Metric {
    Metric {
        name: name.into(),
        label: label.into(),
        higher_is_better,
    }
}

/// Sorts rows by their first metric (ties: by embedder), numbers them, and gives every row
/// after the first its paired difference to rank 1 ([`Row::versus_first`]) from the units each
/// row was scored on (`None`: it cannot be paired). `table` names the table in the difference's
/// bootstrap seed.
fn rank(
    mut rows: Vec<(Row, Option<Units>)>,
    higher_is_better: bool,
    table: &str,
    options: Options,
) -> Vec<Row> {
    rows.sort_by(|(a, _), (b, _)| {
        let (x, y) = (a.values[0].value, b.values[0].value);
        let order = if higher_is_better {
            y.total_cmp(&x)
        } else {
            x.total_cmp(&y)
        };
        order.then_with(|| a.embedder.cmp(&b.embedder))
    });
    let first = rows
        .first()
        .and_then(|(r, u)| Some((r.embedder.spec.clone(), u.clone()?)));
    rows.into_iter()
        .enumerate()
        .map(|(i, (mut r, units))| {
            r.rank = i + 1;
            if let (true, Some((first_spec, first_units)), Some(units)) = (i > 0, &first, units) {
                let seed = bootstrap::interval_seed(
                    options.seed,
                    &[table, "versus_first", &r.embedder.spec, first_spec],
                );
                r.versus_first = bootstrap::paired_difference(&units, first_units, options, seed);
            }
            r
        })
        .collect()
}
