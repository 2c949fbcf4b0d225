//! Rays and surface interactions.

use crate::math::{Frame, Vec2, Vec3};

/// A ray `o + t·d`, t in (0, tmax).
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    /// Origin.
    pub o: Vec3,
    /// Unit direction.
    pub d: Vec3,
    /// Far end.
    pub tmax: f32,
}

impl Ray {
    /// A ray without a far end.
    pub fn new(o: Vec3, d: Vec3) -> Ray {
        Ray { o, d, tmax: f32::INFINITY }
    }
    /// The point at parameter `t`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.o + self.d * t
    }
}

/// A ray's hit on a surface, with everything shading needs.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceInteraction {
    /// Hit position.
    pub p: Vec3,
    /// Ray parameter of the hit.
    pub t: f32,
    /// Unit geometric normal (after `flip_normals`).
    pub ng: Vec3,
    /// Shading frame (interpolated normal, after `flip_normals`).
    pub sh: Frame,
    /// Surface uv.
    pub uv: Vec2,
    /// Index of the shape hit.
    pub shape: u32,
    /// Index of the primitive hit.
    pub prim: u32,
    /// Direction toward the ray origin, in the shading frame.
    pub wi: Vec3,
}

/// Relative offset for spawned rays (as Mitsuba's `math::RayEpsilon` scaled by the magnitude).
const RAY_EPS: f32 = 1.0 / (1 << 20) as f32 * 8.0;

impl SurfaceInteraction {
    /// The shading normal on the side `wi` comes from (the normal of the hemisphere the guides
    /// cover).
    #[inline]
    pub fn side_normal(&self) -> Vec3 {
        if self.wi.z >= 0.0 {
            self.sh.n
        } else {
            -self.sh.n
        }
    }

    /// World to shading frame.
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        self.sh.to_local(v)
    }
    /// Shading frame to world.
    pub fn to_world(&self, v: Vec3) -> Vec3 {
        self.sh.to_world(v)
    }
    /// A point offset off the surface along the geometric normal, to the side of `d`.
    pub fn offset_origin(&self, d: Vec3) -> Vec3 {
        let mag = (1.0 + self.p.abs().max_element()) * RAY_EPS;
        let off = self.ng * mag;
        if d.dot(self.ng) >= 0.0 {
            self.p + off
        } else {
            self.p - off
        }
    }
    /// A ray leaving the surface in world direction `d`.
    pub fn spawn_ray(&self, d: Vec3) -> Ray {
        Ray::new(self.offset_origin(d), d)
    }
    /// A shadow ray toward point `target`, stopping just short of it.
    pub fn spawn_ray_to(&self, target: Vec3) -> Ray {
        let o = self.offset_origin(target - self.p);
        let v = target - o;
        let dist = v.length();
        Ray { o, d: v / dist, tmax: dist * (1.0 - 1e-4) }
    }
}
