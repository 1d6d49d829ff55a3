//! `phasebench progress`: per-frame progress signals of an embedder on a dataset's episodes,
//! for LeRobot's `lerobot.frame_signals` files and reward-aligned behaviour cloning.
//!
//! For every sequence (one episode of one camera, frames in order), with `e_t` frame t's
//! embedding and `d(x, y)` the Euclidean distance:
//! - `phasebench.progress` (the default, [`ProgressKind::TowardGoal`]): how close the frame is
//!   to the goal *as the goal episodes define it* (the training episodes' final frames, `G`):
//!   `clamp(1 − min_g d(e_t, g) / D, 0, 1)`, `D` the goal episodes' mean distance from their
//!   first frame to `G`. An episode that does not reach the goal does not reach 1; a goal
//!   episode's own last frame is 1.
//! - `phasebench.hindsight_progress` ([`ProgressKind::Hindsight`]): `1 − d(e_t, e_last) /
//!   max_s d(e_s, e_last)`, the distance to the episode's *own* last frame, normalized per
//!   episode (1 at its end, 0 at the frame farthest from it; NaN where every distance is 0).
//!   A hindsight label, as reward annotation uses: every episode, a failed one too, ends at 1.
//! - `progress_sparse`: the chosen progress again, under the column name LeRobot's
//!   reward-aligned behaviour cloning reads (`lerobot.utils.rabc.RABCWeights`, `lerobot-train
//!   --use_rabc --rabc_progress_path FILE`).
//! - with a reference sequence (another episode), `phasebench.reference_phase`: the position of
//!   frame t's nearest reference frame ([`phasebench_metrics::nearest`]) over the reference's
//!   length − 1, the NN policy's estimate of how far along the task the frame is (0 to 1).

use phasebench_dataset::lerobot::signals::Descriptor;
use phasebench_metrics::{Embeddings, Sequences, nearest, sq_dist};

/// What `phasebench.progress` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProgressKind {
    /// Toward the goal episodes' final frames (the default).
    #[default]
    TowardGoal,
    /// Toward each episode's own last frame (hindsight: every episode ends at 1).
    Hindsight,
}

impl ProgressKind {
    /// The signal's name.
    pub fn signal(self) -> &'static str {
        match self {
            Self::TowardGoal => "phasebench.progress",
            Self::Hindsight => "phasebench.hindsight_progress",
        }
    }
}

/// The column LeRobot's reward-aligned behaviour cloning reads.
pub const RABC_COLUMN: &str = "progress_sparse";

/// The goal of [`ProgressKind::TowardGoal`]: the goal episodes' final-frame embeddings and
/// the scale `D`.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    /// `[k][dim]` the final frames.
    pub frames: Vec<Vec<f32>>,
    /// The goal episodes' mean distance from their first frame to the goal.
    pub scale: f64,
}

impl Goal {
    /// The goal of goal episodes given as (first frame, final frame) embeddings; `None`
    /// without any.
    #[expect(clippy::cast_precision_loss, reason = "episode counts far below 2^52")]
    pub fn from_ends(ends: &[(&[f32], &[f32])]) -> Option<Self> {
        if ends.is_empty() {
            return None;
        }
        let mut goal = Self {
            frames: ends.iter().map(|(_, last)| last.to_vec()).collect(),
            scale: 0.0,
        };
        goal.scale = ends
            .iter()
            .map(|(first, _)| goal.distance(first))
            .sum::<f64>()
            / ends.len() as f64;
        Some(goal)
    }

    /// The goal of the sequences of `view` in `seqs` (the goal episodes); `None` without any.
    pub fn of(emb: &Embeddings, seqs: &Sequences, view: u16) -> Option<Self> {
        let ends: Vec<(&[f32], &[f32])> = seqs
            .iter()
            .filter(|((_, v), rows)| *v == view && !rows.is_empty())
            .map(|(_, rows)| (emb.row(rows[0]), emb.row(rows[rows.len() - 1])))
            .collect();
        Self::from_ends(&ends)
    }

    /// `min_g d(x, g)`.
    pub fn distance(&self, x: &[f32]) -> f64 {
        self.frames
            .iter()
            .map(|g| f64::from(sq_dist(x, g)).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    /// `clamp(1 − distance / scale, 0, 1)`; `None` when the scale is 0 (every goal episode
    /// starts at its goal).
    pub fn progress(&self, x: &[f32]) -> Option<f64> {
        (self.scale > 0.0).then(|| (1.0 - self.distance(x) / self.scale).clamp(0.0, 1.0))
    }
}

/// One sequence's signals, in frame order.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSignals {
    /// The episode.
    pub episode: u64,
    /// The rows of the embeddings, in frame order.
    pub rows: Vec<usize>,
    /// The progress per frame (toward the goal, or hindsight), `None` where undefined.
    pub progress: Vec<Option<f64>>,
    /// `phasebench.reference_phase` per frame (with a reference).
    pub reference_phase: Option<Vec<f64>>,
}

/// The descriptors of the signals [`signals`] computes, in column order: the progress of
/// `kind`, its copy for RA-BC ([`RABC_COLUMN`]), the reference phase with a reference.
pub fn descriptors(kind: ProgressKind, reference: bool) -> Vec<Descriptor> {
    let description = match kind {
        ProgressKind::TowardGoal => {
            "progress toward the goal the goal episodes (by default the training split) end at: \
             1 - the frame embedding's distance to the nearest of their final frames, over their \
             mean distance from first frame to that goal, clamped to [0, 1]"
        }
        ProgressKind::Hindsight => {
            "hindsight progress: 1 - distance of the frame's embedding to its own episode's last \
             frame, over the episode's largest such distance (every episode ends at 1)"
        }
    };
    let progress = |name: &str, description: String| Descriptor {
        name: name.into(),
        direction: "higher".into(),
        bounds: Some([0.0, 1.0]),
        unit: Some("fraction".into()),
        missing_values: "nan".into(),
        description,
    };
    let mut d = vec![
        progress(kind.signal(), description.into()),
        progress(
            RABC_COLUMN,
            format!(
                "{} again, under the column LeRobot's reward-aligned behaviour cloning reads \
                 (lerobot-train --use_rabc)",
                kind.signal()
            ),
        ),
    ];
    if reference {
        d.push(Descriptor {
            name: "phasebench.reference_phase".into(),
            direction: "higher".into(),
            bounds: Some([0.0, 1.0]),
            unit: Some("fraction".into()),
            missing_values: "forbidden".into(),
            description: "position of the frame's nearest neighbour in the reference episode, \
                          over the reference's length - 1"
                .into(),
        });
    }
    d
}

/// The signals of every sequence of `view` in `seqs`: progress toward `goal`, or hindsight
/// progress without one; `reference` the rows of a reference sequence (frame order).
#[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
pub fn signals(
    emb: &Embeddings,
    seqs: &Sequences,
    view: u16,
    goal: Option<&Goal>,
    reference: Option<&[usize]>,
) -> Vec<SequenceSignals> {
    seqs.iter()
        .filter(|((_, v), _)| *v == view)
        .map(|(&(episode, _), rows)| {
            let progress = match goal {
                Some(goal) => rows.iter().map(|&r| goal.progress(emb.row(r))).collect(),
                None => hindsight(emb, rows),
            };
            let reference_phase = reference.map(|refs| {
                let span = (refs.len().saturating_sub(1)).max(1) as f64;
                rows.iter()
                    .map(|&r| {
                        let (p, _) = nearest(emb.row(r), refs.iter().map(|&x| emb.row(x)))
                            .expect("a reference has frames");
                        p as f64 / span
                    })
                    .collect()
            });
            SequenceSignals {
                episode,
                rows: rows.clone(),
                progress,
                reference_phase,
            }
        })
        .collect()
}

/// Hindsight progress of one sequence's rows.
fn hindsight(emb: &Embeddings, rows: &[usize]) -> Vec<Option<f64>> {
    let last = emb.row(*rows.last().expect("sequences are not empty"));
    let d: Vec<f64> = rows
        .iter()
        .map(|&r| f64::from(sq_dist(emb.row(r), last)).sqrt())
        .collect();
    let max = d.iter().copied().fold(0.0f64, f64::max);
    d.iter()
        .map(|&x| (max > 0.0).then(|| 1.0 - x / max))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasebench_dataset::FrameKey;

    /// Episodes on a line: episode e's frame t at x = t (goal episodes reach x = 4), or a
    /// failed episode stopping at x = 2.
    fn line(episodes: &[(u64, usize)]) -> Embeddings {
        let (mut values, mut keys) = (Vec::new(), Vec::new());
        for &(e, len) in episodes {
            for t in 0..len {
                #[expect(clippy::cast_precision_loss, reason = "small")]
                values.extend([t as f32, 0.0]);
                keys.push(FrameKey {
                    episode: e,
                    view: 0,
                    phase: u16::try_from(t).unwrap(),
                });
            }
        }
        Embeddings {
            dim: 2,
            values,
            keys,
        }
    }

    #[test]
    fn progress_toward_the_goal_leaves_a_failed_episode_short_of_one_and_hindsight_does_not() {
        let goals = line(&[(0, 5), (1, 5)]);
        let goal = Goal::of(&goals, &goals.ordered_sequences().unwrap(), 0).unwrap();
        assert_eq!(goal.frames, vec![vec![4.0, 0.0]; 2]);
        assert!((goal.scale - 4.0).abs() < 1e-12);
        let scored = line(&[(7, 3)]); // stops at x = 2
        let seqs = scored.ordered_sequences().unwrap();
        let toward = signals(&scored, &seqs, 0, Some(&goal), None);
        assert_eq!(toward[0].progress, [Some(0.0), Some(0.25), Some(0.5)]);
        let hind = signals(&scored, &seqs, 0, None, None);
        assert_eq!(hind[0].progress, [Some(0.0), Some(0.5), Some(1.0)]);
        // Beyond the goal's scale the progress is clamped; a goal episode's end is 1.
        let far = Embeddings {
            dim: 2,
            values: vec![-9.0, 0.0, 4.0, 0.0],
            keys: vec![
                FrameKey {
                    episode: 3,
                    view: 0,
                    phase: 0,
                },
                FrameKey {
                    episode: 3,
                    view: 0,
                    phase: 1,
                },
            ],
        };
        let s = signals(
            &far,
            &far.ordered_sequences().unwrap(),
            0,
            Some(&goal),
            None,
        );
        assert_eq!(s[0].progress, [Some(0.0), Some(1.0)]);
        // Descriptors: the progress, its RA-BC copy, then the reference phase.
        let names: Vec<String> = descriptors(ProgressKind::Hindsight, true)
            .into_iter()
            .map(|d| d.name)
            .collect();
        assert_eq!(
            names,
            [
                "phasebench.hindsight_progress",
                RABC_COLUMN,
                "phasebench.reference_phase"
            ]
        );
    }
}
