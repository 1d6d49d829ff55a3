//! `phasebench dataset merge`: assembles the slices of a cluster array job (each generated with
//! `--shard-index i --num-shards n`) into one dataset, byte-identical to a single-process run.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};
use crate::info::DatasetInfo;
use crate::layout::{SLICE_COMPLETE_PATH, STAGING_INFO_PATH};
use crate::writer::{DatasetWriter, SliceRecord, WriteSummary, WriterOptions};

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| DatasetError::json(path, e))
}

/// Merges `slices` into a new dataset at `out`. Every slice must be complete, started from the
/// same configuration, and together they must cover slice indices `0..n` exactly once.
pub fn merge_slices(
    out: &Path,
    slices: &[PathBuf],
    options: WriterOptions,
) -> Result<WriteSummary> {
    let first = slices
        .first()
        .ok_or_else(|| DatasetError::invalid("slices", "no slice directories given"))?;
    let info: DatasetInfo = read_json(&first.join(STAGING_INFO_PATH))?;
    let mut records = Vec::new();
    for slice in slices {
        let record_path = slice.join(SLICE_COMPLETE_PATH);
        if !record_path.exists() {
            return Err(DatasetError::invalid(
                format!("slice {}", slice.display()),
                "is not complete (no .staging/slice.json): finish or resume its generation first",
            ));
        }
        let record: SliceRecord = read_json(&record_path)?;
        let slice_info: DatasetInfo = read_json(&slice.join(STAGING_INFO_PATH))?;
        if let Some(message) = crate::writer::renderer_mismatch(
            (&info.provenance, &format!("slice {}", first.display())),
            (&slice_info.provenance, "this slice"),
        ) {
            return Err(DatasetError::invalid(
                format!("slice {}", slice.display()),
                message,
            ));
        }
        let mut same = slice_info.clone();
        same.provenance = info.provenance.clone();
        if same != info {
            return Err(DatasetError::invalid(
                format!("slice {}", slice.display()),
                format!(
                    "was generated with a different configuration than {}",
                    first.display()
                ),
            ));
        }
        records.push((slice.clone(), record));
    }
    let count = records[0].1.count;
    let mut indices = BTreeSet::new();
    for (slice, record) in &records {
        if record.count != count {
            return Err(DatasetError::invalid(
                format!("slice {}", slice.display()),
                format!(
                    "belongs to a job of {} slices, {} belongs to one of {count}",
                    record.count,
                    records[0].0.display()
                ),
            ));
        }
        if !indices.insert(record.index) {
            return Err(DatasetError::invalid(
                format!("slice {}", slice.display()),
                format!("slice index {} given twice", record.index),
            ));
        }
    }
    let missing: Vec<u32> = (0..count).filter(|i| !indices.contains(i)).collect();
    if !missing.is_empty() {
        return Err(DatasetError::invalid(
            "slices",
            format!("slice indices {missing:?} of 0..{count} are missing"),
        ));
    }
    // The merged dataset was drawn by its slices' renderer, not by the merging process.
    let mut options = options;
    options
        .provenance
        .renderer
        .clone_from(&info.provenance.renderer);
    let mut writer = DatasetWriter::create(out, info, options)?;
    for (slice, record) in &records {
        // Read-only: a published (and downloaded) slice also carries a manifest.
        let splits = crate::writer::scan_staging(slice)?;
        for id in &record.episodes {
            let split = splits.get(id).ok_or_else(|| {
                DatasetError::invalid(
                    format!("slice {}", slice.display()),
                    format!("episode {id} is recorded but not staged"),
                )
            })?;
            writer.import_staged(slice, split, *id)?;
        }
    }
    writer.finish()
}
