//! Validation: the same fixed triplets every epoch, cross-episode and reference-sequence 1-NN,
//! spread, and the robot view's distance-to-go ordering (VOC, distance τ) and alignment τ.
//! On label-free data (time-indexed sequences: a LeRobot dataset) the 1-NN accuracies, which
//! need phase labels, are NaN; the ordering and the alignment read the frame order alone.

use burn::tensor::Device;
use phasebench_dataset::DecodedSplit;
use phasebench_dataset::seed::{VALIDATION_STREAM, derive_seed};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::inputs::TrainData;
use super::{TrainConfig, TrainError};
use crate::data::{Normalization, PhaseIndex, Triplet};
use crate::embed::embed_split;
use crate::model::Tcn;
use phasebench_metrics::{
    Embeddings, MetricsError, alignment_of, cross_episode_nn, nn_accuracy_and_error, of_view,
    reference_sequence_nn, spread, sq_dist, value_order, value_order_of,
};

/// The validation metrics of one network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    /// Triplet loss on the fixed validation triplets.
    pub loss: f64,
    /// Fraction of them violating the margin.
    pub violation_rate: f64,
    /// Cross-episode 1-NN phase accuracy.
    pub nn_accuracy: f64,
    /// Mean |phase difference| of the cross-episode 1-NN.
    pub nn_phase_error: f64,
    /// Spread of the embeddings around their centroid.
    pub spread: f64,
    /// Reference-sequence 1-NN accuracy in the robot view (NaN without one).
    pub ref_accuracy: f64,
    /// Its mean |phase difference|.
    pub ref_phase_error: f64,
    /// Value-Order Correlation in the robot view ([`phasebench_metrics::value_order`]: Spearman's ρ
    /// of phase and −distance to the last frame of every other episode's robot-view sequence;
    /// NaN without a robot view or two episodes).
    pub voc: f64,
    /// Kendall's τ of the mean distance to that goal against the phase
    /// ([`phasebench_metrics::ValueOrder::distance_tau`]): −1 when it falls at every phase.
    pub distance_tau: f64,
    /// Kendall's τ of the robot view's alignment between every ordered pair of validation
    /// episodes ([`phasebench_metrics::alignment_of`]: each frame's nearest neighbour in the
    /// other episode, against the frame order): label-free; NaN without two episodes.
    pub alignment_tau: f64,
}

/// Evaluates networks on the validation split with fixed triplets.
pub(super) struct Validator<'a> {
    split: &'a DecodedSplit,
    triplets: Vec<Triplet>,
    norm: Normalization,
    device: Device,
    dim: usize,
    margin: f32,
    num_phases: u16,
    robot_view: Option<u16>,
    /// Label-free (time-indexed) sequences.
    label_free: bool,
    /// Each episode's task (label-free data), for pairing episodes of one task.
    tasks: &'a std::collections::BTreeMap<u64, String>,
}

impl<'a> Validator<'a> {
    pub(super) fn new(
        data: &'a TrainData,
        config: &TrainConfig,
        device: Device,
    ) -> Result<Self, TrainError> {
        let split = &data.val;
        let num_phases = data.num_phases;
        let mut index = PhaseIndex::new(&split.keys, num_phases);
        if let Some(time) = data.time {
            index
                .set_time(time)
                .map_err(|e| data.config_error(&config.val_split, &e))?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, VALIDATION_STREAM));
        let widest = index.schedule_phases() - 1;
        let triplets = (0..config.val_triplets)
            .map(|_| index.triplet(&mut rng, widest, config.positive_other_episode))
            .collect();
        Ok(Self {
            split,
            triplets,
            norm: config.normalization.unwrap_or(Normalization::IDENTITY),
            device,
            dim: config.model.embedding,
            margin: config.margin,
            num_phases,
            robot_view: data.robot_view,
            label_free: data.time.is_some(),
            tasks: &data.val_tasks,
        })
    }

    /// `model` is an inference copy (`model.valid()`).
    /// A validation split with fewer than two episodes has no reference-sequence score (NaN);
    /// one with an incomplete sequence is an error.
    pub(super) fn evaluate(&self, model: &Tcn) -> Result<Validation, TrainError> {
        let values = embed_split(model, self.split, &self.norm, &self.device, 64);
        let (loss, violation_rate) = triplet_stats(&values, self.dim, &self.triplets, self.margin);
        if self.label_free {
            return self.evaluate_label_free(values, loss, violation_rate);
        }
        let nn = cross_episode_nn(&values, self.dim, &self.split.keys);
        let (nn_accuracy, nn_phase_error) = nn_accuracy_and_error(&nn, &self.split.keys);
        let spread = spread(&values, self.dim);
        let embeddings = Embeddings {
            dim: self.dim,
            values,
            keys: self.split.keys.clone(),
        };
        let (ref_accuracy, ref_phase_error) = match self
            .robot_view
            .map(|v| reference_sequence_nn(&embeddings, self.num_phases, v, v))
        {
            None | Some(Err(MetricsError::TooFewEpisodes(_))) => (f64::NAN, f64::NAN),
            Some(Ok(stats)) => (stats.accuracy, stats.mean_abs_error),
            Some(Err(e)) => return Err(TrainError::Validation(e)),
        };
        let (voc, distance_tau) = match self
            .robot_view
            .map(|v| value_order(&embeddings, self.num_phases, v, v))
        {
            Some(Ok(order)) if order.pairs > 0 => (order.voc, order.distance_tau()),
            None | Some(Ok(_) | Err(MetricsError::TooFewEpisodes(_))) => (f64::NAN, f64::NAN),
            Some(Err(e)) => return Err(TrainError::Validation(e)),
        };
        let alignment_tau = match self.robot_view.map(|v| {
            let seqs = embeddings.sequences(self.num_phases)?;
            Ok(alignment_of(&embeddings, &of_view(&seqs, v)?, v, &|_, _| true).kendall_tau)
        }) {
            Some(Ok(tau)) => tau,
            None | Some(Err(MetricsError::TooFewEpisodes(_))) => f64::NAN,
            Some(Err(e)) => return Err(TrainError::Validation(e)),
        };
        Ok(Validation {
            loss,
            violation_rate,
            nn_accuracy,
            nn_phase_error,
            spread,
            ref_accuracy,
            ref_phase_error,
            voc,
            distance_tau,
            alignment_tau,
        })
    }

    /// [`Validator::evaluate`] of label-free sequences: the ordering and the alignment of view
    /// 0 (episodes of any length), no accuracies.
    fn evaluate_label_free(
        &self,
        values: Vec<f32>,
        loss: f64,
        violation_rate: f64,
    ) -> Result<Validation, TrainError> {
        let spread = spread(&values, self.dim);
        let embeddings = Embeddings {
            dim: self.dim,
            values,
            keys: self.split.keys.clone(),
        };
        let seqs = embeddings
            .ordered_sequences()
            .map_err(TrainError::Validation)?;
        let view = self.robot_view.unwrap_or(0);
        let same_task = |a: u64, b: u64| self.tasks.get(&a) == self.tasks.get(&b);
        let (voc, distance_tau, alignment_tau) = match of_view(&seqs, view) {
            Ok(episodes) => {
                let order =
                    value_order_of(&embeddings, &episodes, &episodes, [view, view], &same_task);
                let align = alignment_of(&embeddings, &episodes, view, &same_task);
                (order.voc, order.distance_tau(), align.kendall_tau)
            }
            Err(MetricsError::TooFewEpisodes(_)) => (f64::NAN, f64::NAN, f64::NAN),
            Err(e) => return Err(TrainError::Validation(e)),
        };
        Ok(Validation {
            loss,
            violation_rate,
            nn_accuracy: f64::NAN,
            nn_phase_error: f64::NAN,
            spread,
            ref_accuracy: f64::NAN,
            ref_phase_error: f64::NAN,
            voc,
            distance_tau,
            alignment_tau,
        })
    }
}

/// (mean triplet loss, fraction of triplets with `d_ap - d_an + margin > 0`) of `triplets` over
/// `embeddings` (`[N, dim]`, row-major).
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn triplet_stats(
    embeddings: &[f32],
    dim: usize,
    triplets: &[Triplet],
    margin: f32,
) -> (f64, f64) {
    if triplets.is_empty() {
        return (0.0, 0.0);
    }
    let row = |i: usize| &embeddings[i * dim..(i + 1) * dim];
    let mut loss = 0.0f64;
    let mut violations = 0usize;
    for t in triplets {
        let term = sq_dist(row(t.anchor), row(t.positive))
            - sq_dist(row(t.anchor), row(t.negative))
            + margin;
        if term > 0.0 {
            violations += 1;
            loss += f64::from(term);
        }
    }
    let n = triplets.len() as f64;
    (loss / n, violations as f64 / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplet_stats_of_a_known_case() {
        let e = [
            0.0, 0.0, /* p */ 0.1, 0.0, /* n */ 1.0, 0.0, /* close n */ 0.2, 0.0,
        ];
        let t = |negative| Triplet {
            anchor: 0,
            positive: 1,
            negative,
        };
        // d_ap = 0.01; far negative d_an = 1.0 -> no violation; close negative d_an = 0.04 ->
        // term = 0.01 - 0.04 + 0.2 = 0.17.
        let (loss, rate) = triplet_stats(&e, 2, &[t(2), t(3)], 0.2);
        assert!((loss - 0.17 / 2.0).abs() < 1e-6, "{loss}");
        assert_eq!(rate, 0.5);
    }
}
