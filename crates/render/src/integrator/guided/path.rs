//! The render-time guided path tracer: the shared path loop ([`trace`]: NEE + MIS, power
//! heuristic, Mitsuba's Russian roulette) with every vertex sampled by [`GuidedBsdf`]. The MIS
//! weights of next-event estimation and of emitters hit by chance use the combined density of
//! the guided routine.

use guiding::{product_into, prune, ProductGmm};

use super::train::frame_of;
use super::vertex::{Guide, GuidedBsdf};
use super::{GuideKind, GuidedSettings, GuidingState};
use crate::bsdf::{Bsdf, TransportMode};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::trace::{trace, NoTally, Strategy};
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

/// The guided integrators' vertices at render time: [`GuidedBsdf`] with the frozen field's guide.
pub struct FrozenGuide<'s> {
    /// The scene.
    pub scene: &'s Scene,
    /// The integrator's settings.
    pub settings: &'s GuidedSettings,
    /// The frozen field and lobe tables.
    pub state: &'s GuidingState,
}

impl Strategy for FrozenGuide<'_> {
    type Note = ();
    type Scratch = ProductGmm;
    type Vertex<'a>
        = GuidedBsdf<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        _bsdf_index: u32,
        scratch: &'a mut ProductGmm,
    ) -> GuidedBsdf<'a> {
        GuidedBsdf {
            bsdf,
            mode: TransportMode::Radiance,
            uv: si.uv,
            shading: si.sh,
            wi: si.wi,
            guide: vertex_guide(self.scene, self.settings, self.state, si, scratch),
            bsdf_fraction: self.settings.bsdf_fraction,
        }
    }
}

/// Radiance along a camera ray; `scratch` holds the products of its vertices.
#[inline]
pub fn radiance(
    scene: &Scene,
    settings: &GuidedSettings,
    state: &GuidingState,
    ray: Ray,
    sampler: &mut Sampler,
    scratch: &mut ProductGmm,
) -> Rgb {
    let strategy = FrozenGuide { scene, settings, state };
    trace(scene, &settings.path, &strategy, scratch, &mut NoTally, ray, Rgb::ONE, sampler)
}
