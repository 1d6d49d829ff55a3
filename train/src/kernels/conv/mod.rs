//! A faster 2-D convolution for burn's flex (CPU) backend, forward and backward.
//!
//! Why: burn-flex computes a convolution's weight gradient as a convolution of the input with
//! the output gradient used as a kernel (batch and channels swapped), and its input gradient as
//! a transposed convolution. For the paper's network at 64x64 that made the two full-resolution
//! layers ~85 % of a training step (see `examples/layer_profile.rs`). Here all three passes are
//! one im2col per image and one GEMM each (matrixmultiply's, about twice the FLOP/s of the
//! `gemm` crate burn-flex uses on these shapes here):
//!
//! ```text
//! col[b]  = im2col(x[b])              [c_in*kh*kw, ho*wo]
//! y[b]    = W · col[b] + bias         W: [c_out, c_in*kh*kw]   y[b]: [c_out, ho*wo]
//! dW      = Σ_b dy[b] · col[b]ᵀ       (col recomputed, not stored: bounded memory)
//! dbias   = Σ_b Σ_p dy[b, :, p]
//! dx      = the correlation of dy with the flipped, transposed kernel (a forward pass again)
//! ```
//!
//! im2col runs in tiles of output rows (~1 MiB, still in L2 when the GEMM reads them), images
//! are split across rayon's threads with one scratch buffer per thread, and the weight gradient
//! sums per-group partials in a fixed order, so results do not depend on the thread count. On
//! the direct kernels' instruction sets the forward pass and the input gradient run the direct
//! kernels where a row suits them ([`Algorithm::forward`]), and the weight gradient runs our
//! own GEMM microkernel over patches packed once into its panels ([`Algorithm::weight_grad`],
//! `Panels`), where im2col + matrixmultiply write them and repack them. Stride 1, dilation 1,
//! one group and f32 go this way (every layer of the paper's network); a larger stride (the
//! `fast` preset's first layer) goes the same way after a space-to-depth rearrangement that
//! makes it a stride-1 convolution of the same multiply-adds (`autodiff::strided`); anything
//! else, and every non-flex device (wgpu, cuda), uses burn's own `conv2d`, so results
//! never depend on which path ran beyond float rounding (tests compare the two).
//!
//! Rooms: the geometry and slice math (`geometry`: im2col, col2im, tiles), the three passes
//! here (forward, weight and bias gradients, input gradient, each on an [`Algorithm`]), and the
//! burn integration (`autodiff`: the fast forward on flex, its backward node, [`apply`] and
//! friends); the fused ReLU is `kernels::relu`.

use std::ops::Range;

use rayon::prelude::*;

use super::direct::{self, Isa};
use super::gemm::{View, matmul};

mod autodiff;
mod geometry;

pub use autodiff::{apply, apply_relu, try_fast, try_fast_fused};
pub use geometry::{ConvGeometry, im2col};
pub(crate) use geometry::{Panels, col2im, im2col_pixel_major};
use geometry::{per_image, tile_rows, transpose};

/// How a convolution pass runs: im2col + matrixmultiply's GEMM, or the direct kernels on one
/// instruction set ([`direct`]). (Named for what it chooses; `std::path::Path` is another thing.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algorithm {
    /// im2col (in L2-sized tiles) and one GEMM per tile.
    Gemm,
    /// The direct kernels on this instruction set.
    Direct(Isa),
}

impl Algorithm {
    /// The path the forward pass (and the input gradient, itself a forward pass) takes for `g`
    /// with the kernels `isa`: direct where the direct kernels take its output rows' width
    /// ([`direct::takes_width`]) and are preferred on `isa`
    /// ([`direct::preferred`]: AVX-512, AVX2 on a CPU without AVX-512, or any instruction set
    /// `PHASEBENCH_KERNELS` names), else the GEMM. Measured per layer by
    /// `examples/conv_kernels.rs` (64x64 input, four runs): on AVX-512, at 64 pixels direct was
    /// 1.05-1.8x the GEMM; at 32, 1.25-1.9x for the input gradient and 0.8-1.2x for the forward
    /// pass; at 16, 0.6-0.9x (idle lanes). On AVX2 without AVX-512, 1.0-1.3x at 64, 32 and 16.
    pub fn forward(g: &ConvGeometry, isa: Isa) -> Self {
        if direct::takes_width(isa, g.output[1]) && direct::preferred(isa) {
            Self::Direct(isa)
        } else {
            Self::Gemm
        }
    }

    /// The path the weight gradient takes with the kernels `isa`: the panels and our
    /// microkernel ([`direct::weight_grad_preferred`]: AVX2 on a CPU without AVX-512, or any
    /// instruction set `PHASEBENCH_KERNELS` names), else im2col + matrixmultiply. Measured by
    /// `examples/conv_kernels.rs` (AMD EPYC, AVX2, two threads, batch 48; GEMM time over the
    /// panels' time): the six layers' weight gradients together 1.13-1.34x at 64 px (median
    /// 1.28 of five rounds) and 1.01 / 1.26x at 96 px (two rounds); per layer at 64 px
    /// (medians) 1.36x on the first (10x10, 3 channels), 1.24 / 1.22 / 1.23x on the 64-, 32- and
    /// 16-pixel ones, 0.95x on the 8-pixel and 1.14x on the 4-pixel one (rounds 0.66-1.45x: this
    /// machine's noise); at 96 px the 12- and 6-pixel ones 0.95-1.16x. One rule for every
    /// layer: the narrow layers are ~10 % of the weight gradient's time, where no path wins
    /// beyond the noise.
    pub fn weight_grad(isa: Isa) -> Self {
        if direct::weight_grad_preferred(isa) {
            Self::Direct(isa)
        } else {
            Self::Gemm
        }
    }
}

/// Forward: `x` `[b, c_in, h, w]`, `weight` `[c_out, c_in, kh, kw]`, `bias` `[c_out]` ->
/// `[b, c_out, ho, wo]`, on the path [`Algorithm::forward`] picks for this CPU.
pub fn forward(g: &ConvGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_on(Algorithm::forward(g, Isa::current()), g, x, weight, bias)
}

/// [`forward`] on a given path.
pub fn forward_on(
    algorithm: Algorithm,
    g: &ConvGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    match algorithm {
        Algorithm::Gemm => forward_gemm(g, x, weight, bias),
        Algorithm::Direct(isa) => forward_direct(isa, g, x, weight, bias),
    }
}

fn forward_direct(
    isa: Isa,
    g: &ConvGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let s = *g;
    let nr = direct::forward_block(isa);
    let packed = direct::pack_weights(&s, weight, nr);
    let mut out = vec![0.0f32; g.batch * g.output_len()];
    // Images across threads, and within an image its blocks of output channels, so that one
    // image (a closed-loop step's batch of 1) also runs on every thread.
    per_image(&mut out, g.output_len(), s.padded_len(), |xp, (b, y)| {
        direct::pad_image(&s, &x[b * g.input_len()..(b + 1) * g.input_len()], xp);
        let xp = &*xp;
        y.par_chunks_mut(nr * g.pixels())
            .enumerate()
            .for_each(|(block, y)| direct::forward_image(isa, &s, xp, &packed, bias, block, y));
    });
    out
}

fn forward_gemm(g: &ConvGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_gemm_split(
        g,
        x,
        weight,
        bias,
        row_parts(g.batch, rayon::current_num_threads()),
    )
}

/// Parts each image's output rows are split into on the GEMM forward: one when there are at
/// least as many images as threads (images go across the threads), else enough that every
/// thread gets a share of each image, so that a batch of one (a closed-loop step, a single
/// robot's query) runs on every core. Split by rows, each part packs only its own patches; a
/// split by output channels, tried first, made every thread pack the whole im2col and cut the
/// batch-1 latency by 7 % at 64 px where the rows' split cuts it by about 40 % (AVX2, two
/// threads; `docs/performance.md`). The split changes no
/// value: each output element is the same dot product in the same order whichever part
/// computes it (test `the_gemm_forward_does_not_depend_on_the_row_split`).
fn row_parts(batch: usize, threads: usize) -> usize {
    if batch >= threads {
        1
    } else {
        threads.div_ceil(batch.max(1))
    }
}

/// The GEMM forward with each image's output rows in `parts` parts (see [`row_parts`]).
fn forward_gemm_split(
    g: &ConvGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    parts: usize,
) -> Vec<f32> {
    let (kk, p, [ho, wo]) = (g.patch(), g.pixels(), g.output);
    let w = View::rows(weight, g.c_out, kk).t();
    let tile = tile_rows(g);
    let mut out = vec![0.0f32; g.batch * g.output_len()];
    let image = |b: usize| &x[b * g.input_len()..(b + 1) * g.input_len()];
    let parts = parts.clamp(1, ho.max(1));
    if parts == 1 {
        per_image(&mut out, g.output_len(), kk * tile * wo, |col, (b, y)| {
            fill_bias(y, p, bias);
            gemm_rows(g, image(b), w, bias.is_some(), 0..ho, col, y);
        });
        return out;
    }
    // Each (image, part) computes its rows into a buffer of its own, `[c_out, rows * wo]`,
    // copied into place after (the parts' pixels interleave within each channel's row).
    let per_part = ho.div_ceil(parts);
    let jobs: Vec<(usize, Range<usize>)> = (0..g.batch)
        .flat_map(|b| {
            (0..ho)
                .step_by(per_part)
                .map(move |r| (b, r..(r + per_part).min(ho)))
        })
        .collect();
    let computed: Vec<Vec<f32>> = jobs
        .par_iter()
        .map(|(b, rows)| {
            let mut y = vec![0.0f32; g.c_out * rows.len() * wo];
            fill_bias(&mut y, rows.len() * wo, bias);
            let mut col = vec![0.0f32; kk * tile.min(rows.len()) * wo];
            gemm_rows(
                g,
                image(*b),
                w,
                bias.is_some(),
                rows.clone(),
                &mut col,
                &mut y,
            );
            y
        })
        .collect();
    for ((b, rows), y) in jobs.iter().zip(&computed) {
        let n = rows.len() * wo;
        for (co, src) in y.chunks(n).enumerate() {
            out[b * g.output_len() + co * p + rows.start * wo..][..n].copy_from_slice(src);
        }
    }
    out
}

/// Each channel's row of `y` (`[c_out, row]`) set to its bias.
fn fill_bias(y: &mut [f32], row: usize, bias: Option<&[f32]>) {
    if let Some(bias) = bias {
        for (r, &v) in y.chunks_mut(row).zip(bias) {
            r.fill(v);
        }
    }
}

/// Output rows `rows` of one image `xb` into `y` `[c_out, rows.len() * wo]` (added to what is
/// there when `accumulate`), in im2col tiles of [`tile_rows`] rows through `col`.
fn gemm_rows(
    g: &ConvGeometry,
    xb: &[f32],
    w: View<'_>,
    accumulate: bool,
    rows: Range<usize>,
    col: &mut [f32],
    y: &mut [f32],
) {
    let (kk, wo, tile_len) = (g.patch(), g.output[1], tile_rows(g));
    let stride = rows.len() * wo;
    for oy in rows.clone().step_by(tile_len) {
        let tile = oy..(oy + tile_len).min(rows.end);
        let tp = tile.len() * wo;
        im2col(g, xb, tile, col);
        // y[b]ᵀ [p, c_out] = col[b]ᵀ [p, K] · Wᵀ [K, c_out]: of the layouts tried this is the
        // one matrixmultiply runs fastest (m = pixels is the long side; see
        // examples/conv_kernels.rs). This tile's pixels: row stride 1, column stride `stride`.
        let lhs = View::rows(&col[..kk * tp], kk, tp).t();
        matmul(
            &mut y[(oy - rows.start) * wo..],
            (1, stride),
            accumulate,
            lhs,
            w,
        );
    }
}

/// Images per partial weight gradient. One partial per group of GROUP images, summed in order
/// at the end: the grouping is fixed, so the result does not depend on the thread count or
/// scheduling (byte-identical runs on any machine with the same kernels).
const GROUP: usize = 4;

/// Weight gradient `[c_out, c_in, kh, kw]` from `x` `[b, c_in, h, w]` and the output gradient
/// `dy` `[b, c_out, ho, wo]`, on the path [`Algorithm::weight_grad`] picks for this CPU.
pub fn weight_grad(g: &ConvGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    weight_grad_on(Algorithm::weight_grad(Isa::current()), g, x, dy)
}

/// [`weight_grad`] on a given path: im2col + matrixmultiply, or the patches written once in
/// the packed panels our own microkernel reads (`direct::weight_grad_image`). Either way
/// groups of 4 images (`GROUP`) sum into one partial each and the partials are summed in group
/// order, so the result does not depend on the thread count.
pub fn weight_grad_on(algorithm: Algorithm, g: &ConvGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let partials: Vec<Vec<f32>> = (0..g.batch.div_ceil(GROUP))
        .into_par_iter()
        .map(|group| {
            let images = group * GROUP..((group + 1) * GROUP).min(g.batch);
            match algorithm {
                Algorithm::Gemm => weight_grad_gemm(g, x, dy, images),
                Algorithm::Direct(isa) => weight_grad_panels(isa, g, x, dy, images),
            }
        })
        .collect();
    // Sum the partials and permute the taps' (row, column, channel) order back to the
    // weights' [c_out, c_in, kh, kw]; the GEMM's partials are [c_out, kh*kw*c_in], the panels'
    // [panels, c_out, PANEL].
    let [kh, kw] = g.kernel;
    let (kk, layout) = (g.patch(), Panels::new(g));
    let mut dw = vec![0.0f32; g.c_out * kk];
    for co in 0..g.c_out {
        for i in 0..kh {
            for j in 0..kw {
                for c in 0..g.c_in {
                    let src = match algorithm {
                        Algorithm::Gemm => co * kk + (i * kw + j) * g.c_in + c,
                        Algorithm::Direct(_) => layout.partial_index(g, co, i, j, c),
                    };
                    dw[co * kk + (c * kh + i) * kw + j] = partials.iter().map(|d| d[src]).sum();
                }
            }
        }
    }
    dw
}

/// One group's partial on the GEMM: `[c_out, kh*kw*c_in]`.
fn weight_grad_gemm(g: &ConvGeometry, x: &[f32], dy: &[f32], images: Range<usize>) -> Vec<f32> {
    let (kk, p) = (g.patch(), g.pixels());
    let mut dw = vec![0.0f32; g.c_out * kk];
    let (tile, wo) = (tile_rows(g), g.output[1]);
    let mut col = vec![0.0f32; tile * wo * kk];
    let mut dyt = vec![0.0f32; p * g.c_out];
    let mut xt = vec![0.0f32; g.input_len()];
    let hw = g.input[0] * g.input[1];
    for b in images {
        // dW' [c_out, K'] += dy[b] [c_out, p] · col[b]ᵀ [p, K'], both operands laid out
        // pixel-major (the layout matrixmultiply runs ~3x faster than the channel-major one
        // here); K' is (row, column, channel), permuted back by the caller.
        let xb = &x[b * g.input_len()..(b + 1) * g.input_len()];
        transpose(xb, g.c_in, hw, &mut xt);
        let dyb = &dy[b * g.output_len()..(b + 1) * g.output_len()];
        transpose(dyb, g.c_out, p, &mut dyt);
        for oy in (0..g.output[0]).step_by(tile) {
            let rows = oy..(oy + tile).min(g.output[0]);
            let (p0, tp) = (oy * wo, rows.len() * wo);
            im2col_pixel_major(g, &xt, rows, &mut col);
            matmul(
                &mut dw,
                (kk, 1),
                true,
                View::rows(&dyt[p0 * g.c_out..(p0 + tp) * g.c_out], tp, g.c_out).t(),
                View::rows(&col[..tp * kk], tp, kk),
            );
        }
    }
    dw
}

/// Floats of packed patches per block of pixels on the panel path: 256 KiB, so that a block
/// stays in L2 while every output channel's register blocks read it (and one panel of it in
/// L1 across the channel blocks).
const PANEL_BLOCK_FLOATS: usize = 1 << 16;

/// One group's partial on the panels: `[panels, c_out, PANEL]` ([`Panels`]). Per image the
/// input is padded channels-last once, then per block of pixels the patches are written
/// straight into the microkernel's layout ([`Panels::pack`], one pass where im2col + GEMM make
/// two) and multiplied by the output gradient as it is stored (channel-major: the microkernel
/// broadcasts from each channel's row, so `dy` is not transposed either).
fn weight_grad_panels(
    isa: Isa,
    g: &ConvGeometry,
    x: &[f32],
    dy: &[f32],
    images: Range<usize>,
) -> Vec<f32> {
    let p = g.pixels();
    let layout = Panels::new(g);
    let count = layout.count;
    let block = (PANEL_BLOCK_FLOATS / (count * direct::PANEL)).clamp(1, p.max(1));
    let mut dw = vec![0.0f32; count * g.c_out * direct::PANEL];
    let mut panels = vec![0.0f32; count * block * direct::PANEL];
    let mut xp = vec![0.0f32; layout.padded_len(g)];
    for b in images {
        layout.pad(g, &x[b * g.input_len()..][..g.input_len()], &mut xp);
        let dyb = &dy[b * g.output_len()..][..g.output_len()];
        for q0 in (0..p).step_by(block) {
            let n = block.min(p - q0);
            let panels = &mut panels[..count * n * direct::PANEL];
            layout.pack(g, &xp, q0..q0 + n, panels);
            direct::weight_grad_image(
                isa,
                direct::WeightGradArgs {
                    c_out: g.c_out,
                    pixels: n,
                    dy: &dyb[q0..],
                    dy_stride: p,
                    panels,
                    dw: &mut dw,
                },
            );
        }
    }
    dw
}

/// Bias gradient `[c_out]`: `dy` `[b, c_out, ho, wo]` summed over images and pixels, each
/// channel in f64 and in a fixed order (channels split across threads).
#[expect(
    clippy::cast_possible_truncation,
    reason = "summed in f64 for a thread-count independent, accurate sum; the gradient is f32"
)]
pub(crate) fn bias_grad(g: &ConvGeometry, dy: &[f32]) -> Vec<f32> {
    let p = g.pixels();
    (0..g.c_out)
        .into_par_iter()
        .map(|co| {
            let mut acc = 0.0f64;
            for b in 0..g.batch {
                let row = &dy[b * g.output_len() + co * p..][..p];
                acc += row.iter().map(|&v| f64::from(v)).sum::<f64>();
            }
            acc as f32
        })
        .collect()
}

/// Input gradient `[b, c_in, h, w]` from `weight` `[c_out, c_in, kh, kw]` and `dy`, on the
/// path [`input_grad_algorithm`] picks for this CPU.
///
/// The correlation of `dy` with the flipped, transposed kernel
/// (`W'[c, co, i, j] = W[co, c, kh-1-i, kw-1-j]`, padding `kh-1-pad` before): a forward
/// convolution, so it runs the same (fast) kernels as [`forward`].
pub fn input_grad(g: &ConvGeometry, weight: &[f32], dy: &[f32]) -> Vec<f32> {
    input_grad_on(input_grad_algorithm(g, Isa::current()), g, weight, dy)
}

/// The geometry of the forward convolution [`input_grad`] runs.
fn back_geometry(g: &ConvGeometry) -> ConvGeometry {
    let [kh, kw] = g.kernel;
    ConvGeometry {
        batch: g.batch,
        c_in: g.c_out,
        c_out: g.c_in,
        kernel: g.kernel,
        input: g.output,
        pad_begin: [kh - 1 - g.pad_begin[0], kw - 1 - g.pad_begin[1]],
        output: g.input,
    }
}

/// The path the input gradient takes with the kernels `isa`: for fewer than 8 input channels
/// the GEMM with col2im (the correlation would have c_in output channels: the first layer's
/// 3), else the forward path of the correlation.
pub fn input_grad_algorithm(g: &ConvGeometry, isa: Isa) -> Algorithm {
    if g.c_in < 8 {
        Algorithm::Gemm
    } else {
        Algorithm::forward(&back_geometry(g), isa)
    }
}

/// [`input_grad`] on a given path.
pub fn input_grad_on(
    algorithm: Algorithm,
    g: &ConvGeometry,
    weight: &[f32],
    dy: &[f32],
) -> Vec<f32> {
    if g.c_in < 8 && algorithm == Algorithm::Gemm {
        // The correlation below would be a GEMM with c_in columns: slow when that is a few
        // (the first layer's 3). Scatter Wᵀ · dy back with col2im instead.
        return input_grad_col2im(g, weight, dy);
    }
    let [kh, kw] = g.kernel;
    let mut flipped = vec![0.0f32; weight.len()];
    for co in 0..g.c_out {
        for c in 0..g.c_in {
            for i in 0..kh {
                for j in 0..kw {
                    flipped[((c * g.c_out + co) * kh + (kh - 1 - i)) * kw + (kw - 1 - j)] =
                        weight[((co * g.c_in + c) * kh + i) * kw + j];
                }
            }
        }
    }
    let back = back_geometry(g);
    forward_on(algorithm, &back, dy, &flipped, None)
}

/// [`input_grad`] as `col2im(Wᵀ · dy[b])` per image.
fn input_grad_col2im(g: &ConvGeometry, weight: &[f32], dy: &[f32]) -> Vec<f32> {
    let (kk, p) = (g.patch(), g.pixels());
    let mut dx = vec![0.0f32; g.batch * g.input_len()];
    let w = View::rows(weight, g.c_out, kk);
    per_image(&mut dx, g.input_len(), kk * p, |dcol, (b, dxb)| {
        // dcol[b]ᵀ [p, K] = dy[b]ᵀ [p, c_out] · W [c_out, K]
        let dyb = View::rows(
            &dy[b * g.output_len()..(b + 1) * g.output_len()],
            g.c_out,
            p,
        );
        matmul(dcol, (1, p), false, dyb.t(), w);
        col2im(g, dcol, dxb);
    });
    dx
}

#[cfg(test)]
mod tests {
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Device, Distribution, Tensor};

    use super::autodiff::fast_geometry;
    use super::*;

    /// Largest |a - b| relative to the largest |b|.
    fn rel_err(a: &Tensor<4>, b: &Tensor<4>) -> f32 {
        let a = a.to_data().try_to_vec::<f32>().unwrap();
        let b = b.to_data().try_to_vec::<f32>().unwrap();
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        a.iter()
            .zip(&b)
            .fold(0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    fn rel_err_n<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        let n = a.shape().num_elements();
        rel_err(&a.reshape([1, 1, 1, n]), &b.reshape([1, 1, 1, n]))
    }

    /// Forward and all three gradients of `conv::apply` against burn's own `Conv2d::forward`,
    /// for a convolution with `stride`.
    #[expect(
        clippy::too_many_arguments,
        reason = "a test case's shape, spelled out"
    )]
    fn check(
        batch: usize,
        c_in: usize,
        c_out: usize,
        k: usize,
        hw: [usize; 2],
        pad: &PaddingConfig2d,
        bias: bool,
        stride: usize,
    ) {
        let device = Device::flex().autodiff();
        let conv = Conv2dConfig::new([c_in, c_out], [k, k])
            .with_padding(pad.clone())
            .with_stride([stride, stride])
            .with_bias(bias)
            .init(&device);
        let x = Tensor::<4>::random(
            [batch, c_in, hw[0], hw[1]],
            Distribution::Normal(0.0, 1.0),
            &device,
        )
        .require_grad();
        let ours = try_fast(&conv, x.clone()).expect("the fast path applies");
        let theirs = conv.forward(x.clone());
        assert_eq!(ours.dims(), theirs.dims(), "{pad:?} k{k}");
        // The fused ReLU, forward and backward, against burn's relu after burn's convolution.
        let fused = try_fast_fused(&conv, x.clone(), true).expect("the fast path applies");
        let reference = burn::tensor::activation::relu(conv.forward(x.clone()));
        assert!(rel_err(&fused, &reference) < 1e-5, "relu forward k{k}");
        let r = Tensor::<4>::random(reference.dims(), Distribution::Normal(0.0, 1.0), &device);
        // The reference gradient goes through our ReLU mask: where a pre-activation is within
        // rounding of 0, the two convolutions may put it on either side, and one flipped mask
        // element moves the input gradient by ~3 % (a flaky failure in CI, issue #14). The
        // mask's values are checked by the forward comparison above.
        let mask = fused.clone().greater_elem(0.0).float().detach();
        let g_fused = (fused * r.clone()).sum().backward();
        let g_ref = (conv.forward(x.clone()) * (r * mask)).sum().backward();
        let e = rel_err(&x.grad(&g_fused).unwrap(), &x.grad(&g_ref).unwrap());
        assert!(e < 1e-5, "relu input grad k{k} {pad:?}: {e}");
        let w = conv.weight.val();
        let e = rel_err(&w.grad(&g_fused).unwrap(), &w.grad(&g_ref).unwrap());
        assert!(e < 1e-5, "relu weight grad k{k} {pad:?}: {e}");
        let e = rel_err(&ours, &theirs);
        assert!(e < 1e-5, "forward k{k} {pad:?}: {e}");
        // A loss that weights every output differently.
        let r = Tensor::<4>::random(theirs.dims(), Distribution::Normal(0.0, 1.0), &device);
        let g_ours = (ours * r.clone()).sum().backward();
        let g_theirs = (theirs * r).sum().backward();
        let e = rel_err(&x.grad(&g_ours).unwrap(), &x.grad(&g_theirs).unwrap());
        assert!(e < 1e-5, "input grad k{k} {pad:?}: {e}");
        let w = conv.weight.val();
        let e = rel_err(&w.grad(&g_ours).unwrap(), &w.grad(&g_theirs).unwrap());
        assert!(e < 1e-5, "weight grad k{k} {pad:?}: {e}");
        if let Some(b) = &conv.bias {
            let b = b.val();
            let e = rel_err_n(b.grad(&g_ours).unwrap(), b.grad(&g_theirs).unwrap());
            assert!(e < 1e-5, "bias grad k{k} {pad:?}: {e}");
        }
    }

    #[test]
    fn matches_burn_conv2d_forward_and_backward() {
        // The paper's layers: 10x10 'same' (pads 4 before, 5 after) and 3x3 'same'.
        check(3, 3, 4, 10, [12, 12], &PaddingConfig2d::Same, true, 1);
        check(3, 5, 6, 3, [8, 8], &PaddingConfig2d::Same, true, 1);
        // Big patches: 2 output rows per im2col tile, 20 tiles (and an odd last one below).
        check(1, 40, 2, 9, [40, 40], &PaddingConfig2d::Same, true, 1);
        check(5, 40, 3, 9, [39, 41], &PaddingConfig2d::Same, true, 1);
        // One image, no bias.
        check(1, 2, 3, 3, [7, 9], &PaddingConfig2d::Same, false, 1);
        // Valid, explicit asymmetric padding, a non-square image.
        check(2, 2, 3, 3, [6, 5], &PaddingConfig2d::Valid, true, 1);
        check(
            2,
            3,
            2,
            4,
            [5, 7],
            &PaddingConfig2d::Explicit(0, 2, 3, 1),
            true,
            1,
        );
        // A kernel wider than the padded image leaves some columns with nothing to read.
        check(
            2,
            1,
            2,
            5,
            [3, 3],
            &PaddingConfig2d::Explicit(2, 2, 2, 2),
            true,
            1,
        );
    }

    #[test]
    fn a_strided_convolution_matches_burn_through_space_to_depth() {
        // The fast preset's first layer: 10x10, stride 2, 'same' (4 rows before and after).
        check(2, 3, 4, 10, [24, 24], &PaddingConfig2d::Same, true, 2);
        // An odd kernel on an odd image (the last row and column beyond every output's reach
        // are cropped), stride 3 without padding and bias, explicit asymmetric padding.
        check(2, 2, 3, 3, [9, 11], &PaddingConfig2d::Same, true, 2);
        check(1, 2, 3, 5, [13, 10], &PaddingConfig2d::Valid, false, 3);
        check(
            2,
            3,
            2,
            4,
            [11, 9],
            &PaddingConfig2d::Explicit(1, 2, 0, 3),
            true,
            2,
        );
    }

    /// Largest |a - b| relative to the largest |b|, on raw buffers.
    fn rel_err_raw(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs())) / scale
    }

    /// Deterministic values in [-1, 1).
    #[expect(
        clippy::cast_precision_loss,
        reason = "a 24-bit integer, exact as a float"
    )]
    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 40) as f32) / (1u64 << 23) as f32 - 1.0
            })
            .collect()
    }

    #[test]
    fn every_kernel_path_matches_the_gemm_path() {
        // (batch, c_in, c_out, kernel, input, padding (top, bottom), (left, right)).
        let cases = [
            // The paper's first two layers at 32x32, and a 3x3 layer with odd channel counts.
            (3, 3, 32, 10, [32, 32], (4, 5), (4, 5)),
            (5, 32, 32, 3, [32, 32], (1, 1), (1, 1)),
            (2, 7, 13, 3, [16, 48], (1, 1), (1, 1)),
            // Rows that are not a whole number of vectors (17, 20 and 33 pixels).
            (2, 4, 9, 3, [5, 17], (1, 1), (1, 1)),
            (1, 3, 6, 10, [12, 20], (4, 5), (4, 5)),
            (2, 8, 8, 5, [9, 33], (0, 3), (2, 1)),
            // Valid padding, a kernel taller than wide.
            (2, 9, 10, 3, [8, 34], (0, 0), (0, 0)),
            // 16 pixels wide: one AVX2 register block, the narrowest row it takes.
            (3, 16, 12, 3, [8, 16], (1, 1), (1, 1)),
            // The paper's last layers at 32 px input (4x4 and 2x2, 64 and 128 channels): fewer
            // pixels than a weight-gradient block, every channel block full, none partial.
            (5, 64, 128, 3, [4, 4], (1, 1), (1, 1)),
            (9, 128, 128, 3, [2, 2], (1, 1), (1, 1)),
        ];
        let paths = Isa::all_supported();
        assert!(
            paths.contains(&Isa::Portable),
            "the portable kernels run everywhere"
        );
        for (batch, c_in, c_out, k, input, (top, bottom), (left, right)) in cases {
            let options =
                ConvOptions::new_with_padding([1, 1], [(top, bottom), (left, right)], [1, 1], 1);
            let g = fast_geometry(
                &options,
                [batch, c_in, input[0], input[1]],
                [c_out, c_in, k, k],
            )
            .expect("stride-1 geometry");
            let x = values(batch * g.input_len(), 1);
            let w = values(c_out * g.patch(), 2);
            let bias = values(c_out, 3);
            let dy = values(batch * g.output_len(), 4);
            let y_ref = forward_on(Algorithm::Gemm, &g, &x, &w, Some(&bias));
            let dx_ref = input_grad_col2im(&g, &w, &dy);
            let dw_ref = weight_grad_on(Algorithm::Gemm, &g, &x, &dy);
            for &isa in &paths {
                let dw = weight_grad_on(Algorithm::Direct(isa), &g, &x, &dy);
                let e = rel_err_raw(&dw, &dw_ref);
                assert!(e < 1e-5, "weight grad {isa} {g:?}: {e}");
                let y = forward_on(Algorithm::Direct(isa), &g, &x, &w, Some(&bias));
                let e = rel_err_raw(&y, &y_ref);
                assert!(e < 1e-5, "forward {isa} {g:?}: {e}");
                if back_geometry(&g).output[1] >= direct::LANES {
                    let dx = input_grad_on(Algorithm::Direct(isa), &g, &w, &dy);
                    let e = rel_err_raw(&dx, &dx_ref);
                    assert!(e < 1e-5, "input grad {isa} {g:?}: {e}");
                }
            }
        }
    }

    #[test]
    fn the_tiled_transpose_is_the_transpose() {
        // Whole 16 x 16 tiles, ragged edges on either side, fewer rows than a tile.
        for (rows, cols) in [(32, 64), (33, 17), (3, 4096), (16, 5), (1, 1), (40, 48)] {
            let src = values(rows * cols, 21);
            let mut dst = vec![f32::NAN; rows * cols];
            transpose(&src, rows, cols, &mut dst);
            for r in 0..rows {
                for c in 0..cols {
                    assert!(
                        dst[c * rows + r].to_bits() == src[r * cols + c].to_bits(),
                        "{rows}x{cols} at {r},{c}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_gemm_forward_does_not_depend_on_the_row_split() {
        // One image of the paper's first layer (the batch-1 query; 24 rows in im2col tiles of
        // 12, so parts end inside tiles), 13 output channels on 9 rows, two images of a 3x3
        // layer.
        let cases = [
            (1, 3, 32, 10, [24, 24], (4, 5)),
            (1, 5, 13, 3, [9, 17], (1, 1)),
            (2, 8, 24, 3, [8, 8], (1, 1)),
        ];
        for (batch, c_in, c_out, k, input, pad) in cases {
            let options = ConvOptions::new_with_padding([1, 1], [pad, pad], [1, 1], 1);
            let g = fast_geometry(
                &options,
                [batch, c_in, input[0], input[1]],
                [c_out, c_in, k, k],
            )
            .expect("stride-1 geometry");
            let x = values(batch * g.input_len(), 11);
            let w = values(c_out * g.patch(), 12);
            let bias = values(c_out, 13);
            let whole = forward_gemm_split(&g, &x, &w, Some(&bias), 1);
            let e = rel_err_raw(
                &whole,
                &forward_on(Algorithm::Direct(Isa::Portable), &g, &x, &w, Some(&bias)),
            );
            assert!(e < 1e-5, "{g:?}: against the portable kernels {e}");
            for parts in [2, 3, 5, 100] {
                let split = forward_gemm_split(&g, &x, &w, Some(&bias), parts);
                assert!(split == whole, "{g:?}: {parts} parts");
            }
            let no_bias = forward_gemm_split(&g, &x, &w, None, 1);
            assert!(
                forward_gemm_split(&g, &x, &w, None, 2) == no_bias,
                "{g:?} no bias"
            );
            // What the thread count chooses: one, two and three threads.
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("thread pool");
                let y = pool.install(|| forward_gemm(&g, &x, &w, Some(&bias)));
                assert!(y == whole, "{g:?}: {threads} threads");
            }
        }
        assert_eq!(row_parts(1, 2), 2);
        assert_eq!(row_parts(1, 1), 1);
        assert_eq!(row_parts(2, 3), 2);
        assert_eq!(row_parts(48, 2), 1);
    }

    #[test]
    fn the_direct_kernels_are_the_default_on_avx512_and_on_avx2_without_it() {
        if std::env::var_os("PHASEBENCH_KERNELS").is_some() {
            return; // an explicit choice overrides the defaults tested here
        }
        let options = ConvOptions::new_with_padding([1, 1], [(1, 1), (1, 1)], [1, 1], 1);
        let wide = fast_geometry(&options, [2, 8, 16, 32], [12, 8, 3, 3]).expect("geometry");
        let narrow = fast_geometry(&options, [2, 8, 16, 16], [12, 8, 3, 3]).expect("geometry");
        let thin = fast_geometry(&options, [2, 8, 16, 8], [12, 8, 3, 3]).expect("geometry");
        let odd = fast_geometry(&options, [2, 8, 16, 24], [12, 8, 3, 3]).expect("geometry");
        assert_eq!(
            Algorithm::forward(&wide, Isa::Avx512),
            Algorithm::Direct(Isa::Avx512)
        );
        assert_eq!(
            input_grad_algorithm(&wide, Isa::Avx512),
            Algorithm::Direct(Isa::Avx512)
        );
        // AVX2 competes with matrixmultiply's best kernel: AVX-512's where the CPU has it
        // (the GEMM won there), AVX2's where it does not (the direct kernels won), 16 pixels
        // wide included (one AVX2 register block).
        let avx2 = if Isa::Avx512.supported() {
            Algorithm::Gemm
        } else {
            Algorithm::Direct(Isa::Avx2)
        };
        assert_eq!(Algorithm::forward(&wide, Isa::Avx2), avx2);
        assert_eq!(Algorithm::forward(&narrow, Isa::Avx2), avx2);
        assert_eq!(input_grad_algorithm(&narrow, Isa::Avx2), avx2);
        // The weight gradient's panels: on AVX2 without AVX-512 (measured), not on AVX-512
        // (not yet measured against its GEMM) nor portable.
        assert_eq!(Algorithm::weight_grad(Isa::Avx2), avx2);
        assert_eq!(Algorithm::weight_grad(Isa::Avx512), Algorithm::Gemm);
        assert_eq!(Algorithm::weight_grad(Isa::Portable), Algorithm::Gemm);
        // The portable kernels never beat matrixmultiply's SIMD ones.
        assert_eq!(Algorithm::forward(&wide, Isa::Portable), Algorithm::Gemm);
        // 16 pixels wide: idle lanes on AVX-512, the GEMM; 8 wide: the GEMM everywhere.
        assert_eq!(Algorithm::forward(&narrow, Isa::Avx512), Algorithm::Gemm);
        assert_eq!(Algorithm::forward(&thin, Isa::Avx2), Algorithm::Gemm);
        // 24 wide on AVX2: half of its second block idle, the GEMM; on AVX-512 no block idles
        // at 32 and beyond.
        assert_eq!(Algorithm::forward(&odd, Isa::Avx2), Algorithm::Gemm);
        // The first layer's input gradient (3 channels) scatters with col2im everywhere.
        let first = fast_geometry(&options, [2, 3, 16, 32], [12, 3, 3, 3]).expect("geometry");
        assert_eq!(input_grad_algorithm(&first, Isa::Avx2), Algorithm::Gemm);
    }

    #[test]
    fn direct_kernels_do_not_depend_on_the_thread_count() {
        let options = ConvOptions::new_with_padding([1, 1], [(1, 1), (1, 1)], [1, 1], 1);
        let g = fast_geometry(&options, [9, 8, 16, 32], [12, 8, 3, 3]).expect("geometry");
        let x = values(9 * g.input_len(), 5);
        let w = values(12 * g.patch(), 6);
        let dy = values(9 * g.output_len(), 7);
        for isa in Isa::all_supported() {
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("thread pool");
                pool.install(|| {
                    (
                        forward_on(Algorithm::Direct(isa), &g, &x, &w, None),
                        input_grad_on(Algorithm::Direct(isa), &g, &w, &dy),
                        weight_grad_on(Algorithm::Direct(isa), &g, &x, &dy),
                    )
                })
            };
            assert!(run(1) == run(3), "{isa}: one thread vs three");
        }
    }

    #[test]
    fn inference_device_and_other_geometries() {
        // Plain flex (no autodiff), as `Tcn::valid()` runs.
        let device = Device::flex();
        let conv = Conv2dConfig::new([3, 4], [10, 10])
            .with_padding(PaddingConfig2d::Same)
            .init(&device);
        let x = Tensor::<4>::random([2, 3, 11, 13], Distribution::Default, &device);
        let ours = try_fast(&conv, x.clone()).expect("the fast path applies");
        assert!(rel_err(&ours, &conv.forward(x.clone())) < 1e-5);
        // Stride 2 runs ours too, through space-to-depth, on the inference device as well.
        let conv = Conv2dConfig::new([3, 4], [3, 3])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Same)
            .init(&device);
        let ours = try_fast(&conv, x.clone()).expect("the strided path applies");
        assert!(rel_err(&ours, &conv.forward(x.clone())) < 1e-5);
        // Dilation is not ours: burn's convolution runs, same answer by construction.
        let conv = Conv2dConfig::new([3, 4], [3, 3])
            .with_dilation([2, 2])
            .with_padding(PaddingConfig2d::Valid)
            .init(&device);
        assert!(try_fast(&conv, x.clone()).is_none());
        assert!(rel_err(&apply(&conv, x.clone()), &conv.forward(x)) < 1e-6);
    }

    #[test]
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    fn im2col_and_col2im_are_adjoint() {
        // <im2col(x), c> == <x, col2im(c)> for any x, c.
        let g = ConvGeometry {
            batch: 1,
            c_in: 2,
            c_out: 1,
            kernel: [3, 4],
            input: [5, 6],
            pad_begin: [1, 2],
            output: [4, 5],
        };
        let x: Vec<f32> = (0..g.input_len())
            .map(|i| ((i * 7 % 11) as f32) - 5.0)
            .collect();
        let c: Vec<f32> = (0..g.patch() * g.pixels())
            .map(|i| ((i * 5 % 13) as f32) - 6.0)
            .collect();
        let mut col = vec![0.0; c.len()];
        im2col(&g, &x, 0..g.output[0], &mut col);
        let mut back = vec![0.0; x.len()];
        col2im(&g, &c, &mut back);
        let lhs: f64 = col.iter().zip(&c).map(|(a, b)| (a * b) as f64).sum();
        let rhs: f64 = x.iter().zip(&back).map(|(a, b)| (a * b) as f64).sum();
        assert_eq!(lhs, rhs);
        // The pixel-major layout holds the same numbers: col[(c, i, j), p] == pm[p, (i, j, c)].
        let mut xt = vec![0.0; x.len()];
        transpose(&x, g.c_in, g.input[0] * g.input[1], &mut xt);
        let mut pm = vec![0.0; c.len()];
        im2col_pixel_major(&g, &xt, 0..g.output[0], &mut pm);
        let [kh, kw] = g.kernel;
        for p in 0..g.pixels() {
            for ch in 0..g.c_in {
                for i in 0..kh {
                    for j in 0..kw {
                        let a = col[((ch * kh + i) * kw + j) * g.pixels() + p];
                        assert_eq!(a, pm[p * g.patch() + (i * kw + j) * g.c_in + ch]);
                    }
                }
            }
        }
    }
}
