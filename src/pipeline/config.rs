//! The pipeline config (`configs/quickstart.toml`, `configs/paper.toml`): its schema, and the
//! checks that run whole before any work starts, each error naming the file and the key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use phasebench_dataset::Task;
use phasebench_train::data::SamplerKind;
use serde::Deserialize;

/// A pipeline config. Unknown keys are refused.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PipelineConfig {
    /// Name, for the report.
    pub(super) name: String,
    /// Output directory (relative paths: to the working directory).
    pub(super) out: PathBuf,
    /// Datasets by name.
    pub(super) datasets: BTreeMap<String, DatasetConfig>,
    /// Training runs.
    #[serde(default)]
    pub(super) train: Vec<TrainConfig>,
    /// Evaluation.
    pub(super) eval: EvalConfig,
    /// Leaderboard options.
    #[serde(default)]
    pub(super) leaderboard: LeaderboardConfig,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct DatasetConfig {
    pub(super) task: Task,
    pub(super) episodes: u32,
    #[serde(default)]
    pub(super) ood_episodes: u32,
    pub(super) resolution: u32,
    pub(super) seed: u64,
    #[serde(default)]
    pub(super) msaa: Option<u32>,
    /// The world version to generate (`phasebench datagen --world-version`; default the
    /// newest). Keep it the suites' `world_version`, so that models trained on the dataset are
    /// benchmarked in the worlds they were trained on.
    #[serde(default)]
    pub(super) world_version: Option<u32>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TrainConfig {
    pub(super) name: String,
    /// A key of `datasets`.
    pub(super) data: String,
    pub(super) sampler: SamplerKind,
    pub(super) epochs: usize,
    pub(super) steps_per_epoch: usize,
    pub(super) seed: u64,
    #[serde(default)]
    pub(super) conv_init: Option<String>,
    #[serde(default)]
    pub(super) lr: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EvalConfig {
    /// Closed-loop suites (built-in ids).
    pub(super) suites: Vec<String>,
    /// Trials per goal (a reduced run); absent: the full suites.
    #[serde(default)]
    pub(super) tasks_per_goal: Option<u32>,
    /// Embedders every suite runs (oracle, pixels, random-init, ...).
    pub(super) baselines: Vec<String>,
    /// Reference runs by task: one (`counting = "models/tcn-counting-64"`) or several
    /// (`counting = ["models/a", "models/b"]`).
    #[serde(default)]
    pub(super) reference_models: BTreeMap<Task, ReferenceRuns>,
    /// Held-out split of the offline metrics (none: no offline stage).
    #[serde(default)]
    pub(super) offline_split: Option<String>,
    /// Trials in flight.
    #[serde(default)]
    pub(super) concurrency: Option<usize>,
}

/// One reference run of a task, or several.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub(super) enum ReferenceRuns {
    /// `counting = "models/a"`.
    One(PathBuf),
    /// `counting = ["models/a", "models/b"]`.
    Many(Vec<PathBuf>),
}

impl ReferenceRuns {
    /// The runs, in the order given.
    pub(super) fn paths(&self) -> &[PathBuf] {
        match self {
            Self::One(p) => std::slice::from_ref(p),
            Self::Many(v) => v,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LeaderboardConfig {
    #[serde(default = "default_resamples")]
    pub(super) resamples: usize,
    #[serde(default)]
    pub(super) seed: u64,
}

fn default_resamples() -> usize {
    phasebench_benchmarks::leaderboard::DEFAULT_RESAMPLES
}

impl Default for LeaderboardConfig {
    fn default() -> Self {
        Self {
            resamples: default_resamples(),
            seed: 0,
        }
    }
}

/// Reads and checks the config; every error names the file and the key.
pub(super) fn load_config(path: &Path) -> Result<PipelineConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let cfg: PipelineConfig =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    check_datasets(&cfg)
        .and_then(|()| check_train(&cfg))
        .and_then(|()| check_eval(&cfg))
        .map_err(|(key, why)| anyhow::anyhow!("{}: {key}: {why}", path.display()))?;
    Ok(cfg)
}

/// A key of the config and what is wrong with it.
type Invalid = (String, String);

fn check_datasets(cfg: &PipelineConfig) -> Result<(), Invalid> {
    if cfg.datasets.is_empty() {
        return Err(("datasets".into(), "at least one dataset is needed".into()));
    }
    for (name, d) in &cfg.datasets {
        if d.episodes < 4 {
            return Err((
                format!("datasets.{name}.episodes"),
                format!(
                    "{}: at least 4 (train, val and test need episodes)",
                    d.episodes
                ),
            ));
        }
        let range = phasebench_dataset::image::RESOLUTION_RANGE;
        if !range.contains(&d.resolution) {
            return Err((
                format!("datasets.{name}.resolution"),
                format!(
                    "{}: {} to {} pixels",
                    d.resolution,
                    range.start(),
                    range.end()
                ),
            ));
        }
        if let Some(w) = d.world_version
            && let Err(e) = phasebench_datagen::WorldVersion::try_from(w)
        {
            return Err((format!("datasets.{name}.world_version"), e));
        }
        if let Some(m) = d.msaa
            && m != 1
            && m != 4
        {
            return Err((format!("datasets.{name}.msaa"), format!("{m}: 1 or 4")));
        }
    }
    Ok(())
}

fn check_train(cfg: &PipelineConfig) -> Result<(), Invalid> {
    let mut names = std::collections::BTreeSet::new();
    for (i, t) in cfg.train.iter().enumerate() {
        if !cfg.datasets.contains_key(&t.data) {
            return Err((
                format!("train[{i}].data"),
                format!(
                    "{:?} is not a dataset of this config ({})",
                    t.data,
                    cfg.datasets.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        if !names.insert(t.name.clone()) || t.name.is_empty() || t.name.contains('/') {
            return Err((
                format!("train[{i}].name"),
                format!("{:?}: names must be unique, non-empty, without '/'", t.name),
            ));
        }
        if t.epochs == 0 || t.steps_per_epoch == 0 {
            return Err((
                format!("train[{i}]"),
                "epochs and steps_per_epoch must be at least 1".into(),
            ));
        }
    }
    Ok(())
}

fn check_eval(cfg: &PipelineConfig) -> Result<(), Invalid> {
    for (i, id) in cfg.eval.suites.iter().enumerate() {
        let suite = phasebench_benchmarks::suite::Suite::load(id)
            .map_err(|e| (format!("eval.suites[{i}]"), e.to_string()))?;
        // Models trained on a dataset are benchmarked in the worlds they were trained on.
        for (name, d) in cfg
            .datasets
            .iter()
            .filter(|(_, d)| d.task == suite.spec.task)
        {
            let version = d
                .world_version
                .unwrap_or(phasebench_datagen::WORLD_VERSION.number());
            if d.resolution != suite.spec.image_size {
                return Err((
                    format!("datasets.{name}.resolution"),
                    format!(
                        "{}, but suite {id} (eval.suites[{i}]) renders its trials at {} px: \
                         a model trained on it would be benchmarked on images of another size; \
                         set resolution = {} or use a suite of {} px",
                        d.resolution, suite.spec.image_size, suite.spec.image_size, d.resolution
                    ),
                ));
            }
            if version != suite.spec.world_version {
                return Err((
                    format!("datasets.{name}.world_version"),
                    format!(
                        "{version}{}, but suite {id} (eval.suites[{i}]) is defined on world version {}: set world_version = {} or use a suite of world version {version}",
                        if d.world_version.is_none() {
                            " (the default)"
                        } else {
                            ""
                        },
                        suite.spec.world_version,
                        suite.spec.world_version
                    ),
                ));
            }
        }
        if let Some(n) = cfg.eval.tasks_per_goal
            && (n == 0 || n > suite.spec.trials_per_goal)
        {
            return Err((
                "eval.tasks_per_goal".into(),
                format!(
                    "{n}: {id} has 1 to {} tasks per goal",
                    suite.spec.trials_per_goal
                ),
            ));
        }
    }
    for (i, b) in cfg.eval.baselines.iter().enumerate() {
        b.parse::<phasebench_eval::embedder::EmbedderSpec>()
            .map_err(|e| (format!("eval.baselines[{i}]"), e.to_string()))?;
    }
    for (task, runs) in &cfg.eval.reference_models {
        for run in runs.paths() {
            if !phasebench_train::run_layout::is_run(run) {
                return Err((
                    format!("eval.reference_models.{task}"),
                    format!(
                        "{}: not a training run (no config.json and checkpoints/ there)",
                        run.display()
                    ),
                ));
            }
        }
    }
    if let Some(split) = &cfg.eval.offline_split
        && !["test", "test_ood", "val"].contains(&split.as_str())
    {
        return Err((
            "eval.offline_split".into(),
            format!("{split:?}: test, test_ood or val"),
        ));
    }
    if cfg.leaderboard.resamples == 0 {
        return Err(("leaderboard.resamples".into(), "at least 1".into()));
    }
    Ok(())
}
