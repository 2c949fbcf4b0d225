//! The one path loop every integrator runs: camera paths of `path`, `vorba`, `product`,
//! `guided` and `ppg`, and the photons and importons that train `vorba` and `product`.
//!
//! A path is the same everywhere: intersect, add the emission found (MIS-weighted against
//! emitter sampling at the previous vertex), next-event estimation with MIS, choose the next
//! direction, multiply the throughput, Russian roulette. What differs is what a vertex does,
//! and the loop is generic over it (monomorphised: `path` runs exactly its own loop):
//!
//! * a [`Strategy`] builds the vertex's [`Scatter`] routine: how it samples a direction and
//!   the density of that sampling for the MIS weights (BSDF sampling alone for `path`, one-sample
//!   MIS of the BSDF and a learnt guide for the guided integrators);
//! * a [`Tally`] is told what the path finds and does, to record training data (`ppg`'s splats,
//!   the particles of Vorba's training), and says what kind of path it is: a camera path, with
//!   emission and next-event estimation, or a particle, which deposits at its hits and plays
//!   Russian roulette on its throughput relative to its starting weight.
//!
//! A guided vertex reads a learnt field several megabytes large at a random place, and that
//! read, not its arithmetic, is most of what a guided sample costs more than a plain one. So
//! the loop draws the light sample, lets the strategy find what it will read
//! ([`Strategy::locate`], which starts the fetch), and traces the shadow ray before the
//! vertex's routine is built: the fetch overlaps the shadow ray. (The random numbers are drawn in the same order as before, so the
//! images did not change: bit-identical for every integrator.)

use crate::bsdf::{flags, Bsdf};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::path::{draw_light, emission, light_contribution, russian_roulette, unoccluded, PathSettings};
use crate::math::Vec3;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// A sampled direction with everything the loop needs.
#[derive(Clone, Copy, Debug)]
pub struct ScatterSample {
    /// World direction.
    pub d: Vec3,
    /// Direction in the shading frame.
    pub wo: Vec3,
    /// f·|cos| / pdf.
    pub weight: Rgb,
    /// The density of the routine at `d` (for MIS with emitter sampling); for a delta lobe the
    /// discrete probability of choosing it (unused by MIS).
    pub pdf: f32,
    /// Relative index of refraction of the sampled lobe (1 for reflection).
    pub eta: f32,
    /// Whether a delta lobe was sampled.
    pub delta: bool,
}

/// The sampling routine of one vertex.
pub trait Scatter {
    /// What the routine tells a [`Tally`] about a sample it drew (e.g. `ppg`'s spatial leaf).
    type Note: Copy;

    /// f·|cos| and the density of [`Scatter::sample`] at the world direction `d` (non-delta
    /// part), for the MIS weight of next-event estimation. Without `need_pdf` (a delta light:
    /// the weight is 1) the density may be left out.
    fn eval_pdf(&self, si: &SurfaceInteraction, d: Vec3, need_pdf: bool) -> (Rgb, f32);

    /// Draw the next direction (the routine takes its random numbers from `sampler`), or
    /// `None` to end the path.
    fn sample(&self, si: &SurfaceInteraction, sampler: &mut Sampler) -> Option<(ScatterSample, Self::Note)>;
}

/// Builds the [`Scatter`] routine of each vertex.
pub trait Strategy {
    /// What a vertex's routine tells a [`Tally`] about the samples it draws.
    type Note: Copy;
    /// Scratch memory a routine may write into (one per render tile or training batch, reused
    /// by every path).
    type Scratch;
    /// The routine of a vertex.
    type Vertex<'a>: Scatter<Note = Self::Note>
    where
        Self: 'a;

    /// What [`Strategy::locate`] finds at a vertex for [`Strategy::vertex`] (e.g. the record
    /// of a learnt field).
    type Located<'a>: Copy
    where
        Self: 'a;

    /// Called after the light sample is drawn and before its shadow ray is traced: what the
    /// routine will read, found now so that what it fetches arrives during the shadow ray.
    /// `depth` is the number of scattering events before this vertex (0 where a camera ray hits).
    fn locate<'a>(&'a self, si: &SurfaceInteraction, bsdf: &'a Bsdf, depth: i32) -> Self::Located<'a>;

    /// The routine at `si`, whose material is `bsdf` (index `bsdf_index`), with what
    /// [`Strategy::locate`] found there.
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        bsdf_index: u32,
        located: Self::Located<'a>,
        scratch: &'a mut Self::Scratch,
    ) -> Self::Vertex<'a>;
}

/// What a path reports to, and what kind of path it is (see the module docs).
pub trait Tally<N> {
    /// A camera path (emission and next-event estimation) rather than a particle.
    const CAMERA: bool;

    /// Whether [`Tally::found`] wants to be told (it is not called otherwise).
    const FOUND: bool = false;

    /// A camera path found radiance `l` (already times its throughput and MIS weight), in the
    /// way `how` says. Only called when [`Tally::FOUND`] and `l` is not zero.
    #[inline(always)]
    fn found(&mut self, _l: Rgb, _how: Found) {}

    /// A particle (`CAMERA = false`) reached `si` along `ray` with `throughput`, after `depth`
    /// scattering events; `bsdf` is the material there.
    #[inline(always)]
    fn hit(&mut self, _si: &SurfaceInteraction, _ray: &Ray, _bsdf: &Bsdf, _throughput: Rgb, _depth: i32) {}

    /// The vertex at `si` (material `bsdf`) sampled `s` (with the routine's `note`);
    /// `throughput` already includes its weight.
    #[inline(always)]
    fn scattered(&mut self, _si: &SurfaceInteraction, _bsdf: &Bsdf, _s: &ScatterSample, _note: N, _throughput: Rgb) {}

    /// Russian roulette after `depth` scattering events: `false` ends the path. Camera paths use
    /// Mitsuba's rule ([`russian_roulette`]).
    #[inline(always)]
    fn roulette(
        &mut self,
        settings: &PathSettings,
        depth: i32,
        eta: f32,
        throughput: &mut Rgb,
        sampler: &mut Sampler,
    ) -> bool {
        russian_roulette(settings, depth, eta, throughput, sampler)
    }

    /// The path ended.
    #[inline(always)]
    fn finish(&mut self, _sampler: &mut Sampler) {}
}

/// How a camera path found radiance (see [`Tally::found`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Found {
    /// An emitter hit by the last sampled direction.
    Hit,
    /// The environment, reached by the last sampled direction.
    Environment,
    /// Next-event estimation at the current vertex.
    NextEvent,
}

/// A camera path that records nothing (`path` and the frozen guided integrators).
pub struct NoTally;

impl<N> Tally<N> for NoTally {
    const CAMERA: bool = true;
}

/// Trace one path from `ray` with `throughput`: the radiance it finds (camera paths; zero for
/// particles). `settings` gives its depth limits, Russian roulette depth and whether directly
/// visible emitters count.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // each is a distinct role; a struct of them would only rename them
pub fn trace<S: Strategy, T: Tally<S::Note>>(
    scene: &Scene,
    settings: &PathSettings,
    strategy: &S,
    scratch: &mut S::Scratch,
    tally: &mut T,
    mut ray: Ray,
    mut throughput: Rgb,
    sampler: &mut Sampler,
) -> Rgb {
    let mut result = Rgb::ZERO;
    if settings.max_depth == 0 {
        return result;
    }
    let camera = T::CAMERA;
    let mut eta = 1.0f32;
    let mut depth: i32 = 0;
    // The previous vertex and how its direction was sampled (for MIS on emitter hits).
    let mut prev_p = ray.o;
    let mut prev_pdf = 1.0f32;
    let mut prev_delta = true;

    loop {
        let si = scene.intersect(&ray);
        if camera && !(settings.hide_emitters && depth == 0) {
            let l = emission(scene, &ray, si.as_ref(), throughput, prev_p, prev_pdf, prev_delta);
            result += l;
            if T::FOUND && l != Rgb::ZERO {
                tally.found(l, if si.is_some() { Found::Hit } else { Found::Environment });
            }
        }
        let Some(si) = si else { break };
        if camera && settings.max_depth >= 0 && depth + 1 >= settings.max_depth {
            break;
        }
        let bsdf_index = scene.shapes[si.shape as usize].bsdf;
        let bsdf = &scene.bsdfs[bsdf_index as usize];
        let smooth = bsdf.flags() & flags::SMOOTH != 0;
        if !camera {
            tally.hit(&si, &ray, bsdf, throughput, depth);
        }
        // Next-event estimation, MIS against the vertex's own sampling: the light sample and its
        // shadow ray first, while what the vertex reads is fetched.
        let light = if camera { draw_light(scene, &si, smooth, sampler) } else { None };
        let located = strategy.locate(&si, bsdf, depth);
        let light = light.filter(|es| unoccluded(scene, &si, es));
        let vertex = strategy.vertex(&si, bsdf, bsdf_index, located, scratch);
        if let Some(es) = light {
            let l = light_contribution(&es, throughput, |d, need_pdf| vertex.eval_pdf(&si, d, need_pdf));
            result += l;
            if T::FOUND && l != Rgb::ZERO {
                tally.found(l, Found::NextEvent);
            }
        }

        let Some((s, note)) = vertex.sample(&si, sampler) else { break };
        throughput *= s.weight;
        eta *= s.eta;
        tally.scattered(&si, bsdf, &s, note, throughput);
        ray = si.spawn_ray(s.d);
        prev_p = si.p;
        prev_pdf = s.pdf;
        prev_delta = s.delta;
        depth += 1;

        // A particle's vertex at depth d ends segment d + 1: bounded by max_depth.
        if !camera && settings.max_depth >= 0 && depth >= settings.max_depth {
            break;
        }
        if !tally.roulette(settings, depth, eta, &mut throughput, sampler) {
            break;
        }
    }
    tally.finish(sampler);
    result
}

/// `path`'s vertex: BSDF sampling alone.
pub struct BsdfSampling;

/// [`BsdfSampling`] at one vertex.
pub struct BsdfVertex<'a> {
    bsdf: &'a Bsdf,
}

impl Strategy for BsdfSampling {
    type Note = ();
    type Scratch = ();
    type Vertex<'a> = BsdfVertex<'a>;
    type Located<'a> = ();

    #[inline(always)]
    fn locate(&self, _si: &SurfaceInteraction, _bsdf: &Bsdf, _depth: i32) {}

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        _si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        _index: u32,
        _located: (),
        _scratch: &'a mut (),
    ) -> BsdfVertex<'a> {
        BsdfVertex { bsdf }
    }
}

impl Scatter for BsdfVertex<'_> {
    type Note = ();

    #[inline(always)]
    fn eval_pdf(&self, si: &SurfaceInteraction, d: Vec3, _need_pdf: bool) -> (Rgb, f32) {
        self.bsdf.eval_pdf(crate::bsdf::TransportMode::Radiance, si.uv, si.wi, si.to_local(d))
    }

    #[inline(always)]
    fn sample(&self, si: &SurfaceInteraction, sampler: &mut Sampler) -> Option<(ScatterSample, ())> {
        let u1 = sampler.next_1d();
        let u2 = sampler.next_2d();
        let bs = self.bsdf.sample(crate::bsdf::TransportMode::Radiance, si.uv, si.wi, u1, u2)?;
        let s = ScatterSample {
            d: si.to_world(bs.wo),
            wo: bs.wo,
            weight: bs.weight,
            pdf: bs.pdf,
            eta: bs.eta,
            delta: bs.lobe & flags::DELTA != 0,
        };
        Some((s, ()))
    }
}
