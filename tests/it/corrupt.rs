//! `phasebench dataset validate` on corrupted copies of the fixture: each corruption fails with a
//! message that names the file and says what is wrong (issue #2, "Bad input").

use std::path::Path;

use phasebench_dataset::FrameRow;
use phasebench_dataset::image::encode_png;
use phasebench_dataset::manifest::Manifest;
use phasebench_dataset::shard::{ShardReader, ShardWriter};

use crate::{fixture_copy, phasebench_on, text};

const TRAIN_SHARD: &str = "data/train/shard-00000-of-00001.parquet";

/// Runs validate and returns its output, asserting that it failed.
fn validate_fails(root: &Path) -> String {
    let out = phasebench_on(&["dataset", "validate"], root);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "validate should fail:\n{t}");
    assert!(t.contains("FAILED"), "{t}");
    t
}

/// Asserts that some output line names `file` and contains every one of `needles`.
fn assert_line(output: &str, root: &Path, file: &str, needles: &[&str]) {
    let prefix = format!("{}: ", root.join(file).display());
    let found = output
        .lines()
        .any(|l| l.starts_with(&prefix) && needles.iter().all(|n| l.contains(n)));
    assert!(
        found,
        "no line for {file} containing {needles:?} in:\n{output}"
    );
}

/// Rewrites the train shard through `edit`, then refreshes the manifest so that checksums
/// do not mask the problem under test.
fn rewrite_train_shard(root: &Path, edit: impl Fn(&mut Vec<FrameRow>)) {
    let path = root.join(TRAIN_SHARD);
    let groups: Vec<Vec<FrameRow>> = ShardReader::open(&path)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let mut writer = ShardWriter::create(&path).unwrap();
    for (i, mut rows) in groups.into_iter().enumerate() {
        if i == 0 {
            edit(&mut rows);
        }
        writer.write_episode(&rows).unwrap();
    }
    writer.finish().unwrap();
    Manifest::build(root).unwrap().write(root).unwrap();
}

#[test]
fn truncated_parquet() {
    let (_dir, root) = fixture_copy();
    let path = root.join(TRAIN_SHARD);
    let len = std::fs::metadata(&path).unwrap().len();
    let file = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    file.set_len(len / 2).unwrap();
    let t = validate_fails(&root);
    assert_line(&t, &root, TRAIN_SHARD, &["not a readable Parquet file"]);
    assert_line(&t, &root, TRAIN_SHARD, &["truncated"]);
}

#[test]
fn flipped_byte_fails_the_checksum() {
    let (_dir, root) = fixture_copy();
    let file = "episodes/train/episode-000001.mcap";
    let path = root.join(file);
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x01;
    std::fs::write(&path, bytes).unwrap();
    let t = validate_fails(&root);
    assert_line(&t, &root, file, &["sha256 checksum mismatch"]);
}

#[test]
fn missing_row() {
    let (_dir, root) = fixture_copy();
    rewrite_train_shard(&root, |rows| {
        rows.retain(|r| !(r.view == 1 && r.phase == 3))
    });
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        "data/train",
        &["missing row (episode 0, view 1, phase 3)"],
    );
}

#[test]
fn duplicate_row() {
    let (_dir, root) = fixture_copy();
    rewrite_train_shard(&root, |rows| {
        let copy = rows[5].clone();
        rows.push(copy);
    });
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        TRAIN_SHARD,
        &["duplicate row", "(episode 0, view 0, phase 5)"],
    );
}

#[test]
fn image_that_does_not_decode() {
    let (_dir, root) = fixture_copy();
    rewrite_train_shard(&root, |rows| {
        rows[7].png = b"\x89PNG but not really".to_vec()
    });
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        TRAIN_SHARD,
        &["row 7 (episode 0, view 0, phase 7)", "does not decode"],
    );
}

#[test]
fn image_of_the_wrong_size() {
    let (_dir, root) = fixture_copy();
    let small = encode_png(&vec![128; 16 * 16 * 3], 16, 16).unwrap();
    rewrite_train_shard(&root, |rows| rows[2].png = small.clone());
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        TRAIN_SHARD,
        &["row 2", "image is 16x16, the dataset declares 32x32"],
    );
}

#[test]
fn newer_major_format_version() {
    let (_dir, root) = fixture_copy();
    let path = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    info["format_version"] = "2.0".into();
    std::fs::write(&path, serde_json::to_vec_pretty(&info).unwrap()).unwrap();
    Manifest::build(&root).unwrap().write(&root).unwrap();
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        "meta/info.json",
        &["format_version 2.0 is not supported", "reads format 1.x"],
    );
    // Every other command refuses it the same way.
    let out = phasebench_on(&["dataset", "info"], &root);
    assert!(!out.status.success());
    assert!(
        text_of(&out).contains("format_version 2.0 is not supported"),
        "{}",
        text_of(&out)
    );
}

fn text_of(out: &std::process::Output) -> String {
    text(out)
}

#[test]
fn manifest_entries_that_escape_the_dataset() {
    let (dir, root) = fixture_copy();
    // A file outside the dataset that a traversal would hit.
    std::fs::write(dir.path().join("outside.txt"), b"secret").unwrap();
    let path = root.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let files = manifest["files"].as_array_mut().unwrap();
    files.push(serde_json::json!({"path": "../outside.txt", "bytes": 6, "sha256": "00"}));
    files.push(serde_json::json!({"path": "/etc/hostname", "bytes": 1, "sha256": "00"}));
    std::fs::write(&path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        "manifest.json",
        &["unsafe path \"../outside.txt\"", "'..' component"],
    );
    assert_line(
        &t,
        &root,
        "manifest.json",
        &["unsafe path \"/etc/hostname\"", "absolute path"],
    );
    assert!(
        !t.contains("checksum mismatch"),
        "escaping entries must not be read:\n{t}"
    );
    let out = phasebench_on(&["dataset", "info"], &root);
    assert!(!out.status.success(), "readers refuse the manifest too");
}

#[test]
fn missing_manifest_and_missing_episode_log() {
    let (_dir, root) = fixture_copy();
    std::fs::remove_file(root.join("episodes/val/episode-000002.mcap")).unwrap();
    let t = validate_fails(&root);
    assert_line(&t, &root, "episodes/val/episode-000002.mcap", &["missing"]);
    std::fs::remove_file(root.join("manifest.json")).unwrap();
    let t = validate_fails(&root);
    assert_line(&t, &root, "manifest.json", &["missing", "incomplete"]);
}

#[test]
fn episode_log_that_disagrees_with_the_shards() {
    let (_dir, root) = fixture_copy();
    // Swap the two training logs: each is a valid MCAP file of the wrong episode.
    let (a, b) = (
        root.join("episodes/train/episode-000000.mcap"),
        root.join("episodes/train/episode-000001.mcap"),
    );
    let tmp = root.join("swap");
    std::fs::rename(&a, &tmp).unwrap();
    std::fs::rename(&b, &a).unwrap();
    std::fs::rename(&tmp, &b).unwrap();
    Manifest::build(&root).unwrap().write(&root).unwrap();
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        "episodes/train/episode-000000.mcap",
        &["metadata names episode"],
    );
    assert_line(
        &t,
        &root,
        "episodes/train/episode-000000.mcap",
        &["differs from the Parquet row"],
    );
}

/// A scene state that does not parse as the typed record is an error naming the log, for
/// `validate` and for `viz` (issue #10: viz used to skip what it could not read).
#[test]
fn malformed_scene_state_is_reported_by_file() {
    let (_dir, root) = fixture_copy();
    let file = "episodes/train/episode-000001.mcap";
    let path = root.join(file);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut writer = mcap::Writer::new(&mut out).unwrap();
        for index in &summary.metadata_indexes {
            writer
                .write_metadata(&mcap::read::metadata(&bytes, index).unwrap())
                .unwrap();
        }
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let mut message = message.unwrap();
            if message.channel.topic == "/scene" && message.log_time == 3_000_000_000 {
                // Valid JSON, but an object shape no simulator makes.
                let mut scene: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
                scene["objects"][0]["shape"]["kind"] = "torus".into();
                message.data = serde_json::to_vec(&scene).unwrap().into();
            }
            writer.write(&message).unwrap();
        }
        writer.finish().unwrap();
    }
    std::fs::write(&path, out.into_inner()).unwrap();
    Manifest::build(&root).unwrap().write(&root).unwrap();
    let t = validate_fails(&root);
    assert_line(
        &t,
        &root,
        file,
        &["/scene", "phase 3", "phasebench.SceneState", "torus"],
    );
    let rrd = root.join("x.rrd");
    let viz = crate::phasebench(&[
        "viz",
        path.to_str().unwrap(),
        "--out",
        rrd.to_str().unwrap(),
    ]);
    let t = text_of(&viz);
    assert!(!viz.status.success(), "{t}");
    assert!(
        t.contains(path.to_str().unwrap()) && t.contains("torus"),
        "{t}"
    );
    assert!(!rrd.exists());
}

/// Every episode of every split, as the reader streams them.
fn all_episodes(root: &Path) -> Vec<Vec<FrameRow>> {
    let ds = phasebench_dataset::Dataset::open(root).unwrap();
    ["train", "val"]
        .iter()
        .flat_map(|s| ds.episodes(s).unwrap().map(Result::unwrap))
        .collect()
}

#[test]
fn shards_rewritten_by_pyarrow_read_the_same_with_every_codec_and_list_naming() {
    // issue #24: a user who rewrites the shards with pyarrow (or pandas, which writes through
    // it) gets one row group per file instead of one per episode, `element` for the nested
    // lists' children (or `item` with legacy naming), and another codec. Every variant reads
    // as the original, and validates once the manifest is rebuilt; an episode whose rows are
    // no longer contiguous is named.
    let (_dir, original) = fixture_copy();
    let before = all_episodes(&original);
    assert!(before.len() > 2);
    let variants = ["snappy", "gzip", "lz4", "zstd", "none", "legacy", "by-view"];
    let base = original.parent().unwrap();
    for v in variants {
        crate::copy_dir(&original, &base.join(v));
    }
    let script = format!(
        "import glob, pyarrow.parquet as pq\n\
         base = {base:?}\n\
         for v in {variants:?}:\n\
         \x20   for f in glob.glob(base + '/' + v + '/data/*/*.parquet'):\n\
         \x20       t = pq.read_table(f)\n\
         \x20       if v == 'by-view':\n\
         \x20           t = t.sort_by([('view', 'ascending'), ('episode_id', 'ascending'), ('phase', 'ascending')])\n\
         \x20       if v == 'legacy':\n\
         \x20           pq.write_table(t, f, use_compliant_nested_type=False)\n\
         \x20       else:\n\
         \x20           pq.write_table(t, f, compression=v if v != 'by-view' else 'snappy')\n",
        base = base.display().to_string(),
    );
    crate::python_pyarrow(&script);
    for v in variants {
        let root = base.join(v);
        let shard = ShardReader::open(&root.join(TRAIN_SHARD)).unwrap();
        assert_eq!(shard.num_row_groups, 1, "{v}: pyarrow wrote one row group");
        // The manifest still has the old sizes and checksums: validate names the shard.
        let t = validate_fails(&root);
        let prefix = format!("{}: ", root.join(TRAIN_SHARD).display());
        assert!(
            t.lines().any(|l| l.starts_with(&prefix)
                && (l.contains("the manifest says") || l.contains("checksum mismatch"))),
            "{v}: {t}"
        );
        Manifest::build(&root).unwrap().write(&root).unwrap();
        if v == "by-view" {
            let t = validate_fails(&root);
            assert_line(
                &t,
                &root,
                TRAIN_SHARD,
                &["again after other episodes' rows"],
            );
            continue;
        }
        assert_eq!(all_episodes(&root), before, "{v}");
        let out = phasebench_on(&["dataset", "validate"], &root);
        assert!(out.status.success(), "{v}: {}", text(&out));
    }
}
