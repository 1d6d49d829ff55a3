//! Versioned benchmark suites (counting, pouring), their result files and the leaderboard that
//! compares embedders.
//!
//! Not built yet. It runs evaluations through `phasebench-eval`; it does not render the site
//! (`phasebench-site`).
