//! A faster 2x2 / stride 2 max-pool for burn's flex backend, forward and backward.
//!
//! burn-flex's general max-pool took ~35 ms forward on the paper network's second layer
//! (`[48, 32, 64, 64]`), about as long as that layer's convolution with [`super::conv`]. This
//! one reads each 2x2 window once, keeps the winner's position (a byte per output) for the
//! backward pass, and splits planes across threads. Ties go to the first element in row-major
//! window order; other pool shapes, devices and dtypes use burn's own.
use std::sync::Arc;

use burn::nn::PaddingConfig2d;
use burn::nn::pool::MaxPool2d;
use burn::tensor::{DType, Tensor};
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{Backward, Ops, OpsKind};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use super::flex::{Ad, flex_tensor, with_f32};

/// The winner's position of a window whose maximum a fused ReLU clipped to zero: no gradient.
const CLIPPED: u8 = 4;

/// Input floats a thread's task takes at least (whole planes): the planes of a single image
/// (the closed loop's batch of one: 32 to 128 planes of 64 x 64 down to 8 x 8 at 64 px) are
/// too small to wake the other thread for one each.
const MIN_TASK_FLOATS: usize = 1 << 14;

/// `x` `[planes, h, w]` -> (`[planes, h/2, w/2]` maxima, the winner's position 0..4 in each
/// window: `2 * row + column`).
pub fn forward(x: &[f32], planes: usize, hw: [usize; 2]) -> (Vec<f32>, Vec<u8>) {
    forward_fused(x, planes, hw, false)
}

/// [`forward`], followed by a ReLU where `relu` (max-pool and ReLU commute; fused, the ReLU
/// costs nothing): windows whose maximum is not positive give 0 and no gradient, as burn's
/// `relu` does at 0.
///
/// Rows are walked as slices and each window reduced with selects (`window_max`), not
/// data-dependent branches, which mispredicted on about every other window.
pub fn forward_fused(
    x: &[f32],
    planes: usize,
    [h, w]: [usize; 2],
    relu: bool,
) -> (Vec<f32>, Vec<u8>) {
    let (ho, wo) = (h / 2, w / 2);
    let mut out = vec![0.0f32; planes * ho * wo];
    let mut arg = vec![0u8; planes * ho * wo];
    if ho * wo == 0 {
        return (out, arg);
    }
    out.par_chunks_mut(ho * wo)
        .zip(arg.par_chunks_mut(ho * wo))
        .enumerate()
        .with_min_len(MIN_TASK_FLOATS.div_ceil(h * w))
        .for_each(|(p, (out, arg))| {
            let plane = &x[p * h * w..][..h * w];
            let rows = out.chunks_exact_mut(wo).zip(arg.chunks_exact_mut(wo));
            for (oy, (out, arg)) in rows.enumerate() {
                let r0 = plane[2 * oy * w..][..2 * wo].chunks_exact(2);
                let r1 = plane[(2 * oy + 1) * w..][..2 * wo].chunks_exact(2);
                for (((a, b), o), g) in r0.zip(r1).zip(out).zip(arg) {
                    let (m, best) = window_max([a[0], a[1], b[0], b[1]]);
                    let clip = relu && m <= 0.0;
                    *o = if clip { 0.0 } else { m };
                    *g = if clip { CLIPPED } else { best };
                }
            }
        });
    (out, arg)
}

/// A 2x2 window's maximum and its first winner's position (row-major, `2 * row + column`):
/// `v[k]` wins where it is greater than the best so far, so ties go to the first and a NaN
/// never wins (one in the first position stays the maximum), as the branchy loop before it.
#[inline]
fn window_max(v: [f32; 4]) -> (f32, u8) {
    let (mut m, mut best) = (v[0], 0u8);
    for (k, &x) in (1u8..).zip(&v[1..]) {
        let take = x > m;
        m = if take { x } else { m };
        best = if take { k } else { best };
    }
    (m, best)
}

/// The gradient of [`forward`]: each output's gradient goes to its window's winner. One store
/// per window at an index computed from the winner's position, without a branch on it (a
/// clipped window stores 0 at its first position, already 0).
pub fn backward(dy: &[f32], arg: &[u8], planes: usize, [h, w]: [usize; 2]) -> Vec<f32> {
    let (ho, wo) = (h / 2, w / 2);
    let mut dx = vec![0.0f32; planes * h * w];
    if ho * wo == 0 {
        return dx;
    }
    let tasks = dx.par_chunks_mut(h * w).enumerate();
    tasks
        .with_min_len(MIN_TASK_FLOATS.div_ceil(h * w))
        .for_each(|(p, plane)| {
            let (dy, arg) = (
                &dy[p * ho * wo..][..ho * wo],
                &arg[p * ho * wo..][..ho * wo],
            );
            for (oy, (dy, arg)) in dy.chunks_exact(wo).zip(arg.chunks_exact(wo)).enumerate() {
                let rows = &mut plane[2 * oy * w..][..2 * w];
                for (ox, (&d, &a)) in dy.iter().zip(arg).enumerate() {
                    let a = usize::from(a);
                    let at = ((a >> 1) & 1) * w + 2 * ox + (a & 1);
                    rows[at] = if a < usize::from(CLIPPED) { d } else { 0.0 };
                }
            }
        });
    dx
}

#[derive(Debug)]
struct MaxPool2x2Backward;

impl Backward<Flex, 1> for MaxPool2x2Backward {
    /// (winner positions, input shape)
    type State = (Arc<Vec<u8>>, [usize; 4]);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let dy: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (arg, shape) = ops.state;
        if let Some(node) = node {
            let [b, c, h, w] = shape;
            let dx = with_f32(&dy, |dy| backward(dy, &arg, b * c, [h, w]))
                .expect("max-pool: the output gradient is f32");
            grads.register::<Flex>(node.id, flex_tensor(dx, shape));
        }
    }
}

/// `pool` applied to `x` `[batch, channels, h, w]`: the fast way for a 2x2, stride-2, unpadded
/// pool on flex, else burn's.
pub fn apply(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    apply_fused(pool, x, false)
}

/// `relu(pool(x))` where `relu`, else `pool(x)`: one fused pass on flex for a 2x2, stride-2,
/// unpadded pool, else burn's pool and ReLU.
pub fn apply_fused(pool: &MaxPool2d, x: Tensor<4>, relu: bool) -> Tensor<4> {
    let ours = pool.kernel_size == [2, 2]
        && pool.stride == [2, 2]
        && pool.dilation == [1, 1]
        && !pool.ceil_mode
        && matches!(pool.padding, PaddingConfig2d::Valid);
    if ours && let Some(y) = try_fast_fused(x.clone(), relu) {
        return y;
    }
    let y = pool.forward(x);
    if relu {
        burn::tensor::activation::relu(y)
    } else {
        y
    }
}

/// The 2x2 / stride 2 max-pool of `x` on flex (with or without autodiff), `None` elsewhere.
pub fn try_fast(x: Tensor<4>) -> Option<Tensor<4>> {
    try_fast_fused(x, false)
}

/// [`try_fast`] followed by a ReLU where `relu`, fused.
pub fn try_fast_fused(x: Tensor<4>, relu: bool) -> Option<Tensor<4>> {
    let [b, c, h, w] = x.dims();
    if x.dtype() != DType::F32 {
        return None;
    }
    let out_shape = [b, c, h / 2, w / 2];
    if let Ok(xp) = x.clone().try_into_primitive::<Flex>() {
        let (y, _) = with_f32(&xp, |x| forward_fused(x, b * c, [h, w], relu))?;
        return Some(Tensor::from_primitive::<Flex>(flex_tensor(y, out_shape)));
    }
    let xa = x.try_into_primitive::<Ad>().ok()?;
    let (y, arg) = with_f32(xa.primitive(), |x| forward_fused(x, b * c, [h, w], relu))?;
    let y = flex_tensor(y, out_shape);
    let out = match MaxPool2x2Backward
        .prepare::<NoCheckpointing>([xa.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish((Arc::new(arg), [b, c, h, w]), y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::pool::MaxPool2dConfig;
    use burn::tensor::{Device, Distribution};

    /// Our pool (with the fused ReLU where `relu`) against burn's pool (then burn's `relu`):
    /// identical values and input gradients.
    fn check_against_burn(x: Tensor<4>, relu: bool) {
        let device = x.device();
        let pool = MaxPool2dConfig::new([2, 2]).init();
        let x = x.require_grad();
        let ours = try_fast_fused(x.clone(), relu).expect("the fast path applies");
        let mut theirs = pool.forward(x.clone());
        if relu {
            theirs = burn::tensor::activation::relu(theirs);
        }
        assert_eq!(ours.to_data(), theirs.to_data());
        let r = Tensor::<4>::random(theirs.dims(), Distribution::Default, &device);
        let g_ours = (ours * r.clone()).sum().backward();
        let g_theirs = (theirs * r).sum().backward();
        assert_eq!(
            x.grad(&g_ours).unwrap().to_data(),
            x.grad(&g_theirs).unwrap().to_data()
        );
    }

    #[test]
    fn matches_burn_max_pool_forward_and_backward() {
        let device = Device::flex().autodiff();
        let pool = MaxPool2dConfig::new([2, 2]).init();
        // Odd sizes: the last row / column is dropped (floor), as burn does.
        for shape in [[2, 3, 8, 8], [1, 2, 7, 5]] {
            let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &device);
            check_against_burn(x, false);
        }
        // Inference device.
        let x = Tensor::<4>::random([1, 2, 6, 6], Distribution::Default, &Device::flex());
        assert_eq!(
            try_fast(x.clone()).unwrap().to_data(),
            pool.forward(x).to_data()
        );
    }

    #[test]
    fn the_fused_relu_matches_burn_pool_then_relu() {
        let device = Device::flex().autodiff();
        // Windows whose maximum is exactly 0 (relu's kink), all-negative ones, positive ones.
        let kinks = Tensor::<4>::from_data(
            burn::tensor::TensorData::new(
                vec![0.0f32, -1.0, -2.0, -4.0, 1.0, -1.0, 2.0, 0.0],
                [1, 1, 2, 4],
            ),
            &device,
        );
        let random = Tensor::<4>::random([2, 3, 8, 6], Distribution::Normal(0.0, 1.0), &device);
        for x in [kinks, random] {
            check_against_burn(x, true);
        }
    }

    #[test]
    fn a_nan_never_wins_a_window_it_does_not_open() {
        let (m, best) = window_max([f32::NAN, 1.0, 2.0, 0.0]);
        assert!(m.is_nan() && best == 0);
        assert_eq!(window_max([1.0, f32::NAN, 2.0, 2.0]), (2.0, 2));
        assert_eq!(window_max([-1.0, -3.0, -0.5, -2.0]), (-0.5, 2));
    }

    #[test]
    fn ties_go_to_the_first_element() {
        let (y, arg) = forward(&[1.0, 3.0, 3.0, 2.0], 1, [2, 2]);
        assert_eq!((y, arg), (vec![3.0], vec![1]));
        assert_eq!(backward(&[5.0], &[1], 1, [2, 2]), vec![0.0, 5.0, 0.0, 0.0]);
    }
}
