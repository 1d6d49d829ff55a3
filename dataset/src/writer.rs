//! Streaming dataset writer: episodes in, a complete dataset out.
//!
//! Each added episode is encoded (PNG), its MCAP log written to its final place and its rows
//! staged as `.staging/<split>/episode-N.parquet`, each through a `.partial` name and a rename,
//! the staged file last: its presence marks the episode done. `finish` assembles the staged
//! episodes into bounded shards (in episode order, so the result does not depend on how the
//! episodes were produced), writes stats, info and card, removes the staging area and writes
//! the manifest last. A crash at any point leaves a directory with no manifest, which readers
//! and `validate` report as incomplete, and which [`DatasetWriter::resume`] continues.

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
    self, CARD_PATH, DATA_DIR, EPISODES_DIR, INFO_PATH, MANIFEST_PATH, META_DIR,
    SLICE_COMPLETE_PATH, STAGING_DIR, STAGING_INFO_PATH, STATS_PATH,
};
use crate::manifest::Manifest;
use crate::shard::{ShardReader, ShardWriter};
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

/// Writes one dataset. Call [`DatasetWriter::add_episode`] per episode, then
/// [`DatasetWriter::finish`]. Dropping it unfinished leaves an incomplete dataset (no manifest)
/// whose staged episodes [`DatasetWriter::resume`] picks up again.
pub struct DatasetWriter {
    root: PathBuf,
    info: DatasetInfo,
    options: WriterOptions,
    staged: BTreeMap<u64, String>,
}

/// A slice's completion record (`.staging/slice.json`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SliceRecord {
    /// This slice's index, `0..count`.
    pub index: u32,
    /// Slices in the job.
    pub count: u32,
    /// Episodes this slice staged, sorted.
    pub episodes: Vec<u64>,
}

/// Top-level entries a dataset may hold; `--force` removes only these.
const DATASET_ENTRIES: [&str; 6] = [
    META_DIR,
    DATA_DIR,
    EPISODES_DIR,
    CARD_PATH,
    MANIFEST_PATH,
    STAGING_DIR,
];

/// Prepares `root` for a new dataset: creates it, or, if it holds data, refuses unless `force`;
/// with `force` it removes the previous dataset (manifest first, so it never looks complete) but
/// refuses to delete a directory that holds anything that is not part of a dataset.
pub(crate) fn prepare_output_dir(root: &Path, force: bool) -> Result<()> {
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

/// `info` as the writer stores it: writer-owned fields normalized.
fn normalized(mut info: DatasetInfo, options: &WriterOptions) -> DatasetInfo {
    info.format_version = FORMAT_VERSION.to_string();
    info.provenance = options.provenance.clone();
    info.splits.clear();
    info
}

/// Why episodes drawn under `earlier` (called `earlier_name`) cannot join those drawn under
/// `now` (`now_name`): another renderer (the same seeds give other pixels on another
/// rasterizer). `None` when they agree or when either predates the record (format 1.1 and
/// older).
pub(crate) fn renderer_mismatch(
    (earlier, earlier_name): (&Provenance, &str),
    (now, now_name): (&Provenance, &str),
) -> Option<String> {
    match (&earlier.renderer, &now.renderer) {
        (Some(a), Some(b)) if a != b => Some(format!(
            "{earlier_name} was rendered by {a:?}, {now_name} by {b:?}: their pixels would \
             differ (choose the first with WGPU_BACKEND or WGPU_ADAPTER_NAME)"
        )),
        _ => None,
    }
}

/// Whether two infos describe the same generation (provenance aside).
fn same_generation(a: &DatasetInfo, b: &DatasetInfo) -> bool {
    let strip = |i: &DatasetInfo| {
        let mut i = i.clone();
        i.provenance = Provenance::default();
        i
    };
    strip(a) == strip(b)
}

fn read_staged_info(root: &Path) -> Result<DatasetInfo> {
    let path = root.join(STAGING_INFO_PATH);
    let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| DatasetError::json(&path, e))
}

/// Staged episodes under `root`: id -> split, removing leftovers of interrupted writes.
pub(crate) fn scan_staging(root: &Path) -> Result<BTreeMap<u64, String>> {
    let mut staged = BTreeMap::new();
    let dir = root.join(STAGING_DIR);
    let Ok(splits) = std::fs::read_dir(&dir) else {
        return Ok(staged);
    };
    for split in splits {
        let split = split.map_err(|e| DatasetError::io(&dir, e))?;
        if !split.path().is_dir() {
            continue;
        }
        let name = split.file_name().to_string_lossy().into_owned();
        for file in
            std::fs::read_dir(split.path()).map_err(|e| DatasetError::io(split.path(), e))?
        {
            let file = file.map_err(|e| DatasetError::io(split.path(), e))?;
            let file_name = file.file_name().to_string_lossy().into_owned();
            if file_name.ends_with(layout::PARTIAL_SUFFIX) {
                std::fs::remove_file(file.path()).map_err(|e| DatasetError::io(file.path(), e))?;
            } else if let Some(id) = layout::parse_staged_name(&file_name) {
                staged.insert(id, name.clone());
            }
        }
    }
    Ok(staged)
}

impl DatasetWriter {
    /// Starts a dataset at `root`. `info.splits` is ignored (the writer fills it);
    /// `info.format_version` and `info.provenance` are set by the writer.
    pub fn create(root: &Path, info: DatasetInfo, options: WriterOptions) -> Result<Self> {
        let info = normalized(info, &options);
        info.check()?;
        if options.max_episodes_per_shard == 0 {
            return Err(DatasetError::invalid(
                "max_episodes_per_shard",
                "must be at least 1",
            ));
        }
        prepare_output_dir(root, options.force)?;
        fsutil::write_json_atomic(&root.join(STAGING_INFO_PATH), &info)?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
            options,
            staged: BTreeMap::new(),
        })
    }

    /// Continues an interrupted write of the same dataset at `root` (or starts one if `root`
    /// is empty or missing). Episodes already staged are kept: see
    /// [`DatasetWriter::completed`]. Refuses a complete dataset, and a staging area started
    /// with a different configuration.
    pub fn resume(root: &Path, info: DatasetInfo, options: WriterOptions) -> Result<Self> {
        let info = normalized(info, &options);
        if root.join(MANIFEST_PATH).exists() {
            return Err(DatasetError::invalid(
                format!("--resume {}", root.display()),
                "the dataset is already complete; pass --force to regenerate it",
            ));
        }
        if !root.join(STAGING_INFO_PATH).exists() {
            let empty = std::fs::read_dir(root).map_or(true, |mut d| d.next().is_none());
            if empty {
                return Self::create(root, info, options);
            }
            return Err(DatasetError::invalid(
                format!("--resume {}", root.display()),
                "there is no interrupted write to resume here (no .staging/info.json); pass --force to start over",
            ));
        }
        let staged_info = read_staged_info(root)?;
        if let Some(message) = renderer_mismatch(
            (&staged_info.provenance, "the interrupted write"),
            (&info.provenance, "this one"),
        ) {
            return Err(DatasetError::invalid(
                format!("--resume {}", root.display()),
                format!("{message}; pass --force to start over"),
            ));
        }
        if !same_generation(&staged_info, &info) {
            return Err(DatasetError::invalid(
                format!("--resume {}", root.display()),
                "the interrupted write used a different configuration; pass --force to start over",
            ));
        }
        let staged = scan_staging(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
            options,
            staged,
        })
    }

    /// Episodes already written (staged), sorted.
    pub fn completed(&self) -> BTreeSet<u64> {
        self.staged.keys().copied().collect()
    }

    /// The dataset metadata as it stands.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }
    fn check_episode(&self, episode: &Episode) -> Result<()> {
        let what = || format!("episode {}", episode.id);
        layout::check_split_name(&episode.split)?;
        if self.staged.contains_key(&episode.id) {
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
        for (phase, scene) in episode.scene.iter().enumerate() {
            if scene.task() != self.info.task || usize::from(scene.phase()) != phase {
                return Err(DatasetError::invalid(
                    what(),
                    format!(
                        "scene state {phase} is a {} scene of phase {}, expected {} phase {phase}",
                        scene.task(),
                        scene.phase(),
                        self.info.task
                    ),
                ));
            }
            let frame_count = episode
                .frames
                .iter()
                .find(|f| usize::from(f.phase) == phase)
                .map(|f| f.count);
            if frame_count.is_some_and(|c| c != scene.count()) {
                return Err(DatasetError::invalid(
                    what(),
                    format!(
                        "scene state of phase {phase} counts {}, its frames {}",
                        scene.count(),
                        frame_count.unwrap_or_default()
                    ),
                ));
            }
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
                randomization: &episode.randomization,
            },
        )?;
        fsutil::rename(&partial, &log_path)?;

        // The episode's rows, staged: this file's presence marks the episode as done.
        let staged = self
            .root
            .join(layout::staged_episode_path(&episode.split, episode.id));
        if let Some(parent) = staged.parent() {
            fsutil::create_dir_all(parent)?;
        }
        let partial = fsutil::partial_path(&staged);
        let mut shard = ShardWriter::create(&partial)?;
        shard.write_episode(&rows)?;
        shard.finish()?;
        fsutil::rename(&partial, &staged)?;
        self.staged.insert(episode.id, episode.split);
        Ok(())
    }

    /// Copies an episode staged by another writer (a slice) into this one: its staged rows and
    /// its episode log, verbatim.
    pub(crate) fn import_staged(&mut self, slice: &Path, split: &str, episode: u64) -> Result<()> {
        layout::check_split_name(split)?;
        if self.staged.contains_key(&episode) {
            return Err(DatasetError::invalid(
                format!("episode {episode}"),
                format!("staged twice (again from {})", slice.display()),
            ));
        }
        for rel in [
            layout::episode_path(split, episode),
            layout::staged_episode_path(split, episode),
        ] {
            let (from, to) = (slice.join(&rel), self.root.join(&rel));
            if let Some(parent) = to.parent() {
                fsutil::create_dir_all(parent)?;
            }
            let partial = fsutil::partial_path(&to);
            std::fs::copy(&from, &partial).map_err(|e| DatasetError::io(&from, e))?;
            fsutil::rename(&partial, &to)?;
        }
        self.staged.insert(episode, split.to_string());
        Ok(())
    }

    /// Ends a slice of a larger job: leaves the staging area in place and records that the slice
    /// staged every episode it was asked for, for `merge`.
    pub fn finish_slice(self, index: u32, count: u32) -> Result<SliceRecord> {
        let record = SliceRecord {
            index,
            count,
            episodes: self.completed().into_iter().collect(),
        };
        fsutil::write_json_atomic(&self.root.join(SLICE_COMPLETE_PATH), &record)?;
        Ok(record)
    }

    /// Assembles the staged episodes into shards (per split, in episode order, sizes bounded),
    /// writes stats, info and card, removes the staging area and writes, last, the manifest.
    /// The result depends only on the staged episodes, not on how or in how many processes
    /// they were produced.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let mut by_split: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for (&id, split) in &self.staged {
            by_split.entry(split.clone()).or_default().push(id);
        }
        let (width, height) = (self.info.image.width, self.info.image.height);
        let mut stats = DatasetStats {
            splits: BTreeMap::new(),
        };
        let mut frames = 0usize;
        for (split, episodes) in &by_split {
            fsutil::create_dir_all(&self.root.join(DATA_DIR).join(split))?;
            let mut partials: Vec<PathBuf> = Vec::new();
            let mut shard: Option<ShardWriter> = None;
            let mut acc = SplitAccumulator::default();
            for &id in episodes {
                let staged = self.root.join(layout::staged_episode_path(split, id));
                let mut rows = Vec::new();
                for group in ShardReader::open(&staged)? {
                    rows.extend(group?);
                }
                let pixels: Vec<Vec<u8>> = rows
                    .par_iter()
                    .map(|r| crate::image::decode_png(&r.png, width, height))
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|message| DatasetError::Image {
                        location: staged.display().to_string(),
                        message,
                    })?;
                for (row, px) in rows.iter().zip(&pixels) {
                    acc.add_frame(row.episode_id, row.phase, row.count, px);
                }
                if shard.is_none() {
                    let path = self
                        .root
                        .join(layout::shard_partial_path(split, partials.len()));
                    shard = Some(ShardWriter::create(&path)?);
                }
                let writer = shard.as_mut().expect("opened above");
                writer.write_episode(&rows)?;
                frames += rows.len();
                if writer.episodes() >= self.options.max_episodes_per_shard
                    || writer.bytes_written() >= self.options.target_shard_bytes
                {
                    partials.push(shard.take().expect("open").finish()?);
                }
            }
            if let Some(writer) = shard.take() {
                partials.push(writer.finish()?);
            }
            let count = partials.len();
            for (index, partial) in partials.iter().enumerate() {
                fsutil::rename(
                    partial,
                    &self.root.join(layout::shard_path(split, index, count)),
                )?;
            }
            self.info.splits.insert(
                split.clone(),
                SplitInfo {
                    episodes: episodes.clone(),
                },
            );
            stats
                .splits
                .insert(split.clone(), acc.finish(self.info.num_phases));
        }
        fsutil::write_json_atomic(&self.root.join(STATS_PATH), &stats)?;
        fsutil::write_json_atomic(&self.root.join(INFO_PATH), &self.info)?;
        fsutil::write_atomic(
            &self.root.join(CARD_PATH),
            render_card(&self.info, &stats).as_bytes(),
        )?;
        let staging = self.root.join(STAGING_DIR);
        std::fs::remove_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
        let manifest = Manifest::build(&self.root)?;
        manifest.write(&self.root)?;
        Ok(WriteSummary {
            root: self.root,
            episodes: self.staged.len(),
            frames,
            files: manifest.files.len(),
            bytes: manifest.files.iter().map(|e| e.bytes).sum(),
        })
    }
}
