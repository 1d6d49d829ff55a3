//! Parquet shards: encoding rows into record batches, one row group per episode, and back
//! (any row grouping reads: [`ShardReader`]).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, AsArray, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array,
    RecordBatch, StringArray, StructArray, UInt16Array, UInt32Array, UInt64Array,
};
use arrow::datatypes::{ArrowPrimitiveType, Float32Type, UInt16Type, UInt32Type, UInt64Type};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;

use crate::error::{DatasetError, Result};
use crate::frame::{Camera, FrameRow};
use crate::info::FORMAT_VERSION;
use crate::schema::{self, frame_schema};

/// Writes the rows of whole episodes to one Parquet file, one row group per episode, zstd.
pub struct ShardWriter {
    path: PathBuf,
    writer: ArrowWriter<File>,
    rows: usize,
    episodes: usize,
}

impl ShardWriter {
    /// Creates (truncating) `path`. The caller gives it a temporary name and renames it when done.
    pub fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(
                ZstdLevel::try_new(3).expect("valid zstd level"),
            ))
            .set_max_row_group_row_count(Some(1 << 20))
            .set_created_by(format!(
                "phasebench-dataset format {FORMAT_VERSION} (parquet-rs)"
            ))
            .build();
        let writer = ArrowWriter::try_new(file, frame_schema(), Some(props))
            .map_err(|e| DatasetError::parquet(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            rows: 0,
            episodes: 0,
        })
    }

    /// Appends one episode's rows as its own row group.
    pub fn write_episode(&mut self, rows: &[FrameRow]) -> Result<()> {
        let batch = rows_to_batch(rows).map_err(|e| DatasetError::parquet(&self.path, e))?;
        self.writer
            .write(&batch)
            .and_then(|()| self.writer.flush())
            .map_err(|e| DatasetError::parquet(&self.path, e))?;
        self.rows += rows.len();
        self.episodes += 1;
        Ok(())
    }

    /// Bytes written so far (closed row groups).
    pub fn bytes_written(&self) -> usize {
        self.writer.bytes_written()
    }

    /// Episodes written so far.
    pub fn episodes(&self) -> usize {
        self.episodes
    }

    /// Writes the footer, syncs and closes the file.
    pub fn finish(self) -> Result<PathBuf> {
        let file = self
            .writer
            .into_inner()
            .map_err(|e| DatasetError::parquet(&self.path, e))?;
        file.sync_all()
            .map_err(|e| DatasetError::io(&self.path, e))?;
        Ok(self.path)
    }
}

/// Builds a record batch of [`frame_schema`] from rows.
pub(crate) fn rows_to_batch(
    rows: &[FrameRow],
) -> std::result::Result<RecordBatch, arrow::error::ArrowError> {
    let n = rows.len();
    let col = |f: &dyn Fn(&FrameRow) -> u64| UInt64Array::from_iter_values(rows.iter().map(f));
    let u16col = |f: &dyn Fn(&FrameRow) -> u16| UInt16Array::from_iter_values(rows.iter().map(f));
    let u32col = |f: &dyn Fn(&FrameRow) -> u32| UInt32Array::from_iter_values(rows.iter().map(f));
    let strcol = |f: &dyn Fn(&FrameRow) -> &str| StringArray::from_iter_values(rows.iter().map(f));
    let image = StructArray::try_new(
        schema::image_fields(),
        vec![
            Arc::new(BinaryArray::from_iter_values(
                rows.iter().map(|r| r.png.as_slice()),
            )) as ArrayRef,
            Arc::new(StringArray::new_null(n)),
        ],
        None,
    )?;
    let list = |len: usize, f: &dyn Fn(&FrameRow) -> &[f32]| {
        let values = Float32Array::from_iter_values(rows.iter().flat_map(|r| f(r).iter().copied()));
        FixedSizeListArray::try_new(
            schema::list_item(),
            i32::try_from(len).expect("small list"),
            Arc::new(values),
            None,
        )
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(col(&|r| r.episode_id)),
        Arc::new(strcol(&|r| &r.split)),
        Arc::new(strcol(&|r| &r.task)),
        Arc::new(u16col(&|r| r.view)),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.is_robot_view).collect::<Vec<_>>(),
        )),
        Arc::new(u16col(&|r| r.phase)),
        Arc::new(u16col(&|r| r.num_phases)),
        Arc::new(image),
        Arc::new(u32col(&|r| r.width)),
        Arc::new(u32col(&|r| r.height)),
        Arc::new(u32col(&|r| r.count)),
        Arc::new(list(16, &|r| &r.camera.world_from_camera)?),
        Arc::new(list(9, &|r| &r.camera.intrinsics)?),
        Arc::new(strcol(&|r| &r.randomization)),
        Arc::new(col(&|r| r.seed)),
    ];
    RecordBatch::try_new(frame_schema(), columns)
}

/// The schema declares every field nullable (for Hugging Face); the format allows no nulls.
fn check_no_nulls(batch: &RecordBatch) -> std::result::Result<(), String> {
    for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
        let nulls = match column.as_struct_opt() {
            Some(image) => {
                image
                    .column_by_name(schema::IMAGE_BYTES)
                    .map_or(0, |c| c.null_count())
                    + image.null_count()
            }
            None => column.null_count(),
        };
        if nulls > 0 {
            return Err(format!(
                "column {:?} has {nulls} null value(s); format v1 allows none",
                field.name()
            ));
        }
    }
    Ok(())
}

/// The values of the primitive column `name` (of Arrow type `T`, named `kind` in errors).
fn primitives<T: ArrowPrimitiveType>(
    batch: &RecordBatch,
    name: &str,
    kind: &str,
) -> std::result::Result<Vec<T::Native>, String> {
    let c = batch
        .column_by_name(name)
        .ok_or_else(|| format!("missing column {name:?}"))?;
    let a = c
        .as_primitive_opt::<T>()
        .ok_or_else(|| format!("column {name:?} is not {kind}"))?;
    Ok(a.values().to_vec())
}

/// Converts a record batch (of a compatible schema) back into rows.
pub(crate) fn batch_to_rows(batch: &RecordBatch) -> std::result::Result<Vec<FrameRow>, String> {
    check_no_nulls(batch)?;
    let column = |name: &str| {
        batch
            .column_by_name(name)
            .ok_or_else(|| format!("missing column {name:?}"))
    };
    let u64s = |name: &str| primitives::<UInt64Type>(batch, name, "u64");
    let u32s = |name: &str| primitives::<UInt32Type>(batch, name, "u32");
    let u16s = |name: &str| primitives::<UInt16Type>(batch, name, "u16");
    let strings = |name: &str| -> std::result::Result<Vec<String>, String> {
        let c = column(name)?;
        let a = c
            .as_string_opt::<i32>()
            .ok_or_else(|| format!("column {name:?} is not utf8"))?;
        Ok(a.iter()
            .map(|s| s.unwrap_or_default().to_string())
            .collect())
    };
    let lists = |name: &str, len: usize| -> std::result::Result<Vec<f32>, String> {
        let c = column(name)?;
        let a = c
            .as_fixed_size_list_opt()
            .filter(|a| usize::try_from(a.value_length()) == Ok(len))
            .ok_or_else(|| format!("column {name:?} is not a list of {len} f32"))?;
        let values = a
            .values()
            .as_primitive_opt::<Float32Type>()
            .ok_or_else(|| format!("column {name:?} is not a list of {len} f32"))?;
        let start = a.offset() * len;
        Ok(values.values()[start..start + a.len() * len].to_vec())
    };
    let episode_id = u64s(schema::COL_EPISODE_ID)?;
    let split = strings(schema::COL_SPLIT)?;
    let task = strings(schema::COL_TASK)?;
    let view = u16s(schema::COL_VIEW)?;
    let is_robot_view = column(schema::COL_IS_ROBOT_VIEW)?
        .as_boolean_opt()
        .ok_or("column \"is_robot_view\" is not bool")?
        .clone();
    let phase = u16s(schema::COL_PHASE)?;
    let num_phases = u16s(schema::COL_NUM_PHASES)?;
    let image = column(schema::COL_IMAGE)?
        .as_struct_opt()
        .ok_or("column \"image\" is not a struct")?
        .clone();
    let image_bytes = image
        .column_by_name(schema::IMAGE_BYTES)
        .and_then(|c| c.as_binary_opt::<i32>().cloned())
        .ok_or("column \"image\" has no binary field \"bytes\"")?;
    let width = u32s(schema::COL_WIDTH)?;
    let height = u32s(schema::COL_HEIGHT)?;
    let count = u32s(schema::COL_COUNT)?;
    let extrinsics = lists(schema::COL_EXTRINSICS, 16)?;
    let intrinsics = lists(schema::COL_INTRINSICS, 9)?;
    let randomization = strings(schema::COL_RANDOMIZATION)?;
    let seed = u64s(schema::COL_SEED)?;

    let mut rows = Vec::with_capacity(batch.num_rows());
    for i in 0..batch.num_rows() {
        if image_bytes.is_null(i) {
            return Err(format!("row {i}: image bytes are null"));
        }
        let mut world_from_camera = [0.0; 16];
        world_from_camera.copy_from_slice(&extrinsics[i * 16..(i + 1) * 16]);
        let mut k = [0.0; 9];
        k.copy_from_slice(&intrinsics[i * 9..(i + 1) * 9]);
        rows.push(FrameRow {
            episode_id: episode_id[i],
            split: split[i].clone(),
            task: task[i].clone(),
            view: view[i],
            is_robot_view: is_robot_view.value(i),
            phase: phase[i],
            num_phases: num_phases[i],
            png: image_bytes.value(i).to_vec(),
            width: width[i],
            height: height[i],
            count: count[i],
            camera: Camera {
                world_from_camera,
                intrinsics: k,
            },
            randomization: randomization[i].clone(),
            seed: seed[i],
        });
    }
    Ok(rows)
}

/// An opened shard: its schema checked, ready to stream episodes.
///
/// phasebench writes one row group per episode, but a shard rewritten by another tool (pandas
/// and pyarrow put a whole table in one row group) is read all the same: the reader streams
/// batches of at most [`READ_BATCH_ROWS`] rows and yields each run of rows with one
/// `episode_id`, so an episode is one item as long as its rows are contiguous
/// (`dataset validate` reports one that is not).
pub struct ShardReader {
    path: PathBuf,
    reader: ParquetRecordBatchReader,
    /// Rows read but not yet yielded: the start of the next episode.
    pending: Vec<FrameRow>,
    /// Whether the file has no more batches.
    exhausted: bool,
    /// A read error, returned once the rows before it are out.
    failed: Option<DatasetError>,
    /// Rows in the file, from the footer.
    pub num_rows: usize,
    /// Row groups in the file, from the footer.
    pub num_row_groups: usize,
}

impl ShardReader {
    /// Opens `path`, reads its footer and checks the schema and the format version it carries.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| {
            DatasetError::parquet(
                path,
                format!("not a readable Parquet file (truncated or corrupt?): {e}"),
            )
        })?;
        let schema = builder.schema().clone();
        match schema.metadata().get(schema::META_FORMAT_VERSION) {
            None => {
                return Err(DatasetError::parquet(
                    path,
                    format!(
                        "schema metadata has no {:?} entry",
                        schema::META_FORMAT_VERSION
                    ),
                ));
            }
            Some(found) => {
                crate::info::check_format_version(path, found)?;
            }
        }
        let problems = schema::schema_differences(&schema);
        if !problems.is_empty() {
            return Err(DatasetError::parquet(
                path,
                format!("schema mismatch: {}", problems.join("; ")),
            ));
        }
        let metadata = builder.metadata().clone();
        let num_rows = usize::try_from(metadata.file_metadata().num_rows()).unwrap_or(0);
        let num_row_groups = metadata.num_row_groups();
        // A batch never spans row groups, so for phasebench's own shards (an episode's row
        // group is far below the cap) every batch is exactly one episode.
        let largest = (0..num_row_groups)
            .map(|i| metadata.row_group(i).num_rows())
            .max()
            .unwrap_or(1);
        let batch = usize::try_from(largest.max(1))
            .unwrap_or(READ_BATCH_ROWS)
            .min(READ_BATCH_ROWS);
        let reader = builder
            .with_batch_size(batch)
            .build()
            .map_err(|e| DatasetError::parquet(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            pending: Vec::new(),
            exhausted: false,
            failed: None,
            num_rows,
            num_row_groups,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The most rows a [`ShardReader`] decodes at once (a 64 px frame's PNG is ~8 KB: ~32 MB).
pub const READ_BATCH_ROWS: usize = 4096;

impl Iterator for ShardReader {
    /// One episode's rows (a run of rows with one `episode_id`).
    type Item = Result<Vec<FrameRow>>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(first) = self.pending.first() {
                let id = first.episode_id;
                if let Some(end) = self.pending.iter().position(|r| r.episode_id != id) {
                    let rest = self.pending.split_off(end);
                    return Some(Ok(std::mem::replace(&mut self.pending, rest)));
                }
            }
            if self.exhausted {
                // The rows before an error (a whole episode as far as they go), then the error.
                if !self.pending.is_empty() {
                    return Some(Ok(std::mem::take(&mut self.pending)));
                }
                return self.failed.take().map(Err);
            }
            let failure = match self.reader.next() {
                None => None,
                Some(Ok(batch)) => match batch_to_rows(&batch) {
                    Ok(rows) => {
                        self.pending.extend(rows);
                        continue;
                    }
                    Err(e) => Some(DatasetError::parquet(&self.path, e)),
                },
                Some(Err(e)) => Some(DatasetError::parquet(
                    &self.path,
                    format!("cannot read rows (truncated or corrupt?): {e}"),
                )),
            };
            self.exhausted = true;
            self.failed = failure;
        }
    }
}
