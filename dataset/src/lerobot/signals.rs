//! Per-frame signals in LeRobot's `lerobot.frame_signals` layout, version 1, as LeRobot's open
//! offline-scoring change defines it (huggingface/lerobot PR #4554,
//! `src/lerobot/rewards/scoring/schema.py` at commit 56d5080; the PR may still move, and this
//! module is the one place that knows the layout):
//!
//! - columns `index`, `episode_index`, `frame_index` (non-null int64; `index` strictly
//!   increasing, rows grouped by episode in ascending order, `frame_index` strictly increasing
//!   within an episode and `index − frame_index` constant in it), then one non-null numeric
//!   column per signal (NaN only where its descriptor allows missing values, finite values
//!   within its bounds);
//! - schema metadata `lerobot.reward_scoring.format` = `lerobot.frame_signals` and
//!   `….schema_version` = `1` (raw strings), and as canonical JSON (sorted keys, no spaces)
//!   `….provenance` (an object), `….descriptors` (an object keyed by signal name: `description`,
//!   `direction` ∈ {higher, lower, none}, `bounds` (`[low, high]` or null), `unit` (or null),
//!   `missing_values` ∈ {forbidden, nan}) and `….episode_indices` (sorted, unique).
//!
//! `phasebench progress` writes such a file and [`FrameSignals::read`] reads any producer's;
//! both refuse a table that breaks a rule, naming the file and the rule. LeRobot's
//! reward-aligned behaviour cloning (`lerobot.utils.rabc.RABCWeights`, lerobot 0.4.4) reads
//! `index`, `episode_index` and `progress_sparse` from a Parquet file; `progress` writes
//! `progress_sparse` as one more signal of this layout, so the one file serves both
//! (`phasebench_eval::progress`).

use std::collections::BTreeMap;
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
/// The identity columns, in order; no signal may take their names.
pub const RESERVED_COLUMNS: [&str; 3] = ["index", "episode_index", "frame_index"];
/// A descriptor's `direction`s.
pub const DIRECTIONS: [&str; 3] = ["higher", "lower", "none"];
/// A descriptor's `missing_values`: no frame may lack a value, or a missing one is NaN.
pub const MISSING_VALUES: [&str; 2] = ["forbidden", "nan"];

/// What a signal means.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    /// The column (the descriptors object's key).
    pub name: String,
    /// `higher` (more is better: progress), `lower` or `none`.
    pub direction: String,
    /// `[low, high]`, or `None` where unbounded.
    pub bounds: Option<[f64; 2]>,
    /// Unit (`fraction`, `phase`, ...), or `None`.
    pub unit: Option<String>,
    /// `forbidden` (every frame has a value) or `nan` (a missing one is NaN).
    pub missing_values: String,
    /// One sentence on how it was computed.
    pub description: String,
}

/// A descriptor as the metadata holds it, under its name.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DescriptorBody {
    description: String,
    direction: String,
    bounds: Option<[f64; 2]>,
    unit: Option<String>,
    missing_values: String,
}

impl Descriptor {
    /// What is wrong with it by the layout's rules.
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        let name = &self.name;
        if name.trim().is_empty() {
            p.push("a signal has an empty name".to_string());
        }
        if RESERVED_COLUMNS.contains(&name.as_str()) {
            p.push(format!("signal {name:?} takes a reserved column's name"));
        }
        if self.description.trim().is_empty() {
            p.push(format!("signal {name:?} has an empty description"));
        }
        if !DIRECTIONS.contains(&self.direction.as_str()) {
            p.push(format!(
                "signal {name:?}: direction {:?} is not one of {DIRECTIONS:?}",
                self.direction
            ));
        }
        if !MISSING_VALUES.contains(&self.missing_values.as_str()) {
            p.push(format!(
                "signal {name:?}: missing_values {:?} is not one of {MISSING_VALUES:?}",
                self.missing_values
            ));
        }
        if self.unit.as_deref().is_some_and(|u| u.trim().is_empty()) {
            p.push(format!(
                "signal {name:?}: an empty unit (null where it has none)"
            ));
        }
        if let Some([lo, hi]) = self.bounds
            && !(lo.is_finite() && hi.is_finite() && lo <= hi)
        {
            p.push(format!(
                "signal {name:?}: bounds [{lo}, {hi}] are not finite and ordered"
            ));
        }
        p
    }
}

/// Canonical JSON, as the layout writes its metadata (Python's `json.dumps(sort_keys=True,
/// separators=(",", ":"))`): keys sorted at every level, no spaces. Sorted here rather than
/// trusted to the map type, whose order a feature of serde_json elsewhere in the build could
/// change.
fn canonical(value: &serde_json::Value) -> String {
    use serde_json::Value;
    match value {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            let items: Vec<String> = keys
                .into_iter()
                .map(|k| format!("{}:{}", Value::from(k.as_str()), canonical(&map[k])))
                .collect();
            format!("{{{}}}", items.join(","))
        }
        Value::Array(items) => {
            format!(
                "[{}]",
                items.iter().map(canonical).collect::<Vec<_>>().join(",")
            )
        }
        other => other.to_string(),
    }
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

/// The descriptors (by name), the provenance and the recorded episodes of a signals file's
/// schema metadata, refused where the layout's rules are broken.
fn decode_metadata(
    path: &Path,
    meta: &std::collections::HashMap<String, String>,
) -> Result<(
    BTreeMap<String, DescriptorBody>,
    serde_json::Value,
    Vec<i64>,
)> {
    let bad = |m: String| DatasetError::parquet(path, m);
    let raw = |k: &str| -> Result<&String> {
        meta.get(&format!("{META_PREFIX}{k}")).ok_or_else(|| {
            bad(format!(
                "no schema metadata {META_PREFIX}{k}: not a {FORMAT} file"
            ))
        })
    };
    let json = |k: &str| -> Result<serde_json::Value> {
        serde_json::from_str(raw(k)?).map_err(|e| bad(format!("{META_PREFIX}{k}: {e}")))
    };
    if raw("format")? != FORMAT {
        return Err(bad(format!(
            "{META_PREFIX}format is {:?}, not {FORMAT:?}",
            raw("format")?
        )));
    }
    let version = raw("schema_version")?;
    if version != SCHEMA_VERSION {
        return Err(bad(format!(
            "schema_version {version:?}; this phasebench reads {SCHEMA_VERSION}"
        )));
    }
    let bodies: BTreeMap<String, DescriptorBody> = serde_json::from_value(json("descriptors")?)
        .map_err(|e| bad(format!("{META_PREFIX}descriptors: {e}")))?;
    let provenance = json("provenance")?;
    if !provenance.is_object() {
        return Err(bad(format!("{META_PREFIX}provenance is not a JSON object")));
    }
    let recorded: Vec<i64> = serde_json::from_value(json("episode_indices")?)
        .map_err(|e| bad(format!("{META_PREFIX}episode_indices: {e}")))?;
    Ok((bodies, provenance, recorded))
}

impl FrameSignals {
    /// What is wrong with the table by the layout's rules (empty: nothing).
    pub fn problems(&self) -> Vec<String> {
        let mut p: Vec<String> = self
            .signals
            .iter()
            .flat_map(|(d, _)| d.problems())
            .collect();
        let n = self.index.len();
        if self.episode_index.len() != n
            || self.frame_index.len() != n
            || self.signals.iter().any(|(_, v)| v.len() != n)
        {
            p.push("columns of different lengths".into());
            return p;
        }
        let mut names: Vec<&str> = self.signals.iter().map(|(d, _)| d.name.as_str()).collect();
        names.sort_unstable();
        if names.windows(2).any(|w| w[0] == w[1]) {
            p.push("two signals share a name".into());
        }
        if self.index.windows(2).any(|w| w[1] <= w[0]) {
            p.push("index is not strictly increasing".into());
        }
        for i in 1..n {
            let (e0, e1) = (self.episode_index[i - 1], self.episode_index[i]);
            if e1 < e0 {
                p.push(format!(
                    "rows of episode {e1} after episode {e0}: not grouped in episode order"
                ));
                break;
            }
            if e1 == e0 {
                if self.frame_index[i] <= self.frame_index[i - 1] {
                    p.push(format!("episode {e1}: frame_index not strictly increasing"));
                    break;
                }
                if self.index[i] - self.frame_index[i]
                    != self.index[i - 1] - self.frame_index[i - 1]
                {
                    p.push(format!("episode {e1}: index and frame_index disagree"));
                    break;
                }
            }
        }
        if self.frame_index.iter().any(|f| *f < 0) || self.episode_index.iter().any(|e| *e < 0) {
            p.push("a negative episode_index or frame_index".into());
        }
        for (d, values) in &self.signals {
            if d.missing_values == "forbidden" && values.iter().any(Option::is_none) {
                p.push(format!(
                    "signal {:?}: a missing value, which its descriptor forbids",
                    d.name
                ));
            }
            if values.iter().flatten().any(|v| !v.is_finite()) {
                p.push(format!("signal {:?}: a value that is not finite", d.name));
            }
            if let Some([lo, hi]) = d.bounds
                && values
                    .iter()
                    .flatten()
                    .any(|v| v.is_finite() && !(lo..=hi).contains(v))
            {
                p.push(format!(
                    "signal {:?}: a value outside its bounds [{lo}, {hi}]",
                    d.name
                ));
            }
        }
        p
    }

    /// The episodes the table holds, sorted and unique (`….episode_indices`).
    pub fn episode_indices(&self) -> Vec<i64> {
        let mut episodes = self.episode_index.clone();
        episodes.sort_unstable();
        episodes.dedup();
        episodes
    }

    /// The schema metadata the layout asks for.
    fn metadata(&self) -> std::collections::HashMap<String, String> {
        let descriptors: BTreeMap<&str, serde_json::Value> = self
            .signals
            .iter()
            .map(|(d, _)| {
                let body = DescriptorBody {
                    description: d.description.clone(),
                    direction: d.direction.clone(),
                    bounds: d.bounds,
                    unit: d.unit.clone(),
                    missing_values: d.missing_values.clone(),
                };
                (
                    d.name.as_str(),
                    serde_json::to_value(body).expect("plain data"),
                )
            })
            .collect();
        [
            ("format", FORMAT.to_string()),
            ("schema_version", SCHEMA_VERSION.to_string()),
            ("provenance", canonical(&self.provenance)),
            (
                "descriptors",
                canonical(&serde_json::to_value(descriptors).expect("plain data")),
            ),
            (
                "episode_indices",
                canonical(&serde_json::to_value(self.episode_indices()).expect("plain data")),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (format!("{META_PREFIX}{k}"), v))
        .collect()
    }

    /// Reads a signals file written by any producer of the layout, refusing one that breaks a
    /// rule of it (named with the file).
    pub fn read(path: &Path) -> Result<Self> {
        let bad = |m: String| DatasetError::parquet(path, m);
        let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| bad(e.to_string()))?;
        let (bodies, provenance, recorded) = decode_metadata(path, builder.schema().metadata())?;
        let columns: Vec<String> = builder
            .schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect();
        let mut expected: Vec<String> = RESERVED_COLUMNS.iter().map(ToString::to_string).collect();
        expected.extend(bodies.keys().cloned());
        let (mut have, mut want) = (columns.clone(), expected);
        have.sort();
        want.sort();
        if have != want {
            return Err(bad(format!(
                "its columns {columns:?} are not the identity columns and the descriptors' \
                 signals {:?}",
                bodies.keys().collect::<Vec<_>>()
            )));
        }
        let reader = builder.build().map_err(|e| bad(e.to_string()))?;
        let mut out = Self {
            index: Vec::new(),
            episode_index: Vec::new(),
            frame_index: Vec::new(),
            signals: bodies
                .into_iter()
                .map(|(name, b)| {
                    let d = Descriptor {
                        name,
                        direction: b.direction,
                        bounds: b.bounds,
                        unit: b.unit,
                        missing_values: b.missing_values,
                        description: b.description,
                    };
                    (d, Vec::new())
                })
                .collect(),
            provenance,
        };
        for batch in reader {
            let batch = batch.map_err(|e| bad(e.to_string()))?;
            let col = |name: &str| {
                batch
                    .column_by_name(name)
                    .cloned()
                    .ok_or_else(|| bad(format!("no column {name:?}")))
            };
            for (name, dst) in [
                ("index", &mut out.index),
                ("episode_index", &mut out.episode_index),
                ("frame_index", &mut out.frame_index),
            ] {
                let c = col(name)?;
                if c.data_type() != &DataType::Int64 || c.null_count() > 0 {
                    return Err(bad(format!("column {name:?} is not non-null int64")));
                }
                dst.extend(c.as_primitive::<Int64Type>().values());
            }
            for (d, values) in &mut out.signals {
                let c = col(&d.name)?;
                if c.null_count() > 0
                    || !c.data_type().is_numeric() && c.data_type() != &DataType::Boolean
                {
                    return Err(bad(format!(
                        "signal column {:?} is not non-null numbers",
                        d.name
                    )));
                }
                let c = arrow::compute::cast(&c, &DataType::Float64)
                    .map_err(|e| bad(format!("column {:?}: {e}", d.name)))?;
                let c = c.as_primitive::<Float64Type>();
                values.extend(c.values().iter().map(|v| (!v.is_nan()).then_some(*v)));
            }
        }
        if out.episode_indices().iter().any(|e| !recorded.contains(e))
            || recorded.windows(2).any(|w| w[1] <= w[0])
        {
            return Err(bad(format!(
                "{META_PREFIX}episode_indices is not a sorted, unique list holding every \
                 episode of the rows"
            )));
        }
        if let Some(problem) = out.problems().into_iter().next() {
            return Err(bad(problem));
        }
        Ok(out)
    }

    /// Writes the signals to `path` atomically (through `<path>.partial`); an existing file is
    /// refused unless `force`, and so is a table that breaks a rule of the layout. A missing
    /// value is written as NaN.
    pub fn write(&self, path: &Path, force: bool) -> Result<()> {
        if path.exists() && !force {
            return Err(DatasetError::AlreadyExists {
                path: path.to_path_buf(),
            });
        }
        if let Some(problem) = self.problems().into_iter().next() {
            return Err(DatasetError::invalid(path.display().to_string(), problem));
        }
        let mut fields: Vec<Field> = RESERVED_COLUMNS
            .iter()
            .map(|name| Field::new(*name, DataType::Int64, false))
            .collect();
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(Int64Array::from(self.index.clone())),
            Arc::new(Int64Array::from(self.episode_index.clone())),
            Arc::new(Int64Array::from(self.frame_index.clone())),
        ];
        let mut signals: Vec<&(Descriptor, Vec<Option<f64>>)> = self.signals.iter().collect();
        signals.sort_by(|a, b| a.0.name.cmp(&b.0.name));
        for (d, values) in signals {
            fields.push(Field::new(&d.name, DataType::Float64, false));
            columns.push(Arc::new(Float64Array::from_iter_values(
                values.iter().map(|v| v.unwrap_or(f64::NAN)),
            )));
        }
        let schema = Arc::new(Schema::new(fields).with_metadata(self.metadata()));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn descriptor(name: &str, missing_values: &str) -> Descriptor {
        Descriptor {
            name: name.into(),
            direction: "higher".into(),
            bounds: Some([0.0, 1.0]),
            unit: Some("fraction".into()),
            missing_values: missing_values.into(),
            description: "a test signal".into(),
        }
    }

    /// Two episodes of three frames; `a` has a missing value.
    fn table() -> FrameSignals {
        FrameSignals {
            index: vec![10, 11, 12, 20, 21, 22],
            episode_index: vec![1, 1, 1, 4, 4, 4],
            frame_index: vec![0, 1, 2, 0, 1, 2],
            signals: vec![
                (
                    descriptor("a", "nan"),
                    vec![Some(0.0), None, Some(1.0), Some(0.2), Some(0.5), Some(1.0)],
                ),
                (descriptor("b", "forbidden"), vec![Some(0.5); 6]),
            ],
            provenance: serde_json::json!({"producer": "test", "b": {"z": 1, "a": [2, 1]}}),
        }
    }

    #[test]
    fn a_table_round_trips_with_the_metadata_as_the_layout_writes_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("signals.parquet");
        table().write(&path, false).unwrap();
        assert_eq!(FrameSignals::read(&path).unwrap(), table());
        let file = std::fs::File::open(&path).unwrap();
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let meta = builder.schema().metadata();
        let get = |k: &str| meta[&format!("{META_PREFIX}{k}")].as_str();
        // Raw values, not JSON strings; canonical JSON (sorted keys, no spaces) for the rest.
        assert_eq!(get("format"), "lerobot.frame_signals");
        assert_eq!(get("schema_version"), "1");
        assert_eq!(get("episode_indices"), "[1,4]");
        assert_eq!(
            get("provenance"),
            r#"{"b":{"a":[2,1],"z":1},"producer":"test"}"#
        );
        assert_eq!(
            get("descriptors"),
            r#"{"a":{"bounds":[0.0,1.0],"description":"a test signal","direction":"higher","missing_values":"nan","unit":"fraction"},"b":{"bounds":[0.0,1.0],"description":"a test signal","direction":"higher","missing_values":"forbidden","unit":"fraction"}}"#
        );
        // Every column non-null; the missing value is NaN.
        let batch = builder.build().unwrap().next().unwrap().unwrap();
        assert!(batch.columns().iter().all(|c| c.null_count() == 0));
        let a = batch
            .column_by_name("a")
            .unwrap()
            .as_primitive::<Float64Type>();
        assert!(a.value(1).is_nan());
    }

    #[test]
    fn a_table_that_breaks_a_rule_is_refused_by_the_rule() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.parquet");
        type Break = fn(&mut FrameSignals);
        let cases: [(&str, Break); 8] = [
            ("reserved", |t| t.signals[0].0.name = "index".into()),
            ("direction", |t| {
                t.signals[0].0.direction = "higher_is_better".into()
            }),
            ("missing_values", |t| {
                t.signals[0].0.missing_values = "null".into()
            }),
            ("forbids", |t| t.signals[1].1[2] = None),
            ("outside its bounds", |t| t.signals[1].1[0] = Some(1.5)),
            ("strictly increasing", |t| t.index[1] = 10),
            ("episode order", |t| {
                t.episode_index = vec![4, 4, 4, 1, 1, 1]
            }),
            ("disagree", |t| t.index = vec![10, 11, 13, 20, 21, 22]),
        ];
        for (rule, break_it) in cases {
            let mut t = table();
            break_it(&mut t);
            let e = t.write(&path, true).unwrap_err().to_string();
            assert!(e.contains(rule) && e.contains("bad.parquet"), "{rule}: {e}");
            assert!(!path.exists(), "{rule}: a refused table leaves no file");
        }
    }
}
