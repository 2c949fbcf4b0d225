//! The guided path tracer of `ppg`, which also produces the SD-tree's training splats.
//!
//! As in the authors' code, a path remembers its non-delta vertices; every radiance contribution
//! found later on the path (emitters hit, NEE at later vertices) is added to all remembered
//! vertices, and at the end each vertex splats the incident radiance along its sampled direction,
//! (contribution / throughput up to and including that direction), into the tree.

use guiding::sdtree::{FractionLoss, SdRecord, SdTree};

use super::{PpgSettings, SpatialFilter};
use crate::bsdf::{flags, TransportMode};
use crate::geometry::Ray;
use crate::integrator::guided::vertex::{Guide, GuidedBsdf};
use crate::integrator::path::{emission, next_event, russian_roulette};
use crate::math::Vec3;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// Most vertices a path remembers for splatting (the authors' `MAX_NUM_VERTICES`).
const MAX_VERTICES: usize = 32;

/// Throughputs below this (times the sampling density) give no splat, as in the authors' code:
/// dividing by them would only add noise.
const MIN_THROUGHPUT: f32 = 1e-4;

/// What the tree contributes to one path.
pub struct TreeState<'a> {
    /// The SD-tree (sampling trees from the previous iteration).
    pub tree: &'a SdTree,
    /// Whether the sampling trees exist (false in the first iteration: BSDF sampling only).
    pub built: bool,
    /// Whether this path's vertices splat (false in the final iteration).
    pub training: bool,
}

#[derive(Clone, Copy, Default)]
struct Vertex {
    p: Vec3,
    leaf: u32,
    leaf_size: [f32; 3],
    d: Vec3,
    /// Path throughput up to and including the sampled direction's weight.
    throughput: Rgb,
    /// f·|cos| of the sampled direction.
    f: Rgb,
    /// Radiance found after this vertex, times the path throughput.
    radiance: Rgb,
    wo_pdf: f32,
    bsdf_pdf: f32,
    dtree_pdf: f32,
}

/// Radiance along a camera ray; when `state.training`, splats are appended to `splats`.
pub fn radiance(
    scene: &Scene,
    settings: &PpgSettings,
    state: &TreeState,
    mut ray: Ray,
    sampler: &mut Sampler,
    splats: &mut Vec<SdRecord>,
) -> Rgb {
    let ps = &settings.path;
    let mut result = Rgb::ZERO;
    if ps.max_depth == 0 {
        return result;
    }
    let mut vertices = [Vertex::default(); MAX_VERTICES];
    let mut n_vertices = 0usize;
    let found = |l: Rgb, result: &mut Rgb, vertices: &mut [Vertex], n: usize| {
        *result += l;
        if state.training {
            for v in &mut vertices[..n] {
                v.radiance += l;
            }
        }
    };
    let mut throughput = Rgb::ONE;
    let mut eta = 1.0f32;
    let mut depth: i32 = 0;
    let mut prev_p = ray.o;
    let mut prev_pdf = 1.0f32;
    let mut prev_delta = true;
    let mode = TransportMode::Radiance;
    let learn_fraction = settings.fraction_loss != FractionLoss::None;

    loop {
        let si = scene.intersect(&ray);
        if !(ps.hide_emitters && depth == 0) {
            let l = emission(scene, &ray, si.as_ref(), throughput, prev_p, prev_pdf, prev_delta);
            if l != Rgb::ZERO {
                found(l, &mut result, &mut vertices, n_vertices);
            }
        }
        let Some(si) = si else { break };
        if ps.max_depth >= 0 && depth + 1 >= ps.max_depth {
            break;
        }
        let bsdf = &scene.bsdfs[scene.shapes[si.shape as usize].bsdf as usize];
        let smooth = bsdf.flags() & flags::SMOOTH != 0;
        // The authors guide every BSDF with a non-delta component.
        let (leaf, leaf_size) = if smooth { state.tree.leaf_at(si.p.to_array()) } else { (0, [0.0; 3]) };
        let guide = if smooth && state.built { Guide::Tree { tree: state.tree.sampling(leaf) } } else { Guide::None };
        let bsdf_fraction =
            if learn_fraction && state.built { state.tree.bsdf_fraction(leaf) } else { settings.bsdf_fraction };
        let gb = GuidedBsdf { bsdf, mode, uv: si.uv, shading: si.sh, wi: si.wi, guide, bsdf_fraction };

        let u_sel = sampler.next_1d();
        let u_em = sampler.next_2d();
        if smooth {
            let l = next_event(scene, &si, throughput, u_sel, u_em, |d| gb.eval_pdf(d));
            if l != Rgb::ZERO {
                found(l, &mut result, &mut vertices, n_vertices);
            }
        }

        let u_strategy = sampler.next_1d();
        let u1 = sampler.next_1d();
        let u2 = sampler.next_2d();
        let Some(s) = gb.sample(u_strategy, u1, u2) else { break };
        throughput *= s.weight;
        eta *= s.eta;
        if state.training && !s.delta && smooth && n_vertices < MAX_VERTICES {
            let (bsdf_pdf, dtree_pdf) =
                if learn_fraction { (bsdf.pdf(mode, si.uv, si.wi, s.wo), gb.guide.pdf(s.d)) } else { (0.0, 0.0) };
            vertices[n_vertices] = Vertex {
                p: si.p,
                leaf,
                leaf_size,
                d: s.d,
                throughput,
                f: s.weight * s.pdf,
                radiance: Rgb::ZERO,
                wo_pdf: s.pdf,
                bsdf_pdf,
                dtree_pdf,
            };
            n_vertices += 1;
        }
        ray = si.spawn_ray(s.d);
        prev_p = si.p;
        prev_pdf = s.pdf;
        prev_delta = s.delta;
        depth += 1;

        if !russian_roulette(ps, depth, eta, &mut throughput, sampler) {
            break;
        }
    }
    if state.training {
        for v in &vertices[..n_vertices] {
            splat(settings, state.tree, v, sampler, splats);
        }
    }
    result
}

/// The splats of one vertex (nothing for an invalid contribution).
fn splat(settings: &PpgSettings, tree: &SdTree, v: &Vertex, sampler: &mut Sampler, out: &mut Vec<SdRecord>) {
    if !(v.wo_pdf > 0.0) || !v.radiance.is_finite() || !v.f.is_finite() {
        return;
    }
    let local = |r: f32, t: f32| if t * v.wo_pdf > MIN_THROUGHPUT { r / t } else { 0.0 };
    let incident = Rgb::new(
        local(v.radiance.x, v.throughput.x),
        local(v.radiance.y, v.throughput.y),
        local(v.radiance.z, v.throughput.z),
    );
    let radiance = (incident.x + incident.y + incident.z) / 3.0;
    let product = incident * v.f;
    let record = SdRecord {
        leaf: v.leaf,
        d: v.d.to_array(),
        radiance,
        wo_pdf: v.wo_pdf,
        bsdf_pdf: v.bsdf_pdf,
        dtree_pdf: v.dtree_pdf,
        product: (product.x + product.y + product.z) / 3.0,
        weight: 1.0,
    };
    match settings.spatial_filter {
        SpatialFilter::Nearest => out.push(record),
        SpatialFilter::Stochastic => {
            let u = [sampler.next_1d(), sampler.next_1d(), sampler.next_1d()];
            let p = v.p.to_array();
            let jittered: [f32; 3] = std::array::from_fn(|i| p[i] + v.leaf_size[i] * (u[i] - 0.5));
            let (leaf, _) = tree.leaf_at(jittered);
            out.push(SdRecord { leaf, ..record });
        }
        SpatialFilter::Box => {
            tree.splat_box(v.p.to_array(), v.leaf_size, |leaf, w| out.push(SdRecord { leaf, weight: w, ..record }));
        }
    }
}
