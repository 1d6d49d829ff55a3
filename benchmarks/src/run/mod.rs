//! Running a suite: the embedder, the renderer, the reference sequences, the harness, the result
//! file and a summary; [`staging`]: the file that lets an interrupted run resume.

pub mod staging;

use std::path::{Path, PathBuf};
use std::time::Instant;

use phasebench_datagen::render::{RenderError, Renderer};
use phasebench_dataset::{RunMode, Task};
use phasebench_eval::embedder::{self, EmbedError};
use phasebench_eval::harness::{self, HarnessConfig, HarnessError, Rollout, TrialRecord};
use serde::{Deserialize, Serialize};

use crate::results::{self, Provenance, ResultsError, RunContext};
use crate::suite::{Selection, Suite};

/// Errors of a benchmark run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The embedder could not be built.
    #[error(transparent)]
    Embedder(#[from] EmbedError),
    /// No renderer.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The harness failed.
    #[error(transparent)]
    Harness(#[from] HarnessError),
    /// The suite or selection is bad.
    #[error(transparent)]
    Suite(#[from] crate::suite::SuiteError),
    /// Writing results failed.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// An output exists.
    #[error("{}: already exists; pass --force to replace it", .0.display())]
    Exists(PathBuf),
    /// `--resume` of a run whose result file is already written.
    #[error("{}: the run is finished, there is nothing to resume; pass --force to run it again", .0.display())]
    Finished(PathBuf),
    /// An interrupted run's staging file is there and neither `--resume` nor `--force` was given.
    #[error(
        "{}: an interrupted run with {trials} finished trials; pass --resume to continue it or --force to start over",
        path.display()
    )]
    Interrupted {
        /// The staging file.
        path: PathBuf,
        /// Trials it holds.
        trials: usize,
    },
    /// The staging file is unreadable or another run's.
    #[error(transparent)]
    Staging(#[from] staging::StagingError),
    /// A rollout log could not be written.
    #[error(transparent)]
    Rollout(#[from] crate::rollouts::RolloutError),
}

/// How to run a suite.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Which trials.
    pub selection: Selection,
    /// The embedder to load (`--embedder`, a published run already resolved).
    pub embedder: embedder::EmbedderSpec,
    /// The name rows record for it (the spec as given, e.g. a run's URL).
    pub embedder_name: String,
    /// Trials in flight at once.
    pub concurrency: usize,
    /// Worker threads.
    pub threads: usize,
    /// Multisampling of the renderer (4 as datagen; 1 where the adapter has none).
    pub msaa: u32,
    /// The git commit of the build (provenance).
    pub git_commit: String,
    /// Write each trial's rollout as an MCAP log under this directory.
    pub log_rollouts: Option<PathBuf>,
    /// New (refuse existing outputs), replace them (`--force`), or continue an interrupted run
    /// from its staging file (`--resume`).
    pub mode: RunMode,
}

/// Per-goal aggregates of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalSummary {
    /// Goal frame.
    pub goal_phase: u16,
    /// Goal count.
    pub goal_count: u32,
    /// Trials.
    pub trials: usize,
    /// Mean of `final - goal`.
    pub mean_error: f64,
    /// Its standard deviation (population).
    pub std_error: f64,
    /// Mean `abs(final - goal)`.
    pub mean_abs_error: f64,
    /// Share of successes.
    pub success_rate: f64,
}

/// What a run did, in numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Suite id.
    pub suite: String,
    /// Embedder spec.
    pub embedder: String,
    /// Trials run.
    pub trials: usize,
    /// Whether reduced.
    pub reduced: bool,
    /// Share of successes.
    pub success_rate: f64,
    /// Mean `abs(final - goal)`.
    pub mean_abs_error: f64,
    /// Trials per stop reason: goal, cap, planner failure.
    pub stops: [usize; 3],
    /// Per goal.
    pub per_goal: Vec<GoalSummary>,
    /// Wall-clock seconds of the whole run (references included).
    pub wall_s: f64,
    /// Trials run per second of this invocation's wall clock.
    pub trials_per_s: f64,
    /// Seconds summed over trials per stage: setup, physics, planning, render, embed.
    pub stage_s: [f64; 5],
    /// Policy steps taken in all.
    pub steps: usize,
    /// Trials read back from an interrupted run's staging file (`--resume`) rather than run by
    /// this invocation; `wall_s` and `trials_per_s` are this invocation's.
    #[serde(default)]
    pub resumed_trials: usize,
}

/// (mean, population standard deviation) of `values`, (0, 0) when empty: the one copy the
/// suite summaries and the site's figures both use.
#[expect(
    clippy::cast_precision_loss,
    reason = "trial counts and errors far below 2^52"
)]
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Aggregates records of `task`.
#[expect(
    clippy::cast_precision_loss,
    reason = "trial counts and errors far below 2^52"
)]
pub fn summarize(
    task: Task,
    records: &[TrialRecord],
    suite: &str,
    embedder: &str,
    reduced: bool,
    wall_s: f64,
) -> RunSummary {
    let mut goals: Vec<(u16, u32)> = records
        .iter()
        .map(|r| (r.spec.goal_phase, r.spec.goal_count))
        .collect();
    goals.sort_by_key(|&(_, count)| count);
    goals.dedup();
    let rate = |rs: &[&TrialRecord]| {
        rs.iter().filter(|r| results::success(task, r)).count() as f64 / rs.len().max(1) as f64
    };
    let per_goal = goals
        .iter()
        .map(|&(goal_phase, goal_count)| {
            let rs: Vec<&TrialRecord> = records
                .iter()
                .filter(|r| r.spec.goal_phase == goal_phase)
                .collect();
            let errors: Vec<f64> = rs.iter().map(|r| f64::from(results::error(r))).collect();
            let (mean_error, std_error) = mean_std(&errors);
            let abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
            GoalSummary {
                goal_phase,
                goal_count,
                trials: rs.len(),
                mean_error,
                std_error,
                mean_abs_error: mean_std(&abs).0,
                success_rate: rate(&rs),
            }
        })
        .collect();
    let all: Vec<&TrialRecord> = records.iter().collect();
    let abs: Vec<f64> = records
        .iter()
        .map(|r| f64::from(results::error(r).unsigned_abs()))
        .collect();
    let mut stops = [0; 3];
    let mut stage_s = [0.0; 5];
    for r in records {
        stops[r.stop as usize] += 1;
        stage_s[0] += r.times.setup_s;
        stage_s[1] += r.times.act_s;
        stage_s[2] += r.times.plan_s;
        stage_s[3] += r.times.render_s;
        stage_s[4] += r.times.embed_s;
    }
    RunSummary {
        suite: suite.to_string(),
        embedder: embedder.to_string(),
        trials: records.len(),
        reduced,
        success_rate: rate(&all),
        mean_abs_error: mean_std(&abs).0,
        stops,
        per_goal,
        wall_s,
        trials_per_s: records.len() as f64 / wall_s.max(1e-9),
        stage_s,
        steps: records.iter().map(|r| r.steps.len()).sum(),
        resumed_trials: 0,
    }
}

/// The summary as the table `phasebench eval run` prints.
pub fn format_summary(task: Task, s: &RunSummary) -> String {
    let unit = match task {
        Task::Counting => "n_goal",
        Task::Pouring => "goal (particles)",
    };
    let mut out = format!(
        "{} with {}{}: {} trials, success {:.3}, mean |error| {:.2}; stops: {} goal, {} cap, {} planner failure\n",
        s.suite,
        s.embedder,
        if s.reduced { " (reduced)" } else { "" },
        s.trials,
        s.success_rate,
        s.mean_abs_error,
        s.stops[0],
        s.stops[1],
        s.stops[2]
    );
    if s.resumed_trials > 0 {
        out += &format!(
            "({} of the trials finished before an interruption and were read back from the staging file)\n",
            s.resumed_trials
        );
    }
    out += &format!("{unit:>16} | trials | final - goal (mean ± std) | mean |err| | success\n");
    for g in &s.per_goal {
        out += &format!(
            "{:>16} | {:>6} | {:>+10.2} ± {:<12.2} | {:>10.2} | {:.2}\n",
            g.goal_count, g.trials, g.mean_error, g.std_error, g.mean_abs_error, g.success_rate
        );
    }
    let total: f64 = s.stage_s.iter().sum::<f64>().max(1e-9);
    out += &format!(
        "{:.1} s wall, {:.2} trials/s, {} policy steps; trial time: world setup {:.0} %, physics {:.0} %, planning {:.0} %, render {:.0} %, embed {:.0} %\n",
        s.wall_s,
        s.trials_per_s,
        s.steps,
        100.0 * s.stage_s[0] / total,
        100.0 * s.stage_s[1] / total,
        100.0 * s.stage_s[2] / total,
        100.0 * s.stage_s[3] / total,
        100.0 * s.stage_s[4] / total,
    );
    out
}

/// The result file's name for a selection: `results.parquet`, or
/// `results-shard-K-of-N.parquet`.
pub fn results_name(selection: Selection) -> String {
    if selection.num_shards > 1 {
        format!(
            "results-shard-{}-of-{}.parquet",
            selection.shard_index, selection.num_shards
        )
    } else {
        "results.parquet".to_string()
    }
}

/// The result, summary and staging files of a run, in `out` (created). [`RunMode::New`] refuses existing results,
/// an interrupted run's staging file and a non-empty rollout directory; [`RunMode::Replace`]
/// removes the staging file; [`RunMode::Resume`] refuses a finished run's results (there is
/// nothing to resume) and keeps the rollout logs of the staged trials.
fn output_paths(options: &RunOptions, out: &Path) -> Result<(PathBuf, PathBuf, PathBuf), RunError> {
    let name = results_name(options.selection);
    let results_path = out.join(&name);
    let summary_path = out.join(
        name.replace("results", "summary")
            .replace(".parquet", ".json"),
    );
    let staging_path = staging::path_for(&results_path);
    let replace = options.mode == RunMode::Replace;
    for p in [&results_path, &summary_path] {
        if p.exists() && !replace {
            return Err(if options.mode == RunMode::Resume {
                RunError::Finished(results_path.clone())
            } else {
                RunError::Exists(p.clone())
            });
        }
    }
    match options.mode {
        RunMode::New if staging_path.exists() => {
            let trials = staging::read(&staging_path).map_or(0, |s| s.records.len());
            return Err(RunError::Interrupted {
                path: staging_path,
                trials,
            });
        }
        RunMode::Replace if staging_path.exists() => {
            std::fs::remove_file(&staging_path).map_err(|e| staging::StagingError::Io {
                path: staging_path.clone(),
                message: format!("cannot remove: {e}"),
            })?;
        }
        _ => {}
    }
    if let Some(dir) = &options.log_rollouts
        && options.mode == RunMode::New
        && std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some())
    {
        return Err(RunError::Exists(dir.clone()));
    }
    phasebench_dataset::fsutil::create_dir_all(out).map_err(|e| ResultsError::File {
        path: out.display().to_string(),
        message: e.to_string(),
    })?;
    Ok((results_path, summary_path, staging_path))
}

/// What a run wrote.
pub struct RunOutput {
    /// The records, in suite order.
    pub records: Vec<TrialRecord>,
    /// The aggregates.
    pub summary: RunSummary,
    /// The result file.
    pub results: PathBuf,
    /// The summary file.
    pub summary_path: PathBuf,
    /// What the caller should say but that did not stop the run (a dropped half-written
    /// staging line, a staging file that could not be written).
    pub warnings: Vec<String>,
}

/// Runs the trials of `suite` that `options` select and writes `out/results*.parquet` and
/// `out/summary*.json`; while it runs, each finished trial is appended to the staging file
/// ([`staging`]), which [`RunMode::Resume`] continues from. `on_trial(done, total)` is called
/// as trials end (`done` counts resumed trials; the first call, with the resumed count, comes
/// before any trial runs).
pub fn run_suite(
    suite: &Suite,
    options: &RunOptions,
    out: &Path,
    on_trial: &mut dyn FnMut(usize, usize),
) -> Result<RunOutput, RunError> {
    let t0 = Instant::now();
    let (results_path, summary_path, staging_path) = output_paths(options, out)?;
    let spec = &suite.spec;
    let size = spec.image_size;
    let trials = suite.trials(options.selection)?;
    let (embedder, info) =
        embedder::load_named(&options.embedder, &options.embedder_name, [size, size])?;
    let mut renderer = Renderer::new(size, size, options.msaa)?;
    let provenance = Provenance::here(&options.git_commit, &renderer.adapter().label());
    let header = staging::Header::new(suite, options.selection, &info, options.msaa, &provenance);
    let indices: Vec<u64> = trials.iter().map(|t| t.index).collect();
    let staging::Opened {
        writer,
        records: mut done_records,
        header,
        warning,
    } = staging::open(
        &staging_path,
        options.mode == RunMode::Resume,
        header,
        &indices,
    )?;
    let mut warnings: Vec<String> = warning.into_iter().collect();
    // The run's start, as its first invocation recorded it.
    let provenance = header.provenance;
    let resumed = done_records.len();
    let remaining: Vec<_> = trials
        .iter()
        .filter(|t| !done_records.contains_key(&t.index))
        .copied()
        .collect();
    let reference_seeds = suite.reference_seeds();
    let references = suite.build_references(&mut renderer, embedder.as_ref())?;
    let total = trials.len();
    let mut done = resumed;
    on_trial(done, total);
    let mut sink = Sink {
        writer,
        rollouts: options.log_rollouts.as_deref(),
        staging_error: None,
        rollout_error: None,
    };
    let ctx = RunContext {
        suite,
        selection: options.selection,
        embedder: &info,
        reference_seeds: &reference_seeds,
        provenance: &provenance,
    };
    let new_records = harness::run(
        &remaining,
        &references,
        embedder.as_ref(),
        &mut renderer,
        HarnessConfig {
            task: spec.task,
            resolution: size,
            world_version: suite.world_version(),
            step_cap: spec.step_cap,
            concurrency: options.concurrency,
            threads: options.threads,
            keep_rollouts: options.log_rollouts.is_some(),
            looks: suite.looks(),
        },
        &mut |record: &TrialRecord, rollout: Option<Rollout>| {
            done += 1;
            sink.take(&ctx, record, rollout);
            on_trial(done, total);
        },
    )?;
    warnings.extend(sink.finish()?);
    done_records.extend(new_records.into_iter().map(|r| (r.spec.index, r)));
    let records: Vec<TrialRecord> = trials
        .iter()
        .map(|t| {
            done_records
                .remove(&t.index)
                .expect("every trial staged or run")
        })
        .collect();
    let summary = write_outputs(
        &records,
        &ctx,
        (&results_path, &summary_path),
        resumed,
        t0.elapsed().as_secs_f64(),
    )?;
    // Only now is the run complete; its staging file goes.
    warnings.extend(staging::remove(&staging_path));
    Ok(RunOutput {
        records,
        summary,
        results: results_path,
        summary_path,
        warnings,
    })
}

/// Where finished trials go while a suite runs: the staging file (a failure to write it is kept
/// and reported, not fatal: the run can still finish) and the rollout logs.
struct Sink<'a> {
    writer: staging::Writer,
    rollouts: Option<&'a Path>,
    staging_error: Option<staging::StagingError>,
    rollout_error: Option<RunError>,
}

impl Sink<'_> {
    /// Stages a finished trial and writes its rollout log.
    fn take(&mut self, ctx: &RunContext<'_>, record: &TrialRecord, rollout: Option<Rollout>) {
        if self.staging_error.is_none()
            && let Err(e) = self.writer.push(record)
        {
            self.staging_error = Some(e);
        }
        if let (Some(dir), Some(rollout)) = (self.rollouts, rollout)
            && self.rollout_error.is_none()
            && let Err(e) = crate::rollouts::write(dir, ctx, record, &rollout)
        {
            self.rollout_error = Some(e.into());
        }
    }

    /// After the last trial: a rollout log that could not be written is an error; a staging
    /// failure a warning.
    fn finish(self) -> Result<Option<String>, RunError> {
        if let Some(e) = self.rollout_error {
            return Err(e);
        }
        Ok(self
            .staging_error
            .map(|e| format!("{e} (the run went on; it cannot be resumed from there)")))
    }
}

/// Writes the result file and the summary of a finished run (`resumed` of its trials read back
/// from the staging file, `wall_s` this invocation's).
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
fn write_outputs(
    records: &[TrialRecord],
    ctx: &RunContext<'_>,
    (results_path, summary_path): (&Path, &Path),
    resumed: usize,
    wall_s: f64,
) -> Result<RunSummary, RunError> {
    let spec = &ctx.suite.spec;
    let batch = results::to_batch(records, ctx).map_err(|e| ResultsError::File {
        path: results_path.display().to_string(),
        message: e.to_string(),
    })?;
    results::write(results_path, &batch)?;
    let mut summary = summarize(
        spec.task,
        records,
        &spec.id,
        &ctx.embedder.name,
        ctx.selection
            .tasks_per_goal
            .is_some_and(|n| n < spec.trials_per_goal),
        wall_s,
    );
    summary.resumed_trials = resumed;
    summary.trials_per_s = (records.len() - resumed) as f64 / wall_s.max(1e-9);
    phasebench_dataset::fsutil::write_json_atomic(summary_path, &summary).map_err(|e| {
        ResultsError::File {
            path: summary_path.display().to_string(),
            message: e.to_string(),
        }
    })?;
    Ok(summary)
}
