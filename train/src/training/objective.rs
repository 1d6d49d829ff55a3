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
use crate::loss::{cycle_back_regression_loss, npairs_loss, triplet_loss};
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

/// [`Objective::PhaseRegression`]'s loss on `3 * batch` uniformly drawn images.
fn regression_loss(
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
    let dim = config.model.embedding;
    let targets = Tensor::<2>::from_data(
        TensorData::new(
            phase_targets(&phases, index.num_phases, dim),
            [ids.len(), dim],
        ),
        device,
    );
    let d = model.forward(input(split, &ids, config, rng, device)) - targets; // [3b, dim]
    ((d.clone() * d).sum_dim(1).mean().reshape([1]), ids.len())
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
        Objective::PhaseRegression => regression_loss(model, split, index, config, rng, device),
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
        num_phases: index.num_phases,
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
                .map(|j| crate::metrics::sq_dist(row(i), row(j)))
                .collect()
        })
        .collect();
    let d_ap: Vec<f32> = (0..b)
        .map(|i| crate::metrics::sq_dist(row(i), row(b + i)))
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
        if found < 2 || index.num_phases < 2 {
            return Err(TrainError::Config(format!(
                "{}: split {:?} has {found} episode(s) with every one of its {} phases in one view; cycle consistency needs two",
                config.data.display(),
                config.train_split,
                index.num_phases
            )));
        }
    }
    Ok(())
}

/// [`Objective::CycleConsistency`]'s loss: complete sequences of distinct episodes, every
/// ordered pair aligned ([`cycle_back_regression_loss`]), the mean over pairs.
fn cycle_loss(
    model: &Tcn,
    split: &DecodedSplit,
    index: &PhaseIndex,
    config: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> (Tensor<1>, usize) {
    let sequences = index.complete_sequences(rng, cycle_sequences(config, index.num_phases));
    let t = usize::from(index.num_phases);
    let ids: Vec<usize> = sequences
        .iter()
        .flat_map(|&s| index.sequence_frames(s))
        .collect();
    let e = model.forward(input(split, &ids, config, rng, device)); // [k * t, dim]
    let k = sequences.len();
    let mut losses = Vec::with_capacity(k * (k - 1));
    for i in 0..k {
        for j in (0..k).filter(|&j| j != i) {
            losses.push(cycle_back_regression_loss(
                e.clone().narrow(0, i * t, t),
                e.clone().narrow(0, j * t, t),
                config.cycle_temperature,
                config.cycle_variance_lambda,
            ));
        }
    }
    (Tensor::cat(losses, 0).mean(), ids.len())
}
