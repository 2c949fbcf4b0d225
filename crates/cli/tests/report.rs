//! `pathguide report`: a synthetic bench directory becomes index.html, PNGs, relMSE maps and a
//! Markdown report, and the page, loaded from file:// in headless Chromium, checks itself "ok";
//! a page with a missing image does not.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use render::film::Image;
use render::metrics;
use render::spectrum::{linear_to_srgb, Rgb};
use render::texture::image_io::load_image;
use serde_json::{json, Value};

const W: u32 = 64;
const H: u32 = 48;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pathguide"))
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pathguide-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A smooth image with a bright "light" and a dark corner.
fn reference_image() -> Image {
    let mut img = Image::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let (u, v) = (x as f32 / W as f32, y as f32 / H as f32);
            let light = if (u - 0.5).abs() < 0.1 && v < 0.1 { 8.0 } else { 0.0 };
            img.data[(y * W + x) as usize] =
                Rgb::new(0.1 + 0.6 * u, 0.2 + 0.5 * v, 0.05 + 0.3 * u * v) + Rgb::splat(light);
        }
    }
    img
}

/// `reference` with deterministic multiplicative noise of relative size `sigma`.
fn noisy(reference: &Image, sigma: f32, seed: u64) -> Image {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut uniform = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let mut img = reference.clone();
    for p in &mut img.data {
        *p *= Rgb::new(1.0 + sigma * uniform(), 1.0 + sigma * uniform(), 1.0 + sigma * uniform());
    }
    img
}

/// The noise-corrected figures of the synthetic cbox runs, as the test computes them, and the
/// ratios it expects the report to show.
struct Expected {
    /// relMSE of each cbox run (path, vorba, ppg).
    relmse: Vec<f64>,
    /// Trimmed noise-corrected relMSE of each run.
    trimmed_corrected: Vec<f64>,
    /// vorba's per-sample gain, cost ratio, training share, equal-time and measured speed-up on
    /// the trimmed noise-corrected relMSE, computed here from the runs' numbers.
    vorba: [f64; 5],
}

/// The reference's halves: A = R·(1 + s·u), B = R·(1 − s·u) with u uniform in [−1, 1], so
/// R = (A+B)/2 and (A−B)²/4 = (s·u·R)², about s²/3·R² on average.
fn halves(reference: &Image, s: f32, seed: u64) -> (Image, Image) {
    let u = noisy(
        &Image { width: reference.width, height: reference.height, data: vec![Rgb::splat(1.0); reference.data.len()] },
        s,
        seed,
    );
    let (mut a, mut b) = (reference.clone(), reference.clone());
    for ((pa, pb), k) in a.data.iter_mut().zip(b.data.iter_mut()).zip(&u.data) {
        let d = *k - Rgb::splat(1.0);
        *pa *= Rgb::splat(1.0) + d;
        *pb *= Rgb::splat(1.0) - d;
    }
    (a, b)
}

/// A bench directory: scene "cbox" with a reference, its halves and three runs of decreasing
/// noise (ppg's below the reference's own noise), and a scene without a reference whose
/// directory name needs URL escaping. The runs hold what a bench measures (no derived ratios,
/// as in results.json files written before they existed: the report derives them).
fn synthetic_dir(name: &str) -> (PathBuf, Expected) {
    let dir = tmpdir(name);
    std::fs::create_dir_all(dir.join("cbox")).unwrap();
    std::fs::create_dir_all(dir.join("sky #1")).unwrap();
    let reference = reference_image();
    reference.write_exr(&dir.join("cbox/reference.exr")).unwrap();
    // Half-to-half noise of 15 %: (A−B)²/4 ≈ 0.0075·R², more than ppg's 10 % noise (0.0033·R²)
    // and less than vorba's 20 % (0.0133·R²).
    let (ha, hb) = halves(&reference, 0.15, 99);
    ha.write_exr(&dir.join("cbox/reference-a.exr")).unwrap();
    hb.write_exr(&dir.join("cbox/reference-b.exr")).unwrap();
    let noise = metrics::ReferenceNoise::from_halves(&ha, &hb).unwrap();
    // (integrator, noise, training seconds, rendering seconds, spp)
    let runs = [("path", 0.4f32, 0.0, 10.0, 128u32), ("vorba", 0.2, 3.0, 7.0, 112), ("ppg", 0.1, 2.0, 8.0, 96)];
    let mut measured = vec![];
    let mut run_values = vec![];
    for (i, (integrator, sigma, training, rendering, spp)) in runs.iter().enumerate() {
        let img = noisy(&reference, *sigma, 1 + i as u64);
        img.write_exr(&dir.join(format!("cbox/{integrator}.exr"))).unwrap();
        let m = metrics::relmse_all(&img, &reference, Some(&noise)).unwrap();
        measured.push(m);
        let (rc, tc) = (m.corrected.unwrap(), m.trimmed_corrected.unwrap());
        let convergence: Vec<Value> = [1.0f64, 2.0, 4.0, 8.0]
            .iter()
            .map(|t| {
                json!({"seconds": t + training, "spp": (16.0 * t) as u32, "relmse": m.plain * 8.0 / t,
                       "relmse_trimmed": m.trimmed * 8.0 / t, "relmse_corrected": rc * 8.0 / t,
                       "relmse_trimmed_corrected": tc * 8.0 / t})
            })
            .collect();
        run_values.push(json!({
            "integrator": integrator, "opts": if *integrator == "ppg" { vec!["sd_tree_max=4000"] } else { vec![] },
            "exr": format!("cbox/{integrator}.exr"), "spp": spp,
            "seconds_training": training, "seconds_rendering": rendering, "seconds_total": training + rendering,
            "relmse": m.plain, "relmse_trimmed": m.trimmed,
            "relmse_corrected": rc, "relmse_trimmed_corrected": tc,
            "speedup": measured[0].plain / m.plain, "speedup_trimmed": measured[0].trimmed / m.trimmed,
            "guiding_memory_bytes": if i == 0 { 0 } else { 1_000_000 * i as u64 },
            "cache_records": 100 * i, "training_passes": 3 * i, "nonfinite_samples": 0,
            "convergence": convergence,
        }));
    }
    let tc: Vec<f64> = measured.iter().map(|m| m.trimmed_corrected.unwrap()).collect();
    assert!(tc[0] > 0.0 && tc[1] > 0.0 && tc[2] < 0.0, "ppg below the reference's noise: {tc:?}");
    let measured_speedup = tc[0] / tc[1];
    let gain = tc[0] * 128.0 / (tc[1] * 112.0);
    let cost = (7.0 / 112.0) / (10.0 / 128.0);
    let share = 3.0 / 10.0;
    let expected = Expected {
        relmse: measured.iter().map(|m| m.plain).collect(),
        trimmed_corrected: tc,
        vorba: [gain, cost, share, gain / cost * (1.0 - share), measured_speedup],
    };
    noisy(&reference, 0.3, 9).write_exr(&dir.join("sky #1/path.exr")).unwrap();
    let results = json!({
        "meta": {
            "command": "pathguide bench scenes/cbox/scene.xml 'scenes/sky #1.xml' --integrators path,vorba,ppg --time 10 --out DIR",
            "version": "pathguide 0.1.0 (test)", "started": "2026-12-12T10:00:00+00:00",
            "finished": "2026-12-12T10:01:00+00:00", "threads": 2, "seed": 0, "mode": "time", "budget": 10.0,
            "integrators": ["path", "vorba", "ppg"], "machine": "2 × test CPU, Linux 6.x",
            "relmse_definition": "mean over pixels and channels of (I-R)^2/(R^2+0.01); trimmed: largest 0.1% dropped",
        },
        "scenes": [
            {"name": "cbox", "xml": "scenes/cbox/scene.xml", "width": W, "height": H,
             "reference": "cbox/reference.exr", "reference_halves": ["cbox/reference-a.exr", "cbox/reference-b.exr"],
             "runs": run_values},
            {"name": "sky </script> & <b>co</b>", "xml": "scenes/sky #1.xml", "width": W, "height": H, "reference": null,
             "runs": [{
                "integrator": "path", "opts": [], "exr": "sky #1/path.exr", "spp": 64,
                "seconds_training": 0.0, "seconds_rendering": 10.0, "seconds_total": 10.0,
                "relmse": null, "relmse_trimmed": null, "speedup": null, "speedup_trimmed": null,
                "guiding_memory_bytes": 0, "cache_records": 0, "training_passes": 0, "nonfinite_samples": 0,
                "convergence": []
             }]},
        ],
    });
    std::fs::write(dir.join("results.json"), serde_json::to_string_pretty(&results).unwrap()).unwrap();
    (dir, expected)
}

fn report(dir: &Path) -> Output {
    bin().arg("report").arg(dir).arg("--markdown").arg(dir.join("RESULTS.md")).output().unwrap()
}

/// Chromium, if installed. Missing is a failure under CI (which installs it through
/// scripts/setup-debian.sh), otherwise a skip.
fn chromium() -> Option<PathBuf> {
    for p in ["/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"] {
        if Path::new(p).exists() {
            return Some(PathBuf::from(p));
        }
    }
    if std::env::var_os("CI").is_some() {
        panic!("chromium is not installed (CI is set; scripts/setup-debian.sh installs it)");
    }
    eprintln!("SKIPPED: headless-browser check of index.html: chromium is not installed (apt-get install chromium)");
    None
}

/// The file:// URL of `file`, with `query` (may be empty).
fn file_url(file: &Path, query: &str) -> String {
    let path =
        file.canonicalize().unwrap().display().to_string().replace('%', "%25").replace(' ', "%20").replace('#', "%23");
    format!("file://{path}{query}")
}

/// Run headless Chromium on `url` with `extra` arguments; returns (stdout, stderr).
fn run_chromium(chromium: &Path, url: &str, extra: &[&str]) -> (String, String) {
    static RUNS: AtomicUsize = AtomicUsize::new(0);
    let profile = tmpdir(&format!("chromium-profile-{}", RUNS.fetch_add(1, Ordering::Relaxed)));
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start chromium");
    // Read the pipes on threads so that a chatty Chromium cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let out_t = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within 90 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = std::fs::remove_dir_all(&profile);
    (out_t.join().unwrap(), err_t.join().unwrap())
}

/// The `data-status` attribute of the dumped DOM's body.
fn body_status(dom: &str) -> Option<String> {
    let body = &dom[dom.find("<body")?..];
    let tag = &body[..body.find('>')?];
    let start = tag.find("data-status=\"")? + "data-status=\"".len();
    let len = tag[start..].find('"')?;
    Some(tag[start..start + len].to_string())
}

/// The value of the body attribute `name` in the dumped DOM.
fn attr(dom: &str, name: &str) -> Option<String> {
    let body = &dom[dom.find("<body")?..];
    let tag = &body[..body.find('>')?];
    let key = format!("{name}=\"");
    let start = tag.find(&key)? + key.len();
    let len = tag[start..].find('"')?;
    Some(tag[start..start + len].to_string())
}

/// Wheel, drag, space, m, the exposure slider and double-click on the first scene; the
/// outcome of each check goes into body's data-interaction as `name=true|false`.
const INTERACT: &str = r#"
window.addEventListener("load", function () {
  var out = [];
  try {
    var sec = document.querySelector("section.scene");
    var vps = sec.querySelectorAll(".vp");
    var first = vps[0], ab = vps[vps.length - 1];
    var tf = function (img) {
      var m = /translate\(([-\d.e]+)px,\s*([-\d.e]+)px\)\s*scale\(([-\d.e]+)\)/.exec(img.style.transform);
      return { x: parseFloat(m[1]), y: parseFloat(m[2]), s: parseFloat(m[3]) };
    };
    var imgs = Array.prototype.slice.call(sec.querySelectorAll(".vp img"));
    var before = imgs.map(tf);
    var r = first.getBoundingClientRect();
    first.dispatchEvent(new WheelEvent("wheel", { deltaY: -400, clientX: r.left + r.width / 3, clientY: r.top + r.height / 3, bubbles: true, cancelable: true }));
    var after = imgs.map(tf);
    var k = after[0].s / before[0].s;
    out.push("zoom=" + (k > 1.5));
    // Chromium writes transforms with 6 significant digits: ratios agree to about 1e-5.
    out.push("sync=" + after.every(function (t, i) { return Math.abs(t.s / before[i].s - k) < 1e-4; }));
    var abImg = ab.querySelector("img");
    var t0 = tf(first.querySelector("img")), a0 = tf(abImg);
    var opts = { pointerId: 7, button: 0, bubbles: true, clientX: r.left + 40, clientY: r.top + 40 };
    first.dispatchEvent(new PointerEvent("pointerdown", opts));
    opts.clientX += 30; opts.clientY += 20;
    first.dispatchEvent(new PointerEvent("pointermove", opts));
    first.dispatchEvent(new PointerEvent("pointerup", opts));
    var t1 = tf(first.querySelector("img")), a1 = tf(abImg);
    out.push("pan=" + (Math.abs(t1.x - t0.x - 30) < 0.01 && Math.abs(t1.y - t0.y - 20) < 0.01));
    var ratio = a0.s / t0.s;
    out.push("panSync=" + (Math.abs(a1.x - a0.x - 30 * ratio) < 0.01 && Math.abs(a1.y - a0.y - 20 * ratio) < 0.01));
    var badge = ab.querySelector(".badge");
    var was = badge.textContent;
    sec.dispatchEvent(new PointerEvent("pointerenter"));
    document.dispatchEvent(new KeyboardEvent("keydown", { key: " ", bubbles: true, cancelable: true }));
    var visibleAB = ab.querySelectorAll("img:not(.hidden)");
    out.push("flip=" + (was.indexOf("A:") === 0 && badge.textContent.indexOf("B:") === 0 && visibleAB.length === 1 &&
      visibleAB[0].getAttribute("src").indexOf("vorba") >= 0));
    document.dispatchEvent(new KeyboardEvent("keydown", { key: "m", bubbles: true }));
    var m = vps[1].querySelector('img[data-kind="map"]'), i = vps[1].querySelector('img[data-kind="image"]');
    out.push("maps=" + (!m.classList.contains("hidden") && i.classList.contains("hidden")));
    var slider = sec.querySelector('input[type="range"]');
    slider.value = "1";
    slider.dispatchEvent(new Event("input"));
    var f = sec.querySelector("feFuncR");
    out.push("exposure=" + (f.getAttribute("slope") === "2" && /url\(/.test(i.style.filter) && m.style.filter === "none"));
    first.dispatchEvent(new MouseEvent("dblclick", { bubbles: true }));
    out.push("fit=" + imgs.every(function (img, j) { return Math.abs(tf(img).s / before[j].s - 1) < 1e-4; }));
    var lines = function () { return sec.querySelector("svg.plot").querySelectorAll("polyline").length; };
    var kind = sec.querySelector("select.plot-kind");
    var corrected = lines();
    kind.value = "plain";
    kind.dispatchEvent(new Event("change"));
    var plot = sec.querySelector("svg.plot");
    out.push("plotSwitch=" + (corrected === 4 && lines() === 6 && plot.getAttribute("data-kind") === "plain" &&
      sec.querySelectorAll("svg.plot").length === 1));
  } catch (e) {
    out.push("exception=" + e.message);
  }
  document.body.dataset.interaction = out.join(",");
});
"#;

/// `x` as the report writes relMSE values: `8.568e-05`.
fn render_sci(x: f64) -> String {
    let s = format!("{x:.3e}");
    let (m, e) = s.split_once('e').unwrap();
    let (sign, digits) = match e.strip_prefix('-') {
        Some(d) => ('-', d),
        None => ('+', e),
    };
    format!("{m}e{sign}{digits:0>2}")
}

/// Console messages Chromium logged (none are expected: the page writes no console output).
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains("CONSOLE")).collect()
}

/// The first `<img>` tag of the dumped DOM whose src is `src`.
fn img_tag<'a>(dom: &'a str, src: &str) -> &'a str {
    let needle = format!("<img src=\"{src}\"");
    let start = dom.find(&needle).unwrap_or_else(|| panic!("no img {src}"));
    let len = dom[start..].find('>').unwrap();
    &dom[start..start + len]
}

/// The CSS scale of the first `<img>` with `src`.
fn img_scale(dom: &str, src: &str) -> f64 {
    let tag = img_tag(dom, src);
    let start = tag.find("scale(").unwrap_or_else(|| panic!("no scale in {tag}")) + "scale(".len();
    let len = tag[start..].find(')').unwrap();
    tag[start..start + len].parse().unwrap()
}

fn png(dir: &Path, rel: &str) -> Vec<[u8; 3]> {
    let img = load_image(&dir.join(rel), true).unwrap();
    assert_eq!((img.width, img.height), (W, H), "{rel}");
    img.data.iter().map(|p| [p.x, p.y, p.z].map(|v| (v * 255.0).round() as u8)).collect()
}

#[test]
fn report_writes_a_page_that_checks_itself_ok() {
    let (dir, expected) = synthetic_dir("ok");
    let relmses = &expected.relmse;
    let o = report(&dir);
    assert!(o.status.success(), "report failed: {}", stderr(&o));
    let stems = ["cbox/path", "cbox/vorba", "cbox/ppg"];
    for f in ["index.html", "RESULTS.md", "cbox/reference.png", "sky #1/path.png"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    for s in stems {
        assert!(dir.join(format!("{s}.png")).is_file() && dir.join(format!("{s}-relmse.png")).is_file(), "{s}");
    }
    assert!(!dir.join("sky #1/path-relmse.png").exists(), "no map without a reference");

    // The PNGs are the EXRs at exposure 0 (this scene is well exposed), clamped and sRGB-encoded.
    let reference = reference_image();
    let expect: Vec<[u8; 3]> = reference
        .data
        .iter()
        .map(|p| [p.x, p.y, p.z].map(|v| (linear_to_srgb(v.clamp(0.0, 1.0)) * 255.0 + 0.5) as u8))
        .collect();
    let got = png(&dir, "cbox/reference.png");
    let bad: Vec<usize> = (0..expect.len()).filter(|&i| got[i] != expect[i]).collect();
    assert!(
        bad.is_empty(),
        "{} pixels differ, first {:?}: {:?} vs {:?}",
        bad.len(),
        bad.first(),
        bad.first().map(|&i| got[i]),
        bad.first().map(|&i| expect[i])
    );

    // The maps share one range: the noisier the run, the brighter (more yellow) its map on average.
    let brightness = |rel: &str| png(&dir, rel).iter().map(|c| c[0] as f64 + c[1] as f64).sum::<f64>();
    let b: Vec<f64> = stems.iter().map(|s| brightness(&format!("{s}-relmse.png"))).collect();
    assert!(relmses[0] > relmses[1] && relmses[1] > relmses[2], "{relmses:?}");
    assert!(b[0] > b[1] && b[1] > b[2], "map brightness should follow relMSE: {b:?}");

    // The Markdown report: the decomposition on the headline metric (trimmed noise-corrected),
    // derived by the report from the measured numbers (results.json holds no ratios but speed-ups).
    let md = std::fs::read_to_string(dir.join("RESULTS.md")).unwrap();
    assert!(md.contains("| ppg (sd_tree_max=4000) | 96 |"), "{md}");
    assert!(md.ends_with("## Analysis\n\n(written by hand after the run)\n"));
    let [gain, cost, share, equal_time, measured] = expected.vorba;
    let x = |v: f64| format!("{v:.2}×");
    let decomposition = format!(
        "| cbox | vorba | {} | {} | {:.1} % | {} | {} |",
        x(gain),
        x(cost),
        100.0 * share,
        x(equal_time),
        x(measured)
    );
    assert_eq!(x(cost), "0.80×");
    assert!(md.contains(&decomposition), "{decomposition} not in {md}");
    assert!(md.contains("on the headline metric, trimmed noise-corrected relMSE:"), "{md}");
    assert!(
        md.contains(
            "| trimmed, noise-corrected (headline) | ppg (sd_tree_max=4000) | below reference noise | — | — | — |"
        ),
        "{md}"
    );
    assert!(md.contains(&format!(
        "| trimmed, noise-corrected (headline) | vorba | {} | {} | {} |",
        render_sci(expected.trimmed_corrected[1]),
        x(measured),
        x(gain)
    )));
    assert!(md.contains("halves `cbox/reference-a.exr`, `cbox/reference-b.exr`"), "{md}");

    // The page's data: every image, escaped so that no scene name can close the script.
    let html = std::fs::read_to_string(dir.join("index.html")).unwrap();
    assert_eq!(html.matches("</script>").count(), 3, "only the page's own scripts close");
    assert!(!html.contains("https://") && !html.contains("fetch("));

    let Some(chromium) = chromium() else { return };
    let index = dir.join("index.html");
    let (dom, err) = run_chromium(&chromium, &file_url(&index, ""), &["--dump-dom"]);
    assert_eq!(body_status(&dom).as_deref(), Some("ok"), "page status; chromium stderr:\n{err}");
    for s in stems {
        for f in [format!("src=\"{s}.png\""), format!("src=\"{s}-relmse.png\"")] {
            assert!(dom.contains(&f), "{f} not in the page");
        }
    }
    assert!(dom.contains("src=\"cbox/reference.png\""));
    assert!(dom.contains("src=\"sky%20%231/path.png\""), "escaped path of the second scene");
    assert!(dom.contains("sky &lt;/script&gt; &amp; &lt;b&gt;co&lt;/b&gt;"), "scene name shown as text");
    // Plots drawn: noise-corrected for cbox, one polyline per run and metric but for ppg, whose
    // corrected values are below the reference's noise (≤ 0, off a log scale).
    assert_eq!(dom.matches("<polyline").count(), 4, "convergence lines");
    assert_eq!(dom.matches("<svg class=\"plot\"").count(), 2);
    assert!(dom.contains("data-kind=\"corrected\""), "cbox plots the noise-corrected relMSE");
    assert!(dom.contains("class=\"best\""));
    // The tables: runs, errors by variant, and the decomposition with the numbers computed here.
    for class in ["results runs", "results errors", "results decomposition"] {
        assert!(dom.contains(&format!("<table class=\"{class}\">")), "{class} table missing");
    }
    assert_eq!(dom.matches("<table class=\"results errors\">").count(), 1, "no error table without a reference");
    assert_eq!(dom.matches("<tr class=\"block-start\"").count(), 4, "four relMSE variants for cbox");
    let row_start = dom.find("<table class=\"results decomposition\">").unwrap();
    let table = &dom[row_start..row_start + dom[row_start..].find("</table>").unwrap()];
    let vorba_row = &table[table.find("vorba").expect("a vorba row")..];
    let vorba_row = &vorba_row[..vorba_row.find("</tr>").unwrap()];
    let cells = [x(gain), x(cost), format!("{:.1} %", 100.0 * share), x(equal_time), x(measured)];
    let want: String = cells
        .iter()
        .enumerate()
        .map(|(i, c)| if i == 3 { format!("<td class=\"strong\">{c}</td>") } else { format!("<td>{c}</td>") })
        .collect();
    assert!(vorba_row.ends_with(&want), "decomposition row {vorba_row:?} should end with {want:?}");
    assert!(dom.contains(">below reference noise<"), "ppg's corrected relMSE is below the reference's noise");
    assert!(dom.contains("class=\"note below-noise\""));
    assert!(console_lines(&err).is_empty(), "console output: {:?}", console_lines(&err));

    // Images shown, maps hidden (first occurrence = the grid cell).
    for s in stems {
        assert!(!img_tag(&dom, &format!("{s}.png")).contains("hidden"), "{s}.png hidden");
        assert!(img_tag(&dom, &format!("{s}-relmse.png")).contains("class=\"hidden\""), "{s} map shown");
    }

    // Started in map mode and zoomed in 4×: still ok, maps shown, every view 4× larger.
    let (dom4, err) = run_chromium(&chromium, &file_url(&index, "?mode=map&zoom=4&show=b&plot=plain"), &["--dump-dom"]);
    assert_eq!(body_status(&dom4).as_deref(), Some("ok"), "map mode; chromium stderr:\n{err}");
    // The plain relMSE plot: every run's two lines.
    assert_eq!(dom4.matches("<polyline").count(), 6, "plain convergence lines");
    assert!(dom4.contains("data-kind=\"plain\"") && !dom4.contains("data-kind=\"corrected\""));
    for s in stems {
        assert!(img_tag(&dom4, &format!("{s}.png")).contains("class=\"hidden\""), "{s}.png shown in map mode");
        assert!(!img_tag(&dom4, &format!("{s}-relmse.png")).contains("hidden"), "{s} map hidden in map mode");
    }
    let (s1, s4) = (img_scale(&dom, "cbox/reference.png"), img_scale(&dom4, "cbox/reference.png"));
    assert!((s4 / s1 - 4.0).abs() < 1e-3, "zoom 4: scale {s1} → {s4}");

    // Interaction, driven by synthetic events from a script appended to the page.
    let html = std::fs::read_to_string(&index).unwrap();
    let probe = dir.join("interact.html");
    std::fs::write(&probe, html.replace("</body>", &format!("<script>{INTERACT}</script>\n</body>"))).unwrap();
    let (dom, err) = run_chromium(&chromium, &file_url(&probe, ""), &["--dump-dom"]);
    assert_eq!(body_status(&dom).as_deref(), Some("ok"), "interaction page; chromium stderr:\n{err}");
    let result = attr(&dom, "data-interaction").unwrap_or_default();
    for want in [
        "zoom=true",
        "sync=true",
        "pan=true",
        "panSync=true",
        "flip=true",
        "maps=true",
        "exposure=true",
        "fit=true",
        "plotSwitch=true",
    ] {
        assert!(result.split(',').any(|r| r == want), "{want} not in {result:?}");
    }

    // With PATHGUIDE_KEEP_REPORT set, keep the directory and take screenshots for a human.
    if std::env::var_os("PATHGUIDE_KEEP_REPORT").is_some() {
        for (name, query) in [("screenshot.png", ""), ("screenshot-maps.png", "?mode=map&zoom=3&show=b")] {
            let shot = dir.join(name);
            let shot_arg = format!("--screenshot={}", shot.display());
            run_chromium(
                &chromium,
                &file_url(&index, query),
                &[&shot_arg, "--window-size=1400,1800", "--hide-scrollbars"],
            );
            eprintln!("screenshot {}", shot.display());
        }
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_missing_image_makes_the_page_fail_its_check() {
    let (dir, _) = synthetic_dir("missing");
    let o = report(&dir);
    assert!(o.status.success(), "report failed: {}", stderr(&o));
    std::fs::remove_file(dir.join("cbox/vorba-relmse.png")).unwrap();
    let Some(chromium) = chromium() else { return };
    let index = dir.join("index.html");
    let (dom, err) = run_chromium(&chromium, &file_url(&index, ""), &["--dump-dom"]);
    let status = body_status(&dom).unwrap_or_default();
    assert!(status.starts_with("error: ") && status.contains("cbox/vorba-relmse.png"), "status {status:?}; {err}");

    // An exception thrown by a script on the page is caught too (all images present again).
    let o = report(&dir);
    assert!(o.status.success(), "report failed: {}", stderr(&o));
    let html = std::fs::read_to_string(&index).unwrap();
    let broken = dir.join("broken.html");
    std::fs::write(&broken, html.replace("</body>", "<script>noSuchFunction();</script>\n</body>")).unwrap();
    let (dom, err) = run_chromium(&chromium, &file_url(&broken, ""), &["--dump-dom"]);
    let status = body_status(&dom).unwrap_or_default();
    assert!(status.starts_with("error: ") && status.contains("noSuchFunction"), "status {status:?}; {err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_inputs_give_one_line_errors_naming_the_file() {
    let dir = tmpdir("bad");
    let check = |o: &Output, needle: &str| {
        let e = stderr(o);
        assert!(!o.status.success(), "expected failure: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "one line: {e:?}");
        assert!(e.contains(needle) && !e.contains("panicked"), "{e:?} should name {needle}");
    };
    // No results.json, then a malformed one.
    check(&report(&dir), "results.json");
    std::fs::write(dir.join("results.json"), "{\"meta\": {}, \"scenes\": [").unwrap();
    check(&report(&dir), "results.json");
    // A run whose EXR is missing.
    let (dir2, _) = synthetic_dir("bad-exr");
    std::fs::remove_file(dir2.join("cbox/ppg.exr")).unwrap();
    check(&report(&dir2), "ppg.exr");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}
