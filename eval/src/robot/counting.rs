//! The counting benchmark's world: datagen's counting world plus a simulated holonomic mobile
//! robot that looks, drives, picks and drops.
//!
//! The robot is a disc of [`ROBOT_RADIUS`] on the floor with the dataset's head camera of the
//! suite's world version (version 2: about 1 m up on C's perimeter, 80° field of view; version
//! 3: a 1.8-1.9 m mast at the robot's centre, 78°; both looking at C's centre), and an arm that
//! picks or drops anything within [`ARM_REACH`] of its centre: all of C from anywhere around
//! it. It never drives over an object, the storage tray or area C itself (it cleans C from
//! outside, so it cannot be boxed in by the objects it spreads): every move is planned by
//! [`Planner`] on the world as it is now (objects are discs of their bounding sphere's radius,
//! C and the tray boxes) and the planned path is driven, its length recorded.
//!
//! Each policy step: drive to a random point on C's perimeter (the robot's front on the
//! perimeter, facing C's centre: the camera exactly where the dataset's robot view stands),
//! take the head-camera image.
//! Then "remove one" = drive within reach of the object in C closest to the robot, pick it,
//! drive within reach of a random point of the tray, drop it (physics settles it); "spread one"
//! = the same from the tray to a random free point of C. A carried object is not an obstacle;
//! it comes back into the world where it is dropped. A blocked viewpoint, object or drop point
//! is retried with another (counted in `planner_retries`); when every try fails the trial stops
//! with a planner failure that says what could not be reached.

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::{Appearance, Preset};
use phasebench_datagen::cameras::{
    head_camera, head_height, head_position, outward_normal, perimeter_point,
};
use phasebench_datagen::episode::render_scene;
use phasebench_datagen::render::RenderScene;
use phasebench_datagen::sim::counting::{
    AREA_HALF, CountingWorld, STORAGE_CENTER, STORAGE_HALF, bounding_radius,
};
use phasebench_datagen::world::{self, CountingStart, Views};
use phasebench_dataset::Camera;
use phasebench_dataset::scene::{RobotPose, SceneState};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{PlannerFailure, Robot, RobotSummary};
use crate::planner::{Aabb, Disc, PlanError, Planner, path_length};
use crate::policy::Action;

/// The robot's radius, metres: a small base (TurtleBot-sized) with a 1 m camera mast, so that
/// it fits between C and the tray (0.35 m apart).
pub const ROBOT_RADIUS: f32 = 0.12;
/// How far from its centre the arm picks and drops, metres: C's centre from a pose just outside
/// C (1.0 m + the robot's radius + a grid cell), and all of the tray from its long sides.
pub const ARM_REACH: f32 = 1.25;
/// How far outside C's perimeter the robot's centre stands to look (its radius and a margin).
pub const VIEW_STANDOFF: f32 = ROBOT_RADIUS + 0.04;
/// The floor the robot may drive on: `[min, max]` corners, metres (C is [-1, 1]², the tray
/// spans x 1.35-2.15).
pub const FLOOR: ([f32; 2], [f32; 2]) = ([-2.6, -2.6], [3.0, 2.6]);
/// The planner's grid cell, metres.
pub const CELL: f32 = 0.04;
/// Tries for each thing to reach (viewpoints, objects, drop points) before a planner failure.
pub const TRIES: u32 = 24;

/// What the robot did for one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Done {
    /// Moved object `id` from C to the tray.
    Removed(u32),
    /// Moved object `id` from the tray into C.
    Spread(u32),
    /// Asked to remove with C empty.
    NothingToRemove,
    /// Asked to spread with the tray empty.
    TrayEmpty,
}

impl Done {
    /// The name results record.
    pub fn name(self) -> &'static str {
        match self {
            Self::Removed(_) => "remove",
            Self::Spread(_) => "spread",
            Self::NothingToRemove => "remove_none_left",
            Self::TrayEmpty => "spread_tray_empty",
        }
    }
}

/// One counting trial's world and robot.
pub struct CountingTrial {
    rng: ChaCha8Rng,
    world: CountingWorld,
    appearance: Appearance,
    resolution: u32,
    world_version: WorldVersion,
    /// Where the robot is.
    pub position: [f32; 2],
    heading: f32,
    /// Every point the robot has driven through, in order.
    pub driven: Vec<[f32; 2]>,
    /// Metres driven.
    pub path_length: f32,
    /// Viewpoints, objects and drop points that had to be tried again, and back-offs.
    pub planner_retries: u32,
    /// Times an object settled against the robot and it backed off to the nearest free pose.
    pub back_offs: u32,
    /// Seconds spent building occupancy grids and searching paths.
    pub plan_s: f64,
    /// Objects in C at the start.
    pub initial_count: u32,
    /// When set, every drive is kept with the planner (the world) it was planned on, so that a
    /// test can check the robot's footprint along it.
    pub audit: Option<Vec<(Planner, Vec<[f32; 2]>)>>,
}

/// Area C as the planner sees it: the robot does not drive over it.
fn area_box() -> Aabb {
    Aabb {
        min: [-AREA_HALF, -AREA_HALF],
        max: [AREA_HALF, AREA_HALF],
    }
}

/// Where the robot stands to look from perimeter point `t` (arc length): its centre
/// [`VIEW_STANDOFF`] outside C along the side's outward normal; and where its head camera is
/// on the floor ([`head_position`]: on the perimeter in world version 2, at the robot's centre
/// from version 3 on).
fn viewpoint(t: f32, world_version: WorldVersion) -> ([f32; 2], [f32; 2]) {
    let p = perimeter_point(t);
    let normal = outward_normal(p);
    (
        [
            p[0] + VIEW_STANDOFF * normal[0],
            p[1] + VIEW_STANDOFF * normal[1],
        ],
        head_position(t, world_version),
    )
}

/// The tray as the planner sees it (walls included).
fn tray_box() -> Aabb {
    let ([cx, cy], [hx, hy]) = (STORAGE_CENTER, STORAGE_HALF);
    let wall = 0.02;
    Aabb {
        min: [cx - hx - wall, cy - hy - wall],
        max: [cx + hx + wall, cy + hy + wall],
    }
}

impl CountingTrial {
    /// A new world from `seed`, built as datagen builds its episodes' ([`world::counting`]
    /// without the episode's cameras): appearance of `preset`, 15 objects dropped into C, then
    /// all but `initial_count` moved into the tray; the robot on C's perimeter. Images are
    /// `resolution` square.
    pub fn new(
        seed: u64,
        preset: Preset,
        initial_count: u32,
        resolution: u32,
        world_version: WorldVersion,
    ) -> Self {
        let CountingStart {
            mut rng,
            appearance,
            mut world,
            ..
        } = world::counting(seed, preset, resolution, world_version, Views::None);
        while world.count_in_area() > initial_count && world.move_random_to_storage(&mut rng) {}
        let mut trial = Self {
            rng,
            world,
            appearance,
            resolution,
            world_version,
            position: [0.0; 2],
            heading: 0.0,
            driven: Vec::new(),
            path_length: 0.0,
            planner_retries: 0,
            back_offs: 0,
            plan_s: 0.0,
            initial_count,
            audit: None,
        };
        // Start at a point of a square 0.3 m outside C's perimeter with a cell of clearance.
        let planner = trial.occupancy(None);
        let mut start = [-AREA_HALF - 0.3, -AREA_HALF - 0.3];
        for _ in 0..64 {
            let t = trial.rng.random_range(0.0..8.0 * (AREA_HALF + 0.3));
            let p = perimeter_point(t * AREA_HALF / (AREA_HALF + 0.3)).map(|v| v * 1.3);
            if planner.clearance(p) >= CELL {
                start = p;
                break;
            }
        }
        trial.position = start;
        trial.driven.push(start);
        trial
    }

    /// Ground truth: objects in C now.
    pub fn count(&self) -> u32 {
        self.world.count_in_area()
    }

    /// The occupancy of the world now, without the carried object. If the world moved into the
    /// robot's footprint (an object settled against it), the robot first backs off to the
    /// nearest free pose (counted in `back_offs` and `planner_retries`; the short move is
    /// driven and measured but, starting from an overlap, not audited).
    fn planner(&mut self, carried: Option<usize>) -> Planner {
        let t0 = std::time::Instant::now();
        let planner = self.occupancy(carried);
        self.plan_s += t0.elapsed().as_secs_f64();
        if !planner.is_free(self.position)
            && let Some(free) = planner.nearest_free(self.position)
        {
            self.back_offs += 1;
            self.planner_retries += 1;
            self.path_length += (free[0] - self.position[0]).hypot(free[1] - self.position[1]);
            self.driven.push(free);
            self.position = free;
        }
        planner
    }

    fn occupancy(&self, carried: Option<usize>) -> Planner {
        let obstacles = self
            .world
            .objects()
            .zip(self.world.states())
            .filter(|(_, s)| Some(s.id) != carried && !s.in_storage)
            .map(|(o, s)| Disc {
                center: [s.position[0], s.position[1]],
                radius: bounding_radius(&o.shape),
            })
            .collect();
        Planner::with_boxes(
            FLOOR.0,
            FLOOR.1,
            ROBOT_RADIUS,
            obstacles,
            vec![area_box(), tray_box()],
            CELL,
        )
    }

    fn drive(&mut self, planner: &Planner, path: &[[f32; 2]]) {
        if let Some(audit) = &mut self.audit {
            audit.push((planner.clone(), path.to_vec()));
        }
        self.path_length += path_length(path);
        if let Some(&end) = path.last() {
            if path.len() >= 2 {
                let [a, b] = [path[path.len() - 2], end];
                self.heading = (b[1] - a[1]).atan2(b[0] - a[0]);
            }
            self.driven.extend_from_slice(&path[1..]);
            self.position = end;
        }
    }

    /// Drives to a random free point on C's perimeter and returns what the head camera sees
    /// from there (the robot faces C's centre).
    pub fn observe(&mut self) -> Result<(RenderScene, Camera), PlannerFailure> {
        let planner = self.planner(None);
        let mut last = None;
        for attempt in 0..TRIES {
            let (stand, eye) = viewpoint(
                self.rng.random_range(0.0..8.0 * AREA_HALF),
                self.world_version,
            );
            let t0 = std::time::Instant::now();
            let planned = planner.plan(self.position, stand);
            self.plan_s += t0.elapsed().as_secs_f64();
            match planned {
                Ok(path) => {
                    self.planner_retries += attempt;
                    self.drive(&planner, &path);
                    self.heading = (-eye[1]).atan2(-eye[0]);
                    let height = head_height(&mut self.rng, self.world_version);
                    let camera = head_camera(eye, height, self.appearance.roll, self.world_version)
                        .sample(&mut self.rng, self.resolution, self.resolution);
                    let scene = render_scene(&self.appearance, self.world.instances());
                    return Ok((scene, camera));
                }
                Err(e) => last = Some(e),
            }
        }
        self.planner_retries += TRIES;
        Err(failure("a viewpoint on C's perimeter", last))
    }

    /// Drives within reach of the first of `candidates` (object indices, nearest first) that a
    /// path reaches, and picks it.
    fn pick(&mut self, candidates: &[usize], what: &str) -> Result<usize, PlannerFailure> {
        let planner = self.planner(None);
        let states = self.world.states();
        let mut last = None;
        for (attempt, &index) in candidates.iter().take(TRIES as usize).enumerate() {
            let p = states[index].position;
            let t0 = std::time::Instant::now();
            let planned = planner.plan_to_reach(self.position, [p[0], p[1]], ARM_REACH);
            self.plan_s += t0.elapsed().as_secs_f64();
            match planned {
                Ok(path) => {
                    self.planner_retries += u32::try_from(attempt).expect("few tries");
                    self.drive(&planner, &path);
                    return Ok(index);
                }
                Err(e) => last = Some(e),
            }
        }
        self.planner_retries += u32::try_from(candidates.len().min(TRIES as usize)).expect("few");
        Err(failure(what, last))
    }

    /// Carries `index` within reach of a point `draw` picks, trying new points while none is
    /// reachable, and returns the point.
    fn carry(
        &mut self,
        index: usize,
        what: &str,
        draw: impl Fn(&mut Self) -> [f32; 2],
    ) -> Result<[f32; 2], PlannerFailure> {
        let planner = self.planner(Some(index));
        let mut last = None;
        for attempt in 0..TRIES {
            let point = draw(self);
            let t0 = std::time::Instant::now();
            let planned = planner.plan_to_reach(self.position, point, ARM_REACH);
            self.plan_s += t0.elapsed().as_secs_f64();
            match planned {
                Ok(path) => {
                    self.planner_retries += attempt;
                    self.drive(&planner, &path);
                    return Ok(point);
                }
                Err(e) => last = Some(e),
            }
        }
        self.planner_retries += TRIES;
        Err(failure(what, last))
    }

    /// Indices of `indices` sorted by distance to the robot (ties by index).
    fn nearest_first(&self, mut indices: Vec<usize>) -> Vec<usize> {
        let states = self.world.states();
        let d = |i: usize| {
            let p = states[i].position;
            (p[0] - self.position[0]).hypot(p[1] - self.position[1])
        };
        indices.sort_by(|&a, &b| d(a).total_cmp(&d(b)).then(a.cmp(&b)));
        indices
    }

    /// Removes the object in C closest to the robot into the tray.
    pub fn remove_one(&mut self) -> Result<Done, PlannerFailure> {
        let in_area = self.world.indices_in_area();
        if in_area.is_empty() {
            return Ok(Done::NothingToRemove);
        }
        let order = self.nearest_first(in_area);
        let index = self.pick(&order, "any object in C")?;
        let point = self.carry(index, "a drop point in the tray", |t| {
            let ([cx, cy], [hx, hy]) = (STORAGE_CENTER, STORAGE_HALF);
            [
                cx + t.rng.random_range(-(hx - 0.12)..(hx - 0.12)),
                cy + t.rng.random_range(-(hy - 0.12)..(hy - 0.12)),
            ]
        })?;
        self.world.drop_in_storage(index, point, &mut self.rng);
        Ok(Done::Removed(u32::try_from(index).expect("15 objects")))
    }

    /// Takes the tray object closest to the robot and drops it at a random free point of C.
    pub fn spread_one(&mut self) -> Result<Done, PlannerFailure> {
        let in_tray = self.world.indices_in_storage();
        if in_tray.is_empty() {
            return Ok(Done::TrayEmpty);
        }
        let order = self.nearest_first(in_tray);
        let index = self.pick(&order, "any object in the tray")?;
        let point = self.carry(index, "a free drop point in C", |t| {
            t.free_point_in_area(index)
        })?;
        self.world.move_to_area(index, point, &mut self.rng);
        Ok(Done::Spread(u32::try_from(index).expect("15 objects")))
    }

    /// A random point of C at least 0.3 m inside its edge (where datagen drops its objects:
    /// objects at the edge would narrow the robot's way between C and the tray) whose drop would
    /// not land on another object (bounding circles apart; the last draw after 50 tries).
    fn free_point_in_area(&mut self, index: usize) -> [f32; 2] {
        let infos: Vec<f32> = self
            .world
            .objects()
            .map(|o| bounding_radius(&o.shape))
            .collect();
        let states = self.world.states();
        let margin = AREA_HALF - 0.3;
        let mut point = [0.0; 2];
        for _ in 0..50 {
            point = [
                self.rng.random_range(-margin..margin),
                self.rng.random_range(-margin..margin),
            ];
            let clear = states
                .iter()
                .filter(|s| s.id != index && s.in_area)
                .all(|s| {
                    let d = (s.position[0] - point[0]).hypot(s.position[1] - point[1]);
                    d >= infos[index] + infos[s.id] + 0.02
                });
            if clear {
                break;
            }
        }
        point
    }

    /// The scene record now, at robot step `step`, with the robot where it stands.
    pub fn scene(&self, step: u16) -> SceneState {
        SceneState::Counting(self.world.scene(
            step,
            Some(RobotPose {
                position: self.position,
                heading: self.heading,
            }),
        ))
    }
}

fn failure(what: &str, last: Option<PlanError>) -> PlannerFailure {
    PlannerFailure(match last {
        Some(e) => format!("could not reach {what} after {TRIES} tries: last {e}"),
        None => format!("could not reach {what}: nothing to try"),
    })
}

impl Robot for CountingTrial {
    fn observe(&mut self) -> Result<(RenderScene, Camera), PlannerFailure> {
        Self::observe(self)
    }

    fn act(&mut self, action: Action) -> Result<&'static str, PlannerFailure> {
        match action {
            Action::Forward => self.remove_one().map(Done::name),
            Action::Back => self.spread_one().map(Done::name),
            Action::Stop => unreachable!("a stopped trial does not act"),
        }
    }

    fn count(&self) -> u32 {
        Self::count(self)
    }

    fn position(&self) -> [f32; 2] {
        self.position
    }

    fn scene(&self, step: u16) -> SceneState {
        Self::scene(self, step)
    }

    fn driven(&self) -> Vec<[f32; 2]> {
        self.driven.clone()
    }

    fn summary(&self) -> RobotSummary {
        RobotSummary {
            initial_count: self.initial_count,
            path_length_m: self.path_length,
            planner_retries: self.planner_retries,
            roll: None,
            plan_s: self.plan_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial's world is the one datagen's builder makes of its seed (without the episode's
    /// cameras), emptied to the trial's count by the rule datagen's phases use.
    #[test]
    fn a_trial_starts_from_the_world_the_builder_makes() {
        let v = WorldVersion::V4;
        let trial = CountingTrial::new(11, Preset::Train, 15, 32, v);
        let built = world::counting(11, Preset::Train, 32, v, Views::None);
        assert_eq!(
            trial.world.scene(0, None).objects,
            built.world.scene(0, None).objects
        );
        assert_eq!(trial.appearance, built.appearance);
        let trial = CountingTrial::new(11, Preset::Train, 9, 32, v);
        assert_eq!(trial.world.count_in_area(), 9);
    }

    /// Issue #21: from world version 3 on the head camera is at the robot's centre, where the
    /// robot stands to look (the datagen framing's standoff is this crate's `VIEW_STANDOFF`).
    #[test]
    fn v3_head_camera_is_where_the_robot_stands() {
        for step in 0..80u8 {
            let t = f32::from(step) * 0.1;
            let (stand, eye) = viewpoint(t, WorldVersion::V3);
            assert!((stand[0] - eye[0]).hypot(stand[1] - eye[1]) < 1e-5, "t {t}");
            let (stand, eye) = viewpoint(t, WorldVersion::V2);
            assert_eq!(
                eye,
                perimeter_point(t),
                "version 2: the camera on the perimeter"
            );
            assert!((stand[0] - eye[0]).hypot(stand[1] - eye[1]) > 0.1);
        }
    }

    #[test]
    fn the_robot_cleans_and_spreads_with_physics_and_free_paths() {
        let mut trial = CountingTrial::new(7, Preset::Train, 5, 32, WorldVersion::V3);
        trial.audit = Some(Vec::new());
        assert_eq!(trial.count(), 5);
        let (scene, camera) = trial.observe().unwrap();
        assert!(!scene.instances.is_empty() && camera.intrinsics[0] > 0.0);
        for expected in (2..5).rev() {
            assert!(matches!(trial.remove_one().unwrap(), Done::Removed(_)));
            assert_eq!(trial.count(), expected);
        }
        for expected in 3..6 {
            assert!(matches!(trial.spread_one().unwrap(), Done::Spread(_)));
            assert_eq!(trial.count(), expected);
        }
        assert!(trial.path_length > 2.0, "{}", trial.path_length);
        let audit = trial.audit.take().unwrap();
        assert!(audit.len() >= 13, "{} drives", audit.len());
        for (planner, path) in &audit {
            crate::planner::assert_footprint_free(planner, path);
        }
    }
}
