//! Reading the cameras of a LeRobot v3.0 dataset, for embedders to score (`eval offline --data
//! lerobot:DIR`, `progress`) and to train on (`train --data lerobot:DIR`).
//!
//! Every frame of the episodes asked for as a [`DecodedSplit`] whose keys are
//! `(episode_index, view, frame_index)`, `view` the camera's position in the cameras read: the
//! frame order is the progress. A camera of dtype `image` is decoded from the data files' PNG
//! or JPEG bytes; one of dtype `video` by the system's `ffmpeg` (`ffmpeg` must be on `PATH`;
//! it reads every codec LeRobot writes: AV1, H.264, HEVC), each episode the time range the
//! episodes table gives it, one frame at a time (one full-size frame in memory), resized as it
//! comes and kept in the frame cache ([`super::frame_cache`]): a video is decoded once per
//! resolution, not once per command.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{DataType, Float64Type, Int64Type};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use rayon::prelude::*;

use super::frame_cache::{EntryKey, FrameCache};
use super::splits::{SplitRule, episodes_of};
use super::{COUNT_FEATURE, EPISODES_DIR, ExportSource, INFO_PATH, Info, SOURCE_PATH, TASKS_PATH};
use crate::error::{DatasetError, Result};
use crate::frame::FrameKey;
use crate::image::rgb_len;
use crate::manifest::Manifest;
use crate::reader::DecodedSplit;

/// What to load.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImportOptions {
    /// The camera features (`observation.images.<name>`, or just `<name>`), read as views
    /// 0, 1, ... in this order. Empty: [`load`] reads the only camera, or a phasebench
    /// export's robot camera (`meta/phasebench.json`); [`load_cameras`] every camera.
    pub cameras: Vec<String>,
    /// A split ([`super::splits`]: the dataset's own where it names train and val, else the
    /// seeded rule); `None`: every episode.
    pub split: Option<String>,
    /// The seed of the seeded split rule.
    pub split_seed: u64,
    /// Center-crop to a square and resize to this side (an embedder trained at 64 px).
    pub resize: Option<u32>,
}

/// Cameras of a LeRobot dataset, decoded.
#[derive(Debug, Clone)]
pub struct Imported {
    /// `meta/info.json`.
    pub info: Info,
    /// The camera features read, in view order.
    pub cameras: Vec<String>,
    /// How the split was chosen (with a split).
    pub split_rule: Option<SplitRule>,
    /// Every frame: keys `(episode_index, view, frame_index)`, sorted; counts from the `count`
    /// feature where the dataset has one (a phasebench export), else 0; view 0 marked as the
    /// robot's.
    pub frames: DecodedSplit,
    /// `[N]` each frame's global `index` column, in the order of `frames.keys`.
    pub index: Vec<i64>,
    /// Episode index -> its (first) task.
    pub tasks: BTreeMap<u64, String>,
    /// The digest of every file of the dataset (as a phasebench manifest computes it).
    pub dataset_sha256: String,
}

fn invalid(root: &Path, rel: &str, message: impl Into<String>) -> DatasetError {
    DatasetError::invalid(root.join(rel).display().to_string(), message)
}

/// The parquet files under `root/dir` (`chunk-*/file-*.parquet`), sorted.
fn parquet_files(root: &Path, dir: &str) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let base = root.join(dir);
    let chunks = std::fs::read_dir(&base).map_err(|e| DatasetError::io(&base, e))?;
    for chunk in chunks {
        let chunk = chunk.map_err(|e| DatasetError::io(&base, e))?.path();
        if !chunk.is_dir() {
            continue;
        }
        for file in std::fs::read_dir(&chunk).map_err(|e| DatasetError::io(&chunk, e))? {
            let file = file.map_err(|e| DatasetError::io(&chunk, e))?.path();
            if file.extension().is_some_and(|e| e == "parquet") {
                out.push(file);
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(invalid(root, dir, "holds no chunk-*/file-*.parquet"));
    }
    Ok(out)
}

/// Reads the columns `names` of `path` that it has (all batches).
fn read_columns(path: &Path, names: &[&str]) -> Result<Vec<RecordBatch>> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| DatasetError::parquet(path, e))?;
    // By root field (names hold dots, which a column path would split).
    let roots: Vec<usize> = builder
        .schema()
        .fields()
        .iter()
        .enumerate()
        .filter(|(_, f)| names.contains(&f.name().as_str()))
        .map(|(i, _)| i)
        .collect();
    let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
    let reader = builder
        .with_projection(mask)
        .with_batch_size(1024)
        .build()
        .map_err(|e| DatasetError::parquet(path, e))?;
    reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| DatasetError::parquet(path, e))
}

/// An integer column as i64 (LeRobot writes int64; other writers int32).
fn ints(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<i64>> {
    let col = batch
        .column_by_name(name)
        .ok_or_else(|| DatasetError::parquet(path, format!("no column {name:?}")))?;
    let col = arrow::compute::cast(col, &DataType::Int64)
        .map_err(|e| DatasetError::parquet(path, format!("column {name:?}: {e}")))?;
    let col = col.as_primitive::<Int64Type>();
    if col.null_count() > 0 {
        return Err(DatasetError::parquet(
            path,
            format!("column {name:?} has nulls"),
        ));
    }
    Ok(col.values().to_vec())
}

fn floats(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<f64>> {
    let col = batch
        .column_by_name(name)
        .ok_or_else(|| DatasetError::parquet(path, format!("no column {name:?}")))?;
    let col = arrow::compute::cast(col, &DataType::Float64)
        .map_err(|e| DatasetError::parquet(path, format!("column {name:?}: {e}")))?;
    Ok(col.as_primitive::<Float64Type>().values().to_vec())
}

/// Episode index -> task, from `meta/tasks.parquet` and the episodes table.
struct EpisodeMeta {
    length: u64,
    task: String,
    /// For video cameras: (file, from, to) seconds.
    video: Option<(PathBuf, f64, f64)>,
}

fn read_tasks(root: &Path) -> Result<BTreeMap<i64, String>> {
    let path = root.join(TASKS_PATH);
    let mut out = BTreeMap::new();
    for b in read_columns(&path, &["task_index", "task", "__index_level_0__"])? {
        let index = ints(&b, "task_index", &path)?;
        let text = b
            .column_by_name("task")
            .or_else(|| b.column_by_name("__index_level_0__"))
            .ok_or_else(|| DatasetError::parquet(&path, "no task column"))?;
        let text = arrow::compute::cast(text, &DataType::Utf8)
            .map_err(|e| DatasetError::parquet(&path, e))?;
        let text = text.as_string::<i32>();
        for (i, t) in index.iter().zip(text.iter()) {
            out.insert(*i, t.unwrap_or_default().to_string());
        }
    }
    Ok(out)
}

fn read_episodes(root: &Path, info: &Info, camera: &str) -> Result<BTreeMap<u64, EpisodeMeta>> {
    let video = info.features[camera].dtype == "video";
    let (vchunk, vfile, vfrom, vto) = (
        format!("videos/{camera}/chunk_index"),
        format!("videos/{camera}/file_index"),
        format!("videos/{camera}/from_timestamp"),
        format!("videos/{camera}/to_timestamp"),
    );
    let mut names = vec!["episode_index", "length", "tasks"];
    if video {
        names.extend([
            vchunk.as_str(),
            vfile.as_str(),
            vfrom.as_str(),
            vto.as_str(),
        ]);
    }
    let mut out = BTreeMap::new();
    for path in parquet_files(root, EPISODES_DIR)? {
        for b in read_columns(&path, &names)? {
            let index = ints(&b, "episode_index", &path)?;
            let length = ints(&b, "length", &path)?;
            let tasks = b
                .column_by_name("tasks")
                .ok_or_else(|| DatasetError::parquet(&path, "no column \"tasks\""))?;
            let tasks = tasks.as_list_opt::<i32>().ok_or_else(|| {
                DatasetError::parquet(&path, "column \"tasks\" is not a list of strings")
            })?;
            let videos = if video {
                let template = info.video_path.as_deref().ok_or_else(|| {
                    invalid(
                        root,
                        INFO_PATH,
                        format!("{camera} is a video but video_path is null"),
                    )
                })?;
                let (c, f) = (ints(&b, &vchunk, &path)?, ints(&b, &vfile, &path)?);
                let (from, to) = (floats(&b, &vfrom, &path)?, floats(&b, &vto, &path)?);
                let mut v = Vec::new();
                for i in 0..b.num_rows() {
                    let (c, f) = (c[i].max(0).cast_unsigned(), f[i].max(0).cast_unsigned());
                    let rel = super::fill_template(template, c, f, camera)?;
                    v.push(Some((root.join(rel), from[i], to[i])));
                }
                v
            } else {
                vec![None; b.num_rows()]
            };
            for i in 0..b.num_rows() {
                let first = tasks
                    .value(i)
                    .as_string_opt::<i32>()
                    .and_then(|s| s.iter().flatten().next().map(str::to_string))
                    .unwrap_or_default();
                let e = u64::try_from(index[i])
                    .map_err(|_| DatasetError::parquet(&path, "negative episode_index"))?;
                let length = u64::try_from(length[i])
                    .map_err(|_| DatasetError::parquet(&path, "negative length"))?;
                out.insert(
                    e,
                    EpisodeMeta {
                        length,
                        task: first,
                        video: videos[i].clone(),
                    },
                );
            }
        }
    }
    Ok(out)
}

/// The camera feature `wanted` names (with or without the `observation.images.` prefix).
fn named_camera(root: &Path, info: &Info, wanted: &str) -> Result<String> {
    let cameras = info.cameras();
    let full = format!("{}{wanted}", super::CAMERA_PREFIX);
    [wanted, full.as_str()]
        .into_iter()
        .find(|k| cameras.contains(k))
        .map(str::to_string)
        .ok_or_else(|| {
            invalid(
                root,
                INFO_PATH,
                format!("no camera {wanted:?} (cameras: {})", cameras.join(", ")),
            )
        })
}

/// The one camera to read when none is named: the only one, or a phasebench export's robot
/// view.
fn default_camera(root: &Path, info: &Info) -> Result<String> {
    let cameras = info.cameras();
    match cameras.as_slice() {
        [] => Err(invalid(
            root,
            INFO_PATH,
            "no feature of dtype image or video",
        )),
        [one] => Ok((*one).to_string()),
        many => {
            let source = root.join(SOURCE_PATH);
            let robot = match std::fs::read_to_string(&source) {
                Ok(text) => serde_json::from_str::<ExportSource>(&text)
                    .map_err(|e| DatasetError::json(&source, e))?
                    .robot_camera
                    .filter(|k| many.contains(&k.as_str())),
                Err(_) => None,
            };
            robot.ok_or_else(|| {
                invalid(
                    root,
                    INFO_PATH,
                    format!(
                        "{} cameras: name one with --camera ({})",
                        many.len(),
                        many.join(", ")
                    ),
                )
            })
        }
    }
}

/// The data files' rows of `episodes`: keys, counts, global index, encoded images (dtype
/// `image`) and each episode's task.
#[derive(Default)]
struct Rows {
    keys: Vec<FrameKey>,
    counts: Vec<u32>,
    global: Vec<i64>,
    encoded: Vec<Vec<u8>>,
    tasks: BTreeMap<u64, String>,
}

/// The camera column of a data file's batch as its `bytes` field (dtype `image`).
fn image_bytes(b: &RecordBatch, camera: &str, path: &Path) -> Result<arrow::array::BinaryArray> {
    let col = b
        .column_by_name(camera)
        .ok_or_else(|| DatasetError::parquet(path, format!("no column {camera:?}")))?;
    let st = col.as_struct_opt().ok_or_else(|| {
        DatasetError::parquet(
            path,
            format!("{camera}: not an Image struct {{bytes, path}}"),
        )
    })?;
    st.column_by_name("bytes")
        .and_then(|c| c.as_binary_opt::<i32>())
        .cloned()
        .ok_or_else(|| DatasetError::parquet(path, format!("{camera}: no binary bytes field")))
}

fn read_rows(
    root: &Path,
    camera: &str,
    image: bool,
    episodes: &BTreeMap<u64, EpisodeMeta>,
    task_names: &BTreeMap<i64, String>,
) -> Result<Rows> {
    let mut r = Rows::default();
    for path in parquet_files(root, "data")? {
        let mut cols = vec![
            "episode_index",
            "frame_index",
            "task_index",
            "index",
            COUNT_FEATURE,
        ];
        if image {
            cols.push(camera);
        }
        for b in read_columns(&path, &cols)? {
            let ep = ints(&b, "episode_index", &path)?;
            let frame = ints(&b, "frame_index", &path)?;
            let task = ints(&b, "task_index", &path)?;
            let index = ints(&b, "index", &path)?;
            let count = if b.column_by_name(COUNT_FEATURE).is_some() {
                ints(&b, COUNT_FEATURE, &path)?
            } else {
                vec![0; b.num_rows()]
            };
            let images = image.then(|| image_bytes(&b, camera, &path)).transpose()?;
            for i in 0..b.num_rows() {
                let (Ok(e), Ok(f)) = (u64::try_from(ep[i]), u16::try_from(frame[i])) else {
                    return Err(DatasetError::parquet(
                        &path,
                        format!(
                            "row {i}: episode_index {} / frame_index {} out of range",
                            ep[i], frame[i]
                        ),
                    ));
                };
                if !episodes.contains_key(&e) {
                    continue;
                }
                r.keys.push(FrameKey {
                    episode: e,
                    view: 0,
                    phase: f,
                });
                r.counts
                    .push(u32::try_from(count[i].max(0)).unwrap_or(u32::MAX));
                r.global.push(index[i]);
                if let Some(images) = &images {
                    if images.is_null(i) {
                        return Err(DatasetError::parquet(
                            &path,
                            format!(
                                "{camera}: episode {e} frame {f} has no bytes (images stored as separate files are not read)"
                            ),
                        ));
                    }
                    r.encoded.push(images.value(i).to_vec());
                }
                r.tasks
                    .entry(e)
                    .or_insert_with(|| task_names.get(&task[i]).cloned().unwrap_or_default());
            }
        }
    }
    Ok(r)
}

/// The rows in (episode, frame) order, every episode complete: frames `0..length`, each once.
fn complete_order(
    root: &Path,
    rows: &mut Rows,
    episodes: &BTreeMap<u64, EpisodeMeta>,
) -> Result<Vec<usize>> {
    let keys = &rows.keys;
    let mut order: Vec<usize> = (0..keys.len()).collect();
    order.sort_by_key(|&i| keys[i]);
    let mut pos = 0;
    for (&e, meta) in episodes {
        for f in 0..meta.length {
            let ok = order
                .get(pos)
                .is_some_and(|&i| keys[i].episode == e && u64::from(keys[i].phase) == f);
            if !ok {
                return Err(invalid(
                    root,
                    "data",
                    format!(
                        "episode {e}: frame {f} of {} is missing or duplicated",
                        meta.length
                    ),
                ));
            }
            pos += 1;
        }
        rows.tasks.entry(e).or_insert_with(|| meta.task.clone());
    }
    if pos != order.len() {
        return Err(invalid(
            root,
            "data",
            "frames beyond their episode's length",
        ));
    }
    Ok(order)
}

/// The decoded frames (in `order`) as one `[N, H, W, 3]` buffer, each checked to be `[H, W]`.
fn assemble(
    root: &Path,
    camera: &str,
    decoded: &[Vec<u8>],
    order: &[usize],
    keys: &[FrameKey],
    [height, width]: [u32; 2],
) -> Result<Vec<u8>> {
    let n = rgb_len(width, height);
    let mut images = Vec::with_capacity(decoded.len() * n);
    for (d, &i) in decoded.iter().zip(order) {
        if d.len() != n {
            let k = keys[i];
            return Err(DatasetError::Image {
                location: format!(
                    "{} {camera} episode {} frame {}",
                    root.display(),
                    k.episode,
                    k.phase
                ),
                message: format!(
                    "{} bytes of RGB, expected {width}x{height}x3 as info.json declares",
                    d.len()
                ),
            });
        }
        images.extend_from_slice(d);
    }
    Ok(images)
}

/// Loads one camera of the LeRobot dataset at `root`: the one `options.cameras` names (at most
/// one), else the only camera or a phasebench export's robot camera.
pub fn load(root: &Path, options: &ImportOptions) -> Result<Imported> {
    let info = Info::read(root)?;
    let camera = match options.cameras.as_slice() {
        [] => default_camera(root, &info)?,
        [one] => named_camera(root, &info, one)?,
        many => {
            return Err(invalid(
                root,
                INFO_PATH,
                format!("{} cameras named where one is read", many.len()),
            ));
        }
    };
    read_cameras(root, info, vec![camera], options)
}

/// Loads the cameras `options.cameras` names (every camera when it is empty) as views 0, 1,
/// ...: every episode of the split in each camera, the frames of one timestamp under the same
/// `(episode, frame)`.
pub fn load_cameras(root: &Path, options: &ImportOptions) -> Result<Imported> {
    let info = Info::read(root)?;
    let cameras: Vec<String> = if options.cameras.is_empty() {
        info.cameras().into_iter().map(str::to_string).collect()
    } else {
        let mut named = Vec::new();
        for c in &options.cameras {
            let full = named_camera(root, &info, c)?;
            if named.contains(&full) {
                return Err(invalid(
                    root,
                    INFO_PATH,
                    format!("camera {full:?} named twice"),
                ));
            }
            named.push(full);
        }
        named
    };
    if cameras.is_empty() {
        return Err(invalid(
            root,
            INFO_PATH,
            "no feature of dtype image or video",
        ));
    }
    read_cameras(root, info, cameras, options)
}

/// One camera's frames, in (episode, frame) order.
struct CameraFrames {
    size: [u32; 2],
    images: Vec<u8>,
}

fn read_cameras(
    root: &Path,
    info: Info,
    cameras: Vec<String>,
    options: &ImportOptions,
) -> Result<Imported> {
    let manifest = Manifest::build(root)?;
    let cache = FrameCache::default_location();
    let task_names = read_tasks(root)?;
    let mut wanted = read_episodes(root, &info, &cameras[0])?;
    let split_rule = options
        .split
        .as_ref()
        .map(|_| SplitRule::for_dataset(&info, options.split_seed));
    if let (Some(split), Some(rule)) = (&options.split, split_rule) {
        let all: BTreeSet<u64> = wanted.keys().copied().collect();
        let keep = episodes_of(root, &info, &all, split, rule)?;
        wanted.retain(|e, _| keep.contains(e));
    }
    let mut first: Option<(Rows, Vec<usize>)> = None;
    let mut decoded = Vec::with_capacity(cameras.len());
    for camera in &cameras {
        let mut episodes = read_episodes(root, &info, camera)?;
        episodes.retain(|e, _| wanted.contains_key(e));
        let image = info.features[camera].dtype == "image";
        let mut rows = read_rows(root, camera, image, &episodes, &task_names)?;
        let order = complete_order(root, &mut rows, &episodes)?;
        let frames = decode_camera(
            root,
            &info,
            camera,
            &rows,
            &order,
            &episodes,
            options.resize,
            &manifest,
            &cache,
        )?;
        if let Some(CameraFrames { size, .. }) = decoded.first()
            && *size != frames.size
        {
            return Err(invalid(
                root,
                INFO_PATH,
                format!(
                    "cameras {} ({}x{}) and {camera} ({}x{}) differ in size: resize them to one (--resize N)",
                    cameras[0], size[1], size[0], frames.size[1], frames.size[0]
                ),
            ));
        }
        decoded.push(frames);
        rows.encoded = Vec::new();
        if first.is_none() {
            first = Some((rows, order));
        }
    }
    let (rows, order) = first.expect("at least one camera");
    let [height, width] = decoded[0].size;
    let n = rgb_len(width, height);
    // Interleave by episode: (episode, camera 0 frames), (episode, camera 1 frames), ...
    let (mut keys, mut counts, mut index, mut is_robot_view) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut images = Vec::with_capacity(decoded.iter().map(|d| d.images.len()).sum());
    let mut at = 0;
    for (&e, meta) in &wanted {
        let len = usize::try_from(meta.length).unwrap_or(usize::MAX);
        let block = &order[at..at + len];
        for (view, camera) in decoded.iter().enumerate() {
            let view = u16::try_from(view)
                .map_err(|_| invalid(root, INFO_PATH, "more than 65535 cameras"))?;
            images.extend_from_slice(&camera.images[at * n..(at + len) * n]);
            for &i in block {
                keys.push(FrameKey {
                    episode: e,
                    view,
                    phase: rows.keys[i].phase,
                });
                counts.push(rows.counts[i]);
                index.push(rows.global[i]);
                is_robot_view.push(view == 0);
            }
        }
        at += len;
    }
    Ok(Imported {
        info,
        cameras,
        split_rule,
        frames: DecodedSplit {
            width,
            height,
            images,
            keys,
            counts,
            is_robot_view,
        },
        index,
        tasks: rows.tasks,
        dataset_sha256: manifest.content_sha256(),
    })
}

/// One camera's frames of `episodes` (rows in `order`), decoded: PNG or JPEG bytes in
/// parallel, or each episode's video range through the frame cache.
#[expect(
    clippy::too_many_arguments,
    reason = "one call site, every argument named"
)]
fn decode_camera(
    root: &Path,
    info: &Info,
    camera: &str,
    rows: &Rows,
    order: &[usize],
    episodes: &BTreeMap<u64, EpisodeMeta>,
    side: Option<u32>,
    manifest: &Manifest,
    cache: &FrameCache,
) -> Result<CameraFrames> {
    let feature = &info.features[camera];
    let (mut h, mut w) = match feature.shape.as_slice() {
        [h, w, 3] => (*h, *w),
        [3, h, w] => (*h, *w),
        other => {
            return Err(invalid(
                root,
                INFO_PATH,
                format!("{camera}: shape {other:?} is not an RGB image"),
            ));
        }
    };
    let decoded: Vec<u8> = if feature.dtype == "image" {
        let frames: Vec<Vec<u8>> = order
            .par_iter()
            .map(|&i| {
                let k = rows.keys[i];
                let img =
                    image::load_from_memory(&rows.encoded[i]).map_err(|e| DatasetError::Image {
                        location: format!(
                            "{} {camera} episode {} frame {}",
                            root.display(),
                            k.episode,
                            k.phase
                        ),
                        message: e.to_string(),
                    })?;
                Ok(finish(img.to_rgb8(), side))
            })
            .collect::<Result<_>>()?;
        let out_size = side.map_or([h, w], |s| [u64::from(s), u64::from(s)]);
        let size = out_size.map(|v| u32::try_from(v).unwrap_or(0));
        assemble(root, camera, &frames, order, &rows.keys, size)?
    } else {
        let mut out = Vec::new();
        for (&e, meta) in episodes {
            let (file, from, to) = meta.video.clone().expect("read for video cameras");
            let rel = file
                .strip_prefix(root)
                .ok()
                .map(|p| p.to_string_lossy().replace('\\', "/"));
            let digest = rel
                .as_deref()
                .and_then(|r| manifest.entry(r))
                .map(|m| &m.sha256);
            let video = Video {
                file: &file,
                camera,
                episode: e,
                range: [from, to],
                frames: meta.length,
                size: [h, w],
            };
            out.extend(decode_video_cached(
                &video,
                side,
                digest.map(String::as_str),
                cache,
            )?);
        }
        out
    };
    if let Some(s) = side {
        (h, w) = (u64::from(s), u64::from(s));
    }
    Ok(CameraFrames {
        size: [h, w].map(|v| u32::try_from(v).unwrap_or(0)),
        images: decoded,
    })
}

/// RGB pixels, center-cropped to a square and resized to `side` when given.
fn finish(img: image::RgbImage, side: Option<u32>) -> Vec<u8> {
    match side {
        None => img.into_raw(),
        Some(s) => {
            let (w, h) = img.dimensions();
            let m = w.min(h);
            let crop = image::imageops::crop_imm(&img, (w - m) / 2, (h - m) / 2, m, m).to_image();
            if m == s {
                crop.into_raw()
            } else {
                image::imageops::resize(&crop, s, s, image::imageops::FilterType::Triangle)
                    .into_raw()
            }
        }
    }
}

/// One episode of one video camera.
struct Video<'a> {
    file: &'a Path,
    camera: &'a str,
    episode: u64,
    /// Seconds, from the episodes table.
    range: [f64; 2],
    frames: u64,
    /// `[height, width]` as `info.json` declares it.
    size: [u64; 2],
}

/// [`decode_video`] through the frame cache (when the file's digest is known).
fn decode_video_cached(
    video: &Video<'_>,
    side: Option<u32>,
    file_sha256: Option<&str>,
    cache: &FrameCache,
) -> Result<Vec<u8>> {
    let [h, w] = side.map_or(video.size, |s| [u64::from(s), u64::from(s)]);
    let len = usize::try_from(video.frames * h * w * 3).unwrap_or(usize::MAX);
    let key = file_sha256.map(|file_sha256| EntryKey {
        file_sha256,
        range: video.range,
        frames: video.frames,
        size: video.size,
        side,
    });
    if let Some(k) = &key
        && let Some(bytes) = cache.get(k, len)
    {
        return Ok(bytes);
    }
    let bytes = decode_video(video, side)?;
    if let Some(k) = &key {
        // A cache that cannot be written (a read-only home) costs a decode next time, no more.
        let _ = cache.put(k, &bytes);
    }
    Ok(bytes)
}

/// The episode's frames through `ffmpeg`, as RGB, one frame at a time (each resized as it
/// comes): `frames x side x side x 3` bytes (or the video's size without `side`).
fn decode_video(video: &Video<'_>, side: Option<u32>) -> Result<Vec<u8>> {
    let Video {
        file,
        camera,
        episode,
        range: [from, to],
        frames,
        size: [h, w],
    } = *video;
    let fail = |message: String| DatasetError::Image {
        location: format!("{} ({camera}, episode {episode})", file.display()),
        message,
    };
    let mut child = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-nostdin",
            "-ss",
            &format!("{from:.6}"),
            "-i",
        ])
        .arg(file)
        .args(["-t", &format!("{:.6}", (to - from).max(0.0))])
        .args([
            "-frames:v",
            &frames.to_string(),
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            fail(format!(
                "cannot run ffmpeg (needed for video cameras; install it): {e}"
            ))
        })?;
    let (h32, w32) = (u32::try_from(h).unwrap_or(0), u32::try_from(w).unwrap_or(0));
    let frame = usize::try_from(h * w * 3).unwrap_or(usize::MAX);
    let want = usize::try_from(frames).unwrap_or(usize::MAX);
    let mut stdout = child.stdout.take().expect("piped");
    let mut out = Vec::new();
    let mut buf = vec![0u8; frame];
    let mut got = 0usize;
    while got < want {
        match stdout.read_exact(&mut buf) {
            Ok(()) => {
                let img = image::RgbImage::from_raw(w32, h32, buf.clone()).expect("sized above");
                out.extend(finish(img, side));
                got += 1;
            }
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(fail(format!("reading ffmpeg's output: {e}"))),
        }
    }
    // Whatever is left (nothing, with -frames:v) is drained so that ffmpeg can exit.
    std::io::copy(&mut stdout, &mut std::io::sink())
        .map_err(|e| fail(format!("reading ffmpeg's output: {e}")))?;
    let status = child.wait_with_output().map_err(|e| fail(e.to_string()))?;
    if !status.status.success() {
        return Err(fail(format!(
            "ffmpeg failed: {}",
            String::from_utf8_lossy(&status.stderr).trim()
        )));
    }
    if got < want {
        return Err(fail(format!(
            "ffmpeg gave {got} frames of {w}x{h} from {from:.3} s, the episode has {frames}: a truncated or undecodable video, or cameras with different frame counts"
        )));
    }
    Ok(out)
}
