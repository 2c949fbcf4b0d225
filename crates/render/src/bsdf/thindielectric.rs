//! Thin dielectric (`thindielectric`): a thin dielectric sheet (a window pane) whose two
//! parallel interfaces are not modelled geometrically; two-sided.
//!
//! | Parameter                | Type                | Meaning |
//! |--------------------------|---------------------|---------|
//! | `int_ior`                | float or string     | IOR of the sheet (default `bk7`, 1.5046) |
//! | `ext_ior`                | float or string     | IOR around it (default `air`, 1.000277) |
//! | `specular_reflectance`   | spectrum or texture | Factor on the reflection; physically 1 (default 1) |
//! | `specular_transmittance` | spectrum or texture | Factor on the transmission; physically 1 (default 1) |
//!
//! The reflectance accounts for all internal reflections, R' = R + T²R/(1 − R²) = 2R/(1 + R)
//! with R the single-interface Fresnel reflectance at |cos θi|; light is transmitted straight
//! through (wo = −wi, no refraction, η = 1) with probability 1 − R'. Mitsuba flags the
//! transmission as `Null`; here it is a `DELTA_TRANSMISSION` lobe.

use crate::bsdf::dielectric::relative_ior;
use crate::bsdf::fresnel::fresnel_dielectric;
use crate::bsdf::{flags, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{reflect_local, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// A thin dielectric sheet.
#[derive(Clone, Debug)]
pub struct ThinDielectric {
    /// Relative IOR sheet / surroundings.
    pub eta: f32,
    /// Optional reflection factor.
    pub specular_reflectance: Option<Texture>,
    /// Optional transmission factor.
    pub specular_transmittance: Option<Texture>,
}

impl ThinDielectric {
    /// From `<bsdf type="thindielectric">`.
    pub fn from_props(props: &Properties) -> Result<ThinDielectric> {
        let eta = relative_ior(props, "bk7", false)?;
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        let specular_transmittance = reflectance_texture_opt(props, "specular_transmittance")?;
        Ok(ThinDielectric { eta, specular_reflectance, specular_transmittance })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::DELTA_REFLECTION | flags::DELTA_TRANSMISSION
    }

    /// The reflectance with inter-reflections, R' = 2R / (1 + R).
    #[inline]
    pub fn reflectance(&self, cos_theta_i: f32) -> f32 {
        let r = fresnel_dielectric(cos_theta_i.abs(), self.eta).0;
        r * 2.0 / (1.0 + r)
    }

    /// Reflect with probability R' (`u1 < R'`), else pass straight through.
    pub fn sample(&self, uv: Vec2, wi: Vec3, u1: f32) -> Option<BsdfSample> {
        let r = self.reflectance(wi.z);
        if u1 < r {
            let weight = self.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            Some(BsdfSample { wo: reflect_local(wi), pdf: r, eta: 1.0, lobe: flags::DELTA_REFLECTION, weight })
        } else {
            let weight = self.specular_transmittance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            Some(BsdfSample { wo: -wi, pdf: 1.0 - r, eta: 1.0, lobe: flags::DELTA_TRANSMISSION, weight })
        }
    }
}

impl BsdfModel for ThinDielectric {
    #[inline]
    fn flags(&self) -> u32 {
        ThinDielectric::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, _u2: Vec2) -> Option<BsdfSample> {
        ThinDielectric::sample(self, uv, wi, u1)
    }
    #[inline]
    fn eval(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _wo: Vec3) -> Rgb {
        Rgb::ZERO
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _wo: Vec3) -> f32 {
        0.0
    }
    #[inline]
    fn eval_pdf(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _wo: Vec3) -> (Rgb, f32) {
        (Rgb::ZERO, 0.0)
    }
    fn sides(&self) -> Sides<'_> {
        Sides::One
    }
    // A delta lobe: the smoothest there is.
    #[inline]
    fn specular_roughness(&self, _uv: Vec2, _wi: Vec3) -> f32 {
        0.0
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
