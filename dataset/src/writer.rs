//! Streaming dataset writer: episodes in, a complete dataset out.
//!
//! Atomicity: shards are written under `.partial` names and renamed when their final name (which
//! includes the shard count) is known; episode logs and metadata are written to `.partial` and
//! renamed; the manifest is written last. A crash at any point leaves a directory with no
//! manifest, which readers and `validate` report as incomplete.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::card::render_card;
use crate::episode_log::{self, EpisodeLogInput, GroundTruth, LoggedImage};
use crate::error::{DatasetError, Result};
use crate::frame::{Episode, FrameKey, FrameRow};
use crate::fsutil;
use crate::image::{encode_png, rgb_len};
use crate::info::{DatasetInfo, FORMAT_VERSION, Provenance, SplitInfo};
use crate::layout::{
    self, CARD_PATH, DATA_DIR, EPISODES_DIR, INFO_PATH, MANIFEST_PATH, META_DIR, STATS_PATH,
};
use crate::manifest::Manifest;
use crate::shard::ShardWriter;
use crate::stats::{DatasetStats, SplitAccumulator};

/// How the writer behaves.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Replace an existing dataset at the output path.
    pub force: bool,
    /// Start a new shard after this many episodes.
    pub max_episodes_per_shard: usize,
    /// Start a new shard once the current one holds at least this many bytes.
    pub target_shard_bytes: usize,
    /// Written into `info.json`.
    pub provenance: Provenance,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            force: false,
            max_episodes_per_shard: 256,
            target_shard_bytes: 256 << 20,
            provenance: Provenance::default(),
        }
    }
}

/// What a finished write produced.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteSummary {
    /// The dataset directory.
    pub root: PathBuf,
    /// Episodes written.
    pub episodes: usize,
    /// Frames (rows) written.
    pub frames: usize,
    /// Files listed in the manifest.
    pub files: usize,
    /// Total bytes of those files.
    pub bytes: u64,
}

#[derive(Default)]
struct SplitState {
    shard: Option<ShardWriter>,
    partials: Vec<PathBuf>,
    episodes: Vec<u64>,
    stats: SplitAccumulator,
}

/// Writes one dataset. Call [`DatasetWriter::add_episode`] per episode, then
/// [`DatasetWriter::finish`]. Dropping it unfinished leaves an incomplete dataset (no manifest).
pub struct DatasetWriter {
    root: PathBuf,
    info: DatasetInfo,
    options: WriterOptions,
    splits: BTreeMap<String, SplitState>,
    seen: BTreeSet<u64>,
    frames: usize,
}

/// Top-level entries a dataset may hold; `--force` removes only these.
const DATASET_ENTRIES: [&str; 5] = [META_DIR, DATA_DIR, EPISODES_DIR, CARD_PATH, MANIFEST_PATH];

/// Prepares `root` for a new dataset: creates it, or, if it holds data, refuses unless `force`;
/// with `force` it removes the previous dataset (manifest first, so it never looks complete) but
/// refuses to delete a directory that holds anything that is not part of a dataset.
pub fn prepare_output_dir(root: &Path, force: bool) -> Result<()> {
    match std::fs::read_dir(root) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return fsutil::create_dir_all(root),
        Err(e) => return Err(DatasetError::io(root, e)),
        Ok(entries) => {
            let mut names = Vec::new();
            for entry in entries {
                let entry = entry.map_err(|e| DatasetError::io(root, e))?;
                names.push(entry.file_name().to_string_lossy().into_owned());
            }
            if names.is_empty() {
                return Ok(());
            }
            if !force {
                return Err(DatasetError::AlreadyExists {
                    path: root.to_path_buf(),
                });
            }
            names.sort();
            if let Some(foreign) = names
                .iter()
                .find(|n| !DATASET_ENTRIES.contains(&n.as_str()))
            {
                return Err(DatasetError::invalid(
                    format!("output directory {}", root.display()),
                    format!(
                        "it holds {foreign:?}, which is not part of a phasebench dataset; refusing to delete it even with --force"
                    ),
                ));
            }
        }
    }
    let manifest = root.join(MANIFEST_PATH);
    if manifest.exists() {
        std::fs::remove_file(&manifest).map_err(|e| DatasetError::io(&manifest, e))?;
    }
    for name in DATASET_ENTRIES {
        let path = root.join(name);
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else if path.exists() {
            std::fs::remove_file(&path)
        } else {
            Ok(())
        };
        result.map_err(|e| DatasetError::io(&path, e))?;
    }
    Ok(())
}

impl DatasetWriter {
    /// Starts a dataset at `root`. `info.splits` is ignored (the writer fills it);
    /// `info.format_version` and `info.provenance` are set by the writer.
    pub fn create(root: &Path, mut info: DatasetInfo, options: WriterOptions) -> Result<Self> {
        info.format_version = FORMAT_VERSION.to_string();
        info.provenance = options.provenance.clone();
        info.splits.clear();
        info.check()?;
        if options.max_episodes_per_shard == 0 {
            return Err(DatasetError::invalid(
                "max_episodes_per_shard",
                "must be at least 1",
            ));
        }
        prepare_output_dir(root, options.force)?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
            options,
            splits: BTreeMap::new(),
            seen: BTreeSet::new(),
            frames: 0,
        })
    }

    /// The dataset metadata as it stands.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    fn check_episode(&self, episode: &Episode) -> Result<()> {
        let what = || format!("episode {}", episode.id);
        layout::check_split_name(&episode.split)?;
        if self.seen.contains(&episode.id) {
            return Err(DatasetError::invalid(what(), "episode id written twice"));
        }
        let views = self.info.views.len();
        let phases = usize::from(self.info.num_phases);
        if episode.frames.len() != views * phases {
            return Err(DatasetError::invalid(
                what(),
                format!(
                    "{} frames, expected one per (view, phase) = {views} x {phases}",
                    episode.frames.len()
                ),
            ));
        }
        if episode.scene.len() != phases {
            return Err(DatasetError::invalid(
                what(),
                format!(
                    "{} scene states, expected one per phase ({phases})",
                    episode.scene.len()
                ),
            ));
        }
        let mut keys = BTreeSet::new();
        let expected_len = rgb_len(self.info.image.width, self.info.image.height);
        for frame in &episode.frames {
            if usize::from(frame.view) >= views || frame.phase >= self.info.num_phases {
                return Err(DatasetError::invalid(
                    what(),
                    format!(
                        "frame (view {}, phase {}) is out of range",
                        frame.view, frame.phase
                    ),
                ));
            }
            if !keys.insert((frame.view, frame.phase)) {
                return Err(DatasetError::invalid(
                    what(),
                    format!(
                        "frame (view {}, phase {}) given twice",
                        frame.view, frame.phase
                    ),
                ));
            }
            if frame.rgb.len() != expected_len {
                return Err(DatasetError::invalid(
                    what(),
                    format!(
                        "frame (view {}, phase {}) has {} bytes of pixels, expected {expected_len}",
                        frame.view,
                        frame.phase,
                        frame.rgb.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Encodes and writes one episode: its Parquet rows and its MCAP log.
    pub fn add_episode(&mut self, mut episode: Episode) -> Result<()> {
        self.check_episode(&episode)?;
        episode.frames.sort_by_key(|f| (f.view, f.phase));
        let (width, height) = (self.info.image.width, self.info.image.height);
        let pngs: Vec<Vec<u8>> = episode
            .frames
            .par_iter()
            .map(|f| encode_png(&f.rgb, width, height))
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| DatasetError::invalid(format!("episode {}", episode.id), e))?;
        let randomization = episode.randomization.to_string();
        let task = self.info.task.as_str();
        let rows: Vec<FrameRow> = episode
            .frames
            .iter()
            .zip(pngs)
            .map(|(f, png)| FrameRow {
                episode_id: episode.id,
                split: episode.split.clone(),
                task: task.to_string(),
                view: f.view,
                is_robot_view: self.info.views[usize::from(f.view)].is_robot_view,
                phase: f.phase,
                num_phases: self.info.num_phases,
                png,
                width,
                height,
                count: f.count,
                camera: f.camera,
                randomization: randomization.clone(),
                seed: episode.seed,
            })
            .collect();

        // Episode log: ground truth per phase from the robot view (or the first view).
        let mut ground_truth: BTreeMap<u16, u32> = BTreeMap::new();
        for f in &episode.frames {
            ground_truth.entry(f.phase).or_insert(f.count);
        }
        let log_rel = layout::episode_path(&episode.split, episode.id);
        let log_path = self.root.join(&log_rel);
        if let Some(parent) = log_path.parent() {
            fsutil::create_dir_all(parent)?;
        }
        let partial = fsutil::partial_path(&log_path);
        episode_log::write_episode_log(
            &partial,
            &EpisodeLogInput {
                info: &self.info,
                episode: episode.id,
                split: &episode.split,
                seed: episode.seed,
                images: rows
                    .iter()
                    .map(|r| LoggedImage {
                        key: FrameKey {
                            episode: r.episode_id,
                            view: r.view,
                            phase: r.phase,
                        },
                        png: &r.png,
                        camera: &r.camera,
                    })
                    .collect(),
                ground_truth: ground_truth
                    .iter()
                    .map(|(&phase, &count)| GroundTruth { phase, count })
                    .collect(),
                scene: &episode.scene,
            },
        )?;
        fsutil::rename(&partial, &log_path)?;

        // Parquet rows, rotating shards when the current one is full.
        let split_dir = self.root.join(DATA_DIR).join(&episode.split);
        let state = self.splits.entry(episode.split.clone()).or_default();
        if state.shard.is_none() {
            fsutil::create_dir_all(&split_dir)?;
            let path = self.root.join(layout::shard_partial_path(
                &episode.split,
                state.partials.len(),
            ));
            state.shard = Some(ShardWriter::create(&path)?);
        }
        let shard = state.shard.as_mut().expect("opened above");
        shard.write_episode(&rows)?;
        if shard.episodes() >= self.options.max_episodes_per_shard
            || shard.bytes_written() >= self.options.target_shard_bytes
        {
            let path = state.shard.take().expect("open").finish()?;
            state.partials.push(path);
        }
        for f in &episode.frames {
            state.stats.add_frame(episode.id, f.phase, f.count, &f.rgb);
        }
        state.episodes.push(episode.id);
        self.seen.insert(episode.id);
        self.frames += rows.len();
        Ok(())
    }

    /// Closes the shards, names them, writes stats, info, card and, last, the manifest.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let mut stats = DatasetStats {
            splits: BTreeMap::new(),
        };
        for (split, state) in &mut self.splits {
            if let Some(shard) = state.shard.take() {
                state.partials.push(shard.finish()?);
            }
            let count = state.partials.len();
            for (index, partial) in state.partials.iter().enumerate() {
                fsutil::rename(
                    partial,
                    &self.root.join(layout::shard_path(split, index, count)),
                )?;
            }
            let mut episodes = state.episodes.clone();
            episodes.sort_unstable();
            self.info
                .splits
                .insert(split.clone(), SplitInfo { episodes });
            stats
                .splits
                .insert(split.clone(), state.stats.finish(self.info.num_phases));
        }
        fsutil::write_json_atomic(&self.root.join(STATS_PATH), &stats)?;
        fsutil::write_json_atomic(&self.root.join(INFO_PATH), &self.info)?;
        fsutil::write_atomic(
            &self.root.join(CARD_PATH),
            render_card(&self.info, &stats).as_bytes(),
        )?;
        let manifest = Manifest::build(&self.root)?;
        manifest.write(&self.root)?;
        Ok(WriteSummary {
            root: self.root,
            episodes: self.seen.len(),
            frames: self.frames,
            files: manifest.files.len(),
            bytes: manifest.files.iter().map(|e| e.bytes).sum(),
        })
    }
}
