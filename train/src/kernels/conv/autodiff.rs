//! The fast convolution inside burn: the forward pass on flex tensors (inference) or flex +
//! autodiff (training, with its backward node), chosen per call; [`apply`] and friends, which
//! fall back to burn's own `Conv2d::forward` wherever the fast way does not apply.

use std::sync::Arc;

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;
use burn::tensor::ops::ConvOptions;
use burn_autodiff::NodeId;
use burn_autodiff::checkpoint::base::Checkpointer;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_autodiff::grads::Gradients;
use burn_autodiff::ops::{Backward, Ops, OpsKind};
use burn_flex::{Flex, FlexTensor};

use super::{ConvGeometry, bias_grad, forward, input_grad, weight_grad};
use crate::kernels::flex::{Ad, flex_tensor, with_f32};
use crate::kernels::relu::{mask_in_place, relu_in_place, relu_in_place_with_mask};

/// The padding and geometry when `conv` runs on `x` the fast way; `None` when burn's own
/// convolution must (stride or dilation other than 1, groups).
pub(super) fn fast_geometry(
    options: &ConvOptions<2>,
    x: [usize; 4],
    w: [usize; 4],
) -> Option<ConvGeometry> {
    if options.stride != [1, 1] || options.dilation != [1, 1] || options.groups != 1 {
        return None;
    }
    let [batch, c_in, h, wi] = x;
    let [c_out, wc_in, kh, kw] = w;
    if wc_in != c_in {
        return None;
    }
    let begin = options.padding_begin();
    let end = options.padding_end();
    let ho = (h + begin[0] + end[0]).checked_sub(kh)? + 1;
    let wo = (wi + begin[1] + end[1]).checked_sub(kw)? + 1;
    Some(ConvGeometry {
        batch,
        c_in,
        c_out,
        kernel: [kh, kw],
        input: [h, wi],
        pad_begin: begin,
        output: [ho, wo],
    })
}

#[derive(Debug)]
struct FastConv2dBackward;

/// What the backward pass of one fast convolution keeps from its forward pass.
#[derive(Debug, Clone)]
struct BackwardState {
    /// The input's checkpointed node.
    x: NodeId,
    /// The weight's.
    weight: NodeId,
    /// The convolution's geometry.
    geometry: ConvGeometry,
    /// `[c_out, c_in, kh, kw]`.
    weight_shape: [usize; 4],
    /// `c_out`.
    bias_len: usize,
    /// The fused ReLU's mask (output > 0), when one was fused.
    relu_mask: Option<Arc<Vec<bool>>>,
}

impl Backward<Flex, 3> for FastConv2dBackward {
    type State = BackwardState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, cp: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy: FlexTensor = grads.consume::<Flex>(&ops.node);
        let BackwardState {
            x: x_id,
            weight: w_id,
            geometry: g,
            weight_shape: w_shape,
            bias_len: b_len,
            relu_mask,
        } = ops.state;
        // The forward pass only took this path for f32 tensors, so these are f32.
        let f32_only = "conv2d backward: f32 tensors";
        // Through the fused ReLU first: the gradient flows where its output was positive.
        let dy = match relu_mask {
            Some(mask) => {
                let mut masked = with_f32(&dy, <[f32]>::to_vec).expect(f32_only);
                mask_in_place(&mut masked, &mask);
                flex_tensor(masked, [g.batch, g.c_out, g.output[0], g.output[1]])
            }
            None => dy,
        };
        with_f32(&dy, |dy| {
            if let Some(node) = node_x {
                let w: FlexTensor = cp.retrieve_node_output(w_id);
                let dx = with_f32(&w, |w| input_grad(&g, w, dy)).expect(f32_only);
                let shape = [g.batch, g.c_in, g.input[0], g.input[1]];
                grads.register::<Flex>(node.id, flex_tensor(dx, shape));
            }
            if let Some(node) = node_w {
                let x: FlexTensor = cp.retrieve_node_output(x_id);
                let dw = with_f32(&x, |x| weight_grad(&g, x, dy)).expect(f32_only);
                grads.register::<Flex>(node.id, flex_tensor(dw, w_shape));
            }
            if let Some(node) = node_b {
                grads.register::<Flex>(node.id, flex_tensor(bias_grad(&g, dy), [b_len]));
            }
        })
        .expect(f32_only);
    }
}

/// The fast forward of one convolution with geometry `g` on flex (training or inference), or
/// `None` when the tensors live elsewhere (then the caller runs burn's own).
///
/// `x`: `[batch, c_in, h, w]`, `weight`: `[c_out, c_in, kh, kw]`, `bias`: `[c_out]` ->
/// `[batch, c_out, ho, wo]`.
fn fast(
    g: &ConvGeometry,
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    relu: bool,
) -> Option<Tensor<4>> {
    let out_shape = [g.batch, g.c_out, g.output[0], g.output[1]];
    // Inference on flex.
    if let (Ok(xp), Ok(wp)) = (
        x.clone().try_into_primitive::<Flex>(),
        weight.clone().try_into_primitive::<Flex>(),
    ) {
        let bp = match bias {
            Some(b) => Some(b.try_into_primitive::<Flex>().ok()?),
            None => None,
        };
        let b = match &bp {
            Some(b) => Some(with_f32(b, <[f32]>::to_vec)?),
            None => None,
        };
        let mut y = with_f32(&xp, |x| with_f32(&wp, |w| forward(g, x, w, b.as_deref())))??;
        if relu {
            relu_in_place(&mut y);
        }
        return Some(Tensor::from_primitive::<Flex>(flex_tensor(y, out_shape)));
    }
    // Training on flex + autodiff.
    let w_shape: [usize; 4] = [g.c_out, g.c_in, g.kernel[0], g.kernel[1]];
    // A convolution without a bias gets an untracked zero one (no gradient flows to it).
    let bias = bias.unwrap_or_else(|| Tensor::zeros([g.c_out], &weight.device()));
    let xa = x.try_into_primitive::<Ad>().ok()?;
    let wa = weight.try_into_primitive::<Ad>().ok()?;
    let ba = bias.try_into_primitive::<Ad>().ok()?;
    let y = {
        let b = with_f32(ba.primitive(), <[f32]>::to_vec)?;
        with_f32(xa.primitive(), |x| {
            with_f32(wa.primitive(), |w| forward(g, x, w, Some(&b)))
        })??
    };
    let mut y = y;
    let mask = relu.then(|| Arc::new(relu_in_place_with_mask(&mut y)));
    let y = flex_tensor(y, out_shape);
    let out = match FastConv2dBackward
        .prepare::<NoCheckpointing>([xa.node(), wa.node(), ba.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let x_id = prep.checkpoint(&xa);
            let w_id = prep.checkpoint(&wa);
            let state = BackwardState {
                x: x_id,
                weight: w_id,
                geometry: *g,
                weight_shape: w_shape,
                bias_len: g.c_out,
                relu_mask: mask,
            };
            prep.finish(state, y)
        }
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

/// (before, after) padding of axis `axis` (0 rows, 1 columns), as `Conv2d::forward` computes
/// it: `Same` pads an even kernel one more after than before (PyTorch's `padding='same'`).
fn padding_pair(
    padding: &PaddingConfig2d,
    axis: usize,
    size: usize,
    kernel: usize,
    stride: usize,
) -> (usize, usize) {
    match *padding {
        PaddingConfig2d::Valid => (0, 0),
        PaddingConfig2d::Same => {
            let out = size.div_ceil(stride);
            let total = if out > 0 {
                ((out - 1) * stride + kernel).saturating_sub(size)
            } else {
                0
            };
            (total / 2, total - total / 2)
        }
        PaddingConfig2d::Explicit(top, left, bottom, right) => {
            if axis == 0 {
                (top, bottom)
            } else {
                (left, right)
            }
        }
    }
}

/// `conv` applied to `x`: the fast path ([`try_fast`]) where it applies, else burn's `Conv2d::forward`.
pub fn apply(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match try_fast(conv, x.clone()) {
        Some(y) => y,
        None => conv.forward(x),
    }
}

/// `relu(conv(x))`: the fast path with the ReLU fused into the convolution's output pass
/// (and its mask into the backward pass) where it applies, else burn's convolution and ReLU.
pub fn apply_relu(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match try_fast_fused(conv, x.clone(), true) {
        Some(y) => y,
        None => burn::tensor::activation::relu(conv.forward(x)),
    }
}

/// `conv` applied to `x` the fast way, or `None` where it does not apply (another device,
/// stride or dilation other than 1, groups, a dtype other than f32).
pub fn try_fast(conv: &Conv2d, x: Tensor<4>) -> Option<Tensor<4>> {
    try_fast_fused(conv, x, false)
}

/// [`try_fast`], followed by a fused ReLU where `relu`.
pub fn try_fast_fused(conv: &Conv2d, x: Tensor<4>, relu: bool) -> Option<Tensor<4>> {
    let [_, _, h, w] = x.dims();
    let padding = [
        padding_pair(&conv.padding, 0, h, conv.kernel_size[0], conv.stride[0]),
        padding_pair(&conv.padding, 1, w, conv.kernel_size[1], conv.stride[1]),
    ];
    let bias = conv.bias.as_ref().map(Param::val);
    if conv.stride != [1, 1] && conv.dilation == [1, 1] && conv.groups == 1 {
        return strided(x, conv.weight.val(), bias, conv.stride, padding, relu);
    }
    let options = ConvOptions::new_with_padding(conv.stride, padding, conv.dilation, conv.groups);
    let g = fast_geometry(&options, x.dims(), conv.weight.dims())?;
    fast(&g, x, conv.weight.val(), bias, relu)
}

/// A stride-`s` convolution as the stride-1 one it equals after a space-to-depth
/// rearrangement (the `fast` preset's first layer): the padded input's `s x s` blocks become
/// channels, `[b, c, hp, wp]` -> `[b, c*sh*sw, hp/sh, wp/sw]`, and the kernel, zero-padded to
/// `[c_out, c, ah*sh, aw*sw]` (`ah = ceil(kh/sh)`), the `[c_out, c*sh*sw, ah, aw]` kernel
/// that reads them: `y[oy] = Σ_{a,d} x[(oy+a)*s + d] · w[a*s + d]`. The same multiply-adds on
/// the stride-1 kernels; the rearrangements are burn's tensor ops, so the gradients reach the
/// input and the original `[c_out, c, kh, kw]` weight through them. `padding`: (before, after)
/// of rows and columns, as [`padding_pair`] gives them; `None` where the tensors are not flex
/// (the caller runs burn's own).
fn strided(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    [sh, sw]: [usize; 2],
    [(top, bottom), (left, right)]: [(usize, usize); 2],
    relu: bool,
) -> Option<Tensor<4>> {
    let [b, c, h, w] = x.dims();
    let [c_out, _, kh, kw] = weight.dims();
    let out = |size: usize, before: usize, after: usize, k: usize, s: usize| {
        (size + before + after).checked_sub(k).map(|n| n / s + 1)
    };
    let (ho, wo) = (out(h, top, bottom, kh, sh)?, out(w, left, right, kw, sw)?);
    let (ah, aw) = (kh.div_ceil(sh), kw.div_ceil(sw));
    // The padded input the outputs read, rows 0..hp: beyond them no output reaches.
    let (hp, wp) = ((ho + ah - 1) * sh, (wo + aw - 1) * sw);
    let (rows, cols) = (hp.checked_sub(top)?.min(h), wp.checked_sub(left)?.min(w));
    let x = if (rows, cols) == (h, w) {
        x
    } else {
        x.slice([0..b, 0..c, 0..rows, 0..cols])
    };
    let x = x.pad(
        [(top, hp - top - rows), (left, wp - left - cols)],
        burn::tensor::ops::PadMode::Constant(0.0),
    );
    let z = x
        .reshape([b, c, hp / sh, sh, wp / sw, sw])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([b, c * sh * sw, hp / sh, wp / sw]);
    let weight = weight
        .pad(
            [(0, ah * sh - kh), (0, aw * sw - kw)],
            burn::tensor::ops::PadMode::Constant(0.0),
        )
        .reshape([c_out, c, ah, sh, aw, sw])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([c_out, c * sh * sw, ah, aw]);
    let g = ConvGeometry {
        batch: b,
        c_in: c * sh * sw,
        c_out,
        kernel: [ah, aw],
        input: [hp / sh, wp / sw],
        pad_begin: [0, 0],
        output: [ho, wo],
    };
    fast(&g, z, weight, bias, relu)
}
