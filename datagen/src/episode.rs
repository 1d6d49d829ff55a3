//! One episode: simulate the task's phases, place the cameras, render every (phase, view).

use phasebench_dataset::scene::{ObjectInfo, RobotPose, SceneState};
use phasebench_dataset::{Camera, Episode, Frame, Task};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::WorldVersion;
use crate::appearance::{Appearance, Preset};
use crate::cameras::Nominal;
use crate::render::{Instance, RenderError, RenderScene, Renderer, Shot};
use crate::sim::pouring::{Cup, PER_PHASE};
use crate::world::{self, CountingStart, PouringSetup, PouringStart, Views};

/// Phases per sequence for both tasks.
pub const NUM_PHASES: u16 = 16;
/// Views per episode; the last is the robot's sensor.
pub const NUM_VIEWS: u16 = 4;
/// Camera names of a task, in view order.
pub fn view_names(task: Task) -> [&'static str; 4] {
    match task {
        Task::Counting => ["overhead_0", "overhead_1", "overhead_2", "robot_head"],
        Task::Pouring => ["side_0", "side_1", "side_2", "robot_hand"],
    }
}

/// The world at one phase.
pub struct PhaseState {
    /// What to draw.
    pub instances: Vec<Instance>,
    /// Ground truth counted in the world: objects in C / particles in the cup.
    pub count: u32,
    /// Scene state for the episode log.
    pub scene: SceneState,
}

/// What was drawn for a counting episode, recorded with it (`SimulatedEpisode::randomization`;
/// a JSON object, its keys sorted as every record's are).
#[derive(Serialize)]
struct CountingRandomization<'a> {
    appearance: &'a Appearance,
    objects: &'a [ObjectInfo],
    preset: Preset,
    views: &'a [Nominal],
}

/// What was drawn for a pouring episode, recorded with it.
#[derive(Serialize)]
struct PouringRandomization<'a> {
    appearance: &'a Appearance,
    cup: &'a Cup,
    particle_color: [f32; 4],
    particle_radius: f32,
    preset: Preset,
    views: &'a [Nominal],
}

/// A simulated episode, ready to render.
pub struct SimulatedEpisode {
    /// Episode id.
    pub id: u64,
    /// Episode seed.
    pub seed: u64,
    /// Appearance.
    pub appearance: Appearance,
    /// Every randomized parameter.
    pub randomization: serde_json::Value,
    /// One state per phase.
    pub phases: Vec<PhaseState>,
    /// `cameras[phase][view]`.
    pub cameras: Vec<Vec<Camera>>,
    /// Physics steps taken.
    pub physics_steps: usize,
}

fn cameras(views: &[Nominal], rng: &mut ChaCha8Rng, resolution: u32) -> Vec<Vec<Camera>> {
    (0..NUM_PHASES)
        .map(|_| {
            views
                .iter()
                .map(|v| v.sample(rng, resolution, resolution))
                .collect()
        })
        .collect()
}

/// Simulates episode `id` of `task` from `seed`. Deterministic.
pub fn simulate(
    task: Task,
    id: u64,
    seed: u64,
    preset: Preset,
    resolution: u32,
    version: WorldVersion,
) -> SimulatedEpisode {
    match task {
        Task::Counting => simulate_counting(id, seed, preset, resolution, version),
        Task::Pouring => simulate_pouring(id, seed, preset, resolution, version),
    }
}

fn simulate_counting(
    id: u64,
    seed: u64,
    preset: Preset,
    resolution: u32,
    version: WorldVersion,
) -> SimulatedEpisode {
    let CountingStart {
        mut rng,
        appearance,
        views,
        mut world,
    } = world::counting(seed, preset, resolution, version, Views::Drawn);
    // The robot stands where its head camera is, facing C's centre (the camera does not move).
    let head = views[usize::from(NUM_VIEWS - 1)];
    let robot = RobotPose {
        position: [head.eye[0], head.eye[1]],
        heading: (head.target[1] - head.eye[1]).atan2(head.target[0] - head.eye[0]),
    };
    let mut phases = Vec::new();
    for phase in 0..NUM_PHASES {
        let scene = world.scene(phase, Some(robot));
        phases.push(PhaseState {
            instances: world.instances(),
            count: scene.objects_in_area,
            scene: SceneState::Counting(scene),
        });
        if phase + 1 < NUM_PHASES {
            world.move_random_to_storage(&mut rng);
        }
    }
    let cameras = cameras(&views, &mut rng, resolution);
    let objects: Vec<ObjectInfo> = world.objects().cloned().collect();
    let randomization = CountingRandomization {
        appearance: &appearance,
        objects: &objects,
        preset,
        views: &views,
    };
    SimulatedEpisode {
        id,
        seed,
        randomization: serde_json::to_value(randomization).expect("plain data serializes"),
        appearance,
        phases,
        cameras,
        physics_steps: world.steps,
    }
}

/// What the renderer draws of a world of `appearance` holding `instances`.
pub fn render_scene(appearance: &Appearance, instances: Vec<Instance>) -> RenderScene {
    RenderScene {
        floor: appearance.floor,
        background: appearance.background,
        light: appearance.light,
        sky: appearance.sky,
        instances,
    }
}

/// Renders one view of every phase of a simulated episode (e.g. the robot's, a reference
/// sequence): `[phase] -> RGB`, each image independent of its batch
/// ([`Renderer::render_independent`]), like the closed-loop trials' images it is compared with.
pub fn render_view(
    sim: &SimulatedEpisode,
    renderer: &mut Renderer,
    view: u16,
) -> Result<Vec<Vec<u8>>, RenderError> {
    let scenes: Vec<RenderScene> = sim
        .phases
        .iter()
        .map(|p| render_scene(&sim.appearance, p.instances.clone()))
        .collect();
    let shots: Vec<Shot<'_>> = scenes
        .iter()
        .zip(&sim.cameras)
        .map(|(scene, cameras)| Shot {
            scene,
            camera: &cameras[usize::from(view)],
        })
        .collect();
    renderer.render_independent(&shots)
}

fn simulate_pouring(
    id: u64,
    seed: u64,
    preset: Preset,
    resolution: u32,
    version: WorldVersion,
) -> SimulatedEpisode {
    let PouringStart {
        mut rng,
        setup:
            PouringSetup {
                appearance,
                cup,
                particle_color,
            },
        views,
        mut world,
    } = world::pouring(seed, preset, resolution, version, Views::Drawn);
    let mut phases = Vec::new();
    for phase in 0..NUM_PHASES {
        let scene = world.scene(phase);
        phases.push(PhaseState {
            instances: world.instances(),
            count: scene.particles_in_cup,
            scene: SceneState::Pouring(scene),
        });
        if phase + 1 < NUM_PHASES {
            world.pour_in(PER_PHASE, &mut rng);
        }
    }
    let cameras = cameras(&views, &mut rng, resolution);
    SimulatedEpisode {
        id,
        seed,
        randomization: serde_json::to_value(PouringRandomization {
            appearance: &appearance,
            cup: &cup,
            particle_color,
            particle_radius: world.radius,
            preset,
            views: &views,
        })
        .expect("plain data serializes"),
        appearance,
        phases,
        cameras,
        physics_steps: world.steps,
    }
}

/// Renders every (phase, view) of a simulated episode into a dataset episode.
pub fn render(
    sim: SimulatedEpisode,
    renderer: &mut Renderer,
    split: &str,
) -> Result<Episode, RenderError> {
    let scenes: Vec<RenderScene> = sim
        .phases
        .iter()
        .map(|p| render_scene(&sim.appearance, p.instances.clone()))
        .collect();
    let mut shots = Vec::new();
    for (phase, scene) in scenes.iter().enumerate() {
        for camera in &sim.cameras[phase] {
            shots.push(Shot { scene, camera });
        }
    }
    let images = renderer.render(&shots)?;
    let views = usize::from(NUM_VIEWS);
    let frames = images
        .into_iter()
        .enumerate()
        .map(|(i, rgb)| {
            let (phase, view) = (i / views, i % views);
            Frame {
                view: u16::try_from(view).expect("4 views"),
                phase: u16::try_from(phase).expect("16 phases"),
                rgb,
                count: sim.phases[phase].count,
                camera: sim.cameras[phase][view],
            }
        })
        .collect();
    Ok(Episode {
        id: sim.id,
        split: split.to_string(),
        seed: sim.seed,
        randomization: sim.randomization,
        frames,
        scene: sim.phases.into_iter().map(|p| p.scene).collect(),
    })
}

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use rand::SeedableRng;

    use super::*;
    use crate::cameras::Framing;
    use crate::render::project;
    use crate::world::COUNTING_OBJECTS;

    const SIZE: u32 = 64;

    fn inside(camera: &Camera, point: [f32; 3]) -> bool {
        let (u, v, depth) = project(camera, Vec3::from_array(point));
        #[expect(clippy::cast_precision_loss, reason = "64 is exact")]
        let size = SIZE as f32;
        depth > 0.0 && (0.0..size).contains(&u) && (0.0..size).contains(&v)
    }

    /// Objects in C at phase 0 that the robot view does not show (centres projected outside
    /// the image), over `episodes` episodes of world `version`.
    fn unseen_objects(version: WorldVersion, episodes: u64) -> (usize, usize) {
        let (mut unseen, mut total) = (0, 0);
        for id in 0..episodes {
            let sim = simulate(Task::Counting, id, 100 + id, Preset::Train, SIZE, version);
            let robot = &sim.cameras[0][usize::from(NUM_VIEWS - 1)];
            let SceneState::Counting(scene) = &sim.phases[0].scene else {
                panic!("a counting scene");
            };
            for object in scene.objects.iter().filter(|o| o.in_area) {
                total += 1;
                unseen += usize::from(!inside(robot, object.position));
            }
        }
        (unseen, total)
    }

    /// Points of C (its corners, on the floor and 0.15 m up) that the head camera does not
    /// show from some viewpoint the robot can take (every 0.1 m of the perimeter, both ends of
    /// the camera's height range) in world `version`.
    fn unseen_points_of_c(version: WorldVersion) -> usize {
        let half = crate::sim::counting::AREA_HALF;
        let mut unseen = 0;
        for step in 0..80u8 {
            let t = f32::from(step) * 0.1;
            for height in Framing::of(version).head_height {
                let position = crate::cameras::head_position(t, version);
                let camera = crate::cameras::head_camera(position, height, 0.0, version).sample(
                    &mut ChaCha8Rng::seed_from_u64(0),
                    SIZE,
                    SIZE,
                );
                for corner in [[-half, -half], [-half, half], [half, -half], [half, half]] {
                    for z in [0.0, 0.15] {
                        unseen += usize::from(!inside(&camera, [corner[0], corner[1], z]));
                    }
                }
            }
        }
        unseen
    }

    /// Issue #21: from world version 3 on, the counting robot's head camera sees all of C
    /// wherever on the perimeter it stands, and every object in C of generated episodes.
    /// Version 2's camera (about 1 m up on the perimeter) did not see C's near corners.
    #[test]
    fn v3_head_camera_sees_all_of_c() {
        let (unseen, total) = unseen_objects(WorldVersion::V3, 6);
        assert_eq!(total, 6 * COUNTING_OBJECTS);
        assert_eq!(
            unseen, 0,
            "{unseen} of {total} objects out of the robot view"
        );
        assert_eq!(unseen_points_of_c(WorldVersion::V3), 0);
        assert!(
            unseen_points_of_c(WorldVersion::V2) > 0,
            "version 2 missed C's corners"
        );
    }

    /// The image rows (robot view) of a full cup's fill level and of its mid-height, on the
    /// cup's axis, and the cup's height.
    fn full_cup_rows(seed: u64, version: WorldVersion) -> (f32, f32) {
        let sim = simulate(Task::Pouring, 0, seed, Preset::Train, SIZE, version);
        let full = usize::from(NUM_PHASES - 1);
        let robot = &sim.cameras[full][usize::from(NUM_VIEWS - 1)];
        let SceneState::Pouring(scene) = &sim.phases[full].scene else {
            panic!("a pouring scene");
        };
        // The level: the height below which 95 % of the particles' tops lie.
        let mut tops: Vec<f32> = scene
            .particles
            .iter()
            .map(|p| p[2] + scene.particle_radius)
            .collect();
        tops.sort_by(f32::total_cmp);
        let level = tops[tops.len() * 95 / 100];
        let height = scene.cup.height;
        for z in [0.0, level, height] {
            assert!(inside(robot, [0.0, 0.0, z]), "seed {seed}: z {z} unseen");
        }
        let row = |z: f32| project(robot, Vec3::new(0.0, 0.0, z)).1;
        (row(level), row(0.5 * height))
    }

    /// Issue #21: in world version 3 a full cup's level is above the cup's mid-height in the
    /// robot view, and the hand camera sees the cup closer than version 2's did (the level
    /// rises more pixels per phase).
    #[test]
    fn v3_full_cup_level_is_above_mid_height_in_the_robot_view() {
        for seed in [3, 4, 5] {
            let (level, mid) = full_cup_rows(seed, WorldVersion::V3);
            assert!(
                level < mid,
                "seed {seed}: level row {level}, mid-height row {mid}"
            );
            let (level_v2, mid_v2) = full_cup_rows(seed, WorldVersion::V2);
            assert!(
                mid - level > 1.3 * (mid_v2 - level_v2),
                "seed {seed}: {} px from mid-height to the level, version 2 {} px",
                mid - level,
                mid_v2 - level_v2
            );
        }
    }
}
