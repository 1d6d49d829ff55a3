//! Nearest-neighbour alignment of sequences of one view: the TCN alignment error and Kendall's
//! τ of each ordered pair of sequences of different episodes.

use serde::{Deserialize, Serialize};

use crate::embeddings::{Embeddings, MetricsError, nan_if_null, of_view};
use crate::rank::{kendall_tau_b, mean};

/// Nearest-neighbour alignment of sequences of one view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// The view.
    pub view: u16,
    /// Ordered pairs of sequences of different episodes.
    pub pairs: usize,
    /// Mean |σ(i) − i| / (num_phases − 1): 0 is a perfect alignment.
    #[serde(deserialize_with = "nan_if_null")]
    pub alignment_error: f64,
    /// Mean Kendall's τ-b of (i, σ(i)) over every pair, an undefined τ counted as 0.
    #[serde(deserialize_with = "nan_if_null")]
    pub kendall_tau: f64,
    /// Pairs where τ is undefined (every frame aligned to the same one), counted as 0.
    pub tau_undefined: usize,
    /// Per query episode (in episode order): the mean τ of its pairs, undefined as 0. Pairs
    /// share episodes, so an interval resamples these, not the pairs (`kendall_tau` is their
    /// mean: every episode has the same number of pairs). Empty in reports before format 3.
    #[serde(default)]
    pub tau_per_episode: Vec<f64>,
}

/// [`Alignment`] of the sequences of `view`.
pub fn alignment(emb: &Embeddings, num_phases: u16, view: u16) -> Result<Alignment, MetricsError> {
    let seqs = emb.sequences(num_phases)?;
    Ok(alignment_of(emb, &of_view(&seqs, view)?, view, &|_, _| {
        true
    }))
}

/// [`Alignment`] of `sequences` (any lengths: one frame's time is its position over the
/// sequence's length, so the error of equal lengths is |σ(i) − i| / (n − 1)), every ordered
/// pair of different episodes for which `paired(query, other)` holds (a LeRobot dataset pairs
/// episodes of one task).
#[expect(
    clippy::cast_precision_loss,
    reason = "frame and pair counts far below 2^52"
)]
pub fn alignment_of(
    emb: &Embeddings,
    sequences: &[(u64, &Vec<usize>)],
    view: u16,
    paired: &dyn Fn(u64, u64) -> bool,
) -> Alignment {
    let span = |len: usize| (len.saturating_sub(1)).max(1) as f64;
    let (mut pairs, mut error, mut taus, mut undefined) = (0usize, 0.0f64, Vec::new(), 0usize);
    let mut tau_per_episode = Vec::with_capacity(sequences.len());
    for &(ue, u) in sequences {
        let first = taus.len();
        let index: Vec<f64> = (0..u.len()).map(|i| i as f64).collect();
        for &(ve, v) in sequences {
            if ue == ve || !paired(ue, ve) {
                continue;
            }
            pairs += 1;
            let sigma: Vec<f64> = u.iter().map(|&row| emb.nearest(row, v) as f64).collect();
            error += index
                .iter()
                .zip(&sigma)
                .map(|(i, s)| {
                    if u.len() == v.len() {
                        (i - s).abs() / span(u.len())
                    } else {
                        (i / span(u.len()) - s / span(v.len())).abs()
                    }
                })
                .sum::<f64>()
                / index.len().max(1) as f64;
            taus.push(kendall_tau_b(&index, &sigma).unwrap_or_else(|| {
                undefined += 1;
                0.0
            }));
        }
        tau_per_episode.push(mean(&taus[first..]));
    }
    Alignment {
        view,
        pairs,
        alignment_error: error / pairs.max(1) as f64,
        kendall_tau: mean(&taus),
        tau_undefined: undefined,
        tau_per_episode,
    }
}

#[cfg(test)]
mod tests {
    use phasebench_dataset::FrameKey;

    use crate::*;

    fn key(episode: u64, view: u16, phase: u16) -> FrameKey {
        FrameKey {
            episode,
            view,
            phase,
        }
    }

    /// Episodes `0..episodes`, one view, 1-D embeddings from `value(episode, phase)`.
    fn line(episodes: u16, phases: u16, value: impl Fn(u16, u16) -> f32) -> Embeddings {
        let mut keys = Vec::new();
        let mut values = Vec::new();
        for e in 0..episodes {
            for p in 0..phases {
                keys.push(key(u64::from(e), 0, p));
                values.push(value(e, p));
            }
        }
        Embeddings {
            dim: 1,
            values,
            keys,
        }
    }

    #[test]
    fn sequences_of_different_lengths_align_on_normalized_time() {
        // Episode 0: 3 frames, episode 1: 5 frames, both the line value = i / (len - 1).
        let mut keys = Vec::new();
        let mut values = Vec::new();
        for (e, len) in [(0u64, 3u16), (1, 5)] {
            for p in 0..len {
                keys.push(key(e, 0, p));
                values.push(f32::from(p) / f32::from(len - 1));
            }
        }
        let emb = Embeddings {
            dim: 1,
            values,
            keys,
        };
        let seqs = emb.ordered_sequences().unwrap();
        let view = of_view(&seqs, 0).unwrap();
        let a = alignment_of(&emb, &view, 0, &|_, _| true);
        assert_eq!(a.pairs, 2);
        // 0 -> 1: frames 0, 1, 2 land on 0, 2, 4 (error 0, tau 1); 1 -> 0: frames 0..5 land on
        // 0, 0, 1, 1, 2 (ties to the lower frame): |0-0|, |.25-0|, 0, |.75-.5|, 0 over 5 = 0.1.
        assert!(
            (a.alignment_error - 0.05).abs() < 1e-12,
            "{}",
            a.alignment_error
        );
        assert_eq!(a.tau_per_episode[0], 1.0);
        assert!(a.tau_per_episode[1] > 0.8 && a.tau_per_episode[1] < 1.0);
        let v = value_order_of(&emb, &view, &view, [0, 0], &|_, _| true);
        assert_eq!((v.pairs, v.voc), (2, 1.0));
        assert_eq!(
            v.distance_mean.len(),
            5,
            "curves per frame index, up to the longest"
        );
        // Episodes that share no task are not compared.
        let none = alignment_of(&emb, &view, 0, &|a, b| a == b);
        assert_eq!(none.pairs, 0);
    }

    #[test]
    fn a_perfect_embedding_scores_perfectly() {
        // Every episode embeds phase p at p (plus an episode offset far smaller than a phase).
        let emb = line(3, 5, |e, p| f32::from(p) + 0.01 * f32::from(e));
        let nn = reference_sequence_nn(&emb, 5, 0, 0).unwrap();
        assert_eq!(nn.pairs, 6);
        assert_eq!((nn.accuracy, nn.mean_abs_error), (1.0, 0.0));
        for (p, row) in nn.confusion.iter().enumerate() {
            assert_eq!(row.iter().sum::<u64>(), 6);
            assert_eq!(row[p], 6);
        }
        let a = alignment(&emb, 5, 0).unwrap();
        assert_eq!(
            (a.alignment_error, a.kendall_tau, a.tau_undefined),
            (0.0, 1.0, 0)
        );
        let v = value_order(&emb, 5, 0, 0).unwrap();
        assert!((v.voc - 1.0).abs() < 1e-12);
        assert!(v.distance_mean.windows(2).all(|w| w[0] > w[1]), "{v:?}");
    }

    #[test]
    fn undefined_correlations_count_as_zero() {
        // Episodes 0 and 1 embed phase p at p; episode 2 collapses (every frame at 0). Of the 6
        // ordered pairs, the 4 with episode 2 on either side align every frame to one frame
        // (tau undefined); (0, 1) and (1, 0) are perfect: tau = (1 + 1 + 4 * 0) / 6.
        let emb = line(3, 5, |e, p| if e == 2 { 0.0 } else { f32::from(p) });
        let a = alignment(&emb, 5, 0).unwrap();
        assert_eq!((a.pairs, a.tau_undefined), (6, 4));
        assert!((a.kendall_tau - 2.0 / 6.0).abs() < 1e-12, "{a:?}");
        // VOC: a query of the collapsed episode has all its distances equal (2 pairs
        // undefined, each 0); (0, 1) and (1, 0) approach their goal (rho 1); (0, 2) and (1, 2)
        // recede from the collapsed goal at 0 (rho -1): (1 + 1 - 1 - 1 + 0 + 0) / 6 = 0.
        let v = value_order(&emb, 5, 0, 0).unwrap();
        assert_eq!((v.pairs, v.voc_undefined), (6, 2));
        // (0,1), (1,0): rho 1; (0,2), (1,2): the goal is 0, distance p grows: rho -1.
        assert!(v.voc.abs() < 1e-12, "{v:?}");
        // Per query episode (what intervals resample): episodes 0 and 1 each have one perfect
        // pair and one undefined (tau 1/2), the collapsed episode two undefined (0); VOC:
        // episode 0 has (0,1) = 1 and (0,2) = -1 (0), the same for 1, episode 2 undefined (0).
        // Every episode has the same number of pairs, so the reported means are theirs.
        assert_eq!(a.tau_per_episode, [0.5, 0.5, 0.0]);
        assert_eq!(v.voc_per_episode.len(), 3);
        assert!(v.voc_per_episode.iter().all(|x| x.abs() < 1e-12), "{v:?}");
        let m = |x: &[f64]| x.iter().sum::<f64>() / 3.0;
        assert!((m(&a.tau_per_episode) - a.kendall_tau).abs() < 1e-12);
    }

    #[test]
    fn hand_computed_nearest_neighbours() {
        // Episode 0 embeds phases at [0, 1, 2]; episode 1 at [0, 0.4, 3]. Queries of episode 0
        // against reference 1: 0 -> 0, 1 -> 0.4 (phase 1), 2 -> 3 (phase 2): all exact. Queries
        // of episode 1 against reference 0: 0 -> 0, 0.4 -> 0 (phase 0: error 1), 3 -> 2.
        let emb = line(2, 3, |e, p| match (e, p) {
            (0, p) => f32::from(p),
            (_, 0) => 0.0,
            (_, 1) => 0.4,
            _ => 3.0,
        });
        let nn = reference_sequence_nn(&emb, 3, 0, 0).unwrap();
        assert_eq!(nn.pairs, 2);
        assert!((nn.accuracy - 5.0 / 6.0).abs() < 1e-12);
        assert!((nn.mean_abs_error - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!(nn.confusion, [[2, 0, 0], [1, 1, 0], [0, 0, 2]]);
        let a = alignment(&emb, 3, 0).unwrap();
        // Alignment error: pair (0, 1) is 0; pair (1, 0) is (0 + 1 + 0) / 2 / 3.
        assert!((a.alignment_error - (1.0 / 6.0) / 2.0).abs() < 1e-12);
        // τ-b of (0,1,2) vs (0,0,2) is 2 / sqrt(3 * 2); of the exact pair 1.
        assert!((a.kendall_tau - (1.0 + 2.0 / 6f64.sqrt()) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_collapsed_embedding_is_chance_and_undefined_orders_are_counted() {
        let emb = line(3, 4, |_, _| 0.5);
        let nn = reference_sequence_nn(&emb, 4, 0, 0).unwrap();
        // Every frame matches phase 0 (the first of equals).
        assert!((nn.accuracy - 0.25).abs() < 1e-12);
        let a = alignment(&emb, 4, 0).unwrap();
        // Every pair undefined: each counts as 0, so a collapse scores no order at all.
        assert_eq!((a.tau_undefined, a.kendall_tau), (6, 0.0));
        let v = value_order(&emb, 4, 0, 0).unwrap();
        assert_eq!((v.voc_undefined, v.voc), (6, 0.0));
    }

    #[test]
    fn incomplete_sequences_and_single_episodes_are_refused() {
        let mut emb = line(2, 3, |_, p| f32::from(p));
        emb.keys.pop();
        emb.values.pop();
        let err = reference_sequence_nn(&emb, 3, 0, 0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("episode 1, view 0: missing phases [2]"),
            "{err}"
        );
        let one = line(1, 3, |_, p| f32::from(p));
        assert!(matches!(
            alignment(&one, 3, 0),
            Err(MetricsError::TooFewEpisodes(1))
        ));
        let mut bad = line(2, 3, |_, p| f32::from(p));
        bad.values.push(1.0);
        assert!(matches!(
            value_order(&bad, 3, 0, 0),
            Err(MetricsError::Shape { .. })
        ));
    }
}
