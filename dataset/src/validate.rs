//! `phasebench dataset validate`: every check of a dataset's integrity, each problem reported
//! with the file it is in.
//!
//! Checks, in order: `info.json` (parses, format version supported, layout sane); the manifest
//! (present, no entry escapes the dataset, every file's size and SHA-256, no unlisted or partial
//! files); every shard (readable, schema and format version, each episode's rows contiguous:
//! phasebench writes an episode per row group, and any row grouping reads), every column
//! consistent with `info.json`, every image decodes at the declared size); that every
//! (episode, view, phase) row exists exactly once; `stats.json` against recomputed statistics;
//! every MCAP log (readable, names its episode, holds every image, calibration, transform and
//! ground truth, and its images and counts equal the Parquet rows).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use rayon::prelude::*;
use sha2::{Digest, Sha256};

use crate::episode_log::{EpisodeLog, read_episode_log};
use crate::error::DatasetError;
use crate::frame::{FrameKey, FrameRow};
use crate::image::decode_png;
use crate::info::DatasetInfo;
use crate::layout::{
    self, DATA_DIR, EPISODES_DIR, INFO_PATH, MANIFEST_PATH, PARTIAL_SUFFIX, STATS_PATH,
};
use crate::manifest::{Manifest, list_files};
use crate::shard::ShardReader;
use crate::stats::{DatasetStats, SplitAccumulator};

/// One problem found, in one file.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct Problem {
    /// The file (or directory), relative to the dataset root.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

/// The outcome of [`validate`] (`phasebench dataset validate --json` prints it with `ok`).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Report {
    /// Every problem, sorted by file then message.
    pub problems: Vec<Problem>,
    /// Rows checked.
    pub rows: usize,
    /// Images decoded.
    pub images: usize,
    /// Files whose checksum was verified.
    pub files_verified: usize,
    /// Episode logs checked.
    pub episode_logs: usize,
}

impl Report {
    /// Whether the dataset passed.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

struct Checker<'a> {
    root: &'a Path,
    report: Report,
}

impl Checker<'_> {
    fn problem(&mut self, file: impl Into<String>, message: impl Into<String>) {
        self.report.problems.push(Problem {
            file: file.into(),
            message: message.into(),
        });
    }

    /// Reports an error from a lower layer under `file`, stripping the path prefix it repeats.
    fn error(&mut self, file: &str, err: &DatasetError) {
        let text = err.to_string();
        let full = self.root.join(file).display().to_string();
        let message = text
            .strip_prefix(&format!("{full}: "))
            .map_or(text.clone(), str::to_string);
        self.problem(file, message);
    }
}

/// What the shard pass learned about one row, for the cross-checks.
struct RowFacts {
    file: String,
    count: u32,
    png_sha: [u8; 32],
}

/// Validates the dataset at `root`. Never reads or writes outside `root`.
pub fn validate(root: &Path) -> Report {
    let mut c = Checker {
        root,
        report: Report::default(),
    };
    if !root.is_dir() {
        c.problem("", "not a directory");
        return finish(c);
    }

    // info.json: without it nothing else can be checked.
    let info = match DatasetInfo::read(&root.join(INFO_PATH)) {
        Ok(info) => info,
        Err(e) => {
            c.error(INFO_PATH, &e);
            return finish(c);
        }
    };
    if let Err(e) = info.check() {
        c.problem(INFO_PATH, e.to_string());
        return finish(c);
    }

    check_manifest(&mut c);
    let (rows, stats) = check_shards(&mut c, &info);
    check_completeness(&mut c, &info, &rows);
    check_stats(&mut c, &info, &stats);
    check_episode_logs(&mut c, &info, &rows);
    finish(c)
}

fn finish(mut c: Checker<'_>) -> Report {
    c.report.problems.sort();
    c.report.problems.dedup();
    c.report
}

fn check_manifest(c: &mut Checker<'_>) {
    let manifest_path = Manifest::path_in(c.root);
    let bytes = match std::fs::read(&manifest_path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            c.problem(
                MANIFEST_PATH,
                "missing: the dataset is incomplete (was writing interrupted?)",
            );
            return;
        }
        Err(e) => {
            c.problem(MANIFEST_PATH, format!("cannot read: {e}"));
            return;
        }
    };
    let manifest: Manifest = match serde_json::from_slice(&bytes) {
        Ok(m) => m,
        Err(e) => {
            c.problem(MANIFEST_PATH, format!("invalid JSON: {e}"));
            return;
        }
    };
    if let Err(e) = crate::info::check_format_version(&manifest_path, &manifest.format_version) {
        c.error(MANIFEST_PATH, &e);
    }
    let mut listed = BTreeSet::new();
    let mut safe = Vec::new();
    for entry in &manifest.files {
        match layout::check_relative_path(&manifest_path, &entry.path) {
            Ok(()) => {
                if !listed.insert(entry.path.clone()) {
                    c.problem(MANIFEST_PATH, format!("{:?} is listed twice", entry.path));
                }
                safe.push(entry);
            }
            Err(e) => c.error(MANIFEST_PATH, &e),
        }
    }
    let results: Vec<_> = safe
        .par_iter()
        .map(|entry| (entry.path.clone(), Manifest::verify_entry(c.root, entry)))
        .collect();
    for (path, result) in results {
        match result {
            Ok(None) => c.report.files_verified += 1,
            Ok(Some(mismatch)) => c.problem(path, mismatch.to_string()),
            Err(e) => c.error(&path, &e),
        }
    }
    match list_files(c.root) {
        Ok(files) => {
            for file in files.into_iter().filter(|f| !listed.contains(f)) {
                c.problem(file, "not listed in the manifest");
            }
        }
        Err(e) => c.problem("", e.to_string()),
    }
    find_partials(c, c.root.to_path_buf().as_path());
}

fn find_partials(c: &mut Checker<'_>, dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            find_partials(c, &path);
        } else if path.to_string_lossy().ends_with(PARTIAL_SUFFIX) {
            let rel = relative(c.root, &path);
            c.problem(rel, "partial file left by an interrupted write");
        }
    }
}

fn relative(root: &Path, path: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .components()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

/// Shard files of a split found on disk, checked for a consistent `-of-N` naming.
fn split_shards(c: &mut Checker<'_>, split: &str) -> Vec<String> {
    let dir_rel = format!("{DATA_DIR}/{split}");
    let Ok(entries) = std::fs::read_dir(c.root.join(&dir_rel)) else {
        c.problem(dir_rel, "missing: the split has no shard directory");
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| !n.ends_with(PARTIAL_SUFFIX))
        .collect();
    names.sort();
    let mut shards = Vec::new();
    let mut counts = BTreeSet::new();
    let mut indices = BTreeSet::new();
    for name in names {
        let rel = format!("{dir_rel}/{name}");
        match layout::parse_shard_name(&name) {
            Some((index, count)) => {
                counts.insert(count);
                indices.insert(index);
                shards.push(rel);
            }
            None => c.problem(
                rel,
                "not a shard name (expected shard-IIIII-of-NNNNN.parquet)",
            ),
        }
    }
    if counts.len() > 1 {
        c.problem(
            dir_rel.clone(),
            format!("shards disagree on the shard count: {counts:?}"),
        );
    } else if let Some(&count) = counts.first() {
        for index in (0..count).filter(|i| !indices.contains(i)) {
            c.problem(layout::shard_path(split, index, count), "missing shard");
        }
    } else {
        c.problem(dir_rel, "no shards");
    }
    shards
}

fn check_shards(
    c: &mut Checker<'_>,
    info: &DatasetInfo,
) -> (
    BTreeMap<FrameKey, RowFacts>,
    BTreeMap<String, SplitAccumulator>,
) {
    let mut rows: BTreeMap<FrameKey, RowFacts> = BTreeMap::new();
    let mut stats: BTreeMap<String, SplitAccumulator> = BTreeMap::new();
    let (width, height) = (info.image.width, info.image.height);
    for (split, split_info) in &info.splits {
        let episodes: BTreeSet<u64> = split_info.episodes.iter().copied().collect();
        let acc = stats.entry(split.clone()).or_default();
        for file in split_shards(c, split) {
            let reader = match ShardReader::open(&c.root.join(&file)) {
                Ok(reader) => reader,
                Err(e) => {
                    c.error(&file, &e);
                    continue;
                }
            };
            let mut row_offset = 0usize;
            let mut seen: BTreeSet<u64> = BTreeSet::new();
            for group in reader {
                let group: Vec<FrameRow> = match group {
                    Ok(group) => group,
                    Err(e) => {
                        c.error(&file, &e);
                        break;
                    }
                };
                // The reader yields runs of one episode; a second run of an episode means its
                // rows are not contiguous, which streaming readers rely on.
                let episode = group[0].episode_id;
                if !seen.insert(episode) {
                    c.problem(
                        &file,
                        format!(
                            "row {row_offset}: episode {episode} again after other episodes' rows; an episode's rows must be contiguous"
                        ),
                    );
                }
                // Decode every image of the group in parallel.
                let decoded: Vec<Result<Vec<u8>, String>> = group
                    .par_iter()
                    .map(|r| decode_png(&r.png, width, height))
                    .collect();
                for (i, (row, pixels)) in group.iter().zip(decoded).enumerate() {
                    let at = format!("row {} {}", row_offset + i, row.key());
                    c.report.rows += 1;
                    check_row_columns(c, &file, &at, row, (split, &episodes), info);
                    match pixels {
                        Ok(pixels) => {
                            c.report.images += 1;
                            acc.add_frame(row.episode_id, row.phase, row.count, &pixels);
                        }
                        Err(message) => c.problem(&file, format!("{at}: {message}")),
                    }
                    let facts = RowFacts {
                        file: file.clone(),
                        count: row.count,
                        png_sha: Sha256::digest(&row.png).into(),
                    };
                    if let Some(previous) = rows.get(&row.key()) {
                        c.problem(
                            &file,
                            format!(
                                "{at}: duplicate row, {} is also in {}",
                                row.key(),
                                previous.file
                            ),
                        );
                    } else {
                        rows.insert(row.key(), facts);
                    }
                }
                row_offset += group.len();
            }
        }
    }
    (rows, stats)
}

/// The checks of one row's columns against `info.json`: split, task, sizes, view, phase,
/// episode, randomization and camera.
fn check_row_columns(
    c: &mut Checker<'_>,
    file: &str,
    at: &str,
    row: &FrameRow,
    (split, episodes): (&str, &BTreeSet<u64>),
    info: &DatasetInfo,
) {
    let (width, height) = (info.image.width, info.image.height);
    let mut field = |name: &str, found: String, expected: String| {
        if found != expected {
            c.problem(
                file,
                format!("{at}: column {name} is {found}, expected {expected}"),
            );
        }
    };
    field("split", row.split.clone(), split.to_string());
    field("task", row.task.clone(), info.task.to_string());
    field(
        "num_phases",
        row.num_phases.to_string(),
        info.num_phases.to_string(),
    );
    field("width", row.width.to_string(), width.to_string());
    field("height", row.height.to_string(), height.to_string());
    if let Some(view) = info.views.get(usize::from(row.view)) {
        field(
            "is_robot_view",
            row.is_robot_view.to_string(),
            view.is_robot_view.to_string(),
        );
    } else {
        c.problem(
            file,
            format!(
                "{at}: view {} does not exist ({} views)",
                row.view,
                info.views.len()
            ),
        );
    }
    if row.phase >= info.num_phases {
        c.problem(
            file,
            format!(
                "{at}: phase {} out of range (num_phases {})",
                row.phase, info.num_phases
            ),
        );
    }
    if !episodes.contains(&row.episode_id) {
        c.problem(
            file,
            format!(
                "{at}: episode {} is not in split {split:?} of info.json",
                row.episode_id
            ),
        );
    }
    if let Err(e) = serde_json::from_str::<serde_json::Value>(&row.randomization) {
        c.problem(file, format!("{at}: randomization is not JSON: {e}"));
    }
    if row
        .camera
        .world_from_camera
        .iter()
        .chain(&row.camera.intrinsics)
        .any(|v| !v.is_finite())
    {
        c.problem(
            file,
            format!("{at}: camera extrinsics/intrinsics are not finite"),
        );
    }
}

fn check_completeness(
    c: &mut Checker<'_>,
    info: &DatasetInfo,
    rows: &BTreeMap<FrameKey, RowFacts>,
) {
    for (split, split_info) in &info.splits {
        let dir = format!("{DATA_DIR}/{split}");
        for &episode in &split_info.episodes {
            let mut missing = Vec::new();
            for view in 0..info.views.len() {
                let view = u16::try_from(view).expect("checked view count");
                for phase in 0..info.num_phases {
                    let key = FrameKey {
                        episode,
                        view,
                        phase,
                    };
                    if !rows.contains_key(&key) {
                        missing.push(key);
                    }
                }
            }
            if missing.len() == info.frames_per_episode() {
                c.problem(
                    &dir,
                    format!("missing all {} rows of episode {episode}", missing.len()),
                );
            } else {
                for key in missing {
                    c.problem(&dir, format!("missing row {key}"));
                }
            }
            // Views of one phase must agree on the ground truth.
            for phase in 0..info.num_phases {
                let counts: BTreeSet<u32> = rows
                    .range(
                        FrameKey {
                            episode,
                            view: 0,
                            phase: 0,
                        }..=FrameKey {
                            episode,
                            view: u16::MAX,
                            phase: u16::MAX,
                        },
                    )
                    .filter(|(k, _)| k.phase == phase)
                    .map(|(_, f)| f.count)
                    .collect();
                if counts.len() > 1 {
                    c.problem(&dir, format!("episode {episode} phase {phase}: views disagree on the count: {counts:?}"));
                }
            }
        }
    }
    let mut listed_twice = BTreeSet::new();
    let mut seen = BTreeSet::new();
    for split_info in info.splits.values() {
        for &e in &split_info.episodes {
            if !seen.insert(e) {
                listed_twice.insert(e);
            }
        }
    }
    for e in listed_twice {
        c.problem(
            INFO_PATH,
            format!("episode {e} is listed in more than one split"),
        );
    }
}

fn check_stats(
    c: &mut Checker<'_>,
    info: &DatasetInfo,
    recomputed: &BTreeMap<String, SplitAccumulator>,
) {
    let path = c.root.join(STATS_PATH);
    let stored: DatasetStats = match std::fs::read(&path)
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("invalid JSON: {e}")))
    {
        Ok(stats) => stats,
        Err(e) => {
            c.problem(STATS_PATH, e);
            return;
        }
    };
    for (split, acc) in recomputed {
        let expected = acc.finish(info.num_phases);
        let Some(found) = stored.splits.get(split) else {
            c.problem(STATS_PATH, format!("no statistics for split {split:?}"));
            continue;
        };
        let close = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5)
        };
        let same = found.episodes == expected.episodes
            && found.frames == expected.frames
            && found.frames_per_phase == expected.frames_per_phase
            && close(&found.mean_count_per_phase, &expected.mean_count_per_phase)
            && close(&found.pixel_mean, &expected.pixel_mean)
            && close(&found.pixel_std, &expected.pixel_std);
        if !same {
            c.problem(
                STATS_PATH,
                format!(
                    "split {split:?}: statistics do not match the data (stored {} episodes / {} frames, recomputed {} / {})",
                    found.episodes, found.frames, expected.episodes, expected.frames
                ),
            );
        }
    }
}

/// The per-phase records of one episode log: ground truth against the Parquet rows, and a
/// scene state of the dataset's task and phase that counts what the ground truth says.
fn check_log_phases(
    c: &mut Checker<'_>,
    file: &str,
    log: &EpisodeLog,
    episode: u64,
    info: &DatasetInfo,
    rows: &BTreeMap<FrameKey, RowFacts>,
) {
    for phase in 0..info.num_phases {
        let parquet_count = rows
            .get(&FrameKey {
                episode,
                view: 0,
                phase,
            })
            .map(|f| f.count);
        match (log.ground_truth.get(&phase), parquet_count) {
            (None, _) => c.problem(file, format!("no ground truth for phase {phase}")),
            (Some(&logged), Some(count)) if logged != count => c.problem(
                file,
                format!("ground truth of phase {phase} is {logged}, the Parquet rows say {count}"),
            ),
            _ => {}
        }
        match log.scene.get(&phase) {
            None => c.problem(file, format!("no scene state for phase {phase}")),
            Some(scene) if scene.task() != info.task || scene.phase() != phase => c.problem(
                file,
                format!(
                    "scene state at phase {phase} is a {} scene of phase {}",
                    scene.task(),
                    scene.phase()
                ),
            ),
            Some(scene)
                if log
                    .ground_truth
                    .get(&phase)
                    .is_some_and(|&g| g != scene.count()) =>
            {
                c.problem(
                    file,
                    format!(
                        "scene state of phase {phase} counts {}, the ground truth says {}",
                        scene.count(),
                        log.ground_truth[&phase]
                    ),
                );
            }
            Some(_) => {}
        }
    }
}

fn check_episode_logs(
    c: &mut Checker<'_>,
    info: &DatasetInfo,
    rows: &BTreeMap<FrameKey, RowFacts>,
) {
    let mut expected_files = BTreeSet::new();
    for (split, split_info) in &info.splits {
        for &episode in &split_info.episodes {
            expected_files.insert(layout::episode_path(split, episode));
        }
    }
    let results: Vec<_> = info
        .splits
        .iter()
        .flat_map(|(split, s)| s.episodes.iter().map(move |&e| (split.clone(), e)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|(split, episode)| {
            let file = layout::episode_path(&split, episode);
            let log = read_episode_log(&c.root.join(&file));
            (file, split, episode, log)
        })
        .collect();
    for (file, split, episode, log) in results {
        let log = match log {
            Ok(log) => log,
            Err(e) => {
                c.error(&file, &e);
                continue;
            }
        };
        c.report.episode_logs += 1;
        if log.episode_id() != Some(episode) {
            c.problem(
                &file,
                format!(
                    "metadata names episode {:?}, expected {episode}",
                    log.metadata.get("episode_id")
                ),
            );
        }
        if log.metadata.get("split").map(String::as_str) != Some(split.as_str()) {
            c.problem(
                &file,
                format!(
                    "metadata names split {:?}, expected {split:?}",
                    log.metadata.get("split")
                ),
            );
        }
        for view in 0..info.views.len() {
            let view = u16::try_from(view).expect("checked view count");
            for phase in 0..info.num_phases {
                let key = FrameKey {
                    episode,
                    view,
                    phase,
                };
                match log.images.get(&(view, phase)) {
                    None => c.problem(&file, format!("no image for {key}")),
                    Some(png) => {
                        if let Some(facts) = rows.get(&key)
                            && <[u8; 32]>::from(Sha256::digest(png)) != facts.png_sha
                        {
                            c.problem(
                                &file,
                                format!(
                                    "image for {key} differs from the Parquet row in {}",
                                    facts.file
                                ),
                            );
                        }
                    }
                }
                if !log.calibrations.contains(&(view, phase)) {
                    c.problem(&file, format!("no camera calibration for {key}"));
                }
                if !log.transforms.contains(&(view, phase)) {
                    c.problem(&file, format!("no camera transform for {key}"));
                }
            }
        }
        check_log_phases(c, &file, &log, episode, info, rows);
    }
    // Logs on disk for episodes the dataset does not have.
    if let Ok(files) = list_files(c.root) {
        for file in files {
            if file.starts_with(&format!("{EPISODES_DIR}/")) && !expected_files.contains(&file) {
                c.problem(
                    file,
                    "episode log for an episode that is in no split of info.json",
                );
            }
        }
    }
}
