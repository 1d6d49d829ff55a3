//! A procedural fixture generator: tiny counting datasets drawn in 2D, with no physics and no GPU.
//!
//! It exists so that the format, its tools and the training code can be tested before (and
//! independently of) the simulator. Each episode scatters N (default 15) discs and squares of
//! random colour and size on a textured floor inside an (undrawn) 2 m x 2 m area, beside a drawn
//! storage area. Phase `k` has the first `k` objects moved into storage, so the ground-truth
//! count (objects in the area) is `N - k` and there are `N + 1` phases. Fewer objects are drawn
//! larger (size x sqrt(15 / N)). Cameras look straight down from randomized heights, headings and
//! offsets; because the floor is flat this is an exact pinhole projection, and the extrinsics and
//! intrinsics written for every frame are the ones the pixels were drawn with.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::frame::{Camera, Episode, Frame};
use crate::info::{DatasetInfo, GeneratorInfo, ImageInfo, Provenance, Task, ViewInfo};
use crate::scene::{self, CountingScene, ObjectInfo, Rect, SceneObject, SceneState};

/// Objects per episode by default (phase 0 has all of them in the area); at most this many.
pub const FIXTURE_OBJECTS: u16 = 15;
/// Views per episode; the last is the robot's camera.
pub const FIXTURE_VIEWS: u16 = 4;

/// Configuration of a fixture dataset.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FixtureConfig {
    /// Training episodes.
    pub train_episodes: u32,
    /// Validation episodes.
    pub val_episodes: u32,
    /// Image width and height in pixels.
    pub resolution: u32,
    /// Master seed.
    pub seed: u64,
    /// Objects per episode, 1..=15 (phases: objects + 1).
    #[serde(default = "default_objects")]
    pub objects: u16,
}

fn default_objects() -> u16 {
    FIXTURE_OBJECTS
}

impl Default for FixtureConfig {
    fn default() -> Self {
        Self {
            train_episodes: 2,
            val_episodes: 1,
            resolution: 32,
            seed: 0,
            objects: FIXTURE_OBJECTS,
        }
    }
}

/// The dataset metadata of a fixture.
pub fn fixture_info(config: &FixtureConfig) -> DatasetInfo {
    DatasetInfo {
        format_version: crate::info::FORMAT_VERSION.to_string(),
        name: "phasebench-fixture-counting".to_string(),
        version: "0.1.0".to_string(),
        task: Task::Counting,
        num_phases: config.objects + 1,
        views: (0..FIXTURE_VIEWS)
            .map(|index| ViewInfo {
                index,
                name: crate::episode_log::camera_frame(index),
                is_robot_view: index == FIXTURE_VIEWS - 1,
            })
            .collect(),
        image: ImageInfo {
            width: config.resolution,
            height: config.resolution,
            channels: 3,
        },
        splits: std::collections::BTreeMap::new(),
        generator: GeneratorInfo {
            name: "phasebench-dataset fixture".to_string(),
            seed: config.seed,
            config: serde_json::to_value(config).expect("plain struct"),
        },
        provenance: Provenance::default(),
    }
}

#[derive(Debug, Clone, Copy)]
enum Shape {
    Disc,
    Square,
}

#[derive(Debug, Clone)]
struct Object {
    id: u16,
    shape: Shape,
    /// Radius (disc) or half side (square), metres.
    size: f32,
    color: [u8; 3],
    /// Position in the area, metres.
    area_xy: [f32; 2],
    /// Position in storage, metres.
    storage_xy: [f32; 2],
}

#[derive(Debug, Clone, Copy, Serialize)]
#[serde(rename_all = "snake_case")]
enum Texture {
    Solid,
    Checker,
    Stripes,
}

/// An episode's randomization, as drawn and as recorded: its objects are recorded as the same
/// [`ObjectInfo`] records as the simulator's (flat discs are cylinders, flat squares boxes,
/// [`FLAT_HALF_HEIGHT`] thick); where they lie is in the scene records.
#[derive(Debug, Clone, Serialize)]
struct Randomization {
    floor_texture: Texture,
    floor_colors: [[u8; 3]; 2],
    texture_scale_m: f32,
    storage_color: [u8; 3],
    brightness: f32,
    #[serde(serialize_with = "object_infos")]
    objects: Vec<Object>,
}

fn object_infos<S: serde::Serializer>(objects: &[Object], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(objects.iter().map(Object::info))
}

/// Half the thickness of the fixture's flat objects in the scene records, metres.
pub const FLAT_HALF_HEIGHT: f32 = 0.005;

/// Area C of the fixture.
pub const FIXTURE_AREA: Rect = Rect {
    center: [0.0, 0.0],
    half_size: [1.0, 1.0],
};

/// The fixture's storage area.
pub const FIXTURE_STORAGE: Rect = Rect {
    center: [0.5 * (STORAGE_X0 + STORAGE_X1), 0.0],
    half_size: [0.5 * (STORAGE_X1 - STORAGE_X0), 1.0],
};

impl Object {
    fn info(&self) -> ObjectInfo {
        ObjectInfo {
            id: u32::from(self.id),
            shape: match self.shape {
                Shape::Disc => scene::Shape::Cylinder {
                    radius: self.size,
                    half_height: FLAT_HALF_HEIGHT,
                },
                Shape::Square => scene::Shape::Box {
                    half: [self.size, self.size, FLAT_HALF_HEIGHT],
                },
            },
            color: [
                f32::from(self.color[0]) / 255.0,
                f32::from(self.color[1]) / 255.0,
                f32::from(self.color[2]) / 255.0,
                1.0,
            ],
        }
    }

    /// The object at `phase`: in storage once `phase` has passed its id.
    fn at(&self, phase: u16) -> SceneObject {
        let in_area = self.id >= phase;
        let [x, y] = if in_area {
            self.area_xy
        } else {
            self.storage_xy
        };
        let info = self.info();
        SceneObject {
            id: info.id,
            shape: info.shape,
            color: info.color,
            position: [x, y, FLAT_HALF_HEIGHT],
            rotation: [0.0, 0.0, 0.0, 1.0],
            in_area: FIXTURE_AREA.contains(x, y),
            in_storage: FIXTURE_STORAGE.contains(x, y),
        }
    }
}

/// Storage area: x in [STORAGE_X0, STORAGE_X1], y in [-1, 1].
const STORAGE_X0: f32 = 1.3;
const STORAGE_X1: f32 = 2.1;

fn random_color(rng: &mut ChaCha8Rng) -> [u8; 3] {
    [rng.random(), rng.random(), rng.random()]
}

fn randomize(rng: &mut ChaCha8Rng, n_objects: u16) -> Randomization {
    let scale = (f32::from(FIXTURE_OBJECTS) / f32::from(n_objects.max(1))).sqrt();
    let floor_texture = match rng.random_range(0..3) {
        0 => Texture::Solid,
        1 => Texture::Checker,
        _ => Texture::Stripes,
    };
    let objects = (0..n_objects)
        .map(|id| {
            let row = f32::from(id / 3);
            let col = f32::from(id % 3);
            Object {
                id,
                shape: if rng.random_bool(0.5) {
                    Shape::Disc
                } else {
                    Shape::Square
                },
                size: scale * rng.random_range(0.07..0.13),
                color: random_color(rng),
                area_xy: [rng.random_range(-0.85..0.85), rng.random_range(-0.85..0.85)],
                storage_xy: [STORAGE_X0 + 0.15 + 0.25 * col, -0.8 + 0.38 * row],
            }
        })
        .collect();
    Randomization {
        floor_texture,
        floor_colors: [random_color(rng), random_color(rng)],
        texture_scale_m: rng.random_range(0.15..0.5),
        storage_color: random_color(rng),
        brightness: rng.random_range(0.7..1.0),
        objects,
    }
}

/// A downward-looking camera at `(x, y, z)` with `heading` (radians) about the vertical axis.
fn downward_camera(x: f32, y: f32, z: f32, heading: f32, resolution: u32, fov_y: f32) -> Camera {
    let (s, c) = heading.sin_cos();
    // Columns: camera x (image right), camera y (image down), camera z (forward = -Z world).
    let (cx, cy, cz) = ([c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]);
    Camera {
        world_from_camera: [
            cx[0], cy[0], cz[0], x, //
            cx[1], cy[1], cz[1], y, //
            cx[2], cy[2], cz[2], z, //
            0.0, 0.0, 0.0, 1.0,
        ],
        intrinsics: Camera::pinhole_intrinsics(resolution, resolution, fov_y),
    }
}

/// The floor point seen at pixel centre `(u, v)`.
fn floor_point(camera: &Camera, u: f32, v: f32) -> [f32; 2] {
    let k = &camera.intrinsics;
    let m = &camera.world_from_camera;
    let ray = [(u - k[2]) / k[0], (v - k[5]) / k[4], 1.0];
    let dir = [
        m[0] * ray[0] + m[1] * ray[1] + m[2] * ray[2],
        m[4] * ray[0] + m[5] * ray[1] + m[6] * ray[2],
        m[8] * ray[0] + m[9] * ray[1] + m[10] * ray[2],
    ];
    let t = -m[11] / dir[2];
    [m[3] + t * dir[0], m[7] + t * dir[1]]
}

fn shade(color: [u8; 3], brightness: f32) -> [u8; 3] {
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "clamped to 0..=255"
    )]
    color.map(|c| (f32::from(c) * brightness).round().clamp(0.0, 255.0) as u8)
}

#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_precision_loss,
    reason = "rem_euclid(2.0) of a floor is 0.0 or 1.0; pixel indices are far below 2^23"
)]
fn draw(r: &Randomization, phase: u16, camera: &Camera, resolution: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(crate::image::rgb_len(resolution, resolution));
    for v in 0..resolution {
        for u in 0..resolution {
            let [x, y] = floor_point(camera, u as f32 + 0.5, v as f32 + 0.5);
            let cell = |scale: f32, coord: f32| (coord / scale).floor().rem_euclid(2.0) as u8;
            let floor = match r.floor_texture {
                Texture::Solid => r.floor_colors[0],
                Texture::Checker => {
                    r.floor_colors
                        [usize::from(cell(r.texture_scale_m, x) ^ cell(r.texture_scale_m, y))]
                }
                Texture::Stripes => r.floor_colors[usize::from(cell(r.texture_scale_m, x + y))],
            };
            let mut color = if (STORAGE_X0..=STORAGE_X1).contains(&x) && (-1.0..=1.0).contains(&y) {
                r.storage_color
            } else {
                floor
            };
            // Later objects are drawn on top of earlier ones.
            for object in &r.objects {
                let [ox, oy] = if object.id < phase {
                    object.storage_xy
                } else {
                    object.area_xy
                };
                let (dx, dy) = (x - ox, y - oy);
                let inside = match object.shape {
                    Shape::Disc => dx * dx + dy * dy <= object.size * object.size,
                    Shape::Square => dx.abs() <= object.size && dy.abs() <= object.size,
                };
                if inside {
                    color = object.color;
                }
            }
            rgb.extend_from_slice(&shade(color, r.brightness));
        }
    }
    rgb
}

/// Generates episode `id` of a fixture. Deterministic in (`config.seed`, `id`).
pub fn fixture_episode(config: &FixtureConfig, id: u64, split: &str) -> Episode {
    let seed = crate::seed::episode_seed(config.seed, id);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    assert!(
        (1..=FIXTURE_OBJECTS).contains(&config.objects),
        "fixture objects must be 1..={FIXTURE_OBJECTS}"
    );
    let randomization = randomize(&mut rng, config.objects);
    let res = config.resolution;
    let mut frames = Vec::new();
    let mut scene = Vec::new();
    for phase in 0..=config.objects {
        let count = u32::from(config.objects - phase);
        for view in 0..FIXTURE_VIEWS {
            // Nominal poses differ per view; every picture is jittered slightly.
            let robot = view == FIXTURE_VIEWS - 1;
            let heading =
                f32::from(view) * std::f32::consts::FRAC_PI_2 + rng.random_range(-0.1..0.1);
            let height = if robot { 2.4 } else { 3.2 } + rng.random_range(-0.1..0.1);
            let (x, y) = (
                0.3 + rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
            );
            let fov = if robot { 1.2 } else { 1.0 };
            let camera = downward_camera(x, y, height, heading, res, fov);
            frames.push(Frame {
                view,
                phase,
                rgb: draw(&randomization, phase, &camera, res),
                count,
                camera,
            });
        }
        scene.push(SceneState::Counting(CountingScene {
            phase,
            objects_in_area: count,
            area: FIXTURE_AREA,
            storage: FIXTURE_STORAGE,
            objects: randomization.objects.iter().map(|o| o.at(phase)).collect(),
            robot: None,
        }));
    }
    Episode {
        id,
        split: split.to_string(),
        seed,
        randomization: serde_json::to_value(&randomization).expect("plain struct"),
        frames,
        scene,
    }
}

/// Every episode of a fixture: ids `0..train` in `train`, then the validation episodes in `val`.
pub fn fixture_episodes(config: &FixtureConfig) -> impl Iterator<Item = Episode> + '_ {
    let train = u64::from(config.train_episodes);
    let total = train + u64::from(config.val_episodes);
    (0..total).map(move |id| fixture_episode(config, id, if id < train { "train" } else { "val" }))
}

/// Writes the fixture of `config` as a dataset at `root` (what `phasebench dataset fixture`
/// runs).
pub fn write_fixture(
    root: &std::path::Path,
    config: &FixtureConfig,
    options: crate::WriterOptions,
) -> crate::Result<crate::WriteSummary> {
    let mut writer = crate::DatasetWriter::create(root, fixture_info(config), options)?;
    for episode in fixture_episodes(config) {
        writer.add_episode(episode)?;
    }
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_round_trips() {
        let camera = downward_camera(0.3, -0.2, 3.0, 0.7, 32, 1.0);
        // The pixel centre looks at the point below the camera.
        let [x, y] = floor_point(&camera, 16.0, 16.0);
        assert!((x - 0.3).abs() < 1e-5 && (y + 0.2).abs() < 1e-5);
    }

    #[test]
    fn phases_move_objects_and_episodes_differ() {
        let config = FixtureConfig {
            resolution: 24,
            ..FixtureConfig::default()
        };
        let a = fixture_episode(&config, 0, "train");
        let b = fixture_episode(&config, 1, "train");
        assert_eq!(a.frames.len(), 64);
        assert_ne!(a.frames[0].rgb, b.frames[0].rgb, "episodes look different");
        assert_eq!(a, fixture_episode(&config, 0, "train"), "deterministic");
        let counts: Vec<u32> = a
            .frames
            .iter()
            .filter(|f| f.view == 0)
            .map(|f| f.count)
            .collect();
        assert_eq!(counts, (0..=15).rev().collect::<Vec<_>>());
        let first = &a.frames[0].rgb;
        let last = &a.frames[a.frames.len() - 4].rgb;
        assert_ne!(first, last, "moving objects changes the picture");
    }

    #[test]
    fn scene_records_place_every_object_where_it_is_drawn() {
        let config = FixtureConfig {
            resolution: 16,
            objects: 6,
            ..FixtureConfig::default()
        };
        let e = fixture_episode(&config, 2, "train");
        for (phase, scene) in e.scene.iter().enumerate() {
            let SceneState::Counting(s) = scene else {
                panic!("a fixture scene is a counting scene");
            };
            assert_eq!(usize::from(s.phase), phase);
            assert_eq!(s.objects.len(), 6);
            let in_area = s.objects.iter().filter(|o| o.in_area).count();
            assert_eq!(in_area, 6 - phase, "phase {phase}");
            assert_eq!(s.objects_in_area as usize, in_area);
            assert!(s.objects.iter().all(|o| o.in_area != o.in_storage));
        }
        let record = &e.randomization["objects"];
        assert_eq!(record.as_array().unwrap().len(), 6);
        let info: ObjectInfo = serde_json::from_value(record[0].clone()).unwrap();
        assert_eq!(info, e.scene[0].as_counting().unwrap().objects[0].info());
    }

    #[test]
    fn fewer_objects_give_fewer_phases() {
        let config = FixtureConfig {
            resolution: 24,
            objects: 4,
            ..FixtureConfig::default()
        };
        assert_eq!(fixture_info(&config).num_phases, 5);
        let e = fixture_episode(&config, 0, "train");
        let counts: Vec<u32> = e
            .frames
            .iter()
            .filter(|f| f.view == 0)
            .map(|f| f.count)
            .collect();
        assert_eq!(counts, vec![4, 3, 2, 1, 0]);
        assert_eq!(e.scene.len(), 5);
    }
}
