//! Where a row's embedder came from: its run directory (given, or the shipped reference model
//! with the row's checkpoint) and what that run's `config.json` says about its training.

use std::path::{Path, PathBuf};

use phasebench_train::run_layout;
use phasebench_train::run_layout::Which;
use serde::Deserialize;

/// What the leaderboard shows of a trained embedder's run: the variant (the objective, or the
/// negative sampler of a triplet run) and the training data.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunInfo {
    /// `phase-regression`, or the sampler (`random`, `adjacent`, ...) of a triplet run.
    pub variant: Option<String>,
    /// The training dataset, as the run names it.
    pub training_data: Option<String>,
}

/// The fields of a run's `config.json` read here; the rest is ignored, so that runs of older
/// and newer builds are shown alike.
#[derive(Deserialize)]
struct RunConfig {
    #[serde(default)]
    objective: Option<String>,
    #[serde(default)]
    sampler: Option<String>,
    #[serde(default)]
    data: Option<String>,
}

/// The training runs a leaderboard may describe a row by: every shipped reference model
/// (`models/*/` here) and the runs its caller names (`--runs`), each indexed by the SHA-256 of
/// its best and latest checkpoints. A row is matched by the checkpoint digest it records, never
/// by the path its embedder spec names: a result file is untrusted, and a spec such as
/// `tcn:/home/someone/run` must not make the leaderboard or the site read (and publish) that
/// directory.
#[derive(Debug, Clone, Default)]
pub struct KnownRuns {
    /// `(checkpoint SHA-256, run directory)`.
    runs: Vec<(String, PathBuf)>,
}

impl KnownRuns {
    /// The shipped models and `runs`; a run without a readable checkpoint is left out.
    pub fn new(runs: &[PathBuf]) -> Self {
        let mut all: Vec<(String, PathBuf)> = shipped_models().to_vec();
        for run in runs {
            for which in [Which::Best, Which::Latest] {
                let weights = run_layout::model(run, which);
                if let Ok((_, sha)) = phasebench_dataset::manifest::hash_file(&weights) {
                    all.push((sha, run.clone()));
                }
            }
        }
        Self { runs: all }
    }

    /// The shipped models' names (their directories under `models/`), sorted.
    pub fn shipped_names() -> Vec<String> {
        let mut names: Vec<String> = shipped_models()
            .iter()
            .filter_map(|(_, dir)| dir.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        names.sort();
        names.dedup();
        names
    }

    /// The run whose checkpoint has this digest.
    pub fn find(&self, checkpoint_sha256: Option<&str>) -> Option<&Path> {
        let want = checkpoint_sha256?;
        self.runs
            .iter()
            .find(|(sha, _)| sha == want)
            .map(|(_, dir)| dir.as_path())
    }

    /// The variant and training data of the run with this checkpoint; empty when none is
    /// known or its config is unreadable (a row is ranked on its trials, not on this).
    pub fn run_info(&self, checkpoint_sha256: Option<&str>) -> RunInfo {
        self.find(checkpoint_sha256)
            .map_or_else(RunInfo::default, run_info)
    }
}

/// `(SHA-256 of the best checkpoint's weights, run directory)` of every `models/*/` run here,
/// hashed once per process (every row of every table looks them up).
fn shipped_models() -> &'static [(String, PathBuf)] {
    static MODELS: std::sync::OnceLock<Vec<(String, PathBuf)>> = std::sync::OnceLock::new();
    MODELS.get_or_init(|| {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir("models")
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        dirs.sort();
        dirs.into_iter()
            .filter_map(|dir| {
                let weights = run_layout::model(&dir, Which::Best);
                let (_, sha) = phasebench_dataset::manifest::hash_file(&weights).ok()?;
                Some((sha, dir))
            })
            .collect()
    })
}

/// The variant and training data of a run ([`KnownRuns`] finds it).
fn run_info(run: &Path) -> RunInfo {
    let Some(config) = std::fs::read_to_string(run_layout::config(run))
        .ok()
        .and_then(|text| serde_json::from_str::<RunConfig>(&text).ok())
    else {
        return RunInfo::default();
    };
    RunInfo {
        variant: match config.objective {
            Some(o) if o != "triplet" => Some(o),
            _ => config.sampler,
        },
        training_data: config.data,
    }
}
