//! The Markdown report (docs/RESULTS.md style), generated from a `BenchResults`; a hand-written
//! `## Analysis` section of an existing file is kept verbatim.

use std::path::Path;

use render::metrics::{RELMSE_EPSILON, TRIM_FRACTION};

use super::fmt;
use super::{BenchResults, RunResult, SceneResult, Variant, BASELINE};

/// The line that starts the hand-written section.
pub const ANALYSIS_HEADING: &str = "## Analysis";
/// What a new report has under that heading.
pub const ANALYSIS_PLACEHOLDER: &str = "(written by hand after the run)";

/// The columns of a scene's run table (how each run spent its time), shared with the page.
pub const RUN_COLUMNS: [&str; 10] = [
    "integrator",
    "spp",
    "training (s)",
    "total (s)",
    "training share",
    "render ms per spp",
    "cost ratio vs path",
    "guiding memory (MB)",
    "cache records",
    "non-finite samples",
];

/// The columns of a scene's error table (one block of rows per relMSE variant), shared with
/// the page.
pub const ERROR_COLUMNS: [&str; 6] =
    ["metric", "integrator", "relMSE", "measured speed-up vs path", "per-sample gain", "equal-time speed-up"];

/// The columns of a budget's decomposition table (scene × method, on the headline metric),
/// shared with the page.
pub const DECOMPOSITION_COLUMNS: [&str; 7] = [
    "scene",
    "integrator",
    "per-sample gain",
    "cost ratio",
    "training share",
    "equal-time speed-up",
    "measured speed-up",
];

/// What a relMSE table cell says for a noise-corrected value ≤ 0.
pub const BELOW_NOISE: &str = "below reference noise";

/// The plain, trimmed and noise-corrected relMSE and the speed-up's factors, in words.
pub fn metric_definition() -> String {
    format!(
        "**relMSE** = mean over pixels and channels of (I−R)²/(R²+{RELMSE_EPSILON}), I the render and R the \
         scene's reference; **trimmed relMSE** is the same mean with the largest {} % of the per-value errors \
         dropped. **Noise-corrected relMSE** = mean of ((I−R)² − (A−B)²/4)/(R²+{RELMSE_EPSILON}), A and B the \
         reference's two independent halves (R = (A+B)/2): (A−B)²/4 estimates the reference's own variance, which \
         the plain relMSE includes and which pulls every ratio towards 1; **trimmed noise-corrected** is that mean \
         over the values the trimmed relMSE keeps (the render's outliers dropped). A corrected value ≤ 0 means the \
         render's error is below the reference's noise (\"{BELOW_NOISE}\"; no ratio is formed with it). The \
         headline is the trimmed noise-corrected relMSE where the reference has halves, else the trimmed relMSE. \
         Lower is better. **Measured speed-up vs path** = relMSE(path) / relMSE(method) at the same scene and \
         budget. It splits into three factors: **per-sample gain** = relMSE(path)·spp(path) / \
         (relMSE(method)·spp(method)) (relMSE ∝ 1/spp: the variance reduction per sample), **cost ratio** = render \
         seconds per spp of the method / that of path (training excluded), **training share** = training seconds \
         / total seconds of the method; **equal-time speed-up** = per-sample gain ÷ cost ratio × (1 − training \
         share) (divided by path's own 1 − training share, which is 1 up to microseconds of set-up). For `ppg`, spp is that of its kept last iteration and its training its discarded iterations.",
        TRIM_FRACTION * 100.0
    )
}

/// How the equal-time speed-up relates to the measured one, for a bench of `mode`.
pub fn equal_time_note(mode: &str) -> &'static str {
    if mode == "time" {
        "At equal time the equal-time and measured speed-ups agree up to the small difference in the two runs' \
         total seconds: equal-time = measured × total(path) / total(method)."
    } else {
        "This bench is at equal samples: the measured speed-up compares equal spp, the equal-time speed-up is what \
         the three factors predict at equal total time (the training share taken as measured)."
    }
}

/// Make text safe inside a Markdown table cell or list item.
fn md_escape(text: &str) -> String {
    text.replace('|', "\\|").replace(['\n', '\r'], " ")
}

/// The text of `text` from its `## Analysis` line to the end, if it has one.
pub fn analysis_section(text: &str) -> Option<&str> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        if line.trim_end() == ANALYSIS_HEADING {
            return Some(&text[offset..]);
        }
        offset += line.len();
    }
    None
}

/// The integrator cell: name, and options if any.
fn integrator_cell(r: &RunResult) -> String {
    if r.opts.is_empty() {
        md_escape(&r.integrator)
    } else {
        md_escape(&format!("{} ({})", r.integrator, r.opts.join(", ")))
    }
}

/// The report's Markdown for one or more bench runs (e.g. one per budget), with `analysis` (from
/// the `## Analysis` line on) at its end.
pub fn render_markdown(runs: &[BenchResults], analysis: Option<&str>) -> String {
    let mut integrators: Vec<String> = Vec::new();
    for r in runs {
        for i in &r.meta.integrators {
            if !integrators.contains(i) {
                integrators.push(i.clone());
            }
        }
    }
    let mut out = vec![
        format!("# Benchmark results: {}", md_escape(&integrators.join(" vs "))),
        String::new(),
        "Generated by `pathguide report` from the bench's `results.json`; regenerate with the command below and \
         `pathguide report DIR... --markdown FILE` (the *Analysis* section at the end is written by hand and kept \
         when the file is regenerated)."
            .to_string(),
        String::new(),
        "```sh".to_string(),
    ];
    out.extend(runs.iter().map(|r| r.meta.command.clone()));
    out.extend([
        "```".to_string(),
        String::new(),
        format!("**Metric.** {}", metric_definition()),
        String::new(),
        "Columns: *training* is the part of the run spent training the guiding cache, *total* the run's \
         wall-clock time, *render ms per spp* the rendering seconds (training excluded) per sample per pixel, \
         *guiding memory* the cache's size (MB = 10⁶ bytes), *cache records* its record count where the \
         integrator reports one, *non-finite samples* the NaN or infinite samples dropped."
            .to_string(),
        String::new(),
    ]);
    for results in runs {
        render_run(results, runs.len() > 1, &mut out);
    }
    // `out` ends with an empty line: one blank line before the Analysis heading.
    let mut text = out.join("\n");
    text.push('\n');
    match analysis {
        Some(a) => text.push_str(a),
        None => text.push_str(&format!("{ANALYSIS_HEADING}\n\n{ANALYSIS_PLACEHOLDER}\n")),
    }
    text
}

/// The tables of one bench run; with `titled`, under a heading naming its budget.
fn render_run(results: &BenchResults, titled: bool, out: &mut Vec<String>) {
    let m = &results.meta;
    let budget = fmt::budget(&m.mode, m.budget);
    let budget_words = match m.mode.as_str() {
        "time" => format!("{budget} of wall-clock time per render (training included)"),
        "spp" => format!("{budget} per render"),
        _ => budget.clone(),
    };
    // Without a budget heading the sections are top level (one run), else one level down.
    let (h2, h3) = if titled { ("###", "####") } else { ("##", "###") };
    if titled {
        out.push(format!("## Budget {budget}"));
        out.push(String::new());
    }
    out.extend([
        format!("- command: `{}`", m.command),
        format!("- date: {} (started {})", m.finished, m.started),
        format!("- machine: {}", md_escape(&m.machine)),
        format!("- renderer: {}", md_escape(&m.version)),
        format!(
            "- settings: {} thread{}, seed {}, budget {budget_words}; integrators: {}",
            m.threads,
            if m.threads == 1 { "" } else { "s" },
            m.seed,
            md_escape(&m.integrators.join(", "))
        ),
        format!("- definition recorded by the run: {}", md_escape(&m.relmse_definition)),
        String::new(),
        format!("{h2} Results{}", if titled { format!(" at {budget}") } else { String::new() }),
        String::new(),
    ]);
    for s in &results.scenes {
        out.push(format!("{h3} {}", md_escape(&s.name)));
        out.push(String::new());
        let reference = match (&s.reference, &s.reference_halves) {
            (Some(r), Some([a, b])) => format!("reference `{r}` with halves `{a}`, `{b}` (noise-corrected figures)"),
            (Some(r), None) => format!("reference `{r}` (no halves: no noise-corrected figures)"),
            (None, _) => "no reference (no errors)".to_string(),
        };
        out.push(format!("`{}`, {}×{} pixels, {reference}.", s.xml, s.width, s.height));
        out.push(String::new());
        table_head(&RUN_COLUMNS, 1, out);
        for r in &s.runs {
            // Roulette and splitting by the cache: what a camera sample became.
            let name = match (r.paths_per_sample, r.rays_per_sample) {
                (Some(p), Some(rays)) => {
                    let share = match r.rrs_learnt_share {
                        Some(s) if s < 1.0 => format!(" (learnt in {:.0} % of samples)", 100.0 * s),
                        _ => String::new(),
                    };
                    let memory = match r.rrs_memory_bytes {
                        Some(b) => format!(", roulette cache {} MB", fmt::mb(b)),
                        None => String::new(),
                    };
                    format!("{}, {p:.2} paths and {rays:.1} rays per sample{share}{memory}", integrator_cell(r))
                }
                _ => integrator_cell(r),
            };
            let cells = [
                name,
                r.spp.to_string(),
                fmt::fixed(r.seconds_training, 2),
                fmt::fixed(r.seconds_total, 2),
                fmt::percent(r.training_share),
                fmt::fixed(if r.spp > 0 { 1e3 * r.seconds_rendering / r.spp as f64 } else { f64::NAN }, 3),
                fmt::speed(r.cost_ratio),
                fmt::mb(r.guiding_memory_bytes),
                r.cache_records.to_string(),
                r.nonfinite_samples.to_string(),
            ];
            out.push(format!("| {} |", cells.join(" | ")));
        }
        if s.runs.is_empty() {
            out.push(format!("| (no runs) |{}", " |".repeat(RUN_COLUMNS.len() - 1)));
        }
        out.push(String::new());
        if s.reference.is_some() && !s.runs.is_empty() {
            table_head(&ERROR_COLUMNS, 2, out);
            for v in Variant::of_scene(s) {
                for r in &s.runs {
                    let cells = [
                        variant_label(v, s),
                        integrator_cell(r),
                        relmse_cell(v.relmse(r)),
                        fmt::speed(v.speedup(r)),
                        fmt::speed(v.per_sample_gain(r)),
                        fmt::speed(v.equal_time_speedup(r)),
                    ];
                    out.push(format!("| {} |", cells.join(" | ")));
                }
            }
            out.push(String::new());
            if below_noise(s) {
                out.push(below_noise_note().to_string());
                out.push(String::new());
            }
        }
    }

    let others: Vec<&String> = m.integrators.iter().filter(|i| i.as_str() != BASELINE).collect();
    out.push(format!("{h2} Speed-up vs path{}", if titled { format!(" at {budget}") } else { String::new() }));
    out.push(String::new());
    if others.is_empty() {
        out.push("(no integrator other than path was run)".to_string());
        out.push(String::new());
        return;
    }
    out.push("Measured relMSE(path) / relMSE(method) per scene; above 1× the method is better.".to_string());
    out.push(String::new());
    let variants: Vec<Variant> =
        Variant::ALL.into_iter().filter(|v| results.scenes.iter().any(|s| Variant::of_scene(s).contains(v))).collect();
    for v in variants {
        out.push(format!("On {}:", v.name()));
        out.push(String::new());
        let head: Vec<String> = others.iter().map(|i| md_escape(i)).collect();
        out.push(format!("| scene | {} |", head.join(" | ")));
        out.push(format!("|---|{}", "--:|".repeat(others.len())));
        for s in &results.scenes {
            let cells: Vec<String> = others
                .iter()
                .map(|name| fmt::speed(s.runs.iter().find(|r| &&r.integrator == name).and_then(|r| v.speedup(r))))
                .collect();
            out.push(format!("| {} | {} |", md_escape(&s.name), cells.join(" | ")));
        }
        out.push(String::new());
    }

    out.push(format!("{h2} Where the time goes{}", if titled { format!(" at {budget}") } else { String::new() }));
    out.push(String::new());
    out.push(decomposition_caption(&results.scenes));
    out.push(String::new());
    let mut rows = Vec::new();
    let mut any_below = false;
    for s in &results.scenes {
        if s.reference.is_none() {
            continue;
        }
        let v = Variant::headline(s);
        any_below |= below_noise(s);
        let mark = if mixed_headlines(&results.scenes) && !v.corrected() { " *" } else { "" };
        for r in s.runs.iter().filter(|r| r.integrator != BASELINE) {
            let cells = [
                format!("{}{mark}", md_escape(&s.name)),
                integrator_cell(r),
                fmt::speed(v.per_sample_gain(r)),
                fmt::speed(r.cost_ratio),
                fmt::percent(r.training_share),
                fmt::speed(v.equal_time_speedup(r)),
                fmt::speed(v.speedup(r)),
            ];
            rows.push(format!("| {} |", cells.join(" | ")));
        }
    }
    if rows.is_empty() {
        out.push("(no scene with a reference and a method other than path)".to_string());
    } else {
        table_head(&DECOMPOSITION_COLUMNS, 2, out);
        out.extend(rows);
    }
    out.push(String::new());
    out.push(equal_time_note(&m.mode).to_string());
    out.push(String::new());
    if any_below {
        out.push(below_noise_note().to_string());
        out.push(String::new());
    }
}

/// A table's header and alignment rows: the first `left` columns left-aligned, the rest right.
fn table_head(columns: &[&str], left: usize, out: &mut Vec<String>) {
    out.push(format!("| {} |", columns.join(" | ")));
    out.push(format!("|{}{}", "---|".repeat(left), "--:|".repeat(columns.len() - left)));
}

/// A relMSE cell: the value, or [`BELOW_NOISE`] for a (corrected) value ≤ 0.
fn relmse_cell(x: Option<f64>) -> String {
    match x {
        Some(v) if v <= 0.0 => BELOW_NOISE.to_string(),
        other => fmt::sci(other),
    }
}

/// The metric cell of an error-table row: the variant's short name, "(headline)" for the scene's.
pub fn variant_label(v: Variant, s: &SceneResult) -> String {
    let name = match v {
        Variant::TrimmedCorrected => "trimmed, noise-corrected",
        Variant::Corrected => "noise-corrected",
        Variant::Trimmed => "trimmed",
        Variant::Plain => "plain",
    };
    if v == Variant::headline(s) {
        format!("{name} (headline)")
    } else {
        name.to_string()
    }
}

/// Whether some run of `s` has a noise-corrected relMSE ≤ 0.
fn below_noise(s: &SceneResult) -> bool {
    s.runs.iter().any(|r| [r.relmse_corrected, r.relmse_trimmed_corrected].iter().any(|x| x.is_some_and(|v| v <= 0.0)))
}

/// The note under a table with a value below the reference's noise.
pub fn below_noise_note() -> &'static str {
    "*below reference noise*: the noise-corrected relMSE is ≤ 0, i.e. the render's error is smaller than the \
     reference's own noise ((A−B)²/4) can resolve; no speed-up or gain is formed with it (—). A longer reference \
     would give the ratio."
}

/// Whether some scenes with a reference have halves and others not.
fn mixed_headlines(scenes: &[SceneResult]) -> bool {
    let with: Vec<bool> =
        scenes.iter().filter(|s| s.reference.is_some()).map(|s| Variant::headline(s).corrected()).collect();
    with.iter().any(|x| *x) && with.iter().any(|x| !*x)
}

/// The decomposition table's caption, naming the metric it is on.
pub fn decomposition_caption(scenes: &[SceneResult]) -> String {
    let corrected = scenes.iter().filter(|s| s.reference.is_some()).any(|s| Variant::headline(s).corrected());
    let metric = if mixed_headlines(scenes) {
        "trimmed noise-corrected relMSE (trimmed relMSE for the scenes marked *, whose reference has no halves)"
            .to_string()
    } else if corrected {
        "trimmed noise-corrected relMSE".to_string()
    } else {
        "trimmed relMSE (no reference had halves)".to_string()
    };
    format!(
        "The measured speed-up vs path in factors, on the headline metric, {metric}: equal-time speed-up = \
         per-sample gain ÷ cost ratio × (1 − training share). Every variant's numbers are in the scenes' tables."
    )
}

/// Write the Markdown report of `runs` to `out`, keeping the `## Analysis` section (to the end of
/// the file) of an existing `out` verbatim, or ending with a placeholder one. Errors name the file.
pub fn write_markdown(runs: &[BenchResults], out: &Path) -> Result<(), String> {
    let existing = match std::fs::read_to_string(out) {
        Ok(t) => Some(t),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(format!("{}: cannot read: {e}", out.display())),
    };
    let text = render_markdown(runs, existing.as_deref().and_then(analysis_section));
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("{}: cannot create: {e}", parent.display()))?;
    }
    super::write_atomically(out, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::sample_results;

    #[test]
    fn finds_the_analysis_section() {
        let t = "# T\n\n## Results\n\nx\n\n## Analysis\n\nmine | kept\n## Later\n";
        assert_eq!(analysis_section(t), Some("## Analysis\n\nmine | kept\n## Later\n"));
        assert_eq!(analysis_section("# T\n## Analysis of things\n"), None);
        assert_eq!(analysis_section("## Analysis"), Some("## Analysis"));
        assert_eq!(analysis_section("no section"), None);
    }

    #[test]
    fn keeps_the_analysis_verbatim_and_regenerates_the_rest() {
        let dir = std::env::temp_dir().join(format!("pathguide-report-md-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = dir.join("docs/RESULTS.md");
        let mut r = sample_results();

        write_markdown(std::slice::from_ref(&r), &out).unwrap();
        let first = std::fs::read_to_string(&out).unwrap();
        assert!(
            first.ends_with(&format!("{}\n\n## Analysis\n\n(written by hand after the run)\n", below_noise_note())),
            "{first}"
        );
        assert!(first.contains(&r.meta.command));
        // The run table: render ms per spp = 7.5 s / 100 spp, cost ratio 75 / 50 ms.
        assert!(first.contains("| path | 200 | 0.00 | 10.00 | 0.0 % | 50.000 | 1.00× | 0.000 | 0 | 0 |"), "{first}");
        assert!(
            first.contains("| vorba | 100 | 2.50 | 10.00 | 25.0 % | 75.000 | 1.50× | 2.175 | 4919 | 0 |"),
            "{first}"
        );
        assert!(first.contains("| ppg (sd_tree_max=1000) | 80 |"));
        // The error table, headline block first (see `derived_numbers_by_hand` for the ratios).
        let headline = first.find("| trimmed, noise-corrected (headline) | path | 6.000e-04 | 1.00× | 1.00× | 1.00× |");
        let plain = first.find("| plain | vorba | 5.000e-04 | 2.00× | 4.00× | 2.00× |");
        assert!(headline.is_some() && plain.is_some() && headline < plain, "{first}");
        assert!(first.contains("| trimmed, noise-corrected (headline) | vorba | 2.000e-04 | 3.00× | 6.00× | 3.00× |"));
        assert!(first.contains(
            "| trimmed, noise-corrected (headline) | ppg (sd_tree_max=1000) | below reference noise | — | — | — |"
        ));
        assert!(first.contains("| noise-corrected | ppg (sd_tree_max=1000) | 1.000e-03 | 0.80× | 2.00× |"), "{first}");
        // The speed-up tables, one per variant, headline first.
        let on = |name: &str| first.find(&format!("On {name}:\n\n| scene | vorba | ppg |\n|---|--:|--:|\n"));
        let (tc, t) = (on("trimmed noise-corrected relMSE"), on("trimmed relMSE"));
        assert!(tc.is_some() && t.is_some() && tc < t, "{first}");
        assert!(first.contains("|---|--:|--:|\n| cbox | 3.00× | — |\n"), "{first}");
        assert!(first.contains("|---|--:|--:|\n| cbox | 2.00× | 0.50× |\n"), "{first}");
        // The decomposition on the headline metric, named in its caption.
        assert!(first.contains("on the headline metric, trimmed noise-corrected relMSE:"), "{first}");
        assert!(first.contains("| cbox | vorba | 6.00× | 1.50× | 25.0 % | 3.00× | 3.00× |"), "{first}");
        assert!(first.contains("| cbox | ppg (sd_tree_max=1000) | — |"), "{first}");
        assert!(first.contains(equal_time_note("time")));

        // A hand-written analysis, with odd spacing and a later heading, survives a regeneration.
        let analysis = "## Analysis\n\nVorba wins  here.\n\n| a | b |\n\n## Appendix\ntrailing";
        let edited = first.replace("## Analysis\n\n(written by hand after the run)\n", analysis);
        std::fs::write(&out, &edited).unwrap();
        r.scenes[0].runs[1].relmse = Some(7.0e-4);
        write_markdown(std::slice::from_ref(&r), &out).unwrap();
        let second = std::fs::read_to_string(&out).unwrap();
        assert!(second.ends_with(&format!("\n\n{analysis}")), "{second}");
        assert_eq!(second.matches("## Analysis").count(), 1);
        assert!(second.contains("7.000e-04") && !second.contains("| 5.000e-04 |"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn scenes_without_halves_report_trimmed_as_the_headline() {
        let mut r = sample_results();
        let s = &mut r.scenes[0];
        s.reference_halves = None;
        for run in &mut s.runs {
            (run.relmse_corrected, run.relmse_trimmed_corrected) = (None, None);
        }
        crate::report::fill_derived(s);
        let md = render_markdown(&[r.clone()], None);
        assert!(md.contains("(no halves: no noise-corrected figures)"), "{md}");
        assert!(md.contains("| trimmed (headline) | vorba | 4.500e-04 | 2.00× | 4.00× | 2.00× |"), "{md}");
        assert!(!md.contains("noise-corrected (headline)") && !md.contains(below_noise_note()), "{md}");
        assert!(md.contains("on the headline metric, trimmed relMSE (no reference had halves):"), "{md}");
        // One scene with halves and one without: the table marks the latter.
        let mut both = sample_results();
        let mut other = r.scenes[0].clone();
        other.name = "sky".to_string();
        both.scenes.push(other);
        let md = render_markdown(&[both], None);
        assert!(md.contains("| sky * | vorba | 4.00× | 1.50× | 25.0 % | 2.00× | 2.00× |"), "{md}");
        assert!(md.contains("trimmed relMSE for the scenes marked *"), "{md}");
    }

    #[test]
    fn runs_that_split_show_their_paths_and_rays_per_sample() {
        let mut r = sample_results();
        r.scenes[0].runs[1].paths_per_sample = Some(1.25);
        r.scenes[0].runs[1].rays_per_sample = Some(7.5);
        let md = render_markdown(&[r.clone()], None);
        assert!(md.contains("| vorba, 1.25 paths and 7.5 rays per sample | 100 |"), "{md}");
        // A run that fell back to throughput roulette says how much it rendered learnt.
        r.scenes[0].runs[1].rrs_learnt_share = Some(0.3);
        let md = render_markdown(&[r.clone()], None);
        assert!(md.contains("| vorba, 1.25 paths and 7.5 rays per sample (learnt in 30 % of samples) | 100 |"), "{md}");
        // And what its cache holds.
        r.scenes[0].runs[1].rrs_memory_bytes = Some(2_500_000);
        let md = render_markdown(&[r.clone()], None);
        assert!(
            md.contains("| vorba, 1.25 paths and 7.5 rays per sample (learnt in 30 % of samples), roulette cache 2.500 MB | 100 |"),
            "{md}"
        );
        // Runs without roulette and splitting by the cache keep their plain name.
        assert!(md.contains("| path | 200 |"), "{md}");
    }

    #[test]
    fn several_budgets_get_a_section_each() {
        let a = sample_results();
        let mut b = sample_results();
        b.meta.budget = 40.0;
        b.meta.command = "pathguide bench --time 40".to_string();
        let md = render_markdown(&[a.clone(), b], None);
        assert!(md.contains(&format!("{}\npathguide bench --time 40\n```", a.meta.command)), "{md}");
        let first = md.find("## Budget 10 s").expect("a section for the first budget");
        let second = md.find("## Budget 40 s").expect("a section for the second budget");
        assert!(first < second);
        assert_eq!(md.matches("### Speed-up vs path at").count(), 2, "{md}");
        assert_eq!(md.matches("### Where the time goes at").count(), 2, "{md}");
        assert_eq!(md.matches("## Analysis").count(), 1);
    }

    #[test]
    fn states_both_metrics_by_name() {
        let md = render_markdown(&[sample_results()], None);
        assert!(md.contains("**relMSE** = mean over pixels and channels of (I−R)²/(R²+0.01)"), "{md}");
        assert!(md.contains("**trimmed relMSE** is the same mean with the largest 0.1 % of the per-value errors"));
        assert!(md.contains("**Noise-corrected relMSE** = mean of ((I−R)² − (A−B)²/4)/(R²+0.01)"), "{md}");
        assert!(md.contains("**per-sample gain** = relMSE(path)·spp(path) / (relMSE(method)·spp(method))"), "{md}");
        assert!(md.contains("- settings: 2 threads, seed 0, budget 10 s of wall-clock time per render"));
    }
}
