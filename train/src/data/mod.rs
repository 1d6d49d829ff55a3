//! Samplers: who is the anchor, the positive and the negative, over a decoded split.
//!
//! A *sequence* is one (episode, view): 16 phase-aligned pictures. Anchor = (sequence s, phase
//! p); positive = phase p of another sequence (another view of the same episode, or with
//! probability `other_episode` another episode); negative = another phase of the anchor's own
//! sequence, chosen by the sampler:
//! - `random` (the paper): any other phase, uniformly;
//! - `adjacent` (the paper's proposed improvement): phase p - 1 or p + 1;
//! - `curriculum`: within a window of phases around p that shrinks linearly from every phase
//!   (`random`) to p +- 1 (`adjacent`) over the first `curriculum_fraction` of the run;
//! - `mixed`: `adjacent` with probability `adjacent_fraction`, else `random`;
//! - `semi-hard` / `hard`: mined in the batch from the embeddings (FaceNet, original TCN);
//! - `npairs`: a batch of (anchor, positive) pairs of distinct phases; every other positive is a
//!   negative (multi-view n-pairs loss).
//!
//! Sequences without phase labels (LeRobot episodes, keyed by frame index) are sampled by
//! normalized time instead ([`time`], [`PhaseIndex::set_time`]).
//!
//! And the batcher: decoded images to normalized input tensors ([`batch_tensor`]).

pub mod time;

use std::collections::BTreeMap;

use burn::tensor::{Device, Tensor, TensorData};
use phasebench_dataset::{DecodedSplit, FrameKey};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
pub use time::TimeSampling;

/// Negative selection strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum SamplerKind {
    /// Any other phase, uniformly (the paper).
    Random,
    /// Phase p +- 1 only.
    Adjacent,
    /// In-batch semi-hard mining: the closest negative farther than the positive.
    SemiHard,
    /// In-batch hard mining: the closest negative.
    Hard,
    /// Multi-view n-pairs loss.
    Npairs,
    /// From `random` to `adjacent`: the negative's phase within a window around the anchor's
    /// that shrinks over the first `curriculum_fraction` of the run.
    Curriculum,
    /// `adjacent` with probability `adjacent_fraction`, else `random`.
    Mixed,
}

impl SamplerKind {
    /// Every sampler, for `--help` and loops.
    pub const ALL: [Self; 7] = [
        Self::Random,
        Self::Adjacent,
        Self::SemiHard,
        Self::Hard,
        Self::Npairs,
        Self::Curriculum,
        Self::Mixed,
    ];

    /// Name on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Adjacent => "adjacent",
            Self::SemiHard => "semi-hard",
            Self::Hard => "hard",
            Self::Npairs => "npairs",
            Self::Curriculum => "curriculum",
            Self::Mixed => "mixed",
        }
    }
}

/// How the window of negative phases of the triplet-drawing samplers evolves over a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NegativeSchedule {
    /// The sampler.
    pub kind: SamplerKind,
    /// Phases per sequence.
    pub num_phases: u16,
    /// `mixed`: probability of an adjacent negative.
    pub adjacent_fraction: f64,
    /// `curriculum`: share of the run over which the window shrinks to +-1.
    pub curriculum_fraction: f64,
}

impl NegativeSchedule {
    /// The largest |phase gap| a negative may have at `progress` (0 = first step, 1 = end of
    /// the run): `num_phases - 1` is any phase (`random`), 1 the neighbours (`adjacent`).
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "a window between 1 and num_phases - 1"
    )]
    pub fn max_gap(&self, progress: f64, rng: &mut ChaCha8Rng) -> u16 {
        let widest = self.num_phases.saturating_sub(1).max(1);
        match self.kind {
            SamplerKind::Adjacent => 1,
            SamplerKind::Mixed => {
                if rng.random_bool(self.adjacent_fraction.clamp(0.0, 1.0)) {
                    1
                } else {
                    widest
                }
            }
            SamplerKind::Curriculum => {
                let t = if self.curriculum_fraction > 0.0 {
                    (progress / self.curriculum_fraction).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let w = f64::from(widest) - t * f64::from(widest - 1);
                (w.round() as u16).clamp(1, widest)
            }
            _ => widest,
        }
    }
}

impl std::str::FromStr for SamplerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| {
                format!(
                    "unknown sampler {s:?} (expected random, adjacent, semi-hard, hard or npairs)"
                )
            })
    }
}

/// One sequence: an (episode, view) and the image index of each phase.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequence {
    /// Episode id.
    pub episode: u64,
    /// View index.
    pub view: u16,
    /// Image index per phase (`None` where the split lacks it).
    pub frames: Vec<Option<usize>>,
}

/// A triplet of image indices into the split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Triplet {
    /// Anchor image.
    pub anchor: usize,
    /// Positive image (same phase, another sequence).
    pub positive: usize,
    /// Negative image (another phase of the anchor's sequence).
    pub negative: usize,
}

/// An (anchor, positive) pair and its phase, for in-batch mining and n-pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    /// Anchor image.
    pub anchor: usize,
    /// Positive image.
    pub positive: usize,
    /// Their phase.
    pub phase: u16,
    /// The anchor's sequence.
    pub sequence: usize,
}

/// Phase-aligned sequences of a split.
#[derive(Debug, Clone)]
pub struct PhaseIndex {
    /// Phases per sequence.
    pub num_phases: u16,
    /// Sequences, sorted by (episode, view).
    pub sequences: Vec<Sequence>,
    by_episode: BTreeMap<u64, Vec<usize>>,
    /// (key of each image), as given.
    pub keys: Vec<FrameKey>,
    /// Positives drawn from another episode keep the anchor's view (the same nominal camera
    /// in another randomized world) instead of any view.
    pub same_view_positives: bool,
    /// Robot-view anchors (issue #21, [`PhaseIndex::set_robot_anchors`]): the probability of
    /// drawing an anchor from the robot view's sequences, and those sequences.
    robot_anchors: Option<(f64, Vec<usize>)>,
    /// Time-indexed sequences ([`PhaseIndex::set_time`]): the sampling and each sequence's
    /// length.
    time: Option<(TimeSampling, Vec<usize>)>,
}

/// A time-indexed sequence that cannot be sampled.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TimeIndexError {
    /// Frames missing inside the sequence.
    #[error("episode {episode}, view {view}: frame {frame} is missing")]
    Gap {
        /// Episode.
        episode: u64,
        /// View.
        view: u16,
        /// The first missing frame.
        frame: usize,
    },
    /// Shorter than its phases.
    #[error(
        "episode {episode}, view {view}: {frames} frames, fewer than the {phases} phases a negative must lie apart (drop it, or lower the time phases)"
    )]
    TooShort {
        /// Episode.
        episode: u64,
        /// View.
        view: u16,
        /// Its frames.
        frames: usize,
        /// The phases asked for.
        phases: u16,
    },
    /// Views of one episode with different lengths.
    #[error(
        "episode {episode}: view {view} has {frames} frames, view {first_view} {first_frames}: its cameras must record the same timestamps"
    )]
    Lengths {
        /// Episode.
        episode: u64,
        /// The view that differs.
        view: u16,
        /// Its frames.
        frames: usize,
        /// The episode's first view.
        first_view: u16,
        /// Its frames.
        first_frames: usize,
    },
}

impl PhaseIndex {
    /// Indexes `keys` (one per image of the split).
    pub fn new(keys: &[FrameKey], num_phases: u16) -> Self {
        let mut map: BTreeMap<(u64, u16), Vec<Option<usize>>> = BTreeMap::new();
        for (i, k) in keys.iter().enumerate() {
            let frames = map
                .entry((k.episode, k.view))
                .or_insert_with(|| vec![None; usize::from(num_phases)]);
            if let Some(slot) = frames.get_mut(usize::from(k.phase)) {
                *slot = Some(i);
            }
        }
        let sequences: Vec<Sequence> = map
            .into_iter()
            .map(|((episode, view), frames)| Sequence {
                episode,
                view,
                frames,
            })
            .collect();
        let mut by_episode: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
        for (s, seq) in sequences.iter().enumerate() {
            by_episode.entry(seq.episode).or_default().push(s);
        }
        Self {
            num_phases,
            sequences,
            by_episode,
            keys: keys.to_vec(),
            same_view_positives: false,
            robot_anchors: None,
            time: None,
        }
    }

    /// Samples the sequences by normalized time ([`time`]): keys are frame indices, each
    /// sequence `0..len` without gaps, at least `sampling.phases` frames, every view of an
    /// episode the same length. `num_phases` (given to [`PhaseIndex::new`]) is the longest.
    pub fn set_time(&mut self, sampling: TimeSampling) -> Result<(), TimeIndexError> {
        let mut lengths = Vec::with_capacity(self.sequences.len());
        let mut first: BTreeMap<u64, (u16, usize)> = BTreeMap::new();
        for seq in &self.sequences {
            let len = seq.frames.iter().take_while(|f| f.is_some()).count();
            if seq.frames[len..].iter().any(Option::is_some) {
                return Err(TimeIndexError::Gap {
                    episode: seq.episode,
                    view: seq.view,
                    frame: len,
                });
            }
            if len < usize::from(sampling.phases) {
                return Err(TimeIndexError::TooShort {
                    episode: seq.episode,
                    view: seq.view,
                    frames: len,
                    phases: sampling.phases,
                });
            }
            let &mut (first_view, first_frames) =
                first.entry(seq.episode).or_insert((seq.view, len));
            if first_frames != len {
                return Err(TimeIndexError::Lengths {
                    episode: seq.episode,
                    view: seq.view,
                    frames: len,
                    first_view,
                    first_frames,
                });
            }
            lengths.push(len);
        }
        self.time = Some((sampling, lengths));
        Ok(())
    }

    /// The time sampling, if the sequences are time-indexed.
    pub fn time(&self) -> Option<&TimeSampling> {
        self.time.as_ref().map(|(t, _)| t)
    }

    /// The phases the negative schedules and cycle consistency count: the dataset's, or the
    /// time sampling's.
    pub fn schedule_phases(&self) -> u16 {
        self.time().map_or(self.num_phases, |t| t.phases)
    }

    /// Episodes in the split.
    pub fn episodes(&self) -> usize {
        self.by_episode.len()
    }

    fn frame(&self, sequence: usize, phase: u16) -> Option<usize> {
        self.sequences[sequence]
            .frames
            .get(usize::from(phase))
            .copied()
            .flatten()
    }

    /// A positive for (sequence, phase): another view of the same episode, or with probability
    /// `other_episode` (or when the episode has one view) a sequence of another episode.
    fn positive(
        &self,
        rng: &mut ChaCha8Rng,
        sequence: usize,
        phase: u16,
        other_episode: f64,
    ) -> Option<usize> {
        let episode = self.sequences[sequence].episode;
        let same: Vec<usize> = self.by_episode[&episode]
            .iter()
            .copied()
            .filter(|&s| s != sequence)
            .collect();
        if let Some((time, lengths)) = &self.time {
            return self.time_positive(rng, time, lengths, sequence, &same, phase, other_episode);
        }
        let use_other = same.is_empty() || (self.episodes() > 1 && rng.random_bool(other_episode));
        let view = self.sequences[sequence].view;
        let candidates: Vec<usize> = if use_other {
            (0..self.sequences.len())
                .filter(|&s| {
                    self.sequences[s].episode != episode
                        && (!self.same_view_positives || self.sequences[s].view == view)
                })
                .collect()
        } else {
            same
        };
        for _ in 0..8 {
            if candidates.is_empty() {
                return None;
            }
            let s = candidates[rng.random_range(0..candidates.len())];
            if let Some(f) = self.frame(s, phase) {
                return Some(f);
            }
        }
        None
    }

    /// [`PhaseIndex::positive`] of time-indexed sequences: another episode's frame at the same
    /// normalized time (with probability `other_episode`), else another camera's frame of the
    /// same timestamp, else (one camera) a frame of the anchor's window.
    #[expect(clippy::too_many_arguments, reason = "the caller's state, passed down")]
    fn time_positive(
        &self,
        rng: &mut ChaCha8Rng,
        time: &TimeSampling,
        lengths: &[usize],
        sequence: usize,
        same: &[usize],
        frame: u16,
        other_episode: f64,
    ) -> Option<usize> {
        let (t, len) = (usize::from(frame), lengths[sequence]);
        if self.episodes() > 1 && other_episode > 0.0 && rng.random_bool(other_episode) {
            let episode = self.sequences[sequence].episode;
            let view = self.sequences[sequence].view;
            let candidates: Vec<usize> = (0..self.sequences.len())
                .filter(|&s| {
                    self.sequences[s].episode != episode
                        && (!self.same_view_positives || self.sequences[s].view == view)
                })
                .collect();
            let s = *candidates.get(rng.random_range(0..candidates.len().max(1)))?;
            let q = TimeSampling::same_time(t, len, lengths[s]);
            return self.frame(s, u16::try_from(q).ok()?);
        }
        if same.is_empty() {
            let q = time.window_positive(rng, t, len)?;
            return self.frame(sequence, u16::try_from(q).ok()?);
        }
        self.frame(same[rng.random_range(0..same.len())], frame)
    }

    /// The pair anchored at (sequence, phase), if that frame and a positive for it exist.
    fn pair_at(
        &self,
        rng: &mut ChaCha8Rng,
        sequence: usize,
        phase: u16,
        other_episode: f64,
    ) -> Option<Pair> {
        let anchor = self.frame(sequence, phase)?;
        let positive = self.positive(rng, sequence, phase, other_episode)?;
        Some(Pair {
            anchor,
            positive,
            phase: self.time.as_ref().map_or(phase, |(time, lengths)| {
                time.phase_of(usize::from(phase), lengths[sequence])
            }),
            sequence,
        })
    }

    /// Robot-view anchors (issue #21): with probability `fraction` an anchor is drawn from the
    /// sequences of `view` (the robot's), so that its negatives, phases of the anchor's
    /// sequence, are robot-view images: the images the policy compares. A fraction of 0 (or a
    /// view without sequences) keeps the anchors uniform over all sequences, as the paper
    /// samples, with exactly the same draws.
    pub fn set_robot_anchors(&mut self, view: u16, fraction: f64) {
        let robot: Vec<usize> = (0..self.sequences.len())
            .filter(|&s| self.sequences[s].view == view)
            .collect();
        self.robot_anchors =
            (fraction > 0.0 && !robot.is_empty()).then(|| (fraction.min(1.0), robot));
    }

    /// A random anchor sequence: uniform over all, or of the robot's view with the probability
    /// [`PhaseIndex::set_robot_anchors`] set (no extra draw without it).
    fn anchor_sequence(&self, rng: &mut ChaCha8Rng) -> usize {
        if let Some((fraction, robot)) = &self.robot_anchors
            && rng.random_bool(*fraction)
        {
            return robot[rng.random_range(0..robot.len())];
        }
        rng.random_range(0..self.sequences.len())
    }

    /// An anchor-positive pair at a random sequence and phase.
    pub fn pair(&self, rng: &mut ChaCha8Rng, other_episode: f64) -> Pair {
        loop {
            let sequence = self.anchor_sequence(rng);
            let phase = match &self.time {
                None => rng.random_range(0..self.num_phases),
                Some((_, lengths)) => {
                    u16::try_from(rng.random_range(0..lengths[sequence])).unwrap_or(u16::MAX)
                }
            };
            if let Some(pair) = self.pair_at(rng, sequence, phase, other_episode) {
                return pair;
            }
        }
    }

    /// A triplet whose negative's phase is uniform among those within `max_gap` of the
    /// anchor's (1: `adjacent`; `num_phases - 1` or more: `random`, any other phase).
    ///
    /// Time-indexed sequences: `max_gap` counts the time sampling's phases, and the negative is
    /// drawn as [`TimeSampling::negative`] draws it.
    pub fn triplet(&self, rng: &mut ChaCha8Rng, max_gap: u16, other_episode: f64) -> Triplet {
        if let Some((time, lengths)) = &self.time {
            loop {
                let pair = self.pair(rng, other_episode);
                let t = usize::from(self.keys[pair.anchor].phase);
                let len = lengths[pair.sequence];
                if let Some(negative) = time
                    .negative(rng, t, len, max_gap)
                    .and_then(|q| u16::try_from(q).ok())
                    .and_then(|q| self.frame(pair.sequence, q))
                {
                    return Triplet {
                        anchor: pair.anchor,
                        positive: pair.positive,
                        negative,
                    };
                }
            }
        }
        loop {
            let pair = self.pair(rng, other_episode);
            let p = pair.phase;
            let max_gap = max_gap.max(1);
            let negative_phase = if max_gap + 1 >= self.num_phases {
                let q = rng.random_range(0..self.num_phases - 1);
                if q >= p { q + 1 } else { q }
            } else {
                let (lo, hi) = (
                    p.saturating_sub(max_gap),
                    (p + max_gap).min(self.num_phases - 1),
                );
                // `hi - lo` phases besides p in the window.
                let q = lo + rng.random_range(0..hi - lo);
                if q >= p { q + 1 } else { q }
            };
            if let Some(negative) = self.frame(pair.sequence, negative_phase) {
                return Triplet {
                    anchor: pair.anchor,
                    positive: pair.positive,
                    negative,
                };
            }
        }
    }

    /// `n` complete sequences (every phase present) of `n` distinct episodes, for the
    /// cycle-consistency objective: each drawn as an anchor's sequence is (so robot-view
    /// anchors apply), its view whatever that draw gives. Fewer when the split has fewer
    /// episodes with a complete sequence; empty when it has none.
    /// Time-indexed sequences are all complete.
    pub fn complete_sequences(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
        let complete =
            |s: usize| self.time.is_some() || self.sequences[s].frames.iter().all(Option::is_some);
        let episodes = self
            .by_episode
            .values()
            .filter(|seqs| seqs.iter().any(|&s| complete(s)))
            .count();
        let n = n.min(episodes);
        let mut chosen: Vec<usize> = Vec::with_capacity(n);
        let fresh = |chosen: &[usize], s: usize| {
            complete(s)
                && chosen
                    .iter()
                    .all(|&c| self.sequences[c].episode != self.sequences[s].episode)
        };
        let mut misses = 0;
        while chosen.len() < n {
            let s = self.anchor_sequence(rng);
            if fresh(&chosen, s) {
                chosen.push(s);
                misses = 0;
            } else if misses < 64 {
                misses += 1;
            } else {
                // The anchor draw keeps missing (robot-view sequences incomplete where other
                // views are complete): uniform over what is left.
                let left: Vec<usize> = (0..self.sequences.len())
                    .filter(|&s| fresh(&chosen, s))
                    .collect();
                chosen.push(left[rng.random_range(0..left.len())]);
            }
        }
        chosen
    }

    /// The image indices of a complete sequence, phase by phase.
    ///
    /// # Panics
    /// If the sequence lacks a phase ([`PhaseIndex::complete_sequences`] draws only complete
    /// ones).
    ///
    /// Time-indexed: one frame per phase of the time sampling, the middle of each.
    pub fn sequence_frames(&self, sequence: usize) -> Vec<usize> {
        if let Some((time, lengths)) = &self.time {
            let len = lengths[sequence];
            return (0..time.phases)
                .map(|b| {
                    let t =
                        u16::try_from(time.phase_center(b, len)).expect("frame indices are u16");
                    self.frame(sequence, t)
                        .expect("time-indexed sequences have no gaps")
                })
                .collect();
        }
        self.sequences[sequence]
            .frames
            .iter()
            .map(|f| f.expect("a complete sequence"))
            .collect()
    }

    /// `n` pairs of distinct phases (n <= num_phases), for n-pairs and mining batches
    /// (time-indexed: of distinct phases of the time sampling, each a random frame of it).
    pub fn distinct_phase_pairs(
        &self,
        rng: &mut ChaCha8Rng,
        n: usize,
        other_episode: f64,
    ) -> Vec<Pair> {
        if let Some((time, lengths)) = &self.time {
            let mut phases: Vec<u16> = (0..time.phases).collect();
            for i in (1..phases.len()).rev() {
                phases.swap(i, rng.random_range(0..=i));
            }
            phases.truncate(n.min(phases.len()));
            return phases
                .into_iter()
                .map(|b| {
                    loop {
                        let sequence = rng.random_range(0..self.sequences.len());
                        let t = rng.random_range(time.phase_frames(b, lengths[sequence]));
                        let t = u16::try_from(t).expect("frame indices are u16");
                        if let Some(pair) = self.pair_at(rng, sequence, t, other_episode) {
                            break pair;
                        }
                    }
                })
                .collect();
        }
        let mut phases: Vec<u16> = (0..self.num_phases).collect();
        for i in (1..phases.len()).rev() {
            phases.swap(i, rng.random_range(0..=i));
        }
        phases.truncate(n.min(phases.len()));
        phases
            .into_iter()
            .map(|phase| {
                loop {
                    let sequence = rng.random_range(0..self.sequences.len());
                    if let Some(pair) = self.pair_at(rng, sequence, phase, other_episode) {
                        break pair;
                    }
                }
            })
            .collect()
    }
}

/// In-batch negative mining. `d[i][j]` is the squared distance from anchor `i` to candidate `j`,
/// `candidate_phase[j]` its phase, `d_ap[i]` the anchor-positive distance. Returns, per anchor,
/// the chosen candidate (of a different phase), or `None` if the batch has none.
pub fn mine(
    d: &[Vec<f32>],
    candidate_phase: &[u16],
    anchor_phase: &[u16],
    d_ap: &[f32],
    kind: SamplerKind,
) -> Vec<Option<usize>> {
    d.iter()
        .enumerate()
        .map(|(i, row)| {
            let negatives = row
                .iter()
                .enumerate()
                .filter(|(j, _)| candidate_phase[*j] != anchor_phase[i]);
            let hardest = negatives
                .clone()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map(|(j, _)| j);
            match kind {
                SamplerKind::SemiHard => negatives
                    .filter(|(_, dist)| **dist > d_ap[i])
                    .min_by(|a, b| a.1.total_cmp(b.1))
                    .map(|(j, _)| j)
                    .or(hardest),
                _ => hardest,
            }
        })
        .collect()
}

/// Per-channel input normalization.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// RGB mean.
    pub mean: [f32; 3],
    /// RGB standard deviation.
    pub std: [f32; 3],
}

impl Normalization {
    /// No normalization.
    pub const IDENTITY: Self = Self {
        mean: [0.0; 3],
        std: [1.0; 3],
    };
}

/// Converts images `[N, H, W, 3]` u8 (selected by `indices`) into `[B, 3, H, W]` floats,
/// normalized per channel, optionally jittered (before normalization).
pub fn batch_tensor(
    split: &DecodedSplit,
    indices: &[usize],
    norm: &Normalization,
    device: &Device,
    augment: Option<&mut ChaCha8Rng>,
) -> Tensor<4> {
    let images: Vec<&[u8]> = indices.iter().map(|&i| split.image(i)).collect();
    images_tensor(&images, [split.height, split.width], norm, device, augment)
}

/// Converts RGB images (`[H, W, 3]` u8 each, `size` = `[H, W]`) into `[B, 3, H, W]` floats,
/// normalized per channel, optionally jittered (before normalization).
pub fn images_tensor(
    images: &[&[u8]],
    size: [u32; 2],
    norm: &Normalization,
    device: &Device,
    augment: Option<&mut ChaCha8Rng>,
) -> Tensor<4> {
    let (h, w) = (size[0] as usize, size[1] as usize);
    let mut data = vec![0f32; images.len() * 3 * h * w];
    let mut rng = augment;
    for (b, img) in images.iter().enumerate() {
        assert_eq!(img.len(), h * w * 3, "image {b}: not [{h}, {w}, 3]");
        let (gain, bias, flip) = match rng.as_deref_mut() {
            Some(r) => (
                r.random_range(0.8f32..1.2),
                r.random_range(-0.1f32..0.1),
                r.random_bool(0.5),
            ),
            None => (1.0, 0.0, false),
        };
        let out = &mut data[b * 3 * h * w..(b + 1) * 3 * h * w];
        for y in 0..h {
            for x in 0..w {
                let sx = if flip { w - 1 - x } else { x };
                let px = &img[(y * w + sx) * 3..(y * w + sx) * 3 + 3];
                for c in 0..3 {
                    let v = (f32::from(px[c]) / 255.0 * gain + bias).clamp(0.0, 1.0);
                    out[c * h * w + y * w + x] = (v - norm.mean[c]) / norm.std[c];
                }
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [images.len(), 3, h, w]), device)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn index() -> PhaseIndex {
        let mut keys = Vec::new();
        for episode in [3u64, 5, 8] {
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
        PhaseIndex::new(&keys, 16)
    }

    #[test]
    fn triplets_are_valid_over_many_draws() {
        let index = index();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for kind in [SamplerKind::Random, SamplerKind::Adjacent] {
            let mut negative_gaps = std::collections::BTreeSet::new();
            let gap = if kind == SamplerKind::Adjacent { 1 } else { 15 };
            for i in 0..5000 {
                let other = if i % 2 == 0 { 0.0 } else { 0.5 };
                let t = index.triplet(&mut rng, gap, other);
                let (a, p, n) = (
                    index.keys[t.anchor],
                    index.keys[t.positive],
                    index.keys[t.negative],
                );
                assert_eq!(a.phase, p.phase, "positive has the anchor's phase");
                assert_ne!(
                    (a.episode, a.view),
                    (p.episode, p.view),
                    "positive is another sequence"
                );
                if other == 0.0 {
                    assert_eq!(
                        a.episode, p.episode,
                        "positive is another view of the same episode"
                    );
                }
                assert_ne!(a.phase, n.phase, "negative has another phase");
                assert_eq!(
                    (a.episode, a.view),
                    (n.episode, n.view),
                    "negative is from the anchor's sequence"
                );
                let gap = a.phase.abs_diff(n.phase);
                if kind == SamplerKind::Adjacent {
                    assert_eq!(gap, 1);
                }
                negative_gaps.insert(gap);
            }
            if kind == SamplerKind::Random {
                assert_eq!(
                    negative_gaps.len(),
                    15,
                    "random negatives reach every phase gap"
                );
            }
        }
    }

    /// Issue #21: robot-view anchors come at the asked rate with their negatives in the robot
    /// view; without the option the draws are exactly those of the paper's uniform sampling.
    #[test]
    fn robot_view_anchors_come_at_their_rate_and_bring_robot_negatives() {
        let mut index = index();
        let draws = |index: &PhaseIndex| {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            (0..4000)
                .map(|_| index.triplet(&mut rng, 15, 0.0))
                .collect::<Vec<_>>()
        };
        let uniform = draws(&index);
        index.set_robot_anchors(3, 0.0);
        let zero = draws(&index);
        assert!(
            uniform
                .iter()
                .zip(&zero)
                .all(|(a, b)| (a.anchor, a.positive, a.negative)
                    == (b.anchor, b.positive, b.negative)),
            "a zero fraction samples as before"
        );
        let keys = index.keys.clone();
        let robot_share = |ts: &[Triplet]| {
            let robot = ts.iter().filter(|t| keys[t.anchor].view == 3).count();
            #[expect(clippy::cast_precision_loss, reason = "small counts")]
            let share = robot as f64 / ts.len() as f64;
            share
        };
        let base = robot_share(&uniform);
        assert!((base - 0.25).abs() < 0.03, "uniform: {base}");
        index.set_robot_anchors(3, 0.6);
        let mixed = draws(&index);
        // 0.6 + 0.4 * 0.25 = 0.7 of the anchors in the robot view.
        let share = robot_share(&mixed);
        assert!((share - 0.7).abs() < 0.03, "robot share {share}");
        for t in &mixed {
            let (a, p, n) = (
                index.keys[t.anchor],
                index.keys[t.positive],
                index.keys[t.negative],
            );
            assert_eq!((a.episode, a.view), (n.episode, n.view));
            assert_eq!((a.episode, a.phase), (p.episode, p.phase));
            assert_ne!(a.view, p.view);
        }
    }

    fn schedule(kind: SamplerKind) -> NegativeSchedule {
        NegativeSchedule {
            kind,
            num_phases: 16,
            adjacent_fraction: 0.25,
            curriculum_fraction: 0.5,
        }
    }

    #[test]
    fn windowed_negatives_stay_in_their_window_and_reach_its_edges() {
        let index = index();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for max_gap in 1..=15u16 {
            let mut seen = std::collections::BTreeSet::new();
            for _ in 0..3000 {
                let t = index.triplet(&mut rng, max_gap, 0.3);
                let (a, p, n) = (
                    index.keys[t.anchor],
                    index.keys[t.positive],
                    index.keys[t.negative],
                );
                assert_eq!(a.phase, p.phase);
                assert_ne!((a.episode, a.view), (p.episode, p.view));
                assert_eq!((a.episode, a.view), (n.episode, n.view));
                let gap = a.phase.abs_diff(n.phase);
                assert!((1..=max_gap).contains(&gap), "gap {gap} > {max_gap}");
                seen.insert(gap);
            }
            assert_eq!(
                seen.len(),
                usize::from(max_gap),
                "every gap up to {max_gap}"
            );
        }
    }

    #[test]
    fn the_curriculum_shrinks_from_random_to_adjacent_and_mixed_mixes() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let c = schedule(SamplerKind::Curriculum);
        let gaps: Vec<u16> = [0.0, 0.125, 0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|&t| c.max_gap(t, &mut rng))
            .collect();
        assert_eq!(gaps, [15, 12, 8, 1, 1, 1]);
        assert!(gaps.windows(2).all(|w| w[1] <= w[0]));
        let m = schedule(SamplerKind::Mixed);
        let adjacent = (0..4000).filter(|_| m.max_gap(0.3, &mut rng) == 1).count();
        assert!((900..1100).contains(&adjacent), "{adjacent} of 4000");
        assert!((0..100).all(|_| matches!(m.max_gap(0.0, &mut rng), 1 | 15)));
        assert_eq!(schedule(SamplerKind::Random).max_gap(0.5, &mut rng), 15);
        assert_eq!(schedule(SamplerKind::Adjacent).max_gap(0.0, &mut rng), 1);
    }

    #[test]
    fn other_episode_positives_happen_when_asked() {
        let index = index();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cross = (0..2000)
            .map(|_| index.pair(&mut rng, 0.5))
            .filter(|p| index.keys[p.anchor].episode != index.keys[p.positive].episode)
            .count();
        assert!((800..1200).contains(&cross), "{cross}");
    }

    #[test]
    fn npairs_batches_have_distinct_phases() {
        let index = index();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200 {
            let pairs = index.distinct_phase_pairs(&mut rng, 12, 0.0);
            let phases: std::collections::BTreeSet<u16> = pairs.iter().map(|p| p.phase).collect();
            assert_eq!(phases.len(), 12);
            for p in &pairs {
                assert_eq!(index.keys[p.anchor].phase, p.phase);
                assert_eq!(index.keys[p.positive].phase, p.phase);
                assert_ne!(index.keys[p.anchor], index.keys[p.positive]);
            }
        }
    }

    #[test]
    fn mining_picks_hard_and_semi_hard_negatives_of_other_phases() {
        // Candidates: phases [0, 1, 2, 3]; anchor 0 has phase 0, d_ap = 0.5.
        let d = vec![vec![0.1, 0.3, 0.6, 0.9]];
        let phases = [0, 1, 2, 3];
        assert_eq!(
            mine(&d, &phases, &[0], &[0.5], SamplerKind::Hard),
            [Some(1)]
        );
        assert_eq!(
            mine(&d, &phases, &[0], &[0.5], SamplerKind::SemiHard),
            [Some(2)]
        );
        // No semi-hard candidate: fall back to the hardest.
        assert_eq!(
            mine(&d, &phases, &[0], &[2.0], SamplerKind::SemiHard),
            [Some(1)]
        );
        assert_eq!(
            mine(&[vec![0.1]], &[0], &[0], &[0.5], SamplerKind::Hard),
            [None]
        );
    }
}
