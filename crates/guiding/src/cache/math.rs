//! Small helpers for 3D vectors stored as `[f32; 3]` (the crate knows no vector library).

/// A point or vector in world space.
pub type Vec3 = [f32; 3];

#[inline]
pub(crate) fn dot(a: Vec3, b: Vec3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Squared distance, always evaluated in the same order (the kNN tests compare bit for bit).
#[inline]
pub(crate) fn dist2(a: Vec3, b: Vec3) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

#[inline]
pub(crate) fn is_finite(a: Vec3) -> bool {
    a[0].is_finite() && a[1].is_finite() && a[2].is_finite()
}

/// `a / |a|`, or `None` for a zero-length or non-finite vector.
#[inline]
pub(crate) fn normalize(a: Vec3) -> Option<Vec3> {
    let l2 = dot(a, a);
    if !(l2 > 0.0) || !l2.is_finite() {
        return None;
    }
    let inv = 1.0 / l2.sqrt();
    let r = [a[0] * inv, a[1] * inv, a[2] * inv];
    is_finite(r).then_some(r)
}

/// The 64-bit finaliser (SplitMix64's), for hashing keys and deriving seeds.
pub(crate) use splitmix::mix64;

/// Hash of a sequence of 32-bit words.
#[inline]
pub(crate) fn hash_words(seed: u64, words: &[u32]) -> u64 {
    let mut h = mix64(seed ^ 0x243f_6a88_85a3_08d3);
    for &w in words {
        h = mix64(h ^ w as u64).wrapping_add(0x9e37_79b9_7f4a_7c15);
    }
    h
}
