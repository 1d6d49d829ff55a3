//! `phasebench progress`: per-frame progress signals of an embedder on a dataset's episodes,
//! for LeRobot's `lerobot.frame_signals` files.
//!
//! For every sequence (one episode of one camera, frames in order):
//! - `phasebench.progress`: `1 − d(t, last) / max_s d(s, last)`, the distance of frame t's
//!   embedding to the episode's own last frame, normalized per episode (1 at the goal, 0 at the
//!   frame farthest from it; missing (NaN) where every distance is 0). A hindsight label, as
//!   reward annotation uses: every episode, a failed one too, ends at 1.
//! - with a reference sequence (another episode), `phasebench.reference_phase`: the position of
//!   frame t's nearest reference frame ([`phasebench_metrics::nearest`]) over the reference's
//!   length − 1, the NN policy's estimate of how far along the task the frame is (0 to 1).

use phasebench_dataset::lerobot::signals::Descriptor;
use phasebench_metrics::{Embeddings, Sequences, nearest, sq_dist};

/// One sequence's signals, in frame order.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSignals {
    /// The episode.
    pub episode: u64,
    /// The rows of the embeddings, in frame order.
    pub rows: Vec<usize>,
    /// `phasebench.progress` per frame.
    pub progress: Vec<Option<f64>>,
    /// `phasebench.reference_phase` per frame (with a reference).
    pub reference_phase: Option<Vec<f64>>,
}

/// The descriptors of the signals [`signals`] computes (the reference phase only with a
/// reference).
pub fn descriptors(reference: bool) -> Vec<Descriptor> {
    let mut d = vec![Descriptor {
        name: "phasebench.progress".into(),
        direction: "higher".into(),
        bounds: Some([0.0, 1.0]),
        unit: Some("fraction".into()),
        missing_values: "nan".into(),
        description: "1 - distance of the frame's embedding to its episode's last frame, over \
                      the episode's largest such distance"
            .into(),
    }];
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

/// The signals of every sequence of `view` in `seqs`; `reference` the rows of a reference
/// sequence (frame order).
#[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
pub fn signals(
    emb: &Embeddings,
    seqs: &Sequences,
    view: u16,
    reference: Option<&[usize]>,
) -> Vec<SequenceSignals> {
    seqs.iter()
        .filter(|((_, v), _)| *v == view)
        .map(|(&(episode, _), rows)| {
            let last = emb.row(*rows.last().expect("sequences are not empty"));
            let d: Vec<f64> = rows
                .iter()
                .map(|&r| f64::from(sq_dist(emb.row(r), last)).sqrt())
                .collect();
            let max = d.iter().copied().fold(0.0f64, f64::max);
            let progress = d
                .iter()
                .map(|&x| (max > 0.0).then(|| 1.0 - x / max))
                .collect();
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
