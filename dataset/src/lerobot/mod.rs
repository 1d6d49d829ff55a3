//! LeRobot datasets (codebase version 3.0), in and out: [`export`] writes a phasebench dataset
//! as one, [`read`] loads cameras of any of them (`eval offline`, `progress` and `train` with
//! `--data lerobot:DIR`; [`splits`] says which episodes a split holds, [`frame_cache`] keeps
//! decoded video), and [`signals`] writes per-frame progress as LeRobot's
//! `lerobot.frame_signals` v1.
//!
//! The layout, as LeRobot's `lerobot.datasets` writes and reads it (`utils.py`,
//! `dataset_metadata.py`, `io_utils.py`):
//!
//! ```text
//! meta/info.json                                  codebase_version "v3.0", fps, features, splits
//! meta/stats.json                                 per-feature min / max / mean / std / count
//! meta/tasks.parquet                              task (the pandas index) -> task_index
//! meta/episodes/chunk-000/file-000.parquet        episode_index, tasks, length, dataset_from_index,
//!                                                 dataset_to_index, data/chunk_index, data/file_index, ...
//! data/chunk-000/file-000.parquet                 one row per frame: timestamp, frame_index,
//!                                                 episode_index, index, task_index, the features
//! videos/<camera key>/chunk-000/file-000.mp4      cameras stored as video (dtype "video")
//! ```
//!
//! Cameras of dtype `image` live in the data files as Hugging Face `datasets.Image` structs
//! (`{bytes: binary, path: string}`, PNG or JPEG bytes); cameras of dtype `video` in MP4 files,
//! each episode a time range of one file (`videos/<key>/from_timestamp` .. `to_timestamp` in
//! the episodes table), decoded here with the system's `ffmpeg` program.

pub mod export;
pub mod frame_cache;
pub mod read;
pub mod signals;
pub mod splits;
pub mod video;

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};

/// The LeRobot dataset format version written and read.
pub const CODEBASE_VERSION: &str = "v3.0";
/// `meta/info.json`.
pub const INFO_PATH: &str = "meta/info.json";
/// `meta/stats.json`.
pub const STATS_PATH: &str = "meta/stats.json";
/// `meta/tasks.parquet`.
pub const TASKS_PATH: &str = "meta/tasks.parquet";
/// The episodes table's directory (`chunk-XXX/file-YYY.parquet` below it).
pub const EPISODES_DIR: &str = "meta/episodes";
/// LeRobot's template of a data file's path.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// LeRobot's template of a video file's path.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// Files per chunk directory (LeRobot's default).
pub const CHUNKS_SIZE: u64 = 1000;
/// The size at which a data file is closed and the next one begun (LeRobot's default, MB).
pub const DATA_FILE_SIZE_MB: u64 = 100;
/// The prefix of camera features.
pub const CAMERA_PREFIX: &str = "observation.images.";
/// What a phasebench export adds beside LeRobot's files (LeRobot ignores it): where the data
/// came from and which camera is the robot's ([`ExportSource`]).
pub const SOURCE_PATH: &str = "meta/phasebench.json";
/// The per-frame features a phasebench export adds: the phase index and the ground-truth count.
pub const PHASE_FEATURE: &str = "phase";
/// See [`PHASE_FEATURE`].
pub const COUNT_FEATURE: &str = "count";

/// One feature of `info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// `float32`, `int64`, `string`, `image`, `video`, ...
    pub dtype: String,
    /// Its shape (`[height, width, channels]` for cameras, `[1]` for scalars).
    pub shape: Vec<u64>,
    /// Axis names, or `null`.
    #[serde(default)]
    pub names: serde_json::Value,
    /// Video stream information (codec, pixel format, fps), for dtype `video`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<serde_json::Value>,
}

impl Feature {
    /// A scalar feature of `dtype`.
    pub fn scalar(dtype: &str) -> Self {
        Self {
            dtype: dtype.to_string(),
            shape: vec![1],
            names: serde_json::Value::Null,
            info: None,
        }
    }

    /// Whether it is a camera (dtype `image` or `video`).
    pub fn is_camera(&self) -> bool {
        self.dtype == "image" || self.dtype == "video"
    }
}

/// `meta/phasebench.json`: the phasebench dataset an export was written from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExportSource {
    /// The source dataset's name and version.
    pub dataset: String,
    /// Its content digest (the manifest's).
    pub dataset_sha256: String,
    /// Its task.
    pub task: crate::info::Task,
    /// Phases per episode.
    pub num_phases: u16,
    /// The camera feature of each view, in view order.
    pub cameras: Vec<String>,
    /// The robot's camera (the policy's view).
    pub robot_camera: Option<String>,
    /// The phasebench that wrote the export.
    pub phasebench_version: String,
}

/// `meta/info.json`: the fields LeRobot's `DatasetInfo` declares. Fields other writers add are
/// kept (`extra`) so a dataset read and written again loses nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    /// `v3.0`.
    pub codebase_version: String,
    /// Frames per second.
    pub fps: u32,
    /// Feature name -> feature, in name order.
    pub features: BTreeMap<String, Feature>,
    /// Episodes.
    pub total_episodes: u64,
    /// Frames.
    pub total_frames: u64,
    /// Distinct tasks.
    pub total_tasks: u64,
    /// Files per chunk directory.
    pub chunks_size: u64,
    /// Data file size limit, MB.
    pub data_files_size_in_mb: u64,
    /// Video file size limit, MB.
    pub video_files_size_in_mb: u64,
    /// The data files' path template.
    pub data_path: String,
    /// The video files' path template, `None` without video features.
    pub video_path: Option<String>,
    /// The robot, if named.
    #[serde(default)]
    pub robot_type: Option<String>,
    /// Split name -> `"first:end"` episode range.
    #[serde(default)]
    pub splits: BTreeMap<String, String>,
    /// Anything else the file holds.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

impl Info {
    /// Reads `root/meta/info.json` and checks its codebase version.
    pub fn read(root: &Path) -> Result<Self> {
        let path = root.join(INFO_PATH);
        let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
        let info: Self = serde_json::from_str(&text).map_err(|e| DatasetError::json(&path, e))?;
        if info.codebase_version != CODEBASE_VERSION {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                format!(
                    "codebase_version {:?}: this phasebench reads LeRobot {CODEBASE_VERSION} datasets \
                     (convert older ones with LeRobot's convert_dataset_v21_to_v30)",
                    info.codebase_version
                ),
            ));
        }
        if info.fps == 0 {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                "fps is 0",
            ));
        }
        Ok(info)
    }

    /// The camera features (dtype `image` or `video`), in name order.
    pub fn cameras(&self) -> Vec<&str> {
        self.features
            .iter()
            .filter(|(_, f)| f.is_camera())
            .map(|(k, _)| k.as_str())
            .collect()
    }
}

/// Fills LeRobot's `{name:03d}`-style path templates: `chunk_index`, `file_index` and
/// `video_key` are the only fields it uses.
pub fn fill_template(template: &str, chunk: u64, file: u64, video_key: &str) -> Result<String> {
    let mut out = String::with_capacity(template.len() + 8);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| bad_template(template))?
            + open;
        let field = &rest[open + 1..close];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let width: usize = match spec {
            "" => 0,
            s => s
                .strip_prefix('0')
                .and_then(|s| s.strip_suffix('d'))
                .and_then(|w| w.parse().ok())
                .ok_or_else(|| bad_template(template))?,
        };
        match name {
            "chunk_index" => out.push_str(&format!("{chunk:0width$}")),
            "file_index" => out.push_str(&format!("{file:0width$}")),
            "video_key" => out.push_str(video_key),
            _ => return Err(bad_template(template)),
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    crate::layout::check_relative_path(Path::new(INFO_PATH), &out)?;
    Ok(out)
}

fn bad_template(template: &str) -> DatasetError {
    DatasetError::invalid(
        INFO_PATH,
        format!(
            "path template {template:?}: only {{chunk_index:03d}}, {{file_index:03d}} and {{video_key}} are known"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_fill_as_python_formats_them() {
        assert_eq!(
            fill_template(DATA_PATH, 0, 7, "").unwrap(),
            "data/chunk-000/file-007.parquet"
        );
        assert_eq!(
            fill_template(VIDEO_PATH, 12, 3, "observation.images.top").unwrap(),
            "videos/observation.images.top/chunk-012/file-003.mp4"
        );
        for bad in [
            "data/{episode_chunk:03d}.parquet",
            "data/{chunk_index:3x}",
            "data/{x",
        ] {
            assert!(fill_template(bad, 0, 0, "").is_err(), "{bad}");
        }
        // A template that climbs out of the dataset is refused.
        assert!(fill_template("../{chunk_index}.parquet", 0, 0, "").is_err());
        assert!(fill_template(VIDEO_PATH, 0, 0, "../../etc").is_err());
    }
}
