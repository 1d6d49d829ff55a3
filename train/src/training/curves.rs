//! Learning curves: `metrics.csv`, one row per epoch (epoch 0: the untrained network), its one
//! writer ([`MetricsWriter`]) and its one reader ([`read_metrics_file`], by header).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::validation::Validation;
use super::{TrainError, ckpt_err};
use crate::run_layout;

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epoch, 1-based; 0 is the untrained network.
    pub epoch: usize,
    /// Optimizer steps so far.
    pub steps: usize,
    /// Mean training loss of the epoch.
    pub train_loss: f64,
    /// Validation triplet loss.
    pub val_loss: f64,
    /// Fraction of validation triplets violating the margin (the paper's validation error).
    pub val_violation_rate: f64,
    /// Cross-episode 1-NN phase accuracy on the validation split.
    pub val_nn_accuracy: f64,
    /// Mean |phase difference| of the cross-episode 1-NN on the validation split.
    #[serde(default)]
    pub val_nn_phase_error: f64,
    /// Mean squared distance of the validation embeddings to their centroid: 1 for unit
    /// vectors spread evenly, 0 when every image embeds alike (collapse).
    pub val_spread: f64,
    /// Training images per second this epoch.
    pub images_per_s: f64,
    /// Wall-clock seconds of this epoch (training + validation).
    pub epoch_s: f64,
    /// Reference-sequence 1-NN exact-phase accuracy on the validation split: each robot-view
    /// frame against the robot-view sequence of every other episode (the policy's question);
    /// NaN when the dataset marks no robot view (and in runs before this column existed).
    #[serde(default = "nan")]
    pub val_ref_accuracy: f64,
    /// Its mean |phase difference|.
    #[serde(default = "nan")]
    pub val_ref_phase_error: f64,
    /// Value-Order Correlation of the robot view on the validation split
    /// ([`Validation::voc`]); NaN without a robot view and in runs before this column existed.
    #[serde(default = "nan")]
    pub val_voc: f64,
    /// Kendall's τ of its mean distance to the goal against the phase
    /// ([`Validation::distance_tau`]; −1 when it falls at every phase).
    #[serde(default = "nan")]
    pub val_distance_tau: f64,
    /// Label-free Kendall's τ of the robot view's alignment between validation episodes
    /// ([`Validation::alignment_tau`]); NaN in runs before this column existed.
    #[serde(default = "nan")]
    pub val_alignment_tau: f64,
}

fn nan() -> f64 {
    f64::NAN
}

const METRICS_HEADER: &str = "epoch,steps,train_loss,val_loss,val_violation_rate,val_nn_accuracy,val_nn_phase_error,val_spread,images_per_s,epoch_s,val_ref_accuracy,val_ref_phase_error,val_voc,val_distance_tau,val_alignment_tau";

impl EpochMetrics {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.2},{:.3},{:.6},{:.6},{:.6},{:.6},{:.6}",
            self.epoch,
            self.steps,
            self.train_loss,
            self.val_loss,
            self.val_violation_rate,
            self.val_nn_accuracy,
            self.val_nn_phase_error,
            self.val_spread,
            self.images_per_s,
            self.epoch_s,
            self.val_ref_accuracy,
            self.val_ref_phase_error,
            self.val_voc,
            self.val_distance_tau,
            self.val_alignment_tau
        )
    }
}

/// The columns of `metrics.csv` that every version of the file has; the others
/// (`val_nn_phase_error`, `val_ref_accuracy`, `val_ref_phase_error`, `val_voc`,
/// `val_distance_tau`, `val_alignment_tau`) came later and read as NaN where absent.
const METRICS_REQUIRED: [&str; 9] = [
    "epoch",
    "steps",
    "train_loss",
    "val_loss",
    "val_violation_rate",
    "val_nn_accuracy",
    "val_spread",
    "images_per_s",
    "epoch_s",
];

/// Reads a `metrics.csv` (training's, or a copy such as `lab/experiments/NAME.csv`): columns by
/// their header names, so files written before a column existed still read. The one reader of
/// the format (the site's learning curves use it too); a missing column, a short row or a cell
/// that is not a number is an error naming the file and line.
pub fn read_metrics_file(path: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| ckpt_err(path, e))?;
    let bad = |line: usize, what: String| ckpt_err(path, format!("line {line}: {what}"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| h.trim() == name);
    for name in METRICS_REQUIRED {
        if column(name).is_none() {
            return Err(bad(1, format!("no column {name}")));
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        // The row's cell of column `name`; `None` when the file has no such column.
        let cell = |name: &str| -> Result<Option<&str>, TrainError> {
            column(name)
                .map(|k| {
                    cells
                        .get(k)
                        .map(|c| c.trim())
                        .ok_or_else(|| bad(i + 2, format!("no {name} cell")))
                })
                .transpose()
        };
        let num = |name: &str| -> Result<f64, TrainError> {
            cell(name)?.map_or(Ok(f64::NAN), |c| {
                c.parse()
                    .map_err(|_| bad(i + 2, format!("{name} = {c:?} is not a number")))
            })
        };
        let count = |name: &str| -> Result<usize, TrainError> {
            let c = cell(name)?.expect("a required column");
            c.parse()
                .map_err(|_| bad(i + 2, format!("{name} = {c:?} is not a count")))
        };
        rows.push(EpochMetrics {
            epoch: count("epoch")?,
            steps: count("steps")?,
            train_loss: num("train_loss")?,
            val_loss: num("val_loss")?,
            val_violation_rate: num("val_violation_rate")?,
            val_nn_accuracy: num("val_nn_accuracy")?,
            val_nn_phase_error: num("val_nn_phase_error")?,
            val_spread: num("val_spread")?,
            images_per_s: num("images_per_s")?,
            epoch_s: num("epoch_s")?,
            val_ref_accuracy: num("val_ref_accuracy")?,
            val_ref_phase_error: num("val_ref_phase_error")?,
            val_voc: num("val_voc")?,
            val_distance_tau: num("val_distance_tau")?,
            val_alignment_tau: num("val_alignment_tau")?,
        });
    }
    Ok(rows)
}

/// Reads `RUN/metrics.csv` ([`read_metrics_file`]).
pub fn read_metrics(run: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    read_metrics_file(&run_layout::metrics(run))
}

/// `metrics.csv`, rewritten whole after every epoch (a header and one row per epoch).
pub(super) struct MetricsWriter {
    path: PathBuf,
    csv: String,
}

impl MetricsWriter {
    /// A file holding `previous` (the epochs a resumed run keeps).
    pub(super) fn create(path: PathBuf, previous: &[EpochMetrics]) -> Result<Self, TrainError> {
        let mut w = Self {
            path,
            csv: format!("{METRICS_HEADER}\n"),
        };
        for m in previous {
            w.csv.push_str(&m.csv());
            w.csv.push('\n');
        }
        w.flush()?;
        Ok(w)
    }

    pub(super) fn push(&mut self, m: &EpochMetrics) -> Result<(), TrainError> {
        self.csv.push_str(&m.csv());
        self.csv.push('\n');
        self.flush()
    }

    fn flush(&self) -> Result<(), TrainError> {
        std::fs::write(&self.path, &self.csv).map_err(|e| ckpt_err(&self.path, e))
    }
}

impl EpochMetrics {
    pub(super) fn new(epoch: usize, steps: usize, train_loss: f64, v: Validation) -> Self {
        Self {
            epoch,
            steps,
            train_loss,
            val_loss: v.loss,
            val_violation_rate: v.violation_rate,
            val_nn_accuracy: v.nn_accuracy,
            val_nn_phase_error: v.nn_phase_error,
            val_spread: v.spread,
            images_per_s: 0.0,
            epoch_s: 0.0,
            val_ref_accuracy: v.ref_accuracy,
            val_ref_phase_error: v.ref_phase_error,
            val_voc: v.voc,
            val_distance_tau: v.distance_tau,
            val_alignment_tau: v.alignment_tau,
        }
    }

    /// What the best checkpoint maximizes: the reference-sequence accuracy where the dataset
    /// has a robot view (the policy's question), else the cross-episode accuracy, else
    /// (label-free data: a LeRobot dataset, no phases to be right about) the validation VOC.
    ///
    /// With `min_voc` (a run's `best_min_voc`), an epoch whose validation VOC is below it
    /// scores `val_voc - min_voc` (negative): every epoch that keeps the ordering beats every
    /// one that lost it, and among the ones that lost it the most ordered wins. A model whose
    /// distance-to-go collapsed while its 1-NN rose is then never the best checkpoint.
    pub fn score(&self, min_voc: Option<f64>) -> f64 {
        let accuracy = if self.val_ref_accuracy.is_finite() {
            self.val_ref_accuracy
        } else if self.val_nn_accuracy.is_finite() {
            self.val_nn_accuracy
        } else {
            self.val_voc
        };
        checkpoint_score(accuracy, self.val_voc, min_voc)
    }
}

/// The rule that chooses a checkpoint: its validation `accuracy`, or, with a VOC floor
/// `min_voc` and a validation `voc` below it, `voc - min_voc` (negative): every checkpoint that
/// keeps the ordering beats every one that lost it, and among those the most ordered wins.
pub fn checkpoint_score(accuracy: f64, voc: f64, min_voc: Option<f64>) -> f64 {
    match min_voc {
        Some(floor) if voc.is_finite() && voc < floor => voc - floor,
        _ => accuracy,
    }
}

/// The best validation score of the trained epochs (`-inf` before the first).
pub(super) fn best_score(metrics: &[EpochMetrics], min_voc: Option<f64>) -> f64 {
    metrics
        .iter()
        .filter(|m| m.epoch > 0)
        .map(|m| m.score(min_voc))
        .fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_files_read_by_header_and_report_bad_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        // A file from before the nn-error and reference-sequence columns, columns reordered.
        std::fs::write(
            &path,
            "steps,epoch,train_loss,val_loss,val_violation_rate,val_nn_accuracy,val_spread,images_per_s,epoch_s\n\
             0,0,NaN,0.2,1.0,0.1,0.0,0.0,0.0\n100,1,0.5,0.15,0.6,0.2,0.3,120.5,50.0\n",
        )
        .unwrap();
        let rows = read_metrics_file(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[1].epoch, rows[1].steps), (1, 100));
        assert!((rows[1].val_nn_accuracy - 0.2).abs() < 1e-12);
        assert!(rows[0].train_loss.is_nan() && rows[1].val_ref_accuracy.is_nan());
        // What training writes reads back exactly (to the printed precision).
        let written = format!("{METRICS_HEADER}\n{}\n", rows[1].csv());
        std::fs::write(&path, written).unwrap();
        let again = read_metrics_file(&path).unwrap();
        assert_eq!(again[0].csv(), rows[1].csv());

        std::fs::write(&path, format!("{METRICS_HEADER}\n1,100,0.5,x\n")).unwrap();
        let err = read_metrics_file(&path).unwrap_err().to_string();
        assert!(
            err.contains("metrics.csv") && err.contains("line 2") && err.contains("val_loss"),
            "{err}"
        );
        std::fs::write(&path, "epoch,steps\n1,100\n").unwrap();
        let err = read_metrics_file(&path).unwrap_err().to_string();
        assert!(err.contains("line 1: no column train_loss"), "{err}");
    }

    #[test]
    fn the_best_checkpoint_keeps_the_ordering_where_a_run_asks() {
        let epoch = |epoch: usize, acc: f64, voc: f64| EpochMetrics {
            epoch,
            steps: epoch * 100,
            train_loss: 0.1,
            val_loss: 0.1,
            val_violation_rate: 0.1,
            val_nn_accuracy: 0.2,
            val_nn_phase_error: 1.0,
            val_spread: 0.5,
            images_per_s: 1.0,
            epoch_s: 1.0,
            val_ref_accuracy: acc,
            val_ref_phase_error: 1.0,
            val_voc: voc,
            val_distance_tau: -1.0,
            val_alignment_tau: 0.5,
        };
        let run = [
            epoch(0, 0.1, 0.99),
            epoch(1, 0.30, 0.96),
            epoch(2, 0.40, 0.80),
            epoch(3, 0.35, 0.70),
        ];
        // Without a floor: the highest 1-NN, ordering lost or not.
        assert!((best_score(&run, None) - 0.40).abs() < 1e-12);
        // With one: the best of the ordered epochs; an unordered one never wins.
        assert!((best_score(&run, Some(0.9)) - 0.30).abs() < 1e-12);
        assert!(run[2].score(Some(0.9)) < run[1].score(Some(0.9)));
        // None ordered: the most ordered wins (the least negative score).
        assert!(run[2].score(Some(0.99)) > run[3].score(Some(0.99)));
        assert!(run[1].score(Some(0.99)) > run[2].score(Some(0.99)));
        // A run before the VOC column (NaN) scores on its 1-NN as before.
        assert!((epoch(1, 0.3, f64::NAN).score(Some(0.9)) - 0.3).abs() < 1e-12);
        // Label-free data (no accuracies): the VOC itself.
        let label_free = |voc| EpochMetrics {
            val_nn_accuracy: f64::NAN,
            ..epoch(1, f64::NAN, voc)
        };
        assert!((label_free(0.7).score(None) - 0.7).abs() < 1e-12);
        assert!(label_free(0.8).score(Some(0.9)) < label_free(0.95).score(Some(0.9)));
    }
}
