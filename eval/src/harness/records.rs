//! What a closed-loop trial is asked ([`TrialSpec`]) and what it records ([`TrialRecord`]:
//! its steps, why it stopped, where its time went; [`Rollout`]: every frame, when kept).

use phasebench_datagen::appearance::Preset;
use phasebench_dataset::Camera;
use phasebench_dataset::scene::SceneState;
use serde::{Deserialize, Serialize};

/// One trial to run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialSpec {
    /// Index in the full suite (seeds and names follow it).
    pub index: u64,
    /// The world's seed.
    pub seed: u64,
    /// Goal: a frame (phase) of the reference sequence.
    pub goal_phase: u16,
    /// The count the goal frame stands for (objects in C; particles in the cup).
    pub goal_count: u32,
    /// Objects in C / particles in the cup at the start.
    pub initial_count: u32,
    /// Which reference sequence.
    pub reference: usize,
    /// The world's appearance distribution.
    pub preset: Preset,
    /// Camera roll, radians (pouring; `None`: the appearance's own).
    pub roll: Option<f32>,
}

impl TrialSpec {
    /// The world the trial starts in.
    pub fn start(&self) -> crate::robot::Start {
        crate::robot::Start {
            seed: self.seed,
            preset: self.preset,
            initial_count: self.initial_count,
            roll: self.roll,
        }
    }
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The policy said stop (its nearest neighbour was the goal frame).
    Goal,
    /// The step cap was reached first.
    Cap,
    /// The robot could not reach a viewpoint, object or drop point (counting).
    PlannerFailure,
}

impl StopReason {
    /// The name results record.
    pub fn name(self) -> &'static str {
        match self {
            Self::Goal => "goal",
            Self::Cap => "cap",
            Self::PlannerFailure => "planner_failure",
        }
    }
}

/// One policy step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Ground-truth count when the image was taken.
    pub count: u32,
    /// Nearest reference frame.
    pub nearest: u16,
    /// Distance of the image's embedding to the goal frame's.
    pub distance_to_goal: f32,
    /// What the robot then did (`remove`, `spread`, `pour_in`, `pour_out`, `stop`, ... or
    /// `none` when the trial ended before acting).
    pub action: String,
    /// Where the robot took the image (counting; the origin for pouring).
    pub robot: [f32; 2],
}

/// Seconds a trial spent per stage (render and embed: its share of each batch).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// Building the world.
    pub setup_s: f64,
    /// Physics and driving of its actions and viewpoints (planning not included).
    pub act_s: f64,
    /// Motion planning: occupancy grids and path search (counting).
    pub plan_s: f64,
    /// Rendering its images.
    pub render_s: f64,
    /// Embedding its images.
    pub embed_s: f64,
}

/// What a trial did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// What was asked.
    pub spec: TrialSpec,
    /// Count at the start (as the world has it after setup).
    pub initial_count: u32,
    /// Count at the end.
    pub final_count: u32,
    /// Every policy step.
    pub steps: Vec<StepRecord>,
    /// Metres driven (counting).
    pub path_length_m: f32,
    /// Viewpoints, objects or drop points tried again (counting).
    pub planner_retries: u32,
    /// Why it ended.
    pub stop: StopReason,
    /// What the planner could not do, for `PlannerFailure`.
    pub failure: Option<String>,
    /// Camera roll, radians (pouring).
    pub roll: Option<f32>,
    /// Where its time went.
    pub times: StageTimes,
}

/// One step of a kept rollout.
#[derive(Debug, Clone)]
pub struct RolloutFrame {
    /// The robot's image, RGB.
    pub image: Vec<u8>,
    /// Its camera.
    pub camera: Camera,
    /// The world when the image was taken.
    pub scene: SceneState,
    /// The robot's path driven so far (counting).
    pub driven: Vec<[f32; 2]>,
}

/// A trial with every step kept ([`super::HarnessConfig::keep_rollouts`]).
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Frames, one per step.
    pub frames: Vec<RolloutFrame>,
}
