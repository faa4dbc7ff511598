//! One episode as a LeRobot parquet file, written with arrow-rs: the image columns are
//! `struct<bytes: binary, path: string>` as `datasets.Image` stores them, the vectors
//! fixed-size lists of float32 (`datasets.Sequence(length=n)`), the indices int64.
//!
//! Files are written to `<name>.partial` and renamed when complete, so an interrupted run
//! never leaves a half-written episode under its final name.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{BinaryBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;

use super::DemoError;
use super::lerobot::{self, IMAGE_FEATURES, INDEX_FEATURES, VECTOR_FEATURES};

/// One encoded row: PNG bytes of both cameras and the float vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedRow {
    /// PNG of `image`, then of `wrist_image`.
    pub png: [Vec<u8>; 2],
    /// `state`, `actions` and, when the dataset has it, `privileged_objects`.
    pub vectors: Vec<Vec<f32>>,
}

/// Where an episode sits in the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodePlace {
    /// The episode's index in the dataset.
    pub episode_index: usize,
    /// Global index of its first frame.
    pub first_index: usize,
    /// Index of its task in `meta/tasks.jsonl`.
    pub task_index: usize,
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn vector_type(dim: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("item", DataType::Float32, true)),
        dim as i32,
    )
}

/// The arrow schema of an episode file (with the `huggingface` features metadata).
pub fn schema(privileged: bool) -> Schema {
    let mut fields = Vec::new();
    for name in IMAGE_FEATURES {
        fields.push(Field::new(name, DataType::Struct(image_fields()), true));
    }
    for &(name, dim) in lerobot::vector_features(privileged) {
        fields.push(Field::new(name, vector_type(dim), true));
    }
    for (name, dtype) in INDEX_FEATURES {
        let t = if dtype == "float32" {
            DataType::Float32
        } else {
            DataType::Int64
        };
        fields.push(Field::new(name, t, true));
    }
    let meta = HashMap::from([(
        "huggingface".to_string(),
        lerobot::hf_features_metadata(privileged).to_string(),
    )]);
    Schema::new(fields).with_metadata(meta)
}

fn arrow_err(path: &Path) -> impl Fn(String) -> DemoError + '_ {
    move |detail| DemoError::Parquet {
        path: path.to_path_buf(),
        detail,
    }
}

/// The record batch of one episode (with `privileged_objects` when the rows carry it).
pub fn batch(rows: &[EncodedRow], place: EpisodePlace) -> Result<RecordBatch, String> {
    let privileged = rows
        .first()
        .is_some_and(|r| r.vectors.len() == VECTOR_FEATURES.len());
    let features = lerobot::vector_features(privileged);
    let mut columns: Vec<ArrayRef> = Vec::new();
    for cam in 0..IMAGE_FEATURES.len() {
        let mut bytes = BinaryBuilder::new();
        let mut paths = StringBuilder::new();
        for r in rows {
            bytes.append_value(&r.png[cam]);
            paths.append_null();
        }
        let s = StructArray::try_new(
            image_fields(),
            vec![Arc::new(bytes.finish()), Arc::new(paths.finish())],
            None,
        )
        .map_err(|e| e.to_string())?;
        columns.push(Arc::new(s));
    }
    for (k, (name, dim)) in features.iter().enumerate() {
        let mut values = Vec::with_capacity(rows.len() * dim);
        for r in rows {
            let v = r.vectors.get(k).map(Vec::as_slice).unwrap_or_default();
            if v.len() != *dim || r.vectors.len() != features.len() {
                return Err(format!(
                    "`{name}` has {} values, expected {dim} (row of {} vectors)",
                    v.len(),
                    r.vectors.len()
                ));
            }
            values.extend_from_slice(v);
        }
        let field = Arc::new(Field::new("item", DataType::Float32, true));
        let list = FixedSizeListArray::try_new(
            field,
            *dim as i32,
            Arc::new(Float32Array::from(values)),
            None,
        )
        .map_err(|e| e.to_string())?;
        columns.push(Arc::new(list));
    }
    let n = rows.len();
    columns.push(Arc::new(Float32Array::from_iter_values(
        (0..n).map(lerobot::timestamp),
    )));
    columns.push(Arc::new(Int64Array::from_iter_values(
        (0..n).map(|f| f as i64),
    )));
    columns.push(Arc::new(Int64Array::from_iter_values(
        (0..n).map(|_| place.episode_index as i64),
    )));
    columns.push(Arc::new(Int64Array::from_iter_values(
        (0..n).map(|f| (place.first_index + f) as i64),
    )));
    columns.push(Arc::new(Int64Array::from_iter_values(
        (0..n).map(|_| place.task_index as i64),
    )));
    RecordBatch::try_new(Arc::new(schema(privileged)), columns).map_err(|e| e.to_string())
}

/// Writes an episode to `path` (via `path.partial`, then a rename). Returns the bytes written.
pub fn write_episode(
    path: &Path,
    rows: &[EncodedRow],
    place: EpisodePlace,
) -> Result<u64, DemoError> {
    let err = arrow_err(path);
    let batch = batch(rows, place).map_err(&err)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DemoError::io(dir, e))?;
    }
    let partial = partial_path(path);
    let file = std::fs::File::create(&partial).map_err(|e| DemoError::io(&partial, e))?;
    // PNG bytes neither compress nor repeat: no dictionary, and no min/max statistics over
    // them. A row group of 64 frames keeps reads light.
    let mut props = WriterProperties::builder()
        .set_max_row_group_row_count(Some(64))
        .set_dictionary_enabled(false);
    for name in IMAGE_FEATURES {
        props = props.set_column_statistics_enabled(
            ColumnPath::from(vec![name.to_string(), "bytes".to_string()]),
            EnabledStatistics::None,
        );
    }
    let props = props.build();
    let mut w =
        ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(|e| err(e.to_string()))?;
    w.write(&batch).map_err(|e| err(e.to_string()))?;
    w.close().map_err(|e| err(e.to_string()))?;
    let size = std::fs::metadata(&partial)
        .map_err(|e| DemoError::io(&partial, e))?
        .len();
    std::fs::rename(&partial, path).map_err(|e| DemoError::io(path, e))?;
    Ok(size)
}

/// `<path>.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(".partial");
    PathBuf::from(s)
}

/// PNG bytes of an RGB image (fast deflate: the encoder must not be the bottleneck).
pub fn encode_png(img: &crate::policy::Image) -> Result<Vec<u8>, String> {
    use image::ImageEncoder as _;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    if !img.is_consistent() {
        return Err(format!(
            "{} bytes for {}x{} RGB",
            img.rgb.len(),
            img.width,
            img.height
        ));
    }
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(
            &img.rgb,
            img.width,
            img.height,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

    #[test]
    fn an_episode_round_trips_through_parquet() {
        let img = crate::policy::Image {
            width: 2,
            height: 2,
            rgb: (0..12).collect(),
        };
        let png = encode_png(&img).unwrap();
        let row = |k: f32| EncodedRow {
            png: [png.clone(), png.clone()],
            vectors: vec![vec![k; 8], vec![k; 7], vec![k; 6]],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("data/chunk-000/episode_000003.parquet");
        let place = EpisodePlace {
            episode_index: 3,
            first_index: 100,
            task_index: 1,
        };
        write_episode(&path, &[row(0.5), row(1.5)], place).unwrap();
        assert!(!partial_path(&path).exists());
        let f = std::fs::File::open(&path).unwrap();
        let reader = ParquetRecordBatchReaderBuilder::try_new(f)
            .unwrap()
            .build()
            .unwrap();
        let batches: Vec<RecordBatch> = reader.map(|b| b.unwrap()).collect();
        let b = &batches[0];
        assert_eq!(b.num_rows(), 2);
        let index = b
            .column_by_name("index")
            .unwrap()
            .as_any()
            .downcast_ref::<Int64Array>()
            .unwrap();
        assert_eq!(index.values(), &[100, 101]);
        let state = b.column_by_name("state").unwrap();
        assert_eq!(state.data_type(), &vector_type(8));
        // A row with the wrong width is an error, not a panic.
        let mut bad = row(0.0);
        bad.vectors[1].pop();
        assert!(batch(&[bad], place).unwrap_err().contains("actions"));
    }
}
