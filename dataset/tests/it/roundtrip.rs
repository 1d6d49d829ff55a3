//! Everything written comes back, value for value.

use std::collections::BTreeMap;

use phasebench_dataset::fixture::fixture_episodes;
use phasebench_dataset::image::decode_png;
use phasebench_dataset::shard::ShardReader;
use phasebench_dataset::validate::validate;
use phasebench_dataset::{Dataset, FrameKey, WriterOptions};

use crate::{small_config, write_fixture};

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one round trip, checked column by column"
)]
fn every_column_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let config = small_config();
    // Two episodes per shard, so that the train split spans two shards.
    let options = WriterOptions {
        max_episodes_per_shard: 2,
        ..WriterOptions::default()
    };
    let summary = write_fixture(&root, &config, options);
    assert_eq!(summary.episodes, 4);
    assert_eq!(summary.frames, 4 * 64);

    let ds = Dataset::open(&root).unwrap();
    let info = ds.info();
    assert_eq!(info.splits["train"].episodes, [0, 1, 2]);
    assert_eq!(info.splits["val"].episodes, [3]);
    assert_eq!(ds.shard_paths("train").unwrap().len(), 2);
    assert!(
        ds.shard_paths("train").unwrap()[1].ends_with("data/train/shard-00001-of-00002.parquet")
    );

    let episodes: BTreeMap<u64, _> = fixture_episodes(&config).map(|e| (e.id, e)).collect();
    let mut seen = 0;
    for split in ["train", "val"] {
        for rows in ds.episodes(split).unwrap() {
            let rows = rows.unwrap();
            assert_eq!(rows.len(), 64, "one row group per episode");
            for row in rows {
                let episode = &episodes[&row.episode_id];
                let frame = episode
                    .frames
                    .iter()
                    .find(|f| f.view == row.view && f.phase == row.phase)
                    .unwrap();
                assert_eq!(row.split, episode.split);
                assert_eq!(row.task, "counting");
                assert_eq!(row.is_robot_view, row.view == 3);
                assert_eq!(row.num_phases, 16);
                assert_eq!((row.width, row.height), (20, 20));
                assert_eq!(row.count, frame.count);
                assert_eq!(row.count, 15 - u32::from(row.phase));
                assert_eq!(row.camera, frame.camera, "extrinsics and intrinsics");
                assert_eq!(row.seed, episode.seed);
                let randomization: serde_json::Value =
                    serde_json::from_str(&row.randomization).unwrap();
                assert_eq!(randomization, episode.randomization);
                assert_eq!(decode_png(&row.png, 20, 20).unwrap(), frame.rgb, "pixels");
                seen += 1;
            }
        }
    }
    assert_eq!(seen, 4 * 64);

    // Physical layout: one zstd row group per episode; the format version in the schema.
    let shard0 = &ds.shard_paths("train").unwrap()[0];
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(
        std::fs::File::open(shard0).unwrap(),
    )
    .unwrap();
    let meta = parquet::file::reader::FileReader::metadata(&reader);
    assert_eq!(meta.num_row_groups(), 2, "episodes 0 and 1");
    for rg in meta.row_groups() {
        assert_eq!(rg.num_rows(), 64);
        for column in rg.columns() {
            assert!(
                matches!(column.compression(), parquet::basic::Compression::ZSTD(_)),
                "{:?}",
                column.column_path()
            );
        }
    }
    let kv = meta.file_metadata().key_value_metadata().unwrap();
    assert!(kv.iter().any(|e| e.key == "ARROW:schema"));
    let arrow_schema = ShardReader::open(shard0).unwrap();
    assert_eq!(arrow_schema.num_row_groups, 2);

    // The episode log is chunked and zstd-compressed, with Foxglove protobuf schemas.
    let mcap_bytes = std::fs::read(root.join("episodes/val/episode-000003.mcap")).unwrap();
    let summary = mcap::Summary::read(&mcap_bytes).unwrap().unwrap();
    assert!(!summary.chunk_indexes.is_empty());
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let mut schemas: Vec<(String, String)> = summary
        .schemas
        .values()
        .map(|s| (s.name.clone(), s.encoding.clone()))
        .collect();
    schemas.sort();
    assert_eq!(
        schemas,
        [
            ("foxglove.CameraCalibration".into(), "protobuf".into()),
            ("foxglove.CompressedImage".into(), "protobuf".into()),
            ("foxglove.FrameTransform".into(), "protobuf".into()),
            ("phasebench.GroundTruth".into(), "jsonschema".into()),
            ("phasebench.SceneState".into(), "jsonschema".into()),
        ]
    );

    // The lazy frame iterator agrees.
    assert_eq!(ds.frames("train").unwrap().count(), 3 * 64);

    // The bulk loader: [N, H, W, 3], sorted keys, same pixels.
    let train = ds.load_split("train").unwrap();
    assert_eq!(train.shape(), [192, 20, 20, 3]);
    assert!(train.keys.windows(2).all(|w| w[0] < w[1]));
    let key = FrameKey {
        episode: 2,
        view: 1,
        phase: 9,
    };
    let i = train.position(key).unwrap();
    let frame = episodes[&2]
        .frames
        .iter()
        .find(|f| f.view == 1 && f.phase == 9)
        .unwrap();
    assert_eq!(train.image(i), frame.rgb.as_slice());
    assert_eq!(train.counts[i], 6);
    assert!(!train.is_robot_view[i]);
    // One view only: the same rows and pixels as the whole split's, the others not decoded.
    let view_1 = ds.load_split_where("train", |k| k.view == 1).unwrap();
    assert_eq!(view_1.len(), 3 * 16);
    assert!(view_1.keys.iter().all(|k| k.view == 1));
    let j = view_1.position(key).unwrap();
    assert_eq!(view_1.image(j), train.image(i));
    assert_eq!(view_1.counts[j], 6);

    // The episode log: images, calibrations, transforms, ground truth and scene per phase.
    let log = ds.episode_log(3).unwrap();
    assert_eq!(log.episode_id(), Some(3));
    assert_eq!(log.metadata["split"], "val");
    assert_eq!(log.images.len(), 64);
    assert_eq!(log.calibrations.len(), 64);
    assert_eq!(log.transforms.len(), 64);
    assert_eq!(log.ground_truth.len(), 16);
    assert_eq!(log.ground_truth[&4], 11);
    assert_eq!(log.scene[&4], episodes[&3].scene[4]);

    // Statistics.
    let stats = ds.stats().unwrap();
    assert_eq!(stats.splits["train"].episodes, 3);
    assert_eq!(stats.splits["train"].frames, 192);
    assert_eq!(stats.splits["train"].frames_per_phase, vec![12; 16]);
    assert_eq!(stats.splits["val"].mean_count_per_phase[0], 15.0);

    let report = validate(&root);
    assert!(report.is_ok(), "{:?}", report.problems);
    assert_eq!(report.rows, 256);
    assert_eq!(report.images, 256);
    assert_eq!(report.episode_logs, 4);
    assert_eq!(report.files_verified, ds.manifest().files.len());
}

#[test]
fn unknown_split_is_named() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), &small_config(), WriterOptions::default());
    let ds = Dataset::open(dir.path()).unwrap();
    let err = ds.load_split("test").unwrap_err().to_string();
    assert!(
        err.contains("\"test\"") && err.contains("train, val"),
        "{err}"
    );
}
