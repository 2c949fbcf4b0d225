//! Russian roulette and splitting driven by what a cache learnt: ADRRS (Vorba & Křivánek 2016)
//! and EARS (Rath et al. 2022), for `path`, `vorba`, `product` and `guided`
//! (`--opt rrs=adrrs|ears`; `guided` splits in the passes that record no training samples, see
//! `guided::online`).
//!
//! At every vertex from the `rrs_depth`-th on (1: the camera ray's hit), a *splitting factor* q decides the path's future: it
//! continues in n = ⌊q + ξ⌋ branches (0 is Russian roulette), each weighted 1/q, each with a
//! random stream of its own. Any q > 0 keeps the estimate unbiased, so q may use anything known
//! before the branches are drawn:
//!
//! * **`adrrs`**: x = mean over channels of β·L̂r / (I + 0.01), with β the throughput from the
//!   camera, L̂r the cached mean radiance the vertex reflects towards the path, and I the pixel's
//!   estimate. A weight window of width s = 5 around 1 (the authors' code): q = 3x below 1/3,
//!   q = 3x/5 above 5/3, 1 between.
//! * **`ears`**: q = √(mean over channels of β_rel²·M/C) · √(C_img / V_img), with β_rel =
//!   β / √(I² + 0.01), M the cached second moment (when it advises roulette) or variance (when
//!   both advise splitting) of the reflected radiance, C the cached cost of estimating it, and
//!   C_img, V_img the mean cost and squared error of a camera sample relative to √(I² + 0.01)
//!   over the last pass (its largest errors dropped: one in 100,000 samples, the authors' rate
//!   of 10 per pass of a 1280×720 film; their fixed 10 per pass left out up to 81 % of a pass's
//!   error on our 320×180 living-room). This is the factor that maximises 1 / (variance × cost)
//!   under the paper's model, the variance being relMSE's, (I − R)² / (R² + 0.01). The authors
//!   normalise by I + 0.01 instead, which weighs a black pixel's error 100 times as much as
//!   relMSE does and a pixel of 0.05 3.5 times; here EARS minimises what the bench measures
//!   (2 threads, trimmed noise-corrected relMSE, one run each, against the authors' norm:
//!   `path` 20 s on cbox 3.21e-4 against 3.25e-4, on cbox-glossy 3.46e-3 against 3.55e-3;
//!   `product` 30 s on living-room 7.96e-2 against 9.44e-2, on lamp-room 2.63e-3 against
//!   2.57e-3; all without the choice below).
//!
//! **A camera ray's hit (EARS)** reads M and C from statistics of its own pixel (the branches of
//! the camera rays through the pixel and its 8 neighbours, read once they hold
//! 16 estimates), not from the octree. An octree cell holds the hits of many pixels, bright and
//! dark: its second moment, divided by a dark pixel's I², splits that pixel's paths far more than
//! they deserve. Measured (`path`, 30 s, 2 threads, trimmed noise-corrected relMSE, ratio to
//! throughput roulette; docs/RESULTS.md): with the octree at the camera hit veach-mis 0.37×
//! (6.2 paths per sample), cbox-glossy 0.70×, living-room 1.19×; with no factor there
//! (`rrs_depth=2`) veach-mis 0.83×, cbox-glossy 0.98×; with the pixels' statistics veach-mis
//! 0.79× (1.7 paths per sample), cbox-glossy 0.88×, living-room 1.00× (single runs, ±20 % from
//! run to run on living-room). EARS with the octree at the camera hit lost on all 12 bench runs
//! of `path` and `product` on six scenes (0.35–0.99×); with the pixels' statistics (and the
//! outlier rate above) it wins on 11 of 21 runs of `path`, `product` and `guided` on seven
//! (0.68–1.39×, docs/RESULTS.md). No factor at the camera hit at all (`rrs_depth=2`, as
//! for ADRRS) did worse on 16 of those 21 runs.
//!
//! q is clamped to [`rrs_min`, `rrs_max`] (0.05, 20). Where the cache knows nothing (delta
//! lobes, cells without samples, a first pass), and at depths ≥ 64 as well (so that a factor of 1
//! in a white furnace still ends the path), Mitsuba's throughput roulette applies. A camera
//! sample makes at most `rrs_max_branches` branches; past that q ≤ 1.
//!
//! **Next-event estimation** runs once per vertex, before the branches; the branches then sample
//! directions with q samples on average, so the MIS weights count them q times (the roulette and
//! splitting folded into the weights, as Open PGL does): w_light = p_l² / (p_l² + (q·p_s)²), and
//! an emitter hit by a branch weighs (q·p_s)² / ((q·p_s)² + p_l²). The weights still sum to one,
//! so the estimate stays unbiased for any q. (The EARS code runs NEE in every branch; departing
//! from it keeps one shadow ray per vertex.)
//!
//! **What the cache learns** ([`cache::RrsCache`]): an octree over the scene's bounding box
//! with 4×4 bins of the incoming direction; per bin the mean reflected radiance of a branch (NEE
//! plus B, the branch's f·cos/p × the radiance it brought back), and the second moment and
//! variance of B with its mean cost in rays. The moments are those of B rather than of NEE + B
//! (the authors' code), because NEE runs once per vertex here and splitting does not reduce its
//! variance (on living-room, `path --time 30 --threads 2`, one run each, trimmed
//! noise-corrected relMSE: EARS 0.112 → 0.108, within run-to-run noise). A leaf splits past
//! 20000 samples in a bin and is read from 40000, as in the authors' code: thresholds of 2000
//! and 4000 did better on one living-room render but worse on 8 of 12 bench runs (docs/RESULTS.md).
//! Measured again once the camera hit read its pixel's statistics (`path`, `product`, `guided`
//! on living-room, lamp-room, cbox-glossy and cbox, 30 s, one run each): thresholds of 1/16, 1/4
//! and 4 times the authors' gave 0.89, 0.94 and 0.92 of the default's speed-up (geometric mean of
//! 12 runs), so they stay.
//! Every pass trains the cache; it is rebuilt between passes, so a pass reads a cache frozen
//! before it. (The authors reset the sums every iteration of about a second. With the outlier
//! rate above, halving the sums after every pass gave living-room 0.112 against 0.100 and
//! cbox-glossy 2.65e-3 against 2.72e-3, `path`, 30 s, one run each: no clear difference, so the
//! sums are kept.)
//!
//! **The pixel estimate** is the image of the passes before (not denoised). It depends only on
//! earlier, independent samples, so it changes the variance of later passes, never their
//! expectation: no bias reaches the final image, which sums every pass with equal weight.
//! The first pass uses throughput roulette (no cache, no estimate yet). Passes that double from
//! one sample per pixel (the authors' iterations double), instead of a tenth of the time left
//! from the second pass on, gave 0.94 of the default's speed-up over 8 runs (as above; lamp-room
//! `product` 1.69× against 1.39×, living-room 0.67× against 1.26×), so the schedule stays
//! that of every other integrator.
//!
//! **Against throughput roulette** (`rrs_fallback`, on by default): with a time budget, one
//! short pass of the plain loop with throughput roulette is measured against the learnt
//! method's last pass at equal time, and the rest of the render keeps the more efficient (see
//! [`choice`]: its rule, why it stays unbiased, and what it costs). EARS loses where its
//! model misjudges what a split buys or what the tracer costs; measured over seven scenes at
//! 30 s with `path`, `product` and `guided` (docs/RESULTS.md, one run each), the choice took
//! the worst ratio to throughput roulette from 0.81× (cbox) to 0.91×, and left EARS's
//! geometric-mean speed-up at 1.11 (it falls back on caustic-glass, where EARS wins).
//!
//! **`rrs=auto`**, `guided`'s default (the others keep `throughput`): EARS with a time budget,
//! where the choice above can fall back; throughput roulette with a sample count (bit for bit
//! the image of `rrs=throughput`), where nothing is measured and EARS alone lost up to 0.82× on
//! the boxes. `guided`'s speed-up with EARS and the choice over throughput roulette, one run
//! each, 2 threads, trimmed noise-corrected relMSE (docs/RESULTS.md): at 30 s geometric mean
//! 1.11 over the seven shared scenes (0.95–1.38×), at 60 s 1.18 (0.90× on cbox, where it fell
//! back, to 1.78× on lamp-room and 1.40× on veach-mis).
//!
//! Determinism: branch streams are derived from the parent's stream; statistics are gathered per
//! tile and merged in tile order between passes: the same seed gives the same image at any
//! thread count.

pub mod cache;
pub mod choice;
pub mod trace;

use rayon::prelude::*;

use crate::error::Result;
use crate::film::Image;
use crate::geometry::Ray;
use crate::math::Vec2;
use crate::sampler::Sampler;
use crate::scene::properties::Properties;
use crate::scene::Scene;
use crate::spectrum::Rgb;

use super::path::PathSettings;
use super::trace::Strategy;
use cache::{Estimate, RrsCache, Sums, TileSums};
use trace::{Context, SampleCost};

use super::registry::{OptionDefault, OptionSpec};

/// Which roulette and splitting a camera path uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rrs {
    /// Mitsuba's throughput-based Russian roulette, no splitting (the render loop of `path`).
    Throughput,
    /// Adjoint-driven Russian roulette and splitting (Vorba & Křivánek 2016).
    Adrrs,
    /// Efficiency-aware Russian roulette and splitting (Rath et al. 2022).
    Ears,
}

/// Settings of the roulette and splitting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrsSettings {
    /// The method.
    pub method: Rrs,
    /// Smallest splitting factor.
    pub min: f32,
    /// Largest splitting factor.
    pub max: f32,
    /// The first vertex of a camera path at which the factor applies (1: the camera ray's hit).
    pub depth: i32,
    /// Most branches one camera sample makes.
    pub max_branches: u32,
    /// With a time budget: measure throughput roulette once against the learnt method and
    /// render on with the more efficient (see [`choice`]).
    pub fallback: bool,
    /// `rrs=auto`: the method (EARS) runs only with a time budget, where the choice can measure
    /// it against throughput roulette; with a sample count, throughput roulette.
    pub auto: bool,
}

impl Default for RrsSettings {
    fn default() -> Self {
        RrsSettings {
            method: Rrs::Throughput,
            min: 0.05,
            max: 20.0,
            depth: 1,
            max_branches: 1000,
            fallback: true,
            auto: false,
        }
    }
}

/// Depth from which throughput roulette applies as well (see the module docs).
pub const ROULETTE_ALWAYS_DEPTH: i32 = 64;

/// What the method's option means.
const METHOD_DOC: &str = "Russian roulette and splitting: throughput (Mitsuba's roulette), adrrs or ears (learnt, with splitting), auto (ears with a time budget, else throughput)";

/// The method's option with its default for `path`, `vorba` and `product` (see
/// [`super::registry`]).
pub const METHOD_OPTION: &[OptionSpec] =
    &[OptionSpec { name: "rrs", default: OptionDefault::Value("throughput"), doc: METHOD_DOC }];

/// The method's option with its default for `guided`: EARS where a time budget lets the render
/// measure it against throughput roulette (see [`choice`]).
pub const GUIDED_METHOD_OPTION: &[OptionSpec] =
    &[OptionSpec { name: "rrs", default: OptionDefault::Value("auto"), doc: METHOD_DOC }];

/// The options of [`RrsSettings`] but the method (see [`super::registry`]).
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "rrs_min",
        default: OptionDefault::Value("0.05"),
        doc: "adrrs, ears: smallest splitting factor (survival probability)",
    },
    OptionSpec { name: "rrs_max", default: OptionDefault::Value("20"), doc: "adrrs, ears: largest splitting factor" },
    OptionSpec {
        name: "rrs_depth",
        default: OptionDefault::Rule("1 for ears, 2 for adrrs (the authors' advice)"),
        doc: "adrrs, ears: the first vertex where the factor applies (1: where the camera ray hits)",
    },
    OptionSpec {
        name: "rrs_max_branches",
        default: OptionDefault::Value("1000"),
        doc: "adrrs, ears: most branches per camera sample (Vorba & Křivánek's cap)",
    },
    OptionSpec {
        name: "rrs_fallback",
        default: OptionDefault::Value("true"),
        doc: "adrrs, ears, with a time budget: measure throughput roulette once against the learnt method and render on with the more efficient",
    },
];

impl RrsSettings {
    /// Read `rrs` (default `default`: `throughput` or `auto`), `rrs_min`, `rrs_max`,
    /// `rrs_depth`, `rrs_max_branches` and `rrs_fallback`.
    pub fn from_props(props: &Properties, default: &str) -> Result<RrsSettings> {
        let (method, auto) = match props.string("rrs", default)?.as_str() {
            "throughput" => (Rrs::Throughput, false),
            "adrrs" => (Rrs::Adrrs, false),
            "ears" => (Rrs::Ears, false),
            "auto" => (Rrs::Ears, true),
            other => return Err(props.error("rrs", format!("'{other}' is not one of throughput, adrrs, ears, auto"))),
        };
        let min = props.float("rrs_min", 0.05)?;
        if !(min > 0.0 && min <= 1.0) {
            return Err(props.error("rrs_min", "must be in (0, 1]"));
        }
        let max = props.float("rrs_max", 20.0)?;
        if !(1.0..=1000.0).contains(&max) {
            return Err(props.error("rrs_max", "must be between 1 and 1000"));
        }
        let depth = props.int("rrs_depth", if method == Rrs::Adrrs { 2 } else { 1 })?;
        if !(1..=1 << 20).contains(&depth) {
            return Err(props.error("rrs_depth", "must be at least 1"));
        }
        let max_branches = props.int("rrs_max_branches", 1000)?;
        if !(1..=1 << 24).contains(&max_branches) {
            return Err(props.error("rrs_max_branches", "must be between 1 and 16777216"));
        }
        let fallback = props.bool("rrs_fallback", true)?;
        Ok(RrsSettings { method, min, max, depth: depth as i32, max_branches: max_branches as u32, fallback, auto })
    }

    /// Whether a learnt method runs in a render with (`time_budget`) or without a time budget:
    /// `rrs=auto` runs it only with one (else the plain render loop runs).
    pub fn active(&self, time_budget: bool) -> bool {
        self.method != Rrs::Throughput && (time_budget || !self.auto)
    }

    /// `q` clamped to [min, max].
    #[inline]
    pub fn clamp(&self, q: f32) -> f32 {
        q.clamp(self.min, self.max)
    }
}

/// ADRRS's weight window of width 5 around 1: the factor for a ratio `x` of expected
/// contribution to pixel value.
#[inline]
pub fn weight_window(x: f32) -> f32 {
    const WIDTH: f32 = 5.0;
    let low = 2.0 / (1.0 + WIDTH);
    let high = low * WIDTH;
    if x < low {
        x / low
    } else if x > high {
        x / high
    } else {
        1.0
    }
}

/// The number of branches for factor `q` and a uniform `u`: ⌊q + u⌋, whose mean is q.
#[inline]
pub fn branches(q: f32, u: f32) -> u32 {
    (q + u).floor().max(0.0) as u32
}

/// What ADRRS and EARS learn over a render: the cache, the pixel estimate, EARS's image
/// factor, and counts for the statistics.
pub struct RrsState {
    settings: RrsSettings,
    cache: RrsCache,
    /// EARS: the sums of the camera rays' hits per pixel, and what their factor reads (pooled
    /// over a 3×3 window; empty before the first pass).
    primary_sums: Vec<Sums>,
    primary: Vec<Estimate>,
    /// The film's size in pixels.
    width: u32,
    height: u32,
    /// The image of the passes so far, smoothed (None before the first pass).
    pixels: Option<Image>,
    image_factor: f32,
    samples: u64,
    rays: u64,
    paths: u64,
    /// Camera samples rendered by the plain loop (the probe and the passes after a fallback).
    plain_samples: u64,
}

/// What a tile of a pass gathers: the cache's sums and the image statistics.
#[derive(Default)]
pub struct RrsTile {
    sums: TileSums,
    image: ImageSums,
}

/// A pass's per-sample costs and relative squared errors (EARS's image statistics).
#[derive(Clone, Debug, Default)]
struct ImageSums {
    count: u64,
    error: f64,
    /// Rays, the cost of a camera sample.
    rays: u64,
    paths: u64,
    /// The largest errors (with their costs), most [`MAX_OUTLIERS`] of them, largest first.
    largest: Vec<(f64, f64)>,
}

/// The share of a pass's camera samples whose errors are left out of EARS's image factor, the
/// largest first. The authors leave out 10 per pass of one sample per pixel (10 in 921,600 at
/// 1280×720); 10 per pass of this renderer's smaller films and longer passes left out up to 81 %
/// of a pass's error on living-room (measured in docs/RESULTS.md).
const OUTLIERS_PER_SAMPLE: f64 = 1e-5;
/// Most samples left out per pass (a pass of 6.4 million camera samples).
const MAX_OUTLIERS: usize = 64;

impl ImageSums {
    fn add(&mut self, error: f64, cost: &SampleCost) {
        self.count += 1;
        self.error += error;
        self.rays += cost.rays;
        self.paths += cost.paths as u64;
        keep_largest(&mut self.largest, (error, cost.rays as f64));
    }

    /// The sums of a pass's tiles.
    fn of<'a>(tiles: impl IntoIterator<Item = &'a RrsTile>) -> ImageSums {
        let mut all = ImageSums::default();
        for t in tiles {
            all.merge(&t.image);
        }
        all
    }

    fn merge(&mut self, o: &ImageSums) {
        self.count += o.count;
        self.error += o.error;
        self.rays += o.rays;
        self.paths += o.paths;
        for &item in &o.largest {
            keep_largest(&mut self.largest, item);
        }
    }
}

fn keep_largest(list: &mut Vec<(f64, f64)>, item: (f64, f64)) {
    if list.len() == MAX_OUTLIERS && list.last().is_some_and(|l| l.0 >= item.0) {
        return;
    }
    let at = list.partition_point(|l| l.0 >= item.0);
    list.insert(at, item);
    list.truncate(MAX_OUTLIERS);
}

/// The radius of the box filter that smooths a pixel estimate of `spp` samples per pixel:
/// 3 pixels at 1–2 spp, 2 at 3–8, 1 from 9 on (the authors denoise the estimate instead; a box
/// filter is cheap, deterministic, and its bias only moves the factors).
fn blur_radius(spp: u32) -> usize {
    (3.0 / (spp.max(1) as f32).sqrt()).ceil().clamp(1.0, 3.0) as usize
}

/// `image` filtered by a (2r+1)² box, separably, with the window clipped at the borders.
fn box_blur(image: &Image, r: usize) -> Image {
    let (w, h) = (image.width as usize, image.height as usize);
    let clean = |p: Rgb| if crate::spectrum::is_finite(p) { p.max(Rgb::ZERO) } else { Rgb::ZERO };
    let mut rows = vec![Rgb::ZERO; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            let sum: Rgb = (a..=b).map(|i| clean(image.data[y * w + i])).sum();
            rows[y * w + x] = sum / (b - a + 1) as f32;
        }
    }
    let mut out = Image::new(image.width, image.height);
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            let sum: Rgb = (a..=b).map(|j| rows[j * w + x]).sum();
            out.data[y * w + x] = sum / (b - a + 1) as f32;
        }
    }
    out
}

/// A camera ray's hit reads its factor from the pooled sums of this many estimates at least
/// (fewer: no learnt factor there yet). 256 gave 0.89 of 16's speed-up over 12 runs (see the
/// thresholds in the module docs).
const PRIMARY_READ_WEIGHT: f64 = 16.0;

/// The estimates of the camera rays' hits per pixel, each from the sums of its 3×3 window
/// (clipped at the borders).
fn pool_primary(sums: &[Sums], width: u32) -> Vec<Estimate> {
    let w = width.max(1) as usize;
    let h = sums.len() / w;
    // Rows in parallel: every output value is its own sum, so the thread count changes nothing.
    let mut rows = vec![Sums::default(); sums.len()];
    rows.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            for i in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                out.merge(&sums[y * w + i]);
            }
        }
    });
    let mut out = vec![Estimate::default(); sums.len()];
    out.par_chunks_mut(w).enumerate().for_each(|(y, line)| {
        for (x, e) in line.iter_mut().enumerate() {
            let mut pooled = Sums::default();
            for j in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                pooled.merge(&rows[j * w + x]);
            }
            if pooled.weight >= PRIMARY_READ_WEIGHT {
                *e = Estimate::of(&pooled);
            }
        }
    });
    out
}

/// Statistics of the splitting over a render (the paths and rays of every pass's camera
/// samples).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrsStats {
    /// Paths per camera sample (1 without splitting, below 1 never: a camera sample is one path
    /// at least).
    pub paths_per_sample: f64,
    /// Rays per camera sample (camera, continuation and shadow rays).
    pub rays_per_sample: f64,
    /// The share of camera samples rendered with the learnt method (the rest: the plain loop,
    /// see [`choice`]); the two figures above are those of these samples.
    pub learnt_share: f64,
    /// Memory the learnt roulette holds at the end, in bytes: its cache and its per-pixel
    /// estimates (the image it smooths and, for EARS, the camera hits' sums and estimates).
    pub memory_bytes: u64,
}

impl RrsState {
    /// A state that has learnt nothing yet.
    pub fn new(scene: &Scene, settings: RrsSettings) -> RrsState {
        let pixels = if settings.method == Rrs::Ears { (scene.film.width * scene.film.height) as usize } else { 0 };
        RrsState {
            settings,
            cache: RrsCache::new(scene.bbox),
            primary_sums: vec![Sums::default(); pixels],
            primary: Vec::new(),
            width: scene.film.width,
            height: scene.film.height,
            pixels: None,
            image_factor: 0.0,
            samples: 0,
            rays: 0,
            paths: 0,
            plain_samples: 0,
        }
    }

    /// Radiance of one camera sample at film position `pos`, with the vertices of `strategy`.
    #[allow(clippy::too_many_arguments)]
    pub fn sample<S: Strategy>(
        &self,
        scene: &Scene,
        path: &PathSettings,
        strategy: &S,
        scratch: &mut S::Scratch,
        ray: Ray,
        pos: Vec2,
        sampler: &mut Sampler,
        tile: &mut RrsTile,
    ) -> Rgb {
        let ctx = Context {
            scene,
            path,
            rrs: &self.settings,
            cache: &self.cache,
            primary: &self.primary,
            image_factor: self.image_factor,
        };
        let index = self.pixel_index(pos);
        let estimate = self.estimate(index);
        let steer = estimate.map(|i| match self.settings.method {
            Rrs::Ears => metric_norm(i),
            _ => i + Rgb::splat(0.01),
        });
        let (l, cost) = trace::radiance(&ctx, strategy, scratch, &mut tile.sums, steer, index, ray, sampler);
        tile.image.add(Self::relative_error(l, estimate), &cost);
        l
    }

    /// The index of the pixel that holds film position `pos`.
    fn pixel_index(&self, pos: Vec2) -> u32 {
        let x = (pos.x.max(0.0) as u32).min(self.width.max(1) - 1);
        let y = (pos.y.max(0.0) as u32).min(self.height.max(1) - 1);
        y * self.width + x
    }

    /// The pixel estimate of the pixel of index `index` (None before the first pass).
    fn estimate(&self, index: u32) -> Option<Rgb> {
        self.pixels.as_ref().and_then(|img| img.data.get(index as usize).copied())
    }

    /// The squared error of a sample of radiance `l` against pixel estimate `estimate`,
    /// relative to the estimate's [`metric_norm`], mean over channels (0 without an estimate).
    fn relative_error(l: Rgb, estimate: Option<Rgb>) -> f64 {
        match estimate {
            Some(i) if crate::spectrum::is_finite(l) => {
                let d = (l - i) / metric_norm(i);
                (d * d).element_sum() as f64 / 3.0
            }
            _ => 0.0,
        }
    }

    /// A probe's camera sample of radiance `l` at film position `pos`, rendered by the plain
    /// loop: only its error is measured (see [`choice`]).
    pub fn observe(&self, l: Rgb, pos: Vec2, tile: &mut RrsTile) {
        let index = self.pixel_index(pos);
        let estimate = self.estimate(index);
        tile.image.add(Self::relative_error(l, estimate), &SampleCost { rays: 0, paths: 1 });
    }

    /// Whether the learnt factors are on (a pixel estimate, and for EARS an image factor).
    fn factors_on(&self) -> bool {
        self.pixels.is_some() && (self.settings.method != Rrs::Ears || self.image_factor > 0.0)
    }

    /// After a probe pass (see [`choice`]): its error per camera sample as [`RrsState::learn`]
    /// measures it (`None`: nothing measured), and the image so far (`spp` samples per pixel)
    /// as the next pixel estimate. Nothing is learnt.
    pub fn learn_probe<'a>(
        &mut self,
        tiles: impl IntoIterator<Item = &'a RrsTile>,
        image: Image,
        spp: u32,
    ) -> Option<f64> {
        let all = ImageSums::of(tiles);
        self.plain_samples += all.count;
        let measured = if self.pixels.is_some() { trimmed(&all).map(|(error, _)| error) } else { None };
        self.set_estimate(image, spp);
        measured
    }

    /// Camera samples rendered by the plain loop after a fallback.
    pub fn rendered_plain(&mut self, samples: u64) {
        self.plain_samples += samples;
    }

    /// After a pass: learn from its tiles (in tile order), and take the image so far (`spp`
    /// samples per pixel), smoothed, as the next pass's pixel estimate. Returns the pass's mean
    /// squared error of a camera sample relative to the pixel estimate (its largest errors left
    /// out) when its learnt factors were on.
    pub fn learn<'a>(
        &mut self,
        tiles: impl IntoIterator<Item = &'a RrsTile> + Clone,
        image: Image,
        spp: u32,
    ) -> Option<f64> {
        let factors_were_on = self.factors_on();
        self.cache.learn(tiles.clone().into_iter().map(|t| &t.sums));
        if !self.primary_sums.is_empty() {
            // Each pixel lies in one tile: the order of these merges cannot change a sum.
            for t in tiles.clone() {
                for &(i, ref sums) in &t.sums.primary {
                    if let Some(p) = self.primary_sums.get_mut(i as usize) {
                        p.merge(sums);
                    }
                }
            }
            self.primary = pool_primary(&self.primary_sums, self.width);
        }
        let all = ImageSums::of(tiles);
        self.samples += all.count;
        self.rays += all.rays;
        self.paths += all.paths;
        let mut measured = None;
        if self.pixels.is_some() {
            // Errors are measured against an estimate from the passes before this one.
            if let Some((error, cost)) = trimmed(&all).filter(|&(_, cost)| cost > 0.0) {
                self.image_factor = (cost / error).sqrt() as f32;
                measured = factors_were_on.then_some(error);
                if std::env::var_os("PATHGUIDE_DEBUG").is_some() {
                    eprintln!(
                        "rrs after {spp} spp: C_img {cost:.2} rays, V_img {error:.3e}, image factor {:.3}, {:.2} paths per sample",
                        self.image_factor,
                        all.paths as f64 / all.count as f64,
                    );
                }
            }
        }
        self.set_estimate(image, spp);
        measured
    }

    /// The image so far (`spp` samples per pixel), smoothed: the pixel estimate (box_blur
    /// drops negative and non-finite values).
    fn set_estimate(&mut self, image: Image, spp: u32) {
        self.pixels = Some(box_blur(&image, blur_radius(spp)));
    }

    /// The statistics so far.
    pub fn stats(&self) -> RrsStats {
        let n = self.samples.max(1) as f64;
        let all = (self.samples + self.plain_samples).max(1) as f64;
        let pixels = self.pixels.as_ref().map_or(0, |p| p.data.capacity() * std::mem::size_of::<Rgb>());
        let primary = self.primary_sums.capacity() * std::mem::size_of::<Sums>()
            + self.primary.capacity() * std::mem::size_of::<Estimate>();
        RrsStats {
            paths_per_sample: self.paths as f64 / n,
            rays_per_sample: self.rays as f64 / n,
            learnt_share: self.samples as f64 / all,
            memory_bytes: (self.cache.memory_bytes() + pixels + primary) as u64,
        }
    }
}

/// The norm EARS's errors are relative to at a pixel of estimate `i`: √(I² + 0.01) per
/// channel, so that EARS minimises relMSE as the bench measures it, (I − R)² / (R² + 0.01).
#[inline]
fn metric_norm(i: Rgb) -> Rgb {
    let [r, g, b] = i.to_array().map(|c| (c * c + 0.01).sqrt());
    Rgb::new(r, g, b)
}

/// A pass's mean relative squared error and mean cost in rays per camera sample, its largest
/// errors left out ([`OUTLIERS_PER_SAMPLE`]); `None` when there is no error to measure.
fn trimmed(all: &ImageSums) -> Option<(f64, f64)> {
    let rejected = ((all.count as f64 * OUTLIERS_PER_SAMPLE).round() as usize).min(all.largest.len());
    let largest = &all.largest[..rejected];
    let n = all.count as f64 - largest.len() as f64;
    let error = all.error - largest.iter().map(|l| l.0).sum::<f64>();
    let cost = all.rays as f64 - largest.iter().map(|l| l.1).sum::<f64>();
    (n > 0.0 && error > 0.0).then(|| (error / n, cost / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_hits_read_their_pixels_pooled_statistics() {
        // A 4×3 film: 2 estimates in pixel (1, 1) with branch parts 1 and 3 at cost 2 and 4,
        // 20 in pixel (3, 2) with branch part 2 at cost 1.
        let (w, h) = (4usize, 3usize);
        let mut sums = vec![Sums::default(); w * h];
        sums[w + 1].add(Rgb::ZERO, Rgb::splat(1.0), 2.0);
        sums[w + 1].add(Rgb::ZERO, Rgb::splat(3.0), 4.0);
        for _ in 0..20 {
            sums[2 * w + 3].add(Rgb::ZERO, Rgb::splat(2.0), 1.0);
        }
        let pooled = pool_primary(&sums, w as u32);
        // (0, 0)'s window holds only (1, 1)'s 2 estimates: too few to read.
        assert_eq!(pooled[0].weight, 0.0);
        // (2, 1)'s window holds both pixels: 22 estimates, second moment (1 + 9 + 20·4) / 22
        // over the mean cost (2 + 4 + 20) / 22.
        let e = pooled[w + 2];
        assert_eq!(e.weight, 22.0);
        assert!((e.second_per_cost.x - 90.0 / 26.0).abs() < 1e-5, "{e:?}");
        // (0, 2) sees (1, 1)'s 2 estimates only; (3, 0) sees neither ((1, 1) is two columns
        // away, (3, 2) two rows); (2, 2) sees both.
        assert_eq!(pooled[2 * w].weight, 0.0);
        assert_eq!(pooled[3].weight, 0.0);
        assert_eq!(pooled[2 * w + 2].weight, 22.0);
    }

    #[test]
    fn the_pixel_estimate_is_a_box_mean() {
        let mut img = Image::new(5, 1);
        img.data[2] = Rgb::splat(3.0);
        let b = box_blur(&img, 1);
        assert_eq!(b.data[1], Rgb::splat(1.0));
        assert_eq!(b.data[0], Rgb::ZERO);
        // Clipped at the border: the mean of the two pixels there.
        img.data[0] = Rgb::splat(2.0);
        assert_eq!(box_blur(&img, 1).data[0], Rgb::splat(1.0));
        assert_eq!((blur_radius(1), blur_radius(2), blur_radius(4), blur_radius(64)), (3, 3, 2, 1));
    }

    #[test]
    fn errors_are_relative_to_relmses_norm() {
        // √(I² + 0.01): 0.1 for black, √1.01 for 1, √4.01 for 2.
        let n = metric_norm(Rgb::new(0.0, 1.0, 2.0));
        assert!((n.x - 0.1).abs() < 1e-7 && (n.y - 1.01f32.sqrt()).abs() < 1e-7 && (n.z - 4.01f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn the_window_roulettes_below_splits_above_and_keeps_between() {
        assert!((weight_window(0.1) - 0.3).abs() < 1e-6);
        assert_eq!(weight_window(1.0), 1.0);
        assert_eq!(weight_window(0.34), 1.0);
        assert_eq!(weight_window(1.66), 1.0);
        assert!((weight_window(5.0) - 3.0).abs() < 1e-6);
    }

    #[test]
    fn expected_branches_equal_the_factor() {
        // ⌊q + ξ⌋ over a fine uniform grid of ξ: its mean is q to the grid's resolution.
        for q in [0.05f32, 0.3, 1.0, 1.5, 2.75, 19.9] {
            let n = 100_000;
            let total: u64 = (0..n).map(|i| branches(q, (i as f32 + 0.5) / n as f32) as u64).sum();
            let mean = total as f64 / n as f64;
            assert!((mean - q as f64).abs() < 1e-4, "q = {q}: mean {mean}");
        }
    }
}
