//! The simulated robots of the closed loop: each task's world from datagen plus a robot that
//! acts on it, with what it did recorded per step. [`counting`]: a holonomic mobile robot that
//! looks from C's perimeter, drives (planned by [`crate::planner`]), picks and drops;
//! [`pouring`]: the robot's fixed view of the cup it holds and the paper's bang-bang
//! controller, one pour in or out at a time. The harness drives either through [`Robot`].

pub mod counting;
pub mod pouring;

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::Preset;
use phasebench_datagen::render::RenderScene;
use phasebench_dataset::scene::SceneState;
use phasebench_dataset::{Camera, Task};

use crate::policy::Action;

/// A viewpoint, object or drop point the robot could not reach: the trial stops, saying what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlannerFailure(pub String);

/// What a trial's record says about the robot beyond its steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotSummary {
    /// The count at the start.
    pub initial_count: u32,
    /// Metres driven (0 for a robot that does not drive).
    pub path_length_m: f32,
    /// Viewpoints, objects and drop points tried again.
    pub planner_retries: u32,
    /// The camera's roll, radians, where the suite sets it (pouring).
    pub roll: Option<f32>,
    /// Seconds of the acting time spent planning (part of it, not beside it).
    pub plan_s: f64,
}

/// What the closed-loop harness asks of a task's simulated robot.
pub trait Robot: Send {
    /// Takes the next viewpoint: the scene and camera of the image the policy sees next, or the
    /// viewpoint it could not reach.
    fn observe(&mut self) -> Result<(RenderScene, Camera), PlannerFailure>;
    /// Carries out the policy's `action` ([`Action::Forward`]: one phase on, [`Action::Back`]:
    /// one back; never [`Action::Stop`]) and returns the name results record for it.
    fn act(&mut self, action: Action) -> Result<&'static str, PlannerFailure>;
    /// Ground truth: the count now (objects in C, particles in the cup).
    fn count(&self) -> u32;
    /// Where the robot stands on the floor (the origin for one that does not drive).
    fn position(&self) -> [f32; 2];
    /// The scene record now, at policy step `step`.
    fn scene(&self, step: u16) -> SceneState;
    /// Every point the robot has driven through, in order (empty for one that does not drive).
    fn driven(&self) -> Vec<[f32; 2]>;
    /// The record's robot fields.
    fn summary(&self) -> RobotSummary;
}

/// The world a trial starts in: what [`build`] needs of a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    /// The world's seed.
    pub seed: u64,
    /// The world's appearance distribution.
    pub preset: Preset,
    /// Objects in C / particles in the cup at the start.
    pub initial_count: u32,
    /// Camera roll, radians (pouring; `None`: the appearance's own).
    pub roll: Option<f32>,
}

/// The robot of `task` in the world `start` names, with `resolution`-square images.
pub fn build(
    task: Task,
    start: Start,
    resolution: u32,
    world_version: WorldVersion,
) -> Box<dyn Robot> {
    match task {
        Task::Counting => Box::new(counting::CountingTrial::new(
            start.seed,
            start.preset,
            start.initial_count,
            resolution,
            world_version,
        )),
        Task::Pouring => Box::new(pouring::PouringTrial::new(
            start.seed,
            start.preset,
            start.initial_count,
            start.roll,
            resolution,
            world_version,
        )),
    }
}
