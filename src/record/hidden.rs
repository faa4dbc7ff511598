//! Binary encoding of one hidden state (message encoding `safecast.hidden.v1`), little-endian:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | u32 | control step of the inference |
//! | 4 | u32 | inference index in the episode |
//! | 8 | u8 | dtype: 0 = f32, 1 = f16 (IEEE half) |
//! | 9 | u8 | ndim: 1 (`[D]`) or 2 (`[K, D]`) |
//! | 10 | u16 | reserved, 0 |
//! | 12 | ndim × u32 | dims |
//! | 12 + 4·ndim | values | C order |

use crate::types::Hidden;

/// Element type of stored hidden states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HiddenDtype {
    /// 32-bit floats (dtype byte 0).
    F32,
    /// 16-bit floats (dtype byte 1).
    F16,
}

impl HiddenDtype {
    /// `f32` or `f16`.
    pub fn name(self) -> &'static str {
        match self {
            HiddenDtype::F32 => "f32",
            HiddenDtype::F16 => "f16",
        }
    }
}

/// Encodes a hidden state; errors when the shape is not `[D]`/`[K, D]` matching the data.
pub fn encode_hidden(
    step: u32,
    inference: u32,
    h: &Hidden,
    dtype: HiddenDtype,
) -> Result<Vec<u8>, String> {
    let n: usize = h.shape.iter().product();
    if !(1..=2).contains(&h.shape.len()) || n != h.data.len() {
        return Err(format!(
            "hidden shape {:?} does not fit {} values",
            h.shape,
            h.data.len()
        ));
    }
    let item = if dtype == HiddenDtype::F16 { 2 } else { 4 };
    let mut out = Vec::with_capacity(12 + 4 * h.shape.len() + item * n);
    out.extend_from_slice(&step.to_le_bytes());
    out.extend_from_slice(&inference.to_le_bytes());
    out.push(if dtype == HiddenDtype::F16 { 1 } else { 0 });
    out.push(h.shape.len() as u8);
    out.extend_from_slice(&0u16.to_le_bytes());
    for &d in &h.shape {
        let d = u32::try_from(d).map_err(|_| format!("dimension {d} exceeds u32"))?;
        out.extend_from_slice(&d.to_le_bytes());
    }
    match dtype {
        HiddenDtype::F32 => h
            .data
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        HiddenDtype::F16 => h
            .data
            .iter()
            .for_each(|v| out.extend_from_slice(&half::f16::from_f32(*v).to_le_bytes())),
    }
    Ok(out)
}

fn u32_at(b: &[u8], off: usize) -> Result<u32, String> {
    b.get(off..off + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("truncated at byte {off}"))
}

/// Decodes `(step, inference, hidden)`.
pub fn decode_hidden(b: &[u8]) -> Result<(u32, u32, Hidden), String> {
    let step = u32_at(b, 0)?;
    let inference = u32_at(b, 4)?;
    let (dtype, ndim) = match b.get(8..10) {
        Some(&[d, n]) => (d, n as usize),
        _ => return Err("truncated header".into()),
    };
    if !(1..=2).contains(&ndim) {
        return Err(format!("ndim {ndim} is not 1 or 2"));
    }
    let mut shape = Vec::with_capacity(ndim);
    for k in 0..ndim {
        shape.push(u32_at(b, 12 + 4 * k)? as usize);
    }
    let n: usize = shape.iter().product();
    let body = &b[12 + 4 * ndim..];
    let data: Vec<f32> = match dtype {
        0 if body.len() == 4 * n => body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        1 if body.len() == 2 * n => body
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        0 | 1 => return Err(format!("{} value bytes for shape {shape:?}", body.len())),
        other => return Err(format!("unknown dtype code {other}")),
    };
    Ok((step, inference, Hidden { shape, data }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_round_trip() {
        let h = Hidden {
            shape: vec![2, 3],
            data: vec![1.0, 2.0, 3.0, -1.0, 0.5, 0.25],
        };
        let b = encode_hidden(40, 8, &h, HiddenDtype::F32).unwrap();
        assert_eq!(b.len(), 12 + 8 + 24);
        assert_eq!(&b[0..4], &40u32.to_le_bytes());
        assert_eq!(b[8], 0);
        assert_eq!(b[9], 2);
        assert_eq!(&b[12..16], &2u32.to_le_bytes());
        assert_eq!(&b[20..24], &1.0f32.to_le_bytes());
        assert_eq!(decode_hidden(&b).unwrap(), (40, 8, h.clone()));
        let b16 = encode_hidden(40, 8, &h, HiddenDtype::F16).unwrap();
        assert_eq!(b16.len(), 12 + 8 + 12);
        assert_eq!(decode_hidden(&b16).unwrap().2, h);
        assert!(decode_hidden(&b[..b.len() - 1]).is_err());
        assert!(
            encode_hidden(
                0,
                0,
                &Hidden {
                    shape: vec![4],
                    data: vec![0.0; 3]
                },
                HiddenDtype::F32
            )
            .is_err()
        );
    }
}
