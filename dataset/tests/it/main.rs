//! Integration tests of the dataset crate: write, read back, validate.

mod remote;
mod roundtrip;
mod writer;

use std::path::Path;

use phasebench_dataset::fixture::{FixtureConfig, fixture_episodes, fixture_info};
use phasebench_dataset::{DatasetWriter, WriteSummary, WriterOptions};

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
    let mut writer = DatasetWriter::create(root, fixture_info(config), options).unwrap();
    for episode in fixture_episodes(config) {
        writer.add_episode(episode).unwrap();
    }
    writer.finish().unwrap()
}
