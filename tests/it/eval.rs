//! `phasebench eval offline` (issue #11, offline metrics): every metric of an embedder on a
//! split, written as one report; trained runs are recorded by checkpoint hash.

use std::path::Path;

use crate::{fixture, phasebench, text};

fn offline(embedder: &str, split: &str, out: &Path) -> std::process::Output {
    phasebench(&[
        "eval",
        "offline",
        "--data",
        fixture().to_str().unwrap(),
        "--split",
        split,
        "--embedder",
        embedder,
        "--out",
        out.to_str().unwrap(),
    ])
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("offline.json")).unwrap()).unwrap()
}

/// Format 5's mean references, here one demonstration (two episodes), which is the pairwise
/// metric itself; format 6's queries averaged over the robot's and the other views.
fn mean_references_of_the_fixture(r: &serde_json::Value, printed: &str) {
    assert_eq!(r["report_format"], 6);
    let means = r["mean_reference"].as_array().unwrap();
    let sets: Vec<_> = means.iter().map(|m| m["query_views"].clone()).collect();
    assert_eq!(
        sets,
        [
            serde_json::json!([3]),
            serde_json::json!([3, 0]),
            serde_json::json!([3, 0, 1]),
            serde_json::json!([3, 0, 1, 2])
        ]
    );
    assert!(means.iter().all(|m| m["demonstrations"] == 1));
    for key in ["accuracy", "confusion", "accuracy_per_episode"] {
        assert_eq!(means[0]["nn"][key], r["reference_sequence"][key], "{key}");
    }
    assert!(printed.contains("k demonstrations (robot view; accuracy / mean |dphase|): k=1 "));
    assert!(printed.contains(
        "queries averaged over views [3, 0, 1, 2], against the mean of k demonstrations: k=1 "
    ));
}

#[test]
fn offline_report_of_pixels_on_the_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pixels");
    let run = offline("pixels", "train", &out);
    assert!(run.status.success(), "{}", text(&run));
    assert!(text(&run).contains("reference-sequence 1-NN (view 3 vs view 3, 2 pairs)"));
    let r = report(&out);
    assert_eq!(r["embedder"]["name"], "pixels");
    assert_eq!(r["embedder"]["dim"], 16 * 16 * 3);
    assert_eq!(r["robot_view"], 3);
    // Format 3: which files exactly were scored, and tau and VOC per query episode; format 4:
    // the 1-NN's accuracy per query episode too; formats 5 and 6: the mean references and the
    // queries averaged over views.
    mean_references_of_the_fixture(&r, &text(&run));
    assert_eq!(
        r["reference_sequence"]["accuracy_per_episode"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    let ds = phasebench_dataset::Dataset::open(&fixture()).unwrap();
    assert_eq!(r["dataset_sha256"], ds.manifest().content_sha256());
    assert!(r["world_version"].is_null(), "the fixture is not datagen's");
    for a in r["alignment"].as_array().unwrap() {
        assert_eq!(a["tau_per_episode"].as_array().unwrap().len(), 2);
    }
    assert_eq!(
        r["value_order"]["voc_per_episode"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    let rs = &r["reference_sequence"];
    // Two training episodes: two ordered pairs; every phase of every query counted once.
    assert_eq!(rs["pairs"], 2);
    let confusion = rs["confusion"].as_array().unwrap();
    assert_eq!(confusion.len(), 16);
    for row in confusion {
        let total: u64 = row
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(total, 2);
    }
    let diagonal: f64 = (0..16).map(|p| confusion[p][p].as_f64().unwrap()).sum();
    let accuracy = rs["accuracy"].as_f64().unwrap();
    assert!((accuracy - diagonal / 32.0).abs() < 1e-12);
    // The printed share within one phase, from the confusion matrix by hand.
    let near: u64 = (0..16usize)
        .flat_map(|p| (0..16usize).map(move |q| (p, q)))
        .filter(|(p, q)| p.abs_diff(*q) <= 1)
        .map(|(p, q)| confusion[p][q].as_u64().unwrap())
        .sum();
    #[expect(clippy::cast_precision_loss, reason = "32 frames")]
    let within = format!("within one phase {:.3}", near as f64 / 32.0);
    assert!(text(&run).contains(&within), "{within}: {}", text(&run));
    // `eval phases` reads the report back: one row per phase, its accuracy the diagonal's share
    // (two frames a phase); the fixture is a counting set, so phase p leaves 15 - p objects.
    let path = out.join("offline.json");
    let phases = phasebench(&["eval", "phases", path.to_str().unwrap()]);
    assert!(phases.status.success(), "{}", text(&phases));
    let table = text(&phases);
    for (p, row) in confusion.iter().enumerate() {
        let share = row[p].as_f64().unwrap() / 2.0;
        let row = format!("| {p} | {} | 2 | {share:.3} |", 15 - p);
        assert!(table.contains(&row), "{row}: {table}");
    }
    assert!(table.contains("objects left 2-12: mean dphase ") && table.contains("per object "));
    let garbage = dir.path().join("garbage.json");
    std::fs::write(&garbage, "{\"report_format\": 4}").unwrap();
    let bad = phasebench(&["eval", "phases", garbage.to_str().unwrap()]);
    assert!(
        !bad.status.success() && text(&bad).contains("garbage.json: not an offline report"),
        "{}",
        text(&bad)
    );
    assert_eq!(r["view_table"].as_array().unwrap().len(), 16, "4 x 4 views");
    assert_eq!(r["alignment"].as_array().unwrap().len(), 4);
    assert_eq!(
        r["value_order"]["distance_mean"].as_array().unwrap().len(),
        16
    );
    // An existing report is kept without --force; a bad spec or split is named.
    let again = offline("pixels", "train", &out);
    assert!(!again.status.success() && text(&again).contains("--force"));
    let bad = offline("pixel", "train", &dir.path().join("x"));
    assert!(
        !bad.status.success() && text(&bad).contains("\"pixel\""),
        "{}",
        text(&bad)
    );
    let one = offline("pixels", "val", &dir.path().join("y"));
    assert!(
        !one.status.success() && text(&one).contains("need two"),
        "{}",
        text(&one)
    );
}

#[test]
fn offline_report_of_a_trained_run_records_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    crate::train_tiny(&fixture(), &run);
    let out = dir.path().join("tcn");
    let spec = format!("tcn:{}", run.display());
    let eval = offline(&spec, "train", &out);
    assert!(eval.status.success(), "{}", text(&eval));
    let r = report(&out);
    let sha = r["embedder"]["checkpoint_sha256"]
        .as_str()
        .unwrap()
        .to_string();
    let bytes = std::fs::read(run.join("checkpoints/best/model.bpk")).unwrap();
    assert_eq!(sha, hex_sha256(&bytes));
    assert_eq!(r["embedder"]["spec"]["kind"], "tcn");
    // Deterministic: the same run gives the same report.
    let again = dir.path().join("tcn2");
    assert!(offline(&spec, "train", &again).status.success());
    assert_eq!(report(&out), report(&again));
    // The same training in another process writes the same checkpoint bytes (burn's random
    // parameter ids numbered in module order, the optimizer's state written in name order),
    // so the recorded checkpoint digest names the training, not the process.
    let twin = dir.path().join("twin");
    crate::train_tiny(&fixture(), &twin);
    for f in ["best/model.bpk", "latest/model.bpk", "latest/optimizer.bpk"] {
        let read = |r: &Path| std::fs::read(r.join("checkpoints").join(f)).unwrap();
        assert!(
            read(&run) == read(&twin),
            "{f} differs between two processes"
        );
    }
}

fn hex_sha256(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}

/// The example client of the external protocol scores exactly as the built-in embedder it
/// imitates (issue #11): the harness loses nothing on the way.
#[test]
fn the_external_example_client_scores_as_pixels_does() {
    let dir = tempfile::tempdir().unwrap();
    let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("benchmarks/external/pixels_client.py");
    let spec = format!("external:python3 {}", client.display());
    let (ours, theirs) = (dir.path().join("pixels"), dir.path().join("external"));
    let run = offline("pixels", "train", &ours);
    assert!(run.status.success(), "{}", text(&run));
    let run = offline(&spec, "train", &theirs);
    assert!(run.status.success(), "{}", text(&run));
    let (a, b) = (report(&ours), report(&theirs));
    for metric in [
        "reference_sequence",
        "view_table",
        "cross_episode",
        "alignment",
        "value_order",
    ] {
        assert_eq!(a[metric], b[metric], "{metric}");
    }
    assert_eq!(b["embedder"]["dim"], 768);
    // A child that dies is named with what it said.
    let bad = offline(
        "external:echo no model here >&2; exit 2",
        "train",
        &dir.path().join("x"),
    );
    assert!(
        !bad.status.success() && text(&bad).contains("no model here"),
        "{}",
        text(&bad)
    );
}

#[test]
fn the_oracle_is_perfect_offline() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("oracle");
    let run = offline("oracle", "train", &out);
    assert!(run.status.success(), "{}", text(&run));
    let r = report(&out);
    assert_eq!(r["embedder"]["dim"], 1);
    assert_eq!(r["reference_sequence"]["accuracy"], 1.0);
    assert_eq!(r["cross_episode"]["accuracy"], 1.0);
    assert_eq!(r["value_order"]["voc"], 1.0);
}

/// The reference models under `models/` (issue #12) load as `tcn:` embedders with the checkpoint
/// and weights digest their card names, give unit vectors, and their configs parse.
#[test]
fn reference_models_load_and_embed() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut n = 0;
    for entry in std::fs::read_dir(&models).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.is_dir() {
            continue;
        }
        let spec = format!("tcn:{}", dir.display());
        let (embedder, info) = phasebench_eval::embedder::load(&spec, [64, 64]).unwrap();
        let card = std::fs::read_to_string(dir.join("CARD.md")).unwrap();
        let sha = info.checkpoint_sha256.clone().unwrap();
        assert!(
            card.contains(&sha),
            "{}: the card names another checkpoint",
            dir.display()
        );
        // And the weights digest (issue #24), which a retraining reproduces.
        let weights = info.weights_sha256.clone().unwrap();
        assert!(
            card.contains("Weights digest (SHA-256 of the tensors") && card.contains(&weights),
            "{}: the card names other weights than {weights}",
            dir.display()
        );
        phasebench_train::training::TrainConfig::from_toml_file(&dir.join("config.toml")).unwrap();
        let image: Vec<u8> = (0..64 * 64 * 3usize)
            .map(|i| u8::try_from(i * 7 % 251).unwrap())
            .collect();
        let e = embedder.embed(&[&image], [64, 64]).unwrap();
        assert_eq!(e.len(), info.dim);
        let norm: f32 = e.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-4, "{}: norm {norm}", dir.display());
        n += 1;
    }
    assert!(n >= 2, "{n} models in {}", models.display());
}

/// The Python client package (issue #25) installs with pip and serves an embedder function:
/// its pixels example, installed into a fresh target, scores exactly as the built-in pixels,
/// and an embedder that breaks the protocol is named by what `serve` said.
#[test]
fn the_python_client_package_installs_and_serves() {
    let dir = tempfile::tempdir().unwrap();
    let site = dir.path().join("site");
    let package = Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let build = dir.path().join("build");
    std::fs::create_dir_all(&build).unwrap();
    // Build from a copy: pip's in-tree build would leave build/ and *.egg-info in the checkout.
    crate::copy_dir(&package, &build.join("python"));
    let pip = std::process::Command::new("python3")
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
        ])
        .arg(&site)
        .arg(build.join("python"))
        .output()
        .expect("python3 -m pip");
    assert!(pip.status.success(), "{}", text(&pip));
    let env = format!("PYTHONPATH={}", site.display());
    let spec = format!("external:{env} python3 -m phasebench_client.examples.pixels");
    let (ours, theirs) = (dir.path().join("pixels"), dir.path().join("client"));
    assert!(offline("pixels", "train", &ours).status.success());
    let run = offline(&spec, "train", &theirs);
    assert!(run.status.success(), "{}", text(&run));
    let (a, b) = (report(&ours), report(&theirs));
    for metric in ["reference_sequence", "alignment", "value_order"] {
        assert_eq!(a[metric], b[metric], "{metric}");
    }
    let nan = format!(
        "external:{env} python3 -c 'import numpy as np; from phasebench_client import serve; \
         serve(lambda x: np.full((len(x), 4), np.nan, np.float32))'"
    );
    let bad = offline(&nan, "train", &dir.path().join("nan"));
    assert!(!bad.status.success());
    assert!(
        text(&bad).contains("embed returned NaN or infinite values"),
        "{}",
        text(&bad)
    );
    let shape = format!(
        "external:{env} python3 -c 'import numpy as np; from phasebench_client import serve; \
         serve(lambda x: np.zeros((1, 4), np.float32))'"
    );
    let bad = offline(&shape, "train", &dir.path().join("shape"));
    assert!(!bad.status.success());
    assert!(text(&bad).contains("expected [N, D]"), "{}", text(&bad));
}
