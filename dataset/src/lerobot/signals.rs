//! Per-frame signals in LeRobot's `lerobot.frame_signals` layout, version 1 (LeRobot's
//! `src/lerobot/rewards/scoring/schema.py`): one row per frame with int64 `index`,
//! `episode_index` and `frame_index`, one float64 column per signal, and schema metadata
//! `lerobot.reward_scoring.{format, schema_version, provenance, descriptors, episode_indices}`
//! (JSON values; each descriptor names the signal's direction, bounds, unit and how a missing
//! value is written). `phasebench progress` writes them; LeRobot's overlay and reward-aligned
//! behaviour-cloning tools read them.

use std::path::Path;
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, AsArray, Float64Array, Int64Array, RecordBatch};
use arrow::datatypes::{DataType, Field, Float64Type, Int64Type, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::fsutil;

/// `lerobot.reward_scoring.format`.
pub const FORMAT: &str = "lerobot.frame_signals";
/// `lerobot.reward_scoring.schema_version`.
pub const SCHEMA_VERSION: &str = "1";
/// The metadata keys' prefix.
pub const META_PREFIX: &str = "lerobot.reward_scoring.";

/// What a signal means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Descriptor {
    /// The column.
    pub name: String,
    /// `higher_is_better` or `lower_is_better`.
    pub direction: String,
    /// `[low, high]`, or `null` where unbounded.
    pub bounds: Option<[f64; 2]>,
    /// Unit (`fraction`, `phase`, ...).
    pub unit: String,
    /// How a frame without a value is written (`null`).
    pub missing: String,
    /// One sentence on how it was computed.
    pub description: String,
}

/// The frames and their signals.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSignals {
    /// `[N]` the frames' global index.
    pub index: Vec<i64>,
    /// `[N]` their episode.
    pub episode_index: Vec<i64>,
    /// `[N]` their position in the episode.
    pub frame_index: Vec<i64>,
    /// Each signal's descriptor and `[N]` values (`None`: missing).
    pub signals: Vec<(Descriptor, Vec<Option<f64>>)>,
    /// Who computed them (the embedder spec and digests, the dataset's digest, the program).
    pub provenance: serde_json::Value,
}

impl FrameSignals {
    /// Reads a signals file written by any producer of the layout: the format and schema
    /// version are checked, every descriptor's column must be there.
    pub fn read(path: &Path) -> Result<Self> {
        let bad = |m: String| DatasetError::parquet(path, m);
        let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| bad(e.to_string()))?;
        let meta = builder.schema().metadata().clone();
        let get = |k: &str| -> Result<serde_json::Value> {
            let text = meta.get(&format!("{META_PREFIX}{k}")).ok_or_else(|| {
                bad(format!(
                    "no schema metadata {META_PREFIX}{k}: not a {FORMAT} file"
                ))
            })?;
            serde_json::from_str(text).map_err(|e| bad(format!("{META_PREFIX}{k}: {e}")))
        };
        if get("format")? != FORMAT {
            return Err(bad(format!("{META_PREFIX}format is not {FORMAT:?}")));
        }
        let version = get("schema_version")?;
        if version != SCHEMA_VERSION {
            return Err(bad(format!(
                "schema_version {version}; this phasebench reads {SCHEMA_VERSION}"
            )));
        }
        let descriptors: Vec<Descriptor> = serde_json::from_value(get("descriptors")?)
            .map_err(|e| bad(format!("{META_PREFIX}descriptors: {e}")))?;
        let provenance = get("provenance")?;
        let reader = builder.build().map_err(|e| bad(e.to_string()))?;
        let mut out = Self {
            index: Vec::new(),
            episode_index: Vec::new(),
            frame_index: Vec::new(),
            signals: descriptors.into_iter().map(|d| (d, Vec::new())).collect(),
            provenance,
        };
        for batch in reader {
            let batch = batch.map_err(|e| bad(e.to_string()))?;
            let col = |name: &str, to: &DataType| {
                let c = batch
                    .column_by_name(name)
                    .ok_or_else(|| bad(format!("no column {name:?}")))?;
                arrow::compute::cast(c, to).map_err(|e| bad(format!("column {name:?}: {e}")))
            };
            for (name, dst) in [
                ("index", &mut out.index),
                ("episode_index", &mut out.episode_index),
                ("frame_index", &mut out.frame_index),
            ] {
                dst.extend(
                    col(name, &DataType::Int64)?
                        .as_primitive::<Int64Type>()
                        .values(),
                );
            }
            for (d, values) in &mut out.signals {
                let c = col(&d.name, &DataType::Float64)?;
                let c = c.as_primitive::<Float64Type>();
                values.extend((0..c.len()).map(|i| (!c.is_null(i)).then(|| c.value(i))));
            }
        }
        Ok(out)
    }

    /// Writes the signals to `path` atomically (through `<path>.partial`); an existing file is
    /// refused unless `force`.
    pub fn write(&self, path: &Path, force: bool) -> Result<()> {
        if path.exists() && !force {
            return Err(DatasetError::AlreadyExists {
                path: path.to_path_buf(),
            });
        }
        let n = self.index.len();
        if self.episode_index.len() != n
            || self.frame_index.len() != n
            || self.signals.iter().any(|(_, v)| v.len() != n)
        {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                "signal columns of different lengths",
            ));
        }
        let mut episodes: Vec<i64> = self.episode_index.clone();
        episodes.sort_unstable();
        episodes.dedup();
        let descriptors: Vec<&Descriptor> = self.signals.iter().map(|(d, _)| d).collect();
        let meta = [
            ("format", serde_json::Value::from(FORMAT)),
            ("schema_version", serde_json::Value::from(SCHEMA_VERSION)),
            ("provenance", self.provenance.clone()),
            (
                "descriptors",
                serde_json::to_value(descriptors).expect("serializes"),
            ),
            (
                "episode_indices",
                serde_json::to_value(&episodes).expect("serializes"),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (format!("{META_PREFIX}{k}"), v.to_string()))
        .collect();
        let mut fields = vec![
            Field::new("index", DataType::Int64, false),
            Field::new("episode_index", DataType::Int64, false),
            Field::new("frame_index", DataType::Int64, false),
        ];
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(Int64Array::from(self.index.clone())),
            Arc::new(Int64Array::from(self.episode_index.clone())),
            Arc::new(Int64Array::from(self.frame_index.clone())),
        ];
        for (d, values) in &self.signals {
            fields.push(Field::new(&d.name, DataType::Float64, true));
            columns.push(Arc::new(Float64Array::from(values.clone())));
        }
        let schema = Arc::new(Schema::new(fields).with_metadata(meta));
        let batch = RecordBatch::try_new(schema.clone(), columns)
            .map_err(|e| DatasetError::parquet(path, e))?;
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fsutil::create_dir_all(parent)?;
        }
        let tmp = fsutil::partial_path(path);
        let file = std::fs::File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
        let mut writer =
            ArrowWriter::try_new(file, schema, None).map_err(|e| DatasetError::parquet(&tmp, e))?;
        writer
            .write(&batch)
            .and_then(|()| writer.close().map(|_| ()))
            .map_err(|e| DatasetError::parquet(&tmp, e))?;
        fsutil::rename(&tmp, path)
    }
}
