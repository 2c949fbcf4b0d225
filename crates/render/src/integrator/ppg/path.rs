//! The guided path tracer of `ppg`, which also produces the SD-tree's training splats.
//!
//! As in the authors' code, a path remembers its non-delta vertices; every radiance contribution
//! found later on the path (emitters hit, NEE at later vertices) is added to all remembered
//! vertices, and at the end each vertex splats the incident radiance along its sampled direction,
//! (contribution / throughput up to and including that direction), into the tree.

use guiding::sdtree::{FractionLoss, SdRecord, SdTree};

use super::{PpgSettings, SpatialFilter};
use crate::bsdf::{flags, Bsdf, TransportMode};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::guided::vertex::{Guide, GuidedBsdf};
use crate::integrator::trace::{trace, Found, Scatter, ScatterSample, Strategy, Tally};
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

/// `ppg`'s vertices: [`GuidedBsdf`] with the quadtree of the vertex's spatial leaf (none in the
/// first iteration) and the leaf's BSDF fraction when it is learnt.
pub struct TreeGuide<'s> {
    settings: &'s PpgSettings,
    state: &'s TreeState<'s>,
}

/// What a `ppg` vertex tells its [`Splats`]: the spatial leaf (and its size) of the vertex.
#[derive(Clone, Copy)]
pub struct LeafNote {
    leaf: u32,
    leaf_size: [f32; 3],
}

/// A `ppg` vertex.
pub struct TreeVertex<'a> {
    gb: GuidedBsdf<'a>,
    note: LeafNote,
}

impl Strategy for TreeGuide<'_> {
    type Note = LeafNote;
    type Scratch = ();
    type Vertex<'a>
        = TreeVertex<'a>
    where
        Self: 'a;
    type Located<'a>
        = ()
    where
        Self: 'a;

    #[inline(always)]
    fn locate(&self, _si: &SurfaceInteraction, _bsdf: &Bsdf, _depth: i32) {}

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        _index: u32,
        _located: (),
        _scratch: &'a mut (),
    ) -> TreeVertex<'a> {
        let state = self.state;
        let smooth = bsdf.flags() & flags::SMOOTH != 0;
        // The authors guide every BSDF with a non-delta component.
        let (leaf, leaf_size) = if smooth { state.tree.leaf_at(si.p.to_array()) } else { (0, [0.0; 3]) };
        let guide = if smooth && state.built { Guide::Tree { tree: state.tree.sampling(leaf) } } else { Guide::None };
        let learn_fraction = self.settings.fraction_loss != FractionLoss::None;
        let bsdf_fraction =
            if learn_fraction && state.built { state.tree.bsdf_fraction(leaf) } else { self.settings.bsdf_fraction };
        let gb = GuidedBsdf::at(si, bsdf, TransportMode::Radiance, guide, bsdf_fraction);
        TreeVertex { gb, note: LeafNote { leaf, leaf_size } }
    }
}

impl Scatter for TreeVertex<'_> {
    type Note = LeafNote;

    #[inline(always)]
    fn eval_pdf(&self, _si: &SurfaceInteraction, d: Vec3, need_pdf: bool) -> (Rgb, f32) {
        self.gb.eval_pdf_if(d, need_pdf)
    }

    #[inline(always)]
    fn sample(&self, si: &SurfaceInteraction, sampler: &mut Sampler) -> Option<(ScatterSample, LeafNote)> {
        Scatter::sample(&self.gb, si, sampler).map(|(s, ())| (s, self.note))
    }
}

/// The training side of a `ppg` camera path: its non-delta vertices, the radiance found after
/// each, and at the end their splats.
struct Splats<'s, 'o> {
    settings: &'s PpgSettings,
    state: &'s TreeState<'s>,
    vertices: [Vertex; MAX_VERTICES],
    len: usize,
    out: &'o mut Vec<SdRecord>,
}

impl Tally<LeafNote> for Splats<'_, '_> {
    const CAMERA: bool = true;
    const FOUND: bool = true;

    #[inline(always)]
    fn found(&mut self, l: Rgb, _how: Found) {
        if self.state.training {
            for v in &mut self.vertices[..self.len] {
                v.radiance += l;
            }
        }
    }

    #[inline(always)]
    fn scattered(&mut self, si: &SurfaceInteraction, bsdf: &Bsdf, s: &ScatterSample, note: LeafNote, throughput: Rgb) {
        let smooth = bsdf.flags() & flags::SMOOTH != 0;
        if !(self.state.training && !s.delta && smooth && self.len < MAX_VERTICES) {
            return;
        }
        let (bsdf_pdf, dtree_pdf) = if self.settings.fraction_loss != FractionLoss::None {
            let guide_pdf =
                if self.state.built { self.state.tree.sampling(note.leaf).pdf(s.d.to_array()) } else { 0.0 };
            (bsdf.pdf(TransportMode::Radiance, si.uv, si.wi, s.wo), guide_pdf)
        } else {
            (0.0, 0.0)
        };
        self.vertices[self.len] = Vertex {
            p: si.p,
            leaf: note.leaf,
            leaf_size: note.leaf_size,
            d: s.d,
            throughput,
            f: s.weight * s.pdf,
            radiance: Rgb::ZERO,
            wo_pdf: s.pdf,
            bsdf_pdf,
            dtree_pdf,
        };
        self.len += 1;
    }

    #[inline(always)]
    fn finish(&mut self, sampler: &mut Sampler) {
        if self.state.training {
            for v in &self.vertices[..self.len] {
                splat(self.settings, self.state.tree, v, sampler, self.out);
            }
        }
    }
}

/// Radiance along a camera ray; when `state.training`, splats are appended to `splats`.
pub fn radiance(
    scene: &Scene,
    settings: &PpgSettings,
    state: &TreeState,
    ray: Ray,
    sampler: &mut Sampler,
    splats: &mut Vec<SdRecord>,
) -> Rgb {
    let strategy = TreeGuide { settings, state };
    let mut tally = Splats { settings, state, vertices: [Vertex::default(); MAX_VERTICES], len: 0, out: splats };
    trace(scene, &settings.path, &strategy, &mut (), &mut tally, ray, Rgb::ONE, sampler)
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
