//! The pouring task: a thin-walled cup on a table (rim scaled from circular to elliptical by
//! 1-1.45, height by 1-1.45, rotated about its vertical axis, random colour and transparency)
//! and spherical particles poured in from above that settle under physics. Full = 345
//! particles; phase k holds 23·k.
//!
//! The particles are sized to their cup ([`PouringPhysics::particle_radius`]): 345 of them settle to about
//! 90 % of its height whatever its shape, so the fill level says the phase (with one size for
//! every cup, as before scene version 2, a full cup was filled only a third to a half and the
//! smallest cups would overflow at any size that fills the median one).

use std::sync::Arc;

use glam::{Mat4, Quat, Vec3};
use phasebench_dataset::scene::PouringScene;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::counting::UnitMeshes;
use crate::render::{Instance, Material, Mesh};

/// Particles in a full cup.
pub const FULL: usize = 345;
/// Particles added per phase.
pub const PER_PHASE: usize = 23;
/// Settled fill height of a full cup, as a fraction of its height ([`PouringPhysics::particle_radius`]).
pub const FULL_FILL: f32 = 0.9;
/// Sphere volume over the cup volume below the pile's top, calibrated so that full cups settle
/// at ~`FULL_FILL` (test `a_full_cup_fills_to_its_rim`: median 0.87, 0.78-0.95 over random and
/// extreme cups, none overflowing). Higher than a real random packing's ~0.64: rapier's
/// particles interpenetrate a little under the pile's weight at 2 solver iterations.
const PACKING: f32 = 0.82;
const BASE_RADIUS: f32 = 0.04;
const BASE_HEIGHT: f32 = 0.085;
const WALL: f32 = 0.003;

pub use phasebench_dataset::scene::Cup;

/// A random cup: the rim scaled by 1-1.45 along one axis, the height by 1-1.45, opacity
/// 0.15-0.5 (a glass: the contents always show through; up to scene version 1 it was 0.25-1 and
/// most cups hid their fill from the side).
pub fn random_cup(rng: &mut ChaCha8Rng, color: [f32; 3]) -> Cup {
    let ellipse = rng.random_range(1.0f32..=1.45);
    Cup {
        rx: BASE_RADIUS * ellipse,
        ry: BASE_RADIUS,
        height: BASE_HEIGHT * rng.random_range(1.0f32..=1.45),
        yaw: rng.random_range(0.0..std::f32::consts::TAU),
        color: [color[0], color[1], color[2], rng.random_range(0.15f32..0.5)],
    }
}

/// The cup's inner volume (inside the walls, bottom to rim), cubic metres.
pub fn inner_volume(cup: &Cup) -> f32 {
    std::f32::consts::PI * (cup.rx - WALL) * (cup.ry - WALL) * cup.height
}

/// Whether a world point (a particle's centre, of `radius`) is inside the cup (inner walls,
/// bottom to rim).
pub fn cup_contains(cup: &Cup, radius: f32, p: Vec3) -> bool {
    let local = Quat::from_rotation_z(-cup.yaw) * p;
    let (ix, iy) = (cup.rx - WALL, cup.ry - WALL);
    (local.x / ix).powi(2) + (local.y / iy).powi(2) <= 1.0
        && local.z > 0.0
        && local.z < cup.height + radius
}

/// The physics of a pouring world: what a world version fixes beyond the cup and the colours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PouringPhysics {
    /// rapier's solver iterations per step: at 2 the pile's particles interpenetrate under its
    /// weight and the top phases' levels compress.
    pub solver_iterations: usize,
    /// Sphere volume over the cup volume below the pile's top, the packing
    /// [`PouringPhysics::particle_radius`] sizes particles by.
    pub packing: f32,
    /// Settled fill height of a full cup, as a fraction of its height.
    pub full_fill: f32,
    /// Physics steps of settling after each pour: at least, at most.
    pub settle_steps: (usize, usize),
    /// The contacts' natural frequency, Hz (stiffer contacts interpenetrate less under the
    /// pile's weight); `None`: rapier's default (30 Hz).
    pub contact_hz: Option<f32>,
}

impl PouringPhysics {
    /// World versions 2 and 3.
    pub const V2: Self = Self {
        solver_iterations: 2,
        packing: PACKING,
        full_fill: FULL_FILL,
        settle_steps: (20, 60),
        contact_hz: None,
    };

    /// World version 4 (issue #21): contacts 8x stiffer than rapier's default and rapier's
    /// default 4 solver iterations, so that the pile no longer compresses under its own weight
    /// (its packing is then a real random packing's, ~0.58), and a full cup at 95 % of its
    /// height. Chosen with `examples/pouring_levels.rs` (60 worlds, two seeds): the fill level
    /// alone gives the phase in 0.916 / 0.909 of reference-sequence lookups (mean |delta phase|
    /// 0.08 / 0.09) against 0.642 / 0.670 for versions 2-3, the level rising 0.05-0.06 a phase
    /// from phase 3 to the last (versions 2-3: 0.01-0.02 over the last three), no particle lost.
    pub const V4: Self = Self {
        solver_iterations: 4,
        packing: 0.58,
        full_fill: 0.95,
        settle_steps: (20, 60),
        contact_hz: Some(240.0),
    };

    /// The physics of world `version`.
    pub fn of(version: crate::WorldVersion) -> Self {
        match version {
            crate::WorldVersion::V2 | crate::WorldVersion::V3 => Self::V2,
            crate::WorldVersion::V4 => Self::V4,
        }
    }

    /// The particle radius for `cup`: [`FULL`] particles packed at `packing` fill `full_fill`
    /// of its inner volume (versions 2-3: 5.7-7.4 mm over the cups [`random_cup`] draws).
    #[expect(clippy::cast_precision_loss, reason = "FULL = 345 is exact as a float")]
    pub fn particle_radius(&self, cup: &Cup) -> f32 {
        let sphere = self.full_fill * self.packing * inner_volume(cup) / FULL as f32;
        (sphere * 3.0 / (4.0 * std::f32::consts::PI)).cbrt()
    }
}

/// The pouring world.
pub struct PouringWorld {
    physics: PhysicsWorld,
    /// The cup.
    pub cup: Cup,
    /// Particle radius, metres ([`PouringPhysics::particle_radius`] of the cup).
    pub radius: f32,
    cup_mesh: Arc<Mesh>,
    particles: Vec<RigidBodyHandle>,
    particle_color: [f32; 4],
    unit: UnitMeshes,
    /// Physics steps taken so far.
    pub steps: usize,
    settle_steps: (usize, usize),
}

impl PouringWorld {
    /// A table with the cup on it, under `setup`'s physics.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn new(
        cup: Cup,
        particle_color: [f32; 4],
        unit: UnitMeshes,
        setup: PouringPhysics,
    ) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -9.81);
        physics.integration_parameters.length_unit = 0.01;
        physics.integration_parameters.num_solver_iterations = setup.solver_iterations;
        if let Some(hz) = setup.contact_hz {
            physics.integration_parameters.contact_softness = SpringCoefficients::new(hz, 10.0);
        }
        let table = physics.insert_body(RigidBodyBuilder::fixed());
        physics.insert_collider(
            ColliderBuilder::cuboid(2.0, 2.0, 0.05)
                .translation(Vec3::new(0.0, 0.0, -0.05))
                .friction(0.6),
            Some(table),
        );
        // The cup: a compound of wall segments (thicker than drawn, outwards) and a bottom.
        let body = physics.insert_body(RigidBodyBuilder::fixed().rotation(Vec3::Z * cup.yaw));
        let segments = 32;
        let mut parts = Vec::new();
        let thick = 0.006;
        for i in 0..segments {
            let (t0, t1) = (
                std::f32::consts::TAU * i as f32 / segments as f32,
                std::f32::consts::TAU * (i + 1) as f32 / segments as f32,
            );
            let p0 = Vec3::new(cup.rx * t0.cos(), cup.ry * t0.sin(), 0.0);
            let p1 = Vec3::new(cup.rx * t1.cos(), cup.ry * t1.sin(), 0.0);
            let mid = (p0 + p1) * 0.5;
            let along = (p1 - p0).normalize();
            let outward = Vec3::new(along.y, -along.x, 0.0);
            let length = (p1 - p0).length() * 0.5 + 0.002;
            let centre = mid + outward * (thick * 0.5 - WALL) + Vec3::Z * (cup.height * 0.5);
            let rotation = Quat::from_rotation_z(along.y.atan2(along.x));
            parts.push((
                Pose::from_parts(centre, rotation),
                SharedShape::cuboid(length, thick * 0.5, cup.height * 0.5),
            ));
        }
        parts.push((
            Pose::from_translation(Vec3::Z * (WALL - 0.01)),
            SharedShape::cuboid(cup.rx, cup.ry, 0.01),
        ));
        physics.insert_collider(ColliderBuilder::compound(parts).friction(0.4), Some(body));
        Self {
            physics,
            cup,
            radius: setup.particle_radius(&cup),
            cup_mesh: Arc::new(Mesh::cup(cup.rx, cup.ry, cup.height, WALL, 40)),
            particles: Vec::new(),
            particle_color,
            unit,
            steps: 0,
            settle_steps: setup.settle_steps,
        }
    }

    /// Pours `n` particles in from above the rim and lets them settle.
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_precision_loss,
        reason = "the grid spans a few cells each way; layer and cell indices are tiny"
    )]
    pub fn pour_in(&mut self, n: usize, rng: &mut ChaCha8Rng) {
        let rotation = Quat::from_rotation_z(self.cup.yaw);
        // Layers of particles on a jittered grid over the cup mouth, just above the pile.
        let (ix, iy) = ((self.cup.rx - WALL) * 0.8, (self.cup.ry - WALL) * 0.8);
        let r = self.radius;
        let spacing = 2.3 * r;
        let mut grid = Vec::new();
        let (nx, ny) = ((ix / spacing) as i32, (iy / spacing) as i32);
        for gx in -nx..=nx {
            for gy in -ny..=ny {
                let (x, y) = (gx as f32 * spacing, gy as f32 * spacing);
                if (x / ix).powi(2) + (y / iy).powi(2) <= 1.0 {
                    grid.push((x, y));
                }
            }
        }
        let top = self.highest_particle().max(0.0) + 3.0 * r;
        let mut slots = Vec::new();
        let mut layer = 0;
        while slots.len() < n {
            let mut order = grid.clone();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            for &(x, y) in order.iter().take(n - slots.len()) {
                slots.push(Vec3::new(x, y, top + spacing * layer as f32));
            }
            layer += 1;
        }
        for slot in slots {
            let jitter = Vec3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                0.0,
            ) * r;
            let local = slot + jitter;
            let body = self.physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(rotation * local)
                    .linvel(Vec3::new(0.0, 0.0, -0.3))
                    .linear_damping(0.2)
                    .angular_damping(1.0),
            );
            self.physics.insert_collider(
                ColliderBuilder::ball(r)
                    .density(1500.0)
                    .friction(0.3)
                    .restitution(0.1),
                Some(body),
            );
            self.particles.push(body);
        }
        self.settle();
    }

    /// Removes the `n` highest particles (poured out), then settles.
    pub fn pour_out(&mut self, n: usize) {
        let mut by_height: Vec<(f32, usize)> = self
            .particles
            .iter()
            .enumerate()
            .map(|(i, &h)| (self.physics.bodies[h].translation().z, i))
            .collect();
        by_height.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut remove: Vec<usize> = by_height.iter().take(n).map(|&(_, i)| i).collect();
        remove.sort_unstable_by(|a, b| b.cmp(a));
        for i in remove {
            let handle = self.particles.remove(i);
            self.physics.remove_body_with_colliders(handle, true);
        }
        self.settle();
    }

    fn highest_particle(&self) -> f32 {
        self.particles
            .iter()
            .map(|&h| self.physics.bodies[h].translation().z)
            .fold(f32::MIN, f32::max)
    }

    /// Steps until everything is still.
    pub fn settle(&mut self) {
        // Granular piles keep jiggling: one second of simulated time is enough for the poured
        // particles to land, and counting only asks that they are inside the cup.
        let (min, max) = self.settle_steps;
        self.steps += super::settle(&mut self.physics, min, max);
    }

    /// The fill level: the height below which 95 % of the in-cup particles' tops lie, as a
    /// fraction of the cup's height (0 for an empty cup). What `lab/scripts/pouring_level_ceiling.py`
    /// reads off a dataset's scene records.
    pub fn fill_level(&self) -> f32 {
        let mut tops: Vec<f32> = self
            .particle_positions()
            .iter()
            .filter(|p| cup_contains(&self.cup, self.radius, Vec3::from_array(**p)))
            .map(|p| p[2] + self.radius)
            .collect();
        if tops.is_empty() {
            return 0.0;
        }
        tops.sort_by(f32::total_cmp);
        tops[tops.len() * 95 / 100] / self.cup.height
    }

    /// Particle positions.
    pub fn particle_positions(&self) -> Vec<[f32; 3]> {
        self.particles
            .iter()
            .map(|&h| self.physics.bodies[h].translation().to_array())
            .collect()
    }

    /// Ground truth: particles inside the cup.
    pub fn count_in_cup(&self) -> u32 {
        let n = self
            .particles
            .iter()
            .filter(|&&h| {
                cup_contains(&self.cup, self.radius, self.physics.bodies[h].translation())
            })
            .count();
        u32::try_from(n).expect("few particles")
    }

    /// The scene record of the world now, at `phase` (or robot step). Particle positions are
    /// rounded to 10 µm.
    pub fn scene(&self, phase: u16) -> PouringScene {
        let round = |v: f32| (v * 1e5).round() / 1e5;
        PouringScene {
            phase,
            particles_in_cup: self.count_in_cup(),
            cup: self.cup,
            particle_radius: self.radius,
            particle_color: self.particle_color,
            particles: self
                .particle_positions()
                .iter()
                .map(|p| p.map(round))
                .collect(),
        }
    }

    /// What to draw: table, walls, cup and particles.
    pub fn instances(&self) -> Vec<Instance> {
        let unit = &self.unit;
        let mut out = unit.room(1.5, 1.0).to_vec();
        out.extend([Instance {
            mesh: self.cup_mesh.clone(),
            transform: Mat4::from_rotation_z(self.cup.yaw),
            material: Material::Color(self.cup.color),
        }]);
        let scale = Vec3::splat(self.radius);
        for &h in &self.particles {
            out.push(Instance {
                mesh: unit.sphere.clone(),
                transform: Mat4::from_scale_rotation_translation(
                    scale,
                    Quat::IDENTITY,
                    self.physics.bodies[h].translation(),
                ),
                material: Material::Color(self.particle_color),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn particles_fill_the_cup_and_pour_out() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cup = random_cup(&mut rng, [0.5, 0.5, 0.9]);
        let mut world = PouringWorld::new(
            cup,
            [0.9, 0.3, 0.1, 1.0],
            UnitMeshes::new(6),
            PouringPhysics::V2,
        );
        for k in 1..=3u32 {
            world.pour_in(PER_PHASE, &mut rng);
            assert_eq!(world.count_in_cup(), 23 * k, "phase {k}");
        }
        world.pour_out(10);
        assert_eq!(world.count_in_cup(), 59);
    }

    #[test]
    fn a_full_cup_fills_to_its_rim() {
        // Random cups, and the extremes of the cup distribution: the smallest must not overflow,
        // the largest must still fill.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut cups: Vec<Cup> = (0..6).map(|_| random_cup(&mut rng, [0.5; 3])).collect();
        let base = cups[0];
        for (ex, eh) in [(1.0, 1.0), (1.45, 1.45), (1.0, 1.45), (1.45, 1.0)] {
            cups.push(Cup {
                rx: BASE_RADIUS * ex,
                ry: BASE_RADIUS,
                height: BASE_HEIGHT * eh,
                ..base
            });
        }
        let mut levels = Vec::new();
        for cup in cups {
            let mut world = PouringWorld::new(
                cup,
                [0.9, 0.3, 0.1, 1.0],
                UnitMeshes::new(6),
                PouringPhysics::V2,
            );
            for _ in 0..FULL / PER_PHASE {
                world.pour_in(PER_PHASE, &mut rng);
            }
            let level = world.fill_level();
            eprintln!(
                "cup {:.3}x{:.3}x{:.3} r {:.4}: level {level:.3}, in cup {}",
                cup.rx,
                cup.ry,
                cup.height,
                world.radius,
                world.count_in_cup()
            );
            assert_eq!(world.count_in_cup() as usize, FULL, "{cup:?} overflowed");
            levels.push(level);
        }
        levels.sort_by(f32::total_cmp);
        let median = levels[levels.len() / 2];
        assert!(
            (0.85..=1.0).contains(&median) && levels[0] > 0.75,
            "fill levels {levels:?}"
        );
    }

    /// World version 4: the extremes of the cup distribution hold every particle, and from
    /// the fourth pour on every pour raises the level by at least 3 % of the cup's height (in
    /// versions 2-3 the last pours raised it by 1-2 %: the pile compressed; the first three
    /// build the first layers, whose 95th-percentile top rises unevenly in any version).
    #[test]
    fn v4_every_pour_raises_the_level() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let base = random_cup(&mut rng, [0.5; 3]);
        for (ex, eh) in [(1.0, 1.0), (1.45, 1.45), (1.0, 1.45), (1.45, 1.0)] {
            let cup = Cup {
                rx: BASE_RADIUS * ex,
                ry: BASE_RADIUS,
                height: BASE_HEIGHT * eh,
                ..base
            };
            let mut world = PouringWorld::new(
                cup,
                [0.9, 0.3, 0.1, 1.0],
                UnitMeshes::new(6),
                PouringPhysics::V4,
            );
            let mut levels = vec![world.fill_level()];
            for _ in 0..FULL / PER_PHASE {
                world.pour_in(PER_PHASE, &mut rng);
                levels.push(world.fill_level());
            }
            assert_eq!(world.count_in_cup() as usize, FULL, "{cup:?} overflowed");
            let full = levels[levels.len() - 1];
            assert!((0.85..=1.0).contains(&full), "{cup:?}: full at {full}");
            for (k, pair) in levels.windows(2).enumerate().skip(3) {
                assert!(
                    pair[1] - pair[0] >= 0.03,
                    "{cup:?}: pour {} raised the level {} -> {}: {levels:?}",
                    k + 1,
                    pair[0],
                    pair[1]
                );
            }
        }
    }
}
