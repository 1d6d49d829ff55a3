//! Result files: one Parquet row per trial, carrying what is needed to trust it later (suite id,
//! version and spec SHA-256, seeds, the embedder spec and checkpoint SHA-256, phasebench version
//! and commit, date, hardware, time).
//!
//! Format version [`RESULTS_FORMAT`] (file metadata key `phasebench.results_format`). Columns,
//! in order (`?` = nullable):
//!
//! | column | type | meaning |
//! |---|---|---|
//! | `suite_id`, `suite_version`, `suite_sha256` | utf8, u32, utf8 | the suite and the SHA-256 of its spec file |
//! | `task` | utf8 | `counting` or `pouring` |
//! | `reduced`, `tasks_per_goal` | bool, u32 | whether this is a reduced run (`--tasks-per-goal`), and how many per goal ran |
//! | `shard_index`, `num_shards` | u32, u32 | the slice of the selection this file holds |
//! | `trial`, `world_seed` | u64, u64 | the trial's index in the full suite, its world's seed |
//! | `reference_index`, `reference_seed` | u32, u64 | the reference episode |
//! | `world_preset`, `camera_roll_deg?` | utf8, f32 | appearance preset; pouring camera roll |
//! | `goal_phase`, `goal_count` | u32, u32 | goal frame, and the count it stands for (objects in C / particles) |
//! | `initial_count`, `final_count`, `error` | u32, u32, i32 | start, end, `final - goal` |
//! | `error_percent?` | f64 | pouring: `100 * error / 345` (345: "full", the dataset's last phase; the cups hold more) |
//! | `success` | bool | counting: `error == 0`; pouring: `abs(error) <= 15` (one pour) |
//! | `steps` | u32 | policy steps (images) |
//! | `actions`, `nearest`, `distance_to_goal`, `step_counts` | list | per step: what the robot did, nearest reference frame, embedding distance to the goal frame, ground-truth count when the image was taken |
//! | `path_length_m`, `planner_retries` | f32, u32 | counting: metres driven, viewpoints/objects/drop points tried again |
//! | `stop_reason`, `failure?` | utf8, utf8 | `goal`, `cap` or `planner_failure`, and what could not be reached |
//! | `embedder`, `embedder_kind`, `embedder_dim`, `checkpoint_sha256?`, `weights_sha256?`, `uses_ground_truth` | utf8, utf8, u32, utf8, utf8, bool | the spec as given, its kind (`supervised` for a network trained on the phase labels, the ceiling of issue #12), width, checkpoint file hash, weights digest (format 2: the same for byte-identical retrainings, `phasebench_train::inference::weights_sha256`), whether it read the ground truth (`oracle`) |
//! | `image_size`, `step_cap` | u32, u32 | as the suite set them |
//! | `phasebench_version`, `git_commit`, `date`, `hardware` | utf8 | who ran it, when, on what |
//! | `trial_time_s`, `setup_s`, `act_s`, `plan_s`, `render_s`, `embed_s` | f64 | the trial's time: total and per stage (world setup; physics and driving; motion planning; render and embed: its share of each batch) |
//!
//! Rows are sorted by `trial`. The same inputs give the same rows apart from the time columns
//! (`date`, `*_s`), and the shards of a run concatenate to the rows of the whole run.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow::array::Float32Builder;
use arrow::array::{
    Array, ArrayRef, AsArray, BooleanArray, Float32Array, Float64Array, Int32Array, ListBuilder,
    RecordBatch, StringArray, StringBuilder, UInt32Array, UInt32Builder, UInt64Array,
};
use arrow::datatypes::{
    DataType, Field, Float32Type, Float64Type, Int32Type, Schema, SchemaRef, UInt32Type, UInt64Type,
};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use phasebench_eval::embedder::EmbedderInfo;
use phasebench_eval::harness::TrialRecord;
use serde::{Deserialize, Serialize};

use crate::suite::{Selection, Suite};

mod consistency;

pub use consistency::{NUM_PHASES, RowProblem, error_percent_of, row_problems, success_of};

/// The particle count `error_percent` is a percentage of: a "full" cup, the pouring datasets'
/// last phase (the simulator's `FULL`).
pub const FULL_PARTICLES: usize = phasebench_datagen::sim::pouring::FULL;

/// Version of the result file format this build writes. 2 (issue #24): adds `weights_sha256`.
pub const RESULTS_FORMAT: &str = "2";
/// The formats this build reads: a format-1 file reads as format 2 with `weights_sha256` null.
pub const READ_FORMATS: [&str; 2] = ["1", RESULTS_FORMAT];
/// Parquet metadata key holding [`RESULTS_FORMAT`].
pub const FORMAT_KEY: &str = "phasebench.results_format";

/// Errors writing or reading result files, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// I/O, Arrow or Parquet failed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

pub(crate) fn file_err(path: &Path, e: impl std::fmt::Display) -> ResultsError {
    ResultsError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Who ran a benchmark, when and on what.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// phasebench's version.
    pub phasebench_version: String,
    /// The git commit it was built from.
    pub git_commit: String,
    /// When the run started, RFC 3339 UTC.
    pub date: String,
    /// CPU, cores, the convolution kernels and the renderer's adapter:
    /// `CPU; N cores; kernels K; renderer ADAPTER` (files written before the kernels were
    /// recorded lack `kernels K; `).
    pub hardware: String,
}

impl Provenance {
    /// Provenance now, on this machine, for a build at `git_commit` rendering on `adapter`; the
    /// kernels are what this process's convolutions run on
    /// (`phasebench_train::kernels::direct::describe`: an instruction set, or `gemm`), since
    /// two kernels round differently and a trial near a decision boundary can change with them.
    pub fn here(git_commit: &str, adapter: &str) -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| std::env::consts::ARCH.to_string());
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        Self {
            phasebench_version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: git_commit.to_string(),
            date: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            hardware: format!(
                "{cpu}; {cores} cores; kernels {}; renderer {adapter}",
                phasebench_train::kernels::direct::describe()
            ),
        }
    }
}

/// The renderer a `hardware` provenance names (everything after `renderer `, its last field),
/// or `None` (a file whose hardware is not in [`Provenance::here`]'s form).
pub fn hardware_renderer(hardware: &str) -> Option<&str> {
    hardware.split_once("renderer ").map(|(_, r)| r)
}

/// The convolution kernels a `hardware` provenance names (its `kernels K` field), or `None`
/// (files written before the kernels were recorded).
pub fn hardware_kernels(hardware: &str) -> Option<&str> {
    hardware
        .split("; ")
        .find_map(|part| part.strip_prefix("kernels "))
}

/// What every row of a run shares.
pub struct RunContext<'a> {
    /// The suite.
    pub suite: &'a Suite,
    /// What ran of it.
    pub selection: Selection,
    /// The embedder.
    pub embedder: &'a EmbedderInfo,
    /// Reference episode seeds, by index.
    pub reference_seeds: &'a [u64],
    /// Provenance.
    pub provenance: &'a Provenance,
}

/// The column format 2 added: the weights digest of a trained embedder.
const WEIGHTS_COLUMN: &str = "weights_sha256";

/// The schema of a result file.
pub fn schema() -> SchemaRef {
    let u32f = |n: &str| Field::new(n, DataType::UInt32, false);
    let u64f = |n: &str| Field::new(n, DataType::UInt64, false);
    let utf8 = |n: &str| Field::new(n, DataType::Utf8, false);
    let f64f = |n: &str| Field::new(n, DataType::Float64, false);
    let list = |n: &str, t: DataType| {
        Field::new(
            n,
            DataType::List(Arc::new(Field::new("item", t, true))),
            false,
        )
    };
    let mut metadata = std::collections::HashMap::new();
    metadata.insert(FORMAT_KEY.to_string(), RESULTS_FORMAT.to_string());
    Arc::new(Schema::new_with_metadata(
        vec![
            utf8("suite_id"),
            u32f("suite_version"),
            utf8("suite_sha256"),
            utf8("task"),
            Field::new("reduced", DataType::Boolean, false),
            u32f("tasks_per_goal"),
            u32f("shard_index"),
            u32f("num_shards"),
            u64f("trial"),
            u64f("world_seed"),
            u32f("reference_index"),
            u64f("reference_seed"),
            utf8("world_preset"),
            Field::new("camera_roll_deg", DataType::Float32, true),
            u32f("goal_phase"),
            u32f("goal_count"),
            u32f("initial_count"),
            u32f("final_count"),
            Field::new("error", DataType::Int32, false),
            Field::new("error_percent", DataType::Float64, true),
            Field::new("success", DataType::Boolean, false),
            u32f("steps"),
            list("actions", DataType::Utf8),
            list("nearest", DataType::UInt32),
            list("distance_to_goal", DataType::Float32),
            list("step_counts", DataType::UInt32),
            Field::new("path_length_m", DataType::Float32, false),
            u32f("planner_retries"),
            utf8("stop_reason"),
            Field::new("failure", DataType::Utf8, true),
            utf8("embedder"),
            utf8("embedder_kind"),
            u32f("embedder_dim"),
            Field::new("checkpoint_sha256", DataType::Utf8, true),
            Field::new(WEIGHTS_COLUMN, DataType::Utf8, true),
            Field::new("uses_ground_truth", DataType::Boolean, false),
            u32f("image_size"),
            u32f("step_cap"),
            utf8("phasebench_version"),
            utf8("git_commit"),
            utf8("date"),
            utf8("hardware"),
            f64f("trial_time_s"),
            f64f("setup_s"),
            f64f("act_s"),
            f64f("plan_s"),
            f64f("render_s"),
            f64f("embed_s"),
        ],
        metadata,
    ))
}

/// `final - goal` of a record.
pub fn error(r: &TrialRecord) -> i32 {
    i32::try_from(i64::from(r.final_count) - i64::from(r.spec.goal_count)).expect("small counts")
}

/// Whether a record is a success ([`success_of`] its error).
pub fn success(task: phasebench_dataset::Task, r: &TrialRecord) -> bool {
    success_of(task, error(r))
}

fn str_col<'a>(values: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(values))
}

/// The rows of `records` as one batch.
#[expect(
    clippy::too_many_lines,
    reason = "one column per line, in schema order: splitting it would hide the order"
)]
pub fn to_batch(
    records: &[TrialRecord],
    ctx: &RunContext<'_>,
) -> Result<RecordBatch, arrow::error::ArrowError> {
    let n = records.len();
    let s = &ctx.suite.spec;
    let task = s.task;
    let per_goal = ctx.selection.tasks_per_goal.unwrap_or(s.trials_per_goal);
    let repeat_str = |v: &str| str_col(std::iter::repeat_n(v, n));
    let repeat_u32 = |v: u32| -> ArrayRef { Arc::new(UInt32Array::from(vec![v; n])) };
    let u32s = |f: &dyn Fn(&TrialRecord) -> u32| -> ArrayRef {
        Arc::new(UInt32Array::from_iter_values(records.iter().map(f)))
    };
    let f64s = |f: &dyn Fn(&TrialRecord) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(records.iter().map(f)))
    };
    let mut actions = ListBuilder::new(StringBuilder::new());
    let mut nearest = ListBuilder::new(UInt32Builder::new());
    let mut distance = ListBuilder::new(Float32Builder::new());
    let mut counts = ListBuilder::new(UInt32Builder::new());
    for r in records {
        for step in &r.steps {
            actions.values().append_value(&step.action);
            nearest.values().append_value(u32::from(step.nearest));
            distance.values().append_value(step.distance_to_goal);
            counts.values().append_value(step.count);
        }
        actions.append(true);
        nearest.append(true);
        distance.append(true);
        counts.append(true);
    }
    let preset = match s.world_preset {
        phasebench_datagen::appearance::Preset::Train => "train",
        phasebench_datagen::appearance::Preset::Ood => "ood",
    };
    let kind = ctx.embedder.kind();
    let p = ctx.provenance;
    let columns: Vec<ArrayRef> = vec![
        repeat_str(&s.id),
        repeat_u32(s.version),
        repeat_str(&ctx.suite.sha256),
        repeat_str(task.as_str()),
        Arc::new(BooleanArray::from(vec![per_goal < s.trials_per_goal; n])),
        repeat_u32(per_goal),
        repeat_u32(ctx.selection.shard_index),
        repeat_u32(ctx.selection.num_shards),
        Arc::new(UInt64Array::from_iter_values(
            records.iter().map(|r| r.spec.index),
        )),
        Arc::new(UInt64Array::from_iter_values(
            records.iter().map(|r| r.spec.seed),
        )),
        u32s(&|r| u32::try_from(r.spec.reference).expect("few references")),
        Arc::new(UInt64Array::from_iter_values(
            records
                .iter()
                .map(|r| ctx.reference_seeds[r.spec.reference]),
        )),
        repeat_str(preset),
        Arc::new(Float32Array::from_iter(
            records.iter().map(|r| r.roll.map(f32::to_degrees)),
        )),
        u32s(&|r| u32::from(r.spec.goal_phase)),
        u32s(&|r| r.spec.goal_count),
        u32s(&|r| r.initial_count),
        u32s(&|r| r.final_count),
        Arc::new(Int32Array::from_iter_values(records.iter().map(error))),
        Arc::new(Float64Array::from_iter(
            records.iter().map(|r| error_percent_of(task, error(r))),
        )),
        Arc::new(BooleanArray::from_iter(
            records.iter().map(|r| Some(success(task, r))),
        )),
        u32s(&|r| u32::try_from(r.steps.len()).expect("capped")),
        Arc::new(actions.finish()),
        Arc::new(nearest.finish()),
        Arc::new(distance.finish()),
        Arc::new(counts.finish()),
        Arc::new(Float32Array::from_iter_values(
            records.iter().map(|r| r.path_length_m),
        )),
        u32s(&|r| r.planner_retries),
        str_col(records.iter().map(|r| r.stop.name())),
        Arc::new(StringArray::from_iter(
            records.iter().map(|r| r.failure.as_deref()),
        )),
        repeat_str(&ctx.embedder.name),
        repeat_str(&kind),
        repeat_u32(u32::try_from(ctx.embedder.dim).expect("embedding width")),
        Arc::new(StringArray::from(vec![
            ctx.embedder
                .checkpoint_sha256
                .as_deref();
            n
        ])),
        Arc::new(StringArray::from(vec![
            ctx.embedder
                .weights_sha256
                .as_deref();
            n
        ])),
        Arc::new(BooleanArray::from(vec![
            ctx.embedder
                .spec
                .uses_ground_truth();
            n
        ])),
        repeat_u32(s.image_size),
        repeat_u32(s.step_cap),
        repeat_str(&p.phasebench_version),
        repeat_str(&p.git_commit),
        repeat_str(&p.date),
        repeat_str(&p.hardware),
        f64s(&|r| {
            r.times.setup_s + r.times.act_s + r.times.plan_s + r.times.render_s + r.times.embed_s
        }),
        f64s(&|r| r.times.setup_s),
        f64s(&|r| r.times.act_s),
        f64s(&|r| r.times.plan_s),
        f64s(&|r| r.times.render_s),
        f64s(&|r| r.times.embed_s),
    ];
    RecordBatch::try_new(schema(), columns)
}

/// Writes `batch` to `path` (a temporary name, then renamed: a half-written file never looks
/// complete).
pub fn write(path: &Path, batch: &RecordBatch) -> Result<(), ResultsError> {
    let partial = phasebench_dataset::fsutil::partial_path(path);
    let file = File::create(&partial).map_err(|e| file_err(&partial, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid level"),
        ))
        .build();
    let mut writer =
        ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(|e| file_err(path, e))?;
    writer.write(batch).map_err(|e| file_err(path, e))?;
    writer.close().map_err(|e| file_err(path, e))?;
    std::fs::rename(&partial, path).map_err(|e| file_err(path, e))
}

/// Opens a result file's Parquet reader, refusing a file of another format version (or none):
/// the one check every reader of result files goes through ([`read`], and through it
/// [`read_trials`] and `leaderboard verify`).
/// Reads the footer only.
pub fn open(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, ResultsError> {
    let file = File::open(path).map_err(|e| file_err(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| file_err(path, e))?;
    // The format key travels in the Arrow schema's metadata (parquet's `ARROW:schema`).
    match builder.schema().metadata().get(FORMAT_KEY) {
        Some(v) if READ_FORMATS.contains(&v.as_str()) => Ok(builder),
        other => Err(file_err(
            path,
            format!(
                "not a phasebench result file of format {} ({FORMAT_KEY} is {other:?})",
                READ_FORMATS.join(" or ")
            ),
        )),
    }
}

/// Reads a result file back as one batch, checking its format version ([`open`]); a format-1
/// file comes back as format 2, with a null `weights_sha256` after `checkpoint_sha256`.
pub fn read(path: &Path) -> Result<RecordBatch, ResultsError> {
    let builder = open(path)?;
    let schema = builder.schema().clone();
    let reader = builder.build().map_err(|e| file_err(path, e))?;
    let batches: Vec<RecordBatch> = reader
        .collect::<Result<_, _>>()
        .map_err(|e| file_err(path, e))?;
    let batch = arrow::compute::concat_batches(&schema, &batches).map_err(|e| file_err(path, e))?;
    upgrade(batch).map_err(|e| file_err(path, e))
}

/// A format-1 batch as format 2 (the weights column inserted, null); others unchanged.
fn upgrade(batch: RecordBatch) -> Result<RecordBatch, arrow::error::ArrowError> {
    let schema = batch.schema();
    if schema.metadata().get(FORMAT_KEY).map(String::as_str) != Some("1")
        || schema.index_of(WEIGHTS_COLUMN).is_ok()
    {
        return Ok(batch);
    }
    // Where format 2 has it; a file without `checkpoint_sha256` is reported by the schema check.
    let at = schema
        .index_of("checkpoint_sha256")
        .map_or(schema.fields().len(), |i| i + 1);
    let mut fields: Vec<arrow::datatypes::FieldRef> = schema.fields().iter().cloned().collect();
    fields.insert(
        at,
        Arc::new(Field::new(WEIGHTS_COLUMN, DataType::Utf8, true)),
    );
    let mut columns = batch.columns().to_vec();
    columns.insert(
        at,
        Arc::new(StringArray::new_null(batch.num_rows())) as ArrayRef,
    );
    let mut metadata = schema.metadata().clone();
    metadata.insert(FORMAT_KEY.to_string(), RESULTS_FORMAT.to_string());
    RecordBatch::try_new(
        Arc::new(Schema::new_with_metadata(fields, metadata)),
        columns,
    )
}

/// What is wrong with a batch's columns against [`schema`]: a column missing or of another
/// type. Types compare as Parquet means them, not as one writer spells them (issue #24): a
/// list's child field may have any name (arrow-rs writes `item`, pyarrow and other
/// Parquet-compliant writers `element`) and any nullability; a column the format declares
/// non-nullable may be written nullable (pyarrow's default) as long as it holds no null. The
/// one schema rule of every reader ([`read_trials`], `phasebench leaderboard verify`).
pub fn schema_problems(batch: &RecordBatch) -> Vec<String> {
    let schema = batch.schema();
    let nullable = |f: &Field| if f.is_nullable() { " (nullable)" } else { "" };
    self::schema()
        .fields()
        .iter()
        .filter_map(|f| {
            let Ok(i) = schema.index_of(f.name()) else {
                return Some(format!("column {} is missing", f.name()));
            };
            let g = schema.field(i);
            if !same_type(g.data_type(), f.data_type()) {
                return Some(format!(
                    "column {}: {:?}{} where format {RESULTS_FORMAT} has {:?}{}",
                    f.name(),
                    g.data_type(),
                    nullable(g),
                    f.data_type(),
                    nullable(f)
                ));
            }
            let nulls = batch.column(i).null_count();
            (!f.is_nullable() && nulls > 0).then(|| {
                format!(
                    "column {}: {nulls} null(s) where format {RESULTS_FORMAT} allows none",
                    f.name()
                )
            })
        })
        .collect()
}

/// Whether two column types are the same data: equal, or lists of the same item type whatever
/// their child fields' names and nullability.
fn same_type(a: &DataType, b: &DataType) -> bool {
    match (a, b) {
        (DataType::List(x), DataType::List(y)) => same_type(x.data_type(), y.data_type()),
        _ => a == b,
    }
}

/// One closed-loop trial as the leaderboard and the site read it: the columns that rank, plot
/// and trace it (the others are for `leaderboard verify` and for provenance).
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    /// Suite id.
    pub suite_id: String,
    /// Suite version.
    pub suite_version: u32,
    /// SHA-256 of the suite's spec file.
    pub suite_sha256: String,
    /// Task (`counting`, `pouring`).
    pub task: String,
    /// Whether the run was reduced (`--tasks-per-goal`).
    pub reduced: bool,
    /// Trials per goal that ran.
    pub tasks_per_goal: u32,
    /// Trial index in the full suite.
    pub trial: u64,
    /// Goal phase (the bootstrap's stratum).
    pub goal_phase: u32,
    /// The count the goal phase stands for.
    pub goal_count: u32,
    /// `final - goal`.
    pub error: i32,
    /// Pouring: the error in % of full.
    pub error_percent: Option<f64>,
    /// Success as the suite defines it.
    pub success: bool,
    /// Embedder spec as given to `eval`.
    pub embedder: String,
    /// Its kind.
    pub embedder_kind: String,
    /// Checkpoint SHA-256 of a trained embedder.
    pub checkpoint_sha256: Option<String>,
    /// Weights digest of a trained embedder (format 2; `None` in format-1 files).
    pub weights_sha256: Option<String>,
    /// Per policy step: the embedding distance to the goal frame.
    pub distance_to_goal: Vec<f32>,
    /// The file it came from.
    pub source: String,
}

/// Reads the trials of a result file: its format version ([`open`]), every column of the
/// format with its type ([`schema_problems`]), every row consistent with its own record
/// ([`row_problems`]), then the rows, in file order.
pub fn read_trials(path: &Path) -> Result<Vec<TrialRow>, ResultsError> {
    let batch = read(path)?;
    let problems = schema_problems(&batch);
    if !problems.is_empty() {
        return Err(file_err(
            path,
            format!(
                "not a phasebench result file of format {RESULTS_FORMAT}: {}",
                problems.join("; ")
            ),
        ));
    }
    let contradictions = row_problems(&batch);
    if !contradictions.is_empty() {
        let shown: Vec<String> = contradictions
            .iter()
            .take(5)
            .map(ToString::to_string)
            .collect();
        return Err(file_err(
            path,
            format!(
                "{} contradiction(s) between trials' outcomes and their own records (`phasebench leaderboard verify` lists every one): {}{}",
                contradictions.len(),
                shown.join("; "),
                if contradictions.len() > 5 {
                    "; ..."
                } else {
                    ""
                }
            ),
        ));
    }
    // The schema check makes every downcast below the type it names.
    let col = |name: &str| {
        batch
            .column_by_name(name)
            .expect("checked by schema_problems")
    };
    let text = |name: &str| col(name).as_string::<i32>().clone();
    let (suite_id, suite_sha256, task, embedder, kind, ckpt) = (
        text("suite_id"),
        text("suite_sha256"),
        text("task"),
        text("embedder"),
        text("embedder_kind"),
        text("checkpoint_sha256"),
    );
    let weights = text(WEIGHTS_COLUMN);
    let u32s = |name: &str| col(name).as_primitive::<UInt32Type>().clone();
    let (version, tasks_per_goal, goal_phase, goal_count) = (
        u32s("suite_version"),
        u32s("tasks_per_goal"),
        u32s("goal_phase"),
        u32s("goal_count"),
    );
    let trial = col("trial").as_primitive::<UInt64Type>().clone();
    let error = col("error").as_primitive::<Int32Type>().clone();
    let percent = col("error_percent").as_primitive::<Float64Type>().clone();
    let (reduced, success) = (
        col("reduced").as_boolean().clone(),
        col("success").as_boolean().clone(),
    );
    let distance = col("distance_to_goal").as_list::<i32>().clone();
    let source = path.display().to_string();
    Ok((0..batch.num_rows())
        .map(|i| TrialRow {
            suite_id: suite_id.value(i).to_string(),
            suite_version: version.value(i),
            suite_sha256: suite_sha256.value(i).to_string(),
            task: task.value(i).to_string(),
            reduced: reduced.value(i),
            tasks_per_goal: tasks_per_goal.value(i),
            trial: trial.value(i),
            goal_phase: goal_phase.value(i),
            goal_count: goal_count.value(i),
            error: error.value(i),
            error_percent: percent.is_valid(i).then(|| percent.value(i)),
            success: success.value(i),
            embedder: embedder.value(i).to_string(),
            embedder_kind: kind.value(i).to_string(),
            checkpoint_sha256: ckpt.is_valid(i).then(|| ckpt.value(i).to_string()),
            weights_sha256: weights.is_valid(i).then(|| weights.value(i).to_string()),
            distance_to_goal: distance
                .value(i)
                .as_primitive::<Float32Type>()
                .values()
                .to_vec(),
            source: source.clone(),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{Array, ArrayRef, AsArray, ListArray, RecordBatch};
    use arrow::datatypes::{DataType, Field, Schema};

    use super::*;

    #[test]
    fn provenance_names_the_kernels_before_the_renderer() {
        let p = Provenance::here("abc", "llvmpipe via Gl");
        let kernels = phasebench_train::kernels::direct::describe();
        assert!(
            p.hardware
                .ends_with(&format!("; kernels {kernels}; renderer llvmpipe via Gl")),
            "{}",
            p.hardware
        );
    }

    /// The committed counting-v3 pixels file as pyarrow writes it by default: every column
    /// nullable, lists' children named `element`.
    fn as_pyarrow_writes(batch: &RecordBatch) -> RecordBatch {
        let mut fields = Vec::new();
        let mut columns: Vec<ArrayRef> = Vec::new();
        for (f, c) in batch.schema().fields().iter().zip(batch.columns()) {
            if let DataType::List(item) = f.data_type() {
                let child = Arc::new(Field::new("element", item.data_type().clone(), true));
                let list = c.as_list::<i32>();
                columns.push(Arc::new(ListArray::new(
                    child.clone(),
                    list.offsets().clone(),
                    list.values().clone(),
                    list.nulls().cloned(),
                )));
                fields.push(Field::new(f.name(), DataType::List(child), true));
            } else {
                columns.push(c.clone());
                fields.push(Field::new(f.name(), f.data_type().clone(), true));
            }
        }
        let schema = Schema::new_with_metadata(fields, batch.schema().metadata().clone());
        RecordBatch::try_new(Arc::new(schema), columns).unwrap()
    }

    #[test]
    fn compliant_list_names_and_nullable_columns_read_and_nulls_are_named() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results/counting-v3-pixels/results.parquet");
        let batch = read(&path).unwrap();
        let theirs = as_pyarrow_writes(&batch);
        assert_eq!(schema_problems(&theirs), Vec::<String>::new());
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("pyarrow-style.parquet");
        write(&out, &theirs).unwrap();
        assert_eq!(
            read_trials(&out).unwrap(),
            read_trials(&path)
                .unwrap()
                .into_iter()
                .map(|mut r| {
                    r.source = out.display().to_string();
                    r
                })
                .collect::<Vec<_>>()
        );
        // A null where the format allows none is named.
        let i = theirs.schema().index_of("final_count").unwrap();
        let mut columns = theirs.columns().to_vec();
        let mut values: Vec<Option<u32>> = columns[i].as_primitive::<UInt32Type>().iter().collect();
        values[5] = None;
        columns[i] = Arc::new(UInt32Array::from(values));
        let holed = RecordBatch::try_new(theirs.schema(), columns).unwrap();
        assert_eq!(
            schema_problems(&holed),
            vec![format!(
                "column final_count: 1 null(s) where format {RESULTS_FORMAT} allows none"
            )]
        );
        // Another item type is still another type.
        let mut fields: Vec<Field> = theirs
            .schema()
            .fields()
            .iter()
            .map(|f| f.as_ref().clone())
            .collect();
        let j = theirs.schema().index_of("nearest").unwrap();
        fields[j] = Field::new(
            "nearest",
            DataType::List(Arc::new(Field::new("element", DataType::Int64, true))),
            true,
        );
        assert!(!same_type(
            fields[j].data_type(),
            schema().field(j).data_type()
        ));
    }

    #[test]
    fn a_format_1_file_reads_as_format_2_and_a_future_one_is_refused() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results/counting-v3-pixels/results.parquet");
        assert_eq!(
            open(&path).unwrap().schema().metadata()[FORMAT_KEY],
            "1",
            "committed before format 2"
        );
        let batch = read(&path).unwrap();
        assert_eq!(batch.schema().metadata()[FORMAT_KEY], RESULTS_FORMAT);
        assert_eq!(schema_problems(&batch), Vec::<String>::new());
        let w = batch.schema().index_of(WEIGHTS_COLUMN).unwrap();
        assert_eq!(batch.schema().field(w - 1).name(), "checkpoint_sha256");
        assert_eq!(batch.column(w).null_count(), batch.num_rows());
        assert!(
            read_trials(&path)
                .unwrap()
                .iter()
                .all(|r| r.weights_sha256.is_none())
        );
        // Written again it is a format-2 file with the same rows.
        let dir = tempfile::tempdir().unwrap();
        let again = dir.path().join("again.parquet");
        write(&again, &batch).unwrap();
        assert_eq!(
            open(&again).unwrap().schema().metadata()[FORMAT_KEY],
            RESULTS_FORMAT
        );
        assert_eq!(read(&again).unwrap(), batch);
        // A format from the future is refused by its number.
        let mut metadata = batch.schema().metadata().clone();
        metadata.insert(FORMAT_KEY.into(), "9".into());
        let future = RecordBatch::try_new(
            Arc::new(Schema::new_with_metadata(
                batch.schema().fields().clone(),
                metadata,
            )),
            batch.columns().to_vec(),
        )
        .unwrap();
        let path9 = dir.path().join("future.parquet");
        write(&path9, &future).unwrap();
        let e = read(&path9).unwrap_err().to_string();
        assert!(e.contains("future.parquet") && e.contains("\"9\""), "{e}");
    }
}
