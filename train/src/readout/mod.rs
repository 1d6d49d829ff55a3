//! The read-out apart from the trunk: a trained run's convolutions run once over a dataset's
//! splits, their final maps are cached ([`cache`]), and read-out heads ([`head`]) are trained on
//! the cache alone, with the run's label-free triplet objective, in minutes instead of hours.
//! Each head is chosen on the validation split (the training loop's rule,
//! [`crate::training::checkpoint_score`]) and scored on held-out splits with the offline
//! metrics (robot view: reference-sequence 1-NN, within one phase, VOC, distance τ), beside
//! the run's own read-out on the same maps. A head that beats the run's own by more than the
//! episode noise says the read-out, not the trunk, limits the model.
//!
//! Frozen features, as in a linear probe; unlike one, the heads are trained with the TCN's
//! objective, not the labels: the labels only score them.

pub mod cache;
pub mod head;

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use phasebench_dataset::FrameKey;
use phasebench_dataset::seed::derive_seed;
use phasebench_metrics::{Embeddings, MetricsError, reference_sequence_nn, value_order};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use cache::{CacheStatus, FeatureMaps, load_or_compute};
pub use head::{Head, HeadConfig, HeadKind};

use crate::data::{NegativeSchedule, PhaseIndex, SamplerKind};
use crate::inference::Embedder;
use crate::loss::{cycle_loss_of_sequences, triplet_loss};
use crate::training::{LrSchedule, Objective, checkpoint_score, phase_targets};

/// Errors of the read-out study.
#[derive(Debug, thiserror::Error)]
pub enum ReadoutError {
    /// Reading the dataset or writing the cache.
    #[error(transparent)]
    Dataset(#[from] phasebench_dataset::DatasetError),
    /// A split whose sequences the metrics cannot score.
    #[error("split {split}: {source}")]
    Metrics {
        /// The split.
        split: String,
        /// Why.
        source: MetricsError,
    },
    /// Bad options.
    #[error("{0}")]
    Config(String),
}

/// How the heads are trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    /// Optimizer steps per head.
    pub steps: usize,
    /// Triplets per step.
    pub batch: usize,
    /// Adam's learning rate, cosine-decayed to 0 over `steps`.
    pub lr: f64,
    /// The triplet margin (the trunk's run's).
    pub margin: f32,
    /// The heads' objective: `triplet` (the TCN's, label-free: what a head can learn from the
    /// trunk without labels), `cycle-consistency` or `triplet-cycle` (label-free too: the frame
    /// order of whole sequences), or `phase-regression` (the supervised ceiling's, a probe of
    /// how much of the phase the trunk holds; never a TCN).
    pub objective: Objective,
    /// Temporal cycle-consistency's softmax temperature, variance weight and (in
    /// `triplet-cycle`) weight beside the triplet loss (the trunk's run's, unless given).
    pub cycle: [f32; 3],
    /// Negatives of the triplet objective: `random`, `adjacent`, `mixed` or `curriculum`.
    pub negatives: SamplerKind,
    /// Probability of a positive from another episode (the trunk's run's).
    pub positive_other_episode: f64,
    /// Validation every this many steps (and after the last).
    pub eval_every: usize,
    /// The VOC floor of the choice ([`checkpoint_score`]).
    pub best_min_voc: Option<f64>,
    /// Hidden units of `flat-mlp`, densities of `density`.
    pub hidden: usize,
    /// Seeds the heads' weights and the triplets.
    pub seed: u64,
}

/// What the trunk's data and run fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    /// Phases per sequence.
    pub num_phases: u16,
    /// The robot view: where the metrics are read.
    pub robot_view: u16,
    /// The embedding width (the run's).
    pub embedding: usize,
    /// The run's spatial softmax temperature.
    pub softmax_temperature: f32,
}

/// The robot view's offline metrics of one embedding of a split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Reference-sequence 1-NN: share of frames whose neighbour has their phase.
    pub exact: f64,
    /// Share within one phase.
    pub within_one: f64,
    /// Mean |predicted phase - phase|.
    pub mean_abs_error: f64,
    /// Value-order correlation of the distance to the goal frame.
    pub voc: f64,
    /// Kendall's τ of the mean distance to the goal against the phase.
    pub distance_tau: f64,
}

/// Scores `embeddings` (`[keys.len(), dim]`) of `split`.
pub fn score(
    embeddings: Vec<f32>,
    dim: usize,
    keys: &[FrameKey],
    setting: &Setting,
    split: &str,
) -> Result<Scores, ReadoutError> {
    let err = |source| ReadoutError::Metrics {
        split: split.into(),
        source,
    };
    let emb = Embeddings {
        dim,
        values: embeddings,
        keys: keys.to_vec(),
    };
    let v = setting.robot_view;
    let nn = reference_sequence_nn(&emb, setting.num_phases, v, v).map_err(err)?;
    let order = value_order(&emb, setting.num_phases, v, v).map_err(err)?;
    Ok(Scores {
        exact: nn.accuracy,
        within_one: nn.within_one(),
        mean_abs_error: nn.mean_abs_error,
        voc: order.voc,
        distance_tau: order.distance_tau(),
    })
}

/// One validation of a head during its training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Steps done.
    pub step: usize,
    /// Mean triplet loss of the steps since the last point.
    pub train_loss: f64,
    /// The validation split's scores.
    pub val: Scores,
}

/// A trained head, scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadResult {
    /// Which head (`None`: the run's own read-out, untouched).
    pub head: Option<HeadKind>,
    /// Trainable parameters.
    pub parameters: usize,
    /// The step chosen on validation (0 for the run's own).
    pub best_step: usize,
    /// Its validation scores.
    pub val: Scores,
    /// Its scores on each held-out split, by name.
    pub held_out: Vec<(String, Scores)>,
    /// The last step's scores on each held-out split (the run's own: as `held_out`).
    pub held_out_latest: Vec<(String, Scores)>,
    /// Wall-clock of the training, seconds.
    pub seconds: f64,
    /// The validation curve.
    pub curve: Vec<CurvePoint>,
}

/// A split's maps and its name.
pub type NamedMaps<'a> = (&'a str, &'a FeatureMaps);

/// The run's own read-out on the cached maps: what each head is measured against.
pub fn own_head(
    embedder: &Embedder,
    setting: &Setting,
    val: NamedMaps<'_>,
    held_out: &[NamedMaps<'_>],
) -> Result<HeadResult, ReadoutError> {
    let scores = |(name, maps): NamedMaps<'_>| {
        let e = embedder.read_out(&maps.values, maps.shape);
        score(e, embedder.dim(), &maps.keys, setting, name)
    };
    let held: Vec<(String, Scores)> = held_out
        .iter()
        .map(|&m| Ok((m.0.to_string(), scores(m)?)))
        .collect::<Result<_, ReadoutError>>()?;
    Ok(HeadResult {
        head: None,
        parameters: 0,
        best_step: 0,
        val: scores(val)?,
        held_out_latest: held.clone(),
        held_out: held,
        seconds: 0.0,
        curve: Vec::new(),
    })
}

/// Embeds `maps` with `head` (an inference copy), 256 at a time: `[len, embedding]`.
fn embed(head: &Head, maps: &FeatureMaps, device: &Device) -> Vec<f32> {
    let mut out = Vec::with_capacity(maps.len());
    let all: Vec<usize> = (0..maps.len()).collect();
    for chunk in all.chunks(256) {
        let e = head.forward(tensor(maps, chunk, device));
        out.extend(e.into_data().try_to_vec::<f32>().expect("f32 embeddings"));
    }
    out
}

fn tensor(maps: &FeatureMaps, rows: &[usize], device: &Device) -> Tensor<4> {
    let [c, h, w] = maps.shape;
    Tensor::from_data(
        TensorData::new(maps.gather(rows), [rows.len(), c, h, w]),
        device,
    )
}

/// Refuses a study the triplet draws or the loop cannot run.
fn check(config: &StudyConfig) -> Result<(), ReadoutError> {
    if !matches!(
        config.objective,
        Objective::Triplet
            | Objective::PhaseRegression
            | Objective::CycleConsistency
            | Objective::TripletCycle
    ) {
        let name = serde_json::to_value(config.objective).unwrap_or_default();
        return Err(ReadoutError::Config(format!(
            "--objective {}: the study trains heads with triplet, cycle-consistency, triplet-cycle or phase-regression",
            name.as_str().unwrap_or("?")
        )));
    }
    if !matches!(
        config.negatives,
        SamplerKind::Random | SamplerKind::Adjacent | SamplerKind::Mixed | SamplerKind::Curriculum
    ) {
        return Err(ReadoutError::Config(format!(
            "--negatives {}: the study draws triplets (random, adjacent, mixed or curriculum)",
            config.negatives.as_str()
        )));
    }
    if config.steps == 0 || config.batch == 0 || config.eval_every == 0 {
        return Err(ReadoutError::Config(
            "--steps, --batch and --eval-every must be positive".into(),
        ));
    }
    Ok(())
}

/// One step's rows of the maps: `batch` anchors, then their positives, then their negatives.
fn draw_rows(
    index: &PhaseIndex,
    schedule: &NegativeSchedule,
    config: &StudyConfig,
    done: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    let b = config.batch;
    let mut rows = vec![0usize; 3 * b];
    for i in 0..b {
        let gap = schedule.max_gap(done, rng);
        let t = index.triplet(rng, gap, config.positive_other_episode);
        (rows[i], rows[b + i], rows[2 * b + i]) = (t.anchor, t.positive, t.negative);
    }
    rows
}

/// One step's loss: the triplet loss of `batch` drawn triplets, temporal cycle-consistency
/// over whole sequences, both (`triplet-cycle`), or the phase regression of `3 * batch` maps
/// drawn uniformly (the training loop's supervised ceiling, as many maps).
#[expect(clippy::too_many_arguments, reason = "the loop's state, passed down")]
fn step_loss(
    head: &Head,
    train: &FeatureMaps,
    index: &PhaseIndex,
    schedule: &NegativeSchedule,
    config: &StudyConfig,
    setting: &Setting,
    done: f64,
    rng: &mut ChaCha8Rng,
) -> Tensor<1> {
    let b = config.batch;
    let device = head.devices()[0].clone();
    if config.objective == Objective::PhaseRegression {
        let rows: Vec<usize> = (0..3 * b).map(|_| index.pair(rng, 0.0).anchor).collect();
        let phases: Vec<u16> = rows.iter().map(|&i| train.keys[i].phase).collect();
        let dim = setting.embedding;
        let targets = Tensor::<2>::from_data(
            TensorData::new(
                phase_targets(&phases, setting.num_phases, dim),
                [rows.len(), dim],
            ),
            &device,
        );
        let d = head.forward(tensor(train, &rows, &device)) - targets;
        return (d.clone() * d).sum_dim(1).mean().reshape([1]);
    }
    let [temperature, variance, weight] = config.cycle;
    let cycle = |rng: &mut ChaCha8Rng| {
        // As training's cycle objective: as many whole sequences (of distinct episodes) as the
        // triplets' maps fill, at least two, every ordered pair aligned.
        let t = usize::from(index.schedule_phases());
        let sequences = index.complete_sequences(rng, (3 * b / t.max(1)).max(2));
        let rows: Vec<usize> = sequences
            .iter()
            .flat_map(|&s| index.sequence_frames(s))
            .collect();
        let e = head.forward(tensor(train, &rows, &device));
        cycle_loss_of_sequences(&e, sequences.len(), t, temperature, variance)
    };
    if config.objective == Objective::CycleConsistency {
        return cycle(rng);
    }
    let rows = draw_rows(index, schedule, config, done, rng);
    let e = head.forward(tensor(train, &rows, &device));
    let triplet = triplet_loss(
        e.clone().narrow(0, 0, b),
        e.clone().narrow(0, b, b),
        e.narrow(0, 2 * b, b),
        config.margin,
    );
    if config.objective == Objective::TripletCycle {
        return triplet + cycle(rng).mul_scalar(weight);
    }
    triplet
}

/// Trains a `kind` head on `train`'s maps, validating on `val` every `eval_every` steps, and
/// scores the chosen and the last head on `held_out`. `progress(step)` after each step.
#[expect(clippy::cast_precision_loss, reason = "step counts far below 2^52")]
pub fn train_head(
    kind: HeadKind,
    config: &StudyConfig,
    setting: &Setting,
    train: &FeatureMaps,
    val: NamedMaps<'_>,
    held_out: &[NamedMaps<'_>],
    mut progress: impl FnMut(usize),
) -> Result<HeadResult, ReadoutError> {
    check(config)?;
    let started = Instant::now();
    let index = PhaseIndex::new(&train.keys, setting.num_phases);
    let schedule = NegativeSchedule {
        kind: config.negatives,
        num_phases: setting.num_phases,
        adjacent_fraction: 0.5,
        curriculum_fraction: 0.5,
    };
    let device = Device::flex().autodiff();
    // Each head's weights and triplets from (seed, head): the same head trains alike alone or
    // beside the others.
    let head_seed = derive_seed(config.seed, kind as u64);
    device.seed(head_seed);
    let head_config = HeadConfig {
        kind,
        maps: train.shape,
        embedding: setting.embedding,
        hidden: config.hidden,
        softmax_temperature: setting.softmax_temperature,
    };
    let mut head = head_config.init(&device);
    // burn draws parameters at first use: draw them now, from the seeded generator.
    head = head.clone().load_record(head.into_record());
    let parameters = head.num_params();
    let mut optim = AdamConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(head_seed);
    let inference = Device::flex();
    let mut curve = Vec::new();
    let (mut best, mut best_score, mut best_step) = (None, f64::NEG_INFINITY, 0);
    let (mut loss_sum, mut losses) = (0.0f64, 0usize);
    for step in 1..=config.steps {
        let done = (step - 1) as f64 / config.steps as f64;
        let loss = step_loss(
            &head, train, &index, &schedule, config, setting, done, &mut rng,
        );
        loss_sum += f64::from(loss.clone().into_scalar::<f32>());
        losses += 1;
        let grads = GradientsParams::from_grads(loss.backward(), &head);
        let lr = LrSchedule::Cosine.lr(config.lr, step - 1, config.steps);
        head = optim.step(lr, head, grads);
        progress(step);
        if step % config.eval_every == 0 || step == config.steps {
            let valid = head.valid();
            let scores = score(
                embed(&valid, val.1, &inference),
                setting.embedding,
                &val.1.keys,
                setting,
                val.0,
            )?;
            curve.push(CurvePoint {
                step,
                train_loss: loss_sum / losses.max(1) as f64,
                val: scores,
            });
            (loss_sum, losses) = (0.0, 0);
            let s = checkpoint_score(scores.exact, scores.voc, config.best_min_voc);
            if s > best_score || best.is_none() {
                (best_score, best_step) = (s, step);
                best = Some(valid);
            }
        }
    }
    let latest = head.valid();
    let best = best.expect("the last step always validates");
    let held = |h: &Head| {
        held_out
            .iter()
            .map(|&(name, maps)| {
                let e = embed(h, maps, &inference);
                Ok((
                    name.to_string(),
                    score(e, setting.embedding, &maps.keys, setting, name)?,
                ))
            })
            .collect::<Result<Vec<_>, ReadoutError>>()
    };
    let val_scores = curve
        .iter()
        .find(|p| p.step == best_step)
        .map(|p| p.val)
        .expect("the chosen step is on the curve");
    Ok(HeadResult {
        head: Some(kind),
        parameters,
        best_step,
        val: val_scores,
        held_out: held(&best)?,
        held_out_latest: held(&latest)?,
        seconds: started.elapsed().as_secs_f64(),
        curve,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use phasebench_dataset::DecodedSplit;

    /// Maps of `episodes` x 2 views x 8 phases, `[8, 4, 4]` each: channel 0 peaks at cell
    /// `2 * phase` (the phase is *where* it fires); the other seven peak as high at a random
    /// cell of each image (distractors a random read-out mixes in), over noise.
    fn synthetic(episodes: std::ops::Range<u64>) -> FeatureMaps {
        let (shape, mut keys, mut values) = ([8, 4, 4], Vec::new(), Vec::new());
        let mut rng = ChaCha8Rng::seed_from_u64(episodes.start);
        for episode in episodes {
            for view in 0..2u16 {
                for phase in 0..8u16 {
                    keys.push(FrameKey {
                        episode,
                        view,
                        phase,
                    });
                    for c in 0..8 {
                        let at = if c == 0 {
                            usize::from(phase) * 2
                        } else {
                            rand::Rng::random_range(&mut rng, 0..16)
                        };
                        for cell in 0..16 {
                            let noise: f32 = rand::Rng::random_range(&mut rng, 0.0..0.5);
                            let peak = cell == at;
                            values.push(noise + if peak { 6.0 } else { 0.0 });
                        }
                    }
                }
            }
        }
        FeatureMaps {
            shape,
            keys,
            values,
        }
    }

    fn study(steps: usize) -> StudyConfig {
        StudyConfig {
            steps,
            batch: 16,
            lr: 3e-2,
            margin: 0.2,
            objective: Objective::Triplet,
            cycle: [0.1, 0.001, 1.0],
            negatives: SamplerKind::Random,
            positive_other_episode: 0.0,
            eval_every: 50,
            best_min_voc: None,
            hidden: 8,
            seed: 1,
        }
    }

    const SETTING: Setting = Setting {
        num_phases: 8,
        robot_view: 1,
        embedding: 4,
        softmax_temperature: 1.0,
    };

    #[test]
    fn a_head_learns_where_the_phase_is_and_trains_the_same_twice() {
        let (train, val, test) = (synthetic(0..6), synthetic(6..9), synthetic(9..12));
        let run_with = |config: &StudyConfig| {
            train_head(
                HeadKind::SpatialSoftmax,
                config,
                &SETTING,
                &train,
                ("val", &val),
                &[("test", &test)],
                |_| {},
            )
            .unwrap()
        };
        let run = || run_with(&study(600));
        let mut untrained = study(1);
        untrained.lr = 0.0;
        let before = run_with(&untrained).held_out[0].1;
        let a = run();
        let first = a.curve.first().unwrap().val.exact;
        let test_scores = a.held_out[0].1;
        assert!(
            test_scores.exact > 0.8 && test_scores.voc > 0.9,
            "held out {test_scores:?}, first validation {first}, untrained {before:?}"
        );
        assert!(before.exact < 0.5, "untrained: {before:?}");
        assert_eq!(a.curve.len(), 12);
        let mut b = run();
        b.seconds = a.seconds;
        assert_eq!(a, b, "the same seed trains the same head");
    }

    /// The held-out scores of a spatial-softmax head trained with `config` on the synthetic
    /// splits (episodes 0-5 train, 6-8 val, 9-11 test).
    fn synthetic_test_scores(config: &StudyConfig) -> Scores {
        let (train, val, test) = (synthetic(0..6), synthetic(6..9), synthetic(9..12));
        let head = train_head(
            HeadKind::SpatialSoftmax,
            config,
            &SETTING,
            &train,
            ("val", &val),
            &[("test", &test)],
            |_| {},
        )
        .unwrap();
        head.held_out[0].1
    }

    #[test]
    fn a_phase_regression_probe_reads_the_phase_too() {
        let mut config = study(600);
        config.objective = Objective::PhaseRegression;
        // Untrained, as in the triplet test: within one phase 0.19, VOC 0.08.
        let scores = synthetic_test_scores(&config);
        assert!(scores.within_one > 0.8 && scores.voc > 0.9, "{scores:?}");
    }

    #[test]
    fn the_cycle_objectives_train_heads_that_align_the_sequences() {
        for objective in [Objective::CycleConsistency, Objective::TripletCycle] {
            let mut config = study(600);
            config.objective = objective;
            if objective == Objective::CycleConsistency {
                config.lr = 1e-2;
            } else {
                config.cycle[2] = 0.1;
            }
            // Untrained: exact 0.08, VOC 0.08 (the triplet test's). The cycle alone learns
            // slower than the triplet loss on these maps (0.40 / 0.38 here).
            let scores = synthetic_test_scores(&config);
            let (exact, voc) = if objective == Objective::TripletCycle {
                (0.4, 0.8)
            } else {
                (0.25, 0.3)
            };
            assert!(
                scores.exact > exact && scores.voc > voc,
                "{objective:?}: {scores:?}"
            );
        }
    }

    #[test]
    fn only_the_triplet_draws_and_the_regression_are_studied() {
        let maps = synthetic(0..3);
        let refused = |config: &StudyConfig| {
            train_head(
                HeadKind::Density,
                config,
                &SETTING,
                &maps,
                ("val", &maps),
                &[],
                |_| {},
            )
            .unwrap_err()
            .to_string()
        };
        let mut config = study(10);
        config.negatives = SamplerKind::Npairs;
        let err = refused(&config);
        assert!(err.contains("--negatives npairs"), "{err}");
        let mut config = study(10);
        config.objective = Objective::PhaseClassification;
        let err = refused(&config);
        assert!(err.contains("--objective phase-classification"), "{err}");
    }

    /// A split of `episodes` x 4 views x 16 phases of 32 px images.
    fn images(episodes: u64) -> DecodedSplit {
        let mut keys = Vec::new();
        for episode in 0..episodes {
            for view in 0..4 {
                for phase in 0..16 {
                    keys.push(FrameKey {
                        episode,
                        view,
                        phase,
                    });
                }
            }
        }
        let n = keys.len();
        DecodedSplit {
            width: 32,
            height: 32,
            images: (0..n * 32 * 32 * 3)
                .map(|i| u8::try_from(i * 7 % 251).unwrap())
                .collect(),
            keys,
            counts: vec![0; n],
            is_robot_view: vec![false; n],
        }
    }

    #[test]
    fn the_cache_gives_the_run_s_own_embeddings_and_is_read_back_or_computed_again() {
        let dir = tempfile::tempdir().unwrap();
        let split = images(2);
        let embedder = Embedder::untrained(ModelConfig::small(), 4);
        let load = |e: &Embedder| load_or_compute(dir.path(), "val", "d1", e, &split, |_, _| {});
        let (maps, status) = load(&embedder).unwrap();
        assert_eq!(status, CacheStatus::Computed);
        assert_eq!(maps.shape, embedder.map_shape(32, 32));
        // trunk then read-out on the cached maps: the run's embeddings, bit for bit.
        assert_eq!(
            embedder.read_out(&maps.values, maps.shape),
            embedder.embed_split(&split)
        );
        let (again, status) = load(&embedder).unwrap();
        assert_eq!(status, CacheStatus::Read);
        assert_eq!(again.values, maps.values);

        let (data, _) = cache::paths(dir.path(), "val");
        let bytes = std::fs::read(&data).unwrap();
        std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
        let (_, status) = load(&embedder).unwrap();
        let CacheStatus::Recomputed { why } = status else {
            panic!("{status:?}")
        };
        assert!(
            why.contains(&data.display().to_string()) && why.contains("truncated"),
            "{why}"
        );
        let other = Embedder::untrained(ModelConfig::small(), 5);
        let (_, status) = load(&other).unwrap();
        assert!(
            matches!(&status, CacheStatus::Recomputed { why } if why.contains("other weights")),
            "{status:?}"
        );
    }
}
