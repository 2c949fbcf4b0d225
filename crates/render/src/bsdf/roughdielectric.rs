//! Rough dielectric (`roughdielectric`): a microfacet interface between two dielectrics
//! (Walter et al. 2007), two-sided, with glossy reflection and transmission.
//!
//! | Parameter                | Type                | Meaning |
//! |--------------------------|---------------------|---------|
//! | `int_ior`                | float or string     | Interior IOR (default `bk7`, 1.5046); must differ from `ext_ior` |
//! | `ext_ior`                | float or string     | Exterior IOR (default `air`, 1.000277) |
//! | `specular_reflectance`   | spectrum or texture | Factor on the reflection; physically 1 (default 1) |
//! | `specular_transmittance` | spectrum or texture | Factor on the transmission; physically 1 (default 1) |
//! | `distribution`           | string              | `beckmann` (default) or `ggx` |
//! | `alpha`                  | float or texture    | Isotropic roughness (default 0.1) |
//! | `alpha_u`, `alpha_v`     | float or texture    | Anisotropic roughness (both, instead of `alpha`) |
//! | `sample_visible`         | boolean             | Sample visible normals (default true); otherwise D(m) cos θm is sampled with Walter's roughness widening 1.2 − 0.2 √|cos θi| |
//!
//! Reflection: F D G / (4 |cos θi|); transmission:
//! |s (1 − F) D G η² (wi·m)(wo·m) / (cos θi (wi·m + η wo·m)²)| with s = 1/η² in `Radiance` mode
//! (1 in `Importance` mode), η the relative IOR on the far side. The lobe is chosen with the
//! Fresnel reflectance of the sampled microfacet.
//!
//! Deviation from Mitsuba 3 (documented): with `sample_visible = false`, Mitsuba's `sample`
//! returns the weight G (wi·m) / (cos θi cos θm), which omits the ratio D(m) / D_widened(m) and
//! so differs from its own eval / pdf; here the weight is exactly eval / pdf.

use crate::bsdf::dielectric::relative_ior;
use crate::bsdf::fresnel::{fresnel_dielectric, refract};
use crate::bsdf::microfacet::{Microfacet, MicrofacetParams};
use crate::bsdf::{flags, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{reflect, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// A rough dielectric interface.
#[derive(Clone, Debug)]
pub struct RoughDielectric {
    /// Distribution and roughness.
    pub distr: MicrofacetParams,
    /// Relative IOR interior / exterior.
    pub eta: f32,
    inv_eta: f32,
    /// Optional reflection factor.
    pub specular_reflectance: Option<Texture>,
    /// Optional transmission factor.
    pub specular_transmittance: Option<Texture>,
}

impl RoughDielectric {
    /// From `<bsdf type="roughdielectric">`.
    pub fn from_props(props: &Properties) -> Result<RoughDielectric> {
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        let specular_transmittance = reflectance_texture_opt(props, "specular_transmittance")?;
        let eta = relative_ior(props, "bk7", true)?;
        let distr = MicrofacetParams::from_props(props)?;
        Ok(RoughDielectric { distr, eta, inv_eta: 1.0 / eta, specular_reflectance, specular_transmittance })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::GLOSSY_REFLECTION | flags::GLOSSY_TRANSMISSION
    }

    /// The distribution used for sampling (widened when not sampling visible normals).
    #[inline]
    fn sampling_distr(d: &Microfacet, cos_theta_i: f32) -> Microfacet {
        let mut s = *d;
        if !d.sample_visible {
            s.scale_alpha(1.2 - 0.2 * cos_theta_i.abs().sqrt());
        }
        s
    }

    /// Sample a microfacet normal, then reflect (`u1 < F`) or refract about it.
    pub fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        let cos_theta_i = wi.z;
        if cos_theta_i == 0.0 {
            return None;
        }
        let d = self.distr.at(uv);
        let sd = Self::sampling_distr(&d, cos_theta_i);
        let sign = 1.0f32.copysign(cos_theta_i);
        let (m, pdf_m) = sd.sample(wi * sign, u2);
        if pdf_m.is_nan() || pdf_m <= 0.0 {
            return None;
        }
        let dot_i = wi.dot(m);
        let (f, cos_theta_t, eta_it, eta_ti) = fresnel_dielectric(dot_i, self.eta);
        let reflected = u1 < f;
        let (wo, mut weight, eta, lobe, prob, dwh_dwo) = if reflected {
            let wo = reflect(wi, m);
            let w = self.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            (wo, w, 1.0, flags::GLOSSY_REFLECTION, f, 1.0 / (4.0 * wo.dot(m)))
        } else {
            let wo = refract(wi, m, cos_theta_t, eta_ti);
            let mut w = self.specular_transmittance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            if mode == TransportMode::Radiance {
                w *= eta_ti * eta_ti;
            }
            let dot_o = wo.dot(m);
            let jac = eta_it * eta_it * dot_o / (dot_i + eta_it * dot_o).powi(2);
            (wo, w, eta_it, flags::GLOSSY_TRANSMISSION, 1.0 - f, jac)
        };
        // The validity `pdf` checks: sides of wo and of the microfacet as seen from wi and wo.
        let dot_o = wo.dot(m);
        let same_side = wo.z * cos_theta_i > 0.0;
        if same_side != reflected || dot_i * cos_theta_i <= 0.0 || dot_o * wo.z <= 0.0 {
            return None;
        }
        if d.sample_visible {
            weight *= d.smith_g1(wo, m) * d.visible_weight_correction(wi * sign, m);
        } else {
            // eval / pdf: G |wi·m| / (|cos θi| cos θm) · D(m) / D_sample(m).
            let ratio = d.eval(m) / sd.eval(m);
            weight *= d.g(wi, wo, m) * (dot_i / (cos_theta_i * m.z)).abs() * ratio;
        }
        let pdf = pdf_m * prob * dwh_dwo.abs();
        Some(BsdfSample { wo, pdf, eta, lobe, weight })
    }

    /// Half vector (pointing up) and the relative IOR η on the far side for (wi, wo).
    #[inline]
    fn half_vector(&self, wi: Vec3, wo: Vec3, reflect: bool) -> (Vec3, f32, f32) {
        let (eta, inv_eta) = if wi.z > 0.0 { (self.eta, self.inv_eta) } else { (self.inv_eta, self.eta) };
        let m = (wi + wo * if reflect { 1.0 } else { eta }).normalize();
        (m * 1.0f32.copysign(m.z), eta, inv_eta)
    }

    /// f·|cos θo| of both lobes.
    pub fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        let cos_theta_i = wi.z;
        if cos_theta_i == 0.0 {
            return Rgb::ZERO;
        }
        let reflect = cos_theta_i * wo.z > 0.0;
        let (m, eta, inv_eta) = self.half_vector(wi, wo, reflect);
        let d = self.distr.at(uv);
        self.eval_m(mode, uv, wi, wo, m, eta, inv_eta, reflect, &d)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn eval_m(
        &self,
        mode: TransportMode,
        uv: Vec2,
        wi: Vec3,
        wo: Vec3,
        m: Vec3,
        eta: f32,
        inv_eta: f32,
        reflect: bool,
        d: &Microfacet,
    ) -> Rgb {
        let dd = d.eval(m);
        if dd == 0.0 {
            return Rgb::ZERO;
        }
        let g = d.g(wi, wo, m);
        if g == 0.0 {
            return Rgb::ZERO;
        }
        let (dot_i, dot_o) = (wi.dot(m), wo.dot(m));
        let f = fresnel_dielectric(dot_i, self.eta).0;
        if reflect {
            let v = f * dd * g / (4.0 * wi.z.abs());
            self.specular_reflectance.as_ref().map_or(Rgb::splat(v), |t| t.eval(uv) * v)
        } else {
            let scale = if mode == TransportMode::Radiance { inv_eta * inv_eta } else { 1.0 };
            let v =
                (scale * (1.0 - f) * dd * g * eta * eta * dot_i * dot_o / (wi.z * (dot_i + eta * dot_o).powi(2))).abs();
            self.specular_transmittance.as_ref().map_or(Rgb::splat(v), |t| t.eval(uv) * v)
        }
    }

    /// Density of `sample`.
    pub fn pdf(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        self.eval_pdf_inner(None, uv, wi, wo).1
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        self.eval_pdf_inner(Some(mode), uv, wi, wo)
    }

    fn eval_pdf_inner(&self, mode: Option<TransportMode>, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        let cos_theta_i = wi.z;
        if cos_theta_i == 0.0 {
            return (Rgb::ZERO, 0.0);
        }
        let reflect = cos_theta_i * wo.z > 0.0;
        let (m, eta, inv_eta) = self.half_vector(wi, wo, reflect);
        let d = self.distr.at(uv);
        let value = mode.map_or(Rgb::ZERO, |mode| self.eval_m(mode, uv, wi, wo, m, eta, inv_eta, reflect, &d));
        let (dot_i, dot_o) = (wi.dot(m), wo.dot(m));
        if dot_i * cos_theta_i <= 0.0 || dot_o * wo.z <= 0.0 {
            return (value, 0.0);
        }
        let wi_up = wi * 1.0f32.copysign(cos_theta_i);
        let pdf_wo = if reflect && d.sample_visible {
            // D(m) G1(wi, m) |wi·m| / |cos θi| · dωh/dωo with dωh/dωo = 1 / (4 |wo·m|): wi·m = wo·m
            // for the half vector, so the ratio is 1 (Mitsuba's roughconductor writes it so).
            // Computed, it loses all precision when wi ≈ −wo at grazing angles, where the half
            // vector comes from a cancelling sum: eval/pdf then reached 28 instead of ≤ 1.0032
            // (Beckmann, α = 0.05, cos θi = 2e-4; see bsdf::consistency_tests).
            d.eval(m) * d.smith_g1_exact(wi_up, m) / (4.0 * cos_theta_i.abs())
        } else {
            let dwh_dwo = if reflect { 1.0 / (4.0 * dot_o) } else { eta * eta * dot_o / (dot_i + eta * dot_o).powi(2) };
            Self::sampling_distr(&d, cos_theta_i).pdf(wi_up, m) * dwh_dwo.abs()
        };
        let f = fresnel_dielectric(dot_i, self.eta).0;
        (value, pdf_wo * if reflect { f } else { 1.0 - f })
    }
}

impl BsdfModel for RoughDielectric {
    #[inline]
    fn flags(&self) -> u32 {
        RoughDielectric::flags(self)
    }
    #[inline]
    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        RoughDielectric::sample(self, mode, uv, wi, u1, u2)
    }
    #[inline]
    fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        RoughDielectric::eval(self, mode, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        RoughDielectric::pdf(self, uv, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        RoughDielectric::eval_pdf(self, mode, uv, wi, wo)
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
        // Transmissive materials get no lobe table.
        None
    }
    fn with_roughness(&self, _side: usize, _alpha: f32) -> Bsdf {
        self.clone().into()
    }
}
