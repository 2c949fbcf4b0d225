//! The guided integrators: `vorba` (Vorba et al. 2014), `product` (Herholz et al. 2016) and
//! `guided`, pathguide's own product guider that learns from the camera paths it renders
//! ([`online`]; the rest of this paragraph is about the first two).
//!
//! Both train the same way ([`train`]): passes in which importons from the camera, guided by the
//! radiance field, refresh the importance field, and photons from the emitters, guided by the
//! importance field, refresh the radiance field. Rendering then freezes the radiance field and
//! runs a path tracer (next-event estimation with MIS as in `path`) whose vertices sample with
//! [`vertex::GuidedBsdf`]: one-sample MIS of BSDF sampling (probability `bsdf_fraction`) and
//! the guide, the record's learnt mixture (`vorba`) or its product with the material's lobe
//! mixture (`product`). Delta and near-delta lobes, transmissive materials (the guides cover
//! only wi's hemisphere, see [`GuidedSettings::guides`]) and vertices without a record use BSDF
//! sampling alone.
//!
//! # Parameters (integrator XML properties and `--opt key=value`)
//!
//! The option tables below the settings (listed by `pathguide integrators`) give the same
//! names and defaults, checked against `from_props` by the registry's tests; here is why.
//!
//! | name | default | meaning |
//! |---|---|---|
//! | `max_depth`, `rr_depth`, `hide_emitters` | -1, 5, false | as `path` (training uses the same depth limit) |
//! | `passes` | 10 | training passes (Vorba's code default) |
//! | `photons` | 100000 | photons traced per pass |
//! | `importons` | 100000 | importons traced per pass |
//! | `bsdf_fraction` | 0.5 | probability of BSDF sampling at a guided vertex (Vorba's c) |
//! | `components` | 8 | Gaussian components per radiance mixture (1..=16) |
//! | `reduced_components` | 4 | components of the reduced radiance mixture for products (1..=4) |
//! | `reduction_bound` | 0.001 | Runnalls KL bound below which components are merged further |
//! | `bsdf_components` | 2 | most components per BSDF lobe mixture (1..=8; a table bin keeps the fewest within 0.01 nats of the best fit). On cbox-glossy 2 gave the same relMSE as 4 or 8 (5.46e−3, 5.49e−3, 5.61e−3 trimmed, 64 spp) for 70 % of the render time of 8: the product costs K_light × K_bsdf pairs per vertex |
//! | `near_delta_roughness` | 0.05 | purely specular lobes smoother than this use BSDF sampling alone |
//! | `guide_depth` | -1 | camera-path vertices after this many scattering events use BSDF sampling alone (1: only where camera rays hit; 0: none is guided; -1: every vertex is guided; `auto` is accepted and means -1 here, only `guided` chooses). A guided vertex costs about the same at any depth, but on five of the seven shared scenes almost all of the per-sample gain comes from the first one or two (docs/RESULTS.md, "Guiding the first bounces only") |
//! | `training_seed` | 0 | seed of the training passes (independent of the render seed) |
//! | `guide_direct` | false | the radiance field learns direct light too (photons deposit at their first hit); by default it learns the light NEE does not sample (see `train`) |
//! | `record_size` | 0.02 | the unit of validity radii as a fraction of the scene's bounding-box diagonal (Vorba's `globalSizeMult`, 0.01 in his code); radii range over [0.1, 1] of it. With 1e5 photons per pass, 0.01 gave records of ~50 particles (undersampled) and 3.5× the records of 0.02; 0.02 gave lower relMSE (cbox-glossy vorba 6.29e−3 vs 6.90e−3 trimmed, 64 spp), a third of the memory and faster lookups |
//! | `fit_sweeps` | 10 | most sweeps of the batch EM fit of a new record (Vorba: 250; it stops earlier at a relative log-likelihood change below 1e−3). The refreshes of later passes continue the same statistics, so the first fit matters little: on cbox-glossy 8 and 250 sweeps gave the same relMSE (0.0178 vs 0.0180 trimmed at 32 spp) while training took 9.9 s instead of 22.7 s |
//! | `max_training_fraction` | 0.15 | with `--time`: a training pass is not started when, taking as long as the previous one, it would end past this share of the budget (the first two passes always run) |
//! | `importance_components` | 4 | Gaussian components per importance mixture (the field that only guides the photons) |
//! | `importance_fit_sweeps` | 3 | most sweeps of the batch EM fit of a new importance record |
//! | `importance_record_size` | `record_size` | the unit of the importance field's validity radii |
//! | `min_record_radius` | 0.1 | the smallest validity radius, as a fraction of the unit `record_size` (Vorba's `cache.minRadius`) |
//! | `knn` | 250 | training samples (photons) whose nearest neighbours give a new record its radius, and that refresh it (Vorba's `particles.knn`; 1..=1000) |
//! | `parallax` | false | parallax compensation of the training samples: a sample of known distance is fitted by the direction from the record's centre to the point it came from (see `guiding::FieldConfig::parallax`; not in Vorba's method) |
//!
//! `guided` reads the same parameters with other defaults, and one more:
//!
//! | name | default for `guided` | meaning |
//! |---|---|---|
//! | `photons` | 0 | photons per seeding pass; 0: no photon passes, the field learns from the camera paths alone. Measured at equal time (`pathguide render SCENE --integrator guided --time 60 --threads 2 [--opt photons=100000]`, one run each, trimmed noise-corrected relMSE, 0 vs 100000): cbox-glossy 9.58e−4 vs 9.90e−4, living-room 4.10e−2 vs 4.90e−2, caustic-glass 5.47e−3 vs 4.27e−3, rings 3.14e−3 vs 3.00e−3: photons help where small lights make caustics that camera paths rarely find (1.28× on caustic-glass) and cost the window-lit room 1.19× (photons that land outside, and 3.6 s more training); neither default wins everywhere, so the field learns from camera paths alone unless asked |
//! | `passes` | 3 if `photons` > 0, else 0 | photon/importon passes of Vorba's training that seed the field before rendering |
//! | `importons` | `photons` | importons per seeding pass |
//! | `guide_direct` | false | the camera-path samples include the light of emitters hit by a vertex's own direction (MIS-weighted); by default that is left to next-event estimation, as in `vorba` |
//! | `guide_environment` | true | the camera-path samples include the environment's light reached by a vertex's own direction (MIS-weighted), even without `guide_direct`: next-event estimation samples the whole environment, and in an interior lit through windows most of its samples are occluded |
//! | `combine` | `inverse_variance` | how the iterations' images make the result: `inverse_variance` weights, or `last` (the last iteration alone, ppg's rule) |
//! | `knn` and `record_size` | 1000 and 0.04 | fewer, larger records, each fitted from more samples, and a field that stays in the processor's caches: the lookup is most of what a guided vertex costs (docs/PERFORMANCE.md). Measured at equal time (`pathguide bench scenes/{cbox,cbox-glossy,living-room,veach-mis,caustic-glass,rings}/scene.xml --integrators path,guided --time 30 --threads 2`, the same binary with 250 and 0.02 and then with these; equal-time speed-up over `path`, trimmed noise-corrected relMSE): cbox 0.56× → 0.68×, cbox-glossy 0.82× → 1.11×, living-room 1.18× → 1.18×, veach-mis 0.39× → 0.39×, caustic-glass 0.73× → 0.75×, rings 0.56× → 0.58×; records 6,699 → 1,773 and memory 2.5 → 0.7 MB on cbox-glossy. The per-sample gain rose on cbox (1.47 → 1.58) and cbox-glossy (2.19 → 2.25), fell on caustic-glass (1.67 → 1.54), and the cost ratio fell everywhere but veach-mis and living-room (cbox-glossy 2.23 → 1.69) |
//! | `min_record_radius` | 0.01 | camera-path samples are dense where the camera looks: records there take the radius of their `knn` nearest samples down to 1/100 of the unit (4e−4 of the scene's diagonal) instead of 1/10, so the scene's bounds (a large floor) no longer set the smallest record. Measured (with `knn` 250 and `record_size` 0.02, before those defaults changed): the same fields on cbox-glossy and living-room (no record reached either floor); on scenes/rings (a 40 × 40 floor, diagonal 57) 7 % more records and the same error (trimmed, noise-corrected relMSE at 64 spp over seeds 0–2: 3.65e−2 vs 3.67e−2 with 0.1). The floor record beside the gold ring has radius 0.21 (`product`'s photon-trained one: 0.45) |
//! | `parallax` | false | as for `vorba`: measured, compensation gave `guided` no lower error and costs learning time. On scenes/rings, at the floor pixel (105, 85) beside the gold ring, it raised the learnt radiance's correlation with the brute-force indirect light from 0.03 to 0.23 (`pathguide inspect`, 64 spp): the records near the rings see the rings' reflected light where it is instead of smeared over the directions it spans across the record. But the image error did not move: trimmed, noise-corrected relMSE at 64 spp over seeds 0–2, 3.67e−2 off vs 3.69e−2 on (rings), 7.49e−3 vs 7.50e−3 (cbox-glossy); and on living-room at 60 s learning took 3.91 s instead of 3.51 s, for 151 spp instead of 155 (3.84e−2 vs 3.82e−2). Compensation at the record's centre only moves the error to the query points away from it; Open PGL and Ruppert et al. 2020 also warp the mixture to each query point, which is not built |
//! | `selection` | `learnt` | `learnt`: the probability of BSDF sampling is learnt per record (Adam on the KL divergence, Müller et al. 2019), starting from `bsdf_fraction`; `fixed`: `bsdf_fraction` everywhere |
//! | `rrs` | `auto` | Russian roulette and splitting ([`crate::integrator::rrs`]): `auto` is EARS in the passes that record no training samples when there is a time budget, measured once against throughput roulette (`rrs_fallback`), and throughput roulette with a sample count. Measured (`pathguide bench SCENES --integrators guided --time T --threads 2 [--opt rrs=ears]`, seven shared scenes, one run each, trimmed noise-corrected relMSE): EARS with the choice over throughput roulette, geometric mean 1.11 at 30 s and 1.18 at 60 s, worst 0.95× and 0.90× (cbox, fallen back), best 1.38× and 1.78× (lamp-room); against `path` at 60 s the geometric mean went from 0.88 to 1.04 |
//! | `fallback` | false | with `--time`: compare guided and unguided sampling at equal time while training, and render the rest of the budget unguided where guiding is less efficient. Off: the low-spp estimate falls back on cbox-glossy and living-room, where guiding wins (measurements in [`online`]) |
//! | `guide_depth` | `auto` | with `--time`, how many bounces are guided (none, 1, 2, 3 or all) is chosen per render from a per-depth measure of what guiding removes from the training paths' variance and the render's own timing of a guided vertex against an unguided probe (see [`online`] and [`depth`]); with `--spp` or a loaded field every vertex is guided. At 60 s on the seven shared scenes it lifted the geometric mean of the equal-time speed-up over `path` from 1.10 (every vertex) to 1.24, the worst scene from 0.71× to 0.90× (caustic-glass), choosing no guiding on veach-mis, caustic-glass and rings, K = 2 on cbox and every depth elsewhere (docs/RESULTS.md, "Choosing the guide depth per render") |
//!
//! For `guided`, `max_training_fraction` bounds the time spent learning (not the rendering of its
//! training iterations, whose samples are kept; see [`online`]), and the seeding passes with
//! `photons` > 0.
//!
//! `PATHGUIDE_DEBUG=1` in the environment prints the time and record count of every training
//! pass on stderr (`guided`: also the records' learnt BSDF probabilities, counted in tenths,
//! at every freeze, and each choice of `guide_depth=auto` with the gains, guided vertices and
//! efficiencies it was made from).
//!
//! The rendered image is unbiased for any trained field: the guide only changes the sampling
//! density, and the estimator divides by the exact density of the procedure it runs.

pub mod depth;
pub mod inspect;
pub mod lobes;
pub mod online;
pub mod path;
#[cfg(test)]
mod tests;
pub mod train;
pub mod vertex;

use std::path::Path;

use guiding::{FieldConfig, FrozenField, FrozenMixture, GuidingField};

use crate::error::{Error, Result};
use crate::scene::properties::Properties;
use crate::scene::Scene;
use lobes::{LobeConfig, MaterialLobes};

use super::path::PathSettings;
use super::registry::{OptionDefault, OptionSpec};

/// Which guide the render-time vertices sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuideKind {
    /// The learnt incident-radiance mixture (Vorba et al. 2014).
    Vorba,
    /// Its product with the BSDF lobe mixture (Herholz et al. 2016).
    Product,
    /// The product, learnt from the rendered camera paths ([`online`]).
    Guided,
}

impl GuideKind {
    /// The integrator's name.
    pub fn name(self) -> &'static str {
        match self {
            GuideKind::Vorba => "vorba",
            GuideKind::Product => "product",
            GuideKind::Guided => "guided",
        }
    }

    /// Whether the vertices sample the product with the BSDF lobe mixtures.
    pub fn uses_lobes(self) -> bool {
        match self {
            GuideKind::Vorba => false,
            GuideKind::Product | GuideKind::Guided => true,
        }
    }
}

/// How `guided` combines the images of its iterations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Combine {
    /// Inverse-variance weights (see [`online`]).
    InverseVariance,
    /// The last iteration alone (ppg's rule).
    Last,
}

/// Parameters `vorba`, `product` and `guided` share, with the same defaults (see
/// [`super::registry`]; the module doc tells why these values).
pub const SHARED_OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "bsdf_fraction",
        default: OptionDefault::Value("0.5"),
        doc: "probability of BSDF sampling at a guided vertex (Vorba's c; `guided`: where the learnt selection starts)",
    },
    OptionSpec {
        name: "components",
        default: OptionDefault::Value("8"),
        doc: "Gaussian components per radiance mixture (1..=16)",
    },
    OptionSpec {
        name: "reduced_components",
        default: OptionDefault::Value("4"),
        doc: "components of the reduced radiance mixture for products (1..=4)",
    },
    OptionSpec {
        name: "reduction_bound",
        default: OptionDefault::Value("0.001"),
        doc: "Runnalls KL bound below which components are merged further",
    },
    OptionSpec {
        name: "bsdf_components",
        default: OptionDefault::Value("2"),
        doc: "most components per BSDF lobe mixture (1..=8)",
    },
    OptionSpec {
        name: "near_delta_roughness",
        default: OptionDefault::Value("0.05"),
        doc: "purely specular lobes smoother than this use BSDF sampling alone",
    },
    OptionSpec {
        name: "training_seed",
        default: OptionDefault::Value("0"),
        doc: "seed of the training (independent of the render seed)",
    },
    OptionSpec {
        name: "max_training_fraction",
        default: OptionDefault::Value("0.15"),
        doc: "with --time: the share of the budget after which training stops",
    },
    OptionSpec {
        name: "fit_sweeps",
        default: OptionDefault::Value("10"),
        doc: "most sweeps of the batch EM fit of a new record",
    },
    OptionSpec {
        name: "importance_components",
        default: OptionDefault::Value("4"),
        doc: "Gaussian components per importance mixture (the field that guides photons)",
    },
    OptionSpec {
        name: "importance_fit_sweeps",
        default: OptionDefault::Value("3"),
        doc: "most sweeps of the batch EM fit of a new importance record",
    },
    OptionSpec {
        name: "importance_record_size",
        default: OptionDefault::Rule("same as record_size"),
        doc: "unit of the importance field's validity radii",
    },
    OptionSpec {
        name: "parallax",
        default: OptionDefault::Value("false"),
        doc: "parallax compensation of the training samples",
    },
    OptionSpec {
        name: "guide_direct",
        default: OptionDefault::Value("false"),
        doc: "the radiance field learns direct light too (by default it is left to next-event estimation)",
    },
];

/// Parameters of the photon-trained `vorba` and `product`, with their defaults.
pub const TRAINED_OPTIONS: &[OptionSpec] = &[
    OptionSpec { name: "passes", default: OptionDefault::Value("10"), doc: "training passes" },
    OptionSpec { name: "photons", default: OptionDefault::Value("100000"), doc: "photons traced per training pass" },
    OptionSpec {
        name: "importons",
        default: OptionDefault::Value("100000"),
        doc: "importons traced per training pass",
    },
    OptionSpec {
        name: "record_size",
        default: OptionDefault::Value("0.02"),
        doc: "unit of the validity radii, as a fraction of the scene's bounding-box diagonal",
    },
    OptionSpec {
        name: "knn",
        default: OptionDefault::Value("250"),
        doc: "training samples whose nearest neighbours give a new record its radius (1..=1000)",
    },
    OptionSpec {
        name: "min_record_radius",
        default: OptionDefault::Value("0.1"),
        doc: "smallest validity radius, as a fraction of the unit `record_size`",
    },
    OptionSpec {
        name: "guide_depth",
        default: OptionDefault::Value("-1"),
        doc: "camera-path vertices after this many scattering events use BSDF sampling alone (-1: every vertex is guided; auto: as -1)",
    },
];

/// Parameters of the camera-path-trained `guided`, with its defaults.
pub const ONLINE_OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "photons",
        default: OptionDefault::Value("0"),
        doc: "photons per seeding pass; 0: the field learns from the camera paths alone",
    },
    OptionSpec {
        name: "passes",
        default: OptionDefault::Rule("3 if photons > 0, else 0"),
        doc: "photon/importon passes that seed the field before rendering",
    },
    OptionSpec {
        name: "importons",
        default: OptionDefault::Rule("same as photons"),
        doc: "importons per seeding pass",
    },
    OptionSpec {
        name: "record_size",
        default: OptionDefault::Value("0.04"),
        doc: "unit of the validity radii, as a fraction of the scene's bounding-box diagonal",
    },
    OptionSpec {
        name: "knn",
        default: OptionDefault::Value("1000"),
        doc: "camera-path samples whose nearest neighbours give a new record its radius (1..=1000)",
    },
    OptionSpec {
        name: "min_record_radius",
        default: OptionDefault::Value("0.01"),
        doc: "smallest validity radius, as a fraction of the unit `record_size`",
    },
    OptionSpec {
        name: "guide_environment",
        default: OptionDefault::Value("true"),
        doc: "the camera-path samples include the environment light a vertex's own direction reaches",
    },
    OptionSpec {
        name: "combine",
        default: OptionDefault::Value("inverse_variance"),
        doc: "how the iterations' images make the result: inverse_variance, or last",
    },
    OptionSpec {
        name: "selection",
        default: OptionDefault::Value("learnt"),
        doc: "learnt: the probability of BSDF sampling is learnt per record (Adam); fixed: `bsdf_fraction`",
    },
    OptionSpec {
        name: "fallback",
        default: OptionDefault::Value("false"),
        doc: "with --time: render unguided where guiding measures less efficient",
    },
    OptionSpec {
        name: "guide_depth",
        default: OptionDefault::Value("auto"),
        doc: "camera-path vertices after this many scattering events use BSDF sampling alone (-1: every vertex is guided; auto: chosen per render with --time, else -1)",
    },
];

/// Which camera-path vertices a guide samples (`guide_depth`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuideDepth {
    /// Every vertex (`-1`).
    Every,
    /// The vertices after fewer than this many scattering events (`0`: none, `1`: where camera
    /// rays hit).
    Below(i32),
    /// `guided` with a time budget chooses the depth per render ([`depth`]); elsewhere (`vorba`,
    /// `product`, a sample count, a loaded field) every vertex is guided.
    Auto,
}

impl GuideDepth {
    /// Whether a vertex after `depth` scattering events is guided.
    #[inline(always)]
    pub fn guides(self, depth: i32) -> bool {
        match self {
            GuideDepth::Every | GuideDepth::Auto => true,
            GuideDepth::Below(k) => depth < k,
        }
    }
}

/// Settings of the guided integrators.
#[derive(Clone, Debug, PartialEq)]
pub struct GuidedSettings {
    /// `vorba` or `product`.
    pub kind: GuideKind,
    /// Depth, Russian roulette and emitter visibility, as `path`.
    pub path: PathSettings,
    /// Training passes.
    pub passes: u32,
    /// Photons per pass.
    pub photons: u64,
    /// Importons per pass.
    pub importons: u64,
    /// Probability of BSDF sampling at a guided vertex.
    pub bsdf_fraction: f32,
    /// Components per radiance mixture.
    pub components: usize,
    /// Components of the reduced radiance mixture.
    pub reduced_components: usize,
    /// Reduction KL bound.
    pub reduction_bound: f32,
    /// Most components per BSDF lobe mixture.
    pub bsdf_components: usize,
    /// Specular lobes smoother than this are not guided.
    pub near_delta_roughness: f32,
    /// Which camera-path vertices are guided.
    pub guide_depth: GuideDepth,
    /// Seed of the training passes.
    pub training_seed: u64,
    /// With a time budget, the share of it after which training stops.
    pub max_training_fraction: f32,
    /// Most sweeps of a new record's batch fit.
    pub fit_sweeps: u32,
    /// Components per importance mixture (the field that guides photons).
    pub importance_components: usize,
    /// Most sweeps of a new importance record's batch fit.
    pub importance_fit_sweeps: u32,
    /// Unit of the importance field's validity radii, as a fraction of the scene's diagonal.
    pub importance_record_size: f32,
    /// Unit of the validity radii, as a fraction of the scene's diagonal.
    pub record_size: f32,
    /// Smallest validity radius, as a fraction of the unit `record_size` (Vorba: 0.1).
    pub min_record_radius: f32,
    /// Training samples whose nearest neighbours set a record's radius (Vorba: 250).
    pub knn: usize,
    /// Parallax compensation of the training samples (see [`FieldConfig::parallax`]).
    pub parallax: bool,
    /// The radiance field learns direct light too.
    pub guide_direct: bool,
    /// `guided`: the radiance field learns the environment's direct light (even without
    /// `guide_direct`).
    pub guide_environment: bool,
    /// `guided`: how the iterations' images are combined.
    pub combine: Combine,
    /// `guided`: the probability of BSDF sampling is learnt per record.
    pub learn_selection: bool,
    /// `guided`, with a time budget: compare guided and unguided sampling at equal time during
    /// training and render the rest unguided where guiding does not pay.
    pub fallback: bool,
}

impl GuidedSettings {
    /// Read the settings of `kind` from integrator properties.
    pub fn from_props(kind: GuideKind, props: &Properties) -> Result<GuidedSettings> {
        // Roulette and splitting by the cache (`guided`: in the passes that record no training
        // samples, see `online`).
        // `guided`: EARS where a time budget lets it be measured against throughput roulette.
        let rrs_default = if kind == GuideKind::Guided { "auto" } else { "throughput" };
        let path = PathSettings::from_props(props)?.with_rrs(props, rrs_default)?;
        let int_in = |name: &str, default: i64, lo: i64, hi: i64| -> Result<i64> {
            let v = props.int(name, default)?;
            if !(lo..=hi).contains(&v) {
                return Err(props.error(name, format!("must be between {lo} and {hi}")));
            }
            Ok(v)
        };
        // `guided` learns from its camera paths; photons only seed it when asked for.
        let online = kind == GuideKind::Guided;
        let photons = int_in("photons", if online { 0 } else { 100_000 }, 0, 1 << 32)? as u64;
        let passes = int_in(
            "passes",
            if online && photons == 0 {
                0
            } else if online {
                3
            } else {
                10
            },
            0,
            10_000,
        )? as u32;
        let importons = int_in("importons", if online { photons as i64 } else { 100_000 }, 0, 1 << 32)? as u64;
        let components = int_in("components", 8, 1, guiding::MAX_COMPONENTS as i64)? as usize;
        let reduced_components = int_in("reduced_components", 4, 1, REDUCED_CAPACITY as i64)? as usize;
        let bsdf_components = int_in("bsdf_components", 2, 1, guiding::MAX_LOBE_COMPONENTS as i64)? as usize;
        let training_seed = int_in("training_seed", 0, 0, i64::MAX)? as u64;
        let fit_sweeps = int_in("fit_sweeps", 10, 1, 10_000)? as u32;
        let importance_components = int_in("importance_components", 4, 1, guiding::MAX_COMPONENTS as i64)? as usize;
        let importance_fit_sweeps = int_in("importance_fit_sweeps", 3, 1, 10_000)? as u32;
        let bsdf_fraction = props.float("bsdf_fraction", 0.5)?;
        if !(bsdf_fraction > 0.0 && bsdf_fraction <= 1.0) {
            return Err(props.error("bsdf_fraction", "must be in (0, 1]"));
        }
        let reduction_bound = props.float("reduction_bound", 1e-3)?;
        if !(reduction_bound >= 0.0 && reduction_bound.is_finite()) {
            return Err(props.error("reduction_bound", "must be finite and non-negative"));
        }
        let record_size = props.float("record_size", if online { 0.04 } else { 0.02 })?;
        let knn = int_in("knn", if online { 1000 } else { 250 }, 1, 1000)? as usize;
        if !(record_size > 0.0 && record_size <= 1.0) {
            return Err(props.error("record_size", "must be in (0, 1]"));
        }
        let importance_record_size = props.float("importance_record_size", record_size)?;
        if !(importance_record_size > 0.0 && importance_record_size <= 1.0) {
            return Err(props.error("importance_record_size", "must be in (0, 1]"));
        }
        let min_record_radius = props.float("min_record_radius", if online { 0.01 } else { 0.1 })?;
        if !(min_record_radius > 0.0 && min_record_radius <= 1.0) {
            return Err(props.error("min_record_radius", "must be in (0, 1]"));
        }
        let max_training_fraction = props.float("max_training_fraction", 0.15)?;
        if !(max_training_fraction > 0.0 && max_training_fraction <= 1.0) {
            return Err(props.error("max_training_fraction", "must be in (0, 1]"));
        }
        let near_delta_roughness = props.float("near_delta_roughness", 0.05)?;
        if !(near_delta_roughness >= 0.0 && near_delta_roughness.is_finite()) {
            return Err(props.error("near_delta_roughness", "must be finite and non-negative"));
        }
        let guide_depth = match props.string_opt("guide_depth") {
            Ok(Some(s)) if s == "auto" => GuideDepth::Auto,
            Ok(Some(s)) => return Err(props.error("guide_depth", format!("'{s}' is not auto, -1 or a depth"))),
            // Not given: `guided` chooses, the others guide every vertex.
            _ if online && !props.has("guide_depth") => GuideDepth::Auto,
            // Given, not a string: a number.
            _ => match props.int("guide_depth", -1)? {
                -1 => GuideDepth::Every,
                k if k >= 0 => GuideDepth::Below(k.min(i32::MAX as i64) as i32),
                _ => return Err(props.error("guide_depth", "must be auto, -1 (every vertex) or at least 0")),
            },
        };
        Ok(GuidedSettings {
            kind,
            path,
            passes,
            photons,
            importons,
            bsdf_fraction,
            components,
            reduced_components,
            reduction_bound,
            bsdf_components,
            near_delta_roughness,
            guide_depth,
            training_seed,
            max_training_fraction,
            fit_sweeps,
            importance_components,
            importance_fit_sweeps,
            importance_record_size,
            record_size,
            min_record_radius,
            knn,
            parallax: props.bool("parallax", false)?,
            guide_direct: props.bool("guide_direct", false)?,
            guide_environment: online && props.bool("guide_environment", true)?,
            combine: if online {
                match props.string("combine", "inverse_variance")?.as_str() {
                    "inverse_variance" => Combine::InverseVariance,
                    "last" => Combine::Last,
                    other => {
                        return Err(props.error("combine", format!("'{other}' is not one of inverse_variance, last")))
                    }
                }
            } else {
                Combine::Last
            },
            learn_selection: online
                && match props.string("selection", "learnt")?.as_str() {
                    "learnt" => true,
                    "fixed" => false,
                    other => return Err(props.error("selection", format!("'{other}' is not one of learnt, fixed"))),
                },
            fallback: online && props.bool("fallback", false)?,
        })
    }

    /// Whether a vertex of `bsdf` at `uv` with direction `wi` (shading frame) is guided: it has
    /// a non-delta lobe, no transmission, and is not a purely specular lobe smoother than
    /// `near_delta_roughness`.
    ///
    /// Transmissive materials are not guided: the guide is a mixture over the hemisphere on
    /// `wi`'s side, so it can never propose the transmitted directions (and misses the narrow
    /// internal reflections inside glass). Every BSDF sample there would carry 1/c, and along a
    /// path through k such vertices these factors multiply: unbiased, but the second moment grows
    /// as (1/c)^k. On a rough-glass caustic scene (scenes/caustic-glass) that made `vorba`'s plain
    /// relMSE at 32 spp 1.29 (c = 0.5) against `path`'s 0.257; without guiding the glass it is
    /// 0.185.
    #[inline]
    pub fn guides(&self, bsdf: &crate::bsdf::Bsdf, uv: crate::math::Vec2, wi: crate::math::Vec3) -> bool {
        use crate::bsdf::flags;
        let f = bsdf.flags();
        f & flags::SMOOTH != 0
            && f & (flags::GLOSSY_TRANSMISSION | flags::DIFFUSE_TRANSMISSION) == 0
            && lobes::specular_roughness(bsdf, uv, wi) >= self.near_delta_roughness
    }

    /// Whether a camera-path vertex after `depth` scattering events is guided (`guide_depth`;
    /// `auto` guides every depth here, see [`GuideDepth::Auto`]).
    #[inline(always)]
    pub fn guides_depth(&self, depth: i32) -> bool {
        self.guide_depth.guides(depth)
    }

    /// The training's time limit under a render's time budget: `max_training_fraction` of it.
    pub fn training_time_limit(&self, budget: Option<f64>) -> Option<f64> {
        budget.map(|b| b * self.max_training_fraction as f64)
    }

    /// The guiding library's field configuration for these settings.
    pub fn field_config(&self) -> FieldConfig {
        let mut config = FieldConfig::default();
        config.em.components = self.components;
        config.em.max_sweeps = self.fit_sweeps;
        config.size_mult = self.record_size;
        config.min_radius = self.min_record_radius;
        config.knn = self.knn;
        config.parallax = self.parallax;
        config.reduce_components = self.reduced_components;
        config.reduce_tau = self.reduction_bound;
        config.seed = self.training_seed;
        config
    }

    /// The field configuration of the importance field, which guides the photons.
    pub fn importance_config(&self) -> FieldConfig {
        let mut config = self.field_config();
        config.em.components = self.importance_components;
        config.em.max_sweeps = self.importance_fit_sweeps;
        config.size_mult = self.importance_record_size;
        config
    }

    /// The lobe-table configuration for these settings.
    pub fn lobe_config(&self) -> LobeConfig {
        LobeConfig { components: self.bsdf_components, ..LobeConfig::default() }
    }
}

/// Capacity of the reduced radiance mixtures rendering keeps for `product`.
pub const REDUCED_CAPACITY: usize = 4;

/// What rendering reads: the frozen radiance field and, for `product`, the lobe tables.
#[derive(Debug)]
pub struct GuidingState {
    /// `vorba`: the learnt radiance mixtures.
    pub learnt: Option<FrozenField<{ guiding::MAX_COMPONENTS }>>,
    /// `product`: the reduced radiance mixtures.
    pub reduced: Option<FrozenField<REDUCED_CAPACITY>>,
    /// BSDF lobe tables (`product` only; empty for `vorba`).
    pub lobes: MaterialLobes,
}

impl GuidingState {
    /// Freeze a trained radiance field for `settings.kind`, with the lobe tables (`product`).
    pub fn new(field: &GuidingField, settings: &GuidedSettings, lobes: MaterialLobes) -> GuidingState {
        match settings.kind {
            GuideKind::Vorba => {
                GuidingState { learnt: Some(field.freeze(FrozenMixture::Learnt)), reduced: None, lobes }
            }
            GuideKind::Product | GuideKind::Guided => {
                GuidingState { learnt: None, reduced: Some(field.freeze(FrozenMixture::Reduced)), lobes }
            }
        }
    }

    /// Bytes held by the guiding structures used for rendering.
    pub fn memory_bytes(&self) -> u64 {
        let field = self.learnt.as_ref().map_or(0, |f| f.memory_bytes())
            + self.reduced.as_ref().map_or(0, |f| f.memory_bytes());
        (field + self.lobes.memory_bytes()) as u64
    }

    /// Records in the radiance field.
    pub fn records(&self) -> u64 {
        (self.learnt.as_ref().map_or(0, |f| f.len()) + self.reduced.as_ref().map_or(0, |f| f.len())) as u64
    }
}

/// First bytes of a guiding cache file: the magic, then a format version.
const CACHE_MAGIC: &[u8; 8] = b"PGCACHE\0";
const CACHE_VERSION: u32 = 1;

/// A fingerprint of the scene's geometry and materials layout (bounds, shape kinds, sizes and
/// their material and emitter indices, the counts of materials and emitters), so that a cache
/// trained on another scene is refused. It does not depend on the film, sampler or integrator:
/// a cache serves other resolutions, seeds and sample counts.
pub fn scene_fingerprint(scene: &Scene) -> u64 {
    use crate::geometry::ShapeKind;
    use crate::sampler::mix64;
    let mut h = 0x5047_4341_4348_4531u64;
    let mut put = |v: u64| h = mix64(h ^ v).wrapping_add(0x9e37_79b9_7f4a_7c15);
    let b = train::scene_bounds(scene);
    for v in b.min.iter().chain(&b.max) {
        put(v.to_bits() as u64);
    }
    put(scene.shapes.len() as u64);
    put(scene.bsdfs.len() as u64);
    put(scene.emitters.len() as u64);
    for shape in &scene.shapes {
        let (kind, size) = match &shape.kind {
            ShapeKind::Mesh(m) => (1u64, ((m.positions.len() as u64) << 32) | m.indices.len() as u64),
            ShapeKind::Sphere { radius, .. } => (2, radius.to_bits() as u64),
            _ => (3, 0),
        };
        put(kind);
        put(size);
        put(shape.bsdf as u64);
        put(shape.emitter.map_or(u64::MAX, |e| e as u64));
        put(shape.flip_normals as u64);
    }
    h
}

/// Write a trained radiance field to `file`, atomically (a temporary file, then a rename),
/// tagged with the scene's fingerprint. The lobe tables are refitted on load: they depend only
/// on the materials.
pub fn save_field(field: &GuidingField, scene: &Scene, file: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    bytes.extend_from_slice(CACHE_MAGIC);
    bytes.extend_from_slice(&CACHE_VERSION.to_le_bytes());
    bytes.extend_from_slice(&scene_fingerprint(scene).to_le_bytes());
    bytes.extend_from_slice(&field.to_bytes());
    let mut tmp = file.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, &bytes).and_then(|_| std::fs::rename(&tmp, file)).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::in_file(file, format!("cannot save the guiding cache: {e}"))
    })
}

/// Read a radiance field saved by [`save_field`] for `scene`. A file that is not a guiding
/// cache, is damaged, or was trained on another scene is refused.
pub fn load_field(file: &Path, scene: &Scene) -> Result<GuidingField> {
    let err = |m: String| Error::in_file(file, format!("cannot load the guiding cache: {m}"));
    let bytes = std::fs::read(file).map_err(|e| err(e.to_string()))?;
    let header = CACHE_MAGIC.len() + 4 + 8;
    if bytes.len() < header || &bytes[..8] != CACHE_MAGIC {
        return Err(err("not a pathguide guiding cache (bad magic or truncated header)".into()));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != CACHE_VERSION {
        return Err(err(format!("cache format version {version}, this build reads version {CACHE_VERSION}")));
    }
    let mut fp = [0u8; 8];
    fp.copy_from_slice(&bytes[12..20]);
    if u64::from_le_bytes(fp) != scene_fingerprint(scene) {
        return Err(err("it was trained on another scene (geometry or materials differ)".into()));
    }
    let field = GuidingField::from_bytes(&bytes[header..]).map_err(|e| err(e.to_string()))?;
    let b = field.bounds();
    let expect = train::scene_bounds(scene);
    let tol = 1e-4 * expect.diagonal().max(1e-6);
    let same = (0..3).all(|i| (b.min[i] - expect.min[i]).abs() <= tol && (b.max[i] - expect.max[i]).abs() <= tol);
    if !same {
        return Err(err("it was trained on a scene with other bounds".into()));
    }
    Ok(field)
}

/// [`load_field`], frozen for `settings` (fitting the lobe tables for `product`).
pub fn load_state(file: &Path, scene: &Scene, settings: &GuidedSettings) -> Result<GuidingState> {
    let field = load_field(file, scene)?;
    Ok(GuidingState::new(&field, settings, lobes_for(scene, settings)?))
}

/// The lobe tables `settings` renders with: fitted for `product`, none for `vorba`.
pub fn lobes_for(scene: &Scene, settings: &GuidedSettings) -> Result<MaterialLobes> {
    if settings.kind.uses_lobes() {
        MaterialLobes::build(&scene.bsdfs, &settings.lobe_config())
    } else {
        Ok(MaterialLobes::default())
    }
}
