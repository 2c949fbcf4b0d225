//! Distant directional emitter (`directional`), with Mitsuba 3's meaning.
//!
//! | Parameter         | Type      | Meaning |
//! |-------------------|-----------|---------|
//! | `irradiance`      | colour    | Irradiance (W·m⁻²) received by a surface facing the light. Default 1. |
//! | `direction`       | vector    | Direction the light travels in (world space; normalised). Exclusive with `to_world`. |
//! | `to_world`        | transform | Alternatively, the light travels along `to_world · (0, 0, 1)`. Default: +z. |
//! | `sampling_weight` | float     | Relative weight in light selection. Default 1. |
//!
//! A delta light in direction: `sample_direction` returns the direction toward the light
//! (`−direction`), `pdf = 1`, `weight = E`; it is never hit by rays (not an environment emitter)
//! and `pdf_direction` is zero. Photons start on the disk of the scene's bounding sphere (radius R)
//! facing the light and travel along `direction`, weight `π R² E`; that is also the power estimate.

use crate::error::Result;
use crate::geometry::Ray;
use crate::math::{Vec2, Vec3, PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::warp::square_to_uniform_disk_concentric;

use super::{average, BoundingSphere, EmitterSample};

/// A distant light.
#[derive(Clone, Debug)]
pub struct DirectionalLight {
    /// Unit direction of propagation (from the light into the scene).
    pub direction: Vec3,
    /// Irradiance perpendicular to `direction`.
    pub irradiance: Rgb,
    /// The scene's bounding sphere.
    pub bsphere: BoundingSphere,
    /// Mitsuba's `sampling_weight`.
    pub sampling_weight: f32,
}

impl DirectionalLight {
    /// A light travelling along `direction` (normalised here) with irradiance `irradiance`.
    pub fn new(direction: Vec3, irradiance: Rgb) -> DirectionalLight {
        DirectionalLight {
            direction: direction.normalize(),
            irradiance,
            bsphere: BoundingSphere::UNIT,
            sampling_weight: 1.0,
        }
    }

    /// Build from an `<emitter type="directional">` element.
    pub fn from_props(props: &Properties) -> Result<DirectionalLight> {
        let dir = match props.point_opt("direction")? {
            Some(d) => {
                if props.has("to_world") {
                    return Err(props.plugin_error("only one of 'direction' and 'to_world' can be given"));
                }
                d
            }
            None => props.transform("to_world")?.transform_vector3(Vec3::Z),
        };
        let len = dir.length();
        if !(len.is_finite() && len > 0.0) {
            return Err(props.plugin_error("the direction must be a finite, non-zero vector"));
        }
        let irradiance = props.texture("irradiance", Rgb::ONE)?;
        if !irradiance.is_constant() {
            return Err(props.error("irradiance", "must not be spatially varying"));
        }
        Ok(DirectionalLight::new(dir / len, irradiance.mean()))
    }

    /// The delta "sample": the direction toward the light.
    pub fn sample_direction(&self, ref_p: Vec3) -> Option<EmitterSample> {
        let d = -self.direction;
        let far = self.bsphere.far_distance(ref_p);
        Some(EmitterSample {
            d,
            dist: f32::INFINITY,
            p: ref_p + d * far,
            n: self.direction,
            pdf: 1.0,
            is_delta: true,
            weight: self.irradiance,
        })
    }

    /// Flux through the bounding sphere's disk: π R² E (channel average).
    pub fn power(&self) -> f32 {
        let r = self.bsphere.radius;
        PI * r * r * average(self.irradiance)
    }

    /// A photon from the disk facing the light.
    pub fn sample_ray(&self, u_pos: Vec2) -> Option<(Ray, Rgb)> {
        let offset = square_to_uniform_disk_concentric(u_pos);
        let o = self.bsphere.disk_origin(self.direction, offset);
        let r = self.bsphere.radius;
        Some((Ray::new(o, self.direction), self.irradiance * (PI * r * r)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emitter::Emitter;
    use crate::error::Location;
    use crate::math::{Aabb, Mat4};
    use crate::scene::properties::Value;

    #[test]
    fn delta_behaviour() {
        let mut props = Properties::new("directional", Location::new("s.xml", Some(1)));
        props.set("direction", Value::Vector(Vec3::new(0.0, -2.0, 0.0)), Some(2)).unwrap();
        props.set("irradiance", Value::Rgb(Rgb::new(3.0, 2.0, 1.0)), Some(3)).unwrap();
        let mut e = Emitter::from_props(&props, None).unwrap();
        props.check_unused().unwrap();
        assert!(e.is_delta() && !e.is_environment());
        let s = e.sample_direction(&[], Vec3::new(5.0, 0.0, 0.0), Vec2::new(0.4, 0.4)).unwrap();
        assert!(s.is_delta && s.pdf == 1.0 && s.dist.is_infinite());
        assert!((s.d - Vec3::Y).length() < 1e-6);
        assert_eq!(s.weight, Rgb::new(3.0, 2.0, 1.0));
        assert_eq!(e.pdf_direction(&[], Vec3::ZERO, s.p, s.n, s.d), 0.0);
        assert_eq!(e.eval_environment(Vec3::Y), Rgb::ZERO);
        // Power and photons over the scene's disk.
        let mut b = Aabb::EMPTY;
        b.expand(Vec3::new(0.0, 0.0, 0.0));
        b.expand(Vec3::new(2.0, 2.0, 2.0));
        e.set_scene_bounds(&b);
        let r = 3f32.sqrt() * (1.0 + crate::emitter::RAY_EPSILON);
        assert!((e.power(&[]) - PI * r * r * 2.0).abs() < 1e-3);
        let c = Vec3::ONE;
        for k in 0..50 {
            let u = Vec2::new((k as f32 * 0.37) % 1.0, (k as f32 + 0.5) / 50.0);
            let (ray, w) = e.sample_ray(&[], u, Vec2::ZERO).unwrap();
            assert!((ray.d + Vec3::Y).length() < 1e-6);
            // Origin on the disk tangent to the sphere on the light's side, within radius R.
            let rel = ray.o - c;
            assert!((rel.dot(Vec3::Y) - r).abs() < 1e-4);
            assert!((rel - Vec3::Y * r).length() <= r + 1e-4);
            assert!((w - Rgb::new(3.0, 2.0, 1.0) * PI * r * r).abs().max_element() < 1e-3);
        }
    }

    #[test]
    fn to_world_default_and_conflicts() {
        let p = Properties::new("directional", Location::new("s.xml", Some(1)));
        let Emitter::Directional(l) = Emitter::from_props(&p, None).unwrap() else { panic!() };
        assert_eq!(l.direction, Vec3::Z);
        let mut p = Properties::new("directional", Location::new("s.xml", Some(1)));
        p.set("to_world", Value::Transform(Mat4::from_rotation_x(std::f32::consts::FRAC_PI_2)), Some(2)).unwrap();
        let Emitter::Directional(l) = Emitter::from_props(&p, None).unwrap() else { panic!() };
        assert!((l.direction - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        p.set("direction", Value::Vector(Vec3::X), Some(3)).unwrap();
        assert!(Emitter::from_props(&p, None).is_err());
        let mut p = Properties::new("directional", Location::new("s.xml", Some(1)));
        p.set("direction", Value::Vector(Vec3::ZERO), Some(2)).unwrap();
        assert!(Emitter::from_props(&p, None).is_err());
    }
}
