//! The render-time guided path tracer: `path` (NEE + MIS, power heuristic, Mitsuba's Russian
//! roulette) with every vertex sampled by [`GuidedBsdf`]. The MIS weights of next-event
//! estimation and of emitters hit by chance use the combined density of the guided routine.

use guiding::{product_into, prune, ProductGmm};

use super::train::frame_of;
use super::vertex::{Guide, GuidedBsdf};
use super::{GuideKind, GuidedSettings, GuidingState};
use crate::bsdf::{flags, TransportMode};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::path::{emission, next_event, russian_roulette};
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
    if !settings.guides(bsdf, si.uv, si.wi) {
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
            result += emission(scene, &ray, si.as_ref(), throughput, prev_p, prev_pdf, prev_delta);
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
            result += next_event(scene, &si, throughput, u_sel, u_em, |d| gb.eval_pdf(d));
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

        if !russian_roulette(ps, depth, eta, &mut throughput, sampler) {
            break;
        }
    }
    result
}
