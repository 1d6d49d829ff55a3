//! The hand-written convolution's passes alone, on raw buffers (no burn graph), for the paper
//! network's six layers at one resolution, batch 48: forward, weight gradient and input
//! gradient, on the GEMM path (im2col + matrixmultiply) and on the direct kernels of this CPU's
//! instruction set (the weight gradient on its packed panels), in GFLOP/s (2 * c_out * c_in * kh * kw * pixels * batch per pass) beside
//! the FMA peak the same threads reach with no memory traffic at all.
//!
//!     cargo run --release -p phasebench-train --example conv_kernels -- 64
//!
//! `PHASEBENCH_KERNELS=avx2|portable` measures another instruction set.
use std::time::Instant;

use phasebench_train::kernels::conv::{self, Algorithm, ConvGeometry};
use phasebench_train::kernels::direct::{self, Isa};

/// A pass: its name, the path the training step takes, and how to run it on a given path.
type Pass<'a> = (&'static str, Algorithm, Box<dyn Fn(Algorithm) + 'a>);

fn time(f: impl Fn()) -> f64 {
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[2]
}

#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
fn main() {
    let res: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(64);
    let isa = Isa::current();
    let threads = rayon::current_num_threads();
    println!(
        "kernels {isa}, {threads} threads: FMA peak {:.0} GFLOP/s (registers only)",
        direct::peak_gflops(isa)
    );
    // (c_in, c_out, kernel, side): the paper's network; max-pools halve the side after 2-5.
    let layers = [
        (3, 32, 10, res),
        (32, 32, 3, res),
        (32, 64, 3, res / 2),
        (64, 64, 3, res / 4),
        (64, 128, 3, res / 8),
        (128, 128, 3, res / 16),
    ];
    println!("c_in c_out  k side  pass         gemm_ms (GFLOP/s)  direct_ms (GFLOP/s)  chosen");
    let (mut total_gemm, mut total_chosen) = (0.0, 0.0);
    for (c_in, c_out, k, side) in layers {
        let g = ConvGeometry {
            batch: 48,
            c_in,
            c_out,
            kernel: [k, k],
            input: [side, side],
            pad_begin: [(k - 1) / 2, (k - 1) / 2],
            output: [side, side],
        };
        let x: Vec<f32> = (0..48 * c_in * side * side)
            .map(|i| (i % 7) as f32 * 0.1)
            .collect();
        let w: Vec<f32> = (0..c_out * g.patch())
            .map(|i| (i % 5) as f32 * 0.01)
            .collect();
        let dy: Vec<f32> = (0..48 * c_out * g.pixels())
            .map(|i| (i % 3) as f32 * 0.1)
            .collect();
        let gflop = 2.0 * (c_out * g.patch() * g.pixels() * 48) as f64 / 1e9;
        let passes: [Pass<'_>; 3] = [
            (
                "forward",
                Algorithm::forward(&g, isa),
                Box::new(|p| drop(conv::forward_on(p, &g, &x, &w, None))),
            ),
            (
                "weight_grad",
                Algorithm::weight_grad(isa),
                Box::new(|p| drop(conv::weight_grad_on(p, &g, &x, &dy))),
            ),
            (
                "input_grad",
                conv::input_grad_algorithm(&g, isa),
                Box::new(|p| drop(conv::input_grad_on(p, &g, &w, &dy))),
            ),
        ];
        for (name, chosen, run) in passes {
            if name == "input_grad" && c_in < 8 {
                continue; // the network's input needs no gradient
            }
            let gemm = time(|| run(Algorithm::Gemm));
            // The direct kernels need a vector of output pixels; the weight gradient's panels
            // (taps along the lanes) take any width.
            let direct_applies = side >= direct::LANES || name == "weight_grad";
            let ours = if direct_applies {
                time(|| run(Algorithm::Direct(isa)))
            } else {
                f64::NAN
            };
            let chosen_ms = if chosen == Algorithm::Gemm {
                gemm
            } else {
                ours
            };
            total_gemm += gemm;
            total_chosen += chosen_ms;
            println!(
                "{c_in:>4} {c_out:>4} {k:>2} {side:>4}  {name:<11} {gemm:>8.1} ({:>6.1})  {ours:>9.1} ({:>6.1})  {}",
                gflop / gemm * 1e3,
                gflop / ours * 1e3,
                if chosen == Algorithm::Gemm {
                    "gemm"
                } else {
                    "direct"
                }
            );
        }
    }
    println!(
        "all passes: gemm {total_gemm:.1} ms, as chosen {total_chosen:.1} ms ({:.2}x)",
        total_gemm / total_chosen
    );
}
