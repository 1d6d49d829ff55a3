//! The Arrow schema of the Parquet shards, defined once. Readers and writers import it.
//!
//! One row per (episode, view, phase). The image column follows the Hugging Face `Image`
//! convention, a struct `{bytes: PNG, path: null}`, and the schema carries a `huggingface`
//! metadata entry describing the features, so `datasets.load_dataset("parquet", ...)` and the
//! Hub's viewer show the images as images.
//!
//! Every field is declared nullable because that is how Hugging Face's `Features` declare them,
//! and `datasets` only applies the feature metadata (e.g. `Image`) to fields that match exactly.
//! The format itself allows no nulls (but `image.path`); readers and `validate` refuse them.

use std::collections::HashMap;
use std::sync::{Arc, LazyLock};

use arrow::datatypes::{DataType, Field, Fields, Schema, SchemaRef};

use crate::info::FORMAT_VERSION;

/// Column: episode id (`u64`).
pub const COL_EPISODE_ID: &str = "episode_id";
/// Column: split name (`utf8`).
pub const COL_SPLIT: &str = "split";
/// Column: task name (`utf8`).
pub const COL_TASK: &str = "task";
/// Column: camera index (`u16`).
pub const COL_VIEW: &str = "view";
/// Column: whether the camera is the robot's own sensor (`bool`).
pub const COL_IS_ROBOT_VIEW: &str = "is_robot_view";
/// Column: phase index (`u16`).
pub const COL_PHASE: &str = "phase";
/// Column: phases per sequence (`u16`).
pub const COL_NUM_PHASES: &str = "num_phases";
/// Column: the image, `struct {bytes: binary (PNG), path: utf8 (null)}`.
pub const COL_IMAGE: &str = "image";
/// Field of [`COL_IMAGE`]: the PNG bytes.
pub const IMAGE_BYTES: &str = "bytes";
/// Field of [`COL_IMAGE`]: a path, always null here (the bytes are inline).
pub const IMAGE_PATH: &str = "path";
/// Column: image width (`u32`).
pub const COL_WIDTH: &str = "width";
/// Column: image height (`u32`).
pub const COL_HEIGHT: &str = "height";
/// Column: ground-truth count, objects in the area / particles in the cup (`u32`).
pub const COL_COUNT: &str = "count";
/// Column: `world_from_camera`, 4x4 row-major (`fixed_size_list<f32, 16>`).
pub const COL_EXTRINSICS: &str = "extrinsics";
/// Column: pinhole `K`, 3x3 row-major (`fixed_size_list<f32, 9>`).
pub const COL_INTRINSICS: &str = "intrinsics";
/// Column: the episode's randomization parameters (`utf8`, JSON).
pub const COL_RANDOMIZATION: &str = "randomization";
/// Column: the episode's seed (`u64`).
pub const COL_SEED: &str = "seed";

/// Schema metadata key holding the format version.
pub const META_FORMAT_VERSION: &str = "phasebench.format_version";
/// Schema metadata key holding the Hugging Face feature description.
pub const META_HUGGINGFACE: &str = "huggingface";

/// Item field of the fixed-size list columns.
pub(crate) fn list_item() -> Arc<Field> {
    Arc::new(Field::new("item", DataType::Float32, true))
}

/// The fields of the image struct column.
pub(crate) fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new(IMAGE_BYTES, DataType::Binary, true),
        Field::new(IMAGE_PATH, DataType::Utf8, true),
    ])
}

/// Data type of the fixed-size `f32` list columns.
pub(crate) fn f32_list(len: i32) -> DataType {
    DataType::FixedSizeList(list_item(), len)
}

fn huggingface_features() -> String {
    let value = |dtype: &str| serde_json::json!({"dtype": dtype, "_type": "Value"});
    let seq = |len: u32| serde_json::json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": len, "_type": "Sequence"});
    serde_json::json!({
        "info": {
            "features": {
                COL_EPISODE_ID: value("uint64"),
                COL_SPLIT: value("string"),
                COL_TASK: value("string"),
                COL_VIEW: value("uint16"),
                COL_IS_ROBOT_VIEW: value("bool"),
                COL_PHASE: value("uint16"),
                COL_NUM_PHASES: value("uint16"),
                COL_IMAGE: {"_type": "Image"},
                COL_WIDTH: value("uint32"),
                COL_HEIGHT: value("uint32"),
                COL_COUNT: value("uint32"),
                COL_EXTRINSICS: seq(16),
                COL_INTRINSICS: seq(9),
                COL_RANDOMIZATION: value("string"),
                COL_SEED: value("uint64"),
            }
        }
    })
    .to_string()
}

static SCHEMA: LazyLock<SchemaRef> = LazyLock::new(|| {
    let fields = vec![
        Field::new(COL_EPISODE_ID, DataType::UInt64, true),
        Field::new(COL_SPLIT, DataType::Utf8, true),
        Field::new(COL_TASK, DataType::Utf8, true),
        Field::new(COL_VIEW, DataType::UInt16, true),
        Field::new(COL_IS_ROBOT_VIEW, DataType::Boolean, true),
        Field::new(COL_PHASE, DataType::UInt16, true),
        Field::new(COL_NUM_PHASES, DataType::UInt16, true),
        Field::new(COL_IMAGE, DataType::Struct(image_fields()), true),
        Field::new(COL_WIDTH, DataType::UInt32, true),
        Field::new(COL_HEIGHT, DataType::UInt32, true),
        Field::new(COL_COUNT, DataType::UInt32, true),
        Field::new(COL_EXTRINSICS, f32_list(16), true),
        Field::new(COL_INTRINSICS, f32_list(9), true),
        Field::new(COL_RANDOMIZATION, DataType::Utf8, true),
        Field::new(COL_SEED, DataType::UInt64, true),
    ];
    let metadata = HashMap::from([
        (META_FORMAT_VERSION.to_string(), FORMAT_VERSION.to_string()),
        (META_HUGGINGFACE.to_string(), huggingface_features()),
    ]);
    Arc::new(Schema::new_with_metadata(fields, metadata))
});

/// The shard schema of format v1, with its metadata.
pub fn frame_schema() -> SchemaRef {
    SCHEMA.clone()
}

/// Compares a schema read from a shard with [`frame_schema`] and lists every difference
/// (missing columns, wrong types), sorted by column order. Empty means compatible. Extra columns
/// are allowed (a newer minor version may add some).
pub fn schema_differences(found: &Schema) -> Vec<String> {
    let mut problems = Vec::new();
    for expected in frame_schema().fields() {
        match found.field_with_name(expected.name()) {
            Err(_) => problems.push(format!("missing column {:?}", expected.name())),
            Ok(field) if !types_match(field.data_type(), expected.data_type()) => {
                problems.push(format!(
                    "column {:?} has type {}, expected {}",
                    expected.name(),
                    field.data_type(),
                    expected.data_type()
                ));
            }
            Ok(_) => {}
        }
    }
    problems
}

/// Type equality that ignores nullability and names of nested fields (Parquet round trips may
/// change them).
fn types_match(a: &DataType, b: &DataType) -> bool {
    match (a, b) {
        (DataType::FixedSizeList(fa, la), DataType::FixedSizeList(fb, lb)) => {
            la == lb && types_match(fa.data_type(), fb.data_type())
        }
        (DataType::Struct(fa), DataType::Struct(fb)) => {
            fa.len() == fb.len()
                && fa
                    .iter()
                    .zip(fb.iter())
                    .all(|(x, y)| x.name() == y.name() && types_match(x.data_type(), y.data_type()))
        }
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Snapshot of the schema: changing it is a format change and must bump `FORMAT_VERSION`.
    #[test]
    fn schema_snapshot() {
        let schema = frame_schema();
        let rendered: Vec<String> = schema
            .fields()
            .iter()
            .map(|f| format!("{}: {}", f.name(), f.data_type()))
            .collect();
        let expected = [
            "episode_id: UInt64",
            "split: Utf8",
            "task: Utf8",
            "view: UInt16",
            "is_robot_view: Boolean",
            "phase: UInt16",
            "num_phases: UInt16",
            "image: Struct(\"bytes\": Binary, \"path\": Utf8)",
            "width: UInt32",
            "height: UInt32",
            "count: UInt32",
            "extrinsics: FixedSizeList(16 x Float32)",
            "intrinsics: FixedSizeList(9 x Float32)",
            "randomization: Utf8",
            "seed: UInt64",
        ];
        assert_eq!(rendered, expected);
        assert_eq!(schema.metadata()[META_FORMAT_VERSION], FORMAT_VERSION);
        let hf: serde_json::Value =
            serde_json::from_str(&schema.metadata()[META_HUGGINGFACE]).unwrap();
        assert_eq!(hf["info"]["features"]["image"]["_type"], "Image");
        assert_eq!(
            hf["info"]["features"].as_object().unwrap().len(),
            schema.fields().len(),
            "every column is described for Hugging Face"
        );
    }

    #[test]
    fn differences_are_reported() {
        assert!(schema_differences(&frame_schema()).is_empty());
        let fields: Vec<Field> = frame_schema()
            .fields()
            .iter()
            .filter(|f| f.name() != COL_COUNT)
            .map(|f| {
                if f.name() == COL_PHASE {
                    Field::new(COL_PHASE, DataType::Int64, true)
                } else {
                    f.as_ref().clone()
                }
            })
            .collect();
        let problems = schema_differences(&Schema::new(fields));
        assert_eq!(problems.len(), 2, "{problems:?}");
        assert!(problems[0].contains("phase") && problems[0].contains("Int64"));
        assert!(problems[1].contains("missing column \"count\""));
    }
}
