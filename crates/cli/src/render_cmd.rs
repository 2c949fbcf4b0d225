//! `pathguide render SCENE.xml ...`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use render::integrator::stats::{stats_fields, StatValue, StatsContext};
use render::integrator::{self, Integrator, RenderSettings};
use render::scene::Scene;
use render::Error;

/// Arguments of `render`.
#[derive(Args)]
pub struct RenderArgs {
    /// The Mitsuba 3 scene (XML).
    scene: PathBuf,
    /// Integrator: path, vorba, product, guided or ppg (default: the scene's, else path).
    #[arg(long)]
    integrator: Option<String>,
    /// Samples per pixel (default: the scene's sampler sample_count).
    #[arg(long, conflicts_with = "time", allow_negative_numbers = true)]
    spp: Option<i64>,
    /// Wall-clock budget in seconds, training included: whole passes are rendered until it is spent.
    #[arg(long, allow_negative_numbers = true)]
    time: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Override the integrator's max_depth (-1 = unbounded).
    #[arg(long, allow_negative_numbers = true)]
    max_depth: Option<i64>,
    /// Override the film resolution, WxH.
    #[arg(long)]
    resolution: Option<String>,
    /// Output OpenEXR file (a PNG preview is written beside it).
    #[arg(short = 'o', long = "output")]
    output: Option<PathBuf>,
    /// Write statistics as JSON to this file.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Set a scene parameter (Mitsuba's -D): -D name=value.
    #[arg(short = 'D', value_name = "NAME=VALUE")]
    define: Vec<String>,
    /// Integrator option: --opt key=value.
    #[arg(long = "opt", value_name = "KEY=VALUE")]
    opt: Vec<String>,
    /// Guided integrators: write the trained guiding cache to FILE.
    #[arg(long, value_name = "FILE")]
    save_guiding: Option<PathBuf>,
    /// Guided integrators: render with the guiding cache in FILE instead of training.
    #[arg(long, value_name = "FILE")]
    load_guiding: Option<PathBuf>,
}

pub(crate) fn parse_kv(s: &str, what: &str) -> render::Result<(String, String)> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.trim().to_string())),
        _ => Err(Error::msg(format!("{what} '{s}' is not of the form key=value"))),
    }
}

fn parse_resolution(s: &str) -> render::Result<(u32, u32)> {
    let bad = || Error::msg(format!("--resolution '{s}' is not of the form WxH with positive integers"));
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 || w > render::film::MAX_FILM_SIDE || h > render::film::MAX_FILM_SIDE {
        return Err(bad());
    }
    Ok((w, h))
}

/// The default output name: the scene file's stem, or its folder's name for `scene.xml`.
fn default_output(scene: &Path) -> PathBuf {
    let stem = scene.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "render".into());
    let name = if stem == "scene" {
        scene
            .canonicalize()
            .ok()
            .and_then(|p| p.parent().and_then(|d| d.file_name()).map(|n| n.to_string_lossy().to_string()))
            .unwrap_or(stem)
    } else {
        stem
    };
    PathBuf::from(format!("{name}.exr"))
}

/// The checks `render` and `bench` share on `--spp`, `--time` and `--threads` (the render crate's,
/// which the Python module uses too).
pub(crate) use render::integrator::check_budget;

/// A progress bar on stderr, or `None` when `quiet` or stderr is not a terminal.
pub(crate) fn progress_bar(quiet: bool, message: String) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let pb = indicatif::ProgressBar::new(1000);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(message);
    Some(pb)
}

/// The worker threads: `threads` of them, or one per core.
pub(crate) fn thread_pool(threads: Option<usize>) -> render::Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        b = b.num_threads(t);
    }
    b.build().map_err(|e| Error::msg(format!("cannot start worker threads: {e}")))
}

pub fn run(a: RenderArgs) -> render::Result<()> {
    let t0 = Instant::now();
    check_budget(a.spp, a.time, a.threads)?;
    let defines = a.define.iter().map(|d| parse_kv(d, "-D")).collect::<render::Result<Vec<_>>>()?;
    let mut options = a.opt.iter().map(|d| parse_kv(d, "--opt")).collect::<render::Result<Vec<_>>>()?;
    if let Some(d) = a.max_depth {
        options.retain(|(k, _)| k != "max_depth");
        options.push(("max_depth".into(), d.to_string()));
    }
    let resolution = a.resolution.as_deref().map(parse_resolution).transpose()?;
    let output = a.output.clone().unwrap_or_else(|| default_output(&a.scene));
    if output.extension().and_then(|e| e.to_str()).map(|e| e.eq_ignore_ascii_case("exr")) != Some(true) {
        return Err(Error::msg(format!("output '{}' must end in .exr", output.display())));
    }

    let pool = thread_pool(a.threads)?;
    let threads = pool.current_num_threads();

    let mut scene = Scene::load(&a.scene, &defines)?;
    if let Some((w, h)) = resolution {
        scene.set_resolution(w, h)?;
    }
    let integrator_name = a.integrator.clone().unwrap_or_else(|| scene.integrator.plugin.clone());
    let integrator = Integrator::new(&integrator_name, Some(&scene.integrator.props), &options).map_err(|e| {
        if e.location.file.is_none() {
            e.with_file(&a.scene)
        } else {
            e
        }
    })?;
    let load_seconds = t0.elapsed().as_secs_f64();

    let settings = RenderSettings {
        spp: a.spp.map_or(scene.spp.max(1), |s| s as u32),
        time_budget: a.time,
        seed: a.seed,
        spp_per_pass: 0,
        load_guiding: a.load_guiding.clone(),
        save_guiding: a.save_guiding.clone(),
        first_sample: 0,
    };
    if a.load_guiding.is_some() || a.save_guiding.is_some() {
        integrator.entry().require_cache("--save-guiding and --load-guiding need")?;
    }
    let bar = progress_bar(a.quiet, format!("rendering {} with {}", a.scene.display(), integrator.name()));
    let progress = |f: f64| {
        if let Some(pb) = &bar {
            pb.set_position((f * 1000.0) as u64);
        }
    };
    let out = pool.install(|| integrator::render(&scene, &integrator, &settings, &progress))?;
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }

    // Statistics first, then the images; each file is written atomically.
    let png = output.with_extension("png");
    out.image.write_exr(&output)?;
    out.image.write_png(&png)?;
    let total = t0.elapsed().as_secs_f64();
    let pixels = scene.film.width as f64 * scene.film.height as f64;
    let seconds_total = out.seconds_training + out.seconds_rendering;
    let context = StatsContext {
        integrator: integrator.name(),
        scene: &a.scene,
        output: Some(&output),
        width: scene.film.width,
        height: scene.film.height,
        seed: a.seed,
        threads,
        seconds_loading: load_seconds,
        seconds_wall: total,
    };
    let stats = stats_json(&stats_fields(&context, &out));
    if let Some(path) = &a.stats {
        let text = serde_json::to_string_pretty(&stats).unwrap_or_default();
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, text + "\n")
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| Error::in_file(path, format!("cannot write stats: {e}")))?;
    }
    if !a.quiet {
        eprintln!(
            "pathguide: {} spp in {:.2} s ({:.2} M paths/s) -> {}",
            out.spp,
            seconds_total,
            pixels * out.spp as f64 / out.seconds_rendering.max(1e-9) / 1e6,
            output.display()
        );
    }
    Ok(())
}

/// The `--stats` JSON object of the shared statistics (`render::integrator::stats`).
pub(crate) fn stats_json(fields: &[(&'static str, StatValue)]) -> serde_json::Value {
    let value = |v: &StatValue| match v {
        StatValue::UInt(i) => serde_json::json!(i),
        StatValue::Float(f) => serde_json::json!(f),
        StatValue::Str(s) => serde_json::json!(s),
        StatValue::Null => serde_json::Value::Null,
        StatValue::Floats(v) => serde_json::json!(v),
        StatValue::Passes(p) => {
            serde_json::Value::Array(p.iter().map(|(t, s)| serde_json::json!({"seconds": t, "spp": s})).collect())
        }
    };
    serde_json::Value::Object(fields.iter().map(|(k, v)| (k.to_string(), value(v))).collect())
}
