//! End-to-end tests: they drive the real `phasebench` binary.

mod benchmark;
mod cli;
mod corrupt;
mod datagen;
mod eval;
mod lerobot;
mod lerobot_train;
mod pipeline;
mod publish;
mod readout;
mod scorecard;
mod site;
mod viz;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The committed fixture dataset.
pub fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/counting-tiny")
}

/// Runs a Python script that needs pyarrow (`pip install pyarrow`; `.ci/run` installs it),
/// asserting that it succeeds.
pub fn python_pyarrow(script: &str) {
    let out = Command::new("python3")
        .args(["-c", script])
        .output()
        .expect("python3 with pyarrow (pip install pyarrow)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `phasebench` with `args`.
pub fn phasebench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .expect("phasebench runs")
}

/// Runs `phasebench` with a path argument last.
pub fn phasebench_on(args: &[&str], path: &Path) -> Output {
    let mut all: Vec<&str> = args.to_vec();
    let path = path.to_str().expect("utf-8 temp path");
    all.push(path);
    phasebench(&all)
}

/// The options of a tiny training run: the small network, 2 steps of 2 triplets.
pub const TINY_TRAINING: [&str; 10] = [
    "--model",
    "small",
    "--epochs",
    "1",
    "--steps-per-epoch",
    "2",
    "--batch",
    "2",
    "--val-triplets",
    "8",
];

/// Trains a tiny run (small network, 2 steps) on the dataset `data` into `run`, asserting
/// that it succeeds.
pub fn train_tiny(data: &Path, run: &Path) {
    let mut args = vec!["train", "--data", data.to_str().expect("utf-8 path")];
    args.extend_from_slice(&TINY_TRAINING);
    args.extend_from_slice(&["--out", run.to_str().expect("utf-8 path")]);
    let out = phasebench(&args);
    assert!(out.status.success(), "{}", text(&out));
}

/// stdout and stderr of a run, for assertions and failure messages.
pub fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// Copies a directory tree.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// A fresh copy of the fixture in a temporary directory.
pub fn fixture_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    copy_dir(&fixture(), &root);
    (dir, root)
}
