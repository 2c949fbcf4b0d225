//! The statistics of a render, as `pathguide render --stats` writes them and the Python module's
//! `RenderResult.stats` returns them: one list of named values, built here only, that each front
//! end converts (to JSON, to a Python dict).

use std::path::Path;

use super::RenderOutput;

/// One statistic's value.
#[derive(Clone, Debug, PartialEq)]
pub enum StatValue {
    /// A count (pixels, samples, bytes, passes...).
    UInt(u64),
    /// A real number (seconds, rates, means); may be NaN (JSON `null`).
    Float(f64),
    /// Text.
    Str(String),
    /// No value (JSON `null`, Python `None`): e.g. the output file of a render that wrote none.
    Null,
    /// A list of real numbers (the per-channel image mean).
    Floats(Vec<f64>),
    /// The render passes of the kept image: (seconds since the start, samples per pixel so far).
    Passes(Vec<(f64, u32)>),
}

/// What the statistics need beyond the [`RenderOutput`].
#[derive(Clone, Debug)]
pub struct StatsContext<'a> {
    /// The integrator's name.
    pub integrator: &'a str,
    /// The scene file.
    pub scene: &'a Path,
    /// The image written, if any.
    pub output: Option<&'a Path>,
    /// Film width in pixels.
    pub width: u32,
    /// Film height in pixels.
    pub height: u32,
    /// The user seed.
    pub seed: u64,
    /// Worker threads used.
    pub threads: usize,
    /// Seconds spent loading the scene and building the integrator.
    pub seconds_loading: f64,
    /// Wall-clock seconds of the whole run (loading, rendering, writing).
    pub seconds_wall: f64,
}

/// The keys of [`stats_fields`], in its order.
pub const STATS_KEYS: &[&str] = &[
    "integrator",
    "scene",
    "output",
    "width",
    "height",
    "spp",
    "seed",
    "threads",
    "seconds_total",
    "seconds_training",
    "seconds_rendering",
    "seconds_loading",
    "seconds_wall",
    "paths_per_second",
    "guiding_memory_bytes",
    "cache_records",
    "training_passes",
    "image_mean",
    "nonfinite_samples",
    "passes",
    "paths_per_sample",
    "rays_per_sample",
    "rrs_learnt_share",
    "rrs_memory_bytes",
    "version",
];

/// The statistics of render `out` (keys [`STATS_KEYS`]): `seconds_total` is training plus
/// rendering, `paths_per_second` camera paths (pixels × spp) per second of rendering, `passes`
/// the kept image's passes, `paths_per_sample` and `rays_per_sample` what a camera sample cost
/// with `rrs=adrrs|ears` (null otherwise) in its passes with the learnt method, and
/// `rrs_learnt_share` the share of camera samples those passes rendered (below 1 where a time
/// budget's probe and fallback rendered the rest with throughput roulette), `rrs_memory_bytes`
/// what the learnt roulette holds at the end (its cache and per-pixel estimates; null without
/// one), `version` the renderer's.
pub fn stats_fields(ctx: &StatsContext, out: &RenderOutput) -> Vec<(&'static str, StatValue)> {
    use StatValue::*;
    let pixels = ctx.width as f64 * ctx.height as f64;
    let paths_per_second =
        if out.seconds_rendering > 0.0 { pixels * out.spp as f64 / out.seconds_rendering } else { 0.0 };
    vec![
        ("integrator", Str(ctx.integrator.to_string())),
        ("scene", Str(ctx.scene.display().to_string())),
        ("output", ctx.output.map_or(Null, |p| Str(p.display().to_string()))),
        ("width", UInt(ctx.width as u64)),
        ("height", UInt(ctx.height as u64)),
        ("spp", UInt(out.spp as u64)),
        ("seed", UInt(ctx.seed)),
        ("threads", UInt(ctx.threads as u64)),
        ("seconds_total", Float(out.seconds_training + out.seconds_rendering)),
        ("seconds_training", Float(out.seconds_training)),
        ("seconds_rendering", Float(out.seconds_rendering)),
        ("seconds_loading", Float(ctx.seconds_loading)),
        ("seconds_wall", Float(ctx.seconds_wall)),
        ("paths_per_second", Float(paths_per_second)),
        ("guiding_memory_bytes", UInt(out.guiding_memory_bytes)),
        ("cache_records", UInt(out.cache_records)),
        ("training_passes", UInt(out.training_passes as u64)),
        ("image_mean", Floats(out.image.mean().to_vec())),
        ("nonfinite_samples", UInt(out.nonfinite_samples)),
        ("passes", Passes(out.passes.clone())),
        ("paths_per_sample", out.splitting.map_or(Null, |s| Float(s.paths_per_sample))),
        ("rays_per_sample", out.splitting.map_or(Null, |s| Float(s.rays_per_sample))),
        ("rrs_learnt_share", out.splitting.map_or(Null, |s| Float(s.learnt_share))),
        ("rrs_memory_bytes", out.splitting.map_or(Null, |s| UInt(s.memory_bytes))),
        ("version", Str(env!("CARGO_PKG_VERSION").to_string())),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::film::Image;

    #[test]
    fn fields_follow_the_key_list() {
        let out = RenderOutput {
            image: Image::new(2, 1),
            variance: Image::new(2, 1),
            spp: 8,
            seconds_training: 1.0,
            seconds_rendering: 2.0,
            nonfinite_samples: 0,
            guiding_memory_bytes: 0,
            cache_records: 0,
            training_passes: 0,
            passes: vec![(2.0, 8)],
            splitting: None,
        };
        let ctx = StatsContext {
            integrator: "path",
            scene: Path::new("a.xml"),
            output: None,
            width: 2,
            height: 1,
            seed: 3,
            threads: 1,
            seconds_loading: 0.5,
            seconds_wall: 4.0,
        };
        let fields = stats_fields(&ctx, &out);
        let keys: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
        assert_eq!(keys, STATS_KEYS);
        let get = |k: &str| fields.iter().find(|(key, _)| *key == k).map(|(_, v)| v.clone());
        assert_eq!(get("seconds_total"), Some(StatValue::Float(3.0)));
        // 2 pixels × 8 spp in 2 s.
        assert_eq!(get("paths_per_second"), Some(StatValue::Float(8.0)));
        assert_eq!(get("output"), Some(StatValue::Null));
    }
}
