//! `phasebench eval offline`: every offline metric of one embedder on one split of a dataset,
//! written as one JSON report.

use std::path::Path;

use phasebench_dataset::{Dataset, DatasetError, DecodedSplit, Task};
use serde::{Deserialize, Serialize};

use crate::embedder::{EmbedError, Embedder, EmbedderInfo, Observation};
use phasebench_metrics::{
    Alignment, Embeddings, MetricsError, NnStats, ValueOrder, alignment, alignment_of,
    mean_reference_nn, reference_sequence_nn, value_order, value_order_of,
};

/// Errors of an offline evaluation.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// Reading the dataset failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The embedder failed.
    #[error(transparent)]
    Embed(#[from] EmbedError),
    /// The split does not make complete sequences.
    #[error("{split}: {source}")]
    Metrics {
        /// The split.
        split: String,
        /// What is wrong.
        source: MetricsError,
    },
    /// The dataset has no robot view.
    #[error("{}: no view is marked is_robot_view in info.json", .0.display())]
    NoRobotView(std::path::PathBuf),
}

/// Cross-episode 1-NN over every frame of every view (what training reports on `val`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossEpisode {
    /// Exact-phase accuracy.
    #[serde(deserialize_with = "phasebench_metrics::nan_if_null")]
    pub accuracy: f64,
    /// Mean |Δphase|.
    #[serde(deserialize_with = "phasebench_metrics::nan_if_null")]
    pub mean_abs_error: f64,
}

/// Queries against the per-phase mean of several robot-view demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeanReference {
    /// The views whose images of a phase are averaged into its query, the robot's first
    /// (format 6; a format-5 entry reads as the robot view alone).
    #[serde(default)]
    pub query_views: Vec<u16>,
    /// Demonstrations averaged into the reference.
    pub demonstrations: usize,
    /// The 1-NN against it; `pairs` counts the query episodes.
    pub nn: NnStats,
}

/// The query view sets a report scores: the robot's view alone, then the robot's with the others
/// added in index order (`[3], [3, 0], [3, 0, 1], ...`): a robot that looks from that many
/// viewpoints before each decision.
pub fn query_view_sets(robot_view: u16, views: &[u16]) -> Vec<Vec<u16>> {
    let mut set = vec![robot_view];
    let mut sets = vec![set.clone()];
    for &v in views.iter().filter(|&&v| v != robot_view) {
        set.push(v);
        sets.push(set.clone());
    }
    sets
}

/// The demonstration counts a report scores: 1, 2, 4, ... below `others` (the episodes other than
/// a query's), then `others` itself.
pub fn demonstration_counts(others: usize) -> Vec<usize> {
    let mut counts: Vec<usize> = std::iter::successors(Some(1usize), |k| k.checked_mul(2))
        .take_while(|&k| k < others)
        .collect();
    if others > 0 {
        counts.push(others);
    }
    counts
}

/// The offline report of one embedder on one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfflineReport {
    /// The report's own format: [`REPORT_FORMAT`]; reports without it are format 1
    /// ([`OfflineReport::from_json`] reads both).
    #[serde(default = "format_1")]
    pub report_format: u32,
    /// Dataset name and version from `info.json`.
    pub dataset: String,
    /// The dataset's content digest ([`phasebench_dataset::manifest::Manifest::content_sha256`]): which
    /// files exactly were scored (format 3; `None` before).
    #[serde(default)]
    pub dataset_sha256: Option<String>,
    /// The simulator world version that generated it (`info.json`'s generator; format 3).
    #[serde(default)]
    pub world_version: Option<u32>,
    /// The dataset's task (from `info.json`): the leaderboard's and the site's tables are per
    /// task.
    pub task: Task,
    /// Its format version.
    pub format_version: String,
    /// The split.
    pub split: String,
    /// Episodes in it.
    pub episodes: usize,
    /// Phases per sequence.
    pub num_phases: u16,
    /// The robot's view (the policy's query and reference view).
    pub robot_view: u16,
    /// The embedder.
    pub embedder: EmbedderInfo,
    /// The policy's question: robot-view queries against robot-view reference sequences.
    pub reference_sequence: NnStats,
    /// The same for every (query view, reference view), row-major by query view.
    pub view_table: Vec<NnStats>,
    /// The policy's question against references averaged over 1, 2, 4, ... demonstrations and
    /// over all the other episodes ([`mean_reference_nn`]; format 5, empty before); then
    /// (format 6) with queries averaged over 2, 3, ... views ([`query_view_sets`]) against
    /// one demonstration and against all the others.
    #[serde(default)]
    pub mean_reference: Vec<MeanReference>,
    /// Cross-episode 1-NN over all frames and views.
    pub cross_episode: CrossEpisode,
    /// Nearest-neighbour alignment, per view.
    pub alignment: Vec<Alignment>,
    /// Distance to the goal along robot-view sequences, and its value-order correlation.
    pub value_order: ValueOrder,
}

/// The offline report format. 2 (issue #24): Kendall's τ and the VOC average every pair,
/// an undefined correlation counted as 0; format 1 averaged the defined pairs only. 3: adds the
/// dataset's content digest and world version, and τ and the VOC per query episode (what their
/// intervals resample); a format-2 report reads with those empty. 4 (issue #21): adds each 1-NN
/// table's accuracy per query episode (`accuracy_per_episode`, what its interval resamples); a
/// format-3 report reads with it empty. 5: adds the mean references (`mean_reference`); a
/// format-4 report reads with them empty. 6: adds queries averaged over views (each entry's
/// `query_views`); a format-5 report's entries read as the robot view alone.
pub const REPORT_FORMAT: u32 = 6;

fn format_1() -> u32 {
    1
}

impl OfflineReport {
    /// Reads a report written by any phasebench: a format-1 report's τ and VOC are converted
    /// to format 2's convention exactly (the mean over defined pairs times their share, since
    /// undefined pairs now add 0); a format this build does not know is refused.
    #[expect(clippy::cast_precision_loss, reason = "pair counts far below 2^52")]
    pub fn from_json(text: &str) -> Result<Self, String> {
        let mut report: Self = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if report.report_format < 6 {
            let robot = report.robot_view;
            for m in &mut report.mean_reference {
                m.query_views = vec![robot];
            }
        }
        match report.report_format {
            2..=REPORT_FORMAT => report.report_format = REPORT_FORMAT,
            1 => {
                let all_pairs = |mean: f64, pairs: usize, undefined: usize| {
                    if pairs == 0 {
                        mean
                    } else if undefined == pairs {
                        0.0
                    } else {
                        mean * (pairs - undefined) as f64 / pairs as f64
                    }
                };
                for a in &mut report.alignment {
                    a.kendall_tau = all_pairs(a.kendall_tau, a.pairs, a.tau_undefined);
                }
                let v = &mut report.value_order;
                v.voc = all_pairs(v.voc, v.pairs, v.voc_undefined);
                report.report_format = REPORT_FORMAT;
            }
            other => {
                return Err(format!(
                    "offline report format {other}; this phasebench reads 1 to {REPORT_FORMAT}"
                ));
            }
        }
        Ok(report)
    }
}

/// Embeds every image of `split` in batches of 64: `[N, dim]`.
pub fn embed_split(
    embedder: &dyn Embedder,
    split: &DecodedSplit,
) -> Result<Embeddings, EmbedError> {
    let indices: Vec<usize> = (0..split.len()).collect();
    let mut values = Vec::with_capacity(split.len() * embedder.dim());
    for chunk in indices.chunks(64) {
        let observations: Vec<Observation<'_>> = chunk
            .iter()
            .map(|&i| Observation {
                image: split.image(i),
                count: split.counts[i],
            })
            .collect();
        values.extend(embedder.embed_observations(&observations, [split.height, split.width])?);
    }
    Ok(Embeddings {
        dim: embedder.dim(),
        values,
        keys: split.keys.clone(),
    })
}

/// Every offline metric of `embedder` on split `split` of the dataset at `root`.
pub fn evaluate(
    root: &Path,
    split: &str,
    embedder: &dyn Embedder,
    info: EmbedderInfo,
) -> Result<OfflineReport, OfflineError> {
    let ds = Dataset::open(root)?;
    let meta = ds.info();
    let robot_view = meta
        .views
        .iter()
        .find(|v| v.is_robot_view)
        .map(|v| v.index)
        .ok_or_else(|| OfflineError::NoRobotView(root.to_path_buf()))?;
    let decoded = ds.load_split(split)?;
    let emb = embed_split(embedder, &decoded)?;
    let n = meta.num_phases;
    let err = |source| OfflineError::Metrics {
        split: split.to_string(),
        source,
    };
    let views: Vec<u16> = meta.views.iter().map(|v| v.index).collect();
    let mut view_table = Vec::new();
    for &q in &views {
        for &r in &views {
            view_table.push(reference_sequence_nn(&emb, n, q, r).map_err(err)?);
        }
    }
    let robot_episodes = emb
        .keys
        .iter()
        .filter(|k| k.view == robot_view && k.phase == 0)
        .count();
    let others = robot_episodes.saturating_sub(1);
    let robot_alone = demonstration_counts(others)
        .into_iter()
        .map(|demonstrations| (vec![robot_view], demonstrations));
    let several_views = query_view_sets(robot_view, &views)
        .into_iter()
        .skip(1)
        .flat_map(|set| {
            let mut counts = vec![1, others];
            counts.dedup();
            counts.retain(|&k| k > 0);
            counts.into_iter().map(move |k| (set.clone(), k))
        });
    let mean_reference = robot_alone
        .chain(several_views)
        .map(|(query_views, demonstrations)| {
            mean_reference_nn(&emb, n, &query_views, robot_view, demonstrations).map(|nn| {
                MeanReference {
                    query_views,
                    demonstrations,
                    nn,
                }
            })
        })
        .collect::<Result<_, _>>()
        .map_err(err)?;
    let nn = phasebench_metrics::cross_episode_nn(&emb.values, emb.dim, &emb.keys);
    let (accuracy, mean_abs_error) = phasebench_metrics::nn_accuracy_and_error(&nn, &emb.keys);
    Ok(OfflineReport {
        report_format: REPORT_FORMAT,
        dataset: format!("{} {}", meta.name, meta.version),
        dataset_sha256: Some(ds.manifest().content_sha256()),
        world_version: meta.world_version(),
        task: meta.task,
        format_version: meta.format_version.clone(),
        split: split.to_string(),
        episodes: meta.splits.get(split).map_or(0, |s| s.episodes.len()),
        num_phases: n,
        robot_view,
        embedder: info,
        reference_sequence: reference_sequence_nn(&emb, n, robot_view, robot_view).map_err(err)?,
        view_table,
        mean_reference,
        cross_episode: CrossEpisode {
            accuracy,
            mean_abs_error,
        },
        alignment: views
            .iter()
            .map(|&v| alignment(&emb, n, v))
            .collect::<Result<_, _>>()
            .map_err(err)?,
        value_order: value_order(&emb, n, robot_view, robot_view).map_err(err)?,
    })
}

/// The label-free report of one embedder on one camera of a LeRobot dataset
/// (`eval offline --data lerobot:DIR`): with no phase labels the frame order is the progress.
///
/// Conventions (OpenGVL's for the VOC): an episode's frames in `frame_index` order; the
/// *value-order correlation* of a (query, goal) pair of different episodes of one task is
/// Spearman's ρ of (frame index, −distance to the goal's last frame), and Kendall's τ-b of
/// (frame index, the index of its nearest frame in the other episode) measures the alignment;
/// an undefined correlation (constant distances, every frame aligned to one frame) counts as
/// 0. Every ordered pair of different episodes that share a task is scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceReport {
    /// [`SEQUENCE_REPORT_FORMAT`].
    pub report_format: u32,
    /// The dataset directory as given.
    pub dataset: String,
    /// `lerobot v3.0`.
    pub source: String,
    /// The digest of every file of the dataset.
    pub dataset_sha256: String,
    /// The camera feature scored.
    pub camera: String,
    /// The split of `info.json` scored, `None` for every episode.
    pub split: Option<String>,
    /// Episodes scored.
    pub episodes: usize,
    /// Frames embedded.
    pub frames: usize,
    /// Task -> episodes with it.
    pub tasks: std::collections::BTreeMap<String, usize>,
    /// The images as embedded, `[height, width]` (after `--resize`).
    pub image: [u32; 2],
    /// The embedder.
    pub embedder: EmbedderInfo,
    /// Nearest-neighbour alignment between episodes of one task.
    pub alignment: Alignment,
    /// Distance to another episode's last frame, and its value-order correlation.
    pub value_order: ValueOrder,
}

/// The sequence report's format.
pub const SEQUENCE_REPORT_FORMAT: u32 = 1;

/// Every label-free metric of `embedder` on `imported` (see [`SequenceReport`]).
pub fn evaluate_sequences(
    imported: &phasebench_dataset::lerobot::read::Imported,
    dataset: &str,
    split: Option<&str>,
    embedder: &dyn Embedder,
    info: EmbedderInfo,
) -> Result<SequenceReport, OfflineError> {
    let frames = &imported.frames;
    let emb = embed_split(embedder, frames)?;
    let err = |source| OfflineError::Metrics {
        split: split.unwrap_or("all episodes").to_string(),
        source,
    };
    let seqs = emb.ordered_sequences().map_err(err)?;
    let view = phasebench_metrics::of_view(&seqs, 0).map_err(err)?;
    let task = |e: u64| imported.tasks.get(&e);
    let same_task = |a: u64, b: u64| task(a) == task(b);
    let mut tasks = std::collections::BTreeMap::new();
    for &(e, _) in &view {
        *tasks
            .entry(task(e).cloned().unwrap_or_default())
            .or_insert(0) += 1;
    }
    Ok(SequenceReport {
        report_format: SEQUENCE_REPORT_FORMAT,
        dataset: dataset.to_string(),
        source: format!("lerobot {}", imported.info.codebase_version),
        dataset_sha256: imported.dataset_sha256.clone(),
        camera: imported.cameras[0].clone(),
        split: split.map(str::to_string),
        episodes: view.len(),
        frames: frames.len(),
        tasks,
        image: [frames.height, frames.width],
        embedder: info,
        alignment: alignment_of(&emb, &view, 0, &same_task),
        value_order: value_order_of(&emb, &view, &view, [0, 0], &same_task),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_view_sets_grow_from_the_robot_view() {
        assert_eq!(
            query_view_sets(3, &[0, 1, 2, 3]),
            [vec![3], vec![3, 0], vec![3, 0, 1], vec![3, 0, 1, 2]]
        );
        assert_eq!(query_view_sets(0, &[0]), [vec![0]]);
    }

    #[test]
    fn demonstration_counts_double_up_to_all_the_others() {
        assert_eq!(demonstration_counts(79), [1, 2, 4, 8, 16, 32, 64, 79]);
        assert_eq!(demonstration_counts(4), [1, 2, 4]);
        assert_eq!(demonstration_counts(1), [1]);
        assert!(demonstration_counts(0).is_empty());
    }

    #[test]
    fn a_format_1_report_is_read_with_undefined_pairs_as_zero() {
        // A committed report written before format 2 (no report_format): its tau and VOC were
        // means over the defined pairs only.
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results/offline/counting-v3-pixels-format-1.json");
        let text = std::fs::read_to_string(&path).unwrap();
        let raw: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(raw.get("report_format").is_none());
        let r = OfflineReport::from_json(&text).unwrap();
        assert_eq!(r.report_format, REPORT_FORMAT);
        for (a, old) in r.alignment.iter().zip(raw["alignment"].as_array().unwrap()) {
            let (tau, pairs, undefined) = (
                old["kendall_tau"].as_f64().unwrap(),
                old["pairs"].as_f64().unwrap(),
                old["tau_undefined"].as_f64().unwrap(),
            );
            assert!(
                undefined > 0.0,
                "the pixels embedder leaves pairs undefined"
            );
            assert!((a.kendall_tau - tau * (pairs - undefined) / pairs).abs() < 1e-12);
        }
        // Written again, it is format 2 and reads back unchanged.
        let again = OfflineReport::from_json(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(again, r);
        // A format from the future is refused by number.
        let future = text.replacen('{', "{\"report_format\": 9, ", 1);
        let e = OfflineReport::from_json(&future).unwrap_err();
        assert!(e.contains("format 9"), "{e}");
    }
}
