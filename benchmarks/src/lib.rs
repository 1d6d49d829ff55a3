//! Versioned benchmark suites (counting, pouring), running them with any embedder, and their
//! result files.
//!
//! [`suite`] holds the suite specs (`benchmarks/suites/*.toml`, compiled in) and the exact
//! trials each stands for; [`run`] runs a selection of them through `phasebench-eval`'s
//! closed-loop harness and writes [`results`] (one Parquet row per trial, with provenance) and
//! a summary; [`leaderboard`] aggregates result files into ranked tables with bootstrap
//! intervals; [`rollouts`] writes trials as MCAP rollout logs. It does not render the site
//! (`phasebench-site`).

pub mod leaderboard;
pub mod results;
pub mod rollouts;
pub mod run;
pub mod suite;
pub mod verify;
