//! Writes a parquet file: one uncompressed PLAIN data page (v1, RLE levels) per column chunk.

use super::thrift::Encoder;
use super::{Annotation, Kind, Leaf, MAGIC, Node, ParquetError, Repetition, Values};

/// Thrift enum values this writer emits.
mod code {
    pub const PLAIN: i32 = 0;
    pub const RLE: i32 = 3;
    pub const UNCOMPRESSED: i32 = 0;
    pub const DATA_PAGE: i32 = 0;
    pub const CONVERTED_UTF8: i32 = 0;
    pub const CONVERTED_LIST: i32 = 3;
}

/// One column chunk's data: present values, and one definition and repetition level per
/// entry (a present value, a null or an empty list).
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnData {
    /// The present values, in order.
    pub values: Values,
    /// Definition levels.
    pub def: Vec<u16>,
    /// Repetition levels.
    pub rep: Vec<u16>,
}

impl ColumnData {
    /// A value in every row of a non-repeated `leaf`.
    pub fn present(leaf: &Leaf, values: Values) -> Self {
        let n = values.len();
        Self {
            values,
            def: vec![leaf.max_def; n],
            rep: vec![0; n],
        }
    }

    /// `rows` nulls of a non-repeated `leaf`, each defined down to level `def`.
    pub fn nulls(leaf: &Leaf, rows: usize, def: u16) -> Result<Self, ParquetError> {
        let values = Values::empty(leaf.physical)
            .ok_or_else(|| ParquetError::shape(&leaf.dotted(), "type not supported"))?;
        Ok(Self {
            values,
            def: vec![def; rows],
            rep: vec![0; rows],
        })
    }

    /// A list per row of a once-repeated `leaf`: row `i` holds the next `lens[i]` of `values`
    /// (an empty list for 0).
    pub fn lists(leaf: &Leaf, values: Values, lens: &[usize]) -> Self {
        let mut def = Vec::with_capacity(values.len());
        let mut rep = Vec::with_capacity(values.len());
        for &n in lens {
            if n == 0 {
                def.push(leaf.slot_def.saturating_sub(1));
                rep.push(0);
            }
            for k in 0..n {
                def.push(leaf.max_def);
                rep.push(u16::from(k > 0));
            }
        }
        Self { values, def, rep }
    }

    /// Rows: entries that start one.
    fn rows(&self) -> usize {
        self.rep.iter().filter(|&&r| r == 0).count()
    }

    fn check(&self, leaf: &Leaf, rows: usize) -> Result<(), ParquetError> {
        let err = |d: String| Err(ParquetError::shape(&leaf.dotted(), d));
        if !self.values.fits(leaf.physical) {
            return err(format!("values do not fit {:?}", leaf.physical));
        }
        if self.def.len() != self.rep.len() {
            return err(format!(
                "{} definition levels, {} repetition levels",
                self.def.len(),
                self.rep.len()
            ));
        }
        if let Some(d) = self.def.iter().find(|&&d| d > leaf.max_def) {
            return err(format!("definition level {d} over {}", leaf.max_def));
        }
        if let Some(r) = self.rep.iter().find(|&&r| r > leaf.max_rep) {
            return err(format!("repetition level {r} over {}", leaf.max_rep));
        }
        if self.rep.first().is_some_and(|&r| r != 0) {
            return err("the first entry continues a row".into());
        }
        let present = self.def.iter().filter(|&&d| d == leaf.max_def).count();
        if present != self.values.len() {
            return err(format!(
                "{} values for {present} present entries",
                self.values.len()
            ));
        }
        if self.rows() != rows {
            return err(format!("{} rows; the row group has {rows}", self.rows()));
        }
        Ok(())
    }
}

/// One row group: its row count and one [`ColumnData`] per leaf, in schema order.
#[derive(Debug, Clone, PartialEq)]
pub struct RowGroup {
    /// Rows in the group.
    pub rows: usize,
    /// The leaves' data.
    pub columns: Vec<ColumnData>,
}

fn schema_element(e: &mut Encoder, n: &Node) {
    e.element();
    if let Kind::Leaf(p) = n.kind {
        e.i32(1, p.code());
    }
    let rep = match n.repetition {
        Repetition::Required => 0,
        Repetition::Optional => 1,
        Repetition::Repeated => 2,
    };
    e.i32(3, rep);
    e.binary(4, n.name.as_bytes());
    if let Kind::Group(c) = &n.kind {
        e.i32(5, c.len() as i32);
    }
    match n.annotation {
        Annotation::None => {}
        Annotation::String => {
            e.i32(6, code::CONVERTED_UTF8);
            e.begin(10);
            e.begin(1); // LogicalType.STRING
            e.end();
            e.end();
        }
        Annotation::List => {
            e.i32(6, code::CONVERTED_LIST);
            e.begin(10);
            e.begin(3); // LogicalType.LIST
            e.end();
            e.end();
        }
    }
    e.end();
    if let Kind::Group(children) = &n.kind {
        for c in children {
            schema_element(e, c);
        }
    }
}

fn count_nodes(n: &Node) -> usize {
    1 + match &n.kind {
        Kind::Leaf(_) => 0,
        Kind::Group(c) => c.iter().map(count_nodes).sum(),
    }
}

fn plain(values: &Values, out: &mut Vec<u8>) {
    match values {
        Values::Int32(v) => v
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        Values::Int64(v) => v
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        Values::Float(v) => v
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        Values::Double(v) => v
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        Values::Bytes { .. } => {
            for i in 0..values.len() {
                let b = values.bytes_at(i).unwrap_or_default();
                out.extend_from_slice(&(b.len() as u32).to_le_bytes());
                out.extend_from_slice(b);
            }
        }
    }
}

fn level_block(levels: &[u16], max: u16, out: &mut Vec<u8>) {
    if max == 0 {
        return;
    }
    let enc = super::levels::encode(levels, super::levels::bit_width(u32::from(max)));
    out.extend_from_slice(&(enc.len() as u32).to_le_bytes());
    out.extend_from_slice(&enc);
}

/// Where a written column chunk sits.
struct ChunkPlace {
    offset: usize,
    bytes: usize,
    num_values: usize,
}

fn write_chunk(
    col: &ColumnData,
    leaf: &Leaf,
    out: &mut Vec<u8>,
) -> Result<ChunkPlace, ParquetError> {
    let mut page = Vec::new();
    level_block(&col.rep, leaf.max_rep, &mut page);
    level_block(&col.def, leaf.max_def, &mut page);
    plain(&col.values, &mut page);
    let size = i32::try_from(page.len())
        .map_err(|_| ParquetError::shape(&leaf.dotted(), "a page over 2 GiB"))?;
    let n = i32::try_from(col.def.len())
        .map_err(|_| ParquetError::shape(&leaf.dotted(), "over 2^31 entries"))?;
    let mut h = Encoder::new();
    h.i32(1, code::DATA_PAGE);
    h.i32(2, size);
    h.i32(3, size);
    h.begin(5);
    h.i32(1, n);
    h.i32(2, code::PLAIN);
    h.i32(3, code::RLE);
    h.i32(4, code::RLE);
    h.end();
    let header = h.finish();
    let offset = out.len();
    out.extend_from_slice(&header);
    out.extend_from_slice(&page);
    Ok(ChunkPlace {
        offset,
        bytes: header.len() + page.len(),
        num_values: col.def.len(),
    })
}

fn column_meta(e: &mut Encoder, leaf: &Leaf, p: &ChunkPlace) {
    e.element();
    e.i64(2, p.offset as i64);
    e.begin(3);
    e.i32(1, leaf.physical.code());
    e.i32_list(2, &[code::PLAIN, code::RLE]);
    let path: Vec<&str> = leaf.path.iter().map(String::as_str).collect();
    e.string_list(3, &path);
    e.i32(4, code::UNCOMPRESSED);
    e.i64(5, p.num_values as i64);
    e.i64(6, p.bytes as i64);
    e.i64(7, p.bytes as i64);
    e.i64(9, p.offset as i64);
    e.end();
    e.end();
}

/// The bytes of a parquet file with top-level `fields`, the row groups and the key-value
/// metadata. Every column is checked against the schema first.
pub fn write_file(
    fields: &[Node],
    groups: &[RowGroup],
    key_value: &[(&str, &str)],
) -> Result<Vec<u8>, ParquetError> {
    let leaves = super::leaves(fields);
    for g in groups {
        if g.columns.len() != leaves.len() {
            return Err(ParquetError::shape(
                "",
                format!("{} columns for {} leaves", g.columns.len(), leaves.len()),
            ));
        }
        for (c, l) in g.columns.iter().zip(&leaves) {
            c.check(l, g.rows)?;
        }
    }
    let mut out = MAGIC.to_vec();
    let mut places = Vec::with_capacity(groups.len());
    for g in groups {
        let mut p = Vec::with_capacity(leaves.len());
        for (c, l) in g.columns.iter().zip(&leaves) {
            p.push(write_chunk(c, l, &mut out)?);
        }
        places.push(p);
    }
    let mut e = Encoder::new();
    e.i32(1, 1);
    e.struct_list(2, 1 + fields.iter().map(count_nodes).sum::<usize>());
    e.element();
    e.binary(4, b"schema");
    e.i32(5, fields.len() as i32);
    e.end();
    for f in fields {
        schema_element(&mut e, f);
    }
    e.i64(3, groups.iter().map(|g| g.rows as i64).sum());
    e.struct_list(4, groups.len());
    for (k, (g, p)) in groups.iter().zip(&places).enumerate() {
        let bytes: usize = p.iter().map(|c| c.bytes).sum();
        e.element();
        e.struct_list(1, p.len());
        for (c, l) in p.iter().zip(&leaves) {
            column_meta(&mut e, l, c);
        }
        e.i64(2, bytes as i64);
        e.i64(3, g.rows as i64);
        e.i64(5, p.first().map_or(0, |c| c.offset) as i64);
        e.i64(6, bytes as i64);
        e.i16(7, k as i16);
        e.end();
    }
    e.struct_list(5, key_value.len());
    for (k, v) in key_value {
        e.element();
        e.binary(1, k.as_bytes());
        e.binary(2, v.as_bytes());
        e.end();
    }
    e.binary(
        6,
        concat!("safecast version ", env!("CARGO_PKG_VERSION")).as_bytes(),
    );
    let footer = e.finish();
    out.extend_from_slice(&footer);
    out.extend_from_slice(&(footer.len() as u32).to_le_bytes());
    out.extend_from_slice(MAGIC);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parquet::Physical;

    #[test]
    fn data_that_does_not_fit_the_schema_is_an_error() {
        let fields = vec![Node::leaf("x", Repetition::Optional, Physical::Int64)];
        let leaf = &super::super::leaves(&fields)[0];
        let group = |c: ColumnData, rows| RowGroup {
            rows,
            columns: vec![c],
        };
        let ok = ColumnData::present(leaf, Values::Int64(vec![1, 2]));
        assert!(write_file(&fields, &[group(ok.clone(), 2)], &[]).is_ok());
        let e = write_file(&fields, &[group(ok.clone(), 3)], &[]).unwrap_err();
        assert!(e.to_string().contains("2 rows; the row group has 3"), "{e}");
        let wrong_type = ColumnData::present(leaf, Values::Float(vec![1.0]));
        assert!(write_file(&fields, &[group(wrong_type, 1)], &[]).is_err());
        let mut deep = ok.clone();
        deep.def[0] = 2;
        assert!(write_file(&fields, &[group(deep, 2)], &[]).is_err());
        let mut missing = ok;
        missing.def[1] = 0; // a null with a value still given
        assert!(write_file(&fields, &[group(missing, 2)], &[]).is_err());
    }
}
