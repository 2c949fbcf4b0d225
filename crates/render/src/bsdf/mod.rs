//! BSDFs with Mitsuba 3's meaning (RGB mode). One file per family; this enum dispatches.
//!
//! Conventions (Mitsuba's): directions are in the local shading frame (z = shading normal);
//! `wi` points toward where the path came from (the camera side), `wo` is the sampled or queried
//! other direction; `eval` returns f(wi, wo)·|cos θo|; `sample` returns that divided by the pdf.
//!
//! INTERFACE CONTRACT — filled in by the BSDF work; the signatures below are used by the loader
//! and the integrators and must not change without updating them.

use crate::error::Result;
use crate::math::{Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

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
    /// The BSDF differs on the two sides (not needed by the integrators).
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
    /// Placeholder until the BSDF families land: black.
    Black,
}

impl Bsdf {
    /// Build from a `<bsdf type="...">` element's properties (nested BSDFs are in `props.bsdfs()`).
    pub fn from_props(props: &Properties) -> Result<Bsdf> {
        Err(props.plugin_error("BSDFs are not implemented yet"))
    }

    /// Union of the lobe flags.
    pub fn flags(&self) -> u32 {
        0
    }

    /// True if every lobe is a Dirac delta (no MIS, no NEE).
    pub fn is_delta(&self) -> bool {
        let f = self.flags();
        f & flags::SMOOTH == 0 && f & flags::DELTA != 0
    }

    /// Sample `wo` given `wi`; `u1` chooses a lobe, `u2` the direction within it.
    pub fn sample(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _u1: f32, _u2: Vec2) -> Option<BsdfSample> {
        None
    }

    /// f(wi, wo)·|cos θo| (smooth lobes only).
    pub fn eval(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _wo: Vec3) -> Rgb {
        Rgb::ZERO
    }

    /// The pdf with which `sample` produces `wo` (smooth lobes only).
    pub fn pdf(&self, _mode: TransportMode, _uv: Vec2, _wi: Vec3, _wo: Vec3) -> f32 {
        0.0
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        (self.eval(mode, uv, wi, wo), self.pdf(mode, uv, wi, wo))
    }
}
