//! Camera placement: nominal poses per view, per-picture jitter, the robot's sensor, and how
//! each world version frames its scene ([`Framing`]).

use glam::{Mat4, Quat, Vec3};
use phasebench_dataset::Camera;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::WorldVersion;

/// How a world version places its cameras: the numbers that changed between versions, in one
/// table ([`Framing::of`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Framing {
    /// Counting: the robot's head camera height above the floor, metres (drawn uniformly).
    pub head_height: [f32; 2],
    /// Counting: how far outside C's perimeter the head camera stands, metres (along the side's
    /// outward normal; diagonally out at a corner).
    pub head_standoff: f32,
    /// Counting: the head camera's vertical field of view, degrees.
    pub head_fov_deg: f32,
    /// Pouring: the hand camera looks at the cup's axis this fraction of its height up.
    pub hand_target: f32,
    /// Pouring: the side cameras look at the cup's axis this fraction of its height up.
    pub side_target: f32,
    /// Pouring: the robot's hand camera's vertical field of view, degrees.
    pub hand_fov_deg: f32,
    /// Pouring: the three side cameras' vertical field of view, degrees.
    pub side_fov_deg: f32,
}

impl Framing {
    /// The framing of world `version`.
    /// - 2: the head camera about 1 m up on C's perimeter with an 80 degree lens (it sees about
    ///   half of C: objects near its feet and at the near corners are out of view); the hand
    ///   camera sees the cup in about a third of the frame (50 degrees at the cup's lower third):
    ///   6-8 px from a full cup's mid-height to its level at 64 px.
    /// - 3 (issue #21): a mast camera 1.8-1.9 m up at the robot's centre, 0.16 m outside C,
    ///   with a 78 degree lens: every point of C (up to 0.15 m above the floor) projects inside
    ///   the image from anywhere on the perimeter (test `v3_head_camera_sees_all_of_c`); the hand
    ///   camera at 32 degrees on the cup's mid-height (the cup fills the frame: 10-13 px from a
    ///   full cup's mid-height to its level at 64 px), the side cameras at 34 degrees.
    pub fn of(version: WorldVersion) -> Self {
        match version {
            WorldVersion::V2 => Self {
                head_height: [0.95, 1.05],
                head_standoff: 0.0,
                head_fov_deg: 80.0,
                hand_target: 0.3,
                side_target: 0.45,
                hand_fov_deg: 50.0,
                side_fov_deg: 45.0,
            },
            WorldVersion::V3 | WorldVersion::V4 => Self {
                head_height: [1.8, 1.9],
                head_standoff: 0.16,
                head_fov_deg: 78.0,
                hand_target: 0.5,
                side_target: 0.5,
                hand_fov_deg: 32.0,
                side_fov_deg: 34.0,
            },
        }
    }
}

/// A camera's pose before jitter: where it is, what it looks at, its roll and field of view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Nominal {
    /// Eye position, metres.
    pub eye: [f32; 3],
    /// Look-at target.
    pub target: [f32; 3],
    /// Roll about the viewing axis, radians.
    pub roll: f32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    /// Per-picture jitter of eye and target, metres (0: fixed camera).
    pub jitter: f32,
}

/// A camera at `eye` looking at `target` with world +z up, rolled by `roll`; OpenCV axes
/// (x right, y down, z forward).
pub fn look_at(eye: Vec3, target: Vec3, roll: f32, fov_y: f32, width: u32, height: u32) -> Camera {
    let forward = (target - eye).normalize();
    let mut right = forward.cross(Vec3::Z);
    if right.length_squared() < 1e-8 {
        right = Vec3::X;
    }
    let right = right.normalize();
    let down = forward.cross(right);
    let rolled = Quat::from_axis_angle(forward, roll);
    let (right, down) = (rolled * right, rolled * down);
    let m = Mat4::from_cols(
        right.extend(0.0),
        down.extend(0.0),
        forward.extend(0.0),
        eye.extend(1.0),
    );
    Camera {
        world_from_camera: m.transpose().to_cols_array(),
        intrinsics: Camera::pinhole_intrinsics(width, height, fov_y),
    }
}

impl Nominal {
    /// The camera for one picture: the nominal pose perturbed by up to `jitter`.
    pub fn sample(&self, rng: &mut ChaCha8Rng, width: u32, height: u32) -> Camera {
        let mut offset = || {
            if self.jitter > 0.0 {
                Vec3::new(
                    rng.random_range(-self.jitter..self.jitter),
                    rng.random_range(-self.jitter..self.jitter),
                    rng.random_range(-self.jitter..self.jitter),
                )
            } else {
                Vec3::ZERO
            }
        };
        let eye = Vec3::from_array(self.eye) + offset();
        let target = Vec3::from_array(self.target) + offset();
        let roll = self.roll
            + if self.jitter > 0.0 {
                rng.random_range(-0.01..0.01)
            } else {
                0.0
            };
        look_at(eye, target, roll, self.fov_y, width, height)
    }
}

/// Counting: three elevated views around area C and storage, and the robot's head camera
/// (about 1 m high) at a random point on C's perimeter looking at C's centre.
#[expect(clippy::cast_precision_loss, reason = "view indices are tiny")]
pub fn counting_views(rng: &mut ChaCha8Rng, roll: f32, version: WorldVersion) -> Vec<Nominal> {
    let base = rng.random_range(0.0..std::f32::consts::TAU);
    let target = [0.35, 0.0, 0.0];
    let mut views: Vec<Nominal> = (0..3)
        .map(|v| {
            let azimuth =
                base + v as f32 * std::f32::consts::TAU / 3.0 + rng.random_range(-0.2..0.2);
            let distance = rng.random_range(2.2..2.5);
            let height = rng.random_range(1.7..2.0);
            Nominal {
                eye: [
                    target[0] + distance * azimuth.cos(),
                    distance * azimuth.sin(),
                    height,
                ],
                target,
                roll,
                fov_y: 55f32.to_radians(),
                jitter: 0.03,
            }
        })
        .collect();
    views.push(robot_head(rng, roll, version));
    views
}

/// The point at arc length `t` (metres, taken modulo the perimeter) along the square perimeter
/// of area C, counter-clockwise from its corner (-1, -1).
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "the perimeter side index of t in [0, 8 half) is 0..=3"
)]
pub fn perimeter_point(t: f32) -> [f32; 2] {
    let half = super::sim::counting::AREA_HALF;
    let t = t.rem_euclid(8.0 * half);
    let side = (t / (2.0 * half)) as u32;
    let s = t % (2.0 * half) - half;
    let (x, y) = match side {
        0 => (s, -half),
        1 => (half, s),
        2 => (-s, half),
        _ => (-half, -s),
    };
    [x, y]
}

/// The outward unit normal of C's perimeter at perimeter point `p` ([`perimeter_point`]):
/// diagonally out at a corner.
pub fn outward_normal(p: [f32; 2]) -> [f32; 2] {
    let half = super::sim::counting::AREA_HALF;
    let on = |v: f32| (v.abs() - half).abs() < 1e-6;
    let inside = |v: f32| v.abs() < half - 1e-6;
    if on(p[1]) && inside(p[0]) {
        [0.0, p[1].signum()]
    } else if on(p[0]) && inside(p[1]) {
        [p[0].signum(), 0.0]
    } else {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        [p[0].signum() * s, p[1].signum() * s]
    }
}

/// Where the counting robot's head camera stands (on the floor) to look from perimeter arc
/// length `t`: the perimeter point moved [`Framing::head_standoff`] out along its normal.
pub fn head_position(t: f32, version: WorldVersion) -> [f32; 2] {
    let p = perimeter_point(t);
    let n = outward_normal(p);
    let out = Framing::of(version).head_standoff;
    [p[0] + out * n[0], p[1] + out * n[1]]
}

/// The counting robot's head camera standing at `position` on the floor with the camera
/// `height` up, looking at C's centre.
pub fn head_camera(position: [f32; 2], height: f32, roll: f32, version: WorldVersion) -> Nominal {
    Nominal {
        eye: [position[0], position[1], height],
        target: [0.0, 0.0, 0.0],
        roll,
        fov_y: Framing::of(version).head_fov_deg.to_radians(),
        jitter: 0.0,
    }
}

/// A head camera height of world `version` ([`Framing::head_height`]).
pub fn head_height(rng: &mut ChaCha8Rng, version: WorldVersion) -> f32 {
    let [lo, hi] = Framing::of(version).head_height;
    rng.random_range(lo..hi)
}

/// The robot's head camera at a random point on C's perimeter ([`head_position`],
/// [`head_height`]): the dataset's robot view, and where the benchmark's robot looks from.
pub fn robot_head(rng: &mut ChaCha8Rng, roll: f32, version: WorldVersion) -> Nominal {
    let half = super::sim::counting::AREA_HALF;
    let position = head_position(rng.random_range(0.0..8.0 * half), version);
    head_camera(position, head_height(rng, version), roll, version)
}

/// Pouring: three views around the cup and a fixed view of the cup held in the robot's hand.
#[expect(
    clippy::cast_precision_loss,
    reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
)]
pub fn pouring_views(
    rng: &mut ChaCha8Rng,
    roll: f32,
    cup_height: f32,
    version: WorldVersion,
) -> Vec<Nominal> {
    let framing = Framing::of(version);
    let base = rng.random_range(0.0..std::f32::consts::TAU);
    let target = [0.0, 0.0, cup_height * framing.side_target];
    let mut views: Vec<Nominal> = (0..3)
        .map(|v| {
            let azimuth =
                base + v as f32 * std::f32::consts::TAU / 3.0 + rng.random_range(-0.2..0.2);
            let distance = rng.random_range(0.17..0.21);
            let height = cup_height + rng.random_range(0.17..0.24);
            Nominal {
                eye: [distance * azimuth.cos(), distance * azimuth.sin(), height],
                target,
                roll,
                fov_y: framing.side_fov_deg.to_radians(),
                jitter: 0.006,
            }
        })
        .collect();
    views.push(hand_camera(cup_height, roll, version));
    views
}

/// The pouring robot's fixed view of the cup it holds (a cup `cup_height` tall), rolled by
/// `roll`: the dataset's robot view, and the pouring benchmark's camera.
pub fn hand_camera(cup_height: f32, roll: f32, version: WorldVersion) -> Nominal {
    let framing = Framing::of(version);
    Nominal {
        eye: [-0.16, -0.04, cup_height + 0.17],
        target: [0.0, 0.0, cup_height * framing.hand_target],
        roll,
        fov_y: framing.hand_fov_deg.to_radians(),
        jitter: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::project;

    #[test]
    fn look_at_centres_the_target() {
        let camera = look_at(
            Vec3::new(2.0, 1.0, 1.5),
            Vec3::new(0.1, 0.2, 0.0),
            0.3,
            1.0,
            64,
            48,
        );
        let (u, v, depth) = project(&camera, Vec3::new(0.1, 0.2, 0.0));
        assert!((u - 32.0).abs() < 1e-3 && (v - 24.0).abs() < 1e-3 && depth > 0.0);
        // Without roll, world up is image up.
        let camera = look_at(Vec3::new(2.0, 0.0, 1.0), Vec3::ZERO, 0.0, 1.0, 64, 64);
        let (_, v_up, _) = project(&camera, Vec3::new(0.0, 0.0, 0.3));
        assert!(v_up < 32.0);
    }
}
