//! `phasebench dataset export --format lerobot`: a phasebench dataset as a LeRobot v3.0 dataset.
//!
//! One LeRobot episode per phasebench episode, one frame per phase (`frame_index` = phase,
//! `timestamp` = phase / fps), every view a camera feature `observation.images.<view name>` of
//! dtype `image` (the shards' PNG bytes, copied: the pixels come back exactly), the phase and the
//! ground-truth count as per-frame `int64` features ([`PHASE_FEATURE`], [`COUNT_FEATURE`]).
//! Episodes go split after split (train, val, test, test_ood, then any other), and
//! `info.json`'s `splits` names each split's episode range. The episodes table also carries
//! each episode's phasebench id and split (`phasebench/episode_id`, `phasebench/split`), and
//! `meta/phasebench.json` the source dataset, its digest and the robot's camera.
//!
//! The whole dataset is written under `OUT.partial` and renamed into place at the end: an
//! interrupted export never looks like a dataset. An existing `OUT` is refused unless `force`,
//! and even then only when it is a LeRobot dataset (it holds `meta/info.json`).

mod stats;
mod tables;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::video::{VideoCodec, VideoWriter};
use super::{
    CAMERA_PREFIX, CHUNKS_SIZE, CODEBASE_VERSION, COUNT_FEATURE, DATA_FILE_SIZE_MB, DATA_PATH,
    ExportSource, Feature, INFO_PATH, Info, PHASE_FEATURE, SOURCE_PATH, STATS_PATH, VIDEO_PATH,
    fill_template,
};
use crate::error::{DatasetError, Result};
use crate::frame::FrameRow;
use crate::fsutil;
use crate::image::{decode_png, rgb_len};
use crate::info::Task;
use crate::reader::Dataset;
use stats::{FeatureStats, Moments};
use tables::{DataFiles, EpisodeRow, data_schema, episode_batch, write_episodes, write_tasks};

/// How to export.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportOptions {
    /// The splits to export (empty: every split), in the order given.
    pub splits: Vec<String>,
    /// Frames per second written to `info.json` (phases are not equally spaced in time; 1 makes
    /// `timestamp` the phase).
    pub fps: u32,
    /// Replace an existing LeRobot dataset at the output.
    pub force: bool,
    /// Store the cameras as video (dtype `video`, one MP4 per camera, encoded by the system's
    /// `ffmpeg`) instead of PNG images in the data files (`None`, lossless).
    pub video: Option<VideoCodec>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            splits: Vec::new(),
            fps: 1,
            force: false,
            video: None,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportSummary {
    /// Episodes.
    pub episodes: u64,
    /// Frames (one per phase of each episode).
    pub frames: u64,
    /// Camera features, one per view.
    pub cameras: Vec<String>,
    /// Data files written.
    pub data_files: u64,
    /// Split -> LeRobot episode range `first:end`.
    pub splits: BTreeMap<String, String>,
}

/// The instruction LeRobot's `task` column carries for each phasebench task.
pub fn task_instruction(task: Task) -> &'static str {
    match task {
        Task::Counting => "Move the objects out of the area into storage, one per phase.",
        Task::Pouring => "Pour particles into the cup until it holds the goal amount.",
    }
}

/// A view name as a camera feature key: `observation.images.` and the name with anything but
/// ASCII letters, digits and `_` replaced by `_`.
pub fn camera_key(view_name: &str) -> String {
    let name: String = view_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{CAMERA_PREFIX}{name}")
}

/// The splits in export order: train, val, test, test_ood, then the rest by name.
fn split_order(ds: &Dataset, wanted: &[String]) -> Result<Vec<String>> {
    let have = &ds.info().splits;
    if !wanted.is_empty() {
        for s in wanted {
            if !have.contains_key(s) {
                return Err(DatasetError::NoSuchSplit {
                    path: ds.root().to_path_buf(),
                    split: s.clone(),
                    available: have.keys().cloned().collect::<Vec<_>>().join(", "),
                });
            }
        }
        return Ok(wanted.to_vec());
    }
    let rank = |s: &str| {
        ["train", "val", "test", "test_ood"]
            .iter()
            .position(|k| *k == s)
            .unwrap_or(4)
    };
    let mut names: Vec<String> = have.keys().cloned().collect();
    names.sort_by(|a, b| rank(a).cmp(&rank(b)).then_with(|| a.cmp(b)));
    Ok(names)
}

/// A `video` camera's `info` in `info.json`, as LeRobot writes it.
#[derive(Debug, Serialize)]
struct VideoInfo {
    #[serde(rename = "video.height")]
    height: u32,
    #[serde(rename = "video.width")]
    width: u32,
    #[serde(rename = "video.codec")]
    codec: &'static str,
    #[serde(rename = "video.pix_fmt")]
    pix_fmt: &'static str,
    #[serde(rename = "video.is_depth_map")]
    is_depth_map: bool,
    #[serde(rename = "video.fps")]
    fps: u32,
    #[serde(rename = "video.channels")]
    channels: u32,
    has_audio: bool,
}

/// Exports the dataset at `ds` to a LeRobot v3.0 dataset at `out`; `on_episode` is called
/// after each episode (a progress bar).
pub fn export(
    ds: &Dataset,
    out: &Path,
    options: &ExportOptions,
    on_episode: &mut dyn FnMut(),
) -> Result<ExportSummary> {
    if options.fps == 0 {
        return Err(DatasetError::invalid("--fps", "must be at least 1"));
    }
    let image = ds.info().image;
    if options.video == Some(VideoCodec::Av1) && (image.width < 64 || image.height < 64) {
        return Err(DatasetError::invalid(
            "--video av1",
            format!(
                "SVT-AV1 encodes frames of at least 64x64, these are {}x{}: use --video h264",
                image.width, image.height
            ),
        ));
    }
    check_output(out, options.force)?;
    let stage = fsutil::partial_path(out);
    if stage.exists() {
        std::fs::remove_dir_all(&stage).map_err(|e| DatasetError::io(&stage, e))?;
    }
    fsutil::create_dir_all(&stage.join("meta"))?;
    let summary = write_all(ds, &stage, options, on_episode)?;
    install(&stage, out)?;
    Ok(summary)
}

/// Refuses an existing, non-empty `out` unless `force` and it is a LeRobot dataset.
fn check_output(out: &Path, force: bool) -> Result<()> {
    let empty = match std::fs::read_dir(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(DatasetError::io(out, e)),
        Ok(mut entries) => entries.next().is_none(),
    };
    if empty {
        return Ok(());
    }
    if !force {
        return Err(DatasetError::AlreadyExists {
            path: out.to_path_buf(),
        });
    }
    if !out.join(INFO_PATH).is_file() {
        return Err(DatasetError::invalid(
            format!("output directory {}", out.display()),
            "it is not a LeRobot dataset (no meta/info.json); refusing to delete it even with --force",
        ));
    }
    Ok(())
}

/// Moves the finished `stage` to `out`, the old dataset (if any) out of the way first.
fn install(stage: &Path, out: &Path) -> Result<()> {
    if out.exists() {
        let mut old = out.as_os_str().to_owned();
        old.push(".old");
        let old = PathBuf::from(old);
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| DatasetError::io(&old, e))?;
        }
        fsutil::rename(out, &old)?;
        fsutil::rename(stage, out)?;
        std::fs::remove_dir_all(&old).map_err(|e| DatasetError::io(&old, e))
    } else {
        fsutil::rename(stage, out)
    }
}

/// The view names of `ds` as LeRobot camera keys, refused when two would collide.
fn camera_keys(ds: &Dataset) -> Result<Vec<String>> {
    let cameras: Vec<String> = ds
        .info()
        .views
        .iter()
        .map(|v| camera_key(&v.name))
        .collect();
    let mut unique = cameras.clone();
    unique.sort();
    unique.dedup();
    if unique.len() != cameras.len() {
        return Err(DatasetError::invalid(
            ds.root()
                .join(crate::layout::INFO_PATH)
                .display()
                .to_string(),
            format!("view names {cameras:?} do not make distinct LeRobot camera keys"),
        ));
    }
    Ok(cameras)
}

/// One encoder per camera (`videos/CAMERA/chunk-000/file-000.mp4`) when exporting video.
fn open_videos(
    stage: &Path,
    cameras: &[String],
    options: &ExportOptions,
    size: [u32; 2],
) -> Result<Vec<VideoWriter>> {
    let Some(codec) = options.video else {
        return Ok(Vec::new());
    };
    cameras
        .iter()
        .map(|k| {
            let path = stage.join(fill_template(VIDEO_PATH, 0, 0, k)?);
            fsutil::create_dir_all(path.parent().expect("in a chunk directory"))?;
            let log = stage.join(format!("ffmpeg-{k}.log"));
            VideoWriter::start(&path, &log, codec, size, options.fps)
        })
        .collect()
}

/// What the episodes written so far add up to.
#[derive(Default)]
struct Written {
    stats: BTreeMap<String, Moments>,
    episodes: Vec<EpisodeRow>,
    total_frames: i64,
}

/// Where one episode goes and how it is stored.
struct Sink<'a> {
    cameras: &'a [String],
    image_columns: usize,
    schema: &'a std::sync::Arc<arrow::datatypes::Schema>,
    files: DataFiles,
    videos: Vec<VideoWriter>,
    fps: u32,
}

impl Sink<'_> {
    /// Writes episode `rows` (every (phase, view) of one phasebench episode of `split`):
    /// its data-file batch, its frames to the videos, its statistics and its episodes row.
    fn episode(
        &mut self,
        ds: &Dataset,
        split: &str,
        mut rows: Vec<FrameRow>,
        out: &mut Written,
    ) -> Result<()> {
        let meta = ds.info();
        let (width, height) = (meta.image.width, meta.image.height);
        let num_phases = usize::from(meta.num_phases);
        rows.sort_unstable_by_key(|r| (r.phase, r.view));
        let id = rows.first().map_or(0, |r| r.episode_id);
        let shard = || ds.root().join(format!("split {split}, episode {id}"));
        if rows.len() != num_phases * self.cameras.len() {
            return Err(DatasetError::parquet(
                shard(),
                format!(
                    "{} rows, expected {} views x {num_phases} phases",
                    rows.len(),
                    self.cameras.len()
                ),
            ));
        }
        let bytes: u64 = rows.iter().map(|r| r.png.len() as u64).sum();
        let index = i64::try_from(out.episodes.len()).expect("episode count fits i64");
        for r in &rows {
            let rgb = decode_png(&r.png, width, height).map_err(|message| DatasetError::Image {
                location: format!("{} {}", shard().display(), r.key()),
                message,
            })?;
            debug_assert_eq!(rgb.len(), rgb_len(width, height));
            out.stats
                .entry(self.cameras[usize::from(r.view)].clone())
                .or_default()
                .add_image(&rgb);
            if let Some(v) = self.videos.get_mut(usize::from(r.view)) {
                v.push(&rgb)?;
            }
        }
        for phase in 0..num_phases {
            add_scalars(
                &mut out.stats,
                &rows[phase * self.cameras.len()],
                index,
                out.total_frames + i64::try_from(phase).expect("phases fit i64"),
                self.fps,
            );
        }
        let f = self.files.for_episode(bytes)?;
        let batch = episode_batch(
            self.schema,
            &rows,
            self.cameras.len(),
            self.image_columns,
            index,
            out.total_frames,
            self.fps,
        )
        .map_err(|e| DatasetError::parquet(&f.path, e))?;
        f.write(&batch, bytes)?;
        let length = i64::try_from(num_phases).expect("phases fit i64");
        out.episodes.push(EpisodeRow {
            index,
            length,
            from: out.total_frames,
            chunk: f.chunk,
            file: f.file,
            phasebench_id: id,
            split: split.to_string(),
        });
        out.total_frames += length;
        Ok(())
    }
}

/// Adds one frame's scalar features (phase, count and LeRobot's own columns) to `stats`: the
/// frame `r` is frame `index` of the dataset and of episode `episode`.
fn add_scalars(
    stats: &mut BTreeMap<String, Moments>,
    r: &FrameRow,
    episode: i64,
    index: i64,
    fps: u32,
) {
    #[expect(
        clippy::cast_precision_loss,
        reason = "phases and frames far below 2^24"
    )]
    let scalars = [
        (PHASE_FEATURE, f64::from(r.phase)),
        (COUNT_FEATURE, f64::from(r.count)),
        ("timestamp", f64::from(r.phase) / f64::from(fps)),
        ("frame_index", f64::from(r.phase)),
        ("episode_index", episode as f64),
        ("index", index as f64),
        ("task_index", 0.0),
    ];
    for (name, v) in scalars {
        stats.entry(name.to_string()).or_default().add(&[v]);
    }
}

/// The per-frame `int64` features: the phase, the count and LeRobot's own indices.
const INT64_FEATURES: [&str; 6] = [
    PHASE_FEATURE,
    COUNT_FEATURE,
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// The features of `info.json`: every camera (an `image`, or a `video` with its codec), the
/// phase, the count and LeRobot's own columns.
fn features(
    cameras: &[String],
    video: Option<VideoCodec>,
    [height, width]: [u32; 2],
    fps: u32,
) -> BTreeMap<String, Feature> {
    let mut features: BTreeMap<String, Feature> = BTreeMap::new();
    for k in cameras {
        features.insert(
            k.clone(),
            Feature {
                dtype: if video.is_some() { "video" } else { "image" }.to_string(),
                shape: vec![u64::from(height), u64::from(width), 3],
                names: serde_json::Value::from(vec!["height", "width", "channels"]),
                info: video.map(|codec| {
                    serde_json::to_value(VideoInfo {
                        height,
                        width,
                        codec: codec.name(),
                        pix_fmt: "yuv420p",
                        is_depth_map: false,
                        fps,
                        channels: 3,
                        has_audio: false,
                    })
                    .expect("plain data serializes")
                }),
            },
        );
    }
    for name in INT64_FEATURES {
        features.insert(name.to_string(), Feature::scalar("int64"));
    }
    features.insert("timestamp".to_string(), Feature::scalar("float32"));
    features
}

/// Writes the whole export into `stage`: the data files and videos in one pass over the
/// episodes, then the episodes, tasks, stats, source and info tables.
fn write_all(
    ds: &Dataset,
    stage: &Path,
    options: &ExportOptions,
    on_episode: &mut dyn FnMut(),
) -> Result<ExportSummary> {
    let meta = ds.info();
    let size = [meta.image.height, meta.image.width];
    let cameras = camera_keys(ds)?;
    let image_columns: &[String] = if options.video.is_some() {
        &[]
    } else {
        &cameras
    };
    let schema = data_schema(image_columns);
    let mut sink = Sink {
        cameras: &cameras,
        image_columns: image_columns.len(),
        schema: &schema,
        files: DataFiles::new(stage, schema.clone()),
        videos: open_videos(stage, &cameras, options, size)?,
        fps: options.fps,
    };
    let mut out = Written::default();
    let mut splits = BTreeMap::new();
    for split in split_order(ds, &options.splits)? {
        let first = out.episodes.len();
        for rows in ds.episodes(&split)? {
            sink.episode(ds, &split, rows?, &mut out)?;
            on_episode();
        }
        splits.insert(split, format!("{first}:{}", out.episodes.len()));
    }
    let data_files = sink.files.opened;
    sink.files.finish()?;
    for v in sink.videos {
        v.finish()?;
    }
    if out.episodes.is_empty() {
        return Err(DatasetError::invalid(
            ds.root().display().to_string(),
            "the splits exported hold no episode",
        ));
    }
    let task = task_instruction(meta.task);
    let video_keys: &[String] = if options.video.is_some() {
        &cameras
    } else {
        &[]
    };
    write_episodes(stage, &out.episodes, task, video_keys, options.fps)?;
    write_tasks(stage, task)?;
    let episodes_total = out.episodes.len() as u64;
    let info = Info {
        codebase_version: CODEBASE_VERSION.to_string(),
        fps: options.fps,
        features: features(&cameras, options.video, size, options.fps),
        total_episodes: episodes_total,
        total_frames: u64::try_from(out.total_frames).expect("non-negative"),
        total_tasks: 1,
        chunks_size: CHUNKS_SIZE,
        data_files_size_in_mb: DATA_FILE_SIZE_MB,
        video_files_size_in_mb: 200,
        data_path: DATA_PATH.to_string(),
        video_path: options.video.map(|_| VIDEO_PATH.to_string()),
        robot_type: Some(format!("phasebench-{}", meta.task)),
        splits: splits.clone(),
        extra: BTreeMap::new(),
    };
    let stats_json: BTreeMap<&String, FeatureStats> = out
        .stats
        .iter()
        .map(|(k, m)| {
            let image = cameras.contains(k);
            (
                k,
                m.to_stats(image, episodes_total * u64::from(meta.num_phases)),
            )
        })
        .collect();
    fsutil::write_json_atomic(&stage.join(STATS_PATH), &stats_json)?;
    let source = ExportSource {
        dataset: format!("{} {}", meta.name, meta.version),
        dataset_sha256: ds.manifest().content_sha256(),
        task: meta.task,
        num_phases: meta.num_phases,
        cameras: cameras.clone(),
        robot_camera: meta
            .views
            .iter()
            .find(|v| v.is_robot_view)
            .map(|v| camera_key(&v.name)),
        phasebench_version: env!("CARGO_PKG_VERSION").to_string(),
    };
    fsutil::write_json_atomic(&stage.join(SOURCE_PATH), &source)?;
    fsutil::write_json_atomic(&stage.join(INFO_PATH), &info)?;
    Ok(ExportSummary {
        episodes: episodes_total,
        frames: info.total_frames,
        cameras,
        data_files,
        splits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_names_become_camera_keys_and_tasks_an_instruction() {
        assert_eq!(
            camera_key("robot_head"),
            format!("{CAMERA_PREFIX}robot_head")
        );
        assert!(!task_instruction(Task::Counting).is_empty());
        assert_ne!(
            task_instruction(Task::Counting),
            task_instruction(Task::Pouring)
        );
    }

    #[test]
    fn features_say_image_or_video_and_the_scalars_lerobot_needs() {
        let cams = vec![camera_key("side_0")];
        let f = features(&cams, None, [48, 64], 1);
        assert_eq!(f[&cams[0]].dtype, "image");
        assert_eq!(f[&cams[0]].shape, [48, 64, 3]);
        assert!(f[&cams[0]].info.is_none());
        for k in INT64_FEATURES {
            assert_eq!(f[k].dtype, "int64", "{k}");
        }
        assert_eq!(f["timestamp"].dtype, "float32");
        let f = features(&cams, Some(VideoCodec::H264), [48, 64], 10);
        assert_eq!(f[&cams[0]].dtype, "video");
        let info = f[&cams[0]].info.as_ref().unwrap();
        assert_eq!(info["video.fps"], 10);
        assert_eq!(info["video.height"], 48);
    }

    #[test]
    fn an_existing_output_is_kept_unless_forced_and_only_a_lerobot_dataset_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        check_output(&out, false).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = check_output(&out, false).unwrap_err().to_string();
        assert!(e.contains("out"), "{e}");
        assert!(
            check_output(&out, true).is_err(),
            "not a LeRobot dataset: never replaced"
        );
        std::fs::create_dir_all(out.join("meta")).unwrap();
        std::fs::write(out.join(INFO_PATH), "{}").unwrap();
        check_output(&out, true).unwrap();
        assert!(out.join("notes.txt").exists(), "checking removes nothing");
    }
}
