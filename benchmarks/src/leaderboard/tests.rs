//! The leaderboard against result files written as `eval run` writes them.

#![expect(
    clippy::cast_precision_loss,
    clippy::too_many_lines,
    reason = "test arithmetic on counts below 2^10; one scenario per test, checked step by step"
)]

use std::fs::File;
use std::path::{Path, PathBuf};

use super::*;
use crate::suite::{Selection, Suite};

/// One embedder's trials of a reduced counting-v2 run: `error(goal_index, j)` per trial.
pub(super) struct Run<'a> {
    pub(super) suite_id: &'a str,
    pub(super) embedder: &'a str,
    pub(super) tasks_per_goal: u32,
    pub(super) error: &'a dyn Fn(usize, usize) -> i32,
}

/// Writes a result file as `eval run` does (`results::to_batch`, `results::write`: format
/// 1 with its version key), one trial per task of the reduced suite.
pub(super) fn write_run(dir: &Path, run: &Run<'_>) -> PathBuf {
    use phasebench_eval::harness::{StageTimes, StepRecord, StopReason, TrialRecord};
    let suite = Suite::load(run.suite_id).unwrap();
    let selection = Selection {
        tasks_per_goal: Some(run.tasks_per_goal),
        ..Selection::default()
    };
    let trials = suite.trials(selection).unwrap();
    let per = run.tasks_per_goal as usize;
    // Two steps that agree with the outcome (results::row_problems): the first image at the
    // initial count, one action toward the final count, the second image at the goal frame.
    let step = |count: u32, nearest: u16, distance_to_goal: f32, action: &str| StepRecord {
        count,
        nearest,
        distance_to_goal,
        action: action.into(),
        robot: [0.0, 0.0],
    };
    let records: Vec<TrialRecord> = trials
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let error = (run.error)(k / per, k % per);
            let final_count = u32::try_from(i64::from(t.goal_count) + i64::from(error))
                .expect("errors keep counts >= 0");
            let toward = if final_count <= t.initial_count {
                "remove"
            } else {
                "spread"
            };
            TrialRecord {
                spec: *t,
                initial_count: t.initial_count,
                final_count,
                steps: vec![
                    step(t.initial_count, 0, 1.0, toward),
                    step(final_count, t.goal_phase, 0.5, "stop"),
                ],
                path_length_m: 0.0,
                planner_retries: 0,
                stop: StopReason::Goal,
                failure: None,
                roll: None,
                times: StageTimes::default(),
            }
        })
        .collect();
    let spec: phasebench_eval::embedder::EmbedderSpec = run.embedder.parse().unwrap();
    let embedder = phasebench_eval::embedder::EmbedderInfo {
        dim: spec.builtin_dim().unwrap_or(8),
        spec,
        name: run.embedder.to_string(),
        checkpoint_sha256: None,
        weights_sha256: None,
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

/// The pixels embedder's reduced counting-v2 run with `per` trials per goal and the
/// [`spread`] error pattern.
fn pixels_run(dir: &Path, per: u32) -> PathBuf {
    write_run(
        dir,
        &Run {
            suite_id: "counting-v2",
            embedder: "pixels",
            tasks_per_goal: per,
            error: &spread,
        },
    )
}

/// The error building a leaderboard of `dir` gives (it must give one).
fn build_error(dir: &Path) -> String {
    build(&[dir.to_path_buf()], Options::default())
        .unwrap_err()
        .to_string()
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
    pixels_run(dir.path(), 8);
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
    // Paired on the trials with an oracle that always succeeds, the difference is pixels'
    // success minus one, and so is its interval.
    assert_eq!(oracle.versus_first, None);
    let d = px
        .versus_first
        .clone()
        .expect("the same suite's trials pair");
    let (mean, lo, hi) = success;
    let width = hi - lo;
    assert!((d.value - (mean - 1.0)).abs() < 1e-12, "{d:?}");
    assert!(
        (d.ci_low.unwrap() - (lo - 1.0)).abs() < 0.1 * width
            && (d.ci_high.unwrap() - (hi - 1.0)).abs() < 0.1 * width,
        "{d:?} vs [{lo}, {hi}] - 1"
    );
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
    let pq = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
        File::open(out.join("leaderboard.parquet")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        pq.schema().metadata().get("phasebench.leaderboard_format"),
        Some(&LEADERBOARD_FORMAT.to_string())
    );
    let rows: usize = pq.build().unwrap().map(|b| b.unwrap().num_rows()).sum();
    assert_eq!(
        rows,
        2 * 3 + 1,
        "one row per embedder and metric, and pixels' difference to rank 1"
    );
    let md = std::fs::read_to_string(out.join("leaderboard.md")).unwrap();
    assert!(
        md.contains("| 1 | `oracle` |")
            && md.contains("4000 resamples, seed 7")
            && md.contains("exact success vs rank 1 (paired) |")
            && md.contains(&format!("| {} |", versus_first_cell(px))),
        "{md}"
    );
}

#[test]
fn mixing_suite_versions_or_reductions_is_refused_naming_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = pixels_run(dir.path(), 2);
    let b = write_run(
        dir.path(),
        &Run {
            suite_id: "counting-v3",
            embedder: "oracle",
            tasks_per_goal: 2,
            error: &|_, _| 0,
        },
    );
    let e = build_error(dir.path());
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
    pixels_run(dir.path(), 2);
    write_run(
        dir.path(),
        &Run {
            suite_id: "counting-v2",
            embedder: "oracle",
            tasks_per_goal: 3,
            error: &|_, _| 0,
        },
    );
    let e = build_error(dir.path());
    assert!(
        e.contains("reduced to 2 per goal") && e.contains("reduced to 3 per goal"),
        "{e}"
    );
}

#[test]
fn duplicate_or_missing_trials_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = pixels_run(dir.path(), 2);
    let copy = dir.path().join("again/results.parquet");
    std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
    std::fs::copy(&a, &copy).unwrap();
    let e = build_error(dir.path());
    assert!(
        e.contains("appears twice") && e.contains("again/results.parquet"),
        "{e}"
    );

    // Half the trials (a shard's worth) of a selection.
    let dir = tempfile::tempdir().unwrap();
    let p = pixels_run(dir.path(), 2);
    let half = crate::results::read(&p).unwrap().slice(0, 16);
    crate::results::write(&p, &half).unwrap();
    let e = build_error(dir.path());
    assert!(e.contains("16 of the selection's 32 trials"), "{e}");
}

/// The leaderboard reads result files through the results module's format check: a
/// Parquet file with the right columns but no format version is refused by name.
#[test]
fn a_file_without_the_format_version_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = pixels_run(dir.path(), 2);
    rewrite(&p, &|(schema, columns)| {
        let fields: Vec<_> = schema.fields().iter().cloned().collect();
        (
            std::sync::Arc::new(arrow::datatypes::Schema::new(fields)),
            columns,
        )
    });
    let e = build_error(dir.path());
    assert!(
        e.contains(&p.display().to_string()) && e.contains("not a phasebench result file"),
        "{e}"
    );
}

/// Rewrites a result file with one column changed by `f` (schema and format key kept).
fn rewrite(path: &Path, f: &dyn Fn(RecordBatchParts) -> RecordBatchParts) {
    let batch = crate::results::read(path).unwrap();
    let (schema, columns) = f((batch.schema(), batch.columns().to_vec()));
    let batch = arrow::array::RecordBatch::try_new(schema, columns).unwrap();
    crate::results::write(path, &batch).unwrap();
}

type RecordBatchParts = (arrow::datatypes::SchemaRef, Vec<arrow::array::ArrayRef>);

/// A constant text column in place of `name`.
fn set_text(
    name: &'static str,
    value: &'static str,
) -> impl Fn(RecordBatchParts) -> RecordBatchParts {
    move |(schema, mut columns)| {
        let i = schema.index_of(name).unwrap();
        let n = columns[i].len();
        columns[i] = std::sync::Arc::new(arrow::array::StringArray::from(vec![value; n]));
        (schema, columns)
    }
}

#[test]
fn per_goal_statistics_are_the_trials_own() {
    let dir = tempfile::tempdir().unwrap();
    let per = 4;
    pixels_run(dir.path(), 4);
    let loaded = load(&[dir.path().to_path_buf()]).unwrap();
    let suite = Suite::load("counting-v2").unwrap();
    assert_eq!(loaded.goals().len(), 16);
    for g in 0..16 {
        let errors: Vec<f64> = (0..per).map(|j| f64::from(spread(g, j))).collect();
        let mean = errors.iter().sum::<f64>() / per as f64;
        let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / per as f64).sqrt();
        let abs = errors.iter().map(|e| e.abs()).sum::<f64>() / per as f64;
        let exact = errors.iter().filter(|e| **e == 0.0).count() as f64 / per as f64;
        let count = suite.goal_count(suite.spec.goal_phases[g]);
        let s = loaded
            .goals()
            .iter()
            .find(|s| s.goal_count == count)
            .unwrap();
        assert_eq!((s.trials, s.embedder.as_str()), (per, "pixels"));
        for (got, want) in [
            (s.mean_error, mean),
            (s.std_error, std),
            (s.mean_abs_error, abs),
            (s.success_rate, exact),
        ] {
            assert!((got - want).abs() < 1e-12, "goal {count}: {got} vs {want}");
        }
        assert!(
            s.mean_abs_error_percent.is_nan(),
            "counting has no % of full"
        );
    }
    // Sorted by goal count within the row.
    assert!(
        loaded
            .goals()
            .windows(2)
            .all(|w| w[0].goal_count < w[1].goal_count)
    );
}

#[test]
fn results_of_a_suite_or_spec_this_build_does_not_ship_are_refused() {
    let run = |dir: &Path| pixels_run(dir, 2);
    let dir = tempfile::tempdir().unwrap();
    let p = run(dir.path());
    rewrite(&p, &set_text("suite_id", "counting-v9"));
    let e = build_error(dir.path());
    assert!(
        e.contains(&p.display().to_string()) && e.contains("\"counting-v9\" is not one of"),
        "{e}"
    );

    let dir = tempfile::tempdir().unwrap();
    let p = run(dir.path());
    rewrite(&p, &set_text("suite_sha256", "0123456789abcdef"));
    let e = build_error(dir.path());
    assert!(
        e.contains("another spec than the built-in suite's") && e.contains("0123456789ab"),
        "{e}"
    );
}

#[test]
fn a_result_file_short_of_a_column_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = pixels_run(dir.path(), 2);
    rewrite(&p, &|(schema, mut columns)| {
        let i = schema.index_of("distance_to_goal").unwrap();
        columns.remove(i);
        let mut fields: Vec<_> = schema.fields().iter().cloned().collect();
        fields.remove(i);
        let schema = arrow::datatypes::Schema::new_with_metadata(fields, schema.metadata().clone());
        (std::sync::Arc::new(schema), columns)
    });
    let e = build_error(dir.path());
    assert!(
        e.contains(&p.display().to_string()) && e.contains("column distance_to_goal is missing"),
        "{e}"
    );
}

/// A re-run record of `path`'s bytes: `trials` re-run, `differing` of them differed.
fn record_of(path: &Path, trials: Vec<u64>, differing: Vec<u64>) -> RerunRecord {
    RerunRecord {
        format: crate::verify::RERUN_FORMAT.into(),
        version: crate::verify::RERUN_VERSION,
        results_file: path.display().to_string(),
        results_sha256: crate::verify::file_sha256(path).unwrap(),
        embedder: "pixels".into(),
        ran: Some("pixels".into()),
        weights_sha256: None,
        file_weights_sha256: None,
        problems: differing
            .iter()
            .map(|t| format!("trial {t}: differs"))
            .collect(),
        trials,
        differing,
        provenance: crate::results::Provenance {
            phasebench_version: "0.1.0".into(),
            git_commit: "abc123".into(),
            date: "2026-12-17T10:00:00Z".into(),
            hardware: "test".into(),
        },
    }
}

#[test]
fn a_rerun_record_marks_the_rows_of_exactly_the_bytes_it_names() {
    let dir = tempfile::tempdir().unwrap();
    let path = pixels_run(dir.path(), 2);
    let unmarked = build(&[dir.path().to_path_buf()], Options::default()).unwrap();
    assert_eq!(unmarked.tables[0].rows[0].rerun, None);
    assert!(
        unmarked.to_markdown().contains("| 32 |"),
        "32 trials, no mark"
    );

    let records = dir.path().join("reruns");
    record_of(&path, vec![0, 16, 31], vec![16])
        .write(&records, false)
        .unwrap();
    // A record among the results being ranked is the submitter's word: never read.
    let beside = build(&[dir.path().to_path_buf()], Options::default()).unwrap();
    assert_eq!(beside.tables[0].rows[0].rerun, None);
    let with_records = |dirs: &[PathBuf]| {
        load(&[dir.path().to_path_buf()])
            .and_then(|l| l.with_reruns(Some(dirs)))
            .and_then(|l| build_from(&l, Options::default()))
    };
    let board = with_records(std::slice::from_ref(&records)).unwrap();
    let mark = board.tables[0].rows[0].rerun.clone().unwrap();
    assert_eq!(
        mark,
        RerunMark {
            files: 1,
            trials: 3,
            agreed: 2,
            by: vec!["abc123 2026-12-17T10:00:00Z".into()],
        }
    );
    assert!(
        board.to_markdown().contains("| 32 (re-run 2/3 agreed) |"),
        "{}",
        board.to_markdown()
    );
    // The same record again is refused without --force.
    let again = record_of(&path, vec![0], vec![]).write(&records, false);
    assert!(again.unwrap_err().to_string().contains("--force"));

    // The file changed after its re-run: its record stands for other bytes, so no mark.
    rewrite(&path, &set_text("hardware", "another machine"));
    let board = with_records(std::slice::from_ref(&records)).unwrap();
    assert_eq!(board.tables[0].rows[0].rerun, None);

    // A record renamed to stand beside other bytes is refused, naming it.
    let forged = record_of(&path, vec![0], vec![]);
    let real = records.join(record_of(&path, vec![], vec![]).file_name());
    std::fs::remove_dir_all(&records).unwrap();
    let written = RerunRecord {
        results_sha256: "0".repeat(64),
        ..forged
    }
    .write(&records, false)
    .unwrap();
    std::fs::rename(&written, &real).unwrap();
    let e = with_records(std::slice::from_ref(&records))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&real.display().to_string()) && e.contains("is called"),
        "{e}"
    );
    // And one that lists a differing trial it did not re-run.
    std::fs::remove_dir_all(&records).unwrap();
    let bad = record_of(&path, vec![0], vec![5])
        .write(&records, false)
        .unwrap();
    let e = with_records(std::slice::from_ref(&records))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&bad.display().to_string()) && e.contains("did not re-run"),
        "{e}"
    );
}

#[test]
fn a_forged_file_and_the_record_beside_it_are_not_taken_at_their_word() {
    // The oracle's trials renamed `pixels`, with a re-run record of those bytes beside them.
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(
        dir.path(),
        &Run {
            suite_id: "counting-v2",
            embedder: "oracle",
            tasks_per_goal: 1,
            error: &|_, _| 0,
        },
    );
    rewrite(&path, &set_text("embedder", "pixels"));
    rewrite(&path, &set_text("embedder_kind", "pixels"));
    record_of(&path, (0..16).collect(), vec![])
        .write(&dir.path().join("reruns"), false)
        .unwrap();
    // The file tells on itself: pixels never reads the ground truth, and is 768 wide.
    let e = build_error(dir.path());
    assert!(
        e.contains("uses_ground_truth") && e.contains("never reads the ground truth"),
        "{e}"
    );
    assert!(e.contains("embedder_dim") && e.contains("768 wide"), "{e}");
    assert!(e.contains(&path.display().to_string()), "{e}");

    // A consistent file with a record beside it: ranked, but not marked re-run, unless the
    // records are given as such.
    let dir = tempfile::tempdir().unwrap();
    let path = pixels_run(dir.path(), 1);
    let records = dir.path().join("reruns");
    record_of(&path, (0..16).collect(), vec![])
        .write(&records, false)
        .unwrap();
    let board = build(&[dir.path().to_path_buf()], Options::default()).unwrap();
    assert_eq!(board.tables[0].rows[0].rerun, None);
    assert!(!board.to_markdown().contains("re-run"));
    let given = load(&[dir.path().to_path_buf()])
        .and_then(|l| l.with_reruns(Some(std::slice::from_ref(&records))))
        .and_then(|l| build_from(&l, Options::default()))
        .unwrap();
    assert_eq!(given.tables[0].rows[0].rerun.as_ref().unwrap().trials, 16);
}
