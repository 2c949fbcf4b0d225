//! Smooth dielectric (`dielectric`): a perfectly smooth interface between two dielectrics
//! (glass, water), two-sided, with delta reflection and refraction.
//!
//! | Parameter                | Type                | Meaning |
//! |--------------------------|---------------------|---------|
//! | `int_ior`                | float or string     | Interior IOR, number or named material (default `bk7`, 1.5046) |
//! | `ext_ior`                | float or string     | Exterior IOR (default `air`, 1.000277) |
//! | `specular_reflectance`   | spectrum or texture | Factor on the reflection; physically 1 (default 1) |
//! | `specular_transmittance` | spectrum or texture | Factor on the transmission; physically 1 (default 1) |
//!
//! Reflection is chosen with probability F (Fresnel, unpolarised), refraction with 1 − F, so the
//! weights are the factors alone; in `Radiance` mode the refracted weight is scaled by
//! 1/η² along the direction of travel (radiance compression), as Mitsuba.

use crate::bsdf::fresnel::{fresnel_dielectric, refract_local};
use crate::bsdf::ior::lookup_ior;
use crate::bsdf::{flags, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{reflect_local, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// Read `int_ior` / `ext_ior` and return their ratio, refusing negative values.
pub(crate) fn relative_ior(props: &Properties, int_default: &str, require_distinct: bool) -> Result<f32> {
    let int_ior = lookup_ior(props, "int_ior", int_default)?;
    let ext_ior = lookup_ior(props, "ext_ior", "air")?;
    if !(int_ior > 0.0 && ext_ior > 0.0) || (require_distinct && int_ior == ext_ior) {
        let extra = if require_distinct { " and differ" } else { "" };
        return Err(
            props.plugin_error(format!("the interior and exterior indices of refraction must be positive{extra}"))
        );
    }
    Ok(int_ior / ext_ior)
}

/// A smooth dielectric interface.
#[derive(Clone, Debug)]
pub struct Dielectric {
    /// Relative IOR interior / exterior.
    pub eta: f32,
    /// Optional reflection factor.
    pub specular_reflectance: Option<Texture>,
    /// Optional transmission factor.
    pub specular_transmittance: Option<Texture>,
}

impl Dielectric {
    /// From `<bsdf type="dielectric">`.
    pub fn from_props(props: &Properties) -> Result<Dielectric> {
        let eta = relative_ior(props, "bk7", false)?;
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        let specular_transmittance = reflectance_texture_opt(props, "specular_transmittance")?;
        Ok(Dielectric { eta, specular_reflectance, specular_transmittance })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::DELTA_REFLECTION | flags::DELTA_TRANSMISSION
    }

    /// Fresnel-weighted choice between mirror reflection and refraction (`u1 < F` reflects).
    pub fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32) -> Option<BsdfSample> {
        let (r_i, cos_theta_t, eta_it, eta_ti) = fresnel_dielectric(wi.z, self.eta);
        if u1 < r_i {
            let weight = self.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            Some(BsdfSample { wo: reflect_local(wi), pdf: r_i, eta: 1.0, lobe: flags::DELTA_REFLECTION, weight })
        } else {
            let mut weight = self.specular_transmittance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            if mode == TransportMode::Radiance {
                weight *= eta_ti * eta_ti;
            }
            let wo = refract_local(wi, cos_theta_t, eta_ti);
            Some(BsdfSample { wo, pdf: 1.0 - r_i, eta: eta_it, lobe: flags::DELTA_TRANSMISSION, weight })
        }
    }
}

impl BsdfModel for Dielectric {
    #[inline]
    fn flags(&self) -> u32 {
        Dielectric::flags(self)
    }
    #[inline]
    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, _u2: Vec2) -> Option<BsdfSample> {
        Dielectric::sample(self, mode, uv, wi, u1)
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
