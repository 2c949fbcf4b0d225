//! Smooth plastic (`plastic`): a diffuse base under a smooth dielectric coating, with Mitsuba's
//! internal-scattering model.
//!
//! | Parameter              | Type                | Meaning |
//! |------------------------|---------------------|---------|
//! | `diffuse_reflectance`  | spectrum or texture | Albedo of the diffuse base (default 0.5) |
//! | `specular_reflectance` | spectrum or texture | Factor on the specular reflection; physically 1 (default 1) |
//! | `int_ior`              | float or string     | Interior IOR, number or named material (default `polypropylene`, 1.49) |
//! | `ext_ior`              | float or string     | Exterior IOR (default `air`, 1.000277) |
//! | `nonlinear`            | boolean             | Account for the colour shift of repeated internal scattering (default false) |
//!
//! Lobes: a delta specular reflection with the Fresnel reflectance F(θi), and a diffuse lobe
//! ρ / (1 − F_dr) · (1 − F(θi)) (1 − F(θo)) / η² · cos θo / π, where F_dr is the fitted diffuse
//! Fresnel reflectance of the inside (`fresnel_diffuse_reflectance(1/η)`); with `nonlinear` the
//! denominator is 1 − ρ F_dr. The specular lobe is chosen with probability
//! F w / (F w + (1 − F)(1 − w)), w = mean(specular) / (mean(diffuse) + mean(specular)).
//! One-sided.

use crate::bsdf::dielectric::relative_ior;
use crate::bsdf::fresnel::{fresnel_dielectric, fresnel_diffuse_reflectance};
use crate::bsdf::{
    flags, reflectance_texture, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode,
};
use crate::error::Result;
use crate::math::{reflect_local, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;
use crate::warp;

/// Mitsuba's `m_specular_sampling_weight`: mean specular / (mean diffuse + mean specular).
pub(crate) fn specular_sampling_weight(diffuse: &Texture, specular: Option<&Texture>) -> f32 {
    let mean = |t: &Texture| {
        let m = t.mean();
        (m.x + m.y + m.z) / 3.0
    };
    let d = mean(diffuse);
    let s = specular.map_or(1.0, mean);
    let w = s / (d + s);
    if w.is_finite() {
        w.clamp(0.0, 1.0)
    } else {
        0.5
    }
}

/// The diffuse base's internal-scattering normalisation: ρ / (1 − F_dr) or ρ / (1 − ρ F_dr).
#[inline]
pub(crate) fn internal_scattering(diff: Rgb, fdr: f32, nonlinear: bool) -> Rgb {
    if nonlinear {
        diff / (Rgb::ONE - diff * fdr)
    } else {
        diff / (1.0 - fdr)
    }
}

/// The probabilities (ps, pd) / (ps + pd) of two lobes with sampling weights `ps`, `pd`; (0, 1)
/// when they are not finite.
#[inline]
pub(crate) fn lobe_probabilities(ps: f32, pd: f32) -> (f32, f32) {
    let (s, d) = (ps / (ps + pd), pd / (ps + pd));
    if s.is_finite() && d.is_finite() {
        (s, d)
    } else {
        (0.0, 1.0)
    }
}

/// Smooth plastic.
#[derive(Clone, Debug)]
pub struct Plastic {
    /// Diffuse base albedo.
    pub diffuse_reflectance: Texture,
    /// Optional specular factor.
    pub specular_reflectance: Option<Texture>,
    /// Relative IOR interior / exterior.
    pub eta: f32,
    inv_eta_2: f32,
    fdr_int: f32,
    specular_sampling_weight: f32,
    nonlinear: bool,
}

impl Plastic {
    /// From `<bsdf type="plastic">`.
    pub fn from_props(props: &Properties) -> Result<Plastic> {
        let eta = relative_ior(props, "polypropylene", false)?;
        let diffuse_reflectance = reflectance_texture(props, "diffuse_reflectance", 0.5)?;
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        let nonlinear = props.bool("nonlinear", false)?;
        let specular_sampling_weight = specular_sampling_weight(&diffuse_reflectance, specular_reflectance.as_ref());
        Ok(Plastic {
            diffuse_reflectance,
            specular_reflectance,
            eta,
            inv_eta_2: 1.0 / (eta * eta),
            fdr_int: fresnel_diffuse_reflectance(1.0 / eta),
            specular_sampling_weight,
            nonlinear,
        })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::DELTA_REFLECTION | flags::DIFFUSE_REFLECTION | flags::FRONT_SIDE
    }

    /// Probabilities of choosing the specular and the diffuse lobe given F(θi), each computed
    /// as its own ratio: near grazing the specular one tends to 1, and 1 − it would lose the
    /// diffuse one's precision.
    #[inline]
    fn lobe_probabilities(&self, f_i: f32) -> (f32, f32) {
        lobe_probabilities(f_i * self.specular_sampling_weight, (1.0 - f_i) * (1.0 - self.specular_sampling_weight))
    }

    #[inline]
    fn diffuse_value(&self, uv: Vec2, f_i: f32, f_o: f32) -> Rgb {
        let diff = internal_scattering(self.diffuse_reflectance.eval(uv), self.fdr_int, self.nonlinear);
        diff * (self.inv_eta_2 * (1.0 - f_i) * (1.0 - f_o))
    }

    /// Choose the specular lobe with `u1 < P(specular)`, else sample the diffuse lobe.
    pub fn sample(&self, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let f_i = fresnel_dielectric(wi.z, self.eta).0;
        let (prob_specular, prob_diffuse) = self.lobe_probabilities(f_i);
        if u1 < prob_specular {
            let spec = self.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(uv));
            let weight = spec * (f_i / prob_specular);
            Some(BsdfSample {
                wo: reflect_local(wi),
                pdf: prob_specular,
                eta: 1.0,
                lobe: flags::DELTA_REFLECTION,
                weight,
            })
        } else {
            let wo = warp::square_to_cosine_hemisphere(u2);
            let pdf = prob_diffuse * warp::square_to_cosine_hemisphere_pdf(wo);
            if pdf.is_nan() || pdf <= 0.0 {
                return None;
            }
            let f_o = fresnel_dielectric(wo.z, self.eta).0;
            let weight = self.diffuse_value(uv, f_i, f_o) / prob_diffuse;
            Some(BsdfSample { wo, pdf, eta: 1.0, lobe: flags::DIFFUSE_REFLECTION, weight })
        }
    }

    /// f·cos θo of the diffuse lobe.
    pub fn eval(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return Rgb::ZERO;
        }
        let f_i = fresnel_dielectric(wi.z, self.eta).0;
        let f_o = fresnel_dielectric(wo.z, self.eta).0;
        self.diffuse_value(uv, f_i, f_o) * warp::square_to_cosine_hemisphere_pdf(wo)
    }

    /// Density of the diffuse lobe times its selection probability.
    pub fn pdf(&self, wi: Vec3, wo: Vec3) -> f32 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let f_i = fresnel_dielectric(wi.z, self.eta).0;
        warp::square_to_cosine_hemisphere_pdf(wo) * self.lobe_probabilities(f_i).1
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return (Rgb::ZERO, 0.0);
        }
        let f_i = fresnel_dielectric(wi.z, self.eta).0;
        let f_o = fresnel_dielectric(wo.z, self.eta).0;
        let hemi = warp::square_to_cosine_hemisphere_pdf(wo);
        (self.diffuse_value(uv, f_i, f_o) * hemi, hemi * self.lobe_probabilities(f_i).1)
    }
}

impl BsdfModel for Plastic {
    #[inline]
    fn flags(&self) -> u32 {
        Plastic::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        Plastic::sample(self, uv, wi, u1, u2)
    }
    #[inline]
    fn eval(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        Plastic::eval(self, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, _uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        Plastic::pdf(self, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        Plastic::eval_pdf(self, uv, wi, wo)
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
