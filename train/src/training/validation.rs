//! Validation: the same fixed triplets every epoch, cross-episode and reference-sequence 1-NN,
//! spread, and the robot view's distance-to-go ordering (VOC, distance τ).

use burn::tensor::Device;
use phasebench_dataset::seed::{VALIDATION_STREAM, derive_seed};
use phasebench_dataset::{Dataset, DecodedSplit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{TrainConfig, TrainError};
use crate::data::{Normalization, PhaseIndex, Triplet};
use crate::embed::embed_split;
use crate::model::Tcn;
use phasebench_metrics::{
    Embeddings, MetricsError, cross_episode_nn, nn_accuracy_and_error, reference_sequence_nn,
    spread, sq_dist, value_order,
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
}

impl<'a> Validator<'a> {
    pub(super) fn new(
        split: &'a DecodedSplit,
        config: &TrainConfig,
        dataset: &Dataset,
        device: Device,
    ) -> Self {
        let num_phases = dataset.info().num_phases;
        let robot_view = robot_view(dataset);
        let index = PhaseIndex::new(&split.keys, num_phases);
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, VALIDATION_STREAM));
        let triplets = (0..config.val_triplets)
            .map(|_| index.triplet(&mut rng, num_phases - 1, config.positive_other_episode))
            .collect();
        Self {
            split,
            triplets,
            norm: config.normalization.unwrap_or(Normalization::IDENTITY),
            device,
            dim: config.model.embedding,
            margin: config.margin,
            num_phases,
            robot_view,
        }
    }

    /// `model` is an inference copy (`model.valid()`).
    /// A validation split with fewer than two episodes has no reference-sequence score (NaN);
    /// one with an incomplete sequence is an error.
    pub(super) fn evaluate(&self, model: &Tcn) -> Result<Validation, TrainError> {
        let values = embed_split(model, self.split, &self.norm, &self.device, 64);
        let (loss, violation_rate) = triplet_stats(&values, self.dim, &self.triplets, self.margin);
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
        })
    }
}

/// The view a dataset marks as the robot's, if any.
pub(super) fn robot_view(dataset: &Dataset) -> Option<u16> {
    dataset
        .info()
        .views
        .iter()
        .find(|v| v.is_robot_view)
        .map(|v| v.index)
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
