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

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BinaryBuilder, Float32Array, Float64Array, Int64Array, ListBuilder, RecordBatch,
    StringArray, StringBuilder, StructArray,
};
use arrow::datatypes::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde::Serialize;

use super::{
    CAMERA_PREFIX, CHUNKS_SIZE, CODEBASE_VERSION, COUNT_FEATURE, DATA_FILE_SIZE_MB, DATA_PATH,
    EPISODES_DIR, ExportSource, Feature, INFO_PATH, Info, PHASE_FEATURE, SOURCE_PATH, STATS_PATH,
    TASKS_PATH, VIDEO_PATH, fill_template,
};
use crate::error::{DatasetError, Result};
use crate::frame::FrameRow;
use crate::fsutil;
use crate::image::{decode_png, rgb_len};
use crate::info::Task;
use crate::reader::Dataset;

use super::video::{VideoCodec, VideoWriter};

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

/// Exact per-feature sums for `stats.json`.
#[derive(Default)]
struct Moments {
    count: u64,
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
}

impl Moments {
    fn add(&mut self, values: &[f64]) {
        if self.sum.is_empty() {
            self.min = vec![f64::INFINITY; values.len()];
            self.max = vec![f64::NEG_INFINITY; values.len()];
            self.sum = vec![0.0; values.len()];
            self.sum_sq = vec![0.0; values.len()];
        }
        self.count += 1;
        for (i, &v) in values.iter().enumerate() {
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
        }
    }

    /// Adds a channel-summed image: `sums`/`sums_sq` per channel over `pixels` pixels, its
    /// channel minima and maxima, all scaled to `[0, 1]`.
    fn add_image(&mut self, rgb: &[u8]) {
        let mut lo = [255u8; 3];
        let mut hi = [0u8; 3];
        let mut sum = [0u64; 3];
        let mut sum_sq = [0u64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                lo[c] = lo[c].min(px[c]);
                hi[c] = hi[c].max(px[c]);
                sum[c] += u64::from(px[c]);
                sum_sq[c] += u64::from(px[c]) * u64::from(px[c]);
            }
        }
        if self.sum.is_empty() {
            self.min = vec![1.0; 3];
            self.max = vec![0.0; 3];
            self.sum = vec![0.0; 3];
            self.sum_sq = vec![0.0; 3];
        }
        #[expect(clippy::cast_precision_loss, reason = "pixel sums far below 2^52")]
        for c in 0..3 {
            self.min[c] = self.min[c].min(f64::from(lo[c]) / 255.0);
            self.max[c] = self.max[c].max(f64::from(hi[c]) / 255.0);
            self.sum[c] += sum[c] as f64 / 255.0;
            self.sum_sq[c] += sum_sq[c] as f64 / (255.0 * 255.0);
        }
        self.count += (rgb.len() / 3) as u64;
    }

    /// `{min, max, mean, std, count}`; an image's per-channel values nested `[3][1][1]` as
    /// LeRobot stores them, its count the number of images.
    #[expect(clippy::cast_precision_loss, reason = "counts far below 2^52")]
    fn to_stats(&self, image: bool, images: u64) -> FeatureStats {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| {
            if image {
                Channels::Image(v.iter().map(|&x| [[x]]).collect())
            } else {
                Channels::Scalar(v.to_vec())
            }
        };
        FeatureStats {
            min: shape(&self.min),
            max: shape(&self.max),
            mean: shape(&mean),
            std: shape(&std),
            count: [if image { images } else { self.count }],
        }
    }
}

/// One feature's entry in `meta/stats.json`.
#[derive(Debug, Serialize)]
struct FeatureStats {
    min: Channels,
    max: Channels,
    mean: Channels,
    std: Channels,
    count: [u64; 1],
}

/// Per-channel values: a camera's nested `[3][1][1]` (LeRobot broadcasts them over the
/// image), a scalar feature's flat.
#[derive(Debug, Serialize)]
#[serde(untagged)]
enum Channels {
    Image(Vec<[[f64; 1]; 1]>),
    Scalar(Vec<f64>),
}

/// The `huggingface` schema metadata of a data file: which columns Hugging Face `datasets`
/// decodes as images, and the others' value types.
#[derive(Debug, Serialize)]
struct HfMetadata {
    info: HfInfo,
}

#[derive(Debug, Serialize)]
struct HfInfo {
    features: BTreeMap<String, HfFeature>,
}

#[derive(Debug, Serialize)]
#[serde(tag = "_type")]
enum HfFeature {
    Image,
    Value { dtype: &'static str },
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

/// The data files' Arrow schema: the cameras, then phase, count and LeRobot's own columns;
/// schema metadata tells Hugging Face `datasets` which columns are images.
fn data_schema(cameras: &[String]) -> Arc<Schema> {
    let mut fields: Vec<Field> = cameras
        .iter()
        .map(|k| Field::new(k, DataType::Struct(image_fields()), true))
        .collect();
    let mut hf = BTreeMap::new();
    for k in cameras {
        hf.insert(k.clone(), HfFeature::Image);
    }
    for (name, dtype) in [
        (PHASE_FEATURE, DataType::Int64),
        (COUNT_FEATURE, DataType::Int64),
        ("timestamp", DataType::Float32),
        ("frame_index", DataType::Int64),
        ("episode_index", DataType::Int64),
        ("index", DataType::Int64),
        ("task_index", DataType::Int64),
    ] {
        let value = if dtype == DataType::Float32 {
            "float32"
        } else {
            "int64"
        };
        hf.insert(name.to_string(), HfFeature::Value { dtype: value });
        fields.push(Field::new(name, dtype, false));
    }
    let meta = serde_json::to_string(&HfMetadata {
        info: HfInfo { features: hf },
    })
    .expect("plain data serializes");
    Arc::new(Schema::new(fields).with_metadata([("huggingface".to_string(), meta)].into()))
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn writer_props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid zstd level"),
        ))
        .set_created_by(format!(
            "phasebench {} (LeRobot {CODEBASE_VERSION} export, parquet-rs)",
            env!("CARGO_PKG_VERSION")
        ))
        .build()
}

/// One open data file.
struct DataFile {
    path: PathBuf,
    writer: ArrowWriter<File>,
    bytes: u64,
    chunk: u64,
    file: u64,
}

/// One row of the episodes table.
struct EpisodeRow {
    index: i64,
    length: i64,
    from: i64,
    chunk: u64,
    file: u64,
    phasebench_id: u64,
    split: String,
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

#[expect(
    clippy::too_many_lines,
    reason = "one pass over the episodes that writes the data files and gathers every table"
)]
fn write_all(
    ds: &Dataset,
    stage: &Path,
    options: &ExportOptions,
    on_episode: &mut dyn FnMut(),
) -> Result<ExportSummary> {
    let meta = ds.info();
    let cameras: Vec<String> = meta.views.iter().map(|v| camera_key(&v.name)).collect();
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
    let image_columns: &[String] = if options.video.is_some() {
        &[]
    } else {
        &cameras
    };
    let schema = data_schema(image_columns);
    let mut videos: Vec<VideoWriter> = match options.video {
        None => Vec::new(),
        Some(codec) => cameras
            .iter()
            .map(|k| {
                let rel = fill_template(VIDEO_PATH, 0, 0, k)?;
                let path = stage.join(&rel);
                fsutil::create_dir_all(path.parent().expect("in a chunk directory"))?;
                let log = stage.join(format!("ffmpeg-{k}.log"));
                VideoWriter::start(
                    &path,
                    &log,
                    codec,
                    [meta.image.height, meta.image.width],
                    options.fps,
                )
            })
            .collect::<Result<_>>()?,
    };
    let (width, height) = (meta.image.width, meta.image.height);
    let num_phases = usize::from(meta.num_phases);
    let mut stats: BTreeMap<String, Moments> = BTreeMap::new();
    let mut episodes: Vec<EpisodeRow> = Vec::new();
    let mut splits = BTreeMap::new();
    let mut current: Option<DataFile> = None;
    let (mut next_chunk, mut next_file, mut data_files) = (0u64, 0u64, 0u64);
    let mut total_frames: i64 = 0;
    for split in split_order(ds, &options.splits)? {
        let first = episodes.len();
        for rows in ds.episodes(&split)? {
            let mut rows = rows?;
            rows.sort_unstable_by_key(|r| (r.phase, r.view));
            let id = rows.first().map_or(0, |r| r.episode_id);
            let shard = || ds.root().join(format!("split {split}, episode {id}"));
            if rows.len() != num_phases * cameras.len() {
                return Err(DatasetError::parquet(
                    shard(),
                    format!(
                        "{} rows, expected {} views x {num_phases} phases",
                        rows.len(),
                        cameras.len()
                    ),
                ));
            }
            let bytes: u64 = rows.iter().map(|r| r.png.len() as u64).sum();
            if current
                .as_ref()
                .is_some_and(|f| f.bytes > 0 && f.bytes + bytes > DATA_FILE_SIZE_MB << 20)
            {
                close(current.take().expect("checked"))?;
            }
            if current.is_none() {
                let rel = fill_template(DATA_PATH, next_chunk, next_file, "")?;
                let path = stage.join(&rel);
                fsutil::create_dir_all(path.parent().expect("a file in a chunk directory"))?;
                let file = File::create(&path).map_err(|e| DatasetError::io(&path, e))?;
                let writer = ArrowWriter::try_new(file, schema.clone(), Some(writer_props()))
                    .map_err(|e| DatasetError::parquet(&path, e))?;
                current = Some(DataFile {
                    path,
                    writer,
                    bytes: 0,
                    chunk: next_chunk,
                    file: next_file,
                });
                data_files += 1;
                next_file += 1;
                if next_file == CHUNKS_SIZE {
                    (next_chunk, next_file) = (next_chunk + 1, 0);
                }
            }
            let f = current.as_mut().expect("opened above");
            let index = i64::try_from(episodes.len()).expect("episode count fits i64");
            for r in &rows {
                let rgb =
                    decode_png(&r.png, width, height).map_err(|message| DatasetError::Image {
                        location: format!("{} {}", shard().display(), r.key()),
                        message,
                    })?;
                debug_assert_eq!(rgb.len(), rgb_len(width, height));
                stats
                    .entry(cameras[usize::from(r.view)].clone())
                    .or_default()
                    .add_image(&rgb);
                if let Some(v) = videos.get_mut(usize::from(r.view)) {
                    v.push(&rgb)?;
                }
            }
            let batch = episode_batch(
                &schema,
                &rows,
                cameras.len(),
                image_columns.len(),
                index,
                total_frames,
                options.fps,
            )
            .map_err(|e| DatasetError::parquet(&f.path, e))?;
            for phase in 0..num_phases {
                let r = &rows[phase * cameras.len()];
                #[expect(
                    clippy::cast_precision_loss,
                    reason = "phases and frames far below 2^24"
                )]
                let scalars = [
                    (PHASE_FEATURE, f64::from(r.phase)),
                    (COUNT_FEATURE, f64::from(r.count)),
                    ("timestamp", f64::from(r.phase) / f64::from(options.fps)),
                    ("frame_index", f64::from(r.phase)),
                    ("episode_index", index as f64),
                    (
                        "index",
                        (total_frames + i64::try_from(phase).expect("phases fit i64")) as f64,
                    ),
                    ("task_index", 0.0),
                ];
                for (name, v) in scalars {
                    stats.entry(name.to_string()).or_default().add(&[v]);
                }
            }
            f.writer
                .write(&batch)
                .and_then(|()| f.writer.flush())
                .map_err(|e| DatasetError::parquet(&f.path, e))?;
            f.bytes += bytes;
            let length = i64::try_from(num_phases).expect("phases fit i64");
            episodes.push(EpisodeRow {
                index,
                length,
                from: total_frames,
                chunk: f.chunk,
                file: f.file,
                phasebench_id: id,
                split: split.clone(),
            });
            total_frames += length;
            on_episode();
        }
        splits.insert(split, format!("{first}:{}", episodes.len()));
    }
    if let Some(f) = current.take() {
        close(f)?;
    }
    for v in videos {
        v.finish()?;
    }
    if episodes.is_empty() {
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
    write_episodes(stage, &episodes, task, video_keys, options.fps)?;
    write_tasks(stage, task)?;
    let mut features: BTreeMap<String, Feature> = BTreeMap::new();
    for k in &cameras {
        features.insert(
            k.clone(),
            Feature {
                dtype: if options.video.is_some() {
                    "video"
                } else {
                    "image"
                }
                .to_string(),
                shape: vec![u64::from(height), u64::from(width), 3],
                names: serde_json::Value::from(vec!["height", "width", "channels"]),
                info: options.video.map(|codec| {
                    serde_json::to_value(VideoInfo {
                        height,
                        width,
                        codec: codec.name(),
                        pix_fmt: "yuv420p",
                        is_depth_map: false,
                        fps: options.fps,
                        channels: 3,
                        has_audio: false,
                    })
                    .expect("plain data serializes")
                }),
            },
        );
    }
    for name in [
        PHASE_FEATURE,
        COUNT_FEATURE,
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ] {
        features.insert(name.to_string(), Feature::scalar("int64"));
    }
    features.insert("timestamp".to_string(), Feature::scalar("float32"));
    let episodes_total = episodes.len() as u64;
    let info = Info {
        codebase_version: CODEBASE_VERSION.to_string(),
        fps: options.fps,
        features,
        total_episodes: episodes_total,
        total_frames: u64::try_from(total_frames).expect("non-negative"),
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
    let stats_json: BTreeMap<&String, FeatureStats> = stats
        .iter()
        .map(|(k, m)| {
            let image = cameras.contains(k);
            (
                k,
                m.to_stats(image, episodes_total * meta.num_phases as u64),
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

fn close(f: DataFile) -> Result<()> {
    f.writer
        .close()
        .map(|_| ())
        .map_err(|e| DatasetError::parquet(&f.path, e))
}

/// The record batch of one episode: `rows` sorted by (phase, view), `views` per phase.
fn episode_batch(
    schema: &Arc<Schema>,
    rows: &[FrameRow],
    views: usize,
    image_views: usize,
    episode_index: i64,
    first_index: i64,
    fps: u32,
) -> std::result::Result<RecordBatch, arrow::error::ArrowError> {
    let phases: Vec<&FrameRow> = rows.iter().step_by(views).collect();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for view in 0..image_views {
        let mut bytes = BinaryBuilder::new();
        for phase in 0..phases.len() {
            bytes.append_value(&rows[phase * views + view].png);
        }
        let paths = StringArray::new_null(phases.len());
        columns.push(Arc::new(StructArray::new(
            image_fields(),
            vec![Arc::new(bytes.finish()), Arc::new(paths)],
            None,
        )));
    }
    let int = |f: &dyn Fn(usize, &FrameRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            phases.iter().enumerate().map(|(i, r)| f(i, r)),
        ))
    };
    columns.push(int(&|_, r| i64::from(r.phase)));
    columns.push(int(&|_, r| i64::from(r.count)));
    columns.push(Arc::new(Float32Array::from_iter_values(
        #[expect(clippy::cast_precision_loss, reason = "phases far below 2^24")]
        phases.iter().map(|r| f32::from(r.phase) / fps as f32),
    )));
    columns.push(int(&|_, r| i64::from(r.phase)));
    columns.push(int(&|_, _| episode_index));
    #[expect(clippy::cast_possible_wrap, reason = "phase counts far below 2^63")]
    columns.push(int(&|i, _| first_index + i as i64));
    columns.push(int(&|_, _| 0));
    RecordBatch::try_new(schema.clone(), columns)
}

/// `meta/episodes/chunk-000/file-000.parquet`; with video cameras each episode's time range in
/// their one file.
fn write_episodes(
    stage: &Path,
    episodes: &[EpisodeRow],
    task: &str,
    video_keys: &[String],
    fps: u32,
) -> Result<()> {
    let path = stage.join(format!("{EPISODES_DIR}/chunk-000/file-000.parquet"));
    fsutil::create_dir_all(path.parent().expect("in a chunk directory"))?;
    let int = |f: &dyn Fn(&EpisodeRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(episodes.iter().map(f)))
    };
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for _ in episodes {
        tasks.values().append_value(task);
        tasks.append(true);
    }
    let to_i64 = |v: u64| i64::try_from(v).expect("ids and indices fit i64");
    let mut columns: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", int(&|e| e.index)),
        ("tasks", Arc::new(tasks.finish())),
        ("length", int(&|e| e.length)),
        ("data/chunk_index", int(&|e| to_i64(e.chunk))),
        ("data/file_index", int(&|e| to_i64(e.file))),
        ("dataset_from_index", int(&|e| e.from)),
        ("dataset_to_index", int(&|e| e.from + e.length)),
        ("meta/episodes/chunk_index", int(&|_| 0)),
        ("meta/episodes/file_index", int(&|_| 0)),
        ("phasebench/episode_id", int(&|e| to_i64(e.phasebench_id))),
        (
            "phasebench/split",
            Arc::new(StringArray::from_iter_values(
                episodes.iter().map(|e| e.split.as_str()),
            )),
        ),
    ];
    let names: Vec<[String; 4]> = video_keys
        .iter()
        .map(|k| {
            [
                "chunk_index",
                "file_index",
                "from_timestamp",
                "to_timestamp",
            ]
            .map(|f| format!("videos/{k}/{f}"))
        })
        .collect();
    #[expect(clippy::cast_precision_loss, reason = "frame indices far below 2^52")]
    let seconds = |frame: i64| frame as f64 / f64::from(fps);
    for [chunk, file, from, to] in &names {
        columns.push((chunk, int(&|_| 0)));
        columns.push((file, int(&|_| 0)));
        columns.push((
            from,
            Arc::new(Float64Array::from_iter_values(
                episodes.iter().map(|e| seconds(e.from)),
            )),
        ));
        columns.push((
            to,
            Arc::new(Float64Array::from_iter_values(
                episodes.iter().map(|e| seconds(e.from + e.length)),
            )),
        ));
    }
    write_table(&path, columns, None)
}

/// `meta/tasks.parquet`: one task, with pandas metadata that makes `task` the index as LeRobot
/// reads it (`pd.read_parquet(...).loc[task]`).
fn write_tasks(stage: &Path, task: &str) -> Result<()> {
    let pandas = serde_json::to_string(&PandasMetadata::task_index(env!("CARGO_PKG_VERSION")))
        .expect("plain data serializes");
    write_table(
        &stage.join(TASKS_PATH),
        vec![
            (
                "task_index",
                Arc::new(Int64Array::from(vec![0i64])) as ArrayRef,
            ),
            ("task", Arc::new(StringArray::from(vec![task]))),
        ],
        Some(("pandas", pandas)),
    )
}

/// The `pandas` schema metadata pyarrow writes for a frame indexed by its `task` column.
#[derive(Debug, Serialize)]
struct PandasMetadata {
    index_columns: [&'static str; 1],
    column_indexes: [PandasColumn; 1],
    columns: [PandasColumn; 2],
    creator: PandasCreator,
    pandas_version: &'static str,
}

#[derive(Debug, Serialize)]
struct PandasColumn {
    name: Option<&'static str>,
    field_name: Option<&'static str>,
    pandas_type: &'static str,
    numpy_type: &'static str,
    metadata: Option<BTreeMap<&'static str, &'static str>>,
}

#[derive(Debug, Serialize)]
struct PandasCreator {
    library: &'static str,
    version: &'static str,
}

impl PandasMetadata {
    /// `task_index` (int64) and `task` (string, the index).
    fn task_index(version: &'static str) -> Self {
        let column = |name, pandas_type, numpy_type| PandasColumn {
            name: Some(name),
            field_name: Some(name),
            pandas_type,
            numpy_type,
            metadata: None,
        };
        Self {
            index_columns: ["task"],
            column_indexes: [PandasColumn {
                name: None,
                field_name: None,
                pandas_type: "unicode",
                numpy_type: "object",
                metadata: Some([("encoding", "UTF-8")].into()),
            }],
            columns: [
                column("task_index", "int64", "int64"),
                column("task", "unicode", "object"),
            ],
            creator: PandasCreator {
                library: "phasebench",
                version,
            },
            pandas_version: "2.2.3",
        }
    }
}

fn write_table(
    path: &Path,
    columns: Vec<(&str, ArrayRef)>,
    metadata: Option<(&str, String)>,
) -> Result<()> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, a)| Field::new(*name, a.data_type().clone(), false))
        .collect();
    let mut schema = Schema::new(fields);
    if let Some((k, v)) = metadata {
        schema = schema.with_metadata([(k.to_string(), v)].into());
    }
    let batch = RecordBatch::try_new(
        Arc::new(schema),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .map_err(|e| DatasetError::parquet(path, e))?;
    let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(writer_props()))
        .map_err(|e| DatasetError::parquet(path, e))?;
    writer
        .write(&batch)
        .and_then(|()| writer.close().map(|_| ()))
        .map_err(|e| DatasetError::parquet(path, e))
}
