//! The camera path of ADRRS and EARS: the vertex of [`crate::integrator::trace`] (emission with
//! MIS, next-event estimation, the strategy's scattering routine) made recursive, so that a
//! vertex can continue in several branches (see the module docs of [`super`]).

use crate::bsdf::flags;
use crate::geometry::Ray;
use crate::integrator::path::{draw_light, emission, light_contribution, unoccluded, PathSettings};
use crate::integrator::trace::{Scatter, ScatterSample, Strategy};
use crate::math::Vec3;
use crate::sampler::{mix64, Sampler};
use crate::scene::Scene;
use crate::spectrum::Rgb;

use super::cache::{RrsCache, TileSums};
use super::{branches, Rrs, RrsSettings, ROULETTE_ALWAYS_DEPTH};

/// What every vertex of a pass reads.
#[derive(Clone, Copy)]
pub struct Context<'c> {
    /// The scene.
    pub scene: &'c Scene,
    /// Depth limits, throughput roulette and emitter visibility.
    pub path: &'c PathSettings,
    /// The method and its bounds.
    pub rrs: &'c RrsSettings,
    /// The cache, frozen for the pass.
    pub cache: &'c RrsCache,
    /// EARS: the estimates of the camera rays' hits per pixel (empty: the cache answers there
    /// too).
    pub primary: &'c [super::cache::Estimate],
    /// EARS's image factor √(C_img / V_img) of the last pass (0 before there is one).
    pub image_factor: f32,
}

/// What one camera sample gathers and how much it cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleCost {
    /// Rays traced (camera, continuation and shadow rays).
    pub rays: u64,
    /// Paths the sample's tree ended in (1 without splitting).
    pub paths: u32,
}

/// Radiance along camera ray `ray` for the pixel of index `index` whose estimate is `pixel`
/// (`None`: nothing learnt yet, throughput roulette everywhere); its vertices' estimates are
/// added to `sums`.
#[allow(clippy::too_many_arguments)] // each is a distinct role
pub fn radiance<S: Strategy>(
    ctx: &Context,
    strategy: &S,
    scratch: &mut S::Scratch,
    sums: &mut TileSums,
    pixel: Option<Rgb>,
    index: u32,
    ray: Ray,
    sampler: &mut Sampler,
) -> (Rgb, SampleCost) {
    let mut walk = Walk { sums, pixel, index, paths: 1 };
    let start = Previous { p: ray.o, pdf: 1.0, delta: true };
    let (l, rays) = if ctx.path.max_depth == 0 {
        (Rgb::ZERO, 0)
    } else {
        vertex(ctx, strategy, scratch, &mut walk, ray, Rgb::ONE, 0, 1.0, start, sampler)
    };
    (l, SampleCost { rays: rays + 1, paths: walk.paths })
}

struct Walk<'w> {
    sums: &'w mut TileSums,
    /// The pixel estimate I + 0.01, per channel (None: no learnt factor).
    pixel: Option<Rgb>,
    /// The pixel's index in the film.
    index: u32,
    paths: u32,
}

/// The vertex a ray left: for the MIS weight of an emitter it hits.
#[derive(Clone, Copy)]
struct Previous {
    p: Vec3,
    /// Density of the direction, times the expected number of branches drawn with it.
    pdf: f32,
    delta: bool,
}

/// Radiance arriving at `ray`'s origin along it, and the rays traced for it after `ray`
/// itself. `throughput` (camera to here) only steers the factors.
#[allow(clippy::too_many_arguments)]
fn vertex<S: Strategy>(
    ctx: &Context,
    strategy: &S,
    scratch: &mut S::Scratch,
    walk: &mut Walk,
    ray: Ray,
    throughput: Rgb,
    depth: i32,
    eta: f32,
    prev: Previous,
    sampler: &mut Sampler,
) -> (Rgb, u64) {
    let (scene, settings) = (ctx.scene, ctx.path);
    let si = scene.intersect(&ray);
    let mut result = Rgb::ZERO;
    if !(settings.hide_emitters && depth == 0) {
        result += emission(scene, &ray, si.as_ref(), Rgb::ONE, prev.p, prev.pdf, prev.delta);
    }
    let Some(si) = si else { return (result, 0) };
    if settings.max_depth >= 0 && depth + 1 >= settings.max_depth {
        return (result, 0);
    }
    let bsdf_index = scene.shapes[si.shape as usize].bsdf;
    let bsdf = &scene.bsdfs[bsdf_index as usize];
    let smooth = bsdf.flags() & flags::SMOOTH != 0;

    // The factor, from the cache (smooth vertices, once something is learnt).
    let (mut estimate, slot) = if smooth { ctx.cache.lookup(si.p, ray.d) } else { Default::default() };
    let primary = depth == 0 && ctx.rrs.method == Rrs::Ears;
    if primary {
        // A camera ray's hit reads the statistics of its own pixel (see the module docs).
        estimate = ctx.primary.get(walk.index as usize).copied().unwrap_or_default();
    }
    let learnt = match walk.pixel {
        Some(pixel) if smooth && depth + 1 >= ctx.rrs.depth && estimate.weight > 0.0 => {
            factor(ctx, estimate, throughput, pixel).map(|q| {
                if walk.paths >= ctx.rrs.max_branches {
                    q.min(1.0)
                } else {
                    q
                }
            })
        }
        _ => None,
    };
    let mis_count = learnt.unwrap_or(1.0);

    // Next-event estimation, once per vertex; the branches count q times in its MIS weight.
    let mut rays = 0u64;
    let light = draw_light(scene, &si, smooth, sampler);
    let located = strategy.locate(&si, bsdf, depth);
    if light.is_some() {
        rays += 1;
    }
    let light = light.filter(|es| unoccluded(scene, &si, es));
    let routine = strategy.vertex(&si, bsdf, bsdf_index, located, scratch);
    let nee = match light {
        Some(es) => light_contribution(&es, Rgb::ONE, |d, need_pdf| {
            let (f, pdf) = routine.eval_pdf(&si, d, need_pdf);
            (f, pdf * mis_count)
        }),
        None => Rgb::ZERO,
    };
    result += nee;

    // The branches: their number, their directions (each from a stream of its own), then
    // their radiance.
    let n = match learnt {
        Some(q) => branches(q, sampler.next_1d()),
        None => 1,
    };
    let q = learnt.unwrap_or(1.0);
    if n == 0 {
        drop(routine);
        return (result, rays);
    }
    walk.paths += n - 1;
    let here = Here { si: &si, smooth, slot, primary, nee, throughput, depth, eta, q, learnt: learnt.is_some() };
    if n == 1 {
        // The common case: one branch, on the vertex's own stream, nothing to allocate.
        let s = routine.sample(&si, sampler).map(|(s, _)| s);
        drop(routine);
        let (l, r) = here.branch(ctx, strategy, scratch, walk, s, sampler);
        result += l;
        rays += r;
    } else {
        let base = ((sampler.next_u32() as u64) << 32) | sampler.next_u32() as u64;
        let directions: Vec<(Option<ScatterSample>, Sampler)> = (0..n as u64)
            .map(|i| {
                let mut branch = Sampler::from_seed(mix64(base ^ mix64(i + 1)), mix64(base.wrapping_add(i)));
                (routine.sample(&si, &mut branch).map(|(s, _)| s), branch)
            })
            .collect();
        drop(routine);
        for (s, mut branch) in directions {
            let (l, r) = here.branch(ctx, strategy, scratch, walk, s, &mut branch);
            result += l;
            rays += r;
        }
    }
    (result, rays)
}

/// A vertex whose branches are being traced.
struct Here<'h> {
    si: &'h crate::geometry::SurfaceInteraction,
    smooth: bool,
    slot: super::cache::Slot,
    /// A camera ray's hit under EARS: its estimates train its pixel's statistics too.
    primary: bool,
    nee: Rgb,
    throughput: Rgb,
    depth: i32,
    eta: f32,
    /// The splitting factor (1 where throughput roulette decides).
    q: f32,
    /// Whether `q` is learnt.
    learnt: bool,
}

impl Here<'_> {
    /// Trace the branch that sampled `s` (`None`: the sampling failed) with `sampler`: its
    /// radiance towards the vertex divided by q, and its rays. Its own estimate of the reflected
    /// radiance (NEE plus the branch, not divided by q) trains the cache.
    #[allow(clippy::too_many_arguments)]
    fn branch<S: Strategy>(
        &self,
        ctx: &Context,
        strategy: &S,
        scratch: &mut S::Scratch,
        walk: &mut Walk,
        s: Option<ScatterSample>,
        sampler: &mut Sampler,
    ) -> (Rgb, u64) {
        let Some(s) = s else {
            if self.smooth {
                walk.sums.add(self.slot, self.nee, Rgb::ZERO, 0.0);
                if self.primary {
                    walk.sums.add_primary(walk.index, self.nee, Rgb::ZERO, 0.0);
                }
            }
            return (Rgb::ZERO, 0);
        };
        let (q, settings) = (self.q, ctx.path);
        // The branch's estimator weight: f·cos/p, and the roulette's 1/q_rr where throughput
        // roulette decides (and deep down always).
        let mut weight = s.weight;
        let eta = self.eta * s.eta;
        let depth = self.depth + 1;
        let beta_max = (self.throughput * weight / q).max_element();
        let mut alive = beta_max > 0.0 && beta_max.is_finite();
        if alive && (!self.learnt || depth >= ROULETTE_ALWAYS_DEPTH) && depth >= settings.rr_depth {
            let survive = (beta_max * eta * eta).min(0.95);
            alive = sampler.next_1d() < survive;
            weight /= survive;
        }
        let (mut l, mut rays) = (Rgb::ZERO, 0u64);
        if alive {
            let next = self.si.spawn_ray(s.d);
            let prev = Previous { p: self.si.p, pdf: if s.delta { s.pdf } else { s.pdf * q }, delta: s.delta };
            let throughput = self.throughput * weight / q;
            let (li, r) = vertex(ctx, strategy, scratch, walk, next, throughput, depth, eta, prev, sampler);
            l = weight * li;
            rays = r + 1;
        }
        if self.smooth {
            walk.sums.add(self.slot, self.nee, l, rays as f64);
            if self.primary {
                walk.sums.add_primary(walk.index, self.nee, l, rays as f64);
            }
        }
        (l / q, rays)
    }
}

/// The learnt splitting factor at a vertex with cache estimate `e`, throughput `throughput`
/// and pixel estimate `pixel` (+0.01), or `None` where the method has no answer.
#[inline]
fn factor(ctx: &Context, e: super::cache::Estimate, throughput: Rgb, pixel: Rgb) -> Option<f32> {
    let relative = throughput / pixel;
    let q = match ctx.rrs.method {
        Rrs::Throughput => return None,
        Rrs::Adrrs => {
            if e.lr.max_element() <= 0.0 {
                return None;
            }
            super::weight_window((relative * e.lr).element_sum() / 3.0)
        }
        Rrs::Ears => {
            if ctx.image_factor <= 0.0 {
                return None;
            }
            let r2 = relative * relative;
            let by_second = ((r2 * e.second_per_cost).element_sum() / 3.0).sqrt() * ctx.image_factor;
            let by_variance = ((r2 * e.variance_per_cost).element_sum() / 3.0).sqrt() * ctx.image_factor;
            // The authors' rule: split by the variance only when both advise splitting; roulette
            // by the second moment.
            if by_second > 1.0 {
                if by_variance < 1.0 {
                    1.0
                } else {
                    by_variance
                }
            } else {
                by_second
            }
        }
    };
    q.is_finite().then(|| ctx.rrs.clamp(q))
}
