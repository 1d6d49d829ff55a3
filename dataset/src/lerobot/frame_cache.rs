//! The decoded-frame cache: one episode of one video camera, decoded and resized, kept on disk
//! so that a video is decoded once per resolution rather than once per command (`train`,
//! `eval offline` and `progress` on the same LeRobot data share it).
//!
//! Entries live under `<cache>/frames/` ([`crate::fsutil::cache_root`]), one raw RGB file per
//! (video file content, time range, frame count, source size, output side), named by the
//! SHA-256 of those. A video file that changes has another digest, so a stale entry is never
//! read; an entry of the wrong length (a half-written or damaged file) is decoded again and
//! replaced. Entries are written to a temporary name and renamed. Delete the directory to
//! reclaim the space.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::Result;
use crate::fsutil;

/// The layout version of an entry (part of its key).
const ENTRY_VERSION: &str = "phasebench frame cache v1";

/// What identifies one episode's decoded frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntryKey<'a> {
    /// The video file's content digest (lower-case hex SHA-256).
    pub file_sha256: &'a str,
    /// The episode's time range in the file, seconds.
    pub range: [f64; 2],
    /// Its frames.
    pub frames: u64,
    /// The video's frame size, `[height, width]`.
    pub size: [u64; 2],
    /// The side frames are resized to (`None`: kept as they are).
    pub side: Option<u32>,
}

impl EntryKey<'_> {
    fn name(&self) -> String {
        let text = format!(
            "{ENTRY_VERSION}\n{}\n{:.6}\n{:.6}\n{}\n{}x{}\n{:?}\n",
            self.file_sha256,
            self.range[0],
            self.range[1],
            self.frames,
            self.size[1],
            self.size[0],
            self.side
        );
        format!("{}.rgb", hex::encode(Sha256::digest(text.as_bytes())))
    }
}

/// A directory of decoded episodes.
#[derive(Debug, Clone)]
pub struct FrameCache {
    dir: PathBuf,
}

impl FrameCache {
    /// The cache under phasebench's cache directory.
    pub fn default_location() -> Self {
        Self::at(fsutil::cache_root().join("frames"))
    }

    /// A cache in `dir`.
    pub fn at(dir: PathBuf) -> Self {
        Self { dir }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The entry's bytes, if it is there and `len` bytes long.
    pub fn get(&self, key: &EntryKey<'_>, len: usize) -> Option<Vec<u8>> {
        let bytes = std::fs::read(self.dir.join(key.name())).ok()?;
        (bytes.len() == len).then_some(bytes)
    }

    /// Stores an entry (atomically).
    pub fn put(&self, key: &EntryKey<'_>, bytes: &[u8]) -> Result<()> {
        fsutil::create_dir_all(&self.dir)?;
        fsutil::write_atomic(&self.dir.join(key.name()), bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_are_found_by_their_whole_key_and_only_at_their_length() {
        let dir = tempfile::tempdir().unwrap();
        let cache = FrameCache::at(dir.path().join("frames"));
        let key = EntryKey {
            file_sha256: "ab",
            range: [0.0, 1.5],
            frames: 2,
            size: [4, 6],
            side: Some(2),
        };
        assert_eq!(cache.get(&key, 24), None);
        cache.put(&key, &[7; 24]).unwrap();
        assert_eq!(cache.get(&key, 24), Some(vec![7; 24]));
        // A damaged entry (another length) is not read.
        assert_eq!(cache.get(&key, 25), None);
        // Any other field is another entry.
        for other in [
            EntryKey {
                file_sha256: "ac",
                ..key
            },
            EntryKey {
                range: [0.0, 1.6],
                ..key
            },
            EntryKey { frames: 3, ..key },
            EntryKey { side: None, ..key },
            EntryKey {
                size: [6, 4],
                ..key
            },
        ] {
            assert_eq!(cache.get(&other, 24), None, "{other:?}");
        }
    }
}
