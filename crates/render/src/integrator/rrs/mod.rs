//! Russian roulette and splitting driven by what a cache learnt: ADRRS (Vorba & Křivánek 2016)
//! and EARS (Rath et al. 2022), for `path`, `vorba` and `product` (`--opt rrs=adrrs|ears`).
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
//!   β / (I + 0.01), M the cached second moment (when it advises roulette) or variance (when both
//!   advise splitting) of the reflected radiance, C the cached cost of estimating it, and
//!   C_img, V_img the mean cost and relative squared error of a camera sample over the last pass
//!   (its 10 largest errors dropped, as in the authors' code). This is the factor that maximises
//!   1 / (variance × cost) under the paper's model.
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
//! Every pass trains the cache; it is rebuilt between passes, so a pass reads a cache frozen
//! before it.
//!
//! **The pixel estimate** is the image of the passes before (not denoised). It depends only on
//! earlier, independent samples, so it changes the variance of later passes, never their
//! expectation: no bias reaches the final image, which sums every pass with equal weight.
//! The first pass uses throughput roulette (no cache, no estimate yet).
//!
//! Determinism: branch streams are derived from the parent's stream; statistics are gathered per
//! tile and merged in tile order between passes: the same seed gives the same image at any
//! thread count.

pub mod cache;
pub mod trace;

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
use cache::{RrsCache, TileSums};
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
}

impl Default for RrsSettings {
    fn default() -> Self {
        RrsSettings { method: Rrs::Throughput, min: 0.05, max: 20.0, depth: 1, max_branches: 1000 }
    }
}

/// Depth from which throughput roulette applies as well (see the module docs).
pub const ROULETTE_ALWAYS_DEPTH: i32 = 64;

/// The options of [`RrsSettings`] (see [`super::registry`]).
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec {
        name: "rrs",
        default: OptionDefault::Value("throughput"),
        doc: "Russian roulette and splitting: throughput (Mitsuba's roulette), adrrs or ears (learnt, with splitting)",
    },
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
];

impl RrsSettings {
    /// Read `rrs`, `rrs_min`, `rrs_max`, `rrs_depth` and `rrs_max_branches`.
    pub fn from_props(props: &Properties) -> Result<RrsSettings> {
        let method = match props.string("rrs", "throughput")?.as_str() {
            "throughput" => Rrs::Throughput,
            "adrrs" => Rrs::Adrrs,
            "ears" => Rrs::Ears,
            other => return Err(props.error("rrs", format!("'{other}' is not one of throughput, adrrs, ears"))),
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
        Ok(RrsSettings { method, min, max, depth: depth as i32, max_branches: max_branches as u32 })
    }

    /// Whether a learnt method is on (else the plain render loop runs).
    pub fn learns(&self) -> bool {
        self.method != Rrs::Throughput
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
    /// The image of the passes so far, +0.01 (None before the first pass).
    pixels: Option<Image>,
    image_factor: f32,
    samples: u64,
    rays: u64,
    paths: u64,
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
    /// The largest errors (with their costs), most OUTLIERS of them, largest first.
    largest: Vec<(f64, f64)>,
}

/// Camera samples with the largest errors left out of EARS's image factor (the authors' 10).
const OUTLIERS: usize = 10;

impl ImageSums {
    fn add(&mut self, error: f64, cost: &SampleCost) {
        self.count += 1;
        self.error += error;
        self.rays += cost.rays;
        self.paths += cost.paths as u64;
        keep_largest(&mut self.largest, (error, cost.rays as f64));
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
    if list.len() == OUTLIERS && list.last().is_some_and(|l| l.0 >= item.0) {
        return;
    }
    let at = list.partition_point(|l| l.0 >= item.0);
    list.insert(at, item);
    list.truncate(OUTLIERS);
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

/// Statistics of the splitting over a render (the paths and rays of every pass's camera
/// samples).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrsStats {
    /// Paths per camera sample (1 without splitting, below 1 never: a camera sample is one path
    /// at least).
    pub paths_per_sample: f64,
    /// Rays per camera sample (camera, continuation and shadow rays).
    pub rays_per_sample: f64,
}

impl RrsState {
    /// A state that has learnt nothing yet.
    pub fn new(scene: &Scene, settings: RrsSettings) -> RrsState {
        RrsState {
            settings,
            cache: RrsCache::new(scene.bbox),
            pixels: None,
            image_factor: 0.0,
            samples: 0,
            rays: 0,
            paths: 0,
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
        let ctx = Context { scene, path, rrs: &self.settings, cache: &self.cache, image_factor: self.image_factor };
        let pixel = self.pixels.as_ref().map(|img| {
            let x = (pos.x.max(0.0) as u32).min(img.width - 1);
            let y = (pos.y.max(0.0) as u32).min(img.height - 1);
            img.data[(y * img.width + x) as usize]
        });
        let (l, cost) = trace::radiance(&ctx, strategy, scratch, &mut tile.sums, pixel, ray, sampler);
        // EARS's image statistics: the relative squared error against the estimate.
        let error = match pixel {
            Some(i) if crate::spectrum::is_finite(l) => {
                let d = (l - (i - Rgb::splat(0.01))) / i;
                (d * d).element_sum() as f64 / 3.0
            }
            _ => 0.0,
        };
        tile.image.add(error, &cost);
        l
    }

    /// After a pass: learn from its tiles (in tile order), and take the image so far (`spp`
    /// samples per pixel), smoothed, as the next pass's pixel estimate.
    pub fn learn<'a>(&mut self, tiles: impl IntoIterator<Item = &'a RrsTile> + Clone, image: Image, spp: u32) {
        self.cache.learn(tiles.clone().into_iter().map(|t| &t.sums));
        let mut all = ImageSums::default();
        for t in tiles {
            all.merge(&t.image);
        }
        self.samples += all.count;
        self.rays += all.rays;
        self.paths += all.paths;
        if self.pixels.is_some() {
            // Errors are measured against an estimate from the passes before this one.
            let n = all.count as f64 - all.largest.len() as f64;
            let error = all.error - all.largest.iter().map(|l| l.0).sum::<f64>();
            let cost = all.rays as f64 - all.largest.iter().map(|l| l.1).sum::<f64>();
            if n > 0.0 && error > 0.0 && cost > 0.0 {
                self.image_factor = ((cost / n) / (error / n)).sqrt() as f32;
            }
        }
        let mut image = box_blur(&image, blur_radius(spp));
        for p in &mut image.data {
            *p = if crate::spectrum::is_finite(*p) { p.max(Rgb::ZERO) + Rgb::splat(0.01) } else { Rgb::splat(0.01) };
        }
        self.pixels = Some(image);
    }

    /// The statistics so far.
    pub fn stats(&self) -> RrsStats {
        let n = self.samples.max(1) as f64;
        RrsStats { paths_per_sample: self.paths as f64 / n, rays_per_sample: self.rays as f64 / n }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
