//! The inspector against the brute-force truth on a simple scene: a floor lit by one small area
//! light off to the side, with a red wall that adds indirect light.

use std::path::Path;

use super::*;
use crate::integrator::{Integrator, RenderSettings};

/// The scene; `$floor` is the floor's BSDF element.
fn scene(floor: &str) -> Scene {
    let xml = r#"<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="6"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, -3, 3" target="0, 0, 0" up="0, 0, 1"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/></film>
  </sensor>
  <shape type="rectangle">
    <transform name="to_world"><scale value="4"/></transform>
    FLOOR
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="2"/><rotate y="1" angle="90"/><translate x="-2" z="2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.1, 0.1"/></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.4"/><rotate x="1" angle="180"/><translate x="0.3" y="1.6" z="2"/></transform>
    <emitter type="area"><rgb name="radiance" value="40"/></emitter>
  </shape>
</scene>"#
        .replace("FLOOR", floor);
    Scene::load_from_str(&xml, Path::new("."), &[]).expect("test scene")
}

const DIFFUSE: &str = r#"<bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>"#;
const GLOSSY: &str =
    r#"<bsdf type="roughconductor"><string name="material" value="Al"/><float name="alpha" value="0.15"/></bsdf>"#;

fn trained(scene: &Scene, integrator: &str, options: &[(&str, &str)]) -> LearntField {
    let options: Vec<(String, String)> = options.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    let integrator = Integrator::new(integrator, Some(&scene.integrator.props), &options).expect("integrator");
    let settings = RenderSettings { spp: 64, ..RenderSettings::default() };
    LearntField::train(scene, &integrator, &settings, &|_| ()).expect("training")
}

/// The learnt map with every direction mirrored through the normal's axis, (x, y, z) → (−x, −y, z):
/// the same shape in the wrong place, as a frame bug would give.
fn mirrored(view: View, values: &[f32]) -> Vec<f32> {
    (0..view.len())
        .map(|i| {
            let (x, y) = ((i as u32) % view.width(), (i as u32) / view.width());
            match view.direction(x, y, 0.5, 0.5) {
                Some(d) => view
                    .pixel_of(Vec3::new(-d.x, -d.y, d.z))
                    .map_or(0.0, |(mx, my)| values[(my * view.width() + mx) as usize]),
                None => f32::NAN,
            }
        })
        .collect()
}

fn print(ins: &Inspection) {
    for c in &ins.correlations {
        eprintln!("{:>6} {:>18} vs {:<18} {:.3}", c.view.name(), c.a, c.b, c.value);
    }
}

/// Checks `learnt` against the truth `truth` on the disk, with [`BOUND`] justified by the failures
/// it must reject: the truth's own halves must agree far better than the bound (the truth is
/// precise enough to judge by), and two broken guides must fall below it — the cosine alone
/// (what BSDF sampling of a diffuse surface does when nothing is learnt) and the learnt map
/// mirrored about the normal (the right shape in the wrong place, as a frame bug gives).
fn assert_agrees(ins: &Inspection, learnt: &str, truth: &str) {
    print(ins);
    let disk = View::Disk { size: InspectSettings::default().disk_size };
    let learnt_map = &ins.map(learnt, "disk").unwrap().values;
    let truth_map = &ins.map(truth, "disk").unwrap().values;
    let r = ins.correlation(learnt, truth, "disk").unwrap();
    let noise = ins.correlation(&format!("{truth}_a"), &format!("{truth}_b"), "disk").unwrap();
    let cosine: Vec<f32> = (0..disk.len())
        .map(|i| {
            disk.direction((i as u32) % disk.width(), (i as u32) / disk.width(), 0.5, 0.5).map_or(f32::NAN, |d| d.z)
        })
        .collect();
    let r_cos = correlation(disk, &cosine, truth_map);
    let r_mirror = correlation(disk, &mirrored(disk, learnt_map), truth_map);
    eprintln!("{learnt} vs {truth}: {r:.3}; truth halves {noise:.3}, cosine {r_cos:.3}, mirrored {r_mirror:.3}");
    assert!(noise > 0.95, "the truth is too noisy to judge against: {noise}");
    assert!(r > BOUND, "{learnt} vs {truth}: {r} <= {BOUND}");
    assert!(
        r_cos < BOUND && r_mirror < BOUND,
        "the bound does not separate failures: cosine {r_cos}, mirrored {r_mirror}"
    );
}

#[test]
fn learnt_radiance_agrees_with_the_brute_force() {
    let scene = scene(DIFFUSE);
    let field = trained(
        &scene,
        "vorba",
        &[("guide_direct", "true"), ("passes", "6"), ("photons", "50000"), ("importons", "20000")],
    );
    let ins =
        inspect(&scene, &field, (16, 16), &InspectSettings { truth_spp: 64, ..InspectSettings::default() }, &|_| ())
            .unwrap();
    assert!(ins.record.is_some(), "the floor's centre has a record");
    assert_agrees(&ins, "learnt", "truth_radiance");
}

/// The learnt indirect light alone (the default, `guide_direct=false`): the red wall.
#[test]
fn learnt_indirect_radiance_agrees_with_the_brute_force() {
    let scene = scene(DIFFUSE);
    let field = trained(&scene, "vorba", &[("passes", "6"), ("photons", "50000"), ("importons", "20000")]);
    let ins =
        inspect(&scene, &field, (16, 16), &InspectSettings { truth_spp: 64, ..InspectSettings::default() }, &|_| ())
            .unwrap();
    assert!(ins.target.starts_with("indirect"), "{}", ins.target);
    assert_agrees(&ins, "learnt", "truth_radiance");
}

const BOUND: f64 = 0.7;

#[test]
fn product_agrees_with_the_brute_force_on_a_glossy_floor() {
    let scene = scene(GLOSSY);
    let field = trained(
        &scene,
        "product",
        &[("guide_direct", "true"), ("passes", "6"), ("photons", "50000"), ("importons", "20000")],
    );
    let ins =
        inspect(&scene, &field, (16, 16), &InspectSettings { truth_spp: 64, ..InspectSettings::default() }, &|_| ())
            .unwrap();
    print(&ins);
    let disk = View::Disk { size: 64 };
    let truth = &ins.map("truth_product", "disk").unwrap().values;
    let r = ins.correlation("product", "truth_product", "disk").unwrap();
    let noise = ins.correlation("truth_product_a", "truth_product_b", "disk").unwrap();
    // Either factor alone is what the product must improve on.
    let r_light = correlation(disk, &ins.map("learnt", "disk").unwrap().values, truth);
    let r_bsdf = correlation(disk, &ins.map("bsdf_mixture", "disk").unwrap().values, truth);
    let r_lobe = ins.correlation("bsdf_mixture", "bsdf", "disk").unwrap();
    eprintln!("product {r:.3}, truth halves {noise:.3}, radiance alone {r_light:.3}, BSDF mixture alone {r_bsdf:.3}, mixture vs exact BSDF {r_lobe:.3}");
    assert!(noise > 0.95, "the truth is too noisy to judge against: {noise}");
    assert!(r > BOUND, "product vs truth {r} <= {BOUND}");
    assert!(r > r_light && r > r_bsdf, "the product is no better than one factor: {r} vs {r_light}, {r_bsdf}");
}

#[test]
fn ppg_quadtree_agrees_with_the_brute_force() {
    let scene = scene(DIFFUSE);
    let integrator = Integrator::new("ppg", Some(&scene.integrator.props), &Vec::new()).unwrap();
    // 4 + 8 + 16 + 32 + … samples: the kept iteration samples the tree of 252.
    let settings = RenderSettings { spp: 508, ..RenderSettings::default() };
    let field = LearntField::train(&scene, &integrator, &settings, &|_| ()).unwrap();
    let ins =
        inspect(&scene, &field, (16, 16), &InspectSettings { truth_spp: 64, ..InspectSettings::default() }, &|_| ())
            .unwrap();
    assert_agrees(&ins, "learnt", "truth_radiance");
}

/// The MIS-weighted truth lies between the indirect light (a vertex that never samples the
/// light: weight 0) and all of it (a vertex whose density dwarfs NEE's: weight 1).
#[test]
fn mis_weighted_truth_spans_indirect_to_all_light() {
    use super::truth::{brute_force, Quantity};
    let scene = scene(DIFFUSE);
    let vertex = find_vertex(&scene, (16, 16), -1, 0).unwrap();
    let view = View::Disk { size: 16 };
    let path = PathSettings::default();
    let settings = InspectSettings { truth_spp: 16, ..InspectSettings::default() };
    let never = brute_force(&scene, &vertex, view, &settings, &path, &|_| 0.0, &|_| ());
    let always = brute_force(&scene, &vertex, view, &settings, &path, &|_| 1e12, &|_| ());
    let q = |t: &Truth, q: Quantity| t.mean[q as usize].clone();
    assert_eq!(q(&never, Quantity::MisRadiance), q(&never, Quantity::Indirect));
    let (all, mis) = (q(&always, Quantity::Radiance), q(&always, Quantity::MisRadiance));
    for (a, m) in all.iter().zip(&mis) {
        assert!((a - m).abs() <= 1e-6 * a.max(1.0), "{a} vs {m}");
    }
    // The light is seen directly from the floor: the two extremes differ.
    let direct: f64 = all.iter().zip(&q(&never, Quantity::MisRadiance)).map(|(a, i)| a - i).sum();
    assert!(direct > 0.0, "{direct}");
}

/// The same field, pixel and seed give bit-identical maps at any thread count.
#[test]
fn maps_do_not_depend_on_the_thread_count() {
    let scene = scene(GLOSSY);
    let field = trained(&scene, "product", &[("passes", "2"), ("photons", "20000"), ("importons", "10000")]);
    let settings = InspectSettings { truth_spp: 8, disk_size: 16, latlong: (32, 16), seed: 3 };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| inspect(&scene, &field, (16, 16), &settings, &|_| ()).unwrap())
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.maps.len(), two.maps.len());
    for (a, b) in one.maps.iter().zip(&two.maps) {
        let same = a.values.iter().zip(&b.values).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(a.name == b.name && same, "{} {} differs", a.view.name(), a.name);
    }
}
