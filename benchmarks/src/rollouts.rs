//! `--log-rollouts DIR`: each trial as an MCAP rollout log
//! ([`phasebench_dataset::rollout_log`]), `DIR/<suite>-trial-<index>.mcap`, which
//! `phasebench viz` turns into a rerun recording.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_dataset::rollout_log::{
    RolloutFrameInput, RolloutLogInput, RolloutStep, write_rollout_log,
};
use phasebench_eval::harness::{ROBOT_VIEW, Rollout, TrialRecord};

use crate::results::RunContext;

/// A rollout log that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("rollout log {}: {message}", path.display())]
pub struct RolloutError {
    /// The log.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// The log of trial `index` of `suite` under `dir`.
pub fn log_path(dir: &Path, suite: &str, index: u64) -> PathBuf {
    dir.join(format!("{suite}-trial-{index:06}.mcap"))
}

/// Writes one trial's rollout log (a temporary name, then renamed).
pub fn write(
    dir: &Path,
    ctx: &RunContext<'_>,
    record: &TrialRecord,
    rollout: &Rollout,
) -> Result<(), RolloutError> {
    let spec = &ctx.suite.spec;
    let path = log_path(dir, &spec.id, record.spec.index);
    let fail = |message: String| RolloutError {
        path: path.clone(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
    let size = spec.image_size;
    let pngs = rollout
        .frames
        .iter()
        .map(|f| phasebench_dataset::image::encode_png(&f.image, size, size))
        .collect::<Result<Vec<_>, _>>()
        .map_err(fail)?;
    let frames = rollout
        .frames
        .iter()
        .zip(&record.steps)
        .zip(&pngs)
        .enumerate()
        .map(|(i, ((frame, step), png))| RolloutFrameInput {
            step: RolloutStep {
                step: u16::try_from(i).expect("capped steps"),
                nearest: step.nearest,
                goal: record.spec.goal_phase,
                distance_to_goal: step.distance_to_goal,
                action: step.action.clone(),
                count: step.count,
                robot: step.robot,
                driven: frame.driven.clone(),
            },
            png,
            camera: &frame.camera,
            scene: &frame.scene,
        })
        .collect();
    let metadata = BTreeMap::from([
        ("suite_id".to_string(), spec.id.clone()),
        ("suite_sha256".to_string(), ctx.suite.sha256.clone()),
        ("task".to_string(), spec.task.as_str().to_string()),
        ("trial".to_string(), record.spec.index.to_string()),
        ("world_seed".to_string(), record.spec.seed.to_string()),
        (
            "reference_seed".to_string(),
            ctx.reference_seeds[record.spec.reference].to_string(),
        ),
        ("embedder".to_string(), ctx.embedder.name.clone()),
        ("goal_phase".to_string(), record.spec.goal_phase.to_string()),
        ("goal_count".to_string(), record.spec.goal_count.to_string()),
        (
            "initial_count".to_string(),
            record.initial_count.to_string(),
        ),
        ("final_count".to_string(), record.final_count.to_string()),
        ("stop_reason".to_string(), record.stop.name().to_string()),
        (
            "phasebench_version".to_string(),
            ctx.provenance.phasebench_version.clone(),
        ),
        ("git_commit".to_string(), ctx.provenance.git_commit.clone()),
    ]);
    let partial = phasebench_dataset::fsutil::partial_path(&path);
    write_rollout_log(
        &partial,
        &RolloutLogInput {
            metadata,
            view: ROBOT_VIEW,
            size: [size, size],
            frames,
        },
    )
    .map_err(|e| fail(e.to_string()))?;
    std::fs::rename(&partial, &path).map_err(|e| fail(e.to_string()))
}
