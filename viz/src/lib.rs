//! Visualization in rerun: dataset episodes, MCAP episode logs and closed-loop rollouts (MCAP
//! rollout logs of benchmark trials, [`RolloutView`]) become rerun recordings (`.rrd` files, or
//! a stream to a running viewer).
//!
//! Everything is logged through one [`Recorder`]: an episode is first turned into a
//! format-neutral [`EpisodeView`] (from a dataset with [`EpisodeView::from_dataset`], from an
//! MCAP log with [`EpisodeView::from_mcap`]) and then logged by [`Recorder::log_episode`] on the
//! `phase` timeline. Rollouts log with the same camera and scene helpers on the `robot_step`
//! timeline ([`Recorder::log_rollout_step`]). Several episodes go side by side under
//! `episodes/<name>/`.
//!
//! Entities of an episode (under `episodes/<name>/`):
//! - `world`: z-up world; `world/cameras/view_<v>`: the camera's pose (Transform3D), its pinhole
//!   (OpenCV axes: the 3D view shows the frustum) and its image;
//! - `world/objects/{boxes,cylinders,spheres,capsules,hulls}`, `world/area`, `world/storage`,
//!   `world/robot_base` (counting); `world/cup`, `world/particles` (pouring), all drawn from the
//!   typed scene records ([`phasebench_dataset::scene`]) alone;
//! - `ground_truth/count`: a scalar per phase.
//!
//! It reads data through `phasebench-dataset`; it does not simulate, train or evaluate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_dataset::episode_log::{self, EpisodeLog};
use phasebench_dataset::scene::{CountingScene, PouringScene, SceneObject, SceneState, Shape};
use phasebench_dataset::{Dataset, DatasetError};
use rerun::RecordingStream;

/// Errors of this crate, naming the file or episode at fault.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// Reading the dataset or the log failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The episode is not in the dataset.
    #[error("{}: no episode {episode} in any split", dataset.display())]
    NoSuchEpisode {
        /// The dataset.
        dataset: PathBuf,
        /// The episode id asked for.
        episode: u64,
    },
    /// rerun refused to open the sink or log.
    #[error("{target}: rerun: {message}")]
    Rerun {
        /// The `.rrd` path or viewer URL.
        target: String,
        /// What rerun said.
        message: String,
    },
}

/// Result alias.
pub type Result<T, E = VizError> = std::result::Result<T, E>;

/// One camera picture with its pose and intrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraShot {
    /// View index.
    pub view: u16,
    /// PNG bytes.
    pub png: Vec<u8>,
    /// Camera position in the world.
    pub translation: [f32; 3],
    /// World-from-camera rotation, row-major, OpenCV camera axes (x right, y down, z forward).
    pub rotation: [[f32; 3]; 3],
    /// Row-major pinhole matrix K.
    pub k: [f32; 9],
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

/// One phase of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseView {
    /// Phase index.
    pub phase: u16,
    /// Ground-truth count (objects in the area, particles in the cup).
    pub count: Option<u32>,
    /// The simulator's scene state (`/scene` of the log), if known.
    pub scene: Option<SceneState>,
    /// The pictures of this phase, by view.
    pub shots: Vec<CameraShot>,
    /// Per-frame signals to plot beside the cameras (`phasebench progress` files), by name.
    pub signals: BTreeMap<String, f64>,
}

/// An episode, ready to log.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeView {
    /// Name under `episodes/`.
    pub name: String,
    /// `counting` or `pouring`.
    pub task: String,
    /// Phases in order.
    pub phases: Vec<PhaseView>,
}

fn quaternion_to_rows(q: [f64; 4]) -> [[f32; 3]; 3] {
    let [x, y, z, w] = q;
    let n = (x * x + y * y + z * z + w * w).sqrt().max(1e-12);
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    #[expect(
        clippy::cast_possible_truncation,
        reason = "poses are stored as f32 everywhere else"
    )]
    let f = |v: f64| v as f32;
    [
        [
            f(1.0 - 2.0 * (y * y + z * z)),
            f(2.0 * (x * y - z * w)),
            f(2.0 * (x * z + y * w)),
        ],
        [
            f(2.0 * (x * y + z * w)),
            f(1.0 - 2.0 * (x * x + z * z)),
            f(2.0 * (y * z - x * w)),
        ],
        [
            f(2.0 * (x * z - y * w)),
            f(2.0 * (y * z + x * w)),
            f(1.0 - 2.0 * (x * x + y * y)),
        ],
    ]
}

impl EpisodeView {
    /// Attaches the signals of `file` whose `episode_index` is `episode`, frame by phase:
    /// plotted under `episodes/<name>/signals/<signal>` on the phase timeline. Returns how many
    /// frames had any.
    pub fn attach_signals(
        &mut self,
        file: &phasebench_dataset::lerobot::signals::FrameSignals,
        episode: i64,
    ) -> usize {
        let mut attached = 0;
        for (row, (&e, &f)) in file.episode_index.iter().zip(&file.frame_index).enumerate() {
            let Some(phase) = self
                .phases
                .iter_mut()
                .find(|p| e == episode && i64::from(p.phase) == f)
            else {
                continue;
            };
            attached += 1;
            for (d, values) in &file.signals {
                if let Some(v) = values[row] {
                    phase.signals.insert(d.name.clone(), v);
                }
            }
        }
        attached
    }

    /// Episode `episode` of the dataset at `root` (any split): images and cameras from the
    /// Parquet shards, scene states from its MCAP log.
    pub fn from_dataset(root: &Path, episode: u64) -> Result<Self> {
        let ds = Dataset::open(root)?;
        let no_such = || VizError::NoSuchEpisode {
            dataset: root.to_path_buf(),
            episode,
        };
        if ds.info().split_of(episode).is_none() {
            return Err(no_such());
        }
        let rows = ds.episode_rows(episode)?;
        let log = ds.episode_log(episode)?;
        let mut phases: BTreeMap<u16, PhaseView> = BTreeMap::new();
        for r in &rows {
            let m = &r.camera.world_from_camera;
            let k = r.camera.intrinsics;
            let phase = phases.entry(r.phase).or_insert_with(|| PhaseView {
                phase: r.phase,
                count: Some(r.count),
                scene: log.scene.get(&r.phase).cloned(),
                shots: Vec::new(),
                signals: BTreeMap::new(),
            });
            phase.shots.push(CameraShot {
                view: r.view,
                png: r.png.clone(),
                translation: [m[3], m[7], m[11]],
                rotation: [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]],
                k,
                width: r.width,
                height: r.height,
            });
        }
        Ok(Self {
            name: format!("episode_{episode:06}"),
            task: ds.info().task.as_str().to_string(),
            phases: phases.into_values().collect(),
        })
    }

    /// An MCAP episode log on its own: images, calibrations and poses, ground truth and scene.
    pub fn from_mcap(path: &Path) -> Result<Self> {
        let log = episode_log::read_episode_log(path)?;
        Ok(Self::from_log(&log, path))
    }

    pub(crate) fn from_log(log: &EpisodeLog, path: &Path) -> Self {
        let mut phases: BTreeMap<u16, PhaseView> = BTreeMap::new();
        for (&(view, phase), png) in &log.images {
            let entry = phases.entry(phase).or_insert_with(|| PhaseView {
                phase,
                count: log.ground_truth.get(&phase).copied(),
                scene: log.scene.get(&phase).cloned(),
                shots: Vec::new(),
                signals: BTreeMap::new(),
            });
            let (t, q) = log
                .poses
                .get(&(view, phase))
                .copied()
                .unwrap_or(([0.0; 3], [0.0, 0.0, 0.0, 1.0]));
            let (k, width, height) = log.intrinsics.get(&(view, phase)).copied().unwrap_or((
                [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                1,
                1,
            ));
            #[expect(
                clippy::cast_possible_truncation,
                reason = "the log stores f64, the rest of the pipeline f32"
            )]
            entry.shots.push(CameraShot {
                view,
                png: png.clone(),
                translation: t.map(|v| v as f32),
                rotation: quaternion_to_rows(q),
                k: k.map(|v| v as f32),
                width,
                height,
            });
        }
        let name = log.episode_id().map_or_else(
            || {
                path.file_stem().map_or_else(
                    || "episode".into(),
                    |s| s.to_string_lossy().replace('.', "_"),
                )
            },
            |id| format!("episode_{id:06}"),
        );
        Self {
            name,
            task: log.metadata.get("task").cloned().unwrap_or_default(),
            phases: phases.into_values().collect(),
        }
    }
}

/// One step of a closed-loop rollout (logged by the evaluation crate).
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutStep {
    /// Step index (the `robot_step` timeline).
    pub step: i64,
    /// Robot base position in the world.
    pub robot_position: [f32; 3],
    /// The action taken ("next", "previous", "stay", or a planner command).
    pub action: String,
    /// Index of the nearest neighbour in the reference sequence.
    pub nn_index: usize,
    /// Distance (in phases) still to go to the goal.
    pub distance_to_goal: f32,
    /// The robot camera's picture, if any.
    pub shot: Option<CameraShot>,
    /// The scene state after the step, if known.
    pub scene: Option<SceneState>,
}

/// A closed-loop rollout (one benchmark trial, from its MCAP rollout log), ready to log.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutView {
    /// Name under `rollouts/`.
    pub name: String,
    /// The log's `phasebench.rollout` metadata (suite, trial, embedder, outcome).
    pub metadata: BTreeMap<String, String>,
    /// Steps in order, each with the robot's path driven so far (on the floor).
    pub steps: Vec<(RolloutStep, Vec<[f32; 3]>)>,
    /// Ground-truth count per step.
    pub counts: Vec<u32>,
}

impl RolloutView {
    /// A rollout log written by `phasebench eval run --log-rollouts`.
    pub fn from_mcap(path: &Path) -> Result<Self> {
        let log = phasebench_dataset::rollout_log::read_rollout_log(path)?;
        let frames = EpisodeView::from_log(&log.frames, path);
        let mut steps = Vec::new();
        let mut counts = Vec::new();
        for phase in frames.phases {
            let Some(record) = log.steps.get(&phase.phase) else {
                continue;
            };
            counts.push(record.count);
            let path_so_far = record.driven.iter().map(|p| [p[0], p[1], 0.0]).collect();
            steps.push((
                RolloutStep {
                    step: i64::from(phase.phase),
                    robot_position: [record.robot[0], record.robot[1], 0.0],
                    action: record.action.clone(),
                    nn_index: usize::from(record.nearest),
                    distance_to_goal: record.distance_to_goal,
                    shot: phase.shots.into_iter().next(),
                    scene: phase.scene,
                },
                path_so_far,
            ));
        }
        let name = match (log.metadata.get("suite_id"), log.metadata.get("trial")) {
            (Some(suite), Some(trial)) => format!("{}_trial_{trial}", suite.replace('-', "_")),
            _ => path.file_stem().map_or_else(
                || "rollout".into(),
                |s| s.to_string_lossy().replace(['.', '-'], "_"),
            ),
        };
        Ok(Self {
            name,
            metadata: log.metadata,
            steps,
            counts,
        })
    }
}

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// An `.rrd` file (written to a temporary name, renamed when finished).
    File(PathBuf),
    /// A running viewer's gRPC URL, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    Viewer(String),
}

/// A rerun recording being written.
pub struct Recorder {
    rec: RecordingStream,
    target: String,
    file: Option<(PathBuf, PathBuf)>,
}

const TIMELINE_PHASE: &str = "phase";
const TIMELINE_STEP: &str = "robot_step";

impl Recorder {
    /// Opens a recording named `application` going to `sink`.
    pub fn new(application: &'static str, sink: &Sink) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new(application);
        let (rec, target, file) = match sink {
            Sink::File(path) => {
                let partial = phasebench_dataset::fsutil::partial_path(path);
                let rec = builder.save(&partial).map_err(|e| VizError::Rerun {
                    target: path.display().to_string(),
                    message: e.to_string(),
                })?;
                (
                    rec,
                    path.display().to_string(),
                    Some((partial, path.clone())),
                )
            }
            Sink::Viewer(url) => {
                let rec = builder
                    .connect_grpc_opts(url.clone())
                    .map_err(|e| VizError::Rerun {
                        target: url.clone(),
                        message: e.to_string(),
                    })?;
                (rec, url.clone(), None)
            }
        };
        let r = Self { rec, target, file };
        r.log_static("episodes", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(r)
    }

    fn err(&self, e: impl std::fmt::Display) -> VizError {
        VizError::Rerun {
            target: self.target.clone(),
            message: e.to_string(),
        }
    }

    fn log(&self, path: &str, what: &impl rerun::AsComponents) -> Result<()> {
        self.rec.log(path, what).map_err(|e| self.err(e))
    }

    fn log_static(&self, path: &str, what: &impl rerun::AsComponents) -> Result<()> {
        self.rec.log_static(path, what).map_err(|e| self.err(e))
    }

    /// Logs a whole episode under `episodes/<name>/`, one `phase` tick per phase.
    pub fn log_episode(&self, episode: &EpisodeView) -> Result<()> {
        let root = format!("episodes/{}", episode.name);
        self.log_static(
            &format!("{root}/world"),
            &rerun::ViewCoordinates::RIGHT_HAND_Z_UP(),
        )?;
        for phase in &episode.phases {
            self.rec
                .set_time_sequence(TIMELINE_PHASE, i64::from(phase.phase));
            for shot in &phase.shots {
                self.log_camera(&format!("{root}/world/cameras/view_{}", shot.view), shot)?;
            }
            if let Some(count) = phase.count {
                self.log(
                    &format!("{root}/ground_truth/count"),
                    &rerun::Scalars::single(f64::from(count)),
                )?;
            }
            for (name, value) in &phase.signals {
                self.log(
                    &format!("{root}/signals/{name}"),
                    &rerun::Scalars::single(*value),
                )?;
            }
            if let Some(scene) = &phase.scene {
                self.log_scene(&format!("{root}/world"), scene)?;
            }
        }
        self.rec.reset_time();
        Ok(())
    }

    /// Logs a whole rollout under `rollouts/<name>/`, one `robot_step` tick per step, with its
    /// ground-truth count and goal.
    pub fn log_rollout(&self, rollout: &RolloutView) -> Result<()> {
        let root = format!("rollouts/{}", rollout.name);
        let summary = rollout
            .metadata
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect::<Vec<_>>()
            .join("\n");
        self.log_static(&format!("{root}/trial"), &rerun::TextDocument::new(summary))?;
        let goal: Option<f64> = rollout
            .metadata
            .get("goal_count")
            .and_then(|g| g.parse().ok());
        for ((step, path), &count) in rollout.steps.iter().zip(&rollout.counts) {
            self.log_rollout_step(&rollout.name, step, path)?;
            self.log(
                &format!("{root}/ground_truth/count"),
                &rerun::Scalars::single(f64::from(count)),
            )?;
            if let Some(goal) = goal {
                self.log(
                    &format!("{root}/ground_truth/goal"),
                    &rerun::Scalars::single(goal),
                )?;
            }
        }
        self.rec.reset_time();
        Ok(())
    }

    /// Logs one rollout step under `rollouts/<name>/` on the `robot_step` timeline: the robot,
    /// its path so far, its camera, the scene and the policy's scalars.
    pub fn log_rollout_step(
        &self,
        name: &str,
        step: &RolloutStep,
        path_so_far: &[[f32; 3]],
    ) -> Result<()> {
        let root = format!("rollouts/{name}");
        self.rec.set_time_sequence(TIMELINE_STEP, step.step);
        self.log(
            &format!("{root}/world/robot"),
            &rerun::Points3D::new([step.robot_position])
                .with_radii([0.15])
                .with_labels([step.action.clone()]),
        )?;
        if path_so_far.len() >= 2 {
            self.log(
                &format!("{root}/world/robot_path"),
                &rerun::LineStrips3D::new([path_so_far.to_vec()]),
            )?;
        }
        if let Some(shot) = &step.shot {
            self.log_camera(&format!("{root}/world/cameras/robot"), shot)?;
        }
        if let Some(scene) = &step.scene {
            self.log_scene(&format!("{root}/world"), scene)?;
        }
        #[expect(
            clippy::cast_precision_loss,
            reason = "indices and image sizes far below 2^23"
        )]
        self.log(
            &format!("{root}/policy/nn_index"),
            &rerun::Scalars::single(step.nn_index as f64),
        )?;
        self.log(
            &format!("{root}/policy/distance_to_goal"),
            &rerun::Scalars::single(f64::from(step.distance_to_goal)),
        )?;
        self.log(
            &format!("{root}/policy/action"),
            &rerun::TextLog::new(step.action.clone()),
        )?;
        Ok(())
    }

    fn log_camera(&self, path: &str, shot: &CameraShot) -> Result<()> {
        let r = shot.rotation;
        // rerun's Mat3x3 is column-major.
        let cols = [
            r[0][0], r[1][0], r[2][0], r[0][1], r[1][1], r[2][1], r[0][2], r[1][2], r[2][2],
        ];
        self.log(
            path,
            &rerun::Transform3D::from_translation_mat3x3(
                shot.translation,
                rerun::datatypes::Mat3x3(cols),
            ),
        )?;
        #[expect(
            clippy::cast_precision_loss,
            reason = "indices and image sizes far below 2^23"
        )]
        let resolution = [shot.width as f32, shot.height as f32];
        self.log(
            path,
            &rerun::Pinhole::from_focal_length_and_resolution([shot.k[0], shot.k[4]], resolution)
                .with_principal_point([shot.k[2], shot.k[5]])
                .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
                .with_image_plane_distance(0.3),
        )?;
        self.log(
            path,
            &rerun::EncodedImage::from_file_contents(shot.png.clone())
                .with_media_type(rerun::MediaType::PNG),
        )
    }

    fn log_scene(&self, world: &str, scene: &SceneState) -> Result<()> {
        match scene {
            SceneState::Counting(s) => self.log_counting(world, s),
            SceneState::Pouring(s) => self.log_pouring(world, s),
        }
    }

    fn log_counting(&self, world: &str, scene: &CountingScene) -> Result<()> {
        let (c, h) = (scene.area.center, scene.area.half_size);
        let corners = [
            (-1.0, -1.0),
            (1.0, -1.0),
            (1.0, 1.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
        ]
        .map(|(sx, sy)| [c[0] + sx * h[0], c[1] + sy * h[1], 0.002]);
        self.log(
            &format!("{world}/area"),
            &rerun::LineStrips3D::new([corners.to_vec()])
                .with_colors([rerun::Color::from_rgb(255, 200, 0)])
                .with_labels(["area C"]),
        )?;
        let (c, h) = (scene.storage.center, scene.storage.half_size);
        self.log(
            &format!("{world}/storage"),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[c[0], c[1], 0.05]],
                [[h[0], h[1], 0.05]],
            )
            .with_labels(["storage"]),
        )?;
        if let Some(robot) = &scene.robot {
            let [x, y] = robot.position;
            let (s, c) = robot.heading.sin_cos();
            self.log(
                &format!("{world}/robot_base"),
                &rerun::Arrows3D::from_vectors([[0.3 * c, 0.3 * s, 0.0]])
                    .with_origins([[x, y, 0.01]])
                    .with_labels(["robot"]),
            )?;
        }
        let ObjectBatches {
            boxes,
            cylinders,
            spheres,
            capsules,
            hull_points: hulls,
            hull_colors,
        } = ObjectBatches::of(&scene.objects);
        self.log(
            &format!("{world}/objects/boxes"),
            &rerun::Boxes3D::from_centers_and_half_sizes(
                boxes.centers.clone(),
                boxes.sizes.clone(),
            )
            .with_quaternions(boxes.quats())
            .with_colors(boxes.colors.clone()),
        )?;
        self.log(
            &format!("{world}/objects/cylinders"),
            &rerun::Cylinders3D::from_lengths_and_radii(
                cylinders.lengths.clone(),
                cylinders.sizes.iter().map(|s| s[0]),
            )
            .with_centers(cylinders.centers.clone())
            .with_quaternions(cylinders.quats())
            .with_colors(cylinders.colors.clone()),
        )?;
        self.log(
            &format!("{world}/objects/spheres"),
            &rerun::Ellipsoids3D::from_centers_and_half_sizes(
                spheres.centers.clone(),
                spheres.sizes.clone(),
            )
            .with_colors(spheres.colors.clone()),
        )?;
        self.log(
            &format!("{world}/objects/capsules"),
            &rerun::Capsules3D::from_lengths_and_radii(
                capsules.lengths.clone(),
                capsules.sizes.iter().map(|s| s[0]),
            )
            .with_translations(capsules.centers.clone())
            .with_quaternions(capsules.quats())
            .with_colors(capsules.colors.clone()),
        )?;
        self.log(
            &format!("{world}/objects/hulls"),
            &rerun::Points3D::new(hulls)
                .with_colors(hull_colors)
                .with_radii([0.01]),
        )?;
        Ok(())
    }

    fn log_pouring(&self, world: &str, scene: &PouringScene) -> Result<()> {
        self.log(
            &format!("{world}/particles"),
            &rerun::Points3D::new(scene.particles.iter().copied())
                .with_radii([scene.particle_radius])
                .with_colors([rgba(scene.particle_color)]),
        )?;
        let cup = &scene.cup;
        let ring = |z: f32| -> Vec<[f32; 3]> {
            (0..=48u8)
                .map(|i| {
                    let a = f32::from(i) / 48.0 * std::f32::consts::TAU;
                    let (x, y) = (cup.rx * a.cos(), cup.ry * a.sin());
                    let (s, c) = cup.yaw.sin_cos();
                    [x * c - y * s, x * s + y * c, z]
                })
                .collect()
        };
        let top = ring(cup.height);
        let mut strips = vec![ring(0.0), top.clone()];
        for i in 0..8 {
            let t = top[i * 6];
            strips.push(vec![[t[0], t[1], 0.0], t]);
        }
        self.log(
            &format!("{world}/cup"),
            &rerun::LineStrips3D::new(strips)
                .with_colors([rgba(cup.color)])
                .with_labels(["cup"]),
        )
    }

    /// Flushes and closes the recording; an `.rrd` file appears under its final name only now.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking().map_err(|e| self.err(e))?;
        let Self { rec, file, target } = self;
        drop(rec);
        if let Some((partial, path)) = file {
            phasebench_dataset::fsutil::rename(&partial, &path).map_err(|e| VizError::Rerun {
                target,
                message: e.to_string(),
            })?;
        }
        Ok(())
    }
}

/// The objects of a counting scene, grouped by the rerun archetype that draws them.
#[derive(Default)]
struct ObjectBatches {
    boxes: Shapes,
    cylinders: Shapes,
    spheres: Shapes,
    capsules: Shapes,
    /// Convex hulls, drawn as their points.
    hull_points: Vec<[f32; 3]>,
    hull_colors: Vec<rerun::Color>,
}

impl ObjectBatches {
    fn of(objects: &[SceneObject]) -> Self {
        let mut b = Self::default();
        for object in objects {
            let (p, q) = (object.position, object.rotation);
            let color = rgba(object.color);
            match &object.shape {
                Shape::Box { half } => b.boxes.push(p, q, color, *half, 0.0),
                Shape::Cylinder {
                    radius,
                    half_height,
                } => b.cylinders.push(
                    p,
                    q,
                    color,
                    [*radius, *radius, *half_height],
                    2.0 * half_height,
                ),
                Shape::Sphere { radius } => b.spheres.push(p, q, color, [*radius; 3], 0.0),
                Shape::Capsule {
                    radius,
                    half_height,
                } => {
                    // rerun capsules run from the origin along +z: start at the lower cap centre.
                    let down = rotate(q, [0.0, 0.0, -half_height]);
                    b.capsules.push(
                        [p[0] + down[0], p[1] + down[1], p[2] + down[2]],
                        q,
                        color,
                        [*radius; 3],
                        2.0 * half_height,
                    );
                }
                Shape::Convex { points } => {
                    for &v in points {
                        let w = rotate(q, v);
                        b.hull_points.push([p[0] + w[0], p[1] + w[1], p[2] + w[2]]);
                        b.hull_colors.push(color);
                    }
                }
            }
        }
        b
    }
}

#[derive(Default)]
struct Shapes {
    centers: Vec<[f32; 3]>,
    quats: Vec<[f32; 4]>,
    colors: Vec<rerun::Color>,
    sizes: Vec<[f32; 3]>,
    lengths: Vec<f32>,
}

impl Shapes {
    fn push(&mut self, c: [f32; 3], q: [f32; 4], color: rerun::Color, size: [f32; 3], length: f32) {
        self.centers.push(c);
        self.quats.push(q);
        self.colors.push(color);
        self.sizes.push(size);
        self.lengths.push(length);
    }

    fn quats(&self) -> Vec<rerun::Quaternion> {
        self.quats
            .iter()
            .map(|&q| rerun::Quaternion::from_xyzw(q))
            .collect()
    }
}

/// A linear RGBA colour in `[0, 1]` as rerun's 8-bit colour.
fn rgba(c: [f32; 4]) -> rerun::Color {
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "clamped to 0..=255 first"
    )]
    let u = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    rerun::Color::from_unmultiplied_rgba(u(c[0]), u(c[1]), u(c[2]), u(c[3]))
}

/// Rotates `v` by the unit quaternion `q` (x, y, z, w).
fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let m = quaternion_to_rows(q.map(f64::from));
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternions_become_rotation_matrices() {
        let identity = quaternion_to_rows([0.0, 0.0, 0.0, 1.0]);
        assert_eq!(
            identity,
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        let h = std::f32::consts::FRAC_1_SQRT_2;
        // 90 degrees about z takes x to y.
        let v = rotate([0.0, 0.0, h, h], [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-6 && (v[1] - 1.0).abs() < 1e-6, "{v:?}");
    }

    /// The fixture's flat discs and squares are drawn as cylinders and boxes where its scene
    /// records put them (issue #10: viz drew none of them).
    #[test]
    fn fixture_objects_are_drawn_where_the_scene_puts_them() {
        let config = phasebench_dataset::fixture::FixtureConfig::default();
        let episode = phasebench_dataset::fixture::fixture_episode(&config, 0, "train");
        let scene = episode.scene[4].as_counting().unwrap();
        let b = ObjectBatches::of(&scene.objects);
        assert_eq!(b.boxes.centers.len() + b.cylinders.centers.len(), 15);
        assert!(b.spheres.centers.is_empty() && b.capsules.centers.is_empty());
        assert!(b.hull_points.is_empty());
        let mut drawn: Vec<[f32; 3]> = b.boxes.centers.clone();
        drawn.extend(&b.cylinders.centers);
        for object in &scene.objects {
            assert!(
                drawn.contains(&object.position),
                "object {} not drawn",
                object.id
            );
        }
    }

    #[test]
    fn every_shape_goes_to_its_archetype() {
        let object = |shape| SceneObject {
            id: 0,
            shape,
            color: [1.0, 0.5, 0.0, 1.0],
            position: [1.0, 2.0, 0.5],
            rotation: [0.0, 0.0, 0.0, 1.0],
            in_area: true,
            in_storage: false,
        };
        let objects = [
            object(Shape::Box { half: [0.1; 3] }),
            object(Shape::Sphere { radius: 0.1 }),
            object(Shape::Capsule {
                radius: 0.05,
                half_height: 0.1,
            }),
            object(Shape::Convex {
                points: vec![[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
            }),
        ];
        let b = ObjectBatches::of(&objects);
        assert_eq!(b.boxes.centers, [[1.0, 2.0, 0.5]]);
        assert_eq!(b.spheres.sizes, [[0.1; 3]]);
        // The capsule starts at its lower cap centre.
        assert_eq!(b.capsules.centers, [[1.0, 2.0, 0.4]]);
        assert_eq!(b.capsules.lengths, [0.2]);
        assert_eq!(b.hull_points.len(), 3);
        assert_eq!(b.hull_points[0], [1.1, 2.0, 0.5]);
        assert_eq!(
            b.boxes.colors[0],
            rerun::Color::from_unmultiplied_rgba(255, 128, 0, 255)
        );
    }
}
