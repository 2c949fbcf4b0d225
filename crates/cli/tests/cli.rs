//! The command-line contract: outputs, statistics, and one-line errors with non-zero exits.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
