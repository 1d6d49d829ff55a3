//! The records a writer takes and a reader gives back.

use serde::{Deserialize, Serialize};

/// A camera's pose and intrinsics when it took a picture.
///
/// Camera axes follow the OpenCV/Foxglove convention: +x right, +y down, +z forward (into the
/// image). Distances in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// `world_from_camera`, a 4x4 rigid transform, row-major: a point `p_cam` in camera
    /// coordinates is at `M · [p_cam, 1]` in the world.
    pub world_from_camera: [f32; 16],
    /// The 3x3 pinhole intrinsic matrix `K`, row-major: `[fx, 0, cx, 0, fy, cy, 0, 0, 1]`, in
    /// pixels.
    pub intrinsics: [f32; 9],
}

impl Camera {
    /// Pinhole intrinsics for an image of `width`x`height` with the given vertical field of view.
    pub fn pinhole_intrinsics(width: u32, height: u32, fov_y_radians: f32) -> [f32; 9] {
        #[expect(clippy::cast_precision_loss, reason = "image sizes are far below 2^24")]
        let (w, h) = (width as f32, height as f32);
        let fy = 0.5 * h / (0.5 * fov_y_radians).tan();
        [fy, 0.0, 0.5 * w, 0.0, fy, 0.5 * h, 0.0, 0.0, 1.0]
    }

    /// Camera position in the world (the translation column of `world_from_camera`).
    pub fn position(&self) -> [f32; 3] {
        let m = &self.world_from_camera;
        [m[3], m[7], m[11]]
    }
}

/// One picture handed to the writer: a view of an episode at a phase, as raw pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Camera index.
    pub view: u16,
    /// Phase index, `0..num_phases`.
    pub phase: u16,
    /// Row-major RGB pixels, `[height, width, 3]`, `u8`.
    pub rgb: Vec<u8>,
    /// Ground truth: objects in the area (counting) or particles in the cup (pouring).
    pub count: u32,
    /// The camera when the picture was taken.
    pub camera: Camera,
}

/// A whole episode: every (view, phase) picture plus the per-phase scene state.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Episode id, unique in the dataset.
    pub id: u64,
    /// Split it belongs to.
    pub split: String,
    /// Seed the episode was generated from.
    pub seed: u64,
    /// Every randomized parameter of the episode (colours, textures, lights, shapes, ...).
    pub randomization: serde_json::Value,
    /// One picture per (view, phase); any order.
    pub frames: Vec<Frame>,
    /// Scene state per phase (objects and their poses, the cup and its particles...),
    /// `num_phases` entries in phase order.
    pub scene: Vec<crate::scene::SceneState>,
}

/// The key of a row: which episode, camera and phase it shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct FrameKey {
    /// Episode id.
    pub episode: u64,
    /// Camera index.
    pub view: u16,
    /// Phase index.
    pub phase: u16,
}

impl std::fmt::Display for FrameKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "(episode {}, view {}, phase {})",
            self.episode, self.view, self.phase
        )
    }
}

/// One Parquet row as read back: every column of the schema.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Episode id.
    pub episode_id: u64,
    /// Split name.
    pub split: String,
    /// Task name.
    pub task: String,
    /// Camera index.
    pub view: u16,
    /// Whether the camera is the robot's sensor.
    pub is_robot_view: bool,
    /// Phase index.
    pub phase: u16,
    /// Phases per sequence.
    pub num_phases: u16,
    /// The PNG-encoded image.
    pub png: Vec<u8>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Ground-truth count.
    pub count: u32,
    /// The camera.
    pub camera: Camera,
    /// The episode's randomization parameters, as JSON text.
    pub randomization: String,
    /// The episode's seed.
    pub seed: u64,
}

impl FrameRow {
    /// The row's key.
    pub fn key(&self) -> FrameKey {
        FrameKey {
            episode: self.episode_id,
            view: self.view,
            phase: self.phase,
        }
    }
}
