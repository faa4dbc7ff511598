//! Apache Parquet files, read and written without arrow: the subset a LeRobot dataset uses.
//!
//! - [`read::File`] parses a whole file held in memory: the footer, the schema tree and each
//!   column's pages (data pages v1 and v2, PLAIN and dictionary encodings, uncompressed, Snappy
//!   or Zstandard). A column comes back as its values with their definition and repetition
//!   levels, and [`read::Column`] turns those into rows.
//! - [`write::write_file`] writes row groups of PLAIN, uncompressed v1 data pages with RLE
//!   levels, which pyarrow and Hugging Face `datasets` read.
//!
//! Everything here is a function over bytes; opening and writing files is the caller's.
//! Malformed input is a [`ParquetError`], never a panic, and no allocation is sized by a
//! number in the file before that number is checked against the bytes or a limit.

pub mod arrow;
pub mod levels;
pub mod read;
pub mod thrift;
pub mod write;

/// The four bytes at both ends of a parquet file.
pub const MAGIC: &[u8; 4] = b"PAR1";

/// A malformed or unsupported file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParquetError {
    /// The footer (file metadata, schema) is malformed.
    #[error("parquet metadata: {0}")]
    Meta(String),
    /// A page is malformed.
    #[error("parquet page: {0}")]
    Page(String),
    /// A column's pages are malformed or unsupported.
    #[error("parquet column `{column}` (row group {row_group}): {detail}")]
    Column {
        /// The column's dotted path.
        column: String,
        /// The row group.
        row_group: usize,
        /// What is wrong.
        detail: String,
    },
    /// The caller's data does not fit the schema (writing), or a column is not the shape asked
    /// for (reading).
    #[error("parquet column `{column}`: {detail}")]
    Shape {
        /// The column's dotted path.
        column: String,
        /// What is wrong.
        detail: String,
    },
}

impl ParquetError {
    pub(crate) fn meta(detail: impl Into<String>) -> Self {
        Self::Meta(detail.into())
    }

    pub(crate) fn page(detail: impl Into<String>) -> Self {
        Self::Page(detail.into())
    }

    pub(crate) fn shape(column: &str, detail: impl Into<String>) -> Self {
        Self::Shape {
            column: column.to_string(),
            detail: detail.into(),
        }
    }
}

/// Why a ULEB128 varint could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum VarintError {
    /// The bytes ended inside it.
    Truncated,
    /// It runs past ten bytes or its value past 64 bits.
    TooLong,
}

/// Reads the ULEB128 varint at `*pos` of `buf` (thrift's compact integers and the RLE run
/// headers both use it) and moves `*pos` past it.
pub(crate) fn read_varint(buf: &[u8], pos: &mut usize) -> Result<u64, VarintError> {
    let mut out = 0u64;
    for shift in (0..70).step_by(7) {
        let b = *buf.get(*pos).ok_or(VarintError::Truncated)?;
        *pos += 1;
        if shift == 63 && b > 1 {
            break;
        }
        out |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(out);
        }
    }
    Err(VarintError::TooLong)
}

/// Appends `v` to `out` as a ULEB128 varint.
pub(crate) fn write_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A physical (storage) type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Physical {
    /// BOOLEAN.
    Boolean,
    /// INT32.
    Int32,
    /// INT64.
    Int64,
    /// INT96 (legacy timestamps).
    Int96,
    /// FLOAT.
    Float,
    /// DOUBLE.
    Double,
    /// BYTE_ARRAY.
    ByteArray,
    /// FIXED_LEN_BYTE_ARRAY.
    FixedLenByteArray,
}

impl Physical {
    /// The thrift enum value.
    pub fn code(self) -> i32 {
        self as i32
    }

    /// The type of a thrift enum value.
    pub fn from_code(code: i64) -> Option<Self> {
        use Physical::*;
        [
            Boolean,
            Int32,
            Int64,
            Int96,
            Float,
            Double,
            ByteArray,
            FixedLenByteArray,
        ]
        .get(usize::try_from(code).ok()?)
        .copied()
    }
}

/// How often a field occurs in its parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repetition {
    /// Exactly once.
    Required,
    /// Zero or one times.
    Optional,
    /// Any number of times.
    Repeated,
}

/// The logical annotation of a node that this module writes or reads back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Annotation {
    /// None.
    None,
    /// A UTF-8 string (on a BYTE_ARRAY leaf).
    String,
    /// A list (on a group).
    List,
}

/// A node of the schema tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// The field's name.
    pub name: String,
    /// Its repetition.
    pub repetition: Repetition,
    /// Its annotation.
    pub annotation: Annotation,
    /// A leaf's type, or a group's children.
    pub kind: Kind,
}

/// A leaf's type or a group's children.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// A leaf column of this type.
    Leaf(Physical),
    /// A group.
    Group(Vec<Node>),
}

impl Node {
    /// A leaf.
    pub fn leaf(name: &str, repetition: Repetition, physical: Physical) -> Self {
        Self {
            name: name.to_string(),
            repetition,
            annotation: Annotation::None,
            kind: Kind::Leaf(physical),
        }
    }

    /// A group.
    pub fn group(name: &str, repetition: Repetition, children: Vec<Node>) -> Self {
        Self {
            name: name.to_string(),
            repetition,
            annotation: Annotation::None,
            kind: Kind::Group(children),
        }
    }

    /// The node with an annotation.
    pub fn annotated(mut self, annotation: Annotation) -> Self {
        self.annotation = annotation;
        self
    }

    /// An optional list of `element`s in the standard three-level layout
    /// (`optional group name (LIST) { repeated group list { <element> } }`).
    pub fn list(name: &str, element: Node) -> Self {
        Self::group(
            name,
            Repetition::Optional,
            vec![Self::group("list", Repetition::Repeated, vec![element])],
        )
        .annotated(Annotation::List)
    }
}

/// A leaf column as the schema places it.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaf {
    /// Names from the top-level field down to the leaf.
    pub path: Vec<String>,
    /// Its physical type.
    pub physical: Physical,
    /// FIXED_LEN_BYTE_ARRAY's width in bytes.
    pub type_length: Option<usize>,
    /// The definition level of a present value.
    pub max_def: u16,
    /// The repetition level of the innermost repeated field.
    pub max_rep: u16,
    /// The definition level at which an element of the innermost repeated field exists
    /// (0 without one): a level entry below it is an empty or missing list, not an element.
    pub slot_def: u16,
}

impl Leaf {
    /// The dotted path.
    pub fn dotted(&self) -> String {
        self.path.join(".")
    }
}

/// The leaves of the top-level fields `fields`, depth first.
pub fn leaves(fields: &[Node]) -> Vec<Leaf> {
    let mut out = Vec::new();
    for f in fields {
        walk(f, &mut Vec::new(), 0, 0, 0, &mut out);
    }
    out
}

fn walk(n: &Node, path: &mut Vec<String>, def: u16, rep: u16, slot: u16, out: &mut Vec<Leaf>) {
    let def = def + u16::from(n.repetition != Repetition::Required);
    let (rep, slot) = match n.repetition {
        Repetition::Repeated => (rep + 1, def),
        _ => (rep, slot),
    };
    path.push(n.name.clone());
    match &n.kind {
        Kind::Leaf(physical) => out.push(Leaf {
            path: path.clone(),
            physical: *physical,
            type_length: None,
            max_def: def,
            max_rep: rep,
            slot_def: slot,
        }),
        Kind::Group(children) => {
            for c in children {
                walk(c, path, def, rep, slot, out);
            }
        }
    }
    path.pop();
}

/// A column's values (present ones only, in order).
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// INT32.
    Int32(Vec<i32>),
    /// INT64.
    Int64(Vec<i64>),
    /// FLOAT.
    Float(Vec<f32>),
    /// DOUBLE.
    Double(Vec<f64>),
    /// BYTE_ARRAY or FIXED_LEN_BYTE_ARRAY: all bytes, and value `i` at
    /// `offsets[i]..offsets[i + 1]`.
    Bytes {
        /// The values' bytes, back to back.
        data: Vec<u8>,
        /// `len + 1` offsets into `data`.
        offsets: Vec<usize>,
    },
}

impl Values {
    /// No values of a physical type (`None` for types this module does not hold).
    pub fn empty(physical: Physical) -> Option<Self> {
        Some(match physical {
            Physical::Int32 => Self::Int32(Vec::new()),
            Physical::Int64 => Self::Int64(Vec::new()),
            Physical::Float => Self::Float(Vec::new()),
            Physical::Double => Self::Double(Vec::new()),
            Physical::ByteArray | Physical::FixedLenByteArray => Self::Bytes {
                data: Vec::new(),
                offsets: vec![0],
            },
            Physical::Boolean | Physical::Int96 => return None,
        })
    }

    /// Byte values from slices.
    pub fn bytes<'a>(items: impl IntoIterator<Item = &'a [u8]>) -> Self {
        let mut data = Vec::new();
        let mut offsets = vec![0];
        for b in items {
            data.extend_from_slice(b);
            offsets.push(data.len());
        }
        Self::Bytes { data, offsets }
    }

    /// How many values.
    pub fn len(&self) -> usize {
        match self {
            Self::Int32(v) => v.len(),
            Self::Int64(v) => v.len(),
            Self::Float(v) => v.len(),
            Self::Double(v) => v.len(),
            Self::Bytes { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether the values can be stored as `physical`.
    pub fn fits(&self, physical: Physical) -> bool {
        matches!(
            (self, physical),
            (Self::Int32(_), Physical::Int32)
                | (Self::Int64(_), Physical::Int64)
                | (Self::Float(_), Physical::Float)
                | (Self::Double(_), Physical::Double)
                | (
                    Self::Bytes { .. },
                    Physical::ByteArray | Physical::FixedLenByteArray
                )
        )
    }

    /// Value `i` of byte values.
    pub fn bytes_at(&self, i: usize) -> Option<&[u8]> {
        match self {
            Self::Bytes { data, offsets } => data.get(*offsets.get(i)?..*offsets.get(i + 1)?),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_round_trip_and_bad_ones_are_named() {
        for v in [0, 1, 127, 128, 300, u64::from(u32::MAX), u64::MAX] {
            let mut buf = Vec::new();
            write_varint(&mut buf, v);
            let mut pos = 0;
            assert_eq!(read_varint(&buf, &mut pos), Ok(v));
            assert_eq!(pos, buf.len());
        }
        assert_eq!(
            read_varint(&[0x80, 0x80], &mut 0),
            Err(VarintError::Truncated)
        );
        // u64::MAX is nine 0xff and a final 0x01; a final 0x02 would overflow.
        let mut over = vec![0xff; 9];
        over.push(0x02);
        assert_eq!(read_varint(&over, &mut 0), Err(VarintError::TooLong));
        assert_eq!(read_varint(&[0x80; 11], &mut 0), Err(VarintError::TooLong));
    }

    #[test]
    fn levels_follow_the_schema() {
        let schema = vec![
            Node::group(
                "image",
                Repetition::Optional,
                vec![
                    Node::leaf("bytes", Repetition::Optional, Physical::ByteArray),
                    Node::leaf("path", Repetition::Required, Physical::ByteArray),
                ],
            ),
            Node::list(
                "state",
                Node::leaf("element", Repetition::Optional, Physical::Float),
            ),
            Node::leaf("index", Repetition::Required, Physical::Int64),
        ];
        let l = leaves(&schema);
        let got: Vec<(String, u16, u16, u16)> = l
            .iter()
            .map(|l| (l.dotted(), l.max_def, l.max_rep, l.slot_def))
            .collect();
        assert_eq!(
            got,
            vec![
                ("image.bytes".to_string(), 2, 0, 0),
                ("image.path".to_string(), 1, 0, 0),
                ("state.list.element".to_string(), 3, 1, 2),
                ("index".to_string(), 0, 0, 0),
            ]
        );
    }
}
