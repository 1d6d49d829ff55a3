//! Throughput benchmarks, matched to `lab/pytorch/tcn_train_bench.py`: a training step
//! of the paper's network (16 triplets = 48 images, Adam, float32), and inference (no autodiff
//! graph) at a given batch size.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};

use crate::loss::triplet_loss;
use crate::model::ModelConfig;

/// Timings of the benchmark (medians over the measured steps).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepTimings {
    /// Image size.
    pub resolution: usize,
    /// Whole step, ms.
    pub step_ms: f64,
    /// Forward pass and loss (synchronized), ms.
    pub forward_ms: f64,
    /// Backward pass and optimizer update, ms.
    pub backward_ms: f64,
    /// Images per second.
    pub images_per_s: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `warmup + steps` training steps of `model` on random `[48, 3, r, r]` input.
pub fn train_step_benchmark(
    model: &ModelConfig,
    base: &Device,
    resolution: usize,
    steps: usize,
    warmup: usize,
) -> StepTimings {
    let device = base.clone().autodiff();
    device.seed(0);
    let mut net = model.init(&device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let x = Tensor::<4>::random(
        [48, 3, resolution, resolution],
        Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let (mut total, mut fwd, mut bwd) = (Vec::new(), Vec::new(), Vec::new());
    for step in 0..warmup + steps.max(1) {
        let t0 = Instant::now();
        let e = net.forward(x.clone());
        let loss = triplet_loss(
            e.clone().narrow(0, 0, 16),
            e.clone().narrow(0, 16, 16),
            e.narrow(0, 32, 16),
            0.2,
        );
        let _ = loss.clone().into_scalar::<f32>(); // synchronize: the forward pass is done
        let t1 = Instant::now();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-3, net, grads);
        // flex executes eagerly: when `step` returns, the update is done.
        let t2 = Instant::now();
        if step >= warmup {
            fwd.push((t1 - t0).as_secs_f64() * 1e3);
            bwd.push((t2 - t1).as_secs_f64() * 1e3);
            total.push((t2 - t0).as_secs_f64() * 1e3);
        }
    }
    let step_ms = median(total);
    StepTimings {
        resolution,
        step_ms,
        forward_ms: median(fwd),
        backward_ms: median(bwd),
        images_per_s: 48.0 / (step_ms / 1e3),
    }
}

/// Inference timings (medians over the measured batches).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InferenceTimings {
    /// Image size.
    pub resolution: usize,
    /// Images per batch.
    pub batch: usize,
    /// One batch, ms (the latency of a batch of 1 when `batch` is 1).
    pub batch_ms: f64,
    /// Images per second.
    pub images_per_s: f64,
}

/// Embeds random `[batch, 3, r, r]` input `warmup + reps` times with an inference copy of
/// `model` on `device` (no autodiff graph), reading the embeddings back each time.
#[expect(clippy::cast_precision_loss, reason = "batch sizes are far below 2^52")]
pub fn inference_benchmark(
    model: &ModelConfig,
    device: &Device,
    resolution: usize,
    batch: usize,
    reps: usize,
    warmup: usize,
) -> InferenceTimings {
    device.seed(0);
    let net = model.init(device);
    let x = Tensor::<4>::random(
        [batch, 3, resolution, resolution],
        Distribution::Uniform(0.0, 1.0),
        device,
    );
    let mut times = Vec::new();
    for rep in 0..warmup + reps.max(1) {
        let t0 = Instant::now();
        let e = net.forward(x.clone());
        let _ = e.into_data(); // synchronize: the embeddings are on the host
        if rep >= warmup {
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let batch_ms = median(times);
    InferenceTimings {
        resolution,
        batch,
        batch_ms,
        images_per_s: batch as f64 / (batch_ms / 1e3),
    }
}

/// What ran, as the reports word it: `flex, avx2 kernels, 2 threads` on the CPU backend, else
/// burn's name of the device (`wgpu ...`, `cuda ...`), whose convolutions are burn's own.
fn describe_device(device: &Device) -> String {
    if *device == Device::flex() {
        format!(
            "flex, {} kernels, {} threads",
            crate::kernels::direct::describe(),
            rayon::current_num_threads()
        )
    } else {
        format!("{device:?}, burn's kernels")
    }
}

/// Runs [`train_step_benchmark`] (`steps` measured after 3 warm-up steps) and words it as
/// `phasebench train-bench` prints it.
pub fn training_report(
    model: &ModelConfig,
    device: &Device,
    resolution: usize,
    steps: usize,
) -> String {
    let t = train_step_benchmark(model, device, resolution, steps, 3);
    format!(
        "phasebench {r}x{r} batch 48 ({} net, {}): {:.0} ms/step (forward {:.0} ms, backward+update {:.0} ms), {:.1} images/s",
        model.name,
        describe_device(device),
        t.step_ms,
        t.forward_ms,
        t.backward_ms,
        t.images_per_s,
        r = resolution,
    )
}

/// Runs [`inference_benchmark`] at `batch` (`steps` measured batches) and at batch 1 (`10 *
/// steps`), and words both as `phasebench train-bench --inference` prints them.
pub fn inference_report(
    model: &ModelConfig,
    device: &Device,
    resolution: usize,
    batch: usize,
    steps: usize,
) -> String {
    let t = inference_benchmark(model, device, resolution, batch, steps, 3);
    let one = inference_benchmark(model, device, resolution, 1, steps * 10, 10);
    format!(
        "phasebench inference {r}x{r} ({} net, {}): batch {} {:.1} ms, {:.1} images/s; batch 1 {:.2} ms",
        model.name,
        describe_device(device),
        t.batch,
        t.batch_ms,
        t.images_per_s,
        one.batch_ms,
        r = resolution,
    )
}
