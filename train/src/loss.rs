//! Losses on embeddings: the triplet loss on squared L2 distances, and the multi-view n-pairs
//! loss of the original TCN.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, TensorData};

/// Squared L2 distance per row: `[batch, dim]` x `[batch, dim]` -> `[batch]`.
pub(crate) fn squared_distance(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    let d = a - b;
    let [n, _] = d.dims();
    (d.clone() * d).sum_dim(1).reshape([n])
}

/// Per-triplet hinge `max(0, |a-p|^2 - |a-n|^2 + margin)`, `[batch]`.
pub(crate) fn triplet_terms(
    anchor: Tensor<2>,
    positive: Tensor<2>,
    negative: Tensor<2>,
    margin: f32,
) -> Tensor<1> {
    let d_ap = squared_distance(anchor.clone(), positive);
    let d_an = squared_distance(anchor, negative);
    (d_ap - d_an + margin).clamp_min(0.0)
}

/// Mean triplet loss.
pub fn triplet_loss(
    anchor: Tensor<2>,
    positive: Tensor<2>,
    negative: Tensor<2>,
    margin: f32,
) -> Tensor<1> {
    triplet_terms(anchor, positive, negative, margin).mean()
}

/// Multi-view n-pairs loss (Sohn 2016, as in the original TCN): anchors `[n, d]` and positives
/// `[n, d]` of n distinct phases; each anchor must pick its own positive among all positives
/// (softmax cross-entropy over similarities), plus `l2_reg` times the mean squared norm.
#[expect(
    clippy::cast_possible_wrap,
    reason = "sizes and indices far below isize::MAX"
)]
pub fn npairs_loss(anchors: Tensor<2>, positives: Tensor<2>, l2_reg: f32) -> Tensor<1> {
    let [n, _] = anchors.dims();
    let device = anchors.device();
    let logits = anchors.clone().matmul(positives.clone().transpose()); // [n, n]
    let log_p = log_softmax(logits, 1);
    let targets = Tensor::<1, Int>::from_data(
        TensorData::new((0..n as i64).collect::<Vec<_>>(), [n]),
        &device,
    );
    let picked = log_p.gather(1, targets.reshape([n, 1])).reshape([n]);
    let ce = picked.mean().neg();
    let reg = ((anchors.clone() * anchors).sum_dim(1).mean()
        + (positives.clone() * positives).sum_dim(1).mean())
    .mul_scalar(0.5 * l2_reg);
    ce + reg.reshape([1])
}

#[cfg(test)]
mod tests {
    use burn::tensor::Device;

    use super::*;

    fn t(v: &[f32], n: usize) -> Tensor<2> {
        Tensor::from_data(
            TensorData::new(v.to_vec(), [n, v.len() / n]),
            &Device::flex(),
        )
    }

    #[test]
    fn triplet_loss_of_a_known_case() {
        // Triplet 1: d_ap = 0, d_an = 2 -> max(0, -1.8) = 0. Triplet 2: d_ap = 2, d_an = 0 -> 2.2.
        let a = t(&[1.0, 0.0, 1.0, 0.0], 2);
        let p = t(&[1.0, 0.0, 0.0, 1.0], 2);
        let n = t(&[0.0, 1.0, 1.0, 0.0], 2);
        let loss = triplet_loss(a, p, n, 0.2).into_scalar::<f32>();
        assert!((loss - 1.1).abs() < 1e-6, "{loss}");
    }

    #[test]
    fn npairs_prefers_matching_pairs() {
        let good = npairs_loss(
            t(&[1.0, 0.0, 0.0, 1.0], 2),
            t(&[1.0, 0.0, 0.0, 1.0], 2),
            0.0,
        )
        .into_scalar::<f32>();
        let bad = npairs_loss(
            t(&[1.0, 0.0, 0.0, 1.0], 2),
            t(&[0.0, 1.0, 1.0, 0.0], 2),
            0.0,
        )
        .into_scalar::<f32>();
        // log(1 + e^-1) = 0.3133 and log(1 + e^1) = 1.3133.
        assert!(
            (good - 0.313_261_7).abs() < 1e-5 && (bad - 1.313_261_7).abs() < 1e-5,
            "{good} {bad}"
        );
    }
}
