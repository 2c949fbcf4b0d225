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
    /// The reference's two independent halves relative to DIR (`"cbox/reference-a.exr"`,
    /// `"cbox/reference-b.exr"`), copied from beside the reference when it had them: the
    /// noise-corrected figures are computed with them. None without (and in results.json files
    /// written before noise correction existed).
    #[serde(default)]
    pub reference_halves: Option<[String; 2]>,
    /// One run per integrator.
    pub runs: Vec<RunResult>,
}

/// One render of one scene with one integrator.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    /// Noise-corrected relMSE, mean of ((I−R)² − (A−B)²/4)/(R²+0.01) with the reference's halves
    /// A and B (None without halves); ≤ 0 when the render is below the reference's own noise.
    #[serde(default)]
    pub relmse_corrected: Option<f64>,
    /// Trimmed noise-corrected relMSE: the corrected mean over the values the trimmed relMSE
    /// keeps (None without halves).
    #[serde(default)]
    pub relmse_trimmed_corrected: Option<f64>,
    /// relMSE(path) / relMSE(this) on the noise-corrected relMSE; None when either is ≤ 0 or
    /// missing.
    #[serde(default)]
    pub speedup_corrected: Option<f64>,
    /// The same on the trimmed noise-corrected relMSE.
    #[serde(default)]
    pub speedup_trimmed_corrected: Option<f64>,
    /// Per-sample gain relMSE(path)·spp(path) / (relMSE(this)·spp(this)): the variance reduction
    /// per sample (relMSE ∝ 1/spp). None without a path run, a reference or samples.
    #[serde(default)]
    pub per_sample_gain: Option<f64>,
    /// The per-sample gain on the trimmed relMSE.
    #[serde(default)]
    pub per_sample_gain_trimmed: Option<f64>,
    /// The per-sample gain on the noise-corrected relMSE (None when either is ≤ 0 or missing).
    #[serde(default)]
    pub per_sample_gain_corrected: Option<f64>,
    /// The per-sample gain on the trimmed noise-corrected relMSE.
    #[serde(default)]
    pub per_sample_gain_trimmed_corrected: Option<f64>,
    /// Cost ratio: render seconds per spp of this run / that of the path run of the same scene
    /// (`seconds_rendering / spp`, training excluded). None without a path run or samples.
    #[serde(default)]
    pub cost_ratio: Option<f64>,
    /// Training share: seconds_training / seconds_total (None when seconds_total is 0).
    #[serde(default)]
    pub training_share: Option<f64>,
    /// Equal-time speed-up = per_sample_gain / cost_ratio × (1 − training_share): the speed-up
    /// the three factors predict at equal total time (divided by path's own 1 − training_share,
    /// which is 1 but for microseconds of set-up). It equals the measured `speedup` times
    /// seconds_total(path)/seconds_total(this), an identity of the measured numbers.
    #[serde(default)]
    pub equal_time_speedup: Option<f64>,
    /// The equal-time speed-up on the trimmed relMSE.
    #[serde(default)]
    pub equal_time_speedup_trimmed: Option<f64>,
    /// The equal-time speed-up on the noise-corrected relMSE.
    #[serde(default)]
    pub equal_time_speedup_corrected: Option<f64>,
    /// The equal-time speed-up on the trimmed noise-corrected relMSE.
    #[serde(default)]
    pub equal_time_speedup_trimmed_corrected: Option<f64>,
    /// Size of the guiding cache in bytes (0 for unguided integrators).
    pub guiding_memory_bytes: u64,
    /// Records (or tree nodes) in the guiding cache.
    pub cache_records: u64,
    /// Training passes run.
    pub training_passes: u32,
    /// Samples that were NaN or infinite (and were dropped).
    pub nonfinite_samples: u64,
    /// With `rrs=adrrs|ears`: paths per camera sample (above 1 where paths split).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paths_per_sample: Option<f64>,
    /// With `rrs=adrrs|ears`: rays per camera sample (camera, continuation and shadow rays).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rays_per_sample: Option<f64>,
    /// With `rrs=adrrs|ears`: the share of camera samples rendered with the learnt method (the
    /// rest: throughput roulette, after a time budget's probe found it more efficient).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rrs_learnt_share: Option<f64>,
    /// With `rrs=adrrs|ears`: bytes the learnt roulette holds at the end (its cache and per-pixel
    /// estimates), beside `guiding_memory_bytes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rrs_memory_bytes: Option<u64>,
    /// Error against the reference over time (empty without a reference).
    pub convergence: Vec<ConvergencePoint>,
}

/// The error of a run's image at one moment of its render.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConvergencePoint {
    /// Wall-clock seconds since the run started (training included).
    pub seconds: f64,
    /// Samples per pixel in the image at that moment.
    pub spp: u32,
    /// relMSE of that image.
    pub relmse: f64,
    /// Trimmed relMSE of that image.
    pub relmse_trimmed: f64,
    /// Noise-corrected relMSE of that image (None without the reference's halves).
    #[serde(default)]
    pub relmse_corrected: Option<f64>,
    /// Trimmed noise-corrected relMSE of that image (None without halves).
    #[serde(default)]
    pub relmse_trimmed_corrected: Option<f64>,
}

/// The four relMSE variants, in the order the tables show them: the headline first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Trimmed and noise-corrected: the headline where the reference has halves.
    TrimmedCorrected,
    /// Noise-corrected.
    Corrected,
    /// Trimmed: the headline without halves.
    Trimmed,
    /// Plain relMSE.
    Plain,
}

impl Variant {
    /// All variants, headline first.
    pub const ALL: [Variant; 4] = [Variant::TrimmedCorrected, Variant::Corrected, Variant::Trimmed, Variant::Plain];

    /// The suffix of the results.json field names (`relmse{suffix}`, `speedup{suffix}`, …).
    pub fn suffix(self) -> &'static str {
        match self {
            Variant::TrimmedCorrected => "_trimmed_corrected",
            Variant::Corrected => "_corrected",
            Variant::Trimmed => "_trimmed",
            Variant::Plain => "",
        }
    }

    /// The metric's name in a sentence: "trimmed noise-corrected relMSE".
    pub fn name(self) -> &'static str {
        match self {
            Variant::TrimmedCorrected => "trimmed noise-corrected relMSE",
            Variant::Corrected => "noise-corrected relMSE",
            Variant::Trimmed => "trimmed relMSE",
            Variant::Plain => "plain relMSE",
        }
    }

    /// Whether the variant needs the reference's halves.
    pub fn corrected(self) -> bool {
        matches!(self, Variant::TrimmedCorrected | Variant::Corrected)
    }

    /// The run's relMSE of this variant.
    pub fn relmse(self, r: &RunResult) -> Option<f64> {
        match self {
            Variant::TrimmedCorrected => r.relmse_trimmed_corrected,
            Variant::Corrected => r.relmse_corrected,
            Variant::Trimmed => r.relmse_trimmed,
            Variant::Plain => r.relmse,
        }
    }

    /// The run's measured speed-up vs path on this variant.
    pub fn speedup(self, r: &RunResult) -> Option<f64> {
        match self {
            Variant::TrimmedCorrected => r.speedup_trimmed_corrected,
            Variant::Corrected => r.speedup_corrected,
            Variant::Trimmed => r.speedup_trimmed,
            Variant::Plain => r.speedup,
        }
    }

    /// The run's per-sample gain vs path on this variant.
    pub fn per_sample_gain(self, r: &RunResult) -> Option<f64> {
        match self {
            Variant::TrimmedCorrected => r.per_sample_gain_trimmed_corrected,
            Variant::Corrected => r.per_sample_gain_corrected,
            Variant::Trimmed => r.per_sample_gain_trimmed,
            Variant::Plain => r.per_sample_gain,
        }
    }

    /// The run's equal-time speed-up vs path on this variant.
    pub fn equal_time_speedup(self, r: &RunResult) -> Option<f64> {
        match self {
            Variant::TrimmedCorrected => r.equal_time_speedup_trimmed_corrected,
            Variant::Corrected => r.equal_time_speedup_corrected,
            Variant::Trimmed => r.equal_time_speedup_trimmed,
            Variant::Plain => r.equal_time_speedup,
        }
    }

    /// The variants a scene has values for (all four with halves, else trimmed and plain),
    /// headline first.
    pub fn of_scene(scene: &SceneResult) -> Vec<Variant> {
        let corrected = scene.runs.iter().any(|r| r.relmse_corrected.is_some());
        Variant::ALL.into_iter().filter(|v| corrected || !v.corrected()).collect()
    }

    /// The headline variant of a scene: trimmed noise-corrected with halves, else trimmed.
    pub fn headline(scene: &SceneResult) -> Variant {
        Variant::of_scene(scene)[0]
    }
}

/// The integrator every ratio is measured against.
pub const BASELINE: &str = render::integrator::registry::BASELINE;

/// `b / m` when both are positive and the result is finite.
fn ratio(b: Option<f64>, m: Option<f64>) -> Option<f64> {
    match (b, m) {
        (Some(b), Some(m)) if b > 0.0 && m > 0.0 => Some(b / m).filter(|x| x.is_finite()),
        _ => None,
    }
}

/// Fill in every run's ratios against the scene's `path` run from the measured numbers (spp,
/// seconds, the four relMSE figures): the measured speed-ups, the per-sample gains, the cost
/// ratio, the training share and the equal-time speed-ups. A ratio with a missing value, or a
/// relMSE ≤ 0 (a corrected one below the reference's own noise), is None. The bench calls it
/// after every run; `report` calls it again on what it reads, so results.json files written
/// before these fields existed report them too.
pub fn fill_derived(scene: &mut SceneResult) {
    let base = scene.runs.iter().find(|r| r.integrator == BASELINE).cloned();
    let per_spp = |r: &RunResult| if r.spp > 0 { Some(r.seconds_rendering / r.spp as f64) } else { None };
    for r in &mut scene.runs {
        r.training_share = if r.seconds_total > 0.0 { Some(r.seconds_training / r.seconds_total) } else { None };
        let Some(b) = &base else {
            for v in Variant::ALL {
                set(r, v, None, None, None);
            }
            r.cost_ratio = None;
            continue;
        };
        // Cost per sample relative to path's: (s/spp)(this) / (s/spp)(path).
        r.cost_ratio = ratio(per_spp(r), per_spp(b));
        let b_share = if b.seconds_total > 0.0 { Some(b.seconds_training / b.seconds_total) } else { None };
        for v in Variant::ALL {
            let speedup = ratio(v.relmse(b), v.relmse(r));
            let gain = match (speedup, b.spp, r.spp) {
                (Some(s), bs, rs) if bs > 0 && rs > 0 => Some(s * bs as f64 / rs as f64),
                _ => None,
            };
            // Divided by path's own (1 − share), 1 but for microseconds of set-up, so that path
            // gets exactly 1 and the identity with the measured speed-up is exact.
            let equal_time = match (gain, r.cost_ratio, r.training_share, b_share) {
                (Some(g), Some(c), Some(t), Some(bt)) if bt < 1.0 => {
                    Some(g / c * (1.0 - t) / (1.0 - bt)).filter(|x| x.is_finite())
                }
                _ => None,
            };
            set(r, v, speedup, gain, equal_time);
        }
    }

    fn set(r: &mut RunResult, v: Variant, speedup: Option<f64>, gain: Option<f64>, equal_time: Option<f64>) {
        let (s, g, e) = match v {
            Variant::TrimmedCorrected => (
                &mut r.speedup_trimmed_corrected,
                &mut r.per_sample_gain_trimmed_corrected,
                &mut r.equal_time_speedup_trimmed_corrected,
            ),
            Variant::Corrected => {
                (&mut r.speedup_corrected, &mut r.per_sample_gain_corrected, &mut r.equal_time_speedup_corrected)
            }
            Variant::Trimmed => {
                (&mut r.speedup_trimmed, &mut r.per_sample_gain_trimmed, &mut r.equal_time_speedup_trimmed)
            }
            Variant::Plain => (&mut r.speedup, &mut r.per_sample_gain, &mut r.equal_time_speedup),
        };
        (*s, *g, *e) = (speedup, gain, equal_time);
    }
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
        let mut results = read_results(dir).map_err(render::Error::msg)?;
        // Derived numbers from the measured ones (also for files written before they existed).
        results.scenes.iter_mut().for_each(fill_derived);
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

    /// A fraction as a percentage with one decimal, `19.4 %`, or a dash.
    pub fn percent(x: Option<f64>) -> String {
        match x {
            Some(v) if v.is_finite() => format!("{:.1} %", 100.0 * v),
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

    /// A small, fully populated result set: path at 200 spp in 10 s; vorba at 100 spp, 2.5 s of
    /// training and 7.5 s of rendering; ppg at 80 spp, 3 s of training and 7.5 s of rendering
    /// (10.5 s in all). Noise-corrected figures throughout, ppg's trimmed one below the
    /// reference's noise. The ratios are filled in by `fill_derived`.
    pub fn sample_results() -> BenchResults {
        let run =
            |name: &str, spp: u32, training: f64, relmse: f64, corrected: f64, trimmed_corrected: f64| RunResult {
                integrator: name.to_string(),
                opts: if name == "ppg" { vec!["sd_tree_max=1000".to_string()] } else { vec![] },
                exr: format!("cbox/{name}.exr"),
                spp,
                seconds_training: training,
                seconds_rendering: if name == "path" { 10.0 } else { 7.5 },
                seconds_total: training + if name == "path" { 10.0 } else { 7.5 },
                relmse: Some(relmse),
                relmse_trimmed: Some(relmse * 0.9),
                relmse_corrected: Some(corrected),
                relmse_trimmed_corrected: Some(trimmed_corrected),
                guiding_memory_bytes: if name == "path" { 0 } else { 2_175_000 },
                cache_records: if name == "path" { 0 } else { 4919 },
                training_passes: if name == "path" { 0 } else { 6 },
                nonfinite_samples: 0,
                convergence: vec![
                    ConvergencePoint {
                        seconds: 1.0,
                        spp: 8,
                        relmse: relmse * 10.0,
                        relmse_trimmed: relmse * 9.0,
                        relmse_corrected: Some(corrected * 10.0),
                        relmse_trimmed_corrected: Some(trimmed_corrected * 10.0),
                    },
                    ConvergencePoint {
                        seconds: 10.0,
                        spp,
                        relmse,
                        relmse_trimmed: relmse * 0.9,
                        relmse_corrected: Some(corrected),
                        relmse_trimmed_corrected: Some(trimmed_corrected),
                    },
                ],
                ..RunResult::default()
            };
        let mut results = BenchResults {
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
                reference_halves: Some(["cbox/reference-a.exr".to_string(), "cbox/reference-b.exr".to_string()]),
                runs: vec![
                    run("path", 200, 0.0, 1e-3, 8e-4, 6e-4),
                    run("vorba", 100, 2.5, 5e-4, 4e-4, 2e-4),
                    run("ppg", 80, 3.0, 2e-3, 1e-3, -1e-5),
                ],
            }],
        };
        results.scenes.iter_mut().for_each(fill_derived);
        results
    }

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() <= 1e-12 * b.abs())
    }

    #[test]
    fn derived_numbers_by_hand() {
        let r = sample_results();
        let [path, vorba, ppg] = &r.scenes[0].runs[..] else { panic!("three runs") };
        // path against itself.
        for v in [path.speedup, path.per_sample_gain, path.cost_ratio, path.equal_time_speedup] {
            assert!(close(v, 1.0), "{v:?}");
        }
        assert_eq!(path.training_share, Some(0.0));
        // vorba: speed-up 1e-3/5e-4 = 2; gain 2 · 200/100 = 4; cost (7.5/100)/(10/200) = 1.5;
        // share 2.5/10 = 0.25; equal time 4/1.5 · 0.75 = 2 (= measured: equal totals).
        assert!(close(vorba.speedup, 2.0) && close(vorba.per_sample_gain, 4.0));
        assert!(close(vorba.cost_ratio, 1.5) && close(vorba.training_share, 0.25));
        assert!(close(vorba.equal_time_speedup, 2.0));
        // Trimmed: both relMSE × 0.9, the same ratios. Corrected: 8e-4/4e-4 = 2, gain 4.
        // Trimmed corrected: 6e-4/2e-4 = 3, gain 6, equal time 6/1.5 · 0.75 = 3.
        assert!(close(vorba.speedup_trimmed, 2.0) && close(vorba.per_sample_gain_trimmed, 4.0));
        assert!(close(vorba.speedup_corrected, 2.0) && close(vorba.per_sample_gain_corrected, 4.0));
        assert!(close(vorba.speedup_trimmed_corrected, 3.0) && close(vorba.per_sample_gain_trimmed_corrected, 6.0));
        assert!(close(vorba.equal_time_speedup_trimmed_corrected, 3.0));
        // ppg: speed-up 0.5; gain 0.5 · 200/80 = 1.25; cost (7.5/80)/(10/200) = 1.875; share
        // 3/10.5; equal time 1.25/1.875 · 7.5/10.5 = 0.5 · 10/10.5: measured × total(path)/total(ppg).
        assert!(close(ppg.speedup, 0.5) && close(ppg.per_sample_gain, 1.25) && close(ppg.cost_ratio, 1.875));
        assert!(close(ppg.training_share, 3.0 / 10.5));
        assert!(close(ppg.equal_time_speedup, 0.5 * 10.0 / 10.5));
        // Its trimmed corrected relMSE is below the reference's noise: no ratio at all.
        assert_eq!(
            (
                ppg.speedup_trimmed_corrected,
                ppg.per_sample_gain_trimmed_corrected,
                ppg.equal_time_speedup_trimmed_corrected
            ),
            (None, None, None)
        );
        assert!(close(ppg.speedup_corrected, 0.8));
    }

    #[test]
    fn without_path_or_samples_there_are_no_ratios() {
        let mut r = sample_results();
        let s = &mut r.scenes[0];
        s.runs[1].spp = 0;
        fill_derived(s);
        assert_eq!((s.runs[1].per_sample_gain, s.runs[1].cost_ratio, s.runs[1].equal_time_speedup), (None, None, None));
        assert!(close(s.runs[1].speedup, 2.0), "the measured speed-up needs no spp");
        s.runs.remove(0);
        fill_derived(s);
        for r in &s.runs {
            assert_eq!((r.speedup, r.per_sample_gain_trimmed, r.cost_ratio), (None, None, None), "{r:?}");
            assert!(r.training_share.is_some());
        }
    }

    /// A results.json written before the noise-corrected and derived fields existed loads, and
    /// `fill_derived` gives it the ratios its measurements allow.
    #[test]
    fn old_results_load_and_get_their_ratios() {
        let mut v = serde_json::to_value(sample_results()).unwrap();
        let new_run_keys = [
            "relmse_corrected",
            "relmse_trimmed_corrected",
            "speedup_corrected",
            "speedup_trimmed_corrected",
            "per_sample_gain",
            "per_sample_gain_trimmed",
            "per_sample_gain_corrected",
            "per_sample_gain_trimmed_corrected",
            "cost_ratio",
            "training_share",
            "equal_time_speedup",
            "equal_time_speedup_trimmed",
            "equal_time_speedup_corrected",
            "equal_time_speedup_trimmed_corrected",
        ];
        let scene = &mut v["scenes"][0];
        scene.as_object_mut().unwrap().remove("reference_halves");
        for run in scene["runs"].as_array_mut().unwrap() {
            let run = run.as_object_mut().unwrap();
            for k in new_run_keys {
                assert!(run.remove(k).is_some(), "{k} was written");
            }
            for p in run["convergence"].as_array_mut().unwrap() {
                let p = p.as_object_mut().unwrap();
                p.remove("relmse_corrected");
                p.remove("relmse_trimmed_corrected");
            }
        }
        let mut old: BenchResults = serde_json::from_value(v).unwrap();
        assert_eq!(old.scenes[0].reference_halves, None);
        assert_eq!(old.scenes[0].runs[1].relmse_corrected, None);
        old.scenes.iter_mut().for_each(fill_derived);
        let vorba = &old.scenes[0].runs[1];
        assert!(close(vorba.per_sample_gain_trimmed, 4.0) && close(vorba.equal_time_speedup, 2.0));
        assert_eq!((vorba.speedup_corrected, vorba.per_sample_gain_corrected), (None, None));
        assert_eq!(Variant::headline(&old.scenes[0]), Variant::Trimmed);
        assert_eq!(Variant::headline(&sample_results().scenes[0]), Variant::TrimmedCorrected);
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
            "\"reference_halves\"",
            "\"relmse_trimmed_corrected\"",
            "\"per_sample_gain_trimmed_corrected\"",
            "\"cost_ratio\"",
            "\"training_share\"",
            "\"equal_time_speedup_trimmed_corrected\"",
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
