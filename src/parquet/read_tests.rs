use super::*;
use crate::parquet::thrift::Encoder;
use crate::parquet::write::{ColumnData, RowGroup, write_file};
use crate::parquet::{Annotation, Node, Repetition, leaves};

fn schema() -> Vec<Node> {
    vec![
        Node::group(
            "image",
            Repetition::Optional,
            vec![
                Node::leaf("bytes", Repetition::Optional, Physical::ByteArray),
                Node::leaf("path", Repetition::Optional, Physical::ByteArray)
                    .annotated(Annotation::String),
            ],
        ),
        Node::list(
            "state",
            Node::leaf("element", Repetition::Optional, Physical::Float),
        ),
        Node::leaf("index", Repetition::Optional, Physical::Int64),
    ]
}

/// Two row groups: rows 0–2 and 3–4; row 1's list is empty.
fn sample() -> Vec<u8> {
    let fields = schema();
    let l = leaves(&fields);
    let group = |first: usize, n: usize| {
        let rows: Vec<usize> = (first..first + n).collect();
        let lens: Vec<usize> = rows.iter().map(|&r| if r == 1 { 0 } else { 2 }).collect();
        let floats: Vec<f32> = rows
            .iter()
            .filter(|&&r| r != 1)
            .flat_map(|&r| [r as f32, -(r as f32) / 4.0])
            .collect();
        let png: Vec<Vec<u8>> = rows.iter().map(|&r| vec![r as u8; r + 1]).collect();
        RowGroup {
            rows: n,
            columns: vec![
                ColumnData::present(&l[0], Values::bytes(png.iter().map(Vec::as_slice))),
                ColumnData::nulls(&l[1], n, 1).unwrap(),
                ColumnData::lists(&l[2], Values::Float(floats), &lens),
                ColumnData::present(
                    &l[3],
                    Values::Int64(rows.iter().map(|&r| r as i64).collect()),
                ),
            ],
        }
    };
    write_file(&fields, &[group(0, 3), group(3, 2)], &[("k", "v")]).unwrap()
}

/// Reads `n` values of `leaf` from the column chunk `chunk` into `values`: the values and the
/// definition and repetition levels.
fn read_chunk(
    leaf: &Leaf,
    codec: i64,
    chunk: &[u8],
    n: usize,
    mut values: Values,
) -> Result<(Values, Vec<u16>, Vec<u16>), ParquetError> {
    let (mut def, mut rep) = (Vec::new(), Vec::new());
    ChunkReader {
        leaf,
        codec,
        dict: None,
        values: &mut values,
        def: &mut def,
        rep: &mut rep,
    }
    .read(chunk, n)?;
    Ok((values, def, rep))
}

#[test]
fn written_files_read_back_row_for_row() {
    let bytes = sample();
    let f = File::parse(&bytes).unwrap();
    assert_eq!(f.num_rows(), 5);
    assert_eq!(f.key_value(), &[("k".to_string(), Some("v".to_string()))]);
    let img = f.column(f.leaf(&["image", "bytes"]).unwrap()).unwrap();
    let rows = img.byte_rows().unwrap();
    assert_eq!(rows.len(), 5);
    for (r, b) in rows.iter().enumerate() {
        assert_eq!(*b, Some(&vec![r as u8; r + 1][..]));
    }
    let path = f.column(f.leaf(&["image", "path"]).unwrap()).unwrap();
    assert_eq!(path.byte_rows().unwrap(), vec![None; 5]);
    let state = f.column(f.single_leaf("state").unwrap()).unwrap();
    let lists = state.float_lists().unwrap();
    assert_eq!(lists[0], &[0.0, 0.0]);
    assert!(lists[1].is_empty());
    assert_eq!(lists[4], &[4.0, -1.0]);
    let index = f.column(f.leaf(&["index"]).unwrap()).unwrap();
    assert_eq!(
        index.int_rows().unwrap(),
        (0..5).map(Some).collect::<Vec<_>>()
    );
    // Asking a column for the wrong shape names it.
    let e = index.float_lists().unwrap_err().to_string();
    assert!(e.contains("`index`"), "{e}");
    assert!(state.byte_rows().is_err());
}

/// One dictionary-encoded v2 page and a Snappy one, built by hand as another writer would.
#[test]
fn dictionary_pages_v2_pages_and_snappy_decode() {
    let fields = vec![Node::leaf("x", Repetition::Optional, Physical::Int32)];
    let leaf = &leaves(&fields)[0];
    // Dictionary [7, 9]; rows x = 9, null, 7, 9.
    let dict: Vec<u8> = [7i32, 9].iter().flat_map(|v| v.to_le_bytes()).collect();
    let def = crate::parquet::levels::encode(&[1, 0, 1, 1], 1);
    let mut idx = vec![1u8]; // bit width 1
    idx.extend(crate::parquet::levels::encode(&[1, 0, 1], 1));
    let page = |kind: i32, len: usize, inner: &dyn Fn(&mut Encoder)| {
        let mut h = Encoder::new();
        h.i32(1, kind);
        h.i32(2, len as i32);
        h.i32(3, len as i32);
        inner(&mut h);
        h.finish()
    };
    let mut chunk = page(2, dict.len(), &|h| {
        h.begin(7);
        h.i32(1, 2);
        h.i32(2, 0);
        h.end();
    });
    chunk.extend_from_slice(&dict);
    chunk.extend(page(3, def.len() + idx.len(), &|h| {
        h.begin(8);
        h.i32(1, 4);
        h.i32(2, 1);
        h.i32(3, 4);
        h.i32(4, 8);
        h.i32(5, def.len() as i32);
        h.i32(6, 0);
        h.end();
    }));
    chunk.extend_from_slice(&def);
    chunk.extend_from_slice(&idx);
    let (values, d, _) = read_chunk(
        leaf,
        code::UNCOMPRESSED,
        &chunk,
        4,
        Values::Int32(Vec::new()),
    )
    .unwrap();
    assert_eq!(values, Values::Int32(vec![9, 7, 9]));
    assert_eq!(d, vec![1, 0, 1, 1]);

    // A v1 page of PLAIN values, compressed with Snappy.
    let mut raw = (def.len() as u32).to_le_bytes().to_vec();
    raw.extend_from_slice(&def);
    raw.extend([3i32, 4, 5].iter().flat_map(|v| v.to_le_bytes()));
    let packed = snap::raw::Encoder::new().compress_vec(&raw).unwrap();
    let mut h = Encoder::new();
    h.i32(1, 0);
    h.i32(2, raw.len() as i32);
    h.i32(3, packed.len() as i32);
    h.begin(5);
    h.i32(1, 4);
    h.i32(2, 0);
    h.end();
    let mut chunk = h.finish();
    chunk.extend_from_slice(&packed);
    let (values, _, _) =
        read_chunk(leaf, code::SNAPPY, &chunk, 4, Values::Int32(Vec::new())).unwrap();
    assert_eq!(values, Values::Int32(vec![3, 4, 5]));
    // The same page with another codec is refused by name.
    let e = read_chunk(leaf, 4, &chunk, 4, Values::Int32(Vec::new()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("BROTLI"), "{e}");
}

#[test]
fn every_truncation_and_byte_flip_is_an_error_or_a_file() {
    let bytes = sample();
    for cut in 0..bytes.len() {
        let _ = File::parse(&bytes[..cut]).map(|f| {
            for i in 0..f.leaves().len() {
                let _ = f.column(i);
            }
        });
    }
    // Flip each byte of the file: parsing and reading must never panic.
    for at in 0..bytes.len() {
        let mut b = bytes.clone();
        b[at] ^= 0xa5;
        if let Ok(f) = File::parse(&b) {
            for i in 0..f.leaves().len() {
                if let Ok(c) = f.column(i) {
                    let _ = (c.list_rows(), c.scalar_rows(), c.byte_rows(), c.int_rows());
                }
            }
        }
    }
    assert!(File::parse(b"PAR1PAR1").is_err());
    let e = File::parse(b"not parquet at all").unwrap_err().to_string();
    assert!(e.contains("PAR1"), "{e}");
}

#[test]
fn a_page_claiming_more_values_than_allowed_is_refused() {
    let fields = vec![Node::leaf("x", Repetition::Required, Physical::Int64)];
    let leaf = &leaves(&fields)[0];
    let mut h = Encoder::new();
    h.i32(1, 0);
    h.i32(2, 0);
    h.i32(3, 0);
    h.begin(5);
    h.i32(1, i32::MAX);
    h.end();
    let chunk = h.finish();
    let e = read_chunk(
        leaf,
        code::UNCOMPRESSED,
        &chunk,
        10,
        Values::Int64(Vec::new()),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("values in one page"), "{e}");
}
