//! The one stable hash of the crate (64-bit FNV-1a) and the seed mixer built on SplitMix64.
//!
//! Seeds derived from names (perturbation ids, task names, conditions) and the learned policy's
//! prompt embedding depend on these exact bits: never change the constants.

#![warn(missing_docs)]

const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a, 64 bit, of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(OFFSET_BASIS, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// FNV-1a, 64 bit, of the UTF-8 bytes of `text`.
pub fn fnv1a64_str(text: &str) -> u64 {
    fnv1a64(text.as_bytes())
}

/// Mixes a perturbation seed with the task and init (SplitMix64 finaliser).
pub fn episode_seed(seed: u64, task_index: usize, init: usize) -> u64 {
    let mut z = seed
        ^ (task_index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (init as u64)
            .wrapping_mul(0xbf58_476d_1ce4_e5b9)
            .rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values the five former copies gave (and the reference FNV-1a definition gives).
    #[test]
    fn bits_are_those_of_the_former_copies() {
        let cases: [(&[u8], u64); 7] = [
            (b"", 0xcbf2_9ce4_8422_2325),
            (b"a", 0xaf63_dc4c_8601_ec8c),
            (b"foobar", 0x8594_4171_f739_67e8),
            (b"lighting", 0xbdb1_db35_f64f_56c9),
            (b"combined_vision_language", 0x0fb1_fa02_7b29_ba96),
            (b"demo/pick_up_the_black_bowl", 0xba8c_3556_8c67_7e93),
            (&[0, 255, 128, 7], 0xd865_b87b_f628_b2c5),
        ];
        for (bytes, want) in cases {
            assert_eq!(fnv1a64(bytes), want, "{bytes:?}");
        }
        assert_eq!(fnv1a64_str("foobar"), 0x8594_4171_f739_67e8);
    }
}
