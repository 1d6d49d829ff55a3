//! `phasebench run CONFIG`: bad configs are refused before any work, naming the key; a small
//! pipeline runs end to end, a second run skips every stage, and a stage whose files changed
//! runs again with what reads it (issue #14).

use std::path::Path;

use crate::{phasebench, text};

fn config(out: &Path) -> String {
    format!(
        r#"name = "tiny"
out = "{}"

[datasets.c]
task = "counting"
episodes = 20
resolution = 64
seed = 5
world_version = 2

[[train]]
name = "r"
data = "c"
sampler = "random"
epochs = 1
steps_per_epoch = 2
seed = 1

[eval]
suites = ["counting-v2"]
tasks_per_goal = 1
baselines = ["oracle"]
offline_split = "test"

[eval.reference_models]
counting = "models/tcn-counting-64"

[leaderboard]
resamples = 50
"#,
        out.display()
    )
}

fn run_config(dir: &Path, text_: &str) -> std::process::Output {
    let path = dir.join("config.toml");
    std::fs::write(&path, text_).unwrap();
    phasebench(&["run", path.to_str().unwrap()])
}

#[test]
fn a_bad_config_is_refused_before_any_work_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let good = config(&out);
    let cases: [(&str, String, &[&str]); 13] = [
        (
            "resolution of the suites",
            good.replace("resolution = 64", "resolution = 96"),
            &["datasets.c.resolution", "counting-v2", "64 px"],
        ),
        (
            "resolution out of range",
            good.replace("resolution = 64", "resolution = 8"),
            &["datasets.c.resolution", "16 to 1024"],
        ),
        (
            "world version of the suites",
            good.replace("world_version = 2\n", ""),
            &["datasets.c.world_version", "counting-v2", "world version 2"],
        ),
        (
            "unsupported world version",
            good.replace("world_version = 2", "world_version = 1"),
            &[
                "datasets.c.world_version",
                "world version 1 is not simulated",
            ],
        ),
        (
            "unknown key",
            good.replace("steps_per_epoch = 2", "steps_per_epoch = 2\nepoch = 1"),
            &["unknown field `epoch`"],
        ),
        (
            "wrong type",
            good.replace("episodes = 20", "episodes = \"ten\""),
            &["episodes", "invalid type"],
        ),
        (
            "missing file",
            good.replace("models/tcn-counting-64", "models/no-such-run"),
            &["eval.reference_models.counting", "models/no-such-run"],
        ),
        (
            "missing file in a list of reference models",
            good.replace(
                "counting = \"models/tcn-counting-64\"",
                "counting = [\"models/tcn-counting-64\", \"models/no-such-run\"]",
            ),
            &["eval.reference_models.counting", "models/no-such-run"],
        ),
        (
            "reference model of an unknown task",
            good.replace(
                "counting = \"models/tcn-counting-64\"",
                "cleaning = \"models/tcn-counting-64\"",
            ),
            &["unknown variant `cleaning`", "counting", "pouring"],
        ),
        (
            "unknown dataset",
            good.replace("data = \"c\"", "data = \"d\""),
            &["train[0].data", "\"d\""],
        ),
        (
            "unknown suite",
            good.replace("counting-v2", "counting-v9"),
            &["eval.suites[0]", "counting-v9"],
        ),
        (
            "bad sampler",
            good.replace("sampler = \"random\"", "sampler = \"sideways\""),
            &["sampler", "sideways"],
        ),
        (
            "bad embedder",
            good.replace(
                "baselines = [\"oracle\"]",
                "baselines = [\"oracle\", \"pixles\"]",
            ),
            &["eval.baselines[1]", "pixles"],
        ),
    ];
    for (what, cfg, needles) in cases {
        let o = run_config(dir.path(), &cfg);
        assert!(!o.status.success(), "{what}: accepted");
        let msg = text(&o);
        for n in needles {
            assert!(msg.contains(n), "{what}: {n:?} not in:\n{msg}");
        }
        assert!(
            msg.contains("config.toml"),
            "{what}: the file is named:\n{msg}"
        );
        assert!(!out.exists(), "{what}: work started");
    }
}

#[test]
fn a_pipeline_runs_skips_what_is_complete_and_reruns_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cfg = config(&out);
    let first = run_config(dir.path(), &cfg);
    assert!(first.status.success(), "{}", text(&first));
    let log = text(&first);
    // 1 dataset, 1 run, 3 suite runs (oracle, reference, run), 3 offline, leaderboard,
    // scorecard, figures, site.
    assert!(log.contains("12 stages (12 run, 0 skipped"), "{log}");
    assert!(
        log.contains("| `oracle` |"),
        "the leaderboard is printed:\n{log}"
    );
    for f in [
        "leaderboard/leaderboard.json",
        "scorecard/scorecard.json",
        "site/index.html",
        "site/scorecard.html",
        "figures/count-error.png",
        "figures/phase-accuracy.png",
        "runs/r/metrics.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    let second = run_config(dir.path(), &cfg);
    assert!(second.status.success(), "{}", text(&second));
    assert!(
        text(&second).contains("12 stages (0 run, 12 skipped"),
        "{}",
        text(&second)
    );

    // A result file changed behind the pipeline's back: that stage and those reading it rerun.
    let results = out.join("eval/counting-v2/oracle/results.parquet");
    std::fs::write(&results, b"not parquet").unwrap();
    let third = run_config(dir.path(), &cfg);
    assert!(third.status.success(), "{}", text(&third));
    let log = text(&third);
    assert!(
        log.contains("run eval-counting-v2-oracle")
            && log.contains("run leaderboard")
            && log.contains("run scorecard"),
        "{log}"
    );
    assert!(
        log.contains("skip data-c") && log.contains("skip train-r"),
        "{log}"
    );
    assert!(
        std::fs::read(&results).unwrap().starts_with(b"PAR1"),
        "rewritten"
    );
}
