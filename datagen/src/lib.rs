//! Simulator and data generation: rapier3d worlds for the counting and pouring tasks, a headless
//! wgpu renderer, domain randomization, and the generation pipeline that writes datasets through
//! `phasebench-dataset`.
//!
//! It owns simulation, rendering and randomization; it does not own the storage format
//! (`phasebench-dataset`) or any learning (`phasebench-train`).

use serde::{Deserialize, Serialize};

/// Version of the worlds the simulator builds from a seed (shapes, colours, cups, particles,
/// cameras). Anything that changes what a seed gives is a new version; benchmark suites and
/// datasets name the version they were made on, and this build simulates each version in
/// [`WorldVersion::SUPPORTED`] as it was, so old suites stay runnable and old results checkable.
/// - 1: up to issue #11 (no longer simulated).
/// - 2 (issue #12): counting objects' colours stand apart from the floor's; pouring particles
///   are sized to their cup (345 fill ~90 % of it) and cups are glass-like (opacity 0.15-0.5).
/// - 3 (issue #21): the robot's cameras frame their task ([`cameras::Framing`]): the counting
///   head camera sees all of C, the pouring cameras fill their frame with the cup.
/// - 4 (issue #21): pouring only: a pile that does not compress under its own weight
///   ([`sim::pouring::PouringPhysics::of`]), so that the fill level says the phase; counting
///   worlds are version 3's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u32", into = "u32")]
pub enum WorldVersion {
    /// World version 2.
    V2,
    /// World version 3.
    V3,
    /// World version 4.
    V4,
}

/// The newest world version: what `phasebench datagen` makes unless told otherwise.
pub const WORLD_VERSION: WorldVersion = WorldVersion::V3;

impl WorldVersion {
    /// Every version this build simulates, oldest first.
    pub const SUPPORTED: [Self; 3] = [Self::V2, Self::V3, Self::V4];

    /// The version's number.
    pub fn number(self) -> u32 {
        match self {
            Self::V2 => 2,
            Self::V3 => 3,
            Self::V4 => 4,
        }
    }
}

impl std::fmt::Display for WorldVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.number())
    }
}

impl From<WorldVersion> for u32 {
    fn from(v: WorldVersion) -> Self {
        v.number()
    }
}

impl TryFrom<u32> for WorldVersion {
    type Error = String;

    fn try_from(n: u32) -> Result<Self, String> {
        Self::SUPPORTED
            .into_iter()
            .find(|v| v.number() == n)
            .ok_or_else(|| {
                format!(
                    "world version {n} is not simulated by this build (it simulates versions {})",
                    Self::SUPPORTED.map(|v| v.to_string()).join(", ")
                )
            })
    }
}

pub mod appearance;
pub mod cameras;
pub mod episode;
pub mod generate;
pub mod render;
pub mod sim;
pub mod world;
