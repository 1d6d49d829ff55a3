//! Validation: the same fixed triplets every epoch, cross-episode and reference-sequence 1-NN,
//! spread, and the robot view's distance-to-go ordering (VOC, distance τ).

use burn::tensor::Device;
use phasebench_dataset::seed::{VALIDATION_STREAM, derive_seed};
use phasebench_dataset::{Dataset, DecodedSplit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{TrainConfig, TrainError};
use crate::data::{Normalization, PhaseIndex, Triplet};
use crate::inference::embed_split;
use crate::metrics::{
    Embeddings, MetricsError, cross_episode_nn, nn_accuracy_and_error, reference_sequence_nn,
    spread, triplet_stats, value_order,
};
use crate::model::Tcn;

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
    /// Value-Order Correlation in the robot view ([`crate::metrics::value_order`]: Spearman's ρ
    /// of phase and −distance to the last frame of every other episode's robot-view sequence;
    /// NaN without a robot view or two episodes).
    pub voc: f64,
    /// Kendall's τ of the mean distance to that goal against the phase
    /// ([`crate::metrics::ValueOrder::distance_tau`]): −1 when it falls at every phase.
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
