//! Embedding a decoded split with a network, batched: what training's validation and the
//! inference API both run.

use burn::tensor::Device;
use phasebench_dataset::DecodedSplit;

use crate::data::{Normalization, batch_tensor};
use crate::model::Tcn;

/// Embeds every image of `split` with `model` (an inference copy), batched: `[N, dim]`.
pub fn embed_split(
    model: &Tcn,
    split: &DecodedSplit,
    norm: &Normalization,
    device: &Device,
    batch: usize,
) -> Vec<f32> {
    let mut out = Vec::new();
    let all: Vec<usize> = (0..split.len()).collect();
    for chunk in all.chunks(batch.max(1)) {
        let e = model.forward(batch_tensor(split, chunk, norm, device, None));
        out.extend(e.into_data().try_to_vec::<f32>().expect("f32 embeddings"));
    }
    out
}
