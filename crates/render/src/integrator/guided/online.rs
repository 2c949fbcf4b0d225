//! `guided`: pathguide's own product guider, which learns from the camera paths it renders.
//!
//! The vertex is `product`'s (the reduced radiance mixture of the record times the material's
//! lobe mixture, Herholz et al. 2016, one-sample MIS with BSDF sampling), the field is the same
//! Vorba et al. 2014 cache with weighted stepwise EM, but its training data are the rendered
//! paths themselves (as Open PGL and Ruppert et al. 2020 do), and no sample is thrown away.
//!
//! # Training samples
//!
//! A camera path remembers its guidable vertices (non-delta, not transmissive, see
//! [`GuidedSettings::guides`]). Every radiance contribution found later on the path (emitters
//! hit, MIS-weighted; next-event estimation at later vertices, MIS-weighted; the environment) is
//! added to every remembered vertex, and when the path ends each vertex gives the field one
//! sample: its position, its shading normal on the side of the path, the direction it sampled,
//! and the weight L·|cos θ| / p, where L is the incident radiance estimate along the direction
//! (the contributions found after the vertex divided by the path throughput up to and including
//! that direction), θ the angle to the normal and p the density the direction was sampled with.
//! Photon flux arriving at a surface is distributed as L·|cos θ| too, so the radiance mixtures
//! learn the same quantity as in `vorba` and `product`: **the radiance mixtures carry the
//! cosine**, and the lobe mixtures fit f alone (see [`super::lobes`]). A miss at an environment
//! map enters like any other contribution; its sample has an unknown (infinite) distance, which
//! leaves the KL validity criterion out of that record's radius.
//!
//! The light a vertex's own sampled direction finds directly is its direct light, which
//! next-event estimation samples: the light of emitters hit that way is left out of the vertex's
//! sample (`guide_direct` = false, as in `vorba`), but the environment's is kept
//! (`guide_environment` = true): NEE samples the whole environment, and in an interior lit
//! through windows most of its samples are occluded, so the guide must learn where the windows
//! are. Measured at 128 spp (trimmed relMSE, reference noise removed; relMSE = mean over pixels
//! and channels of (I−R)²/(R²+0.01)): recording all direct light gave 4.07e-3 on cbox-glossy
//! (area light) against 3.61e-3 without it, and 4.41e-2 on living-room (environment through
//! windows) against 6.29e-2 without it.
//!
//! A vertex that has no record queues one at its position; records are created at the end of
//! the next pass from the previous pass's samples, as in the field's photon training.
//!
//! # Spatial resolution
//!
//! A record's radius follows the density of the samples around it: Vorba's rule bounds it by
//! the radius of its `knn` nearest samples (and by the KL criterion and its neighbours; `guided`
//! takes 1000 samples where Vorba's photon maps took 250, and a radius unit of 4 % of the
//! scene's diagonal instead of 2 %: fewer records, each fitted from more samples, and a smaller
//! field, measured in the parameter table of [`super`]). Camera
//! paths put their samples where the camera looks, so records are small there and large where
//! few paths go; `guided` lets them shrink to 1/100 of the radius unit instead of Vorba's 1/10
//! (`min_record_radius`), so the scene's bounds (a large floor) no longer set the smallest
//! record. Parallax compensation of the fit (`parallax`, after Ruppert et al. 2020: a sample
//! whose source point is known is fitted by the direction from the record's centre to that
//! point) is available but off: it gave no lower error and costs learning time. Measurements
//! are in the parameter table of [`super`].
//!
//! # Schedule and combination
//!
//! The render runs in iterations of doubling sample counts (1, 2, 4, … spp, the last taking
//! the rest, as `ppg`'s schedule). Within an iteration the guide is frozen; the iteration's
//! first samples (2¹⁸ camera paths, at least one sample per pixel) train the field, which then
//! ends one training pass (one stepwise-EM step of every record), and is frozen again for the
//! next iteration; the rest of the iteration renders without recording. The last iteration does not
//! train. With a time budget, the iteration after the current one is the last when it could not
//! finish within the budget, or when learning (the field's pass ends and freezing, not the
//! rendering of the training iterations, whose samples are kept) has taken
//! `max_training_fraction` of the budget. With `photons` > 0, `passes` photon/importon
//! passes of Vorba's training seed the field first.
//!
//! Every iteration's image is kept. The result is `Σ wᵢ Iᵢ / Σ wᵢ` with inverse-variance weights
//! `wᵢ = 1 / vᵢ`, vᵢ the mean over pixels of the luminance variance of iteration i's pixel
//! estimates (each pixel's variance clamped at 10⁴ per sample, the ppg authors' guard against
//! fireflies); an iteration of one sample per pixel cannot estimate its variance and is left out
//! (one sample per pixel of the total). `combine=last` keeps only the last iteration (ppg's
//! rule). Each Iᵢ is unbiased
//! given the guide it was rendered with, and for fixed weights summing to one so is the
//! combination. The weights are estimated from the same images, which couples each pixel to
//! the weights by a term of order 1/(number of pixels) (one pixel's share of vᵢ, clamped): the
//! bias this can cause is far below the noise, and the reference-image tests (mean within 3
//! standard errors, block z-test, convergence as 1/spp) check that it stays undetectable.
//!
//! # How deep to guide (`guide_depth=auto`, the default)
//!
//! A guided vertex costs about the same at any depth, but what guiding it gains depends on the
//! scene and mostly falls with depth: on veach-mis, rings and caustic-glass the guide adds
//! little to the BSDF's own sampling beyond the first vertex, if anything; on cbox-glossy and
//! lamp-room every bounce up to the third adds. With a time budget `guided` chooses per render
//! how many bounces to guide, none included ([`super::depth`]). The training passes guide every
//! depth and measure, per depth, the second moment guiding removes. After the first guided
//! iteration with passes that record no training samples comes an unguided probe (2 to 4 spp;
//! it splits by the roulette's cache but does not teach it, nor stand in for the roulette's own
//! probe), whose time per sample against the guided iteration's gives the cost of a guided
//! vertex. After every later training iteration, the passes that record no samples guide the
//! depths below the K of largest gain / cost (K = 0, 1, 2, 3 or every depth). When two choices in
//! a row found no depth worth guiding and the best gain / cost of guiding grew by less than 10 %
//! between them, training stops: the rest of the budget renders unguided. The choices depend only
//! on earlier samples, so each iteration stays unbiased (tested on veach-mis, where it stops
//! guiding, and cbox-glossy, where it guides). Without a time budget, or with a loaded field,
//! every vertex is guided and the image is reproducible bit for bit. Measured with `pathguide
//! bench scenes/{cbox,cbox-glossy,living-room,lamp-room,veach-mis,caustic-glass,rings}/scene.xml
//! --integrators guided --time 60 --threads 2 [--opt guide_depth=-1]` (one run each, equal-time
//! speed-up over `path`, trimmed relMSE with the reference noise removed; every vertex in
//! brackets): cbox 0.96× (0.79×, chose K = 2), cbox-glossy 1.12× (1.19×), living-room 1.67×
//! (1.78×), lamp-room 2.84× (2.85×; these three chose every depth), veach-mis 0.95× (0.75×),
//! caustic-glass 0.90× (0.71×), rings 1.01× (0.78×; these three chose none); geometric mean 1.24
//! against 1.10 (docs/RESULTS.md, "Choosing the guide depth per render"). Where every depth was
//! kept, the differences are run-to-run noise and the roulette's own choice.
//!
//! # Falling back where guiding does not pay (`fallback`, off by default)
//!
//! A guided sample costs more than an unguided one (the record lookup, the product, two
//! densities), so guiding pays only where its per-sample gain exceeds its cost ratio. With a
//! time budget and `fallback` = true, `guided` measures both at equal time and renders on
//! unguided (BSDF sampling alone, `path`'s estimator) where guiding loses. An iteration's
//! efficiency is 1 / (v × t): v the mean over pixels and channels of its per-sample variance
//! relative to the other iterations' image R, Var·spp / (R² − Var(R) + 0.01) (relMSE's
//! normalisation, with R²'s own noise removed and the largest 0.1 % of values dropped as the
//! trimmed relMSE drops them), and t the seconds per sample per pixel of its passes that
//! recorded no training samples. The first guided iteration that has such passes is followed
//! by an unguided probe of as many samples per pixel (2 to 4); after every later training
//! iteration, guiding stops where it is less efficient than the probe and its per-sample gain
//! (the probe's v over its own) grew by less than 10 % since the previous comparison. Before the
//! final guide renders to the end, a trial of 4 spp measures it (followed by the probe if none
//! ran yet), and the rest of the budget renders with whichever is more efficient. Probe, trial
//! and fallback are iterations like the others, combined by the same weights, so nothing
//! rendered is lost; the choices depend only on earlier samples, so each iteration stays
//! unbiased (tested on veach-mis, where it falls back).
//!
//! It is off because the estimate misjudges where guiding wins. Measured with `pathguide bench
//! scenes/{cbox,cbox-glossy,living-room,veach-mis,caustic-glass,rings}/scene.xml --integrators
//! path,guided --time 30 --threads 2 --opt guided:fallback=true` (the first version of the
//! measure: each iteration normalised by the image of all iterations, itself included; equal-time
//! speed-up over `path`, trimmed, reference noise removed; without fallback in brackets): cbox
//! 0.81× (0.68×), cbox-glossy 0.87× (1.11×), living-room 0.96× (1.18×), veach-mis 0.82× (0.39×),
//! caustic-glass 0.91× (0.75×), rings 0.79× (0.58×). It lifts the scenes where guiding loses but
//! falls back on the two where it wins: at 2–4 spp per pixel the variance estimates miss the
//! rare, large contributions that guiding removes. At the final trial cbox-glossy measured a
//! per-sample gain of 1.02 (the full render's is 2.25) for a cost ratio of 1.7; normalising by
//! the other iterations' image raised it to 1.52, and removing that image's noise (the measure
//! above) gave 1.50: final efficiency ratios 0.88 and 0.71, living-room 0.88 with the latter,
//! still falling back (`PATHGUIDE_DEBUG=1` prints them). Without a time
//! budget nothing is compared, and the image is reproducible bit for bit.
//!
//! # Learnt selection
//!
//! With `selection=learnt` (the default) every record has its own probability c of BSDF
//! sampling against the guide, c = logistic(θ), θ learnt by Adam on the KL divergence between the
//! normalised product (incident radiance × f·|cos|) and the one-sample mixture density
//! c·p_bsdf + (1 − c)·p_guide, as Müller et al. 2019 and the ppg authors' code do (learning rate
//! 0.01, L2 regulariser 0.01·θ; the gradient of one training sample is
//! −(F / p_mix) (p_bsdf − p_guide) / p · c(1 − c)). θ starts at logit(`bsdf_fraction`); the
//! steps follow the samples in tile order, so the result does not depend on the thread count.
//! At render time c is kept within [0.1, 0.9], so that neither strategy's weight f / (c·p) is
//! unbounded where the other one misses. Vertices where the BSDF samples the product better
//! than the guide learn a c near 0.9.
//!
//! # Russian roulette and splitting (`rrs=adrrs|ears|auto`)
//!
//! By default (`rrs=auto`) EARS with a time budget, throughput roulette with a sample count (see
//! the parameter table of [`super`]). The passes that record no training samples (the rest of every training iteration, and the
//! whole last one) trace their camera paths with the splitting tracer of
//! [`crate::integrator::rrs`], each vertex guided as above; the training passes keep throughput
//! roulette, since a training sample is the radiance one linear path brings back. The pixel
//! estimate is the image of every pass so far, each sample weighted alike; the cache of the
//! roulette learns from the splitting passes only. With a time budget (and `rrs_fallback`, on
//! by default), once the learnt passes have rendered two passes and 20 samples per pixel, three
//! passes that record no training samples are probes with throughput roulette, a learnt pass
//! after each but the last, and the rest of the render keeps the side of the more efficient
//! median pass (see [`crate::integrator::rrs::choice`]).
//!
//! The training time the render reports is the time of learning alone (the field's pass ends,
//! freezing, the lobe tables, photon seeding); the samples of the training iterations count as
//! rendered samples.

use std::sync::atomic::{AtomicU64, Ordering};

use guiding::sdtree::Adam;
use guiding::{FrozenMixture, GuidingField, Particle, ProductTerms};

use super::depth::{self, DepthModel, PathTerms, DEPTH_BINS};
use super::lobes::MaterialLobes;
use super::path::{guide_at, locate, Located};
use super::vertex::{Guide, GuidedBsdf};
use super::{train, Combine, GuideDepth, GuidedSettings, GuidingState};
use crate::bsdf::{Bsdf, TransportMode};
use crate::error::{Error, Result};
use crate::film::{Film, Image};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::ppg::spp_schedule;
use crate::integrator::rrs::choice::{Choice, PassKind, PassMeasure, SHORT_PASSES};
use crate::integrator::rrs::{RrsState, RrsTile};
use crate::integrator::trace::{trace, Found, NoTally, Scatter, ScatterSample, Strategy, Tally};
use crate::integrator::{
    camera_ray, check_cancel, merge_pass_film, render_pass, tiles, Cancel, Clock, Observer, RenderOutput,
    RenderSettings, Snapshots,
};
use crate::math::Vec3;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::{luminance, Rgb};

/// Most vertices a path remembers for training.
const MAX_VERTICES: usize = 32;

/// Throughput × density below this gives no training sample: dividing by it would only add
/// noise (the ppg authors' guard).
const MIN_THROUGHPUT: f32 = 1e-4;

/// Per-pixel, per-sample variance above this is clamped when the iteration weights are estimated.
const VARIANCE_CLAMP: f64 = 1e4;

/// Camera paths per render pass (more samples per pixel and pass on small films; the progress
/// bar's and the time budget's granularity).
const PATHS_PER_PASS: u64 = 1 << 18;

/// Camera paths of a training iteration that train the field (its first samples per pixel up to
/// this count, at least one): one field pass per iteration, whose cost (every record refreshed
/// by a kNN search and an EM step, records created where queries missed) and memory stay
/// bounded however long the iteration. More samples per pass also shrink the records created
/// from them (their radii follow the samples' density), which multiplies the records.
const PATHS_PER_FIELD_PASS: u64 = 1 << 18;

/// What a render of `guided` learnt, beside its image.
pub struct Learnt {
    /// The radiance field (training data released), for `--save-guiding` and the inspector.
    pub field: GuidingField,
    /// The iterations, in order.
    pub iterations: Vec<IterationSummary>,
    /// The learnt BSDF sampling probability per record (empty unless learnt).
    pub fractions: Vec<f32>,
}

/// One iteration of a render of `guided`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationSummary {
    /// Samples per pixel.
    pub spp: u32,
    /// Weight in the result.
    pub weight: f64,
    /// It was rendered with a guide (else by BSDF sampling alone: the first iteration without
    /// a field, the unguided probe, and the rest of a render that fell back).
    pub guided: bool,
    /// The vertices its passes that recorded no training samples guided (`Below(0)` when
    /// unguided; with `guide_depth=auto`, what was chosen before it).
    pub depth: GuideDepth,
}

/// What rendering reads in an iteration: the frozen field and lobes, and the learnt BSDF
/// sampling probability per record.
struct Frozen {
    state: GuidingState,
    /// Per record index (records created later take `bsdf_fraction`).
    fractions: Vec<f32>,
}

/// The vertices of `guided`: the frozen guide of the previous iteration (none in the first),
/// and, while training, a record queued where the live field has none.
struct OnlineGuide<'s> {
    settings: &'s GuidedSettings,
    frozen: Option<&'s Frozen>,
    /// The live field, while training.
    field: Option<&'s GuidingField>,
    /// The vertices guided (`guide_depth`, or what `auto` chose).
    depth: GuideDepth,
    /// Training paths measure what guiding removes per depth ([`super::depth`]).
    measure_depths: bool,
}

/// What a `guided` vertex tells its [`Samples`] about the direction it sampled.
#[derive(Clone, Copy, Default)]
struct VertexNote {
    /// The vertex is guidable (it gives a training sample).
    guidable: bool,
    /// A guide sampled it, and the depth measure wants its densities.
    measured: bool,
    /// The record that guided it, while the selection is learnt (else `u32::MAX`), with the
    /// BSDF's and the guide's densities of the sampled direction (also when `measured`).
    record: u32,
    bsdf_pdf: f32,
    guide_pdf: f32,
}

/// A `guided` vertex.
struct OnlineVertex<'a> {
    gb: GuidedBsdf<'a>,
    note: VertexNote,
}

impl Strategy for OnlineGuide<'_> {
    type Note = VertexNote;
    type Scratch = ProductTerms;
    type Vertex<'a>
        = OnlineVertex<'a>
    where
        Self: 'a;
    type Located<'a>
        = Located<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn locate<'a>(&'a self, si: &SurfaceInteraction, bsdf: &'a Bsdf, depth: i32) -> Located<'a> {
        match self.frozen {
            Some(f) if self.depth.guides(depth) => locate(self.settings, &f.state, si, bsdf),
            _ => Located::None,
        }
    }

    #[inline(always)]
    fn vertex<'a>(
        &'a self,
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        bsdf_index: u32,
        located: Located<'a>,
        scratch: &'a mut ProductTerms,
    ) -> OnlineVertex<'a> {
        let settings = self.settings;
        let (guide, record) = match self.frozen {
            Some(f) => guide_at(settings, &f.state, si, bsdf_index, located, scratch),
            None => (Guide::None, None),
        };
        let bsdf_fraction = match (record, self.frozen) {
            (Some(i), Some(f)) => f.fractions.get(i as usize).copied().unwrap_or(settings.bsdf_fraction),
            _ => settings.bsdf_fraction,
        };
        let guidable = match (&guide, self.field) {
            (Guide::None, None) => false,
            (Guide::None, Some(field)) => {
                let guidable = settings.guides(bsdf, si.uv, si.wi);
                if guidable {
                    let n = si.side_normal();
                    // Queues a record when the live field has none here either.
                    let _ = field.query_or_create(si.p.to_array(), n.to_array());
                }
                guidable
            }
            _ => true,
        };
        let learning = self.field.is_some() && settings.learn_selection && guide.is_some();
        let note = VertexNote {
            guidable,
            measured: self.measure_depths && self.field.is_some() && guide.is_some(),
            record: if learning { record.unwrap_or(u32::MAX) } else { u32::MAX },
            ..VertexNote::default()
        };
        let gb = GuidedBsdf::at(si, bsdf, TransportMode::Radiance, guide, bsdf_fraction);
        OnlineVertex { gb, note }
    }
}

impl Scatter for OnlineVertex<'_> {
    type Note = VertexNote;

    #[inline(always)]
    fn eval_pdf(&self, _si: &SurfaceInteraction, d: Vec3, need_pdf: bool) -> (Rgb, f32) {
        self.gb.eval_pdf_if(d, need_pdf)
    }

    #[inline(always)]
    fn sample(&self, si: &SurfaceInteraction, sampler: &mut Sampler) -> Option<(ScatterSample, VertexNote)> {
        let (s, ()) = Scatter::sample(&self.gb, si, sampler)?;
        let mut note = self.note;
        if (note.record != u32::MAX || note.measured) && !s.delta {
            // The two densities the selection's gradient and the depth measure need (training
            // only).
            let gb = &self.gb;
            note.bsdf_pdf = gb.bsdf.pdf(gb.mode, gb.uv, gb.wi, s.wo);
            note.guide_pdf = gb.guide.pdf(s.d);
        }
        Some((s, note))
    }
}

/// A remembered vertex of a training path.
#[derive(Clone, Copy, Default)]
struct Vertex {
    p: Vec3,
    /// Shading normal on the side of the path.
    n: Vec3,
    d: Vec3,
    /// Path throughput up to and including the sampled direction's weight.
    throughput: Rgb,
    /// f·|cos| of the sampled direction.
    f: Rgb,
    pdf: f32,
    /// Radiance found after this vertex, times the path throughput.
    radiance: Rgb,
    /// Length of the segment the direction started (infinite until the next hit is known).
    distance: f32,
    /// [`depth::bin`] of its depth.
    depth_bin: u8,
    note: VertexNote,
}

/// One sample of the selection's loss gradient: at a vertex guided by `record`, the scalar
/// product (incident radiance × f·|cos|), the density the direction was sampled with, and the
/// BSDF's and the guide's densities of it.
#[derive(Clone, Copy, Debug)]
struct SelectionSample {
    record: u32,
    product: f32,
    pdf: f32,
    bsdf_pdf: f32,
    guide_pdf: f32,
}

/// A tile's training output, and the remembered vertices of its current path.
#[derive(Default)]
struct TileSamples {
    particles: Vec<Particle>,
    selection: Vec<SelectionSample>,
    path: Vec<Vertex>,
    /// The current path's terms of the depth measure, and the measure of the tile's paths.
    path_terms: PathTerms,
    depths: DepthModel,
}

/// The training side of a `guided` camera path (see the module docs).
struct Samples<'o> {
    guide_direct: bool,
    guide_environment: bool,
    /// The last vertex of the path was remembered (the next emission found is its direct light,
    /// the next hit ends its segment).
    last_remembered: bool,
    /// Scattering events so far.
    depth: u32,
    out: &'o mut TileSamples,
}

impl Tally<VertexNote> for Samples<'_> {
    const CAMERA: bool = true;
    const FOUND: bool = true;

    #[inline(always)]
    fn found(&mut self, l: Rgb, how: Found) {
        // Light found by the last vertex's own direction is its direct light.
        let direct = match how {
            Found::Hit => !self.guide_direct,
            Found::Environment => !self.guide_environment,
            Found::NextEvent => false,
        };
        let path = &mut self.out.path;
        let skip_last = direct && self.last_remembered;
        let n = path.len() - (skip_last && !path.is_empty()) as usize;
        for v in &mut path[..n] {
            v.radiance += l;
        }
    }

    #[inline(always)]
    fn scattered(
        &mut self,
        si: &SurfaceInteraction,
        _bsdf: &Bsdf,
        s: &ScatterSample,
        note: VertexNote,
        throughput: Rgb,
    ) {
        let bin = depth::bin(self.depth);
        self.depth += 1;
        if note.measured {
            self.out.path_terms.guided(bin);
        }
        let path = &mut self.out.path;
        if self.last_remembered {
            if let Some(v) = path.last_mut() {
                v.distance = si.t;
            }
        }
        self.last_remembered = note.guidable && !s.delta && path.len() < MAX_VERTICES;
        if self.last_remembered {
            let n = si.side_normal();
            path.push(Vertex {
                p: si.p,
                n,
                d: s.d,
                throughput,
                f: s.weight * s.pdf,
                pdf: s.pdf,
                radiance: Rgb::ZERO,
                distance: f32::INFINITY,
                depth_bin: bin as u8,
                note,
            });
        }
    }

    #[inline(always)]
    fn finish(&mut self, _sampler: &mut Sampler) {
        let out = &mut *self.out;
        for v in out.path.drain(..) {
            let v = &v;
            let Some(incident) = incident_radiance(v) else { continue };
            if let Some(p) = training_sample(v, incident) {
                out.particles.push(p);
            }
            if v.note.measured {
                // What the path found after the vertex is what its direction brought.
                out.path_terms.removed(v.depth_bin as usize, v.pdf, v.note.bsdf_pdf, v.radiance.to_array());
            }
            if v.note.record != u32::MAX {
                let product = incident * v.f;
                let product = (product.x + product.y + product.z) / 3.0;
                if product.is_finite() {
                    out.selection.push(SelectionSample {
                        record: v.note.record,
                        product,
                        pdf: v.pdf,
                        bsdf_pdf: v.note.bsdf_pdf,
                        guide_pdf: v.note.guide_pdf,
                    });
                }
            }
        }
    }
}

/// The incident radiance estimate along a remembered vertex's direction (see the module docs),
/// `None` when it is not finite or the density is not positive.
fn incident_radiance(v: &Vertex) -> Option<Rgb> {
    if !(v.pdf > 0.0) || !v.radiance.is_finite() {
        return None;
    }
    let local = |r: f32, t: f32| if t * v.pdf > MIN_THROUGHPUT { r / t } else { 0.0 };
    Some(Rgb::new(
        local(v.radiance.x, v.throughput.x),
        local(v.radiance.y, v.throughput.y),
        local(v.radiance.z, v.throughput.z),
    ))
}

/// The field's training sample of a remembered vertex (none without a positive, finite weight).
fn training_sample(v: &Vertex, incident: Rgb) -> Option<Particle> {
    let weight = luminance(incident) * v.n.dot(v.d).abs() / v.pdf;
    (weight > 0.0 && weight.is_finite()).then(|| Particle {
        position: v.p.to_array(),
        normal: v.n.to_array(),
        direction: v.d.to_array(),
        weight,
        distance: v.distance,
    })
}

/// Radiance along a camera ray of `guided`; while training, the path's samples are appended to
/// `out`.
fn radiance(
    scene: &Scene,
    strategy: &OnlineGuide,
    ray: Ray,
    sampler: &mut Sampler,
    scratch: &mut ProductTerms,
    out: &mut TileSamples,
) -> Rgb {
    let settings = strategy.settings;
    if strategy.field.is_none() {
        return trace(scene, &settings.path, strategy, scratch, &mut NoTally, ray, Rgb::ONE, sampler);
    }
    out.path.clear();
    out.path_terms = PathTerms::default();
    let mut tally = Samples {
        guide_direct: settings.guide_direct,
        guide_environment: settings.guide_direct || settings.guide_environment,
        last_remembered: false,
        depth: 0,
        out,
    };
    trace(scene, &settings.path, strategy, scratch, &mut tally, ray, Rgb::ONE, sampler)
}

/// The learnt fraction's range at render time: the guide and the BSDF both keep some samples, so
/// that neither estimator's weight (f / (c·p)) is unbounded where the other misses.
const FRACTION_RANGE: (f32, f32) = (0.1, 0.9);

/// A learnt BSDF-sampling probability as rendering uses it: within [`FRACTION_RANGE`].
pub(crate) fn render_fraction(fraction: f32) -> f32 {
    fraction.clamp(FRACTION_RANGE.0, FRACTION_RANGE.1)
}

/// Freeze `field` for rendering with `lobes` and the learnt selection `adam` (if learnt).
fn freeze(field: &GuidingField, lobes: MaterialLobes, adam: &[Adam], settings: &GuidedSettings) -> Frozen {
    let state = GuidingState { learnt: None, reduced: Some(field.freeze(FrozenMixture::Reduced)), lobes };
    let fractions = if settings.learn_selection {
        adam.iter().map(|a| render_fraction(a.fraction())).collect()
    } else {
        Vec::new()
    };
    if std::env::var_os("PATHGUIDE_DEBUG").is_some() && !fractions.is_empty() {
        // Records by their learnt probability of BSDF sampling, in tenths.
        let mut counts = [0usize; 10];
        for &f in &fractions {
            counts[((f * 10.0) as usize).min(9)] += 1;
        }
        eprintln!("selection: records by BSDF probability in tenths 0.0..1.0: {counts:?}");
    }
    Frozen { state, fractions }
}

/// One finished iteration.
struct Iteration {
    image: Image,
    variance: Image,
    spp: u32,
    /// Seconds per sample per pixel of its passes that did not record training samples (none
    /// when every pass recorded).
    cost: Option<f64>,
    /// Samples per pixel of those passes.
    unrecorded_spp: u32,
    /// Seconds per sample per pixel of those passes, apart by their roulette: throughput
    /// roulette and the learnt one.
    plain_cost: Option<f64>,
    learnt_cost: Option<f64>,
    /// It was rendered with a guide.
    guided: bool,
    /// The vertices its passes that recorded no training samples guided.
    depth: GuideDepth,
}

impl Iteration {
    /// Seconds per sample of this iteration and `other` over passes with the same roulette
    /// (the learnt one where both have it).
    fn costs_alike(&self, other: &Iteration) -> Option<(f64, f64)> {
        match (self.learnt_cost, other.learnt_cost) {
            (Some(a), Some(b)) => Some((a, b)),
            _ => Some((self.plain_cost?, other.plain_cost?)),
        }
    }
}

/// What the next iteration renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Sampling with the frozen guide (training while it is not the last).
    Guided,
    /// Unguided sampling of this many samples per pixel, to compare with the guided iterations.
    Probe(u32),
    /// Sampling with the final guide, this many samples per pixel, before it renders to the end:
    /// its measure for the comparison.
    Trial(u32),
    /// Unguided sampling to the end of the budget: guiding did not pay.
    Unguided,
}

/// Samples per pixel of the final guide's trial, and most of the unguided probe.
const COMPARISON_SPP: u32 = 4;

/// An iteration's efficiency: 1 / (per-sample relative variance × seconds per sample per pixel).
#[derive(Clone, Copy, Debug)]
struct Efficiency {
    relative_variance: f64,
    seconds_per_spp: f64,
}

impl Efficiency {
    fn value(&self) -> f64 {
        1.0 / (self.relative_variance * self.seconds_per_spp)
    }
}

/// Whether guiding goes on after its latest iteration measured `guided` against the unguided
/// probe's `unguided`. The final guide (`final_guide`: no more training follows) goes on where it
/// is at least as efficient. While it is still learning it also goes on where its per-sample
/// gain (the ratio of relative variances) has grown by at least [`LEARNING_GAIN`] since the
/// previous comparison (`previous_gain`; none: the first comparison), since training may still
/// make it pay.
fn keep_guiding(guided: Efficiency, unguided: Efficiency, final_guide: bool, previous_gain: Option<f64>) -> bool {
    if guided.value() >= unguided.value() {
        return true;
    }
    let gain = unguided.relative_variance / guided.relative_variance;
    !final_guide && previous_gain.is_none_or(|previous| gain >= LEARNING_GAIN * previous)
}

/// Growth of the per-sample gain between comparisons that counts as still learning.
const LEARNING_GAIN: f64 = 1.1;

/// The efficiencies of `iterations[i]` and `iterations[j]` (none without unrecorded passes, a
/// variance estimate or a positive cost). Their relative variances are measured against the
/// same reference, the samples-weighted mean of the other iterations (of all, when there are
/// no others): a pixel's own estimate in its normalisation would favour the estimator with
/// rarer, larger values.
fn efficiencies(iterations: &[Iteration], i: usize, j: usize) -> Option<(Efficiency, Efficiency)> {
    let others = |k: usize| k != i && k != j;
    let mut total: f64 = iterations.iter().enumerate().filter(|(k, _)| others(*k)).map(|(_, it)| it.spp as f64).sum();
    let all = total == 0.0;
    if all {
        total = iterations.iter().map(|it| it.spp as f64).sum();
    }
    // relMSE's denominator R² + 0.01, with R² estimated without the reference's own noise:
    // R² − Var(R) estimates the squared mean (a noisy R² would hide noisy pixels' variance).
    let reference: Vec<[f64; 3]> = (0..iterations[i].image.data.len())
        .map(|px| {
            let (mut r, mut v) = ([0f64; 3], [0f64; 3]);
            for (_, it) in iterations.iter().enumerate().filter(|(k, _)| all || others(*k)) {
                let w = it.spp as f64 / total;
                for c in 0..3 {
                    r[c] += w * it.image.data[px][c] as f64;
                    v[c] += w * w * it.variance.data[px][c] as f64;
                }
            }
            std::array::from_fn(|c| (r[c] * r[c] - v[c]).max(0.0) + 0.01)
        })
        .collect();
    let measure = |it: &Iteration| -> Option<Efficiency> {
        let seconds_per_spp = it.cost?;
        if it.spp < 2 || !(seconds_per_spp > 0.0) {
            return None;
        }
        let mut values: Vec<f64> = Vec::with_capacity(it.variance.data.len() * 3);
        for (var, r) in it.variance.data.iter().zip(&reference) {
            for c in 0..3 {
                values.push(var[c] as f64 * it.spp as f64 / r[c]);
            }
        }
        let relative_variance = trimmed_mean(&mut values);
        (relative_variance > 0.0 && relative_variance.is_finite())
            .then_some(Efficiency { relative_variance, seconds_per_spp })
    };
    Some((measure(&iterations[i])?, measure(&iterations[j])?))
}

/// The mean of `values` without their largest 0.1 % (the trimmed relMSE's rule: a few
/// fireflies would decide the comparison otherwise).
fn trimmed_mean(values: &mut [f64]) -> f64 {
    let keep = values.len() - crate::metrics::trimmed_count(values.len());
    if keep == 0 {
        return 0.0;
    }
    if keep < values.len() {
        values.select_nth_unstable_by(keep, |a, b| a.total_cmp(b));
    }
    values[..keep].iter().sum::<f64>() / keep as f64
}

impl Iteration {
    /// Mean over pixels of the luminance variance of the pixel estimates (each pixel's
    /// per-sample variance clamped at [`VARIANCE_CLAMP`]).
    fn mean_variance(&self) -> f64 {
        let n = self.variance.data.len().max(1) as f64;
        let spp = self.spp as f64;
        self.variance.data.iter().map(|v| (luminance(*v) as f64 * spp).min(VARIANCE_CLAMP) / spp).sum::<f64>() / n
    }
}

/// The iterations' weights in the result (see the module docs), summing to one.
fn weights(iterations: &[Iteration], combine: Combine) -> Vec<f64> {
    let n = iterations.len();
    let raw: Vec<f64> = match combine {
        Combine::Last => (0..n).map(|i| (i + 1 == n) as u32 as f64).collect(),
        Combine::InverseVariance => {
            // An iteration of one sample per pixel cannot estimate its variance: it is left out.
            let w: Vec<f64> = iterations
                .iter()
                .map(|it| {
                    let v = it.mean_variance();
                    if it.spp >= 2 && v > 0.0 && v.is_finite() {
                        1.0 / v
                    } else {
                        0.0
                    }
                })
                .collect();
            if w.iter().all(|&w| w == 0.0) {
                // Nothing to estimate from (one iteration of 1 spp, a black image): by samples.
                iterations.iter().map(|it| it.spp as f64).collect()
            } else {
                w
            }
        }
    };
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|w| w / sum).collect()
}

/// `Σ wᵢ Iᵢ` and its variance `Σ wᵢ² Vᵢ`.
fn combine(iterations: &[Iteration], w: &[f64]) -> (Image, Image) {
    let (width, height) = (iterations[0].image.width, iterations[0].image.height);
    let mut image = Image::new(width, height);
    let mut variance = Image::new(width, height);
    for (px, (out, var)) in image.data.iter_mut().zip(&mut variance.data).enumerate() {
        let (mut sum, mut vsum) = ([0f64; 3], [0f64; 3]);
        for (it, &wi) in iterations.iter().zip(w) {
            if wi == 0.0 {
                continue;
            }
            let (v, s) = (it.image.data[px], it.variance.data[px]);
            for c in 0..3 {
                sum[c] += wi * v[c] as f64;
                vsum[c] += wi * wi * s[c] as f64;
            }
        }
        *out = Rgb::new(sum[0] as f32, sum[1] as f32, sum[2] as f32);
        *var = Rgb::new(vsum[0] as f32, vsum[1] as f32, vsum[2] as f32);
    }
    (image, variance)
}

/// The index in `image` of the pixel at film position `pos`.
fn pixel_of(image: &Image, pos: crate::math::Vec2) -> usize {
    let x = (pos.x.max(0.0) as usize).min(image.width.max(1) as usize - 1);
    let y = (pos.y.max(0.0) as usize).min(image.height.max(1) as usize - 1);
    y * image.width as usize + x
}

/// Samples per pixel of a render pass: `rs.spp_per_pass` when set, else about
/// [`PATHS_PER_PASS`] camera paths (1 to 64 per pixel).
pub(crate) fn pass_spp(scene: &Scene, rs: &RenderSettings) -> u32 {
    if rs.spp_per_pass > 0 {
        return rs.spp_per_pass;
    }
    let pixels = (scene.film.width as u64 * scene.film.height as u64).max(1);
    (PATHS_PER_PASS / pixels).clamp(1, 64) as u32
}

/// Render `scene` with `guided` (see the module docs). With `rs.load_guiding` the loaded field
/// guides every sample and nothing is learnt.
pub fn render(
    scene: &Scene,
    settings: &GuidedSettings,
    rs: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
    observer: Option<Observer>,
) -> Result<(RenderOutput, Learnt)> {
    let mut clock = Clock::new();
    let cancel = Cancel::current();
    let lobes = super::lobes_for(scene, settings)?;
    let loaded = match &rs.load_guiding {
        Some(file) => {
            if rs.save_guiding.is_some() {
                return Err(Error::msg("--save-guiding and --load-guiding exclude each other"));
            }
            Some(super::load_field(file, scene)?)
        }
        None => None,
    };
    let learning = loaded.is_none();
    let field_error = |e: guiding::FieldError| Error::msg(format!("cannot build the guiding cache: {e}"));
    let mut field = match loaded {
        Some(f) => f,
        None if settings.passes > 0 && settings.photons > 0 => {
            let limit = settings.training_time_limit(rs.time_budget);
            train::train_field(scene, settings, limit, &|_| ())?.0
        }
        None => GuidingField::new(settings.field_config(), train::scene_bounds(scene)).map_err(field_error)?,
    };
    let seeded = !field.records().is_empty();
    // The learnt selection, per record index (records are only ever appended).
    let mut adam: Vec<Adam> = Vec::new();
    let grow = |adam: &mut Vec<Adam>, records: usize| {
        if settings.learn_selection {
            adam.resize(records, Adam::with_fraction(settings.bsdf_fraction));
        }
    };
    grow(&mut adam, field.records().len());
    let mut state = seeded.then(|| freeze(&field, lobes.clone(), &adam, settings));
    let mut seconds_training = clock.seconds();
    let mut lobes = Some(lobes);

    let tiles = tiles(scene);
    let nonfinite = AtomicU64::new(0);
    let mut snapshots = Snapshots::new(observer);
    let pixels = (scene.film.width as u64 * scene.film.height as u64).max(1);
    let pass_spp = pass_spp(scene, rs);
    // Without learning there is one iteration.
    let schedule = match (learning, rs.time_budget) {
        (false, None) => Some(vec![rs.spp]),
        (true, None) => Some(spp_schedule(rs.spp)),
        (_, Some(_)) => None,
    };
    let total_spp = rs.spp.max(1) as f64;
    let mut iterations: Vec<Iteration> = Vec::new();
    let mut sample_index = rs.first_sample;
    let mut spp_done = 0u32;
    let mut passes = Vec::new();
    let mut k = 0usize;
    let train_spp_max = (PATHS_PER_FIELD_PASS / pixels).max(1) as u32;
    let mut next_is_last = false;
    // The equal-time comparison of guided and unguided sampling (see the module docs).
    let compare = learning && settings.fallback && rs.time_budget.is_some();
    // `guide_depth=auto` (see `super::depth`): the training passes guide every depth and
    // measure what each gains; the other passes guide the depths chosen after the probe.
    let auto_depth = learning && rs.time_budget.is_some() && settings.guide_depth == GuideDepth::Auto;
    let training_depth = match settings.guide_depth {
        GuideDepth::Auto => GuideDepth::Every,
        d => d,
    };
    let mut render_depth = training_depth;
    // The latest training iteration's per-depth gains and guided vertices per path.
    let mut depth_measure: Option<([f64; DEPTH_BINS + 1], [f64; DEPTH_BINS + 1])> = None;
    let mut vertex_cost: Option<f64> = None;
    // The previous choice, and the best efficiency of guiding (any depth) it saw.
    let mut previous_choice: Option<(GuideDepth, f64)> = None;
    let mut phase = Phase::Guided;
    // The index of the unguided probe iteration.
    let mut probe: Option<usize> = None;
    let mut tried = false;
    let mut field_passes = 0u32;
    let mut previous_gain: Option<f64> = None;
    // ADRRS and EARS (see `integrator::rrs`): the passes that record no training samples split
    // and roulette by what the passes before learnt; the pixel estimate is the image of every
    // pass so far, each sample weighted alike.
    let rrs_active = settings.path.rrs.active(rs.time_budget.is_some());
    let mut rrs = rrs_active.then(|| (RrsState::new(scene, settings.path.rrs), Film::new(&scene.film)));
    // With a time budget: the learnt roulette measured once against throughput roulette (see
    // `rrs::choice`); its probes are passes that record no training samples.
    let mut choice = Choice::new(rs.time_budget.is_some() && rrs_active && settings.path.rrs.fallback, SHORT_PASSES);
    loop {
        let iteration_start = clock.seconds();
        let (mut planned, mut last) = match (phase, &schedule) {
            (Phase::Probe(spp) | Phase::Trial(spp), _) => (spp, false),
            (Phase::Unguided, _) => (u32::MAX, true),
            (Phase::Guided, Some(s)) => (s[k], k + 1 == s.len()),
            (Phase::Guided, None) => (1u32.checked_shl(k as u32).unwrap_or(u32::MAX), !learning || next_is_last),
        };
        if compare && last && phase == Phase::Guided && !tried {
            // The final guide is measured before it renders to the end.
            phase = Phase::Trial(COMPARISON_SPP);
            (planned, last) = (COMPARISON_SPP, false);
        }
        if auto_depth && last && phase == Phase::Guided && probe.is_none() {
            // A short budget: the unguided probe before the last iteration, so that the depth
            // is still chosen.
            if let Some(latest) = iterations.last().filter(|it| it.guided && it.cost.is_some() && it.spp >= 2) {
                let spp = latest.unrecorded_spp.clamp(2, COMPARISON_SPP);
                phase = Phase::Probe(spp);
                (planned, last) = (spp, false);
            }
        }
        let guided = matches!(phase, Phase::Guided | Phase::Trial(_));
        // With a time budget: the budget ends within this iteration.
        let mut done = false;
        let training = learning && !last && phase == Phase::Guided;
        let train_spp = train_spp_max.min(planned);
        let mut film = Film::new(&scene.film);
        let mut spp = 0u32;
        // Time and samples per pixel of the passes that did not record training samples.
        let (mut unrecorded_seconds, mut unrecorded_spp) = (0.0f64, 0u32);
        let (mut plain_seconds, mut plain_spp, mut learnt_seconds, mut learnt_spp) = (0.0f64, 0u32, 0.0f64, 0u32);
        let guide = if guided { state.as_ref() } else { None };
        // The depth measure weighs each training path by its pixel's estimate so far.
        let reference = (auto_depth && training && guide.is_some() && !iterations.is_empty())
            .then(|| combine(&iterations, &weights(&iterations, Combine::InverseVariance)).0);
        let mut depth_model = DepthModel::default();
        snapshots.restart();
        loop {
            // The iteration's first `train_spp` samples per pixel train the field.
            let pass_trains = training && spp < train_spp;
            let mut this = match rs.time_budget {
                None => pass_spp.min(planned - spp),
                // The last iteration renders to the end of the budget.
                Some(_) if last => pass_spp,
                Some(_) => pass_spp.min(planned - spp),
            };
            if pass_trains {
                this = this.min(train_spp - spp);
            }
            let pass_start = clock.seconds();
            let live = pass_trains.then_some(&field);
            // The unguided probe splits as the guided passes do, by the roulette's cache, but
            // does not teach it (unguided paths' statistics would stay in the cache and make it
            // split the guided ones more) nor stand in for the roulette's own probe.
            let unguided_probe = matches!(phase, Phase::Probe(_));
            let kind = match choice.next() {
                _ if rrs.is_none() || pass_trains => PassKind::Plain,
                PassKind::Probe if unguided_probe => PassKind::Learnt,
                kind => kind,
            };
            let samples = sample_index..sample_index + this as u64;
            let buffers = match (rrs.as_mut(), kind) {
                (Some((learnt, all)), PassKind::Learnt) => {
                    let state = &*learnt;
                    let buffers = render_pass(
                        scene,
                        &tiles,
                        rs.seed,
                        samples,
                        &nonfinite,
                        || (Box::<ProductTerms>::default(), RrsTile::default()),
                        |pos, sampler, (scratch, tile): &mut (Box<ProductTerms>, RrsTile)| {
                            let strategy = OnlineGuide {
                                settings,
                                frozen: guide,
                                field: None,
                                depth: render_depth,
                                measure_depths: false,
                            };
                            let ray = camera_ray(scene, pos);
                            state.sample(scene, &settings.path, &strategy, scratch, ray, pos, sampler, tile)
                        },
                    );
                    check_cancel(&cancel)?;
                    merge_pass_film(&mut film, Some(all), &buffers);
                    // The rendering alone (the probe skips the learning that follows).
                    learnt_seconds += clock.seconds() - pass_start;
                    learnt_spp += this;
                    if !unguided_probe {
                        let tiles = buffers.iter().map(|(_, (_, t))| t);
                        let error = learnt.learn(tiles, all.develop(), spp_done + this);
                        let seconds_per_spp = (clock.seconds() - pass_start) / this as f64;
                        choice.learnt_pass(error.map(|error| PassMeasure { error, seconds_per_spp }), this);
                    }
                    None
                }
                _ => {
                    // The probe measures each sample's error against the pixel estimate.
                    let probe = rrs.as_ref().filter(|_| kind == PassKind::Probe).map(|(learnt, _)| learnt);
                    let strategy = OnlineGuide {
                        settings,
                        frozen: guide,
                        field: live,
                        depth: if pass_trains { training_depth } else { render_depth },
                        measure_depths: pass_trains && reference.is_some(),
                    };
                    let reference = reference.as_ref().filter(|_| pass_trains);
                    let buffers = render_pass(
                        scene,
                        &tiles,
                        rs.seed,
                        samples,
                        &nonfinite,
                        || (Box::<ProductTerms>::default(), TileSamples::default(), RrsTile::default()),
                        |pos, sampler, (scratch, out, tile): &mut (Box<ProductTerms>, TileSamples, RrsTile)| {
                            let l = radiance(scene, &strategy, camera_ray(scene, pos), sampler, scratch, out);
                            if let Some(r) = reference {
                                out.depths.close_path(
                                    &out.path_terms,
                                    l.to_array(),
                                    r.data[pixel_of(r, pos)].to_array(),
                                );
                            }
                            if let Some(learnt) = probe {
                                learnt.observe(l, pos, tile);
                            }
                            l
                        },
                    );
                    check_cancel(&cancel)?;
                    merge_pass_film(&mut film, rrs.as_mut().map(|(_, all)| all), &buffers);
                    match (rrs.as_mut(), kind) {
                        (Some((learnt, all)), PassKind::Probe) => {
                            let tiles = buffers.iter().map(|(_, (_, _, t))| t);
                            let error = learnt.learn_probe(tiles, all.develop(), spp_done + this);
                            let seconds_per_spp = (clock.seconds() - pass_start) / this as f64;
                            choice.decide(error.map(|error| PassMeasure { error, seconds_per_spp }), spp_done + this);
                        }
                        (Some((learnt, _)), PassKind::Plain) if !pass_trains => {
                            learnt.rendered_plain(this as u64 * pixels);
                        }
                        _ => {}
                    }
                    if kind == PassKind::Plain && !pass_trains {
                        plain_seconds += clock.seconds() - pass_start;
                        plain_spp += this;
                    }
                    Some(buffers)
                }
            };
            let render_end = clock.seconds();
            if !pass_trains {
                unrecorded_seconds += render_end - pass_start;
                unrecorded_spp += this;
            }
            sample_index += this as u64;
            spp += this;
            spp_done += this;
            if let Some(buffers) = buffers.filter(|_| pass_trains) {
                for (_, (_, samples, _)) in &buffers {
                    field.add_particles(&samples.particles);
                    depth_model.merge(&samples.depths);
                }
                // Selection samples in tile order: the same steps at any thread count.
                for (_, (_, samples, _)) in &buffers {
                    for s in &samples.selection {
                        // The KL divergence's gradient (ppg's, k = 1), skipped when not finite.
                        if let Some(a) = adam.get_mut(s.record as usize) {
                            if let Some(g) = a.sample_gradient(s.product, s.pdf, s.bsdf_pdf, s.guide_pdf, 1) {
                                a.append(g, 1.0);
                            }
                        }
                    }
                }
                drop(buffers);
                if spp >= train_spp {
                    let t0 = std::time::Instant::now();
                    let report = field.end_pass();
                    if std::env::var_os("PATHGUIDE_DEBUG").is_some() {
                        eprintln!(
                            "iteration {k}: field pass end {:.2}s, {} samples, {} records ({} created of {} queries, {} rounds)",
                            t0.elapsed().as_secs_f64(),
                            report.particles,
                            report.records,
                            report.flush.created,
                            report.flush.queries,
                            report.flush.rounds
                        );
                    }
                    grow(&mut adam, field.records().len());
                }
                seconds_training += clock.seconds() - render_end;
            }
            let now = clock.seconds();
            passes.push((now, spp_done));
            let end = match rs.time_budget {
                None => {
                    progress(spp_done as f64 / total_spp);
                    spp >= planned
                }
                Some(budget) => {
                    progress((now / budget).min(1.0));
                    let per_pass = now - pass_start;
                    if budget - now < per_pass {
                        done = true;
                        true
                    } else if !last && spp >= planned {
                        // The next iteration would double this one: when it could not finish
                        // within the budget, or learning has taken its share of the budget, it
                        // is the last one and renders to the end.
                        if phase == Phase::Guided {
                            let remaining = budget - now;
                            next_is_last = remaining < 2.0 * (now - iteration_start)
                                || seconds_training > settings.max_training_fraction as f64 * budget;
                        }
                        true
                    } else {
                        false
                    }
                }
            };
            snapshots.offer(&mut clock, &film, spp, !last, end && (last || done));
            if end {
                break;
            }
        }
        let cost = (unrecorded_spp > 0).then(|| unrecorded_seconds / unrecorded_spp as f64);
        let per_spp = |seconds: f64, spp: u32| (spp > 0).then(|| seconds / spp as f64);
        if let Some(gains) = depth_model.gains() {
            depth_measure = Some((gains, depth_model.guided_per_path()));
        }
        drop(depth_model);
        iterations.push(Iteration {
            image: film.develop(),
            variance: film.develop_variance(),
            spp,
            cost,
            unrecorded_spp,
            plain_cost: per_spp(plain_seconds, plain_spp),
            learnt_cost: per_spp(learnt_seconds, learnt_spp),
            guided: guide.is_some(),
            depth: if guide.is_some() { render_depth } else { GuideDepth::Below(0) },
        });
        if done || (rs.time_budget.is_none() && last) {
            break;
        }
        if training {
            field_passes += 1;
            let t = clock.seconds();
            let previous = state.take().map(|f| f.state.lobes).or_else(|| lobes.take()).unwrap_or_default();
            state = Some(freeze(&field, previous, &adam, settings));
            seconds_training += clock.seconds() - t;
        }
        let finished = phase;
        phase = Phase::Guided;
        match finished {
            Phase::Probe(_) => probe = Some(iterations.len() - 1),
            Phase::Trial(_) => tried = true,
            Phase::Guided => k += 1,
            Phase::Unguided => {}
        }
        if auto_depth && !last {
            if let (Some(p), Some((gains, per_path))) = (probe, &depth_measure) {
                // A guided vertex's cost, measured once: the guided iteration just before the
                // probe against the probe. Later iterations split by a riper roulette cache,
                // which changes their cost whatever they guide.
                if vertex_cost.is_none() {
                    vertex_cost = iterations[..p].iter().rev().find(|it| it.guided).and_then(|it| {
                        let (t, t0) = it.costs_alike(&iterations[p])?;
                        depth::vertex_cost(t, t0, per_path[depth::candidate_index(it.depth)])
                    });
                }
                if let Some(cost) = vertex_cost {
                    let (chosen, efficiency) = depth::choose(gains, per_path, cost);
                    render_depth = chosen;
                    // Training stops once guiding lost twice and did not gain on it since: what
                    // is left of its budget renders unguided at once.
                    let best_guided = efficiency[1..].iter().copied().fold(0.0, f64::max);
                    if chosen == GuideDepth::Below(0)
                        && previous_choice
                            .is_some_and(|(c, best)| c == GuideDepth::Below(0) && best_guided < LEARNING_GAIN * best)
                    {
                        next_is_last = true;
                    }
                    previous_choice = Some((chosen, best_guided));
                    if std::env::var_os("PATHGUIDE_DEBUG").is_some() {
                        eprintln!(
                            "iteration {}: guide depth {chosen:?}; per-sample gains {gains:.2?}, guided vertices per path {per_path:.2?}, guided vertex cost {cost:.3}, efficiencies over unguided {efficiency:.2?}",
                            iterations.len() - 1
                        );
                    }
                }
            }
        }
        if (compare || auto_depth) && !last {
            // The latest guided iteration, against the probe.
            let latest = iterations.len() - 1 - matches!(finished, Phase::Probe(_)) as usize;
            let measured = iterations[latest].cost.is_some() && iterations[latest].spp >= 2;
            match probe {
                None if measured => {
                    phase = Phase::Probe(iterations[latest].unrecorded_spp.clamp(2, COMPARISON_SPP));
                }
                Some(probe) if measured && compare => {
                    let Some((g, p)) = efficiencies(&iterations, latest, probe) else { continue };
                    // After the trial the guide is final; before it, training may still pay.
                    let keep = keep_guiding(g, p, tried, previous_gain);
                    previous_gain = Some(p.relative_variance / g.relative_variance);
                    if std::env::var_os("PATHGUIDE_DEBUG").is_some() {
                        eprintln!(
                            "iteration {latest}: guided relative variance {:.3e} at {:.3e} s/spp, unguided {:.3e} at {:.3e} s/spp: efficiency ratio {:.2}{}",
                            g.relative_variance,
                            g.seconds_per_spp,
                            p.relative_variance,
                            p.seconds_per_spp,
                            g.value() / p.value(),
                            if keep { "" } else { ", rendering on unguided" }
                        );
                    }
                    if !keep {
                        phase = Phase::Unguided;
                    }
                }
                _ => {}
            }
        }
    }
    let w = weights(&iterations, settings.combine);
    let (image, variance) = combine(&iterations, &w);
    if learning {
        field.release_training_data();
    }
    let cache_records = field.records().len() as u64;
    let memory = state.as_ref().map_or(0, |f| f.state.memory_bytes() + 4 * f.fractions.len() as u64);
    let out = RenderOutput {
        image,
        variance,
        spp: spp_done,
        seconds_training,
        seconds_rendering: clock.seconds() - seconds_training,
        nonfinite_samples: nonfinite.load(Ordering::Relaxed),
        guiding_memory_bytes: memory,
        cache_records,
        training_passes: field_passes,
        passes,
        splitting: rrs.as_ref().map(|(learnt, _)| learnt.stats()),
    };
    let iterations = iterations
        .iter()
        .zip(&w)
        .map(|(it, &weight)| IterationSummary { spp: it.spp, weight, guided: it.guided, depth: it.depth })
        .collect();
    let fractions = adam.iter().map(|a| a.fraction()).collect();
    Ok((out, Learnt { field, iterations, fractions }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant(value: f32, var: f32, spp: u32) -> Iteration {
        let mut image = Image::new(4, 4);
        let mut variance = Image::new(4, 4);
        image.data.iter_mut().for_each(|v| *v = Rgb::splat(value));
        variance.data.iter_mut().for_each(|v| *v = Rgb::splat(var));
        iteration(image, variance, spp)
    }

    /// A guided iteration of `spp` samples per pixel with no cost measured.
    fn iteration(image: Image, variance: Image, spp: u32) -> Iteration {
        Iteration {
            image,
            variance,
            spp,
            cost: None,
            unrecorded_spp: 0,
            plain_cost: None,
            learnt_cost: None,
            guided: true,
            depth: GuideDepth::Every,
        }
    }

    #[test]
    fn weights_are_inverse_variances_summing_to_one() {
        let its = [constant(1.0, 4.0, 2), constant(1.0, 1.0, 2), constant(1.0, 0.25, 4)];
        let w = weights(&its, Combine::InverseVariance);
        let expect = [0.25 / 5.25, 1.0 / 5.25, 4.0 / 5.25];
        for (a, b) in w.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{w:?}");
        }
        assert_eq!(weights(&its, Combine::Last), vec![0.0, 0.0, 1.0]);
        // One sample per pixel: no variance estimate, left out.
        let its = [constant(1.0, 0.0, 1), constant(1.0, 1.0, 2)];
        assert_eq!(weights(&its, Combine::InverseVariance), vec![0.0, 1.0]);
        // A black (noiseless) render: weights by samples.
        let its = [constant(0.0, 0.0, 1), constant(0.0, 0.0, 3)];
        assert_eq!(weights(&its, Combine::InverseVariance), vec![0.25, 0.75]);
    }

    #[test]
    fn combination_is_the_weighted_mean_with_its_variance() {
        let its = [constant(2.0, 4.0, 2), constant(1.0, 1.0, 2)];
        let w = weights(&its, Combine::InverseVariance);
        let (image, variance) = combine(&its, &w);
        // w = (0.2, 0.8): mean 1.2, variance 0.04·4 + 0.64·1 = 0.8 (= 1/(1/4 + 1)).
        assert!((image.data[0].x - 1.2).abs() < 1e-6);
        assert!((variance.data[0].x - 0.8).abs() < 1e-6);
    }

    /// Mean over `trials` synthetic renders of `pixels` pixels of the combined image, and its
    /// standard error. Iteration i's pixel is the mean of nᵢ samples truth·(1 + aᵢ(E − 1)), E
    /// exponential (skewed, so a pixel's value and its variance estimate are correlated, as in
    /// a render), with the film's variance estimate from the same samples.
    fn combined_mean(pixels: usize, trials: usize) -> (f64, f64) {
        let mut rng = crate::sampler::Sampler::from_seed(7, pixels as u64);
        let truth = 0.5f64;
        let schedule = [(1u32, 1.0f64), (2, 1.0), (2, 0.8), (4, 0.5), (8, 0.4)];
        let (mut sum, mut sum2) = (0.0, 0.0);
        for _ in 0..trials {
            let its: Vec<Iteration> = schedule
                .iter()
                .map(|&(n, a)| {
                    let mut image = Image::new(pixels as u32, 1);
                    let mut variance = Image::new(pixels as u32, 1);
                    for (v, var) in image.data.iter_mut().zip(&mut variance.data) {
                        let (mut s1, mut s2) = (0.0, 0.0);
                        for _ in 0..n {
                            let e = -(1.0 - rng.next_1d() as f64).max(1e-12).ln();
                            let x = truth * (1.0 + a * (e - 1.0));
                            s1 += x;
                            s2 += x * x;
                        }
                        let m = s1 / n as f64;
                        *v = Rgb::splat(m as f32);
                        *var = Rgb::splat((((s2 / n as f64) - m * m).max(0.0) / n as f64) as f32);
                    }
                    iteration(image, variance, n)
                })
                .collect();
            let w = weights(&its, Combine::InverseVariance);
            let (image, _) = combine(&its, &w);
            let m = image.data.iter().map(|v| v.x as f64).sum::<f64>() / pixels as f64;
            sum += m;
            sum2 += m * m;
        }
        let mean = sum / trials as f64;
        (mean, ((sum2 / trials as f64 - mean * mean) / trials as f64).sqrt())
    }

    fn measured(relative_variance: f64, seconds_per_spp: f64) -> Efficiency {
        Efficiency { relative_variance, seconds_per_spp }
    }

    #[test]
    fn guiding_goes_on_while_it_pays_or_still_learns() {
        let unguided = measured(1.0, 1.0);
        // Twice the per-sample gain for 1.5 times the cost: it pays, final or not.
        assert!(keep_guiding(measured(0.5, 1.5), unguided, true, None));
        assert!(keep_guiding(measured(0.5, 1.5), unguided, false, Some(3.0)));
        // Gain 1.2 for twice the cost: the final guide stops ...
        let losing = measured(1.0 / 1.2, 2.0);
        assert!(!keep_guiding(losing, unguided, true, None));
        assert!(!keep_guiding(losing, unguided, true, Some(0.5)));
        // ... a learning one goes on at its first comparison, or while its gain grows by 10 %,
        assert!(keep_guiding(losing, unguided, false, None));
        assert!(keep_guiding(losing, unguided, false, Some(1.2 / 1.1)));
        // and stops when it has stopped growing.
        assert!(!keep_guiding(losing, unguided, false, Some(1.15)));
    }

    #[test]
    fn efficiency_is_per_sample_relative_variance_times_cost() {
        // 2 000 pixels of value 1 and pixel-estimate variance 0.01 at 4 spp (per sample 0.04),
        // but for one firefly pixel: its three values are the largest 0.1 % and are dropped.
        // The reference is a third, noiseless iteration of value 1: R² − Var(R) + 0.01 = 1.01.
        let pixels = |value: f32, var: f32| {
            let mut it = constant(value, var, 4);
            it.image = Image::new(2000, 1);
            it.image.data.iter_mut().for_each(|v| *v = Rgb::splat(value));
            it.variance = Image::new(2000, 1);
            it.variance.data.iter_mut().for_each(|v| *v = Rgb::splat(var));
            it
        };
        let mut guided = pixels(1.0, 0.01);
        guided.variance.data[7] = Rgb::splat(1e6);
        guided.cost = Some(0.5);
        let mut unguided = pixels(1.0, 0.02);
        unguided.cost = Some(0.25);
        let reference = pixels(1.0, 0.0);
        let its = [reference, guided, unguided];
        let (g, u) = efficiencies(&its, 1, 2).unwrap();
        let expect = 0.04 / 1.01;
        assert!((g.relative_variance - expect).abs() < 1e-6 * expect, "{g:?}");
        assert!((g.value() - 1.0 / (expect * 0.5)).abs() < 1e-6 * g.value());
        assert!((u.relative_variance - 2.0 * expect).abs() < 1e-6 * expect, "{u:?}");
        // Twice the variance at half the cost: equally efficient.
        assert!((g.value() - u.value()).abs() < 1e-6 * g.value());
        // No unrecorded passes, or a single sample per pixel: nothing to compare.
        let mut its = its;
        its[1].cost = None;
        assert!(efficiencies(&its, 1, 2).is_none());
        its[1].cost = Some(0.5);
        its[2].spp = 1;
        assert!(efficiencies(&its, 1, 2).is_none());
    }

    /// The combination with weights estimated from the iterations' own variances stays
    /// unbiased at image sizes (the weights average over many pixels), while the same rule on a
    /// single pixel, where the weights depend on the pixel's own value, shows its bias: the
    /// test can tell.
    #[test]
    fn inverse_variance_combination_stays_unbiased_over_an_image() {
        let truth = 0.5;
        let (mean, se) = combined_mean(1024, 400);
        assert!((mean - truth).abs() < 4.0 * se, "1024 pixels: mean {mean} vs {truth} (standard error {se:.2e})");
        let (mean, se) = combined_mean(1, 200_000);
        assert!((mean - truth).abs() > 6.0 * se, "1 pixel: mean {mean} vs {truth} (standard error {se:.2e})");
    }
}
