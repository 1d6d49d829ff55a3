//! MCAP rollout logs: one closed-loop benchmark trial per file, in the episode logs' layout
//! (so that Foxglove, rerun and [`crate::episode_log::read_episode_log`] open them) with the
//! robot step as the phase:
//! - `/camera_<v>/image`, `/camera_<v>/calibration`, `/tf`: the robot camera (view `v`, the
//!   dataset's robot view) at each step;
//! - `/ground_truth`: `{phase: step, count}`, the world's count when the image was taken;
//! - `/scene`: the world's [`SceneState`] at each step (with the robot's pose for counting);
//! - `/rollout/step`: JSON ([`ROLLOUT_STEP_SCHEMA_NAME`], [`RolloutStep`]): the policy's nearest
//!   reference frame, its distance to the goal frame, the action taken, the robot's path so far.
//!
//! A metadata record `phasebench.rollout` names the suite, trial, seeds, embedder and outcome.
//! Log time of step `s` is `s` seconds.

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::messages::{CameraCalibration, CompressedImage, FrameTransform};
use serde::{Deserialize, Serialize};

use crate::episode_log::{
    Channels, EpisodeLog, GROUND_TRUTH_TOPIC, GroundTruth, LoggedImage, NANOS_PER_PHASE,
    SCENE_TOPIC, TF_TOPIC, calibration_topic, create_writer, finish_writer, image_topic,
    read_episode_log,
};
use crate::error::{DatasetError, Result};
use crate::frame::{Camera, FrameKey};
use crate::scene::SceneState;

/// Name of the metadata record of a rollout log.
pub const ROLLOUT_METADATA: &str = "phasebench.rollout";
/// Topic of the policy's per-step record.
pub const ROLLOUT_STEP_TOPIC: &str = "/rollout/step";
/// Schema name of [`RolloutStep`].
pub const ROLLOUT_STEP_SCHEMA_NAME: &str = "phasebench.RolloutStep";

/// The policy's record of one step, as logged on [`ROLLOUT_STEP_TOPIC`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RolloutStep {
    /// Step index.
    pub step: u16,
    /// Nearest reference frame (phase).
    pub nearest: u16,
    /// The goal frame.
    pub goal: u16,
    /// Embedding distance to the goal frame.
    pub distance_to_goal: f32,
    /// What the robot then did (`remove`, `spread`, `pour_in`, `pour_out`, `stop`, ...).
    pub action: String,
    /// Ground-truth count when the image was taken.
    pub count: u32,
    /// The robot's position on the floor (counting; the origin for pouring).
    pub robot: [f32; 2],
    /// The robot's path driven so far (counting).
    pub driven: Vec<[f32; 2]>,
}

/// One step to log.
pub struct RolloutFrameInput<'a> {
    /// The policy's record.
    pub step: RolloutStep,
    /// The robot camera's PNG.
    pub png: &'a [u8],
    /// The camera.
    pub camera: &'a Camera,
    /// The world.
    pub scene: &'a SceneState,
}

/// What is needed to write one rollout's log.
pub struct RolloutLogInput<'a> {
    /// `phasebench.rollout` metadata (suite, trial, seeds, embedder, outcome, ...).
    pub metadata: BTreeMap<String, String>,
    /// The robot camera's view index (the dataset's robot view).
    pub view: u16,
    /// Image `[width, height]`.
    pub size: [u32; 2],
    /// Every step, in order.
    pub frames: Vec<RolloutFrameInput<'a>>,
}

/// Writes a rollout log to `path` (the caller renames it into place).
pub fn write_rollout_log(path: &Path, input: &RolloutLogInput<'_>) -> Result<()> {
    let err = |e: mcap::McapError| DatasetError::mcap(path, e);
    let mut writer = create_writer(path)?;
    writer
        .write_metadata(&mcap::records::Metadata {
            name: ROLLOUT_METADATA.to_string(),
            metadata: input.metadata.clone(),
        })
        .map_err(err)?;
    let mut channels = Channels::new();
    channels
        .add::<CompressedImage, _>(&mut writer, &image_topic(input.view))
        .map_err(err)?;
    channels
        .add::<CameraCalibration, _>(&mut writer, &calibration_topic(input.view))
        .map_err(err)?;
    channels
        .add::<FrameTransform, _>(&mut writer, TF_TOPIC)
        .map_err(err)?;
    channels
        .add_ground_truth_and_scene(&mut writer)
        .map_err(err)?;
    let step_schema =
        serde_json::to_value(schemars::schema_for!(RolloutStep)).expect("schemas serialize");
    channels
        .add_json(
            &mut writer,
            ROLLOUT_STEP_TOPIC,
            ROLLOUT_STEP_SCHEMA_NAME,
            &step_schema,
        )
        .map_err(err)?;
    for frame in &input.frames {
        let step = frame.step.step;
        let image = LoggedImage {
            key: FrameKey {
                episode: 0,
                view: input.view,
                phase: step,
            },
            png: frame.png,
            camera: frame.camera,
        };
        channels
            .write_camera(&mut writer, &image, input.size)
            .map_err(err)?;
        let gt = GroundTruth {
            phase: step,
            count: frame.step.count,
        };
        channels
            .write(&mut writer, GROUND_TRUTH_TOPIC, step, &json(&gt))
            .map_err(err)?;
        channels
            .write(&mut writer, SCENE_TOPIC, step, &json(frame.scene))
            .map_err(err)?;
        channels
            .write(&mut writer, ROLLOUT_STEP_TOPIC, step, &json(&frame.step))
            .map_err(err)?;
    }
    finish_writer(path, writer)
}

fn json<T: Serialize>(value: &T) -> Vec<u8> {
    serde_json::to_vec(value).expect("plain structs serialize")
}

/// A rollout log as read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RolloutLog {
    /// The `phasebench.rollout` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Images, cameras, ground truth and scenes, by step (as an episode log's phases).
    pub frames: EpisodeLog,
    /// The policy's records, by step.
    pub steps: BTreeMap<u16, RolloutStep>,
}

/// Whether the MCAP file at `path` is a rollout log (has a `phasebench.rollout` record).
pub fn is_rollout_log(path: &Path) -> Result<bool> {
    Ok(!read_metadata(path)?.is_empty())
}

fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let summary = mcap::Summary::read(&bytes)
        .map_err(|e| DatasetError::mcap(path, format!("not a readable MCAP file: {e}")))?
        .ok_or_else(|| DatasetError::mcap(path, "MCAP file has no summary section"))?;
    for index in &summary.metadata_indexes {
        let record = mcap::read::metadata(&bytes, index)
            .map_err(|e| DatasetError::mcap(path, format!("bad metadata record: {e}")))?;
        if record.name == ROLLOUT_METADATA {
            return Ok(record.metadata);
        }
    }
    Ok(BTreeMap::new())
}

/// Reads a whole rollout log.
pub fn read_rollout_log(path: &Path) -> Result<RolloutLog> {
    let metadata = read_metadata(path)?;
    if metadata.is_empty() {
        return Err(DatasetError::mcap(
            path,
            format!("no {ROLLOUT_METADATA} metadata record: not a rollout log"),
        ));
    }
    let frames = read_episode_log(path)?;
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| DatasetError::mcap(path, format!("cannot read messages: {e}")))?;
    let mut steps = BTreeMap::new();
    for message in stream {
        let message =
            message.map_err(|e| DatasetError::mcap(path, format!("cannot read messages: {e}")))?;
        if message.channel.topic == ROLLOUT_STEP_TOPIC {
            let step: RolloutStep = serde_json::from_slice(&message.data).map_err(|e| {
                DatasetError::mcap(
                    path,
                    format!(
                        "{ROLLOUT_STEP_TOPIC} at {} s is not a {ROLLOUT_STEP_SCHEMA_NAME}: {e}",
                        message.log_time / NANOS_PER_PHASE
                    ),
                )
            })?;
            steps.insert(step.step, step);
        }
    }
    Ok(RolloutLog {
        metadata,
        frames,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Cup, PouringScene};

    #[test]
    fn a_rollout_log_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trial.mcap");
        let camera = Camera {
            world_from_camera: [
                1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3, 0.0, 0.0, 0.0, 1.0,
            ],
            intrinsics: Camera::pinhole_intrinsics(4, 4, 1.0),
        };
        let scene = SceneState::Pouring(PouringScene {
            phase: 0,
            particles_in_cup: 1,
            cup: Cup {
                rx: 0.04,
                ry: 0.04,
                height: 0.1,
                yaw: 0.0,
                color: [1.0; 4],
            },
            particle_radius: 0.0045,
            particle_color: [1.0; 4],
            particles: vec![[0.0, 0.0, 0.01]],
        });
        let png = crate::image::encode_png(&[0u8; 48], 4, 4).unwrap();
        let frames = (0..3u16)
            .map(|s| RolloutFrameInput {
                step: RolloutStep {
                    step: s,
                    nearest: s,
                    goal: 2,
                    distance_to_goal: 2.0 - f32::from(s),
                    action: if s == 2 { "stop" } else { "pour_in" }.into(),
                    count: u32::from(s) * 15,
                    robot: [0.0; 2],
                    driven: Vec::new(),
                },
                png: &png,
                camera: &camera,
                scene: &scene,
            })
            .collect();
        let metadata = BTreeMap::from([("trial".to_string(), "7".to_string())]);
        write_rollout_log(
            &path,
            &RolloutLogInput {
                metadata: metadata.clone(),
                view: 3,
                size: [4, 4],
                frames,
            },
        )
        .unwrap();
        assert!(is_rollout_log(&path).unwrap());
        let log = read_rollout_log(&path).unwrap();
        assert_eq!(log.metadata, metadata);
        assert_eq!(log.steps.len(), 3);
        assert_eq!(log.steps[&2].action, "stop");
        assert_eq!(log.frames.images.len(), 3);
        assert_eq!(log.frames.ground_truth[&1], 15);
        assert_eq!(log.frames.scene.len(), 3);
        // A truncated log is reported by name.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_rollout_log(&path).unwrap_err().to_string();
        assert!(e.contains("trial.mcap"), "{e}");
    }
}
