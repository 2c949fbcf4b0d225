//! Rough conductor (`roughconductor`): a microfacet metal (Walter et al. 2007).
//!
//! | Parameter              | Type                | Meaning |
//! |------------------------|---------------------|---------|
//! | `material`             | string              | Measured preset or `none` (100 % reflecting), as for `conductor` (default `none`) |
//! | `eta`, `k`             | spectrum or texture | Complex relative IOR (default from `material`) |
//! | `specular_reflectance` | spectrum or texture | Factor on the reflection; physically 1 (default 1) |
//! | `distribution`         | string              | `beckmann` (default) or `ggx` |
//! | `alpha`                | float or texture    | Isotropic roughness (RMS slope for Beckmann), default 0.1 |
//! | `alpha_u`, `alpha_v`   | float or texture    | Anisotropic roughness along tangent / bitangent (both, instead of `alpha`) |
//! | `sample_visible`       | boolean             | Sample visible normals (Heitz & d'Eon 2014), default true |
//!
//! f·cos θo = D(h) G(wi, wo, h) F(wi·h) / (4 cos θi) with h the half vector and Smith's separable
//! G. Single scattering only, so energy is lost at high roughness as in Mitsuba. One-sided.
//!
//! Note: Mitsuba 3's default distribution for this plugin is `beckmann` (not `ggx`).

use crate::bsdf::conductor::ConductorIor;
use crate::bsdf::microfacet::{Microfacet, MicrofacetParams};
use crate::bsdf::{flags, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{reflect, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// A rough conductor.
#[derive(Clone, Debug)]
pub struct RoughConductor {
    /// Distribution and roughness.
    pub distr: MicrofacetParams,
    /// Complex IOR.
    pub ior: ConductorIor,
    /// Optional reflectance factor.
    pub specular_reflectance: Option<Texture>,
}

impl RoughConductor {
    /// From `<bsdf type="roughconductor">`.
    pub fn from_props(props: &Properties) -> Result<RoughConductor> {
        let ior = ConductorIor::from_props(props)?;
        let distr = MicrofacetParams::from_props(props)?;
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        Ok(RoughConductor { distr, ior, specular_reflectance })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::GLOSSY_REFLECTION | flags::FRONT_SIDE
    }

    #[inline]
    fn spec(&self, uv: Vec2) -> Rgb {
        self.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv))
    }

    /// Sample a microfacet normal and reflect about it.
    pub fn sample(&self, uv: Vec2, wi: Vec3, u2: Vec2) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let d = self.distr.at(uv);
        let (m, pdf_m) = d.sample(wi, u2);
        let wo = reflect(wi, m);
        let (dot_i, dot_o) = (wi.dot(m), wo.dot(m));
        // Same validity as `pdf` (which masks inconsistent sides).
        if pdf_m.is_nan() || pdf_m <= 0.0 || wo.z <= 0.0 || dot_i <= 0.0 || dot_o <= 0.0 {
            return None;
        }
        let g = if d.sample_visible {
            d.smith_g1(wo, m) * d.visible_weight_correction(wi, m)
        } else {
            d.g(wi, wo, m) * dot_i / (wi.z * m.z)
        };
        let pdf = pdf_m / (4.0 * dot_o);
        let weight = self.ior.fresnel(uv, dot_i) * self.spec(uv) * g;
        Some(BsdfSample { wo, pdf, eta: 1.0, lobe: flags::GLOSSY_REFLECTION, weight })
    }

    /// f·cos θo.
    pub fn eval(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        self.eval_pdf(uv, wi, wo).0
    }

    #[inline]
    fn lobe_pdf(d: &Microfacet, wi: Vec3, wo: Vec3, h: Vec3, dd: f32) -> f32 {
        if d.sample_visible {
            dd * d.smith_g1_exact(wi, h) / (4.0 * wi.z)
        } else {
            d.pdf(wi, h) / (4.0 * wo.dot(h))
        }
    }

    /// Density of `sample`.
    pub fn pdf(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let h = (wo + wi).normalize();
        if wi.dot(h) <= 0.0 || wo.dot(h) <= 0.0 {
            return 0.0;
        }
        let d = self.distr.at(uv);
        Self::lobe_pdf(&d, wi, wo, h, d.eval(h))
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return (Rgb::ZERO, 0.0);
        }
        let h = (wo + wi).normalize();
        let d = self.distr.at(uv);
        let dd = d.eval(h);
        if dd == 0.0 {
            return (Rgb::ZERO, 0.0);
        }
        let g = d.g(wi, wo, h);
        let value = self.ior.fresnel(uv, wi.dot(h)) * self.spec(uv) * (dd * g / (4.0 * wi.z));
        let pdf = if wi.dot(h) > 0.0 && wo.dot(h) > 0.0 { Self::lobe_pdf(&d, wi, wo, h, dd) } else { 0.0 };
        (value, pdf)
    }
}

impl BsdfModel for RoughConductor {
    #[inline]
    fn flags(&self) -> u32 {
        RoughConductor::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, _u1: f32, u2: Vec2) -> Option<BsdfSample> {
        RoughConductor::sample(self, uv, wi, u2)
    }
    #[inline]
    fn eval(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        RoughConductor::eval(self, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        RoughConductor::pdf(self, uv, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        RoughConductor::eval_pdf(self, uv, wi, wo)
    }
    fn sides(&self) -> Sides<'_> {
        Sides::One
    }
    #[inline]
    fn specular_roughness(&self, uv: Vec2, _wi: Vec3) -> f32 {
        let m = self.distr.at(uv);
        m.alpha_u.min(m.alpha_v)
    }
    fn anisotropic(&self) -> bool {
        !self.distr.isotropic
    }
    fn textured_roughness(&self) -> Option<&Texture> {
        // Anisotropic textured roughness keeps one row (read at the table's uv).
        (self.distr.isotropic && !self.distr.alpha_u.is_constant()).then_some(&self.distr.alpha_u)
    }
    fn with_roughness(&self, _side: usize, alpha: f32) -> Bsdf {
        let mut b = self.clone();
        b.distr.alpha_u = Texture::constant(Rgb::splat(alpha));
        b.distr.alpha_v = b.distr.alpha_u.clone();
        b.into()
    }
}
