//! `phasebench train-bench` without the rest of the CLI (no renderer, no rerun): training-step
//! and inference throughput of the paper's network, so that a release build of it takes
//! minutes rather than half an hour. `benchmarks/scripts/train_throughput.sh` runs it.
//!
//!     cargo run --release -p phasebench-train --example train_bench -- 64 96
//!     cargo run --release -p phasebench-train --example train_bench -- --inference 64
//!
//! Prints the same lines as `phasebench train-bench` (`--steps N` measured steps, default 10).
use phasebench_train::Device;
use phasebench_train::bench::{inference_benchmark, train_step_benchmark};
use phasebench_train::kernels;
use phasebench_train::model::ModelConfig;

fn main() {
    let (mut inference, mut steps, mut resolutions) = (false, 10, Vec::new());
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--inference" => inference = true,
            "--steps" => steps = args.next().and_then(|s| s.parse().ok()).expect("--steps N"),
            r => resolutions.push(
                r.parse::<usize>()
                    .expect("a resolution, --steps N or --inference"),
            ),
        }
    }
    if resolutions.is_empty() {
        resolutions = vec![64, 96];
    }
    let model = ModelConfig::paper();
    let (isa, threads) = (kernels::direct::describe(), kernels::threads());
    for r in resolutions {
        let device = Device::flex();
        if inference {
            let t = inference_benchmark(&model, &device, r, 64, steps, 3);
            let one = inference_benchmark(&model, &device, r, 1, steps * 10, 10);
            println!(
                "phasebench inference {r}x{r} ({} net, flex, {isa} kernels, {threads} threads): batch {} {:.1} ms, {:.1} images/s; batch 1 {:.2} ms",
                model.name, t.batch, t.batch_ms, t.images_per_s, one.batch_ms
            );
        } else {
            let t = train_step_benchmark(&model, &device, r, steps, 3);
            println!(
                "phasebench {r}x{r} batch 48 ({} net, flex, {isa} kernels, {threads} threads): {:.0} ms/step (forward {:.0} ms, backward+update {:.0} ms), {:.1} images/s",
                model.name, t.step_ms, t.forward_ms, t.backward_ms, t.images_per_s
            );
        }
    }
}
