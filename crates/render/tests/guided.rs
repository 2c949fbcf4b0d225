//! Robustness of the guided integrators `vorba` and `product` on scenes that stress training and
//! guided sampling: light from an environment only, an emitter the camera cannot see, black
//! materials, vertices training never reached, and no emitters at all.
//!
//! Every render must succeed with no non-finite sample and finite pixels. Where the expected
//! image is known independently it is checked: exactly (black scenes, no emitters, direct
//! visibility), analytically (a diffuse sphere in a white furnace reflects ρ), or against `path`
//! at the same spp, the image means per channel agreeing within [`Z_MAX`] standard errors
//! estimated from both renders' variance images.

use std::path::Path;

use render::film::Image;
use render::integrator::{self, Integrator, Options, RenderOutput, RenderSettings};
use render::scene::Scene;

mod common;
use common::mean_se;

/// The two guided integrators.
const GUIDED: [&str; 2] = ["vorba", "product"];

/// Largest accepted |z| of a difference of image means. A handful of such tests run (each with
/// fixed seeds); at 4 σ a correct renderer fails one with probability 6e-5.
const Z_MAX: f64 = 4.0;

/// Cheap training: the tests are about robustness, not about cache quality.
const TRAINING: &[(&str, &str)] = &[("passes", "3"), ("photons", "5000"), ("importons", "5000")];

fn scene(xml: &str) -> Scene {
    Scene::load_from_str(xml, Path::new(env!("CARGO_MANIFEST_DIR")), &[]).unwrap_or_else(|e| panic!("{e}"))
}

fn opts(pairs: &[(&str, &str)]) -> Options {
    pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

/// Render `scene` with `integrator` and `options` and check the output is sane. The options are
/// the depth limits of the scene's `<integrator>` (which only `path` would read by itself), then
/// [`TRAINING`] for the guided integrators, then `options`, later ones overriding earlier ones.
fn render(scene: &Scene, integrator: &str, options: &[(&str, &str)], spp: u32, seed: u64) -> RenderOutput {
    let props = &scene.integrator.props;
    let mut o: Options = ["max_depth", "rr_depth"]
        .iter()
        .filter(|k| props.has(k))
        .map(|k| (k.to_string(), props.int(k, 0).unwrap().to_string()))
        .collect();
    if integrator != "path" {
        o.extend(opts(TRAINING));
    }
    o.extend(opts(options));
    let integrator_obj =
        Integrator::new(integrator, Some(&scene.integrator.props), &o).unwrap_or_else(|e| panic!("{e}"));
    let settings = RenderSettings { spp, seed, ..Default::default() };
    let out = integrator::render(scene, &integrator_obj, &settings, &|_| {})
        .unwrap_or_else(|e| panic!("{integrator} {options:?}: {e}"));
    let label = format!("{integrator} {options:?}");
    assert_eq!(out.nonfinite_samples, 0, "{label}: non-finite samples");
    assert_eq!(out.spp, spp);
    assert!(
        out.image.data.iter().all(|p| p.to_array().iter().all(|v| v.is_finite() && *v >= 0.0)),
        "{label}: bad pixel"
    );
    assert!(out.variance.data.iter().all(|p| p.to_array().iter().all(|v| v.is_finite())), "{label}: bad variance");
    if integrator != "path" {
        let passes: u32 = o.iter().rev().find(|(k, _)| k == "passes").map(|(_, v)| v.parse().unwrap()).unwrap();
        assert_eq!(out.training_passes, passes, "{label}");
    }
    out
}

/// The two renders estimate the same image mean: |z| ≤ [`Z_MAX`] per channel.
fn assert_same_mean(label: &str, a: &RenderOutput, b: &RenderOutput) {
    let (ma, mb) = (mean_se(a), mean_se(b));
    for c in 0..3 {
        let ((x, sx), (y, sy)) = (ma[c], mb[c]);
        let se = (sx * sx + sy * sy).sqrt();
        let z = if se > 0.0 {
            (x - y) / se
        } else if x == y {
            0.0
        } else {
            f64::INFINITY
        };
        eprintln!("{label} channel {c}: {x:.5} ± {sx:.5} vs path {y:.5} ± {sy:.5}, z {z:+.2}");
        assert!(z.abs() <= Z_MAX, "{label}: channel {c} mean {x} vs path {y} is {z:.2} standard errors off");
    }
}

fn assert_black(label: &str, image: &Image) {
    let bad = image.data.iter().filter(|p| p.to_array() != [0.0; 3]).count();
    assert_eq!(bad, 0, "{label}: {bad} pixels are not black");
}

/// A camera looking at the origin from `origin`, `res`×`res` pixels.
fn sensor(origin: &str, fov: f32, res: u32) -> String {
    format!(
        r#"<sensor type="perspective">
        <float name="fov" value="{fov}"/>
        <transform name="to_world"><lookat origin="{origin}" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="{res}"/><integer name="height" value="{res}"/><rfilter type="box"/></film>
    </sensor>"#
    )
}

/// White furnace: a diffuse sphere of reflectance ρ under a constant environment of radiance 1,
/// seen from so close that it fills the frame. The sphere is convex, so every reflected ray
/// escapes: the radiance of every pixel is exactly ρ (per channel).
#[test]
fn furnace_sphere_reflects_its_albedo() {
    let rho = [0.8, 0.6, 0.4];
    // From distance 3 the sphere subtends a half-angle of asin(1/3) = 19.5°; the frame's corners
    // are atan(√2·tan 10°) = 14° off axis.
    let xml = format!(
        r#"<scene version="3.0.0">
    {}
    <shape type="sphere"><float name="radius" value="1"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="{}, {}, {}"/></bsdf></shape>
    <emitter type="constant"><rgb name="radiance" value="1, 1, 1"/></emitter>
</scene>"#,
        sensor("0, 0, 3", 20.0, 32),
        rho[0],
        rho[1],
        rho[2]
    );
    let s = scene(&xml);
    let path = render(&s, "path", &[], 16, 1);
    for g in GUIDED {
        // The sphere sees the sky directly only: the field learns something only if it learns
        // direct light too (photons deposit at their first hit).
        let out = render(&s, g, &[("guide_direct", "true")], 16, 2);
        assert!(out.cache_records > 0, "{g}: training created no records");
        assert_same_mean(&format!("furnace [{g}]"), &out, &path);
        for (c, (m, se)) in mean_se(&out).into_iter().enumerate() {
            let z = (m - rho[c]) / se.max(1e-12);
            assert!(z.abs() <= Z_MAX, "furnace [{g}]: channel {c} mean {m} vs albedo {} is {z:.2} SE off", rho[c]);
        }
    }
}

/// Environment light only, with glossy materials (the `product` guide uses its lobe tables):
/// a rough gold sphere and a rough-plastic block on a diffuse floor under a constant sky.
#[test]
fn environment_only_glossy_scene_matches_path() {
    let xml = format!(
        r#"<scene version="3.0.0">
    {}
    <shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/><translate y="-1"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf></shape>
    <shape type="sphere"><float name="radius" value="0.8"/><point name="center" x="-0.5" y="-0.2" z="0"/>
        <bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.15"/>
            <rgb name="eta" value="0.143036, 0.375307, 1.44205"/><rgb name="k" value="3.983, 2.38556, 1.60336"/></bsdf></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.4"/><translate x="0.9" y="-0.6" z="0.3"/></transform>
        <bsdf type="roughplastic"><float name="alpha" value="0.1"/><rgb name="diffuse_reflectance" value="0.2, 0.3, 0.6"/></bsdf></shape>
    <emitter type="constant"><rgb name="radiance" value="1.5, 1.2, 1"/></emitter>
</scene>"#,
        sensor("0, 1, 4", 50.0, 40)
    );
    let s = scene(&xml);
    let path = render(&s, "path", &[], 16, 1);
    for g in GUIDED {
        let out = render(&s, g, &[], 16, 2);
        assert_same_mean(&format!("environment [{g}]"), &out, &path);
    }
}

/// A closed glossy box whose only emitter faces the ceiling from behind a larger occluder: the
/// camera never sees it (with `max_depth` 1 the image is black), light arrives only by
/// reflection.
fn hidden_emitter_scene(res: u32) -> String {
    format!(
        r#"<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="38"/>
        <transform name="to_world"><lookat origin="0, 1, 3.9" target="0, 1, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="{res}"/><integer name="height" value="{res}"/><rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.73, 0.71, 0.68"/></bsdf>
    <bsdf type="roughplastic" id="red"><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/>
        <rgb name="diffuse_reflectance" value="0.63, 0.065, 0.05"/></bsdf>
    <bsdf type="roughconductor" id="metal"><string name="distribution" value="ggx"/><float name="alpha" value="0.1"/></bsdf>
    <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="90"/><translate y="2"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><translate y="1" z="-1"/></transform><ref id="metal"/></shape>
    <shape type="rectangle"><transform name="to_world"><rotate y="1" angle="90"/><translate x="-1" y="1"/></transform><ref id="red"/></shape>
    <shape type="rectangle"><transform name="to_world"><rotate y="1" angle="-90"/><translate x="1" y="1"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><rotate y="1" angle="180"/><translate y="1" z="4"/></transform><ref id="white"/></shape>
    <!-- the light faces up (+y), 0.1 below the ceiling; the occluder below it faces down -->
    <shape type="rectangle"><transform name="to_world"><scale value="0.6"/><rotate x="1" angle="-90"/><translate y="1.9"/></transform>
        <ref id="white"/><emitter type="area"><rgb name="radiance" value="8, 7, 5"/></emitter></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="1.85"/></transform>
        <ref id="white"/></shape>
</scene>"#
    )
}

#[test]
fn hidden_emitter_matches_path() {
    let s = scene(&hidden_emitter_scene(64));
    let path = render(&s, "path", &[], 32, 1);
    assert!(path.image.mean().iter().all(|&m| m > 0.01), "the box must be lit indirectly: {:?}", path.image.mean());
    for g in GUIDED {
        // The emitter is invisible to the camera: emission seen directly is zero everywhere.
        let direct = render(&s, g, &[("max_depth", "1")], 2, 3);
        assert_black(&format!("hidden emitter, max_depth 1 [{g}]"), &direct.image);
        let out = render(&s, g, &[], 32, 2);
        assert!(out.cache_records > 0, "{g}: training created no records");
        assert_same_mean(&format!("hidden emitter [{g}]"), &out, &path);
    }
}

/// Black materials of every kind (diffuse reflectance 0, a smooth and a rough conductor and a
/// rough plastic with zero reflectance) under a white sky: hiding the directly visible sky
/// leaves an exactly black image; showing it gives the direct-visibility image of `path` with
/// `max_depth` 1 (same pixel sample positions, so equal to float rounding).
#[test]
fn black_materials_reflect_nothing() {
    let xml = format!(
        r#"<scene version="3.0.0">
    {}
    <shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/><translate y="-1"/></transform>
        <bsdf type="conductor"><rgb name="specular_reflectance" value="0, 0, 0"/></bsdf></shape>
    <shape type="sphere"><float name="radius" value="0.5"/><point name="center" x="-1.1" y="-0.5" z="0"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0, 0, 0"/></bsdf></shape>
    <shape type="sphere"><float name="radius" value="0.5"/><point name="center" x="0" y="-0.5" z="0"/>
        <bsdf type="roughconductor"><float name="alpha" value="0.2"/><rgb name="specular_reflectance" value="0, 0, 0"/></bsdf></shape>
    <shape type="sphere"><float name="radius" value="0.5"/><point name="center" x="1.1" y="-0.5" z="0"/>
        <bsdf type="roughplastic"><float name="alpha" value="0.2"/><rgb name="diffuse_reflectance" value="0, 0, 0"/>
            <rgb name="specular_reflectance" value="0, 0, 0"/></bsdf></shape>
    <emitter type="constant"><rgb name="radiance" value="1, 1, 1"/></emitter>
</scene>"#,
        sensor("0, 1, 4", 50.0, 32)
    );
    let s = scene(&xml);
    let direct = render(&s, "path", &[("max_depth", "1")], 8, 5);
    let visible = direct.image.data.iter().filter(|p| p.to_array() != [0.0; 3]).count();
    assert!(visible > 0 && visible < direct.image.data.len(), "the sky must be partly visible");
    for g in GUIDED {
        let hidden = render(&s, g, &[("hide_emitters", "true")], 8, 5);
        assert_black(&format!("black materials, hidden sky [{g}]"), &hidden.image);
        let out = render(&s, g, &[], 8, 5);
        let worst = out
            .image
            .data
            .iter()
            .zip(&direct.image.data)
            .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-6, "black materials [{g}]: differs from direct visibility by {worst}");
    }
}

/// A scene without emitters renders black (training has nothing to emit photons from).
#[test]
fn no_emitters_render_black() {
    let xml = hidden_emitter_scene(24)
        .replace(r#"<emitter type="area"><rgb name="radiance" value="8, 7, 5"/></emitter>"#, "");
    let s = scene(&xml);
    assert!(s.emitters.is_empty());
    for g in GUIDED {
        let out = render(&s, g, &[], 4, 1);
        assert_black(&format!("no emitters [{g}]"), &out.image);
        assert_black(&format!("no emitters, variance [{g}]"), &out.variance);
    }
}

/// Vertices training never reached: no passes (no records at all), no photons (records without
/// radiance data), no importons (no importance guide for the photons) and so few importons
/// that most vertices have no record. The image must keep its expectation.
#[test]
fn untrained_vertices_keep_the_expectation() {
    let s = scene(&hidden_emitter_scene(64));
    let path = render(&s, "path", &[], 32, 1);
    let cases: [&[(&str, &str)]; 5] = [
        &[("passes", "0")],
        &[("photons", "0")],
        &[("importons", "0")],
        &[("photons", "30")],
        &[("importons", "20"), ("photons", "2000")],
    ];
    for g in GUIDED {
        for case in cases {
            let out = render(&s, g, case, 32, 2);
            eprintln!("untrained {case:?} [{g}]: {} records", out.cache_records);
            if case == [("passes", "0")] {
                assert_eq!(out.cache_records, 0, "{g}: no passes must leave the cache empty");
            }
            assert_same_mean(&format!("untrained {case:?} [{g}]"), &out, &path);
        }
    }
}

/// The same with the shipped glossy box (a visible ceiling light, gold sphere, glossy walls).
#[test]
fn glossy_box_untrained_and_trained_match_path() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/glossy-box/scene.xml");
    let s = Scene::load(&file, &[("res".into(), "64".into())]).unwrap_or_else(|e| panic!("{e}"));
    let path = render(&s, "path", &[], 32, 1);
    for g in GUIDED {
        for case in [&[("passes", "0")][..], &[][..]] {
            let out = render(&s, g, case, 32, 2);
            assert_same_mean(&format!("glossy box {case:?} [{g}]"), &out, &path);
        }
    }
}

/// `guide_depth`: vertices after that many scattering events sample the BSDF alone. The guide
/// then shapes only the first bounces, and the image keeps its expectation, for every guided
/// integrator: 0 (no vertex guided), 1 (where the camera rays hit) and 2, on the hidden-emitter
/// box, whose light arrives only by reflection, against `path`.
#[test]
fn a_guide_depth_keeps_the_expectation() {
    let s = scene(&hidden_emitter_scene(48));
    let path = render(&s, "path", &[], 32, 1);
    for depth in ["0", "1", "2"] {
        for g in GUIDED {
            let out = render(&s, g, &[("guide_depth", depth)], 32, 2);
            assert!(out.cache_records > 0, "{g}, guide_depth {depth}: training created no records");
            assert_same_mean(&format!("hidden emitter, guide_depth {depth} [{g}]"), &out, &path);
        }
        // `guided` learns from its camera paths (its own training, not the photon passes above).
        let o = opts(&[("guide_depth", depth), ("rrs", "throughput")]);
        let integrator = Integrator::new("guided", Some(&s.integrator.props), &o).unwrap_or_else(|e| panic!("{e}"));
        let settings = RenderSettings { spp: 32, seed: 2, ..Default::default() };
        let out = integrator::render(&s, &integrator, &settings, &|_| {}).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(out.nonfinite_samples, 0);
        assert!(out.cache_records > 0, "guided, guide_depth {depth}: training created no records");
        assert_same_mean(&format!("hidden emitter, guide_depth {depth} [guided]"), &out, &path);
    }
}
