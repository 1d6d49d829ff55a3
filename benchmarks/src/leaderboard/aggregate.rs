//! The one aggregation engine of closed-loop trials: polars group-bys, per goal and per row
//! (suite, embedder, checkpoint). The leaderboard's point estimates and the site's per-goal
//! tables and figures all come from here; polars types stay inside this file.

use std::collections::BTreeMap;

use polars::prelude::*;

use crate::results::TrialRow;

/// Who a closed-loop row is: suite, embedder spec, checkpoint.
pub type RowKey = (String, String, Option<String>);

/// One embedder's closed-loop trials of one goal of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalStats {
    /// Suite id.
    pub suite_id: String,
    /// Embedder spec.
    pub embedder: String,
    /// Checkpoint SHA-256 of a trained embedder.
    pub checkpoint_sha256: Option<String>,
    /// The goal phase.
    pub goal_phase: u32,
    /// The count it stands for.
    pub goal_count: u32,
    /// Trials.
    pub trials: usize,
    /// Share of successes.
    pub success_rate: f64,
    /// Mean of `final - goal`.
    pub mean_error: f64,
    /// Its standard deviation (divisor n).
    pub std_error: f64,
    /// Mean `|final - goal|`.
    pub mean_abs_error: f64,
    /// Pouring: mean `|error|` in % of full (NaN for counting).
    pub mean_abs_error_percent: f64,
}

/// A row's means over all its trials (every trial weighing the same).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowMeans {
    /// Share of successes.
    pub success_rate: f64,
    /// Mean `|final - goal|`.
    pub mean_abs_error: f64,
    /// Pouring: mean `|error|` in % of full (NaN for counting).
    pub mean_abs_error_percent: f64,
}

/// The aggregates of a set of trials.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Aggregates {
    /// Per goal, sorted by suite, embedder, checkpoint and goal count.
    pub goals: Vec<GoalStats>,
    /// Per row.
    pub rows: BTreeMap<RowKey, RowMeans>,
}

/// Aggregates `trials` per goal and per row.
pub fn aggregate(trials: &[TrialRow]) -> PolarsResult<Aggregates> {
    if trials.is_empty() {
        return Ok(Aggregates::default());
    }
    let text = |name: &str, f: &dyn Fn(&TrialRow) -> &str| {
        Column::new(name.into(), trials.iter().map(f).collect::<Vec<&str>>())
    };
    let df = DataFrame::new_infer_height(vec![
        text("suite_id", &|t| &t.suite_id),
        text("embedder", &|t| &t.embedder),
        Column::new(
            "checkpoint_sha256".into(),
            trials
                .iter()
                .map(|t| t.checkpoint_sha256.as_deref())
                .collect::<Vec<Option<&str>>>(),
        ),
        Column::new(
            "goal_phase".into(),
            trials.iter().map(|t| t.goal_phase).collect::<Vec<u32>>(),
        ),
        Column::new(
            "goal_count".into(),
            trials.iter().map(|t| t.goal_count).collect::<Vec<u32>>(),
        ),
        Column::new(
            "error".into(),
            trials
                .iter()
                .map(|t| f64::from(t.error))
                .collect::<Vec<f64>>(),
        ),
        Column::new(
            "error_percent".into(),
            trials
                .iter()
                .map(|t| t.error_percent)
                .collect::<Vec<Option<f64>>>(),
        ),
        Column::new(
            "success".into(),
            trials
                .iter()
                .map(|t| f64::from(u8::from(t.success)))
                .collect::<Vec<f64>>(),
        ),
    ])?;
    let row_keys = [col("suite_id"), col("embedder"), col("checkpoint_sha256")];
    let sort = |by: &[&str]| {
        (
            by.iter().map(|s| (*s).to_string()).collect::<Vec<_>>(),
            SortMultipleOptions::default().with_nulls_last(true),
        )
    };
    let means = [
        len().alias("trials"),
        col("success").mean().alias("success_rate"),
        col("error").abs().mean().alias("mean_abs_error"),
        col("error_percent")
            .abs()
            .mean()
            .alias("mean_abs_error_percent"),
    ];
    let (by, order) = sort(&["suite_id", "embedder", "checkpoint_sha256", "goal_count"]);
    let goals = df
        .clone()
        .lazy()
        .group_by(
            row_keys
                .iter()
                .cloned()
                .chain([col("goal_phase"), col("goal_count")])
                .collect::<Vec<_>>(),
        )
        .agg(
            means
                .iter()
                .cloned()
                .chain([
                    col("error").mean().alias("mean_error"),
                    col("error").std(0).alias("std_error"),
                ])
                .collect::<Vec<_>>(),
        )
        .sort(by, order)
        .collect()?;
    let (by, order) = sort(&["suite_id", "embedder", "checkpoint_sha256"]);
    let rows = df
        .lazy()
        .group_by(row_keys)
        .agg(means)
        .sort(by, order)
        .collect()?;
    Ok(Aggregates {
        goals: goal_stats(&goals)?,
        rows: row_means(&rows)?,
    })
}

/// The columns every aggregate frame has.
struct Keys {
    suite: StringChunked,
    embedder: StringChunked,
    checkpoint: StringChunked,
    trials: UInt64Chunked,
}

impl Keys {
    fn of(df: &DataFrame) -> PolarsResult<Self> {
        let text = |n: &str| df.column(n).and_then(|c| c.str().cloned());
        Ok(Self {
            suite: text("suite_id")?,
            embedder: text("embedder")?,
            checkpoint: text("checkpoint_sha256")?,
            trials: df.column("trials")?.cast(&DataType::UInt64)?.u64()?.clone(),
        })
    }

    fn row(&self, i: usize) -> RowKey {
        (
            self.suite.get(i).unwrap_or_default().to_string(),
            self.embedder.get(i).unwrap_or_default().to_string(),
            self.checkpoint.get(i).map(str::to_string),
        )
    }

    fn trials(&self, i: usize) -> usize {
        usize::try_from(self.trials.get(i).unwrap_or_default()).expect("trial counts fit")
    }
}

/// A float column; NaN where undefined (a mean of no values).
fn floats(df: &DataFrame, name: &str) -> PolarsResult<Vec<f64>> {
    Ok(df
        .column(name)?
        .f64()?
        .iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}

fn goal_stats(df: &DataFrame) -> PolarsResult<Vec<GoalStats>> {
    let keys = Keys::of(df)?;
    let u32s = |n: &str| df.column(n).and_then(|c| c.u32().cloned());
    let (phase, count) = (u32s("goal_phase")?, u32s("goal_count")?);
    let (success, mean, std, abs, percent) = (
        floats(df, "success_rate")?,
        floats(df, "mean_error")?,
        floats(df, "std_error")?,
        floats(df, "mean_abs_error")?,
        floats(df, "mean_abs_error_percent")?,
    );
    Ok((0..df.height())
        .map(|i| {
            let (suite_id, embedder, checkpoint_sha256) = keys.row(i);
            GoalStats {
                suite_id,
                embedder,
                checkpoint_sha256,
                goal_phase: phase.get(i).unwrap_or_default(),
                goal_count: count.get(i).unwrap_or_default(),
                trials: keys.trials(i),
                success_rate: success[i],
                mean_error: mean[i],
                std_error: std[i],
                mean_abs_error: abs[i],
                mean_abs_error_percent: percent[i],
            }
        })
        .collect())
}

fn row_means(df: &DataFrame) -> PolarsResult<BTreeMap<RowKey, RowMeans>> {
    let keys = Keys::of(df)?;
    let (success, abs, percent) = (
        floats(df, "success_rate")?,
        floats(df, "mean_abs_error")?,
        floats(df, "mean_abs_error_percent")?,
    );
    Ok((0..df.height())
        .map(|i| {
            (
                keys.row(i),
                RowMeans {
                    success_rate: success[i],
                    mean_abs_error: abs[i],
                    mean_abs_error_percent: percent[i],
                },
            )
        })
        .collect())
}
