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

    /// A 1.6 m² rectangle at z = 2 facing down (−z), placed by `to_world` (Mitsuba's `rectangle`).
    fn rectangle() -> Shape {
        use crate::geometry::{builders, ShapeKind};
        let m = Mat4::from_translation(Vec3::new(0.3, -0.2, 2.0))
            * Mat4::from_rotation_x(PI)
            * Mat4::from_scale(Vec3::new(0.8, 0.5, 1.0));
        Shape::new(ShapeKind::Mesh(builders::rectangle(&m).unwrap()), 0, Some(0), false)
    }

    /// Where the ray `o + t d` meets the plane z = 2 inside the rectangle of `rectangle()`.
    fn hit_rectangle(o: Vec3, d: Vec3) -> Option<Vec3> {
        let t = (2.0 - o.z) / d.z;
        let p = o + d * t;
        (t > 0.0 && (p.x - 0.3).abs() <= 0.8 && (p.y + 0.2).abs() <= 0.5).then_some(p)
    }

    fn chi2_area(shapes: &[Shape], e: &Emitter, ref_p: Vec3, hit: impl Fn(Vec3) -> Option<(Vec3, Vec3)>) {
        let cfg = chi2::Config { sample_count: 300_000, test_count: 2, ..chi2::Config::default() };
        chi2::test_directions(
            &cfg,
            |u| e.sample_direction(shapes, ref_p, Vec2::new(u[0], u[1])).map(|s| s.d.to_array()),
            |d| {
                let d = Vec3::from_array(d);
                match hit(d) {
                    Some((p, n)) => e.pdf_direction(shapes, ref_p, p, n, d) as f64,
                    None => 0.0,
                }
            },
        )
        .unwrap();
    }

    #[test]
    fn rectangle_light_sampling_power_and_photons() {
        let shapes = vec![rectangle()];
        let e = Emitter::Area(AreaLight::new(0, Texture::constant(Rgb::new(2.0, 1.0, 0.5))));
        let ref_p = Vec3::new(0.1, 0.4, 0.0);
        chi2_area(&shapes, &e, ref_p, |d| hit_rectangle(ref_p, d).map(|p| (p, -Vec3::Z)));
        // The weight is L / pdf and the pdf is dist² / (A cos).
        let s = e.sample_direction(&shapes, ref_p, Vec2::new(0.3, 0.6)).unwrap();
        assert!((s.n + Vec3::Z).length() < 1e-5 && (s.p.z - 2.0).abs() < 1e-5);
        let pdf = (s.p - ref_p).length_squared() / (1.6 * s.d.z);
        assert!((s.pdf - pdf).abs() < 1e-3 * pdf && (s.weight * s.pdf - Rgb::new(2.0, 1.0, 0.5)).length() < 1e-4);
        // From above, the light shows its back: nothing to sample, zero density.
        let above = Vec3::new(0.3, -0.2, 3.0);
        assert!(e.sample_direction(&shapes, above, Vec2::new(0.3, 0.6)).is_none());
        assert_eq!(e.pdf_direction(&shapes, above, s.p, s.n, -Vec3::Z), 0.0);
        assert_eq!(e.eval_surface(Vec2::ZERO, s.n, Vec3::Z), Rgb::ZERO);
        assert_eq!(e.eval_surface(Vec2::ZERO, s.n, -s.d), Rgb::new(2.0, 1.0, 0.5));
        // Power π A L̄ and photons: on the rectangle, into the lower half-space, weight π A L.
        assert!((e.power(&shapes) - PI * 1.6 * 3.5 / 3.0).abs() < 1e-4);
        let mut rng = chi2::Uniform::new(4);
        for _ in 0..1000 {
            let up = Vec2::new(rng.next_f32(), rng.next_f32());
            let (ray, w) = e.sample_ray(&shapes, up, Vec2::new(rng.next_f32(), rng.next_f32())).unwrap();
            assert!(ray.d.z <= 0.0 && (ray.o.z - 2.0).abs() < 1e-4);
            assert!(hit_rectangle(ray.o - Vec3::Z, Vec3::Z).is_some());
            assert!((w - Rgb::new(2.0, 1.0, 0.5) * PI * 1.6).abs().max_element() < 1e-3);
        }
    }

    #[test]
    fn sphere_light_sampling() {
        use crate::geometry::ShapeKind;
        let (c, r) = (Vec3::new(0.5, 1.0, 3.0), 0.7);
        let shapes = vec![Shape::new(ShapeKind::Sphere { center: c, radius: r }, 0, Some(0), false)];
        let e = Emitter::Area(AreaLight::new(0, Texture::constant(Rgb::ONE)));
        let ref_p = Vec3::new(-0.2, 0.1, 0.3);
        chi2_area(&shapes, &e, ref_p, |d| {
            // Nearest intersection with the sphere.
            let oc = ref_p - c;
            let b = oc.dot(d);
            let disc = b * b - (oc.length_squared() - r * r);
            (disc >= 0.0 && -b - disc.sqrt() > 0.0).then(|| {
                let p = ref_p + d * (-b - disc.sqrt());
                (p, (p - c) / r)
            })
        });
        assert!((e.power(&shapes) - PI * 4.0 * PI * r * r).abs() < 1e-3);
    }

    #[test]
    fn textured_rectangle_light_estimates_its_irradiance() {
        // A 2×2 bitmap of radiance over the rectangle's uv; E[weight · cos] must equal the
        // irradiance at the reference point integrated by quadrature over the rectangle.
        use crate::texture::{BitmapTexture, FilterType, RgbImage, UvTransform, WrapMode};
        let img = RgbImage {
            width: 2,
            height: 2,
            data: vec![Rgb::new(1.0, 0.0, 0.0), Rgb::new(0.0, 4.0, 0.0), Rgb::new(0.0, 0.0, 9.0), Rgb::ONE],
            grey: false,
        };
        let tex = BitmapTexture::new(img, FilterType::Nearest, WrapMode::Repeat, UvTransform::IDENTITY);
        let shapes = vec![rectangle()];
        let e = Emitter::Area(AreaLight::new(0, Texture::Bitmap(std::sync::Arc::new(tex.clone()))));
        let ref_p = Vec3::new(0.1, 0.4, 0.0);
        let mut rng = chi2::Uniform::new(21);
        let n = 200_000;
        let mut est = Rgb::ZERO.as_dvec3();
        for _ in 0..n {
            let s = e.sample_direction(&shapes, ref_p, Vec2::new(rng.next_f32(), rng.next_f32())).unwrap();
            est += (s.weight * s.d.z).as_dvec3();
        }
        let est = (est / n as f64).as_vec3();
        // Quadrature over the rectangle: local (a, b) ∈ [−1,1]², uv = ((a+1)/2, (b+1)/2) of the
        // untransformed rectangle; world point (0.3 + 0.8a, −0.2 − 0.5b, 2) after the flip.
        let k = 400;
        let mut q = Rgb::ZERO;
        for i in 0..k {
            for j in 0..k {
                let (a, b) = (-1.0 + (i as f32 + 0.5) * 2.0 / k as f32, -1.0 + (j as f32 + 0.5) * 2.0 / k as f32);
                let p = Vec3::new(0.3 + 0.8 * a, -0.2 - 0.5 * b, 2.0);
                let v = p - ref_p;
                let d2 = v.length_squared();
                let cos_l = v.z / d2.sqrt();
                let da = 1.6 / (k * k) as f32;
                q += tex.eval(Vec2::new((a + 1.0) / 2.0, (b + 1.0) / 2.0)) * (cos_l * cos_l / d2 * da);
            }
        }
        assert!((est - q).abs().max_element() < 0.02 * q.max_element(), "{est:?} vs {q:?}");
    }
}
