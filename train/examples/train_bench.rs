//! `phasebench train-bench` without the rest of the CLI (no renderer, no rerun): training-step
//! and inference throughput of the paper's network, so that a release build of it takes
//! minutes rather than half an hour. `benchmarks/scripts/train_throughput.sh` runs it.
//!
//!     cargo run --release -p phasebench-train --example train_bench -- 64 96
//!     cargo run --release -p phasebench-train --example train_bench -- --inference 64
//!
//! Prints the same lines as `phasebench train-bench` (`--steps N` measured steps, default 10).
use phasebench_train::Device;
use phasebench_train::model::ModelConfig;
use phasebench_train::throughput::{inference_report, training_report};

fn main() {
    // As `phasebench` does: large buffers stay in the heap between steps.
    phasebench_train::kernels::alloc::keep_freed_memory();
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
    for r in resolutions {
        let line = if inference {
            inference_report(&model, &Device::flex(), r, 64, steps)
        } else {
            training_report(&model, &Device::flex(), r, steps)
        };
        println!("{line}");
    }
}
