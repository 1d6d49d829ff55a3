//! Where a row's embedder came from: its run directory (given, or the shipped reference model
//! with the row's checkpoint) and what that run's `config.json` says about its training.

use std::path::{Path, PathBuf};

use phasebench_train::run_layout;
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

/// The run a `tcn:RUN[@latest]` spec names, as written (readable here or not).
pub fn spec_run(spec: &str) -> Option<&Path> {
    let run = spec.strip_prefix("tcn:")?;
    Some(Path::new(run.strip_suffix("@latest").unwrap_or(run)))
}

/// The run directory of a trained embedder: `RUN` of `tcn:RUN` when it is readable here, else
/// the shipped reference model (`models/*/`) whose best checkpoint has the row's SHA-256 (result
/// files name the run as it was when they were written).
pub fn run_dir(spec: &str, checkpoint_sha256: Option<&str>) -> Option<PathBuf> {
    let run = spec_run(spec)?;
    if run_layout::config(run).is_file() {
        return Some(run.to_path_buf());
    }
    let want = checkpoint_sha256?;
    shipped_models()
        .iter()
        .find(|(sha, _)| sha == want)
        .map(|(_, dir)| dir.clone())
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
                let weights = run_layout::model(&dir, phasebench_train::inference::Which::Best);
                let (_, sha) = phasebench_dataset::manifest::hash_file(&weights).ok()?;
                Some((sha, dir))
            })
            .collect()
    })
}

/// The variant and training data of a trained embedder whose run is found ([`run_dir`]);
/// empty when it is not, or its config is unreadable (a row is ranked on its trials, not on
/// this).
pub fn run_info(spec: &str, checkpoint_sha256: Option<&str>) -> RunInfo {
    let Some(run) = run_dir(spec, checkpoint_sha256) else {
        return RunInfo::default();
    };
    let Some(config) = std::fs::read_to_string(run_layout::config(&run))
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
