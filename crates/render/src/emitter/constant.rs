//! Constant environment emitter (`constant`), with Mitsuba 3's meaning.
//!
//! | Parameter         | Type   | Meaning |
//! |-------------------|--------|---------|
//! | `radiance`        | colour | Radiance arriving from every direction (W·m⁻²·sr⁻¹); must not be spatially varying. Default 1. |
//! | `sampling_weight` | float  | Relative weight in light selection. Default 1. |
//!
//! Directions are sampled uniformly over the sphere (pdf 1/(4π)). Photons start uniformly on the
//! scene's bounding sphere (radius R) and enter it with a cosine-weighted direction, weight
//! `4πR² · π · L`, as Mitsuba's `sample_ray`; the power estimate is the same flux.

use crate::error::Result;
use crate::geometry::Ray;
use crate::math::{Frame, Vec2, Vec3, INV_FOUR_PI, PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::warp::{square_to_cosine_hemisphere, square_to_uniform_sphere};

use super::{average, BoundingSphere, EmitterSample};

/// Uniform radiance from all directions.
#[derive(Clone, Debug)]
pub struct ConstantLight {
    /// The radiance.
    pub radiance: Rgb,
    /// The scene's bounding sphere.
    pub bsphere: BoundingSphere,
    /// Mitsuba's `sampling_weight`.
    pub sampling_weight: f32,
}

impl ConstantLight {
    /// A constant environment of radiance `radiance`.
    pub fn new(radiance: Rgb) -> ConstantLight {
        ConstantLight { radiance, bsphere: BoundingSphere::UNIT, sampling_weight: 1.0 }
    }

    /// Build from an `<emitter type="constant">` element.
    pub fn from_props(props: &Properties) -> Result<ConstantLight> {
        let radiance = props.texture("radiance", Rgb::ONE)?;
        if !radiance.is_constant() {
            return Err(props.error("radiance", "must not be spatially varying"));
        }
        Ok(ConstantLight::new(radiance.mean()))
    }

    /// Radiance from direction `d`.
    pub fn eval(&self, _d: Vec3) -> Rgb {
        self.radiance
    }

    /// A uniform direction over the sphere.
    pub fn sample_direction(&self, ref_p: Vec3, u: Vec2) -> Option<EmitterSample> {
        let d = square_to_uniform_sphere(u);
        let far = self.bsphere.far_distance(ref_p);
        Some(EmitterSample {
            d,
            dist: f32::INFINITY,
            p: ref_p + d * far,
            n: -d,
            pdf: INV_FOUR_PI,
            is_delta: false,
            weight: self.radiance * (4.0 * PI),
        })
    }

    /// Density of `sample_direction`: 1/(4π).
    pub fn pdf_direction(&self, _d: Vec3) -> f32 {
        INV_FOUR_PI
    }

    /// Flux into the bounding sphere: 4πR² · π · L (channel average).
    pub fn power(&self) -> f32 {
        let r = self.bsphere.radius;
        4.0 * PI * r * r * PI * average(self.radiance)
    }

    /// A photon entering the bounding sphere (Mitsuba's `sample_ray`).
    pub fn sample_ray(&self, u_pos: Vec2, u_dir: Vec2) -> Option<(Ray, Rgb)> {
        let v0 = square_to_uniform_sphere(u_pos);
        let o = self.bsphere.center + v0 * self.bsphere.radius;
        let d = Frame::from_normal(-v0).to_world(square_to_cosine_hemisphere(u_dir));
        let r = self.bsphere.radius;
        Some((Ray::new(o, d), self.radiance * (4.0 * PI * r * r * PI)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emitter::Emitter;
    use crate::error::Location;
    use crate::math::Aabb;
    use crate::scene::properties::Value;
    use chi2::{test_directions, Config};

    fn emitter() -> Emitter {
        let mut props = Properties::new("constant", Location::new("s.xml", Some(1)));
        props.set("radiance", Value::Rgb(Rgb::new(0.5, 1.0, 2.0)), Some(2)).unwrap();
        let e = Emitter::from_props(&props, None).unwrap();
        props.check_unused().unwrap();
        e
    }

    #[test]
    fn chi2_direction_sampling() {
        let e = emitter();
        let p = Vec3::new(0.3, -0.2, 0.1);
        let cfg = Config { sample_count: 300_000, ..Config::default() };
        test_directions(
            &cfg,
            |u| e.sample_direction(&[], p, Vec2::new(u[0], u[1])).map(|s| s.d.to_array()),
            |d| e.pdf_direction(&[], p, Vec3::ZERO, Vec3::ZERO, Vec3::from_array(d)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn eval_weight_power_and_photons() {
        let mut e = emitter();
        assert!(e.is_environment() && !e.is_delta());
        let s = e.sample_direction(&[], Vec3::ZERO, Vec2::new(0.1, 0.8)).unwrap();
        // weight = L / pdf = L · 4π, and eval agrees with it.
        assert!((s.weight * s.pdf - e.eval_environment(s.d)).abs().max_element() < 1e-6);
        assert_eq!(e.eval_environment(Vec3::new(0.0, -1.0, 0.0)), Rgb::new(0.5, 1.0, 2.0));
        assert!(s.dist.is_infinite() && (s.n + s.d).length() < 1e-6);
        // Unit sphere before the scene is known: power 4π · π · 7/6.
        assert!((e.power(&[]) - 4.0 * PI * PI * 7.0 / 6.0).abs() < 1e-3);
        let mut b = Aabb::EMPTY;
        b.expand(Vec3::new(-2.0, -2.0, -1.0));
        b.expand(Vec3::new(2.0, 2.0, 1.0));
        e.set_scene_bounds(&b);
        let r = 3.0 * (1.0 + crate::emitter::RAY_EPSILON);
        assert!((e.power(&[]) - 4.0 * PI * r * r * PI * 7.0 / 6.0).abs() < 1e-2);
        // Photons start on the sphere and point inward.
        for k in 0..100 {
            let u = Vec2::new((k as f32 * 0.618) % 1.0, (k as f32 + 0.5) / 100.0);
            let (ray, w) = e.sample_ray(&[], u, Vec2::new(u.y, u.x)).unwrap();
            assert!((ray.o.length() - r).abs() < 1e-4);
            assert!(ray.d.dot(-ray.o) >= -1e-6);
            assert!((w - Rgb::new(0.5, 1.0, 2.0) * 4.0 * PI * PI * r * r).abs().max_element() < 1e-2);
        }
    }

    #[test]
    fn textured_radiance_is_refused() {
        let mut props = Properties::new("constant", Location::new("s.xml", Some(1)));
        let cb = crate::texture::Texture::from_props(&Properties::new("checkerboard", Location::default())).unwrap();
        props.set("radiance", Value::Texture(cb), Some(2)).unwrap();
        assert!(Emitter::from_props(&props, None).is_err());
    }
}
