//! `phasebench readout`: heads on a run's cached maps, the cache reused, results kept.

use super::{fixture, phasebench, text, train_tiny};

#[test]
fn a_readout_study_caches_the_maps_scores_every_head_and_keeps_its_results() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    train_tiny(&fixture(), &run);
    let out = dir.path().join("study");
    let study = |extra: &[&str]| {
        let mut args = vec![
            "readout",
            "--run",
            run.to_str().unwrap(),
            "--steps",
            "20",
            "--eval-every",
            "10",
            "--batch",
            "8",
            // The fixture's val split has one episode: the metrics need two.
            "--val-split",
            "train",
            "--splits",
            "train",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        phasebench(&args)
    };
    let first = study(&[]);
    assert!(first.status.success(), "{}", text(&first));
    let log = text(&first);
    assert!(log.contains("train: 128 maps computed"), "{log}");
    for row in [
        "| the run's own |",
        "| spatial-softmax |",
        "| softmax-mass |",
        "| flat-mlp |",
        "| density |",
    ] {
        assert!(log.contains(row), "{row} missing: {log}");
    }
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let heads = results["heads"].as_array().unwrap();
    assert_eq!(heads.len(), 5);
    for head in heads {
        let exact = head["held_out"][0][1]["exact"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&exact), "{head}");
    }
    let curves = std::fs::read_to_string(out.join("curves.csv")).unwrap();
    assert_eq!(curves.lines().count(), 1 + 4 * 2, "{curves}");

    let again = study(&[]);
    assert!(!again.status.success());
    assert!(text(&again).contains("pass --force"), "{}", text(&again));

    let forced = study(&["--force", "--heads", "density"]);
    assert!(forced.status.success(), "{}", text(&forced));
    assert!(
        text(&forced).contains("train: 128 maps read from the cache"),
        "{}",
        text(&forced)
    );
    let rerun: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let density = |v: &serde_json::Value| {
        let mut h = v["heads"]
            .as_array()
            .unwrap()
            .iter()
            .find(|h| h["head"] == "density")
            .unwrap()
            .clone();
        h["seconds"] = 0.into();
        h
    };
    assert_eq!(
        density(&results),
        density(&rerun),
        "the same head trains alike"
    );
}
