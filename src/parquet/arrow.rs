//! The `ARROW:schema` key of a parquet file's metadata: the Arrow schema the columns stand for,
//! as pyarrow and arrow-rs write it (an Arrow IPC `Schema` message, base64). Readers take
//! types parquet cannot say from it: with it a `LIST` column reads back as
//! `fixed_size_list<element: float>[8]`, not as a variable list.
//!
//! The message is a flatbuffer, written front to back: every table's vtable just before it,
//! its children after it, so every offset points forward and every scalar sits at its own
//! alignment from the start of the buffer (what the flatbuffers verifier checks).

use base64::Engine as _;

/// An Arrow data type, as far as LeRobot's columns need one.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrowType {
    /// `binary`.
    Binary,
    /// `string` (UTF-8).
    Utf8,
    /// `float` (32-bit).
    Float32,
    /// `int64`.
    Int64,
    /// `struct<...>`.
    Struct(Vec<ArrowField>),
    /// `fixed_size_list<item>[n]`.
    FixedSizeList(Box<ArrowField>, i32),
}

/// A named, possibly nullable Arrow field.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrowField {
    /// The field's name.
    pub name: String,
    /// Whether it may be null.
    pub nullable: bool,
    /// Its type.
    pub data_type: ArrowType,
}

impl ArrowField {
    /// A nullable field (what pyarrow makes by default).
    pub fn new(name: &str, data_type: ArrowType) -> Self {
        ArrowField {
            name: name.to_owned(),
            nullable: true,
            data_type,
        }
    }
}

/// The value of the `ARROW:schema` metadata key for `fields` and the schema's key-value
/// `metadata`: base64 of the continuation marker, the message length and the
/// `Message { version: V5, header: Schema }` flatbuffer. pyarrow takes a file's schema
/// metadata from here when the key is present, so `metadata` should repeat the file's other
/// keys.
pub fn schema_metadata(fields: &[ArrowField], metadata: &[(&str, &str)]) -> String {
    let key_values = metadata
        .iter()
        .map(|(k, v)| {
            Obj::Table(vec![
                (0, Val::Off(Obj::Str((*k).to_owned()))),
                (1, Val::Off(Obj::Str((*v).to_owned()))),
            ])
        })
        .collect();
    let schema = Obj::Table(vec![
        (0, Val::I16(0)), // endianness: little
        (1, Val::Off(Obj::Vec(fields.iter().map(field).collect()))),
        (2, Val::Off(Obj::Vec(key_values))),
    ]);
    let message = Obj::Table(vec![
        (0, Val::I16(4)), // MetadataVersion V5
        (1, Val::U8(1)),  // MessageHeader::Schema
        (2, Val::Off(schema)),
        (3, Val::I64(0)), // bodyLength
    ]);
    let mut fb = Builder::default();
    fb.root(&message);
    let mut body = fb.buf;
    body.resize(body.len().next_multiple_of(8), 0);
    let mut out = Vec::with_capacity(8 + body.len());
    out.extend_from_slice(&u32::MAX.to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
    base64::engine::general_purpose::STANDARD.encode(out)
}

/// The `Field` table of `f`.
fn field(f: &ArrowField) -> Obj {
    // `Type` union tags and their tables (Schema.fbs).
    let (tag, ty, children): (u8, Obj, Vec<Obj>) = match &f.data_type {
        ArrowType::Binary => (4, Obj::Table(vec![]), vec![]),
        ArrowType::Utf8 => (5, Obj::Table(vec![]), vec![]),
        ArrowType::Float32 => (3, Obj::Table(vec![(0, Val::I16(1))]), vec![]), // SINGLE
        ArrowType::Int64 => (
            2,
            Obj::Table(vec![(0, Val::I32(64)), (1, Val::U8(1))]), // bitWidth, is_signed
            vec![],
        ),
        ArrowType::Struct(fs) => (13, Obj::Table(vec![]), fs.iter().map(field).collect()),
        ArrowType::FixedSizeList(item, n) => {
            (16, Obj::Table(vec![(0, Val::I32(*n))]), vec![field(item)])
        }
    };
    Obj::Table(vec![
        (0, Val::Off(Obj::Str(f.name.clone()))),
        (1, Val::U8(u8::from(f.nullable))),
        (2, Val::U8(tag)),
        (3, Val::Off(ty)),
        (5, Val::Off(Obj::Vec(children))),
    ])
}

/// A flatbuffer object: a table (field id and value), a string, or a vector of tables.
enum Obj {
    Table(Vec<(u16, Val)>),
    Str(String),
    Vec(Vec<Obj>),
}

/// A table field's value.
enum Val {
    U8(u8),
    I16(i16),
    I32(i32),
    I64(i64),
    Off(Obj),
}

impl Val {
    fn size(&self) -> usize {
        match self {
            Val::U8(_) => 1,
            Val::I16(_) => 2,
            Val::I32(_) | Val::Off(_) => 4,
            Val::I64(_) => 8,
        }
    }
}

#[derive(Default)]
struct Builder {
    buf: Vec<u8>,
}

impl Builder {
    fn align(&mut self, n: usize) {
        self.buf.resize(self.buf.len().next_multiple_of(n), 0);
    }

    /// Writes a u32 placeholder for an offset and returns its position.
    fn placeholder(&mut self) -> usize {
        self.align(4);
        let at = self.buf.len();
        self.buf.extend_from_slice(&[0; 4]);
        at
    }

    /// Points the offset at `at` to `target` (which lies after it).
    fn patch(&mut self, at: usize, target: usize) {
        let rel = (target - at) as u32;
        self.buf[at..at + 4].copy_from_slice(&rel.to_le_bytes());
    }

    fn root(&mut self, obj: &Obj) {
        let at = self.placeholder();
        let pos = self.object(obj);
        self.patch(at, pos);
    }

    /// Writes `obj` at the end of the buffer and returns where it starts (where offsets to it
    /// point).
    fn object(&mut self, obj: &Obj) -> usize {
        match obj {
            Obj::Str(s) => {
                let at = self.placeholder();
                self.buf[at..at + 4].copy_from_slice(&(s.len() as u32).to_le_bytes());
                self.buf.extend_from_slice(s.as_bytes());
                self.buf.push(0);
                at
            }
            Obj::Vec(items) => {
                let at = self.placeholder();
                self.buf[at..at + 4].copy_from_slice(&(items.len() as u32).to_le_bytes());
                let slots: Vec<usize> = items.iter().map(|_| self.placeholder()).collect();
                for (slot, item) in slots.into_iter().zip(items) {
                    let pos = self.object(item);
                    self.patch(slot, pos);
                }
                at
            }
            Obj::Table(fields) => self.table(fields),
        }
    }

    fn table(&mut self, fields: &[(u16, Val)]) -> usize {
        // Lay the fields out after the 4-byte vtable offset, largest first, each at its own
        // alignment from the buffer's start; the table starts 8-aligned so the layout can be
        // computed before it is placed.
        let mut order: Vec<&(u16, Val)> = fields.iter().collect();
        order.sort_by_key(|(_, v)| std::cmp::Reverse(v.size()));
        let mut rel = Vec::with_capacity(order.len());
        let mut end = 4usize;
        for (_, v) in &order {
            let s = v.size();
            let at = end.next_multiple_of(s);
            rel.push(at);
            end = at + s;
        }
        let slots = fields.iter().map(|(id, _)| usize::from(*id) + 1).max();
        let vt_len = 4 + 2 * slots.unwrap_or(0);
        // The vtable, then padding up to an 8-aligned table start.
        self.align(2);
        let vt = self.buf.len();
        let table = (vt + vt_len).next_multiple_of(8);
        let mut entries = vec![0u16; slots.unwrap_or(0)];
        for ((id, _), &r) in order.iter().zip(&rel) {
            entries[usize::from(*id)] = r as u16;
        }
        self.buf.extend_from_slice(&(vt_len as u16).to_le_bytes());
        self.buf.extend_from_slice(&(end as u16).to_le_bytes());
        for e in entries {
            self.buf.extend_from_slice(&e.to_le_bytes());
        }
        self.buf.resize(table, 0);
        self.buf
            .extend_from_slice(&((table - vt) as i32).to_le_bytes());
        self.buf.resize(table + end, 0);
        let mut children = Vec::new();
        for ((_, v), &r) in order.iter().zip(&rel) {
            let at = table + r;
            match v {
                Val::U8(x) => self.buf[at] = *x,
                Val::I16(x) => self.buf[at..at + 2].copy_from_slice(&x.to_le_bytes()),
                Val::I32(x) => self.buf[at..at + 4].copy_from_slice(&x.to_le_bytes()),
                Val::I64(x) => self.buf[at..at + 8].copy_from_slice(&x.to_le_bytes()),
                Val::Off(obj) => children.push((at, obj)),
            }
        }
        for (at, obj) in children {
            let pos = self.object(obj);
            self.patch(at, pos);
        }
        table
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_is_framed_and_aligned() {
        let s = schema_metadata(
            &[ArrowField::new(
                "state",
                ArrowType::FixedSizeList(Box::new(ArrowField::new("item", ArrowType::Float32)), 8),
            )],
            &[("k", "v")],
        );
        let raw = base64::engine::general_purpose::STANDARD.decode(s).unwrap();
        assert_eq!(raw[..4], [0xff; 4]);
        let len = u32::from_le_bytes(raw[4..8].try_into().unwrap()) as usize;
        assert_eq!(len % 8, 0);
        assert_eq!(raw.len(), 8 + len);
        let fb = &raw[8..];
        // Root offset → the Message table, whose vtable offset points back at its vtable.
        let root = u32::from_le_bytes(fb[..4].try_into().unwrap()) as usize;
        assert_eq!(root % 8, 0);
        let soff = i32::from_le_bytes(fb[root..root + 4].try_into().unwrap());
        let vt = root - soff as usize;
        let vt_len = u16::from_le_bytes(fb[vt..vt + 2].try_into().unwrap());
        assert_eq!(vt_len, 4 + 2 * 4, "four Message fields");
        // Field 0, the version, is V5.
        let f0 = u16::from_le_bytes(fb[vt + 4..vt + 6].try_into().unwrap()) as usize;
        assert_eq!(
            i16::from_le_bytes(fb[root + f0..root + f0 + 2].try_into().unwrap()),
            4
        );
        // The field name is in there, NUL-terminated after its length.
        let at = fb.windows(6).position(|w| w == b"state\0").unwrap();
        assert_eq!(u32::from_le_bytes(fb[at - 4..at].try_into().unwrap()), 5);
        assert_eq!((at - 4) % 4, 0);
    }
}
