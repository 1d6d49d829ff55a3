//! Offline metrics on embeddings: margin violations of triplets and cross-episode 1-NN phase
//! accuracy.

use phasebench_dataset::FrameKey;

use crate::data::Triplet;

/// Squared L2 distance of two embeddings.
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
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

/// Reference-sequence 1-NN in one view (the policy's question, as `eval offline` reports it):
/// every frame of `view` of every episode against the `view` sequence of every other episode;
/// (exact-phase accuracy, mean |phase difference|). Sequences missing a phase are left out;
/// NaN when fewer than two episodes remain. Ties go to the lower phase.
pub fn reference_sequence_nn(
    embeddings: &[f32],
    dim: usize,
    keys: &[FrameKey],
    num_phases: u16,
    view: u16,
) -> (f64, f64) {
    let mut by_episode: std::collections::BTreeMap<u64, Vec<Option<usize>>> =
        std::collections::BTreeMap::new();
    for (i, k) in keys.iter().enumerate() {
        if k.view == view && k.phase < num_phases {
            by_episode
                .entry(k.episode)
                .or_insert_with(|| vec![None; usize::from(num_phases)])[usize::from(k.phase)] =
                Some(i);
        }
    }
    let sequences: Vec<Vec<usize>> = by_episode
        .into_values()
        .filter_map(|s| s.into_iter().collect())
        .collect();
    if sequences.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let row = |i: usize| &embeddings[i * dim..(i + 1) * dim];
    let (mut frames, mut exact, mut error) = (0u64, 0u64, 0u64);
    for (qi, q) in sequences.iter().enumerate() {
        for (ri, r) in sequences.iter().enumerate() {
            if qi == ri {
                continue;
            }
            for (phase, &query) in q.iter().enumerate() {
                let mut best = (f32::INFINITY, 0usize);
                for (p, &reference) in r.iter().enumerate() {
                    let d = sq_dist(row(query), row(reference));
                    if d < best.0 {
                        best = (d, p);
                    }
                }
                frames += 1;
                exact += u64::from(best.1 == phase);
                error += best.1.abs_diff(phase) as u64;
            }
        }
    }
    #[expect(clippy::cast_precision_loss, reason = "counts far below 2^52")]
    (exact as f64 / frames as f64, error as f64 / frames as f64)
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

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn reference_sequence_nn_of_known_embeddings() {
        // 3 episodes x 2 views x 4 phases, 1-d embeddings. View 1 embeds phase p at p, except
        // episode 2's phase 3, which sits at 1.2: nearest to phase 1 in the other episodes.
        let mut keys = Vec::new();
        let mut emb = Vec::new();
        for episode in 0..3u64 {
            for view in 0..2u16 {
                for phase in 0..4u16 {
                    keys.push(FrameKey {
                        episode,
                        view,
                        phase,
                    });
                    emb.push(match (episode, view, phase) {
                        (_, 0, _) => 0.0,
                        (2, 1, 3) => 1.2,
                        (_, 1, p) => f32::from(p),
                        _ => unreachable!(),
                    });
                }
            }
        }
        let (acc, err) = reference_sequence_nn(&emb, 1, &keys, 4, 1);
        // 6 ordered pairs x 4 frames = 24 queries. Wrong: episode 2's phase 3 against episodes
        // 0 and 1 (predicted 1, error 2 each); and phase 3 of episodes 0 and 1 against episode
        // 2 (its nearest is phase 2 at 2.0 vs 1.2: still 2 -> error 1 each).
        assert!((acc - 20.0 / 24.0).abs() < 1e-12, "{acc}");
        assert!((err - 6.0 / 24.0).abs() < 1e-12, "{err}");
        // View 0 embeds everything alike: ties go to phase 0.
        let (acc0, _) = reference_sequence_nn(&emb, 1, &keys, 4, 0);
        assert!((acc0 - 0.25).abs() < 1e-12);
        assert!(reference_sequence_nn(&emb, 1, &keys[..8], 4, 1).0.is_nan());
    }

    #[test]
    fn spread_is_zero_for_a_collapse() {
        assert_eq!(spread(&[0.6, 0.8, 0.6, 0.8], 2), 0.0);
        // (1, 0) and (-1, 0): centroid 0, each at squared distance 1.
        assert!((spread(&[1.0, 0.0, -1.0, 0.0], 2) - 1.0).abs() < 1e-12);
    }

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
