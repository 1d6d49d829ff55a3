//! Evaluation: embedders, the nearest-neighbour policy over a reference sequence, the simulated
//! mobile robot and its motion planner, closed-loop episodes, and offline progress metrics.
//!
//! Not built yet. It uses the simulator (`phasebench-datagen`) as the robot's world and the
//! trained models (`phasebench-train`); it does not define benchmark suites
//! (`phasebench-benchmarks`).
