//! How a task's world is made from a seed: one builder per task, used by datagen's episodes
//! ([`crate::episode`]) and by the closed-loop robots of `phasebench-eval`, so that a trial's
//! world is made exactly as the reference episodes it is compared with were (a change to how
//! objects are dropped or cups are drawn lands on both paths at once). What differs between
//! the two is an argument: an episode draws its nominal cameras from the seed's stream
//! ([`Views::Drawn`], where every dataset drew them); a trial draws none ([`Views::None`]), its
//! robot carries its own camera.
//!
//! Each builder returns the seed's random stream where it left it, for what the caller does
//! next (datagen's phases, a trial's initial count).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::WorldVersion;
use crate::appearance::{Appearance, Preset, appearance, color, contrasting_color};
use crate::cameras::{Nominal, counting_views, pouring_views};
use crate::sim::counting::{CountingWorld, UnitMeshes};
use crate::sim::pouring::{Cup, PouringPhysics, PouringWorld, random_cup};

/// Objects of a counting episode.
pub const COUNTING_OBJECTS: usize = 15;

/// Whether a builder draws the episode's nominal camera views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Views {
    /// Drawn (a dataset episode).
    Drawn,
    /// Not drawn (a closed-loop trial): the stream goes on without them.
    None,
}

/// Mesh detail for images of `resolution`: (segments around objects, around particles).
pub fn mesh_detail(resolution: u32) -> (u32, u32) {
    // (objects, particles): segments around. A particle covers about resolution / 40 pixels, so
    // small images need very few triangles per particle.
    (
        resolution.div_ceil(8).clamp(8, 24),
        resolution.div_ceil(20).clamp(5, 12),
    )
}

/// The look of a counting world: floor and wall patterns of 0.15-0.6 m.
pub fn counting_appearance(rng: &mut ChaCha8Rng, preset: Preset) -> Appearance {
    appearance(rng, preset, 0.15..0.6)
}

/// A pouring world's random parts: its look, the cup and the particles' colour.
#[derive(Debug, Clone, PartialEq)]
pub struct PouringSetup {
    /// Table and wall patterns of 4-15 cm, light, camera roll.
    pub appearance: Appearance,
    /// The cup.
    pub cup: Cup,
    /// Particle colour (RGBA; alpha < 1 for translucent particles).
    pub particle_color: [f32; 4],
}

impl PouringSetup {
    /// The pouring world of this cup and particle colour under world `version`'s physics,
    /// meshed for images of `resolution`.
    pub fn world(&self, resolution: u32, version: WorldVersion) -> PouringWorld {
        PouringWorld::new(
            self.cup,
            self.particle_color,
            UnitMeshes::new(mesh_detail(resolution).1),
            PouringPhysics::of(version),
        )
    }
}

/// Draws a pouring world's look, cup and particle colour (particles contrast with the cup).
pub fn pouring_setup(rng: &mut ChaCha8Rng, preset: Preset) -> PouringSetup {
    let appearance = appearance(rng, preset, 0.04..0.15);
    let cup_color = color(rng, preset);
    let cup = random_cup(rng, cup_color);
    let particle = contrasting_color(rng, preset, cup_color, 0.2);
    let alpha = if rng.random_bool(0.7) {
        1.0
    } else {
        rng.random_range(0.6..0.95)
    };
    PouringSetup {
        appearance,
        cup,
        particle_color: [particle[0], particle[1], particle[2], alpha],
    }
}

/// A counting world as built from a seed.
pub struct CountingStart {
    /// The seed's stream, after the build.
    pub rng: ChaCha8Rng,
    /// Floor, walls, light and camera roll.
    pub appearance: Appearance,
    /// The episode's nominal views (empty for [`Views::None`]).
    pub views: Vec<Nominal>,
    /// [`COUNTING_OBJECTS`] objects dropped into C, settled.
    pub world: CountingWorld,
}

/// Builds the counting world of `seed`: its appearance of `preset`, the nominal views when
/// `views` asks for them, then [`COUNTING_OBJECTS`] objects dropped into C, meshed for images
/// of `resolution`.
pub fn counting(
    seed: u64,
    preset: Preset,
    resolution: u32,
    version: WorldVersion,
    views: Views,
) -> CountingStart {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let appearance = counting_appearance(&mut rng, preset);
    let views = match views {
        Views::Drawn => counting_views(&mut rng, appearance.roll, version),
        Views::None => Vec::new(),
    };
    let unit = UnitMeshes::new(mesh_detail(resolution).0);
    let mut world = CountingWorld::new(&mut rng, preset, unit);
    world.drop_objects(
        &mut rng,
        preset,
        COUNTING_OBJECTS,
        &[appearance.floor.color_a, appearance.floor.color_b],
    );
    CountingStart {
        rng,
        appearance,
        views,
        world,
    }
}

/// A pouring world as built from a seed.
pub struct PouringStart {
    /// The seed's stream, after the build.
    pub rng: ChaCha8Rng,
    /// Its look, cup and particle colour.
    pub setup: PouringSetup,
    /// The episode's nominal views (empty for [`Views::None`]).
    pub views: Vec<Nominal>,
    /// The empty cup under world `version`'s physics.
    pub world: PouringWorld,
}

/// Builds the pouring world of `seed`: look, cup and particle colour of `preset`, the world
/// meshed for images of `resolution` under `version`'s physics, then the nominal views when
/// `views` asks for them.
pub fn pouring(
    seed: u64,
    preset: Preset,
    resolution: u32,
    version: WorldVersion,
    views: Views,
) -> PouringStart {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let setup = pouring_setup(&mut rng, preset);
    let world = setup.world(resolution, version);
    let views = match views {
        Views::Drawn => pouring_views(&mut rng, setup.appearance.roll, setup.cup.height, version),
        Views::None => Vec::new(),
    };
    PouringStart {
        rng,
        setup,
        views,
        world,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::simulate;
    use phasebench_dataset::{SceneState, Task};

    /// What a counting world holds, in a few numbers: objects in C and the sums of every
    /// object's position, the first view's eye when drawn.
    fn counting_print(start: &CountingStart) -> String {
        let scene = start.world.scene(0, None);
        let (x, y) = scene.objects.iter().fold((0.0f64, 0.0f64), |(x, y), o| {
            (x + f64::from(o.position[0]), y + f64::from(o.position[1]))
        });
        let eye = start.views.first().map(|v| v.eye);
        format!("{} {x:.4} {y:.4} {eye:?}", scene.objects_in_area)
    }

    /// A pouring world in a few numbers: the cup's height and radii, the particles' alpha.
    fn pouring_print(start: &PouringStart) -> String {
        let cup = start.setup.cup;
        let eye = start.views.first().map(|v| v.eye);
        format!(
            "{:.4} {:.4} {:.4} {:.3} {eye:?}",
            cup.height, cup.rx, cup.ry, start.setup.particle_color[3]
        )
    }

    /// Datagen's episodes start from the builder (with their views), and what the builder
    /// makes of a seed on either path is pinned: a change to how a world is made shows here
    /// before it shows as datasets and trials that no longer match.
    #[test]
    fn a_seed_builds_the_pinned_world_on_both_paths() {
        let v = WorldVersion::V4;
        let drawn = counting(11, Preset::Train, 32, v, Views::Drawn);
        let trial = counting(11, Preset::Train, 32, v, Views::None);
        assert_eq!(drawn.views.len(), 4);
        assert!(trial.views.is_empty());
        let episode = simulate(Task::Counting, 0, 11, Preset::Train, 32, v);
        let SceneState::Counting(first) = &episode.phases[0].scene else {
            panic!("a counting episode")
        };
        assert_eq!(first.objects, drawn.world.scene(0, None).objects);
        assert_eq!(
            [counting_print(&drawn), counting_print(&trial)],
            [
                "15 -0.1850 0.4078 Some([2.5200758, 1.1654886, 1.7500186])",
                "15 0.3087 0.7411 None"
            ]
        );

        let drawn = pouring(11, Preset::Train, 32, v, Views::Drawn);
        let trial = pouring(11, Preset::Train, 32, v, Views::None);
        let episode = simulate(Task::Pouring, 0, 11, Preset::Train, 32, v);
        let SceneState::Pouring(first) = &episode.phases[0].scene else {
            panic!("a pouring episode")
        };
        assert_eq!(first.cup, drawn.world.scene(0).cup);
        assert_eq!(drawn.setup, trial.setup);
        assert_eq!(
            [pouring_print(&drawn), pouring_print(&trial)],
            [
                "0.0895 0.0430 0.0400 0.824 Some([-0.07049923, -0.15897629, 0.2690422])",
                "0.0895 0.0430 0.0400 0.824 None"
            ]
        );
    }
}
