//! The dataset's pinhole cameras (OpenCV conventions) as wgpu's clip transform, and the
//! projection of world points into an image.

use glam::{Mat4, Vec3, Vec4};
use phasebench_dataset::Camera;

/// Near and far clip planes, metres.
const NEAR: f32 = 0.01;
const FAR: f32 = 50.0;

/// OpenGL-style clip transform from OpenCV intrinsics: camera x right, y down, z forward;
/// pixel `(u, v)` covers `[u, u+1] x [v, v+1]`; wgpu depth in [0, 1].
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn projection(k: &[f32; 9], width: u32, height: u32) -> Mat4 {
    let (w, h) = (width as f32, height as f32);
    let (fx, cx, fy, cy) = (k[0], k[2], k[4], k[5]);
    let a = FAR / (FAR - NEAR);
    // Columns of the matrix (glam is column-major).
    Mat4::from_cols(
        Vec4::new(2.0 * fx / w, 0.0, 0.0, 0.0),
        Vec4::new(0.0, -2.0 * fy / h, 0.0, 0.0),
        Vec4::new(2.0 * cx / w - 1.0, 1.0 - 2.0 * cy / h, a, 1.0),
        Vec4::new(0.0, 0.0, -a * NEAR, 0.0),
    )
}

/// `world_from_camera` (row-major, as stored in datasets) as a glam matrix.
pub fn world_from_camera(camera: &Camera) -> Mat4 {
    Mat4::from_cols_array(&camera.world_from_camera).transpose()
}

/// Projects a world point into `camera`'s image: `(u, v)` in pixels and the depth (m). Points
/// behind the camera have a negative depth.
pub fn project(camera: &Camera, point: Vec3) -> (f32, f32, f32) {
    let p = world_from_camera(camera).inverse().transform_point3(point);
    let k = &camera.intrinsics;
    (k[0] * p.x / p.z + k[2], k[4] * p.y / p.z + k[5], p.z)
}
