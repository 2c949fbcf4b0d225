//! The `path` integrator: unidirectional path tracing with BSDF sampling and next-event
//! estimation combined by multiple importance sampling (power heuristic), as Mitsuba 3's `path`.
//!
//! Parameters: `max_depth` (-1 = unbounded; 1 = directly visible emitters only), `rr_depth` (5:
//! Russian roulette starts once a path has that many bounces), `hide_emitters` (false: emitters
//! directly visible from the camera are drawn).

use crate::emitter::EmitterSample;
use crate::error::Result;
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::registry::{OptionDefault, OptionSpec};
use crate::integrator::rrs::RrsSettings;
use crate::integrator::trace::{trace, BsdfSampling, NoTally};
use crate::math::{Vec2, Vec3};
use crate::sampler::Sampler;
use crate::scene::properties::Properties;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// The parameters every integrator shares with Mitsuba's `path` (see [`super::registry`]).
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "max_depth",
        default: OptionDefault::Value("-1"),
        doc: "longest path in segments; -1: unbounded, 1: directly visible emitters only",
    },
    OptionSpec {
        name: "rr_depth",
        default: OptionDefault::Value("5"),
        doc: "Russian roulette starts once a path has this many bounces",
    },
    OptionSpec {
        name: "hide_emitters",
        default: OptionDefault::Value("false"),
        doc: "emitters directly visible from the camera are not drawn",
    },
];

/// Settings of the `path` integrator.
#[derive(Clone, Debug, PartialEq)]
pub struct PathSettings {
    /// Longest path in segments; -1 for no limit.
    pub max_depth: i32,
    /// Depth from which Russian roulette applies.
    pub rr_depth: i32,
    /// Do not draw directly visible emitters.
    pub hide_emitters: bool,
    /// Russian roulette and splitting of camera paths (`path`, `vorba`, `product`; read by
    /// [`PathSettings::with_rrs`]).
    pub rrs: RrsSettings,
}

impl Default for PathSettings {
    fn default() -> Self {
        PathSettings { max_depth: -1, rr_depth: 5, hide_emitters: false, rrs: RrsSettings::default() }
    }
}

impl PathSettings {
    /// Read `max_depth`, `rr_depth` and `hide_emitters` from integrator properties.
    pub fn from_props(props: &Properties) -> Result<PathSettings> {
        let max_depth = props.int("max_depth", -1)?;
        if !(-1..=1 << 20).contains(&max_depth) {
            return Err(props.error("max_depth", "must be -1 (unbounded) or a non-negative depth"));
        }
        let rr_depth = props.int("rr_depth", 5)?;
        if !(1..=1 << 20).contains(&rr_depth) {
            return Err(props.error("rr_depth", "must be at least 1"));
        }
        Ok(PathSettings {
            max_depth: max_depth as i32,
            rr_depth: rr_depth as i32,
            hide_emitters: props.bool("hide_emitters", false)?,
            rrs: RrsSettings::default(),
        })
    }

    /// These settings with the roulette and splitting options read too (`rrs`, ...; see
    /// [`crate::integrator::rrs`]), for the integrators that support them.
    pub fn with_rrs(mut self, props: &Properties, default: &str) -> Result<PathSettings> {
        self.rrs = RrsSettings::from_props(props, default)?;
        Ok(self)
    }
}

/// Mitsuba's MIS weight: the power heuristic, 0 where it is not finite.
#[inline]
pub fn mis_weight(pdf_a: f32, pdf_b: f32) -> f32 {
    let a = pdf_a * pdf_a;
    let b = pdf_b * pdf_b;
    let w = a / (a + b);
    if w.is_finite() {
        w
    } else {
        0.0
    }
}

/// Emission found by `ray` (the area light at its hit `si`, or the environment when it
/// escaped), times `throughput` and the MIS weight against emitter sampling at the previous
/// vertex `prev_p`, which sampled `ray.d` with density `prev_pdf` (`prev_delta`: by a delta lobe
/// or the camera, weight 1).
pub fn emission(
    scene: &Scene,
    ray: &Ray,
    si: Option<&SurfaceInteraction>,
    throughput: Rgb,
    prev_p: Vec3,
    prev_pdf: f32,
    prev_delta: bool,
) -> Rgb {
    let mut result = Rgb::ZERO;
    match si {
        Some(si) => {
            if let Some(em) = scene.shapes[si.shape as usize].emitter {
                let le = scene.emitters[em as usize].eval_surface(si.uv, si.sh.n, -ray.d);
                if le != Rgb::ZERO {
                    let mis = if prev_delta {
                        1.0
                    } else {
                        mis_weight(prev_pdf, scene.pdf_emitter_direction(em, prev_p, si.p, si.ng, ray.d))
                    };
                    result += throughput * le * mis;
                }
            }
        }
        None => {
            for &em in &scene.environment {
                let le = scene.emitters[em as usize].eval_environment(ray.d);
                if le != Rgb::ZERO {
                    let mis = if prev_delta {
                        1.0
                    } else {
                        let em_pdf = scene.pdf_emitter_direction(em, prev_p, Vec3::ZERO, Vec3::ZERO, ray.d);
                        mis_weight(prev_pdf, em_pdf)
                    };
                    result += throughput * le * mis;
                }
            }
        }
    }
    result
}

/// The light sample of next-event estimation at `si` from the uniforms `u_sel`, `u_em`: one
/// emitter sample, or `None` (no sample, zero weight). [`unoccluded`] tests its shadow ray,
/// [`light_contribution`] weighs it.
#[inline]
pub fn sample_light(scene: &Scene, si: &SurfaceInteraction, u_sel: f32, u_em: Vec2) -> Option<EmitterSample> {
    let (es, _) = scene.sample_emitter_direction(si.p, u_sel, u_em)?;
    (es.pdf > 0.0 && es.weight != Rgb::ZERO).then_some(es)
}

/// The light sample of a camera-path vertex: its two random numbers are drawn at every vertex,
/// so that the stream stays in step whatever the material, and a sample is made only where the
/// material is `smooth` (non-delta).
#[inline(always)]
pub fn draw_light(
    scene: &Scene,
    si: &SurfaceInteraction,
    smooth: bool,
    sampler: &mut Sampler,
) -> Option<EmitterSample> {
    let u_sel = sampler.next_1d();
    let u_em = sampler.next_2d();
    if smooth {
        sample_light(scene, si, u_sel, u_em)
    } else {
        None
    }
}

/// Whether the shadow ray from `si` to the light sample `es` is unoccluded.
#[inline]
pub fn unoccluded(scene: &Scene, si: &SurfaceInteraction, es: &EmitterSample) -> bool {
    let shadow = if es.dist.is_finite() { si.spawn_ray_to(es.p) } else { si.spawn_ray(es.d) };
    !scene.occluded(&shadow)
}

/// What the unoccluded light sample `es` contributes: `throughput` times f·|cos|, the
/// emitter's weight and the MIS weight against the vertex's own sampling; `eval_pdf(d,
/// need_pdf)` gives f·|cos| and that sampling density for the world direction `d` (the density
/// only if `need_pdf`: a delta light's weight is 1 without it).
#[inline]
pub fn light_contribution(es: &EmitterSample, throughput: Rgb, eval_pdf: impl Fn(Vec3, bool) -> (Rgb, f32)) -> Rgb {
    let (f, pdf) = eval_pdf(es.d, !es.is_delta);
    if f == Rgb::ZERO {
        return Rgb::ZERO;
    }
    let mis = if es.is_delta { 1.0 } else { mis_weight(es.pdf, pdf) };
    throughput * f * es.weight * mis
}

/// Mitsuba's Russian roulette: once `depth` ≥ `rr_depth`, the path survives with probability
/// q = min(max(β)·η², 0.95) and β is divided by q. `false` when the path ends (also for a
/// throughput that is zero or not finite).
pub fn russian_roulette(
    settings: &PathSettings,
    depth: i32,
    eta: f32,
    throughput: &mut Rgb,
    sampler: &mut Sampler,
) -> bool {
    let tmax = throughput.max_element();
    if !(tmax > 0.0) || !tmax.is_finite() {
        return false;
    }
    if depth >= settings.rr_depth {
        let q = (tmax * eta * eta).min(0.95);
        if sampler.next_1d() >= q {
            return false;
        }
        *throughput /= q;
    }
    true
}

/// Radiance along a camera ray: the shared path loop with BSDF sampling at every vertex. (Not
/// inlined into the render driver: each integrator's loop stays a function of its own, which
/// keeps `path` as fast as its hand-written loop was.)
#[inline(never)]
pub fn radiance(scene: &Scene, settings: &PathSettings, ray: Ray, sampler: &mut Sampler) -> Rgb {
    trace(scene, settings, &BsdfSampling, &mut (), &mut NoTally, ray, Rgb::ONE, sampler)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_heuristic() {
        assert_eq!(mis_weight(1.0, 0.0), 1.0);
        assert_eq!(mis_weight(0.0, 1.0), 0.0);
        assert!((mis_weight(1.0, 1.0) - 0.5).abs() < 1e-6);
        assert!((mis_weight(2.0, 1.0) - 0.8).abs() < 1e-6);
        assert_eq!(mis_weight(0.0, 0.0), 0.0);
        assert_eq!(mis_weight(f32::INFINITY, 1.0), 0.0);
    }
}
