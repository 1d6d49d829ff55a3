//! Evaluation: embedders, offline progress metrics, the nearest-neighbour policy over a
//! reference sequence, the simulated robots with their motion planner, and closed-loop episodes.
//!
//! Modules: [`embedder`] (the `Embedder` trait and the `tcn:RUN`, `pixels`, `random-init`
//! specs), [`offline`] (every metric of `phasebench-metrics` for one embedder on one split, as
//! `phasebench eval offline` writes them) and [`policy`]
//! (the nearest-neighbour policy over a reference sequence, with its distance to go) and
//! [`planner`] (A* over an inflated occupancy grid with line-of-sight smoothing, for the mobile
//! robot), the simulated robots ([`robot`]: [`robot::counting`], [`robot::pouring`]) and the closed-loop harness
//! ([`harness`]). It uses the trained models (`phasebench-train`) and, for the closed loop, the simulator
//! (`phasebench-datagen`); it does not define benchmark suites (`phasebench-benchmarks`).

pub mod embedder;
pub mod external;
pub mod harness;
pub mod offline;
pub mod planner;
pub mod policy;
pub mod progress;
pub mod robot;
