//! The tables of a LeRobot v3.0 export: the data files (their Arrow schema with Hugging Face
//! `datasets`' metadata, one record batch per episode, files rolled by size and chunk), the
//! episodes table and the tasks table (with pandas' metadata, as LeRobot's writer leaves it).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BinaryBuilder, Float32Array, Float64Array, Int64Array, ListBuilder, RecordBatch,
    StringArray, StringBuilder, StructArray,
};
use arrow::datatypes::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde::Serialize;

use super::super::{
    CHUNKS_SIZE, CODEBASE_VERSION, COUNT_FEATURE, DATA_FILE_SIZE_MB, DATA_PATH, EPISODES_DIR,
    PHASE_FEATURE, TASKS_PATH, fill_template,
};
use crate::error::{DatasetError, Result};
use crate::frame::FrameRow;
use crate::fsutil;

/// The `huggingface` schema metadata of a data file: which columns Hugging Face `datasets`
/// decodes as images, and the others' value types.
#[derive(Debug, Serialize)]
struct HfMetadata {
    info: HfInfo,
}

#[derive(Debug, Serialize)]
struct HfInfo {
    features: BTreeMap<String, HfFeature>,
}

#[derive(Debug, Serialize)]
#[serde(tag = "_type")]
enum HfFeature {
    Image,
    Value { dtype: &'static str },
}

/// The data files' Arrow schema: the cameras, then phase, count and LeRobot's own columns;
/// schema metadata tells Hugging Face `datasets` which columns are images.
pub(super) fn data_schema(cameras: &[String]) -> Arc<Schema> {
    let mut fields: Vec<Field> = cameras
        .iter()
        .map(|k| Field::new(k, DataType::Struct(image_fields()), true))
        .collect();
    let mut hf = BTreeMap::new();
    for k in cameras {
        hf.insert(k.clone(), HfFeature::Image);
    }
    for (name, dtype) in [
        (PHASE_FEATURE, DataType::Int64),
        (COUNT_FEATURE, DataType::Int64),
        ("timestamp", DataType::Float32),
        ("frame_index", DataType::Int64),
        ("episode_index", DataType::Int64),
        ("index", DataType::Int64),
        ("task_index", DataType::Int64),
    ] {
        let value = if dtype == DataType::Float32 {
            "float32"
        } else {
            "int64"
        };
        hf.insert(name.to_string(), HfFeature::Value { dtype: value });
        fields.push(Field::new(name, dtype, false));
    }
    let meta = serde_json::to_string(&HfMetadata {
        info: HfInfo { features: hf },
    })
    .expect("plain data serializes");
    Arc::new(Schema::new(fields).with_metadata([("huggingface".to_string(), meta)].into()))
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn writer_props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid zstd level"),
        ))
        .set_created_by(format!(
            "phasebench {} (LeRobot {CODEBASE_VERSION} export, parquet-rs)",
            env!("CARGO_PKG_VERSION")
        ))
        .build()
}

/// One open data file.
pub(super) struct DataFile {
    pub(super) path: PathBuf,
    writer: ArrowWriter<File>,
    bytes: u64,
    pub(super) chunk: u64,
    pub(super) file: u64,
}

impl DataFile {
    /// Appends one episode's batch of `bytes` image bytes.
    pub(super) fn write(&mut self, batch: &RecordBatch, bytes: u64) -> Result<()> {
        self.writer
            .write(batch)
            .and_then(|()| self.writer.flush())
            .map_err(|e| DatasetError::parquet(&self.path, e))?;
        self.bytes += bytes;
        Ok(())
    }
}

/// The data files of an export, `data/chunk-CCC/file-FFF.parquet`: a file is closed once the
/// next episode would take it past [`DATA_FILE_SIZE_MB`] (an episode is never split), and a
/// chunk holds [`CHUNKS_SIZE`] files, as LeRobot's writer rolls them.
pub(super) struct DataFiles {
    stage: PathBuf,
    schema: Arc<Schema>,
    current: Option<DataFile>,
    next: (u64, u64),
    /// Files opened so far.
    pub(super) opened: u64,
}

impl DataFiles {
    /// No file open yet; files go under `stage` with `schema`.
    pub(super) fn new(stage: &Path, schema: Arc<Schema>) -> Self {
        Self {
            stage: stage.to_path_buf(),
            schema,
            current: None,
            next: (0, 0),
            opened: 0,
        }
    }

    /// Whether an episode of `bytes` more starts a new file, given what the open one holds.
    fn rolls(held: Option<u64>, bytes: u64) -> bool {
        held.is_none_or(|held| held > 0 && held + bytes > DATA_FILE_SIZE_MB << 20)
    }

    /// The (chunk, file) after `(chunk, file)`.
    fn after((chunk, file): (u64, u64)) -> (u64, u64) {
        if file + 1 == CHUNKS_SIZE {
            (chunk + 1, 0)
        } else {
            (chunk, file + 1)
        }
    }

    /// The file the next episode, of `bytes` image bytes, goes into.
    pub(super) fn for_episode(&mut self, bytes: u64) -> Result<&mut DataFile> {
        if Self::rolls(self.current.as_ref().map(|f| f.bytes), bytes) {
            if let Some(f) = self.current.take() {
                close(f)?;
            }
            let (chunk, file) = self.next;
            let rel = fill_template(DATA_PATH, chunk, file, "")?;
            let path = self.stage.join(&rel);
            fsutil::create_dir_all(path.parent().expect("a file in a chunk directory"))?;
            let handle = File::create(&path).map_err(|e| DatasetError::io(&path, e))?;
            let writer = ArrowWriter::try_new(handle, self.schema.clone(), Some(writer_props()))
                .map_err(|e| DatasetError::parquet(&path, e))?;
            self.current = Some(DataFile {
                path,
                writer,
                bytes: 0,
                chunk,
                file,
            });
            self.opened += 1;
            self.next = Self::after(self.next);
        }
        Ok(self.current.as_mut().expect("opened above"))
    }

    /// Closes the open file.
    pub(super) fn finish(mut self) -> Result<()> {
        self.current.take().map_or(Ok(()), close)
    }
}

/// One row of the episodes table.
pub(super) struct EpisodeRow {
    pub(super) index: i64,
    pub(super) length: i64,
    pub(super) from: i64,
    pub(super) chunk: u64,
    pub(super) file: u64,
    pub(super) phasebench_id: u64,
    pub(super) split: String,
}

fn close(f: DataFile) -> Result<()> {
    f.writer
        .close()
        .map(|_| ())
        .map_err(|e| DatasetError::parquet(&f.path, e))
}

/// The record batch of one episode: `rows` sorted by (phase, view), `views` per phase.
pub(super) fn episode_batch(
    schema: &Arc<Schema>,
    rows: &[FrameRow],
    views: usize,
    image_views: usize,
    episode_index: i64,
    first_index: i64,
    fps: u32,
) -> std::result::Result<RecordBatch, arrow::error::ArrowError> {
    let phases: Vec<&FrameRow> = rows.iter().step_by(views).collect();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for view in 0..image_views {
        let mut bytes = BinaryBuilder::new();
        for phase in 0..phases.len() {
            bytes.append_value(&rows[phase * views + view].png);
        }
        let paths = StringArray::new_null(phases.len());
        columns.push(Arc::new(StructArray::new(
            image_fields(),
            vec![Arc::new(bytes.finish()), Arc::new(paths)],
            None,
        )));
    }
    let int = |f: &dyn Fn(usize, &FrameRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            phases.iter().enumerate().map(|(i, r)| f(i, r)),
        ))
    };
    columns.push(int(&|_, r| i64::from(r.phase)));
    columns.push(int(&|_, r| i64::from(r.count)));
    columns.push(Arc::new(Float32Array::from_iter_values(
        #[expect(clippy::cast_precision_loss, reason = "phases far below 2^24")]
        phases.iter().map(|r| f32::from(r.phase) / fps as f32),
    )));
    columns.push(int(&|_, r| i64::from(r.phase)));
    columns.push(int(&|_, _| episode_index));
    #[expect(clippy::cast_possible_wrap, reason = "phase counts far below 2^63")]
    columns.push(int(&|i, _| first_index + i as i64));
    columns.push(int(&|_, _| 0));
    RecordBatch::try_new(schema.clone(), columns)
}

/// `meta/episodes/chunk-000/file-000.parquet`; with video cameras each episode's time range in
/// their one file.
pub(super) fn write_episodes(
    stage: &Path,
    episodes: &[EpisodeRow],
    task: &str,
    video_keys: &[String],
    fps: u32,
) -> Result<()> {
    let path = stage.join(format!("{EPISODES_DIR}/chunk-000/file-000.parquet"));
    fsutil::create_dir_all(path.parent().expect("in a chunk directory"))?;
    let int = |f: &dyn Fn(&EpisodeRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(episodes.iter().map(f)))
    };
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for _ in episodes {
        tasks.values().append_value(task);
        tasks.append(true);
    }
    let to_i64 = |v: u64| i64::try_from(v).expect("ids and indices fit i64");
    let mut columns: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", int(&|e| e.index)),
        ("tasks", Arc::new(tasks.finish())),
        ("length", int(&|e| e.length)),
        ("data/chunk_index", int(&|e| to_i64(e.chunk))),
        ("data/file_index", int(&|e| to_i64(e.file))),
        ("dataset_from_index", int(&|e| e.from)),
        ("dataset_to_index", int(&|e| e.from + e.length)),
        ("meta/episodes/chunk_index", int(&|_| 0)),
        ("meta/episodes/file_index", int(&|_| 0)),
        ("phasebench/episode_id", int(&|e| to_i64(e.phasebench_id))),
        (
            "phasebench/split",
            Arc::new(StringArray::from_iter_values(
                episodes.iter().map(|e| e.split.as_str()),
            )),
        ),
    ];
    let names: Vec<[String; 4]> = video_keys
        .iter()
        .map(|k| {
            [
                "chunk_index",
                "file_index",
                "from_timestamp",
                "to_timestamp",
            ]
            .map(|f| format!("videos/{k}/{f}"))
        })
        .collect();
    #[expect(clippy::cast_precision_loss, reason = "frame indices far below 2^52")]
    let seconds = |frame: i64| frame as f64 / f64::from(fps);
    for [chunk, file, from, to] in &names {
        columns.push((chunk, int(&|_| 0)));
        columns.push((file, int(&|_| 0)));
        columns.push((
            from,
            Arc::new(Float64Array::from_iter_values(
                episodes.iter().map(|e| seconds(e.from)),
            )),
        ));
        columns.push((
            to,
            Arc::new(Float64Array::from_iter_values(
                episodes.iter().map(|e| seconds(e.from + e.length)),
            )),
        ));
    }
    write_table(&path, columns, None)
}

/// `meta/tasks.parquet`: one task, with pandas metadata that makes `task` the index as LeRobot
/// reads it (`pd.read_parquet(...).loc[task]`).
pub(super) fn write_tasks(stage: &Path, task: &str) -> Result<()> {
    let pandas = serde_json::to_string(&PandasMetadata::task_index(env!("CARGO_PKG_VERSION")))
        .expect("plain data serializes");
    write_table(
        &stage.join(TASKS_PATH),
        vec![
            (
                "task_index",
                Arc::new(Int64Array::from(vec![0i64])) as ArrayRef,
            ),
            ("task", Arc::new(StringArray::from(vec![task]))),
        ],
        Some(("pandas", pandas)),
    )
}

/// The `pandas` schema metadata pyarrow writes for a frame indexed by its `task` column.
#[derive(Debug, Serialize)]
struct PandasMetadata {
    index_columns: [&'static str; 1],
    column_indexes: [PandasColumn; 1],
    columns: [PandasColumn; 2],
    creator: PandasCreator,
    pandas_version: &'static str,
}

#[derive(Debug, Serialize)]
struct PandasColumn {
    name: Option<&'static str>,
    field_name: Option<&'static str>,
    pandas_type: &'static str,
    numpy_type: &'static str,
    metadata: Option<BTreeMap<&'static str, &'static str>>,
}

#[derive(Debug, Serialize)]
struct PandasCreator {
    library: &'static str,
    version: &'static str,
}

impl PandasMetadata {
    /// `task_index` (int64) and `task` (string, the index).
    fn task_index(version: &'static str) -> Self {
        let column = |name, pandas_type, numpy_type| PandasColumn {
            name: Some(name),
            field_name: Some(name),
            pandas_type,
            numpy_type,
            metadata: None,
        };
        Self {
            index_columns: ["task"],
            column_indexes: [PandasColumn {
                name: None,
                field_name: None,
                pandas_type: "unicode",
                numpy_type: "object",
                metadata: Some([("encoding", "UTF-8")].into()),
            }],
            columns: [
                column("task_index", "int64", "int64"),
                column("task", "unicode", "object"),
            ],
            creator: PandasCreator {
                library: "phasebench",
                version,
            },
            pandas_version: "2.2.3",
        }
    }
}

fn write_table(
    path: &Path,
    columns: Vec<(&str, ArrayRef)>,
    metadata: Option<(&str, String)>,
) -> Result<()> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, a)| Field::new(*name, a.data_type().clone(), false))
        .collect();
    let mut schema = Schema::new(fields);
    if let Some((k, v)) = metadata {
        schema = schema.with_metadata([(k.to_string(), v)].into());
    }
    let batch = RecordBatch::try_new(
        Arc::new(schema),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .map_err(|e| DatasetError::parquet(path, e))?;
    let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(writer_props()))
        .map_err(|e| DatasetError::parquet(path, e))?;
    writer
        .write(&batch)
        .and_then(|()| writer.close().map(|_| ()))
        .map_err(|e| DatasetError::parquet(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_roll_by_size_and_chunks_by_count_as_lerobot_rolls_them() {
        let limit = DATA_FILE_SIZE_MB << 20;
        assert!(DataFiles::rolls(None, 1), "the first episode opens a file");
        assert!(
            !DataFiles::rolls(Some(0), limit * 2),
            "an empty file takes any episode"
        );
        assert!(!DataFiles::rolls(Some(limit - 10), 10));
        assert!(DataFiles::rolls(Some(limit - 10), 11));
        assert_eq!(DataFiles::after((0, 0)), (0, 1));
        assert_eq!(DataFiles::after((0, CHUNKS_SIZE - 1)), (1, 0));
    }

    #[test]
    fn the_data_schema_names_cameras_as_images_for_hugging_face() {
        let schema = data_schema(&["observation.images.side_0".to_string()]);
        let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(
            names,
            [
                "observation.images.side_0",
                PHASE_FEATURE,
                COUNT_FEATURE,
                "timestamp",
                "frame_index",
                "episode_index",
                "index",
                "task_index"
            ]
        );
        let hf: serde_json::Value =
            serde_json::from_str(&schema.metadata()["huggingface"]).unwrap();
        let features = &hf["info"]["features"];
        assert_eq!(features["observation.images.side_0"]["_type"], "Image");
        assert_eq!(features["timestamp"]["dtype"], "float32");
        assert_eq!(features["index"]["dtype"], "int64");
    }
}
