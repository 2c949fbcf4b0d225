//! Disk (Mitsuba's `disk`): the unit disk in the local z = 0 plane, normal +z, placed by
//! `to_world`; traced exactly as an Embree user geometry.
//!
//! Parameters (read by the loader, see [`super::builders::disk`]):
//!
//! * `to_world` (transform, default identity): object to world; the normal is transformed by
//!   the inverse transpose (so a mirror in z turns it, as in Mitsuba);
//! * `flip_normals` (bool, default `false`): the normal points along local -z.
//!
//! uv follows Mitsuba: u = r (distance from the centre in local units), v = φ / 2π with
//! φ = atan2(y, x) in [0, 2π); dp/du = to_world · (cos φ, sin φ, 0) sets the shading frame's
//! `s` axis. Sampling is uniform by area (the concentric map, carried by the affine transform).

use super::embree::{UserGeometry, UserHit, UserRay};
use super::interaction::{Ray, SurfaceInteraction};
use super::mesh::robust_normalize;
use super::{Hit, PositionSample};
use crate::error::{Error, Result};
use crate::math::{Aabb, Frame, Mat3, Mat4, Vec2, Vec3, PI};
use glam::{DMat4, DVec3};

/// Data derived from a disk's `to_world`.
#[derive(Clone, Debug)]
pub(crate) struct DiskData {
    /// Unit normal before `flip_normals` (inverse transpose of +z).
    pub n: Vec3,
    /// Area π |M x × M y|.
    pub area: f32,
    /// 1 / area (0 if degenerate).
    pub inv_area: f32,
    /// Bounds of the ellipse.
    pub bbox: Aabb,
}

impl DiskData {
    pub fn new(m: &Mat4) -> DiskData {
        let u = m.transform_vector3(Vec3::X);
        let v = m.transform_vector3(Vec3::Y);
        let c = m.transform_point3(Vec3::ZERO);
        let n_raw = Mat3::from_mat4(*m).inverse().transpose() * Vec3::Z;
        let n = robust_normalize(n_raw).or_else(|| robust_normalize(u.cross(v))).unwrap_or(Vec3::Z);
        let area = PI * u.cross(v).length();
        let area = if area.is_finite() { area } else { 0.0 };
        // The ellipse c + u cos t + v sin t spans ±√(u² + v²) per axis.
        let e = (u * u + v * v).max(Vec3::ZERO).powf(0.5);
        let bbox = if c.is_finite() && e.is_finite() { Aabb { min: c - e, max: c + e } } else { Aabb::EMPTY };
        DiskData { n, area, inv_area: if area > 0.0 { 1.0 / area } else { 0.0 }, bbox }
    }
}

/// Mitsuba's disk uv and the unit in-plane radial direction at local (x, y).
#[inline]
fn disk_uv(x: f32, y: f32) -> (Vec2, f32, f32) {
    let r = (x * x + y * y).sqrt();
    let mut v = y.atan2(x) * (0.5 / PI);
    if v < 0.0 {
        v += 1.0;
    }
    let (c, s) = if r > 0.0 { (x / r, y / r) } else { (0.0, 0.0) };
    (Vec2::new(r, v), c, s)
}

/// Uniform-by-area sample.
pub(crate) fn sample_position(m: &Mat4, d: &DiskData, flip: bool, u: Vec2) -> PositionSample {
    let q = crate::warp::square_to_uniform_disk_concentric(u);
    let p = m.transform_point3(Vec3::new(q.x, q.y, 0.0));
    let (uv, _, _) = disk_uv(q.x, q.y);
    PositionSample { p, n: if flip { -d.n } else { d.n }, uv, pdf: d.inv_area }
}

/// The surface interaction of a hit; (hit.u, hit.v) are the local coordinates of the hit.
#[inline]
pub(crate) fn interaction(m: &Mat4, d: &DiskData, flip: bool, ray: &Ray, hit: &Hit, shape: u32) -> SurfaceInteraction {
    let (x, y) = (hit.u, hit.v);
    // On the disk by construction (the local point comes from the f64 intersection).
    let p = m.transform_point3(Vec3::new(x, y, 0.0));
    let (uv, c, s) = disk_uv(x, y);
    let dpdu = m.transform_vector3(Vec3::new(c, s, 0.0));
    let n = if flip { -d.n } else { d.n };
    let sh = Frame::from_normal_tangent(n, dpdu);
    SurfaceInteraction { p, t: hit.t, ng: n, sh, uv, shape, prim: hit.prim, wi: sh.to_local(-ray.d) }
}

/// The Embree user geometry of a disk: world to object in f64.
pub(crate) struct DiskGeometry {
    to_object: DMat4,
    bounds: Aabb,
}

impl DiskGeometry {
    pub fn new(to_world: &Mat4) -> Result<DiskGeometry> {
        let m = to_world.as_dmat4();
        let det3 = glam::DMat3::from_mat4(m).determinant();
        let inv = m.inverse();
        if !(det3 != 0.0) || !inv.is_finite() {
            return Err(Error::msg("disk: to_world is not invertible"));
        }
        let b = DiskData::new(to_world).bbox;
        let pad = (b.max - b.min).max_element() * 1e-6 + b.min.abs().max(b.max.abs()).max_element() * 1e-7;
        Ok(DiskGeometry {
            to_object: inv,
            bounds: Aabb { min: b.min - Vec3::splat(pad), max: b.max + Vec3::splat(pad) },
        })
    }

    /// (t, x, y) of the line's hit on the local z = 0 plane, if inside the unit disk.
    #[inline]
    pub fn local_hit(&self, o: Vec3, d: Vec3) -> Option<(f64, f64, f64)> {
        let o = self.to_object.transform_point3(o.as_dvec3());
        let d: DVec3 = self.to_object.transform_vector3(d.as_dvec3());
        let t = -o.z / d.z;
        if !t.is_finite() {
            return None;
        }
        let x = o.x + t * d.x;
        let y = o.y + t * d.y;
        if x * x + y * y <= 1.0 {
            Some((t, x, y))
        } else {
            None
        }
    }
}

impl UserGeometry for DiskGeometry {
    fn bounds(&self) -> Aabb {
        self.bounds
    }

    #[inline]
    fn intersect(&self, ray: &UserRay) -> Option<UserHit> {
        let (t, x, y) = self.local_hit(ray.o, ray.d)?;
        if !(t > ray.tnear as f64 && t < ray.tfar as f64) {
            return None;
        }
        Some(UserHit { t: t as f32, u: x as f32, v: y as f32, ng: Vec3::Z })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::*;
    use super::*;

    fn disk_shape(m: Mat4, flip: bool) -> Shape {
        Shape::new(builders::disk(&m).unwrap(), 0, None, flip)
    }

    #[test]
    fn hits_the_unit_disk() {
        let shapes = vec![disk_shape(Mat4::IDENTITY, false)];
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::new(0.3, -0.4, 2.0), -Vec3::Z);
        let hit = accel.intersect(&ray).unwrap();
        assert!((hit.t - 2.0).abs() < 1e-6);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.p - Vec3::new(0.3, -0.4, 0.0)).length() < 1e-6);
        assert!((si.ng - Vec3::Z).length() < 1e-6);
        assert!((si.wi - Vec3::Z).length() < 1e-5);
        // r = 0.5, φ = atan2(-0.4, 0.3) + 2π
        let v = ((-0.4f32).atan2(0.3) + 2.0 * PI) / (2.0 * PI);
        assert!((si.uv - Vec2::new(0.5, v)).length() < 1e-6);
        // s is radial
        assert!((si.sh.s - Vec3::new(0.6, -0.8, 0.0)).length() < 1e-5);
        // Outside the rim, parallel, behind.
        assert!(accel.intersect(&Ray::new(Vec3::new(0.8, 0.61, 2.0), -Vec3::Z)).is_none());
        assert!(accel.intersect(&Ray::new(Vec3::new(-3.0, 0.0, 0.0), Vec3::X)).is_none());
        assert!(accel.intersect(&Ray::new(Vec3::new(0.3, -0.4, 2.0), Vec3::Z)).is_none());
        // Occlusion
        assert!(accel.occluded(&Ray { o: Vec3::new(0.0, 0.0, -1.0), d: Vec3::Z, tmax: 1.5 }));
        assert!(!accel.occluded(&Ray { o: Vec3::new(0.0, 0.0, -1.0), d: Vec3::Z, tmax: 0.5 }));
        assert!((shapes[0].area() - PI).abs() < 1e-5);
    }

    #[test]
    fn transformed_and_flipped_disk() {
        // Scaled by 2, rotated so that +z goes to +x, moved to (5, 0, 0).
        let m = Mat4::from_translation(Vec3::new(5.0, 0.0, 0.0))
            * Mat4::from_rotation_y(PI / 2.0)
            * Mat4::from_scale(Vec3::splat(2.0));
        let shapes = vec![disk_shape(m, true)];
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::new(10.0, 1.0, 1.0), -Vec3::X);
        let hit = accel.intersect(&ray).unwrap();
        assert!((hit.t - 5.0).abs() < 1e-5);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.p - Vec3::new(5.0, 1.0, 1.0)).length() < 1e-5);
        assert!((si.ng + Vec3::X).length() < 1e-5, "flipped: -x");
        assert!(si.wi.z < -0.9999);
        // local point: (x, y) with world (y, z) = (1, 1): rotation_y(π/2) maps local x to -z
        // and local y to +y, so local = (-0.5, 0.5)
        assert!((si.uv.x - (0.5f32).sqrt()).abs() < 1e-5);
        assert!((si.uv.y - 0.375).abs() < 1e-5);
        assert!((shapes[0].area() - 4.0 * PI).abs() < 1e-4);
        let b = shapes[0].bbox();
        assert!(
            (b.min - Vec3::new(5.0, -2.0, -2.0)).length() < 1e-5 && (b.max - Vec3::new(5.0, 2.0, 2.0)).length() < 1e-5
        );
        // Sampled normals are flipped too, points on the disk.
        let ps = shapes[0].sample_position(Vec2::new(0.9, 0.1));
        assert!((ps.n + Vec3::X).length() < 1e-5 && (ps.p.x - 5.0).abs() < 1e-5);
        assert!((ps.pdf - 1.0 / (4.0 * PI)).abs() < 1e-6);
    }

    #[test]
    fn sheared_disk_area_and_sampling() {
        let m =
            Mat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.5, 2.0, 0.0, 0.0, 0.0, 0.3, 1.0, 0.0, 0.2, 0.1, 1.5, 1.0]);
        let shape = disk_shape(m, false);
        // area = π |Mx × My| = π |(1,0,0) × (0.5,2,0)| = 2π
        assert!((shape.area() - 2.0 * PI).abs() < 1e-5);
        check_direction_sampling(&shape, Vec3::new(0.4, -0.2, -0.5), 200_000, false);
    }

    #[test]
    fn sample_direction_chi2_disk() {
        let m = Mat4::from_translation(Vec3::new(0.2, 0.1, 1.5))
            * Mat4::from_rotation_x(0.6)
            * Mat4::from_scale(Vec3::new(1.0, 0.5, 1.0));
        chi2_direction_sampling(&disk_shape(m, false), Vec3::new(0.4, -0.2, -0.5), false);
    }

    #[test]
    fn spawned_rays_do_not_self_intersect() {
        let m = Mat4::from_translation(Vec3::new(20.0, 10.0, -30.0))
            * Mat4::from_rotation_x(0.8)
            * Mat4::from_scale(Vec3::splat(4.0));
        let shapes = vec![disk_shape(m, false)];
        let accel = Accel::new(&shapes).unwrap();
        assert_eq!(spawn_self_intersections(&shapes, &accel, 10_000, 1e-3), 0);
    }

    #[test]
    fn singular_disk_is_refused() {
        assert!(builders::disk(&Mat4::from_scale(Vec3::new(1.0, 0.0, 1.0))).is_err());
        assert!(builders::disk(&Mat4::from_scale(Vec3::new(1.0, f32::NAN, 1.0))).is_err());
    }
}
