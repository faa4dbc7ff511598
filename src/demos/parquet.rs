//! One episode as a LeRobot parquet file (written by [`crate::parquet`]): the image columns are
//! `struct<bytes: binary, path: string>` as `datasets.Image` stores them, the vectors lists of
//! float32 (`datasets.Sequence(length=n)`), the indices int64; the metadata carries the Arrow
//! schema (`ARROW:schema`, which makes the vectors fixed-size lists again) and the
//! `huggingface` features that `datasets` reads the types from.
//!
//! Files are written to `<name>.partial` and renamed when complete, so an interrupted run
//! never leaves a half-written episode under its final name.

use std::path::{Path, PathBuf};

use crate::parquet::arrow::{ArrowField, ArrowType};
use crate::parquet::write::{ColumnData, RowGroup};
use crate::parquet::{Annotation, Node, Physical, Repetition, Values};

use super::DemoError;
use super::lerobot::{self, IMAGE_FEATURES, INDEX_FEATURES, VECTOR_FEATURES};

/// Frames per row group: keeps reads light.
pub const ROW_GROUP_FRAMES: usize = 64;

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

/// The parquet schema of an episode file: its top-level fields.
pub fn schema(privileged: bool) -> Vec<Node> {
    let mut fields = Vec::new();
    for name in IMAGE_FEATURES {
        fields.push(Node::group(
            name,
            Repetition::Optional,
            vec![
                Node::leaf("bytes", Repetition::Optional, Physical::ByteArray),
                Node::leaf("path", Repetition::Optional, Physical::ByteArray)
                    .annotated(Annotation::String),
            ],
        ));
    }
    for &(name, _) in lerobot::vector_features(privileged) {
        fields.push(Node::list(
            name,
            Node::leaf("element", Repetition::Optional, Physical::Float),
        ));
    }
    for (name, dtype) in INDEX_FEATURES {
        let t = if dtype == "float32" {
            Physical::Float
        } else {
            Physical::Int64
        };
        fields.push(Node::leaf(name, Repetition::Optional, t));
    }
    fields
}

/// The row groups of one episode (with `privileged_objects` when the rows carry it), checked
/// to have every vector at its width.
pub fn row_groups(rows: &[EncodedRow], place: EpisodePlace) -> Result<Vec<RowGroup>, String> {
    let privileged = rows
        .first()
        .is_some_and(|r| r.vectors.len() == VECTOR_FEATURES.len());
    let features = lerobot::vector_features(privileged);
    for r in rows {
        for (k, (name, dim)) in features.iter().enumerate() {
            let v = r.vectors.get(k).map(Vec::as_slice).unwrap_or_default();
            if v.len() != *dim || r.vectors.len() != features.len() {
                return Err(format!(
                    "`{name}` has {} values, expected {dim} (row of {} vectors)",
                    v.len(),
                    r.vectors.len()
                ));
            }
        }
    }
    let leaves = crate::parquet::leaves(&schema(privileged));
    let mut groups = Vec::new();
    for (g, chunk) in rows.chunks(ROW_GROUP_FRAMES).enumerate() {
        let first = g * ROW_GROUP_FRAMES;
        let frames = first..first + chunk.len();
        let mut columns = Vec::with_capacity(leaves.len());
        let mut leaf = leaves.iter();
        let mut next = || {
            leaf.next()
                .ok_or_else(|| "schema has too few leaves".to_string())
        };
        for cam in 0..IMAGE_FEATURES.len() {
            let bytes = Values::bytes(chunk.iter().map(|r| r.png[cam].as_slice()));
            columns.push(ColumnData::present(next()?, bytes));
            // `path` is null in a present struct: definition level 1.
            columns.push(ColumnData::nulls(next()?, chunk.len(), 1).map_err(|e| e.to_string())?);
        }
        for (k, (_, dim)) in features.iter().enumerate() {
            let values: Vec<f32> = chunk.iter().flat_map(|r| r.vectors[k].clone()).collect();
            columns.push(ColumnData::lists(
                next()?,
                Values::Float(values),
                &vec![*dim; chunk.len()],
            ));
        }
        let ints = |f: &dyn Fn(usize) -> usize| {
            Values::Int64(frames.clone().map(|i| f(i) as i64).collect())
        };
        columns.push(ColumnData::present(
            next()?,
            Values::Float(frames.clone().map(lerobot::timestamp).collect()),
        ));
        columns.push(ColumnData::present(next()?, ints(&|f| f)));
        columns.push(ColumnData::present(next()?, ints(&|_| place.episode_index)));
        columns.push(ColumnData::present(
            next()?,
            ints(&|f| place.first_index + f),
        ));
        columns.push(ColumnData::present(next()?, ints(&|_| place.task_index)));
        groups.push(RowGroup {
            rows: chunk.len(),
            columns,
        });
    }
    Ok(groups)
}

/// The bytes of an episode file.
pub fn episode_bytes(rows: &[EncodedRow], place: EpisodePlace) -> Result<Vec<u8>, String> {
    let privileged = rows
        .first()
        .is_some_and(|r| r.vectors.len() == VECTOR_FEATURES.len());
    let groups = row_groups(rows, place)?;
    let meta = lerobot::hf_features_metadata(privileged).to_string();
    let arrow = crate::parquet::arrow::schema_metadata(
        &arrow_schema(privileged),
        &[("huggingface", &meta)],
    );
    crate::parquet::write::write_file(
        &schema(privileged),
        &groups,
        &[("ARROW:schema", &arrow), ("huggingface", &meta)],
    )
    .map_err(|e| e.to_string())
}

/// The Arrow types of [`schema`]'s columns, as pyarrow gives them when `datasets` writes the
/// same features: the vectors are `fixed_size_list<element: float>[n]`, which parquet alone
/// cannot say.
pub fn arrow_schema(privileged: bool) -> Vec<ArrowField> {
    let mut fields = Vec::new();
    for name in IMAGE_FEATURES {
        fields.push(ArrowField::new(
            name,
            ArrowType::Struct(vec![
                ArrowField::new("bytes", ArrowType::Binary),
                ArrowField::new("path", ArrowType::Utf8),
            ]),
        ));
    }
    for &(name, dim) in lerobot::vector_features(privileged) {
        let item = ArrowField::new("item", ArrowType::Float32);
        let n = i32::try_from(dim).unwrap_or(i32::MAX);
        fields.push(ArrowField::new(
            name,
            ArrowType::FixedSizeList(Box::new(item), n),
        ));
    }
    for (name, dtype) in INDEX_FEATURES {
        let t = if dtype == "float32" {
            ArrowType::Float32
        } else {
            ArrowType::Int64
        };
        fields.push(ArrowField::new(name, t));
    }
    fields
}

/// Writes an episode to `path` (via `path.partial`, then a rename). Returns the bytes written.
pub fn write_episode(
    path: &Path,
    rows: &[EncodedRow],
    place: EpisodePlace,
) -> Result<u64, DemoError> {
    let bytes = episode_bytes(rows, place).map_err(|detail| DemoError::Parquet {
        path: path.to_path_buf(),
        detail,
    })?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DemoError::io(dir, e))?;
    }
    let partial = partial_path(path);
    std::fs::write(&partial, &bytes).map_err(|e| DemoError::io(&partial, e))?;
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
    use crate::parquet::read::File;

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
        // 70 frames: two row groups.
        let rows: Vec<EncodedRow> = (0..70).map(|k| row(k as f32 / 2.0)).collect();
        write_episode(&path, &rows, place).unwrap();
        assert!(!partial_path(&path).exists());
        let bytes = std::fs::read(&path).unwrap();
        let f = File::parse(&bytes).unwrap();
        assert_eq!(f.num_rows(), 70);
        let index = f.column(f.leaf(&["index"]).unwrap()).unwrap();
        let want: Vec<Option<i64>> = (100..170).map(Some).collect();
        assert_eq!(index.int_rows().unwrap(), want);
        let state = f.column(f.single_leaf("state").unwrap()).unwrap();
        let lists = state.float_lists().unwrap();
        assert_eq!(lists.len(), 70);
        assert_eq!(lists[69], &[34.5; 8]);
        let images = f
            .column(f.leaf(&["wrist_image", "bytes"]).unwrap())
            .unwrap();
        assert!(
            images
                .byte_rows()
                .unwrap()
                .iter()
                .all(|b| *b == Some(&png[..]))
        );
        let meta = f.key_value();
        assert!(meta.iter().any(
            |(k, v)| k == "huggingface" && v.as_deref().is_some_and(|v| v.contains("Sequence"))
        ));
        // A row with the wrong width is an error, not a panic.
        let mut bad = row(0.0);
        bad.vectors[1].pop();
        assert!(row_groups(&[bad], place).unwrap_err().contains("actions"));
    }
}
