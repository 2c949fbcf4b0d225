//! Vectors, frames and small numeric helpers shared by every module.

pub use glam::{Mat3, Mat4, Vec2, Vec3, Vec4};

/// π.
pub const PI: f32 = std::f32::consts::PI;
/// 1/π.
pub const INV_PI: f32 = std::f32::consts::FRAC_1_PI;
/// 1/(2π).
pub const INV_TWO_PI: f32 = 0.5 * std::f32::consts::FRAC_1_PI;
/// 1/(4π).
pub const INV_FOUR_PI: f32 = 0.25 * std::f32::consts::FRAC_1_PI;

/// An orthonormal frame; `n` is the local z axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Local x axis.
    pub s: Vec3,
    /// Local y axis.
    pub t: Vec3,
    /// Local z axis (the normal).
    pub n: Vec3,
}

impl Frame {
    /// A frame around the unit normal `n` (Duff et al. 2017, as in Mitsuba's `coordinate_system`).
    #[inline]
    pub fn from_normal(n: Vec3) -> Frame {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let s = Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = Vec3::new(b, sign + n.y * n.y * a, -n.y);
        Frame { s, t, n }
    }

    /// A frame with normal `n` whose `s` axis follows `dpdu` projected onto the tangent plane
    /// (Gram–Schmidt); falls back to `from_normal` when `dpdu` is degenerate.
    #[inline]
    pub fn from_normal_tangent(n: Vec3, dpdu: Vec3) -> Frame {
        let s = dpdu - n * n.dot(dpdu);
        let len2 = s.length_squared();
        if !(len2 > 1e-12) || !len2.is_finite() {
            return Frame::from_normal(n);
        }
        let s = s / len2.sqrt();
        Frame { s, t: n.cross(s), n }
    }

    /// World to local.
    #[inline]
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        Vec3::new(v.dot(self.s), v.dot(self.t), v.dot(self.n))
    }

    /// Local to world.
    #[inline]
    pub fn to_world(&self, v: Vec3) -> Vec3 {
        self.s * v.x + self.t * v.y + self.n * v.z
    }
}

/// cos θ of a local direction.
#[inline]
pub fn cos_theta(w: Vec3) -> f32 {
    w.z
}

/// Reflect local `w` about the z axis (Mitsuba's `reflect(wi)`).
#[inline]
pub fn reflect_local(w: Vec3) -> Vec3 {
    Vec3::new(-w.x, -w.y, w.z)
}

/// Reflect `w` about the unit normal `m`.
#[inline]
pub fn reflect(w: Vec3, m: Vec3) -> Vec3 {
    2.0 * w.dot(m) * m - w
}

/// `x` squared.
#[inline]
pub fn sqr(x: f32) -> f32 {
    x * x
}

/// sqrt that returns 0 for negative arguments.
#[inline]
pub fn safe_sqrt(x: f32) -> f32 {
    x.max(0.0).sqrt()
}

/// atan2(y, x) in (−π, π] without a libm call: octant reduction to [0, tan(π/8)] and the Cephes
/// `atanf` polynomial (≈ 2 ulp). Used for surface parametrisations on hot paths.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        // atan2(±0, +0) = ±0, atan2(±0, −0) = ±π, as libm.
        return if x.is_sign_negative() { PI.copysign(y) } else { y };
    }
    if !(ax.is_finite() && ay.is_finite()) {
        return y.atan2(x);
    }
    // a = atan(min/max) in [0, π/4].
    let (num, den, swap) = if ay > ax { (ax, ay, true) } else { (ay, ax, false) };
    let t = num / den;
    const TAN_PI_8: f32 = 0.414_213_57;
    let (z, offset) = if t > TAN_PI_8 { ((t - 1.0) / (t + 1.0), std::f32::consts::FRAC_PI_4) } else { (t, 0.0) };
    let z2 = z * z;
    let poly = (((8.053_744_5e-2 * z2 - 1.387_768_6e-1) * z2 + 1.997_771_1e-1) * z2 - 3.333_295e-1) * z2 * z + z;
    let mut a = offset + poly;
    if swap {
        a = std::f32::consts::FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    a.copysign(y)
}

/// Transform a point by an affine matrix.
#[inline]
pub fn transform_point(m: &Mat4, p: Vec3) -> Vec3 {
    m.transform_point3(p)
}

/// Transform a direction by an affine matrix.
#[inline]
pub fn transform_vector(m: &Mat4, v: Vec3) -> Vec3 {
    m.transform_vector3(v)
}

/// Transform a normal by an affine matrix (inverse transpose), not normalised.
#[inline]
pub fn transform_normal(m_inv_t: &Mat3, n: Vec3) -> Vec3 {
    *m_inv_t * n
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box.
    pub const EMPTY: Aabb = Aabb { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };
    /// Grow to contain `p`.
    pub fn expand(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    /// Grow to contain `other`.
    pub fn union(&mut self, other: &Aabb) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }
    /// True when nothing was added.
    pub fn is_empty(&self) -> bool {
        !(self.min.x <= self.max.x)
    }
    /// Centre.
    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }
    /// Length of the diagonal.
    pub fn diagonal(&self) -> f32 {
        if self.is_empty() {
            0.0
        } else {
            (self.max - self.min).length()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_matches_libm() {
        let mut worst = 0.0f32;
        let n = 2000;
        for i in 0..n {
            let phi = -PI + 2.0 * PI * (i as f32 + 0.37) / n as f32;
            for r in [1e-3f32, 1.0, 7.5e3] {
                let (y, x) = (r * phi.sin(), r * phi.cos());
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 1e-6, "max abs error {worst}");
        for (y, x) in [(0.0f32, 1.0f32), (0.0, -1.0), (-0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 0.0), (-0.0, -0.0)] {
            assert!((fast_atan2(y, x) - y.atan2(x)).abs() < 1e-6, "({y}, {x})");
            assert_eq!(fast_atan2(y, x).is_sign_negative(), y.atan2(x).is_sign_negative(), "({y}, {x})");
        }
    }

    #[test]
    fn frame_is_orthonormal_and_round_trips() {
        for n in [
            Vec3::Z,
            -Vec3::Z,
            Vec3::X,
            Vec3::new(0.3, -0.5, 0.8).normalize(),
            Vec3::new(0.0, 0.0, -0.9999).normalize(),
        ] {
            let f = Frame::from_normal(n);
            assert!((f.s.length() - 1.0).abs() < 1e-5);
            assert!((f.t.length() - 1.0).abs() < 1e-5);
            assert!(f.s.dot(f.t).abs() < 1e-5 && f.s.dot(f.n).abs() < 1e-5 && f.t.dot(f.n).abs() < 1e-5);
            // right-handed: s × t = n
            assert!((f.s.cross(f.t) - n).length() < 1e-5);
            let v = Vec3::new(0.2, 0.7, -0.4);
            assert!((f.to_world(f.to_local(v)) - v).length() < 1e-5);
        }
    }
}
