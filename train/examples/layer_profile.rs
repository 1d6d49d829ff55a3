//! Where a training step's time goes, layer by layer: forward and backward of each
//! convolution (+ ReLU, + pool) of a model preset at one resolution, batch 48, on burn flex,
//! with burn's own convolution and pooling and with ours (`phasebench_train::{conv, pool}`).
//!
//!     cargo run -p phasebench-train --example layer_profile -- 64
//!     cargo run -p phasebench-train --example layer_profile -- 64 --model paper-gn
//!
//! With `--model paper-gn` the rows are the group-normalized variant's layers as the model runs
//! them (convolution -> group norm -> pool -> ReLU), burn's `GroupNorm` on burn's rows, the fused
//! `phasebench_train::kernels::norm` on ours, and a third kind of row, `norm`, times the fused
//! norm (+ ReLU) alone on that layer's output, so that its share of a layer is read directly.
//!
//! (the dev profile already optimizes phasebench-train and its dependencies at opt-level 3).
use std::time::Instant;

use burn::nn::conv::Conv2dConfig;
use burn::nn::pool::MaxPool2dConfig;
use burn::nn::{GroupNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use phasebench_train::model::{ModelConfig, ModelPreset};

/// What a row times.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Burn,
    Ours,
    /// The fused norm (+ ReLU where no pool follows) alone, on the convolution's output shape.
    Norm,
}

/// The resolution and the network the command line names (default 64 px, the paper's).
fn arguments() -> (usize, ModelConfig) {
    let (mut res, mut config) = (64, ModelConfig::paper());
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--model" => {
                config = args
                    .next()
                    .unwrap_or_default()
                    .parse::<ModelPreset>()
                    .unwrap_or_else(|e| panic!("--model: {e}"))
                    .config();
            }
            r => res = r.parse().expect("a resolution or --model M"),
        }
    }
    (res, config)
}

fn main() {
    let (res, config) = arguments();
    // As `phasebench` and `train_bench` do: large buffers stay in the heap between steps (else
    // each fresh buffer's page faults are timed with the layer).
    phasebench_train::kernels::alloc::keep_freed_memory();
    let device = Device::flex().autodiff();
    let pool = MaxPool2dConfig::new([2, 2]).init();
    let kinds: &[Kind] = if config.group_norm.is_some() {
        &[Kind::Burn, Kind::Ours, Kind::Norm]
    } else {
        &[Kind::Burn, Kind::Ours]
    };
    println!("kernel  layer  in -> out  kernel  stride  side  forward_ms  backward_ms");
    for &kind in kinds {
        let (mut c_in, mut side) = (3, res);
        for (i, l) in config.convs.iter().enumerate() {
            let conv = Conv2dConfig::new([c_in, l.channels], [l.kernel, l.kernel])
                .with_stride([l.stride, l.stride])
                .with_padding(PaddingConfig2d::Same)
                .init(&device);
            let norm = config
                .group_norm
                .map(|groups| GroupNormConfig::new(groups, l.channels).init(&device));
            let input = if kind == Kind::Norm {
                [48, l.channels, side, side]
            } else {
                [48, c_in, side, side]
            };
            // The first layer's input is the images, which need no gradient (as in training).
            let x = Tensor::<4>::random(input, burn::tensor::Distribution::Default, &device);
            let x = if i == 0 { x } else { x.require_grad() };
            let (mut f, mut b) = (Vec::new(), Vec::new());
            for _ in 0..4 {
                let t = Instant::now();
                // As the model runs them: ours fuses the ReLU into the pool, or into the
                // convolution (or the norm) where no pool follows.
                use phasebench_train::kernels::{
                    conv as fast_conv, norm as fast_norm, pool as fast_pool,
                };
                let y = match (kind, &norm, l.pool) {
                    (Kind::Norm, Some(n), _) => fast_norm::apply(n, x.clone(), !l.pool),
                    (Kind::Ours, Some(n), true) => fast_pool::apply_fused(
                        &pool,
                        fast_norm::apply(n, fast_conv::apply(&conv, x.clone()), false),
                        true,
                    ),
                    (Kind::Ours, Some(n), false) => {
                        fast_norm::apply(n, fast_conv::apply(&conv, x.clone()), true)
                    }
                    (Kind::Ours, None, true) => {
                        fast_pool::apply_fused(&pool, fast_conv::apply(&conv, x.clone()), true)
                    }
                    (Kind::Ours, None, false) => fast_conv::apply_relu(&conv, x.clone()),
                    (Kind::Burn, Some(n), true) => {
                        pool.forward(relu(n.forward(conv.forward(x.clone()))))
                    }
                    (Kind::Burn, Some(n), false) => relu(n.forward(conv.forward(x.clone()))),
                    (Kind::Burn, None, true) => pool.forward(relu(conv.forward(x.clone()))),
                    (_, None, false) => relu(conv.forward(x.clone())),
                    (Kind::Norm, None, true) => unreachable!("norm rows need a norm"),
                };
                let loss = y.sum();
                let _ = loss.clone().into_scalar::<f32>();
                f.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                let g = loss.backward();
                let grad = x
                    .grad(&g)
                    .unwrap_or_else(|| conv.weight.val().grad(&g).unwrap());
                let _ = grad.sum().into_scalar::<f32>();
                b.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let (f, b) = (median_of_four(f), median_of_four(b));
            println!(
                "{:>6}  {:>5}  {:>3} -> {:<3}  {:>6}  {:>6}  {:>4}  {:>10.1}  {:>11.1}",
                match kind {
                    Kind::Burn => "burn",
                    Kind::Ours => "ours",
                    Kind::Norm => "norm",
                },
                i + 1,
                c_in,
                l.channels,
                l.kernel,
                l.stride,
                side,
                f,
                b
            );
            c_in = l.channels;
            side = side.div_ceil(l.stride);
            if l.pool {
                side /= 2;
            }
        }
    }
}

/// The second fastest of four timings (the first run warms the caches).
fn median_of_four(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    times[1]
}
