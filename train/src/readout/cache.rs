//! The feature-map cache: a trunk's final maps of every image of a split, computed once and
//! kept on disk, so that read-out heads train on them in minutes.
//!
//! ```text
//! DIR/SPLIT.f32    [images, channels, h, w] f32 little-endian, row-major
//! DIR/SPLIT.json   MapsMeta: format, version, the trunk's weights digest, the dataset's
//!                  manifest digest, the split, the shape and every image's key, in row order
//! ```
//!
//! Both are written through a temporary name and renamed, the values first: a `.json` names a
//! complete `.f32`. A cache of other weights or another dataset is computed again; a `.f32` of
//! the wrong length (truncated) is reported by name and computed again.

use std::path::{Path, PathBuf};

use phasebench_dataset::fsutil::{write_atomic, write_json_atomic};
use phasebench_dataset::{DecodedSplit, FrameKey};
use serde::{Deserialize, Serialize};

use super::ReadoutError;
use crate::inference::Embedder;

/// The `format` of every cache's metadata.
pub const FORMAT: &str = "phasebench-feature-maps";
/// Its version: bumped when the layout changes.
pub const VERSION: u32 = 1;

/// A cache's metadata (`SPLIT.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapsMeta {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The trunk's weights ([`crate::inference::weights_sha256`]).
    pub weights_sha256: String,
    /// The dataset's manifest content digest.
    pub dataset_sha256: String,
    /// The split.
    pub split: String,
    /// `[channels, h, w]` of one image's maps.
    pub shape: [usize; 3],
    /// Every image's key, in row order.
    pub keys: Vec<FrameKey>,
}

/// The final feature maps of a split's images: `[len, channels, h, w]`.
#[derive(Debug, Clone)]
pub struct FeatureMaps {
    /// `[channels, h, w]` of one image.
    pub shape: [usize; 3],
    /// Each row's key (episode, view, phase).
    pub keys: Vec<FrameKey>,
    /// `[len, channels, h, w]` row-major.
    pub values: Vec<f32>,
}

impl FeatureMaps {
    /// Floats per image.
    pub fn size(&self) -> usize {
        self.shape.iter().product()
    }

    /// Images.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// The rows `indices`, concatenated: `[indices.len(), channels, h, w]`.
    pub fn gather(&self, indices: &[usize]) -> Vec<f32> {
        let size = self.size();
        let mut out = Vec::with_capacity(indices.len() * size);
        for &i in indices {
            out.extend_from_slice(&self.values[i * size..(i + 1) * size]);
        }
        out
    }
}

/// What [`load_or_compute`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheStatus {
    /// Read from the cache.
    Read,
    /// No cache: computed.
    Computed,
    /// A cache that did not fit (`why`, naming the file): computed again.
    Recomputed {
        /// What was wrong with it.
        why: String,
    },
}

/// `DIR/SPLIT.f32` and `DIR/SPLIT.json`.
pub fn paths(dir: &Path, split: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{split}.f32")),
        dir.join(format!("{split}.json")),
    )
}

/// The maps of `split` (decoded as `images`) under `embedder`'s trunk: read from `dir` when a
/// complete cache of the same weights and dataset is there, else computed (`progress(done,
/// total)` after each batch) and written there.
pub fn load_or_compute(
    dir: &Path,
    split: &str,
    dataset_sha256: &str,
    embedder: &Embedder,
    images: &DecodedSplit,
    mut progress: impl FnMut(usize, usize),
) -> Result<(FeatureMaps, CacheStatus), ReadoutError> {
    let meta = MapsMeta {
        format: FORMAT.into(),
        version: VERSION,
        weights_sha256: embedder.weights_sha256(),
        dataset_sha256: dataset_sha256.into(),
        split: split.into(),
        shape: embedder.map_shape(images.height as usize, images.width as usize),
        keys: images.keys.clone(),
    };
    let status = match read(dir, split, &meta) {
        Ok(Some(maps)) => return Ok((maps, CacheStatus::Read)),
        Ok(None) => CacheStatus::Computed,
        Err(why) => CacheStatus::Recomputed { why },
    };
    let all: Vec<usize> = (0..images.len()).collect();
    let mut values = Vec::with_capacity(all.len() * meta.shape.iter().product::<usize>());
    const BATCH: usize = 64;
    for (b, chunk) in all.chunks(BATCH).enumerate() {
        values.extend(embedder.feature_maps(images, chunk, BATCH));
        progress((b * BATCH + chunk.len()).min(all.len()), all.len());
    }
    let (data, json) = paths(dir, split);
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    write_atomic(&data, &bytes)?;
    write_json_atomic(&json, &meta)?;
    Ok((
        FeatureMaps {
            shape: meta.shape,
            keys: meta.keys,
            values,
        },
        status,
    ))
}

/// The cache of `split` in `dir` if it matches `want` (`Ok(None)`: there is none); `Err`
/// says, naming the file, why the one there does not fit.
fn read(dir: &Path, split: &str, want: &MapsMeta) -> Result<Option<FeatureMaps>, String> {
    let (data, json) = paths(dir, split);
    let Ok(text) = std::fs::read(&json) else {
        return Ok(None);
    };
    let meta: MapsMeta = serde_json::from_slice(&text)
        .map_err(|e| format!("{}: not a feature-map cache ({e})", json.display()))?;
    if meta.format != FORMAT || meta.version != VERSION {
        return Err(format!(
            "{}: {} version {}, this build reads {FORMAT} version {VERSION}",
            json.display(),
            meta.format,
            meta.version
        ));
    }
    if meta.weights_sha256 != want.weights_sha256 {
        return Err(format!(
            "{}: maps of other weights ({}, the trunk now is {})",
            json.display(),
            short(&meta.weights_sha256),
            short(&want.weights_sha256)
        ));
    }
    if meta.dataset_sha256 != want.dataset_sha256 || meta.keys != want.keys {
        return Err(format!(
            "{}: maps of another dataset or split",
            json.display()
        ));
    }
    if meta.shape != want.shape {
        return Err(format!(
            "{}: maps of shape {:?}, the trunk gives {:?}",
            json.display(),
            meta.shape,
            want.shape
        ));
    }
    let expected = meta.keys.len() * meta.shape.iter().product::<usize>() * 4;
    let bytes = std::fs::read(&data).map_err(|e| format!("{}: {e}", data.display()))?;
    if bytes.len() != expected {
        return Err(format!(
            "{}: {} bytes, {expected} expected (truncated or corrupted)",
            data.display(),
            bytes.len()
        ));
    }
    let values = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Some(FeatureMaps {
        shape: meta.shape,
        keys: meta.keys,
        values,
    }))
}

fn short(sha: &str) -> &str {
    sha.get(..12).unwrap_or(sha)
}
