//! `phasebench eval offline`: every offline metric of one embedder on one split of a dataset,
//! written as one JSON report.

use std::path::Path;

use phasebench_dataset::{Dataset, DatasetError, DecodedSplit, Task};
use serde::{Deserialize, Serialize};

use crate::embedder::{EmbedError, Embedder, EmbedderInfo, Observation};
use crate::metrics::{
    Alignment, Embeddings, MetricsError, NnStats, ValueOrder, alignment, reference_sequence_nn,
    value_order,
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
    #[serde(deserialize_with = "crate::metrics::nan_if_null")]
    pub accuracy: f64,
    /// Mean |Δphase|.
    #[serde(deserialize_with = "crate::metrics::nan_if_null")]
    pub mean_abs_error: f64,
}

/// The offline report of one embedder on one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfflineReport {
    /// Dataset name and version from `info.json`.
    pub dataset: String,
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
    /// Cross-episode 1-NN over all frames and views.
    pub cross_episode: CrossEpisode,
    /// Nearest-neighbour alignment, per view.
    pub alignment: Vec<Alignment>,
    /// Distance to the goal along robot-view sequences, and its value-order correlation.
    pub value_order: ValueOrder,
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
    let nn = phasebench_train::metrics::cross_episode_nn(&emb.values, emb.dim, &emb.keys);
    let (accuracy, mean_abs_error) =
        phasebench_train::metrics::nn_accuracy_and_error(&nn, &emb.keys);
    Ok(OfflineReport {
        dataset: format!("{} {}", meta.name, meta.version),
        task: meta.task,
        format_version: meta.format_version.clone(),
        split: split.to_string(),
        episodes: meta.splits.get(split).map_or(0, |s| s.episodes.len()),
        num_phases: n,
        robot_view,
        embedder: info,
        reference_sequence: reference_sequence_nn(&emb, n, robot_view, robot_view).map_err(err)?,
        view_table,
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
