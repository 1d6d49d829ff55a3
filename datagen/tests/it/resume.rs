//! An interrupted generation leaves no half-written shard and resumes to the same bytes.

use std::path::Path;

use phasebench_datagen::generate::{GenConfig, GenOptions, generate};
use phasebench_dataset::Task;
use phasebench_dataset::manifest::list_files;

fn config() -> GenConfig {
    GenConfig {
        task: Task::Counting,
        episodes: 4,
        ood_episodes: 0,
        resolution: 16,
        msaa: 4,
        seed: 21,
        val_fraction: 0.25,
        test_fraction: 0.0,
        world_version: phasebench_datagen::WORLD_VERSION,
    }
}

fn all_bytes(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = list_files(root).unwrap();
    files.push("manifest.json".into());
    files
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(root.join(&f)).unwrap();
            (f, bytes)
        })
        .collect()
}

#[test]
fn a_killed_run_resumes_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, resumed) = (dir.path().join("clean"), dir.path().join("resumed"));
    generate(&config(), &clean, &GenOptions::default(), |_| {}).unwrap();

    // Crash after two episodes: the writer is dropped mid-run.
    let crashed = std::panic::catch_unwind(|| {
        generate(&config(), &resumed, &GenOptions::default(), |p| {
            assert!(p.done < 2, "simulated crash");
        })
    });
    assert!(crashed.is_err());
    assert!(
        !resumed.join("manifest.json").exists(),
        "an interrupted run never looks complete"
    );
    assert!(
        list_files(&resumed)
            .unwrap()
            .iter()
            .all(|f| !f.starts_with("data/")),
        "no shard before the end"
    );
    // A half-written staged file left by the crash is cleaned up on resume.
    std::fs::write(
        resumed.join(".staging/train/episode-000003.parquet.partial"),
        b"half",
    )
    .unwrap();

    // Without --resume (or --force) the directory is refused.
    assert!(generate(&config(), &resumed, &GenOptions::default(), |_| {}).is_err());

    let mut done = Vec::new();
    let options = GenOptions {
        mode: phasebench_dataset::RunMode::Resume,
        ..GenOptions::default()
    };
    generate(&config(), &resumed, &options, |p| done.push(p.done)).unwrap();
    assert_eq!(done, [1, 2], "only the two missing episodes were generated");
    assert!(
        all_bytes(&clean) == all_bytes(&resumed),
        "resumed dataset differs from a clean run"
    );
    assert!(phasebench_dataset::validate::validate(&resumed).is_ok());
}
