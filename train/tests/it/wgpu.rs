//! The GPU path (issue #53), built only with `--features wgpu`: the same network trained a few
//! steps on wgpu (here the CPU adapter Mesa offers, lavapipe or llvmpipe; a GPU elsewhere) and
//! on flex, from the same seed. Off flex the network runs on burn's own operations (the
//! convolution kernels of `kernels/` are CPU-only); the initialization is drawn on the host, so
//! both start from the same weights, and the checkpoint a wgpu run writes loads for evaluation on
//! flex with the same weights digest as on wgpu.

use phasebench_train::data::SamplerKind;
use phasebench_train::inference::{Embedder, weights_sha256};
use phasebench_train::model::ModelConfig;
use phasebench_train::run_layout;
use phasebench_train::run_layout::Which;
use phasebench_train::training::{
    DeviceKind, EpochMetrics, RunMode, TrainProgress, load_model, train,
};

/// Steps of each run, at the reference models' learning rate. Few: a triplet loss near its
/// margin is chaotic, and two devices' roundings part after a few dozen steps at higher rates.
const STEPS: usize = 8;

/// Per-step losses agree within this (absolute; the losses are about 0.2, the margin, and move
/// by about 1e-4 from step to step). Measured on lavapipe (2026-12-24): at most 2.3e-6.
const LOSS_TOLERANCE: f32 = 2e-5;

/// The trained networks' validation spread (every embedding's squared distance to their
/// centroid) agrees within this fraction of how far the training moved it on flex: both
/// devices made the same updates, not merely losses near the margin. Measured on lavapipe
/// (2026-12-24): spread 0.000416 untrained, 0.000972 (flex) and 0.000946 (wgpu) trained, the
/// devices 0.048 of the move apart.
const SPREAD_FRACTION: f64 = 0.1;

#[test]
fn wgpu_trains_the_same_network_as_flex() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    super::learnable_dataset(&data);
    let mut losses = Vec::new();
    let mut epochs: Vec<Vec<EpochMetrics>> = Vec::new();
    for device in [DeviceKind::Flex, DeviceKind::Wgpu] {
        let mut c = super::config(&data, SamplerKind::Random, 1);
        c.model = ModelConfig::paper();
        c.batch = 16;
        c.lr = 3e-4;
        c.steps_per_epoch = STEPS;
        c.device = device;
        let run = dir.path().join(format!("{device:?}"));
        let mut steps = Vec::new();
        let summary = train(&c, &run, RunMode::New, |p| {
            if let TrainProgress::Step { loss, .. } = p {
                steps.push(loss);
            }
        })
        .unwrap();
        losses.push(steps);
        epochs.push(summary.metrics);
    }
    let (flex, wgpu) = (&epochs[0], &epochs[1]);
    eprintln!("flex losses {:?}\nwgpu losses {:?}", losses[0], losses[1]);
    eprintln!(
        "val loss untrained: flex {} wgpu {}; trained: flex {} wgpu {}",
        flex[0].val_loss, wgpu[0].val_loss, flex[1].val_loss, wgpu[1].val_loss
    );
    eprintln!(
        "val spread untrained: flex {} wgpu {}; trained: flex {} wgpu {}",
        flex[0].val_spread, wgpu[0].val_spread, flex[1].val_spread, wgpu[1].val_spread
    );
    // One initialization: the untrained network embeds alike on both.
    assert!((flex[0].val_loss - wgpu[0].val_loss).abs() < 1e-6);
    assert!((flex[0].val_spread - wgpu[0].val_spread).abs() < 1e-6);
    assert_eq!(losses[0].len(), STEPS);
    assert_eq!(losses[1].len(), STEPS);
    for (step, (a, b)) in losses[0].iter().zip(&losses[1]).enumerate() {
        assert!(
            (a - b).abs() <= LOSS_TOLERANCE,
            "step {}: flex {a}, wgpu {b}",
            step + 1
        );
    }
    let moved = (flex[1].val_spread - flex[0].val_spread).abs();
    assert!(
        moved > 0.5 * flex[0].val_spread,
        "training hardly moved the embeddings: {moved}"
    );
    let apart = (flex[1].val_spread - wgpu[1].val_spread).abs();
    assert!(
        apart <= SPREAD_FRACTION * moved,
        "the devices' trained spreads differ by {apart}, training moved it by {moved}"
    );
    // The wgpu run's checkpoint loads for evaluation on flex, with the weights digest the same
    // checkpoint has loaded on wgpu: one format, one tensor digest.
    let run = dir.path().join("Wgpu");
    let embedder = Embedder::load(&run, Which::Latest).unwrap();
    assert_eq!(embedder.config.device, DeviceKind::Wgpu);
    let on_wgpu = load_model(
        &run_layout::checkpoint(&run, Which::Latest),
        embedder
            .config
            .model
            .init(&DeviceKind::Wgpu.device().unwrap()),
    )
    .unwrap();
    assert_eq!(weights_sha256(&on_wgpu), embedder.weights_sha256());
}
