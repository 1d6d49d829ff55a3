//! The on-disk layout of a training run: every path of a run directory lives here, and nowhere
//! else (the counterpart of `phasebench_dataset::layout`).
//!
//! ```text
//! RUN/config.json                  TrainConfig (typed, complete)
//! RUN/metrics.csv                  one row per epoch
//! RUN/checkpoints/latest/{model.bpk, optimizer.bpk, state.json}
//! RUN/checkpoints/best/{model.bpk, state.json}
//! ```

use std::path::{Path, PathBuf};

/// Which checkpoint of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// Best validation 1-NN accuracy.
    Best,
    /// Last epoch.
    Latest,
}

/// The run's complete training configuration, relative to the run directory.
pub const CONFIG_PATH: &str = "config.json";
/// Its learning curve: a header and one row per evaluated epoch.
pub const METRICS_PATH: &str = "metrics.csv";
/// The directory of the run's checkpoints.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// A checkpoint's weights, relative to the checkpoint directory.
pub const MODEL_FILE: &str = "model.bpk";
/// A checkpoint's optimizer state (latest only).
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
/// A checkpoint's epoch, steps and metrics.
pub const STATE_FILE: &str = "state.json";

/// `RUN/config.json`.
pub fn config(run: &Path) -> PathBuf {
    run.join(CONFIG_PATH)
}

/// `RUN/metrics.csv`.
pub fn metrics(run: &Path) -> PathBuf {
    run.join(METRICS_PATH)
}

/// `RUN/checkpoints/{best,latest}`.
pub fn checkpoint(run: &Path, which: Which) -> PathBuf {
    run.join(CHECKPOINTS_DIR).join(match which {
        Which::Best => "best",
        Which::Latest => "latest",
    })
}

/// `RUN/checkpoints/{best,latest}/model.bpk`: the file an embedder's checkpoint hash covers.
pub fn model(run: &Path, which: Which) -> PathBuf {
    checkpoint(run, which).join(MODEL_FILE)
}

/// Whether `dir` looks like a training run (its config and checkpoint directory exist).
pub fn is_run(dir: &Path) -> bool {
    config(dir).is_file() && dir.join(CHECKPOINTS_DIR).is_dir()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_the_documented_ones() {
        let run = Path::new("runs/x");
        assert_eq!(config(run), Path::new("runs/x/config.json"));
        assert_eq!(metrics(run), Path::new("runs/x/metrics.csv"));
        assert_eq!(
            model(run, Which::Best),
            Path::new("runs/x/checkpoints/best/model.bpk")
        );
        assert_eq!(
            checkpoint(run, Which::Latest),
            Path::new("runs/x/checkpoints/latest")
        );
        assert!(!is_run(run));
    }
}
