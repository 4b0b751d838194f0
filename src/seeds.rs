//! Seed mixing: every random stream of the experiments and the calibration is drawn from a seed
//! derived from the user's one and a list of integers naming the stream, so that the same seed gives
//! the same result whatever the thread count.

/// The seed of environment `index` drawn from a base `seed`.
pub fn world_seed(seed: u64, index: usize) -> u64 {
    mix_seed(seed, &[0x5749_4f52_4c44, index as u64])
}

/// Mixes a base seed with a list of integers into an independent stream seed (splitmix64 steps).
pub fn mix_seed(seed: u64, parts: &[u64]) -> u64 {
    let mut h = splitmix(seed ^ 0x9E37_79B9_7F4A_7C15);
    for &p in parts {
        h = splitmix(h ^ splitmix(p.wrapping_add(0x632B_E59B_D9B4_E019)));
    }
    h
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
