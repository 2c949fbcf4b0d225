//! Deterministic per-pixel random streams (Mitsuba's `independent` sampler).
//!
//! Every (seed, pixel, sample index) triple starts its own PCG32 stream, so an image depends only
//! on the scene, the sample count and the seed — never on threads or scheduling.

use crate::math::Vec2;

/// A PCG32 generator (O'Neill 2014), the generator Mitsuba's independent sampler uses.
#[derive(Clone, Debug)]
pub struct Sampler {
    state: u64,
    inc: u64,
}

const PCG_MULT: u64 = 0x5851_f42d_4c95_7f2d;

/// SplitMix64 finaliser (the workspace's one, from `guiding`): decorrelates consecutive seeds.
pub use guiding::mix64;

impl Sampler {
    /// A stream from an explicit state and sequence.
    pub fn from_seed(seed: u64, sequence: u64) -> Sampler {
        let mut s = Sampler { state: 0, inc: (sequence << 1) | 1 };
        s.next_u32();
        s.state = s.state.wrapping_add(seed);
        s.next_u32();
        s
    }

    /// The stream of sample `sample_index` of pixel `pixel_index` under the user seed `seed`.
    pub fn for_pixel_sample(seed: u64, pixel_index: u64, sample_index: u64) -> Sampler {
        let a = mix64(seed ^ mix64(pixel_index.wrapping_add(0x9e37_79b9_7f4a_7c15)));
        let b = mix64(a ^ sample_index.wrapping_mul(0xd1b5_4a32_d192_ed03));
        Sampler::from_seed(b, mix64(a.wrapping_add(1)))
    }

    /// Next uniform 32-bit integer.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn next_1d(&mut self) -> f32 {
        // 24 random mantissa bits: exactly representable, never 1.0.
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in [0, 1)².
    #[inline]
    pub fn next_2d(&mut self) -> Vec2 {
        let x = self.next_1d();
        Vec2::new(x, self.next_1d())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let mut a = Sampler::for_pixel_sample(1, 2, 3);
        let mut b = Sampler::for_pixel_sample(1, 2, 3);
        let mut c = Sampler::for_pixel_sample(1, 2, 4);
        let xa: Vec<u32> = (0..8).map(|_| a.next_u32()).collect();
        let xb: Vec<u32> = (0..8).map(|_| b.next_u32()).collect();
        let xc: Vec<u32> = (0..8).map(|_| c.next_u32()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
    }

    #[test]
    fn uniform_mean_and_range() {
        let mut s = Sampler::for_pixel_sample(7, 0, 0);
        let n = 200_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let x = s.next_1d();
            assert!((0.0..1.0).contains(&x));
            sum += x as f64;
        }
        let mean = sum / n as f64;
        // Standard error of the mean of U(0,1) is sqrt(1/12/n) ≈ 6.5e-4; allow 5 sigma.
        assert!((mean - 0.5).abs() < 5.0 * (1.0f64 / 12.0 / n as f64).sqrt(), "mean {mean}");
    }
}
