//! Embedders: anything that maps batches of RGB images to vectors, selected by a spec string.
//!
//! | spec | embedder |
//! |---|---|
//! | `tcn:RUN` | the best checkpoint of a run directory written by `phasebench train` (`tcn:RUN@latest` for the last one) |
//! | `pixels` (`pixels:N`) | the image box-filtered to 16x16 (NxN), flattened, L2-normalized: the baseline every learned embedder must beat |
//! | `random-init` (`random-init:SEED`) | the paper's network, untrained, initialized from the seed (default 0) |
//! | `external:CMD` | any program speaking the Arrow IPC protocol of [`crate::external`] on its stdin/stdout |
//! | `oracle` | the ground-truth count of what the image shows (objects in C, particles in the cup): the only embedder that sees more than the image, so that the harness can be shown to lose nothing |

use std::path::{Path, PathBuf};

use phasebench_train::inference::Which;
use phasebench_train::model::ModelConfig;
use serde::{Deserialize, Serialize};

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

/// Which embedder, parsed from `--embedder`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum EmbedderSpec {
    /// A trained TCN run.
    Tcn {
        /// The run directory.
        run: PathBuf,
        /// Best (default) or latest checkpoint.
        latest: bool,
    },
    /// Downsampled raw pixels.
    Pixels {
        /// Side of the downsampled image.
        side: u32,
    },
    /// The paper's network, untrained.
    RandomInit {
        /// Initialization seed.
        seed: u64,
    },
    /// A program speaking the Arrow IPC protocol of [`crate::external`].
    External {
        /// The command line (run with `sh -c`).
        command: String,
    },
    /// The ground-truth count.
    Oracle,
}

impl EmbedderSpec {
    /// Whether it reads the world's ground truth rather than the image alone (`oracle`):
    /// results mark it.
    pub fn uses_ground_truth(&self) -> bool {
        matches!(self, Self::Oracle)
    }

    /// The embedding width of a built-in embedder (`oracle` 1, `pixels:N` 3N², `random-init`
    /// the paper network's), what any result row naming it must record; `None` for trained
    /// and external embedders, whose width is their own.
    pub fn builtin_dim(&self) -> Option<usize> {
        match self {
            Self::Oracle => Some(Oracle.dim()),
            Self::Pixels { side } => Some(Pixels { side: *side }.dim()),
            Self::RandomInit { .. } => Some(ModelConfig::paper().embedding),
            Self::Tcn { .. } | Self::External { .. } => None,
        }
    }
}

impl std::str::FromStr for EmbedderSpec {
    type Err = EmbedError;

    fn from_str(spec: &str) -> Result<Self, EmbedError> {
        let bad = |message: &str| EmbedError::Spec {
            spec: spec.to_string(),
            message: message.to_string(),
        };
        let (kind, arg) = match spec.split_once(':') {
            Some((k, a)) => (k, Some(a)),
            None => (spec, None),
        };
        match (kind, arg) {
            ("oracle", None) => Ok(Self::Oracle),
            ("oracle", Some(_)) => Err(bad("oracle takes no argument")),
            ("pixels", None) => Ok(Self::Pixels { side: 16 }),
            ("pixels", Some(a)) => match a.parse::<u32>() {
                Ok(side @ 1..=256) => Ok(Self::Pixels { side }),
                _ => Err(bad("pixels:N takes a side of 1 to 256")),
            },
            ("random-init", None) => Ok(Self::RandomInit { seed: 0 }),
            ("random-init", Some(a)) => a
                .parse()
                .map(|seed| Self::RandomInit { seed })
                .map_err(|_| bad("random-init:SEED takes an unsigned integer")),
            ("tcn", Some(run)) if !run.is_empty() => {
                let (run, latest) = match run.strip_suffix("@latest") {
                    Some(r) => (r, true),
                    None => (run.strip_suffix("@best").unwrap_or(run), false),
                };
                Ok(Self::Tcn {
                    run: PathBuf::from(run),
                    latest,
                })
            }
            ("tcn", _) => Err(bad("tcn:RUN names a run directory")),
            ("external", Some(command)) if !command.trim().is_empty() => Ok(Self::External {
                command: command.to_string(),
            }),
            ("external", _) => Err(bad("external:CMD names a command")),
            _ => Err(bad(
                "expected tcn:RUN[@latest], pixels[:N], random-init[:SEED], external:CMD or oracle",
            )),
        }
    }
}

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

/// The ground-truth count as a 1-D embedding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Oracle;

impl Embedder for Oracle {
    fn dim(&self) -> usize {
        1
    }

    fn embed(&self, _: &[&[u8]], _: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        Err(EmbedError::NeedsGroundTruth)
    }

    #[expect(
        clippy::cast_precision_loss,
        reason = "counts of at most a few hundred"
    )]
    fn embed_observations(
        &self,
        observations: &[Observation<'_>],
        _: [u32; 2],
    ) -> Result<Vec<f32>, EmbedError> {
        Ok(observations.iter().map(|o| o.count as f32).collect())
    }
}

/// The image box-filtered to `side`x`side` (each output pixel the mean of the input pixels
/// whose centres fall in its cell), flattened `[side, side, 3]` and L2-normalized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pixels {
    /// Output side.
    pub side: u32,
}

impl Embedder for Pixels {
    fn dim(&self) -> usize {
        (self.side * self.side * 3) as usize
    }

    fn embed(&self, images: &[&[u8]], [h, w]: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        let s = self.side as usize;
        let (h, w) = (h as usize, w as usize);
        let mut out = Vec::with_capacity(images.len() * self.dim());
        for img in images {
            let mut sums = vec![0f64; s * s * 3];
            let mut counts = vec![0u32; s * s];
            for y in 0..h {
                let cy = (y * s) / h;
                for x in 0..w {
                    let cell = cy * s + (x * s) / w;
                    counts[cell] += 1;
                    for c in 0..3 {
                        sums[cell * 3 + c] += f64::from(img[(y * w + x) * 3 + c]) / 255.0;
                    }
                }
            }
            let v: Vec<f64> = sums
                .iter()
                .enumerate()
                .map(|(i, &sum)| sum / f64::from(counts[i / 3].max(1)))
                .collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
            #[expect(clippy::cast_possible_truncation, reason = "unit-vector components")]
            out.extend(v.iter().map(|x| (x / norm) as f32));
        }
        Ok(out)
    }
}

/// A TCN (trained, or `random-init`) through `phasebench-train`'s inference.
pub struct Tcn(phasebench_train::inference::Embedder);

impl Embedder for Tcn {
    fn dim(&self) -> usize {
        self.0.dim()
    }

    fn embed(&self, images: &[&[u8]], size: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        Ok(self.0.embed_images(images, size))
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

/// Builds the embedder `name` names, and what a result file records of it. `size` (`[H, W]`)
/// is the image size it will see (an external embedder is probed with one image of it).
pub fn load(name: &str, size: [u32; 2]) -> Result<(Box<dyn Embedder>, EmbedderInfo), EmbedError> {
    let spec: EmbedderSpec = name.parse()?;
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
        EmbedderSpec::Tcn { run, latest } => {
            let which = if *latest { Which::Latest } else { Which::Best };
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
    fn specs_parse_or_say_what_they_expect() {
        assert_eq!(
            "pixels".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Pixels { side: 16 }
        );
        assert_eq!(
            "pixels:8".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Pixels { side: 8 }
        );
        assert_eq!(
            "random-init:7".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::RandomInit { seed: 7 }
        );
        assert_eq!(
            "tcn:runs/a@latest".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Tcn {
                run: "runs/a".into(),
                latest: true
            }
        );
        assert_eq!(
            "oracle".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Oracle
        );
        for bad in ["pixel", "pixels:0", "tcn:", "random-init:x", "oracle:3"] {
            let e = bad.parse::<EmbedderSpec>().unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn pixels_box_filter_by_hand() {
        // A 2x4 image to 2x2: each cell averages a 1x2 block.
        #[rustfmt::skip]
        let img: Vec<u8> = vec![
            255, 0, 0,   255, 0, 0,   0, 0, 0,   0, 0, 255,
            0, 255, 0,   0, 255, 0,   0, 0, 0,   0, 0, 0,
        ];
        let e = Pixels { side: 2 }.embed(&[&img], [2, 4]).unwrap();
        assert_eq!(e.len(), 12);
        // Cells: (1, 0, 0), (0, 0, 0.5), (0, 1, 0), (0, 0, 0); norm sqrt(2.25) = 1.5.
        let expected =
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0].map(|v| v / 1.5);
        for (a, b) in e.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{e:?}");
        }
        // A black image stays a zero vector (no NaN).
        assert!(
            Pixels { side: 2 }
                .embed(&[&[0u8; 24]], [2, 4])
                .unwrap()
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn the_oracle_reads_counts_and_refuses_bare_images() {
        let img = [0u8; 12];
        let obs = [
            Observation {
                image: &img,
                count: 7,
            },
            Observation {
                image: &img,
                count: 0,
            },
        ];
        assert_eq!(Oracle.embed_observations(&obs, [2, 2]).unwrap(), [7.0, 0.0]);
        assert!(matches!(
            Oracle.embed(&[&img], [2, 2]),
            Err(EmbedError::NeedsGroundTruth)
        ));
        assert!(EmbedderSpec::Oracle.uses_ground_truth());
        assert!(!EmbedderSpec::Pixels { side: 16 }.uses_ground_truth());
    }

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
