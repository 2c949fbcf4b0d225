//! Triangle meshes (Mitsuba's `Mesh` base of `obj`, `ply`, `rectangle`, `cube`).
//!
//! Parameters (read by the loader; they reach this module through [`super::Shape`]):
//!
//! * `flip_normals` (bool, default `false`): negate the geometric and shading normals, which
//!   also turns the side an area light emits from.
//! * `face_normals` (bool, default `false`, obj/ply only): ignore vertex normals and shade with
//!   the face normal; the loader realises it by leaving `TriangleMesh::normals` empty.
//!
//! Conventions (Mitsuba's `mesh.cpp`):
//!
//! * the geometric normal is `normalize(cross(p1 - p0, p2 - p0))` (winding order);
//! * the shading normal interpolates the vertex normals with the barycentrics, or is the face
//!   normal when the mesh has none;
//! * uv interpolates the vertex uvs, or is the barycentric pair (b1, b2) when there are none;
//! * the shading frame's `s` axis follows dp/du: from the uv parametrisation when uvs exist (an
//!   arbitrary tangent if it is degenerate), else `p1 - p0`.
//!
//! Sampling is uniform by area: a triangle from the area CDF (degenerate triangles have zero
//! probability) and a uniform point in it. Degenerate triangles never produce NaN normals.

use super::interaction::{Ray, SurfaceInteraction};
use super::{Hit, PositionSample, TriangleMesh};
use crate::math::{Aabb, Frame, Vec2, Vec3};

/// Data derived from a mesh: the normalised area CDF, area and bounds.
#[derive(Clone, Debug)]
pub(crate) struct MeshData {
    /// `cdf[i]` = area of triangles 0..=i over the total; the last positive entry is exactly 1.
    pub cdf: Vec<f32>,
    /// Total area.
    pub area: f32,
    /// 1 / area (0 for a mesh without area).
    pub inv_area: f32,
    /// Bounds of all vertices.
    pub bbox: Aabb,
}

/// Unnormalised face normal `cross(p1 - p0, p2 - p0)` of triangle `t`, or `None` if an index is
/// out of range.
#[inline]
fn face_cross(m: &TriangleMesh, t: &[u32; 3]) -> Option<Vec3> {
    let p0 = *m.positions.get(t[0] as usize)?;
    let p1 = *m.positions.get(t[1] as usize)?;
    let p2 = *m.positions.get(t[2] as usize)?;
    Some((p1 - p0).cross(p2 - p0))
}

/// Normalise without overflow or underflow; `None` for zero or non-finite vectors.
#[inline]
pub(crate) fn robust_normalize(v: Vec3) -> Option<Vec3> {
    let n = v.normalize_or_zero();
    if n != Vec3::ZERO {
        return Some(n);
    }
    let m = v.abs().max_element();
    if m > 0.0 && m.is_finite() {
        let n = (v / m).normalize_or_zero();
        if n != Vec3::ZERO {
            return Some(n);
        }
    }
    None
}

impl MeshData {
    /// Compute from a mesh (out-of-range triangles count as degenerate).
    pub fn new(m: &TriangleMesh) -> MeshData {
        let mut bbox = Aabb::EMPTY;
        for p in &m.positions {
            if p.is_finite() {
                bbox.expand(*p);
            }
        }
        let mut cdf = Vec::with_capacity(m.indices.len());
        let mut total = 0.0f64;
        let mut last_positive = None;
        for (i, t) in m.indices.iter().enumerate() {
            let a = match face_cross(m, t) {
                // The same f32 computation as the sampled normal: positive area implies a
                // normalisable cross product.
                Some(c) if robust_normalize(c).is_some() => 0.5 * c.length() as f64,
                _ => 0.0,
            };
            if a > 0.0 && a.is_finite() {
                total += a;
                last_positive = Some(i);
            }
            cdf.push(total);
        }
        let (cdf, area, inv_area) = match last_positive {
            Some(last) if total > 0.0 && total.is_finite() => {
                let mut c: Vec<f32> = cdf.iter().map(|&x| (x / total) as f32).collect();
                for x in &mut c[last..] {
                    *x = 1.0;
                }
                let area = total as f32;
                (c, area, if area > 0.0 { 1.0 / area } else { 0.0 })
            }
            _ => (Vec::new(), 0.0, 0.0),
        };
        MeshData { cdf, area, inv_area, bbox }
    }
}

/// Uniform point on the triangle with barycentrics (1 - b1 - b2, b1, b2): returns (b1, b2).
#[inline]
pub fn square_to_uniform_triangle(u: Vec2) -> Vec2 {
    let t = (1.0 - u.x).max(0.0).sqrt();
    Vec2::new(1.0 - t, t * u.y)
}

/// Largest f32 below 1.
const ONE_MINUS_EPS: f32 = 1.0 - f32::EPSILON / 2.0;

/// Uniform-by-area sample on the mesh.
pub(crate) fn sample_position(m: &TriangleMesh, d: &MeshData, flip: bool, u: Vec2) -> PositionSample {
    let none = PositionSample { p: Vec3::ZERO, n: Vec3::Z, uv: Vec2::ZERO, pdf: 0.0 };
    if d.cdf.is_empty() {
        return none;
    }
    let ux = u.x.clamp(0.0, ONE_MINUS_EPS);
    // First triangle whose CDF exceeds ux: it has positive area (see `MeshData`).
    let idx = d.cdf.partition_point(|&c| c <= ux).min(d.cdf.len() - 1);
    let lo = if idx == 0 { 0.0 } else { d.cdf[idx - 1] };
    let width = d.cdf[idx] - lo;
    let ux = if width > 0.0 { ((ux - lo) / width).clamp(0.0, ONE_MINUS_EPS) } else { 0.5 };
    let Some(t) = m.indices.get(idx) else { return none };
    let (Some(&p0), Some(&p1), Some(&p2)) =
        (m.positions.get(t[0] as usize), m.positions.get(t[1] as usize), m.positions.get(t[2] as usize))
    else {
        return none;
    };
    let b = square_to_uniform_triangle(Vec2::new(ux, u.y.clamp(0.0, 1.0)));
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let p = p0 + e1 * b.x + e2 * b.y;
    let Some(mut n) = robust_normalize(e1.cross(e2)) else { return none };
    if flip {
        n = -n;
    }
    let uv = if m.uvs.len() == m.positions.len() {
        let b0 = 1.0 - b.x - b.y;
        m.uvs[t[0] as usize] * b0 + m.uvs[t[1] as usize] * b.x + m.uvs[t[2] as usize] * b.y
    } else {
        b
    };
    PositionSample { p, n, uv, pdf: d.inv_area }
}

/// Surface interaction on triangle `hit.prim` at barycentrics (hit.u, hit.v).
#[inline]
pub(crate) fn interaction(m: &TriangleMesh, flip: bool, ray: &Ray, hit: &Hit, shape: u32) -> SurfaceInteraction {
    let t = m.indices[hit.prim as usize];
    let (i0, i1, i2) = (t[0] as usize, t[1] as usize, t[2] as usize);
    let (p0, p1, p2) = (m.positions[i0], m.positions[i1], m.positions[i2]);
    let b1 = hit.u;
    let b2 = hit.v;
    let b0 = 1.0 - b1 - b2;
    // Re-interpolate the position from the barycentrics (as Mitsuba).
    let p = p0 * b0 + p1 * b1 + p2 * b2;
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    // Embree never reports hits on degenerate triangles; the fallback only guards against NaN.
    let ng = robust_normalize(e1.cross(e2)).unwrap_or_else(|| robust_normalize(-ray.d).unwrap_or(Vec3::Z));

    let (uv, dpdu) = if m.uvs.len() == m.positions.len() {
        let (t0, t1, t2) = (m.uvs[i0], m.uvs[i1], m.uvs[i2]);
        let uv = t0 * b0 + t1 * b1 + t2 * b2;
        let d1 = t1 - t0;
        let d2 = t2 - t0;
        let det = d1.x * d2.y - d1.y * d2.x;
        let dpdu = if det != 0.0 { (e1 * d2.y - e2 * d1.y) / det } else { Vec3::ZERO };
        // Degenerate parametrisation: an arbitrary tangent (Mitsuba's `coordinate_system(n)`).
        let dpdu = if dpdu.is_finite() && dpdu != Vec3::ZERO { dpdu } else { Frame::from_normal(ng).s };
        (uv, dpdu)
    } else {
        (Vec2::new(b1, b2), e1)
    };

    let mut ns = if m.normals.len() == m.positions.len() {
        robust_normalize(m.normals[i0] * b0 + m.normals[i1] * b1 + m.normals[i2] * b2).unwrap_or(ng)
    } else {
        ng
    };
    let mut ng = ng;
    if flip {
        ng = -ng;
        ns = -ns;
    }
    let sh = Frame::from_normal_tangent(ns, dpdu);
    SurfaceInteraction { p, t: hit.t, ng, sh, uv, shape, prim: hit.prim, wi: sh.to_local(-ray.d) }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::*;
    use super::*;
    use crate::math::Mat4;

    fn unit_triangle() -> TriangleMesh {
        TriangleMesh {
            positions: vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
            normals: vec![],
            uvs: vec![],
            indices: vec![[0, 1, 2]],
        }
    }

    #[test]
    fn unit_triangle_hit() {
        let shapes = vec![Shape::new(ShapeKind::Mesh(unit_triangle()), 0, None, false)];
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::new(0.2, 0.3, 2.0), -Vec3::Z);
        let hit = accel.intersect(&ray).unwrap();
        assert_eq!((hit.shape, hit.prim), (0, 0));
        assert!((hit.t - 2.0).abs() < 1e-6);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.p - Vec3::new(0.2, 0.3, 0.0)).length() < 1e-6);
        assert!((si.ng - Vec3::Z).length() < 1e-6);
        assert!((si.sh.n - Vec3::Z).length() < 1e-6);
        // Mitsuba's default uv is the barycentric (b1, b2) = (x, y) here.
        assert!((si.uv - Vec2::new(0.2, 0.3)).length() < 1e-6);
        // s follows p1 - p0 = +x
        assert!((si.sh.s - Vec3::X).length() < 1e-6);
        assert!((si.wi - Vec3::Z).length() < 1e-6);
        assert_eq!(si.t, hit.t);
        // Outside the triangle: miss. Behind the origin: miss.
        assert!(accel.intersect(&Ray::new(Vec3::new(0.6, 0.6, 2.0), -Vec3::Z)).is_none());
        assert!(accel.intersect(&Ray::new(Vec3::new(0.2, 0.3, 2.0), Vec3::Z)).is_none());
        // From below: same face normal (winding), wi below the surface.
        let ray = Ray::new(Vec3::new(0.2, 0.3, -1.0), Vec3::Z);
        let hit = accel.intersect(&ray).unwrap();
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.ng - Vec3::Z).length() < 1e-6);
        assert!(si.wi.z < -0.999);
    }

    #[test]
    fn flip_normals_flips_both_normals() {
        let mut mesh = unit_triangle();
        mesh.normals = vec![Vec3::Z; 3];
        let shapes = vec![Shape::new(ShapeKind::Mesh(mesh), 0, None, true)];
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::new(0.2, 0.3, 2.0), -Vec3::Z);
        let si = shapes[0].interaction(&ray, &accel.intersect(&ray).unwrap(), 0);
        assert!((si.ng + Vec3::Z).length() < 1e-6);
        assert!((si.sh.n + Vec3::Z).length() < 1e-6);
        assert!(si.wi.z < -0.999, "the ray arrives on the back side now");
        let ps = shapes[0].sample_position(Vec2::new(0.3, 0.6));
        assert!((ps.n + Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn shading_normals_and_uv_tangent() {
        // Normals tilted differently per vertex; uvs with u along -y.
        let mut mesh = unit_triangle();
        mesh.normals = vec![Vec3::Z, Vec3::new(1.0, 0.0, 1.0).normalize(), Vec3::new(0.0, 1.0, 1.0).normalize()];
        mesh.uvs = vec![Vec2::new(0.0, 0.0), Vec2::new(0.0, 1.0), Vec2::new(-1.0, 0.0)];
        let shapes = vec![Shape::new(ShapeKind::Mesh(mesh.clone()), 0, None, false)];
        let accel = Accel::new(&shapes).unwrap();
        let ray = Ray::new(Vec3::new(0.25, 0.25, 1.0), -Vec3::Z);
        let hit = accel.intersect(&ray).unwrap();
        let si = shapes[0].interaction(&ray, &hit, 0);
        let expect_n = (mesh.normals[0] * 0.5 + mesh.normals[1] * 0.25 + mesh.normals[2] * 0.25).normalize();
        assert!((si.sh.n - expect_n).length() < 1e-5);
        assert!((si.ng - Vec3::Z).length() < 1e-6);
        // uv = 0.25 (0, 1) + 0.25 (-1, 0)
        assert!((si.uv - Vec2::new(-0.25, 0.25)).length() < 1e-6);
        // p = b1 x + b2 y and uv = (-b2, b1), so u = -y: dp/du = -y, projected onto the
        // shading tangent plane.
        let s_expect = (-Vec3::Y - expect_n * expect_n.dot(-Vec3::Y)).normalize();
        assert!((si.sh.s - s_expect).length() < 1e-5, "{:?} vs {:?}", si.sh.s, s_expect);
        assert!((si.sh.s.cross(si.sh.t) - si.sh.n).length() < 1e-5);
    }

    #[test]
    fn degenerate_triangles_are_never_sampled_and_never_nan() {
        let mesh = TriangleMesh {
            positions: vec![
                Vec3::ZERO,
                Vec3::X,
                Vec3::Y,
                Vec3::new(2.0, 0.0, 0.0), // collinear with 0 and 1
                Vec3::new(0.0, 0.0, 1.0),
            ],
            normals: vec![],
            uvs: vec![],
            indices: vec![[0, 1, 3], [0, 0, 0], [0, 1, 2], [1, 3, 0], [0, 2, 4], [4, 4, 2]],
        };
        let s = Shape::new(ShapeKind::Mesh(mesh), 0, None, false);
        assert!((s.area() - 1.0).abs() < 1e-6);
        let mut rng = crate::sampler::Sampler::from_seed(1, 2);
        let mut counts = [0u32; 2];
        for _ in 0..20000 {
            let ps = s.sample_position(rng.next_2d());
            assert!(ps.p.is_finite() && ps.n.is_finite() && ps.pdf == 1.0);
            if ps.p.z == 0.0 {
                assert!((ps.n - Vec3::Z).length() < 1e-6);
                counts[0] += 1;
            } else {
                assert!(ps.p.x.abs() < 1e-6);
                assert!((ps.n - Vec3::X).length() < 1e-6);
                counts[1] += 1;
            }
        }
        // equal areas: binomial(20000, 1/2), 5 sigma ≈ 354
        assert!((counts[0] as i64 - 10000).abs() < 354, "{:?}", counts);
        // Extreme CDF ends.
        for u in [Vec2::new(0.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.99999994, 0.5)] {
            let ps = s.sample_position(u);
            assert!(ps.p.is_finite() && ps.n.is_finite() && ps.pdf > 0.0);
        }
    }

    #[test]
    fn all_degenerate_mesh_has_no_samples() {
        let mesh =
            TriangleMesh { positions: vec![Vec3::ZERO, Vec3::X], indices: vec![[0, 1, 1]], ..Default::default() };
        let s = Shape::new(ShapeKind::Mesh(mesh), 0, None, false);
        assert_eq!(s.area(), 0.0);
        assert_eq!(s.sample_position(Vec2::new(0.5, 0.5)).pdf, 0.0);
        assert!(s.sample_direction(Vec3::new(0.0, 0.0, 1.0), Vec2::new(0.5, 0.5)).is_none());
        assert_eq!(s.pdf_direction(Vec3::Z, Vec3::ZERO, Vec3::Z), 0.0);
    }

    #[test]
    fn uniform_triangle_warp_is_uniform() {
        // Mean of a uniform point is the centroid; the fraction in the sub-triangle near p0
        // (b1 + b2 < 1/2) is 1/4.
        let mut rng = crate::sampler::Sampler::from_seed(5, 9);
        let n = 40000;
        let (mut s1, mut s2, mut near) = (0.0f64, 0.0f64, 0u32);
        for _ in 0..n {
            let b = square_to_uniform_triangle(rng.next_2d());
            assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 + 1e-6);
            s1 += b.x as f64;
            s2 += b.y as f64;
            near += (b.x + b.y < 0.5) as u32;
        }
        // Var(b1) = 1/18: sd of the mean = sqrt(1/18/n) ≈ 0.00118
        assert!((s1 / n as f64 - 1.0 / 3.0).abs() < 0.006);
        assert!((s2 / n as f64 - 1.0 / 3.0).abs() < 0.006);
        // binomial sd = sqrt(n·3/16) ≈ 87
        assert!((near as f64 - n as f64 / 4.0).abs() < 5.0 * 87.0);
    }

    #[test]
    fn tilted_mesh_spawned_rays_do_not_self_intersect() {
        // A bumpy tilted 16×16 grid far from the origin.
        let mut mesh = TriangleMesh::default();
        let k = 16;
        for j in 0..=k {
            for i in 0..=k {
                let x = i as f32 / k as f32 * 2.0 - 1.0;
                let y = j as f32 / k as f32 * 2.0 - 1.0;
                let z = 0.1 * (3.0 * x).sin() * (2.0 * y).cos();
                mesh.positions.push(Vec3::new(x, y, z));
            }
        }
        for j in 0..k {
            for i in 0..k {
                let a = (j * (k + 1) + i) as u32;
                let b = a + 1;
                let c = a + (k + 1) as u32;
                let d = c + 1;
                mesh.indices.push([a, b, d]);
                mesh.indices.push([a, d, c]);
            }
        }
        let m = Mat4::from_translation(Vec3::new(30.0, -20.0, 50.0))
            * Mat4::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.7)
            * Mat4::from_scale(Vec3::splat(5.0));
        builders::transform_mesh(&mut mesh, &m).unwrap();
        let shapes = vec![Shape::new(ShapeKind::Mesh(mesh), 0, None, false)];
        let accel = Accel::new(&shapes).unwrap();
        let self_hits = spawn_self_intersections(&shapes, &accel, 10_000, 1e-3);
        assert_eq!(self_hits, 0);
    }

    fn rectangle_and_triangle() -> Shape {
        let mut mesh = builders::rectangle(
            &(Mat4::from_translation(Vec3::new(0.3, -0.2, 2.0))
                * Mat4::from_rotation_x(0.4)
                * Mat4::from_scale(Vec3::new(1.0, 0.7, 1.0))),
        )
        .unwrap();
        let n0 = mesh.positions.len() as u32;
        mesh.positions.extend([Vec3::new(-0.5, -0.5, 1.0), Vec3::new(0.5, -0.4, 1.2), Vec3::new(0.0, 0.5, 1.1)]);
        mesh.normals.extend([Vec3::Z; 3]);
        mesh.uvs.extend([Vec2::ZERO; 3]);
        mesh.indices.push([n0, n0 + 1, n0 + 2]);
        Shape::new(ShapeKind::Mesh(mesh), 0, None, false)
    }

    #[test]
    fn sample_direction_chi2_mesh() {
        chi2_direction_sampling(&rectangle_and_triangle(), Vec3::new(0.1, 0.05, -0.3), true);
    }

    #[test]
    fn solid_angle_pdf_integrates_to_one() {
        // A tilted rectangle with two triangles plus a small extra triangle, seen from a point:
        // ∫ pdf dω over all hit points (every intersection along each direction) = 1.
        let shape = rectangle_and_triangle();
        let ref_p = Vec3::new(0.1, 0.05, -0.3);
        check_direction_sampling(&shape, ref_p, 200_000, true);
    }
}
