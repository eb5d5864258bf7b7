//! The primitives on the CPU: what `selftest` and the tests check the GPU
//! against (short and obviously right).

pub fn exclusive_scan(input: &[u32]) -> Vec<u32> {
    let mut sum = 0u32;
    input
        .iter()
        .map(|&x| {
            let out = sum;
            sum = sum.wrapping_add(x);
            out
        })
        .collect()
}

/// Stable sort of (key, value) pairs by the low `key_bits` bits of the key.
pub fn sort_pairs(keys: &[u32], values: &[u32], key_bits: u32) -> (Vec<u32>, Vec<u32>) {
    let mask = if key_bits >= 32 {
        u32::MAX
    } else {
        (1u32 << key_bits) - 1
    };
    let mut pairs: Vec<(u32, u32)> = keys.iter().copied().zip(values.iter().copied()).collect();
    pairs.sort_by_key(|&(k, _)| k & mask); // sort_by_key is stable
    pairs.into_iter().unzip()
}

pub fn compact(flags: &[u32]) -> Vec<u32> {
    (0..flags.len() as u32)
        .filter(|&i| flags[i as usize] != 0)
        .collect()
}
