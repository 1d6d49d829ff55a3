//! Embedders: anything that maps batches of RGB images to vectors, selected by a spec string.
//!
//! | spec | embedder |
//! |---|---|
//! | `tcn:RUN` | the best checkpoint of a run directory written by `phasebench train` (`tcn:RUN@best` the same; `tcn:RUN@latest` for the last one); `RUN` may be a published run's URL (`URL[@REVISION]`), which the command fetches and verifies first ([`EmbedderSpec::resolve`]) |
//! | `pixels` (`pixels:N`) | the image box-filtered to 16x16 (NxN), flattened, L2-normalized: the baseline every learned embedder must beat |
//! | `random-init` (`random-init:SEED`) | the paper's network, untrained, initialized from the seed (default 0) |
//! | `external:CMD` | any program speaking the Arrow IPC protocol of [`crate::external`] on its stdin/stdout |
//! | `oracle` | the ground-truth count of what the image shows (objects in C, particles in the cup): the only embedder that sees more than the image, so that the harness can be shown to lose nothing |
//!
//! Modules: [`spec`] (the grammar), [`api`] (the trait), [`EmbedderInfo`] (what results record),
//! [`builtin`] (oracle, pixels, TCN).

use std::path::Path;

use phasebench_train::model::ModelConfig;
use phasebench_train::run_layout::Which;
use serde::{Deserialize, Serialize};

pub mod api;
pub mod builtin;
pub mod spec;

pub use api::{EmbedError, Embedder, Observation};
pub use builtin::{Oracle, Pixels, Tcn};
pub use spec::EmbedderSpec;

/// What a result file records about the embedder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmbedderInfo {
    /// The spec it was built from.
    pub spec: EmbedderSpec,
    /// The spec string.
    pub name: String,
    /// Embedding width.
    pub dim: usize,
    /// SHA-256 of the checkpoint's `model.bpk` (trained embedders): names the file.
    pub checkpoint_sha256: Option<String>,
    /// SHA-256 of the weights themselves (trained embedders,
    /// [`phasebench_train::inference::weights_sha256`]): the same for two byte-identical
    /// trainings, whose `model.bpk` files differ in burn's random parameter ids.
    #[serde(default)]
    pub weights_sha256: Option<String>,
    /// Trained on the phase labels (`--objective phase-regression` or `phase-classification`,
    /// the supervised ceilings)
    /// rather than time-contrastively: a baseline that saw labels the TCN does not.
    #[serde(default)]
    pub trained_with_labels: bool,
}

impl EmbedderInfo {
    /// The kind a result row records: the spec's (`tcn`, `pixels`, ...), or `supervised` for
    /// a network trained on the phase labels.
    pub fn kind(&self) -> String {
        if self.trained_with_labels {
            return "supervised".into();
        }
        serde_json::to_value(&self.spec)
            .ok()
            .and_then(|v| v.get("kind").and_then(|k| k.as_str().map(str::to_string)))
            .unwrap_or_default()
    }
}

/// What went wrong reading a file, without the path [`EmbedError::Io`] adds.
fn io_message(e: phasebench_dataset::DatasetError) -> String {
    match e {
        phasebench_dataset::DatasetError::Io { source, .. } => source.to_string(),
        other => other.to_string(),
    }
}

/// SHA-256 of a checkpoint file, hex (streamed: the one file hash, `manifest::hash_file`).
fn sha256_of(path: &Path) -> Result<String, EmbedError> {
    phasebench_dataset::manifest::hash_file(path)
        .map(|(_, sha)| sha)
        .map_err(|e| EmbedError::Io {
            path: path.to_path_buf(),
            message: io_message(e),
        })
}

/// Builds the embedder `name` names (a local spec: [`EmbedderSpec::resolve`] a published run
/// first), and what a result file records of it. `size` (`[H, W]`) is the image size it will
/// see (an external embedder is probed with one image of it).
pub fn load(name: &str, size: [u32; 2]) -> Result<(Box<dyn Embedder>, EmbedderInfo), EmbedError> {
    load_named(&name.parse()?, name, size)
}

/// [`load`] of a parsed spec, recorded under `name` (the spec as the user gave it: a published
/// run's URL rather than the cache directory `spec` was resolved to).
pub fn load_named(
    spec: &EmbedderSpec,
    name: &str,
    size: [u32; 2],
) -> Result<(Box<dyn Embedder>, EmbedderInfo), EmbedError> {
    if let Some(url) = spec.remote_run() {
        return Err(EmbedError::Spec {
            spec: name.to_string(),
            message: format!("the published run {url} must be fetched first"),
        });
    }
    let spec = spec.clone();
    let mut trained_with_labels = false;
    let mut weights_sha256 = None;
    let (embedder, checkpoint_sha256): (Box<dyn Embedder>, _) = match &spec {
        EmbedderSpec::Oracle => (Box::new(Oracle), None),
        EmbedderSpec::Pixels { side } => (Box::new(Pixels { side: *side }), None),
        EmbedderSpec::RandomInit { seed } => (
            Box::new(Tcn(phasebench_train::inference::Embedder::untrained(
                ModelConfig::paper(),
                *seed,
            ))),
            None,
        ),
        EmbedderSpec::Tcn { run, .. } => {
            let which = spec.which().unwrap_or(Which::Best);
            let inner = phasebench_train::inference::Embedder::load(run, which)?;
            trained_with_labels = inner.config.objective.uses_labels();
            let sha = sha256_of(&phasebench_train::run_layout::model(run, which))?;
            weights_sha256 = Some(inner.weights_sha256());
            (Box::new(Tcn(inner)), Some(sha))
        }
        EmbedderSpec::External { command } => (
            Box::new(crate::external::External::start(
                command,
                size,
                crate::external::DEFAULT_TIMEOUT,
            )?),
            None,
        ),
    };
    let info = EmbedderInfo {
        spec,
        name: name.to_string(),
        dim: embedder.dim(),
        checkpoint_sha256,
        weights_sha256,
        trained_with_labels,
    };
    Ok((embedder, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_init_is_seeded() {
        let img = vec![128u8; 32 * 32 * 3];
        let (a, info) = load("random-init:3", [32, 32]).unwrap();
        let (b, _) = load("random-init:3", [32, 32]).unwrap();
        assert_eq!(info.dim, 32);
        let (ea, eb) = (
            a.embed(&[&img], [32, 32]).unwrap(),
            b.embed(&[&img], [32, 32]).unwrap(),
        );
        assert_eq!(ea, eb);
        assert_eq!(ea.len(), 32);
    }
}
