//! Sphere (Mitsuba's `sphere`): an exact sphere traced as an Embree user geometry.
//!
//! Parameters (read by the loader, see [`super::builders::sphere`]):
//!
//! * `center` (point, default (0, 0, 0)): centre of the sphere;
//! * `radius` (float, default 1): radius of the sphere;
//! * `to_world` (transform, default identity): object to world, applied after `center` and
//!   `radius`; only similarity transforms make sense (the world radius is the length of the
//!   transformed x axis); a mirroring transform flips the normals, as in Mitsuba;
//! * `flip_normals` (bool, default `false`): normals point inward instead of outward.
//!
//! Intersection solves the quadratic in f64 from the foot of the perpendicular from the centre
//! to the ray (stable for far and grazing rays), so hits are right from outside and inside; the
//! hit point is re-projected onto the sphere.
//!
//! uv follows Mitsuba: u = φ / 2π (φ = atan2(y, x) in [0, 2π)), v = θ / π (θ from +z), in the
//! world-aligned frame at the centre (Mitsuba's frame would include the rotation of `to_world`,
//! which [`super::ShapeKind::Sphere`] does not keep). dp/du ∝ (-y, x, 0) sets the shading frame's
//! `s` axis.
//!
//! Sampling: uniform by area for `sample_position`; `sample_direction` samples the cone of
//! directions toward the visible cap from outside (Mitsuba's strategy) and uniformly by area
//! from inside.

use super::embree::{UserGeometry, UserHit, UserRay};
use super::interaction::{Ray, SurfaceInteraction};
use super::{DirectionSample, Hit, PositionSample};
use crate::math::{Aabb, Frame, Vec2, Vec3, PI};

/// Mitsuba's `math::RayEpsilon<float>`.
const RAY_EPSILON: f32 = f32::EPSILON / 2.0 * 1500.0;

/// Surface area 4πr².
#[inline]
pub(crate) fn area(radius: f32) -> f32 {
    4.0 * PI * radius * radius
}

/// Bounds.
pub(crate) fn bbox(center: Vec3, radius: f32) -> Aabb {
    Aabb { min: center - Vec3::splat(radius), max: center + Vec3::splat(radius) }
}

/// Mitsuba's sphere uv of the unit direction `n` from the centre.
#[inline]
fn sphere_uv(n: Vec3) -> Vec2 {
    let theta = crate::math::fast_atan2((n.x * n.x + n.y * n.y).sqrt(), n.z);
    let mut phi = crate::math::fast_atan2(n.y, n.x);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    Vec2::new(phi * (0.5 / PI), theta * (1.0 / PI))
}

/// Uniform direction on the unit sphere.
#[inline]
fn uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u.y).sin_cos();
    Vec3::new(r * c, r * s, z)
}

/// Uniform direction in the cone of directions within θ_max of +z, given 1 - cos θ_max
/// (pass it directly, so that narrow cones keep their precision).
#[inline]
pub fn square_to_uniform_cone(u: Vec2, one_minus_cos_max: f32) -> Vec3 {
    let a = u.x * one_minus_cos_max; // 1 - cos θ
    let cos_t = 1.0 - a;
    let sin_t = (a * (2.0 - a)).max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u.y).sin_cos();
    Vec3::new(c * sin_t, s * sin_t, cos_t)
}

/// Density of [`square_to_uniform_cone`] (per solid angle, for directions inside the cone).
#[inline]
pub fn square_to_uniform_cone_pdf(one_minus_cos_max: f32) -> f32 {
    if one_minus_cos_max > 0.0 {
        1.0 / (2.0 * PI * one_minus_cos_max)
    } else {
        0.0
    }
}

/// `Some(sin²θ_max, 1 - cos θ_max)` of the cone subtended by the sphere if `ref_p` counts as
/// outside (Mitsuba's test: shrunk by RayEpsilon for outward normals so that points on the
/// surface see a hemisphere; grown for inward normals so that they count as inside).
#[inline]
fn cone_from(center: Vec3, radius: f32, flip: bool, ref_p: Vec3) -> Option<(f32, f32)> {
    let dc2 = (center - ref_p).length_squared();
    let r_adj = radius * if flip { 1.0 + RAY_EPSILON } else { 1.0 - RAY_EPSILON };
    if !(dc2 > r_adj * r_adj) {
        return None;
    }
    let sin2 = (radius * radius / dc2).min(1.0);
    let cos = (1.0 - sin2).max(0.0).sqrt();
    // 1 - cos = sin² / (1 + cos), free of cancellation
    Some((sin2, sin2 / (1.0 + cos)))
}

/// Uniform-by-area sample.
pub(crate) fn sample_position(center: Vec3, radius: f32, flip: bool, u: Vec2) -> PositionSample {
    let local = uniform_sphere(u);
    let p = center + local * radius;
    let n = if flip { -local } else { local };
    PositionSample { p, n, uv: sphere_uv(local), pdf: 1.0 / area(radius) }
}

/// Sample a point as seen from `ref_p` (cone from outside, area from inside).
pub(crate) fn sample_direction(center: Vec3, radius: f32, flip: bool, ref_p: Vec3, u: Vec2) -> Option<DirectionSample> {
    let (local, pdf_cone) = match cone_from(center, radius, flip, ref_p) {
        Some((sin2_max, omc_max)) => {
            // A direction within the cone around the axis toward the centre: 1 - cos θ is
            // uniform on [0, 1 - cos θmax] ...
            let a = u.x * omc_max;
            let cos_t = 1.0 - a;
            let sin2 = (a * (2.0 - a)).max(0.0);
            // ... and the angle α at the centre between the axis (centre → ref_p) and the near
            // intersection point, by the law of sines in the triangle (ref_p, centre, point):
            // cos α = (d_c / r) sin²θ + cos θ √(1 − (d_c / r)² sin²θ), (d_c / r)² = 1 / sin²θmax.
            let inv_sin2_max = 1.0 / sin2_max;
            let cos_a = sin2 * inv_sin2_max.sqrt() + cos_t * (1.0 - sin2 * inv_sin2_max).max(0.0).sqrt();
            let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
            let (sp, cp) = (2.0 * PI * u.y).sin_cos();
            let axis = (ref_p - center).normalize();
            let n = Frame::from_normal(axis).to_world(Vec3::new(cp * sin_a, sp * sin_a, cos_a));
            (n, Some(square_to_uniform_cone_pdf(omc_max)))
        }
        None => (uniform_sphere(u), None),
    };
    let local = local.normalize();
    let p = center + local * radius;
    let v = p - ref_p;
    let dist2 = v.length_squared();
    if !(dist2 > 0.0) {
        return None;
    }
    let dist = dist2.sqrt();
    let d = v / dist;
    let pdf = match pdf_cone {
        Some(pdf) => pdf,
        None => dist2 / (d.dot(local).abs() * area(radius)),
    };
    if !pdf.is_finite() || !(pdf > 0.0) || !d.is_finite() {
        return None;
    }
    let n = if flip { -local } else { local };
    Some(DirectionSample { p, n, uv: sphere_uv(local), d, dist, pdf })
}

/// Solid-angle density of [`sample_direction`] for the point `p` on the sphere.
pub(crate) fn pdf_direction(center: Vec3, radius: f32, flip: bool, ref_p: Vec3, p: Vec3) -> f32 {
    let pdf = match cone_from(center, radius, flip, ref_p) {
        Some((_, omc_max)) => square_to_uniform_cone_pdf(omc_max),
        None => {
            let v = p - ref_p;
            let dist2 = v.length_squared();
            let n = (p - center) / radius;
            // |cos| = |v·n| / |v|
            dist2 * dist2.sqrt() / (v.dot(n).abs() * area(radius))
        }
    };
    if pdf.is_finite() && pdf > 0.0 {
        pdf
    } else {
        0.0
    }
}

/// The surface interaction of a hit at `hit.t`.
#[inline]
pub(crate) fn interaction(
    center: Vec3,
    radius: f32,
    flip: bool,
    ray: &Ray,
    hit: &Hit,
    shape: u32,
) -> SurfaceInteraction {
    let local = (ray.at(hit.t) - center).normalize_or(Vec3::Z);
    // Re-project onto the sphere.
    let p = center + local * radius;
    let uv = sphere_uv(local);
    let dpdu = Vec3::new(-local.y, local.x, 0.0);
    let n = if flip { -local } else { local };
    let sh = Frame::from_normal_tangent(n, dpdu);
    SurfaceInteraction { p, t: hit.t, ng: n, sh, uv, shape, prim: hit.prim, wi: sh.to_local(-ray.d) }
}

/// The Embree user geometry of a sphere (f64 centre and radius).
pub(crate) struct SphereGeometry {
    c: [f64; 3],
    r: f64,
    bounds: Aabb,
}

impl SphereGeometry {
    pub fn new(center: Vec3, radius: f32) -> SphereGeometry {
        // Slightly enlarged bounds: f32 rounding must never cull a true hit.
        let pad = radius * 1e-6 + center.abs().max_element() * 1e-7;
        SphereGeometry {
            c: [center.x as f64, center.y as f64, center.z as f64],
            r: radius as f64,
            bounds: Aabb { min: center - Vec3::splat(radius + pad), max: center + Vec3::splat(radius + pad) },
        }
    }

    /// Both roots (t0 ≤ t1) of |o + t d - c| = r, or `None` if the line misses.
    #[inline]
    pub fn roots(&self, o: Vec3, d: Vec3) -> Option<(f64, f64)> {
        let o = [o.x as f64 - self.c[0], o.y as f64 - self.c[1], o.z as f64 - self.c[2]];
        let d = [d.x as f64, d.y as f64, d.z as f64];
        let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if !(dd > 0.0) {
            return None;
        }
        // Foot of the perpendicular from the centre: t_c, and the squared distance h² there.
        let tc = -(o[0] * d[0] + o[1] * d[1] + o[2] * d[2]) / dd;
        let f = [o[0] + tc * d[0], o[1] + tc * d[1], o[2] + tc * d[2]];
        let h2 = self.r * self.r - (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
        if !(h2 >= 0.0) {
            return None;
        }
        let half = (h2 / dd).sqrt();
        Some((tc - half, tc + half))
    }
}

impl UserGeometry for SphereGeometry {
    fn bounds(&self) -> Aabb {
        self.bounds
    }

    #[inline]
    fn intersect(&self, ray: &UserRay) -> Option<UserHit> {
        let (t0, t1) = self.roots(ray.o, ray.d)?;
        let (tn, tf) = (ray.tnear as f64, ray.tfar as f64);
        let t = if t0 > tn && t0 < tf {
            t0
        } else if t1 > tn && t1 < tf {
            t1
        } else {
            return None;
        };
        let t32 = t as f32;
        let ng = ray.o + ray.d * t32 - Vec3::new(self.c[0] as f32, self.c[1] as f32, self.c[2] as f32);
        Some(UserHit { t: t32, u: 0.0, v: 0.0, ng })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{check_direction_sampling, chi2_direction_sampling, spawn_self_intersections};
    use super::super::*;
    use super::*;
    use crate::sampler::Sampler;

    fn sphere(c: Vec3, r: f32, flip: bool) -> Vec<Shape> {
        vec![Shape::new(ShapeKind::Sphere { center: c, radius: r }, 0, None, flip)]
    }

    #[test]
    fn hits_from_outside_and_inside() {
        let c = Vec3::new(1.0, 2.0, 3.0);
        let shapes = sphere(c, 2.0, false);
        let accel = Accel::new(&shapes).unwrap();
        // From outside along -x toward the centre: hit at x = 3.
        let ray = Ray::new(Vec3::new(10.0, 2.0, 3.0), -Vec3::X);
        let hit = accel.intersect(&ray).unwrap();
        assert!((hit.t - 7.0).abs() < 1e-5);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.p - Vec3::new(3.0, 2.0, 3.0)).length() < 1e-6);
        assert!((si.ng - Vec3::X).length() < 1e-6 && (si.sh.n - Vec3::X).length() < 1e-6);
        assert!((si.wi - Vec3::Z).length() < 1e-5);
        // uv at +x: φ = 0, θ = π/2
        assert!((si.uv - Vec2::new(0.0, 0.5)).length() < 1e-6);
        // From inside (the centre): the far side at distance r, normal outward, wi below.
        let ray = Ray::new(c, Vec3::Y);
        let hit = accel.intersect(&ray).unwrap();
        assert!((hit.t - 2.0).abs() < 1e-5);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.ng - Vec3::Y).length() < 1e-6);
        assert!(si.wi.z < -0.9999);
        // +y: φ = π/2 → u = 1/4
        assert!((si.uv - Vec2::new(0.25, 0.5)).length() < 1e-6);
        // Sphere behind the ray, and a miss to the side.
        assert!(accel.intersect(&Ray::new(Vec3::new(10.0, 2.0, 3.0), Vec3::X)).is_none());
        assert!(accel.intersect(&Ray::new(Vec3::new(10.0, 4.01, 3.0), -Vec3::X)).is_none());
        // tmax before the sphere.
        assert!(accel.intersect(&Ray { o: Vec3::new(10.0, 2.0, 3.0), d: -Vec3::X, tmax: 6.9 }).is_none());
        // Occlusion.
        assert!(accel.occluded(&Ray { o: Vec3::new(10.0, 2.0, 3.0), d: -Vec3::X, tmax: 7.1 }));
        assert!(!accel.occluded(&Ray { o: Vec3::new(10.0, 2.0, 3.0), d: -Vec3::X, tmax: 6.9 }));
        assert!(accel.occluded(&Ray { o: c, d: Vec3::Z, tmax: 2.1 }));
        assert!(!accel.occluded(&Ray { o: c, d: Vec3::Z, tmax: 1.9 }));
    }

    #[test]
    fn uv_and_poles() {
        let shapes = sphere(Vec3::ZERO, 1.0, false);
        let accel = Accel::new(&shapes).unwrap();
        // The north pole: θ = 0 → v = 0; frame still orthonormal.
        let ray = Ray::new(Vec3::new(0.0, 0.0, 5.0), -Vec3::Z);
        let si = shapes[0].interaction(&ray, &accel.intersect(&ray).unwrap(), 0);
        assert!(si.uv.y.abs() < 1e-6);
        assert!((si.sh.s.length() - 1.0).abs() < 1e-5 && si.sh.s.dot(si.sh.n).abs() < 1e-5);
        // -x: φ = π → u = 1/2; south-west direction: φ = 5π/4.
        let ray = Ray::new(Vec3::new(-5.0, 0.0, 0.0), Vec3::X);
        let si = shapes[0].interaction(&ray, &accel.intersect(&ray).unwrap(), 0);
        assert!((si.uv - Vec2::new(0.5, 0.5)).length() < 1e-6);
        let d = Vec3::new(1.0, 1.0, 0.0).normalize();
        let ray = Ray::new(-d * 5.0, d);
        let si = shapes[0].interaction(&ray, &accel.intersect(&ray).unwrap(), 0);
        assert!((si.uv - Vec2::new(0.625, 0.5)).length() < 1e-6);
        // s follows dp/du = (-y, x, 0): at (-1, -1, 0)/√2 that is (1, -1, 0)/√2.
        assert!((si.sh.s - Vec3::new(1.0, -1.0, 0.0).normalize()).length() < 1e-5);
        assert!((si.sh.s.cross(si.sh.t) - si.sh.n).length() < 1e-5);
    }

    #[test]
    fn flip_normals_points_inward() {
        let shapes = sphere(Vec3::ZERO, 1.0, true);
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::ZERO, Vec3::X);
        let si = shapes[0].interaction(&ray, &accel.intersect(&ray).unwrap(), 0);
        assert!((si.ng + Vec3::X).length() < 1e-6 && (si.sh.n + Vec3::X).length() < 1e-6);
        assert!(si.wi.z > 0.9999, "seen from inside, the front side");
        let ps = shapes[0].sample_position(Vec2::new(0.3, 0.7));
        assert!((ps.n + ps.p).length() < 1e-5);
    }

    #[test]
    fn precise_for_far_and_grazing_rays() {
        // A small sphere far away: hits must land on the surface to f32 precision.
        let c = Vec3::new(1000.0, -500.0, 2000.0);
        let r = 0.5;
        let shapes = sphere(c, r, false);
        let accel = Accel::new(&shapes).unwrap();
        let mut rng = Sampler::from_seed(3, 3);
        let mut hits = 0;
        for _ in 0..2000 {
            let target = c + uniform_sphere(rng.next_2d()) * r * 0.999;
            let o = Vec3::ZERO;
            let ray = Ray::new(o, (target - o).normalize());
            if let Some(hit) = accel.intersect(&ray) {
                hits += 1;
                let si = shapes[0].interaction(&ray, &hit, 0);
                // f32 world coordinates near 2000: ulp 1.2e-4
                assert!(((si.p - c).length() - r).abs() < 3e-4);
                assert!((ray.at(hit.t) - si.p).length() < 1e-3);
            }
        }
        assert!(hits > 1900);
        // Grazing: a ray tangent within 1e-4 of the rim still hits, one just outside misses.
        let shapes = sphere(Vec3::ZERO, 1.0, false);
        let accel = Accel::new(&shapes).unwrap();
        assert!(accel.intersect(&Ray::new(Vec3::new(-10.0, 0.9999, 0.0), Vec3::X)).is_some());
        assert!(accel.intersect(&Ray::new(Vec3::new(-10.0, 1.0001, 0.0), Vec3::X)).is_none());
    }

    #[test]
    fn spawned_rays_do_not_self_intersect() {
        for (c, r) in [(Vec3::ZERO, 1.0), (Vec3::new(40.0, -30.0, 100.0), 3.0)] {
            let shapes = sphere(c, r, false);
            let accel = Accel::new(&shapes).unwrap();
            let bad = spawn_self_intersections(&shapes, &accel, 10_000, 1e-3 * r);
            assert_eq!(bad, 0);
        }
    }

    #[test]
    fn cone_warp_matches_its_pdf() {
        // Moments of cos θ for a uniform cone: E[cos θ] = 1 - (1 - cos θmax)/2.
        let mut rng = Sampler::from_seed(8, 1);
        for omc in [1e-6f32, 0.01, 0.5, 1.0, 2.0] {
            let n = 20000;
            let mut s = 0.0f64;
            let mut inside = true;
            for _ in 0..n {
                let w = square_to_uniform_cone(rng.next_2d(), omc);
                assert!((w.length() - 1.0).abs() < 1e-5);
                inside &= 1.0 - w.z <= omc * 1.0001 + 1e-7;
                s += (1.0 - w.z) as f64;
            }
            assert!(inside);
            // 1 - cos θ is uniform on [0, omc]: mean omc/2, sd of the mean omc/√(12 n)
            let mean = s / n as f64;
            assert!((mean - omc as f64 / 2.0).abs() < 5.0 * omc as f64 / (12.0 * n as f64).sqrt());
            // pdf × solid angle of the cone = 1
            assert!((square_to_uniform_cone_pdf(omc) * 2.0 * PI * omc - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn direction_sampling_from_outside() {
        let shape = &sphere(Vec3::new(0.5, -0.3, 2.0), 0.8, false)[0];
        check_direction_sampling(shape, Vec3::new(0.1, 0.2, -0.4), 200_000, false);
        // Far away (narrow cone)
        let shape = &sphere(Vec3::new(0.0, 0.0, 30.0), 1.0, false)[0];
        check_direction_sampling(shape, Vec3::ZERO, 200_000, false);
    }

    #[test]
    fn direction_sampling_from_inside() {
        let shape = &sphere(Vec3::new(0.5, -0.3, 2.0), 1.5, false)[0];
        check_direction_sampling(shape, Vec3::new(0.9, 0.2, 1.6), 100_000, false);
        let shape = &sphere(Vec3::new(0.5, -0.3, 2.0), 1.5, true)[0];
        check_direction_sampling(shape, Vec3::new(0.9, 0.2, 1.6), 100_000, false);
    }

    #[test]
    fn sample_direction_chi2_sphere_outside() {
        let shape = &sphere(Vec3::new(0.5, -0.3, 2.0), 0.8, false)[0];
        chi2_direction_sampling(shape, Vec3::new(0.1, 0.2, -0.4), false);
        // (Narrow cones are covered by `direction_sampling_from_outside`: the harness's
        // adaptive quadrature cannot resolve a cap much thinner than a grid row.)
    }

    #[test]
    fn sample_direction_chi2_sphere_inside() {
        let shape = &sphere(Vec3::new(0.5, -0.3, 2.0), 1.5, true)[0];
        chi2_direction_sampling(shape, Vec3::new(0.9, 0.2, 1.6), false);
    }

    #[test]
    fn sampled_point_is_on_the_visible_cap() {
        let c = Vec3::new(0.0, 0.0, 5.0);
        let mut rng = Sampler::from_seed(4, 4);
        for _ in 0..1000 {
            let ds = sample_direction(c, 1.0, false, Vec3::ZERO, rng.next_2d()).unwrap();
            assert!(((ds.p - c).length() - 1.0).abs() < 1e-5);
            // visible from the origin: the normal faces the reference point
            assert!(ds.n.dot(-ds.d) >= -1e-4);
        }
    }
}
