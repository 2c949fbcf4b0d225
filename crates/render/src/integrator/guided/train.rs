//! Training (Vorba, Karlík, Šik, Ritschel and Křivánek 2014, "On-line Learning of Parametric
//! Mixture Models for Light Transport Simulation"; the loop of the authors' code,
//! `GuidingSamplers::trainingPhase` in UPMM's `include/mitsuba/render/guiding.h`): importons and
//! photons guide each other.
//!
//! Pass k:
//! 1. `importons` importons leave the camera (uniform film positions, weight 1) and scatter with
//!    the radiance field as guide ([`GuidedBsdf`], radiance transport). Every vertex with a
//!    non-delta BSDF deposits a particle in the *importance* field: the position, the shading
//!    normal on the side the importon came from, the direction back along its path, its
//!    throughput (luminance) and the segment length. Misses of the radiance field queue records
//!    there (they are created at the radiance field's next `end_pass`).
//! 2. The importance field ends its pass: records queued by the previous photons are created,
//!    every record is refreshed by stepwise EM on the new particles.
//! 3. `photons` photons leave the emitters (an emitter chosen by power, then its `sample_ray`; flux
//!    = weight / (probability · photons)) and scatter with the importance field as guide
//!    (importance transport), depositing their flux in the *radiance* field the same way.
//! 4. The radiance field ends its pass.
//!
//! By default photons deposit from their second vertex on: the light arriving straight from
//! an emitter is what next-event estimation samples, and a guide that also learns it sends
//! many of its samples to the lights, where NEE (combined by MIS) already does well, and too
//! few to the indirect light it exists for. Photons that reach a surface through delta
//! scattering (glass, mirrors) are not direct light for NEE, and deposit there. With
//! `guide_direct = true` every hit deposits (Vorba's original setting).
//!
//! Paths end at `max_depth` (as rendering) and by Russian roulette from `rr_depth` on, on the
//! throughput relative to the starting weight (Mitsuba's rule), which also implements the lower
//! bound of Vorba's weight window; particles above the window are not split (a guide's training
//! data may be biased without biasing the image).
//!
//! Each particle's random numbers depend only on (training seed, pass, kind, index), and the
//! guiding fields are independent of the order in which particles and queries arrive, so the
//! trained field is the same at any thread count.

use std::time::Instant;

use guiding::{Bounds, GuidingField, Particle};
use rayon::prelude::*;

use super::lobes::MaterialLobes;
use super::vertex::{Guide, GuidedBsdf};
use super::GuidedSettings;
use crate::bsdf::{flags, Bsdf, TransportMode};
use crate::error::{Error, Result};
use crate::geometry::{Ray, SurfaceInteraction};
use crate::integrator::path::PathSettings;
use crate::integrator::trace::{self, Strategy, Tally};
use crate::integrator::{check_cancel, Cancel};
use crate::math::{Frame, Vec3};
use crate::sampler::{mix64, Sampler};
use crate::scene::Scene;
use crate::spectrum::{luminance, Rgb};

/// Particles traced per parallel work item.
const CHUNK: u64 = 1024;

/// The guiding field's bounds for `scene`: its bounding box (a unit box around the origin if the
/// scene is empty or degenerate).
pub fn scene_bounds(scene: &Scene) -> Bounds {
    let b = &scene.bbox;
    if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() {
        return Bounds { min: [-1.0; 3], max: [1.0; 3] };
    }
    Bounds { min: b.min.to_array(), max: b.max.to_array() }
}

/// A guiding library frame as a renderer frame.
#[inline]
pub fn frame_of(f: &guiding::Frame) -> Frame {
    Frame { s: Vec3::from(f.tangent), t: Vec3::from(f.bitangent), n: Vec3::from(f.normal) }
}

/// What a training run did.
#[derive(Clone, Debug, Default)]
pub struct TrainingReport {
    /// Seconds spent.
    pub seconds: f64,
    /// Particles stored in the radiance and importance fields, summed over passes.
    pub particles: (u64, u64),
    /// Records of the radiance field at the end.
    pub records: u64,
    /// Passes run.
    pub passes: u32,
}

/// The kind of particle.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Importon,
    Photon,
}

/// Train the radiance field of `scene` (and fit the lobe tables for `product`, beside the
/// passes). `progress` receives the fraction of passes done. With a `time_limit` (seconds), a
/// pass is not started when, taking as long as the previous one, it would end past the limit;
/// the first two passes always run (the first creates no radiance records: they are made from
/// the previous pass's photons). The field is returned
/// with its training data released (records only), ready to save or freeze. The calling
/// thread's [`Cancel`] flag, once set, stops the particle batches not yet started and makes
/// training return the error `"interrupted"` after the current half pass.
pub fn train(
    scene: &Scene,
    settings: &GuidedSettings,
    time_limit: Option<f64>,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<(GuidingField, MaterialLobes, TrainingReport)> {
    let (mut field, lobes, mut report) = train_field(scene, settings, time_limit, progress)?;
    let start = Instant::now();
    field.release_training_data();
    report.seconds += start.elapsed().as_secs_f64();
    Ok((field, lobes, report))
}

/// [`train`], returning the field with its training data (particles of the last pass), so that
/// training can go on from it (`guided`'s photon seeding).
pub fn train_field(
    scene: &Scene,
    settings: &GuidedSettings,
    time_limit: Option<f64>,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<(GuidingField, MaterialLobes, TrainingReport)> {
    let start = Instant::now();
    let bounds = scene_bounds(scene);
    let field_error = |e: guiding::FieldError| Error::msg(format!("cannot build the guiding cache: {e}"));
    let mut radiance = GuidingField::new(settings.field_config(), bounds).map_err(field_error)?;
    let mut importance = GuidingField::new(settings.importance_config(), bounds).map_err(field_error)?;
    let mut report = TrainingReport::default();
    let cancel = Cancel::current();
    check_cancel(&cancel)?;
    // The lobe tables (`product`) depend on the materials alone: they are fitted beside the
    // passes, whose sequential steps (record creation rounds, radius clamping) leave cores idle.
    let (lobes, passes) = rayon::join(
        || super::lobes_for(scene, settings),
        || -> Result<()> {
            for pass in 0..settings.passes {
                let t0 = Instant::now();
                report.particles.1 += trace(scene, settings, pass, Kind::Importon, &radiance, &importance, &cancel);
                check_cancel(&cancel)?;
                let t1 = Instant::now();
                importance.end_pass();
                let t2 = Instant::now();
                report.particles.0 += trace(scene, settings, pass, Kind::Photon, &importance, &radiance, &cancel);
                check_cancel(&cancel)?;
                let t3 = Instant::now();
                radiance.end_pass();
                if std::env::var_os("PATHGUIDE_DEBUG").is_some() {
                    eprintln!(
                        "pass {pass}: importons {:.2}s, importance end_pass {:.2}s ({} records), photons {:.2}s, radiance end_pass {:.2}s ({} records)",
                        (t1 - t0).as_secs_f64(),
                        (t2 - t1).as_secs_f64(),
                        importance.records().len(),
                        (t3 - t2).as_secs_f64(),
                        t3.elapsed().as_secs_f64(),
                        radiance.records().len()
                    );
                }
                report.passes = pass + 1;
                progress((pass + 1) as f64 / settings.passes as f64);
                // Within a time limit, a pass is not started when, taking as long as this one,
                // it would end past the limit (the first two always run).
                let (elapsed, last) = (start.elapsed().as_secs_f64(), t0.elapsed().as_secs_f64());
                if pass >= 1 && time_limit.is_some_and(|t| elapsed + last > t) {
                    break;
                }
            }
            Ok(())
        },
    );
    passes?;
    let lobes = lobes?;
    drop(importance);
    report.records = radiance.records().len() as u64;
    report.seconds = start.elapsed().as_secs_f64();
    Ok((radiance, lobes, report))
}

/// Trace one pass of `kind` particles, guided by `guide` and depositing into `target`; returns
/// the number of particles deposited. Batches that start after `cancel` is set are skipped.
fn trace(
    scene: &Scene,
    settings: &GuidedSettings,
    pass: u32,
    kind: Kind,
    guide: &GuidingField,
    target: &GuidingField,
    cancel: &Option<Cancel>,
) -> u64 {
    let count = match kind {
        Kind::Importon => settings.importons,
        Kind::Photon => settings.photons,
    };
    if count == 0 || (kind == Kind::Photon && scene.emitters.is_empty()) {
        return 0;
    }
    let stream = mix64(settings.training_seed ^ mix64(((pass as u64) << 1) | (kind == Kind::Photon) as u64));
    (0..count.div_ceil(CHUNK))
        .into_par_iter()
        .map(|chunk| {
            if cancel.as_ref().is_some_and(Cancel::is_cancelled) {
                return 0;
            }
            let mut batch = Vec::new();
            for i in chunk * CHUNK..((chunk + 1) * CHUNK).min(count) {
                let mut sampler = Sampler::from_seed(stream, i);
                let start = match kind {
                    Kind::Importon => {
                        let film = sampler.next_2d();
                        Some((scene.camera.generate_ray(film), Rgb::ONE))
                    }
                    Kind::Photon => emit(scene, &mut sampler, count),
                };
                if let Some((ray, weight)) = start {
                    walk(scene, settings, kind, guide, ray, weight, &mut sampler, &mut batch);
                }
            }
            target.add_particles(&batch);
            batch.len() as u64
        })
        .sum()
}

/// A photon's first ray and flux (emitter chosen by the scene's light sampler).
fn emit(scene: &Scene, sampler: &mut Sampler, count: u64) -> Option<(Ray, Rgb)> {
    let (idx, pmf) = scene.light_sampler.sample(sampler.next_1d())?;
    let u_pos = sampler.next_2d();
    let u_dir = sampler.next_2d();
    let (ray, w) = scene.emitters[idx].sample_ray(&scene.shapes, u_pos, u_dir)?;
    let flux = w / (pmf * count as f32);
    (pmf > 0.0 && crate::spectrum::is_finite(flux) && flux.max_element() > 0.0).then_some((ray, flux))
}

/// The vertices of training particles: [`GuidedBsdf`] with the record the other field has at
/// the vertex (a miss queues one for creation).
struct TrainingGuide<'s> {
    settings: &'s GuidedSettings,
    field: &'s GuidingField,
    mode: TransportMode,
}

impl Strategy for TrainingGuide<'_> {
    type Note = ();
    type Scratch = ();
    type Vertex<'a>
        = GuidedBsdf<'a>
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
    ) -> GuidedBsdf<'a> {
        let n = si.side_normal();
        let guide = if self.settings.guides(bsdf, si.uv, si.wi) {
            match self.field.query_or_create(si.p.to_array(), n.to_array()) {
                Some(r) => Guide::Radiance { frame: frame_of(r.record.frame()), mixture: r.record.mixture() },
                None => Guide::None,
            }
        } else {
            Guide::None
        };
        GuidedBsdf::at(si, bsdf, self.mode, guide, self.settings.bsdf_fraction)
    }
}

/// A particle's deposits and its Russian roulette.
struct Deposits<'b> {
    kind: Kind,
    guide_direct: bool,
    start: Rgb,
    start_lum: f32,
    batch: &'b mut Vec<Particle>,
}

impl Tally<()> for Deposits<'_> {
    const CAMERA: bool = false;

    /// Deposit at every vertex with a non-delta BSDF.
    #[inline(always)]
    fn hit(&mut self, si: &SurfaceInteraction, ray: &Ray, bsdf: &Bsdf, throughput: Rgb, depth: i32) {
        let smooth = bsdf.flags() & flags::SMOOTH != 0;
        // A photon's first hit is direct light, which next-event estimation samples: unless
        // `guide_direct`, the radiance field learns the rest (see the module docs).
        let direct = self.kind == Kind::Photon && depth == 0;
        if smooth && (self.guide_direct || !direct) {
            let w = luminance(throughput);
            if w > 0.0 && w.is_finite() {
                let n = si.side_normal();
                self.batch.push(Particle {
                    position: si.p.to_array(),
                    normal: n.to_array(),
                    direction: (-ray.d).to_array(),
                    weight: w,
                    distance: si.t,
                });
            }
        }
    }

    /// Mitsuba's rule on the throughput relative to the starting weight, which also implements
    /// the lower bound of Vorba's weight window.
    #[inline(always)]
    fn roulette(
        &mut self,
        settings: &PathSettings,
        depth: i32,
        eta: f32,
        throughput: &mut Rgb,
        sampler: &mut Sampler,
    ) -> bool {
        let ratio = luminance(*throughput) / self.start_lum;
        if !(ratio > 0.0) || !ratio.is_finite() {
            return false;
        }
        if depth >= settings.rr_depth {
            let q = (throughput.max_element() / self.start.max_element() * eta * eta).min(0.95);
            if !(q > 0.0) || sampler.next_1d() >= q {
                return false;
            }
            *throughput /= q;
        }
        true
    }
}

/// Follow one particle, depositing at every non-delta vertex.
#[allow(clippy::too_many_arguments)]
fn walk(
    scene: &Scene,
    settings: &GuidedSettings,
    kind: Kind,
    guide_field: &GuidingField,
    ray: Ray,
    start: Rgb,
    sampler: &mut Sampler,
    batch: &mut Vec<Particle>,
) {
    let mode = match kind {
        Kind::Importon => TransportMode::Radiance,
        Kind::Photon => TransportMode::Importance,
    };
    let start_lum = luminance(start);
    if !(start_lum > 0.0) {
        return;
    }
    let strategy = TrainingGuide { settings, field: guide_field, mode };
    let mut tally = Deposits { kind, guide_direct: settings.guide_direct, start, start_lum, batch };
    trace::trace(scene, &settings.path, &strategy, &mut (), &mut tally, ray, start, sampler);
}
