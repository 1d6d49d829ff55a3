//! MCAP episode logs: one file per episode, readable by Foxglove and rerun without a converter.
//!
//! Channels (protobuf, Foxglove's well-known schemas unless noted):
//! - `/camera_<v>/image`: `foxglove.CompressedImage` (PNG), one per phase, frame `camera_<v>`;
//! - `/camera_<v>/calibration`: `foxglove.CameraCalibration`, one per phase;
//! - `/tf`: `foxglove.FrameTransform` `world -> camera_<v>`, one per view and phase;
//! - `/ground_truth`: JSON (`phasebench.GroundTruth`), `{phase, count}` per phase;
//! - `/scene`: JSON (`phasebench.SceneState`, [`crate::scene::SceneState`] with its JSON Schema),
//!   the generator's scene state per phase. A log whose scene does not parse is an error naming
//!   the file.
//!
//! Log time of phase `p` is `p` seconds (synthetic, so that files are reproducible). A metadata
//! record `phasebench.episode` names the episode. Chunked, zstd-compressed.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufWriter;
use std::path::Path;

use foxglove::messages::{
    CameraCalibration, CompressedImage, FrameTransform, Quaternion, Timestamp, Vector3,
};
use foxglove::{Decode, Encode};
use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::frame::{Camera, FrameKey};
use crate::info::{DatasetInfo, FORMAT_VERSION};
use crate::scene::{SCENE_SCHEMA_NAME, SceneState, scene_json_schema};

/// Name of the metadata record that identifies the episode.
pub const EPISODE_METADATA: &str = "phasebench.episode";
/// Topic of the ground-truth channel.
pub const GROUND_TRUTH_TOPIC: &str = "/ground_truth";
/// Topic of the scene-state channel.
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the camera transforms.
pub const TF_TOPIC: &str = "/tf";
/// Root frame of every transform.
pub const WORLD_FRAME: &str = "world";

/// Frame id of camera `view`.
pub fn camera_frame(view: u16) -> String {
    format!("camera_{view}")
}
/// Image topic of camera `view`.
pub fn image_topic(view: u16) -> String {
    format!("/camera_{view}/image")
}
/// Calibration topic of camera `view`.
pub fn calibration_topic(view: u16) -> String {
    format!("/camera_{view}/calibration")
}

pub(crate) const NANOS_PER_PHASE: u64 = 1_000_000_000;

/// Ground truth of one phase, as logged on [`GROUND_TRUTH_TOPIC`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Phase index.
    pub phase: u16,
    /// Objects in the area / particles in the cup.
    pub count: u32,
}

/// One picture to log.
pub struct LoggedImage<'a> {
    /// Which (episode, view, phase).
    pub key: FrameKey,
    /// PNG bytes.
    pub png: &'a [u8],
    /// The camera.
    pub camera: &'a Camera,
}

/// What is needed to write one episode's log.
pub struct EpisodeLogInput<'a> {
    /// The dataset the episode belongs to.
    pub info: &'a DatasetInfo,
    /// Episode id.
    pub episode: u64,
    /// Split name.
    pub split: &'a str,
    /// Episode seed.
    pub seed: u64,
    /// Every picture, sorted by (view, phase).
    pub images: Vec<LoggedImage<'a>>,
    /// Ground truth, one per phase.
    pub ground_truth: Vec<GroundTruth>,
    /// Scene state, one per phase.
    pub scene: &'a [SceneState],
    /// The episode's randomization record (shapes, colours, ...), stored in the metadata so that
    /// a log alone can be visualized.
    pub randomization: &'a serde_json::Value,
}

pub(crate) fn timestamp(phase: u16) -> Timestamp {
    Timestamp::new(u32::from(phase), 0)
}

/// `world_from_camera` rotation as a unit quaternion `(x, y, z, w)`.
pub(crate) fn rotation_to_quaternion(m: &[f32; 16]) -> Quaternion {
    let r = |i: usize, j: usize| f64::from(m[i * 4 + j]);
    let trace = r(0, 0) + r(1, 1) + r(2, 2);
    let (x, y, z, w);
    if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        w = 0.25 * s;
        x = (r(2, 1) - r(1, 2)) / s;
        y = (r(0, 2) - r(2, 0)) / s;
        z = (r(1, 0) - r(0, 1)) / s;
    } else if r(0, 0) > r(1, 1) && r(0, 0) > r(2, 2) {
        let s = (1.0 + r(0, 0) - r(1, 1) - r(2, 2)).sqrt() * 2.0;
        w = (r(2, 1) - r(1, 2)) / s;
        x = 0.25 * s;
        y = (r(0, 1) + r(1, 0)) / s;
        z = (r(0, 2) + r(2, 0)) / s;
    } else if r(1, 1) > r(2, 2) {
        let s = (1.0 + r(1, 1) - r(0, 0) - r(2, 2)).sqrt() * 2.0;
        w = (r(0, 2) - r(2, 0)) / s;
        x = (r(0, 1) + r(1, 0)) / s;
        y = 0.25 * s;
        z = (r(1, 2) + r(2, 1)) / s;
    } else {
        let s = (1.0 + r(2, 2) - r(0, 0) - r(1, 1)).sqrt() * 2.0;
        w = (r(1, 0) - r(0, 1)) / s;
        x = (r(0, 2) + r(2, 0)) / s;
        y = (r(1, 2) + r(2, 1)) / s;
        z = 0.25 * s;
    }
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    Quaternion {
        x: x / norm,
        y: y / norm,
        z: z / norm,
        w: w / norm,
    }
}

pub(crate) fn encode<T: Encode>(msg: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    msg.encode(&mut buf).expect("a Vec grows as needed");
    buf
}

/// Channel ids of one writer, by topic.
pub(crate) struct Channels {
    ids: BTreeMap<String, u16>,
    sequence: u32,
}

impl Channels {
    pub(crate) fn add<T: Encode, W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        topic: &str,
    ) -> mcap::McapResult<()> {
        let schema = T::get_schema().expect("Foxglove schemas are known");
        let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        let id = writer.add_channel(
            schema_id,
            topic,
            &T::get_message_encoding(),
            &BTreeMap::new(),
        )?;
        self.ids.insert(topic.to_string(), id);
        Ok(())
    }

    pub(crate) fn add_json<W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        topic: &str,
        schema_name: &str,
        json_schema: &serde_json::Value,
    ) -> mcap::McapResult<()> {
        let schema_id = writer.add_schema(
            schema_name,
            "jsonschema",
            json_schema.to_string().as_bytes(),
        )?;
        let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.ids.insert(topic.to_string(), id);
        Ok(())
    }

    pub(crate) fn write<W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        topic: &str,
        phase: u16,
        data: &[u8],
    ) -> mcap::McapResult<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[topic],
            sequence: self.sequence,
            log_time: u64::from(phase) * NANOS_PER_PHASE,
            publish_time: u64::from(phase) * NANOS_PER_PHASE,
        };
        self.sequence += 1;
        writer.write_to_known_channel(&header, data)
    }
}

/// The `phasebench.episode` metadata record of a log.
fn episode_metadata(input: &EpisodeLogInput<'_>) -> mcap::records::Metadata {
    let info = input.info;
    let metadata = BTreeMap::from([
        ("episode_id".to_string(), input.episode.to_string()),
        ("split".to_string(), input.split.to_string()),
        ("task".to_string(), info.task.as_str().to_string()),
        ("seed".to_string(), input.seed.to_string()),
        ("num_phases".to_string(), info.num_phases.to_string()),
        ("num_views".to_string(), info.views.len().to_string()),
        ("dataset".to_string(), info.name.clone()),
        ("format_version".to_string(), FORMAT_VERSION.to_string()),
        (
            "randomization".to_string(),
            serde_json::to_string(input.randomization).expect("JSON serializes"),
        ),
    ]);
    mcap::records::Metadata {
        name: EPISODE_METADATA.to_string(),
        metadata,
    }
}

impl Channels {
    /// Registers every channel of an episode log of `info`'s views.
    fn register<W: std::io::Write + std::io::Seek>(
        writer: &mut mcap::Writer<W>,
        info: &DatasetInfo,
    ) -> mcap::McapResult<Self> {
        let mut channels = Self::new();
        for view in &info.views {
            channels.add::<CompressedImage, _>(writer, &image_topic(view.index))?;
            channels.add::<CameraCalibration, _>(writer, &calibration_topic(view.index))?;
        }
        channels.add::<FrameTransform, _>(writer, TF_TOPIC)?;
        channels.add_ground_truth_and_scene(writer)?;

        Ok(channels)
    }

    /// The `/ground_truth` and `/scene` JSON channels.
    pub(crate) fn add_ground_truth_and_scene<W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
    ) -> mcap::McapResult<()> {
        self.add_json(
            writer,
            GROUND_TRUTH_TOPIC,
            "phasebench.GroundTruth",
            &serde_json::json!({
                "type": "object",
                "properties": {"phase": {"type": "integer"}, "count": {"type": "integer"}},
                "required": ["phase", "count"]
            }),
        )?;
        self.add_json(writer, SCENE_TOPIC, SCENE_SCHEMA_NAME, &scene_json_schema())
    }

    /// An empty set of channels.
    pub(crate) fn new() -> Self {
        Self {
            ids: BTreeMap::new(),
            sequence: 0,
        }
    }

    /// The transform, calibration and image of one picture `[width, height]`.
    pub(crate) fn write_camera<W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        image: &LoggedImage<'_>,
        [width, height]: [u32; 2],
    ) -> mcap::McapResult<()> {
        let phase = image.key.phase;
        let view = image.key.view;
        let frame_id = camera_frame(view);
        let m = &image.camera.world_from_camera;
        let tf = FrameTransform {
            timestamp: Some(timestamp(phase)),
            parent_frame_id: WORLD_FRAME.to_string(),
            child_frame_id: frame_id.clone(),
            translation: Some(Vector3 {
                x: f64::from(m[3]),
                y: f64::from(m[7]),
                z: f64::from(m[11]),
            }),
            rotation: Some(rotation_to_quaternion(m)),
        };
        self.write(writer, TF_TOPIC, phase, &encode(&tf))?;
        let k: Vec<f64> = image
            .camera
            .intrinsics
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let calibration = CameraCalibration {
            timestamp: Some(timestamp(phase)),
            frame_id: frame_id.clone(),
            width,
            height,
            distortion_model: "plumb_bob".to_string(),
            d: vec![0.0; 5],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
            ],
            k,
        };
        self.write(
            writer,
            &calibration_topic(view),
            phase,
            &encode(&calibration),
        )?;
        let compressed = CompressedImage {
            timestamp: Some(timestamp(phase)),
            frame_id,
            data: image.png.to_vec().into(),
            format: "png".to_string(),
        };
        self.write(writer, &image_topic(view), phase, &encode(&compressed))?;
        Ok(())
    }
}

/// Opens an MCAP writer on `path` with the logs' options (chunked, zstd).
pub(crate) fn create_writer(path: &Path) -> Result<mcap::Writer<BufWriter<std::fs::File>>> {
    let file = std::fs::File::create(path).map_err(|e| DatasetError::io(path, e))?;
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .profile("")
        .library(format!("phasebench-dataset format {FORMAT_VERSION}"))
        .create(BufWriter::new(file))
        .map_err(|e| DatasetError::mcap(path, e))
}

/// Finishes an MCAP writer and syncs its file.
pub(crate) fn finish_writer(
    path: &Path,
    mut writer: mcap::Writer<BufWriter<std::fs::File>>,
) -> Result<()> {
    writer.finish().map_err(|e| DatasetError::mcap(path, e))?;
    let file = writer
        .into_inner()
        .into_inner()
        .map_err(|e| DatasetError::io(path, e.into_error()))?;
    file.sync_all().map_err(|e| DatasetError::io(path, e))
}

/// Writes the episode log to `path` (the caller renames it into place).
pub fn write_episode_log(path: &Path, input: &EpisodeLogInput<'_>) -> Result<()> {
    let err = |e: mcap::McapError| DatasetError::mcap(path, e);
    let mut writer = create_writer(path)?;
    writer
        .write_metadata(&episode_metadata(input))
        .map_err(err)?;
    let info = input.info;
    let mut channels = Channels::register(&mut writer, info).map_err(err)?;

    // Messages in log-time order: per phase, every camera, then ground truth and scene.
    for phase in 0..info.num_phases {
        for image in input.images.iter().filter(|i| i.key.phase == phase) {
            channels
                .write_camera(&mut writer, image, [info.image.width, info.image.height])
                .map_err(err)?;
        }
        if let Some(gt) = input.ground_truth.iter().find(|g| g.phase == phase) {
            let json = serde_json::to_vec(gt).expect("plain struct");
            channels
                .write(&mut writer, GROUND_TRUTH_TOPIC, phase, &json)
                .map_err(err)?;
        }
        if let Some(scene) = input.scene.get(usize::from(phase)) {
            let json = serde_json::to_vec(scene).expect("plain struct");
            channels
                .write(&mut writer, SCENE_TOPIC, phase, &json)
                .map_err(err)?;
        }
    }
    finish_writer(path, writer)
}

/// An episode log as read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeLog {
    /// The `phasebench.episode` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// PNG bytes per (view, phase).
    pub images: BTreeMap<(u16, u16), Vec<u8>>,
    /// Views that have a calibration per phase: (view, phase).
    pub calibrations: BTreeSet<(u16, u16)>,
    /// Camera transforms logged: (view, phase).
    pub transforms: BTreeSet<(u16, u16)>,
    /// Ground truth per phase.
    pub ground_truth: BTreeMap<u16, u32>,
    /// Scene state per phase.
    pub scene: BTreeMap<u16, SceneState>,
    /// Camera poses per (view, phase): world translation and rotation quaternion (x, y, z, w)
    /// of the OpenCV camera frame.
    pub poses: BTreeMap<(u16, u16), ([f64; 3], [f64; 4])>,
    /// Camera intrinsics per (view, phase): row-major K, width, height.
    pub intrinsics: BTreeMap<(u16, u16), ([f64; 9], u32, u32)>,
}

impl EpisodeLog {
    /// The episode id from the metadata record.
    pub fn episode_id(&self) -> Option<u64> {
        self.metadata.get("episode_id")?.parse().ok()
    }
}

fn parse_view(topic: &str, suffix: &str) -> Option<u16> {
    topic
        .strip_prefix("/camera_")?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}

/// Reads and decodes a whole episode log.
pub fn read_episode_log(path: &Path) -> Result<EpisodeLog> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let err =
        |what: &str, e: &dyn std::fmt::Display| DatasetError::mcap(path, format!("{what}: {e}"));
    let summary = mcap::Summary::read(&bytes)
        .map_err(|e| err("not a readable MCAP file (truncated or corrupt?)", &e))?
        .ok_or_else(|| DatasetError::mcap(path, "MCAP file has no summary section"))?;
    let mut log = EpisodeLog::default();
    for index in &summary.metadata_indexes {
        let record =
            mcap::read::metadata(&bytes, index).map_err(|e| err("bad metadata record", &e))?;
        if record.name == EPISODE_METADATA {
            log.metadata = record.metadata;
        }
    }
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| err("cannot read messages", &e))?;
    for message in stream {
        let message = message.map_err(|e| err("cannot read messages", &e))?;
        let topic = message.channel.topic.as_str();
        let decode_err =
            |e: &dyn std::fmt::Display| err(&format!("message on {topic} does not decode"), e);
        let phase = u16::try_from(message.log_time / NANOS_PER_PHASE).unwrap_or(u16::MAX);
        if let Some(view) = parse_view(topic, "/image") {
            let image =
                CompressedImage::decode(message.data.as_ref()).map_err(|e| decode_err(&e))?;
            if image.format != "png" {
                return Err(DatasetError::mcap(
                    path,
                    format!("{topic}: image format {:?}, expected png", image.format),
                ));
            }
            log.images.insert((view, phase), image.data.to_vec());
        } else if let Some(view) = parse_view(topic, "/calibration") {
            let c = CameraCalibration::decode(message.data.as_ref()).map_err(|e| decode_err(&e))?;
            if let Ok(k) = <[f64; 9]>::try_from(c.k.as_slice()) {
                log.intrinsics.insert((view, phase), (k, c.width, c.height));
            }
            log.calibrations.insert((view, phase));
        } else if topic == TF_TOPIC {
            let tf = FrameTransform::decode(message.data.as_ref()).map_err(|e| decode_err(&e))?;
            if let Some(view) = tf
                .child_frame_id
                .strip_prefix("camera_")
                .and_then(|v| v.parse().ok())
            {
                let t = tf.translation.map_or([0.0; 3], |t| [t.x, t.y, t.z]);
                let q = tf
                    .rotation
                    .map_or([0.0, 0.0, 0.0, 1.0], |q| [q.x, q.y, q.z, q.w]);
                log.poses.insert((view, phase), (t, q));
                log.transforms.insert((view, phase));
            }
        } else if topic == GROUND_TRUTH_TOPIC {
            let gt: GroundTruth =
                serde_json::from_slice(&message.data).map_err(|e| decode_err(&e))?;
            log.ground_truth.insert(gt.phase, gt.count);
        } else if topic == SCENE_TOPIC {
            let scene: SceneState = serde_json::from_slice(&message.data).map_err(|e| {
                let written = log
                    .metadata
                    .get("format_version")
                    .map_or("?", String::as_str);
                err(
                    &format!(
                        "{topic}: phase {phase} is not a {SCENE_SCHEMA_NAME} of format \
                         {FORMAT_VERSION} (the log was written in format {written}; scenes are \
                         typed since 1.1: regenerate older data)"
                    ),
                    &e,
                )
            })?;
            log.scene.insert(phase, scene);
        }
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_known_rotations() {
        let identity = [
            1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
        ];
        let q = rotation_to_quaternion(&identity);
        assert!((q.w - 1.0).abs() < 1e-9 && q.x.abs() < 1e-9);
        // 180 degrees about x: y -> -y, z -> -z.
        let flip_x = [
            1., 0., 0., 0., 0., -1., 0., 0., 0., 0., -1., 0., 0., 0., 0., 1.,
        ];
        let q = rotation_to_quaternion(&flip_x);
        assert!((q.x.abs() - 1.0).abs() < 1e-9 && q.w.abs() < 1e-9);
        // 90 degrees about z.
        let rot_z = [
            0., -1., 0., 0., 1., 0., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
        ];
        let q = rotation_to_quaternion(&rot_z);
        let half = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q.z - half).abs() < 1e-9 && (q.w - half).abs() < 1e-9);
    }
}
