//! `phasebench eval run` (issue #11): closed-loop suites on reduced selections. The oracle loses
//! nothing (exact counts, pouring within one pour), rows carry their provenance, shards
//! concatenate to the whole run, rollouts open in viz, outputs are never overwritten silently.

use std::path::Path;

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{Int32Type, UInt32Type, UInt64Type};
use phasebench_benchmarks::results;

use crate::{phasebench, text};

fn run(suite: &str, embedder: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "eval",
        "run",
        "--suite",
        suite,
        "--embedder",
        embedder,
        "--out",
        out.to_str().unwrap(),
        "--tasks-per-goal",
        "1",
    ];
    args.extend_from_slice(extra);
    phasebench(&args)
}

fn column<'a>(batch: &'a RecordBatch, name: &str) -> &'a dyn Array {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"))
        .as_ref()
}

fn strings(batch: &RecordBatch, name: &str) -> Vec<String> {
    let a = column(batch, name).as_string::<i32>();
    (0..a.len()).map(|i| a.value(i).to_string()).collect()
}

#[test]
fn the_oracle_cleans_and_spreads_exactly_and_rows_say_where_they_come_from() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("oracle");
    let r = run("counting-v2", "oracle", &out, &[]);
    assert!(r.status.success(), "{}", text(&r));
    let printed = text(&r);
    assert!(printed.contains("16 trials, success 1.000"), "{printed}");
    let batch = results::read(&out.join("results.parquet")).unwrap();
    assert_eq!(batch.num_rows(), 16);
    let errors = column(&batch, "error").as_primitive::<Int32Type>();
    assert!(errors.iter().all(|e| e == Some(0)), "{errors:?}");
    assert!(strings(&batch, "stop_reason").iter().all(|s| s == "goal"));
    // Each task moved |n_init - n_goal| objects and then stopped.
    let (init, goal, steps) = (
        column(&batch, "initial_count").as_primitive::<UInt32Type>(),
        column(&batch, "goal_count").as_primitive::<UInt32Type>(),
        column(&batch, "steps").as_primitive::<UInt32Type>(),
    );
    for i in 0..16 {
        assert_ne!(init.value(i), goal.value(i));
        assert_eq!(steps.value(i), init.value(i).abs_diff(goal.value(i)) + 1);
    }
    // Goals 0..=15, the first trial of each goal in the full suite.
    let trials = column(&batch, "trial").as_primitive::<UInt64Type>();
    assert_eq!(
        trials.values().to_vec(),
        (0..16).map(|g| g * 50).collect::<Vec<u64>>()
    );
    // Provenance.
    assert!(
        strings(&batch, "suite_id")
            .iter()
            .all(|s| s == "counting-v2")
    );
    assert!(
        strings(&batch, "suite_sha256")
            .iter()
            .all(|s| s.len() == 64)
    );
    assert!(strings(&batch, "embedder").iter().all(|s| s == "oracle"));
    assert!(
        column(&batch, "uses_ground_truth")
            .as_boolean()
            .iter()
            .all(|b| b == Some(true))
    );
    assert!(
        column(&batch, "reduced")
            .as_boolean()
            .iter()
            .all(|b| b == Some(true))
    );
    for name in ["git_commit", "date", "hardware", "phasebench_version"] {
        assert!(
            strings(&batch, name).iter().all(|s| !s.is_empty()),
            "{name}"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["success_rate"], 1.0);
    // Never overwritten without --force.
    let again = run("counting-v2", "oracle", &out, &[]);
    assert!(!again.status.success());
    assert!(
        text(&again).contains("results.parquet: already exists"),
        "{}",
        text(&again)
    );
}

#[test]
fn the_oracle_pours_within_one_pour_and_tilted_cameras_are_recorded() {
    let dir = tempfile::tempdir().unwrap();
    for suite in ["pouring-v2", "pouring-tilted-v2"] {
        let out = dir.path().join(suite);
        let r = run(suite, "oracle", &out, &[]);
        assert!(r.status.success(), "{}", text(&r));
        let batch = results::read(&out.join("results.parquet")).unwrap();
        assert_eq!(batch.num_rows(), 13);
        let errors = column(&batch, "error").as_primitive::<Int32Type>();
        assert!(errors.iter().all(|e| e.unwrap().abs() <= 15), "{errors:?}");
        let roll =
            column(&batch, "camera_roll_deg").as_primitive::<arrow::datatypes::Float32Type>();
        if suite == "pouring-tilted-v2" {
            assert!(
                roll.iter()
                    .all(|r| (15.0..=25.0).contains(&r.unwrap().abs()))
            );
        } else {
            assert!(roll.iter().all(|r| r.unwrap().abs() < 3.0));
        }
    }
}

/// Rows without the columns that may differ between runs of the same trials.
fn comparable(batch: &RecordBatch) -> RecordBatch {
    let keep: Vec<usize> = batch
        .schema()
        .fields()
        .iter()
        .enumerate()
        .filter(|(_, f)| {
            !(f.name().ends_with("_s")
                || ["date", "shard_index", "num_shards"].contains(&f.name().as_str()))
        })
        .map(|(i, _)| i)
        .collect();
    batch.project(&keep).unwrap()
}

#[test]
fn shards_concatenate_to_the_whole_run_and_rollouts_open_in_viz() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let rollouts = dir.path().join("rollouts");
    let r = run(
        "counting-v2",
        "pixels:8",
        &whole,
        &[
            "--log-rollouts",
            rollouts.to_str().unwrap(),
            "--concurrency",
            "5",
        ],
    );
    assert!(r.status.success(), "{}", text(&r));
    let sliced = dir.path().join("sliced");
    for i in ["0", "1"] {
        let r = run(
            "counting-v2",
            "pixels:8",
            &sliced,
            &[
                "--shard-index",
                i,
                "--num-shards",
                "2",
                "--concurrency",
                "3",
            ],
        );
        assert!(r.status.success(), "{}", text(&r));
    }
    let whole = results::read(&whole.join("results.parquet")).unwrap();
    let parts: Vec<RecordBatch> = ["0", "1"]
        .iter()
        .map(|i| results::read(&sliced.join(format!("results-shard-{i}-of-2.parquet"))).unwrap())
        .collect();
    let joined = arrow::compute::concat_batches(&whole.schema(), &parts).unwrap();
    let order = arrow::compute::sort_to_indices(column(&joined, "trial"), None, None).unwrap();
    let joined = arrow::compute::take_record_batch(&joined, &order).unwrap();
    assert_eq!(comparable(&joined), comparable(&whole));
    // Every trial is a rollout log, and one becomes a rerun recording.
    let logs: Vec<_> = std::fs::read_dir(&rollouts)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(logs.len(), 16, "{logs:?}");
    let log = rollouts.join("counting-v2-trial-000050.mcap");
    let rrd = dir.path().join("rollout.rrd");
    let v = phasebench(&["viz", log.to_str().unwrap(), "--out", rrd.to_str().unwrap()]);
    assert!(v.status.success(), "{}", text(&v));
    assert!(text(&v).contains("counting_v2_trial_50"), "{}", text(&v));
    assert!(std::fs::metadata(&rrd).unwrap().len() > 1000);
    let read = phasebench_dataset::rollout_log::read_rollout_log(&log).unwrap();
    let steps = column(&whole, "steps")
        .as_primitive::<UInt32Type>()
        .value(1) as usize;
    assert_eq!(read.steps.len(), steps);
    assert_eq!(read.frames.images.len(), steps);
}
