//! The ground truth of the inspector: the incident radiance at a vertex, by brute force.
//!
//! Every direction pixel of a [`View`] takes `spp` directions jittered inside it; each traces a
//! path from the vertex with the `path` integrator (NEE and MIS) for the depth the camera path
//! has left, and splits what it finds into the emission seen directly along the direction and
//! the rest. The sums are kept per quantity and per half of the samples (even and odd), so the
//! truth's own noise can be measured.

use rayon::prelude::*;

use super::views::View;
use super::{InspectSettings, InspectVertex};
use crate::bsdf::TransportMode;
use crate::integrator::path::{self, emission, PathSettings};
use crate::integrator::Cancel;
use crate::math::Vec3;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::{is_finite, luminance, Rgb};

/// The quantities the brute force averages per direction pixel (luminance).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Incident radiance L_i.
    Radiance = 0,
    /// L_i without the emission seen directly (what NEE does not sample).
    Indirect = 1,
    /// L_i·|cos θ| (what photons deposit).
    RadianceCos = 2,
    /// The indirect part of L_i·|cos θ|.
    IndirectCos = 3,
    /// L_i·f·|cos θ|: the integrand of the pixel's estimate at this vertex.
    Product = 4,
    /// The indirect part of L_i·f·|cos θ|.
    IndirectProduct = 5,
    /// L_i as a path-traced training sample sees it: the indirect part plus the emission seen
    /// directly, weighted by the power heuristic of the vertex's sampling density against NEE
    /// (what `ppg` splats).
    MisRadiance = 6,
    /// [`Quantity::MisRadiance`]·f·|cos θ|.
    MisProduct = 7,
}

/// Number of [`Quantity`] values.
pub const QUANTITIES: usize = 8;

/// Pixel means of every [`Quantity`] over a view, for all samples and for each half.
#[derive(Clone, Debug)]
pub struct Truth {
    /// The view.
    pub view: View,
    /// Samples per direction pixel.
    pub spp: u32,
    /// `mean[q][pixel]` over all samples (0 outside the view's domain).
    pub mean: [Vec<f64>; QUANTITIES],
    /// `halves[h][q][pixel]`: the mean over the even (h = 0) or odd (h = 1) samples.
    pub halves: [[Vec<f64>; QUANTITIES]; 2],
    /// Path samples whose radiance was not finite (dropped).
    pub nonfinite: u64,
}

/// Brute-force the [`Quantity`] maps of `view` at `vertex` with `settings.truth_spp` samples per
/// direction pixel from `settings.seed`; `camera_path` holds the depth limit
/// and Russian roulette of the integrator being inspected, `sampling` the vertex's sampling
/// density (for [`Quantity::MisRadiance`]). `progress` receives the fraction of rows done.
pub fn brute_force(
    scene: &Scene,
    vertex: &InspectVertex,
    view: View,
    settings: &InspectSettings,
    camera_path: &PathSettings,
    sampling: &(dyn Fn(Vec3) -> f32 + Sync),
    progress: &(dyn Fn(f64) + Sync),
) -> Truth {
    let (spp, seed) = (settings.truth_spp, settings.seed);
    let rows_done = std::sync::atomic::AtomicU32::new(0);
    let cancel = Cancel::current();
    // The path from the vertex may use the segments the camera path has left after it.
    let rest = PathSettings {
        max_depth: if camera_path.max_depth < 0 {
            -1
        } else {
            (camera_path.max_depth - 1 - vertex.depth as i32).max(0)
        },
        hide_emitters: false,
        ..camera_path.clone()
    };
    let si = &vertex.si;
    let bsdf = &scene.bsdfs[vertex.bsdf as usize];
    let tag = match view {
        View::Disk { .. } => 1u64 << 40,
        View::LatLong { .. } => 2u64 << 40,
    };
    let rows: Vec<(Vec<[[f64; QUANTITIES]; 2]>, u64)> = (0..view.height())
        .into_par_iter()
        .map(|y| {
            let mut row = vec![[[0.0f64; QUANTITIES]; 2]; view.width() as usize];
            if cancel.as_ref().is_some_and(Cancel::is_cancelled) {
                return (row, 0);
            }
            let mut bad = 0u64;
            for x in 0..view.width() {
                let pixel = y as u64 * view.width() as u64 + x as u64;
                for s in 0..spp as u64 {
                    let mut sampler = Sampler::for_pixel_sample(seed, tag | pixel, s);
                    let u = sampler.next_2d();
                    let Some(local) = view.direction(x, y, u.x, u.y) else { continue };
                    if rest.max_depth == 0 {
                        continue;
                    }
                    let d = vertex.frame.to_world(local);
                    let cos = local.z.abs();
                    let f = bsdf.eval(TransportMode::Radiance, si.uv, si.wi, si.sh.to_local(d));
                    let ray = si.spawn_ray(d);
                    let hit = scene.intersect(&ray);
                    let direct = emission(scene, &ray, hit.as_ref(), Rgb::ONE, si.p, 1.0, true);
                    let direct_mis = emission(scene, &ray, hit.as_ref(), Rgb::ONE, si.p, sampling(d), false);
                    let total = path::radiance(scene, &rest, ray, &mut sampler);
                    if !is_finite(total) || !is_finite(direct) || !is_finite(direct_mis) || !is_finite(f) {
                        bad += 1;
                        continue;
                    }
                    let indirect = (total - direct).max(Rgb::ZERO);
                    let mis = indirect + direct_mis;
                    let values = [
                        luminance(total),
                        luminance(indirect),
                        luminance(total) * cos,
                        luminance(indirect) * cos,
                        luminance(total * f),
                        luminance(indirect * f),
                        luminance(mis),
                        luminance(mis * f),
                    ];
                    let half = &mut row[x as usize][(s % 2) as usize];
                    for (sum, v) in half.iter_mut().zip(values) {
                        *sum += v as f64;
                    }
                }
            }
            let done = rows_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(done as f64 / view.height() as f64);
            (row, bad)
        })
        .collect();
    let n = view.len();
    let mut mean: [Vec<f64>; QUANTITIES] = std::array::from_fn(|_| vec![0.0; n]);
    let mut halves: [[Vec<f64>; QUANTITIES]; 2] = std::array::from_fn(|_| std::array::from_fn(|_| vec![0.0; n]));
    let even = spp.div_ceil(2).max(1) as f64;
    let odd = (spp / 2).max(1) as f64;
    let mut nonfinite = 0;
    for (y, (row, bad)) in rows.into_iter().enumerate() {
        nonfinite += bad;
        for (x, sums) in row.into_iter().enumerate() {
            let i = y * view.width() as usize + x;
            for q in 0..QUANTITIES {
                mean[q][i] = (sums[0][q] + sums[1][q]) / spp.max(1) as f64;
                halves[0][q][i] = sums[0][q] / even;
                halves[1][q][i] = sums[1][q] / odd;
            }
        }
    }
    Truth { view, spp, mean, halves, nonfinite }
}
