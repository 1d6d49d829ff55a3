//! What the renderer draws: surfaces with procedural patterns, the light, mesh instances and
//! their materials, and one shot (a scene seen from a camera).

use std::sync::Arc;

use glam::Mat4;
use phasebench_dataset::Camera;
use serde::{Deserialize, Serialize};

use super::Mesh;

/// A procedural surface pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// One colour.
    Solid,
    /// Checkerboard.
    Checker,
    /// Diagonal stripes.
    Stripes,
    /// Smooth value noise.
    Noise,
    /// Concentric rings (reserved for out-of-distribution scenes).
    Rings,
    /// Polka dots (reserved for out-of-distribution scenes).
    Dots,
}

impl Pattern {
    pub(super) fn code(self) -> f32 {
        match self {
            Self::Solid => 0.0,
            Self::Checker => 1.0,
            Self::Stripes => 2.0,
            Self::Noise => 3.0,
            Self::Rings => 4.0,
            Self::Dots => 5.0,
        }
    }
}

/// A textured surface: a pattern mixing two colours at a spatial scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// The pattern.
    pub pattern: Pattern,
    /// First colour, linear RGB in [0, 1].
    pub color_a: [f32; 3],
    /// Second colour.
    pub color_b: [f32; 3],
    /// Pattern period, metres.
    pub scale: f32,
}

impl Surface {
    /// Shader parameters: (pattern code, period), padded to a vec4.
    pub(super) fn params(&self) -> [f32; 4] {
        [self.pattern.code(), self.scale.max(1e-3), 0.0, 0.0]
    }
}

/// A directional light plus ambient light.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Direction towards the light (normalized when rendering).
    pub direction: [f32; 3],
    /// Light colour.
    pub color: [f32; 3],
    /// Intensity multiplier of the directional light.
    pub intensity: f32,
    /// Ambient light colour x intensity.
    pub ambient: [f32; 3],
}

/// How an instance is shaded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Material {
    /// Lit with the instance colour; alpha < 1 makes it transparent.
    Color([f32; 4]),
    /// The scene's floor pattern (planar in world x, y).
    Floor,
    /// The scene's background pattern (walls: planar in world x + y, z).
    Background,
}

/// One mesh placed in the world.
#[derive(Debug, Clone)]
pub struct Instance {
    /// The mesh (shared between instances and scenes).
    pub mesh: Arc<Mesh>,
    /// `world_from_mesh`.
    pub transform: Mat4,
    /// Shading.
    pub material: Material,
}

/// Everything visible in one picture but the camera.
#[derive(Debug, Clone)]
pub struct RenderScene {
    /// The floor pattern.
    pub floor: Surface,
    /// The background (walls) pattern.
    pub background: Surface,
    /// The light.
    pub light: Light,
    /// Clear colour (beyond the walls).
    pub sky: [f32; 3],
    /// Meshes.
    pub instances: Vec<Instance>,
}

/// One picture to take.
#[derive(Debug, Clone, Copy)]
pub struct Shot<'a> {
    /// What to draw.
    pub scene: &'a RenderScene,
    /// From where.
    pub camera: &'a Camera,
}
