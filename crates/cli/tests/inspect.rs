//! `pathguide inspect`: its pictures and summary, the cache round trip, and one-line errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pathguide"))
}

fn cbox() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/cbox/scene.xml")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pathguide-inspect-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Small, quick settings: a 32×32 image, short training, a coarse brute force.
const QUICK: &[&str] = &[
    "--resolution",
    "32x32",
    "--truth-spp",
    "16",
    "--disk-size",
    "24",
    "--latlong",
    "48x24",
    "--threads",
    "2",
    "--quiet",
];

/// Short training for vorba and product.
const SHORT_TRAINING: &[&str] = &["--opt", "passes=3", "--opt", "photons=20000", "--opt", "importons=10000"];

fn inspect(args: &[&str]) -> Output {
    bin().arg("inspect").arg(cbox()).args(QUICK).args(SHORT_TRAINING).args(args).output().unwrap()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("inspect.json")).unwrap()).unwrap()
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 1000, "{} is not a PNG", path.display());
}

/// A failing run: non-zero exit, one line on stderr naming `needle`, no panic.
fn assert_one_line_error(o: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "expected failure; stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err:?}");
    assert!(err.contains(needle), "error {err:?} should mention {needle:?}");
    assert!(!err.contains("panicked"), "panic: {err}");
}

#[test]
fn writes_pictures_maps_and_a_summary() {
    let dir = tmpdir("product");
    let o = inspect(&["--pixel", "5,29", "--integrator", "product", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["disk.png", "latlong.png", "cache.png"] {
        assert_png(&dir.join(f));
    }
    let s = summary(&dir);
    assert_eq!(s["integrator"], "product");
    assert_eq!(s["pixel"], serde_json::json!([5, 29]));
    // The floor of the box faces up (+y in this scene).
    let n = s["vertex"]["normal"].as_array().unwrap();
    assert!(n[1].as_f64().unwrap() > 0.99, "{n:?}");
    assert!(s["record"]["radius"].as_f64().unwrap() > 0.0);
    let files: Vec<&str> = s["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
    for name in ["learnt", "product", "sampling", "truth_radiance", "truth_product", "truth_full"] {
        for view in ["disk", "latlong"] {
            let f = format!("maps/{view}-{name}.exr");
            assert!(files.contains(&f.as_str()) && dir.join(&f).is_file(), "{f} missing");
        }
    }
    let r = s["correlations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["a"] == "learnt" && c["view"] == "disk")
        .and_then(|c| c["value"].as_f64())
        .unwrap();
    assert!((-1.0..=1.0).contains(&r), "{r}");
}

/// A saved cache gives the same learnt maps as the training that wrote it.
#[test]
fn a_loaded_cache_shows_what_the_training_learnt() {
    let dir = tmpdir("cache");
    let cache = dir.join("cbox.pgc");
    let out = dir.join("render.exr");
    let o = bin()
        .arg("render")
        .arg(cbox())
        .args(["--integrator", "vorba", "--spp", "1", "--resolution", "32x32", "--quiet", "--threads", "2"])
        .args(["--opt", "passes=3", "--opt", "photons=20000", "--opt", "importons=10000"])
        .arg("--save-guiding")
        .arg(&cache)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (trained, loaded) = (dir.join("trained"), dir.join("loaded"));
    let o = inspect(&["--pixel", "10,20", "--integrator", "vorba", "--out", trained.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = inspect(&[
        "--pixel",
        "10,20",
        "--integrator",
        "vorba",
        "--load-guiding",
        cache.to_str().unwrap(),
        "--out",
        loaded.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(summary(&trained)["record"], summary(&loaded)["record"]);
    let a = std::fs::read(trained.join("maps/disk-learnt.exr")).unwrap();
    let b = std::fs::read(loaded.join("maps/disk-learnt.exr")).unwrap();
    assert!(a == b, "the loaded cache's learnt map differs from the trained one");
}

#[test]
fn ppg_shows_its_quadtree() {
    let dir = tmpdir("ppg");
    let o = bin()
        .arg("inspect")
        .arg(cbox())
        .args(QUICK)
        .args(["--pixel", "16,16", "--integrator", "ppg", "--spp", "28", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir);
    assert_eq!(s["integrator"], "ppg");
    assert!(s["guide"].as_str().unwrap().contains("quadtree"));
    assert_png(&dir.join("cache.png"));
}

#[test]
fn bad_requests_are_one_line_errors() {
    let dir = tmpdir("errors");
    let out = dir.to_str().unwrap();
    assert_one_line_error(&inspect(&["--pixel", "40,3", "--out", out]), "outside the 32×32 image");
    // The bottom row looks under the box's floor: nothing to inspect, and the summary of an
    // earlier run in the same folder does not survive to pass for this one's.
    assert!(inspect(&["--pixel", "5,29", "--out", out]).status.success());
    assert!(dir.join("inspect.json").exists());
    assert_one_line_error(&inspect(&["--pixel", "16,31", "--out", out]), "sees no surface");
    assert!(!dir.join("inspect.json").exists());
    assert_one_line_error(&inspect(&["--pixel", "4;3", "--out", out]), "--pixel");
    assert_one_line_error(
        &inspect(&["--pixel", "4,3", "--integrator", "path", "--out", out]),
        "vorba, product, guided or ppg",
    );
    assert_one_line_error(
        &inspect(&["--pixel", "4,3", "--integrator", "ppg", "--load-guiding", "x.pgc", "--out", out]),
        "--load-guiding",
    );
    assert_one_line_error(&inspect(&["--pixel", "4,3", "--load-guiding", "/nonexistent/x.pgc", "--out", out]), "x.pgc");
    assert_one_line_error(&inspect(&["--pixel", "4,3", "--truth-spp", "0", "--out", out]), "--truth-spp");
    let missing = bin().args(["inspect", "/nonexistent/scene.xml", "--pixel", "1,1", "--out", out]).output().unwrap();
    assert_one_line_error(&missing, "scene.xml");
}
