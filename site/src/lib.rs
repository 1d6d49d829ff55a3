//! The static site: leaderboard, benchmark reports and the paper's figures, generated from
//! benchmark result files.
//!
//! Not built yet. It only reads results (`phasebench-benchmarks`); it runs nothing itself.
