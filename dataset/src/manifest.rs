//! `manifest.json`: every other file of the dataset with its size and SHA-256. Written last, so a
//! dataset without a manifest is incomplete by definition.

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{DatasetError, Result};
use crate::fsutil;
use crate::layout::{self, MANIFEST_PATH, PARTIAL_SUFFIX};

/// One file of the dataset.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// Path relative to the dataset root, `/`-separated.
    pub path: String,
    /// Size in bytes.
    pub bytes: u64,
    /// Lower-case hex SHA-256 of the content.
    pub sha256: String,
}

/// Contents of `manifest.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version of the dataset.
    pub format_version: String,
    /// Every file but the manifest itself, sorted by path.
    pub files: Vec<ManifestEntry>,
}

/// A file whose content does not match its manifest entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Mismatch {
    /// The file is missing.
    Missing,
    /// The size differs.
    Size {
        /// Size in the manifest.
        expected: u64,
        /// Size on disk.
        found: u64,
    },
    /// Same size, different content.
    Checksum,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Missing => f.write_str("listed in the manifest but missing"),
            Self::Size { expected, found } => {
                write!(
                    f,
                    "size {found} bytes, the manifest says {expected} (truncated or modified)"
                )
            }
            Self::Checksum => {
                f.write_str("sha256 checksum mismatch: the file is corrupted or was modified")
            }
        }
    }
}

/// SHA-256 and size of a file, streamed.
pub fn hash_file(path: &Path) -> Result<(u64, String)> {
    let mut file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut total = 0u64;
    loop {
        let n = file.read(&mut buf).map_err(|e| DatasetError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        total += n as u64;
    }
    Ok((total, hex::encode(hasher.finalize())))
}

/// Every regular file under `root` (relative, `/`-separated, sorted), skipping the manifest and
/// partial files.
pub fn list_files(root: &Path) -> Result<Vec<String>> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
        let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| DatasetError::io(&path, e))?;
            if kind.is_dir() {
                walk(root, &path, out)?;
            } else if kind.is_file() {
                let rel = path
                    .strip_prefix(root)
                    .expect("walked from root")
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy())
                    .collect::<Vec<_>>()
                    .join("/");
                if rel != MANIFEST_PATH && !rel.ends_with(PARTIAL_SUFFIX) {
                    out.push(rel);
                }
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(root, root, &mut out)?;
    out.sort();
    Ok(out)
}

impl Manifest {
    /// The dataset's content digest: SHA-256 of one line `path<TAB>bytes<TAB>sha256<LF>` per
    /// listed file, in the manifest's (path) order. It names the exact files (their bytes, not
    /// the manifest's JSON layout): a byte-identical regeneration has the same digest, and any
    /// change to a shard, log or `info.json` (which records the commit that wrote it) changes it.
    pub fn content_sha256(&self) -> String {
        let mut hasher = Sha256::new();
        for f in &self.files {
            hasher.update(format!("{}\t{}\t{}\n", f.path, f.bytes, f.sha256).as_bytes());
        }
        hex::encode(hasher.finalize())
    }

    /// Hashes every file under `root` (but the manifest) into a manifest.
    pub fn build(root: &Path) -> Result<Self> {
        let mut files = Vec::new();
        for rel in list_files(root)? {
            let (bytes, sha256) = hash_file(&root.join(&rel))?;
            files.push(ManifestEntry {
                path: rel,
                bytes,
                sha256,
            });
        }
        Ok(Self {
            format_version: crate::info::FORMAT_VERSION.to_string(),
            files,
        })
    }

    /// Path of the manifest of the dataset at `root`.
    pub fn path_in(root: &Path) -> PathBuf {
        root.join(MANIFEST_PATH)
    }

    /// Reads `root/manifest.json`, refusing any entry that would escape `root`.
    pub fn read(root: &Path) -> Result<Self> {
        let path = Self::path_in(root);
        let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
        let manifest: Self =
            serde_json::from_slice(&bytes).map_err(|e| DatasetError::json(&path, e))?;
        crate::info::check_format_version(&path, &manifest.format_version)?;
        for entry in &manifest.files {
            layout::check_relative_path(&path, &entry.path)?;
        }
        Ok(manifest)
    }

    /// Writes the manifest atomically to `root/manifest.json`.
    pub fn write(&self, root: &Path) -> Result<()> {
        fsutil::write_json_atomic(&Self::path_in(root), self)
    }

    /// The entry for `path`.
    pub fn entry(&self, path: &str) -> Option<&ManifestEntry> {
        self.files
            .binary_search_by(|e| e.path.as_str().cmp(path))
            .ok()
            .map(|i| &self.files[i])
    }

    /// Checks one entry against the file under `root`.
    pub fn verify_entry(root: &Path, entry: &ManifestEntry) -> Result<Option<Mismatch>> {
        let path = root.join(&entry.path);
        let found = match std::fs::metadata(&path) {
            Ok(meta) => meta.len(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Some(Mismatch::Missing));
            }
            Err(e) => return Err(DatasetError::io(&path, e)),
        };
        if found != entry.bytes {
            return Ok(Some(Mismatch::Size {
                expected: entry.bytes,
                found,
            }));
        }
        let (_, sha) = hash_file(&path)?;
        Ok((sha != entry.sha256).then_some(Mismatch::Checksum))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn build_verify_and_detect() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::create_dir_all(root.join("meta")).unwrap();
        std::fs::write(root.join("meta/info.json"), b"{}").unwrap();
        std::fs::write(root.join("b.txt"), b"hello").unwrap();
        std::fs::write(root.join("x.partial"), b"ignored").unwrap();
        let manifest = Manifest::build(root).unwrap();
        let paths: Vec<_> = manifest.files.iter().map(|e| e.path.as_str()).collect();
        assert_eq!(paths, ["b.txt", "meta/info.json"]);
        assert_eq!(
            manifest.entry("b.txt").unwrap().sha256,
            "2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824"
        );
        manifest.write(root).unwrap();
        assert_eq!(Manifest::read(root).unwrap(), manifest);
        for entry in &manifest.files {
            assert_eq!(Manifest::verify_entry(root, entry).unwrap(), None);
        }
        std::fs::write(root.join("b.txt"), b"hellO").unwrap();
        assert_eq!(
            Manifest::verify_entry(root, manifest.entry("b.txt").unwrap()).unwrap(),
            Some(Mismatch::Checksum)
        );
        std::fs::write(root.join("b.txt"), b"hell").unwrap();
        assert!(matches!(
            Manifest::verify_entry(root, manifest.entry("b.txt").unwrap()).unwrap(),
            Some(Mismatch::Size {
                expected: 5,
                found: 4
            })
        ));
    }

    #[test]
    fn traversal_is_refused_on_read() {
        let dir = tempfile::tempdir().unwrap();
        for bad in ["../outside", "/etc/passwd"] {
            let manifest = Manifest {
                format_version: "1.0".into(),
                files: vec![ManifestEntry {
                    path: bad.into(),
                    bytes: 1,
                    sha256: String::new(),
                }],
            };
            manifest.write(dir.path()).unwrap();
            let err = Manifest::read(dir.path()).unwrap_err().to_string();
            assert!(err.contains("unsafe path") && err.contains(bad), "{err}");
        }
    }
}
