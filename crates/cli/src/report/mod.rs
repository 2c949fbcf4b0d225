//! `pathguide report DIR [--markdown FILE]`: turn a bench directory's `results.json` into an
//! offline HTML report (`DIR/index.html`, tone-mapped PNGs and false-colour relMSE maps) and,
//! on request, a Markdown report in the style of docs/RESULTS.md.
//!
//! The page works from `file://` with no network: the data is inlined as JSON, the images are
//! PNG files beside the EXRs, referenced by relative paths. It checks itself: once every image
//! has loaded and every plot is drawn, `document.body.dataset.status` becomes `"ok"`; a failed
//! image, an uncaught exception or a `console.error` call makes it `"error: …"` instead.

pub(crate) mod colormap;
mod images;
mod markdown;
mod page;

use std::path::{Path, PathBuf};

use clap::Args;
use serde::{Deserialize, Serialize};

pub use markdown::write_markdown;

/// The file a bench run writes into its output directory, and `report` reads.
pub const RESULTS_FILE: &str = "results.json";
/// The HTML report `write_report` writes into the directory.
pub const INDEX_FILE: &str = "index.html";

/// Everything a `pathguide bench` invocation measured (`DIR/results.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchResults {
    /// How the run was invoked and on what.
    pub meta: Meta,
    /// One entry per scene, in command-line order.
    pub scenes: Vec<SceneResult>,
}

/// The invocation and the machine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// The exact command line.
    pub command: String,
    /// `pathguide` version (and repository commit, if known).
    pub version: String,
    /// RFC 3339 time the bench started.
    pub started: String,
    /// RFC 3339 time the bench finished.
    pub finished: String,
    /// Render threads.
    pub threads: usize,
    /// Sampler seed.
    pub seed: u64,
    /// `"time"` (equal time) or `"spp"` (equal samples).
    pub mode: String,
    /// Seconds per render (mode `time`) or samples per pixel (mode `spp`).
    pub budget: f64,
    /// Integrators in the order they were run.
    pub integrators: Vec<String>,
    /// Human-readable machine description, e.g. "2 × Intel Xeon, Linux 6.x".
    pub machine: String,
    /// The relMSE definition the numbers follow, in words.
    pub relmse_definition: String,
}

/// One scene and its runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneResult {
    /// Short name (used as a heading and anchor).
    pub name: String,
    /// The scene file as given on the command line.
    pub xml: String,
    /// Film width in pixels.
    pub width: u32,
    /// Film height in pixels.
    pub height: u32,
    /// The reference EXR relative to DIR, e.g. `"cbox/reference.exr"`, if there is one.
    pub reference: Option<String>,
    /// One run per integrator.
    pub runs: Vec<RunResult>,
}

/// One render of one scene with one integrator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Integrator name (`path`, `vorba`, `product`, `ppg`, …).
    pub integrator: String,
    /// Integrator options given on the command line (`name=value`).
    pub opts: Vec<String>,
    /// The rendered EXR relative to DIR, e.g. `"cbox/ppg.exr"`.
    pub exr: String,
    /// Samples per pixel rendered.
    pub spp: u32,
    /// Wall-clock seconds spent training a guiding cache.
    pub seconds_training: f64,
    /// Wall-clock seconds spent rendering the final image.
    pub seconds_rendering: f64,
    /// Wall-clock seconds in all.
    pub seconds_total: f64,
    /// relMSE against the reference (None without one).
    pub relmse: Option<f64>,
    /// Trimmed relMSE against the reference (None without one).
    pub relmse_trimmed: Option<f64>,
    /// relMSE(path) / relMSE(this); None without a path run or a reference.
    pub speedup: Option<f64>,
    /// The same on the trimmed relMSE.
    pub speedup_trimmed: Option<f64>,
    /// Size of the guiding cache in bytes (0 for unguided integrators).
    pub guiding_memory_bytes: u64,
    /// Records (or tree nodes) in the guiding cache.
    pub cache_records: u64,
    /// Training passes run.
    pub training_passes: u32,
    /// Samples that were NaN or infinite (and were dropped).
    pub nonfinite_samples: u64,
    /// Error against the reference over time (empty without a reference).
    pub convergence: Vec<ConvergencePoint>,
}

/// The error of a run's image at one moment of its render.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvergencePoint {
    /// Wall-clock seconds since the run started (training included).
    pub seconds: f64,
    /// Samples per pixel in the image at that moment.
    pub spp: u32,
    /// relMSE of that image.
    pub relmse: f64,
    /// Trimmed relMSE of that image.
    pub relmse_trimmed: f64,
}

/// Arguments of `report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Bench output directories: reads each DIR/results.json, writes DIR/index.html and PNGs.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Also write one Markdown report of all DIRs (e.g. one per budget) to FILE (an existing
    /// `## Analysis` section is kept).
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
}

/// Read `DIR/results.json`; errors are one line naming the file.
pub fn read_results(dir: &Path) -> Result<BenchResults, String> {
    let path = dir.join(RESULTS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: not a bench results file: {e}", path.display()))
}

/// Write the HTML report into `dir`: a tone-mapped PNG beside every EXR (one exposure per
/// scene), a relMSE map `<stem>-relmse.png` for every run of a scene with a reference (one
/// log10 range per scene), and `index.html`. Errors are one line naming the file.
pub fn write_report(dir: &Path, results: &BenchResults) -> Result<(), String> {
    let mut scenes = Vec::with_capacity(results.scenes.len());
    for scene in &results.scenes {
        scenes.push(images::write_scene_images(dir, scene)?);
    }
    let html = page::render_html(results, &scenes)?;
    let path = dir.join(INDEX_FILE);
    write_atomically(&path, html.as_bytes())
}

/// `pathguide report`.
pub fn run(args: ReportArgs) -> render::Result<()> {
    let mut all = Vec::with_capacity(args.dirs.len());
    for dir in &args.dirs {
        let results = read_results(dir).map_err(render::Error::msg)?;
        write_report(dir, &results).map_err(render::Error::msg)?;
        println!("wrote {}", dir.join(INDEX_FILE).display());
        all.push(results);
    }
    if let Some(md) = &args.markdown {
        write_markdown(&all, md).map_err(render::Error::msg)?;
        println!("wrote {}", md.display());
    }
    Ok(())
}

/// Write `bytes` to `path` through a temporary file and a rename.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        format!("{}: cannot write: {e}", path.display())
    })
}

/// Number formats shared by the Markdown report (the page formats the same way in JS).
pub(crate) mod fmt {
    /// `8.568e-05`: three decimals, signed two-digit exponent (Python's `{:.3e}`).
    pub fn sci(x: Option<f64>) -> String {
        match x {
            Some(v) if v.is_finite() => {
                let s = format!("{v:.3e}");
                match s.split_once('e') {
                    Some((m, e)) => {
                        let (sign, digits) = match e.strip_prefix('-') {
                            Some(d) => ('-', d),
                            None => ('+', e),
                        };
                        format!("{m}e{sign}{digits:0>2}")
                    }
                    None => s,
                }
            }
            _ => "—".to_string(),
        }
    }

    /// Fixed-point with `digits` decimals.
    pub fn fixed(x: f64, digits: usize) -> String {
        if x.is_finite() {
            format!("{x:.digits$}")
        } else {
            "—".to_string()
        }
    }

    /// `1.23×`, or a dash.
    pub fn speed(x: Option<f64>) -> String {
        match x {
            Some(v) if v.is_finite() => format!("{v:.2}×"),
            _ => "—".to_string(),
        }
    }

    /// Megabytes (10⁶ bytes), three decimals.
    pub fn mb(bytes: u64) -> String {
        format!("{:.3}", bytes as f64 / 1e6)
    }

    /// The budget as the page and the report say it: `60 s` or `256 spp`.
    pub fn budget(mode: &str, budget: f64) -> String {
        let b = if budget.fract() == 0.0 && budget.abs() < 1e15 { format!("{budget:.0}") } else { format!("{budget}") };
        match mode {
            "time" => format!("{b} s"),
            "spp" => format!("{b} spp"),
            other => format!("{b} ({other})"),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small, fully populated result set.
    pub fn sample_results() -> BenchResults {
        let run = |name: &str, relmse: f64, speed: f64| RunResult {
            integrator: name.to_string(),
            opts: if name == "ppg" { vec!["sd_tree_max=1000".to_string()] } else { vec![] },
            exr: format!("cbox/{name}.exr"),
            spp: 128,
            seconds_training: if name == "path" { 0.0 } else { 2.5 },
            seconds_rendering: 7.5,
            seconds_total: 10.0,
            relmse: Some(relmse),
            relmse_trimmed: Some(relmse * 0.9),
            speedup: Some(speed),
            speedup_trimmed: Some(speed * 1.1),
            guiding_memory_bytes: if name == "path" { 0 } else { 2_175_000 },
            cache_records: if name == "path" { 0 } else { 4919 },
            training_passes: if name == "path" { 0 } else { 6 },
            nonfinite_samples: 0,
            convergence: vec![
                ConvergencePoint { seconds: 1.0, spp: 8, relmse: relmse * 10.0, relmse_trimmed: relmse * 9.0 },
                ConvergencePoint { seconds: 10.0, spp: 128, relmse, relmse_trimmed: relmse * 0.9 },
            ],
        };
        BenchResults {
            meta: Meta {
                command: "pathguide bench scenes/cbox/scene.xml --integrators path,vorba --time 10 --out out"
                    .to_string(),
                version: "pathguide 0.1.0 (1b5b180)".to_string(),
                started: "2026-12-12T10:00:00+00:00".to_string(),
                finished: "2026-12-12T10:00:20+00:00".to_string(),
                threads: 2,
                seed: 0,
                mode: "time".to_string(),
                budget: 10.0,
                integrators: vec!["path".to_string(), "vorba".to_string(), "ppg".to_string()],
                machine: "2 × Intel Xeon, Linux 6.18".to_string(),
                relmse_definition: "mean over pixels and channels of (I-R)^2/(R^2+0.01)".to_string(),
            },
            scenes: vec![SceneResult {
                name: "cbox".to_string(),
                xml: "scenes/cbox/scene.xml".to_string(),
                width: 64,
                height: 48,
                reference: Some("cbox/reference.exr".to_string()),
                runs: vec![run("path", 1e-3, 1.0), run("vorba", 5e-4, 2.0), run("ppg", 2e-3, 0.5)],
            }],
        }
    }

    #[test]
    fn json_round_trip_keeps_every_field() {
        let r = sample_results();
        let text = serde_json::to_string_pretty(&r).unwrap();
        // The field names are the contract with the bench runner.
        for key in [
            "\"meta\"",
            "\"relmse_definition\"",
            "\"seconds_training\"",
            "\"speedup_trimmed\"",
            "\"guiding_memory_bytes\"",
            "\"convergence\"",
            "\"relmse_trimmed\"",
            "\"nonfinite_samples\"",
        ] {
            assert!(text.contains(key), "{key} missing from {text}");
        }
        let back: BenchResults = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        // Missing optional values are null and come back as None.
        let mut r2 = r.clone();
        r2.scenes[0].reference = None;
        r2.scenes[0].runs[0].relmse = None;
        let text2 = serde_json::to_string(&r2).unwrap();
        assert!(text2.contains("\"reference\":null"));
        assert_eq!(serde_json::from_str::<BenchResults>(&text2).unwrap(), r2);
    }

    #[test]
    fn read_results_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("pathguide-report-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let e = read_results(&dir).unwrap_err();
        assert!(e.contains("results.json") && !e.contains('\n'), "{e}");
        std::fs::write(dir.join(RESULTS_FILE), "{\"meta\": 3}").unwrap();
        let e = read_results(&dir).unwrap_err();
        assert!(e.contains("results.json") && !e.contains('\n'), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn number_formats() {
        assert_eq!(fmt::sci(Some(8.568e-5)), "8.568e-05");
        assert_eq!(fmt::sci(Some(12346.0)), "1.235e+04");
        assert_eq!(fmt::sci(None), "—");
        assert_eq!(fmt::speed(Some(1.0)), "1.00×");
        assert_eq!(fmt::mb(2_175_000), "2.175");
        assert_eq!(fmt::budget("time", 60.0), "60 s");
        assert_eq!(fmt::budget("spp", 256.0), "256 spp");
    }
}
