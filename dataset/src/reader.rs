//! Reading a dataset: metadata, lazy frame iteration, and whole splits decoded for training.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::episode_log::{self, EpisodeLog};
use crate::error::{DatasetError, Result};
use crate::frame::{FrameKey, FrameRow};
use crate::image::{decode_png_into, rgb_len};
use crate::info::DatasetInfo;
use crate::layout::{self, INFO_PATH, MANIFEST_PATH, STATS_PATH};
use crate::manifest::Manifest;
use crate::shard::ShardReader;
use crate::stats::DatasetStats;

/// An opened, complete dataset (it has a manifest; its format version is supported).
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    info: DatasetInfo,
    manifest: Manifest,
}

impl Dataset {
    /// Opens the dataset at `root`: reads `info.json` (refusing newer major versions) and the
    /// manifest (refusing entries that escape `root`). File contents are checked by
    /// [`crate::validate::validate`], not here.
    pub fn open(root: &Path) -> Result<Self> {
        let info_path = root.join(INFO_PATH);
        if !info_path.exists() && !root.join(MANIFEST_PATH).exists() {
            return Err(DatasetError::io(
                root,
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "not a phasebench dataset (no meta/info.json, no manifest.json)",
                ),
            ));
        }
        let info = DatasetInfo::read(&info_path)?;
        if !root.join(MANIFEST_PATH).exists() {
            return Err(DatasetError::io(
                root.join(MANIFEST_PATH),
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "missing: the dataset is incomplete (was writing interrupted?)",
                ),
            ));
        }
        let manifest = Manifest::read(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
            manifest,
        })
    }

    /// The dataset directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `meta/info.json`.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// `manifest.json`.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Reads `meta/stats.json`.
    pub fn stats(&self) -> Result<DatasetStats> {
        let path = self.root.join(STATS_PATH);
        let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
        serde_json::from_slice(&bytes).map_err(|e| DatasetError::json(&path, e))
    }

    fn check_split(&self, split: &str) -> Result<()> {
        if self.info.splits.contains_key(split) {
            Ok(())
        } else {
            Err(DatasetError::NoSuchSplit {
                path: self.root.clone(),
                split: split.to_string(),
                available: self
                    .info
                    .splits
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        }
    }

    /// The shard files of `split`, in shard order (from the manifest).
    pub fn shard_paths(&self, split: &str) -> Result<Vec<PathBuf>> {
        self.check_split(split)?;
        let prefix = format!("{}/{split}/", layout::DATA_DIR);
        let mut shards: Vec<(usize, &str)> = self
            .manifest
            .files
            .iter()
            .filter_map(|e| {
                let name = e.path.strip_prefix(&prefix)?;
                Some((layout::parse_shard_name(name)?.0, e.path.as_str()))
            })
            .collect();
        shards.sort_unstable();
        Ok(shards.into_iter().map(|(_, p)| self.root.join(p)).collect())
    }

    /// Lazily iterates the episodes of `split`, one `Vec<FrameRow>` (a row group) at a time.
    pub fn episodes(&self, split: &str) -> Result<EpisodeIter> {
        Ok(EpisodeIter {
            shards: self.shard_paths(split)?.into_iter(),
            current: None,
        })
    }

    /// Lazily iterates every row of `split` (PNG bytes, not decoded).
    pub fn frames(&self, split: &str) -> Result<impl Iterator<Item = Result<FrameRow>>> {
        Ok(self.episodes(split)?.flat_map(|episode| match episode {
            Ok(rows) => rows.into_iter().map(Ok).collect::<Vec<_>>(),
            Err(e) => vec![Err(e)],
        }))
    }

    /// The rows of episode `episode` (every view and phase), read from its split's shards only.
    pub fn episode_rows(&self, episode: u64) -> Result<Vec<FrameRow>> {
        let split = self.split_of(episode)?;
        for rows in self.episodes(split)? {
            let rows = rows?;
            if rows.first().is_some_and(|r| r.episode_id == episode) {
                return Ok(rows);
            }
        }
        Err(DatasetError::invalid(
            format!("episode {episode}"),
            format!("info.json puts it in split {split:?}, but no shard of that split holds it"),
        ))
    }

    fn split_of(&self, episode: u64) -> Result<&str> {
        self.info.split_of(episode).ok_or_else(|| {
            DatasetError::invalid(
                format!("episode {episode}"),
                "not in any split of this dataset",
            )
        })
    }

    /// Reads the MCAP log of `episode`.
    pub fn episode_log(&self, episode: u64) -> Result<EpisodeLog> {
        let split = self.split_of(episode)?;
        episode_log::read_episode_log(&self.root.join(layout::episode_path(split, episode)))
    }

    /// Loads `split` into one contiguous decoded array, decoding in parallel. Rows are sorted by
    /// (episode, view, phase).
    pub fn load_split(&self, split: &str) -> Result<DecodedSplit> {
        self.load_split_where(split, |_| true)
    }

    /// [`Dataset::load_split`] for the rows whose key `keep` accepts (one view, some
    /// episodes); the others are never decoded.
    pub fn load_split_where(
        &self,
        split: &str,
        keep: impl Fn(FrameKey) -> bool,
    ) -> Result<DecodedSplit> {
        // (row, index of the shard it came from), so that a bad image is reported by file.
        let shards = self.shard_paths(split)?;
        let mut rows: Vec<(FrameRow, usize)> = Vec::new();
        for (s, path) in shards.iter().enumerate() {
            for group in ShardReader::open(path)? {
                rows.extend(group?.into_iter().filter(|r| keep(r.key())).map(|r| (r, s)));
            }
        }
        rows.sort_unstable_by_key(|(r, _)| r.key());
        let (width, height) = (self.info.image.width, self.info.image.height);
        let frame_len = rgb_len(width, height);
        let mut images = vec![0u8; rows.len() * frame_len];
        images
            .par_chunks_mut(frame_len)
            .zip(rows.par_iter())
            .try_for_each(|(out, (row, shard))| {
                decode_png_into(&row.png, width, height, out).map_err(|message| {
                    DatasetError::Image {
                        location: format!("{} {}", shards[*shard].display(), row.key()),
                        message,
                    }
                })
            })?;
        Ok(DecodedSplit {
            width,
            height,
            keys: rows.iter().map(|(r, _)| r.key()).collect(),
            counts: rows.iter().map(|(r, _)| r.count).collect(),
            is_robot_view: rows.iter().map(|(r, _)| r.is_robot_view).collect(),
            images,
        })
    }
}

/// Iterator over the episodes (row groups) of a split, shard after shard.
pub struct EpisodeIter {
    shards: std::vec::IntoIter<PathBuf>,
    current: Option<ShardReader>,
}

impl Iterator for EpisodeIter {
    type Item = Result<Vec<FrameRow>>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(reader) = &mut self.current {
                if let Some(item) = reader.next() {
                    return Some(item);
                }
                self.current = None;
            }
            let path = self.shards.next()?;
            match ShardReader::open(&path) {
                Ok(reader) => self.current = Some(reader),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// A split decoded into memory for training.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedSplit {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// `[N, H, W, 3]` RGB pixels, `u8`, row `i` belonging to `keys[i]`.
    pub images: Vec<u8>,
    /// `[N]` (episode, view, phase) of each image, sorted.
    pub keys: Vec<FrameKey>,
    /// `[N]` ground-truth count of each image.
    pub counts: Vec<u32>,
    /// `[N]` whether each image is from the robot's camera.
    pub is_robot_view: Vec<bool>,
}

impl DecodedSplit {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether there are no images.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// The shape of [`DecodedSplit::images`]: `[N, H, W, 3]`.
    pub fn shape(&self) -> [usize; 4] {
        [self.len(), self.height as usize, self.width as usize, 3]
    }

    /// Pixels of image `i`, `[H, W, 3]`.
    pub fn image(&self, i: usize) -> &[u8] {
        let n = rgb_len(self.width, self.height);
        &self.images[i * n..(i + 1) * n]
    }

    /// Index of the image with `key`.
    pub fn position(&self, key: FrameKey) -> Option<usize> {
        self.keys.binary_search(&key).ok()
    }

    /// The images at `rows` (ascending), as a split of their own.
    pub fn select(&self, rows: &[usize]) -> Self {
        let mut images = Vec::with_capacity(rows.len() * rgb_len(self.width, self.height));
        for &i in rows {
            images.extend_from_slice(self.image(i));
        }
        Self {
            width: self.width,
            height: self.height,
            images,
            keys: rows.iter().map(|&i| self.keys[i]).collect(),
            counts: rows.iter().map(|&i| self.counts[i]).collect(),
            is_robot_view: rows.iter().map(|&i| self.is_robot_view[i]).collect(),
        }
    }
}
