//! Shapes and ray tracing: triangle meshes and analytic shapes handed to Embree 3.
//!
//! INTERFACE CONTRACT — the types and signatures below are used by the loader, emitters and
//! integrators.
//!
//! What the loader calls, per Mitsuba shape plugin (`flip_normals` always goes to
//! [`Shape::flip_normals`]):
//!
//! | plugin      | geometry                                                                 |
//! |-------------|--------------------------------------------------------------------------|
//! | `obj`/`ply` | fill a [`TriangleMesh`], [`builders::recompute_vertex_normals`] when the file has no normals and `face_normals` is false (or clear `normals` when it is true), then [`builders::transform_mesh`] |
//! | `rectangle` | [`builders::rectangle`]`(&to_world)` → [`ShapeKind::Mesh`]                 |
//! | `cube`      | [`builders::cube`]`(&to_world)` → [`ShapeKind::Mesh`]                      |
//! | `disk`      | [`builders::disk`]`(&to_world)` → [`ShapeKind::Disk`]                      |
//! | `sphere`    | [`builders::sphere`]`(&to_world, center, radius)` → ([`ShapeKind::Sphere`], mirror); use `flip_normals ^ mirror` |
//!
//! Then build each [`Shape`] with [`Shape::new`] (or a struct literal with
//! `cache: Default::default()`), and the [`Accel`] over all shapes with [`Accel::new`], which
//! validates every shape and returns an error naming the bad one.
//!
//! Normals: `SurfaceInteraction::ng` is the face normal from the winding order
//! (`cross(p1 - p0, p2 - p0)`, Mitsuba's convention) and `sh.n` the interpolated vertex normal,
//! both negated by `flip_normals`. For emitter pdfs pass the geometric normal (`si.ng`) to
//! [`Shape::pdf_direction`]; the normals in [`PositionSample`] / [`DirectionSample`] are geometric
//! normals too, so densities are consistent in both directions.

pub mod builders;
mod disk;
pub mod embree;
pub mod interaction;
mod mesh;
mod sphere;

pub use interaction::{Ray, SurfaceInteraction};
pub use mesh::square_to_uniform_triangle;
pub use sphere::{square_to_uniform_cone, square_to_uniform_cone_pdf};

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::math::{Aabb, Mat4, Vec2, Vec3};

/// Triangle mesh data in world space, as the loaders and analytic shape builders produce it.
#[derive(Clone, Debug, Default)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Per-vertex normals (empty: flat shading with the face normal).
    pub normals: Vec<Vec3>,
    /// Per-vertex uvs (empty: Mitsuba's default barycentric parametrisation).
    pub uvs: Vec<Vec2>,
    /// Triangles as vertex index triples.
    pub indices: Vec<[u32; 3]>,
}

/// The geometric kinds of shape.
#[derive(Clone, Debug)]
pub enum ShapeKind {
    /// A triangle mesh (obj, ply, rectangle, cube).
    Mesh(TriangleMesh),
    /// An exact sphere.
    Sphere {
        /// Centre, world space.
        center: Vec3,
        /// Radius, world space.
        radius: f32,
    },
    /// An exact disk: Mitsuba's unit disk in the local z = 0 plane (normal +z), placed by
    /// `to_world` (an affine map; the normal is transformed by the inverse transpose).
    Disk {
        /// Object to world.
        to_world: Mat4,
    },
}

/// Data derived from a shape's geometry on first use (area CDF, normals, bounds).
///
/// It is filled lazily (thread-safely) the first time a shape is queried, or eagerly by
/// [`Shape::new`] and [`Accel::new`]. Do not change `Shape::kind` after a shape has been queried
/// (or reset the cache with `ShapeCache::default()` when you do).
#[derive(Clone, Default)]
pub struct ShapeCache(OnceLock<Derived>);

impl std::fmt::Debug for ShapeCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShapeCache").field("ready", &self.0.get().is_some()).finish()
    }
}

/// The derived data per kind.
#[derive(Clone, Debug)]
pub(crate) enum Derived {
    Mesh(mesh::MeshData),
    Sphere,
    Disk(disk::DiskData),
}

/// One shape of the scene with its material and optional emitter.
#[derive(Clone, Debug)]
pub struct Shape {
    /// Its geometry.
    pub kind: ShapeKind,
    /// Index into `Scene::bsdfs`.
    pub bsdf: u32,
    /// Index into `Scene::emitters` if the shape is an area light.
    pub emitter: Option<u32>,
    /// Mitsuba's `flip_normals`.
    pub flip_normals: bool,
    /// Derived data (area CDF, bounds); `Default::default()` when building a literal.
    pub cache: ShapeCache,
}

/// A point sampled on a shape's surface.
#[derive(Clone, Copy, Debug)]
pub struct PositionSample {
    /// Position.
    pub p: Vec3,
    /// Unit normal (after `flip_normals`).
    pub n: Vec3,
    /// Surface uv.
    pub uv: Vec2,
    /// Density per unit area.
    pub pdf: f32,
}

/// A point on a shape sampled as seen from a reference point.
#[derive(Clone, Copy, Debug)]
pub struct DirectionSample {
    /// Position on the shape.
    pub p: Vec3,
    /// Unit normal there (after `flip_normals`).
    pub n: Vec3,
    /// Surface uv there.
    pub uv: Vec2,
    /// Unit direction from the reference point to `p`.
    pub d: Vec3,
    /// Distance from the reference point to `p`.
    pub dist: f32,
    /// Density per unit solid angle at the reference point.
    pub pdf: f32,
}

impl Shape {
    /// A shape with its derived data computed now.
    pub fn new(kind: ShapeKind, bsdf: u32, emitter: Option<u32>, flip_normals: bool) -> Shape {
        let s = Shape { kind, bsdf, emitter, flip_normals, cache: ShapeCache::default() };
        s.derived();
        s
    }

    /// The derived data, computed on first use.
    #[inline]
    pub(crate) fn derived(&self) -> &Derived {
        self.cache.0.get_or_init(|| match &self.kind {
            ShapeKind::Mesh(m) => Derived::Mesh(mesh::MeshData::new(m)),
            ShapeKind::Sphere { .. } => Derived::Sphere,
            ShapeKind::Disk { to_world } => Derived::Disk(disk::DiskData::new(to_world)),
        })
    }

    /// Check the geometry: finite data, indices in range, attribute counts, positive sizes.
    pub fn validate(&self) -> Result<()> {
        match &self.kind {
            ShapeKind::Mesh(m) => builders::validate_mesh(m),
            ShapeKind::Sphere { center, radius } => {
                if !center.is_finite() || !radius.is_finite() || !(*radius > 0.0) {
                    return Err(Error::msg(format!(
                        "sphere: the centre must be finite and the radius positive (centre {}, radius {})",
                        center, radius
                    )));
                }
                Ok(())
            }
            ShapeKind::Disk { to_world } => builders::disk(to_world).map(|_| ()),
        }
    }

    /// Surface area.
    pub fn area(&self) -> f32 {
        match (&self.kind, self.derived()) {
            (ShapeKind::Sphere { radius, .. }, _) => sphere::area(*radius),
            (ShapeKind::Mesh(_), Derived::Mesh(d)) => d.area,
            (ShapeKind::Disk { .. }, Derived::Disk(d)) => d.area,
            _ => 0.0,
        }
    }
    /// World-space bounds.
    pub fn bbox(&self) -> Aabb {
        match (&self.kind, self.derived()) {
            (ShapeKind::Sphere { center, radius }, _) => sphere::bbox(*center, *radius),
            (ShapeKind::Mesh(_), Derived::Mesh(d)) => d.bbox,
            (ShapeKind::Disk { .. }, Derived::Disk(d)) => d.bbox,
            _ => Aabb::EMPTY,
        }
    }
    /// Sample a point uniformly by area. A shape without area returns `pdf` = 0.
    pub fn sample_position(&self, u: Vec2) -> PositionSample {
        match (&self.kind, self.derived()) {
            (ShapeKind::Mesh(m), Derived::Mesh(d)) => mesh::sample_position(m, d, self.flip_normals, u),
            (ShapeKind::Sphere { center, radius }, _) => {
                sphere::sample_position(*center, *radius, self.flip_normals, u)
            }
            (ShapeKind::Disk { to_world }, Derived::Disk(d)) => {
                disk::sample_position(to_world, d, self.flip_normals, u)
            }
            _ => PositionSample { p: Vec3::ZERO, n: Vec3::Z, uv: Vec2::ZERO, pdf: 0.0 },
        }
    }
    /// Sample a point as seen from `ref_p` (may be better than uniform area, e.g. a sphere's cone).
    pub fn sample_direction(&self, ref_p: Vec3, u: Vec2) -> Option<DirectionSample> {
        match &self.kind {
            ShapeKind::Sphere { center, radius } => {
                sphere::sample_direction(*center, *radius, self.flip_normals, ref_p, u)
            }
            _ => area_to_solid_angle(self.sample_position(u), ref_p),
        }
    }
    /// Solid-angle density of `sample_direction` producing the point `p` (normal `n`) seen from `ref_p`.
    pub fn pdf_direction(&self, ref_p: Vec3, p: Vec3, n: Vec3) -> f32 {
        match (&self.kind, self.derived()) {
            (ShapeKind::Sphere { center, radius }, _) => {
                sphere::pdf_direction(*center, *radius, self.flip_normals, ref_p, p)
            }
            (ShapeKind::Mesh(_), Derived::Mesh(d)) => area_pdf_to_solid_angle(d.inv_area, ref_p, p, n),
            (ShapeKind::Disk { .. }, Derived::Disk(d)) => area_pdf_to_solid_angle(d.inv_area, ref_p, p, n),
            _ => 0.0,
        }
    }
}

/// Convert an area sample to a solid-angle sample seen from `ref_p`.
#[inline]
fn area_to_solid_angle(ps: PositionSample, ref_p: Vec3) -> Option<DirectionSample> {
    if !(ps.pdf > 0.0) {
        return None;
    }
    let v = ps.p - ref_p;
    let dist2 = v.length_squared();
    if !(dist2 > 0.0) {
        return None;
    }
    let dist = dist2.sqrt();
    let d = v / dist;
    let cos = d.dot(ps.n).abs();
    let pdf = ps.pdf * dist2 / cos;
    if !(cos > 0.0) || !pdf.is_finite() || !d.is_finite() {
        return None;
    }
    Some(DirectionSample { p: ps.p, n: ps.n, uv: ps.uv, d, dist, pdf })
}

/// `inv_area · dist² / |cos θ|` at `p` (normal `n`) seen from `ref_p`; 0 when undefined.
#[inline]
fn area_pdf_to_solid_angle(inv_area: f32, ref_p: Vec3, p: Vec3, n: Vec3) -> f32 {
    let v = p - ref_p;
    let dist2 = v.length_squared();
    let n_len = n.length();
    // |cos| = |v·n| / (|v| |n|)
    let denom = v.dot(n).abs();
    let pdf = inv_area * dist2 * dist2.sqrt() * n_len / denom;
    if pdf.is_finite() && pdf > 0.0 {
        pdf
    } else {
        0.0
    }
}

/// The ray-tracing acceleration structure (Embree 3).
pub struct Accel {
    scene: embree::Scene,
}

/// A raw hit from the acceleration structure.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter.
    pub t: f32,
    /// Index of the shape.
    pub shape: u32,
    /// Index of the primitive within the shape.
    pub prim: u32,
    /// Barycentric u (or shape-specific).
    pub u: f32,
    /// Barycentric v (or shape-specific).
    pub v: f32,
}

impl Accel {
    /// Build over all shapes (robust intersection mode, high build quality).
    pub fn new(shapes: &[Shape]) -> Result<Accel> {
        Accel::with_options(shapes, true)
    }

    /// Build over all shapes; `robust` selects Embree's `RTC_SCENE_FLAG_ROBUST` (watertight
    /// triangle tests: no rays slip through shared edges, at a small cost in speed).
    /// Every shape is validated first; the error names the first bad shape.
    pub fn with_options(shapes: &[Shape], robust: bool) -> Result<Accel> {
        if shapes.len() >= u32::MAX as usize {
            return Err(Error::msg("too many shapes"));
        }
        let device = embree::Device::new("")?;
        let mut builder = embree::SceneBuilder::new(device, robust)?;
        for (i, shape) in shapes.iter().enumerate() {
            let id = i as u32;
            shape.validate().map_err(|e| Error { message: format!("shape {}: {}", i, e.message), ..e })?;
            shape.derived();
            match &shape.kind {
                ShapeKind::Mesh(m) => {
                    if !m.indices.is_empty() {
                        builder.attach_triangles(id, &m.positions, &m.indices)?;
                    }
                }
                ShapeKind::Sphere { center, radius } => {
                    builder.attach_user(id, sphere::SphereGeometry::new(*center, *radius))?
                }
                ShapeKind::Disk { to_world } => builder.attach_user(id, disk::DiskGeometry::new(to_world)?)?,
            }
        }
        Ok(Accel { scene: builder.commit()? })
    }

    /// Closest hit.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        if !(ray.tmax > 0.0) {
            return None;
        }
        let h = self.scene.intersect(ray.o, ray.d, 0.0, ray.tmax)?;
        Some(Hit { t: h.t, shape: h.geom_id, prim: h.prim_id, u: h.u, v: h.v })
    }
    /// Any hit in (0, tmax).
    #[inline]
    pub fn occluded(&self, ray: &Ray) -> bool {
        ray.tmax > 0.0 && self.scene.occluded(ray.o, ray.d, 0.0, ray.tmax)
    }
}

impl Shape {
    /// The surface interaction for a hit of `ray`.
    #[inline]
    pub fn interaction(&self, ray: &Ray, hit: &Hit, shape_index: u32) -> SurfaceInteraction {
        match &self.kind {
            ShapeKind::Mesh(m) => mesh::interaction(m, self.flip_normals, ray, hit, shape_index),
            ShapeKind::Sphere { center, radius } => {
                sphere::interaction(*center, *radius, self.flip_normals, ray, hit, shape_index)
            }
            ShapeKind::Disk { to_world } => match self.derived() {
                Derived::Disk(d) => disk::interaction(to_world, d, self.flip_normals, ray, hit, shape_index),
                // Only if `kind` was changed after the cache was filled.
                _ => disk::interaction(
                    to_world,
                    &disk::DiskData::new(to_world),
                    self.flip_normals,
                    ray,
                    hit,
                    shape_index,
                ),
            },
        }
    }
}

#[cfg(test)]
pub(crate) mod test_util;

#[cfg(test)]
mod tests {
    use super::*;

    const fn assert_send_sync<T: Send + Sync>() {}
    const _: () = {
        assert_send_sync::<Accel>();
        assert_send_sync::<Shape>();
    };

    #[test]
    fn empty_scene_has_no_hits() {
        let accel = Accel::new(&[]).unwrap();
        assert!(accel.intersect(&Ray::new(Vec3::ZERO, Vec3::Z)).is_none());
        assert!(!accel.occluded(&Ray::new(Vec3::ZERO, Vec3::Z)));
    }

    #[test]
    fn mixed_scene_reports_shape_indices() {
        let shapes = vec![
            Shape::new(ShapeKind::Sphere { center: Vec3::new(0.0, 0.0, 5.0), radius: 1.0 }, 0, None, false),
            Shape::new(ShapeKind::Mesh(TriangleMesh::default()), 0, None, false),
            Shape::new(builders::disk(&Mat4::from_translation(Vec3::new(3.0, 0.0, 5.0))).unwrap(), 0, None, false),
            Shape::new(
                ShapeKind::Mesh(builders::rectangle(&Mat4::from_translation(Vec3::new(-3.0, 0.0, 5.0))).unwrap()),
                0,
                None,
                false,
            ),
            // A literal with a lazily filled cache works too.
            Shape {
                kind: ShapeKind::Sphere { center: Vec3::new(0.0, 3.0, 5.0), radius: 0.5 },
                bsdf: 1,
                emitter: Some(0),
                flip_normals: false,
                cache: ShapeCache::default(),
            },
        ];
        let accel = Accel::new(&shapes).unwrap();
        for (x, y, expect, t) in
            [(0.0, 0.0, 0, 4.0), (3.0, 0.0, 2, 5.0), (-3.0, 0.0, 3, 5.0), (0.0, 3.0, 4, 4.5), (0.0, -3.0, 99, 0.0)]
        {
            let ray = Ray::new(Vec3::new(x, y, 0.0), Vec3::Z);
            match accel.intersect(&ray) {
                Some(hit) => {
                    assert_eq!(hit.shape, expect);
                    assert!((hit.t - t).abs() < 1e-5);
                    let si = shapes[hit.shape as usize].interaction(&ray, &hit, hit.shape);
                    assert_eq!(si.shape, expect);
                    assert!(si.wi.z.abs() > 0.999);
                    assert_eq!(si.wi.z > 0.0, si.ng.dot(-ray.d) > 0.0, "wi on the side of the ray origin");
                }
                None => assert_eq!(expect, 99),
            }
        }
        // Areas and bounds of the scene's shapes.
        assert!((shapes[0].area() - 4.0 * crate::math::PI).abs() < 1e-4);
        assert_eq!(shapes[1].area(), 0.0);
        assert!(shapes[1].bbox().is_empty());
        assert!((shapes[3].area() - 4.0).abs() < 1e-5);
        assert!((shapes[4].bbox().max - Vec3::new(0.5, 3.5, 5.5)).length() < 1e-6);
    }

    #[test]
    fn invalid_shapes_are_refused() {
        let bad = [
            ShapeKind::Sphere { center: Vec3::ZERO, radius: 0.0 },
            ShapeKind::Sphere { center: Vec3::NAN, radius: 1.0 },
            ShapeKind::Disk { to_world: Mat4::ZERO },
            ShapeKind::Mesh(TriangleMesh {
                positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y],
                uvs: vec![Vec2::ZERO],
                indices: vec![[0, 1, 2]],
                ..Default::default()
            }),
        ];
        for kind in bad {
            let shapes = vec![
                Shape::new(ShapeKind::Mesh(TriangleMesh::default()), 0, None, false),
                Shape::new(kind, 0, None, false),
            ];
            let e = Accel::new(&shapes).err().expect("must be refused");
            assert!(e.message.starts_with("shape 1:"), "{}", e);
        }
    }

    #[test]
    fn degenerate_queries_return_zero_not_nan() {
        let s = Shape::new(ShapeKind::Mesh(builders::rectangle(&Mat4::IDENTITY).unwrap()), 0, None, false);
        // Reference point on the surface, grazing direction, zero normal.
        assert_eq!(s.pdf_direction(Vec3::ZERO, Vec3::ZERO, Vec3::Z), 0.0);
        assert_eq!(s.pdf_direction(Vec3::new(-5.0, 0.0, 0.0), Vec3::ZERO, Vec3::Z), 0.0);
        assert_eq!(s.pdf_direction(Vec3::Z, Vec3::ZERO, Vec3::ZERO), 0.0);
        assert!(s.sample_direction(Vec3::new(0.0, 0.0, 0.0), Vec2::new(0.5, 0.5)).is_none());
        let sp = Shape::new(ShapeKind::Sphere { center: Vec3::ZERO, radius: 1.0 }, 0, None, false);
        let pdf = sp.pdf_direction(Vec3::ZERO, Vec3::X, Vec3::X);
        assert!((pdf - 1.0 / (4.0 * crate::math::PI)).abs() < 1e-6, "from the centre: uniform");
        // On the surface of an outward sphere: the visible cap shrinks to the point itself.
        assert!(sp.sample_direction(Vec3::X, Vec2::new(0.3, 0.3)).is_none());
        // With inward normals a point on the surface counts as inside: it sees the whole sphere.
        let sp = Shape::new(ShapeKind::Sphere { center: Vec3::ZERO, radius: 1.0 }, 0, None, true);
        let ds = sp.sample_direction(Vec3::X, Vec2::new(0.3, 0.3)).unwrap();
        assert!(ds.pdf.is_finite() && ds.pdf > 0.0 && ds.n.dot(ds.p) < 0.0);
    }
}
