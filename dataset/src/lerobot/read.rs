//! Reading one camera of a LeRobot v3.0 dataset, for embedders to score (`eval offline --data
//! lerobot:DIR`).
//!
//! Every frame of the episodes asked for, in (episode, frame) order, as a [`DecodedSplit`]
//! whose keys are `(episode_index, view 0, frame_index)`: the frame order is the progress. A
//! camera of dtype `image` is decoded from the data files' PNG or JPEG bytes; one of dtype
//! `video` by the system's `ffmpeg` (`ffmpeg` must be on `PATH`; it reads every codec LeRobot
//! writes: AV1, H.264, HEVC), each episode the time range the episodes table gives it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{DataType, Float64Type, Int64Type};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use rayon::prelude::*;

use super::{COUNT_FEATURE, EPISODES_DIR, ExportSource, INFO_PATH, Info, SOURCE_PATH, TASKS_PATH};
use crate::error::{DatasetError, Result};
use crate::frame::FrameKey;
use crate::image::rgb_len;
use crate::manifest::Manifest;
use crate::reader::DecodedSplit;

/// What to load.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImportOptions {
    /// The camera feature (`observation.images.<name>`, or just `<name>`); `None`: the only
    /// camera, or a phasebench export's robot camera (`meta/phasebench.json`).
    pub camera: Option<String>,
    /// A split of `info.json`'s `splits` (its episode range); `None`: every episode.
    pub split: Option<String>,
    /// Center-crop to a square and resize to this side (an embedder trained at 64 px).
    pub resize: Option<u32>,
}

/// One camera of a LeRobot dataset, decoded.
#[derive(Debug, Clone)]
pub struct Imported {
    /// `meta/info.json`.
    pub info: Info,
    /// The camera feature read.
    pub camera: String,
    /// Every frame: keys `(episode_index, 0, frame_index)`, sorted; counts from the `count`
    /// feature where the dataset has one (a phasebench export), else 0.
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

/// The camera to read: as asked (with or without the `observation.images.` prefix), or the
/// only one, or a phasebench export's robot view.
fn pick_camera(root: &Path, info: &Info, wanted: Option<&str>) -> Result<String> {
    let cameras = info.cameras();
    if let Some(w) = wanted {
        let full = format!("{}{w}", super::CAMERA_PREFIX);
        return [w, full.as_str()]
            .into_iter()
            .find(|k| cameras.contains(k))
            .map(str::to_string)
            .ok_or_else(|| {
                invalid(
                    root,
                    INFO_PATH,
                    format!("no camera {w:?} (cameras: {})", cameras.join(", ")),
                )
            });
    }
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

/// The episode range of `split` in `info.json`'s `splits`.
fn split_range(root: &Path, info: &Info, split: &str) -> Result<std::ops::Range<u64>> {
    let spec = info
        .splits
        .get(split)
        .ok_or_else(|| DatasetError::NoSuchSplit {
            path: root.to_path_buf(),
            split: split.to_string(),
            available: info.splits.keys().cloned().collect::<Vec<_>>().join(", "),
        })?;
    let parsed = spec
        .split_once(':')
        .and_then(|(a, b)| Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?)));
    match parsed {
        Some((a, b)) if a <= b => Ok(a..b),
        _ => Err(invalid(
            root,
            INFO_PATH,
            format!("split {split:?} is {spec:?}, not FIRST:END"),
        )),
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

/// Loads one camera of the LeRobot dataset at `root`.
pub fn load(root: &Path, options: &ImportOptions) -> Result<Imported> {
    let info = Info::read(root)?;
    let camera = pick_camera(root, &info, options.camera.as_deref())?;
    let feature = &info.features[&camera];
    let range = options
        .split
        .as_deref()
        .map(|s| split_range(root, &info, s))
        .transpose()?;
    let mut episodes = read_episodes(root, &info, &camera)?;
    if let Some(r) = &range {
        episodes.retain(|e, _| r.contains(e));
    }
    let task_names = read_tasks(root)?;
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
    let image = feature.dtype == "image";
    let mut rows = read_rows(root, &camera, image, &episodes, &task_names)?;
    let order = complete_order(root, &mut rows, &episodes)?;
    let Rows {
        keys,
        counts,
        global,
        encoded,
        tasks,
    } = rows;
    let side = options.resize;
    let decoded: Vec<Vec<u8>> = if image {
        order
            .par_iter()
            .map(|&i| {
                let k = keys[i];
                let img =
                    image::load_from_memory(&encoded[i]).map_err(|e| DatasetError::Image {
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
            .collect::<Result<_>>()?
    } else {
        let mut out = Vec::with_capacity(order.len());
        for meta in episodes.values() {
            let (file, from, to) = meta.video.clone().expect("read for video cameras");
            out.extend(decode_video(&file, from, to, meta.length, [h, w], side)?);
        }
        out
    };
    if let Some(s) = side {
        (h, w) = (u64::from(s), u64::from(s));
    }
    let (height, width) = (u32::try_from(h).unwrap_or(0), u32::try_from(w).unwrap_or(0));
    let images = assemble(root, &camera, &decoded, &order, &keys, [height, width])?;
    let sorted_keys: Vec<FrameKey> = order.iter().map(|&i| keys[i]).collect();
    let sorted_counts: Vec<u32> = order.iter().map(|&i| counts[i]).collect();
    let index: Vec<i64> = order.iter().map(|&i| global[i]).collect();
    let dataset_sha256 = Manifest::build(root)?.content_sha256();
    Ok(Imported {
        info,
        camera,
        frames: DecodedSplit {
            width,
            height,
            is_robot_view: vec![true; sorted_keys.len()],
            keys: sorted_keys,
            counts: sorted_counts,
            images,
        },
        index,
        tasks,
        dataset_sha256,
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

/// The `frames` frames of `file` from `from` seconds on, through `ffmpeg`, as RGB.
fn decode_video(
    file: &Path,
    from: f64,
    to: f64,
    frames: u64,
    [h, w]: [u64; 2],
    side: Option<u32>,
) -> Result<Vec<Vec<u8>>> {
    let fail = |message: String| DatasetError::Image {
        location: file.display().to_string(),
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
    let mut raw = Vec::new();
    child
        .stdout
        .take()
        .expect("piped")
        .read_to_end(&mut raw)
        .map_err(|e| fail(format!("reading ffmpeg's output: {e}")))?;
    let out = child.wait_with_output().map_err(|e| fail(e.to_string()))?;
    if !out.status.success() {
        return Err(fail(format!(
            "ffmpeg failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let frame = usize::try_from(h * w * 3).unwrap_or(usize::MAX);
    let want = usize::try_from(frames).unwrap_or(usize::MAX);
    if raw.len() < frame * want {
        return Err(fail(format!(
            "ffmpeg gave {} frames of {w}x{h} from {from:.3} s, the episode has {frames}",
            raw.len() / frame.max(1)
        )));
    }
    let (h32, w32) = (u32::try_from(h).unwrap_or(0), u32::try_from(w).unwrap_or(0));
    Ok(raw
        .chunks_exact(frame)
        .take(want)
        .map(|px| {
            let img = image::RgbImage::from_raw(w32, h32, px.to_vec()).expect("sized above");
            finish(img, side)
        })
        .collect())
}
