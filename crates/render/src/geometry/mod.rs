//! Shapes and ray tracing: triangle meshes and analytic shapes handed to Embree 3.
//!
//! INTERFACE CONTRACT — the types and signatures below are used by the loader, emitters and
//! integrators.

pub mod interaction;

pub use interaction::{Ray, SurfaceInteraction};

use crate::error::Result;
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
    /// Surface area.
    pub fn area(&self) -> f32 {
        0.0
    }
    /// World-space bounds.
    pub fn bbox(&self) -> Aabb {
        Aabb::EMPTY
    }
    /// Sample a point uniformly by area.
    pub fn sample_position(&self, _u: Vec2) -> PositionSample {
        unimplemented!()
    }
    /// Sample a point as seen from `ref_p` (may be better than uniform area, e.g. a sphere's cone).
    pub fn sample_direction(&self, _ref_p: Vec3, _u: Vec2) -> Option<DirectionSample> {
        None
    }
    /// Solid-angle density of `sample_direction` producing the point `p` (normal `n`) seen from `ref_p`.
    pub fn pdf_direction(&self, _ref_p: Vec3, _p: Vec3, _n: Vec3) -> f32 {
        0.0
    }
}

/// Builders for Mitsuba's analytic shapes that become meshes, and the transforms of meshes.
pub mod builders {
    use super::*;
    /// Apply `to_world` to a mesh (normals by the inverse transpose); refuse NaN/inf data.
    pub fn transform_mesh(_mesh: &mut TriangleMesh, _to_world: &Mat4) -> Result<()> {
        Ok(())
    }
    /// Mitsuba's `rectangle`: [-1,1]² in the z = 0 plane, normal +z, under `to_world`.
    /// (Stub added by the scene loader; the geometry work implements it.)
    pub fn rectangle(_to_world: &Mat4) -> Result<TriangleMesh> {
        Ok(TriangleMesh::default())
    }
    /// Mitsuba's `cube`: [-1,1]³ with outward normals, under `to_world`. (Stub.)
    pub fn cube(_to_world: &Mat4) -> Result<TriangleMesh> {
        Ok(TriangleMesh::default())
    }
    /// Mitsuba's `disk`: the unit disk in the z = 0 plane, normal +z, under `to_world`. (Stub.)
    pub fn disk(_to_world: &Mat4) -> Result<TriangleMesh> {
        Ok(TriangleMesh::default())
    }
}

/// The ray-tracing acceleration structure (Embree 3).
pub struct Accel {}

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
    /// Build over all shapes.
    pub fn new(_shapes: &[Shape]) -> Result<Accel> {
        Ok(Accel {})
    }
    /// Closest hit.
    pub fn intersect(&self, _ray: &Ray) -> Option<Hit> {
        None
    }
    /// Any hit in (0, tmax).
    pub fn occluded(&self, _ray: &Ray) -> bool {
        false
    }
}

impl Shape {
    /// The surface interaction for a hit of `ray`.
    pub fn interaction(&self, _ray: &Ray, _hit: &Hit, _shape_index: u32) -> SurfaceInteraction {
        unimplemented!()
    }
}
