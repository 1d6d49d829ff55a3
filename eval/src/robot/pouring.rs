//! The pouring benchmark's world: datagen's pouring world (a randomized cup, particles that
//! settle under physics) and the robot's fixed view of the cup it holds, with the paper's
//! bang-bang controller: pour [`POUR_STEP`] particles in (the source tilted by +35°), pour
//! [`POUR_STEP`] out (the cup tilted by -35°), or stop.

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::{Appearance, Preset};
use phasebench_datagen::cameras::hand_camera;
use phasebench_datagen::episode::render_scene;
use phasebench_datagen::render::RenderScene;
use phasebench_datagen::sim::pouring::{PER_PHASE, PouringWorld};
use phasebench_datagen::world::{self, PouringSetup, PouringStart, Views};
use phasebench_dataset::Camera;
use phasebench_dataset::scene::SceneState;
use rand_chacha::ChaCha8Rng;

use super::{PlannerFailure, Robot, RobotSummary};
use crate::policy::Action;

/// Particles one pour in or out moves.
pub const POUR_STEP: usize = 15;

/// What the robot did for one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poured {
    /// Poured particles in (how many).
    In(usize),
    /// Poured particles out (how many left the cup).
    Out(usize),
}

impl Poured {
    /// The name results record.
    pub fn name(self) -> &'static str {
        match self {
            Self::In(_) => "pour_in",
            Self::Out(_) => "pour_out",
        }
    }
}

/// One pouring trial's world.
pub struct PouringTrial {
    rng: ChaCha8Rng,
    world: PouringWorld,
    appearance: Appearance,
    camera: Camera,
    /// The camera's roll, radians.
    pub roll: f32,
    /// Particles in the cup at the start.
    pub initial_count: u32,
}

impl PouringTrial {
    /// A new world from `seed`, built as datagen builds its episodes' ([`world::pouring`]
    /// without the episode's cameras): cup, particles and appearance of `preset`, `initial` particles
    /// poured in (23 at a time, as datagen fills its cups), the camera rolled by `roll`
    /// (radians; `None`: the appearance's own small roll). Images are `resolution` square.
    pub fn new(
        seed: u64,
        preset: Preset,
        initial: u32,
        roll: Option<f32>,
        resolution: u32,
        world_version: WorldVersion,
    ) -> Self {
        let PouringStart {
            mut rng,
            setup: PouringSetup {
                appearance, cup, ..
            },
            mut world,
            ..
        } = world::pouring(seed, preset, resolution, world_version, Views::None);
        let mut left = initial as usize;
        while left > 0 {
            let n = left.min(PER_PHASE);
            world.pour_in(n, &mut rng);
            left -= n;
        }
        let roll = roll.unwrap_or(appearance.roll);
        let camera =
            hand_camera(cup.height, roll, world_version).sample(&mut rng, resolution, resolution);
        let initial_count = world.count_in_cup();
        Self {
            rng,
            world,
            appearance,
            camera,
            roll,
            initial_count,
        }
    }

    /// Ground truth: particles in the cup now.
    pub fn count(&self) -> u32 {
        self.world.count_in_cup()
    }

    /// What the robot's camera sees now.
    pub fn observe(&self) -> (RenderScene, Camera) {
        (
            render_scene(&self.appearance, self.world.instances()),
            self.camera,
        )
    }

    /// Pours [`POUR_STEP`] particles in.
    pub fn pour_in(&mut self) -> Poured {
        self.world.pour_in(POUR_STEP, &mut self.rng);
        Poured::In(POUR_STEP)
    }

    /// Pours up to [`POUR_STEP`] particles out.
    pub fn pour_out(&mut self) -> Poured {
        let before = self.count();
        self.world.pour_out(POUR_STEP);
        Poured::Out(before.saturating_sub(self.count()) as usize)
    }

    /// The scene record now, at robot step `step`.
    pub fn scene(&self, step: u16) -> SceneState {
        SceneState::Pouring(self.world.scene(step))
    }
}

impl Robot for PouringTrial {
    fn observe(&mut self) -> Result<(RenderScene, Camera), PlannerFailure> {
        Ok(Self::observe(self))
    }

    fn act(&mut self, action: Action) -> Result<&'static str, PlannerFailure> {
        Ok(match action {
            Action::Forward => self.pour_in().name(),
            Action::Back => self.pour_out().name(),
            Action::Stop => unreachable!("a stopped trial does not act"),
        })
    }

    fn count(&self) -> u32 {
        Self::count(self)
    }

    fn position(&self) -> [f32; 2] {
        [0.0; 2]
    }

    fn scene(&self, step: u16) -> SceneState {
        Self::scene(self, step)
    }

    fn driven(&self) -> Vec<[f32; 2]> {
        Vec::new()
    }

    fn summary(&self) -> RobotSummary {
        RobotSummary {
            initial_count: self.initial_count,
            roll: Some(self.roll),
            ..RobotSummary::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial's cup and look are the ones datagen's builder makes of its seed.
    #[test]
    fn a_trial_starts_from_the_world_the_builder_makes() {
        let v = WorldVersion::V4;
        let trial = PouringTrial::new(11, Preset::Train, 0, None, 32, v);
        let built = world::pouring(11, Preset::Train, 32, v, Views::None);
        assert_eq!(trial.appearance, built.setup.appearance);
        assert_eq!(trial.world.scene(0).cup, built.world.scene(0).cup);
        assert_eq!(trial.count(), 0);
    }

    #[test]
    fn pours_move_fifteen_particles() {
        let mut trial = PouringTrial::new(3, Preset::Train, 40, Some(0.3), 32, WorldVersion::V3);
        assert_eq!(trial.initial_count, 40);
        assert!((trial.roll - 0.3).abs() < 1e-6);
        trial.pour_in();
        assert_eq!(trial.count(), 55);
        assert_eq!(trial.pour_out(), Poured::Out(15));
        assert_eq!(trial.count(), 40);
    }
}
