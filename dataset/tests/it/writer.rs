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

/// Episodes drawn by one renderer never join those of another: a resumed write and a merge of
/// slices name both renderers; an unrecorded (pre-1.2) renderer does not block a resume, and a
/// merge records its slices' renderer, not its own.
#[test]
fn another_renderer_cannot_resume_a_write_or_join_a_merge() {
    use phasebench_dataset::info::Provenance;
    let drawn_by = |renderer: Option<&str>| WriterOptions {
        provenance: Provenance {
            renderer: renderer.map(str::to_string),
            ..Provenance::default()
        },
        ..WriterOptions::default()
    };
    let gl = "llvmpipe (LLVM 15.0.6, 256 bits) via Gl";
    let vk = "llvmpipe (LLVM 15.0.6, 256 bits) via Vulkan";
    let dir = tempfile::tempdir().unwrap();
    let config = small_config();
    let root = dir.path().join("ds");
    let mut writer =
        DatasetWriter::create(&root, fixture_info(&config), drawn_by(Some(gl))).unwrap();
    writer
        .add_episode(fixture_episode(&config, 0, "train"))
        .unwrap();
    drop(writer); // interrupted
    let err = DatasetWriter::resume(&root, fixture_info(&config), drawn_by(Some(vk)))
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("via Gl") && err.contains("via Vulkan"),
        "{err}"
    );
    assert!(DatasetWriter::resume(&root, fixture_info(&config), drawn_by(Some(gl))).is_ok());

    // Two slices of one job, drawn by different renderers.
    let slice = |name: &str, index: u32, renderer: &str| {
        let path = dir.path().join(name);
        let mut w =
            DatasetWriter::create(&path, fixture_info(&config), drawn_by(Some(renderer))).unwrap();
        for id in (0..u64::from(config.train_episodes)).filter(|id| id % 2 == u64::from(index)) {
            w.add_episode(fixture_episode(&config, id, "train"))
                .unwrap();
        }
        w.finish_slice(index, 2).unwrap();
        path
    };
    let (a, b) = (slice("s0", 0, gl), slice("s1", 1, vk));
    let err = phasebench_dataset::merge::merge_slices(
        &dir.path().join("merged"),
        &[a.clone(), b],
        drawn_by(None),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("s1") && err.contains("via Vulkan"), "{err}");
    let b = slice("s1-gl", 1, gl);
    let merged = dir.path().join("merged-gl");
    phasebench_dataset::merge::merge_slices(&merged, &[a, b], drawn_by(None)).unwrap();
    let info = phasebench_dataset::Dataset::open(&merged).unwrap();
    assert_eq!(info.info().provenance.renderer.as_deref(), Some(gl));
}
