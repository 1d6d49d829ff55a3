//! Group normalization (Wu & He 2018) for burn's flex backend, forward and backward, with an
//! optional fused ReLU: the `paper-gn` variant's layer between each convolution and its ReLU.
//!
//! burn's `GroupNorm` composes it from eight tensor operations (and autodiff about twice as
//! many backward), each a full pass over the layer's activations with a fresh buffer: on the
//! paper network at 96 px (`[48, 32, 96, 96]`, 57 MB a pass) it made a training step about 1.9x
//! slower than the unnormalized network's. Here the forward pass reads each group twice (mean,
//! then variance, accumulated in f64) and writes the output and the normalized values once; the
//! backward pass reads the output gradient and the normalized values once for the per-plane
//! sums and once more for the input gradient. Work is split by (image, group) in the forward
//! pass and by plane in the backward, every sum taken in a fixed order: deterministic whatever
//! the thread count. Other devices, dtypes and a non-affine norm use burn's own.
use std::sync::Arc;

use burn::nn::GroupNorm;
use burn::tensor::{DType, Tensor};
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{Backward, Ops, OpsKind};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use super::flex::{Ad, flex_tensor, with_f32};

/// The geometry of one normalization: `[batch, channels, plane]` (plane = height x width) in
/// `groups` groups of consecutive channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NormGeometry {
    /// Images.
    pub batch: usize,
    /// Channels (a multiple of `groups`).
    pub channels: usize,
    /// Height x width.
    pub plane: usize,
    /// Channel groups.
    pub groups: usize,
}

impl NormGeometry {
    /// Floats of one (image, group) block: `channels / groups * plane`, contiguous in NCHW.
    fn block(&self) -> usize {
        self.channels / self.groups * self.plane
    }
}

/// What the forward pass gives the backward: the normalized values `(x - mean) / std`, the
/// inverse standard deviation of each (image, group), and whether a ReLU was fused (its mask
/// is derived from `xhat`, see [`NormSaved::passes`], not stored).
#[derive(Debug)]
pub struct NormSaved {
    /// `[batch, channels, plane]` normalized values.
    pub xhat: Vec<f32>,
    /// `[batch, groups]` `1 / sqrt(var + epsilon)`.
    pub rstd: Vec<f32>,
    /// A ReLU was fused.
    pub relu: bool,
}

impl NormSaved {
    /// Whether an element of normalized value `xhat` in a channel of scale `gamma_c` and shift
    /// `beta_c` passed the fused ReLU: its output `xhat * gamma_c + beta_c`, recomputed as the
    /// forward pass computed it (the same f32 operations in the same order, so the same bits),
    /// is > 0; always without a ReLU. Per value, so that a plane's loop hoists the channel's
    /// parameters and compiles it to a vector select, not a branch per element.
    #[inline]
    pub fn passes(&self, xhat: f32, gamma_c: f32, beta_c: f32) -> bool {
        !self.relu || xhat * gamma_c + beta_c > 0.0
    }
}

/// `x` `[batch, channels, plane]` -> `gamma * (x - mean) / sqrt(var + epsilon) + beta` per
/// (image, group) (biased variance, as burn's and PyTorch's), then `max(., 0)` where `relu`;
/// and what the backward pass needs when `save`.
#[expect(
    clippy::cast_precision_loss,
    reason = "a group's element count is far below 2^52, exact as f64"
)]
#[expect(
    clippy::cast_possible_truncation,
    reason = "the statistics of f32 values, returned to f32"
)]
pub fn forward(
    x: &[f32],
    g: NormGeometry,
    gamma: &[f32],
    beta: &[f32],
    epsilon: f64,
    relu: bool,
    save: bool,
) -> (Vec<f32>, Option<NormSaved>) {
    let block = g.block();
    let cpg = g.channels / g.groups;
    let mut y = vec![0.0f32; x.len()];
    let mut xhat = if save {
        vec![0.0f32; x.len()]
    } else {
        Vec::new()
    };
    let mut rstd = vec![0.0f32; g.batch * g.groups];
    let stats = |xb: &[f32]| -> (f32, f32) {
        let n = block as f64;
        let mean = xb.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = xb
            .iter()
            .map(|&v| {
                let d = f64::from(v) - mean;
                d * d
            })
            .sum::<f64>()
            / n;
        (mean as f32, (1.0 / (var + epsilon).sqrt()) as f32)
    };
    let normalize = |group: usize, xb: &[f32], yb: &mut [f32], hb: Option<&mut [f32]>| -> f32 {
        let (mean, r) = stats(xb);
        let channel0 = group % g.groups * cpg;
        let mut hb = hb;
        for c in 0..cpg {
            let (ga, be) = (gamma[channel0 + c], beta[channel0 + c]);
            let range = c * g.plane..(c + 1) * g.plane;
            let (xs, ys) = (&xb[range.clone()], &mut yb[range.clone()]);
            // The ReLU in the same pass, as a select (`relu` is hoisted out of the loop).
            let clip = |z: f32| if relu && z <= 0.0 { 0.0 } else { z };
            match hb.as_deref_mut() {
                Some(hb) => {
                    for ((yv, hv), &xv) in ys.iter_mut().zip(&mut hb[range]).zip(xs) {
                        let h = (xv - mean) * r;
                        *hv = h;
                        *yv = clip(h * ga + be);
                    }
                }
                None => {
                    for (yv, &xv) in ys.iter_mut().zip(xs) {
                        *yv = clip((xv - mean) * r * ga + be);
                    }
                }
            }
        }
        r
    };
    if save {
        y.par_chunks_mut(block)
            .zip(xhat.par_chunks_mut(block))
            .zip(rstd.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((yb, hb), r))| {
                *r = normalize(i, &x[i * block..(i + 1) * block], yb, Some(hb));
            });
    } else {
        y.par_chunks_mut(block)
            .zip(rstd.par_iter_mut())
            .enumerate()
            .for_each(|(i, (yb, r))| {
                *r = normalize(i, &x[i * block..(i + 1) * block], yb, None);
            });
    }
    let saved = save.then_some(NormSaved { xhat, rstd, relu });
    (y, saved)
}

/// The gradients of [`forward`] from the output gradient `dy`: (input, gamma, beta).
///
/// With `d = dy` (masked by the ReLU), per plane `s1 = sum(d)` and `s2 = sum(d * xhat)`;
/// `dbeta_c = sum_b s1`, `dgamma_c = sum_b s2`, and per (image, group) of `n` elements
/// `dx = rstd * (gamma_c d - (sum_c gamma_c s1) / n - xhat (sum_c gamma_c s2) / n)`.
#[expect(
    clippy::cast_precision_loss,
    reason = "a group's element count is far below 2^52, exact as f64"
)]
#[expect(
    clippy::cast_possible_truncation,
    reason = "sums of f32 values, returned to f32"
)]
pub fn backward(
    dy: &[f32],
    g: NormGeometry,
    gamma: &[f32],
    beta: &[f32],
    saved: &NormSaved,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let p = g.plane;
    // The output gradient through the fused ReLU, for an element of channel `c`.
    let masked = |c: usize| {
        let (ga, be) = (gamma[c], beta[c]);
        move |d: f32, xhat: f32| if saved.passes(xhat, ga, be) { d } else { 0.0 }
    };
    // Per plane (image, channel): (sum d, sum d * xhat), in f64.
    let sums: Vec<(f64, f64)> = dy
        .par_chunks(p)
        .zip(saved.xhat.par_chunks(p))
        .enumerate()
        .map(|(plane, (dyp, xp))| {
            let mask = masked(plane % g.channels);
            let (mut s1, mut s2) = (0.0f64, 0.0f64);
            for (&d, &xhat) in dyp.iter().zip(xp) {
                let d = f64::from(mask(d, xhat));
                s1 += d;
                s2 += d * f64::from(xhat);
            }
            (s1, s2)
        })
        .collect();
    let dgamma: Vec<f32> = (0..g.channels)
        .map(|c| {
            (0..g.batch)
                .map(|b| sums[b * g.channels + c].1)
                .sum::<f64>() as f32
        })
        .collect();
    let dbeta: Vec<f32> = (0..g.channels)
        .map(|c| {
            (0..g.batch)
                .map(|b| sums[b * g.channels + c].0)
                .sum::<f64>() as f32
        })
        .collect();
    let cpg = g.channels / g.groups;
    let n = g.block() as f64;
    let mut dx = vec![0.0f32; dy.len()];
    dx.par_chunks_mut(p).enumerate().for_each(|(plane, dxp)| {
        let (b, c) = (plane / g.channels, plane % g.channels);
        let group = c / cpg;
        let (mut m1, mut m2) = (0.0f64, 0.0f64);
        for k in group * cpg..(group + 1) * cpg {
            let (s1, s2) = sums[b * g.channels + k];
            m1 += f64::from(gamma[k]) * s1;
            m2 += f64::from(gamma[k]) * s2;
        }
        let (m1, m2) = ((m1 / n) as f32, (m2 / n) as f32);
        let r = saved.rstd[b * g.groups + group];
        let (ga, mask) = (gamma[c], masked(c));
        let range = plane * p..(plane + 1) * p;
        for ((out, &d), &xhat) in dxp
            .iter_mut()
            .zip(&dy[range.clone()])
            .zip(&saved.xhat[range])
        {
            *out = r * (ga * mask(d, xhat) - m1 - xhat * m2);
        }
    });
    (dx, dgamma, dbeta)
}

#[derive(Debug)]
struct GroupNormBackward;

impl Backward<Flex, 3> for GroupNormBackward {
    /// (saved values, geometry, gamma's and beta's values)
    type State = (Arc<NormSaved>, NormGeometry, Arc<Vec<f32>>, Arc<Vec<f32>>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let dy: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (saved, g, gamma, beta) = ops.state;
        let (dx, dgamma, dbeta) = with_f32(&dy, |dy| backward(dy, g, &gamma, &beta, &saved))
            .expect("group norm: the output gradient is f32");
        let shape = [g.batch, g.channels, g.plane];
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, flex_tensor(dx, shape));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, flex_tensor(dgamma, [g.channels]));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, flex_tensor(dbeta, [g.channels]));
        }
    }
}

/// `norm(x)` for `x` `[batch, channels, h, w]`, then a ReLU where `relu`: the fused way on
/// flex, else burn's `GroupNorm` (and ReLU).
pub fn apply(norm: &GroupNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    if let Some(y) = try_fast(norm, x.clone(), relu) {
        return y;
    }
    let y = norm.forward(x);
    if relu {
        burn::tensor::activation::relu(y)
    } else {
        y
    }
}

/// [`apply`] the fused way on flex (with or without autodiff), `None` elsewhere (another
/// device or dtype, a norm without its affine parameters).
pub fn try_fast(norm: &GroupNorm, x: Tensor<4>, relu: bool) -> Option<Tensor<4>> {
    let [b, c, h, w] = x.dims();
    let (gamma, beta) = (norm.gamma.as_ref()?.val(), norm.beta.as_ref()?.val());
    if x.dtype() != DType::F32 || c != norm.num_channels || c % norm.num_groups != 0 {
        return None;
    }
    let g = NormGeometry {
        batch: b,
        channels: c,
        plane: h * w,
        groups: norm.num_groups,
    };
    let shape = [b, c, h, w];
    if let (Ok(xp), Ok(gp), Ok(bp)) = (
        x.clone().try_into_primitive::<Flex>(),
        gamma.clone().try_into_primitive::<Flex>(),
        beta.clone().try_into_primitive::<Flex>(),
    ) {
        let (y, _) = with_f32(&xp, |x| {
            with_f32(&gp, |ga| {
                with_f32(&bp, |be| forward(x, g, ga, be, norm.epsilon, relu, false))
            })
        })???;
        return Some(Tensor::from_primitive::<Flex>(flex_tensor(y, shape)));
    }
    let xa = x.try_into_primitive::<Ad>().ok()?;
    let ga = gamma.try_into_primitive::<Ad>().ok()?;
    let ba = beta.try_into_primitive::<Ad>().ok()?;
    let gamma_v = with_f32(ga.primitive(), <[f32]>::to_vec)?;
    let beta_v = with_f32(ba.primitive(), <[f32]>::to_vec)?;
    let run = |save: bool| {
        with_f32(xa.primitive(), |x| {
            forward(x, g, &gamma_v, &beta_v, norm.epsilon, relu, save)
        })
    };
    // Whether a gradient is wanted decides what the forward pass keeps: nothing when untracked
    // (e.g. an autodiff model's inference under no-grad).
    let out = match GroupNormBackward
        .prepare::<NoCheckpointing>([xa.node(), ga.node(), ba.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let (y, saved) = run(true)?;
            let saved = Arc::new(saved.expect("saved when asked"));
            prep.finish(
                (saved, g, Arc::new(gamma_v), Arc::new(beta_v)),
                flex_tensor(y, shape),
            )
        }
        OpsKind::UnTracked(prep) => prep.finish(flex_tensor(run(false)?.0, shape)),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::GroupNormConfig;
    use burn::tensor::{Device, Distribution};

    /// Our fused norm (with the ReLU where `relu`) against burn's `GroupNorm` (then burn's
    /// `relu`): values and the gradients of the input, gamma and beta, to f32 rounding.
    fn check_against_burn(shape: [usize; 4], groups: usize, relu: bool) {
        let device = Device::flex().autodiff();
        let mut norm = GroupNormConfig::new(groups, shape[1]).init(&device);
        // Non-trivial affine parameters, so that their gradients and the group sums over
        // `gamma` are exercised.
        let c = shape[1];
        norm.gamma = Some(Param::from_tensor(
            Tensor::<1>::random([c], Distribution::Uniform(0.5, 1.5), &device).require_grad(),
        ));
        norm.beta = Some(Param::from_tensor(
            Tensor::<1>::random([c], Distribution::Normal(0.0, 0.5), &device).require_grad(),
        ));
        let x = Tensor::<4>::random(shape, Distribution::Normal(0.3, 2.0), &device).require_grad();
        let ours = try_fast(&norm, x.clone(), relu).expect("the fast path applies");
        let mut theirs = norm.forward(x.clone());
        if relu {
            theirs = burn::tensor::activation::relu(theirs);
        }
        let values = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap();
        let close = |a: &[f32], b: &[f32], what: &str| {
            let scale = b.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!(
                    (x - y).abs() <= 2e-5 * scale,
                    "{what}[{i}]: {x} vs {y} (scale {scale})"
                );
            }
        };
        close(&values(ours.clone()), &values(theirs.clone()), "output");
        let r = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &device);
        let g_ours = (ours * r.clone()).sum().backward();
        let g_theirs = (theirs * r).sum().backward();
        close(
            &values(x.grad(&g_ours).unwrap()),
            &values(x.grad(&g_theirs).unwrap()),
            "dx",
        );
        let param = |p: &Option<Param<Tensor<1>>>, g: &burn::tensor::Gradients| {
            p.as_ref()
                .unwrap()
                .val()
                .grad(g)
                .unwrap()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        close(
            &param(&norm.gamma, &g_ours),
            &param(&norm.gamma, &g_theirs),
            "dgamma",
        );
        close(
            &param(&norm.beta, &g_ours),
            &param(&norm.beta, &g_theirs),
            "dbeta",
        );
    }

    #[test]
    fn matches_burn_group_norm_forward_and_backward() {
        check_against_burn([3, 8, 5, 7], 4, false);
        check_against_burn([2, 6, 4, 4], 1, false);
        check_against_burn([2, 6, 3, 3], 6, false);
    }

    #[test]
    fn the_fused_relu_matches_burn_group_norm_then_relu() {
        check_against_burn([3, 8, 5, 7], 2, true);
    }

    #[test]
    fn inference_matches_training_and_burn() {
        let device = Device::flex();
        let norm = GroupNormConfig::new(2, 4).init(&device);
        let x = Tensor::<4>::random([2, 4, 3, 5], Distribution::Normal(1.0, 3.0), &device);
        let ours = try_fast(&norm, x.clone(), false).expect("the fast path applies");
        let theirs = norm.forward(x);
        let (a, b) = (
            ours.into_data().try_to_vec::<f32>().unwrap(),
            theirs.into_data().try_to_vec::<f32>().unwrap(),
        );
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    /// An untracked autodiff call (no input or parameter wants a gradient) takes the path that
    /// saves nothing, and gives the tracked call's values.
    #[test]
    fn an_untracked_call_gives_the_tracked_values() {
        use burn::module::Module;
        let device = Device::flex().autodiff();
        let norm = GroupNormConfig::new(2, 4).init(&device);
        let x = Tensor::<4>::random([2, 4, 3, 5], Distribution::Normal(1.0, 3.0), &device);
        let tracked = try_fast(&norm, x.clone().require_grad(), true).unwrap();
        let untracked = try_fast(&norm.no_grad(), x, true).unwrap();
        assert!(!untracked.is_require_grad());
        assert_eq!(
            tracked.into_data().try_to_vec::<f32>().unwrap(),
            untracked.into_data().try_to_vec::<f32>().unwrap()
        );
    }

    /// A hand-computed group: [1, 3] normalizes to [-1, 1] (mean 2, biased variance 1), scaled
    /// by gamma 2 and shifted by beta 0.5; the ReLU clips the negative one.
    #[test]
    fn a_hand_computed_group() {
        let g = NormGeometry {
            batch: 1,
            channels: 1,
            plane: 2,
            groups: 1,
        };
        let (y, saved) = forward(&[1.0, 3.0], g, &[2.0], &[0.5], 0.0, true, true);
        assert_eq!(y, vec![0.0, 2.5]);
        let saved = saved.unwrap();
        assert_eq!(saved.xhat, vec![-1.0, 1.0]);
        let mask: Vec<bool> = saved
            .xhat
            .iter()
            .map(|&h| saved.passes(h, 2.0, 0.5))
            .collect();
        assert_eq!(mask, vec![false, true]);
        // d = [0, 1]: s1 = 1, s2 = 1; dx = 1 * (2 * d - 2 * 1 / 2 - xhat * 2 * 1 / 2).
        let (dx, dgamma, dbeta) = backward(&[7.0, 1.0], g, &[2.0], &[0.5], &saved);
        assert_eq!(dx, vec![0.0, 0.0]);
        assert_eq!((dgamma, dbeta), (vec![1.0], vec![1.0]));
    }
}
