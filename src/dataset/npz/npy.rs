//! The NPY array format (versions 1.0, 2.0 and 3.0), as far as rollout files need it: float32
//! and float64 arrays in C order, read into `f32`; float32 arrays written as version 1.0.
//!
//! A file is the magic `\x93NUMPY`, a major and a minor version byte, the header's length (u16
//! in version 1, u32 in versions 2 and 3, little-endian), the header — a Python dict literal
//! such as `{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }` padded with spaces and
//! ending in `\n` — and the values. Pure functions over bytes; no I/O.

/// The magic string every NPY file starts with.
pub const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// The longest header accepted (numpy's own reader stops at 10 000 bytes).
pub const MAX_HEADER_BYTES: usize = 1 << 16;
/// Bytes before the header in versions 2.0 and 3.0 (magic, version, u32 length), the most of
/// any version: reading this many plus [`MAX_HEADER_BYTES`] always covers the whole header.
pub const MAX_PREAMBLE_BYTES: usize = 12;

/// The element type of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// Little-endian float32 (`<f4`).
    F4,
    /// Little-endian float64 (`<f8`).
    F8,
}

impl Dtype {
    /// Bytes per value.
    pub fn size(self) -> u64 {
        match self {
            Dtype::F4 => 4,
            Dtype::F8 => 8,
        }
    }

    fn parse(descr: &str) -> Result<Dtype, String> {
        match descr {
            "<f4" | "f4" => Ok(Dtype::F4),
            "<f8" | "f8" => Ok(Dtype::F8),
            other => Err(format!(
                "dtype {other:?} is not float32 or float64 (`<f4` or `<f8`)"
            )),
        }
    }
}

/// A parsed NPY header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The element type.
    pub dtype: Dtype,
    /// Whether the values are in Fortran (column-major) order.
    pub fortran_order: bool,
    /// The shape; empty for a scalar.
    pub shape: Vec<u64>,
    /// Where the values start: the magic, version, length and header bytes.
    pub data_offset: usize,
}

impl Header {
    /// The number of values the shape holds, or `None` when the product overflows u64.
    pub fn values(&self) -> Option<u64> {
        self.shape
            .iter()
            .try_fold(1u64, |acc, &s| acc.checked_mul(s))
    }
}

/// Parses the header at the start of `bytes` (which may hold the whole file or only its first
/// [`MAX_PREAMBLE_BYTES`] + [`MAX_HEADER_BYTES`] bytes).
pub fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let rest = bytes
        .strip_prefix(MAGIC)
        .ok_or("not an NPY array (no \\x93NUMPY magic)")?;
    let (len, text_start) = match rest {
        [1, 0, a, b, ..] => (usize::from(u16::from_le_bytes([*a, *b])), 10),
        [2 | 3, 0, a, b, c, d, ..] => {
            let n = u32::from_le_bytes([*a, *b, *c, *d]);
            (usize::try_from(n).unwrap_or(usize::MAX), 12)
        }
        [major, minor, ..] => {
            return Err(format!(
                "NPY format version {major}.{minor} is not supported (1.0, 2.0 or 3.0)"
            ));
        }
        _ => return Err("truncated NPY preamble".into()),
    };
    if len > MAX_HEADER_BYTES {
        return Err(format!(
            "NPY header of {len} bytes is longer than the {MAX_HEADER_BYTES} accepted"
        ));
    }
    let end = text_start + len;
    let raw = bytes
        .get(text_start..end)
        .ok_or_else(|| format!("truncated NPY header (it claims {len} bytes)"))?;
    let text = std::str::from_utf8(raw).map_err(|_| "the NPY header is not text".to_string())?;
    let dict = parse_dict(text).map_err(|e| format!("bad NPY header {text:?}: {e}"))?;
    Ok(Header {
        dtype: Dtype::parse(&dict.descr)?,
        fortran_order: dict.fortran_order,
        shape: dict.shape,
        data_offset: end,
    })
}

/// The total length of an NPY file with header `h`: the header's end plus the values' bytes,
/// or `None` when it overflows.
pub fn total_len(h: &Header) -> Option<u64> {
    h.values()?
        .checked_mul(h.dtype.size())?
        .checked_add(u64::try_from(h.data_offset).ok()?)
}

/// The values of the whole NPY file `bytes` with header `h` (from [`parse_header`] on the same
/// bytes), as f32; the data must be exactly as long as the shape says.
pub fn decode_f32(bytes: &[u8], h: &Header) -> Result<Vec<f32>, String> {
    let data = bytes
        .get(h.data_offset..)
        .ok_or("the NPY data is missing")?;
    let want = h
        .values()
        .and_then(|n| n.checked_mul(h.dtype.size()))
        .ok_or_else(|| format!("shape {:?} overflows", h.shape))?;
    if data.len() as u64 != want {
        return Err(format!(
            "the data is {} bytes, shape {:?} of {:?} needs {want}",
            data.len(),
            h.shape,
            h.dtype
        ));
    }
    Ok(match h.dtype {
        Dtype::F4 => data
            .as_chunks::<4>()
            .0
            .iter()
            .map(|c| f32::from_le_bytes(*c))
            .collect(),
        Dtype::F8 => data
            .as_chunks::<8>()
            .0
            .iter()
            .map(|c| f64::from_le_bytes(*c) as f32)
            .collect(),
    })
}

/// An NPY version 1.0 file of float32 values in C order, padded as numpy pads it: the magic,
/// version, length and header together are a multiple of 64 bytes, the header ending in `\n`.
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Result<Vec<u8>, String> {
    let dims: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
    let tuple = match dims.as_slice() {
        [one] => format!("({one},)"),
        many => format!("({})", many.join(", ")),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
    let unpadded = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let len = u16::try_from(header.len())
        .map_err(|_| format!("the NPY header for shape {shape:?} is too long"))?;
    let mut out = Vec::with_capacity(10 + header.len() + 4 * data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// The three keys of a header dict.
struct Dict {
    descr: String,
    fortran_order: bool,
    shape: Vec<u64>,
}

/// A value of the header dict.
enum Value {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

/// A cursor over the header text.
struct Cursor<'a> {
    rest: &'a str,
}

impl<'a> Cursor<'a> {
    fn skip_ws(&mut self) {
        self.rest = self.rest.trim_start();
    }

    /// Skips whitespace and consumes `c` if it comes next.
    fn eat(&mut self, c: char) -> bool {
        self.skip_ws();
        match self.rest.strip_prefix(c) {
            Some(r) => {
                self.rest = r;
                true
            }
            None => false,
        }
    }

    fn expect(&mut self, c: char) -> Result<(), String> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(format!("expected `{c}` at {:?}", self.near()))
        }
    }

    fn near(&self) -> &'a str {
        let end = self
            .rest
            .char_indices()
            .nth(16)
            .map_or(self.rest.len(), |(i, _)| i);
        self.rest.get(..end).unwrap_or(self.rest)
    }

    /// A string literal in single or double quotes, without escapes.
    fn string(&mut self) -> Result<String, String> {
        self.skip_ws();
        let quote = match self.rest.chars().next() {
            Some(q @ ('\'' | '"')) => q,
            _ => return Err(format!("expected a string at {:?}", self.near())),
        };
        let body = &self.rest[quote.len_utf8()..];
        let end = body.find([quote, '\\']).ok_or("unterminated string")?;
        if body[end..].starts_with('\\') {
            return Err("escapes in strings are not supported".into());
        }
        self.rest = &body[end + quote.len_utf8()..];
        Ok(body[..end].to_string())
    }

    fn int(&mut self) -> Result<u64, String> {
        self.skip_ws();
        let end = self
            .rest
            .find(|c: char| !c.is_ascii_digit())
            .unwrap_or(self.rest.len());
        let digits = &self.rest[..end];
        if digits.is_empty() {
            return Err(format!("expected a dimension at {:?}", self.near()));
        }
        let n = digits
            .parse()
            .map_err(|_| format!("dimension {digits} is too large"))?;
        self.rest = &self.rest[end..];
        Ok(n)
    }

    /// `(a, b, …)`: a one-element tuple needs its trailing comma, as in Python.
    fn tuple(&mut self) -> Result<Vec<u64>, String> {
        self.expect('(')?;
        let mut out = Vec::new();
        loop {
            if self.eat(')') {
                return Ok(out);
            }
            out.push(self.int()?);
            if self.eat(',') {
                continue;
            }
            self.expect(')')?;
            if out.len() == 1 {
                return Err("`(n)` is not a tuple (write `(n,)`)".into());
            }
            return Ok(out);
        }
    }

    fn value(&mut self) -> Result<Value, String> {
        self.skip_ws();
        for (word, b) in [("True", true), ("False", false)] {
            if let Some(r) = self.rest.strip_prefix(word) {
                self.rest = r;
                return Ok(Value::Bool(b));
            }
        }
        match self.rest.chars().next() {
            Some('(') => self.tuple().map(Value::Tuple),
            Some('\'' | '"') => self.string().map(Value::Str),
            _ => Err(format!("unsupported value at {:?}", self.near())),
        }
    }
}

/// Parses `{'descr': …, 'fortran_order': …, 'shape': …}` (keys in any order, each once,
/// trailing comma allowed, only whitespace after the closing brace).
fn parse_dict(text: &str) -> Result<Dict, String> {
    let mut c = Cursor { rest: text };
    c.expect('{')?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    while !c.eat('}') {
        let key = c.string()?;
        c.expect(':')?;
        let value = c.value()?;
        let slot_taken = match (key.as_str(), value) {
            ("descr", Value::Str(s)) => descr.replace(s).is_some(),
            ("fortran_order", Value::Bool(b)) => fortran.replace(b).is_some(),
            ("shape", Value::Tuple(t)) => shape.replace(t).is_some(),
            ("descr" | "fortran_order" | "shape", _) => {
                return Err(format!("key {key:?} has a value of the wrong type"));
            }
            _ => return Err(format!("unexpected key {key:?}")),
        };
        if slot_taken {
            return Err(format!("key {key:?} appears twice"));
        }
        if !c.eat(',') {
            c.expect('}')?;
            break;
        }
    }
    c.skip_ws();
    if !c.rest.is_empty() {
        return Err(format!("unexpected {:?} after the dict", c.near()));
    }
    Ok(Dict {
        descr: descr.ok_or("key 'descr' is missing")?,
        fortran_order: fortran.ok_or("key 'fortran_order' is missing")?,
        shape: shape.ok_or("key 'shape' is missing")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(version: u8, dict: &str, data: &[u8]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&[version, 0]);
        if version == 1 {
            out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(dict.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn headers_numpy_writes_and_variants_parse() {
        let h = parse_header(&npy(
            1,
            "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }     \n",
            &[],
        ))
        .unwrap();
        assert_eq!(
            (h.dtype, h.fortran_order, h.shape.clone()),
            (Dtype::F4, false, vec![3, 4])
        );
        assert_eq!(h.values(), Some(12));
        // Version 2 (u32 length), double quotes, another key order, no trailing comma.
        let dict = r#"{"shape": (5,), "fortran_order": True, "descr": "<f8"}"#;
        let h = parse_header(&npy(2, dict, &[])).unwrap();
        assert_eq!(
            (h.dtype, h.fortran_order, h.shape.clone()),
            (Dtype::F8, true, vec![5])
        );
        assert_eq!(h.data_offset, 12 + dict.len());
        // A scalar, version 3, whitespace inside the tuple.
        let h = parse_header(&npy(
            3,
            "{ 'descr':'f4','fortran_order':False,'shape':( ) }\n",
            &[],
        ))
        .unwrap();
        assert!(h.shape.is_empty());
        assert_eq!(h.values(), Some(1));
        let h = parse_header(&npy(
            1,
            "{'descr': '<f4', 'fortran_order': False, 'shape': ( 2 , 3 , ), }",
            &[],
        ))
        .unwrap();
        assert_eq!(h.shape, vec![2, 3]);
    }

    #[test]
    fn bad_headers_are_errors_naming_the_problem() {
        let cases: &[(&[u8], &str)] = &[
            (b"", "magic"),
            (b"PK\x03\x04", "magic"),
            (b"\x93NUMPY\x01", "truncated"),
            (b"\x93NUMPY\x04\x00\x00\x00", "version 4.0"),
            (b"\x93NUMPY\x01\x00\xff\x00{}", "truncated NPY header"),
            (b"\x93NUMPY\x02\x00\xff\xff\xff\xff", "longer than"),
        ];
        for (bytes, want) in cases {
            let e = parse_header(bytes).unwrap_err();
            assert!(e.contains(want), "{bytes:?}: {e}");
        }
        let dicts = [
            (
                "{'descr': '<i8', 'fortran_order': False, 'shape': (3,), }",
                "\"<i8\" is not float32",
            ),
            (
                "{'descr': '>f4', 'fortran_order': False, 'shape': (3,), }",
                "\">f4\"",
            ),
            (
                "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (3,), }",
                "unsupported value",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (3), }",
                "not a tuple",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False}",
                "'shape' is missing",
            ),
            (
                "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': ()}",
                "twice",
            ),
            (
                "{'descr': '<f4', 'fortran_order': 0, 'shape': ()}",
                "unsupported value",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (-1,)}",
                "expected a dimension",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999999,)}",
                "too large",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (), 'x': ''}",
                "unexpected key",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': ()} x",
                "after the dict",
            ),
            (
                "{'descr': '<f4\\'', 'fortran_order': False, 'shape': ()}",
                "escapes",
            ),
            ("{'descr': '<f4", "unterminated"),
            ("garbage", "expected `{`"),
            ("{'descr' '<f4'}", "expected `:`"),
        ];
        for (dict, want) in dicts {
            let e = parse_header(&npy(1, dict, &[])).unwrap_err();
            assert!(e.contains(want), "{dict}: {e}");
        }
        let e = parse_header(&npy(1, "{\u{e9}}", &[])).unwrap_err();
        assert!(e.contains("expected a string"), "{e}");
        let mut bad = npy(1, "{}", &[]);
        bad[10] = 0xff;
        assert!(parse_header(&bad).unwrap_err().contains("not text"));
    }

    #[test]
    fn encode_pads_like_numpy_and_decodes_back() {
        for shape in [vec![5], vec![3, 4], vec![2, 3, 4], vec![0, 7]] {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|i| i as f32 * 0.25 - 1.0).collect();
            let bytes = encode_f32(&shape, &data).unwrap();
            let h = parse_header(&bytes).unwrap();
            assert_eq!(h.data_offset % 64, 0, "{shape:?}");
            assert_eq!(bytes[h.data_offset - 1], b'\n');
            assert_eq!(h.shape, shape.iter().map(|&s| s as u64).collect::<Vec<_>>());
            assert_eq!(total_len(&h), Some(bytes.len() as u64));
            assert_eq!(decode_f32(&bytes, &h).unwrap(), data);
        }
        let bytes = encode_f32(&[5], &[0.0; 5]).unwrap();
        assert!(String::from_utf8_lossy(&bytes).contains("'shape': (5,), }"));
    }

    #[test]
    fn data_must_match_the_shape_exactly() {
        let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }";
        let good = npy(
            1,
            dict,
            &[1.5f64.to_le_bytes(), (-2.0f64).to_le_bytes()].concat(),
        );
        let h = parse_header(&good).unwrap();
        assert_eq!(decode_f32(&good, &h).unwrap(), vec![1.5, -2.0]);
        for cut in [1, 8] {
            let e = decode_f32(&good[..good.len() - cut], &h).unwrap_err();
            assert!(e.contains("needs 16"), "{e}");
        }
        let mut long = good.clone();
        long.push(0);
        assert!(decode_f32(&long, &h).unwrap_err().contains("17 bytes"));
        let huge = npy(
            1,
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
            &[],
        );
        let h = parse_header(&huge).unwrap();
        assert_eq!((h.values(), total_len(&h)), (None, None));
        assert!(decode_f32(&huge, &h).unwrap_err().contains("overflows"));
    }
}
