//! Parquet's RLE / bit-packed hybrid encoding, used for repetition and definition levels and
//! for dictionary indices.

use super::{ParquetError, VarintError, read_varint, write_varint};

/// Bits needed to store values up to `max`.
pub fn bit_width(max: u32) -> u8 {
    (32 - max.leading_zeros()) as u8
}

/// Decodes `n` values of `width` bits (at most 32) from `buf`.
pub fn decode(buf: &[u8], width: u8, n: usize) -> Result<Vec<u32>, ParquetError> {
    if width > 32 {
        return Err(ParquetError::page(format!("bit width {width} over 32")));
    }
    let mut out = Vec::with_capacity(n.min(buf.len().saturating_mul(8).max(1 << 16)));
    let mut pos = 0;
    let value_bytes = usize::from(width).div_ceil(8);
    while out.len() < n {
        let header = read_varint(buf, &mut pos).map_err(|e| match e {
            VarintError::Truncated => ParquetError::page("RLE run header ends early"),
            VarintError::TooLong => ParquetError::page("RLE run header too long"),
        })?;
        if header & 1 == 0 {
            // An RLE run: a count, then one value in `value_bytes` little-endian bytes.
            let count = usize::try_from(header >> 1).unwrap_or(usize::MAX);
            let end = pos + value_bytes;
            let b = buf
                .get(pos..end)
                .ok_or_else(|| ParquetError::page("RLE run value ends early"))?;
            pos = end;
            let v = b
                .iter()
                .enumerate()
                .fold(0u32, |acc, (i, &x)| acc | (u32::from(x) << (8 * i)));
            if width < 32 && v >> width != 0 {
                return Err(ParquetError::page(format!(
                    "RLE value {v} wider than {width} bits"
                )));
            }
            let take = count.min(n - out.len());
            if count == 0 {
                return Err(ParquetError::page("RLE run of length 0"));
            }
            out.extend(std::iter::repeat_n(v, take));
        } else {
            // Bit-packed groups of 8 values, least significant bit first.
            let groups = usize::try_from(header >> 1).unwrap_or(usize::MAX);
            let bytes = groups
                .checked_mul(usize::from(width))
                .ok_or_else(|| ParquetError::page("bit-packed run too long"))?;
            let end = pos
                .checked_add(bytes)
                .filter(|&e| e <= buf.len())
                .ok_or_else(|| ParquetError::page("bit-packed run ends early"))?;
            let run = &buf[pos..end];
            pos = end;
            let total = groups * 8;
            let take = total.min(n - out.len());
            if groups == 0 {
                return Err(ParquetError::page("bit-packed run of 0 groups"));
            }
            let w = usize::from(width);
            for i in 0..take {
                let mut v = 0u32;
                for bit in 0..w {
                    let at = i * w + bit;
                    v |= u32::from((run[at / 8] >> (at % 8)) & 1) << bit;
                }
                out.push(v);
            }
        }
    }
    Ok(out)
}

/// Encodes `values` (each below `1 << width`) as RLE runs only.
pub fn encode(values: &[u16], width: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let value_bytes = usize::from(width).div_ceil(8);
    let mut i = 0;
    while i < values.len() {
        let v = values[i];
        let run = values[i..].iter().take_while(|&&x| x == v).count();
        write_varint(&mut out, (run as u64) << 1);
        out.extend_from_slice(&u32::from(v).to_le_bytes()[..value_bytes]);
        i += run;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rle_runs_round_trip() {
        let v: Vec<u16> = [vec![3; 200], vec![0; 1], vec![2; 7], vec![3; 1]].concat();
        let enc = encode(&v, 2);
        let dec = decode(&enc, 2, v.len()).unwrap();
        assert_eq!(dec, v.iter().map(|&x| u32::from(x)).collect::<Vec<_>>());
        assert_eq!(bit_width(0), 0);
        assert_eq!(bit_width(1), 1);
        assert_eq!(bit_width(3), 2);
        assert_eq!(bit_width(4), 3);
    }

    #[test]
    fn bit_packed_groups_decode_lsb_first() {
        // One group of 8 values 0..8 at width 3, as the format's own example packs them.
        let buf = [0x03, 0b1000_1000, 0b1100_0110, 0b1111_1010];
        assert_eq!(decode(&buf, 3, 8).unwrap(), (0..8).collect::<Vec<u32>>());
        // Fewer values than the group holds: the padding is dropped.
        assert_eq!(decode(&buf, 3, 5).unwrap(), (0..5).collect::<Vec<u32>>());
    }

    #[test]
    fn bad_runs_are_errors() {
        assert!(decode(&[], 1, 1).is_err());
        assert!(decode(&[0x02], 1, 1).is_err()); // value byte missing
        assert!(decode(&[0x02, 0x05], 1, 1).is_err()); // 5 does not fit 1 bit
        assert!(decode(&[0x03, 0x00], 3, 8).is_err()); // group shorter than 3 bytes
        assert!(decode(&[0x00, 0x00], 1, 1).is_err()); // zero-length run
        assert!(decode(&[0xff, 0xff, 0xff, 0xff, 0x0f], 8, 1).is_err());
        assert!(decode(&[0x02, 0x00], 33, 1).is_err());
    }
}
