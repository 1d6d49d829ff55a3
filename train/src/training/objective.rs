//! The objectives: the loss of one optimizer step, one function per sampler family (drawn
//! triplets; mined from a batch of pairs; n-pairs), temporal cycle-consistency between whole
//! sequences, both at once, and the supervised ceiling's phase regression, chosen by
//! [`step_loss`].

use burn::tensor::{Device, Int, Tensor, TensorData};
use phasebench_dataset::DecodedSplit;
use rand_chacha::ChaCha8Rng;

use super::{Objective, TrainConfig, TrainError};
use crate::data::{
    NegativeSchedule, Normalization, PhaseIndex, SamplerKind, Triplet, batch_tensor, mine,
};
use crate::loss::{cycle_loss_of_sequences, npairs_loss, triplet_loss};
use crate::model::Tcn;

#[expect(
    clippy::cast_possible_wrap,
    reason = "sizes and indices far below isize::MAX"
)]
fn int_tensor(values: &[usize], device: &Device) -> Tensor<1, Int> {
    let v: Vec<i64> = values.iter().map(|&i| i as i64).collect();
    Tensor::from_data(TensorData::new(v, [values.len()]), device)
}

/// The fixed regression targets of [`Objective::PhaseRegression`]: phase k of `num_phases` at
/// angle pi k / (num_phases - 1) on the unit half circle of the first two dimensions,
/// `[phases.len(), dim]`.
pub fn phase_targets(phases: &[u16], num_phases: u16, dim: usize) -> Vec<f32> {
    let span = f32::from(num_phases.saturating_sub(1).max(1));
    let mut out = vec![0f32; phases.len() * dim];
    for (i, &k) in phases.iter().enumerate() {
        let angle = std::f32::consts::PI * f32::from(k) / span;
        out[i * dim] = angle.cos();
        if dim > 1 {
            out[i * dim + 1] = angle.sin();
        }
    }
    out
}

/// The supervised objectives' loss ([`Objective::PhaseRegression`],
/// [`Objective::PhaseClassification`]) on `3 * batch` images (the triplet objective's count),
/// drawn uniformly (robot-view anchors as `robot_anchor_fraction` sets): the mean squared
/// distance to the phases' targets ([`phase_targets`]), or [`prototype_loss`].
fn supervised_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let ids: Vec<usize> = (0..3 * config.batch)
        .map(|_| index.pair(rng, 0.0).anchor)
        .collect();
    let phases: Vec<u16> = ids.iter().map(|&i| split.keys[i].phase).collect();
    let e = model.forward(input(split, &ids, config, rng, device)); // [3b, dim]
    let loss = if config.objective == Objective::PhaseClassification {
        prototype_loss(
            e,
            &phases,
            index.num_phases,
            config.classification_temperature,
        )
    } else {
        let dim = config.model.embedding;
        let targets = Tensor::<2>::from_data(
            TensorData::new(
                phase_targets(&phases, index.num_phases, dim),
                [ids.len(), dim],
            ),
            device,
        );
        let d = e - targets;
        (d.clone() * d).sum_dim(1).mean().reshape([1])
    };
    (loss, ids.len())
}

/// The mean over the images of embeddings `e` (`[n, dim]`, image i of phase `phases[i]`) of
/// the squared distance to its phase's prototype ([`phase_targets`]) plus the cross-entropy of
/// the softmax over the `num_phases` phases of `-|e - t_k|^2 / temperature`. `[1]`.
fn prototype_loss(e: Tensor<2>, phases: &[u16], num_phases: u16, temperature: f32) -> Tensor<1> {
    let device = e.device();
    let [n, dim] = e.dims();
    let p = usize::from(num_phases);
    let all: Vec<u16> = (0..num_phases).collect();
    let prototypes = Tensor::<2>::from_data(
        TensorData::new(phase_targets(&all, num_phases, dim), [p, dim]),
        &device,
    ); // [P, dim]
    let mut own = vec![0f32; n * p];
    for (i, &k) in phases.iter().enumerate() {
        own[i * p + usize::from(k)] = 1.0;
    }
    let own = Tensor::<2>::from_data(TensorData::new(own, [n, p]), &device); // [n, P]
    // |e - t_k|^2 = |e|^2 - 2 e.t_k + |t_k|^2: [n, 1] - [n, P] + [1, P]
    let squared = (e.clone() * e.clone()).sum_dim(1)
        - e.matmul(prototypes.clone().transpose()) * 2.0
        + (prototypes.clone() * prototypes).sum_dim(1).transpose();
    let log_p = burn::tensor::activation::log_softmax(squared.clone() * (-1.0 / temperature), 1);
    ((squared - log_p) * own).sum_dim(1).mean().reshape([1])
}

/// The images of one step (`ids` into the split), as the network's input batch.
fn input(
    split: &DecodedSplit,
    ids: &[usize],
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<4> {
    let norm = config.normalization.unwrap_or(Normalization::IDENTITY);
    batch_tensor(split, ids, &norm, device, config.augment.then_some(rng))
}

/// One optimizer step's loss and images, for the chosen objective and sampler; `progress` is
/// the share of the run done before this step (the curriculum's clock).
pub(super) fn step_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    progress: f64,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    match config.objective {
        Objective::PhaseRegression | Objective::PhaseClassification => {
            supervised_loss(model, split, index, config, rng, device)
        }
        Objective::CycleConsistency => cycle_loss(model, split, index, config, rng, device),
        Objective::Triplet => {
            time_contrastive_loss(model, split, index, config, progress, rng, device)
        }
        Objective::TripletCycle => {
            let (triplet, a) =
                time_contrastive_loss(model, split, index, config, progress, rng, device);
            let (cycle, b) = cycle_loss(model, split, index, config, rng, device);
            (triplet + cycle * config.cycle_weight, a + b)
        }
    }
}

/// The time-contrastive loss of `config.sampler`'s draws.
fn time_contrastive_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    progress: f64,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    match config.sampler {
        SamplerKind::Random
        | SamplerKind::Adjacent
        | SamplerKind::Curriculum
        | SamplerKind::Mixed => {
            drawn_triplet_loss(model, split, index, config, progress, rng, device)
        }
        SamplerKind::SemiHard | SamplerKind::Hard => {
            mined_triplet_loss(model, split, index, config, rng, device)
        }
        SamplerKind::Npairs => npairs_step_loss(model, split, index, config, rng, device),
    }
}

/// Triplets drawn by the negative schedule of `config.sampler` (random, adjacent, curriculum,
/// mixed): `batch` triplets, `3 * batch` images.
fn drawn_triplet_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    progress: f64,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let b = config.batch;
    let schedule = NegativeSchedule {
        kind: config.sampler,
        num_phases: index.schedule_phases(),
        adjacent_fraction: config.adjacent_fraction,
        curriculum_fraction: config.curriculum_fraction,
    };
    let triplets: Vec<Triplet> = (0..b)
        .map(|_| {
            let gap = schedule.max_gap(progress, rng);
            index.triplet(rng, gap, config.positive_other_episode)
        })
        .collect();
    let mut ids: Vec<usize> = triplets.iter().map(|t| t.anchor).collect();
    ids.extend(triplets.iter().map(|t| t.positive));
    ids.extend(triplets.iter().map(|t| t.negative));
    let e = model.forward(input(split, &ids, config, rng, device)); // [3b, dim]
    let (a, p, n) = (
        e.clone().narrow(0, 0, b),
        e.clone().narrow(0, b, b),
        e.narrow(0, 2 * b, b),
    );
    (triplet_loss(a, p, n, config.margin), 3 * b)
}

/// Semi-hard or hard negatives mined within a batch of `batch` (anchor, positive) pairs:
/// `2 * batch` images; anchors without a valid negative drop out of the loss.
fn mined_triplet_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let b = config.batch;
    let pairs: Vec<_> = (0..b)
        .map(|_| index.pair(rng, config.positive_other_episode))
        .collect();
    let mut ids: Vec<usize> = pairs.iter().map(|p| p.anchor).collect();
    ids.extend(pairs.iter().map(|p| p.positive));
    let e = model.forward(input(split, &ids, config, rng, device)); // [2b, dim]
    let dim = e.dims()[1];
    let values = e
        .clone()
        .detach()
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32");
    let row = |i: usize| &values[i * dim..(i + 1) * dim];
    let phases: Vec<u16> = (0..2 * b).map(|i| pairs[i % b].phase).collect();
    let d: Vec<Vec<f32>> = (0..b)
        .map(|i| {
            (0..2 * b)
                .map(|j| phasebench_metrics::sq_dist(row(i), row(j)))
                .collect()
        })
        .collect();
    let d_ap: Vec<f32> = (0..b)
        .map(|i| phasebench_metrics::sq_dist(row(i), row(b + i)))
        .collect();
    let chosen = mine(&d, &phases, &phases[..b], &d_ap, config.sampler);
    let (anchors, negatives): (Vec<usize>, Vec<usize>) = chosen
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.map(|j| (i, j)))
        .unzip();
    let positives: Vec<usize> = anchors.iter().map(|i| b + i).collect();
    let sel = |ids: &[usize]| e.clone().select(0, int_tensor(ids, device));
    let loss = triplet_loss(
        sel(&anchors),
        sel(&positives),
        sel(&negatives),
        config.margin,
    );
    (loss, 2 * b)
}

/// The n-pairs loss over up to `batch` pairs of distinct phases: `2 * n` images.
fn npairs_step_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let pairs = index.distinct_phase_pairs(rng, config.batch, config.positive_other_episode);
    let n = pairs.len();
    let mut ids: Vec<usize> = pairs.iter().map(|p| p.anchor).collect();
    ids.extend(pairs.iter().map(|p| p.positive));
    let e = model.forward(input(split, &ids, config, rng, device)); // [2n, dim]
    (
        npairs_loss(e.clone().narrow(0, 0, n), e.narrow(0, n, n), 1e-3),
        2 * n,
    )
}

/// The sequences of one [`Objective::CycleConsistency`] step.
fn cycle_sequences(config: &TrainConfig, num_phases: u16) -> usize {
    (3 * config.batch / usize::from(num_phases).max(1)).max(2)
}

/// Refuses a training split the objective cannot draw from (cycle consistency needs complete
/// sequences of at least two episodes), before any step.
pub(super) fn check_split(config: &TrainConfig, index: &PhaseIndex) -> Result<(), TrainError> {
    if matches!(
        config.objective,
        Objective::CycleConsistency | Objective::TripletCycle
    ) {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let found = index.complete_sequences(&mut rng, 2).len();
        if found < 2 || index.schedule_phases() < 2 {
            return Err(TrainError::Config(format!(
                "{}: split {:?} has {found} episode(s) with every one of its {} phases in one view; cycle consistency needs two",
                config.data.display(),
                config.train_split,
                index.schedule_phases()
            )));
        }
    }
    Ok(())
}

/// [`Objective::CycleConsistency`]'s loss: complete sequences of distinct episodes, every
/// ordered pair aligned ([`crate::loss::cycle_back_regression_loss`]), the mean over pairs.
fn cycle_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let sequences = index.complete_sequences(rng, cycle_sequences(config, index.schedule_phases()));
    let t = usize::from(index.schedule_phases());
    let ids: Vec<usize> = sequences
        .iter()
        .flat_map(|&s| index.sequence_frames(s))
        .collect();
    let e = model.forward(input(split, &ids, config, rng, device)); // [k * t, dim]
    let loss = cycle_loss_of_sequences(
        &e,
        sequences.len(),
        t,
        config.cycle_temperature,
        config.cycle_variance_lambda,
    );
    (loss, ids.len())
}

#[cfg(test)]
mod prototype_tests {
    use super::*;

    #[test]
    fn the_prototype_loss_is_the_distance_plus_the_cross_entropy() {
        let device = Device::default();
        let (p, dim, t) = (4u16, 3usize, 0.05f32);
        let e = [[0.9f32, 0.1, 0.2], [-0.3, 0.8, -0.1]];
        let phases = [0u16, 2];
        let loss = prototype_loss(
            Tensor::<2>::from_data(TensorData::new(e.concat(), [2, dim]), &device),
            &phases,
            p,
            t,
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()[0];
        // By hand, in f64.
        let targets = phase_targets(&(0..p).collect::<Vec<_>>(), p, dim);
        let mut want = 0.0f64;
        for (row, &k) in e.iter().zip(&phases) {
            let d2: Vec<f64> = (0..usize::from(p))
                .map(|j| {
                    (0..dim)
                        .map(|c| f64::from(row[c] - targets[j * dim + c]).powi(2))
                        .sum()
                })
                .collect();
            let logits: Vec<f64> = d2.iter().map(|d| -d / f64::from(t)).collect();
            let max = logits.iter().copied().fold(f64::MIN, f64::max);
            let log_z = max + logits.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
            want += d2[usize::from(k)] + (log_z - logits[usize::from(k)]);
        }
        want /= 2.0;
        assert!(
            (f64::from(loss) - want).abs() < 1e-4 * want.max(1.0),
            "{loss} vs {want}"
        );
    }
}
