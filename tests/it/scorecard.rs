//! `phasebench scorecard` end to end on committed result files.

use std::path::{Path, PathBuf};

use phasebench_benchmarks::results::read_trials;

use crate::{phasebench, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `max over goals of |mean(final - goal)|` and its goal, computed here from the trials alone.
#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
fn max_abs_goal_mean(file: &Path) -> (f64, u32) {
    let mut by_goal: std::collections::BTreeMap<u32, Vec<i32>> = Default::default();
    for t in read_trials(file).unwrap() {
        by_goal.entry(t.goal_count).or_default().push(t.error);
    }
    let mut best = (f64::NEG_INFINITY, 0);
    // In goal-phase order (counting: the largest count first), the scorecard's tie order.
    for (goal, errors) in by_goal.iter().rev() {
        let mean = errors.iter().map(|&e| f64::from(e)).sum::<f64>() / errors.len() as f64;
        if mean.abs() > best.0 {
            best = (mean.abs(), *goal);
        }
    }
    best
}

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one end-to-end scenario: the scorecard, its rows against the result file, then the refusals"
)]
fn the_scorecard_checks_the_papers_claims_on_committed_results() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("card");
    let suites = root().join("lab/results/2026-12-14-world-v2/suites");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "scorecard",
            "--results",
            suites.to_str().unwrap(),
            "--resamples",
            "200",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        phasebench(&args)
    };
    let first = run(&[]);
    assert!(first.status.success(), "{}", text(&first));
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(stdout.contains("## `counting-bias`"), "{stdout}");
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scorecard.json")).unwrap())
            .unwrap();
    assert_eq!(card["format"], "1");
    let rows = card["rows"].as_array().unwrap();
    for r in rows {
        for key in [
            "claim", "section", "measure", "embedder", "suite", "value", "ci_low", "ci_high",
            "paper", "verdict",
        ] {
            assert!(r.get(key).is_some(), "a row without {key}: {r}");
        }
    }
    // The shipped counting TCN is named by its model directory (found by checkpoint digest),
    // and its counting row is the one computed here from its result file.
    let tcn = rows
        .iter()
        .find(|r| {
            r["id"] == "counting-bias"
                && r["suite"] == "counting-v2"
                && r["embedder"] == "tcn-counting-64"
        })
        .unwrap_or_else(|| panic!("no counting-bias row for tcn-counting-64:\n{stdout}"));
    let (value, goal) =
        max_abs_goal_mean(&suites.join("counting-v2-tcn-counting-64/results.parquet"));
    assert!(
        (tcn["value"].as_f64().unwrap() - value).abs() < 1e-9,
        "{tcn} vs {value}"
    );
    assert_eq!(tcn["at"], format!("n_goal {goal}"));
    let verdict = if value <= 1.0 {
        "holds"
    } else if value <= 2.0 {
        "partly"
    } else {
        "does not hold"
    };
    assert_eq!(tcn["verdict"], verdict);
    let (lo, hi) = (
        tcn["ci_low"].as_f64().unwrap(),
        tcn["ci_high"].as_f64().unwrap(),
    );
    assert!(lo <= hi && lo >= 0.0, "[{lo}, {hi}]");
    // Every paper-protocol suite of the directory is scored, the out-of-distribution one left
    // out with its reason; our numbers carry no verdict.
    for suite in ["counting-v2", "pouring-v2", "pouring-tilted-v2"] {
        assert!(rows.iter().any(|r| r["suite"] == suite), "no {suite} rows");
    }
    assert!(
        rows.iter()
            .any(|r| r["id"] == "tilted-error" && r["suite"] == "pouring-tilted-v2")
    );
    assert!(
        rows.iter()
            .filter(|r| r["section"] == "ours (not in the paper)")
            .all(|r| r["verdict"].is_null())
    );
    let left_out = card["left_out"].as_array().unwrap();
    assert!(
        left_out
            .iter()
            .any(|l| l.as_str().unwrap().contains("counting-ood-v2")),
        "{left_out:?}"
    );
    assert!(
        std::fs::read_to_string(out.join("scorecard.md"))
            .unwrap()
            .contains("| tcn-counting-64 | counting-v2 |")
    );

    // An existing scorecard is kept without --force.
    let again = run(&[]);
    assert!(!again.status.success());
    assert!(
        text(&again).contains("already exists; pass --force"),
        "{}",
        text(&again)
    );
    assert!(run(&["--force"]).status.success());

    // Mixed suite versions are refused as the leaderboard refuses them, naming both files.
    let v1 = root().join("lab/results/2026-12-14/suites/counting-v1-oracle");
    let mixed = phasebench(&[
        "scorecard",
        "--results",
        v1.to_str().unwrap(),
        suites.join("counting-v2-oracle").to_str().unwrap(),
        "--out",
        dir.path().join("mixed").to_str().unwrap(),
    ]);
    assert!(!mixed.status.success());
    let err = text(&mixed);
    assert!(
        err.contains("counting-v1-oracle") && err.contains("counting-v2-oracle"),
        "{err}"
    );
    assert!(!dir.path().join("mixed/scorecard.json").exists());
}
