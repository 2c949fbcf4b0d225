//! `pathguide inspect SCENE.xml --pixel X,Y --out DIR`: what a guided integrator learnt at one
//! pixel, pictured next to the brute-force truth (see `render::inspect`).

mod figure;

use std::path::{Path, PathBuf};

use clap::Args;
use render::film::Image;
use render::inspect::{self, CacheView, InspectSettings, Inspection, LearntField, RecordKind};
use render::integrator::{self, registry, Integrator, RenderSettings};
use render::math::Vec3;
use render::scene::Scene;
use render::Error;

use crate::render_cmd::{check_budget, parse_kv, progress_bar, thread_pool};
use figure::{Canvas, Map, Scale};
use plotters::prelude::{Circle, Color, Rectangle};

/// Samples per pixel of the path-traced picture under the cache overlay.
const PREVIEW_SPP: u32 = 16;

/// Arguments of `inspect`.
#[derive(Args)]
pub struct InspectArgs {
    /// The Mitsuba 3 scene (XML).
    scene: PathBuf,
    /// The pixel to look through, X,Y (0,0 = top left).
    #[arg(long, value_name = "X,Y")]
    pixel: String,
    /// Integrator whose learnt distribution is shown: vorba, product, guided or ppg (default: the
    /// scene's if it is one of these, else product).
    #[arg(long)]
    integrator: Option<String>,
    /// Read the trained field from this guiding cache instead of training (vorba, product, guided).
    #[arg(long, value_name = "FILE")]
    load_guiding: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Training budget in samples per pixel (ppg renders its iterations with it; default: the
    /// scene's sample count).
    #[arg(long, conflicts_with = "time", allow_negative_numbers = true)]
    spp: Option<i64>,
    /// Training budget in seconds (vorba, product: as in `render`, training stops at
    /// max_training_fraction of it; ppg: its whole render).
    #[arg(long, allow_negative_numbers = true)]
    time: Option<f64>,
    /// Random seed (training of ppg, brute force, preview).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Brute-force path samples per direction pixel.
    #[arg(long, default_value_t = 256)]
    truth_spp: u32,
    /// Pixels per side of the disk pictures.
    #[arg(long, default_value_t = 64)]
    disk_size: u32,
    /// Size of the latitude-longitude pictures, WxH.
    #[arg(long, default_value = "128x64")]
    latlong: String,
    /// Override the film resolution, WxH (the pixel refers to it).
    #[arg(long)]
    resolution: Option<String>,
    /// Set a scene parameter (Mitsuba's -D): -D name=value.
    #[arg(short = 'D', value_name = "NAME=VALUE")]
    define: Vec<String>,
    /// Integrator option: --opt key=value.
    #[arg(long = "opt", value_name = "KEY=VALUE")]
    opt: Vec<String>,
    /// No progress bar and no summary.
    #[arg(long)]
    quiet: bool,
}

fn parse_pair(s: &str, sep: &[char], what: &str) -> render::Result<(u32, u32)> {
    let bad = || Error::msg(format!("{what} '{s}' is not of the form A{}B with non-negative integers", sep[0]));
    let (a, b) = s.split_once(sep).ok_or_else(bad)?;
    Ok((a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?))
}

pub fn run(a: InspectArgs) -> render::Result<()> {
    check_budget(a.spp, a.time, a.threads)?;
    let pixel = parse_pair(&a.pixel, &[','], "--pixel")?;
    let latlong = parse_pair(&a.latlong, &['x', 'X'], "--latlong")?;
    let limits = [
        (a.disk_size, "--disk-size", inspect::MAX_VIEW_SIDE),
        (latlong.0, "--latlong width", inspect::MAX_VIEW_SIDE),
        (latlong.1, "--latlong height", inspect::MAX_VIEW_SIDE),
        (a.truth_spp, "--truth-spp", inspect::MAX_TRUTH_SPP),
    ];
    for (v, what, max) in limits {
        if v == 0 || v > max {
            return Err(Error::msg(format!("{what} must be between 1 and {max}, got {v}")));
        }
    }
    let defines = a.define.iter().map(|d| parse_kv(d, "-D")).collect::<render::Result<Vec<_>>>()?;
    let options = a.opt.iter().map(|d| parse_kv(d, "--opt")).collect::<render::Result<Vec<_>>>()?;
    let pool = thread_pool(a.threads)?;
    let mut scene = Scene::load(&a.scene, &defines)?;
    if let Some(r) = &a.resolution {
        let (w, h) = parse_pair(r, &['x', 'X'], "--resolution")?;
        scene.set_resolution(w, h)?;
    }
    // The scene's own integrator when it learns something to show, else `product`.
    let scenes_own = registry::entry(&scene.integrator.plugin).ok().filter(|e| e.inspectable);
    let name = a.integrator.clone().unwrap_or_else(|| scenes_own.map_or("product", |e| e.name).to_string());
    let entry = registry::entry(&name)?;
    entry.require_inspectable("inspect shows what was learnt: it needs")?;
    if a.load_guiding.is_some() {
        entry.require_cache("--load-guiding needs")?;
    }
    let integrator = Integrator::new(&name, Some(&scene.integrator.props), &options).map_err(|e| {
        if e.location.file.is_none() {
            e.with_file(&a.scene)
        } else {
            e
        }
    })?;
    let (w, h) = (scene.film.width, scene.film.height);
    if pixel.0 >= w || pixel.1 >= h {
        return Err(Error::msg(format!("--pixel {},{} is outside the {w}×{h} image", pixel.0, pixel.1)));
    }
    std::fs::create_dir_all(&a.out).map_err(|e| Error::in_file(&a.out, format!("cannot create the folder: {e}")))?;
    // The summary is written last: a run that fails leaves none, not an older one.
    let json_path = a.out.join("inspect.json");
    if json_path.exists() {
        std::fs::remove_file(&json_path).map_err(|e| Error::in_file(&json_path, format!("cannot replace: {e}")))?;
    }

    let settings = RenderSettings {
        spp: a.spp.map_or(scene.spp.max(1), |s| s as u32),
        time_budget: a.time,
        seed: a.seed,
        load_guiding: a.load_guiding.clone(),
        ..RenderSettings::default()
    };
    let inspect_settings = InspectSettings { disk_size: a.disk_size, latlong, truth_spp: a.truth_spp, seed: a.seed };
    let (field, ins, view, preview) = pool.install(|| -> render::Result<_> {
        let what = if a.load_guiding.is_some() { "loading" } else { "training" };
        let pb = progress_bar(a.quiet, format!("{what} {name} on {}", a.scene.display()));
        let field = LearntField::train(&scene, &integrator, &settings, &|f| {
            if let Some(pb) = &pb {
                pb.set_position((f * 1000.0) as u64);
            }
        })?;
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        let spinner = progress_bar(
            a.quiet,
            format!("brute force at pixel {},{} ({} samples per direction)", pixel.0, pixel.1, a.truth_spp),
        );
        let ins = inspect::inspect(&scene, &field, pixel, &inspect_settings, &|f| {
            if let Some(pb) = &spinner {
                pb.set_position((f * 1000.0) as u64);
            }
        })?;
        let view = inspect::cache_view(&scene, &field);
        let path = Integrator::new("path", Some(&scene.integrator.props), &Vec::new())?;
        let preview_settings = RenderSettings { spp: PREVIEW_SPP, seed: a.seed, ..RenderSettings::default() };
        let preview = integrator::render(&scene, &path, &preview_settings, &|_| ())?.image;
        if let Some(pb) = spinner {
            pb.finish_and_clear();
        }
        Ok((field, ins, view, preview))
    })?;

    let files = write_outputs(&a.out, &field, &ins, &view, &preview)?;
    let json = summary_json(&a, &name, &ins, &files);
    write_atomic(&json_path, (serde_json::to_string_pretty(&json).unwrap_or_default() + "\n").as_bytes())?;
    if !a.quiet {
        print_summary(&ins, &a.out);
    }
    Ok(())
}

/// Write `bytes` to `path` through a temporary file.
fn write_atomic(path: &Path, bytes: &[u8]) -> render::Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Error::in_file(path, format!("cannot write: {e}")))
}

/// The rows of a view's picture: a caption and the maps it shows side by side, which share a
/// colour scale.
const ROWS: &[(&str, &[&str])] = &[
    (
        "incident light: what was learnt, and the brute-force truth it aims at",
        &["learnt", "truth_radiance", "truth_radiance_all"],
    ),
    ("BSDF at this outgoing direction: the fitted lobe mixture and the exact f", &["bsdf_mixture", "bsdf"]),
    (
        "product: the reduced product, what the integrator samples, and the integrand",
        &["product", "sampling", "truth_product", "truth_full"],
    ),
];

/// The PNG of one view: one row per group of [`ROWS`] with maps present.
fn view_figure(ins: &Inspection, view: &str) -> Result<Canvas, String> {
    let mut rows = Vec::new();
    for (caption, names) in ROWS {
        let maps: Vec<&inspect::Map> = names.iter().filter_map(|n| ins.map(n, view)).collect();
        if maps.is_empty() {
            continue;
        }
        let pictures: Vec<Map> = maps
            .iter()
            .map(|m| Map { title: &m.title, width: m.view.width(), height: m.view.height(), values: &m.values })
            .collect();
        let scale = Scale::auto(&maps.iter().map(|m| m.values.as_slice()).collect::<Vec<_>>());
        let panel = if view == "disk" { 220 } else { 300 };
        rows.push(figure::figure(&pictures, &scale, caption, "density per sr", panel)?);
    }
    figure::stack(&rows, 12)
}

/// A crosshair at pixel `(x, y)` of `area`, visible on any background: four arms from 4 to 12
/// pixels off the centre, each a one-pixel line in `colour` inside a white band 3 pixels wide
/// inside a black band 5 pixels wide (so one of the two always contrasts), with the centre left
/// free so the marked pixel stays visible.
fn marker(area: &figure::Area, (x, y): (i32, i32), colour: [u8; 3]) -> Result<(), String> {
    let (inner, outer) = (4, 12);
    for (half, c) in [(2, [0, 0, 0]), (1, [255, 255, 255]), (0, colour)] {
        // Each layer runs `half` pixels past the arm's ends, as wide across it; the backend
        // fills [x0, x1) × [y0, y1).
        let (a, b) = (inner - half, outer + half + 1);
        let arms = [
            [(x + a, y - half), (x + b, y + half + 1)],
            [(x - b + 1, y - half), (x - a + 1, y + half + 1)],
            [(x - half, y + a), (x + half + 1, y + b)],
            [(x - half, y - b + 1), (x + half + 1, y - a + 1)],
        ];
        for arm in arms {
            area.draw(&Rectangle::new(arm, figure::rgb(c).filled())).map_err(figure::draw_error)?;
        }
    }
    Ok(())
}

/// The spatial cache over a path-traced preview: pixels whose surface finds no record are
/// darkened, visible records are circles of their validity radius, the inspected record is
/// highlighted and the pixel marked. Where the records are cells of a subdivision (`ppg`'s
/// S-tree leaves), each gets its own tint instead of a circle.
fn cache_figure(field: &LearntField, ins: &Inspection, view: &CacheView, preview: &Image) -> Result<Canvas, String> {
    let exposure = 1.0;
    let cells = field.record_kind() == RecordKind::Cell;
    let rgb: Vec<[f32; 3]> = preview.data.iter().map(|p| [p.x, p.y, p.z]).collect();
    let mut c = Canvas::from_linear_rgb(view.width, view.height, &rgb, exposure);
    for (i, &id) in view.lookup.iter().enumerate() {
        let px = &mut c.rgb[i * 3..i * 3 + 3];
        if id == u32::MAX {
            for v in px.iter_mut() {
                *v = (*v as f32 * 0.35) as u8;
            }
        } else if Some(id) == ins.record_index || cells {
            // Where the inspected record (leaf) answers lookups: cyan; other cells: a tint each.
            let h = render::sampler::mix64(id as u64 + 1);
            let tint = if Some(id) == ins.record_index {
                [40.0, 230.0, 255.0]
            } else {
                [(h & 0xff) as f32, ((h >> 8) & 0xff) as f32, ((h >> 16) & 0xff) as f32]
            };
            for (v, t) in px.iter_mut().zip(tint) {
                *v = (*v as f32 * 0.55 + t * 0.45) as u8;
            }
        }
    }
    // Draw the overlay at the scale it is looked at: small images are enlarged first.
    let zoom = (768 / view.width.max(view.height)).max(1);
    let mut big = c.upscale(zoom);
    {
        let area = big.area();
        let z = zoom as f32;
        // The pixel that holds a continuous position.
        let at = |x: f32, y: f32| ((x * z).floor() as i32, (y * z).floor() as i32);
        let draw = |e: &Circle<(i32, i32), f32>| area.draw(e).map_err(figure::draw_error);
        let yellow = figure::rgb([255, 210, 60]);
        for r in view.records.iter().filter(|r| Some(r.index) != ins.record_index) {
            draw(&Circle::new(at(r.x, r.y), r.radius * z, yellow.mix(0.25).stroke_width(1)))?;
            draw(&Circle::new(at(r.x, r.y), 1.5, yellow.mix(0.8).filled()))?;
        }
        for r in view.records.iter().filter(|r| Some(r.index) == ins.record_index) {
            draw(&Circle::new(at(r.x, r.y), r.radius * z + 1.0, figure::rgb([40, 230, 255]).stroke_width(3)))?;
        }
        let (px, py) = ins.vertex.pixel;
        marker(&area, at(px as f32 + 0.5, py as f32 + 0.5), [255, 60, 60])?;
        area.present().map_err(figure::draw_error)?;
    }
    let lines: &[&str] = if cells {
        &["tint: S-tree leaf; cyan: the leaf used here", "dark: no surface", "cross: the inspected pixel"]
    } else {
        &[
            "yellow: records, validity radius",
            "cyan: the record used here, and where it is used",
            "dark: no valid record",
        ]
    };
    let line_height = figure::LINE + 6;
    let mut out = Canvas::new(big.width, big.height + lines.len() as u32 * line_height + 12, figure::BACKGROUND);
    out.blit(&big, 0, 0)?;
    for (i, line) in lines.iter().enumerate() {
        out.text(8, (big.height + 8 + i as u32 * line_height) as i32, line, figure::INK)?;
    }
    Ok(out)
}

/// Every picture and raw map; returns the written file names.
fn write_outputs(
    dir: &Path,
    field: &LearntField,
    ins: &Inspection,
    view: &CacheView,
    preview: &Image,
) -> render::Result<Vec<String>> {
    let png = |c: Result<Canvas, String>, name: &str| -> render::Result<String> {
        c.and_then(|c| c.write_png(&dir.join(name))).map_err(Error::msg)?;
        Ok(name.to_string())
    };
    let mut files = vec![
        png(view_figure(ins, "disk"), "disk.png")?,
        png(view_figure(ins, "latlong"), "latlong.png")?,
        png(cache_figure(field, ins, view, preview), "cache.png")?,
    ];
    // The raw maps as single-channel-grey OpenEXR (NaN outside the domain becomes 0).
    let maps_dir = dir.join("maps");
    std::fs::create_dir_all(&maps_dir)
        .map_err(|e| Error::in_file(&maps_dir, format!("cannot create the folder: {e}")))?;
    for m in &ins.maps {
        let mut img = Image::new(m.view.width(), m.view.height());
        for (p, &v) in img.data.iter_mut().zip(&m.values) {
            let v = if v.is_finite() { v } else { 0.0 };
            *p = Vec3::splat(v);
        }
        let name = format!("maps/{}-{}.exr", m.view.name(), m.name);
        img.write_exr(&dir.join(&name))?;
        files.push(name);
    }
    Ok(files)
}

fn summary_json(a: &InspectArgs, name: &str, ins: &Inspection, files: &[String]) -> serde_json::Value {
    let v = &ins.vertex;
    let num = |x: f64| if x.is_finite() { serde_json::json!(x) } else { serde_json::Value::Null };
    serde_json::json!({
        "scene": a.scene.display().to_string(),
        "integrator": name,
        "pixel": [v.pixel.0, v.pixel.1],
        "vertex": {
            "position": v.si.p.to_array(),
            "normal": v.normal().to_array(),
            "depth": v.depth,
            "material": v.bsdf,
        },
        "record": ins.record.map(|r| serde_json::json!({
            "index": ins.record_index,
            "position": r.position,
            "normal": r.normal,
            "radius": r.radius,
        })),
        "guide": ins.guide,
        "bsdf_fraction": ins.bsdf_fraction,
        "target": ins.target,
        "truth_spp": ins.truth_spp,
        "correlations": ins.correlations.iter().map(|c| serde_json::json!({
            "a": c.a, "b": c.b, "view": c.view.name(), "value": num(c.value),
        })).collect::<Vec<_>>(),
        "correlation_definition": "Pearson correlation over the view's pixels weighted by solid angle (disk: the hemisphere, equal-area pixels; latlong: the sphere); *_a vs *_b: the two halves of the brute force, its own noise ceiling",
        "notes": ins.notes,
        "files": files,
        "version": env!("CARGO_PKG_VERSION"),
    })
}

fn print_summary(ins: &Inspection, dir: &Path) {
    let v = &ins.vertex;
    let p = v.si.p;
    let n = v.normal();
    println!(
        "pixel {},{}: vertex at ({:.4}, {:.4}, {:.4}), normal ({:.3}, {:.3}, {:.3}), after {} delta bounce(s), material #{}",
        v.pixel.0, v.pixel.1, p.x, p.y, p.z, n.x, n.y, n.z, v.depth, v.bsdf
    );
    match &ins.record {
        Some(r) => println!(
            "record #{}: centre ({:.4}, {:.4}, {:.4}), radius {:.4}",
            ins.record_index.unwrap_or(0),
            r.position[0],
            r.position[1],
            r.position[2],
            r.radius
        ),
        None => println!("no record covers this point"),
    }
    println!("sampled by: {}", ins.guide);
    println!("learnt target: {}", ins.target);
    println!("correlation (solid-angle weighted Pearson)   disk   latlong");
    let mut seen = Vec::new();
    for c in &ins.correlations {
        if seen.contains(&(c.a, c.b)) {
            continue;
        }
        seen.push((c.a, c.b));
        let get = |view: &str| ins.correlation(c.a, c.b, view).map_or("-".to_string(), |x| format!("{x:.3}"));
        println!("  {:<40} {:>6} {:>8}", format!("{} vs {}", c.a, c.b), get("disk"), get("latlong"));
    }
    for note in &ins.notes {
        println!("note: {note}");
    }
    println!("wrote {}/{{disk,latlong,cache}}.png, inspect.json, maps/*.exr", dir.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marker_is_visible_on_any_background() {
        for bg in [[0, 0, 0], [255, 255, 255], crate::report::colormap::viridis(0.0), [255, 0, 0]] {
            for colour in [[255, 0, 255], [255, 255, 255], [0, 0, 0]] {
                let mut c = Canvas::new(40, 40, bg);
                marker(&c.area(), (20, 20), colour).expect("marker");
                let changed = c.rgb.chunks(3).filter(|p| *p != bg).count();
                // At least the white band differs from a black background: 4 arms of 3 x 11
                // pixels less their 9-pixel core = 96 (the black band from a white one: more).
                assert!(changed >= 96, "{colour:?} on {bg:?}: {changed} pixels");
                // Some of it contrasts strongly: a grey level at least 128 off the background's.
                let grey = |p: &[u8]| (p[0] as i32 * 299 + p[1] as i32 * 587 + p[2] as i32 * 114) / 1000;
                let contrast = c.rgb.chunks(3).map(|p| (grey(p) - grey(&bg)).abs()).max().unwrap_or(0);
                assert!(contrast >= 128, "{colour:?} on {bg:?}: contrast {contrast}");
                // Nothing beyond 14 pixels of the centre changes, and the four arms are alike.
                for (i, p) in c.rgb.chunks(3).enumerate() {
                    let (px, py) = ((i % 40) as i64 - 20, (i / 40) as i64 - 20);
                    assert!(p == bg || px.abs().max(py.abs()) <= 14, "({px}, {py})");
                    if px.abs() < 20 && py.abs() < 20 {
                        let turned = c.pixel((20 - py) as u32, (20 + px) as u32).expect("inside");
                        assert_eq!(p, turned, "({px}, {py}) against its quarter turn");
                    }
                }
                // The marked pixel itself is left as it was.
                assert_eq!(c.pixel(20, 20), Some(bg));
            }
        }
    }
}
