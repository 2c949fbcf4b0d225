//! Area light (`area`), with Mitsuba 3's meaning.
//!
//! | Parameter         | Type              | Meaning |
//! |-------------------|-------------------|---------|
//! | `radiance`        | texture or colour | Emitted radiance (W·m⁻²·sr⁻¹), looked up at the surface uv. Default 1. |
//! | `sampling_weight` | float             | Relative weight in light selection (see the module docs). Default 1. |
//!
//! The emitter is nested in a `<shape>` and inherits its placement: a `to_world` is refused, as in
//! Mitsuba. It is one-sided: it emits only toward the side the shape's normal points to (after
//! `flip_normals`), with the same radiance in every such direction.
//!
//! Direct sampling uses the shape's own `sample_direction` / `pdf_direction` (solid angle seen
//! from the reference point) and rejects points whose emitting side faces away. Mitsuba samples a
//! spatially varying radiance texture by the texture's own distribution instead; here the shape
//! sampler is used for textured radiance too (unbiased, only the variance differs).
//! Photon emission picks a point uniformly by area and a cosine-weighted direction: weight
//! `π · L(uv) / pdf_area`.

use crate::error::Result;
use crate::geometry::{Ray, Shape, SurfaceInteraction};
use crate::math::{Frame, Vec2, Vec3, PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;
use crate::warp::square_to_cosine_hemisphere;

use super::{average, EmitterSample};

/// A one-sided diffuse emitter on shape `shape`.
#[derive(Clone, Debug)]
pub struct AreaLight {
    /// Index of the shape in the scene's shape list.
    pub shape: u32,
    /// Emitted radiance.
    pub radiance: Texture,
    /// Mitsuba's `sampling_weight`.
    pub sampling_weight: f32,
}

impl AreaLight {
    /// An area light of radiance `radiance` on shape `shape`.
    pub fn new(shape: u32, radiance: Texture) -> AreaLight {
        AreaLight { shape, radiance, sampling_weight: 1.0 }
    }

    /// Build from an `<emitter type="area">` nested in shape number `shape`.
    pub fn from_props(props: &Properties, shape: u32) -> Result<AreaLight> {
        if props.has("to_world") {
            return Err(props.error(
                "to_world",
                "an area light inherits its transformation from its shape; 'to_world' is not allowed",
            ));
        }
        let radiance = props.texture("radiance", Rgb::ONE)?;
        Ok(AreaLight::new(shape, radiance))
    }

    fn shape<'a>(&self, shapes: &'a [Shape]) -> Option<&'a Shape> {
        shapes.get(self.shape as usize)
    }

    /// Radiance toward `w` from a point with normal `n` and uv `uv`: zero on the back side.
    pub fn eval(&self, uv: Vec2, n: Vec3, w: Vec3) -> Rgb {
        if n.dot(w) > 0.0 {
            self.radiance.eval(uv)
        } else {
            Rgb::ZERO
        }
    }

    /// Sample a point on the shape as seen from `ref_p`.
    pub fn sample_direction(&self, shapes: &[Shape], ref_p: Vec3, u: Vec2) -> Option<EmitterSample> {
        let ds = self.shape(shapes)?.sample_direction(ref_p, u)?;
        // The emitting side must face the reference point.
        if !(ds.d.dot(ds.n) < 0.0 && ds.pdf > 0.0 && ds.pdf.is_finite()) {
            return None;
        }
        let weight = self.radiance.eval(ds.uv) / ds.pdf;
        Some(EmitterSample { d: ds.d, dist: ds.dist, p: ds.p, n: ds.n, pdf: ds.pdf, is_delta: false, weight })
    }

    /// Solid-angle density of `sample_direction` for the point `p` with normal `n`.
    pub fn pdf_direction(&self, shapes: &[Shape], ref_p: Vec3, p: Vec3, n: Vec3) -> f32 {
        if (p - ref_p).dot(n) >= 0.0 {
            return 0.0;
        }
        match self.shape(shapes) {
            Some(s) => s.pdf_direction(ref_p, p, n),
            None => 0.0,
        }
    }

    /// Emitted power: π · area · mean radiance (channel average).
    pub fn power(&self, shapes: &[Shape]) -> f32 {
        let area = self.shape(shapes).map_or(0.0, |s| s.area());
        PI * area * average(self.radiance.mean())
    }

    /// A photon: uniform point by area, cosine-weighted direction about the normal.
    pub fn sample_ray(&self, shapes: &[Shape], u_pos: Vec2, u_dir: Vec2) -> Option<(Ray, Rgb)> {
        let shape = self.shape(shapes)?;
        let ps = shape.sample_position(u_pos);
        if !(ps.pdf > 0.0 && ps.pdf.is_finite() && ps.n.is_finite()) {
            return None;
        }
        let frame = Frame::from_normal(ps.n);
        let d = frame.to_world(square_to_cosine_hemisphere(u_dir));
        // Spawn like a surface interaction would, so that the ray leaves the emitter's surface.
        let si = SurfaceInteraction {
            p: ps.p,
            t: 0.0,
            ng: ps.n,
            sh: frame,
            uv: ps.uv,
            shape: self.shape,
            prim: 0,
            wi: Vec3::Z,
        };
        let weight = self.radiance.eval(ps.uv) * (PI / ps.pdf);
        Some((si.spawn_ray(d), weight))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emitter::Emitter;
    use crate::error::Location;
    use crate::math::Mat4;
    use crate::scene::properties::Value;

    #[test]
    fn one_sided_emission_and_parameters() {
        let mut props = Properties::new("area", Location::new("s.xml", Some(1)));
        props.set("radiance", Value::Rgb(Rgb::new(1.0, 2.0, 3.0)), Some(2)).unwrap();
        let e = Emitter::from_props(&props, Some(4)).unwrap();
        props.check_unused().unwrap();
        assert!(!e.is_delta() && !e.is_environment());
        let n = Vec3::new(0.0, 0.0, 1.0);
        assert_eq!(e.eval_surface(Vec2::ZERO, n, Vec3::new(0.3, 0.0, 0.9).normalize()), Rgb::new(1.0, 2.0, 3.0));
        assert_eq!(e.eval_surface(Vec2::ZERO, n, Vec3::new(0.3, 0.0, -0.9).normalize()), Rgb::ZERO);
        assert_eq!(e.eval_environment(Vec3::Z), Rgb::ZERO);
        // No shapes given (index out of range): no samples, no density, no power, no panic.
        assert!(e.sample_direction(&[], Vec3::ZERO, Vec2::splat(0.5)).is_none());
        assert_eq!(e.pdf_direction(&[], Vec3::ZERO, Vec3::Z, -Vec3::Z, Vec3::Z), 0.0);
        assert_eq!(e.power(&[]), 0.0);
        assert!(e.sample_ray(&[], Vec2::splat(0.5), Vec2::splat(0.5)).is_none());
        // Default radiance is 1; to_world is refused.
        let p = Properties::new("area", Location::new("s.xml", Some(1)));
        let Emitter::Area(a) = Emitter::from_props(&p, Some(0)).unwrap() else { panic!() };
        assert_eq!(a.radiance.eval(Vec2::ZERO), Rgb::ONE);
        let mut p = Properties::new("area", Location::new("s.xml", Some(1)));
        p.set("to_world", Value::Transform(Mat4::IDENTITY), Some(2)).unwrap();
        assert!(Emitter::from_props(&p, Some(0)).is_err());
    }
}
