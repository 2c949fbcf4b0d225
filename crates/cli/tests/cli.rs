//! The command-line contract: outputs, statistics, and one-line errors with non-zero exits.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use render::film::Image;
use render::spectrum::Rgb;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pathguide"))
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pathguide-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A failing run: non-zero exit, exactly one line on stderr, naming `needle`.
fn assert_one_line_error(o: &Output, needle: &str) {
    let err = stderr(o);
    assert!(!o.status.success(), "expected failure, got success; stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err:?}");
    assert!(err.contains(needle), "error {err:?} should mention {needle:?}");
    assert!(!err.contains("panicked"), "panic: {err}");
}

const SMALL_SCENE: &str = r#"<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0,0,4" target="0,0,0" up="0,1,0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/><rfilter type="box"/></film>
    </sensor>
    <shape type="sphere"><float name="radius" value="1"/><bsdf type="diffuse"/></shape>
    <emitter type="constant"><rgb name="radiance" value="1, 1, 1"/></emitter>
</scene>"#;

/// The small scene with its sphere replaced by an OBJ mesh.
fn with_obj(file: &str) -> String {
    SMALL_SCENE.replace(
        "<shape type=\"sphere\"><float name=\"radius\" value=\"1\"/>",
        &format!("<shape type=\"obj\"><string name=\"filename\" value=\"{file}\"/>"),
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn render_writes_exr_png_and_stats() {
    let d = tmpdir("render");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    let out = d.join("img.exr");
    let stats = d.join("stats.json");
    let o = bin()
        .args(["render", scene.to_str().unwrap(), "--spp", "8", "--seed", "3", "--threads", "2", "--quiet", "-o"])
        .arg(&out)
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.exists() && out.with_extension("png").exists());
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    for key in [
        "integrator",
        "scene",
        "spp",
        "seed",
        "threads",
        "seconds_total",
        "seconds_training",
        "seconds_rendering",
        "paths_per_second",
        "guiding_memory_bytes",
        "image_mean",
        "nonfinite_samples",
        "version",
    ] {
        assert!(s.get(key).is_some(), "stats lack {key}");
    }
    assert_eq!(s["spp"], 8);
    assert_eq!(s["integrator"], "path");
    assert_eq!(s["nonfinite_samples"], 0);
    // A white sphere (albedo 0.5) under a uniform white sky: every pixel is between 0 and 1.
    let m = s["image_mean"].as_array().unwrap();
    assert!(m.iter().all(|v| v.as_f64().unwrap() > 0.3 && v.as_f64().unwrap() <= 1.0), "{m:?}");

    // compare against itself: zero error.
    let c = bin().args(["compare", out.to_str().unwrap(), out.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(c.status.success(), "{}", stderr(&c));
    let j: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    assert_eq!(j["relmse"], 0.0);
    assert_eq!(j["mean_ratio"][0], 1.0);
}

#[test]
fn resolution_and_max_depth_overrides() {
    let d = tmpdir("overrides");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    let out = d.join("o.exr");
    let o = bin()
        .args([
            "render",
            scene.to_str().unwrap(),
            "--spp",
            "1",
            "--resolution",
            "20x10",
            "--max-depth",
            "1",
            "--quiet",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let img = render::film::Image::read_exr(&out).unwrap();
    assert_eq!((img.width, img.height), (20, 10));
    // max_depth 1: only directly visible emission, so the diffuse sphere is black and the sky white.
    assert_eq!(img.data[(5 * 20 + 10) as usize], render::spectrum::Rgb::ZERO);
    assert_eq!(img.data[0], render::spectrum::Rgb::ONE);
}

#[test]
fn bad_input_gives_one_line_errors() {
    let d = tmpdir("bad");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    let s = scene.to_str().unwrap();
    let run = |args: &[&str]| bin().args(args).arg("--quiet").current_dir(&d).output().unwrap();

    assert_one_line_error(&run(&["render", "missing.xml"]), "missing.xml");
    let truncated = write(&d, "trunc.xml", &SMALL_SCENE[..SMALL_SCENE.len() / 2]);
    assert_one_line_error(&run(&["render", truncated.to_str().unwrap()]), "trunc.xml");
    let unknown = write(&d, "unknown.xml", &SMALL_SCENE.replace("type=\"diffuse\"", "type=\"velvet\""));
    assert_one_line_error(&run(&["render", unknown.to_str().unwrap()]), "unknown.xml:9");
    let badparam = write(
        &d,
        "param.xml",
        &SMALL_SCENE.replace(
            "<bsdf type=\"diffuse\"/>",
            "<bsdf type=\"diffuse\"><float name=\"shininess\" value=\"2\"/></bsdf>",
        ),
    );
    assert_one_line_error(&run(&["render", badparam.to_str().unwrap()]), "shininess");
    let nomesh = write(&d, "nomesh.xml", &with_obj("nowhere.obj"));
    assert_one_line_error(&run(&["render", nomesh.to_str().unwrap()]), "nowhere.obj");
    let zero = write(&d, "zero.xml", &SMALL_SCENE.replace("value=\"32\"", "value=\"0\""));
    assert_one_line_error(&run(&["render", zero.to_str().unwrap()]), "width");
    assert_one_line_error(&run(&["render", s, "--spp", "-4"]), "spp");
    assert_one_line_error(&run(&["render", s, "--spp", "0"]), "spp");
    assert_one_line_error(&run(&["render", s, "--spp", "99999999999"]), "spp");
    assert_one_line_error(&run(&["render", s, "--resolution", "0x0"]), "resolution");
    assert_one_line_error(&run(&["render", s, "--integrator", "magic"]), "magic");
    assert_one_line_error(&run(&["render", s, "--opt", "bogus=1"]), "bogus");
    let cmp = bin().args(["compare", "a.exr", "b.exr"]).current_dir(&d).output().unwrap();
    assert_one_line_error(&cmp, "a.exr");
    // No output is left looking finished after a failure.
    assert!(!d.join("unknown.exr").exists() && !d.join("zero.exr").exists());
}

#[test]
fn integrators_lists_the_registry() {
    let text = bin().arg("integrators").output().unwrap();
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).unwrap();
    for name in ["path", "vorba", "product", "guided", "ppg"] {
        assert!(text.lines().any(|l| l.starts_with(&format!("{name}: "))), "{name} missing:\n{text}");
    }
    let json = bin().args(["integrators", "guided", "--json"]).output().unwrap();
    assert!(json.status.success());
    let list: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let list = list.as_array().unwrap();
    assert_eq!(list.len(), 1);
    assert_eq!(list[0]["name"], "guided");
    assert_eq!(list[0]["cache"], true);
    let options = list[0]["options"].as_array().unwrap();
    let option = |name: &str| options.iter().find(|o| o["name"] == name).cloned();
    assert_eq!(option("knn").unwrap()["default"], "1000");
    assert_eq!(option("max_depth").unwrap()["default"], "-1");
    assert!(option("spatial_threshold").is_none(), "a ppg option listed for guided");
    // Every option `integrators` lists is one `render` accepts, at its listed default.
    let d = tmpdir("integrators");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    let ppg = bin().args(["integrators", "ppg", "--json"]).output().unwrap();
    let ppg: serde_json::Value = serde_json::from_slice(&ppg.stdout).unwrap();
    let mut args = vec!["render".to_string(), scene.to_str().unwrap().into(), "--integrator".into(), "ppg".into()];
    for o in ppg[0]["options"].as_array().unwrap() {
        args.extend([
            "--opt".to_string(),
            format!("{}={}", o["name"].as_str().unwrap(), o["default"].as_str().unwrap()),
        ]);
    }
    args.extend(["--spp", "4", "--quiet", "-o"].map(String::from));
    args.push(d.join("ppg.exr").to_str().unwrap().into());
    let out = bin().args(&args).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_one_line_error(&bin().args(["integrators", "magic"]).output().unwrap(), "unknown integrator 'magic'");
}

#[test]
fn bad_meshes_are_refused() {
    let d = tmpdir("mesh");
    let mesh = |name: &str, text: &str| {
        write(&d, name, text);
        let xml = with_obj(name);
        let scene = write(&d, &format!("{name}.xml"), &xml);
        bin().args(["render", scene.to_str().unwrap(), "--quiet", "--spp", "1"]).current_dir(&d).output().unwrap()
    };
    assert_one_line_error(&mesh("nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"), "nan.obj");
    assert_one_line_error(&mesh("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n"), "range.obj:4");
    // A degenerate triangle next to a good one renders (it is skipped), without NaN.
    let o = mesh("degenerate.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n");
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn shipped_scenes_load() {
    // The default scene renders at a tiny size.
    let d = tmpdir("default");
    let o = bin()
        .arg("render")
        .arg(repo().join("scenes/glossy-box/scene.xml"))
        .args(["--spp", "2", "--resolution", "32x32", "--quiet", "-o"])
        .arg(d.join("g.exr"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Cheap training options for the guided integrators.
const CHEAP_TRAINING: [&str; 6] = ["--opt", "passes=2", "--opt", "photons=3000", "--opt", "importons=3000"];

fn read_stats(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn guided_integrators_report_training_stats() {
    let d = tmpdir("guided-stats");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    for integrator in ["vorba", "product"] {
        let stats = d.join(format!("{integrator}.json"));
        let o = bin()
            .args(["render", scene.to_str().unwrap(), "--integrator", integrator, "--spp", "4", "--quiet"])
            .args(CHEAP_TRAINING)
            // The sphere sees the sky directly only: photons deposit at first hits only if the
            // field learns direct light too.
            .args(["--opt", "guide_direct=true"])
            .arg("-o")
            .arg(d.join(format!("{integrator}.exr")))
            .arg("--stats")
            .arg(&stats)
            .output()
            .unwrap();
        assert!(o.status.success(), "{integrator}: {}", stderr(&o));
        let s = read_stats(&stats);
        assert_eq!(s["integrator"], integrator);
        assert_eq!(s["training_passes"], 2, "{integrator}: {s}");
        assert!(s["seconds_training"].as_f64().unwrap() > 0.0, "{integrator}: {s}");
        assert!(s["cache_records"].as_u64().unwrap() > 0, "{integrator}: {s}");
        assert!(s["guiding_memory_bytes"].as_u64().unwrap() > 0, "{integrator}: {s}");
        assert_eq!(s["nonfinite_samples"], 0);
        // The sphere (albedo 0.5) under a white sky, as for `path`.
        let m = s["image_mean"].as_array().unwrap();
        assert!(m.iter().all(|v| v.as_f64().unwrap() > 0.3 && v.as_f64().unwrap() <= 1.0), "{m:?}");
    }
    // `path` does not train.
    let stats = d.join("path.json");
    let o = bin()
        .args(["render", scene.to_str().unwrap(), "--spp", "1", "--quiet", "-o"])
        .arg(d.join("path.exr"))
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = read_stats(&stats);
    assert_eq!((s["training_passes"].as_u64(), s["cache_records"].as_u64()), (Some(0), Some(0)));
}

#[test]
fn saved_guiding_cache_loads_with_other_settings() {
    let d = tmpdir("guided-cache");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    for integrator in ["vorba", "product"] {
        let cache = d.join(format!("{integrator}.cache"));
        let saved = d.join(format!("{integrator}-saved.json"));
        let o = bin()
            .args([
                "render",
                scene.to_str().unwrap(),
                "--integrator",
                integrator,
                "--spp",
                "2",
                "--seed",
                "1",
                "--quiet",
            ])
            .args(CHEAP_TRAINING)
            .arg("-o")
            .arg(d.join("saved.exr"))
            .arg("--save-guiding")
            .arg(&cache)
            .arg("--stats")
            .arg(&saved)
            .output()
            .unwrap();
        assert!(o.status.success(), "{integrator}: {}", stderr(&o));
        assert!(std::fs::metadata(&cache).map(|m| m.len() > 0).unwrap_or(false), "{integrator}: no cache written");
        let saved = read_stats(&saved);
        assert_eq!(saved["training_passes"], 2);

        let loaded = d.join(format!("{integrator}-loaded.json"));
        let out = d.join(format!("{integrator}-loaded.exr"));
        let o = bin()
            .args(["render", scene.to_str().unwrap(), "--integrator", integrator, "--quiet"])
            .args(["--spp", "3", "--seed", "9", "--resolution", "20x16", "--threads", "1", "-o"])
            .arg(&out)
            .arg("--load-guiding")
            .arg(&cache)
            .arg("--stats")
            .arg(&loaded)
            .output()
            .unwrap();
        assert!(o.status.success(), "{integrator}: {}", stderr(&o));
        let s = read_stats(&loaded);
        assert_eq!(s["training_passes"], 0, "{integrator}: a loaded cache is not retrained: {s}");
        assert_eq!(s["cache_records"], saved["cache_records"], "{integrator}: {s}");
        assert_eq!((s["spp"].as_u64(), s["seed"].as_u64()), (Some(3), Some(9)));
        assert_eq!(s["nonfinite_samples"], 0);
        let img = render::film::Image::read_exr(&out).unwrap();
        assert_eq!((img.width, img.height), (20, 16));
    }
}

#[test]
fn bad_guiding_input_gives_one_line_errors() {
    let d = tmpdir("guided-bad");
    let scene = write(&d, "small.xml", SMALL_SCENE);
    let s = scene.to_str().unwrap();
    let run = |args: &[&str]| bin().args(args).arg("--quiet").current_dir(&d).output().unwrap();
    let run_guided =
        |args: &[&str]| bin().args(args).args(CHEAP_TRAINING).arg("--quiet").current_dir(&d).output().unwrap();

    let o = run_guided(&["render", s, "--integrator", "vorba", "--spp", "1", "--save-guiding", "good.cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let good = std::fs::read(d.join("good.cache")).unwrap();
    assert!(good.len() > 16);

    // Truncated and corrupt caches.
    std::fs::write(d.join("truncated.cache"), &good[..good.len() / 2]).unwrap();
    let mut flipped = good.clone();
    for b in flipped.iter_mut().take(16) {
        *b ^= 0x5a;
    }
    std::fs::write(d.join("corrupt.cache"), &flipped).unwrap();
    let mut payload = good.clone();
    let mid = payload.len() / 2;
    payload[mid] ^= 0x01;
    std::fs::write(d.join("payload.cache"), &payload).unwrap();
    let mut long = good.clone();
    long.extend_from_slice(b"tail");
    std::fs::write(d.join("long.cache"), &long).unwrap();
    std::fs::write(d.join("empty.cache"), b"").unwrap();
    for integrator in ["vorba", "product"] {
        for file in ["truncated.cache", "corrupt.cache", "payload.cache", "long.cache", "empty.cache", "missing.cache"]
        {
            let o = run_guided(&["render", s, "--integrator", integrator, "--spp", "1", "--load-guiding", file]);
            assert_one_line_error(&o, file);
        }
    }

    // A cache trained on another scene (a larger sphere: other bounds).
    let other =
        write(&d, "other.xml", &SMALL_SCENE.replace("name=\"radius\" value=\"1\"", "name=\"radius\" value=\"1.7\""));
    let o = run_guided(&[
        "render",
        other.to_str().unwrap(),
        "--integrator",
        "product",
        "--spp",
        "1",
        "--load-guiding",
        "good.cache",
    ]);
    assert_one_line_error(&o, "good.cache");
    // Same bounds, other contents (a second sphere inside the first): refused by the scene's
    // fingerprint.
    let inner = SMALL_SCENE.replace(
        "<emitter type=\"constant\">",
        "<shape type=\"sphere\"><float name=\"radius\" value=\"0.5\"/><bsdf type=\"diffuse\"/></shape>\n    <emitter type=\"constant\">",
    );
    let same_bounds = write(&d, "same-bounds.xml", &inner);
    let o = run_guided(&[
        "render",
        same_bounds.to_str().unwrap(),
        "--integrator",
        "vorba",
        "--spp",
        "1",
        "--load-guiding",
        "good.cache",
    ]);
    assert_one_line_error(&o, "another scene");

    // Only guided integrators have a cache.
    assert_one_line_error(&run(&["render", s, "--integrator", "path", "--save-guiding", "p.cache"]), "save-guiding");
    assert!(!d.join("p.cache").exists());
    assert_one_line_error(&run(&["render", s, "--integrator", "path", "--load-guiding", "good.cache"]), "load-guiding");

    // Out-of-range training options.
    for integrator in ["vorba", "product"] {
        for (opt, name) in [
            ("passes=-1", "passes"),
            ("bsdf_fraction=2", "bsdf_fraction"),
            ("bsdf_fraction=0", "bsdf_fraction"),
            ("photons=-5", "photons"),
            ("components=0", "components"),
        ] {
            let o = run(&["render", s, "--integrator", integrator, "--spp", "1", "--opt", opt, "-o", "bad.exr"]);
            assert_one_line_error(&o, name);
        }
    }
    // No output is left looking finished after a failure.
    assert!(!d.join("bad.exr").exists() && !d.join("other.exr").exists());
}

/// Uniform numbers in [−1, 1) from a 64-bit LCG, the same on every run.
fn uniforms(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// A synthetic measurement: a smooth true image T, halves A and B with independent noise, the
/// reference R = (A+B)/2 and a noisier test image, 40×30 pixels.
fn synthetic_images() -> (Image, Image, Image, Image) {
    let (w, h) = (40u32, 30u32);
    let mut u = uniforms(17);
    let mut noisy = |t: f32, s: f32| t * (1.0 + s * u());
    let (mut test, mut r, mut a, mut b) = (Image::new(w, h), Image::new(w, h), Image::new(w, h), Image::new(w, h));
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let t = Rgb::new(0.2 + x as f32 / w as f32, 0.1 + y as f32 / h as f32, 0.5);
            for c in 0..3 {
                a.data[i][c] = noisy(t[c], 0.1);
                b.data[i][c] = noisy(t[c], 0.1);
                r.data[i][c] = (a.data[i][c] + b.data[i][c]) / 2.0;
                test.data[i][c] = noisy(t[c], 0.3);
            }
        }
    }
    (test, r, a, b)
}

/// The four relMSE figures by their definitions, computed here: plain, trimmed, corrected and
/// trimmed corrected (the largest 0.1 % of the plain per-value errors dropped, by a full sort).
fn relmse_by_definition(test: &Image, r: &Image, a: &Image, b: &Image) -> [f64; 4] {
    let vals =
        |img: &Image| -> Vec<f64> { img.data.iter().flat_map(|p| [p.x as f64, p.y as f64, p.z as f64]).collect() };
    let (iv, rv, av, bv) = (vals(test), vals(r), vals(a), vals(b));
    let n = iv.len();
    let plain: Vec<f64> = (0..n).map(|k| (iv[k] - rv[k]).powi(2) / (rv[k] * rv[k] + 0.01)).collect();
    let corr: Vec<f64> = (0..n).map(|k| plain[k] - (av[k] - bv[k]).powi(2) / 4.0 / (rv[k] * rv[k] + 0.01)).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&x, &y| plain[y].total_cmp(&plain[x]));
    let kept = &order[n / 1000..];
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let kept_mean = |v: &[f64]| kept.iter().map(|&k| v[k]).sum::<f64>() / kept.len() as f64;
    [mean(&plain), kept_mean(&plain), mean(&corr), kept_mean(&corr)]
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs()
}

fn compare_json(args: &[&Path]) -> serde_json::Value {
    let o = bin().arg("compare").args(args).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// `compare` with the reference's halves: found beside it (`<stem>-a.exr`, `<stem>-b.exr`) or
/// given with `--halves`; the corrected figures against their definitions; none without halves.
#[test]
fn compare_removes_the_reference_noise_with_its_halves() {
    let d = tmpdir("compare-halves");
    let (test, r, a, b) = synthetic_images();
    let (t_path, r_path) = (d.join("test.exr"), d.join("reference.exr"));
    test.write_exr(&t_path).unwrap();
    r.write_exr(&r_path).unwrap();
    a.write_exr(&d.join("reference-a.exr")).unwrap();
    b.write_exr(&d.join("reference-b.exr")).unwrap();
    let [plain, trimmed, corrected, trimmed_corrected] = relmse_by_definition(&test, &r, &a, &b);
    assert!(corrected < plain && trimmed_corrected < trimmed && corrected > 0.0);

    // Found beside the reference.
    let j = compare_json(&[&t_path, &r_path]);
    assert!(close(j["relmse"].as_f64().unwrap(), plain), "{j}");
    assert!(close(j["relmse_trimmed"].as_f64().unwrap(), trimmed), "{j}");
    assert!(close(j["relmse_corrected"].as_f64().unwrap(), corrected), "{j} vs {corrected}");
    assert!(close(j["relmse_trimmed_corrected"].as_f64().unwrap(), trimmed_corrected), "{j}");
    let halves = [d.join("reference-a.exr").display().to_string(), d.join("reference-b.exr").display().to_string()];
    assert_eq!(j["reference_halves"], serde_json::json!(halves));
    let text = bin().arg("compare").args([&t_path, &r_path]).output().unwrap();
    let text = String::from_utf8_lossy(&text.stdout).to_string();
    assert!(text.contains("relMSE corrected") && text.contains("relMSE trimmed corrected"), "{text}");
    assert!(text.contains("found beside the reference") && text.contains(&halves[0]), "{text}");

    // Another reference name with no halves beside it: plain figures only, said so.
    let r2 = d.join("other.exr");
    r.write_exr(&r2).unwrap();
    let j = compare_json(&[&t_path, &r2]);
    assert!(
        j["relmse_corrected"].is_null() && j["relmse_trimmed_corrected"].is_null() && j["reference_halves"].is_null()
    );
    assert!(close(j["relmse"].as_f64().unwrap(), plain));
    let o = bin().arg("compare").args([&t_path, &r2]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(text.contains("reference halves          none") && text.contains("other-a.exr"), "{text}");
    assert!(!text.contains("relMSE corrected"), "{text}");

    // Given explicitly: the same numbers, said so.
    let (h1, h2) = (d.join("h1.exr"), d.join("h2.exr"));
    a.write_exr(&h1).unwrap();
    b.write_exr(&h2).unwrap();
    let o = bin().arg("compare").args([&t_path, &r2]).arg("--halves").args([&h1, &h2]).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(close(j["relmse_corrected"].as_f64().unwrap(), corrected), "{j}");
    assert!(close(j["relmse_trimmed_corrected"].as_f64().unwrap(), trimmed_corrected), "{j}");
    assert_eq!(j["reference_halves"][1], h2.display().to_string());
    let o = bin().arg("compare").args([&t_path, &r2]).arg("--halves").args([&h1, &h2]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("given with --halves"));
    // --halves wins over the halves beside the reference: identical halves give the plain values.
    let o =
        bin().arg("compare").args([&t_path, &r_path]).arg("--halves").args([&h1, &h1]).arg("--json").output().unwrap();
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["relmse_corrected"], j["relmse"]);
    assert_eq!(j["relmse_trimmed_corrected"], j["relmse_trimmed"]);
    // The reference itself: its error is below its own noise, the corrected figure negative.
    let j = compare_json(&[&r_path, &r_path]);
    assert_eq!(j["relmse"], 0.0);
    assert!(j["relmse_corrected"].as_f64().unwrap() < 0.0, "{j}");
    let o = bin().arg("compare").args([&r_path, &r_path]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("below the reference's own noise"));
}

#[test]
fn compare_refuses_bad_halves_in_one_line() {
    let d = tmpdir("compare-bad-halves");
    let (test, r, a, b) = synthetic_images();
    let (t_path, r_path) = (d.join("test.exr"), d.join("reference.exr"));
    test.write_exr(&t_path).unwrap();
    r.write_exr(&r_path).unwrap();
    // A half of the wrong size beside the reference.
    a.write_exr(&d.join("reference-a.exr")).unwrap();
    Image::new(40, 29).write_exr(&d.join("reference-b.exr")).unwrap();
    let o = bin().arg("compare").args([&t_path, &r_path]).output().unwrap();
    assert_one_line_error(&o, "reference-b.exr");
    assert!(stderr(&o).contains("40x29") && stderr(&o).contains("40x30"), "{}", stderr(&o));
    // The same given explicitly, and an unreadable one.
    let compare = || {
        let mut c = bin();
        c.arg("compare").arg(&t_path).arg(&r_path).arg("--halves");
        c
    };
    let o = compare().arg(d.join("reference-b.exr")).arg(d.join("reference-a.exr")).output().unwrap();
    assert_one_line_error(&o, "reference-b.exr");
    let junk = write(&d, "junk.exr", "not an EXR");
    b.write_exr(&d.join("good-b.exr")).unwrap();
    let o = compare().arg(d.join("good-b.exr")).arg(&junk).output().unwrap();
    assert_one_line_error(&o, "junk.exr");
    let o = compare().arg(&junk).output().unwrap();
    assert_one_line_error(&o, "--halves");
    // Only one half beside the reference: a warning, and the plain figures.
    std::fs::remove_file(d.join("reference-b.exr")).unwrap();
    let o = bin().arg("compare").args([&t_path, &r_path]).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning") && stderr(&o).contains("reference-b.exr"), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(j["reference_halves"].is_null());
}

/// `bench`: every integrator on every scene, results.json with the documented fields, speed-ups
/// against path computed from the runs' own errors, and the HTML page.
#[test]
fn bench_writes_results_and_report() {
    let dir = tmpdir("bench");
    let scene = write(&dir, "sphere.xml", SMALL_SCENE);
    // A reference: path at many samples (its own noise is far below the 8-spp renders').
    let reference = dir.join("reference.exr");
    let o = bin()
        .args(["render", scene.to_str().unwrap(), "--spp", "256", "--quiet", "-o", reference.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.join("out");
    let o = bin()
        .args(["bench", scene.to_str().unwrap(), "--integrators", "path,ppg,vorba", "--spp", "8", "--quiet"])
        .args(["--reference", reference.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--opt", "vorba:passes=1", "--opt", "vorba:photons=2000", "--opt", "vorba:importons=2000"])
        .args(["--markdown", dir.join("RESULTS.md").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["meta"]["mode"], "spp");
    assert_eq!(results["meta"]["budget"], 8.0);
    let scenes = results["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 1);
    assert_eq!(scenes[0]["name"], "sphere");
    let runs = scenes[0]["runs"].as_array().unwrap();
    let names: Vec<&str> = runs.iter().map(|r| r["integrator"].as_str().unwrap()).collect();
    assert_eq!(names, ["path", "ppg", "vorba"]);
    let path_err = runs[0]["relmse"].as_f64().unwrap();
    for r in runs {
        assert!(out.join(r["exr"].as_str().unwrap()).is_file(), "{r}");
        let e = r["relmse"].as_f64().unwrap();
        assert!(e > 0.0 && r["relmse_trimmed"].as_f64().unwrap() <= e, "{r}");
        let s = r["speedup"].as_f64().unwrap();
        assert!((s - path_err / e).abs() <= 1e-9 * s, "{r}");
        assert!(!r["convergence"].as_array().unwrap().is_empty(), "{r}");
    }
    assert_eq!(runs[2]["opts"], serde_json::json!(["passes=1", "photons=2000", "importons=2000"]));
    assert!(out.join("index.html").is_file() && out.join("sphere/ppg-relmse.png").is_file());
    let md = std::fs::read_to_string(dir.join("RESULTS.md")).unwrap();
    assert!(md.contains("| ppg |") && md.contains("## Analysis"), "{md}");
    // No halves beside this reference: no noise-corrected figures, trimmed is the headline.
    assert!(scenes[0]["reference_halves"].is_null());
    for r in runs {
        assert!(r["relmse_corrected"].is_null() && r["speedup_trimmed_corrected"].is_null(), "{r}");
        assert!(r["per_sample_gain_trimmed"].as_f64().is_some() && r["cost_ratio"].as_f64().is_some(), "{r}");
    }
    assert!(md.contains("on the headline metric, trimmed relMSE (no reference had halves)"), "{md}");
}

/// `bench` with a reference that has halves beside it (`<stem>-a.exr`, `<stem>-b.exr`): the
/// noise-corrected figures against their definitions, the decomposition of the speed-ups into
/// per-sample gain, cost ratio and training share, and the halves copied into the folder.
#[test]
fn bench_reports_noise_corrected_figures_and_where_the_time_goes() {
    let dir = tmpdir("bench-halves");
    let scene = write(&dir, "sphere.xml", SMALL_SCENE);
    // The halves: two independent renders; the reference their mean.
    let render_half = |seed: &str, name: &str| {
        let o = bin()
            .args(["render", scene.to_str().unwrap(), "--spp", "128", "--seed", seed, "--quiet", "-o"])
            .arg(dir.join(name))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        Image::read_exr(&dir.join(name)).unwrap()
    };
    let (a, b) = (render_half("101", "sphere-ref-a.exr"), render_half("202", "sphere-ref-b.exr"));
    let mut reference = a.clone();
    for (p, q) in reference.data.iter_mut().zip(&b.data) {
        *p = (*p + *q) * 0.5;
    }
    let reference_path = dir.join("sphere-ref.exr");
    reference.write_exr(&reference_path).unwrap();
    let out = dir.join("out");
    let o = bin()
        .args(["bench", scene.to_str().unwrap(), "--integrators", "path,vorba,ppg", "--spp", "8", "--quiet"])
        .arg("--reference")
        .arg(&reference_path)
        .arg("--out")
        .arg(&out)
        .args(["--opt", "vorba:passes=1", "--opt", "vorba:photons=2000", "--opt", "vorba:importons=2000"])
        .args(["--markdown", dir.join("RESULTS.md").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let s = &results["scenes"][0];
    assert_eq!(s["reference_halves"], serde_json::json!(["sphere/reference-a.exr", "sphere/reference-b.exr"]));
    let copied_a = Image::read_exr(&out.join("sphere/reference-a.exr")).unwrap();
    assert_eq!(copied_a.data, a.data, "the halves are copied as they are");
    let runs = s["runs"].as_array().unwrap();
    let path = &runs[0];
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {r}"));
    for r in runs {
        // The four figures against their definitions, from the EXRs.
        let img = Image::read_exr(&out.join(r["exr"].as_str().unwrap())).unwrap();
        let [plain, trimmed, corrected, trimmed_corrected] = relmse_by_definition(&img, &reference, &a, &b);
        assert!(close(f(r, "relmse"), plain) && close(f(r, "relmse_trimmed"), trimmed), "{r}");
        assert!(close(f(r, "relmse_corrected"), corrected), "{r}: {corrected}");
        assert!(close(f(r, "relmse_trimmed_corrected"), trimmed_corrected), "{r}: {trimmed_corrected}");
        assert!(corrected < plain, "the reference's noise is removed");
        // The convergence points carry the corrected figures too; the last is the final image.
        let conv = r["convergence"].as_array().unwrap();
        assert!(conv.iter().all(|p| p["relmse_corrected"].as_f64().is_some()), "{r}");
        // The decomposition, from the run's own numbers.
        let cost = (f(r, "seconds_rendering") / f(r, "spp")) / (f(path, "seconds_rendering") / f(path, "spp"));
        let share = f(r, "seconds_training") / f(r, "seconds_total");
        assert!(close(f(r, "cost_ratio"), cost) && close(f(r, "training_share"), share), "{r}");
        for suffix in ["", "_trimmed", "_corrected", "_trimmed_corrected"] {
            let (rp, rm) = (f(path, &format!("relmse{suffix}")), f(r, &format!("relmse{suffix}")));
            if rp <= 0.0 || rm <= 0.0 {
                assert!(r[format!("per_sample_gain{suffix}")].is_null(), "{r}");
                continue;
            }
            let measured = rp / rm;
            let gain = rp * f(path, "spp") / (rm * f(r, "spp"));
            assert!(close(f(r, &format!("speedup{suffix}")), measured), "{suffix}: {r}");
            assert!(close(f(r, &format!("per_sample_gain{suffix}")), gain), "{suffix}: {r}");
            // Equal-time = gain ÷ cost × (1 − share) (÷ path's 1 − share, 1 but for microseconds
            // of set-up), which is the measured speed-up times total(path)/total(this).
            let equal_time = f(r, &format!("equal_time_speedup{suffix}"));
            let path_share = f(path, "seconds_training") / f(path, "seconds_total");
            assert!(path_share < 0.01, "path trains for (almost) nothing: {path}");
            assert!(close(equal_time, gain / cost * (1.0 - share) / (1.0 - path_share)), "{suffix}: {r}");
            assert!(close(equal_time, measured * f(path, "seconds_total") / f(r, "seconds_total")), "{suffix}: {r}");
        }
    }
    let md = std::fs::read_to_string(dir.join("RESULTS.md")).unwrap();
    assert!(md.contains("on the headline metric, trimmed noise-corrected relMSE:"), "{md}");
    assert!(md.contains("| trimmed, noise-corrected (headline) | path |"), "{md}");
    assert!(
        md.contains("| sphere | vorba (passes=1, photons=2000, importons=2000) |") && md.contains("| sphere | ppg |"),
        "{md}"
    );
    assert!(md.contains(equal_time_note_spp()), "{md}");
    assert!(md.contains("with halves `sphere/reference-a.exr`, `sphere/reference-b.exr`"), "{md}");
    // `report` regenerates the same numbers from results.json.
    let o = bin().arg("report").arg(&out).arg("--markdown").arg(dir.join("again.md")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(dir.join("again.md")).unwrap(), md);
}

#[test]
fn bad_bench_input_gives_one_line_errors() {
    let dir = tmpdir("bench-bad");
    let scene = write(&dir, "sphere.xml", SMALL_SCENE);
    let s = scene.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    assert_one_line_error(
        &bin().args(["bench", s, "--integrators", "path,nope", "--spp", "1", "--out", o]).output().unwrap(),
        "nope",
    );
    assert_one_line_error(
        &bin().args(["bench", s, s, "--spp", "1", "--reference", s, "--out", o]).output().unwrap(),
        "--reference",
    );
    // A reference of another size.
    let small = write(&dir, "small.xml", &SMALL_SCENE.replace("value=\"32\"", "value=\"16\""));
    let r = dir.join("small.exr");
    assert!(bin()
        .args(["render", small.to_str().unwrap(), "--spp", "1", "--quiet", "-o", r.to_str().unwrap()])
        .status()
        .unwrap()
        .success());
    assert_one_line_error(
        &bin().args(["bench", s, "--spp", "1", "--reference", r.to_str().unwrap(), "--out", o]).output().unwrap(),
        "small.exr",
    );
    // A reference of the right size whose half beside it is not.
    let good = dir.join("good.exr");
    assert!(bin()
        .args(["render", s, "--spp", "1", "--quiet", "-o", good.to_str().unwrap()])
        .status()
        .unwrap()
        .success());
    std::fs::copy(&good, dir.join("good-a.exr")).unwrap();
    std::fs::copy(&r, dir.join("good-b.exr")).unwrap();
    assert_one_line_error(
        &bin().args(["bench", s, "--spp", "1", "--reference", good.to_str().unwrap(), "--out", o]).output().unwrap(),
        "good-b.exr",
    );
    assert_one_line_error(&bin().args(["bench", s, "--out", o]).output().unwrap(), "required");
    assert_one_line_error(&bin().args(["bench", s, "--time", "-3", "--out", o]).output().unwrap(), "--time");
    assert_one_line_error(
        &bin().args(["bench", s, "--spp", "1", "--opt", "nope:x=1", "--out", o]).output().unwrap(),
        "nope",
    );
    // ppg learns while it renders: no caches.
    assert_one_line_error(
        &bin()
            .args(["render", s, "--integrator", "ppg", "--spp", "4", "--quiet", "--save-guiding"])
            .arg(dir.join("x.cache"))
            .arg("-o")
            .arg(dir.join("x.exr"))
            .output()
            .unwrap(),
        "ppg",
    );
}

/// The report's note for a bench at equal samples (crates/cli/src/report/markdown.rs).
fn equal_time_note_spp() -> &'static str {
    "This bench is at equal samples: the measured speed-up compares equal spp"
}

/// Output piped into a reader that closes early ends the process without a panic message.
#[test]
#[cfg(unix)]
fn a_closed_pipe_is_not_a_panic() {
    use std::process::Stdio;
    let reference = repo().join("scenes/cbox/reference.exr");
    let mut child = bin()
        .args(["compare", reference.to_str().unwrap(), reference.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn pathguide");
    // Close the reading end before the command writes its lines.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
}
