//! `pathguide bench SCENE.xml... --integrators path,vorba,product,ppg (--time S | --spp N)
//! [--reference REF.exr]... --out DIR`: every scene with every integrator, one render after
//! another, at equal time (training included) or equal samples; DIR/results.json, the images
//! and DIR/index.html (see `report`).

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use clap::Args;
use render::film::Image;
use render::integrator::{self, registry, Integrator, RenderSettings, Snapshot};
use render::metrics::{self, ReferenceNoise};
use render::scene::Scene;
use render::Error;

use crate::compare::{halves_beside, read_halves};
use crate::render_cmd::{check_budget, parse_kv, progress_bar, thread_pool};
use crate::report::{self, fill_derived, BenchResults, ConvergencePoint, Meta, RunResult, SceneResult};

/// Arguments of `bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// The Mitsuba 3 scenes (XML).
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Integrators, comma-separated (default: those the registry benches by default; `pathguide
    /// integrators` lists them).
    #[arg(long, value_delimiter = ',')]
    integrators: Vec<String>,
    /// Equal time: wall-clock seconds per render, training included.
    #[arg(long, conflicts_with = "spp", required_unless_present = "spp", allow_negative_numbers = true)]
    time: Option<f64>,
    /// Equal samples: samples per pixel per render (ppg: all its iterations together).
    #[arg(long, allow_negative_numbers = true)]
    spp: Option<i64>,
    /// Reference image of each scene, in the order of the scenes (default: reference.exr beside
    /// the scene file, when there is one). Its halves `<stem>-a.exr` and `<stem>-b.exr` beside
    /// it, when both exist, give the noise-corrected relMSE.
    #[arg(long)]
    reference: Vec<PathBuf>,
    /// Output folder: results.json, index.html and the images.
    #[arg(long)]
    out: PathBuf,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Set a scene parameter (Mitsuba's -D) for every scene: -D name=value.
    #[arg(short = 'D', value_name = "NAME=VALUE")]
    define: Vec<String>,
    /// Integrator option, for one integrator (`--opt ppg:spatial_threshold=4000`) or for all
    /// (`--opt max_depth=8`).
    #[arg(long = "opt", value_name = "[INTEGRATOR:]KEY=VALUE")]
    opt: Vec<String>,
    /// Also write the Markdown report (docs/RESULTS.md style) to FILE.
    #[arg(long, value_name = "FILE")]
    markdown: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// `--opt` strings split into (integrator or None for all, key, value).
fn parse_opts(opts: &[String]) -> render::Result<Vec<(Option<String>, String, String)>> {
    opts.iter()
        .map(|o| {
            let (k, v) = parse_kv(o, "--opt")?;
            match k.split_once(':') {
                Some((integ, key)) => {
                    registry::entry(integ).map_err(|e| Error::msg(format!("--opt '{o}': {}", e.message)))?;
                    Ok((Some(integ.to_string()), key.to_string(), v))
                }
                None => Ok((None, k, v)),
            }
        })
        .collect()
}

/// A short, unique name for each scene: its folder's name for `scene.xml`, else its stem.
fn scene_names(scenes: &[PathBuf]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for s in scenes {
        let stem = s.file_stem().map(|x| x.to_string_lossy().to_string()).unwrap_or_else(|| "scene".into());
        let base = if stem == "scene" {
            s.canonicalize()
                .ok()
                .and_then(|p| p.parent().and_then(|d| d.file_name()).map(|n| n.to_string_lossy().to_string()))
                .unwrap_or(stem)
        } else {
            stem
        };
        let base: String =
            base.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
        let mut name = base.clone();
        let mut i = 2;
        while names.contains(&name) {
            name = format!("{base}-{i}");
            i += 1;
        }
        names.push(name);
    }
    names
}

/// UTC time as ISO 8601 (civil-from-days, Howard Hinnant's algorithm).
fn utc_now() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem / 60 % 60, rem % 60)
}

/// "2 × CPU model, Linux x.y".
fn machine(threads: usize) -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let kernel =
        std::fs::read_to_string("/proc/sys/kernel/osrelease").map(|s| s.trim().to_string()).unwrap_or_default();
    format!("{cores} × {cpu}, {} {kernel}, {threads} render threads", std::env::consts::OS)
}

/// Write `results` to DIR/results.json atomically.
fn save(dir: &Path, results: &BenchResults) -> render::Result<()> {
    let path = dir.join("results.json");
    let text = serde_json::to_string_pretty(results).map_err(|e| Error::in_file(&path, e.to_string()))?;
    let tmp = dir.join("results.json.partial");
    std::fs::write(&tmp, text + "\n")
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| Error::in_file(&path, format!("cannot write: {e}")))
}

/// A scene's reference and, when it has them, its halves.
struct Reference {
    image: Image,
    halves: Option<Halves>,
}

/// A reference's two independent halves and the noise estimate from them.
struct Halves {
    a: Image,
    b: Image,
    noise: ReferenceNoise,
}

impl Reference {
    fn noise(&self) -> Option<&ReferenceNoise> {
        self.halves.as_ref().map(|h| &h.noise)
    }
}

pub fn run(mut a: BenchArgs) -> render::Result<()> {
    check_budget(a.spp, a.time, a.threads)?;
    if a.integrators.is_empty() {
        a.integrators = registry::benched_by_default().into_iter().map(String::from).collect();
    }
    for name in &a.integrators {
        registry::entry(name)?;
    }
    if !a.reference.is_empty() && a.reference.len() != a.scenes.len() {
        return Err(Error::msg(format!(
            "{} --reference images for {} scenes: give one per scene, in the same order, or none",
            a.reference.len(),
            a.scenes.len()
        )));
    }
    let defines = a.define.iter().map(|d| parse_kv(d, "-D")).collect::<render::Result<Vec<_>>>()?;
    let opts = parse_opts(&a.opt)?;
    let pool = thread_pool(a.threads)?;
    let threads = pool.current_num_threads();
    std::fs::create_dir_all(&a.out).map_err(|e| Error::in_file(&a.out, format!("cannot create: {e}")))?;

    // Load every scene and reference first, so that a bad input fails before hours of rendering.
    let names = scene_names(&a.scenes);
    let mut loaded = Vec::new();
    for (i, path) in a.scenes.iter().enumerate() {
        let scene = Scene::load(path, &defines)?;
        let reference_path = match a.reference.get(i) {
            Some(r) => Some(r.clone()),
            None => path.parent().map(|d| d.join("reference.exr")).filter(|r| r.is_file()),
        };
        let reference = match &reference_path {
            Some(r) => {
                let img = Image::read_exr(r)?;
                if (img.width, img.height) != (scene.film.width, scene.film.height) {
                    return Err(Error::in_file(
                        r,
                        format!(
                            "reference is {}×{} but the scene renders {}×{}",
                            img.width, img.height, scene.film.width, scene.film.height
                        ),
                    ));
                }
                // Its halves, when both lie beside it: the reference's own noise.
                let halves = match halves_beside(r) {
                    Some((ha, hb)) => {
                        let (ia, ib) = read_halves(&ha, &hb, &img, r)?;
                        let noise = ReferenceNoise::from_halves(&ia, &ib).map_err(|e| e.with_file(&hb))?;
                        Some(Halves { a: ia, b: ib, noise })
                    }
                    None => None,
                };
                Some(Reference { image: img, halves })
            }
            None => None,
        };
        let mut integrators = Vec::new();
        for name in &a.integrators {
            let options: Vec<(String, String)> = opts
                .iter()
                .filter(|(i, _, _)| i.as_deref().is_none_or(|i| i == name))
                .map(|(_, k, v)| (k.clone(), v.clone()))
                .collect();
            let integ = Integrator::new(name, Some(&scene.integrator.props), &options).map_err(|e| {
                if e.location.file.is_none() {
                    e.with_file(path)
                } else {
                    e
                }
            })?;
            let opt_strings: Vec<String> = options.iter().map(|(k, v)| format!("{k}={v}")).collect();
            integrators.push((integ, opt_strings));
        }
        loaded.push((scene, reference, integrators));
    }

    let started = utc_now();
    let mut results = BenchResults {
        meta: Meta {
            command: std::env::args().collect::<Vec<_>>().join(" "),
            version: env!("CARGO_PKG_VERSION").to_string(),
            started: started.clone(),
            finished: String::new(),
            threads,
            seed: a.seed,
            mode: if a.time.is_some() { "time" } else { "spp" }.to_string(),
            budget: a.time.unwrap_or(a.spp.unwrap_or(0) as f64),
            integrators: a.integrators.clone(),
            machine: machine(threads),
            relmse_definition: metrics::RELMSE_DEFINITION.to_string(),
        },
        scenes: Vec::new(),
    };
    let total_runs = loaded.iter().map(|(_, _, i)| i.len()).sum::<usize>();
    let mut run_index = 0;
    for (((scene, reference, integrators), name), path) in loaded.iter().zip(&names).zip(&a.scenes) {
        let scene_dir = a.out.join(name);
        std::fs::create_dir_all(&scene_dir).map_err(|e| Error::in_file(&scene_dir, format!("cannot create: {e}")))?;
        let reference_rel = match reference {
            Some(r) => {
                r.image.write_exr(&scene_dir.join("reference.exr"))?;
                Some(format!("{name}/reference.exr"))
            }
            None => None,
        };
        // The halves go beside the copied reference, so the folder keeps what its numbers need.
        let halves_rel = match reference.as_ref().and_then(|r| r.halves.as_ref()) {
            Some(h) => {
                h.a.write_exr(&scene_dir.join("reference-a.exr"))?;
                h.b.write_exr(&scene_dir.join("reference-b.exr"))?;
                Some([format!("{name}/reference-a.exr"), format!("{name}/reference-b.exr")])
            }
            None => None,
        };
        results.scenes.push(SceneResult {
            name: name.clone(),
            xml: path.display().to_string(),
            width: scene.film.width,
            height: scene.film.height,
            reference: reference_rel,
            reference_halves: halves_rel,
            runs: Vec::new(),
        });
        for (integ, opt_strings) in integrators {
            run_index += 1;
            let settings = RenderSettings {
                spp: a.spp.map_or(scene.spp.max(1), |s| s as u32),
                time_budget: a.time,
                seed: a.seed,
                ..RenderSettings::default()
            };
            let bar = progress_bar(a.quiet, format!("[{run_index}/{total_runs}] {name}: {}", integ.name()));
            let progress = |f: f64| {
                if let Some(pb) = &bar {
                    pb.set_position((f * 1000.0) as u64);
                }
            };
            let mut convergence = Vec::new();
            // ppg marks the snapshots of an iteration as training until it knows the iteration
            // is the last one (its image is kept); they are held back and kept if it is.
            let mut pending: Vec<ConvergencePoint> = Vec::new();
            let mut observe = |s: &Snapshot| {
                let Some(r) = reference else { return };
                let Ok(m) = metrics::relmse_all(s.image, &r.image, r.noise()) else {
                    return;
                };
                let point = ConvergencePoint {
                    seconds: s.seconds,
                    spp: s.spp,
                    relmse: m.plain,
                    relmse_trimmed: m.trimmed,
                    relmse_corrected: m.corrected,
                    relmse_trimmed_corrected: m.trimmed_corrected,
                };
                if s.training {
                    // A smaller sample count starts a new iteration: the held points were discarded.
                    if pending.last().is_some_and(|p| p.spp >= s.spp) {
                        pending.clear();
                    }
                    pending.push(point);
                } else {
                    if pending.last().is_some_and(|p| p.spp < s.spp) {
                        convergence.append(&mut pending);
                    }
                    pending.clear();
                    convergence.push(point);
                }
            };
            let out =
                pool.install(|| integrator::render_observed(scene, integ, &settings, &progress, Some(&mut observe)))?;
            if let Some(pb) = &bar {
                pb.finish_and_clear();
            }
            let exr_rel = format!("{name}/{}.exr", integ.name());
            out.image.write_exr(&a.out.join(&exr_rel))?;
            let m = match reference {
                Some(r) => Some(metrics::relmse_all(&out.image, &r.image, r.noise())?),
                None => None,
            };
            let run = RunResult {
                integrator: integ.name().to_string(),
                opts: opt_strings.clone(),
                exr: exr_rel,
                spp: out.spp,
                seconds_training: out.seconds_training,
                seconds_rendering: out.seconds_rendering,
                seconds_total: out.seconds_training + out.seconds_rendering,
                relmse: m.map(|m| m.plain),
                relmse_trimmed: m.map(|m| m.trimmed),
                relmse_corrected: m.and_then(|m| m.corrected),
                relmse_trimmed_corrected: m.and_then(|m| m.trimmed_corrected),
                guiding_memory_bytes: out.guiding_memory_bytes,
                cache_records: out.cache_records,
                training_passes: out.training_passes,
                nonfinite_samples: out.nonfinite_samples,
                paths_per_sample: out.splitting.map(|s| s.paths_per_sample),
                rays_per_sample: out.splitting.map(|s| s.rays_per_sample),
                rrs_learnt_share: out.splitting.map(|s| s.learnt_share),
                rrs_memory_bytes: out.splitting.map(|s| s.memory_bytes),
                convergence,
                // The ratios against path: fill_derived below.
                ..RunResult::default()
            };
            if !a.quiet {
                eprintln!(
                    "pathguide: {name} {}: {} spp in {:.1} s (training {:.1} s){}",
                    run.integrator,
                    run.spp,
                    run.seconds_total,
                    run.seconds_training,
                    match (run.relmse, run.relmse_trimmed, run.relmse_trimmed_corrected) {
                        (Some(e), Some(t), Some(c)) => {
                            format!(", relMSE {e:.4e}, trimmed {t:.4e}, trimmed noise-corrected {c:.4e}")
                        }
                        (Some(e), Some(t), None) => format!(", relMSE {e:.4e}, trimmed {t:.4e}"),
                        _ => String::new(),
                    }
                );
            }
            let current = results.scenes.last_mut().expect("the scene was pushed above");
            current.runs.push(run);
            fill_derived(current);
            save(&a.out, &results)?;
        }
    }
    results.meta.finished = utc_now();
    save(&a.out, &results)?;
    report::write_report(&a.out, &results).map_err(Error::msg)?;
    if let Some(md) = &a.markdown {
        report::write_markdown(std::slice::from_ref(&results), md).map_err(Error::msg)?;
    }
    if !a.quiet {
        eprintln!("pathguide: report in {}", a.out.join("index.html").display());
    }
    Ok(())
}
