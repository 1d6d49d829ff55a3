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

/// Lines of a staging file that end with a newline (the header and the trials written whole).
fn whole_lines(path: &Path) -> usize {
    std::fs::read(path).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count())
}

#[test]
fn a_killed_run_resumes_where_it_stopped_and_equals_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let r = run("counting-v2", "pixels:8", &whole, &["--concurrency", "1"]);
    assert!(r.status.success(), "{}", text(&r));
    assert!(
        !whole.join("results.partial.jsonl").exists(),
        "a finished run leaves no staging file"
    );

    // The same run, killed (SIGKILL: no chance to clean up) after a few trials.
    let cut = dir.path().join("cut");
    let staging = cut.join("results.partial.jsonl");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args([
            "eval",
            "run",
            "--suite",
            "counting-v2",
            "--embedder",
            "pixels:8",
        ])
        .args(["--tasks-per-goal", "1", "--concurrency", "1", "--out"])
        .arg(&cut)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while whole_lines(&staging) < 4 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        assert!(t0.elapsed().as_secs() < 120, "no trial finished");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !cut.join("results.parquet").exists(),
        "a cut run never looks complete"
    );
    let staged = whole_lines(&staging) - 1;
    assert!((3..16).contains(&staged), "{staged} trials staged");
    // As if it had died while writing the next trial.
    let mut bytes = std::fs::read(&staging).unwrap();
    bytes.truncate(bytes.iter().rposition(|&b| b == b'\n').unwrap() + 1);
    bytes.extend_from_slice(b"{\"spec\":{\"index\":");
    std::fs::write(&staging, &bytes).unwrap();

    // Neither silently restarted nor silently continued.
    let r = run("counting-v2", "pixels:8", &cut, &["--concurrency", "1"]);
    assert!(!r.status.success());
    assert!(
        text(&r).contains("results.partial.jsonl") && text(&r).contains("--resume"),
        "{}",
        text(&r)
    );
    // Another embedder cannot continue it.
    let r = run("counting-v2", "pixels:4", &cut, &["--resume"]);
    assert!(!r.status.success());
    assert!(text(&r).contains("another run (embedder"), "{}", text(&r));

    let r = run(
        "counting-v2",
        "pixels:8",
        &cut,
        &["--resume", "--concurrency", "4"],
    );
    assert!(r.status.success(), "{}", text(&r));
    let printed = text(&r);
    assert!(
        printed.contains(&format!("resuming: {staged} of 16 trials"))
            && printed.contains("dropped a half-written last line")
            && printed.contains(&format!("({staged} of the trials finished before")),
        "{printed}"
    );
    assert!(
        !staging.exists(),
        "the finished run's staging file is removed"
    );
    let resumed = results::read(&cut.join("results.parquet")).unwrap();
    let uninterrupted = results::read(&whole.join("results.parquet")).unwrap();
    assert_eq!(comparable(&resumed), comparable(&uninterrupted));
    // The rows keep the run's start.
    let dates = strings(&resumed, "date");
    assert!(dates.iter().all(|d| d == &dates[0]), "{dates:?}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(cut.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumed_trials"], staged);
    assert_eq!(summary["trials"], 16);
    let report = phasebench_benchmarks::verify::check(&cut.join("results.parquet")).unwrap();
    assert!(report.ok(), "{:?}", report.problems);

    let r = run("counting-v2", "pixels:8", &cut, &["--resume"]);
    assert!(!r.status.success());
    assert!(text(&r).contains("nothing to resume"), "{}", text(&r));
}
