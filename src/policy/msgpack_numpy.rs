//! openpi's msgpack-numpy encoding (SPEC §6): an array is the msgpack map
//! `{"__ndarray__": true, "data": <bin, C order>, "dtype": "<f4" | "|u1" | …, "shape": [...]}`
//! whose four marker keys are msgpack **bin** (Python `bytes`), not str. Numpy scalars travel as
//! `{"__npgeneric__": true, "data": <value>, "dtype": ...}`.
//!
//! Encoding always writes bin keys (what `openpi_client.msgpack_numpy.unpackb` requires);
//! decoding accepts bin or str keys.

use rmpv::Value;

/// Errors from decoding msgpack-numpy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// The bytes are not one complete msgpack value.
    #[error("not valid msgpack: {detail}")]
    NotMsgpack {
        /// The decoder's error.
        detail: String,
    },
    /// Bytes left over after the first msgpack value.
    #[error("{extra} trailing bytes after the msgpack value")]
    TrailingBytes {
        /// How many bytes are left.
        extra: usize,
    },
    /// A `__ndarray__` map misses a field or has the wrong type.
    #[error("bad ndarray: field `{field}` {problem}")]
    BadArray {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A dtype we do not handle.
    #[error("unsupported dtype `{dtype}`")]
    UnsupportedDtype {
        /// The dtype string, e.g. `<c8`.
        dtype: String,
    },
    /// `data` length does not match shape × itemsize.
    #[error("ndarray data has {actual} bytes, shape {shape:?} with dtype {dtype} needs {expected}")]
    SizeMismatch {
        /// The array's dtype string.
        dtype: String,
        /// The array's shape.
        shape: Vec<usize>,
        /// Bytes the shape and dtype need.
        expected: usize,
        /// Bytes present.
        actual: usize,
    },
}

/// Element types we read and write (little-endian or byte-sized).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `uint8`.
    U8,
    /// `int8`.
    I8,
    /// `bool`, one byte.
    Bool,
    /// `int32`.
    I32,
    /// `int64`.
    I64,
    /// `float16`.
    F16,
    /// `float32`.
    F32,
    /// `float64`.
    F64,
}

impl Dtype {
    /// numpy's `dtype.str`.
    pub fn as_numpy(self) -> &'static str {
        match self {
            Dtype::U8 => "|u1",
            Dtype::I8 => "|i1",
            Dtype::Bool => "|b1",
            Dtype::I32 => "<i4",
            Dtype::I64 => "<i8",
            Dtype::F16 => "<f2",
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
        }
    }

    /// Parses numpy's `dtype.str` (native `=` is taken as little-endian).
    pub fn from_numpy(s: &str) -> Result<Self, CodecError> {
        let t = s.trim_start_matches(['<', '|', '=']);
        Ok(match t {
            "u1" => Dtype::U8,
            "i1" => Dtype::I8,
            "b1" => Dtype::Bool,
            "i4" => Dtype::I32,
            "i8" => Dtype::I64,
            "f2" => Dtype::F16,
            "f4" => Dtype::F32,
            "f8" => Dtype::F64,
            _ => {
                return Err(CodecError::UnsupportedDtype {
                    dtype: s.to_string(),
                });
            }
        })
        .and_then(|d| {
            if s.starts_with('>') {
                Err(CodecError::UnsupportedDtype {
                    dtype: s.to_string(),
                })
            } else {
                Ok(d)
            }
        })
    }

    /// Bytes per element.
    pub fn itemsize(self) -> usize {
        match self {
            Dtype::U8 | Dtype::I8 | Dtype::Bool => 1,
            Dtype::F16 => 2,
            Dtype::I32 | Dtype::F32 => 4,
            Dtype::I64 | Dtype::F64 => 8,
        }
    }
}

/// A numpy array as raw little-endian bytes in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// Element type.
    pub dtype: Dtype,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// The elements, little-endian, C order.
    pub data: Vec<u8>,
}

impl NdArray {
    /// An f32 array.
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> Self {
        let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Self {
            dtype: Dtype::F32,
            shape,
            data,
        }
    }

    /// A u8 array (images).
    pub fn from_u8(shape: Vec<usize>, values: Vec<u8>) -> Self {
        Self {
            dtype: Dtype::U8,
            shape,
            data: values,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// True when the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Elements converted to f32 (from any numeric dtype).
    pub fn to_f32(&self) -> Vec<f32> {
        let d = &self.data;
        match self.dtype {
            Dtype::U8 | Dtype::Bool => d.iter().map(|&v| f32::from(v)).collect(),
            Dtype::I8 => d.iter().map(|&v| f32::from(v as i8)).collect(),
            Dtype::I32 => d
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32)
                .collect(),
            Dtype::I64 => d
                .chunks_exact(8)
                .map(|c| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(c);
                    i64::from_le_bytes(b) as f32
                })
                .collect(),
            Dtype::F16 => d
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            Dtype::F32 => d
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => d
                .chunks_exact(8)
                .map(|c| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(c);
                    f64::from_le_bytes(b) as f32
                })
                .collect(),
        }
    }
}

const K_NDARRAY: &[u8] = b"__ndarray__";
const K_NPGENERIC: &[u8] = b"__npgeneric__";
const K_DATA: &[u8] = b"data";
const K_DTYPE: &[u8] = b"dtype";
const K_SHAPE: &[u8] = b"shape";

/// The msgpack value of an array, with bin marker keys.
pub fn encode_array(array: &NdArray) -> Value {
    Value::Map(vec![
        (Value::Binary(K_NDARRAY.to_vec()), Value::Boolean(true)),
        (
            Value::Binary(K_DATA.to_vec()),
            Value::Binary(array.data.clone()),
        ),
        (
            Value::Binary(K_DTYPE.to_vec()),
            Value::from(array.dtype.as_numpy()),
        ),
        (
            Value::Binary(K_SHAPE.to_vec()),
            Value::Array(array.shape.iter().map(|&s| Value::from(s as u64)).collect()),
        ),
    ])
}

/// True when `key` is the marker `name` as bin (or, leniently, str).
fn key_is(key: &Value, name: &[u8]) -> bool {
    match key {
        Value::Binary(b) => b.as_slice() == name,
        Value::String(s) => s.as_bytes() == name,
        _ => false,
    }
}

/// Looks a field up in a msgpack map by a bin or str key.
pub fn map_get<'a>(map: &'a [(Value, Value)], name: &str) -> Option<&'a Value> {
    map.iter()
        .find(|(k, _)| key_is(k, name.as_bytes()))
        .map(|(_, v)| v)
}

fn field<'a>(map: &'a [(Value, Value)], name: &'static [u8]) -> Result<&'a Value, CodecError> {
    map.iter()
        .find(|(k, _)| key_is(k, name))
        .map(|(_, v)| v)
        .ok_or(CodecError::BadArray {
            field: match name {
                K_DATA => "data",
                K_DTYPE => "dtype",
                _ => "shape",
            },
            problem: "is missing".into(),
        })
}

/// Decodes `value` when it is a `__ndarray__` map; `Ok(None)` for any other value.
pub fn decode_array(value: &Value) -> Result<Option<NdArray>, CodecError> {
    let Value::Map(map) = value else {
        return Ok(None);
    };
    if !map
        .iter()
        .any(|(k, v)| key_is(k, K_NDARRAY) && v.as_bool() == Some(true))
    {
        return Ok(None);
    }
    let data = match field(map, K_DATA)? {
        Value::Binary(b) => b.clone(),
        other => {
            return Err(CodecError::BadArray {
                field: "data",
                problem: format!("is {other} instead of bytes"),
            });
        }
    };
    let dtype_str = match field(map, K_DTYPE)? {
        Value::String(s) => s.as_str().unwrap_or_default().to_string(),
        Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
        other => {
            return Err(CodecError::BadArray {
                field: "dtype",
                problem: format!("is {other} instead of a string"),
            });
        }
    };
    let dtype = Dtype::from_numpy(&dtype_str)?;
    let shape = match field(map, K_SHAPE)? {
        Value::Array(items) => items
            .iter()
            .map(|v| {
                v.as_u64()
                    .and_then(|n| usize::try_from(n).ok())
                    .ok_or(CodecError::BadArray {
                        field: "shape",
                        problem: format!("holds {v}, not a non-negative integer"),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?,
        other => {
            return Err(CodecError::BadArray {
                field: "shape",
                problem: format!("is {other} instead of a list"),
            });
        }
    };
    let expected = shape
        .iter()
        .try_fold(dtype.itemsize(), |acc, &s| acc.checked_mul(s))
        .ok_or(CodecError::BadArray {
            field: "shape",
            problem: format!("{shape:?} overflows"),
        })?;
    if expected != data.len() {
        return Err(CodecError::SizeMismatch {
            dtype: dtype_str,
            shape,
            expected,
            actual: data.len(),
        });
    }
    Ok(Some(NdArray { dtype, shape, data }))
}

/// Replaces a `__npgeneric__` scalar by its plain value; other values pass through.
pub fn unwrap_generic(value: &Value) -> &Value {
    if let Value::Map(map) = value
        && map.iter().any(|(k, _)| key_is(k, K_NPGENERIC))
        && let Some(v) = map.iter().find(|(k, _)| key_is(k, K_DATA)).map(|(_, v)| v)
    {
        return v;
    }
    value
}

/// Serialises one msgpack value.
pub fn pack(value: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut out, value);
    out
}

/// Most msgpack values one frame may hold (an observation or a reply holds a few dozen; an
/// array's data is one `bin` value). Bounds the decoded tree to about 32 bytes a value.
pub const MAX_VALUES: usize = 1 << 20;

/// The size of a length field of `n` bytes at `pos`.
fn be_len(bytes: &[u8], pos: usize, n: usize) -> Option<usize> {
    let field = bytes.get(pos..pos.checked_add(n)?)?;
    Some(
        field
            .iter()
            .fold(0usize, |acc, &b| (acc << 8) | usize::from(b)),
    )
}

/// Walks one msgpack value without allocating, before anything is decoded: every length it
/// claims must fit in the bytes that are left, and it holds at most [`MAX_VALUES`] values.
/// Returns how many bytes the value spans.
fn skim(bytes: &[u8]) -> Result<usize, CodecError> {
    let truncated = |pos: usize| CodecError::NotMsgpack {
        detail: format!(
            "truncated or oversized value at byte {pos} of {}",
            bytes.len()
        ),
    };
    let (mut pos, mut pending, mut count) = (0usize, 1usize, 0usize);
    while pending > 0 {
        pending -= 1;
        count += 1;
        if count > MAX_VALUES {
            return Err(CodecError::NotMsgpack {
                detail: format!("more than {MAX_VALUES} values"),
            });
        }
        let start = pos;
        let b = *bytes.get(pos).ok_or_else(|| truncated(start))?;
        pos += 1;
        let len = |n: usize| be_len(bytes, pos, n).ok_or_else(|| truncated(start));
        // (header bytes after the marker, payload bytes, child values)
        let (head, payload, children) = match b {
            0x00..=0x7f | 0xc0 | 0xc2 | 0xc3 | 0xe0..=0xff => (0, 0, 0),
            0x80..=0x8f => (0, 0, 2 * usize::from(b & 0x0f)),
            0x90..=0x9f => (0, 0, usize::from(b & 0x0f)),
            0xa0..=0xbf => (0, usize::from(b & 0x1f), 0),
            0xc4 | 0xd9 => (1, len(1)?, 0),
            0xc5 | 0xda => (2, len(2)?, 0),
            0xc6 | 0xdb => (4, len(4)?, 0),
            0xc7 => (1, len(1)? + 1, 0),
            0xc8 => (2, len(2)? + 1, 0),
            0xc9 => (4, len(4)?.saturating_add(1), 0),
            0xcc | 0xd0 => (0, 1, 0),
            0xcd | 0xd1 => (0, 2, 0),
            0xca | 0xce | 0xd2 => (0, 4, 0),
            0xcb | 0xcf | 0xd3 => (0, 8, 0),
            0xd4 => (0, 2, 0),
            0xd5 => (0, 3, 0),
            0xd6 => (0, 5, 0),
            0xd7 => (0, 9, 0),
            0xd8 => (0, 17, 0),
            0xdc => (2, 0, len(2)?),
            0xdd => (4, 0, len(4)?),
            0xde => (2, 0, 2 * len(2)?),
            0xdf => (4, 0, len(4)?.saturating_mul(2)),
            0xc1 => {
                return Err(CodecError::NotMsgpack {
                    detail: format!("reserved marker 0xc1 at byte {start}"),
                });
            }
        };
        pos = pos
            .checked_add(head)
            .and_then(|p| p.checked_add(payload))
            .filter(|&p| p <= bytes.len())
            .ok_or_else(|| truncated(start))?;
        // Every child takes at least one byte.
        pending = pending
            .checked_add(children)
            .filter(|&n| n <= bytes.len() - pos)
            .ok_or_else(|| truncated(start))?;
    }
    Ok(pos)
}

/// Parses exactly one msgpack value from `bytes`. The bytes are first walked without
/// allocating (see [`MAX_VALUES`]), so memory stays bounded whatever they claim.
pub fn unpack(bytes: &[u8]) -> Result<Value, CodecError> {
    let span = skim(bytes)?;
    if span < bytes.len() {
        return Err(CodecError::TrailingBytes {
            extra: bytes.len() - span,
        });
    }
    let mut rd = bytes;
    let value = rmpv::decode::read_value_with_max_depth(&mut rd, 64).map_err(|e| {
        CodecError::NotMsgpack {
            detail: e.to_string(),
        }
    })?;
    if !rd.is_empty() {
        return Err(CodecError::TrailingBytes { extra: rd.len() });
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_round_trip_with_bin_keys_on_the_wire() {
        let arr = NdArray::from_f32(vec![2, 3], &[1.0, -2.0, 3.5, 0.0, 1e-3, 7.0]);
        let bytes = pack(&Value::Map(vec![(
            Value::from("actions"),
            encode_array(&arr),
        )]));
        // 0xc4 = bin8 with length 11, followed by "__ndarray__".
        let mut marker = vec![0xc4, 11];
        marker.extend_from_slice(b"__ndarray__");
        assert!(bytes.windows(marker.len()).any(|w| w == marker.as_slice()));
        for key in [&b"data"[..], b"dtype", b"shape"] {
            let mut m = vec![0xc4, key.len() as u8];
            m.extend_from_slice(key);
            assert!(bytes.windows(m.len()).any(|w| w == m.as_slice()), "{key:?}");
        }
        // The str form (0xab = fixstr of 11) must not appear.
        let mut str_marker = vec![0xab];
        str_marker.extend_from_slice(b"__ndarray__");
        assert!(
            !bytes
                .windows(str_marker.len())
                .any(|w| w == str_marker.as_slice())
        );
        // "<f4" is a str value.
        assert!(bytes.windows(4).any(|w| w == [0xa3, b'<', b'f', b'4']));

        let back = unpack(&bytes).unwrap();
        let inner = map_get(back.as_map().unwrap(), "actions").unwrap();
        let dec = decode_array(inner).unwrap().unwrap();
        assert_eq!(dec, arr);
        assert_eq!(dec.to_f32(), vec![1.0, -2.0, 3.5, 0.0, 1e-3, 7.0]);
    }

    #[test]
    fn decodes_f64_and_str_keys() {
        let data: Vec<u8> = [0.5f64, -1.25]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let v = Value::Map(vec![
            (Value::from("__ndarray__"), Value::Boolean(true)),
            (Value::from("data"), Value::Binary(data)),
            (Value::from("dtype"), Value::from("<f8")),
            (Value::from("shape"), Value::Array(vec![Value::from(2)])),
        ]);
        let a = decode_array(&v).unwrap().unwrap();
        assert_eq!(a.dtype, Dtype::F64);
        assert_eq!(a.to_f32(), vec![0.5, -1.25]);
    }

    #[test]
    fn size_mismatch_and_garbage_are_errors() {
        let mut arr = encode_array(&NdArray::from_u8(vec![2, 2, 3], vec![0; 12]));
        if let Value::Map(m) = &mut arr {
            m[1].1 = Value::Binary(vec![0; 11]);
        }
        assert!(matches!(
            decode_array(&arr),
            Err(CodecError::SizeMismatch {
                expected: 12,
                actual: 11,
                ..
            })
        ));
        assert!(matches!(
            unpack(&[0x92, 0x01]),
            Err(CodecError::NotMsgpack { .. })
        ));
        assert!(matches!(
            unpack(&[0x01, 0x02]),
            Err(CodecError::TrailingBytes { extra: 1 })
        ));
        assert!(matches!(
            Dtype::from_numpy(">f4"),
            Err(CodecError::UnsupportedDtype { .. })
        ));
    }

    #[test]
    fn non_arrays_pass_through() {
        assert_eq!(decode_array(&Value::from(3)).unwrap(), None);
        let g = Value::Map(vec![
            (
                Value::Binary(b"__npgeneric__".to_vec()),
                Value::Boolean(true),
            ),
            (Value::Binary(b"data".to_vec()), Value::F64(2.5)),
            (Value::Binary(b"dtype".to_vec()), Value::from("<f8")),
        ]);
        assert_eq!(unwrap_generic(&g).as_f64(), Some(2.5));
    }
}
