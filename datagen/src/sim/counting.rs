//! The counting task (the paper's floor cleaning): a floor, an undrawn 2 m x 2 m area C centred
//! at the origin, a visible storage tray beside it, and up to 15 objects of random shape, size
//! and colour that settle under physics inside C. Phase k of a sequence has k objects moved from
//! C into storage.

use std::sync::Arc;

use glam::{Mat4, Quat, Vec3};
use phasebench_dataset::scene::{CountingScene, ObjectInfo, Rect, RobotPose, SceneObject, Shape};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use crate::appearance::{Preset, color, distinct_color};
use crate::render::{Instance, Material, Mesh};

/// Half side of area C (2 m x 2 m).
pub const AREA_HALF: f32 = 1.0;
/// Least RGB distance of an object's colour from the floor's colours (world version 2; before,
/// objects could take the floor's colour and vanish at 64 px).
pub const OBJECT_CONTRAST: f32 = 0.35;
/// Storage tray: centre x, half extents in x and y, wall height.
pub const STORAGE_CENTER: [f32; 2] = [1.75, 0.0];
/// Storage tray half extents (x, y).
pub const STORAGE_HALF: [f32; 2] = [0.4, 0.6];
const STORAGE_WALL: f32 = 0.1;
/// Area C as a scene record.
pub const AREA: Rect = Rect {
    center: [0.0, 0.0],
    half_size: [AREA_HALF, AREA_HALF],
};
/// The storage tray as a scene record.
pub const STORAGE: Rect = Rect {
    center: STORAGE_CENTER,
    half_size: STORAGE_HALF,
};

/// A random shape: box, cylinder, sphere, capsule or random convex hull, 5-24 cm across.
pub(crate) fn random_shape(rng: &mut ChaCha8Rng) -> Shape {
    let s = rng.random_range(0.07f32..0.13);
    let kind = rng.random_range(0..5);
    let mut f = |lo: f32, hi: f32| s * rng.random_range(lo..hi);
    match kind {
        0 => Shape::Box {
            half: [f(0.6, 1.3), f(0.6, 1.3), f(0.5, 1.2)],
        },
        1 => Shape::Cylinder {
            radius: f(0.6, 1.1),
            half_height: f(0.5, 1.3),
        },
        2 => Shape::Sphere {
            radius: f(0.7, 1.1),
        },
        3 => Shape::Capsule {
            radius: f(0.45, 0.7),
            half_height: f(0.5, 1.1),
        },
        _ => {
            let radii = [f(0.7, 1.4), f(0.7, 1.4), f(0.6, 1.2)];
            let n = rng.random_range(8..14);
            let points = (0..n)
                .map(|_| {
                    let d = Vec3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .normalize_or(Vec3::X);
                    [d.x * radii[0], d.y * radii[1], d.z * radii[2]]
                })
                .collect();
            Shape::Convex { points }
        }
    }
}

/// The shape's rapier collider.
fn collider(shape: &Shape) -> ColliderBuilder {
    match shape {
        Shape::Box { half } => ColliderBuilder::cuboid(half[0], half[1], half[2]),
        // rapier's cylinder runs along y; turn it onto the body's z axis like the mesh.
        Shape::Cylinder {
            radius,
            half_height,
        } => ColliderBuilder::cylinder(*half_height, *radius)
            .rotation(Vec3::X * std::f32::consts::FRAC_PI_2),
        Shape::Sphere { radius } => ColliderBuilder::ball(*radius),
        Shape::Capsule {
            radius,
            half_height,
        } => ColliderBuilder::capsule_z(*half_height, *radius),
        Shape::Convex { points } => {
            let points: Vec<Vector> = points.iter().map(|p| Vec3::from_array(*p)).collect();
            ColliderBuilder::convex_hull(&points).unwrap_or_else(|| ColliderBuilder::ball(0.05))
        }
    }
}

/// The shape's mesh and the scale the instance transform applies to it.
fn shape_mesh(shape: &Shape, unit: &UnitMeshes) -> (Arc<Mesh>, Vec3) {
    match shape {
        Shape::Box { half } => (unit.cube.clone(), Vec3::from_array(*half)),
        Shape::Cylinder {
            radius,
            half_height,
        } => (
            unit.cylinder.clone(),
            Vec3::new(*radius, *radius, *half_height),
        ),
        Shape::Sphere { radius } => (unit.sphere.clone(), Vec3::splat(*radius)),
        Shape::Capsule {
            radius,
            half_height,
        } => (
            Arc::new(Mesh::capsule(*radius, *half_height, 16, 10)),
            Vec3::ONE,
        ),
        Shape::Convex { points } => {
            let points: Vec<Vec3> = points.iter().map(|p| Vec3::from_array(*p)).collect();
            (Arc::new(Mesh::convex_hull(&points)), Vec3::ONE)
        }
    }
}

/// Shared unit meshes.
#[derive(Debug, Clone)]
pub struct UnitMeshes {
    /// Unit cube.
    pub cube: Arc<Mesh>,
    /// Unit cylinder.
    pub cylinder: Arc<Mesh>,
    /// Unit sphere.
    pub sphere: Arc<Mesh>,
    /// Unit quad.
    pub quad: Arc<Mesh>,
}

impl UnitMeshes {
    /// The floor (a square of half side `half` at z = 0, floor pattern) and the walls around it
    /// (a box `height` high, background pattern), seen from inside.
    pub fn room(&self, half: f32, height: f32) -> [Instance; 2] {
        [
            Instance {
                mesh: self.quad.clone(),
                transform: Mat4::from_scale(Vec3::new(half, half, 1.0)),
                material: Material::Floor,
            },
            Instance {
                mesh: self.cube.clone(),
                transform: Mat4::from_scale_rotation_translation(
                    Vec3::new(half, half, height),
                    Quat::IDENTITY,
                    Vec3::new(0.0, 0.0, height - 0.01),
                ),
                material: Material::Background,
            },
        ]
    }

    /// Builds them with `detail` segments around.
    pub fn new(detail: u32) -> Self {
        Self {
            cube: Arc::new(Mesh::cube()),
            cylinder: Arc::new(Mesh::cylinder(detail)),
            sphere: Arc::new(Mesh::sphere(detail, detail * 2 / 3)),
            quad: Arc::new(Mesh::quad()),
        }
    }
}

struct Object {
    info: ObjectInfo,
    body: RigidBodyHandle,
    mesh: Arc<Mesh>,
    scale: Vec3,
}

/// Where an object is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectState {
    /// Index.
    pub id: usize,
    /// Position, metres.
    pub position: [f32; 3],
    /// Orientation quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    /// Whether it is inside area C.
    pub in_area: bool,
    /// Whether it is inside the storage tray.
    pub in_storage: bool,
}

/// The counting world.
pub struct CountingWorld {
    physics: PhysicsWorld,
    objects: Vec<Object>,
    storage_color: [f32; 3],
    unit: UnitMeshes,
    /// Physics steps taken so far.
    pub steps: usize,
}

/// The storage tray's four walls as (half extents, centre) boxes: the colliders and what is
/// drawn.
fn storage_walls() -> [(Vec3, Vec3); 4] {
    let [cx, cy] = STORAGE_CENTER;
    let [hx, hy] = STORAGE_HALF;
    let (t, z) = (0.01, STORAGE_WALL / 2.0);
    [
        (Vec3::new(hx + t, t, z), Vec3::new(cx, cy - hy - t, z)),
        (Vec3::new(hx + t, t, z), Vec3::new(cx, cy + hy + t, z)),
        (Vec3::new(t, hy, z), Vec3::new(cx - hx - t, cy, z)),
        (Vec3::new(t, hy, z), Vec3::new(cx + hx + t, cy, z)),
    ]
}

/// The radius of a shape's bounding sphere about its centre: a conservative footprint on the
/// floor whatever its orientation.
pub fn bounding_radius(shape: &Shape) -> f32 {
    let norm = |p: &[f32; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    match shape {
        Shape::Box { half } => norm(half),
        Shape::Cylinder {
            radius,
            half_height,
        } => radius.hypot(*half_height),
        Shape::Sphere { radius } => *radius,
        Shape::Capsule {
            radius,
            half_height,
        } => radius + half_height,
        Shape::Convex { points } => points.iter().map(norm).fold(0.0, f32::max),
    }
}

/// Whether a point is inside area C.
pub fn in_area(p: Vec3) -> bool {
    p.x.abs() <= AREA_HALF && p.y.abs() <= AREA_HALF
}

/// Whether a point is inside the storage tray.
pub fn in_storage(p: Vec3) -> bool {
    (p.x - STORAGE_CENTER[0]).abs() <= STORAGE_HALF[0]
        && (p.y - STORAGE_CENTER[1]).abs() <= STORAGE_HALF[1]
}

impl CountingWorld {
    /// An empty world: floor and storage tray.
    pub fn new(rng: &mut ChaCha8Rng, preset: Preset, unit: UnitMeshes) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -9.81);
        let floor = physics.insert_body(RigidBodyBuilder::fixed());
        let fixed = |physics: &mut PhysicsWorld, half: Vec3, at: Vec3| {
            physics.insert_collider(
                ColliderBuilder::cuboid(half.x, half.y, half.z)
                    .translation(at)
                    .friction(0.9),
                Some(floor),
            );
        };
        fixed(
            &mut physics,
            Vec3::new(20.0, 20.0, 0.5),
            Vec3::new(0.0, 0.0, -0.5),
        );
        for (half, at) in storage_walls() {
            fixed(&mut physics, half, at);
        }
        Self {
            physics,
            objects: Vec::new(),
            storage_color: color(rng, preset),
            unit,
            steps: 0,
        }
    }

    /// Drops `n` random objects into area C and lets them settle: they touch, tip over and
    /// occlude each other. Their colours stand at least [`OBJECT_CONTRAST`] from every colour
    /// of `floor` (the floor's pattern), so that a few-pixel object stays visible.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn drop_objects(
        &mut self,
        rng: &mut ChaCha8Rng,
        preset: Preset,
        n: usize,
        floor: &[[f32; 3]],
    ) {
        for i in 0..n {
            let shape = random_shape(rng);
            let alpha = if rng.random_bool(0.8) {
                1.0
            } else {
                rng.random_range(0.45..0.9)
            };
            let c = distinct_color(rng, preset, floor, OBJECT_CONTRAST);
            let margin = AREA_HALF - 0.3;
            let at = Vec3::new(
                rng.random_range(-margin..margin),
                rng.random_range(-margin..margin),
                0.15 + 0.12 * i as f32,
            );
            let rotation = random_rotation(rng);
            let body = self.physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(at, rotation))
                    .linear_damping(1.0)
                    .angular_damping(4.0),
            );
            self.physics.insert_collider(
                collider(&shape)
                    .density(400.0)
                    .friction(0.8)
                    .restitution(0.05),
                Some(body),
            );
            let (mesh, scale) = shape_mesh(&shape, &self.unit);
            self.objects.push(Object {
                info: ObjectInfo {
                    id: u32::try_from(self.objects.len()).expect("few objects"),
                    shape,
                    color: [c[0], c[1], c[2], alpha],
                },
                body,
                mesh,
                scale,
            });
        }
        self.settle();
        self.return_strays(rng);
    }

    /// Like a person keeping the scene tidy: whatever rolled out of C (and is not in storage) is
    /// put back into C, so that phase k always has exactly k objects moved.
    fn return_strays(&mut self, rng: &mut ChaCha8Rng) {
        for _ in 0..5 {
            let strays: Vec<usize> = self
                .states()
                .iter()
                .filter(|s| !s.in_area && !s.in_storage)
                .map(|s| s.id)
                .collect();
            if strays.is_empty() {
                break;
            }
            for index in strays {
                let margin = AREA_HALF - 0.35;
                let at = Vec3::new(
                    rng.random_range(-margin..margin),
                    rng.random_range(-margin..margin),
                    0.3,
                );
                self.place(index, at, rng);
            }
            self.settle();
        }
    }

    /// Steps until everything is still.
    pub fn settle(&mut self) {
        self.steps += super::settle(&mut self.physics, 30, 600);
    }

    fn place(&mut self, index: usize, at: Vec3, rng: &mut ChaCha8Rng) {
        let body = &mut self.physics.bodies[self.objects[index].body];
        body.set_position(Pose::from_parts(at, random_rotation(rng)), true);
        body.set_linvel(Vec3::ZERO, true);
        body.set_angvel(Vec3::ZERO, true);
    }

    /// Takes an object of C, drawn at random, out and into storage ([`Self::move_to_storage`]):
    /// how both datagen's phases and a trial's initial count empty C. `false` when C is empty.
    pub fn move_random_to_storage(&mut self, rng: &mut ChaCha8Rng) -> bool {
        let in_area = self.indices_in_area();
        if in_area.is_empty() {
            return false;
        }
        let pick = in_area[rng.random_range(0..in_area.len())];
        self.move_to_storage(pick, rng);
        true
    }

    /// Takes object `index` out of C and drops it into storage (at a random point), then settles.
    pub fn move_to_storage(&mut self, index: usize, rng: &mut ChaCha8Rng) {
        let [cx, cy] = STORAGE_CENTER;
        let [hx, hy] = STORAGE_HALF;
        let point = [
            cx + rng.random_range(-(hx - 0.12)..(hx - 0.12)),
            cy + rng.random_range(-(hy - 0.12)..(hy - 0.12)),
        ];
        self.drop_in_storage(index, point, rng);
    }

    /// Drops object `index` into storage above `point` (a point of the tray), then settles; an
    /// object that bounces out is put back in, strays go back into C.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn drop_in_storage(&mut self, index: usize, point: [f32; 2], rng: &mut ChaCha8Rng) {
        let [cx, cy] = STORAGE_CENTER;
        let stacked = self.states().iter().filter(|s| s.in_storage).count();
        let at = Vec3::new(point[0], point[1], 0.3 + 0.05 * stacked as f32);
        self.place(index, at, rng);
        self.settle();
        // An object that bounced out of the tray is put back in.
        for _ in 0..5 {
            if self.states()[index].in_storage {
                break;
            }
            let at = Vec3::new(
                cx + rng.random_range(-0.2..0.2),
                cy + rng.random_range(-0.3..0.3),
                0.35,
            );
            self.place(index, at, rng);
            self.settle();
        }
        self.return_strays(rng);
    }

    /// Takes object `index` (from storage) and drops it at `point` in C, then settles.
    pub fn move_to_area(&mut self, index: usize, point: [f32; 2], rng: &mut ChaCha8Rng) {
        self.place(index, Vec3::new(point[0], point[1], 0.3), rng);
        self.settle();
        self.return_strays(rng);
    }

    /// Objects, by index.
    pub fn objects(&self) -> impl Iterator<Item = &ObjectInfo> {
        self.objects.iter().map(|o| &o.info)
    }

    /// Where every object is now.
    pub fn states(&self) -> Vec<ObjectState> {
        self.objects
            .iter()
            .map(|o| {
                let pose = self.physics.bodies[o.body].position();
                let p = pose.translation;
                ObjectState {
                    id: o.info.id as usize,
                    position: p.to_array(),
                    rotation: pose.rotation.to_array(),
                    in_area: in_area(p),
                    in_storage: in_storage(p),
                }
            })
            .collect()
    }

    /// The scene record of the world now, at `phase` (or robot step), with the robot where it
    /// stands.
    pub fn scene(&self, phase: u16, robot: Option<RobotPose>) -> CountingScene {
        let objects: Vec<SceneObject> = self
            .objects
            .iter()
            .zip(self.states())
            .map(|(o, s)| SceneObject {
                id: o.info.id,
                shape: o.info.shape.clone(),
                color: o.info.color,
                position: s.position,
                rotation: s.rotation,
                in_area: s.in_area,
                in_storage: s.in_storage,
            })
            .collect();
        CountingScene {
            phase,
            objects_in_area: self.count_in_area(),
            area: AREA,
            storage: STORAGE,
            objects,
            robot,
        }
    }

    /// Ground truth: objects whose centre is inside area C.
    pub fn count_in_area(&self) -> u32 {
        u32::try_from(self.states().iter().filter(|s| s.in_area).count()).expect("few objects")
    }

    /// Indices of the objects in C, ascending.
    pub fn indices_in_area(&self) -> Vec<usize> {
        self.states()
            .iter()
            .filter(|s| s.in_area)
            .map(|s| s.id)
            .collect()
    }

    /// Indices of the objects in storage, ascending.
    pub fn indices_in_storage(&self) -> Vec<usize> {
        self.states()
            .iter()
            .filter(|s| s.in_storage)
            .map(|s| s.id)
            .collect()
    }

    /// What to draw: floor, walls, storage tray and objects.
    pub fn instances(&self) -> Vec<Instance> {
        let unit = &self.unit;
        let mut out = unit.room(8.0, 4.0).to_vec();
        let [cx, cy] = STORAGE_CENTER;
        let [hx, hy] = STORAGE_HALF;
        let tray = self.storage_color;
        let tray_color = Material::Color([tray[0], tray[1], tray[2], 1.0]);
        let base = (Vec3::new(hx, hy, 0.002), Vec3::new(cx, cy, 0.002));
        for (half, at) in std::iter::once(base).chain(storage_walls()) {
            out.push(Instance {
                mesh: unit.cube.clone(),
                transform: Mat4::from_scale_rotation_translation(half, Quat::IDENTITY, at),
                material: tray_color,
            });
        }
        for o in &self.objects {
            let pose = self.physics.bodies[o.body].position();
            out.push(Instance {
                mesh: o.mesh.clone(),
                transform: pose.to_mat4() * Mat4::from_scale(o.scale),
                material: Material::Color(o.info.color),
            });
        }
        out
    }
}

/// A uniformly random rotation.
pub(crate) fn random_rotation(rng: &mut ChaCha8Rng) -> Quat {
    // Shoemake's method.
    let (u1, u2, u3): (f32, f32, f32) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (t2, t3) = (std::f32::consts::TAU * u2, std::f32::consts::TAU * u3);
    Quat::from_xyzw(a * t2.sin(), a * t2.cos(), b * t3.sin(), b * t3.cos()).normalize()
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn objects_settle_in_the_area_and_move_to_storage() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut world = CountingWorld::new(&mut rng, Preset::Train, UnitMeshes::new(8));
        world.drop_objects(&mut rng, Preset::Train, 15, &[[0.5; 3]]);
        assert_eq!(world.count_in_area(), 15, "{:?}", world.states());
        // Everything rests on the floor or on other objects, not in the air.
        assert!(world.states().iter().all(|s| s.position[2] < 0.5));
        for k in 1..=15u32 {
            let index = world.indices_in_area()[0];
            world.move_to_storage(index, &mut rng);
            assert_eq!(world.count_in_area(), 15 - k);
            assert_eq!(world.indices_in_storage().len(), k as usize);
        }
        let back = world.indices_in_storage()[0];
        world.move_to_area(back, [0.2, -0.3], &mut rng);
        assert_eq!(world.count_in_area(), 1);
    }
}
