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

/// `x` `[planes, h, w]` -> (`[planes, h/2, w/2]` maxima, the winner's position 0..4 in each
/// window: `2 * row + column`).
pub fn forward(x: &[f32], planes: usize, hw: [usize; 2]) -> (Vec<f32>, Vec<u8>) {
    forward_fused(x, planes, hw, false)
}

/// [`forward`], followed by a ReLU where `relu` (max-pool and ReLU commute; fused, the ReLU
/// costs nothing): windows whose maximum is not positive give 0 and no gradient, as burn's
/// `relu` does at 0.
#[expect(
    clippy::cast_possible_truncation,
    reason = "the winner is a window position, 0..4"
)]
pub fn forward_fused(
    x: &[f32],
    planes: usize,
    [h, w]: [usize; 2],
    relu: bool,
) -> (Vec<f32>, Vec<u8>) {
    let (ho, wo) = (h / 2, w / 2);
    let mut out = vec![0.0f32; planes * ho * wo];
    let mut arg = vec![0u8; planes * ho * wo];
    out.par_chunks_mut(ho * wo)
        .zip(arg.par_chunks_mut(ho * wo))
        .enumerate()
        .for_each(|(p, (out, arg))| {
            let plane = &x[p * h * w..(p + 1) * h * w];
            for oy in 0..ho {
                let (r0, r1) = (&plane[2 * oy * w..], &plane[(2 * oy + 1) * w..]);
                for ox in 0..wo {
                    let v = [r0[2 * ox], r0[2 * ox + 1], r1[2 * ox], r1[2 * ox + 1]];
                    let mut best = 0;
                    for k in 1..4 {
                        if v[k] > v[best] {
                            best = k;
                        }
                    }
                    if relu && v[best] <= 0.0 {
                        out[oy * wo + ox] = 0.0;
                        arg[oy * wo + ox] = CLIPPED;
                    } else {
                        out[oy * wo + ox] = v[best];
                        arg[oy * wo + ox] = best as u8;
                    }
                }
            }
        });
    (out, arg)
}

/// The gradient of [`forward`]: each output's gradient goes to its window's winner.
pub fn backward(dy: &[f32], arg: &[u8], planes: usize, [h, w]: [usize; 2]) -> Vec<f32> {
    let (ho, wo) = (h / 2, w / 2);
    let mut dx = vec![0.0f32; planes * h * w];
    dx.par_chunks_mut(h * w).enumerate().for_each(|(p, plane)| {
        let (dy, arg) = (&dy[p * ho * wo..], &arg[p * ho * wo..]);
        for oy in 0..ho {
            for ox in 0..wo {
                let a = usize::from(arg[oy * wo + ox]);
                if a < usize::from(CLIPPED) {
                    plane[(2 * oy + a / 2) * w + 2 * ox + a % 2] = dy[oy * wo + ox];
                }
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
    fn ties_go_to_the_first_element() {
        let (y, arg) = forward(&[1.0, 3.0, 3.0, 2.0], 1, [2, 2]);
        assert_eq!((y, arg), (vec![3.0], vec![1]));
        assert_eq!(backward(&[5.0], &[1], 1, [2, 2]), vec![0.0, 5.0, 0.0, 0.0]);
    }
}
