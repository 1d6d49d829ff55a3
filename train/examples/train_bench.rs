//! `phasebench train-bench` without the rest of the CLI (no renderer, no rerun): training-step
//! and inference throughput of the paper's network, so that a release build of it takes
//! minutes rather than half an hour. `lab/scripts/train_throughput.sh` runs it.
//!
//!     cargo run --release -p phasebench-train --example train_bench -- 64 96
//!     cargo run --release -p phasebench-train --example train_bench -- --inference 64
//!
//! Prints the same lines as `phasebench train-bench` (`--steps N` measured steps, default 10;
//! `--model paper-gn` for the group-normalized variant; `--channels 64,64,128,128,256,256` for
//! the same layers with other widths; `--batch N` for the inference batch, default 64, so that
//! `--inference --batch 1` times, or profiles, the closed loop's single images alone).
use phasebench_train::Device;
use phasebench_train::model::{ModelConfig, ModelPreset};
use phasebench_train::throughput::{inference_report, training_report};

fn main() {
    // As `phasebench` does: large buffers stay in the heap between steps.
    phasebench_train::kernels::alloc::keep_freed_memory();
    let (mut inference, mut steps, mut batch, mut resolutions) = (false, 10, 64, Vec::new());
    let mut model = ModelConfig::paper();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--inference" => inference = true,
            "--steps" => steps = args.next().and_then(|s| s.parse().ok()).expect("--steps N"),
            "--batch" => {
                batch = args
                    .next()
                    .and_then(|s| s.parse().ok())
                    .filter(|&b| b > 0)
                    .expect("--batch N (a positive inference batch)");
            }
            "--model" => {
                model = args
                    .next()
                    .unwrap_or_default()
                    .parse::<ModelPreset>()
                    .unwrap_or_else(|e| panic!("--model: {e}"))
                    .config();
            }
            "--channels" => {
                let widths: Vec<usize> = args
                    .next()
                    .and_then(|s| s.split(',').map(|c| c.parse().ok()).collect())
                    .expect("--channels C1,C2,... (one per convolution)");
                assert_eq!(
                    widths.len(),
                    model.convs.len(),
                    "--channels: one width per convolution"
                );
                for (layer, c) in model.convs.iter_mut().zip(widths) {
                    layer.channels = c;
                }
                model.name = "custom".into();
            }
            r => resolutions.push(r.parse::<usize>().expect(
                "a resolution, --steps N, --batch N, --model M, --channels C,.. or --inference",
            )),
        }
    }
    if resolutions.is_empty() {
        resolutions = vec![64, 96];
    }
    for r in resolutions {
        let line = if inference {
            inference_report(&model, &Device::flex(), r, batch, steps)
        } else {
            training_report(&model, &Device::flex(), r, steps)
        };
        println!("{line}");
    }
}
