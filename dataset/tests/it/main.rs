//! Integration tests of the dataset crate: write, read back, validate.

mod roundtrip;
mod writer;

use std::path::Path;

use phasebench_dataset::fixture::FixtureConfig;
use phasebench_dataset::{WriteSummary, WriterOptions};

/// A small fixture config for tests.
pub fn small_config() -> FixtureConfig {
    FixtureConfig {
        train_episodes: 3,
        val_episodes: 1,
        resolution: 20,
        seed: 7,
        ..FixtureConfig::default()
    }
}

/// Writes the fixture of `config` to `root`.
pub fn write_fixture(root: &Path, config: &FixtureConfig, options: WriterOptions) -> WriteSummary {
    phasebench_dataset::fixture::write_fixture(root, config, options).unwrap()
}
