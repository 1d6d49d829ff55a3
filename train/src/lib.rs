//! TCN training in burn: the paper's network and its variants (`model`), triplet and n-pairs
//! losses (`loss`), negative samplers (`data`), the training loop with learning curves and
//! checkpoints (`training`), an inference API (`inference`), read-out heads trained on a trunk's cached feature maps
//! (`readout`) and the
//! training and inference throughput benchmark (`throughput`).
//!
//! It reads datasets through `phasebench-dataset`; it does not simulate or render.

pub mod data;
pub mod embed;
pub mod inference;
pub mod kernels;
pub mod loss;
pub mod model;
pub mod readout;
pub mod run_layout;
pub mod throughput;
pub mod training;

/// The burn device type, re-exported so that callers need not depend on burn.
pub use burn::tensor::Device;
