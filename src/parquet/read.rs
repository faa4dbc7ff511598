//! Reads a parquet file held in memory: the footer and schema on [`File::parse`], a column's
//! pages on [`File::column`].

use std::borrow::Cow;

use super::levels;
use super::thrift::{Decoder, Struct, Value};
use super::{Leaf, MAGIC, ParquetError, Physical, Values};

/// Largest page, compressed or not, that a reader accepts.
pub const MAX_PAGE_BYTES: usize = 1 << 30;
/// Most level entries one page may declare.
pub const MAX_PAGE_VALUES: usize = 1 << 24;
/// Most level entries one column may hold over all its row groups.
pub const MAX_COLUMN_VALUES: usize = 1 << 26;
/// Deepest schema nesting followed.
const MAX_SCHEMA_DEPTH: usize = 32;

/// Thrift enum values the reader understands.
mod code {
    pub const PLAIN: i64 = 0;
    pub const PLAIN_DICTIONARY: i64 = 2;
    pub const RLE: i64 = 3;
    pub const RLE_DICTIONARY: i64 = 8;
    pub const DATA_PAGE: i64 = 0;
    pub const INDEX_PAGE: i64 = 1;
    pub const DICTIONARY_PAGE: i64 = 2;
    pub const DATA_PAGE_V2: i64 = 3;
    pub const UNCOMPRESSED: i64 = 0;
    pub const SNAPPY: i64 = 1;
    pub const ZSTD: i64 = 6;
}

fn codec_name(c: i64) -> &'static str {
    match c {
        0 => "UNCOMPRESSED",
        1 => "SNAPPY",
        2 => "GZIP",
        3 => "LZO",
        4 => "BROTLI",
        5 => "LZ4",
        6 => "ZSTD",
        7 => "LZ4_RAW",
        _ => "an unknown codec",
    }
}

/// One column chunk's place and codec.
#[derive(Debug, Clone)]
struct Chunk {
    codec: i64,
    num_values: usize,
    start: usize,
    end: usize,
}

/// A parsed file: its schema's leaves and where each column chunk is.
#[derive(Debug)]
pub struct File<'a> {
    bytes: &'a [u8],
    num_rows: u64,
    leaves: Vec<Leaf>,
    /// Rows and chunks (one per leaf) of each row group.
    groups: Vec<(u64, Vec<Chunk>)>,
    key_value: Vec<(String, Option<String>)>,
}

/// A column read whole: the present values and a definition and repetition level per entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The leaf it is.
    pub leaf: Leaf,
    /// The present values.
    pub values: Values,
    /// Definition levels.
    pub def: Vec<u16>,
    /// Repetition levels.
    pub rep: Vec<u16>,
}

impl<'a> File<'a> {
    /// Parses the footer of the file `bytes`.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, ParquetError> {
        let n = bytes.len();
        if n < 12 || &bytes[..4] != MAGIC || &bytes[n - 4..] != MAGIC {
            return Err(ParquetError::meta(
                "not a parquet file (no PAR1 at both ends)",
            ));
        }
        let mut len = [0u8; 4];
        len.copy_from_slice(&bytes[n - 8..n - 4]);
        let footer_len = u32::from_le_bytes(len) as usize;
        if footer_len > n - 12 {
            return Err(ParquetError::meta(format!(
                "footer of {footer_len} bytes in a file of {n}"
            )));
        }
        let footer_start = n - 8 - footer_len;
        let meta = Decoder::new(&bytes[footer_start..n - 8]).read_struct()?;
        let schema = meta
            .list(2)
            .ok_or_else(|| ParquetError::meta("no schema"))?;
        let leaves = schema_leaves(schema)?;
        let num_rows = u64::try_from(meta.req_int(3, "file metadata")?)
            .map_err(|_| ParquetError::meta("negative num_rows"))?;
        let mut groups = Vec::new();
        for (g, v) in meta.list(4).unwrap_or_default().iter().enumerate() {
            let Value::Struct(rg) = v else {
                return Err(ParquetError::meta(format!("row group {g} is not a struct")));
            };
            groups.push(row_group(rg, g, &leaves, footer_start)?);
        }
        let total: u64 = groups.iter().map(|(r, _)| *r).sum();
        if total != num_rows {
            return Err(ParquetError::meta(format!(
                "row groups hold {total} rows; the file says {num_rows}"
            )));
        }
        let key_value = meta
            .list(5)
            .unwrap_or_default()
            .iter()
            .filter_map(|v| match v {
                Value::Struct(kv) => Some((
                    String::from_utf8_lossy(kv.binary(1)?).into_owned(),
                    kv.binary(2)
                        .map(|b| String::from_utf8_lossy(b).into_owned()),
                )),
                _ => None,
            })
            .collect();
        Ok(Self {
            bytes,
            num_rows,
            leaves,
            groups,
            key_value,
        })
    }

    /// Rows in the file.
    pub fn num_rows(&self) -> u64 {
        self.num_rows
    }

    /// The schema's leaves, depth first.
    pub fn leaves(&self) -> &[Leaf] {
        &self.leaves
    }

    /// The key-value metadata.
    pub fn key_value(&self) -> &[(String, Option<String>)] {
        &self.key_value
    }

    /// The leaf at `path` (names from the top-level field down).
    pub fn leaf(&self, path: &[&str]) -> Option<usize> {
        self.leaves.iter().position(|l| l.path == path)
    }

    /// The only leaf under the top-level field `name` (a list's element, say); `None` when
    /// there is no field or several leaves.
    pub fn single_leaf(&self, name: &str) -> Option<usize> {
        let mut under = self
            .leaves
            .iter()
            .enumerate()
            .filter(|(_, l)| l.path.first().is_some_and(|p| p == name));
        match (under.next(), under.next()) {
            (Some((i, _)), None) => Some(i),
            _ => None,
        }
    }

    /// Reads leaf `index` through every row group.
    pub fn column(&self, index: usize) -> Result<Column, ParquetError> {
        let leaf = self
            .leaves
            .get(index)
            .ok_or_else(|| ParquetError::meta(format!("no leaf {index}")))?
            .clone();
        let mut values = Values::empty(leaf.physical).ok_or_else(|| {
            ParquetError::shape(
                &leaf.dotted(),
                format!("{:?} columns are not supported", leaf.physical),
            )
        })?;
        let (mut def, mut rep) = (Vec::new(), Vec::new());
        for (g, (_, chunks)) in self.groups.iter().enumerate() {
            let chunk = &chunks[index];
            let wrap = |e: ParquetError| ParquetError::Column {
                column: leaf.dotted(),
                row_group: g,
                detail: match e {
                    ParquetError::Page(d) | ParquetError::Meta(d) => d,
                    other => other.to_string(),
                },
            };
            let mut r = ChunkReader {
                leaf: &leaf,
                codec: chunk.codec,
                dict: None,
                values: &mut values,
                def: &mut def,
                rep: &mut rep,
            };
            r.read(&self.bytes[chunk.start..chunk.end], chunk.num_values)
                .map_err(wrap)?;
        }
        Ok(Column {
            leaf,
            values,
            def,
            rep,
        })
    }
}

/// A node as the flat schema list gives it.
struct Element {
    name: String,
    repetition: super::Repetition,
    physical: Option<Physical>,
    type_length: Option<usize>,
    children: usize,
}

fn element(v: &Value, i: usize) -> Result<Element, ParquetError> {
    let Value::Struct(s) = v else {
        return Err(ParquetError::meta(format!(
            "schema element {i} is not a struct"
        )));
    };
    let name = String::from_utf8_lossy(
        s.binary(4)
            .ok_or_else(|| ParquetError::meta(format!("schema element {i} has no name")))?,
    )
    .into_owned();
    let repetition = match s.int(3) {
        None | Some(0) => super::Repetition::Required,
        Some(1) => super::Repetition::Optional,
        Some(2) => super::Repetition::Repeated,
        Some(r) => {
            return Err(ParquetError::meta(format!(
                "schema element `{name}`: repetition {r}"
            )));
        }
    };
    let children = usize::try_from(s.int(5).unwrap_or(0))
        .map_err(|_| ParquetError::meta(format!("schema element `{name}`: negative children")))?;
    let physical = match s.int(1) {
        Some(t) => Some(Physical::from_code(t).ok_or_else(|| {
            ParquetError::meta(format!("schema element `{name}`: physical type {t}"))
        })?),
        None => None,
    };
    let type_length = s.int(2).and_then(|l| usize::try_from(l).ok());
    Ok(Element {
        name,
        repetition,
        physical,
        type_length,
        children,
    })
}

/// The leaves of a flat, depth-first schema list (the root first).
fn schema_leaves(schema: &[Value]) -> Result<Vec<Leaf>, ParquetError> {
    let root = element(
        schema
            .first()
            .ok_or_else(|| ParquetError::meta("empty schema"))?,
        0,
    )?;
    let mut next = 1;
    let mut out = Vec::new();
    for _ in 0..root.children {
        node(schema, &mut next, &mut Vec::new(), (0, 0, 0), 0, &mut out)?;
    }
    if next != schema.len() {
        return Err(ParquetError::meta(format!(
            "schema lists {} elements; the tree has {next}",
            schema.len()
        )));
    }
    Ok(out)
}

fn node(
    schema: &[Value],
    next: &mut usize,
    path: &mut Vec<String>,
    (def, rep, slot): (u16, u16, u16),
    depth: usize,
    out: &mut Vec<Leaf>,
) -> Result<(), ParquetError> {
    if depth > MAX_SCHEMA_DEPTH {
        return Err(ParquetError::meta("schema nested too deep"));
    }
    let v = schema
        .get(*next)
        .ok_or_else(|| ParquetError::meta("schema ends inside a group"))?;
    let e = element(v, *next)?;
    *next += 1;
    let def = def + u16::from(e.repetition != super::Repetition::Required);
    let (rep, slot) = match e.repetition {
        super::Repetition::Repeated => (rep + 1, def),
        _ => (rep, slot),
    };
    path.push(e.name.clone());
    if e.children == 0 {
        let physical = e
            .physical
            .ok_or_else(|| ParquetError::meta(format!("leaf `{}` has no type", path.join("."))))?;
        if physical == Physical::FixedLenByteArray && e.type_length.is_none() {
            return Err(ParquetError::meta(format!(
                "leaf `{}` has no type_length",
                path.join(".")
            )));
        }
        out.push(Leaf {
            path: path.clone(),
            physical,
            type_length: e.type_length,
            max_def: def,
            max_rep: rep,
            slot_def: slot,
        });
    } else {
        for _ in 0..e.children {
            node(schema, next, path, (def, rep, slot), depth + 1, out)?;
        }
    }
    path.pop();
    Ok(())
}

fn row_group(
    rg: &Struct,
    g: usize,
    leaves: &[Leaf],
    data_end: usize,
) -> Result<(u64, Vec<Chunk>), ParquetError> {
    let what = format!("row group {g}");
    let rows = u64::try_from(rg.req_int(3, &what)?)
        .map_err(|_| ParquetError::meta(format!("{what}: negative num_rows")))?;
    let cols = rg.list(1).unwrap_or_default();
    if cols.len() != leaves.len() {
        return Err(ParquetError::meta(format!(
            "{what} has {} columns; the schema has {} leaves",
            cols.len(),
            leaves.len()
        )));
    }
    let mut chunks = Vec::with_capacity(cols.len());
    for (c, leaf) in cols.iter().zip(leaves) {
        let what = format!("{what}, column `{}`", leaf.dotted());
        let Value::Struct(cc) = c else {
            return Err(ParquetError::meta(format!("{what} is not a struct")));
        };
        if cc.binary(1).is_some() {
            return Err(ParquetError::meta(format!(
                "{what} lives in another file (file_path), which is not supported"
            )));
        }
        let m = cc
            .child(3)
            .ok_or_else(|| ParquetError::meta(format!("{what} has no meta_data")))?;
        let path: Vec<String> = m
            .list(3)
            .unwrap_or_default()
            .iter()
            .map(|p| match p {
                Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
                _ => String::new(),
            })
            .collect();
        if path != leaf.path {
            return Err(ParquetError::meta(format!(
                "{what}: path_in_schema {path:?}"
            )));
        }
        if Physical::from_code(m.req_int(1, &what)?) != Some(leaf.physical) {
            return Err(ParquetError::meta(format!(
                "{what}: type differs from the schema's"
            )));
        }
        let offset = |v: i64| usize::try_from(v).ok().filter(|&o| o >= 4 && o <= data_end);
        let data = offset(m.req_int(9, &what)?).ok_or_else(|| {
            ParquetError::meta(format!("{what}: data_page_offset out of the file"))
        })?;
        // Some writers store 0 for "no dictionary": only an offset inside the data counts.
        let start = m
            .int(11)
            .and_then(offset)
            .filter(|&d| d < data)
            .unwrap_or(data);
        let len = usize::try_from(m.req_int(7, &what)?)
            .map_err(|_| ParquetError::meta(format!("{what}: negative size")))?;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= data_end)
            .ok_or_else(|| ParquetError::meta(format!("{what}: ends past the data")))?;
        let num_values = usize::try_from(m.req_int(5, &what)?)
            .map_err(|_| ParquetError::meta(format!("{what}: negative num_values")))?;
        chunks.push(Chunk {
            codec: m.req_int(4, &what)?,
            num_values,
            start,
            end,
        });
    }
    Ok((rows, chunks))
}

/// Reads one column chunk's pages, appending to the column.
struct ChunkReader<'r> {
    leaf: &'r Leaf,
    codec: i64,
    dict: Option<Values>,
    values: &'r mut Values,
    def: &'r mut Vec<u16>,
    rep: &'r mut Vec<u16>,
}

fn size(h: &Struct, id: i16, what: &str) -> Result<usize, ParquetError> {
    usize::try_from(h.req_int(id, what)?)
        .ok()
        .filter(|&s| s <= MAX_PAGE_BYTES)
        .ok_or_else(|| ParquetError::page(format!("{what}: size field {id} out of range")))
}

impl ChunkReader<'_> {
    fn read(&mut self, mut buf: &[u8], num_values: usize) -> Result<(), ParquetError> {
        if self.def.len().saturating_add(num_values) > MAX_COLUMN_VALUES {
            return Err(ParquetError::page(format!(
                "over {MAX_COLUMN_VALUES} values in one column"
            )));
        }
        let mut seen = 0;
        while seen < num_values {
            let mut d = Decoder::new(buf);
            let h = d.read_struct()?;
            buf = &buf[d.pos()..];
            let kind = h.req_int(1, "page header")?;
            let uncompressed = size(&h, 2, "page header")?;
            let compressed = size(&h, 3, "page header")?;
            let body = buf
                .get(..compressed)
                .ok_or_else(|| ParquetError::page("page runs past its column chunk"))?;
            buf = &buf[compressed..];
            seen += match kind {
                code::DICTIONARY_PAGE => {
                    self.dictionary(&h, body, uncompressed)?;
                    0
                }
                code::DATA_PAGE => self.data_v1(&h, body, uncompressed)?,
                code::DATA_PAGE_V2 => self.data_v2(&h, body, uncompressed)?,
                code::INDEX_PAGE => 0,
                other => return Err(ParquetError::page(format!("page type {other}"))),
            };
        }
        if seen != num_values {
            return Err(ParquetError::page(format!(
                "pages hold {seen} values; the chunk says {num_values}"
            )));
        }
        Ok(())
    }

    fn decompress<'b>(&self, body: &'b [u8], len: usize) -> Result<Cow<'b, [u8]>, ParquetError> {
        let out: Vec<u8> = match self.codec {
            code::UNCOMPRESSED => return Ok(Cow::Borrowed(body)),
            code::SNAPPY => {
                let n = snap::raw::decompress_len(body)
                    .map_err(|e| ParquetError::page(format!("snappy: {e}")))?;
                if n != len {
                    return Err(ParquetError::page(format!(
                        "snappy data of {n} bytes; the header says {len}"
                    )));
                }
                snap::raw::Decoder::new()
                    .decompress_vec(body)
                    .map_err(|e| ParquetError::page(format!("snappy: {e}")))?
            }
            code::ZSTD => zstd::bulk::decompress(body, len)
                .map_err(|e| ParquetError::page(format!("zstd: {e}")))?,
            other => {
                return Err(ParquetError::page(format!(
                    "compression {} is not supported (uncompressed, SNAPPY and ZSTD are)",
                    codec_name(other)
                )));
            }
        };
        if out.len() != len {
            return Err(ParquetError::page(format!(
                "page decompresses to {} bytes; the header says {len}",
                out.len()
            )));
        }
        Ok(Cow::Owned(out))
    }

    fn dictionary(&mut self, h: &Struct, body: &[u8], len: usize) -> Result<(), ParquetError> {
        let dh = h
            .child(7)
            .ok_or_else(|| ParquetError::page("dictionary page without its header"))?;
        let n = count(dh.req_int(1, "dictionary page")?)?;
        let enc = dh.int(2).unwrap_or(code::PLAIN);
        if enc != code::PLAIN && enc != code::PLAIN_DICTIONARY {
            return Err(ParquetError::page(format!("dictionary encoding {enc}")));
        }
        let data = self.decompress(body, len)?;
        let mut dict = Values::empty(self.leaf.physical)
            .ok_or_else(|| ParquetError::page("type not supported"))?;
        plain(self.leaf, &data, n, &mut dict)?;
        self.dict = Some(dict);
        Ok(())
    }

    fn data_v1(&mut self, h: &Struct, body: &[u8], len: usize) -> Result<usize, ParquetError> {
        let dh = h
            .child(5)
            .ok_or_else(|| ParquetError::page("data page without its header"))?;
        let n = count(dh.req_int(1, "data page")?)?;
        for (id, what) in [(3, "definition"), (4, "repetition")] {
            if let Some(e) = dh.int(id)
                && e != code::RLE
            {
                return Err(ParquetError::page(format!(
                    "{what} levels in encoding {e} (only RLE is supported)"
                )));
            }
        }
        let data = self.decompress(body, len)?;
        let mut rest: &[u8] = &data;
        let rep = prefixed_levels(&mut rest, self.leaf.max_rep, n)?;
        let def = prefixed_levels(&mut rest, self.leaf.max_def, n)?;
        self.finish_page(rest, dh.int(2).unwrap_or(code::PLAIN), def, rep, n)
    }

    fn data_v2(&mut self, h: &Struct, body: &[u8], len: usize) -> Result<usize, ParquetError> {
        let dh = h
            .child(8)
            .ok_or_else(|| ParquetError::page("data page v2 without its header"))?;
        let n = count(dh.req_int(1, "data page v2")?)?;
        let def_len = size(dh, 5, "data page v2")?;
        let rep_len = size(dh, 6, "data page v2")?;
        let levels_len = def_len + rep_len;
        if levels_len > body.len() || levels_len > len {
            return Err(ParquetError::page("levels longer than the page"));
        }
        let rep = levels_block(&body[..rep_len], self.leaf.max_rep, n)?;
        let def = levels_block(&body[rep_len..levels_len], self.leaf.max_def, n)?;
        let values = &body[levels_len..];
        let data = if dh.bool(7).unwrap_or(true) {
            self.decompress(values, len - levels_len)?
        } else {
            Cow::Borrowed(values)
        };
        self.finish_page(&data, dh.int(4).unwrap_or(code::PLAIN), def, rep, n)
    }

    fn finish_page(
        &mut self,
        data: &[u8],
        encoding: i64,
        def: Vec<u16>,
        rep: Vec<u16>,
        n: usize,
    ) -> Result<usize, ParquetError> {
        let present = def.iter().filter(|&&d| d == self.leaf.max_def).count();
        match encoding {
            code::PLAIN => plain(self.leaf, data, present, self.values)?,
            code::PLAIN_DICTIONARY | code::RLE_DICTIONARY => {
                let dict = self.dict.as_ref().ok_or_else(|| {
                    ParquetError::page("dictionary-encoded page without a dictionary")
                })?;
                let (&width, packed) = data
                    .split_first()
                    .ok_or_else(|| ParquetError::page("dictionary indices missing"))?;
                let idx = if present == 0 {
                    Vec::new()
                } else {
                    levels::decode(packed, width, present)?
                };
                take(dict, &idx, self.values)?;
            }
            other => {
                return Err(ParquetError::page(format!(
                    "value encoding {other} is not supported (PLAIN and dictionary are)"
                )));
            }
        }
        self.def.extend(def);
        self.rep.extend(rep);
        Ok(n)
    }
}

fn count(v: i64) -> Result<usize, ParquetError> {
    usize::try_from(v)
        .ok()
        .filter(|&n| n <= MAX_PAGE_VALUES)
        .ok_or_else(|| ParquetError::page(format!("{v} values in one page")))
}

/// Levels of a v1 page: a 4-byte length, then the runs; all 0 when `max` is 0.
fn prefixed_levels(rest: &mut &[u8], max: u16, n: usize) -> Result<Vec<u16>, ParquetError> {
    if max == 0 {
        return Ok(vec![0; n]);
    }
    let (len, tail) = rest
        .split_first_chunk::<4>()
        .ok_or_else(|| ParquetError::page("levels' length missing"))?;
    let len = u32::from_le_bytes(*len) as usize;
    let block = tail
        .get(..len)
        .ok_or_else(|| ParquetError::page("levels run past the page"))?;
    *rest = &tail[len..];
    levels_block(block, max, n)
}

fn levels_block(block: &[u8], max: u16, n: usize) -> Result<Vec<u16>, ParquetError> {
    if max == 0 {
        return Ok(vec![0; n]);
    }
    let raw = levels::decode(block, levels::bit_width(u32::from(max)), n)?;
    raw.into_iter()
        .map(|v| {
            u16::try_from(v)
                .ok()
                .filter(|&l| l <= max)
                .ok_or_else(|| ParquetError::page(format!("level {v} over {max}")))
        })
        .collect()
}

/// Appends `n` PLAIN values of `leaf`'s type from `data` to `out`.
fn plain(leaf: &Leaf, data: &[u8], n: usize, out: &mut Values) -> Result<(), ParquetError> {
    let short = || {
        ParquetError::page(format!(
            "{n} PLAIN values need more than {} bytes",
            data.len()
        ))
    };
    fn fixed<const W: usize, T>(
        data: &[u8],
        n: usize,
        out: &mut Vec<T>,
        f: fn([u8; W]) -> T,
    ) -> Option<()> {
        let bytes = data.get(..n.checked_mul(W)?)?;
        out.extend(bytes.chunks_exact(W).map(|c| {
            let mut a = [0u8; W];
            a.copy_from_slice(c);
            f(a)
        }));
        Some(())
    }
    match out {
        Values::Int32(v) => fixed(data, n, v, i32::from_le_bytes).ok_or_else(short),
        Values::Int64(v) => fixed(data, n, v, i64::from_le_bytes).ok_or_else(short),
        Values::Float(v) => fixed(data, n, v, f32::from_le_bytes).ok_or_else(short),
        Values::Double(v) => fixed(data, n, v, f64::from_le_bytes).ok_or_else(short),
        Values::Bytes { data: d, offsets } => {
            let mut pos = 0;
            for _ in 0..n {
                let len = match leaf.type_length {
                    Some(w) if leaf.physical == Physical::FixedLenByteArray => w,
                    _ => {
                        let l = data.get(pos..pos + 4).ok_or_else(short)?;
                        pos += 4;
                        u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize
                    }
                };
                let end = pos.checked_add(len).ok_or_else(short)?;
                d.extend_from_slice(data.get(pos..end).ok_or_else(short)?);
                offsets.push(d.len());
                pos = end;
            }
            Ok(())
        }
    }
}

/// Appends the dictionary entries `idx` to `out`.
fn take(dict: &Values, idx: &[u32], out: &mut Values) -> Result<(), ParquetError> {
    let n = dict.len();
    if let Some(bad) = idx.iter().find(|&&i| i as usize >= n) {
        return Err(ParquetError::page(format!(
            "dictionary index {bad} of {n} entries"
        )));
    }
    match (dict, out) {
        (Values::Int32(d), Values::Int32(o)) => o.extend(idx.iter().map(|&i| d[i as usize])),
        (Values::Int64(d), Values::Int64(o)) => o.extend(idx.iter().map(|&i| d[i as usize])),
        (Values::Float(d), Values::Float(o)) => o.extend(idx.iter().map(|&i| d[i as usize])),
        (Values::Double(d), Values::Double(o)) => o.extend(idx.iter().map(|&i| d[i as usize])),
        (Values::Bytes { .. }, Values::Bytes { data, offsets }) => {
            for &i in idx {
                data.extend_from_slice(dict.bytes_at(i as usize).unwrap_or_default());
                offsets.push(data.len());
            }
        }
        _ => return Err(ParquetError::page("dictionary of another type")),
    }
    Ok(())
}

impl Column {
    fn shape(&self, detail: impl Into<String>) -> ParquetError {
        ParquetError::shape(&self.leaf.dotted(), detail)
    }

    /// The value index of each row of a non-repeated column (`None` for a null row).
    pub fn scalar_rows(&self) -> Result<Vec<Option<usize>>, ParquetError> {
        if self.leaf.max_rep != 0 {
            return Err(self.shape("is repeated, not one value per row"));
        }
        let mut next = 0;
        Ok(self
            .def
            .iter()
            .map(|&d| {
                (d == self.leaf.max_def).then(|| {
                    next += 1;
                    next - 1
                })
            })
            .collect())
    }

    /// The value range of each row of a once-repeated column (a list per row; an empty or
    /// null list is an empty range). A null element is an error.
    pub fn list_rows(&self) -> Result<Vec<std::ops::Range<usize>>, ParquetError> {
        if self.leaf.max_rep != 1 {
            return Err(self.shape(format!(
                "has {} levels of repetition, not one list per row",
                self.leaf.max_rep
            )));
        }
        let mut rows: Vec<std::ops::Range<usize>> = Vec::new();
        let mut next = 0;
        for (&r, &d) in self.rep.iter().zip(&self.def) {
            if r == 0 {
                rows.push(next..next);
            }
            if d == self.leaf.max_def {
                next += 1;
                if let Some(last) = rows.last_mut() {
                    last.end = next;
                }
            } else if d >= self.leaf.slot_def {
                return Err(self.shape(format!("row {} has a null element", rows.len() - 1)));
            }
        }
        Ok(rows)
    }

    /// Each row's floats, for a list column of FLOAT.
    pub fn float_lists(&self) -> Result<Vec<&[f32]>, ParquetError> {
        let Values::Float(v) = &self.values else {
            return Err(self.shape(format!("is {:?}, not FLOAT", self.leaf.physical)));
        };
        Ok(self.list_rows()?.into_iter().map(|r| &v[r]).collect())
    }

    /// Each row's bytes (`None` for a null), for a non-repeated BYTE_ARRAY column.
    pub fn byte_rows(&self) -> Result<Vec<Option<&[u8]>>, ParquetError> {
        if !matches!(self.values, Values::Bytes { .. }) {
            return Err(self.shape(format!("is {:?}, not BYTE_ARRAY", self.leaf.physical)));
        }
        Ok(self
            .scalar_rows()?
            .into_iter()
            .map(|i| i.and_then(|i| self.values.bytes_at(i)))
            .collect())
    }

    /// Each row's integer (`None` for a null), for a non-repeated INT64 or INT32 column.
    pub fn int_rows(&self) -> Result<Vec<Option<i64>>, ParquetError> {
        let rows = self.scalar_rows()?;
        match &self.values {
            Values::Int64(v) => Ok(rows.into_iter().map(|i| i.map(|i| v[i])).collect()),
            Values::Int32(v) => Ok(rows
                .into_iter()
                .map(|i| i.map(|i| i64::from(v[i])))
                .collect()),
            _ => Err(self.shape(format!("is {:?}, not an integer", self.leaf.physical))),
        }
    }
}

#[cfg(test)]
#[path = "read_tests.rs"]
mod tests;
