//! Point light (`point`), with Mitsuba 3's meaning.
//!
//! | Parameter         | Type      | Meaning |
//! |-------------------|-----------|---------|
//! | `intensity`       | colour    | Radiant intensity (W·sr⁻¹), the same in every direction. Default 1. |
//! | `position`        | point     | Where the light is. Exclusive with `to_world`. |
//! | `to_world`        | transform | Alternatively, the light sits at the translation of this transform. Default: the origin. |
//! | `sampling_weight` | float     | Relative weight in light selection. Default 1. |
//!
//! A delta light: a point at distance `r` receives radiance-times-solid-angle `I / r²`
//! (`sample_direction` returns `pdf = 1`, `weight = I / r²`); it cannot be hit and its
//! `pdf_direction` is zero. Total power `4π I`; photons leave uniformly over the sphere with weight
//! `4π I`.

use crate::error::Result;
use crate::geometry::Ray;
use crate::math::{Vec2, Vec3, PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::warp::square_to_uniform_sphere;

use super::{average, EmitterSample};

/// An isotropic point light.
#[derive(Clone, Debug)]
pub struct PointLight {
    /// World-space position.
    pub position: Vec3,
    /// Radiant intensity (W/sr).
    pub intensity: Rgb,
    /// Mitsuba's `sampling_weight`.
    pub sampling_weight: f32,
}

impl PointLight {
    /// A point light at `position` with intensity `intensity`.
    pub fn new(position: Vec3, intensity: Rgb) -> PointLight {
        PointLight { position, intensity, sampling_weight: 1.0 }
    }

    /// Build from an `<emitter type="point">` element.
    pub fn from_props(props: &Properties) -> Result<PointLight> {
        let position = match props.point_opt("position")? {
            Some(p) => {
                if props.has("to_world") {
                    return Err(props.plugin_error("only one of 'position' and 'to_world' can be given"));
                }
                p
            }
            None => props.transform("to_world")?.w_axis.truncate(),
        };
        if !position.is_finite() {
            return Err(props.plugin_error("the position must be finite"));
        }
        let intensity = props.texture("intensity", Rgb::ONE)?;
        if !intensity.is_constant() {
            return Err(props.error("intensity", "must not be spatially varying"));
        }
        Ok(PointLight::new(position, intensity.mean()))
    }

    /// The delta "sample" toward the light from `ref_p`.
    pub fn sample_direction(&self, ref_p: Vec3) -> Option<EmitterSample> {
        let v = self.position - ref_p;
        let dist2 = v.length_squared();
        if !(dist2 > 0.0 && dist2.is_finite()) {
            return None;
        }
        let dist = dist2.sqrt();
        Some(EmitterSample {
            d: v / dist,
            dist,
            p: self.position,
            n: Vec3::ZERO,
            pdf: 1.0,
            is_delta: true,
            weight: self.intensity / dist2,
        })
    }

    /// Emitted power: 4π I (channel average).
    pub fn power(&self) -> f32 {
        4.0 * PI * average(self.intensity)
    }

    /// A photon: uniform direction, weight 4π I.
    pub fn sample_ray(&self, u_dir: Vec2) -> Option<(Ray, Rgb)> {
        Some((Ray::new(self.position, square_to_uniform_sphere(u_dir)), self.intensity * (4.0 * PI)))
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
    fn delta_behaviour() {
        let mut props = Properties::new("point", Location::new("s.xml", Some(1)));
        props.set("position", Value::Point(Vec3::new(1.0, 2.0, 3.0)), Some(2)).unwrap();
        props.set("intensity", Value::Rgb(Rgb::new(8.0, 4.0, 2.0)), Some(3)).unwrap();
        let e = Emitter::from_props(&props, None).unwrap();
        props.check_unused().unwrap();
        assert!(e.is_delta() && !e.is_environment());
        let s = e.sample_direction(&[], Vec3::new(1.0, 2.0, 1.0), Vec2::new(0.3, 0.7)).unwrap();
        assert!(s.is_delta);
        assert_eq!(s.pdf, 1.0);
        assert_eq!(s.dist, 2.0);
        assert!((s.d - Vec3::Z).length() < 1e-6);
        assert_eq!(s.p, Vec3::new(1.0, 2.0, 3.0));
        // I / r² with r = 2.
        assert!((s.weight - Rgb::new(2.0, 1.0, 0.5)).abs().max_element() < 1e-6);
        assert_eq!(e.pdf_direction(&[], Vec3::ZERO, s.p, s.n, s.d), 0.0);
        assert_eq!(e.eval_environment(s.d), Rgb::ZERO);
        assert_eq!(e.eval_surface(Vec2::ZERO, Vec3::Z, Vec3::Z), Rgb::ZERO);
        // At the light itself: no sample rather than inf.
        assert!(e.sample_direction(&[], Vec3::new(1.0, 2.0, 3.0), Vec2::ZERO).is_none());
        // Power and photons: 4π × mean intensity.
        assert!((e.power(&[]) - 4.0 * PI * 14.0 / 3.0).abs() < 1e-4);
        let (ray, w) = e.sample_ray(&[], Vec2::ZERO, Vec2::new(0.2, 0.9)).unwrap();
        assert_eq!(ray.o, Vec3::new(1.0, 2.0, 3.0));
        assert!((ray.d.length() - 1.0).abs() < 1e-6);
        assert!((w - Rgb::new(8.0, 4.0, 2.0) * 4.0 * PI).abs().max_element() < 1e-4);
    }

    #[test]
    fn position_from_to_world_and_conflicts() {
        let mut p = Properties::new("point", Location::new("s.xml", Some(1)));
        p.set("to_world", Value::Transform(Mat4::from_translation(Vec3::new(-1.0, 0.5, 4.0))), Some(2)).unwrap();
        let Emitter::Point(l) = Emitter::from_props(&p, None).unwrap() else { panic!() };
        assert_eq!(l.position, Vec3::new(-1.0, 0.5, 4.0));
        assert_eq!(l.intensity, Rgb::ONE);
        p.set("position", Value::Point(Vec3::ZERO), Some(3)).unwrap();
        assert!(Emitter::from_props(&p, None).is_err());
    }
}
