//! Small filesystem helpers: atomic writes and renames, and how a command treats the output
//! directory it is given ([`RunMode`]).

use std::io::Write;
use std::path::Path;

use crate::error::{DatasetError, Result};
use crate::layout::PARTIAL_SUFFIX;

/// Writes `bytes` to `path` through a temporary sibling `<path>.partial`, synced, then renamed:
/// a reader sees either the old file or the whole new one, never half of it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    }
    let tmp = partial_path(path);
    let mut file = std::fs::File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(|e| DatasetError::io(&tmp, e))?;
    drop(file);
    rename(&tmp, path)
}

/// Writes `value` as pretty JSON (with a trailing newline) atomically, see [`write_atomic`].
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut json = serde_json::to_vec_pretty(value).expect("metadata serializes to JSON");
    json.push(b'\n');
    write_atomic(path, &json)
}

/// `path` with the partial suffix appended.
pub fn partial_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(PARTIAL_SUFFIX);
    name.into()
}

/// Renames `from` to `to`, naming both on failure.
pub fn rename(from: &Path, to: &Path) -> Result<()> {
    std::fs::rename(from, to).map_err(|e| {
        DatasetError::io(
            to,
            std::io::Error::new(
                e.kind(),
                format!("cannot rename {} into place: {e}", from.display()),
            ),
        )
    })
}

/// Creates `dir` and its parents.
pub fn create_dir_all(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))
}

/// How a command that writes a directory (`datagen`, `train`) treats one that exists.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum RunMode {
    /// A new directory: it must be missing or empty.
    #[default]
    New,
    /// Start over: whatever the directory holds is replaced (`--force`).
    Replace,
    /// Continue an interrupted run in it, keeping what is finished (`--resume`).
    Resume,
}

impl RunMode {
    /// The mode of a command's `--force` and `--resume` flags (clap refuses both at once;
    /// `--resume` wins here).
    pub fn from_flags(force: bool, resume: bool) -> Self {
        if resume {
            Self::Resume
        } else if force {
            Self::Replace
        } else {
            Self::New
        }
    }
}

/// phasebench's cache directory (published datasets and runs fetched on demand, decoded video
/// frames): `$PHASEBENCH_CACHE`, else `$XDG_CACHE_HOME/phasebench`, else `~/.cache/phasebench`.
pub fn cache_root() -> std::path::PathBuf {
    use std::path::PathBuf;
    if let Some(dir) = std::env::var_os("PHASEBENCH_CACHE") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("phasebench");
    }
    std::env::var_os("HOME")
        .map_or_else(
            || PathBuf::from(".cache"),
            |h| PathBuf::from(h).join(".cache"),
        )
        .join("phasebench")
}
