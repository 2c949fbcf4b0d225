//! `index.html`: one self-contained file (CSS and JS inline, data inline as JSON), images by
//! relative path. The page is built by `page.js` from the data.

use serde::Serialize;

use super::colormap;
use super::images::{SceneImages, MAP_RANGE_PERCENTILES};
use super::markdown::{
    below_noise_note, decomposition_caption, equal_time_note, metric_definition, variant_label, BELOW_NOISE,
    DECOMPOSITION_COLUMNS, ERROR_COLUMNS, RUN_COLUMNS,
};
use super::{BenchResults, Meta, RunResult, SceneResult, Variant};

const TEMPLATE: &str = include_str!("page.html");
const CSS: &str = include_str!("page.css");
const JS: &str = include_str!("page.js");

/// Everything `page.js` reads.
#[derive(Serialize)]
struct PageData<'a> {
    meta: &'a Meta,
    /// The metric in words (HTML-free Markdown-ish text; the page strips the `**`).
    metric: String,
    run_columns: [&'static str; 10],
    error_columns: [&'static str; 6],
    decomposition_columns: [&'static str; 7],
    /// The decomposition table's caption (names the headline metric).
    decomposition_caption: String,
    /// How the equal-time and measured speed-ups relate in this bench's mode.
    equal_time_note: &'static str,
    /// The cell text for a noise-corrected relMSE ≤ 0, and the note that explains it.
    below_noise: &'static str,
    below_noise_note: &'static str,
    /// Viridis anchors as CSS colours.
    colormap: Vec<String>,
    map_percentiles: [f64; 2],
    scenes: Vec<PageScene<'a>>,
}

#[derive(Serialize)]
struct PageScene<'a> {
    name: &'a str,
    xml: &'a str,
    width: u32,
    height: u32,
    exposure_ev: f64,
    map_range: Option<[f64; 2]>,
    nonfinite_pixels: u64,
    reference_png: Option<&'a str>,
    reference_halves: Option<&'a [String; 2]>,
    /// The relMSE variants the scene has, headline first.
    variants: Vec<PageVariant>,
    runs: Vec<PageRun<'a>>,
}

/// One relMSE variant as the page names it; `suffix` completes the run's field names.
#[derive(Serialize)]
struct PageVariant {
    suffix: &'static str,
    name: &'static str,
    label: String,
    corrected: bool,
}

fn page_variants(s: &SceneResult) -> Vec<PageVariant> {
    Variant::of_scene(s)
        .into_iter()
        .map(|v| PageVariant {
            suffix: v.suffix(),
            name: v.name(),
            label: variant_label(v, s),
            corrected: v.corrected(),
        })
        .collect()
}

#[derive(Serialize)]
struct PageRun<'a> {
    #[serde(flatten)]
    result: &'a RunResult,
    png: &'a str,
    relmse_png: Option<&'a str>,
}

/// JSON that is safe inside a `<script>` element: `<`, `>` and `&` only occur inside JSON
/// strings, where their `\u` escapes mean the same.
fn script_json<T: Serialize>(value: &T) -> Result<String, String> {
    let s = serde_json::to_string(value).map_err(|e| format!("index.html: cannot encode the page data: {e}"))?;
    Ok(s.replace('<', "\\u003c").replace('>', "\\u003e").replace('&', "\\u0026"))
}

/// The escaped text of `s` for HTML element content.
fn html_text(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// The page for `results`, whose images `scenes` describes (same order).
pub fn render_html(results: &BenchResults, scenes: &[SceneImages]) -> Result<String, String> {
    let data = PageData {
        meta: &results.meta,
        metric: metric_definition(),
        run_columns: RUN_COLUMNS,
        error_columns: ERROR_COLUMNS,
        decomposition_columns: DECOMPOSITION_COLUMNS,
        decomposition_caption: decomposition_caption(&results.scenes),
        equal_time_note: equal_time_note(&results.meta.mode),
        below_noise: BELOW_NOISE,
        below_noise_note: below_noise_note(),
        colormap: colormap::css_stops(),
        map_percentiles: [MAP_RANGE_PERCENTILES.0 * 100.0, MAP_RANGE_PERCENTILES.1 * 100.0],
        scenes: results
            .scenes
            .iter()
            .zip(scenes)
            .map(|(s, img)| PageScene {
                name: &s.name,
                xml: &s.xml,
                width: img.width,
                height: img.height,
                exposure_ev: img.exposure_ev,
                map_range: img.map_range,
                nonfinite_pixels: img.nonfinite_pixels,
                reference_png: img.reference_png.as_deref(),
                reference_halves: s.reference_halves.as_ref(),
                variants: page_variants(s),
                runs: s
                    .runs
                    .iter()
                    .zip(&img.runs)
                    .map(|(r, i)| PageRun { result: r, png: &i.png, relmse_png: i.relmse_png.as_deref() })
                    .collect(),
            })
            .collect(),
    };
    let title =
        format!("pathguide bench: {}", results.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "));
    let data = script_json(&data)?;
    Ok(fill(TEMPLATE, &[("/*@CSS@*/", CSS), ("/*@JS@*/", JS), ("@TITLE@", &html_text(&title)), ("/*@DATA@*/", &data)]))
}

/// `template` with each placeholder replaced by its value, in one pass: a value is never
/// searched for placeholders.
fn fill(template: &str, subs: &[(&str, &str)]) -> String {
    let mut out = String::with_capacity(template.len() + subs.iter().map(|s| s.1.len()).sum::<usize>());
    let mut rest = template;
    loop {
        let next = subs.iter().filter_map(|(k, v)| rest.find(k).map(|i| (i, *k, *v))).min_by_key(|m| m.0);
        match next {
            Some((i, k, v)) => {
                out.push_str(&rest[..i]);
                out.push_str(v);
                rest = &rest[i + k.len()..];
            }
            None => {
                out.push_str(rest);
                return out;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_json_cannot_close_the_script() {
        let s = script_json(&serde_json::json!({"x": "</script><!-- & >"})).unwrap();
        assert!(!s.contains('<') && !s.contains('>') && !s.contains('&'));
        let back: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(back["x"], "</script><!-- & >");
    }

    #[test]
    fn template_has_every_placeholder_once() {
        for p in ["/*@CSS@*/", "/*@JS@*/", "@TITLE@", "/*@DATA@*/"] {
            assert_eq!(TEMPLATE.matches(p).count(), 1, "{p}");
        }
        // The assets hold no placeholder of their own, and the page loads nothing from a network.
        for asset in [CSS, JS] {
            assert!(!asset.contains("/*@") && !asset.contains("@TITLE@"));
            let without_svg_ns = asset.replace("\"http://www.w3.org/2000/svg\"", "");
            for net in ["http://", "https://", "fetch(", "XMLHttpRequest", "import("] {
                assert!(!without_svg_ns.contains(net), "{net}");
            }
        }
    }

    #[test]
    fn placeholders_in_values_are_left_alone() {
        let t = fill("a @X@ b @Y@ c", &[("@X@", "@Y@"), ("@Y@", "y")]);
        assert_eq!(t, "a @Y@ b y c");
    }
}
