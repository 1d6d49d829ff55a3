//! Simulator and data generation: rapier3d worlds for the counting and pouring tasks, a headless
//! wgpu renderer, domain randomization, and the generation pipeline that writes datasets through
//! `phasebench-dataset`.
//!
//! It owns simulation, rendering and randomization; it does not own the storage format
//! (`phasebench-dataset`) or any learning (`phasebench-train`).

pub mod appearance;
pub mod cameras;
pub mod episode;
pub mod generate;
pub mod render;
pub mod sim;
