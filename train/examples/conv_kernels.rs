//! The hand-written convolution's pieces alone, on raw buffers (no burn graph): im2col,
//! forward GEMM, weight gradient, input gradient, for the paper network's layers at 64x64,
//! batch 48. GFLOP/s counts 2 * c_out * c_in * kh * kw * pixels * batch per pass.
//!
//!     cargo run -p phasebench-train --example conv_kernels -- 64
use std::time::Instant;

use phasebench_train::kernels::conv::{self, ConvGeometry};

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
    let layers = [
        (3, 32, 10, res),
        (32, 32, 3, res),
        (32, 64, 3, res / 2),
        (64, 64, 3, res / 4),
    ];
    println!(
        "c_in c_out k side  im2col_ms  forward_ms (GFLOP/s)  weight_grad_ms (GFLOP/s)  input_grad_ms (GFLOP/s)"
    );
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
        let mut col = vec![0.0; g.patch() * g.pixels()];
        let t_col = time(|| {
            for b in 0..48 {
                let n = c_in * side * side;
                conv::im2col(&g, &x[b * n..(b + 1) * n], 0..side, &mut col.clone());
            }
        });
        col.clear();
        let f = time(|| drop(conv::forward(&g, &x, &w, None)));
        let wg = time(|| drop(conv::weight_grad(&g, &x, &dy)));
        let ig = time(|| drop(conv::input_grad(&g, &w, &dy)));
        println!(
            "{c_in:>4} {c_out:>4} {k:>2} {side:>4}  {t_col:>9.1}  {f:>10.1} ({:>5.1})  {wg:>14.1} ({:>5.1})  {ig:>13.1} ({:>5.1})",
            gflop / f * 1e3,
            gflop / wg * 1e3,
            gflop / ig * 1e3
        );
    }
}
