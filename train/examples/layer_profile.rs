//! Where a training step's time goes, layer by layer: forward and backward of each
//! convolution (+ ReLU, + pool) of a model preset at one resolution, batch 48, on burn flex,
//! with burn's own convolution and pooling and with ours (`phasebench_train::{conv, pool}`).
//!
//!     cargo run -p phasebench-train --example layer_profile -- 64
//!
//! (the dev profile already optimizes phasebench-train and its dependencies at opt-level 3).
use std::time::Instant;

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2dConfig;
use burn::nn::pool::MaxPool2dConfig;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use phasebench_train::model::ModelConfig;

fn main() {
    let res: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(64);
    let device = Device::flex().autodiff();
    let config = ModelConfig::paper();
    let pool = MaxPool2dConfig::new([2, 2]).init();
    println!("kernel  layer  in -> out  kernel  side  forward_ms  backward_ms");
    for ours in [false, true] {
        let (mut c_in, mut side) = (3, res);
        for (i, l) in config.convs.iter().enumerate() {
            let conv = Conv2dConfig::new([c_in, l.channels], [l.kernel, l.kernel])
                .with_padding(PaddingConfig2d::Same)
                .init(&device);
            let x = Tensor::<4>::random(
                [48, c_in, side, side],
                burn::tensor::Distribution::Default,
                &device,
            )
            .require_grad();
            let (mut f, mut b) = (Vec::new(), Vec::new());
            for _ in 0..4 {
                let t = Instant::now();
                // As the model runs them: ours fuses the ReLU into the pool, or into the
                // convolution where no pool follows.
                use phasebench_train::kernels::{conv as fast_conv, pool as fast_pool};
                let y = match (ours, l.pool) {
                    (true, true) => {
                        fast_pool::apply_fused(&pool, fast_conv::apply(&conv, x.clone()), true)
                    }
                    (true, false) => fast_conv::apply_relu(&conv, x.clone()),
                    (false, true) => pool.forward(relu(conv.forward(x.clone()))),
                    (false, false) => relu(conv.forward(x.clone())),
                };
                let loss = y.sum();
                let _ = loss.clone().into_scalar::<f32>();
                f.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                let g = loss.backward();
                let _ = x.grad(&g).unwrap().sum().into_scalar::<f32>();
                b.push(t.elapsed().as_secs_f64() * 1e3);
            }
            f.sort_by(f64::total_cmp);
            b.sort_by(f64::total_cmp);
            println!(
                "{:>6}  {:>5}  {:>3} -> {:<3}  {:>6}  {:>4}  {:>10.1}  {:>11.1}",
                if ours { "ours" } else { "burn" },
                i + 1,
                c_in,
                l.channels,
                l.kernel,
                side,
                f[1],
                b[1]
            );
            c_in = l.channels;
            if l.pool {
                side /= 2;
            }
        }
    }
}
