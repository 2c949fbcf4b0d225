//! BSDFs with Mitsuba 3's meaning (RGB mode). One file per family; this enum dispatches.
//!
//! Conventions (Mitsuba's): directions are in the local shading frame (z = shading normal);
//! `wi` points toward where the path came from (the camera side), `wo` is the sampled or queried
//! other direction; `eval` returns f(wi, wo)·|cos θo|; `sample` returns that divided by the pdf.
//!
//! Families (Mitsuba 3 plugins, RGB mode): `diffuse`, `conductor`, `roughconductor`, `plastic`,
//! `roughplastic`, `dielectric`, `roughdielectric`, `thindielectric`, `twosided`. Each family's
//! file documents its parameters and defaults.
//!
//! Delta lobes: `sample` returns `pdf` = the discrete probability of choosing the lobe and `lobe`
//! one of the `DELTA_*` bits; `eval` and `pdf` never include delta lobes. Every routine returns
//! zero / `None` rather than a non-finite value.
//!
//! Known differences from Mitsuba 3.9.1 (all deliberate, none affecting expected values):
//! - lobe choices test `u1 < p` where Mitsuba tests `u1 <= p` (differs only when u1 = p);
//! - `roughdielectric` with `sample_visible = false`: the sample weight is the exact eval / pdf
//!   (Mitsuba's omits the ratio of the unwidened to the widened D);
//! - `thindielectric`'s straight-through lobe is `DELTA_TRANSMISSION` (Mitsuba: `Null`);
//! - Mitsuba's `BackSide`, `Anisotropic` and `NonSymmetric` flags are not represented;
//! - erf / erfinv (Beckmann visible-normal sampling) are our own f32 fits (≈1e-7);
//! - the same densities are computed in better-conditioned forms (equal but for f32 rounding):
//!   `roughdielectric`'s reflection pdf with visible-normal sampling as D G1(wi) / (4 |cos θi|),
//!   as Mitsuba's `roughconductor` writes it, instead of with the ratio |wi·m| / |wo·m| = 1 of
//!   Mitsuba's `roughdielectric`; `plastic` and `roughplastic` compute the diffuse lobe's
//!   selection probability as its own ratio instead of 1 − P(specular).
//!
//! The scene loader builds a [`Bsdf`] with [`Bsdf::from_props`]; the integrators call its
//! `sample`, `eval`, `pdf` and `eval_pdf`, which dispatch to the families' files.

pub mod conductor;
#[cfg(test)]
mod consistency_tests;
pub mod dielectric;
pub mod diffuse;
pub mod fresnel;
pub mod ior;
pub mod microfacet;
pub mod plastic;
pub mod roughconductor;
pub mod roughdielectric;
pub mod roughplastic;
#[cfg(test)]
mod tests;
pub mod thindielectric;
pub mod twosided;

use crate::error::Result;
use crate::math::{Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::{is_finite, Rgb};
use crate::texture::Texture;

pub use conductor::Conductor;
pub use dielectric::Dielectric;
pub use diffuse::Diffuse;
pub use plastic::Plastic;
pub use roughconductor::RoughConductor;
pub use roughdielectric::RoughDielectric;
pub use roughplastic::RoughPlastic;
pub use thindielectric::ThinDielectric;
pub use twosided::TwoSided;

/// Which quantity is transported (matters for refraction's radiance scaling).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransportMode {
    /// Camera paths carry radiance.
    Radiance,
    /// Light paths carry importance.
    Importance,
}

/// Lobe flags (bit set), as Mitsuba's `BSDFFlags`.
pub mod flags {
    /// Ideal diffuse reflection.
    pub const DIFFUSE_REFLECTION: u32 = 1 << 0;
    /// Ideal diffuse transmission.
    pub const DIFFUSE_TRANSMISSION: u32 = 1 << 1;
    /// Glossy reflection.
    pub const GLOSSY_REFLECTION: u32 = 1 << 2;
    /// Glossy transmission.
    pub const GLOSSY_TRANSMISSION: u32 = 1 << 3;
    /// Perfect specular reflection (Dirac delta).
    pub const DELTA_REFLECTION: u32 = 1 << 4;
    /// Perfect specular transmission (Dirac delta).
    pub const DELTA_TRANSMISSION: u32 = 1 << 5;
    /// One-sided: the lobes exist only for `wi.z > 0` (black from the back); not needed by the
    /// integrators.
    pub const FRONT_SIDE: u32 = 1 << 6;
    /// Any delta lobe.
    pub const DELTA: u32 = DELTA_REFLECTION | DELTA_TRANSMISSION;
    /// Any smooth (non-delta) lobe.
    pub const SMOOTH: u32 = DIFFUSE_REFLECTION | DIFFUSE_TRANSMISSION | GLOSSY_REFLECTION | GLOSSY_TRANSMISSION;
}

/// The result of sampling a BSDF.
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    /// The sampled direction, local frame.
    pub wo: Vec3,
    /// Its pdf (solid angle); for a delta lobe, the discrete probability of choosing it.
    pub pdf: f32,
    /// Relative index of refraction along the sampled direction (1 for reflection).
    pub eta: f32,
    /// The lobe that was sampled (one bit of `flags`).
    pub lobe: u32,
    /// f·|cos θo| / pdf.
    pub weight: Rgb,
}

/// A BSDF.
#[derive(Clone, Debug)]
pub enum Bsdf {
    /// Absorbs everything (not a Mitsuba plugin; a placeholder).
    Black,
    /// `diffuse`.
    Diffuse(Diffuse),
    /// `conductor`.
    Conductor(Conductor),
    /// `roughconductor`.
    RoughConductor(RoughConductor),
    /// `plastic`.
    Plastic(Plastic),
    /// `roughplastic`.
    RoughPlastic(RoughPlastic),
    /// `dielectric`.
    Dielectric(Dielectric),
    /// `roughdielectric`.
    RoughDielectric(RoughDielectric),
    /// `thindielectric`.
    ThinDielectric(ThinDielectric),
    /// `twosided`.
    TwoSided(TwoSided),
}

impl Bsdf {
    /// Build from a `<bsdf type="...">` element's properties (nested BSDFs are in `props.bsdfs()`).
    pub fn from_props(props: &Properties) -> Result<Bsdf> {
        Ok(match props.plugin.as_str() {
            "diffuse" => Bsdf::Diffuse(Diffuse::from_props(props)?),
            "conductor" => Bsdf::Conductor(Conductor::from_props(props)?),
            "roughconductor" => Bsdf::RoughConductor(RoughConductor::from_props(props)?),
            "plastic" => Bsdf::Plastic(Plastic::from_props(props)?),
            "roughplastic" => Bsdf::RoughPlastic(RoughPlastic::from_props(props)?),
            "dielectric" => Bsdf::Dielectric(Dielectric::from_props(props)?),
            "roughdielectric" => Bsdf::RoughDielectric(RoughDielectric::from_props(props)?),
            "thindielectric" => Bsdf::ThinDielectric(ThinDielectric::from_props(props)?),
            "twosided" => Bsdf::TwoSided(TwoSided::from_props(props)?),
            other => {
                return Err(props.plugin_error(format!(
                    "unsupported BSDF plugin '{other}' (supported: diffuse, conductor, roughconductor, plastic, \
                     roughplastic, dielectric, roughdielectric, thindielectric, twosided)"
                )))
            }
        })
    }

    /// Mitsuba's default BSDF for shapes without one: `diffuse` with reflectance 0.5.
    pub fn default_diffuse() -> Bsdf {
        Bsdf::Diffuse(Diffuse { reflectance: Texture::constant(Rgb::splat(0.5)) })
    }

    /// Union of the lobe flags.
    pub fn flags(&self) -> u32 {
        match self {
            Bsdf::Black => 0,
            Bsdf::Diffuse(b) => b.flags(),
            Bsdf::Conductor(b) => b.flags(),
            Bsdf::RoughConductor(b) => b.flags(),
            Bsdf::Plastic(b) => b.flags(),
            Bsdf::RoughPlastic(b) => b.flags(),
            Bsdf::Dielectric(b) => b.flags(),
            Bsdf::RoughDielectric(b) => b.flags(),
            Bsdf::ThinDielectric(b) => b.flags(),
            Bsdf::TwoSided(b) => b.flags(),
        }
    }

    /// True if every lobe is a Dirac delta (no MIS, no NEE).
    pub fn is_delta(&self) -> bool {
        let f = self.flags();
        f & flags::SMOOTH == 0 && f & flags::DELTA != 0
    }

    /// Sample `wo` given `wi`; `u1` chooses a lobe, `u2` the direction within it.
    pub fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        let s = match self {
            Bsdf::Black => None,
            Bsdf::Diffuse(b) => b.sample(uv, wi, u2),
            Bsdf::Conductor(b) => b.sample(uv, wi),
            Bsdf::RoughConductor(b) => b.sample(uv, wi, u2),
            Bsdf::Plastic(b) => b.sample(uv, wi, u1, u2),
            Bsdf::RoughPlastic(b) => b.sample(uv, wi, u1, u2),
            Bsdf::Dielectric(b) => b.sample(mode, uv, wi, u1),
            Bsdf::RoughDielectric(b) => b.sample(mode, uv, wi, u1, u2),
            Bsdf::ThinDielectric(b) => b.sample(uv, wi, u1),
            Bsdf::TwoSided(b) => b.sample(mode, uv, wi, u1, u2),
        }?;
        let ok = s.pdf > 0.0 && s.pdf.is_finite() && is_finite(s.weight) && s.wo.is_finite() && s.eta.is_finite();
        ok.then_some(s)
    }

    /// f(wi, wo)·|cos θo| (smooth lobes only).
    pub fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        let v = match self {
            Bsdf::Black | Bsdf::Conductor(_) | Bsdf::Dielectric(_) | Bsdf::ThinDielectric(_) => return Rgb::ZERO,
            Bsdf::Diffuse(b) => b.eval(uv, wi, wo),
            Bsdf::RoughConductor(b) => b.eval(uv, wi, wo),
            Bsdf::Plastic(b) => b.eval(uv, wi, wo),
            Bsdf::RoughPlastic(b) => b.eval(uv, wi, wo),
            Bsdf::RoughDielectric(b) => b.eval(mode, uv, wi, wo),
            Bsdf::TwoSided(b) => b.eval(mode, uv, wi, wo),
        };
        finite_or_zero(v)
    }

    /// The pdf with which `sample` produces `wo` (smooth lobes only).
    pub fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        let p = match self {
            Bsdf::Black | Bsdf::Conductor(_) | Bsdf::Dielectric(_) | Bsdf::ThinDielectric(_) => return 0.0,
            Bsdf::Diffuse(b) => b.pdf(wi, wo),
            Bsdf::RoughConductor(b) => b.pdf(uv, wi, wo),
            Bsdf::Plastic(b) => b.pdf(wi, wo),
            Bsdf::RoughPlastic(b) => b.pdf(wi, wo),
            Bsdf::RoughDielectric(b) => b.pdf(uv, wi, wo),
            Bsdf::TwoSided(b) => b.pdf(mode, uv, wi, wo),
        };
        if p.is_finite() && p > 0.0 {
            p
        } else {
            0.0
        }
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        let (v, p) = match self {
            Bsdf::Black | Bsdf::Conductor(_) | Bsdf::Dielectric(_) | Bsdf::ThinDielectric(_) => {
                return (Rgb::ZERO, 0.0)
            }
            Bsdf::Diffuse(b) => (b.eval(uv, wi, wo), b.pdf(wi, wo)),
            Bsdf::RoughConductor(b) => b.eval_pdf(uv, wi, wo),
            Bsdf::Plastic(b) => b.eval_pdf(uv, wi, wo),
            Bsdf::RoughPlastic(b) => b.eval_pdf(uv, wi, wo),
            Bsdf::RoughDielectric(b) => b.eval_pdf(mode, uv, wi, wo),
            Bsdf::TwoSided(b) => b.eval_pdf(mode, uv, wi, wo),
        };
        (finite_or_zero(v), if p.is_finite() && p > 0.0 { p } else { 0.0 })
    }
}

/// A reflectance-like texture parameter (Mitsuba's bounded `get_texture`), if given: an `<rgb>`
/// constant must lie in [0, 1] as Mitsuba's `srgb` plugin requires ("Invalid RGB reflectance
/// value"); `<float>` values and nested textures are not range-checked, as in Mitsuba.
pub(crate) fn reflectance_texture_opt(props: &Properties, name: &str) -> Result<Option<Texture>> {
    let t = props.texture_opt(name)?;
    if let Some(Texture::Constant(c)) = &t {
        let given_as_rgb = matches!(props.rgb_opt(name), Ok(Some(_))) && props.float_opt(name).is_err();
        if given_as_rgb && (c.min_element() < 0.0 || c.max_element() > 1.0) {
            return Err(props.error(name, format!("invalid RGB reflectance value {c}, must be in the range [0, 1]")));
        }
    }
    Ok(t)
}

/// [`reflectance_texture_opt`] with a constant default.
pub(crate) fn reflectance_texture(props: &Properties, name: &str, default: f32) -> Result<Texture> {
    Ok(reflectance_texture_opt(props, name)?.unwrap_or_else(|| Texture::constant(Rgb::splat(default))))
}

#[inline]
fn finite_or_zero(v: Rgb) -> Rgb {
    if is_finite(v) {
        v.max(Rgb::ZERO)
    } else {
        Rgb::ZERO
    }
}
