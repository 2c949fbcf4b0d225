//! The `ppg` integrator: Practical Path Guiding (Müller, Gross, Novák 2017), the baseline every
//! path-guiding paper since 2017 measures itself against.
//!
//! The guide is an SD-tree ([`guiding::sdtree`]): a binary spatial tree over the scene's
//! (cubified) bounding box whose leaves hold quadtrees over the cylindrical equal-area square of
//! the world sphere. Training needs no photons: the render itself runs in *iterations* that
//! double their samples (1, 2, 4, … passes of `spp_per_pass` samples per pixel). Every camera
//! path splats, at each of its non-delta vertices, the incident radiance it found along the
//! direction it sampled into the leaf's *building* quadtree (as L/pdf, an unbiased estimate of the
//! radiance integrated over each cell). At the end of an iteration the building trees become the
//! *sampling* trees of the next one, the spatial tree splits leaves that received more than
//! c·√(2^k·spp_per_pass/4) samples, and the quadtrees are refined where a cell holds more than ρ
//! of the energy. Only the last iteration's image is kept; the earlier ones count as training.
//!
//! Each vertex samples with one-sample MIS of the BSDF (probability `bsdf_fraction`, or the
//! fraction learnt per leaf by Adam) and the leaf's quadtree, through the same
//! [`GuidedBsdf`](super::guided::vertex::GuidedBsdf) routine as `vorba` and `product`, and the
//! path tracer is `path`'s (NEE with power-heuristic MIS, Mitsuba's Russian roulette), so the
//! integrators differ only in their guide. The first iteration has no trees yet and samples the
//! BSDF alone, as in the authors' code.
//!
//! NEE runs at every vertex (the authors' `nee = always`, which Müller recommends for any practical
//! use): a vertex then learns the light that reaches it after at least one more bounce, and its
//! direct light is left to NEE and MIS, as the `vorba` default (`guide_direct = false`) does.
//!
//! # Parameters (integrator XML properties and `--opt key=value`)
//!
//! The option tables below the settings (listed by `pathguide integrators`) give the same
//! names and defaults, checked against `from_props` by the registry's tests; here is why.
//!
//! | name | default | meaning (authors' name) |
//! |---|---|---|
//! | `max_depth`, `rr_depth`, `hide_emitters` | -1, 5, false | as `path` |
//! | `spatial_threshold` | 12000 | c of the spatial split threshold c·√(2^k·spp_per_pass/4) (`sTreeThreshold`; their README recommends 4000) |
//! | `directional_threshold` | 0.01 | ρ: a quadtree cell holding more than this fraction of the energy is split (`dTreeThreshold`) |
//! | `max_directional_depth` | 20 | deepest quadtree level (the code's `reset(20, ρ)`) |
//! | `bsdf_fraction` | 0.5 | probability of BSDF sampling at a guided vertex (`bsdfSamplingFraction`) |
//! | `bsdf_fraction_loss` | `none` | `none`, `kl` or `var`: learn the fraction per leaf with Adam on that loss (`bsdfSamplingFractionLoss`) |
//! | `spp_per_pass` | 4 | samples per pixel of one pass; iteration k renders 2^k passes (`sppPerPass`) |
//! | `sample_combination` | `automatic` | `automatic`: in time mode the last iteration is extended to the end of the budget when the next one could not finish, or when the extrapolated variance says so; `discard`: never extend (`sampleCombination`) |
//! | `spatial_filter` | `nearest` | splat into the vertex's leaf (`nearest`), into the leaf at a position jittered by a leaf size (`stochastic`), or into every leaf overlapping a leaf-sized box (`box`) (`spatialFilter`) |
//! | `directional_filter` | `nearest` | `nearest` or `box` (splat over a cell-sized square) (`directionalFilter`) |
//!
//! With `--spp N` the N samples per pixel are split into iterations so that the last one gets at
//! least half of them (the authors' rule); with `--time` the iterations run until the budget is
//! spent, and training time is the time of all iterations but the last. Differences from the
//! authors' code: Russian roulette is Mitsuba's (shared by all integrators here) instead of the
//! code's clamped throughput roulette; in time mode the last iteration is chosen so that no
//! iteration runs past the budget (their code starts an iteration that may overshoot it); and the
//! splats of a pass are applied in a fixed order after it, so that images are bit-identical at
//! any thread count (their code adds atomically while rendering).

pub mod inspect;
pub mod path;
pub mod render;
#[cfg(test)]
mod tests;

use guiding::sdtree::{DirectionalFilter, FractionLoss};

use crate::error::Result;
use crate::scene::properties::Properties;

use super::path::PathSettings;
use super::registry::{OptionDefault, OptionSpec};

/// How a vertex's splat is spread over the spatial tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpatialFilter {
    /// The vertex's own leaf.
    Nearest,
    /// The leaf at a position jittered uniformly within a leaf-sized box.
    Stochastic,
    /// Every leaf overlapping a leaf-sized box, weighted by the overlap.
    Box,
}

/// `ppg`'s own parameters (the authors' names and defaults; see the module doc and
/// [`super::registry`]).
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "spatial_threshold",
        default: OptionDefault::Value("12000"),
        doc: "c of the spatial split threshold c·√(2^k·spp_per_pass/4) (sTreeThreshold)",
    },
    OptionSpec {
        name: "directional_threshold",
        default: OptionDefault::Value("0.01"),
        doc: "a quadtree cell holding more than this fraction of the energy is split (dTreeThreshold)",
    },
    OptionSpec {
        name: "max_directional_depth",
        default: OptionDefault::Value("20"),
        doc: "deepest quadtree level (1..=20)",
    },
    OptionSpec {
        name: "bsdf_fraction",
        default: OptionDefault::Value("0.5"),
        doc: "probability of BSDF sampling at a guided vertex (bsdfSamplingFraction)",
    },
    OptionSpec {
        name: "bsdf_fraction_loss",
        default: OptionDefault::Value("none"),
        doc: "none, kl or var: learn the fraction per leaf with Adam on that loss",
    },
    OptionSpec {
        name: "spp_per_pass",
        default: OptionDefault::Value("4"),
        doc: "samples per pixel of one pass; iteration k renders 2^k passes",
    },
    OptionSpec {
        name: "sample_combination",
        default: OptionDefault::Value("automatic"),
        doc: "automatic: extend the last iteration to the end of a time budget; discard: never",
    },
    OptionSpec {
        name: "spatial_filter",
        default: OptionDefault::Value("nearest"),
        doc: "splat into the vertex's leaf (nearest), a jittered leaf (stochastic) or a leaf-sized box (box)",
    },
    OptionSpec {
        name: "directional_filter",
        default: OptionDefault::Value("nearest"),
        doc: "nearest, or box (splat over a cell-sized square)",
    },
];

/// Settings of the `ppg` integrator.
#[derive(Clone, Debug, PartialEq)]
pub struct PpgSettings {
    /// Depth, Russian roulette and emitter visibility, as `path`.
    pub path: PathSettings,
    /// c of the spatial split threshold.
    pub spatial_threshold: f64,
    /// ρ of the quadtree refinement.
    pub directional_threshold: f32,
    /// Deepest quadtree level.
    pub max_directional_depth: u32,
    /// Probability of BSDF sampling at a guided vertex (unless learnt).
    pub bsdf_fraction: f32,
    /// Loss of the learnt BSDF fraction (`None`: fixed fraction).
    pub fraction_loss: FractionLoss,
    /// Samples per pixel of one pass.
    pub spp_per_pass: u32,
    /// Extend the last iteration automatically (time mode).
    pub automatic_combination: bool,
    /// Spatial splatting filter.
    pub spatial_filter: SpatialFilter,
    /// Directional splatting filter.
    pub directional_filter: DirectionalFilter,
}

impl PpgSettings {
    /// Read the settings from integrator properties.
    pub fn from_props(props: &Properties) -> Result<PpgSettings> {
        let path = PathSettings::from_props(props)?;
        let spatial_threshold = props.float("spatial_threshold", 12000.0)? as f64;
        if !(spatial_threshold > 0.0 && spatial_threshold.is_finite()) {
            return Err(props.error("spatial_threshold", "must be positive"));
        }
        let directional_threshold = props.float("directional_threshold", 0.01)?;
        if !(directional_threshold > 0.0 && directional_threshold <= 1.0) {
            return Err(props.error("directional_threshold", "must be in (0, 1]"));
        }
        let max_directional_depth = props.int("max_directional_depth", 20)?;
        if !(1..=20).contains(&max_directional_depth) {
            return Err(props.error("max_directional_depth", "must be between 1 and 20"));
        }
        let bsdf_fraction = props.float("bsdf_fraction", 0.5)?;
        if !(bsdf_fraction > 0.0 && bsdf_fraction <= 1.0) {
            return Err(props.error("bsdf_fraction", "must be in (0, 1]"));
        }
        let spp_per_pass = props.int("spp_per_pass", 4)?;
        if !(1..=1 << 16).contains(&spp_per_pass) {
            return Err(props.error("spp_per_pass", "must be between 1 and 65536"));
        }
        let fraction_loss = match props.string("bsdf_fraction_loss", "none")?.as_str() {
            "none" => FractionLoss::None,
            "kl" => FractionLoss::Kl,
            "var" => FractionLoss::Variance,
            _ => return Err(props.error("bsdf_fraction_loss", "must be 'none', 'kl' or 'var'")),
        };
        let automatic_combination = match props.string("sample_combination", "automatic")?.as_str() {
            "automatic" => true,
            "discard" => false,
            _ => return Err(props.error("sample_combination", "must be 'automatic' or 'discard'")),
        };
        let spatial_filter = match props.string("spatial_filter", "nearest")?.as_str() {
            "nearest" => SpatialFilter::Nearest,
            "stochastic" => SpatialFilter::Stochastic,
            "box" => SpatialFilter::Box,
            _ => return Err(props.error("spatial_filter", "must be 'nearest', 'stochastic' or 'box'")),
        };
        let directional_filter = match props.string("directional_filter", "nearest")?.as_str() {
            "nearest" => DirectionalFilter::Nearest,
            "box" => DirectionalFilter::Box,
            _ => return Err(props.error("directional_filter", "must be 'nearest' or 'box'")),
        };
        Ok(PpgSettings {
            path,
            spatial_threshold,
            directional_threshold,
            max_directional_depth: max_directional_depth as u32,
            bsdf_fraction,
            fraction_loss,
            spp_per_pass: spp_per_pass as u32,
            automatic_combination,
            spatial_filter,
            directional_filter,
        })
    }

    /// The spatial split threshold of iteration `k`: c·√(2^k·spp_per_pass/4).
    pub fn split_threshold(&self, k: u32) -> f64 {
        (2f64.powi(k as i32) * self.spp_per_pass as f64 / 4.0).sqrt() * self.spatial_threshold
    }
}

/// The passes of each iteration in sample-count mode: 1, 2, 4, … passes, the last taking all
/// that is left once the next could not double again (so it holds at least half the budget).
pub fn spp_schedule(total_passes: u32) -> Vec<u32> {
    let mut schedule = Vec::new();
    let mut done = 0u32;
    let mut k = 0u32;
    while done < total_passes {
        let remaining = total_passes - done;
        let mut this = remaining.min(1u32.checked_shl(k).unwrap_or(u32::MAX));
        if remaining - this < this.saturating_mul(2) {
            this = remaining;
        }
        schedule.push(this);
        done += this;
        k += 1;
    }
    schedule
}
