//! Simulator and data generation: rapier3d worlds for the counting and pouring tasks, a headless
//! wgpu renderer, domain randomization, and the generation pipeline that writes datasets through
//! `phasebench-dataset`.
//!
//! It owns simulation, rendering and randomization; it does not own the storage format
//! (`phasebench-dataset`) or any learning (`phasebench-train`).

/// Version of the worlds the simulator builds from a seed (shapes, colours, cups, particles,
/// cameras). Anything that changes what a seed gives is a new version; benchmark suites name
/// the version they were defined on and refuse another.
/// - 1: up to issue #11.
/// - 2 (issue #12): counting objects' colours stand apart from the floor's; pouring particles
///   are sized to their cup (345 fill ~90 % of it) and cups are glass-like (opacity 0.15-0.5).
pub const WORLD_VERSION: u32 = 2;

pub mod appearance;
pub mod cameras;
pub mod episode;
pub mod generate;
pub mod render;
pub mod sim;
