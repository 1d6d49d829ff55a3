//! What every embedder is: the [`Embedder`] trait, the [`Observation`] it embeds and the
//! [`EmbedError`] it fails with.

use std::path::PathBuf;

/// Errors of embedders, naming the spec or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum EmbedError {
    /// The spec does not parse.
    #[error("--embedder {spec:?}: {message}")]
    Spec {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// Loading a checkpoint failed.
    #[error(transparent)]
    Train(#[from] phasebench_train::training::TrainError),
    /// An external embedder misbehaved (see [`crate::external`]).
    #[error("external embedder `{command}`: {message}")]
    External {
        /// The command.
        command: String,
        /// What it did.
        message: String,
    },
    /// The oracle was asked to embed bare images.
    #[error(
        "the oracle embedder reads the world's ground truth, not images: it embeds observations \
         (image + count) only"
    )]
    NeedsGroundTruth,
    /// A file could not be read.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// One picture as the harness holds it: the image, and the ground truth of the world it shows
/// (read by `oracle` only).
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// RGB `[H, W, 3]`, u8.
    pub image: &'a [u8],
    /// Objects in C (counting) or particles in the cup (pouring).
    pub count: u32,
}

/// Maps batches of images to embeddings.
pub trait Embedder {
    /// Embedding width.
    fn dim(&self) -> usize;

    /// `images`: RGB `[H, W, 3]` u8 each, `size` = `[H, W]` -> `[images.len(), dim]`,
    /// row-major. Deterministic, and each row independent of the rest of the batch.
    fn embed(&self, images: &[&[u8]], size: [u32; 2]) -> Result<Vec<f32>, EmbedError>;

    /// Embeds observations: `[observations.len(), dim]`. All but the oracle look at the images
    /// only.
    fn embed_observations(
        &self,
        observations: &[Observation<'_>],
        size: [u32; 2],
    ) -> Result<Vec<f32>, EmbedError> {
        let images: Vec<&[u8]> = observations.iter().map(|o| o.image).collect();
        self.embed(&images, size)
    }
}
