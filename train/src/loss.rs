//! Losses on embeddings: the triplet loss on squared L2 distances, the multi-view n-pairs
//! loss of the original TCN, and temporal cycle-consistency (TCC) between two sequences.

use burn::tensor::activation::{log_softmax, softmax};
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

/// Squared L2 distances between every row of `a` `[n, d]` and every row of `b` `[m, d]`:
/// `[n, m]`, clamped at 0 against rounding.
fn pairwise_squared_distance(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    let na = (a.clone() * a.clone()).sum_dim(1); // [n, 1]
    let nb = (b.clone() * b.clone()).sum_dim(1).transpose(); // [1, m]
    (na + nb - a.matmul(b.transpose()).mul_scalar(2.0)).clamp_min(0.0)
}

/// [`cycle_back_regression_loss`] of every ordered pair of `k` sequences of `t` frames each,
/// stacked in `e` (`[k * t, dim]`, sequence after sequence), the mean over the pairs: what the
/// cycle objectives of training and of the read-out study minimize.
pub fn cycle_loss_of_sequences(
    e: &Tensor<2>,
    k: usize,
    t: usize,
    temperature: f32,
    variance_lambda: f32,
) -> Tensor<1> {
    let mut losses = Vec::with_capacity(k * k.saturating_sub(1));
    for i in 0..k {
        for j in (0..k).filter(|&j| j != i) {
            losses.push(cycle_back_regression_loss(
                e.clone().narrow(0, i * t, t),
                e.clone().narrow(0, j * t, t),
                temperature,
                variance_lambda,
            ));
        }
    }
    Tensor::cat(losses, 0).mean()
}

/// Temporal cycle-consistency, cycle-back regression with the variance term (Dwibedi et al.,
/// CVPR 2019, the `regression_mse_var` loss of their code; XIRL's reward embedding is trained
/// with it). `u` `[t, d]` and `v` `[s, d]` are two sequences' embeddings in time order. Each
/// `u_i` finds its soft nearest neighbour in `v` (softmax over `-|u_i - v_j|^2 / (d *
/// temperature)`), which cycles back to a soft position in `u`: a distribution `beta_i` over
/// `u`'s normalized times `k / t` with mean `mu_i` and variance `var_i`. The loss is the mean
/// over `i` of `(i / t - mu_i)^2 / var_i + variance_lambda * ln var_i`: low when every frame's
/// neighbour in the other sequence leads back to itself, which is what a nearest-neighbour
/// policy over a reference sequence needs, learnt across two episodes instead of within one.
///
/// # Panics
/// If either sequence has fewer than two frames (a variance needs two).
#[expect(
    clippy::cast_precision_loss,
    reason = "sequence lengths and widths far below 2^23, exact as floats"
)]
pub fn cycle_back_regression_loss(
    u: Tensor<2>,
    v: Tensor<2>,
    temperature: f32,
    variance_lambda: f32,
) -> Tensor<1> {
    let [t, d] = u.dims();
    assert!(
        t >= 2 && v.dims()[0] >= 2,
        "cycle consistency needs two frames a sequence"
    );
    let device = u.device();
    let scale = 1.0 / (d as f32 * temperature);
    let alpha = softmax(
        pairwise_squared_distance(u.clone(), v.clone()).mul_scalar(-scale),
        1,
    );
    let nearest = alpha.matmul(v); // [t, d]: each u_i's soft nearest neighbour in v
    let beta = softmax(pairwise_squared_distance(nearest, u).mul_scalar(-scale), 1); // [t, t]
    let times: Vec<f32> = (0..t).map(|k| k as f32 / t as f32).collect();
    let row = Tensor::<2>::from_data(TensorData::new(times.clone(), [1, t]), &device);
    let column = Tensor::<2>::from_data(TensorData::new(times, [t, 1]), &device);
    let mu = (beta.clone() * row.clone()).sum_dim(1); // [t, 1]
    let spread = row - mu.clone(); // [t, t]
    let var = (beta * spread.clone() * spread).sum_dim(1).clamp_min(1e-12); // [t, 1]
    let err = (column - mu).powi_scalar(2);
    (err / var.clone() + var.log().mul_scalar(variance_lambda))
        .mean()
        .reshape([1])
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

    /// `t` frames on a line, frame k at `k * step` in the first dimension.
    fn line(t_: u16, step: f32, offset: f32) -> Tensor<2> {
        let v: Vec<f32> = (0..t_)
            .flat_map(|k| [f32::from(k) * step + offset, 1.0])
            .collect();
        t(&v, usize::from(t_))
    }

    #[test]
    fn cycle_consistency_rewards_aligned_sequences() {
        // Two sequences whose frames line up (one shifted by a tenth of a step) cycle back to
        // themselves; a collapsed sequence, or all frames alike, cannot.
        let (temp, lambda) = (0.1, 0.001);
        let aligned =
            cycle_back_regression_loss(line(8, 1.0, 0.0), line(8, 1.0, 0.1), temp, lambda)
                .into_scalar::<f32>();
        let collapsed =
            cycle_back_regression_loss(line(8, 1.0, 0.0), line(8, 0.0, 0.0), temp, lambda)
                .into_scalar::<f32>();
        let flat = cycle_back_regression_loss(line(8, 0.0, 0.0), line(8, 0.0, 0.0), temp, lambda)
            .into_scalar::<f32>();
        assert!(aligned.is_finite() && collapsed.is_finite() && flat.is_finite());
        // Aligned: each frame returns to itself with a small spread, the error term is ~0 and
        // the loss is near 0 (the log-variance term is negative, lambda small).
        assert!(aligned < 0.05, "{aligned}");
        // One sequence collapsed to a point: every frame's neighbour is that point, which
        // cycles back to the middle of u: errors up to half the sequence over a wide spread.
        assert!(collapsed > aligned + 0.5, "{aligned} {collapsed}");
        // Everything alike: beta is uniform over the 8 times k / 8, mu = 7/16, var = 21/256
        // (the variance of 0..8 is 63/12, over 8^2), which is also the mean squared error: the
        // loss is 1 + lambda ln(21/256).
        assert!(
            (flat - (1.0 + lambda * (21.0f32 / 256.0).ln())).abs() < 1e-4,
            "{flat}"
        );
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
