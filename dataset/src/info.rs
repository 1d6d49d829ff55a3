//! `meta/info.json`: what a dataset is, how it was made, and which format it speaks.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};

/// Major version of the on-disk format this build reads and writes. A reader refuses a dataset
/// with a newer major version.
pub const FORMAT_MAJOR: u32 = 1;
/// Minor version of the on-disk format this build writes. 1.1: the episode logs' scene states
/// are typed records ([`crate::scene`]) with a real JSON Schema on their channel; a 1.0 log's
/// untyped scene is reported by file, with the version that wrote it. 1.2: the provenance names
/// the renderer that drew the images ([`Provenance::renderer`]); older datasets read as `None`.
pub const FORMAT_MINOR: u32 = 2;
/// The full format version string written into `info.json` and the Parquet schema metadata.
pub const FORMAT_VERSION: &str = "1.2";

/// The task a dataset's sequences show.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Floor cleaning/spreading: phase k = k objects moved from the area into storage.
    Counting,
    /// Pouring: phase k = 23·k particles in the cup.
    Pouring,
}

impl Task {
    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Counting => "counting",
            Self::Pouring => "pouring",
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "counting" => Ok(Self::Counting),
            "pouring" => Ok(Self::Pouring),
            other => Err(format!(
                "unknown task {other:?} (expected counting or pouring)"
            )),
        }
    }
}

/// One camera of every episode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ViewInfo {
    /// Index of the view, `0..views.len()`.
    pub index: u16,
    /// Human-readable name, also the MCAP frame id (`camera_<index>` by convention).
    pub name: String,
    /// Whether this is the robot's own sensor (the view a policy sees at test time).
    pub is_robot_view: bool,
}

/// Size and encoding of every image in the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageInfo {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Channels per pixel (always 3: RGB).
    pub channels: u32,
}

/// The episodes of one split.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitInfo {
    /// Episode ids, sorted ascending. Ids are unique across the whole dataset.
    pub episodes: Vec<u64>,
}

/// What produced the data: enough to regenerate it bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneratorInfo {
    /// Name of the generator (e.g. `phasebench-datagen`, `phasebench-fixture`).
    pub name: String,
    /// Master seed of the run.
    pub seed: u64,
    /// The full generator configuration, as the generator serialized it.
    pub config: serde_json::Value,
}

/// Which software wrote the files.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// Version of phasebench that wrote the dataset.
    pub phasebench_version: String,
    /// Git commit of phasebench that wrote the dataset, or `unknown`.
    pub git_commit: String,
    /// The adapter that rendered the images, `name via Backend` (the same seeds render other
    /// pixels on another rasterizer); `None` before format 1.2 and for data no renderer drew.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub renderer: Option<String>,
}

impl Default for Provenance {
    fn default() -> Self {
        Self {
            phasebench_version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: "unknown".to_string(),
            renderer: None,
        }
    }
}

/// Contents of `meta/info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    /// On-disk format version, `MAJOR.MINOR`.
    pub format_version: String,
    /// Dataset name.
    pub name: String,
    /// Dataset version (the dataset's own, not the format's), e.g. `0.1.0`.
    pub version: String,
    /// The task.
    pub task: Task,
    /// Phases per sequence; phase indices are `0..num_phases`.
    pub num_phases: u16,
    /// Cameras, in index order.
    pub views: Vec<ViewInfo>,
    /// Size of every image.
    pub image: ImageInfo,
    /// Split name -> episodes.
    pub splits: BTreeMap<String, SplitInfo>,
    /// How the data was generated.
    pub generator: GeneratorInfo,
    /// Which software wrote it.
    pub provenance: Provenance,
}

impl DatasetInfo {
    /// Rows per episode in the Parquet shards: one per (view, phase).
    pub fn frames_per_episode(&self) -> usize {
        self.views.len() * usize::from(self.num_phases)
    }

    /// The simulator's world version that generated the episodes, as `phasebench-datagen`
    /// records it in its configuration (`None` for other generators and for datasets made
    /// before the field existed, which were world version 1).
    pub fn world_version(&self) -> Option<u32> {
        self.generator
            .config
            .get("world_version")
            .and_then(serde_json::Value::as_u64)
            .and_then(|v| u32::try_from(v).ok())
    }

    /// The split an episode belongs to.
    pub fn split_of(&self, episode: u64) -> Option<&str> {
        self.splits
            .iter()
            .find(|(_, s)| s.episodes.binary_search(&episode).is_ok())
            .map(|(name, _)| name.as_str())
    }

    /// Reads and version-checks `info.json`.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
        // Check the version before the full schema: a newer major version may have changed it.
        let raw: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|e| DatasetError::json(path, e))?;
        let found = raw
            .get("format_version")
            .and_then(serde_json::Value::as_str)
            .ok_or_else(|| DatasetError::Json {
                path: path.to_path_buf(),
                source: serde::de::Error::custom("missing string field `format_version`"),
            })?;
        check_format_version(path, found)?;
        serde_json::from_value(raw).map_err(|e| DatasetError::json(path, e))
    }

    /// Checks that the declared layout is usable.
    pub fn check(&self) -> Result<()> {
        if self.num_phases == 0 {
            return Err(DatasetError::invalid("num_phases", "must be at least 1"));
        }
        if self.views.is_empty() {
            return Err(DatasetError::invalid(
                "views",
                "at least one view is needed",
            ));
        }
        for (i, v) in self.views.iter().enumerate() {
            if usize::from(v.index) != i {
                return Err(DatasetError::invalid(
                    "views",
                    format!(
                        "view {i} has index {}; views must be listed in index order",
                        v.index
                    ),
                ));
            }
        }
        let ImageInfo {
            width,
            height,
            channels,
        } = self.image;
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(DatasetError::invalid(
                "image size",
                format!("{width}x{height} is outside 1..=8192"),
            ));
        }
        if channels != 3 {
            return Err(DatasetError::invalid(
                "image channels",
                format!("{channels}; format v1 stores RGB images (3 channels)"),
            ));
        }
        for split in self.splits.keys() {
            crate::layout::check_split_name(split)?;
        }
        Ok(())
    }
}

/// Parses `MAJOR.MINOR` and refuses a major version this build does not know.
pub fn check_format_version(path: &Path, found: &str) -> Result<(u32, u32)> {
    let parsed = found
        .split_once('.')
        .and_then(|(major, minor)| Some((major.parse::<u32>().ok()?, minor.parse::<u32>().ok()?)));
    match parsed {
        Some((major, minor)) if major == FORMAT_MAJOR => Ok((major, minor)),
        _ => Err(DatasetError::UnsupportedVersion {
            path: path.to_path_buf(),
            found: found.to_string(),
            supported_major: FORMAT_MAJOR,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_versions() {
        let p = Path::new("meta/info.json");
        assert_eq!(check_format_version(p, FORMAT_VERSION).unwrap(), (1, 2));
        assert_eq!(check_format_version(p, "1.7").unwrap(), (1, 7));
        let err = check_format_version(p, "2.0").unwrap_err().to_string();
        assert!(err.contains("2.0") && err.contains("1.x"), "{err}");
        assert!(check_format_version(p, "one").is_err());
        assert!(check_format_version(p, "0.9").is_err());
    }

    #[test]
    fn task_names_round_trip() {
        for task in [Task::Counting, Task::Pouring] {
            assert_eq!(task.as_str().parse::<Task>().unwrap(), task);
        }
        assert!("folding".parse::<Task>().is_err());
    }

    #[test]
    fn the_world_version_is_read_from_datagens_config() {
        // datagen's configuration since world version 2, one from before, and a wrong type.
        let generator = |config: serde_json::Value| GeneratorInfo {
            name: "phasebench-datagen".into(),
            seed: 1,
            config,
        };
        let info = |g| DatasetInfo {
            format_version: FORMAT_VERSION.into(),
            name: "x".into(),
            version: "0.1.0".into(),
            task: Task::Pouring,
            num_phases: 16,
            views: vec![],
            image: ImageInfo {
                width: 8,
                height: 8,
                channels: 3,
            },
            splits: BTreeMap::new(),
            generator: g,
            provenance: Provenance::default(),
        };
        let v3 = serde_json::json!({"world_version": 3, "seed": 1});
        assert_eq!(info(generator(v3)).world_version(), Some(3));
        let v1 = serde_json::json!({"seed": 1});
        assert_eq!(info(generator(v1)).world_version(), None);
        let bad = serde_json::json!({"world_version": "three"});
        assert_eq!(info(generator(bad)).world_version(), None);
    }
}
