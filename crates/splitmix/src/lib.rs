//! SplitMix64 (Steele, Lea and Flood 2014, "Fast splittable pseudorandom number generators"):
//! the workspace's one small deterministic generator, and its 64-bit finaliser [`mix64`].
//!
//! It lives in a crate of its own, with no dependencies, because both the guiding library (EM
//! seeding, the BSDF tables' fits, hashing) and the χ² harness it is tested with need it, and
//! the harness must not depend on the library it tests; the renderer and the Python bindings
//! reach it through `guiding` or directly. The streams are part of the results (fitted tables,
//! trained fields, images, Python's documented `sample`), so the arithmetic below must not
//! change.
#![no_std]

/// The golden-ratio increment of the state (2⁶⁴/φ, odd).
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// The SplitMix64 finaliser (a bijection of 64-bit words with good avalanche): for hashing
/// keys and deriving independent seeds from consecutive ones.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// SplitMix64: 64 bits of state. The state starts at the seed; each draw adds
/// 0x9E3779B97F4A7C15 to it and returns [`mix64`] of the new state.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// The generator whose state is `seed`.
    #[inline]
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The generator's state (for persistence: [`SplitMix64::new`] of it continues the stream).
    #[inline]
    pub fn state(&self) -> u64 {
        self.0
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        mix64(self.0)
    }

    /// Uniform in [0, 1): the top 24 bits of a draw times 2⁻²⁴ (exact in f32, never 1).
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in [0, 1): the top 53 bits of a draw times 2⁻⁵³ (exact in f64, never 1).
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs for seed 1234567, from the reference C code of Vigna's
    /// `splitmix64.c` (x = 1234567; next() three times), which this must reproduce.
    #[test]
    fn matches_the_reference_stream() {
        let mut r = SplitMix64::new(1_234_567);
        let want = [6_457_827_717_110_365_317u64, 3_203_168_211_198_807_973, 9_817_491_932_198_370_423];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
        assert_eq!(r.state(), 1_234_567u64.wrapping_add(GAMMA.wrapping_mul(3)));
    }

    #[test]
    fn floats_are_the_top_bits() {
        let mut a = SplitMix64::new(7);
        let mut b = a.clone();
        let u = b.next_u64();
        assert_eq!(a.next_f32(), (u >> 40) as f32 / (1u64 << 24) as f32);
        let mut c = SplitMix64::new(7);
        assert_eq!(c.next_f64(), (u >> 11) as f64 / (1u64 << 53) as f64);
        // Never 1: the largest draw maps below it.
        assert!(((u64::MAX >> 40) as f32 * (1.0 / 16_777_216.0)) < 1.0);
        assert!(((u64::MAX >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)) < 1.0);
    }
}
