//! What a result file can check about itself, row by row (issue #24): each trial's outcome
//! columns against its own per-step record, the ranges of every number, and the task's rules.
//! A file that passes can still be wrong (only a re-run proves the steps themselves,
//! `leaderboard verify --rerun`); one that fails contradicts itself, the mark of an edited
//! outcome. Every reader of result files runs these checks ([`super::read_trials`] refuses a
//! file that fails them, `leaderboard verify` lists every problem).
//!
//! The rules, per trial (each holds for every trial the harness writes; the stop reasons as
//! `eval::harness` sets them):
//! - the per-step lists (`actions`, `nearest`, `distance_to_goal`, `step_counts`) are `steps`
//!   long, and `steps <= step_cap`;
//! - `error = final_count - goal_count`; `success` and `error_percent` follow from `error` by
//!   the task's rule ([`success_of`], [`error_percent_of`]);
//! - `stop_reason` is `goal`, `cap` or `planner_failure`: `goal` ends on the action `stop` at a
//!   step whose nearest reference frame is the goal; `cap` ends at `step_cap` steps with no
//!   action; both end with `final_count` equal to the last step's count and no `failure`;
//!   `planner_failure` names its failure; `stop` and `none` appear only as the last action;
//! - the first image is taken before any action: `step_counts[0] = initial_count`;
//! - counting: an action changes the count as it says (`remove` never adds, `spread` never
//!   takes away, `remove_none_left` and `spread_tray_empty` change nothing);
//! - nearest frames are phases (below [`NUM_PHASES`]); distances, times and lengths are finite
//!   and not negative; the camera roll, where present, is finite;
//! - the embedder is what its spec says: only `oracle` reads the ground truth
//!   (`uses_ground_truth`), and a built-in embedder (`oracle`, `pixels[:N]`,
//!   `random-init[:SEED]`) has its own width (`embedder_dim`,
//!   [`phasebench_eval::embedder::EmbedderSpec::builtin_dim`]): the oracle's rows renamed
//!   `pixels` are refused.

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{Float32Type, Float64Type, Int32Type, UInt32Type, UInt64Type};
use phasebench_dataset::Task;

/// Phases of every suite's reference sequence: `nearest` is below it.
pub const NUM_PHASES: u32 = phasebench_datagen::episode::NUM_PHASES as u32;

/// Whether a trial with this `final - goal` error is a success: the exact count (counting),
/// within one pour (pouring). The one copy of the rule: the writer and the checks use it.
pub fn success_of(task: Task, error: i32) -> bool {
    match task {
        Task::Counting => error == 0,
        Task::Pouring => {
            error.unsigned_abs() as usize <= phasebench_eval::robot::pouring::POUR_STEP
        }
    }
}

/// The error as a percentage of a full cup (pouring), `None` for counting.
#[expect(
    clippy::cast_precision_loss,
    reason = "a particle count far below 2^52"
)]
pub fn error_percent_of(task: Task, error: i32) -> Option<f64> {
    (task == Task::Pouring).then(|| 100.0 * f64::from(error) / super::FULL_PARTICLES as f64)
}

/// What a row's embedder columns say against its spec: only the oracle reads the ground
/// truth, and a built-in embedder has its own width.
fn embedder_problems(
    spec: &str,
    dim: u32,
    uses_ground_truth: bool,
    bad: &mut dyn FnMut(&'static str, String),
) {
    let Ok(parsed) = spec.parse::<phasebench_eval::embedder::EmbedderSpec>() else {
        bad(
            "embedder",
            format!(
                "{:?} is not an embedder spec",
                phasebench_dataset::text::printable(spec)
            ),
        );
        return;
    };
    let shown = phasebench_dataset::text::printable(spec);
    if uses_ground_truth != parsed.uses_ground_truth() {
        bad(
            "uses_ground_truth",
            format!(
                "{uses_ground_truth}, but {shown} {} the ground truth",
                if parsed.uses_ground_truth() {
                    "reads"
                } else {
                    "never reads"
                }
            ),
        );
    }
    if let Some(width) = parsed.builtin_dim()
        && usize::try_from(dim).ok() != Some(width)
    {
        bad(
            "embedder_dim",
            format!("{dim}, but the built-in {shown} is {width} wide"),
        );
    }
}

/// One contradiction: the trial, the column and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowProblem {
    /// The row's `trial`.
    pub trial: u64,
    /// The column at fault.
    pub column: &'static str,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for RowProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "trial {}, column {}: {}",
            self.trial, self.column, self.message
        )
    }
}

/// Every contradiction in `batch`, in row order. The batch must have the format's schema
/// ([`super::schema_problems`] empty); a task name the format does not know is reported, not
/// guessed.
///
/// # Panics
/// If a column is missing or of another type (the schema check rules that out).
#[expect(
    clippy::too_many_lines,
    reason = "one rule after the other, in the order of the module docs"
)]
pub fn row_problems(batch: &RecordBatch) -> Vec<RowProblem> {
    let col = |name: &str| {
        batch
            .column_by_name(name)
            .unwrap_or_else(|| panic!("column {name}: checked by schema_problems"))
    };
    let u32s = |name: &str| col(name).as_primitive::<UInt32Type>().clone();
    let f64s = |name: &str| col(name).as_primitive::<Float64Type>().clone();
    let text = |name: &str| col(name).as_string::<i32>().clone();
    let trial = col("trial").as_primitive::<UInt64Type>().clone();
    let (task, stop, failure) = (text("task"), text("stop_reason"), text("failure"));
    let (goal_phase, goal, initial, fin, steps, cap) = (
        u32s("goal_phase"),
        u32s("goal_count"),
        u32s("initial_count"),
        u32s("final_count"),
        u32s("steps"),
        u32s("step_cap"),
    );
    let error = col("error").as_primitive::<Int32Type>().clone();
    let percent = f64s("error_percent");
    let success = col("success").as_boolean().clone();
    let path_length = col("path_length_m").as_primitive::<Float32Type>().clone();
    let roll = col("camera_roll_deg").as_primitive::<Float32Type>().clone();
    let (actions, nearest, distance, counts) = (
        col("actions").as_list::<i32>().clone(),
        col("nearest").as_list::<i32>().clone(),
        col("distance_to_goal").as_list::<i32>().clone(),
        col("step_counts").as_list::<i32>().clone(),
    );
    let times: Vec<(&'static str, _)> = [
        "trial_time_s",
        "setup_s",
        "act_s",
        "plan_s",
        "render_s",
        "embed_s",
    ]
    .into_iter()
    .map(|name| (name, f64s(name)))
    .collect();

    let (embedder, dim) = (text("embedder"), u32s("embedder_dim"));
    let ground_truth = col("uses_ground_truth").as_boolean().clone();
    let mut out = Vec::new();
    for i in 0..batch.num_rows() {
        let t = trial.value(i);
        let mut bad = |column: &'static str, message: String| {
            out.push(RowProblem {
                trial: t,
                column,
                message,
            });
        };
        embedder_problems(
            embedder.value(i),
            dim.value(i),
            ground_truth.value(i),
            &mut bad,
        );
        let n = steps.value(i) as usize;
        let list_len =
            |l: &arrow::array::ListArray| usize::try_from(l.value_length(i)).unwrap_or(usize::MAX);
        let mut lists_ok = true;
        for (name, list) in [
            ("actions", &actions),
            ("nearest", &nearest),
            ("distance_to_goal", &distance),
            ("step_counts", &counts),
        ] {
            if list.is_null(i) || list_len(list) != n {
                bad(
                    name,
                    format!("{} entries, but steps is {n}", list_len(list)),
                );
                lists_ok = false;
            }
        }
        if steps.value(i) > cap.value(i) {
            bad(
                "steps",
                format!("{n} steps, above the step cap {}", cap.value(i)),
            );
        }
        let expected_error = i64::from(fin.value(i)) - i64::from(goal.value(i));
        if i64::from(error.value(i)) != expected_error {
            bad(
                "error",
                format!(
                    "{}, but final_count - goal_count is {} - {} = {expected_error}",
                    error.value(i),
                    fin.value(i),
                    goal.value(i)
                ),
            );
        }
        let task = match task.value(i) {
            "counting" => Some(Task::Counting),
            "pouring" => Some(Task::Pouring),
            other => {
                bad("task", format!("{other:?} is not counting or pouring"));
                None
            }
        };
        if let (Some(task), Ok(e)) = (task, i32::try_from(expected_error)) {
            if success.value(i) != success_of(task, e) {
                bad(
                    "success",
                    format!(
                        "{}, but an error of {e} is {} for {task}",
                        success.value(i),
                        if success_of(task, e) {
                            "a success"
                        } else {
                            "a failure"
                        }
                    ),
                );
            }
            let want = error_percent_of(task, e);
            let have = percent.is_valid(i).then(|| percent.value(i));
            let agrees = match (want, have) {
                (None, None) => true,
                (Some(w), Some(h)) => (w - h).abs() <= 1e-9 * w.abs().max(1.0),
                _ => false,
            };
            if !agrees {
                bad(
                    "error_percent",
                    format!("{have:?}, but an error of {e} makes it {want:?} for {task}"),
                );
            }
        }
        if !lists_ok {
            continue;
        }
        let acts: Vec<String> = {
            let a = actions.value(i);
            let a = a.as_string::<i32>();
            (0..a.len()).map(|k| a.value(k).to_string()).collect()
        };
        let near: Vec<u32> = nearest
            .value(i)
            .as_primitive::<UInt32Type>()
            .values()
            .to_vec();
        let dist: Vec<f32> = distance
            .value(i)
            .as_primitive::<Float32Type>()
            .values()
            .to_vec();
        let cnt: Vec<u32> = counts
            .value(i)
            .as_primitive::<UInt32Type>()
            .values()
            .to_vec();
        let last_count = cnt.last().copied();
        let has_failure = failure.is_valid(i) && !failure.value(i).is_empty();
        match stop.value(i) {
            reason @ ("goal" | "cap") => {
                if failure.is_valid(i) {
                    bad(
                        "failure",
                        format!("{:?}, but the trial stopped at {reason}", failure.value(i)),
                    );
                }
                if last_count != Some(fin.value(i)) {
                    bad(
                        "final_count",
                        format!(
                            "{}, but the last step counted {last_count:?} and the trial stopped at {reason} without acting again",
                            fin.value(i)
                        ),
                    );
                }
                if reason == "goal" {
                    if acts.last().map(String::as_str) != Some("stop") {
                        bad(
                            "actions",
                            format!(
                                "the last action is {:?}, but stop_reason goal ends on stop",
                                acts.last()
                            ),
                        );
                    }
                    if near.last() != Some(&goal_phase.value(i)) {
                        bad(
                            "nearest",
                            format!(
                                "the last step's nearest frame is {:?}, but the policy stops only at the goal frame {}",
                                near.last(),
                                goal_phase.value(i)
                            ),
                        );
                    }
                } else {
                    if steps.value(i) != cap.value(i) {
                        bad(
                            "steps",
                            format!(
                                "{n}, but stop_reason cap means the step cap {} was reached",
                                cap.value(i)
                            ),
                        );
                    }
                    if acts.last().map(String::as_str) != Some("none") {
                        bad(
                            "actions",
                            format!(
                                "the last action is {:?}, but a capped trial ends without acting",
                                acts.last()
                            ),
                        );
                    }
                }
            }
            "planner_failure" => {
                if !has_failure {
                    bad(
                        "failure",
                        "empty, but stop_reason planner_failure names what failed".into(),
                    );
                }
            }
            other => bad(
                "stop_reason",
                format!("{other:?} is not goal, cap or planner_failure"),
            ),
        }
        if let Some(k) = acts
            .iter()
            .take(n.saturating_sub(1))
            .position(|a| a == "stop" || a == "none")
        {
            bad(
                "actions",
                format!("step {k} is {:?}, which only the last step can be", acts[k]),
            );
        }
        if let Some(&first) = cnt.first()
            && first != initial.value(i)
        {
            bad(
                "step_counts",
                format!(
                    "the first image counted {first}, but initial_count is {} (no action comes before it)",
                    initial.value(i)
                ),
            );
        }
        if task == Some(Task::Counting) {
            for k in 0..cnt.len().saturating_sub(1) {
                let delta = i64::from(cnt[k + 1]) - i64::from(cnt[k]);
                let ok = match acts[k].as_str() {
                    "remove" => delta <= 0,
                    "spread" => delta >= 0,
                    "remove_none_left" | "spread_tray_empty" => delta == 0,
                    _ => true,
                };
                if !ok {
                    bad(
                        "step_counts",
                        format!(
                            "{} -> {} after {:?} at step {k}",
                            cnt[k],
                            cnt[k + 1],
                            acts[k]
                        ),
                    );
                    break;
                }
            }
        }
        if let Some(k) = near.iter().position(|&p| p >= NUM_PHASES) {
            bad(
                "nearest",
                format!(
                    "step {k}: frame {}, but references have {NUM_PHASES}",
                    near[k]
                ),
            );
        }
        if let Some(k) = dist.iter().position(|d| !d.is_finite() || *d < 0.0) {
            bad("distance_to_goal", format!("step {k}: {}", dist[k]));
        }
        for (name, values) in &times {
            let v = values.value(i);
            if !v.is_finite() || v < 0.0 {
                bad(name, format!("{v}: a duration is finite and not negative"));
            }
        }
        let len = path_length.value(i);
        if !len.is_finite() || len < 0.0 {
            bad("path_length_m", format!("{len}: finite and not negative"));
        }
        if roll.is_valid(i) && !roll.value(i).is_finite() {
            bad("camera_roll_deg", format!("{}", roll.value(i)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};
    use std::sync::Arc;

    use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int32Array, UInt32Array};

    use super::*;

    fn committed(suite: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results")
            .join(suite)
            .join("results.parquet")
    }

    /// `batch` with column `name` replaced by `values`.
    fn with(batch: &RecordBatch, name: &str, values: ArrayRef) -> RecordBatch {
        let i = batch.schema().index_of(name).unwrap();
        let mut columns = batch.columns().to_vec();
        columns[i] = values;
        RecordBatch::try_new(batch.schema(), columns).unwrap()
    }

    fn u32_column(batch: &RecordBatch, name: &str) -> Vec<u32> {
        batch
            .column_by_name(name)
            .unwrap()
            .as_primitive::<UInt32Type>()
            .values()
            .to_vec()
    }

    #[test]
    fn every_committed_result_file_is_consistent() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../lab/results");
        let mut files = 0;
        let mut stack = vec![root];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else if path.file_name().is_some_and(|n| n == "results.parquet") {
                    let batch = super::super::read(&path).unwrap();
                    if !super::super::schema_problems(&batch).is_empty() {
                        continue; // a retired format (version-1 suites), refused by the schema
                    }
                    let problems = row_problems(&batch);
                    assert!(
                        problems.is_empty(),
                        "{}: {:?}",
                        path.display(),
                        &problems[..problems.len().min(3)]
                    );
                    files += 1;
                }
            }
        }
        assert!(files >= 20, "{files} result files checked");
    }

    #[test]
    fn an_edited_outcome_contradicts_its_own_steps() {
        // The forgery of issue #24: every row says the goal was reached exactly, the per-step
        // records left as they were.
        let path = committed("counting-v3-pixels");
        let batch = super::super::read(&path).unwrap();
        let n = batch.num_rows();
        let goal = u32_column(&batch, "goal_count");
        let truly = u32_column(&batch, "final_count");
        let forged = with(
            &with(
                &with(
                    &batch,
                    "final_count",
                    Arc::new(UInt32Array::from(goal.clone())),
                ),
                "error",
                Arc::new(Int32Array::from(vec![0; n])),
            ),
            "success",
            Arc::new(BooleanArray::from(vec![true; n])),
        );
        let problems = row_problems(&forged);
        let edited = (0..n).filter(|&i| goal[i] != truly[i]).count();
        assert!(edited > n / 2, "{edited} of {n} rows changed");
        let trial = forged
            .column_by_name("trial")
            .unwrap()
            .as_primitive::<UInt64Type>();
        let flagged: std::collections::BTreeSet<u64> = problems
            .iter()
            .filter(|p| p.column == "final_count")
            .map(|p| p.trial)
            .collect();
        let want: std::collections::BTreeSet<u64> = (0..n)
            .filter(|&i| goal[i] != truly[i])
            .map(|i| trial.value(i))
            .collect();
        // Every edited row whose trial ended at goal or cap is caught by its last step's count
        // (a planner failure's last action may have changed the count after the last image).
        let stop = forged
            .column_by_name("stop_reason")
            .unwrap()
            .as_string::<i32>();
        let provable: std::collections::BTreeSet<u64> = (0..n)
            .filter(|&i| goal[i] != truly[i] && stop.value(i) != "planner_failure")
            .map(|i| trial.value(i))
            .collect();
        assert!(flagged.is_subset(&want), "an unedited row flagged");
        assert!(provable.is_subset(&flagged), "an edited row missed");
        let first = problems.iter().find(|p| p.column == "final_count").unwrap();
        let shown = first.to_string();
        assert!(
            shown.contains(&format!("trial {}", first.trial)) && shown.contains("final_count"),
            "{shown}"
        );
        // The reader refuses the file, naming it, a trial and the column.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("forged.parquet");
        super::super::write(&out, &forged).unwrap();
        let e = super::super::read_trials(&out).unwrap_err().to_string();
        assert!(
            e.contains("forged.parquet") && e.contains("trial ") && e.contains("final_count"),
            "{e}"
        );
        // Success alone edited: the rule of the task names it.
        let mut flipped = BooleanArray::from(vec![false; n])
            .iter()
            .collect::<Vec<_>>();
        let success = batch.column_by_name("success").unwrap().as_boolean();
        for (i, f) in flipped.iter_mut().enumerate() {
            *f = Some(!success.value(i));
        }
        let p = row_problems(&with(
            &batch,
            "success",
            Arc::new(BooleanArray::from(flipped)),
        ));
        assert_eq!(p.len(), n);
        assert!(p.iter().all(|p| p.column == "success"), "{:?}", &p[..2]);
    }

    #[test]
    fn nan_and_out_of_range_values_are_named() {
        let batch = super::super::read(&committed("pouring-v3-pixels")).unwrap();
        let n = batch.num_rows();
        let mut times = vec![1.0; n];
        times[3] = f64::NAN;
        let p = row_problems(&with(
            &batch,
            "embed_s",
            Arc::new(Float64Array::from(times)),
        ));
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].column, "embed_s");
        let trial = batch
            .column_by_name("trial")
            .unwrap()
            .as_primitive::<UInt64Type>();
        assert_eq!(p[0].trial, trial.value(3));
        // A pouring error percent that disagrees with its error.
        let mut percent: Vec<Option<f64>> = {
            let c = batch
                .column_by_name("error_percent")
                .unwrap()
                .as_primitive::<Float64Type>();
            (0..n).map(|i| c.is_valid(i).then(|| c.value(i))).collect()
        };
        percent[0] = Some(0.0);
        percent[1] = None;
        let p = row_problems(&with(
            &batch,
            "error_percent",
            Arc::new(Float64Array::from(percent)),
        ));
        let error = batch
            .column_by_name("error")
            .unwrap()
            .as_primitive::<Int32Type>();
        let expected = usize::from(error.value(0) != 0) + 1;
        assert_eq!(p.len(), expected, "{p:?}");
        assert!(p.iter().all(|p| p.column == "error_percent"));
        // More steps than the cap.
        let cap = u32_column(&batch, "step_cap");
        let mut steps = u32_column(&batch, "steps");
        steps[0] = cap[0] + 1;
        let p = row_problems(&with(&batch, "steps", Arc::new(UInt32Array::from(steps))));
        assert!(
            p.iter()
                .any(|p| p.column == "steps" && p.message.contains("cap")),
            "{p:?}"
        );
    }
}
