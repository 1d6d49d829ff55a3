//! Publishing from the command line (issue #5): the scale-out flow of docs/datagen.md "Scaling out"
//! (slices generated apart, published, merged from their URLs, published, downloaded) and a
//! training run published and downloaded like a dataset.

use std::path::Path;

use crate::{phasebench, text};

fn ok(args: &[&str]) -> String {
    let out = phasebench(args);
    assert!(out.status.success(), "{args:?}: {}", text(&out));
    text(&out)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn array_job_slices_publish_merge_and_download() {
    let dir = tempfile::tempdir().unwrap();
    let store = format!("file://{}", dir.path().join("bucket").display());
    let cache = dir.path().join("cache");
    let with_cache = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_phasebench"))
            .args(args)
            .env("PHASEBENCH_CACHE", &cache)
            .output()
            .unwrap();
        assert!(out.status.success(), "{args:?}: {}", text(&out));
        text(&out)
    };
    // The generation job, split into two array tasks (each generates and publishes its slice)
    // and, for comparison, run whole.
    const JOB: &[&str] = &[
        "datagen",
        "--task",
        "counting",
        "--episodes",
        "4",
        "--resolution",
        "24",
        "--seed",
        "5",
    ];
    // Two array tasks: each generates its slice and publishes it.
    for i in 0..2 {
        let slice = dir.path().join(format!("slice-{i}"));
        let index = i.to_string();
        ok(&[
            JOB,
            &[
                "--shard-index",
                &index,
                "--num-shards",
                "2",
                "--out",
                s(&slice),
            ],
        ]
        .concat());
        let url = format!("{store}/job/slice-{i}");
        let printed = ok(&["dataset", "publish", s(&slice), &url]);
        assert!(
            printed.contains("finished slice") && printed.contains("published"),
            "{printed}"
        );
    }
    // The final step: merge straight from the URLs, publish, download elsewhere.
    let merged = dir.path().join("merged");
    with_cache(&[
        "dataset",
        "merge",
        &format!("{store}/job/slice-0"),
        &format!("{store}/job/slice-1"),
        "--out",
        s(&merged),
    ]);
    ok(&["dataset", "validate", s(&merged)]);
    ok(&[
        "dataset",
        "publish",
        s(&merged),
        &format!("{store}/counting"),
        "--revision",
        "v1",
    ]);
    let copy = dir.path().join("copy");
    let printed = ok(&[
        "dataset",
        "download",
        &format!("{store}/counting@v1"),
        s(&copy),
    ]);
    assert!(printed.contains("revision v1"), "{printed}");
    ok(&["dataset", "validate", s(&copy)]);
    // The same as a single run of the whole job.
    let single = dir.path().join("single");
    ok(&[JOB, &["--out", s(&single)]].concat());
    for split in ["train", "val"] {
        let shard = format!("data/{split}/shard-00000-of-00001.parquet");
        if single.join(&shard).exists() {
            assert_eq!(
                std::fs::read(single.join(&shard)).unwrap(),
                std::fs::read(copy.join(&shard)).unwrap(),
                "{shard}"
            );
        }
    }
    // Republishing other bytes under v1 is refused with a clear message.
    std::fs::write(merged.join("README.md"), "changed").unwrap();
    std::fs::remove_file(merged.join("manifest.json")).unwrap();
    let out = phasebench(&[
        "dataset",
        "publish",
        s(&merged),
        &format!("{store}/counting"),
        "--revision",
        "v1",
    ]);
    assert!(!out.status.success(), "{}", text(&out));
}

#[test]
fn a_training_run_publishes_and_downloads() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    ok(&[
        "dataset",
        "fixture",
        "--out",
        s(&data),
        "--resolution",
        "24",
    ]);
    let run = dir.path().join("run");
    crate::train_tiny(&data, &run);
    let store = format!("file://{}", dir.path().join("models").display());
    let printed = ok(&[
        "dataset",
        "publish",
        s(&run),
        &store,
        "--revision",
        "tiny-1",
    ]);
    assert!(printed.contains("training run"), "{printed}");
    let copy = dir.path().join("copy");
    ok(&["dataset", "download", &format!("{store}@tiny-1"), s(&copy)]);
    for f in ["config.json", "metrics.csv", "checkpoints/best/model.bpk"] {
        assert_eq!(
            std::fs::read(run.join(f)).unwrap(),
            std::fs::read(copy.join(f)).unwrap(),
            "{f}"
        );
    }
    // An evaluation reads the published run straight from its URL; results name the URL and
    // the checkpoint's hash.
    let url = format!("{store}@tiny-1");
    let report_dir = dir.path().join("eval");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args([
            "eval",
            "offline",
            "--data",
            s(&data),
            "--split",
            "train",
            "--embedder",
            &format!("tcn:{url}"),
            "--out",
            s(&report_dir),
        ])
        .env("PHASEBENCH_CACHE", dir.path().join("cache"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(report_dir.join("offline.json")).unwrap()).unwrap();
    assert_eq!(report["embedder"]["name"], format!("tcn:{url}"));
    let sha = hex::encode(<sha2::Sha256 as sha2::Digest>::digest(
        std::fs::read(run.join("checkpoints/best/model.bpk")).unwrap(),
    ));
    assert_eq!(report["embedder"]["checkpoint_sha256"], sha);
    // Training reads a dataset straight from a URL (downloaded into the cache, verified).
    let data_store = format!("file://{}", dir.path().join("datasets").display());
    ok(&["dataset", "publish", s(&data), &data_store]);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args([
            "train",
            "--data",
            &data_store,
            "--model",
            "small",
            "--epochs",
            "1",
            "--steps-per-epoch",
            "1",
            "--batch",
            "2",
            "--val-triplets",
            "8",
            "--out",
            s(&dir.path().join("run2")),
        ])
        .env("PHASEBENCH_CACHE", dir.path().join("cache"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("using the verified copy"),
        "{}",
        text(&out)
    );
}
