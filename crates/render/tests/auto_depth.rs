//! `guided`'s `guide_depth=auto`, which chooses how deep to guide from a per-depth measure of
//! the training paths and the render's own timing of guided and unguided samples. It runs in a
//! test binary of its own, so that no other test competes for the cores while it measures.

use render::film::Image;
use render::integrator::guided::online::{self, IterationSummary};
use render::integrator::guided::GuideDepth;
use render::integrator::{Integrator, RenderOutput, RenderSettings};
use render::scene::Scene;

mod common;
use common::mean_se;

/// `guided` with `guide_depth=auto` for `seconds` on shared scene `name` (throughput roulette,
/// so that the depth choice alone differs from the default render), and the scene's directory.
fn render_auto(name: &str, seconds: f64) -> (RenderOutput, Vec<IterationSummary>, std::path::PathBuf) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes").join(name);
    let scene = Scene::load(&dir.join("scene.xml"), &[]).unwrap_or_else(|e| panic!("{e}"));
    let props = &scene.integrator.props;
    let mut opts: render::integrator::Options = ["max_depth", "rr_depth"]
        .iter()
        .filter(|k| props.has(k))
        .map(|k| (k.to_string(), props.int(k, 0).unwrap().to_string()))
        .collect();
    opts.push(("guide_depth".into(), "auto".into()));
    opts.push(("rrs".into(), "throughput".into()));
    let integrator = Integrator::new("guided", Some(props), &opts).unwrap();
    let settings = integrator.guided().unwrap();
    let rs = RenderSettings { time_budget: Some(seconds), seed: 5, ..Default::default() };
    let (out, learnt) = online::render(&scene, settings, &rs, &|_| (), None).unwrap();
    (out, learnt.iterations, dir)
}

/// The image's mean agrees with Mitsuba's reference within 4 standard errors (ours from the
/// variance image, the reference's from its halves).
fn assert_reference_mean(out: &RenderOutput, dir: &std::path::Path) {
    let read = |f: &str| Image::read_exr(&dir.join(f)).unwrap();
    let (reference, a, b) = (read("reference.exr"), read("reference-a.exr"), read("reference-b.exr"));
    let n = out.image.data.len() as f64;
    let ref_mean = reference.mean();
    for (c, (mean, se)) in mean_se(out).into_iter().enumerate() {
        let var_ref: f64 =
            a.data.iter().zip(&b.data).map(|(x, y)| ((x[c] - y[c]) as f64).powi(2) / 4.0).sum::<f64>() / (n * n);
        let z = (mean - ref_mean[c]) / (se * se + var_ref).sqrt();
        assert!(z.abs() < 4.0, "channel {c}: mean {mean} vs reference {} ({z:.2} standard errors)", ref_mean[c]);
    }
}

/// On veach-mis guiding gains a few per cent per sample (the light is found by next-event
/// estimation and the glossy plates sample their lobes well) and a guided vertex costs a
/// sixth or more of an unguided sample: `auto` stops guiding after the probe, and the image
/// that combines guided and unguided iterations keeps its expectation. On cbox-glossy guiding
/// gains 2–3× per sample: it goes on guiding at least the first bounce.
#[test]
fn auto_depth_guides_where_it_pays_and_keeps_the_expectation() {
    let (out, iterations, dir) = render_auto("veach-mis", 12.0);
    let last = iterations.last().unwrap();
    assert!(
        iterations.iter().any(|it| it.guided) && last.depth == GuideDepth::Below(0),
        "guided iterations, then an unguided rest expected: {iterations:?}"
    );
    assert_reference_mean(&out, &dir);

    let (out, iterations, dir) = render_auto("cbox-glossy", 12.0);
    let last = iterations.last().unwrap();
    assert!(last.guided && last.depth != GuideDepth::Below(0), "the last iteration should guide: {iterations:?}");
    assert_reference_mean(&out, &dir);
}
