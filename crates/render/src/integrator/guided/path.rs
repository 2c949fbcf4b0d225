//! The render-time guided path tracer: the shared path loop ([`trace`]: NEE + MIS, power
//! heuristic, Mitsuba's Russian roulette) with every vertex sampled by [`GuidedBsdf`]. The MIS
//! weights of next-event estimation and of emitters hit by chance use the combined density of
//! the guided routine.

use guiding::ProductTerms;

use super::train::frame_of;
use super::vertex::{Guide, GuidedBsdf};
use super::{GuidedSettings, GuidingState};
use crate::bsdf::{Bsdf, TransportMode};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::trace::{trace, NoTally, Strategy};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// The guide of a camera-path vertex: none for delta or near-delta lobes and where the frozen
/// radiance field has no valid record. A product's lobe and terms are written into `scratch`.
#[inline]
pub fn vertex_guide<'a>(
    settings: &GuidedSettings,
    state: &'a GuidingState,
    si: &SurfaceInteraction,
    bsdf: &crate::bsdf::Bsdf,
    bsdf_index: u32,
    scratch: &'a mut ProductTerms,
) -> Guide<'a> {
    vertex_guide_of_record(settings, state, si, bsdf, bsdf_index, scratch).0
}

/// [`vertex_guide`] and the index of the record it comes from.
#[inline(always)]
pub fn vertex_guide_of_record<'a>(
    settings: &GuidedSettings,
    state: &'a GuidingState,
    si: &SurfaceInteraction,
    bsdf: &crate::bsdf::Bsdf,
    bsdf_index: u32,
    scratch: &'a mut ProductTerms,
) -> (Guide<'a>, Option<u32>) {
    if !settings.guides(bsdf, si.uv, si.wi) {
        return (Guide::None, None);
    }
    let n = si.side_normal().to_array();
    let p = si.p.to_array();
    if let Some(field) = &state.learnt {
        let Some(r) = field.lookup(p, n) else { return (Guide::None, None) };
        return (Guide::Learnt { frame: frame_of(&r.frame), mixture: r.mixture }, Some(r.index));
    }
    let Some(field) = &state.reduced else { return (Guide::None, None) };
    let Some(r) = field.lookup(p, n) else { return (Guide::None, None) };
    let frame = frame_of(&r.frame);
    if settings.kind.uses_lobes() {
        if let Some((lobe, rotation)) = state.lobes.lobe_at(bsdf_index, si.uv, &si.sh, si.wi, &frame) {
            if scratch.compute(r.mixture, lobe, rotation) {
                return (Guide::Product { frame, radiance: r.mixture, lobe, terms: scratch }, Some(r.index));
            }
        }
    }
    // Diffuse lobes (f constant: the product is the radiance mixture) and factors that do not
    // overlap.
    (Guide::Reduced { frame, mixture: r.mixture }, Some(r.index))
}

/// The guided integrators' vertices at render time: [`GuidedBsdf`] with the frozen field's guide.
pub struct FrozenGuide<'s> {
    /// The integrator's settings.
    pub settings: &'s GuidedSettings,
    /// The frozen field and lobe tables.
    pub state: &'s GuidingState,
}

impl Strategy for FrozenGuide<'_> {
    type Note = ();
    type Scratch = ProductTerms;
    type Vertex<'a>
        = GuidedBsdf<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        bsdf_index: u32,
        scratch: &'a mut ProductTerms,
    ) -> GuidedBsdf<'a> {
        let guide = vertex_guide(self.settings, self.state, si, bsdf, bsdf_index, scratch);
        GuidedBsdf::at(si, bsdf, TransportMode::Radiance, guide, self.settings.bsdf_fraction)
    }
}

/// Radiance along a camera ray; `scratch` holds the products of its vertices.
#[inline(never)]
pub fn radiance(
    scene: &Scene,
    settings: &GuidedSettings,
    state: &GuidingState,
    ray: Ray,
    sampler: &mut Sampler,
    scratch: &mut ProductTerms,
) -> Rgb {
    let strategy = FrozenGuide { settings, state };
    trace(scene, &settings.path, &strategy, scratch, &mut NoTally, ray, Rgb::ONE, sampler)
}
