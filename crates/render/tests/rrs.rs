//! Russian roulette and splitting driven by the cache (`rrs=adrrs|ears`): unbiased on a scene
//! with an analytic answer at extreme settings, the same expectation as throughput roulette on
//! a lit box, the same image at any thread count, and splitting that really splits.
//!
//! Expectations are compared by image means per channel, within [`Z_MAX`] standard errors
//! estimated from the renders' own variance images (each camera sample, however many branches
//! it split into, is one independent estimate).

use std::path::Path;

use render::integrator::{self, Integrator, Options, RenderOutput, RenderSettings};
use render::scene::Scene;

mod common;
use common::mean_se;

/// Largest accepted |z|: a few dozen comparisons with fixed seeds; at 4 σ a correct renderer
/// fails one with probability 6e-5.
const Z_MAX: f64 = 4.0;

fn scene(xml: &str) -> Scene {
    Scene::load_from_str(xml, Path::new(env!("CARGO_MANIFEST_DIR")), &[]).unwrap_or_else(|e| panic!("{e}"))
}

fn render(
    scene: &Scene,
    integrator: &str,
    options: &[(&str, &str)],
    spp: u32,
    seed: u64,
    threads: usize,
) -> RenderOutput {
    render_with(scene, integrator, options, &RenderSettings { spp, seed, ..Default::default() }, threads)
}

fn render_with(
    scene: &Scene,
    integrator: &str,
    options: &[(&str, &str)],
    settings: &RenderSettings,
    threads: usize,
) -> RenderOutput {
    let o: Options = options.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    let integrator_obj = Integrator::new(integrator, None, &o).unwrap_or_else(|e| panic!("{e}"));
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let out = pool
        .install(|| integrator::render(scene, &integrator_obj, settings, &|_| {}))
        .unwrap_or_else(|e| panic!("{integrator} {options:?}: {e}"));
    assert_eq!(out.nonfinite_samples, 0, "{integrator} {options:?}: non-finite samples");
    out
}

/// Assert that `out`'s mean matches `reference`'s (means and standard errors per channel)
/// within [`Z_MAX`] combined standard errors.
fn assert_mean_matches(label: &str, out: &RenderOutput, reference: &[(f64, f64)]) {
    for (c, ((x, sx), &(y, sy))) in mean_se(out).into_iter().zip(reference).enumerate() {
        let z = (x - y) / (sx * sx + sy * sy).sqrt().max(1e-12);
        assert!(z.abs() <= Z_MAX, "{label}: channel {c} mean {x} vs path's {y} is {z:.2} SE off");
    }
}

/// A closed white furnace: the camera inside a sphere whose inside is diffuse (reflectance ρ)
/// and emits Le. Every ray hits the sphere, so L = Le + ρ·L everywhere: L = Le / (1 − ρ), here
/// 0.4 / (1 − 0.6) = 1 per channel. Paths are long (ρ = 0.6 at every bounce) and every vertex is
/// alike, so the factors are tested at every depth.
const CLOSED_FURNACE: &str = r#"<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 0, 0" target="0, 0, 1" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/><rfilter type="box"/></film>
    </sensor>
    <shape type="sphere"><float name="radius" value="1"/><boolean name="flip_normals" value="true"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.6, 0.6"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="0.4, 0.4, 0.4"/></emitter>
    </shape>
</scene>"#;

/// The furnace's emitted radiance and reflectance (as written in [`CLOSED_FURNACE`]).
const FURNACE_LE: f64 = 0.4;
const FURNACE_RHO: f64 = 0.6;
const FURNACE_RADIANCE: f64 = FURNACE_LE / (1.0 - FURNACE_RHO);

#[test]
fn closed_furnace_is_unbiased_at_extreme_settings() {
    let s = scene(CLOSED_FURNACE);
    let plain = render(&s, "path", &[], 64, 1, 2);
    let settings: &[&[(&str, &str)]] = &[
        &[("rrs", "adrrs")],
        &[("rrs", "ears")],
        // Splitting as wide as allowed from the first vertex, roulette as harsh as allowed.
        &[
            ("rrs", "ears"),
            ("rrs_min", "0.001"),
            ("rrs_max", "1000"),
            ("rrs_depth", "1"),
            ("rrs_max_branches", "100000"),
        ],
        &[("rrs", "adrrs"), ("rrs_min", "0.001"), ("rrs_max", "1000"), ("rrs_depth", "1")],
        // Factors that can only roulette: at most 1 branch.
        &[("rrs", "ears"), ("rrs_max", "1")],
    ];
    for (k, opts) in settings.iter().enumerate() {
        let out = render(&s, "path", opts, 64, 10 + k as u64, 2);
        for (c, (m, se)) in mean_se(&out).into_iter().enumerate() {
            let z = (m - FURNACE_RADIANCE) / se.max(1e-12);
            assert!(z.abs() <= Z_MAX, "{opts:?}: channel {c} mean {m} vs {FURNACE_RADIANCE} is {z:.2} SE off");
        }
        let stats = out.splitting.expect("splitting statistics");
        eprintln!(
            "{opts:?}: mean {:.4}, paths/sample {:.2}, rays/sample {:.2} (path: {:.4})",
            out.image.mean()[0],
            stats.paths_per_sample,
            stats.rays_per_sample,
            plain.image.mean()[0]
        );
        if opts.iter().any(|(k, v)| *k == "rrs_max" && *v == "1") {
            assert_eq!(stats.paths_per_sample, 1.0, "{opts:?}: a factor ≤ 1 never splits");
        }
    }
    for (c, (m, se)) in mean_se(&plain).into_iter().enumerate() {
        let z = (m - FURNACE_RADIANCE) / se.max(1e-12);
        assert!(z.abs() <= Z_MAX, "path: channel {c} mean {m} is {z:.2} SE off");
    }
}

/// A box lit by a small area light through a gap, mostly indirectly: where splitting pays.
const LIT_BOX: &str = r#"<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="80"/>
        <transform name="to_world"><lookat origin="0, 0, 1.9" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="24"/><rfilter type="box"/></film>
    </sensor>
    <shape type="cube"><transform name="to_world"><scale value="2"/></transform><boolean name="flip_normals" value="true"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.6, 0.5"/></bsdf></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="1.2"/><rotate x="1" angle="90"/><translate y="1.5"/></transform>
        <bsdf type="roughconductor"><float name="alpha" value="0.2"/></bsdf></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="0.3"/><rotate x="1" angle="90"/><translate y="1.99"/></transform>
        <emitter type="area"><rgb name="radiance" value="40, 40, 40"/></emitter></shape>
</scene>"#;

#[test]
fn learnt_roulette_and_splitting_keep_the_expectation_of_throughput_roulette() {
    let s = scene(LIT_BOX);
    let plain = render(&s, "path", &[], 128, 1, 2);
    let pm = mean_se(&plain);
    let training: &[(&str, &str)] = &[("passes", "2"), ("photons", "10000"), ("importons", "10000")];
    let cases: Vec<(&str, Vec<(&str, &str)>)> = vec![
        ("path", vec![("rrs", "adrrs")]),
        ("path", vec![("rrs", "ears")]),
        ("product", [training, &[("rrs", "ears")]].concat()),
        ("vorba", [training, &[("rrs", "adrrs")]].concat()),
        ("guided", vec![("rrs", "ears")]),
        ("guided", vec![("rrs", "adrrs")]),
    ];
    let mut split = false;
    for (integrator, opts) in &cases {
        let out = render(&s, integrator, opts, 128, 5, 2);
        assert_mean_matches(&format!("{integrator} {opts:?}"), &out, &pm);
        let stats = out.splitting.expect("splitting statistics");
        eprintln!(
            "{integrator} {opts:?}: paths/sample {:.2}, rays/sample {:.2}",
            stats.paths_per_sample, stats.rays_per_sample
        );
        split |= stats.paths_per_sample > 1.05;
    }
    assert!(split, "no setting split any path: the test would not see splitting");
}

#[test]
fn the_choice_against_throughput_roulette_keeps_the_expectation() {
    // With a time budget the render probes throughput roulette once and goes on with the more
    // efficient side: both sides are unbiased, and the choice depends only on earlier passes.
    let s = scene(LIT_BOX);
    let plain = render(&s, "path", &[], 128, 1, 2);
    let pm = mean_se(&plain);
    for (integrator, opts) in [("path", vec![("rrs", "ears")]), ("path", vec![("rrs", "adrrs")])] {
        let settings = RenderSettings { time_budget: Some(3.0), seed: 7, ..Default::default() };
        let out = render_with(&s, integrator, &opts, &settings, 2);
        assert_mean_matches(&format!("{integrator} {opts:?}"), &out, &pm);
        let stats = out.splitting.expect("splitting statistics");
        eprintln!("{integrator} {opts:?}: {} spp, learnt share {:.3}", out.spp, stats.learnt_share);
        // The probe ran: some samples came from the plain loop.
        assert!(stats.learnt_share < 1.0 && stats.learnt_share > 0.0, "{opts:?}: {stats:?}");
    }
}

#[test]
fn auto_splits_with_a_time_budget_and_renders_as_throughput_roulette_without_one() {
    // `guided`'s default, `rrs=auto`: with a sample count the same image as throughput
    // roulette, bit for bit; with a time budget EARS with its choice, and the expectation kept.
    let s = scene(LIT_BOX);
    let auto = render(&s, "guided", &[], 8, 2, 2);
    let throughput = render(&s, "guided", &[("rrs", "throughput")], 8, 2, 2);
    assert!(auto.image.data == throughput.image.data && auto.splitting.is_none());
    let explicit = render(&s, "path", &[("rrs", "auto")], 8, 2, 2);
    assert!(explicit.image.data == render(&s, "path", &[], 8, 2, 2).image.data);
    let pm = mean_se(&render(&s, "path", &[], 128, 1, 2));
    let settings = RenderSettings { time_budget: Some(3.0), seed: 7, ..Default::default() };
    let timed = render_with(&s, "guided", &[], &settings, 2);
    assert_mean_matches("guided, rrs=auto, 3 s", &timed, &pm);
    let stats = timed.splitting.expect("EARS ran with a time budget");
    assert!(stats.learnt_share > 0.0, "{stats:?}");
}

#[test]
fn same_seed_gives_the_same_image_at_any_thread_count() {
    let s = scene(LIT_BOX);
    for (integrator, rrs) in [("path", "adrrs"), ("path", "ears"), ("guided", "ears")] {
        let one = render(&s, integrator, &[("rrs", rrs)], 16, 3, 1);
        let two = render(&s, integrator, &[("rrs", rrs)], 16, 3, 2);
        assert!(
            one.image.data == two.image.data && one.variance.data == two.variance.data,
            "{integrator} {rrs}: images differ"
        );
        assert_eq!(one.splitting, two.splitting, "{integrator} {rrs}");
    }
}

#[test]
fn throughput_leaves_the_render_as_it_was_and_bad_options_are_refused() {
    let s = scene(LIT_BOX);
    let default = render(&s, "path", &[], 8, 2, 2);
    let explicit = render(&s, "path", &[("rrs", "throughput")], 8, 2, 2);
    assert!(default.image.data == explicit.image.data);
    assert!(default.splitting.is_none());
    for (k, v) in [
        ("rrs", "magic"),
        ("rrs_min", "0"),
        ("rrs_max", "0.5"),
        ("rrs_depth", "0"),
        ("rrs_max_branches", "0"),
        ("rrs_fallback", "maybe"),
    ] {
        let o: Options = vec![(k.to_string(), v.to_string())];
        let err = Integrator::new("path", None, &o).unwrap_err().to_string();
        assert!(err.contains(k), "{k}={v}: {err}");
    }
    // ppg has no learnt roulette: the option is refused as unused.
    let err = Integrator::new("ppg", None, &vec![("rrs".to_string(), "ears".to_string())]).unwrap_err().to_string();
    assert!(err.contains("rrs"), "ppg: {err}");
    // Sample ranges rendered apart would each learn their own cache: refused.
    let integrator = Integrator::new("path", None, &vec![("rrs".to_string(), "ears".to_string())]).unwrap();
    let settings = RenderSettings { spp: 8, ..Default::default() };
    assert!(integrator::sample_passes(&s, &integrator, &settings).is_err());
}
