//! Rough plastic (`roughplastic`): a diffuse base under a rough dielectric coating.
//!
//! | Parameter              | Type                | Meaning |
//! |------------------------|---------------------|---------|
//! | `diffuse_reflectance`  | spectrum or texture | Albedo of the diffuse base (default 0.5) |
//! | `specular_reflectance` | spectrum or texture | Factor on the specular reflection; physically 1 (default 1) |
//! | `int_ior`              | float or string     | Interior IOR (default `polypropylene`, 1.49); must differ from `ext_ior` |
//! | `ext_ior`              | float or string     | Exterior IOR (default `air`, 1.000277) |
//! | `nonlinear`            | boolean             | Account for the colour shift of internal scattering (default false) |
//! | `distribution`         | string              | `beckmann` (default) or `ggx` |
//! | `alpha`                | float               | Roughness (default 0.1); `alpha_u`/`alpha_v` are accepted only when equal (isotropic) |
//! | `sample_visible`       | boolean             | Sample visible normals (default true) |
//!
//! f·cos θo = F(wi·h) D G / (4 cos θi) · specular + ρ' / η² · T(θi) T(θo) cos θo / π, where
//! T(μ) is the rough interface's directional transmittance from outside, tabulated at 64 values
//! of cos θ (linearly interpolated), ρ' = ρ / (1 − R_int) (or ρ / (1 − ρ R_int) with
//! `nonlinear`), and R_int the inside diffuse reflectance of the rough interface, all computed at
//! construction by Gauss–Legendre quadrature over visible normals exactly as Mitsuba 3 does (and
//! cached per distribution, α and η). The specular lobe is chosen with probability
//! (1 − T(θi)) w / ((1 − T(θi)) w + T(θi)(1 − w)), w as in `plastic`. One-sided.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;

use crate::bsdf::dielectric::relative_ior;
use crate::bsdf::fresnel::fresnel_dielectric;
use crate::bsdf::microfacet::{eval_reflectance, eval_transmittance, gauss_legendre, Microfacet, MicrofacetType};
use crate::bsdf::plastic::{internal_scattering, lobe_probabilities, specular_sampling_weight};
use crate::bsdf::{
    flags, reflectance_texture, reflectance_texture_opt, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode,
};
use crate::error::Result;
use crate::math::{reflect, Vec2, Vec3, INV_PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;
use crate::warp;

/// Resolution of the transmittance table (Mitsuba's `MI_ROUGH_TRANSMITTANCE_RES`).
pub const TRANSMITTANCE_RES: usize = 64;

/// The precomputed rough-interface quantities.
#[derive(Clone, Debug, PartialEq)]
pub struct RoughPlasticTables {
    /// T(μ) at μ = max(1e-6, i / 63).
    pub external_transmittance: [f32; TRANSMITTANCE_RES],
    /// Diffuse reflectance of the interface seen from inside.
    pub internal_reflectance: f32,
}

type TableKey = (MicrofacetType, u32, u32);

fn table_cache() -> &'static Mutex<HashMap<TableKey, Arc<RoughPlasticTables>>> {
    static CACHE: OnceLock<Mutex<HashMap<TableKey, Arc<RoughPlasticTables>>>> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// Compute (or fetch from the cache) the tables for a distribution, roughness and relative IOR.
pub fn rough_plastic_tables(kind: MicrofacetType, alpha: f32, eta: f32) -> Arc<RoughPlasticTables> {
    let key = (kind, alpha.to_bits(), eta.to_bits());
    if let Some(t) = table_cache().lock().ok().and_then(|c| c.get(&key).cloned()) {
        return t;
    }
    let t = Arc::new(compute_tables(kind, alpha, eta));
    if let Ok(mut c) = table_cache().lock() {
        c.insert(key, t.clone());
    }
    t
}

fn compute_tables(kind: MicrofacetType, alpha: f32, eta: f32) -> RoughPlasticTables {
    let distr = Microfacet::new(kind, alpha, alpha, true);
    let gl_t = gauss_legendre(if eta > 1.0 { 32 } else { 128 });
    let gl_r = gauss_legendre(if 1.0 / eta > 1.0 { 32 } else { 128 });
    // One row per μ, in parallel (the Beckmann visible-normal sampler is costly).
    let rows: Vec<(f32, f64)> = (0..TRANSMITTANCE_RES)
        .into_par_iter()
        .map(|i| {
            let mu = (i as f32 / (TRANSMITTANCE_RES - 1) as f32).max(1e-6);
            let wi = Vec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
            let t = eval_transmittance(&distr, wi, eta, &gl_t) as f32;
            (t, eval_reflectance(&distr, wi, 1.0 / eta, &gl_r) * mu as f64)
        })
        .collect();
    let mut external_transmittance = [0.0f32; TRANSMITTANCE_RES];
    let mut refl_sum = 0.0f64;
    for (t, (ti, ri)) in external_transmittance.iter_mut().zip(rows) {
        *t = ti;
        refl_sum += ri;
    }
    // Mitsuba: 2 · mean over the 64 nodes of R(μ) μ.
    let internal_reflectance = (2.0 * refl_sum / TRANSMITTANCE_RES as f64) as f32;
    RoughPlasticTables { external_transmittance, internal_reflectance }
}

/// Rough plastic.
#[derive(Clone, Debug)]
pub struct RoughPlastic {
    /// Diffuse base albedo.
    pub diffuse_reflectance: Texture,
    /// Optional specular factor.
    pub specular_reflectance: Option<Texture>,
    /// The coating's distribution (isotropic, α clamped to ≥ 1e-4).
    pub distr: Microfacet,
    /// Relative IOR interior / exterior.
    pub eta: f32,
    inv_eta_2: f32,
    specular_sampling_weight: f32,
    nonlinear: bool,
    tables: Arc<RoughPlasticTables>,
}

impl RoughPlastic {
    /// From `<bsdf type="roughplastic">`.
    pub fn from_props(props: &Properties) -> Result<RoughPlastic> {
        let eta = relative_ior(props, "polypropylene", true)?;
        let diffuse_reflectance = reflectance_texture(props, "diffuse_reflectance", 0.5)?;
        let specular_reflectance = reflectance_texture_opt(props, "specular_reflectance")?;
        let nonlinear = props.bool("nonlinear", false)?;

        // Mitsuba's MicrofacetDistribution(props): scalar roughness.
        let kind = MicrofacetType::from_props(props, MicrofacetType::Beckmann)?;
        let (mut au, mut av) = (0.1f32, 0.1f32);
        if props.has("alpha") {
            if props.has("alpha_u") || props.has("alpha_v") {
                return Err(props.error("alpha", "specify either 'alpha' or 'alpha_u'/'alpha_v'"));
            }
            au = props.float("alpha", 0.1)?;
            av = au;
        } else if props.has("alpha_u") || props.has("alpha_v") {
            if !(props.has("alpha_u") && props.has("alpha_v")) {
                return Err(props.plugin_error("both 'alpha_u' and 'alpha_v' must be specified"));
            }
            au = props.float("alpha_u", 0.1)?;
            av = props.float("alpha_v", 0.1)?;
        }
        let sample_visible = props.bool("sample_visible", true)?;
        let distr = Microfacet::new(kind, au, av, sample_visible);
        if !distr.is_isotropic() {
            return Err(props.plugin_error("anisotropic microfacet distributions are not supported"));
        }
        let specular_sampling_weight = specular_sampling_weight(&diffuse_reflectance, specular_reflectance.as_ref());
        let tables = rough_plastic_tables(kind, distr.alpha_u, eta);
        Ok(RoughPlastic {
            diffuse_reflectance,
            specular_reflectance,
            distr,
            eta,
            inv_eta_2: 1.0 / (eta * eta),
            specular_sampling_weight,
            nonlinear,
            tables,
        })
    }

    /// The precomputed interface tables.
    pub fn tables(&self) -> &RoughPlasticTables {
        &self.tables
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::GLOSSY_REFLECTION | flags::DIFFUSE_REFLECTION | flags::FRONT_SIDE
    }

    /// Linear interpolation in the transmittance table at cos θ = `x` ∈ [0, 1].
    #[inline]
    pub fn transmittance(&self, x: f32) -> f32 {
        let data = &self.tables.external_transmittance;
        let x = x * (TRANSMITTANCE_RES - 1) as f32;
        let index = (x.max(0.0) as usize).min(TRANSMITTANCE_RES - 2);
        let (v0, v1) = (data[index], data[index + 1]);
        v0 + (v1 - v0) * (x - index as f32)
    }

    /// Probabilities of the specular and the diffuse lobe given T(θi), each its own ratio (as
    /// in `plastic`: 1 − P(specular) would lose the diffuse one's precision near grazing).
    #[inline]
    fn lobe_probabilities(&self, t_i: f32) -> (f32, f32) {
        let w = self.specular_sampling_weight;
        lobe_probabilities((1.0 - t_i) * w, t_i * (1.0 - w))
    }

    /// Choose the glossy lobe with `u1 < P(specular)`, else the diffuse one; the weight is the
    /// full eval / pdf.
    pub fn sample(&self, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let t_i = self.transmittance(wi.z);
        let (prob_specular, _) = self.lobe_probabilities(t_i);
        let (wo, lobe) = if u1 < prob_specular {
            let (m, _) = self.distr.sample(wi, u2);
            (reflect(wi, m), flags::GLOSSY_REFLECTION)
        } else {
            (warp::square_to_cosine_hemisphere(u2), flags::DIFFUSE_REFLECTION)
        };
        let (value, pdf) = self.eval_pdf(uv, wi, wo);
        if pdf.is_nan() || pdf <= 0.0 {
            return None;
        }
        Some(BsdfSample { wo, pdf, eta: 1.0, lobe, weight: value / pdf })
    }

    /// f·cos θo of both lobes.
    pub fn eval(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        self.eval_pdf(uv, wi, wo).0
    }

    /// The mixture density of `sample`.
    pub fn pdf(&self, wi: Vec3, wo: Vec3) -> f32 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let h = (wo + wi).normalize();
        self.pdf_h(wi, wo, h, self.distr.eval(h))
    }

    #[inline]
    fn pdf_h(&self, wi: Vec3, wo: Vec3, h: Vec3, d: f32) -> f32 {
        let (prob_specular, prob_diffuse) = self.lobe_probabilities(self.transmittance(wi.z));
        let spec = if self.distr.sample_visible {
            d * self.distr.smith_g1_exact(wi, h) / (4.0 * wi.z)
        } else {
            self.distr.pdf(wi, h) / (4.0 * wo.dot(h))
        };
        spec * prob_specular + prob_diffuse * warp::square_to_cosine_hemisphere_pdf(wo)
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return (Rgb::ZERO, 0.0);
        }
        let h = (wo + wi).normalize();
        let d = self.distr.eval(h);
        let f = fresnel_dielectric(wi.dot(h), self.eta).0;
        let g = self.distr.g(wi, wo, h);
        let mut value = Rgb::splat(f * d * g / (4.0 * wi.z));
        if let Some(s) = &self.specular_reflectance {
            value *= s.eval(uv);
        }
        let (t_i, t_o) = (self.transmittance(wi.z), self.transmittance(wo.z));
        let diff =
            internal_scattering(self.diffuse_reflectance.eval(uv), self.tables.internal_reflectance, self.nonlinear);
        value += diff * (INV_PI * self.inv_eta_2 * wo.z * t_i * t_o);
        (value, self.pdf_h(wi, wo, h, d))
    }
}

impl BsdfModel for RoughPlastic {
    #[inline]
    fn flags(&self) -> u32 {
        RoughPlastic::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        RoughPlastic::sample(self, uv, wi, u1, u2)
    }
    #[inline]
    fn eval(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        RoughPlastic::eval(self, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, _mode: TransportMode, _uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        RoughPlastic::pdf(self, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        RoughPlastic::eval_pdf(self, uv, wi, wo)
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
    // Its alpha is a float (as in Mitsuba): never textured.
    fn with_roughness(&self, _side: usize, _alpha: f32) -> Bsdf {
        self.clone().into()
    }
}
