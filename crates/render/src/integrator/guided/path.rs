//! The render-time guided path tracer: the shared path loop ([`trace`]: NEE + MIS, power
//! heuristic, Mitsuba's Russian roulette) with every vertex sampled by [`GuidedBsdf`]. The MIS
//! weights of next-event estimation and of emitters hit by chance use the combined density of
//! the guided routine.

use guiding::{FrozenRecord, ProductTerms};

use super::train::frame_of;
use super::vertex::{Guide, GuidedBsdf};
use super::{GuidedSettings, GuidingState, REDUCED_CAPACITY};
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
    guide_at(settings, state, si, bsdf_index, locate(settings, state, si, bsdf), scratch).0
}

/// The record a vertex reads (see [`locate`]).
#[derive(Clone, Copy, Debug)]
pub enum Located<'a> {
    /// Not guided: a delta, near-delta or transmissive material, or no valid record.
    None,
    /// A record of `vorba`'s field.
    Learnt(FrozenRecord<'a, { guiding::MAX_COMPONENTS }>),
    /// A record of the reduced field (`product`, `guided`).
    Reduced(FrozenRecord<'a, REDUCED_CAPACITY>),
}

/// The record of the frozen field a camera-path vertex at `si` (material `bsdf`) is guided by:
/// none for materials that are not guided and where the field has no valid record. The lookup
/// only starts fetching the record's mixture; [`guide_at`] reads it.
#[inline(always)]
pub fn locate<'a>(
    settings: &GuidedSettings,
    state: &'a GuidingState,
    si: &SurfaceInteraction,
    bsdf: &crate::bsdf::Bsdf,
) -> Located<'a> {
    if !settings.guides(bsdf, si.uv, si.wi) {
        return Located::None;
    }
    let (p, n) = (si.p.to_array(), si.side_normal().to_array());
    if let Some(field) = &state.learnt {
        return field.lookup(p, n).map_or(Located::None, Located::Learnt);
    }
    let Some(field) = &state.reduced else { return Located::None };
    field.lookup(p, n).map_or(Located::None, Located::Reduced)
}

/// The guide of a vertex at `si` from the record [`locate`] found, and that record's index. A
/// product's lobe and terms are written into `scratch`.
#[inline(always)]
pub fn guide_at<'a>(
    settings: &GuidedSettings,
    state: &'a GuidingState,
    si: &SurfaceInteraction,
    bsdf_index: u32,
    located: Located<'a>,
    scratch: &'a mut ProductTerms,
) -> (Guide<'a>, Option<u32>) {
    let r = match located {
        Located::None => return (Guide::None, None),
        Located::Learnt(r) => return (Guide::Learnt { frame: frame_of(&r.frame), mixture: r.mixture }, Some(r.index)),
        Located::Reduced(r) => r,
    };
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
    type Located<'a>
        = Located<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn locate<'a>(&'a self, si: &SurfaceInteraction, bsdf: &'a Bsdf, depth: i32) -> Located<'a> {
        if !self.settings.guides_depth(depth) {
            return Located::None;
        }
        locate(self.settings, self.state, si, bsdf)
    }

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        bsdf_index: u32,
        located: Located<'a>,
        scratch: &'a mut ProductTerms,
    ) -> GuidedBsdf<'a> {
        let guide = guide_at(self.settings, self.state, si, bsdf_index, located, scratch).0;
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
