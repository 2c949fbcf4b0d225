//! Normal map adapter (`normalmap`): the nested BSDF in a shading frame perturbed by a
//! tangent-space normal map (Mitsuba 3.9's `normalmap`).
//!
//! | Parameter                | Type    | Meaning |
//! |--------------------------|---------|---------|
//! | `normalmap`              | texture | RGB texture c; the normal is 2c − 1 in the shading frame (use `raw` bitmaps) |
//! | (nested BSDF)            | bsdf    | Exactly one: the BSDF seen in the perturbed frame |
//! | `flip_invalid_normals`   | boolean | Mirror the normal's tangential part when it faces away from `wi` (default true) |
//! | `use_shadowing_function` | boolean | Estevez et al. 2019's shadowing term against the bump terminator (default true) |
//!
//! The perturbed frame, relative to the shading frame: n = normalize(2c − 1) (with
//! `flip_invalid_normals`, (−x, −y, z) of it when cos θi · (wi · n) ≤ 0), s = the x axis made
//! orthogonal to n, t = n × s. Because the shading frame's s axis is ∂p/∂u made orthogonal to the
//! shading normal, this is Mitsuba's frame. A direction whose side (sign of z) differs between
//! the two frames is black; values (not pdfs) are multiplied by the shadowing term
//! 2 / (1 + √(1 + α² tan²θo)), α² = min(tan²θn / 8, 1), θn the perturbed normal's angle.

use std::sync::Arc;

use crate::bsdf::{Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{Frame, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// A normal-mapped BSDF.
#[derive(Clone, Debug)]
pub struct NormalMap {
    /// The nested BSDF.
    pub nested: Arc<Bsdf>,
    /// The normal map (colour c encodes the normal 2c − 1).
    pub normalmap: Texture,
    /// Mirror normals that face away from `wi`.
    pub flip_invalid_normals: bool,
    /// Apply the shadowing term.
    pub use_shadowing_function: bool,
}

/// tan²θ of a local direction (∞ at the horizon).
#[inline]
fn tan2(v: Vec3) -> f32 {
    (1.0 - v.z * v.z).max(0.0) / (v.z * v.z)
}

impl NormalMap {
    /// From `<bsdf type="normalmap">` with its nested BSDF.
    pub fn from_props(props: &Properties) -> Result<NormalMap> {
        let nested = props.bsdfs();
        let nested = match nested.len() {
            1 => nested[0].clone(),
            0 => return Err(props.plugin_error("exactly one nested BSDF must be specified")),
            _ => return Err(props.plugin_error("only a single nested BSDF can be specified")),
        };
        let Some(normalmap) = props.texture_opt("normalmap")? else {
            return Err(props.plugin_error("the 'normalmap' texture is required"));
        };
        Ok(NormalMap {
            nested,
            normalmap,
            flip_invalid_normals: props.bool("flip_invalid_normals", true)?,
            use_shadowing_function: props.bool("use_shadowing_function", true)?,
        })
    }

    /// The perturbed frame at `uv` for `wi`, in the shading frame (module docs); `None` where
    /// the map's normal is degenerate (zero or along the tangent).
    #[inline]
    pub fn frame(&self, uv: Vec2, wi: Vec3) -> Option<Frame> {
        let c = self.normalmap.eval(uv);
        let mut n = Vec3::new(c.x, c.y, c.z) * 2.0 - Vec3::ONE;
        if self.flip_invalid_normals && wi.z * wi.dot(n) <= 0.0 {
            n = Vec3::new(-n.x, -n.y, n.z);
        }
        let n = n.normalize();
        let s = Vec3::X - n * n.x;
        let len2 = s.length_squared();
        if !(len2 > 1e-12) || !n.is_finite() {
            return None;
        }
        let s = s / len2.sqrt();
        Some(Frame { s, t: n.cross(s), n })
    }

    /// The shadowing term for `wo` (shading frame) under the perturbed normal `n`.
    #[inline]
    fn shadowing(&self, n: Vec3, wo: Vec3) -> f32 {
        if !self.use_shadowing_function {
            return 1.0;
        }
        let alpha2 = (0.125 * tan2(n)).min(1.0);
        2.0 / (1.0 + (1.0 + alpha2 * tan2(wo)).sqrt())
    }

    /// The perturbed frame and `wi`, `wo` in it, if `wo` is on the same side in both frames.
    #[inline]
    fn perturb(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> Option<(Frame, Vec3, Vec3)> {
        let frame = self.frame(uv, wi)?;
        let wo_p = frame.to_local(wo);
        (wo.z * wo_p.z > 0.0).then_some((frame, frame.to_local(wi), wo_p))
    }
}

impl BsdfModel for NormalMap {
    fn flags(&self) -> u32 {
        self.nested.flags()
    }

    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        let frame = self.frame(uv, wi)?;
        let mut s = self.nested.sample(mode, uv, frame.to_local(wi), u1, u2)?;
        let wo = frame.to_world(s.wo);
        if !(s.wo.z * wo.z > 0.0) || s.weight.max_element() <= 0.0 {
            return None;
        }
        s.wo = wo;
        s.weight *= self.shadowing(frame.n, wo);
        Some(s)
    }

    fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        match self.perturb(uv, wi, wo) {
            Some((frame, wi_p, wo_p)) => self.nested.eval(mode, uv, wi_p, wo_p) * self.shadowing(frame.n, wo),
            None => Rgb::ZERO,
        }
    }

    fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        match self.perturb(uv, wi, wo) {
            Some((_, wi_p, wo_p)) => self.nested.pdf(mode, uv, wi_p, wo_p),
            None => 0.0,
        }
    }

    fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        match self.perturb(uv, wi, wo) {
            Some((frame, wi_p, wo_p)) => {
                let (f, p) = self.nested.eval_pdf(mode, uv, wi_p, wo_p);
                (f * self.shadowing(frame.n, wo), p)
            }
            None => (Rgb::ZERO, 0.0),
        }
    }

    // The lobes tilt with the map's normal from point to point; a table per side cannot follow.
    fn sides(&self) -> Sides<'_> {
        Sides::Untabulated
    }

    /// The nested BSDF's, seen from `wi` in the perturbed frame (a frame does not change a
    /// roughness).
    fn specular_roughness(&self, uv: Vec2, wi: Vec3) -> f32 {
        match self.frame(uv, wi) {
            Some(frame) => self.nested.specular_roughness(uv, frame.to_local(wi)),
            None => self.nested.specular_roughness(uv, wi),
        }
    }

    fn anisotropic(&self) -> bool {
        self.nested.anisotropic()
    }

    // Untabulated: no rows.
    fn textured_roughness(&self) -> Option<&Texture> {
        None
    }

    fn with_roughness(&self, _side: usize, _alpha: f32) -> Bsdf {
        self.clone().into()
    }
}
