//! Thrift's compact protocol, the encoding of parquet's footer and page headers: a generic
//! decoder into a tree of [`Value`]s (every field kept by id, unknown ones included, so readers
//! pick what they need), and an encoder that writes fields as it is told.

use super::{ParquetError, VarintError, read_varint, write_varint};

/// Compact-protocol type codes.
mod code {
    pub const STOP: u8 = 0;
    pub const TRUE: u8 = 1;
    pub const FALSE: u8 = 2;
    pub const BYTE: u8 = 3;
    pub const I16: u8 = 4;
    pub const I32: u8 = 5;
    pub const I64: u8 = 6;
    pub const DOUBLE: u8 = 7;
    pub const BINARY: u8 = 8;
    pub const LIST: u8 = 9;
    pub const SET: u8 = 10;
    pub const MAP: u8 = 11;
    pub const STRUCT: u8 = 12;
}

/// Deepest nesting of structs, lists and maps a decoder follows.
const MAX_DEPTH: usize = 64;

/// One decoded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A boolean.
    Bool(bool),
    /// An integer of any width (byte, i16, i32, i64).
    Int(i64),
    /// A double.
    Double(f64),
    /// A binary or string.
    Binary(Vec<u8>),
    /// A list or set.
    List(Vec<Value>),
    /// A map's pairs.
    Map(Vec<(Value, Value)>),
    /// A struct.
    Struct(Struct),
}

/// A struct's fields by id, in the order read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Struct(pub Vec<(i16, Value)>);

impl Struct {
    /// The field `id`, if present.
    pub fn get(&self, id: i16) -> Option<&Value> {
        self.0.iter().find(|(i, _)| *i == id).map(|(_, v)| v)
    }

    /// The integer field `id`, if present and an integer.
    pub fn int(&self, id: i16) -> Option<i64> {
        match self.get(id) {
            Some(Value::Int(v)) => Some(*v),
            _ => None,
        }
    }

    /// The integer field `id` of `what`, or an error naming both.
    pub fn req_int(&self, id: i16, what: &str) -> Result<i64, ParquetError> {
        self.int(id)
            .ok_or_else(|| ParquetError::meta(format!("{what}: integer field {id} is missing")))
    }

    /// The boolean field `id`, if present.
    pub fn bool(&self, id: i16) -> Option<bool> {
        match self.get(id) {
            Some(Value::Bool(v)) => Some(*v),
            _ => None,
        }
    }

    /// The binary field `id`, if present.
    pub fn binary(&self, id: i16) -> Option<&[u8]> {
        match self.get(id) {
            Some(Value::Binary(v)) => Some(v),
            _ => None,
        }
    }

    /// The struct field `id`, if present.
    pub fn child(&self, id: i16) -> Option<&Struct> {
        match self.get(id) {
            Some(Value::Struct(s)) => Some(s),
            _ => None,
        }
    }

    /// The list field `id`, if present.
    pub fn list(&self, id: i16) -> Option<&[Value]> {
        match self.get(id) {
            Some(Value::List(v)) => Some(v),
            _ => None,
        }
    }
}

/// A decoder over a byte slice; [`Decoder::pos`] tells how much it consumed.
#[derive(Debug)]
pub struct Decoder<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Decoder<'a> {
    /// A decoder at the start of `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes consumed so far.
    pub fn pos(&self) -> usize {
        self.pos
    }

    fn eof(&self) -> ParquetError {
        ParquetError::meta(format!("thrift data ends early (at byte {})", self.pos))
    }

    fn byte(&mut self) -> Result<u8, ParquetError> {
        let b = *self.buf.get(self.pos).ok_or_else(|| self.eof())?;
        self.pos += 1;
        Ok(b)
    }

    fn varint(&mut self) -> Result<u64, ParquetError> {
        read_varint(self.buf, &mut self.pos).map_err(|e| match e {
            VarintError::Truncated => self.eof(),
            VarintError::TooLong => {
                ParquetError::meta(format!("thrift varint too long (at byte {})", self.pos))
            }
        })
    }

    fn zigzag(&mut self) -> Result<i64, ParquetError> {
        let v = self.varint()?;
        Ok((v >> 1) as i64 ^ -((v & 1) as i64))
    }

    fn bytes(&mut self) -> Result<&'a [u8], ParquetError> {
        let n = usize::try_from(self.varint()?).map_err(|_| self.eof())?;
        let end = self.pos.checked_add(n).ok_or_else(|| self.eof())?;
        let s = self.buf.get(self.pos..end).ok_or_else(|| self.eof())?;
        self.pos = end;
        Ok(s)
    }

    /// Reads one struct (up to and including its stop byte).
    pub fn read_struct(&mut self) -> Result<Struct, ParquetError> {
        self.struct_at(0)
    }

    fn struct_at(&mut self, depth: usize) -> Result<Struct, ParquetError> {
        if depth > MAX_DEPTH {
            return Err(ParquetError::meta("thrift nesting too deep"));
        }
        let mut fields = Vec::new();
        let mut last: i16 = 0;
        loop {
            let b = self.byte()?;
            if b == code::STOP {
                return Ok(Struct(fields));
            }
            let ty = b & 0x0f;
            let delta = b >> 4;
            let id = if delta == 0 {
                i16::try_from(self.zigzag()?)
                    .map_err(|_| ParquetError::meta("thrift field id out of range"))?
            } else {
                last.checked_add(i16::from(delta))
                    .ok_or_else(|| ParquetError::meta("thrift field id out of range"))?
            };
            last = id;
            let v = match ty {
                code::TRUE => Value::Bool(true),
                code::FALSE => Value::Bool(false),
                _ => self.value(ty, depth + 1)?,
            };
            fields.push((id, v));
        }
    }

    fn value(&mut self, ty: u8, depth: usize) -> Result<Value, ParquetError> {
        Ok(match ty {
            code::TRUE | code::FALSE => Value::Bool(self.byte()? == code::TRUE),
            code::BYTE => Value::Int(i64::from(self.byte()? as i8)),
            code::I16 | code::I32 | code::I64 => Value::Int(self.zigzag()?),
            code::DOUBLE => {
                let end = self.pos + 8;
                let b = self.buf.get(self.pos..end).ok_or_else(|| self.eof())?;
                self.pos = end;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                Value::Double(f64::from_le_bytes(a))
            }
            code::BINARY => Value::Binary(self.bytes()?.to_vec()),
            code::LIST | code::SET => self.list(depth)?,
            code::MAP => self.map(depth)?,
            code::STRUCT => Value::Struct(self.struct_at(depth)?),
            other => {
                return Err(ParquetError::meta(format!(
                    "thrift type code {other} at byte {}",
                    self.pos
                )));
            }
        })
    }

    /// Elements left to read can't outnumber the bytes left (each takes at least one).
    fn check_count(&self, n: u64) -> Result<usize, ParquetError> {
        let left = (self.buf.len() - self.pos) as u64;
        if n > left {
            return Err(ParquetError::meta(format!(
                "thrift collection of {n} elements in {left} bytes"
            )));
        }
        Ok(n as usize)
    }

    fn list(&mut self, depth: usize) -> Result<Value, ParquetError> {
        if depth > MAX_DEPTH {
            return Err(ParquetError::meta("thrift nesting too deep"));
        }
        let h = self.byte()?;
        let short = u64::from(h >> 4);
        let n = if short == 15 { self.varint()? } else { short };
        let n = self.check_count(n)?;
        let ty = h & 0x0f;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            out.push(self.value(ty, depth + 1)?);
        }
        Ok(Value::List(out))
    }

    fn map(&mut self, depth: usize) -> Result<Value, ParquetError> {
        if depth > MAX_DEPTH {
            return Err(ParquetError::meta("thrift nesting too deep"));
        }
        let n = self.varint()?;
        if n == 0 {
            return Ok(Value::Map(Vec::new()));
        }
        let n = self.check_count(n)?;
        let kv = self.byte()?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let k = self.value(kv >> 4, depth + 1)?;
            let v = self.value(kv & 0x0f, depth + 1)?;
            out.push((k, v));
        }
        Ok(Value::Map(out))
    }
}

/// An encoder: fields are written in the order called, structs opened and closed explicitly.
#[derive(Debug, Default)]
pub struct Encoder {
    buf: Vec<u8>,
    /// The last field id of each open struct (the outermost first).
    last: Vec<i16>,
}

impl Encoder {
    /// An encoder with the outermost struct open.
    pub fn new() -> Self {
        Self {
            buf: Vec::new(),
            last: vec![0],
        }
    }

    /// Closes the outermost struct and returns the bytes.
    pub fn finish(mut self) -> Vec<u8> {
        self.buf.push(code::STOP);
        self.buf
    }

    fn varint(&mut self, v: u64) {
        write_varint(&mut self.buf, v);
    }

    fn zigzag(&mut self, v: i64) {
        self.varint(((v << 1) ^ (v >> 63)) as u64);
    }

    fn header(&mut self, id: i16, ty: u8) {
        let last = self.last.last().copied().unwrap_or(0);
        let delta = i32::from(id) - i32::from(last);
        if (1..=15).contains(&delta) {
            self.buf.push(((delta as u8) << 4) | ty);
        } else {
            self.buf.push(ty);
            self.zigzag(i64::from(id));
        }
        if let Some(l) = self.last.last_mut() {
            *l = id;
        }
    }

    /// An i32 field.
    pub fn i32(&mut self, id: i16, v: i32) {
        self.header(id, code::I32);
        self.zigzag(i64::from(v));
    }

    /// An i16 field.
    pub fn i16(&mut self, id: i16, v: i16) {
        self.header(id, code::I16);
        self.zigzag(i64::from(v));
    }

    /// An i64 field.
    pub fn i64(&mut self, id: i16, v: i64) {
        self.header(id, code::I64);
        self.zigzag(v);
    }

    /// A binary or string field.
    pub fn binary(&mut self, id: i16, v: &[u8]) {
        self.header(id, code::BINARY);
        self.varint(v.len() as u64);
        self.buf.extend_from_slice(v);
    }

    /// Opens a struct field; close it with [`Encoder::end`].
    pub fn begin(&mut self, id: i16) {
        self.header(id, code::STRUCT);
        self.last.push(0);
    }

    /// Closes the innermost open struct (a struct field or a list element).
    pub fn end(&mut self) {
        self.buf.push(code::STOP);
        self.last.pop();
    }

    fn list_header(&mut self, id: i16, ty: u8, n: usize) {
        self.header(id, code::LIST);
        if n < 15 {
            self.buf.push(((n as u8) << 4) | ty);
        } else {
            self.buf.push(0xf0 | ty);
            self.varint(n as u64);
        }
    }

    /// A list of i32.
    pub fn i32_list(&mut self, id: i16, v: &[i32]) {
        self.list_header(id, code::I32, v.len());
        for &x in v {
            self.zigzag(i64::from(x));
        }
    }

    /// A list of strings.
    pub fn string_list(&mut self, id: i16, v: &[&str]) {
        self.list_header(id, code::BINARY, v.len());
        for x in v {
            self.varint(x.len() as u64);
            self.buf.extend_from_slice(x.as_bytes());
        }
    }

    /// Opens a list of `n` structs; open each element with [`Encoder::element`] and close it
    /// with [`Encoder::end`].
    pub fn struct_list(&mut self, id: i16, n: usize) {
        self.list_header(id, code::STRUCT, n);
    }

    /// Opens the next struct element of a list.
    pub fn element(&mut self) {
        self.last.push(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_structs_decode_field_for_field() {
        let mut e = Encoder::new();
        e.i32(1, -7);
        e.i64(3, 1 << 40);
        e.binary(4, b"name");
        e.begin(20); // a long jump: the id is written in full
        e.i16(1, 300);
        e.end();
        e.i32_list(21, &[0, 3, -1]);
        e.string_list(22, &["a"; 20]);
        e.struct_list(23, 2);
        for k in 0..2 {
            e.element();
            e.i32(2, k);
            e.end();
        }
        let bytes = e.finish();
        let mut d = Decoder::new(&bytes);
        let s = d.read_struct().unwrap();
        assert_eq!(d.pos(), bytes.len());
        assert_eq!(s.int(1), Some(-7));
        assert_eq!(s.int(3), Some(1 << 40));
        assert_eq!(s.binary(4), Some(&b"name"[..]));
        assert_eq!(s.child(20).and_then(|c| c.int(1)), Some(300));
        assert_eq!(
            s.list(21).unwrap(),
            &[Value::Int(0), Value::Int(3), Value::Int(-1)]
        );
        assert_eq!(s.list(22).unwrap().len(), 20);
        let elems = s.list(23).unwrap();
        assert_eq!(elems.len(), 2);
        assert!(matches!(&elems[1], Value::Struct(x) if x.int(2) == Some(1)));
    }

    #[test]
    fn bad_thrift_is_an_error() {
        // Truncated, a huge list count, a bad type code, endless nesting.
        for bytes in [
            &[0x15][..],
            &[0x19, 0xf5, 0xff, 0xff, 0xff, 0x0f],
            &[0x1d, 0x00],
            &[0x1c; 200],
            &[
                0x16, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01,
            ],
        ] {
            assert!(Decoder::new(bytes).read_struct().is_err(), "{bytes:?}");
        }
    }
}
