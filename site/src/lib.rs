//! The static site: leaderboard tables, the paper's figures, a page per embedder, dataset cards
//! and how to submit results, generated from benchmark result files.
//!
//! It only reads: result files and offline reports (through `phasebench-benchmarks`), training
//! runs' `config.json`/`metrics.csv`, and datasets for their cards; it runs no benchmark. The
//! output opens from `file://` with no server and no network: every style sheet, script and
//! image is a file beside the pages, referenced by a relative path. [`figures`] draws the
//! figures (also on their own, for `lab/scripts/figures/`), [`plot`] the chart kinds.

pub mod figures;
pub mod pages;
pub mod plot;

use std::path::{Path, PathBuf};

/// Errors building the site, naming the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum SiteError {
    /// A file could not be read, parsed or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The results could not be aggregated.
    #[error(transparent)]
    Leaderboard(#[from] phasebench_benchmarks::leaderboard::LeaderboardError),
    /// A dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] phasebench_dataset::DatasetError),
    /// A training run's file (`metrics.csv`) could not be read; the message names it.
    #[error(transparent)]
    Training(#[from] phasebench_train::training::TrainError),
}

impl SiteError {
    /// A [`SiteError::File`].
    pub fn file(path: &Path, e: impl std::fmt::Display) -> Self {
        Self::File {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

/// Writes `bytes` to `path` through a temporary name in the same directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SiteError> {
    phasebench_dataset::fsutil::write_atomic(path, bytes).map_err(|e| SiteError::file(path, e))
}

/// What a site is built from.
#[derive(Debug, Clone, Default)]
pub struct SiteInputs {
    /// Result directories (result files and offline reports, searched recursively).
    pub results: Vec<PathBuf>,
    /// Datasets to describe (a card and a contact sheet each).
    pub datasets: Vec<PathBuf>,
    /// Training runs whose curves are drawn (besides the `tcn:RUN` embedders' own runs).
    pub runs: Vec<PathBuf>,
    /// Directories of re-run records that mark rows as re-run (`None`: the repository's own,
    /// `phasebench_benchmarks::leaderboard::DEFAULT_RERUNS`).
    pub reruns: Option<Vec<PathBuf>>,
    /// Bootstrap options of the leaderboard.
    pub options: phasebench_benchmarks::leaderboard::Options,
}

/// Builds the site into `out` (created; existing files in it are replaced only with `force`).
/// Returns the pages written, sorted.
pub fn build(inputs: &SiteInputs, out: &Path, force: bool) -> Result<Vec<PathBuf>, SiteError> {
    if out.join("index.html").exists() && !force {
        return Err(SiteError::file(
            &out.join("index.html"),
            "already exists; pass --force to rebuild the site",
        ));
    }
    pages::build(inputs, out)
}
