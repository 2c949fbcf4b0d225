//! Integrators and the render driver they share.
//!
//! The driver renders whole passes over the image: in each pass every pixel takes the next
//! `spp_per_pass` samples of its own deterministic streams; tiles are rendered in parallel and
//! merged in a fixed order, so the image depends only on scene, sample count and seed.
//!
//! # Summation order (the merge rule)
//!
//! A pass sums its tiles, in tile order, into a film of its own that starts at zero, and the
//! image is the sum of the pass films in pass order ([`merge_pass_film`]). A pass therefore depends
//! only on its sample range: rendered on its own ([`render_film`] with
//! [`RenderSettings::first_sample`]) it gives the same film bit for bit, and merging such films
//! in pass order from a zero film gives the image of one local render. This is what
//! `pathguide.distributed` relies on: its chunks are the local render's passes
//! ([`sample_passes`]). Before, tiles were added to the image directly; with the box filter the
//! images are unchanged, with wider filters they differ in the last bits (pixels near a tile
//! border sum the same values in another order).

pub mod guided;
pub mod path;
pub mod ppg;
pub mod registry;
pub mod rrs;
pub mod stats;
pub mod trace;

use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::film::{Film, FilmSpec, Image, TileBuffer};
use crate::math::Vec2;
use crate::sampler::Sampler;
use crate::scene::properties::Properties;
use crate::scene::Scene;
use crate::spectrum::{is_finite, Rgb};
use guided::{GuideKind, GuidedSettings, GuidingState};
use path::PathSettings;
use ppg::PpgSettings;

/// `--opt key=value` style overrides of integrator parameters.
pub type Options = Vec<(String, String)>;

/// An integrator, chosen by name.
#[derive(Clone, Debug)]
pub enum Integrator {
    /// Unidirectional path tracing with NEE and MIS (Mitsuba's `path`).
    Path(PathSettings),
    /// Guided path tracing: `vorba` (learnt radiance mixtures) or `product` (their product with
    /// the BSDF's lobe mixtures), after photon/importon training; `guided` (the product, learnt
    /// from the camera paths while rendering).
    Guided(GuidedSettings),
    /// Practical path guiding (Müller et al. 2017): SD-tree learnt from the camera paths of
    /// iterations that double their samples.
    Ppg(PpgSettings),
}

impl Integrator {
    /// Build the integrator `name` from the scene's `<integrator>` properties (used only when
    /// the scene names the same plugin) and command-line overrides (`max_depth` etc.).
    pub fn new(name: &str, scene_props: Option<&Properties>, overrides: &Options) -> Result<Integrator> {
        let entry = registry::entry(name)?;
        let mut props = match scene_props {
            Some(p) if p.plugin == name => p.clone(),
            Some(p) => inherit_path_parameters(p, name)?,
            None => Properties::new(name, Default::default()),
        };
        apply_overrides(&mut props, overrides);
        let integrator = entry.build(&props)?;
        props.check_unused()?;
        Ok(integrator)
    }

    /// Its registry entry.
    pub fn entry(&self) -> &'static registry::IntegratorEntry {
        registry::entry(self.name()).expect("every integrator is registered")
    }

    /// The integrator's name.
    pub fn name(&self) -> &'static str {
        match self {
            Integrator::Path(_) => "path",
            Integrator::Guided(g) => g.kind.name(),
            Integrator::Ppg(_) => "ppg",
        }
    }

    /// Learn the guide this integrator renders with on `scene`, as a render with `settings`
    /// would, and keep it for the inspector ([`crate::inspect`]): `vorba`, `product` and
    /// `guided` their radiance field (`settings.load_guiding` reads a saved one), `ppg` its
    /// SD-tree. `path` has nothing to learn: an error.
    pub fn learn(
        &self,
        scene: &Scene,
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<crate::inspect::LearntField> {
        use crate::inspect::LearntField;
        match self {
            Integrator::Path(_) => Err(Error::msg("the path integrator learns no guiding distribution")),
            Integrator::Guided(g) => {
                Ok(LearntField::new(guided::inspect::TrainedField::learn(scene, g, settings, progress)?))
            }
            Integrator::Ppg(p) => Ok(LearntField::new(ppg::inspect::LearntTree::learn(scene, p, settings, progress)?)),
        }
    }

    /// The guided settings, for integrators that train.
    pub fn guided(&self) -> Option<&GuidedSettings> {
        match self {
            Integrator::Guided(g) => Some(g),
            Integrator::Path(_) | Integrator::Ppg(_) => None,
        }
    }

    /// The roulette and splitting settings of its camera paths (`path`, `vorba`, `product`,
    /// `guided`).
    pub fn rrs(&self) -> Option<&rrs::RrsSettings> {
        match self {
            Integrator::Path(p) => Some(&p.rrs),
            Integrator::Guided(g) => Some(&g.path.rrs),
            Integrator::Ppg(_) => None,
        }
    }

    /// Radiance of one camera sample with ADRRS or EARS (`learnt`), gathering what the sample
    /// teaches into `tile`.
    #[allow(clippy::too_many_arguments)] // each is a distinct role
    fn sample_rrs(
        &self,
        scene: &Scene,
        state: Option<&GuidingState>,
        learnt: &rrs::RrsState,
        film_pos: Vec2,
        sampler: &mut Sampler,
        scratch: &mut guiding::ProductTerms,
        tile: &mut rrs::RrsTile,
    ) -> Rgb {
        let ray = camera_ray(scene, film_pos);
        match self {
            Integrator::Path(s) => learnt.sample(scene, s, &trace::BsdfSampling, &mut (), ray, film_pos, sampler, tile),
            Integrator::Guided(g) => match state {
                Some(state) => {
                    let strategy = guided::path::FrozenGuide { settings: g, state };
                    learnt.sample(scene, &g.path, &strategy, scratch, ray, film_pos, sampler, tile)
                }
                None => Rgb::ZERO,
            },
            Integrator::Ppg(_) => Rgb::ZERO,
        }
    }

    /// Radiance of one camera sample (`scratch`: per-tile memory of the guided vertices).
    #[inline]
    fn sample(
        &self,
        scene: &Scene,
        state: Option<&GuidingState>,
        film_pos: Vec2,
        sampler: &mut Sampler,
        scratch: &mut guiding::ProductTerms,
    ) -> Rgb {
        let ray = camera_ray(scene, film_pos);
        match self {
            Integrator::Path(s) => path::radiance(scene, s, ray, sampler),
            Integrator::Guided(g) => match state {
                Some(state) => guided::path::radiance(scene, g, state, ray, sampler, scratch),
                None => Rgb::ZERO,
            },
            // ppg renders through its own driver (`ppg::render`).
            Integrator::Ppg(_) => Rgb::ZERO,
        }
    }
}

/// The camera ray through film position `film_pos` (in pixels).
#[inline]
pub(crate) fn camera_ray(scene: &Scene, film_pos: Vec2) -> crate::geometry::Ray {
    let w = scene.film.width as f32;
    let h = scene.film.height as f32;
    scene.camera.generate_ray(Vec2::new(film_pos.x / w, film_pos.y / h))
}

/// Properties for integrator `name` when the scene names another one: the parameters every
/// integrator here shares with Mitsuba's `path` (`max_depth`, `rr_depth`, `hide_emitters`) carry
/// over, so that `--integrator vorba` on a scene made for `path` renders the same light paths.
fn inherit_path_parameters(scene: &Properties, name: &str) -> Result<Properties> {
    use crate::scene::properties::Value;
    let mut props = Properties::new(name, Default::default());
    for key in ["max_depth", "rr_depth"] {
        if let Some(v) = scene.int_opt(key)? {
            props.replace(key, Value::Int(v));
        }
    }
    if scene.has("hide_emitters") {
        props.replace("hide_emitters", Value::Bool(scene.bool("hide_emitters", false)?));
    }
    Ok(props)
}

/// Replace or add integrator parameters from `key=value` strings (numbers, booleans, strings).
pub fn apply_overrides(props: &mut Properties, overrides: &Options) {
    use crate::scene::properties::Value;
    for (k, v) in overrides {
        let value = if let Ok(i) = v.parse::<i64>() {
            Value::Int(i)
        } else if let Ok(f) = v.parse::<f64>() {
            Value::Float(f)
        } else if v == "true" || v == "false" {
            Value::Bool(v == "true")
        } else {
            Value::String(v.clone())
        };
        props.replace(k, value);
    }
}

/// Largest accepted sample count per pixel.
pub const MAX_SPP: u32 = 1 << 24;

/// The checks every front end (the CLI's `render` and `bench`, the Python module) makes on a
/// requested sample count, time budget (seconds) and thread count, with the CLI's messages.
pub fn check_budget(spp: Option<i64>, time: Option<f64>, threads: Option<usize>) -> Result<()> {
    if let Some(spp) = spp {
        if spp < 1 || spp > MAX_SPP as i64 {
            return Err(Error::msg(format!("--spp must be between 1 and {MAX_SPP}, got {spp}")));
        }
    }
    if let Some(t) = time {
        if !(t > 0.0 && t.is_finite() && t < 1e7) {
            return Err(Error::msg(format!("--time must be a positive number of seconds, got {t}")));
        }
    }
    if let Some(t) = threads {
        if t == 0 || t > 4096 {
            return Err(Error::msg(format!("--threads must be between 1 and 4096, got {t}")));
        }
    }
    Ok(())
}

/// A flag that stops a render (or a guided training) from another thread.
///
/// Install it for a render with [`Cancel::scope`]: the drivers ([`render`], [`render_observed`],
/// the `ppg` driver, guided training) take the calling thread's flag when they start, stop
/// their parallel work within a tile row (training: a batch of particles) once it is set, and
/// return [`Error`] `"interrupted"` after the pass, never a partial image. Clones share the flag.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

thread_local! {
    static CURRENT_CANCEL: RefCell<Option<Cancel>> = const { RefCell::new(None) };
}

impl Cancel {
    /// A flag that is not set.
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// Ask the render to stop (from any thread).
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Run `f` with this flag as the calling thread's cancellation flag (restored afterwards, also
    /// when `f` panics). Renders started inside `f` on this thread obey it.
    pub fn scope<T>(&self, f: impl FnOnce() -> T) -> T {
        struct Restore(Option<Cancel>);
        impl Drop for Restore {
            fn drop(&mut self) {
                let previous = self.0.take();
                CURRENT_CANCEL.with(|c| *c.borrow_mut() = previous);
            }
        }
        let previous = CURRENT_CANCEL.with(|c| c.borrow_mut().replace(self.clone()));
        let _restore = Restore(previous);
        f()
    }

    /// The calling thread's flag (see [`Cancel::scope`]), if any.
    pub fn current() -> Option<Cancel> {
        CURRENT_CANCEL.with(|c| c.borrow().clone())
    }
}

/// The error of a cancelled render.
pub fn interrupted() -> Error {
    Error::msg("interrupted")
}

/// `Err(interrupted())` once `cancel` is set.
pub(crate) fn check_cancel(cancel: &Option<Cancel>) -> Result<()> {
    match cancel {
        Some(c) if c.is_cancelled() => Err(interrupted()),
        _ => Ok(()),
    }
}

/// How long and how much to render.
#[derive(Clone, Debug)]
pub struct RenderSettings {
    /// Samples per pixel (ignored when a time budget is given).
    pub spp: u32,
    /// Wall-clock budget in seconds: render whole passes until it is spent.
    pub time_budget: Option<f64>,
    /// User seed.
    pub seed: u64,
    /// Samples per pixel of one pass (progress granularity); 0 chooses automatically.
    pub spp_per_pass: u32,
    /// Guided integrators: read the trained field from this file instead of training.
    pub load_guiding: Option<PathBuf>,
    /// Guided integrators: write the trained field to this file.
    pub save_guiding: Option<PathBuf>,
    /// The index of every pixel's first sample: the render draws the random streams of sample
    /// indices `first_sample..first_sample + spp`, exactly those that range would draw in a
    /// render from 0 (a chunk of a distributed render). Not for `ppg`.
    pub first_sample: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            spp: 1,
            time_budget: None,
            seed: 0,
            spp_per_pass: 0,
            load_guiding: None,
            save_guiding: None,
            first_sample: 0,
        }
    }
}

/// What a render produced.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// The image.
    pub image: Image,
    /// Per-pixel variance of `image` (see `Film::develop_variance`).
    pub variance: Image,
    /// Samples per pixel rendered.
    pub spp: u32,
    /// Seconds spent training (guided integrators).
    pub seconds_training: f64,
    /// Seconds spent rendering.
    pub seconds_rendering: f64,
    /// Samples whose radiance was NaN or infinite (dropped, never on the film).
    pub nonfinite_samples: u64,
    /// Bytes used by guiding structures.
    pub guiding_memory_bytes: u64,
    /// Records of the radiance cache (guided integrators).
    pub cache_records: u64,
    /// Training passes run (0 when the field was loaded or the integrator does not train).
    pub training_passes: u32,
    /// After each pass of the kept image: (seconds since the start, samples per pixel so far).
    pub passes: Vec<(f64, u32)>,
    /// ADRRS and EARS: paths and rays per camera sample, and the cache's size.
    pub splitting: Option<rrs::RrsStats>,
}

/// The image as it stood after a pass, for convergence plots.
pub struct Snapshot<'a> {
    /// Seconds since the render started (time spent in observers excluded).
    pub seconds: f64,
    /// Samples per pixel of `image`.
    pub spp: u32,
    /// The image (of the current iteration, for `ppg`).
    pub image: &'a Image,
    /// Whether `image` will be discarded (an earlier `ppg` iteration).
    pub training: bool,
    /// The sums `image` was developed from.
    pub film: &'a Film,
}

/// Receives snapshots; the time it takes is not counted in the render's budget or times.
pub type Observer<'a> = &'a mut dyn FnMut(&Snapshot);

const TILE: u32 = 16;

/// A pixel's samples between two reads of the cancellation flag in [`render_pass`].
const CANCEL_CHECK_SAMPLES: u64 = 64;

/// Share of the progress bar given to training in sample-count mode.
const TRAINING_SHARE: f64 = 0.25;

/// Snapshots are offered to an observer when the sample count has grown by this factor since the
/// last one (evenly spaced points on a log axis), and after the last pass.
const SNAPSHOT_GROWTH: f64 = 1.25;

/// Render `scene` with `integrator`. `progress` receives the fraction done (0..1).
pub fn render(
    scene: &Scene,
    integrator: &Integrator,
    settings: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<RenderOutput> {
    render_observed(scene, integrator, settings, progress, None)
}

/// [`render`], offering the image to `observer` after passes (see [`Snapshot`]).
pub fn render_observed(
    scene: &Scene,
    integrator: &Integrator,
    settings: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
    observer: Option<Observer>,
) -> Result<RenderOutput> {
    if settings.time_budget.is_none() && settings.spp == 0 {
        return Err(Error::msg("spp must be at least 1"));
    }
    let cancel = Cancel::current();
    check_cancel(&cancel)?;
    if settings.load_guiding.is_some() || settings.save_guiding.is_some() {
        integrator.entry().require_cache("--save-guiding and --load-guiding need")?;
    }
    if settings.first_sample != 0 {
        refuse_learnt_rrs(integrator, settings.time_budget.is_some())?;
    }
    if let Integrator::Ppg(p) = integrator {
        if settings.first_sample != 0 {
            return Err(Error::msg("ppg learns while it renders: it cannot render a range of samples alone"));
        }
        return ppg::render::render(scene, p, settings, progress, observer);
    }
    if let Integrator::Guided(g @ GuidedSettings { kind: GuideKind::Guided, .. }) = integrator {
        let (out, learnt) = guided::online::render(scene, g, settings, progress, observer)?;
        if let Some(file) = &settings.save_guiding {
            guided::save_field(&learnt.field, scene, file)?;
        }
        return Ok(out);
    }
    let mut clock = Clock::new();
    // Guided integrators: train (or load) first; the time budget counts the training.
    let mut training_passes = 0;
    let state = match integrator.guided() {
        None => None,
        Some(g) => {
            let state = match &settings.load_guiding {
                Some(file) => {
                    if settings.save_guiding.is_some() {
                        return Err(Error::msg("--save-guiding and --load-guiding exclude each other"));
                    }
                    guided::load_state(file, scene, g)?
                }
                None => {
                    let start = clock.start;
                    let report = |f: f64| match settings.time_budget {
                        Some(b) => progress((start.elapsed().as_secs_f64() / b).min(1.0)),
                        None => progress(TRAINING_SHARE * f),
                    };
                    let limit = g.training_time_limit(settings.time_budget);
                    let (field, lobes, done) = guided::train::train(scene, g, limit, &report)?;
                    training_passes = done.passes;
                    if let Some(file) = &settings.save_guiding {
                        guided::save_field(&field, scene, file)?;
                    }
                    GuidingState::new(&field, g, lobes)
                }
            };
            Some(state)
        }
    };
    let seconds_training = clock.seconds();
    let trained_here = integrator.guided().is_some() && settings.load_guiding.is_none();
    let mut film = Film::new(&scene.film);
    let tiles = tiles(scene);
    let nonfinite = AtomicU64::new(0);
    let mut done_spp = 0u32;
    let mut passes = Vec::new();
    let mut snapshots = Snapshots::new(observer);
    let target_spp = settings.spp;
    let mut pass_spp =
        if settings.time_budget.is_some() && settings.spp_per_pass == 0 { 1 } else { pass_spp(settings) };
    // ADRRS and EARS: a cache learnt over the passes (see `rrs`), and with a time budget the
    // choice between them and throughput roulette (see `rrs::choice`).
    let budget = settings.time_budget.is_some();
    let mut rrs_state = integrator.rrs().filter(|r| r.active(budget)).map(|r| rrs::RrsState::new(scene, *r));
    let mut choice = rrs::choice::Choice::new(
        budget && integrator.rrs().is_some_and(|r| r.active(budget) && r.fallback),
        rrs::choice::LONG_PASSES,
    );
    let pixels = scene.film.width as u64 * scene.film.height as u64;
    loop {
        let kind = if rrs_state.is_some() { choice.next() } else { rrs::choice::PassKind::Plain };
        let this_pass = match settings.time_budget {
            None => pass_spp.min(target_spp - done_spp),
            // The probe runs half as long as the schedule's pass.
            Some(_) if kind == rrs::choice::PassKind::Probe => (pass_spp / 2).max(1),
            Some(_) => pass_spp,
        };
        let pass_start = clock.seconds();
        let samples = settings.first_sample + done_spp as u64..settings.first_sample + (done_spp + this_pass) as u64;
        let per_spp = |clock: &Clock| (clock.seconds() - pass_start) / this_pass as f64;
        match (rrs_state.as_mut(), kind) {
            (Some(rrs), rrs::choice::PassKind::Learnt | rrs::choice::PassKind::Probe) => {
                // The probe renders with the plain loop and only measures its samples' errors.
                let probe = kind == rrs::choice::PassKind::Probe;
                let learnt = &*rrs;
                let buffers = render_pass(
                    scene,
                    &tiles,
                    settings.seed,
                    samples,
                    &nonfinite,
                    || (Box::<guiding::ProductTerms>::default(), rrs::RrsTile::default()),
                    |pos, sampler, (scratch, tile)| {
                        if probe {
                            let l = integrator.sample(scene, state.as_ref(), pos, sampler, scratch);
                            learnt.observe(l, pos, tile);
                            l
                        } else {
                            integrator.sample_rrs(scene, state.as_ref(), learnt, pos, sampler, scratch, tile)
                        }
                    },
                );
                check_cancel(&cancel)?;
                merge_pass_film(&mut film, None, &buffers);
                let pass_tiles = buffers.iter().map(|(_, (_, tile))| tile);
                let spp = done_spp + this_pass;
                if probe {
                    let error = rrs.learn_probe(pass_tiles, film.develop(), spp);
                    let probe = error.map(|error| rrs::choice::PassMeasure { error, seconds_per_spp: per_spp(&clock) });
                    choice.decide(probe, spp);
                } else {
                    let error = rrs.learn(pass_tiles, film.develop(), spp);
                    let seconds_per_spp = per_spp(&clock);
                    choice
                        .learnt_pass(error.map(|error| rrs::choice::PassMeasure { error, seconds_per_spp }), this_pass);
                }
            }
            (rrs, _) => {
                let buffers = render_pass(
                    scene,
                    &tiles,
                    settings.seed,
                    samples,
                    &nonfinite,
                    Box::<guiding::ProductTerms>::default,
                    |pos, sampler, scratch| integrator.sample(scene, state.as_ref(), pos, sampler, scratch),
                );
                check_cancel(&cancel)?;
                merge_pass_film(&mut film, None, &buffers);
                if let Some(rrs) = rrs {
                    rrs.rendered_plain(this_pass as u64 * pixels);
                }
            }
        }
        done_spp += this_pass;
        let elapsed = clock.seconds();
        passes.push((elapsed, done_spp));
        let last = match settings.time_budget {
            None => {
                let f = done_spp as f64 / target_spp as f64;
                progress(if trained_here { TRAINING_SHARE + (1.0 - TRAINING_SHARE) * f } else { f });
                done_spp >= target_spp
            }
            Some(budget) => {
                progress((elapsed / budget).min(1.0));
                let per_spp = (elapsed - pass_start) / this_pass as f64;
                let left = budget - elapsed;
                // Next pass: about a tenth of what is left (a twentieth while the learnt roulette
                // is measured against throughput roulette), never past the budget.
                let share = if choice.deciding() { 0.05 } else { 0.1 };
                pass_spp = ((left * share / per_spp) as u32).clamp(1, (left / per_spp).max(1.0) as u32);
                left < per_spp
            }
        };
        snapshots.offer(&mut clock, &film, done_spp, false, last);
        if last {
            break;
        }
    }
    Ok(RenderOutput {
        image: film.develop(),
        variance: film.develop_variance(),
        spp: done_spp,
        seconds_training,
        seconds_rendering: clock.seconds() - seconds_training,
        nonfinite_samples: nonfinite.load(Ordering::Relaxed),
        guiding_memory_bytes: state.as_ref().map_or(0, |s| s.memory_bytes()),
        cache_records: state.as_ref().map_or(0, |s| s.records()),
        training_passes,
        passes,
        splitting: rrs_state.as_ref().map(rrs::RrsState::stats),
    })
}

/// ADRRS and EARS learn over the passes of one render: its samples cannot be rendered apart
/// (`rrs=auto` without a time budget renders with throughput roulette: it can).
fn refuse_learnt_rrs(integrator: &Integrator, time_budget: bool) -> Result<()> {
    match integrator.rrs() {
        Some(r) if r.active(time_budget) => Err(Error::msg(
            "rrs=adrrs and rrs=ears learn over the passes of one render: its samples cannot be rendered apart",
        )),
        _ => Ok(()),
    }
}

/// Samples per pixel of a pass of the main driver in sample-count mode: `spp_per_pass`, or about
/// 32 progress steps of at least one sample.
fn pass_spp(settings: &RenderSettings) -> u32 {
    if settings.spp_per_pass > 0 {
        settings.spp_per_pass
    } else {
        (settings.spp / 32).max(1)
    }
}

/// The sample ranges of the passes a sample-count render of `settings` (from sample 0) sums in
/// order: the chunks a distributed render renders apart and merges (see the module docs). For a
/// `guided` render from a loaded cache they are its passes too; learning `guided` and `ppg` have
/// no such ranges (their passes depend on what they learnt before) and give an error.
pub fn sample_passes(scene: &Scene, integrator: &Integrator, settings: &RenderSettings) -> Result<Vec<(u64, u64)>> {
    if settings.time_budget.is_some() {
        return Err(Error::msg("a time budget has no fixed passes: give a sample count"));
    }
    if settings.spp == 0 {
        return Err(Error::msg("spp must be at least 1"));
    }
    refuse_learnt_rrs(integrator, false)?;
    let step = match integrator {
        Integrator::Ppg(_) => {
            return Err(Error::msg("ppg learns while it renders: its samples cannot be rendered apart"));
        }
        Integrator::Guided(GuidedSettings { kind: GuideKind::Guided, .. }) => {
            if settings.load_guiding.is_none() {
                return Err(Error::msg(
                    "guided learns while it renders: render its samples apart only from a loaded cache (load_guiding)",
                ));
            }
            guided::online::pass_spp(scene, settings)
        }
        Integrator::Path(_) | Integrator::Guided(_) => pass_spp(settings),
    } as u64;
    let spp = settings.spp as u64;
    Ok((0..spp.div_ceil(step)).map(|k| (k * step, ((k + 1) * step).min(spp))).collect())
}

/// [`render`], also returning the film the image was developed from (its exact sums, for
/// merging with other films: see the module docs). Not for `ppg`, nor for a learning `guided`
/// render, whose image combines several films.
pub fn render_film(
    scene: &Scene,
    integrator: &Integrator,
    settings: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<(RenderOutput, Film)> {
    let single_film = match integrator {
        Integrator::Ppg(_) => false,
        Integrator::Guided(GuidedSettings { kind: GuideKind::Guided, .. }) => settings.load_guiding.is_some(),
        Integrator::Path(_) | Integrator::Guided(_) => true,
    };
    if !single_film {
        return Err(Error::msg(format!(
            "{} learns while it renders: its image is not the sum of one film (use a loaded cache)",
            integrator.name()
        )));
    }
    // The last pass is always offered: its film is the render's.
    let mut last: Option<Film> = None;
    let mut keep = |s: &Snapshot| last = Some(s.film.clone());
    let out = render_observed(scene, integrator, settings, progress, Some(&mut keep))?;
    let film = last.ok_or_else(|| Error::msg("internal error: the render offered no film"))?;
    Ok((out, film))
}

/// Add a pass's tiles to `film` (see the module docs) and, when given, to `also` as well: the
/// tiles are summed in order into a film of the pass (summed once), which is added to both and
/// returned.
pub(crate) fn merge_pass_film<L>(film: &mut Film, also: Option<&mut Film>, buffers: &[(TileBuffer, L)]) -> Film {
    let mut pass = Film::new(&FilmSpec { width: film.width, height: film.height, filter: film.filter });
    for (b, _) in buffers {
        pass.merge(b);
    }
    // Same size by construction.
    let _ = film.merge_film(&pass);
    if let Some(also) = also {
        let _ = also.merge_film(&pass);
    }
    pass
}

/// Wall-clock time of a render, without the time spent in observers.
pub(crate) struct Clock {
    start: Instant,
    paused: Duration,
}

impl Clock {
    pub(crate) fn new() -> Clock {
        Clock { start: Instant::now(), paused: Duration::ZERO }
    }

    /// Seconds counted so far.
    pub(crate) fn seconds(&self) -> f64 {
        self.start.elapsed().saturating_sub(self.paused).as_secs_f64()
    }

    /// Run `f` without counting its time.
    fn paused<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        self.paused += t.elapsed();
        r
    }
}

/// Offers snapshots to an observer at log-spaced sample counts.
pub(crate) struct Snapshots<'a> {
    observer: Option<Observer<'a>>,
    next_spp: u32,
}

impl<'a> Snapshots<'a> {
    pub(crate) fn new(observer: Option<Observer<'a>>) -> Snapshots<'a> {
        Snapshots { observer, next_spp: 0 }
    }

    /// Start counting again (a new `ppg` iteration restarts the image).
    pub(crate) fn restart(&mut self) {
        self.next_spp = 0;
    }

    /// Offer the film after a pass (always when `last`).
    pub(crate) fn offer(&mut self, clock: &mut Clock, film: &Film, spp: u32, training: bool, last: bool) {
        let Some(observer) = self.observer.as_mut() else { return };
        if !(last || spp >= self.next_spp) {
            return;
        }
        self.next_spp = ((spp as f64 * SNAPSHOT_GROWTH).ceil() as u32).max(spp + 1);
        let seconds = clock.seconds();
        clock.paused(|| {
            let image = film.develop();
            observer(&Snapshot { seconds, spp, image: &image, training, film });
        });
    }
}

/// The image's tiles: (x0, y0, width, height).
pub(crate) fn tiles(scene: &Scene) -> Vec<(u32, u32, u32, u32)> {
    let (w, h) = (scene.film.width, scene.film.height);
    (0..h.div_ceil(TILE))
        .flat_map(|ty| (0..w.div_ceil(TILE)).map(move |tx| (tx * TILE, ty * TILE)))
        .map(|(x0, y0)| (x0, y0, TILE.min(w - x0), TILE.min(h - y0)))
        .collect()
}

/// Render the samples `samples` of every pixel of `tiles` in parallel: `sample(film position,
/// sampler, tile-local state)` gives a sample's radiance. Returns each tile's film and local state
/// in tile order (so merging them in order does not depend on the thread count). Non-finite
/// radiance is counted in `nonfinite` and replaced by zero. Once the calling thread's
/// [`Cancel`] flag is set the rest of the pass is skipped (the flag is read before a pixel's
/// first sample and every [`CANCEL_CHECK_SAMPLES`] samples): the caller must check the flag
/// after the pass and drop the result.
pub(crate) fn render_pass<L: Send>(
    scene: &Scene,
    tiles: &[(u32, u32, u32, u32)],
    seed: u64,
    samples: std::ops::Range<u64>,
    nonfinite: &AtomicU64,
    local: impl Fn() -> L + Sync,
    sample: impl Fn(Vec2, &mut Sampler, &mut L) -> Rgb + Sync,
) -> Vec<(TileBuffer, L)> {
    let filter = scene.film.filter;
    let w = scene.film.width;
    let cancel = Cancel::current();
    let cancelled = || cancel.as_ref().is_some_and(Cancel::is_cancelled);
    tiles
        .par_iter()
        .map(|&(x0, y0, tw, th)| {
            let mut tile = TileBuffer::new(x0, y0, tw, th, &filter);
            let mut state = local();
            let mut bad = 0u64;
            'tile: for y in y0..y0 + th {
                for x in x0..x0 + tw {
                    let pixel = (y as u64) * w as u64 + x as u64;
                    for s in samples.clone() {
                        if s % CANCEL_CHECK_SAMPLES == samples.start % CANCEL_CHECK_SAMPLES && cancelled() {
                            break 'tile;
                        }
                        let mut sampler = Sampler::for_pixel_sample(seed, pixel, s);
                        let pos = Vec2::new(x as f32, y as f32) + sampler.next_2d();
                        let mut l = sample(pos, &mut sampler, &mut state);
                        if !is_finite(l) {
                            bad += 1;
                            l = Rgb::ZERO;
                        }
                        tile.add(&filter, pos, l);
                    }
                }
            }
            if bad > 0 {
                nonfinite.fetch_add(bad, Ordering::Relaxed);
            }
            (tile, state)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"<scene version="3.0.0">
        <integrator type="path"><integer name="max_depth" value="6"/></integrator>
        <sensor type="perspective">
            <float name="fov" value="45"/>
            <transform name="to_world"><lookat origin="0,0,4" target="0,0,0" up="0,1,0"/></transform>
            <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
            <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/><rfilter type="box"/></film>
        </sensor>
        <shape type="sphere"><float name="radius" value="1"/><bsdf type="diffuse"/></shape>
        <shape type="rectangle">
            <transform name="to_world"><scale value="0.5"/><translate value="0,2,0"/></transform>
            <emitter type="area"><rgb name="radiance" value="5, 5, 5"/></emitter>
        </shape>
        <emitter type="constant"><rgb name="radiance" value="0.2, 0.2, 0.2"/></emitter>
    </scene>"#;

    /// Render with a flag set from another thread after `delay`; returns the result and how long
    /// after the flag was set the render returned.
    fn cancelled_render(
        integrator: &str,
        options: &[(&str, &str)],
        settings: RenderSettings,
    ) -> (Result<RenderOutput>, f64) {
        let scene = Scene::load_from_str(SCENE, Path::new("."), &[]).unwrap();
        let options: Options = options.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        let integrator = Integrator::new(integrator, Some(&scene.integrator.props), &options).unwrap();
        let cancel = Cancel::new();
        let flag = cancel.clone();
        let delay = Duration::from_millis(300);
        let setter = std::thread::spawn(move || {
            std::thread::sleep(delay);
            flag.cancel();
            Instant::now()
        });
        let result = cancel.scope(|| render(&scene, &integrator, &settings, &|_| ()));
        let returned = Instant::now();
        let set_at = setter.join().unwrap();
        (result, returned.saturating_duration_since(set_at).as_secs_f64())
    }

    use std::path::Path;

    fn assert_interrupted(result: Result<RenderOutput>, latency: f64, what: &str) {
        match result {
            Err(e) => assert_eq!(e.message, "interrupted", "{what}"),
            Ok(out) => panic!("{what}: a cancelled render returned an image ({} spp)", out.spp),
        }
        // A tile row of this small scene takes well under a millisecond; allow for a busy machine.
        assert!(latency < 2.0, "{what}: returned {latency:.2} s after the flag was set");
    }

    #[test]
    fn cancelling_stops_a_path_render() {
        // 2^22 spp at 32x24 would take many minutes.
        let settings = RenderSettings { spp: 1 << 22, ..Default::default() };
        let (result, latency) = cancelled_render("path", &[], settings);
        assert_interrupted(result, latency, "path, spp");
        let settings = RenderSettings { time_budget: Some(1e6), ..Default::default() };
        let (result, latency) = cancelled_render("path", &[], settings);
        assert_interrupted(result, latency, "path, time");
    }

    #[test]
    fn cancelling_stops_guided_training_and_ppg() {
        let settings = RenderSettings { spp: 4, ..Default::default() };
        let (result, latency) = cancelled_render(
            "product",
            &[("passes", "1000"), ("photons", "200000"), ("importons", "200000")],
            settings,
        );
        assert_interrupted(result, latency, "product training");
        let settings = RenderSettings { spp: 1 << 22, ..Default::default() };
        let (result, latency) = cancelled_render("ppg", &[], settings);
        assert_interrupted(result, latency, "ppg");
    }

    /// The bits of an image's values.
    fn bits(image: &Image) -> Vec<u32> {
        image.data.iter().flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect()
    }

    /// A distributed render's chunks (the passes of [`sample_passes`], rendered apart from their
    /// first sample, here in reverse order) merged in pass order give the local image and
    /// variance bit for bit, with a Gaussian filter (whose tiles overlap), for `path` and for
    /// `product` and `guided` from a loaded cache, with the automatic passes and with `chunks`.
    #[test]
    fn passes_rendered_apart_merge_into_the_local_image() {
        let xml = SCENE.replace(r#"<rfilter type="box"/>"#, r#"<rfilter type="gaussian"/>"#);
        let scene = Scene::load_from_str(&xml, Path::new("."), &[]).unwrap();
        let dir = std::env::temp_dir().join(format!("pathguide-chunks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let small: Options = [("passes", "1"), ("photons", "3000"), ("importons", "3000")]
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        for name in ["path", "product", "guided"] {
            let options = if name == "path" { Vec::new() } else { small.clone() };
            let integrator = Integrator::new(name, Some(&scene.integrator.props), &options).unwrap();
            let cache = (name != "path").then(|| {
                let file = dir.join(format!("{name}.pgc"));
                let train = RenderSettings { spp: 4, seed: 1, save_guiding: Some(file.clone()), ..Default::default() };
                render(&scene, &integrator, &train, &|_| ()).unwrap();
                file
            });
            for spp_per_pass in [0, 4] {
                let settings = RenderSettings {
                    spp: 10,
                    seed: 9,
                    spp_per_pass,
                    load_guiding: cache.clone(),
                    ..Default::default()
                };
                let (local, local_film) = render_film(&scene, &integrator, &settings, &|_| ()).unwrap();
                let plain = render(&scene, &integrator, &settings, &|_| ()).unwrap();
                assert!(bits(&plain.image) == bits(&local.image), "{name}: render_film changed the image");
                let passes = sample_passes(&scene, &integrator, &settings).unwrap();
                // `guided` takes up to 64 samples per pixel a pass on its own at this size.
                let automatic_guided = name == "guided" && spp_per_pass == 0;
                assert_eq!(passes.len() == 1, automatic_guided, "{name}: {passes:?}");
                assert_eq!(passes[0].0, 0);
                assert_eq!(passes.last().unwrap().1, 10);
                assert!(passes.windows(2).all(|w| w[0].1 == w[1].0 && w[0].0 < w[0].1), "{name}: {passes:?}");
                let mut films: Vec<Film> = passes
                    .iter()
                    .rev()
                    .map(|&(a, b)| {
                        let chunk = RenderSettings {
                            spp: (b - a) as u32,
                            spp_per_pass: (b - a) as u32,
                            first_sample: a,
                            ..settings.clone()
                        };
                        render_film(&scene, &integrator, &chunk, &|_| ()).unwrap().1
                    })
                    .collect();
                films.reverse();
                let mut merged = Film::new(&scene.film);
                for f in &films {
                    merged.merge_film(f).unwrap();
                }
                let what = format!("{name}, spp_per_pass {spp_per_pass}");
                assert!(merged.to_bytes() == local_film.to_bytes(), "{what}: sums differ");
                assert!(bits(&merged.develop()) == bits(&local.image), "{what}: image differs");
                assert!(bits(&merged.develop_variance()) == bits(&local.variance), "{what}: variance differs");
                if films.len() >= 3 {
                    // Merged in another order the f64 sums round differently somewhere.
                    let mut reversed = Film::new(&scene.film);
                    for f in films.iter().rev() {
                        reversed.merge_film(f).unwrap();
                    }
                    assert!(reversed.to_bytes() != local_film.to_bytes(), "{what}: the order made no difference");
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn sample_passes_refuse_what_cannot_be_split() {
        let scene = Scene::load_from_str(SCENE, Path::new("."), &[]).unwrap();
        let none = Vec::new();
        let ppg = Integrator::new("ppg", None, &none).unwrap();
        let guided = Integrator::new("guided", None, &none).unwrap();
        let settings = RenderSettings { spp: 8, ..Default::default() };
        assert!(sample_passes(&scene, &ppg, &settings).is_err());
        // Learning `guided` has no fixed passes; from a loaded cache it has.
        assert!(sample_passes(&scene, &guided, &settings).is_err());
        let loaded = RenderSettings { load_guiding: Some("x.pgc".into()), ..settings.clone() };
        // 768 pixels: `guided`'s passes take 64 samples per pixel at most, so one pass.
        assert_eq!(sample_passes(&scene, &guided, &loaded).unwrap(), vec![(0, 8)]);
        let timed = RenderSettings { time_budget: Some(1.0), ..settings.clone() };
        let path = Integrator::new("path", None, &none).unwrap();
        assert!(sample_passes(&scene, &path, &timed).is_err());
        // 8 spp in passes of at least one sample, about 32 steps: eight passes of one.
        assert_eq!(sample_passes(&scene, &path, &settings).unwrap(), (0..8).map(|k| (k, k + 1)).collect::<Vec<_>>());
    }

    #[test]
    fn a_flag_that_is_not_set_changes_nothing() {
        let scene = Scene::load_from_str(SCENE, Path::new("."), &[]).unwrap();
        let integrator = Integrator::new("path", Some(&scene.integrator.props), &Vec::new()).unwrap();
        let settings = RenderSettings { spp: 4, seed: 5, ..Default::default() };
        let plain = render(&scene, &integrator, &settings, &|_| ()).unwrap();
        let cancel = Cancel::new();
        let scoped = cancel.scope(|| render(&scene, &integrator, &settings, &|_| ())).unwrap();
        assert_eq!(plain.image, scoped.image);
        // The scope ends with the closure.
        assert!(Cancel::current().is_none());
    }
}
