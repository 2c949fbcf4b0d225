//! Emitters with Mitsuba 3's meaning: `area`, `point`, `constant`, `envmap`, `directional`.
//!
//! INTERFACE CONTRACT — the signatures below are used by the loader and the integrators.
//!
//! Every emitter also accepts Mitsuba's `sampling_weight` (float, default 1): it multiplies the
//! emitter's `power()` and so its share of next-event samples in the [`LightSampler`] (Mitsuba
//! chooses emitters in proportion to `sampling_weight` alone; here the power estimate is used too).
//!
//! Infinite emitters (`constant`, `envmap`, `directional`) learn the scene's bounding sphere from
//! `set_scene_bounds` (Mitsuba's `set_scene`): its centre and radius (half the box diagonal, grown by
//! Mitsuba's `RayEpsilon`) place their photon-emission disks and scale their power. Until then the
//! unit sphere at the origin is used.

pub mod area;
pub mod constant;
pub mod directional;
pub mod envmap;
pub mod point;

pub use area::AreaLight;
pub use constant::ConstantLight;
pub use directional::DirectionalLight;
pub use envmap::EnvMap;
pub use point::PointLight;

use crate::error::Result;
use crate::geometry::{Ray, Shape};
use crate::math::{Aabb, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// A sampled emitter direction, seen from a reference point.
#[derive(Clone, Copy, Debug)]
pub struct EmitterSample {
    /// Unit direction from the reference point toward the light.
    pub d: Vec3,
    /// Distance to the sampled point (infinite for environment and directional lights).
    pub dist: f32,
    /// Point on the light (for finite lights).
    pub p: Vec3,
    /// Normal at that point (zero for point lights).
    pub n: Vec3,
    /// Density per unit solid angle (1 for delta lights).
    pub pdf: f32,
    /// True for point and directional lights (no MIS).
    pub is_delta: bool,
    /// Incident radiance divided by `pdf` (before the light-selection probability).
    pub weight: Rgb,
}

/// An emitter.
#[derive(Clone, Debug)]
pub enum Emitter {
    /// `area`: a one-sided diffuse emitter on a shape.
    Area(AreaLight),
    /// `point`: an isotropic point light.
    Point(PointLight),
    /// `constant`: uniform radiance from every direction.
    Constant(ConstantLight),
    /// `envmap`: an image-based environment (latitude-longitude map).
    EnvMap(EnvMap),
    /// `directional`: a distant light along one direction.
    Directional(DirectionalLight),
}

impl Emitter {
    /// Build from an `<emitter>` element; `shape` is the index of the enclosing shape for `area`.
    pub fn from_props(props: &Properties, shape: Option<u32>) -> Result<Emitter> {
        let sampling_weight = props.float("sampling_weight", 1.0)?;
        if !(sampling_weight.is_finite() && sampling_weight >= 0.0) {
            return Err(props.error("sampling_weight", "must be a finite number ≥ 0"));
        }
        let mut e = match props.plugin.as_str() {
            "area" => {
                let Some(shape) = shape else {
                    return Err(props.plugin_error("an area emitter must be nested inside a <shape>"));
                };
                Emitter::Area(AreaLight::from_props(props, shape)?)
            }
            "point" => Emitter::Point(PointLight::from_props(props)?),
            "constant" => Emitter::Constant(ConstantLight::from_props(props)?),
            "envmap" => Emitter::EnvMap(EnvMap::from_props(props)?),
            "directional" => Emitter::Directional(DirectionalLight::from_props(props)?),
            other => {
                return Err(props.plugin_error(format!(
                    "unsupported emitter type \"{other}\" (supported: area, point, constant, envmap, directional)"
                )))
            }
        };
        if shape.is_some() && !matches!(e, Emitter::Area(_)) {
            return Err(props.plugin_error("only 'area' emitters can be attached to a shape"));
        }
        e.set_sampling_weight(sampling_weight);
        Ok(e)
    }

    fn set_sampling_weight(&mut self, w: f32) {
        match self {
            Emitter::Area(e) => e.sampling_weight = w,
            Emitter::Point(e) => e.sampling_weight = w,
            Emitter::Constant(e) => e.sampling_weight = w,
            Emitter::EnvMap(e) => e.sampling_weight = w,
            Emitter::Directional(e) => e.sampling_weight = w,
        }
    }

    /// Mitsuba's `sampling_weight` of this emitter.
    pub fn sampling_weight(&self) -> f32 {
        match self {
            Emitter::Area(e) => e.sampling_weight,
            Emitter::Point(e) => e.sampling_weight,
            Emitter::Constant(e) => e.sampling_weight,
            Emitter::EnvMap(e) => e.sampling_weight,
            Emitter::Directional(e) => e.sampling_weight,
        }
    }

    /// Tell infinite emitters the scene bounds (for photon emission and directional lights).
    pub fn set_scene_bounds(&mut self, bbox: &Aabb) {
        let s = BoundingSphere::from_aabb(bbox);
        match self {
            Emitter::Constant(e) => e.bsphere = s,
            Emitter::EnvMap(e) => e.bsphere = s,
            Emitter::Directional(e) => e.bsphere = s,
            Emitter::Area(_) | Emitter::Point(_) => {}
        }
    }

    /// True for `constant` and `envmap`: they are hit by escaping rays.
    pub fn is_environment(&self) -> bool {
        matches!(self, Emitter::Constant(_) | Emitter::EnvMap(_))
    }

    /// True for point and directional lights.
    pub fn is_delta(&self) -> bool {
        matches!(self, Emitter::Point(_) | Emitter::Directional(_))
    }

    /// Sample a direction toward the emitter from `ref_p`.
    pub fn sample_direction(&self, shapes: &[Shape], ref_p: Vec3, u: Vec2) -> Option<EmitterSample> {
        let s = match self {
            Emitter::Area(e) => e.sample_direction(shapes, ref_p, u),
            Emitter::Point(e) => e.sample_direction(ref_p),
            Emitter::Constant(e) => e.sample_direction(ref_p, u),
            Emitter::EnvMap(e) => e.sample_direction(ref_p, u),
            Emitter::Directional(e) => e.sample_direction(ref_p),
        }?;
        // Nothing non-finite leaves the emitters.
        let ok = s.pdf.is_finite() && s.pdf > 0.0 && s.weight.is_finite() && s.d.is_finite() && !s.dist.is_nan();
        ok.then_some(s)
    }

    /// Solid-angle density of `sample_direction` for the point `p` (normal `n`) on an area light
    /// seen from `ref_p`, or for direction `d` toward an environment emitter.
    pub fn pdf_direction(&self, shapes: &[Shape], ref_p: Vec3, p: Vec3, n: Vec3, d: Vec3) -> f32 {
        let pdf = match self {
            Emitter::Area(e) => e.pdf_direction(shapes, ref_p, p, n),
            Emitter::Point(_) | Emitter::Directional(_) => 0.0,
            Emitter::Constant(e) => e.pdf_direction(d),
            Emitter::EnvMap(e) => e.pdf_direction(d),
        };
        if pdf.is_finite() && pdf > 0.0 {
            pdf
        } else {
            0.0
        }
    }

    /// Radiance leaving an area light at a surface point with normal `n`, uv `uv`, toward world
    /// direction `w` (zero on the back side).
    pub fn eval_surface(&self, uv: Vec2, n: Vec3, w: Vec3) -> Rgb {
        match self {
            Emitter::Area(e) => e.eval(uv, n, w),
            _ => Rgb::ZERO,
        }
    }

    /// Radiance arriving along a ray that escapes the scene in world direction `d`.
    pub fn eval_environment(&self, d: Vec3) -> Rgb {
        match self {
            Emitter::Constant(e) => e.eval(d),
            Emitter::EnvMap(e) => e.eval(d),
            _ => Rgb::ZERO,
        }
    }

    /// Total emitted power estimate (for light selection by power), times `sampling_weight`.
    /// Infinite emitters count the flux through a disk of the scene's bounding radius.
    pub fn power(&self, shapes: &[Shape]) -> f32 {
        let p = match self {
            Emitter::Area(e) => e.power(shapes),
            Emitter::Point(e) => e.power(),
            Emitter::Constant(e) => e.power(),
            Emitter::EnvMap(e) => e.power(),
            Emitter::Directional(e) => e.power(),
        } * self.sampling_weight();
        if p.is_finite() && p > 0.0 {
            p
        } else {
            0.0
        }
    }

    /// Sample an emitted ray (for photon tracing): the ray and its weight (flux / pdf).
    pub fn sample_ray(&self, shapes: &[Shape], u_pos: Vec2, u_dir: Vec2) -> Option<(Ray, Rgb)> {
        let (ray, w) = match self {
            Emitter::Area(e) => e.sample_ray(shapes, u_pos, u_dir),
            Emitter::Point(e) => e.sample_ray(u_dir),
            Emitter::Constant(e) => e.sample_ray(u_pos, u_dir),
            Emitter::EnvMap(e) => e.sample_ray(u_pos, u_dir),
            Emitter::Directional(e) => e.sample_ray(u_pos),
        }?;
        (ray.o.is_finite() && ray.d.is_finite() && w.is_finite()).then_some((ray, w))
    }
}

/// Mitsuba's `math::RayEpsilon<float>` (1500 × 2⁻²⁴), used to pad the scene's bounding sphere.
pub(crate) const RAY_EPSILON: f32 = 1500.0 / 16_777_216.0;

/// The scene's bounding sphere as the infinite emitters use it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundingSphere {
    /// Centre.
    pub center: Vec3,
    /// Radius.
    pub radius: f32,
}

impl BoundingSphere {
    /// The default before the scene is known: the unit sphere at the origin.
    pub const UNIT: BoundingSphere = BoundingSphere { center: Vec3::ZERO, radius: 1.0 };

    /// Mitsuba's `set_scene`: the box's bounding sphere (centre, half diagonal), grown by a factor
    /// 1 + RayEpsilon and at least RayEpsilon; an empty box gives a tiny sphere at the origin.
    pub fn from_aabb(bbox: &Aabb) -> BoundingSphere {
        if bbox.is_empty() || !bbox.min.is_finite() || !bbox.max.is_finite() {
            return BoundingSphere { center: Vec3::ZERO, radius: RAY_EPSILON };
        }
        let center = bbox.center();
        let radius = ((bbox.max - center).length() * (1.0 + RAY_EPSILON)).max(RAY_EPSILON);
        BoundingSphere { center, radius }
    }

    /// Distance used for the far end of environment samples from `ref_p` (Mitsuba: twice the
    /// radius of the sphere, enlarged to contain the reference point).
    pub(crate) fn far_distance(&self, ref_p: Vec3) -> f32 {
        2.0 * self.radius.max((ref_p - self.center).length())
    }

    /// The origin of a photon entering the scene along the unit direction `w`, offset in the disk
    /// perpendicular to `w` by `offset` (in the unit disk): `c + R (offset⊥ − w)`.
    pub(crate) fn disk_origin(&self, w: Vec3, offset: Vec2) -> Vec3 {
        let f = crate::math::Frame::from_normal(w);
        self.center + (f.to_world(Vec3::new(offset.x, offset.y, 0.0)) - w) * self.radius
    }
}

/// The channel average of a colour (the scalar used for power estimates).
#[inline]
pub(crate) fn average(c: Rgb) -> f32 {
    (c.x + c.y + c.z) / 3.0
}

/// Share of the light-selection probability spread uniformly over the emitters with non-zero
/// power, so that no emitter is starved by a much more powerful one.
pub const LIGHT_SAMPLER_UNIFORM_FRACTION: f32 = 0.1;

/// Chooses an emitter with probability proportional to its power, mixed with a uniform choice
/// (fraction [`LIGHT_SAMPLER_UNIFORM_FRACTION`]) among the emitters of non-zero power. Emitters of
/// zero (or non-finite) power are never chosen unless all are, in which case the choice is uniform.
#[derive(Clone, Debug, Default)]
pub struct LightSampler {
    cdf: Vec<f32>,
    pmf: Vec<f32>,
    /// The last index with non-zero probability.
    last: usize,
}

impl LightSampler {
    /// Build from per-emitter power estimates.
    pub fn new(powers: &[f32]) -> LightSampler {
        let n = powers.len();
        if n == 0 {
            return LightSampler::default();
        }
        let p: Vec<f64> = powers.iter().map(|&x| if x.is_finite() && x > 0.0 { x as f64 } else { 0.0 }).collect();
        let total: f64 = p.iter().sum();
        let n_pos = p.iter().filter(|&&x| x > 0.0).count();
        let pmf64: Vec<f64> = if total > 0.0 && total.is_finite() {
            let beta = LIGHT_SAMPLER_UNIFORM_FRACTION as f64;
            p.iter().map(|&x| if x > 0.0 { (1.0 - beta) * x / total + beta / n_pos as f64 } else { 0.0 }).collect()
        } else {
            vec![1.0 / n as f64; n]
        };
        let mut cdf = Vec::with_capacity(n);
        let mut acc = 0.0f64;
        for &q in &pmf64 {
            acc += q;
            cdf.push(acc as f32);
        }
        let last = pmf64.iter().rposition(|&q| q > 0.0).unwrap_or(n - 1);
        // Make the distribution end exactly at 1.
        for c in cdf.iter_mut().skip(last) {
            *c = 1.0;
        }
        let pmf = pmf64.iter().map(|&q| q as f32).collect();
        LightSampler { cdf, pmf, last }
    }

    /// Pick an emitter: its index and probability.
    pub fn sample(&self, u: f32) -> Option<(usize, f32)> {
        if self.cdf.is_empty() {
            return None;
        }
        let i = self.cdf.partition_point(|&c| c <= u).min(self.last);
        Some((i, self.pmf(i)))
    }

    /// The probability of choosing emitter `i`.
    pub fn pmf(&self, i: usize) -> f32 {
        self.pmf.get(i).copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Location;
    use crate::scene::properties::Value;

    #[test]
    fn light_sampler_follows_its_pmf() {
        let ls = LightSampler::new(&[1.0, 0.0, 3.0, f32::NAN, 6.0, 0.0]);
        let beta = LIGHT_SAMPLER_UNIFORM_FRACTION;
        let expect = [
            (1.0 - beta) * 0.1 + beta / 3.0,
            0.0,
            (1.0 - beta) * 0.3 + beta / 3.0,
            0.0,
            (1.0 - beta) * 0.6 + beta / 3.0,
            0.0,
        ];
        for (i, e) in expect.iter().enumerate() {
            assert!((ls.pmf(i) - e).abs() < 1e-6, "pmf {i}: {} vs {e}", ls.pmf(i));
        }
        assert_eq!(ls.pmf(17), 0.0);
        // Sampling frequencies match the pmf; zero-probability emitters never come out.
        let mut counts = [0usize; 6];
        let n = 100_000;
        for k in 0..n {
            let u = (k as f32 + 0.5) / n as f32;
            let (i, p) = ls.sample(u).unwrap();
            assert_eq!(p, ls.pmf(i));
            counts[i] += 1;
        }
        for (i, e) in expect.iter().enumerate() {
            assert!((counts[i] as f32 / n as f32 - e).abs() < 1e-3, "freq {i}");
        }
        assert_eq!(ls.sample(0.999_999_9).unwrap().0, 4);
        // All zero: uniform.
        let z = LightSampler::new(&[0.0, 0.0]);
        assert_eq!((z.pmf(0), z.pmf(1)), (0.5, 0.5));
        assert!(LightSampler::new(&[]).sample(0.5).is_none());
    }

    #[test]
    fn bounding_sphere_follows_mitsuba() {
        let mut b = Aabb::EMPTY;
        assert_eq!(BoundingSphere::from_aabb(&b).radius, RAY_EPSILON);
        b.expand(Vec3::new(-1.0, 0.0, 2.0));
        b.expand(Vec3::new(3.0, 2.0, 6.0));
        let s = BoundingSphere::from_aabb(&b);
        assert_eq!(s.center, Vec3::new(1.0, 1.0, 4.0));
        assert!((s.radius - 3.0 * (1.0 + RAY_EPSILON)).abs() < 1e-6);
        // The photon disk origin lies on the sphere's tangent plane behind the centre.
        let o = s.disk_origin(Vec3::Z, Vec2::new(0.5, 0.0));
        assert!(((o - s.center).dot(Vec3::Z) + s.radius).abs() < 1e-5);
        assert!(((o - s.center).length() - s.radius * 1.25f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn plugin_errors() {
        let loc = Location::new("s.xml", Some(2));
        let p = Properties::new("spot", loc.clone());
        assert!(Emitter::from_props(&p, None).unwrap_err().to_string().contains("spot"));
        let p = Properties::new("area", loc.clone());
        assert!(Emitter::from_props(&p, None).is_err());
        let p = Properties::new("point", loc.clone());
        assert!(Emitter::from_props(&p, Some(0)).is_err());
        let mut p = Properties::new("point", loc);
        p.set("sampling_weight", Value::Float(-1.0), Some(3)).unwrap();
        assert!(Emitter::from_props(&p, None).is_err());
    }
}
