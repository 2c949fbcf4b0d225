//! BSDFs with Mitsuba 3's meaning (RGB mode). One file per family; this enum dispatches.
//!
//! Conventions (Mitsuba's): directions are in the local shading frame (z = shading normal);
//! `wi` points toward where the path came from (the camera side), `wo` is the sampled or queried
//! other direction; `eval` returns f(wi, wo)·|cos θo|; `sample` returns that divided by the pdf.
//!
//! Families (Mitsuba 3 plugins, RGB mode): `diffuse`, `conductor`, `roughconductor`, `plastic`,
//! `roughplastic`, `dielectric`, `roughdielectric`, `thindielectric`, and the adapters
//! `twosided`, `blendbsdf`, `normalmap`. Each family's file documents its parameters and
//! defaults and implements [`BsdfModel`]; the `bsdfs!` list at the end of this file registers
//! it (docs/ARCHITECTURE.md, "Adding a BSDF").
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
//! - Mitsuba's `BackSide`, `Anisotropic`, `NonSymmetric` and `NormalMapped` flags are not
//!   represented;
//! - erf / erfinv (Beckmann visible-normal sampling) are our own f32 fits (≈1e-7);
//! - the same densities are computed in better-conditioned forms (equal but for f32 rounding):
//!   `roughdielectric`'s reflection pdf with visible-normal sampling as D G1(wi) / (4 |cos θi|),
//!   as Mitsuba's `roughconductor` writes it, instead of with the ratio |wi·m| / |wo·m| = 1 of
//!   Mitsuba's `roughdielectric`; `plastic` and `roughplastic` compute the diffuse lobe's
//!   selection probability as its own ratio instead of 1 − P(specular);
//! - `blendbsdf` sampling a delta lobe of one component reports that lobe's probability times
//!   its selection probability (Mitsuba adds the other component's smooth density to it).

pub mod blendbsdf;
pub mod conductor;
#[cfg(test)]
mod consistency_tests;
pub mod dielectric;
pub mod diffuse;
pub mod fresnel;
pub mod ior;
pub mod microfacet;
pub mod normalmap;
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

pub use blendbsdf::BlendBsdf;
pub use conductor::Conductor;
pub use dielectric::Dielectric;
pub use diffuse::Diffuse;
pub use normalmap::NormalMap;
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

/// How the guided integrators' lobe tables (`integrator::guided::lobes`) see a BSDF's sides.
#[derive(Clone, Copy, Debug)]
pub enum Sides<'a> {
    /// The BSDF itself answers from the front and is black from the back (one-sided), or it
    /// mixes its parts in a way a side split does not capture (the table is fitted to it whole).
    One,
    /// `twosided` with one nested BSDF: it answers both sides, mirrored.
    Mirrored(&'a Bsdf),
    /// `twosided` with a front and a distinct back.
    Distinct(&'a Bsdf, &'a Bsdf),
    /// Its lobes move over the surface in a way one table per side cannot follow (`normalmap`):
    /// no table; product guiding then uses the radiance field alone (unbiased, more variance).
    Untabulated,
}

/// One BSDF family: the scattering routines the integrators call and what the guiding needs
/// to know of its lobes. Every method is required (no defaults), so a new family that forgets
/// one does not compile. Directions are in the local shading frame (module docs).
pub trait BsdfModel {
    /// Union of the lobe flags ([`flags`]).
    fn flags(&self) -> u32;

    /// Sample `wo` given `wi`; `u1` chooses a lobe, `u2` the direction within it.
    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample>;

    /// f(wi, wo)·|cos θo| (smooth lobes only).
    fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb;

    /// The pdf with which `sample` produces `wo` (smooth lobes only).
    fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32;

    /// `eval` and `pdf` together.
    fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32);

    /// How the lobe tables see its sides (see [`Sides`]).
    fn sides(&self) -> Sides<'_>;

    /// The smallest microfacet roughness (alpha) at `uv` of a lobe with no diffuse part, 0 for
    /// delta lobes, or infinity for diffuse or mixed lobes (guiding always helps a diffuse
    /// part). The guided integrators do not guide below a threshold of it.
    fn specular_roughness(&self, uv: Vec2, wi: Vec3) -> f32;

    /// Whether the front side's lobes depend on the azimuth of `wi` (anisotropic roughness):
    /// its lobe table then gets φ bins.
    fn anisotropic(&self) -> bool;

    /// The roughness texture of its glossy lobe when it varies over the surface and a lobe
    /// table can follow it with rows of constant roughness ([`BsdfModel::with_roughness`]).
    fn textured_roughness(&self) -> Option<&Texture>;

    /// This BSDF with the roughness of side `side` (0 front, 1 back) replaced by the constant
    /// `alpha`: the material a roughness row of its lobe table is fitted for. BSDFs without a
    /// [`BsdfModel::textured_roughness`] return themselves.
    fn with_roughness(&self, side: usize, alpha: f32) -> Bsdf;
}

impl Bsdf {
    /// Build from a `<bsdf type="...">` element's properties (nested BSDFs are in `props.bsdfs()`).
    pub fn from_props(props: &Properties) -> Result<Bsdf> {
        match Bsdf::from_plugin(props) {
            Some(b) => b,
            None => Err(props.plugin_error(format!(
                "unsupported BSDF plugin '{}' (supported: {})",
                props.plugin,
                Bsdf::PLUGINS.join(", ")
            ))),
        }
    }

    /// Mitsuba's default BSDF for shapes without one: `diffuse` with reflectance 0.5.
    pub fn default_diffuse() -> Bsdf {
        Bsdf::Diffuse(Diffuse { reflectance: Texture::constant(Rgb::splat(0.5)) })
    }

    /// Union of the lobe flags.
    #[inline]
    pub fn flags(&self) -> u32 {
        BsdfModel::flags(self)
    }

    /// True if every lobe is a Dirac delta (no MIS, no NEE).
    pub fn is_delta(&self) -> bool {
        let f = self.flags();
        f & flags::SMOOTH == 0 && f & flags::DELTA != 0
    }

    /// Sample `wo` given `wi`; `u1` chooses a lobe, `u2` the direction within it. `None` for
    /// an invalid (non-finite or zero-pdf) sample.
    #[inline]
    pub fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        let s = BsdfModel::sample(self, mode, uv, wi, u1, u2)?;
        let ok = s.pdf > 0.0 && s.pdf.is_finite() && is_finite(s.weight) && s.wo.is_finite() && s.eta.is_finite();
        ok.then_some(s)
    }

    /// f(wi, wo)·|cos θo| (smooth lobes only), finite and non-negative.
    #[inline]
    pub fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        finite_or_zero(BsdfModel::eval(self, mode, uv, wi, wo))
    }

    /// The pdf with which `sample` produces `wo` (smooth lobes only), finite and non-negative.
    #[inline]
    pub fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        let p = BsdfModel::pdf(self, mode, uv, wi, wo);
        if p.is_finite() && p > 0.0 {
            p
        } else {
            0.0
        }
    }

    /// `eval` and `pdf` together.
    #[inline]
    pub fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        let (v, p) = BsdfModel::eval_pdf(self, mode, uv, wi, wo);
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

/// Generates [`Bsdf`] (one variant per family), its plugin table and its [`BsdfModel`]
/// dispatch (one exhaustive `match` per method) from the registration list below.
macro_rules! bsdfs {
    ($($(#[$doc:meta])* $plugin:literal => $variant:ident($ty:ty),)*) => {
        /// A BSDF: one variant per registered family (enum dispatch, no virtual calls).
        #[derive(Clone, Debug)]
        pub enum Bsdf {
            $($(#[$doc])* $variant($ty),)*
        }

        impl Bsdf {
            /// The registered plugin names.
            pub const PLUGINS: &'static [&'static str] = &[$($plugin),*];

            /// The family registered as `props.plugin`, built from `props`; `None` if none is.
            fn from_plugin(props: &Properties) -> Option<Result<Bsdf>> {
                match props.plugin.as_str() {
                    $($plugin => Some(<$ty>::from_props(props).map(Bsdf::$variant)),)*
                    _ => None,
                }
            }
        }

        $(impl From<$ty> for Bsdf {
            fn from(b: $ty) -> Bsdf {
                Bsdf::$variant(b)
            }
        })*

        impl BsdfModel for Bsdf {
            #[inline]
            fn flags(&self) -> u32 {
                match self { $(Bsdf::$variant(b) => BsdfModel::flags(b),)* }
            }
            #[inline]
            fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
                match self { $(Bsdf::$variant(b) => BsdfModel::sample(b, mode, uv, wi, u1, u2),)* }
            }
            #[inline]
            fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
                match self { $(Bsdf::$variant(b) => BsdfModel::eval(b, mode, uv, wi, wo),)* }
            }
            #[inline]
            fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
                match self { $(Bsdf::$variant(b) => BsdfModel::pdf(b, mode, uv, wi, wo),)* }
            }
            #[inline]
            fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
                match self { $(Bsdf::$variant(b) => BsdfModel::eval_pdf(b, mode, uv, wi, wo),)* }
            }
            fn sides(&self) -> Sides<'_> {
                match self { $(Bsdf::$variant(b) => b.sides(),)* }
            }
            #[inline]
            fn specular_roughness(&self, uv: Vec2, wi: Vec3) -> f32 {
                match self { $(Bsdf::$variant(b) => b.specular_roughness(uv, wi),)* }
            }
            fn anisotropic(&self) -> bool {
                match self { $(Bsdf::$variant(b) => b.anisotropic(),)* }
            }
            fn textured_roughness(&self) -> Option<&Texture> {
                match self { $(Bsdf::$variant(b) => b.textured_roughness(),)* }
            }
            fn with_roughness(&self, side: usize, alpha: f32) -> Bsdf {
                match self { $(Bsdf::$variant(b) => b.with_roughness(side, alpha),)* }
            }
        }
    };
}

// The registration list: one line per family (plugin name => variant(type)).
bsdfs! {
    /// `diffuse`.
    "diffuse" => Diffuse(Diffuse),
    /// `conductor`.
    "conductor" => Conductor(Conductor),
    /// `roughconductor`.
    "roughconductor" => RoughConductor(RoughConductor),
    /// `plastic`.
    "plastic" => Plastic(Plastic),
    /// `roughplastic`.
    "roughplastic" => RoughPlastic(RoughPlastic),
    /// `dielectric`.
    "dielectric" => Dielectric(Dielectric),
    /// `roughdielectric`.
    "roughdielectric" => RoughDielectric(RoughDielectric),
    /// `thindielectric`.
    "thindielectric" => ThinDielectric(ThinDielectric),
    /// `twosided`.
    "twosided" => TwoSided(TwoSided),
    /// `blendbsdf`.
    "blendbsdf" => Blend(BlendBsdf),
    /// `normalmap`.
    "normalmap" => NormalMap(NormalMap),
}
