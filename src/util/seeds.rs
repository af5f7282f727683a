//! Portable seed derivation: every random stream of a run comes from the master seed and a
//! name (site, species, purpose, index) through SplitMix64 and FNV-1a, so it is the same on
//! every platform, backend and thread count.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// The seed of one (site, species) experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Key(u64);

impl Key {
    pub fn new(seed: u64, site: &str, species: &str) -> Self {
        Key(splitmix(splitmix(seed) ^ fnv1a(site)) ^ fnv1a(species).rotate_left(17))
    }

    /// An independent ChaCha8 stream for one purpose and index.
    pub fn rng(&self, purpose: &str, index: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(splitmix(self.0 ^ fnv1a(purpose)) ^ splitmix(index))
    }
}

/// A ChaCha8 stream of `seed` selected by a numeric purpose and index, for generators that
/// draw many parallel streams from one seed (the synthetic reef).
pub fn stream(seed: u64, purpose: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index);
    rng
}
