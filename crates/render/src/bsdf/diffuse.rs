//! Smooth diffuse material (`diffuse`): an ideal Lambertian reflector.
//!
//! | Parameter     | Type                | Meaning                                      |
//! |---------------|---------------------|----------------------------------------------|
//! | `reflectance` | spectrum or texture | Diffuse albedo of the material (default 0.5) |
//!
//! One-sided, as in Mitsuba: seen from the back (`wi.z ≤ 0`) it is black; wrap it in `twosided`
//! otherwise.

use crate::bsdf::{flags, reflectance_texture, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{Vec2, Vec3, INV_PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;
use crate::warp;

/// Lambertian reflection.
#[derive(Clone, Debug)]
pub struct Diffuse {
    /// Albedo.
    pub reflectance: Texture,
}

impl Diffuse {
    /// From `<bsdf type="diffuse">`.
    pub fn from_props(props: &Properties) -> Result<Diffuse> {
        Ok(Diffuse { reflectance: reflectance_texture(props, "reflectance", 0.5)? })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::DIFFUSE_REFLECTION | flags::FRONT_SIDE
    }

    /// Cosine-weighted sampling; the weight is the albedo.
    pub fn sample(&self, uv: Vec2, wi: Vec3, u2: Vec2) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let wo = warp::square_to_cosine_hemisphere(u2);
        let pdf = warp::square_to_cosine_hemisphere_pdf(wo);
        if pdf.is_nan() || pdf <= 0.0 {
            return None;
        }
        Some(BsdfSample { wo, pdf, eta: 1.0, lobe: flags::DIFFUSE_REFLECTION, weight: self.reflectance.eval(uv) })
    }

    /// ρ/π · cos θo.
    pub fn eval(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return Rgb::ZERO;
        }
        self.reflectance.eval(uv) * (INV_PI * wo.z)
    }

    /// cos θo / π.
    pub fn pdf(&self, wi: Vec3, wo: Vec3) -> f32 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        warp::square_to_cosine_hemisphere_pdf(wo)
    }
}

impl BsdfModel for Diffuse {
    #[inline]
    fn flags(&self) -> u32 {
        Diffuse::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, _u1: f32, u2: Vec2) -> Option<BsdfSample> {
        Diffuse::sample(self, uv, wi, u2)
    }
    #[inline]
    fn eval(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        Diffuse::eval(self, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, _uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        Diffuse::pdf(self, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        (Diffuse::eval(self, uv, wi, wo), Diffuse::pdf(self, wi, wo))
    }
    fn sides(&self) -> Sides<'_> {
        Sides::One
    }
    // A diffuse part, which guiding always helps.
    #[inline]
    fn specular_roughness(&self, _uv: Vec2, _wi: Vec3) -> f32 {
        f32::INFINITY
    }
    fn anisotropic(&self) -> bool {
        false
    }
    fn textured_roughness(&self) -> Option<&Texture> {
        None
    }
    fn with_roughness(&self, _side: usize, _alpha: f32) -> Bsdf {
        self.clone().into()
    }
}
