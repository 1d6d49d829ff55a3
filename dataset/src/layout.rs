//! The on-disk layout of format v1: every path template of a dataset lives here, and nowhere else.
//!
//! ```text
//! <dataset>/meta/info.json                              DatasetInfo
//! <dataset>/meta/stats.json                             DatasetStats
//! <dataset>/data/<split>/shard-00000-of-00004.parquet  one row per (episode, view, phase)
//! <dataset>/episodes/<split>/episode-000123.mcap       one MCAP log per episode
//! <dataset>/README.md                                   dataset card
//! <dataset>/manifest.json                               every other file; written last
//! ```

use std::path::{Component, Path};

use crate::error::{DatasetError, Result};

/// Directory holding `info.json` and `stats.json`.
pub const META_DIR: &str = "meta";
/// Dataset metadata file, relative to the dataset root.
pub const INFO_PATH: &str = "meta/info.json";
/// Dataset statistics file.
pub const STATS_PATH: &str = "meta/stats.json";
/// Dataset card (Hugging Face style README with YAML front matter).
pub const CARD_PATH: &str = "README.md";
/// Manifest of every other file, with sizes and checksums. Written last: a dataset without it is
/// incomplete.
pub const MANIFEST_PATH: &str = "manifest.json";
/// Directory holding the Parquet shards, one subdirectory per split.
pub const DATA_DIR: &str = "data";
/// Directory holding the MCAP episode logs, one subdirectory per split.
pub const EPISODES_DIR: &str = "episodes";
/// Staging area of a dataset being written: one small Parquet file per finished episode. It is
/// what makes a run resumable and what slices of a cluster job hand to `merge`; `finish`
/// assembles it into shards and removes it.
pub const STAGING_DIR: &str = ".staging";
/// The dataset metadata a staging area was started with.
pub const STAGING_INFO_PATH: &str = ".staging/info.json";
/// Written when a slice has staged every episode it was asked for.
pub const SLICE_COMPLETE_PATH: &str = ".staging/slice.json";
/// Suffix of files that are still being written. Such a file never looks complete.
pub const PARTIAL_SUFFIX: &str = ".partial";
/// File extension of shards.
pub const SHARD_EXTENSION: &str = "parquet";
/// File extension of episode logs.
pub const EPISODE_EXTENSION: &str = "mcap";

/// Final path of shard `index` of `count` in `split`.
pub fn shard_path(split: &str, index: usize, count: usize) -> String {
    format!("{DATA_DIR}/{split}/shard-{index:05}-of-{count:05}.{SHARD_EXTENSION}")
}

/// Temporary path a shard is written to before its final name (and count) is known.
pub(crate) fn shard_partial_path(split: &str, index: usize) -> String {
    format!("{DATA_DIR}/{split}/shard-{index:05}.{SHARD_EXTENSION}{PARTIAL_SUFFIX}")
}

/// Path of the MCAP log of `episode` in `split`.
pub fn episode_path(split: &str, episode: u64) -> String {
    format!("{EPISODES_DIR}/{split}/episode-{episode:06}.{EPISODE_EXTENSION}")
}

/// Staged rows of `episode` in `split`.
pub(crate) fn staged_episode_path(split: &str, episode: u64) -> String {
    format!("{STAGING_DIR}/{split}/episode-{episode:06}.{SHARD_EXTENSION}")
}

/// Parses a staged file name `episode-NNNNNN.parquet` into the episode id.
pub(crate) fn parse_staged_name(name: &str) -> Option<u64> {
    name.strip_prefix("episode-")?
        .strip_suffix(".parquet")?
        .parse()
        .ok()
}

/// Parses a shard file name `shard-IIIII-of-NNNNN.parquet` into `(index, count)`.
pub fn parse_shard_name(name: &str) -> Option<(usize, usize)> {
    let stem = name.strip_prefix("shard-")?.strip_suffix(".parquet")?;
    let (index, count) = stem.split_once("-of-")?;
    Some((index.parse().ok()?, count.parse().ok()?))
}

/// Checks that a split name is a plain identifier (it becomes a directory name).
pub fn check_split_name(split: &str) -> Result<()> {
    let ok = !split.is_empty()
        && split.len() <= 64
        && split.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(DatasetError::invalid(
            format!("split name {split:?}"),
            "use 1-64 ASCII letters, digits or '_' (Hugging Face split names)",
        ))
    }
}

/// Checks that `entry`, a path read from a manifest (or any other metadata), stays inside the
/// dataset: relative, forward slashes, no `..`, no empty or `.` components.
pub fn check_relative_path(manifest: &Path, entry: &str) -> Result<()> {
    let unsafe_path = |reason| DatasetError::UnsafePath {
        manifest: manifest.to_path_buf(),
        entry: entry.to_string(),
        reason,
    };
    if entry.is_empty() {
        return Err(unsafe_path("empty path"));
    }
    if entry.starts_with('/') || entry.contains('\\') || entry.contains(':') {
        return Err(unsafe_path("absolute path"));
    }
    for part in entry.split('/') {
        match part {
            "" | "." => return Err(unsafe_path("empty or '.' component")),
            ".." => return Err(unsafe_path("'..' component")),
            _ => {}
        }
    }
    // Belt and braces: let the standard library agree.
    if Path::new(entry)
        .components()
        .any(|c| !matches!(c, Component::Normal(_)))
    {
        return Err(unsafe_path("not a plain relative path"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_names_round_trip() {
        let path = shard_path("train", 3, 12);
        assert_eq!(path, "data/train/shard-00003-of-00012.parquet");
        let name = path.rsplit('/').next().unwrap();
        assert_eq!(parse_shard_name(name), Some((3, 12)));
        assert_eq!(parse_shard_name("shard-1.parquet"), None);
        assert_eq!(episode_path("val", 123), "episodes/val/episode-000123.mcap");
    }

    #[test]
    fn relative_paths_are_checked() {
        let m = Path::new("manifest.json");
        assert!(check_relative_path(m, "data/train/shard-00000-of-00001.parquet").is_ok());
        for bad in [
            "/etc/passwd",
            "../x",
            "data/../../x",
            "a//b",
            "./a",
            "",
            "C:\\x",
            "a\\b",
        ] {
            assert!(check_relative_path(m, bad).is_err(), "{bad} accepted");
        }
    }

    #[test]
    fn split_names_are_checked() {
        assert!(check_split_name("train").is_ok());
        assert!(check_split_name("val_ood1").is_ok());
        for bad in ["", "a/b", "..", "-x", "tr ain", "val-ood"] {
            assert!(check_split_name(bad).is_err(), "{bad} accepted");
        }
    }
}
