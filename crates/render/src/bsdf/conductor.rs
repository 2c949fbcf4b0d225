//! Smooth conductor (`conductor`): a perfectly smooth metal interface (a Dirac delta).
//!
//! | Parameter              | Type                | Meaning |
//! |------------------------|---------------------|---------|
//! | `material`             | string              | Name of a measured preset (`Au`, `Ag`, `Al`, `Cu`, `Cr`, … see [`crate::bsdf::ior::CONDUCTOR_PRESETS`]), or `none`: a 100 % reflecting mirror (default `none`) |
//! | `eta`, `k`             | spectrum or texture | Real and imaginary parts of the relative IOR (default from `material`; for `none`: η = 0, k = 1, which makes the Fresnel factor exactly 1). Giving `eta` together with a `material` other than `none` is an error |
//! | `specular_reflectance` | spectrum or texture | Factor on the reflection; physically 1 (default 1) |
//!
//! One-sided: black when seen from the back (`wi.z ≤ 0`). Presets are Mitsuba's spectral data
//! converted to RGB exactly as its RGB mode does (see [`crate::bsdf::ior`]).

use crate::bsdf::fresnel::fresnel_conductor;
use crate::bsdf::ior::{conductor_preset, conductor_preset_names};
use crate::bsdf::{flags, reflectance_texture, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{reflect_local, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// The complex IOR of a conductor, as textures.
#[derive(Clone, Debug)]
pub struct ConductorIor {
    /// Real part η.
    pub eta: Texture,
    /// Imaginary part k.
    pub k: Texture,
}

impl ConductorIor {
    /// Read `material` / `eta` / `k` with Mitsuba's rules.
    pub fn from_props(props: &Properties) -> Result<ConductorIor> {
        let material = props.string("material", "none")?;
        if props.has("eta") || material == "none" {
            let eta = props.texture("eta", Rgb::ZERO)?;
            let k = props.texture("k", Rgb::ONE)?;
            if material != "none" {
                return Err(props.error("material", "should specify either (eta, k) or material, not both"));
            }
            Ok(ConductorIor { eta, k })
        } else {
            match conductor_preset(&material) {
                Some((eta, k)) => Ok(ConductorIor { eta: Texture::constant(eta), k: Texture::constant(k) }),
                None => {
                    let names: Vec<&str> = std::iter::once("none").chain(conductor_preset_names()).collect();
                    Err(props.error(
                        "material",
                        format!("unknown conductor preset \"{material}\"; valid choices are: {}", names.join(", ")),
                    ))
                }
            }
        }
    }

    /// The Fresnel reflectance at `uv` for incident cosine `cos_theta_i` ≥ 0.
    #[inline]
    pub fn fresnel(&self, uv: Vec2, cos_theta_i: f32) -> Rgb {
        fresnel_conductor(cos_theta_i, self.eta.eval(uv), self.k.eval(uv))
    }
}

/// A smooth conductor.
#[derive(Clone, Debug)]
pub struct Conductor {
    /// Complex IOR.
    pub ior: ConductorIor,
    /// Reflectance factor.
    pub specular_reflectance: Texture,
}

impl Conductor {
    /// From `<bsdf type="conductor">`.
    pub fn from_props(props: &Properties) -> Result<Conductor> {
        let specular_reflectance = reflectance_texture(props, "specular_reflectance", 1.0)?;
        let ior = ConductorIor::from_props(props)?;
        Ok(Conductor { ior, specular_reflectance })
    }

    /// Lobe flags.
    pub fn flags(&self) -> u32 {
        flags::DELTA_REFLECTION | flags::FRONT_SIDE
    }

    /// Mirror reflection with weight F·specular_reflectance and discrete probability 1.
    pub fn sample(&self, uv: Vec2, wi: Vec3) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let weight = self.specular_reflectance.eval(uv) * self.ior.fresnel(uv, wi.z);
        Some(BsdfSample { wo: reflect_local(wi), pdf: 1.0, eta: 1.0, lobe: flags::DELTA_REFLECTION, weight })
    }
}

impl BsdfModel for Conductor {
    #[inline]
    fn flags(&self) -> u32 {
        Conductor::flags(self)
    }
    #[inline]
    fn sample(&self, _mode: TransportMode, uv: Vec2, wi: Vec3, _u1: f32, _u2: Vec2) -> Option<BsdfSample> {
        Conductor::sample(self, uv, wi)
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
