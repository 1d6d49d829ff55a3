//! What a finished stage leaves (`OUT/.stages/<stage>.json`): its fingerprint (command and the
//! files of the stages it reads) and the SHA-256 of every file it wrote, so a later run skips it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::plan::Stage;

/// What a finished stage left: `OUT/.stages/<id>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct StageRecord {
    pub(super) fingerprint: String,
    pub(super) command: String,
    pub(super) files: BTreeMap<String, String>,
    pub(super) seconds: f64,
}

/// Every file under `dir` with its SHA-256, by `/`-separated path relative to `dir` (the
/// dataset format's own walk and streamed hash; a dataset's `manifest.json`, derived from its
/// other files, is left out).
pub(super) fn hash_tree(dir: &Path) -> Result<BTreeMap<String, String>> {
    use phasebench_dataset::manifest::{hash_file, list_files};
    if !dir.is_dir() {
        return Ok(BTreeMap::new());
    }
    list_files(dir)?
        .into_iter()
        .map(|rel| {
            let (_, sha) = hash_file(&dir.join(&rel))?;
            Ok((rel, sha))
        })
        .collect()
}

pub(super) fn fingerprint(stage: &Stage, done: &BTreeMap<String, String>) -> String {
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    for a in &stage.args {
        h.update(a.as_bytes());
        h.update([0]);
    }
    for d in &stage.deps {
        h.update(d.as_bytes());
        h.update(done.get(d).map_or("", String::as_str).as_bytes());
    }
    hex::encode(h.finalize())
}

pub(super) fn record_path(out: &Path, id: &str) -> PathBuf {
    out.join(".stages").join(format!("{id}.json"))
}

/// The record of a stage whose fingerprint matches and whose files are as it left them.
pub(super) fn complete_record(out: &Path, stage: &Stage, fp: &str) -> Result<Option<StageRecord>> {
    let Ok(text) = std::fs::read_to_string(record_path(out, &stage.id)) else {
        return Ok(None);
    };
    let Ok(rec) = serde_json::from_str::<StageRecord>(&text) else {
        return Ok(None);
    };
    let ok =
        rec.fingerprint == fp && !rec.files.is_empty() && hash_tree(&stage.output)? == rec.files;
    Ok(ok.then_some(rec))
}

/// What later stages see of a finished one: the hash of its files.
pub(super) fn content_hash(files: &BTreeMap<String, String>) -> String {
    let mut h = Sha256::new();
    for (path, sha) in files {
        h.update(path.as_bytes());
        h.update([0]);
        h.update(sha.as_bytes());
    }
    hex::encode(h.finalize())
}
