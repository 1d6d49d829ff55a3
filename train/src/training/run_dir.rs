//! The run directory: opened as [`RunMode`] says and checked against the config it was started
//! with; checkpoints written whole or not at all, and read back for `--resume` and warm starts.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{ModuleOptimizer, OptimizerRecord};
use burn::store::ModuleRecord;
use serde::{Deserialize, Serialize};

use super::curves::{EpochMetrics, read_metrics};
use super::{DeviceKind, TrainConfig, TrainError, ckpt_err};
use crate::model::Tcn;
use crate::run_layout;
use crate::run_layout::Which;

/// Checkpoint state beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Epochs completed.
    pub epoch: usize,
    /// Steps completed.
    pub steps: usize,
    /// The epoch's metrics.
    pub metrics: EpochMetrics,
    /// What the convolutions ran on ([`crate::kernels::direct::describe`] on the flex device,
    /// else the device's name): the paths round floats differently, so a resumed run continues
    /// byte-identically only on the same ones. `None` in checkpoints written before the field.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernels: Option<String>,
}

pub(super) fn save_checkpoint(
    dir: &Path,
    model: &Tcn,
    optim: Option<&ModuleOptimizer>,
    state: &CheckpointState,
) -> Result<(), TrainError> {
    // Write into a fresh sibling, then swap it in: a checkpoint is never half-written.
    let tmp = dir.with_extension("partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| ckpt_err(&tmp, e))?;
    let model_path = tmp.join(run_layout::MODEL_FILE);
    model
        .clone()
        .into_record()
        .save(&model_path)
        .map_err(|e| ckpt_err(&model_path, e))?;
    if let Some(optim) = optim {
        let path = tmp.join(run_layout::OPTIMIZER_FILE);
        save_optimizer(optim, &path).map_err(|e| ckpt_err(&path, e))?;
    }
    let state_path = tmp.join(run_layout::STATE_FILE);
    std::fs::write(
        &state_path,
        serde_json::to_vec_pretty(state).expect("plain struct"),
    )
    .map_err(|e| ckpt_err(&state_path, e))?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| ckpt_err(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| ckpt_err(dir, e))
}

/// Writes the optimizer's state with its tensors in name order. burn writes them in the
/// order of a hash map with a random seed, so the same state would land in the file's data
/// section in another order each time; sorted (and with [`Tcn::with_sequential_ids`]'s ids
/// in the names), the same state is the same bytes.
fn save_optimizer(optim: &ModuleOptimizer, path: &Path) -> Result<(), String> {
    use burn_pack::{Reader, Writer};
    let bytes = optim.to_record().into_bytes().map_err(|e| e.to_string())?;
    let reader = Reader::from_bytes(bytes).map_err(|e| e.to_string())?;
    let (scalars, metadata) = (reader.scalars().clone(), reader.metadata().clone());
    let mut tensors = reader.into_tensors().map_err(|e| e.to_string())?;
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut writer = Writer::new(tensors).auto_extension(false);
    for (key, value) in &scalars {
        writer = writer.with_scalar(key, *value);
    }
    for (key, value) in &metadata {
        writer = writer.with_metadata(key, value);
    }
    writer.write_to_file(path).map_err(|e| e.to_string())
}

/// Loads the weights of a checkpoint directory into `model`.
pub fn load_model(dir: &Path, model: Tcn) -> Result<Tcn, TrainError> {
    let path = dir.join(run_layout::MODEL_FILE);
    let record = ModuleRecord::load(&path).map_err(|e| ckpt_err(&path, e))?;
    Ok(model.load_record(record))
}

/// What the convolutions on `device` run on, as checkpoints record it: the flex device's
/// kernels ([`crate::kernels::direct::describe`]: `avx512`, `avx2`, `portable` or `gemm`), else
/// the device's name.
pub(super) fn kernels_name(device: DeviceKind) -> String {
    match device {
        DeviceKind::Flex => crate::kernels::direct::describe().to_string(),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// How [`super::train`] treats the run directory: [`RunMode::New`] refuses a non-empty one,
/// [`RunMode::Replace`] removes it first, [`RunMode::Resume`] continues from
/// `checkpoints/latest` with the configuration the run was started with (a run with no
/// checkpoint yet starts from the beginning).
pub use phasebench_dataset::RunMode;

/// A run directory and the files in it (layout in the module docs).
pub(super) struct RunDir {
    root: PathBuf,
    config: PathBuf,
    pub(super) latest: PathBuf,
    pub(super) best: PathBuf,
    pub(super) metrics: PathBuf,
}

impl RunDir {
    /// Opens `root` for `mode`, checks it against `config`, and writes `config.json`.
    /// Refuses a new run (neither `--force` nor `--resume`) into a directory that holds
    /// anything.
    pub(super) fn check_new(root: &Path, mode: RunMode) -> Result<(), TrainError> {
        let non_empty = std::fs::read_dir(root).is_ok_and(|mut d| d.next().is_some());
        if mode == RunMode::New && non_empty {
            return Err(TrainError::Config(format!(
                "{}: already exists; pass --resume to continue it or --force to start over",
                root.display()
            )));
        }
        Ok(())
    }

    pub(super) fn open(
        root: &Path,
        mode: RunMode,
        config: &TrainConfig,
    ) -> Result<Self, TrainError> {
        let dir = Self {
            root: root.to_path_buf(),
            config: run_layout::config(root),
            latest: run_layout::checkpoint(root, Which::Latest),
            best: run_layout::checkpoint(root, Which::Best),
            metrics: run_layout::metrics(root),
        };
        let non_empty = std::fs::read_dir(root).is_ok_and(|mut d| d.next().is_some());
        match mode {
            RunMode::Resume => {
                let stored: TrainConfig = read_json(&dir.config)?;
                if &stored != config {
                    return Err(TrainError::Config(format!(
                        "{}: --resume with a different configuration than the run was started with",
                        dir.config.display()
                    )));
                }
            }
            RunMode::New => Self::check_new(root, mode)?,
            RunMode::Replace if non_empty => {
                std::fs::remove_dir_all(root).map_err(|e| ckpt_err(root, e))?;
            }
            RunMode::Replace => {}
        }
        std::fs::create_dir_all(root).map_err(|e| ckpt_err(root, e))?;
        std::fs::write(
            &dir.config,
            serde_json::to_vec_pretty(config).expect("plain struct"),
        )
        .map_err(|e| ckpt_err(&dir.config, e))?;
        Ok(dir)
    }

    /// The state of `checkpoints/latest`, if there is one, for `--resume` in a process whose
    /// convolutions run on `kernels` ([`kernels_name`]): refused if the checkpoint records
    /// other ones (checkpoints from before the record are taken as they are).
    pub(super) fn resumable_state(
        &self,
        kernels: &str,
    ) -> Result<Option<CheckpointState>, TrainError> {
        let path = self.latest.join(run_layout::STATE_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let state: CheckpointState = read_json(&path)?;
        match &state.kernels {
            Some(was) if was != kernels => Err(TrainError::KernelsChanged {
                checkpoint: path,
                was: was.clone(),
                now: kernels.to_string(),
            }),
            _ => Ok(Some(state)),
        }
    }

    /// The weights and optimizer of `checkpoints/latest` (whose state is `state`), and the
    /// metrics of the epochs it completed.
    pub(super) fn load_latest(
        &self,
        model: Tcn,
        optim: ModuleOptimizer,
        state: &CheckpointState,
    ) -> Result<(Tcn, ModuleOptimizer, Vec<EpochMetrics>), TrainError> {
        let model = load_model(&self.latest, model)?;
        let path = self.latest.join(run_layout::OPTIMIZER_FILE);
        let optim =
            optim.load_record(OptimizerRecord::load(&path).map_err(|e| ckpt_err(&path, e))?);
        let metrics = read_metrics(&self.root)?
            .into_iter()
            .filter(|m| m.epoch <= state.epoch)
            .collect();
        Ok((model, optim, metrics))
    }

    /// What survives a failure now: the latest checkpoint, or none.
    pub(super) fn surviving_checkpoint(&self) -> String {
        if self.latest.exists() {
            self.latest.display().to_string()
        } else {
            "none yet".into()
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, TrainError> {
    let bytes = std::fs::read(path).map_err(|e| ckpt_err(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| ckpt_err(path, e))
}
