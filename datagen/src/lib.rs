//! Simulator and data generation: rapier3d worlds for the counting and pouring tasks, a headless
//! wgpu renderer, domain randomization, and the `phasebench datagen` pipeline that writes
//! datasets through `phasebench-dataset`.
//!
//! Not built yet (issue #3). It owns simulation and rendering; it does not own the storage
//! format (`phasebench-dataset`) or any learning (`phasebench-train`).
