//! The `ppg` render driver: training iterations that double their passes, each rendering a
//! fresh image with the previous iteration's SD-tree while splatting into the next one; the last
//! iteration's image is the result.

use std::sync::atomic::{AtomicU64, Ordering};

use guiding::sdtree::{SdRecord, SdTree};

use super::path::{radiance, TreeState};
use super::{spp_schedule, PpgSettings};
use crate::error::Result;
use crate::film::{Film, Image};
use crate::integrator::guided::train::scene_bounds;
use crate::integrator::{
    check_cancel, render_pass, tiles, Cancel, Clock, Observer, RenderOutput, RenderSettings, Snapshots,
};
use crate::math::Vec2;
use crate::scene::Scene;
use crate::spectrum::luminance;

/// Per-pixel variance above this is clamped when the driver estimates the image variance (the
/// authors' guard against fireflies).
const VARIANCE_CLAMP: f64 = 1e4;

/// The automatic extension trusts the variance extrapolation only after this many samples per
/// pixel (the authors' threshold).
const TRUSTED_SPP: u32 = 256;

/// Render `scene` with `ppg` (see the module documentation of [`super`]).
pub fn render(
    scene: &Scene,
    settings: &PpgSettings,
    rs: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
    observer: Option<Observer>,
) -> Result<RenderOutput> {
    render_keeping_tree(scene, settings, rs, progress, observer).map(|(out, _)| out)
}

/// [`render`], also returning the SD-tree whose sampling trees guided the kept iteration (what
/// `pathguide inspect` shows).
pub fn render_keeping_tree(
    scene: &Scene,
    settings: &PpgSettings,
    rs: &RenderSettings,
    progress: &(dyn Fn(f64) + Sync),
    observer: Option<Observer>,
) -> Result<(RenderOutput, SdTree)> {
    let mut clock = Clock::new();
    // Set from another thread (see `Cancel`): checked after every pass.
    let cancel = Cancel::current();
    let bounds = scene_bounds(scene);
    let mut tree = SdTree::new(bounds.min, bounds.max);
    let tiles = tiles(scene);
    let nonfinite = AtomicU64::new(0);
    let mut snapshots = Snapshots::new(observer);
    let spp_per_pass = settings.spp_per_pass;
    let schedule = match rs.time_budget {
        None => Some(spp_schedule(rs.spp.div_ceil(spp_per_pass))),
        Some(_) => None,
    };
    let total_passes: u32 = schedule.as_ref().map_or(0, |s| s.iter().sum());
    let mut passes_done = 0u32;
    // Sample indices continue across iterations, so every iteration draws fresh samples.
    let mut sample_index = 0u64;
    let mut built = false;
    let mut seconds_training = 0.0;
    let mut last_variance_at_end = f64::INFINITY;
    let mut splats: Vec<SdRecord> = Vec::new();
    let mut iteration = 0u32;
    // One pass of `spp_per_pass` samples from `first` on; splats come back per tile (empty
    // unless `training`).
    let run_pass = |tree: &SdTree, built: bool, training: bool, first: u64| {
        let state = TreeState { tree, built, training };
        let (w, h) = (scene.film.width as f32, scene.film.height as f32);
        render_pass(
            scene,
            &tiles,
            rs.seed,
            first..first + spp_per_pass as u64,
            &nonfinite,
            Vec::new,
            |pos, sampler, out: &mut Vec<SdRecord>| {
                let ray = scene.camera.generate_ray(Vec2::new(pos.x / w, pos.y / h));
                radiance(scene, settings, &state, ray, sampler, out)
            },
        )
    };
    loop {
        let iteration_start = clock.seconds();
        let (planned, mut last_iteration) = match &schedule {
            Some(s) => (s[iteration as usize], iteration as usize + 1 == s.len()),
            None => (1u32.checked_shl(iteration).unwrap_or(u32::MAX), false),
        };
        tree.refine_and_reset(
            settings.split_threshold(iteration),
            settings.max_directional_depth,
            settings.directional_threshold,
        );
        let mut film = Film::new(&scene.film);
        let mut spp = 0u32;
        let mut passes = Vec::new();
        let mut passes_this = 0u32;
        snapshots.restart();
        loop {
            let pass_start = clock.seconds();
            let buffers = run_pass(&tree, built, !last_iteration, sample_index);
            check_cancel(&cancel)?;
            splats.clear();
            for (b, records) in &buffers {
                film.merge(b);
                splats.extend_from_slice(records);
            }
            drop(buffers);
            if !last_iteration {
                tree.record(&splats, settings.directional_filter, settings.fraction_loss);
            }
            sample_index += spp_per_pass as u64;
            spp += spp_per_pass;
            passes_this += 1;
            passes_done += 1;
            let now = clock.seconds();
            passes.push((now, spp));
            let per_pass = now - pass_start;
            let end = match rs.time_budget {
                None => {
                    progress(passes_done as f64 / total_passes as f64);
                    passes_this >= planned
                }
                Some(budget) => {
                    progress((now / budget).min(1.0));
                    if budget - now < per_pass {
                        // The budget ends inside this iteration: its image is the result.
                        last_iteration = true;
                        true
                    } else if !last_iteration && passes_this >= planned {
                        // The authors' automatic sample combination: keep this iteration's image
                        // and render into it to the end of the budget when the next iteration could
                        // not finish, or when the extrapolated variance at the end stops falling.
                        let seconds_iteration = now - iteration_start;
                        let remaining = budget - now;
                        let variance_at_end = seconds_iteration * mean_variance(&film, spp) / remaining.max(1e-9);
                        let extend = remaining < 2.0 * seconds_iteration
                            || (sample_index > TRUSTED_SPP as u64 && variance_at_end > last_variance_at_end);
                        last_variance_at_end = variance_at_end;
                        last_iteration = settings.automatic_combination && extend;
                        !last_iteration
                    } else {
                        false
                    }
                }
            };
            snapshots.offer(&mut clock, &film, spp, !last_iteration, end && last_iteration);
            if end {
                break;
            }
        }
        if last_iteration {
            let out = RenderOutput {
                image: film.develop(),
                variance: film.develop_variance(),
                spp,
                seconds_training,
                seconds_rendering: clock.seconds() - seconds_training,
                nonfinite_samples: nonfinite.load(Ordering::Relaxed),
                guiding_memory_bytes: tree.memory_bytes(),
                cache_records: tree.leaf_count() as u64,
                training_passes: iteration,
                passes,
                splitting: None,
            };
            return Ok((out, tree));
        }
        tree.build();
        built = true;
        iteration += 1;
        seconds_training = clock.seconds();
    }
}

/// Mean over pixels of the per-sample luminance variance (each pixel clamped), the authors'
/// estimate of how noisy an iteration's samples are.
fn mean_variance(film: &Film, spp: u32) -> f64 {
    let variance: Image = film.develop_variance();
    let n = variance.data.len().max(1) as f64;
    variance.data.iter().map(|v| (luminance(*v) as f64 * spp as f64).min(VARIANCE_CLAMP)).sum::<f64>() / n
}
