//! The render-time guided path tracer: `path` (NEE + MIS, power heuristic, Mitsuba's Russian
//! roulette) with every vertex sampled by [`GuidedBsdf`]. The MIS weights of next-event
//! estimation and of emitters hit by chance use the combined density of the guided routine.

use guiding::{product_into, prune, ProductGmm};

use super::lobes::specular_roughness;
use super::train::frame_of;
use super::vertex::{Guide, GuidedBsdf};
use super::{GuideKind, GuidedSettings, GuidingState};
use crate::bsdf::{flags, TransportMode};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::path::mis_weight;
use crate::math::Vec3;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// Product components lighter than this fraction of the heaviest are dropped: the pruned
/// mixture is sampled and evaluated exactly (unbiased), and costs a fraction of the full one.
const PRUNE_WEIGHT: f32 = 1e-3;

/// Products of at most this many components are not pruned (pruning costs more than it saves).
const PRUNE_ABOVE: usize = 16;

/// The guide of a camera-path vertex: none for delta or near-delta lobes and where the frozen
/// radiance field has no valid record. A product is written into `buffer`.
pub fn vertex_guide<'a>(
    scene: &Scene,
    settings: &GuidedSettings,
    state: &'a GuidingState,
    si: &SurfaceInteraction,
    buffer: &'a mut ProductGmm,
) -> Guide<'a> {
    let bsdf_index = scene.shapes[si.shape as usize].bsdf;
    let bsdf = &scene.bsdfs[bsdf_index as usize];
    if bsdf.flags() & flags::SMOOTH == 0 || specular_roughness(bsdf, si.uv, si.wi) < settings.near_delta_roughness {
        return Guide::None;
    }
    let n = (if si.wi.z >= 0.0 { si.sh.n } else { -si.sh.n }).to_array();
    let p = si.p.to_array();
    if let Some(field) = &state.learnt {
        let Some(r) = field.lookup(p, n) else { return Guide::None };
        return Guide::Radiance { frame: frame_of(&r.frame), mixture: r.mixture };
    }
    let Some(field) = &state.reduced else { return Guide::None };
    let Some(r) = field.lookup(p, n) else { return Guide::None };
    let frame = frame_of(&r.frame);
    if settings.kind == GuideKind::Product && state.lobes.has_table(bsdf_index) {
        if let Some(lobe) = state.lobes.lobe(bsdf_index, &si.sh, si.wi, &frame) {
            if product_into(r.mixture, &lobe, buffer).is_some_and(|m| m.is_finite()) && !buffer.is_empty() {
                if buffer.len() > PRUNE_ABOVE {
                    prune(buffer, PRUNE_WEIGHT);
                }
                return Guide::Product { frame, mixture: buffer };
            }
        }
    }
    // Diffuse lobes (f constant: the product is the radiance mixture) and failed products.
    Guide::Reduced { frame, mixture: r.mixture }
}

/// Radiance along a camera ray.
pub fn radiance(
    scene: &Scene,
    settings: &GuidedSettings,
    state: &GuidingState,
    mut ray: Ray,
    sampler: &mut Sampler,
) -> Rgb {
    let ps = &settings.path;
    let mut result = Rgb::ZERO;
    if ps.max_depth == 0 {
        return result;
    }
    let mut throughput = Rgb::ONE;
    let mut eta = 1.0f32;
    let mut depth: i32 = 0;
    let mut prev_p = ray.o;
    let mut prev_pdf = 1.0f32;
    let mut prev_delta = true;
    let mode = TransportMode::Radiance;
    let mut buffer = ProductGmm::new();

    loop {
        let si = scene.intersect(&ray);
        if !(ps.hide_emitters && depth == 0) {
            match &si {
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
        }
        let Some(si) = si else { break };
        if ps.max_depth >= 0 && depth + 1 >= ps.max_depth {
            break;
        }
        let bsdf = &scene.bsdfs[scene.shapes[si.shape as usize].bsdf as usize];
        let gb = GuidedBsdf {
            bsdf,
            mode,
            uv: si.uv,
            shading: si.sh,
            wi: si.wi,
            guide: vertex_guide(scene, settings, state, &si, &mut buffer),
            bsdf_fraction: settings.bsdf_fraction,
        };

        // Next-event estimation, MIS against the guided routine's density.
        let u_sel = sampler.next_1d();
        let u_em = sampler.next_2d();
        if bsdf.flags() & flags::SMOOTH != 0 {
            if let Some((es, _)) = scene.sample_emitter_direction(si.p, u_sel, u_em) {
                if es.pdf > 0.0 && es.weight != Rgb::ZERO {
                    let shadow = if es.dist.is_finite() { si.spawn_ray_to(es.p) } else { si.spawn_ray(es.d) };
                    if !scene.occluded(&shadow) {
                        let (f, pdf) = gb.eval_pdf(es.d);
                        if f != Rgb::ZERO {
                            let mis = if es.is_delta { 1.0 } else { mis_weight(es.pdf, pdf) };
                            result += throughput * f * es.weight * mis;
                        }
                    }
                }
            }
        }

        // Guided direction sampling.
        let u_strategy = sampler.next_1d();
        let u1 = sampler.next_1d();
        let u2 = sampler.next_2d();
        let Some(s) = gb.sample(u_strategy, u1, u2) else { break };
        throughput *= s.weight;
        eta *= s.eta;
        ray = si.spawn_ray(s.d);
        prev_p = si.p;
        prev_pdf = s.pdf;
        prev_delta = s.delta;
        depth += 1;

        let tmax = throughput.max_element();
        if !(tmax > 0.0) || !tmax.is_finite() {
            break;
        }
        if depth >= ps.rr_depth {
            let q = (tmax * eta * eta).min(0.95);
            if sampler.next_1d() >= q {
                break;
            }
            throughput /= q;
        }
    }
    result
}
