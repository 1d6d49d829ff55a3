//! Writer guarantees: determinism, no overwrite without force, input checks.

use std::path::Path;

use phasebench_dataset::fixture::{fixture_episode, fixture_info};
use phasebench_dataset::manifest::list_files;
use phasebench_dataset::{DatasetError, DatasetWriter, WriterOptions};

use crate::{small_config, write_fixture};

fn read_all(root: &Path) -> Vec<(String, Vec<u8>)> {
    list_files(root)
        .unwrap()
        .into_iter()
        .chain(std::iter::once("manifest.json".to_string()))
        .map(|f| {
            let bytes = std::fs::read(root.join(&f)).unwrap();
            (f, bytes)
        })
        .collect()
}

#[test]
fn same_config_and_seed_give_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    write_fixture(&a, &small_config(), WriterOptions::default());
    write_fixture(&b, &small_config(), WriterOptions::default());
    let (fa, fb) = (read_all(&a), read_all(&b));
    assert_eq!(fa.len(), fb.len());
    for ((name_a, bytes_a), (name_b, bytes_b)) in fa.iter().zip(&fb) {
        assert_eq!(name_a, name_b);
        assert!(
            bytes_a == bytes_b,
            "{name_a} differs between two identical runs"
        );
    }
    let other_seed = dir.path().join("c");
    let mut config = small_config();
    config.seed += 1;
    write_fixture(&other_seed, &config, WriterOptions::default());
    assert_ne!(
        std::fs::read(a.join("data/train/shard-00000-of-00001.parquet")).unwrap(),
        std::fs::read(other_seed.join("data/train/shard-00000-of-00001.parquet")).unwrap()
    );
}

#[test]
fn existing_dataset_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let config = small_config();
    write_fixture(&root, &config, WriterOptions::default());
    let before = std::fs::read(root.join("manifest.json")).unwrap();
    let err = DatasetWriter::create(&root, fixture_info(&config), WriterOptions::default())
        .err()
        .expect("refused");
    assert!(matches!(err, DatasetError::AlreadyExists { .. }), "{err}");
    assert!(err.to_string().contains("--force"), "{err}");
    assert_eq!(
        std::fs::read(root.join("manifest.json")).unwrap(),
        before,
        "nothing was touched"
    );

    // With force the old dataset is replaced.
    let mut smaller = config.clone();
    smaller.train_episodes = 1;
    let force = WriterOptions {
        force: true,
        ..WriterOptions::default()
    };
    let summary = write_fixture(&root, &smaller, force.clone());
    assert_eq!(summary.episodes, 2);
    assert!(!root.join("episodes/train/episode-000002.mcap").exists());

    // Force never deletes a directory that is not a dataset.
    let foreign = dir.path().join("home");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("thesis.tex"), b"precious").unwrap();
    let err = DatasetWriter::create(&foreign, fixture_info(&config), force)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("thesis.tex"), "{err}");
    assert!(foreign.join("thesis.tex").exists());
}

#[test]
fn bad_episodes_are_refused_with_their_id() {
    let dir = tempfile::tempdir().unwrap();
    let config = small_config();
    let mut writer =
        DatasetWriter::create(dir.path(), fixture_info(&config), WriterOptions::default()).unwrap();
    let mut episode = fixture_episode(&config, 5, "train");
    episode.frames.pop();
    let err = writer.add_episode(episode).unwrap_err().to_string();
    assert!(
        err.contains("episode 5") && err.contains("63 frames"),
        "{err}"
    );

    let mut episode = fixture_episode(&config, 6, "train");
    episode.frames[3].rgb.truncate(10);
    let err = writer.add_episode(episode).unwrap_err().to_string();
    assert!(
        err.contains("episode 6") && err.contains("bytes of pixels"),
        "{err}"
    );

    let episode = fixture_episode(&config, 7, "bad/split");
    assert!(writer.add_episode(episode).is_err());

    writer
        .add_episode(fixture_episode(&config, 8, "train"))
        .unwrap();
    let err = writer
        .add_episode(fixture_episode(&config, 8, "train"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("written twice"), "{err}");
}

#[test]
fn an_unfinished_write_never_looks_complete() {
    let dir = tempfile::tempdir().unwrap();
    let config = small_config();
    let mut writer =
        DatasetWriter::create(dir.path(), fixture_info(&config), WriterOptions::default()).unwrap();
    writer
        .add_episode(fixture_episode(&config, 0, "train"))
        .unwrap();
    drop(writer); // a crash
    assert!(!dir.path().join("manifest.json").exists());
    let err = phasebench_dataset::Dataset::open(dir.path())
        .unwrap_err()
        .to_string();
    assert!(err.contains("info.json"), "{err}");
    let report = phasebench_dataset::validate::validate(dir.path());
    assert!(!report.is_ok());
}
