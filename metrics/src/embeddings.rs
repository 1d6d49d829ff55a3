//! Metrics on an embeddings table: the squared L2 distance, the nearest-phase rule
//! ([`nearest`]), complete sequences ([`Embeddings::sequences`]), the reference-sequence 1-NN
//! ([`reference_sequence_nn`]), cross-episode 1-NN phase accuracy, and the distance-to-go
//! ordering ([`value_order`]: the Value-Order Correlation and the per-phase distance to the
//! goal).

use std::collections::BTreeMap;
use std::ops::RangeInclusive;

use phasebench_dataset::FrameKey;
use serde::{Deserialize, Serialize};

use crate::rank::{kendall_tau_b, mean, spearman_rho};

/// Squared L2 distance of two embeddings.
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The nearest-phase rule: the position of the frame of `frames` nearest `query` in L2, with
/// its squared distance; ties go to the lower position (the first of equals). `None` when
/// `frames` is empty. The NN policy, the reference-sequence metrics and training's validation
/// all decide with it.
pub fn nearest<'a>(
    query: &[f32],
    frames: impl IntoIterator<Item = &'a [f32]>,
) -> Option<(usize, f32)> {
    let mut best: Option<(usize, f32)> = None;
    for (position, frame) in frames.into_iter().enumerate() {
        let d = sq_dist(query, frame);
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((position, d));
        }
    }
    best
}

/// For each image, its nearest neighbour among the images of *other* episodes (ties broken by
/// the lower index); `None` when there is no other episode. `[N, dim]` embeddings, one key per
/// image.
pub fn cross_episode_nn(embeddings: &[f32], dim: usize, keys: &[FrameKey]) -> Vec<Option<usize>> {
    let n = keys.len();
    let row = |i: usize| &embeddings[i * dim..(i + 1) * dim];
    (0..n)
        .map(|i| {
            let mut best: Option<(f32, usize)> = None;
            for j in 0..n {
                if keys[j].episode == keys[i].episode {
                    continue;
                }
                let d = sq_dist(row(i), row(j));
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, j));
                }
            }
            best.map(|(_, j)| j)
        })
        .collect()
}

/// Fraction of images whose cross-episode nearest neighbour has the same phase.
pub fn nn_phase_accuracy(embeddings: &[f32], dim: usize, keys: &[FrameKey]) -> f64 {
    let nn = cross_episode_nn(embeddings, dim, keys);
    nn_accuracy_and_error(&nn, keys).0
}

/// (exact-phase accuracy, mean |phase difference|) of cross-episode nearest neighbours `nn`.
/// The error says how far off the progress estimate is; for 16 phases, guessing uniformly at
/// random gives about 5.3.
pub fn nn_accuracy_and_error(nn: &[Option<usize>], keys: &[FrameKey]) -> (f64, f64) {
    let mut correct = 0usize;
    let mut error = 0u64;
    let mut queries = 0usize;
    for (i, j) in nn.iter().enumerate() {
        if let Some(j) = *j {
            queries += 1;
            correct += usize::from(keys[j].phase == keys[i].phase);
            error += u64::from(keys[j].phase.abs_diff(keys[i].phase));
        }
    }
    if queries == 0 {
        (0.0, 0.0)
    } else {
        #[expect(clippy::cast_precision_loss, reason = "counts far below 2^52")]
        (
            correct as f64 / queries as f64,
            error as f64 / queries as f64,
        )
    }
}

/// Embeddings of a set of frames: `values` is `[keys.len(), dim]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Embeddings {
    /// Embedding width.
    pub dim: usize,
    /// `[N, dim]`.
    pub values: Vec<f32>,
    /// `[N]`: the frame each row embeds.
    pub keys: Vec<FrameKey>,
}

/// Errors of the metrics: inputs that do not describe complete sequences.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// `values` does not hold `keys.len() * dim` numbers.
    #[error("embeddings: {values} values for {keys} keys of width {dim}")]
    Shape {
        /// Values given.
        values: usize,
        /// Keys given.
        keys: usize,
        /// Width.
        dim: usize,
    },
    /// A sequence lacks a phase, or has one twice.
    #[error("episode {episode}, view {view}: {problem}")]
    Sequence {
        /// Episode.
        episode: u64,
        /// View.
        view: u16,
        /// What is wrong.
        problem: String,
    },
    /// Fewer than two episodes: nothing to compare across.
    #[error("{0} episode(s) with this view: the metrics compare different episodes, need two")]
    TooFewEpisodes(usize),
    /// A mean reference asked for more demonstrations than there are other episodes.
    #[error(
        "a mean reference of {asked} demonstration(s): {available} other episode(s) available (at least one needed)"
    )]
    Demonstrations {
        /// Demonstrations asked for.
        asked: usize,
        /// Episodes other than the query's.
        available: usize,
    },
    /// A query averaged over views asked for no view, or for one a query episode lacks.
    #[error("a query averaged over views {views:?}: {}", match episode {
        Some(e) => format!("episode {e} lacks one of them"),
        None => "no view given".to_string(),
    })]
    QueryViews {
        /// The views asked for.
        views: Vec<u16>,
        /// The query episode that lacks one (`None`: no view was given).
        episode: Option<u64>,
    },
}

/// The row indices of every complete sequence, by (episode, view), each in phase order.
pub type Sequences = BTreeMap<(u64, u16), Vec<usize>>;

impl Embeddings {
    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.dim..(i + 1) * self.dim]
    }

    /// The sequences, checked complete: phases `0..num_phases`, each once.
    pub fn sequences(&self, num_phases: u16) -> Result<Sequences, MetricsError> {
        self.gather(Some(num_phases))
    }

    /// Sequences of any length (the episodes of a LeRobot dataset): by (episode, view), rows
    /// in frame order; each sequence's frames must be `0..len`, each once.
    pub fn ordered_sequences(&self) -> Result<Sequences, MetricsError> {
        self.gather(None)
    }

    /// The sequences, of `num_phases` frames each where given, else each as long as its last
    /// frame; every position filled once.
    fn gather(&self, num_phases: Option<u16>) -> Result<Sequences, MetricsError> {
        if self.values.len() != self.keys.len() * self.dim || self.dim == 0 {
            return Err(MetricsError::Shape {
                values: self.values.len(),
                keys: self.keys.len(),
                dim: self.dim,
            });
        }
        let word = if num_phases.is_some() {
            "phase"
        } else {
            "frame"
        };
        let fixed = num_phases.map_or(0, usize::from);
        let mut seqs: BTreeMap<(u64, u16), Vec<Option<usize>>> = BTreeMap::new();
        for (i, k) in self.keys.iter().enumerate() {
            let seq = seqs
                .entry((k.episode, k.view))
                .or_insert_with(|| vec![None; fixed]);
            let bad = |problem: String| MetricsError::Sequence {
                episode: k.episode,
                view: k.view,
                problem,
            };
            let p = usize::from(k.phase);
            match num_phases {
                Some(n) if p >= fixed => {
                    return Err(bad(format!("phase {p} >= num_phases {n}")));
                }
                None if seq.len() <= p => seq.resize(p + 1, None),
                _ => {}
            }
            if seq[p].replace(i).is_some() {
                return Err(bad(format!("{word} {p} appears twice")));
            }
        }
        seqs.into_iter()
            .map(|((episode, view), seq)| {
                let complete: Option<Vec<usize>> = seq.iter().copied().collect();
                complete.map(|s| ((episode, view), s)).ok_or_else(|| {
                    let missing: Vec<usize> =
                        (0..seq.len()).filter(|&p| seq[p].is_none()).collect();
                    MetricsError::Sequence {
                        episode,
                        view,
                        problem: format!("missing {word}s {missing:?}"),
                    }
                })
            })
            .collect()
    }

    /// The phase (position in `reference`, a sequence's rows) of the nearest neighbour of row
    /// `query` ([`nearest`]).
    pub fn nearest(&self, query: usize, reference: &[usize]) -> usize {
        nearest(self.row(query), reference.iter().map(|&r| self.row(r))).map_or(0, |(p, _)| p)
    }
}

/// The sequences of view `view`, by episode, at least two.
pub fn of_view(seqs: &Sequences, view: u16) -> Result<Vec<(u64, &Vec<usize>)>, MetricsError> {
    let out: Vec<(u64, &Vec<usize>)> = seqs
        .iter()
        .filter(|((_, v), _)| *v == view)
        .map(|((e, _), s)| (*e, s))
        .collect();
    if out.len() < 2 {
        return Err(MetricsError::TooFewEpisodes(out.len()));
    }
    Ok(out)
}

/// Reads a metric that JSON holds as `null` where it was undefined (NaN: `serde_json` writes
/// NaN as `null`) back as NaN, so a report round-trips (issue #14: tau over 2 episodes). For
/// `#[serde(deserialize_with = ...)]`; the leaderboard's files use it too.
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Nearest-neighbour phase recognition against a reference sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NnStats {
    /// Query view.
    pub query_view: u16,
    /// Reference view.
    pub reference_view: u16,
    /// Ordered (query episode, reference episode) pairs.
    pub pairs: usize,
    /// Fraction of query frames whose neighbour has their phase.
    #[serde(deserialize_with = "nan_if_null")]
    pub accuracy: f64,
    /// Mean |predicted phase − phase|.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_abs_error: f64,
    /// `confusion[true phase][predicted phase]`: query frames.
    pub confusion: Vec<Vec<u64>>,
    /// Per query episode (in episode order): the share of its frames, over all its pairs,
    /// whose neighbour has their phase. Pairs share episodes (each is a query of 79 pairs and a
    /// reference of 79 more in an 80-episode split), so an interval resamples these, not the
    /// pairs; `accuracy` is their mean where every query episode has as many pairs (a split
    /// with every view of every episode). Empty in offline reports before format 4.
    #[serde(default)]
    pub accuracy_per_episode: Vec<f64>,
}

/// The running counts behind an [`NnStats`]: one query frame at a time, one query episode's
/// share when it ends.
struct NnTally {
    confusion: Vec<Vec<u64>>,
    pairs: usize,
    frames: usize,
    exact: usize,
    abs_error: usize,
    accuracy_per_episode: Vec<f64>,
    episode_start: (usize, usize),
}

impl NnTally {
    fn new(num_phases: usize) -> Self {
        Self {
            confusion: vec![vec![0u64; num_phases]; num_phases],
            pairs: 0,
            frames: 0,
            exact: 0,
            abs_error: 0,
            accuracy_per_episode: Vec::new(),
            episode_start: (0, 0),
        }
    }

    fn score(&mut self, phase: usize, predicted: usize) {
        self.confusion[phase][predicted] += 1;
        self.frames += 1;
        self.exact += usize::from(predicted == phase);
        self.abs_error += predicted.abs_diff(phase);
    }

    #[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
    fn end_query_episode(&mut self) {
        let (frames_before, exact_before) = self.episode_start;
        let n = self.frames - frames_before;
        if n > 0 {
            self.accuracy_per_episode
                .push((self.exact - exact_before) as f64 / n as f64);
        }
        self.episode_start = (self.frames, self.exact);
    }

    #[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
    fn finish(self, query_view: u16, reference_view: u16) -> NnStats {
        NnStats {
            query_view,
            reference_view,
            pairs: self.pairs,
            accuracy: self.exact as f64 / self.frames.max(1) as f64,
            mean_abs_error: self.abs_error as f64 / self.frames.max(1) as f64,
            confusion: self.confusion,
            accuracy_per_episode: self.accuracy_per_episode,
        }
    }
}

/// [`NnStats`] of query view `query_view` against reference view `reference_view`, over every
/// ordered pair of different episodes.
pub fn reference_sequence_nn(
    emb: &Embeddings,
    num_phases: u16,
    query_view: u16,
    reference_view: u16,
) -> Result<NnStats, MetricsError> {
    let seqs = emb.sequences(num_phases)?;
    let queries = of_view(&seqs, query_view)?;
    let references = of_view(&seqs, reference_view)?;
    let mut tally = NnTally::new(usize::from(num_phases));
    for &(qe, q) in &queries {
        for &(re, r) in &references {
            if qe == re {
                continue;
            }
            tally.pairs += 1;
            for (phase, &row) in q.iter().enumerate() {
                tally.score(phase, emb.nearest(row, r));
            }
        }
        tally.end_query_episode();
    }
    Ok(tally.finish(query_view, reference_view))
}

/// [`NnStats`] against a reference made of several demonstrations: each query episode's
/// frames against the per-phase mean embedding of `demonstrations` other episodes'
/// `reference_view` sequences (the episodes after the query's in episode order, wrapping
/// around). The query frame of a phase is the mean embedding of that phase's images from
/// `query_views` (one view: the image itself; several: a robot that looks from several
/// viewpoints before it decides). `pairs` counts the query episodes; the stats' `query_view`
/// is the first of `query_views`. One demonstration and one view is a subset of
/// [`reference_sequence_nn`]'s pairs; the gain as demonstrations (views) are added measures how
/// much of the 1-NN error the reference's (query's) own noise makes.
///
/// # Errors
/// [`MetricsError::Demonstrations`] when `demonstrations` is 0 or more than the episodes other
/// than a query's; [`MetricsError::QueryViews`] when `query_views` is empty or a query episode
/// lacks one of them.
pub fn mean_reference_nn(
    emb: &Embeddings,
    num_phases: u16,
    query_views: &[u16],
    reference_view: u16,
    demonstrations: usize,
) -> Result<NnStats, MetricsError> {
    let seqs = emb.sequences(num_phases)?;
    let &first_view = query_views.first().ok_or(MetricsError::QueryViews {
        views: Vec::new(),
        episode: None,
    })?;
    let queries = of_view(&seqs, first_view)?;
    let references = of_view(&seqs, reference_view)?;
    let n = usize::from(num_phases);
    let mut tally = NnTally::new(n);
    for &(qe, _) in &queries {
        let views: Vec<&Vec<usize>> = query_views
            .iter()
            .map(|&v| seqs.get(&(qe, v)))
            .collect::<Option<_>>()
            .ok_or_else(|| MetricsError::QueryViews {
                views: query_views.to_vec(),
                episode: Some(qe),
            })?;
        let start = references.partition_point(|&(re, _)| re <= qe);
        let mut demos: Vec<&Vec<usize>> = (0..references.len())
            .map(|i| references[(start + i) % references.len()])
            .filter(|&(re, _)| re != qe)
            .map(|(_, r)| r)
            .collect();
        if demonstrations == 0 || demos.len() < demonstrations {
            return Err(MetricsError::Demonstrations {
                asked: demonstrations,
                available: demos.len(),
            });
        }
        demos.truncate(demonstrations);
        let reference: Vec<f32> = (0..n)
            .flat_map(|phase| mean_of(demos.iter().map(|r| emb.row(r[phase]))))
            .collect();
        tally.pairs += 1;
        for phase in 0..n {
            let query = mean_of(views.iter().map(|q| emb.row(q[phase])));
            let predicted = nearest(&query, reference.chunks_exact(emb.dim)).map_or(0, |(p, _)| p);
            tally.score(phase, predicted);
        }
        tally.end_query_episode();
    }
    Ok(tally.finish(first_view, reference_view))
}

/// The element-wise mean of equally long vectors, summed in order and then scaled by one over
/// their number: a reference averaged over demonstrations or a query over views, offline
/// ([`mean_reference_nn`]) and in closed loop (`phasebench_eval::harness::mean_references`, the
/// harness's looks per decision).
///
/// # Panics
/// If `parts` is empty or their lengths differ.
pub fn mean_of<'a>(parts: impl IntoIterator<Item = &'a [f32]>) -> Vec<f32> {
    let mut parts = parts.into_iter();
    let mut mean = parts
        .next()
        .expect("a mean of at least one vector")
        .to_vec();
    let mut count = 1usize;
    for part in parts {
        assert_eq!(part.len(), mean.len(), "vectors of one length");
        mean.iter_mut().zip(part).for_each(|(m, x)| *m += x);
        count += 1;
    }
    #[expect(clippy::cast_precision_loss, reason = "a few demonstrations")]
    let scale = 1.0 / count as f32;
    mean.iter_mut().for_each(|m| *m *= scale);
    mean
}

/// One true phase's row of an [`NnStats`] confusion matrix: how its query frames fared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseStats {
    /// The true phase.
    pub phase: usize,
    /// Query frames of that phase.
    pub frames: u64,
    /// Share whose neighbour has their phase (NaN without frames).
    pub accuracy: f64,
    /// Share whose neighbour is at most one phase away.
    pub within_one: f64,
    /// Mean |predicted phase - phase|.
    pub mean_abs_error: f64,
    /// Mean signed error, predicted phase - phase (0: unbiased; NaN without frames).
    pub mean_error: f64,
    /// Standard deviation of the signed error (population, over the row's frames).
    pub sd_error: f64,
}

impl PhaseStats {
    /// Phases left after this one, `num_phases - 1 - phase` (counting: the objects still in
    /// the source container, the dataset's `count`).
    pub fn remaining(&self, num_phases: usize) -> usize {
        num_phases.saturating_sub(self.phase + 1)
    }
}

impl NnStats {
    /// Accuracy, within-one share and mean |dphase| per true phase, from the confusion matrix
    /// (where along the task an embedder fails: counting's errors grow with the count).
    pub fn per_phase(&self) -> Vec<PhaseStats> {
        self.confusion
            .iter()
            .enumerate()
            .map(|(phase, row)| {
                let c = RowCounts::of(phase, row);
                let mean_error = share(c.over, c.frames) - share(c.under, c.frames);
                let mean_square = share(c.squares, c.frames);
                PhaseStats {
                    phase,
                    frames: c.frames,
                    accuracy: share(c.exact, c.frames),
                    within_one: share(c.within_one, c.frames),
                    mean_abs_error: share(c.abs_error, c.frames),
                    mean_error,
                    sd_error: (mean_square - mean_error * mean_error).max(0.0).sqrt(),
                }
            })
            .collect()
    }

    /// Share of all query frames whose neighbour is at most one phase away (NaN without
    /// frames).
    pub fn within_one(&self) -> f64 {
        let (near, all) = self
            .confusion
            .iter()
            .enumerate()
            .map(|(phase, row)| RowCounts::of(phase, row))
            .fold((0, 0), |(n, a), c| (n + c.within_one, a + c.frames));
        share(near, all)
    }

    /// [`Self::per_phase`]'s rows with frames whose remaining phases lie in `remaining`.
    pub fn phases_remaining(&self, remaining: RangeInclusive<usize>) -> Vec<PhaseStats> {
        let n = self.confusion.len();
        self.per_phase()
            .into_iter()
            .filter(|p| p.frames > 0 && remaining.contains(&p.remaining(n)))
            .collect()
    }

    /// The error variance per remaining phase, `sd_error^2 / remaining`, averaged over the
    /// phases with frames whose remaining phases lie in `remaining` (NaN if none). Independent
    /// noise per remaining step (counting: per object left) makes it flat in the count; a
    /// constant is its level. Keep `remaining` away from the ends, where the phase range
    /// truncates the errors (issue #21 reads 2..=12 of 16 phases).
    #[expect(clippy::cast_precision_loss, reason = "16 phases")]
    pub fn variance_per_remaining_phase(&self, remaining: RangeInclusive<usize>) -> f64 {
        let n = self.confusion.len();
        let v: Vec<f64> = self
            .phases_remaining(remaining)
            .iter()
            .filter(|p| p.remaining(n) > 0)
            .map(|p| p.sd_error * p.sd_error / p.remaining(n) as f64)
            .collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}

/// `k / n`, NaN without frames.
#[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
fn share(k: u64, n: u64) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        k as f64 / n as f64
    }
}

/// A confusion row's frame counts: all, exact, within one phase, and the summed |dphase|,
/// dphase^2, and dphase above and below the true phase.
struct RowCounts {
    frames: u64,
    exact: u64,
    within_one: u64,
    abs_error: u64,
    squares: u64,
    over: u64,
    under: u64,
}

impl RowCounts {
    fn of(phase: usize, row: &[u64]) -> Self {
        let mut c = Self {
            frames: 0,
            exact: 0,
            within_one: 0,
            abs_error: 0,
            squares: 0,
            over: 0,
            under: 0,
        };
        for (predicted, &n) in row.iter().enumerate() {
            let d = predicted.abs_diff(phase) as u64;
            c.frames += n;
            c.exact += if d == 0 { n } else { 0 };
            c.within_one += if d <= 1 { n } else { 0 };
            c.abs_error += n * d;
            c.squares += n * d * d;
            *if predicted > phase {
                &mut c.over
            } else {
                &mut c.under
            } += n * d;
        }
        c
    }
}

/// Mean squared distance of `[N, dim]` embeddings to their centroid (0: all alike).
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn spread(embeddings: &[f32], dim: usize) -> f64 {
    let n = embeddings.len() / dim.max(1);
    if n == 0 {
        return 0.0;
    }
    let mut mean = vec![0f64; dim];
    for row in embeddings.chunks_exact(dim) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += f64::from(*v) / n as f64;
        }
    }
    embeddings
        .chunks_exact(dim)
        .map(|row| {
            row.iter()
                .zip(&mean)
                .map(|(v, m)| (f64::from(*v) - m).powi(2))
                .sum::<f64>()
        })
        .sum::<f64>()
        / n as f64
}

/// [`nan_if_null`] for each element of a list.
fn nans_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}

/// Distance to the goal along sequences, and how well it orders the phases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueOrder {
    /// Query view.
    pub view: u16,
    /// Goal view (the goal is the last phase of a reference sequence of another episode).
    pub goal_view: u16,
    /// Ordered (query, goal) episode pairs.
    pub pairs: usize,
    /// Mean Spearman ρ of (phase, −distance to the goal) over every pair, an undefined ρ
    /// counted as 0.
    #[serde(deserialize_with = "nan_if_null")]
    pub voc: f64,
    /// Pairs where ρ is undefined (all distances equal), counted as 0.
    pub voc_undefined: usize,
    /// Per query episode (in episode order): the mean ρ of its pairs, undefined as 0 (see
    /// [`crate::Alignment::tau_per_episode`]). Empty in reports before format 3.
    #[serde(default)]
    pub voc_per_episode: Vec<f64>,
    /// Per phase: mean L2 distance to the goal.
    #[serde(deserialize_with = "nans_if_null")]
    pub distance_mean: Vec<f64>,
    /// Per phase: its standard deviation over the pairs.
    #[serde(deserialize_with = "nans_if_null")]
    pub distance_std: Vec<f64>,
}

impl ValueOrder {
    /// Kendall's τ-b of (phase, mean distance to the goal) over [`Self::distance_mean`]: −1
    /// when the mean distance falls at every phase (the paper's figure 10), +1 when it rises at
    /// every one; NaN when it is undefined (fewer than two phases, or every mean equal).
    #[expect(clippy::cast_precision_loss, reason = "phase indices, below 2^52")]
    pub fn distance_tau(&self) -> f64 {
        let phases: Vec<f64> = (0..self.distance_mean.len()).map(|p| p as f64).collect();
        kendall_tau_b(&phases, &self.distance_mean).unwrap_or(f64::NAN)
    }
}

/// [`ValueOrder`] of the query sequences of `view` against goals from `goal_view`.
pub fn value_order(
    emb: &Embeddings,
    num_phases: u16,
    view: u16,
    goal_view: u16,
) -> Result<ValueOrder, MetricsError> {
    let seqs = emb.sequences(num_phases)?;
    Ok(value_order_of(
        emb,
        &of_view(&seqs, view)?,
        &of_view(&seqs, goal_view)?,
        [view, goal_view],
        &|_, _| true,
    ))
}

/// [`ValueOrder`] of `queries` (any lengths: ρ of frame index and −distance) against the last
/// frames of `goals`, every pair of different episodes for which `paired(query, goal)` holds;
/// the distance curves are per frame index, over the pairs whose query has that frame.
#[expect(clippy::cast_precision_loss, reason = "pair counts far below 2^52")]
pub fn value_order_of(
    emb: &Embeddings,
    queries: &[(u64, &Vec<usize>)],
    goals: &[(u64, &Vec<usize>)],
    [view, goal_view]: [u16; 2],
    paired: &dyn Fn(u64, u64) -> bool,
) -> ValueOrder {
    let mut curves: Vec<Vec<f64>> = Vec::new();
    let (mut vocs, mut undefined) = (Vec::new(), 0usize);
    let mut voc_per_episode = Vec::with_capacity(queries.len());
    for &(qe, q) in queries {
        let first = vocs.len();
        let frames: Vec<f64> = (0..q.len()).map(|i| i as f64).collect();
        for &(ge, g) in goals {
            if qe == ge || !paired(qe, ge) {
                continue;
            }
            let Some(&last) = g.last() else { continue };
            let goal = emb.row(last);
            let d: Vec<f64> = q
                .iter()
                .map(|&row| f64::from(sq_dist(emb.row(row), goal)).sqrt())
                .collect();
            let neg: Vec<f64> = d.iter().map(|v| -v).collect();
            vocs.push(spearman_rho(&frames, &neg).unwrap_or_else(|| {
                undefined += 1;
                0.0
            }));
            curves.push(d);
        }
        voc_per_episode.push(mean(&vocs[first..]));
    }
    let longest = curves.iter().map(Vec::len).max().unwrap_or(0);
    let at = |p: usize| curves.iter().filter_map(move |c| c.get(p).copied());
    let distance_mean: Vec<f64> = (0..longest)
        .map(|p| mean(&at(p).collect::<Vec<_>>()))
        .collect();
    let distance_std = (0..longest)
        .map(|p| {
            let m = distance_mean[p];
            let values: Vec<f64> = at(p).collect();
            (values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / values.len().max(1) as f64)
                .sqrt()
        })
        .collect();
    ValueOrder {
        view,
        goal_view,
        pairs: curves.len(),
        voc: mean(&vocs),
        voc_undefined: undefined,
        voc_per_episode,
        distance_mean,
        distance_std,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_phase_rows_read_the_confusion_matrix() {
        let stats = NnStats {
            query_view: 0,
            reference_view: 0,
            pairs: 1,
            accuracy: 0.0,
            mean_abs_error: 0.0,
            // phase 0: 3 right, 1 one off; phase 1: 2 two off (to 3), 2 one off (to 0);
            // phase 2: no frames; phase 3: 4 right.
            confusion: vec![
                vec![3, 1, 0, 0],
                vec![2, 0, 0, 2],
                vec![0, 0, 0, 0],
                vec![0, 0, 0, 4],
            ],
            accuracy_per_episode: Vec::new(),
        };
        let rows = stats.per_phase();
        assert_eq!(rows.len(), 4);
        assert_eq!(
            (rows[0].frames, rows[0].accuracy, rows[0].within_one),
            (4, 0.75, 1.0)
        );
        assert!((rows[0].mean_abs_error - 0.25).abs() < 1e-12);
        assert_eq!((rows[1].accuracy, rows[1].within_one), (0.0, 0.5));
        assert!((rows[1].mean_abs_error - 1.5).abs() < 1e-12);
        assert_eq!(rows[2].frames, 0);
        assert!(rows[2].accuracy.is_nan() && rows[2].mean_abs_error.is_nan());
        assert_eq!(
            (rows[3].accuracy, rows[3].within_one, rows[3].mean_abs_error),
            (1.0, 1.0, 0.0)
        );
        // Signed errors: phase 0 is {0, 0, 0, +1}: mean 1/4, variance 1/4 - 1/16 = 3/16;
        // phase 1 is {+2, +2, -1, -1}: mean 1/2, variance 10/4 - 1/4 = 9/4.
        assert!((rows[0].mean_error - 0.25).abs() < 1e-12);
        assert!((rows[0].sd_error - (3.0f64 / 16.0).sqrt()).abs() < 1e-12);
        assert!((rows[1].mean_error - 0.5).abs() < 1e-12);
        assert!((rows[1].sd_error - 1.5).abs() < 1e-12);
        assert!(rows[2].mean_error.is_nan());
        assert_eq!((rows[3].mean_error, rows[3].sd_error), (0.0, 0.0));
        assert_eq!(
            (
                rows[0].remaining(4),
                rows[1].remaining(4),
                rows[3].remaining(4)
            ),
            (3, 2, 0)
        );
        // Per remaining phase: phase 0 (3 left) 3/16 / 3, phase 1 (2 left) 9/4 / 2; phase 2 has
        // no frames and phase 3 none left, so neither counts.
        let both = (1.0 / 16.0 + 9.0 / 8.0) / 2.0;
        assert!((stats.variance_per_remaining_phase(0..=3) - both).abs() < 1e-12);
        assert!((stats.variance_per_remaining_phase(2..=2) - 9.0 / 8.0).abs() < 1e-12);
        assert!(stats.variance_per_remaining_phase(5..=9).is_nan());
        // 4 + 2 + 4 of 12 frames within one phase.
        assert!((stats.within_one() - 10.0 / 12.0).abs() < 1e-12);
        let empty = NnStats {
            confusion: vec![vec![0; 2]; 2],
            ..stats
        };
        assert!(empty.within_one().is_nan());
    }

    #[test]
    fn ordered_sequences_take_any_length_and_name_a_gap_or_a_repeat() {
        let key = |episode, phase| FrameKey {
            episode,
            view: 0,
            phase,
        };
        let emb = |keys: Vec<FrameKey>| Embeddings {
            dim: 1,
            values: vec![0.0; keys.len()],
            keys,
        };
        let s = emb(vec![key(0, 0), key(0, 1), key(0, 2), key(1, 1), key(1, 0)])
            .ordered_sequences()
            .unwrap();
        assert_eq!(s[&(0, 0)], vec![0, 1, 2]);
        assert_eq!(s[&(1, 0)], vec![4, 3]);
        let gap = emb(vec![key(0, 0), key(0, 2)])
            .ordered_sequences()
            .unwrap_err();
        assert!(
            gap.to_string()
                .contains("episode 0, view 0: missing frames [1]"),
            "{gap}"
        );
        let twice = emb(vec![key(0, 0), key(0, 0)])
            .ordered_sequences()
            .unwrap_err();
        assert!(
            twice.to_string().contains("frame 0 appears twice"),
            "{twice}"
        );
        // The fixed-length rule still names phases.
        let long = emb(vec![key(0, 0), key(0, 3)]).sequences(2).unwrap_err();
        assert!(
            long.to_string().contains("phase 3 >= num_phases 2"),
            "{long}"
        );
    }

    #[test]
    fn nn_accuracy_of_known_embeddings() {
        let key = |episode, phase| FrameKey {
            episode,
            view: 0,
            phase,
        };
        let keys = [key(0, 0), key(0, 1), key(1, 0), key(1, 1)];
        // 1-d embeddings: episode 1's phases are swapped relative to episode 0's.
        let good = [0.0, 1.0, 0.1, 1.1];
        assert_eq!(nn_phase_accuracy(&good, 1, &keys), 1.0);
        let swapped = [0.0, 1.0, 1.1, 0.1];
        assert_eq!(nn_phase_accuracy(&swapped, 1, &keys), 0.0);
        let nn = cross_episode_nn(&swapped, 1, &keys);
        assert_eq!(nn, [Some(3), Some(2), Some(1), Some(0)]);
        assert_eq!(nn_accuracy_and_error(&nn, &keys), (0.0, 1.0));
    }

    /// 1-d embeddings of three episodes x `views` x four phases, `value(episode, view, phase)`
    /// each, in (episode, view, phase) order.
    fn three_episodes(views: &[u16], value: impl Fn(u64, u16, u16) -> f32) -> Embeddings {
        let mut keys = Vec::new();
        let mut values = Vec::new();
        for episode in 0..3u64 {
            for &view in views {
                for phase in 0..4u16 {
                    keys.push(FrameKey {
                        episode,
                        view,
                        phase,
                    });
                    values.push(value(episode, view, phase));
                }
            }
        }
        Embeddings {
            dim: 1,
            values,
            keys,
        }
    }

    #[test]
    fn reference_sequence_nn_of_known_embeddings() {
        // 3 episodes x 2 views x 4 phases, 1-d embeddings. View 1 embeds phase p at p, except
        // episode 2's phase 3, which sits at 1.2: nearest to phase 1 in the other episodes.
        let emb = three_episodes(&[0, 1], |episode, view, phase| {
            match (episode, view, phase) {
                (_, 0, _) => 0.0,
                (2, 1, 3) => 1.2,
                (_, _, p) => f32::from(p),
            }
        });
        let stats = reference_sequence_nn(&emb, 4, 1, 1).unwrap();
        // 6 ordered pairs x 4 frames = 24 queries. Wrong: episode 2's phase 3 against episodes
        // 0 and 1 (predicted 1, error 2 each); and phase 3 of episodes 0 and 1 against episode
        // 2 (its nearest is phase 2 at 2.0 vs 1.2: still 2 -> error 1 each).
        assert_eq!(stats.pairs, 6);
        assert!((stats.accuracy - 20.0 / 24.0).abs() < 1e-12, "{stats:?}");
        assert!(
            (stats.mean_abs_error - 6.0 / 24.0).abs() < 1e-12,
            "{stats:?}"
        );
        // Per query episode: 0 and 1 miss one frame of 8 (their phase 3 against episode 2),
        // episode 2 misses its phase 3 against both others; their mean is the accuracy.
        assert_eq!(stats.accuracy_per_episode, [0.875, 0.875, 0.75]);
        // View 0 embeds everything alike: ties go to phase 0.
        let alike = reference_sequence_nn(&emb, 4, 0, 0).unwrap();
        assert!((alike.accuracy - 0.25).abs() < 1e-12);
        let one = Embeddings {
            dim: 1,
            values: emb.values[..8].to_vec(),
            keys: emb.keys[..8].to_vec(),
        };
        assert!(matches!(
            reference_sequence_nn(&one, 4, 1, 1),
            Err(MetricsError::TooFewEpisodes(1))
        ));
    }

    /// The embeddings of [`reference_sequence_nn_of_known_embeddings`], against mean references.
    #[test]
    fn mean_reference_averages_the_demonstrations_noise() {
        let emb = three_episodes(&[1], |episode, _, phase| {
            if (episode, phase) == (2, 3) {
                1.2
            } else {
                f32::from(phase)
            }
        });
        // One demonstration, the next episode (wrapping): episode 0 against 1 (all right), 1
        // against 2 (its phase 3 at 3.0 is nearest 2.0), 2 against 0 (its 1.2 is nearest 1).
        let one = mean_reference_nn(&emb, 4, &[1], 1, 1).unwrap();
        assert_eq!(one.pairs, 3);
        assert_eq!(one.accuracy_per_episode, [1.0, 0.75, 0.75]);
        assert_eq!(one.confusion[3], [0, 1, 1, 1]);
        // Two: episodes 0 and 1 see phase 3 at (3 + 1.2) / 2 = 2.1, nearer 3.0 than 2.0 is,
        // so the outlier no longer misleads them; episode 2's own outlier still errs by 2.
        let two = mean_reference_nn(&emb, 4, &[1], 1, 2).unwrap();
        assert_eq!(two.accuracy_per_episode, [1.0, 1.0, 0.75]);
        assert!((two.accuracy - 11.0 / 12.0).abs() < 1e-12, "{two:?}");
        assert!((two.mean_abs_error - 2.0 / 12.0).abs() < 1e-12, "{two:?}");
        for demonstrations in [0, 3] {
            let err = mean_reference_nn(&emb, 4, &[1], 1, demonstrations).unwrap_err();
            assert!(
                matches!(err, MetricsError::Demonstrations { asked, available: 2 } if asked == demonstrations),
                "{err}"
            );
        }
    }

    /// A second view whose images err the other way: the query averaged over both views is
    /// right where either alone is wrong.
    #[test]
    fn a_query_averaged_over_views_averages_their_noise() {
        // Episode 2 sees phase 1 at 1.6 from view 0 and at 0.4 from view 1.
        let emb = three_episodes(&[0, 1], |episode, view, phase| {
            let noise = match (episode, phase, view) {
                (2, 1, 0) => 0.6,
                (2, 1, 1) => -0.6,
                _ => 0.0,
            };
            f32::from(phase) + noise
        });
        let alone = |v| mean_reference_nn(&emb, 4, &[v], 0, 1).unwrap();
        assert_eq!(alone(0).accuracy_per_episode, [1.0, 1.0, 0.75]);
        assert_eq!(alone(0).confusion[1], [0, 2, 1, 0]);
        assert_eq!(alone(1).confusion[1], [1, 2, 0, 0]);
        let both = mean_reference_nn(&emb, 4, &[0, 1], 0, 1).unwrap();
        assert_eq!(both.accuracy_per_episode, [1.0, 1.0, 1.0]);
        assert_eq!(
            (both.query_view, both.reference_view, both.pairs),
            (0, 0, 3)
        );
        for (views, episode) in [(vec![], None), (vec![0, 5], Some(0))] {
            let err = mean_reference_nn(&emb, 4, &views, 0, 1).unwrap_err();
            assert!(
                matches!(&err, MetricsError::QueryViews { views: v, episode: e } if *v == views && *e == episode),
                "{err}"
            );
        }
    }

    #[test]
    fn the_nearest_phase_rule_breaks_ties_low() {
        let frames = [[0.0f32, 1.0], [1.0, 0.0], [0.0, 1.0]];
        let rows = || frames.iter().map(<[f32; 2]>::as_slice);
        let (position, d) = nearest(&[0.0, 0.9], rows()).unwrap();
        assert_eq!(position, 0);
        assert!((d - 0.01).abs() < 1e-6, "{d}");
        // Equidistant from all three: the first.
        assert_eq!(nearest(&[0.5, 0.5], rows()).map(|(p, _)| p), Some(0));
        assert_eq!(nearest(&[1.0, 0.1], rows()).map(|(p, _)| p), Some(1));
        assert_eq!(nearest(&[0.0, 0.0], std::iter::empty()), None);
    }

    #[test]
    fn spread_is_zero_for_a_collapse() {
        assert_eq!(spread(&[0.6, 0.8, 0.6, 0.8], 2), 0.0);
        // (1, 0) and (-1, 0): centroid 0, each at squared distance 1.
        assert!((spread(&[1.0, 0.0, -1.0, 0.0], 2) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn distance_tau_is_minus_one_when_the_distance_falls_at_every_phase() {
        let order = |distance_mean: Vec<f64>| ValueOrder {
            view: 0,
            goal_view: 0,
            pairs: 1,
            voc: 1.0,
            voc_undefined: 0,
            voc_per_episode: vec![1.0],
            distance_std: vec![0.0; distance_mean.len()],
            distance_mean,
        };
        assert!((order(vec![3.0, 2.0, 1.5, 0.0]).distance_tau() + 1.0).abs() < 1e-12);
        assert!((order(vec![0.0, 1.0, 2.0]).distance_tau() - 1.0).abs() < 1e-12);
        // Rising over the first phases then falling (what the accurate variants do): above -1.
        let t = order(vec![1.0, 1.2, 1.3, 0.9, 0.5, 0.1]).distance_tau();
        assert!(t > -1.0 && t < 0.0, "{t}");
        assert!(order(vec![1.0, 1.0]).distance_tau().is_nan());
    }
}
