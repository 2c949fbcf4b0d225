//! `guided`'s fallback to unguided sampling (`--opt fallback=true`), which decides by timing
//! guided and unguided samples during the render. It runs in a test binary of its own, so that
//! no other test competes for the cores while it measures (in the library's tests, run in
//! parallel with the rest, the timings once made it keep guiding).

use render::film::Image;
use render::integrator::guided::online;
use render::integrator::{Integrator, RenderSettings};
use render::scene::Scene;

mod common;
use common::mean_se;

/// With a time budget on veach-mis, where guiding's per-sample gain is about 1 and a guided
/// sample costs about twice an unguided one, `guided` falls back to unguided sampling after
/// comparing its final guide with the unguided probe; the combination of guided and unguided
/// iterations keeps the image's expectation: its mean agrees with Mitsuba's reference within
/// 4 standard errors (ours from the variance image, the reference's from its halves).
#[test]
fn a_render_that_falls_back_keeps_its_expectation() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/veach-mis");
    let scene = Scene::load(&dir.join("scene.xml"), &[]).unwrap_or_else(|e| panic!("{e}"));
    let props = &scene.integrator.props;
    let opts: render::integrator::Options = ["max_depth", "rr_depth"]
        .iter()
        .filter(|k| props.has(k))
        .map(|k| (k.to_string(), props.int(k, 0).unwrap().to_string()))
        .collect();
    let mut opts = opts;
    opts.push(("fallback".into(), "true".into()));
    // The guided fallback alone (with its time budget `rrs=auto` would split as well).
    opts.push(("rrs".into(), "throughput".into()));
    let integrator = Integrator::new("guided", Some(props), &opts).unwrap();
    let settings = integrator.guided().unwrap();
    let rs = RenderSettings { time_budget: Some(6.0), seed: 11, ..Default::default() };
    let (out, learnt) = online::render(&scene, settings, &rs, &|_| (), None).unwrap();
    let phases: Vec<bool> = learnt.iterations.iter().map(|it| it.guided).collect();
    assert!(
        phases.len() >= 3 && !phases[phases.len() - 1] && phases.contains(&true),
        "guided iterations then an unguided rest expected: {:?}",
        learnt.iterations
    );
    let read = |f: &str| Image::read_exr(&dir.join(f)).unwrap();
    let (reference, a, b) = (read("reference.exr"), read("reference-a.exr"), read("reference-b.exr"));
    let n = out.image.data.len() as f64;
    let ref_mean = reference.mean();
    for (c, (mean, se)) in mean_se(&out).into_iter().enumerate() {
        let var_ref: f64 =
            a.data.iter().zip(&b.data).map(|(x, y)| ((x[c] - y[c]) as f64).powi(2) / 4.0).sum::<f64>() / (n * n);
        let z = (mean - ref_mean[c]) / (se * se + var_ref).sqrt();
        assert!(z.abs() < 4.0, "channel {c}: mean {mean} vs reference {} ({z:.2} standard errors)", ref_mean[c]);
    }
}
