//! Inference for the evaluation crate: load a trained run, embed images.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use phasebench_dataset::DecodedSplit;

use crate::data::{Normalization, images_tensor};
use crate::embed::embed_split;
use crate::model::ModelConfig;
use crate::model::Tcn;
use crate::run_layout::Which;
use crate::training::{TrainConfig, TrainError, load_model};

/// A trained embedder.
pub struct Embedder {
    model: Tcn,
    device: Device,
    /// The run's configuration.
    pub config: TrainConfig,
}

impl Embedder {
    /// Loads `run/checkpoints/{best,latest}` with the run's config, on the CPU (flex) device,
    /// whichever device (`flex`, `wgpu`, `cuda`) trained it.
    pub fn load(run: &Path, which: Which) -> Result<Self, TrainError> {
        let config_path = crate::run_layout::config(run);
        let bytes = std::fs::read(&config_path).map_err(|e| TrainError::Checkpoint {
            path: config_path.clone(),
            message: e.to_string(),
        })?;
        let config: TrainConfig =
            serde_json::from_slice(&bytes).map_err(|e| TrainError::Checkpoint {
                path: config_path.clone(),
                message: e.to_string(),
            })?;
        config
            .model
            .validate()
            .map_err(|message| TrainError::Checkpoint {
                path: config_path.clone(),
                message,
            })?;
        // Evaluation runs on the CPU backend whatever device trained the run: the checkpoint
        // format and the weights are the same on every device.
        let device = Device::flex();
        let dir = crate::run_layout::checkpoint(run, which);
        let model = load_model(&dir, config.model.init(&device))?;
        Ok(Self {
            model,
            device,
            config,
        })
    }

    /// The network of `model`, untrained (initialized from `seed`), on the CPU, without input
    /// normalization: the `random-init` baseline.
    pub fn untrained(model: ModelConfig, seed: u64) -> Self {
        let device = Device::flex();
        device.seed(seed);
        let mut config =
            TrainConfig::new(std::path::PathBuf::new(), crate::data::SamplerKind::Random);
        config.seed = seed;
        config.normalization = Some(Normalization::IDENTITY);
        config.model = model;
        // burn initializes parameters lazily, from the global RNG at first use: draw them now,
        // while the RNG is in the state `seed` put it in.
        let model = config.model.init(&device);
        let model = model.clone().load_record(model.into_record());
        Self {
            model,
            device,
            config,
        }
    }

    /// Embeds RGB images `[N, H, W, 3]` u8 (`size` = `[H, W]`), 64 at a time: `[N, dim]`.
    pub fn embed_images(&self, images: &[&[u8]], size: [u32; 2]) -> Vec<f32> {
        let mut out = Vec::new();
        for chunk in images.chunks(64) {
            let e =
                self.model
                    .forward(images_tensor(chunk, size, &self.norm(), &self.device, None));
            out.extend(e.into_data().try_to_vec::<f32>().expect("f32 embeddings"));
        }
        out
    }

    fn norm(&self) -> Normalization {
        self.config.normalization.unwrap_or(Normalization::IDENTITY)
    }

    /// The weights' digest ([`weights_sha256`]).
    pub fn weights_sha256(&self) -> String {
        weights_sha256(&self.model)
    }

    /// Embedding width.
    pub fn dim(&self) -> usize {
        self.config.model.embedding
    }

    /// Embeds a whole split: `[N, dim]`, row-major, deterministic.
    pub fn embed_split(&self, split: &DecodedSplit) -> Vec<f32> {
        embed_split(&self.model, split, &self.norm(), &self.device, 64)
    }

    /// The trunk's final feature maps ([`Tcn::trunk`]) of images `indices` of `split`, batched
    /// by `batch`: `[len, channels, h, w]` row-major; [`Embedder::map_shape`] gives the last
    /// three.
    pub fn feature_maps(&self, split: &DecodedSplit, indices: &[usize], batch: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for chunk in indices.chunks(batch.max(1)) {
            let images: Vec<&[u8]> = chunk.iter().map(|&i| split.image(i)).collect();
            let x = images_tensor(
                &images,
                [split.height, split.width],
                &self.norm(),
                &self.device,
                None,
            );
            let maps = self.model.trunk(x);
            out.extend(
                maps.into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 feature maps"),
            );
        }
        out
    }

    /// `[channels, h, w]` of the feature maps of `height`x`width` images.
    pub fn map_shape(&self, height: usize, width: usize) -> [usize; 3] {
        let model = &self.config.model;
        let channels = model.convs.last().map_or(3, |l| l.channels);
        [
            channels,
            model.feature_size(height),
            model.feature_size(width),
        ]
    }

    /// The run's own read-out ([`Tcn::read_out`]) of `maps` (`[n, channels, h, w]`
    /// row-major, of `shape` = `[channels, h, w]`): `[n, dim]`, the embeddings of the images
    /// the maps came from.
    pub fn read_out(&self, maps: &[f32], shape: [usize; 3]) -> Vec<f32> {
        let size = shape.iter().product::<usize>().max(1);
        let mut out = Vec::new();
        for chunk in maps.chunks(64 * size) {
            let n = chunk.len() / size;
            let x = burn::tensor::Tensor::<4>::from_data(
                burn::tensor::TensorData::new(chunk.to_vec(), [n, shape[0], shape[1], shape[2]]),
                &self.device,
            );
            let e = self.model.read_out(x);
            out.extend(e.into_data().try_to_vec::<f32>().expect("f32 embeddings"));
        }
        out
    }

    /// Embeds images `indices` of `split`: `[len, dim]`.
    pub fn embed(&self, split: &DecodedSplit, indices: &[usize]) -> Vec<f32> {
        let images: Vec<&[u8]> = indices.iter().map(|&i| split.image(i)).collect();
        self.embed_images(&images, [split.height, split.width])
    }
}

/// SHA-256 of a network's weights (issue #24): every float parameter in the module's own
/// order, each as the path of its module (`convs.0`), its shape and its values (f32,
/// little-endian).
/// It is the same for two byte-identical trainings, so it names the weights that ran; the
/// hash of `model.bpk` is too for runs that number their parameters
/// ([`crate::model::Tcn::with_sequential_ids`], since 2026-12-20), but not for checkpoints
/// written before, whose records hold burn's random parameter ids.
pub fn weights_sha256(model: &Tcn) -> String {
    use burn::module::{ModuleVisitor, Param};
    use sha2::{Digest, Sha256};
    struct Hasher {
        path: Vec<String>,
        sha: Sha256,
    }
    impl ModuleVisitor for Hasher {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<burn::tensor::Tensor<D>>) {
            let tensor = param.val();
            self.sha.update(self.path.join(".").as_bytes());
            for d in tensor.dims() {
                self.sha.update((d as u64).to_le_bytes());
            }
            let values = tensor.into_data().convert::<f32>();
            for v in values.as_slice::<f32>().expect("f32 after convert") {
                self.sha.update(v.to_le_bytes());
            }
        }
    }
    let mut h = Hasher {
        path: Vec::new(),
        sha: Sha256::new(),
    };
    model.visit(&mut h);
    hex::encode(h.sha.finalize())
}
