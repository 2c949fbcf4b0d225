//! Emitters with Mitsuba 3's meaning: `area`, `point`, `constant`, `envmap`, `directional`.
//!
//! INTERFACE CONTRACT — the signatures below are used by the loader and the integrators.

use crate::error::Result;
use crate::geometry::{Ray, Shape};
use crate::math::{Aabb, Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// A sampled emitter direction, seen from a reference point.
#[derive(Clone, Copy, Debug)]
pub struct EmitterSample {
    /// Unit direction from the reference point toward the light.
    pub d: Vec3,
    /// Distance to the sampled point (infinite for environment and directional lights).
    pub dist: f32,
    /// Point on the light (for finite lights).
    pub p: Vec3,
    /// Normal at that point (zero for point lights).
    pub n: Vec3,
    /// Density per unit solid angle (1 for delta lights).
    pub pdf: f32,
    /// True for point and directional lights (no MIS).
    pub is_delta: bool,
    /// Incident radiance divided by `pdf` (before the light-selection probability).
    pub weight: Rgb,
}

/// An emitter.
#[derive(Clone, Debug)]
pub enum Emitter {
    /// Placeholder until emitters land.
    None,
}

impl Emitter {
    /// Build from an `<emitter>` element; `shape` is the index of the enclosing shape for `area`.
    pub fn from_props(props: &Properties, _shape: Option<u32>) -> Result<Emitter> {
        Err(props.plugin_error("emitters are not implemented yet"))
    }
    /// Tell infinite emitters the scene bounds (for photon emission and directional lights).
    pub fn set_scene_bounds(&mut self, _bbox: &Aabb) {}
    /// True for `constant` and `envmap`: they are hit by escaping rays.
    pub fn is_environment(&self) -> bool {
        false
    }
    /// True for point and directional lights.
    pub fn is_delta(&self) -> bool {
        false
    }
    /// Sample a direction toward the emitter from `ref_p`.
    pub fn sample_direction(&self, _shapes: &[Shape], _ref_p: Vec3, _u: Vec2) -> Option<EmitterSample> {
        None
    }
    /// Solid-angle density of `sample_direction` for the point `p` (normal `n`) on an area light
    /// seen from `ref_p`, or for direction `d` toward an environment emitter.
    pub fn pdf_direction(&self, _shapes: &[Shape], _ref_p: Vec3, _p: Vec3, _n: Vec3, _d: Vec3) -> f32 {
        0.0
    }
    /// Radiance leaving an area light at a surface point with normal `n`, uv `uv`, toward world
    /// direction `w` (zero on the back side).
    pub fn eval_surface(&self, _uv: Vec2, _n: Vec3, _w: Vec3) -> Rgb {
        Rgb::ZERO
    }
    /// Radiance arriving along a ray that escapes the scene in world direction `d`.
    pub fn eval_environment(&self, _d: Vec3) -> Rgb {
        Rgb::ZERO
    }
    /// Total emitted power estimate (for light selection by power).
    pub fn power(&self, _shapes: &[Shape]) -> f32 {
        0.0
    }
    /// Sample an emitted ray (for photon tracing): the ray and its weight (flux / pdf).
    pub fn sample_ray(&self, _shapes: &[Shape], _u_pos: Vec2, _u_dir: Vec2) -> Option<(Ray, Rgb)> {
        None
    }
}

/// Chooses an emitter with probability proportional to its power.
#[derive(Clone, Debug, Default)]
pub struct LightSampler {
    cdf: Vec<f32>,
}

impl LightSampler {
    /// Build from per-emitter power estimates.
    pub fn new(powers: &[f32]) -> LightSampler {
        let total: f32 = powers.iter().sum();
        let mut acc = 0.0;
        let mut cdf = Vec::with_capacity(powers.len());
        for p in powers {
            acc += if total > 0.0 { p / total } else { 1.0 / powers.len() as f32 };
            cdf.push(acc);
        }
        LightSampler { cdf }
    }
    /// Pick an emitter: its index and probability.
    pub fn sample(&self, u: f32) -> Option<(usize, f32)> {
        if self.cdf.is_empty() {
            return None;
        }
        let i = self.cdf.partition_point(|&c| c <= u).min(self.cdf.len() - 1);
        Some((i, self.pmf(i)))
    }
    /// The probability of choosing emitter `i`.
    pub fn pmf(&self, i: usize) -> f32 {
        let prev = if i == 0 { 0.0 } else { self.cdf[i - 1] };
        self.cdf.get(i).map_or(0.0, |c| c - prev)
    }
}
