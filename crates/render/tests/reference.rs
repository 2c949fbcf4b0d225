//! The `path`, `vorba`, `product`, `guided` and `ppg` integrators against the Mitsuba 3.9.1 references in
//! `scenes/`.
//!
//! For every scene of the test set and every integrator:
//! - the per-channel image mean lies within 3 standard errors of the reference's (our error from
//!   the render's own per-pixel variance, the reference's from its two independent halves) and
//!   never more than 2 % off;
//! - a z-test on 8×8-pixel block means passes with Šidák-corrected α = 0.01;
//! - trimmed relMSE (largest 0.1 % of per-value errors dropped; relMSE = mean over pixels and
//!   channels of (I−R)²/(R²+0.01)) falls as 1/spp: relMSE(4N)/relMSE(N) ∈ [0.15, 0.40], so there
//!   is no bias floor.
//!
//! The guided integrators train once per scene (cheap training: [`GUIDED_TRAINING`]) during the
//! first render, which saves the cache; the later renders load it, so the convergence ratio is
//! measured with one frozen cache. The guide only changes sampling densities, so a poorly
//! trained cache must still give an unbiased image. `guided` learns from its own camera paths
//! during its first render (no photon passes) and saves what it learnt; `ppg` learns in every
//! render.
//!
//! Scenes and spp are chosen so the whole file runs in a few minutes on 2 cores.

use std::path::PathBuf;

use render::film::Image;
use render::integrator::guided::GuideKind;
use render::integrator::{self, Integrator, Options, RenderOutput, RenderSettings};
use render::metrics;
use render::scene::Scene;

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

fn load(name: &str) -> Scene {
    let path = scenes_dir().join(name).join("scene.xml");
    Scene::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"))
}

fn exr(name: &str, file: &str) -> Image {
    Image::read_exr(&scenes_dir().join(name).join(file)).unwrap_or_else(|e| panic!("{e}"))
}

/// Training options of the guided integrators in these tests: few passes and particles, so the
/// cache is coarse (which must not matter for the image's expectation) and training takes about
/// a second per scene.
const GUIDED_TRAINING: &[(&str, &str)] = &[("passes", "4"), ("photons", "20000"), ("importons", "20000")];

/// One integrator set up for one scene. Guided integrators train on their first render
/// ([`Renderer::train_and_render`]) and load that frozen cache for every later one.
struct Renderer<'a> {
    scene: &'a Scene,
    integrator: Integrator,
    /// Where the guided integrators keep their trained cache.
    cache: Option<PathBuf>,
}

impl<'a> Renderer<'a> {
    /// `integrator` on `scene`; `tag` names the cache file (unique per test).
    fn new(scene: &'a Scene, integrator: &str, tag: &str) -> Renderer<'a> {
        Renderer::with_options(scene, integrator, tag, &[])
    }

    /// As [`Renderer::new`], with `extra` options last.
    fn with_options(scene: &'a Scene, integrator: &str, tag: &str, extra: &[(&str, &str)]) -> Renderer<'a> {
        let props = &scene.integrator.props;
        // The scene's <integrator> is `path`; the guided integrators get its depth limits as
        // options, so every integrator estimates the same (depth-limited) image as the reference.
        let mut opts: Options = ["max_depth", "rr_depth"]
            .iter()
            .filter(|k| props.has(k))
            .map(|k| (k.to_string(), props.int(k, 0).unwrap().to_string()))
            .collect();
        let cache = (integrator != "path" && integrator != "ppg").then(|| {
            // `guided` learns from its camera paths, without photon passes.
            if integrator != "guided" {
                opts.extend(GUIDED_TRAINING.iter().map(|(k, v)| (k.to_string(), v.to_string())));
            }
            std::env::temp_dir().join(format!("pathguide-reference-{}-{tag}-{integrator}.cache", std::process::id()))
        });
        opts.extend(extra.iter().map(|(k, v)| (k.to_string(), v.to_string())));
        let integrator = Integrator::new(integrator, Some(props), &opts).unwrap_or_else(|e| panic!("{e}"));
        Renderer { scene, integrator, cache }
    }

    fn run(&self, spp: u32, seed: u64, train: bool) -> RenderOutput {
        let settings = RenderSettings {
            spp,
            time_budget: None,
            seed,
            save_guiding: self.cache.clone().filter(|_| train),
            load_guiding: self.cache.clone().filter(|_| !train),
            ..Default::default()
        };
        integrator::render(self.scene, &self.integrator, &settings, &|_| {}).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Train (guided integrators), save the cache and render.
    fn train_and_render(&self, spp: u32, seed: u64) -> RenderOutput {
        let out = self.run(spp, seed, true);
        if self.cache.is_some() && self.integrator.guided().is_some() {
            let g = self.integrator.guided().unwrap();
            if g.kind == GuideKind::Guided {
                // Its training iterations: all but the last of its schedule.
                assert_eq!(out.training_passes as usize + 1, render::integrator::ppg::spp_schedule(spp).len());
            } else {
                assert_eq!(out.training_passes, g.passes);
            }
            eprintln!(
                "{}: trained in {:.2} s, {} records, {} bytes",
                self.integrator.name(),
                out.seconds_training,
                out.cache_records,
                out.guiding_memory_bytes
            );
        }
        out
    }

    /// Render with the frozen cache saved by [`Renderer::train_and_render`].
    fn render(&self, spp: u32, seed: u64) -> RenderOutput {
        let out = self.run(spp, seed, false);
        assert_eq!(out.training_passes, 0, "a loaded cache must not be retrained");
        out
    }
}

impl Drop for Renderer<'_> {
    fn drop(&mut self) {
        if let Some(c) = &self.cache {
            let _ = std::fs::remove_file(c);
        }
    }
}

/// Two-sided normal p-value of z, via the regularised incomplete gamma: P(|Z| > z) = Q(1/2, z²/2).
fn normal_p_value(z: f64) -> f64 {
    1.0 - chi2::regularized_gamma_p(0.5, 0.5 * z * z)
}

struct Checks {
    mean_sigmas: f64,
    mean_rel_tolerance: f64,
}

const CHECKS: Checks = Checks { mean_sigmas: 3.0, mean_rel_tolerance: 0.02 };

fn check_mean(name: &str, label: &str, out: &RenderOutput) {
    let reference = exr(name, "reference.exr");
    let (a, b) = (exr(name, "reference-a.exr"), exr(name, "reference-b.exr"));
    let n = (out.image.width * out.image.height) as f64;
    let mean = out.image.mean();
    let ref_mean = reference.mean();
    let (ma, mb) = (a.mean(), b.mean());
    for c in 0..3 {
        // Variance of our image mean: Σ per-pixel variances / n².
        let var_ours: f64 = out.variance.data.iter().map(|v| v[c] as f64).sum::<f64>() / (n * n);
        // Variance of the reference mean from its halves: ref = (a+b)/2, Var ≈ (ma−mb)²/4, a single
        // estimate; pixel-wise it is Σ(a−b)²/4/n², which pools many. Use the larger.
        let var_ref_px: f64 =
            a.data.iter().zip(&b.data).map(|(x, y)| ((x[c] - y[c]) as f64).powi(2) / 4.0).sum::<f64>() / (n * n);
        let var_ref = var_ref_px.max((ma[c] - mb[c]).powi(2) / 4.0);
        let se = (var_ours + var_ref).sqrt();
        let diff = mean[c] - ref_mean[c];
        let rel = diff / ref_mean[c];
        eprintln!(
            "{label} channel {c}: mean {:.6} ref {:.6} rel {:+.4}% z {:.2}",
            mean[c],
            ref_mean[c],
            rel * 100.0,
            diff / se
        );
        assert!(
            diff.abs() <= CHECKS.mean_sigmas * se,
            "{label}: channel {c} mean {} vs reference {} is {:.2} standard errors off",
            mean[c],
            ref_mean[c],
            diff / se
        );
        assert!(rel.abs() <= CHECKS.mean_rel_tolerance, "{label}: channel {c} mean off by {:.3}%", rel * 100.0);
    }
}

fn check_blocks(name: &str, label: &str, out: &RenderOutput, block: u32) {
    let reference = exr(name, "reference.exr");
    let (a, b) = (exr(name, "reference-a.exr"), exr(name, "reference-b.exr"));
    // Per-sample variance seen by the reference: each half has `half_spp` samples per pixel, so
    // (a−b)²/2·half_spp estimates it per pixel; scaled by 1/spp it is a second estimate of our
    // pixel variance. The two estimators differ in detail (light selection), but where ours is
    // heavy-tailed (rare bright paths, e.g. small lights seen in rough plates) its own sample
    // variance at a few hundred spp misses the tail that 7592 spp per half do see, and the z-test
    // would take noise for bias. The larger of the two estimates is used.
    let half_spp = reference_half_spp(name);
    let spp = out.spp as f64;
    let (w, h) = (out.image.width, out.image.height);
    let (bx, by) = (w / block, h / block);
    let tests = (bx * by * 3) as f64;
    let alpha = 1.0 - (1.0f64 - 0.01).powf(1.0 / tests);
    let mut worst = (f64::INFINITY, 0, 0, 0);
    for j in 0..by {
        for i in 0..bx {
            for c in 0..3 {
                let (mut m, mut r, mut v, mut vr) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
                for y in j * block..(j + 1) * block {
                    for x in i * block..(i + 1) * block {
                        let k = (y * w + x) as usize;
                        m += out.image.data[k][c] as f64;
                        let d2 = ((a.data[k][c] - b.data[k][c]) as f64).powi(2);
                        v += (out.variance.data[k][c] as f64).max(d2 / 2.0 * half_spp / spp);
                        r += reference.data[k][c] as f64;
                        vr += d2 / 4.0;
                    }
                }
                let n = (block * block) as f64;
                // The standard error has a floor of 1e-4·max(|block mean|, 0.1). It matters only
                // where the sample variance is no estimate of the error: constant blocks inside an
                // emitter (zero variance on both sides, yet float32 accumulation in the reference
                // leaves ~1e-6 relative differences) and near-black blocks whose few non-zero
                // samples are ~1e-6 (heavy-tailed, variance underestimated). 0.1 is the scale
                // below which relMSE's ε = 0.01 treats errors as absolute; any block of visible
                // brightness has a sampling error far above this floor.
                let floor = 1e-4 * (r / n).abs().max(0.1);
                let se = ((v + vr) / (n * n)).sqrt().max(floor).max(1e-12);
                let z = (m - r) / n / se;
                let p = normal_p_value(z.abs());
                if p < worst.0 {
                    worst = (p, i, j, c);
                }
            }
        }
    }
    eprintln!(
        "{label}: worst block p = {:.3e} (threshold {:.3e}) at block ({}, {}) channel {}",
        worst.0, alpha, worst.1, worst.2, worst.3
    );
    assert!(
        worst.0 >= alpha,
        "{label}: block ({}, {}) channel {} fails the z-test, p = {:.3e} < {:.3e}",
        worst.1,
        worst.2,
        worst.3,
        worst.0,
        alpha
    );
}

/// `spp_per_half` from the scene's reference.json.
fn reference_half_spp(name: &str) -> f64 {
    let text = std::fs::read_to_string(scenes_dir().join(name).join("reference.json")).unwrap();
    let key = "\"spp_per_half\":";
    let at = text.find(key).unwrap_or_else(|| panic!("{name}: reference.json lacks spp_per_half")) + key.len();
    let digits: String = text[at..].trim_start().chars().take_while(|c| c.is_ascii_digit()).collect();
    digits.parse().unwrap()
}

/// relMSE falls as 1/spp: `hi` has 4× the samples of `lo` (independent seeds, same cache).
/// (scene, integrator) pairs whose convergence is checked on the plain relMSE instead of the
/// trimmed one: where the error at low spp is so heavy-tailed that trimming its largest 0.1 %
/// removes a larger share of it at N than at 4N. On scenes/rings `path` (seed 5) gave plain
/// relMSE 0.274, 0.0724, 0.0190 at 16, 64, 256 spp (ratios 0.265, 0.262) but trimmed 0.0906,
/// 0.0363, 0.0125 (ratios 0.40, 0.34): the trimmed ratio only reaches 1/4 above the spp these
/// tests use. The guided integrators keep the trimmed check there: their coarse test caches
/// leave fireflies that dominate the plain relMSE at 8 and 32 spp (`product`: 0.438, 0.300).
const PLAIN_CONVERGENCE: &[(&str, &str)] = &[("rings", "path")];

fn check_convergence(name: &str, integrator: &str, label: &str, lo: &RenderOutput, hi: &RenderOutput) {
    assert_eq!(hi.spp, 4 * lo.spp);
    let reference = exr(name, "reference.exr");
    type Metric = fn(&Image, &Image) -> render::error::Result<f64>;
    let (metric, relmse): (&str, Metric) = if PLAIN_CONVERGENCE.contains(&(name, integrator)) {
        ("plain", |a, b| metrics::relmse(a, b))
    } else {
        ("trimmed", |a, b| metrics::relmse_trimmed(a, b))
    };
    let e_lo = relmse(&lo.image, &reference).unwrap();
    let e_hi = relmse(&hi.image, &reference).unwrap();
    let ratio = e_hi / e_lo;
    let n = lo.spp;
    eprintln!("{label}: {metric} relMSE {n} spp {e_lo:.4e}, {} spp {e_hi:.4e}, ratio {ratio:.3}", 4 * n);
    assert!(
        (0.15..=0.40).contains(&ratio),
        "{label}: {metric} relMSE ratio {ratio:.3} for 4x spp is outside [0.15, 0.40]"
    );
}

/// All checks of `integrator` on scene `name`: the mean and block tests on one render of
/// `spp_mean` samples (which trains the guided integrators), the convergence ratio between
/// `spp_convergence` and 4× that with the frozen cache (the second is the first render when
/// `spp_mean` is 4 × `spp_convergence`: its seed differs from the first's, so the two are
/// independent).
fn full_check(name: &str, integrator: &str, spp_mean: u32, spp_convergence: u32) {
    full_check_with(name, integrator, &[], spp_mean, spp_convergence);
}

/// [`full_check`] with `options` for the integrator.
fn full_check_with(name: &str, integrator: &str, options: &[(&str, &str)], spp_mean: u32, spp_convergence: u32) {
    let scene = load(name);
    let tag: String = std::iter::once(name.to_string())
        .chain(options.iter().map(|(k, v)| format!("{k}={v}")))
        .collect::<Vec<_>>()
        .join("-");
    let renderer = Renderer::with_options(&scene, integrator, &tag, options);
    let out = renderer.train_and_render(spp_mean, 7);
    let label = format!("{name} [{integrator} {options:?}]");
    assert_eq!(out.nonfinite_samples, 0, "{label}: non-finite samples");
    check_mean(name, &label, &out);
    check_blocks(name, &label, &out, 8);
    let lo = renderer.render(spp_convergence, 101);
    let hi = if spp_mean == 4 * spp_convergence { out } else { renderer.render(4 * spp_convergence, 202) };
    check_convergence(name, integrator, &label, &lo, &hi);
}

#[test]
fn cbox_matches_mitsuba() {
    full_check("cbox", "path", 256, 8);
}

#[test]
fn cbox_glossy_matches_mitsuba() {
    full_check("cbox-glossy", "path", 256, 8);
}

#[test]
fn veach_mis_matches_mitsuba() {
    full_check("veach-mis", "path", 256, 8);
}

#[test]
fn living_room_matches_mitsuba() {
    full_check("living-room", "path", 128, 8);
}

/// The mean and block tests of [`full_check`] on scenes/caustic-glass (the convergence of
/// relMSE is checked below on the plain relMSE: at 8 and 32 spp the trimmed relMSE of this
/// caustic falls by only 0.57 even for `path`, the trimming removing most of the error the
/// caustic's rare bright samples make at low sample counts).
fn caustic_check(integrator: &str, spp: u32) {
    let name = "caustic-glass";
    let scene = load(name);
    let renderer = Renderer::new(&scene, integrator, "caustic-mean");
    let out = renderer.train_and_render(spp, 7);
    let label = format!("{name} [{integrator}]");
    assert_eq!(out.nonfinite_samples, 0, "{label}: non-finite samples");
    check_mean(name, &label, &out);
    check_blocks(name, &label, &out, 8);
}

#[test]
fn caustic_glass_matches_mitsuba() {
    caustic_check("path", 128);
}

#[test]
fn vorba_caustic_glass_matches_mitsuba() {
    caustic_check("vorba", GUIDED_SPP);
}

#[test]
fn product_caustic_glass_matches_mitsuba() {
    caustic_check("product", GUIDED_SPP);
}

/// On a caustic seen through rough glass (scenes/caustic-glass: a GGX 0.05 glass blob on
/// vertex normals focusing a small bright sun), the *plain* relMSE of the guided integrators
/// falls with the sample count as `path`'s does: from 16 to 64 spp (means over three seeds
/// each, independent of the training's), the ratio lies in [0.15, 0.45] for all three. Plain
/// relMSE is what rare, very bright samples show: when guided glass vertices multiplied their
/// BSDF samples' weights by 1/c along the glass, `vorba`'s plain relMSE at c = 0.5 fell from 64
/// to 256 spp by only 0.07 (means over four seeds: 12.9 → 0.97, one seed at 50).
#[test]
fn guided_plain_relmse_falls_like_path_on_a_glass_caustic() {
    let name = "caustic-glass";
    let scene = load(name);
    let reference = exr(name, "reference.exr");
    let mean_relmse = |r: &Renderer, spp: u32, train: bool| -> f64 {
        let mut sum = 0.0;
        for (k, seed) in [11u64, 12, 13].into_iter().enumerate() {
            let out = if train && k == 0 { r.train_and_render(spp, seed) } else { r.render(spp, seed) };
            sum += metrics::relmse(&out.image, &reference).unwrap();
        }
        sum / 3.0
    };
    for integrator in ["path", "vorba", "product"] {
        let r = Renderer::new(&scene, integrator, "caustic-plain");
        let lo = mean_relmse(&r, 16, true);
        let hi = mean_relmse(&r, 64, false);
        let ratio = hi / lo;
        eprintln!("{name} [{integrator}]: plain relMSE 16 spp {lo:.4e}, 64 spp {hi:.4e}, ratio {ratio:.3}");
        assert!((0.15..=0.45).contains(&ratio), "{name} [{integrator}]: plain relMSE ratio {ratio:.3} for 4x spp");
    }
}

// ADRRS and EARS (`rrs`): each render learns its cache over its own passes (the first pass
// uses throughput roulette), so the convergence ratio also covers a cache that learns.

/// From 32 spp: while the cache learns, the error falls faster than 1/spp (16 → 64 spp gave a
/// trimmed relMSE ratio of 0.146), which is no bias floor but leaves the [0.15, 0.40] band.
#[test]
fn path_ears_cbox_matches_mitsuba() {
    full_check_with("cbox", "path", &[("rrs", "ears")], 256, 32);
}

#[test]
fn path_adrrs_cbox_glossy_matches_mitsuba() {
    full_check_with("cbox-glossy", "path", &[("rrs", "adrrs")], 256, 16);
}

#[test]
fn product_ears_cbox_glossy_matches_mitsuba() {
    full_check_with("cbox-glossy", "product", &[("rrs", "ears")], GUIDED_SPP, 16);
}

#[test]
fn guided_ears_cbox_glossy_matches_mitsuba() {
    full_check_with("cbox-glossy", "guided", &[("rrs", "ears")], GUIDED_SPP, 16);
}

#[test]
fn lamp_room_matches_mitsuba() {
    full_check("lamp-room", "path", 128, 8);
}

#[test]
fn guided_ears_lamp_room_matches_mitsuba() {
    full_check_with("lamp-room", "guided", &[("rrs", "ears")], GUIDED_SPP, 16);
}

#[test]
fn vorba_adrrs_living_room_matches_mitsuba() {
    full_check_with("living-room", "vorba", &[("rrs", "adrrs")], GUIDED_SPP, 8);
}

#[test]
fn vorba_cbox_matches_mitsuba() {
    full_check("cbox", "vorba", GUIDED_SPP, 8);
}

#[test]
fn vorba_cbox_glossy_matches_mitsuba() {
    full_check("cbox-glossy", "vorba", GUIDED_SPP, 8);
}

#[test]
fn vorba_veach_mis_matches_mitsuba() {
    full_check("veach-mis", "vorba", GUIDED_SPP, 8);
}

#[test]
fn vorba_living_room_matches_mitsuba() {
    full_check("living-room", "vorba", GUIDED_SPP, 8);
}

#[test]
fn product_cbox_matches_mitsuba() {
    full_check("cbox", "product", GUIDED_SPP, 8);
}

#[test]
fn product_cbox_glossy_matches_mitsuba() {
    full_check("cbox-glossy", "product", GUIDED_SPP, 8);
}

#[test]
fn product_veach_mis_matches_mitsuba() {
    full_check("veach-mis", "product", GUIDED_SPP, 8);
}

#[test]
fn product_living_room_matches_mitsuba() {
    full_check("living-room", "product", GUIDED_SPP, 8);
}

/// `ppg` learns while it renders, and its image holds only the last iteration's samples. The
/// convergence test compares two budgets whose last iterations differ by exactly 4× in samples
/// (found from the integrator's own schedule: 8 passes of 4 spp give a last iteration of 5
/// passes); the larger also runs the mean and block tests. The larger budget also trains longer,
/// which can only lower its error further, so a bias floor still shows as a ratio above 0.40.
fn full_check_ppg(name: &str) {
    use render::integrator::ppg::spp_schedule;
    let last = |passes: u32| *spp_schedule(passes).last().unwrap();
    let lo_passes = 8;
    let hi_passes = (lo_passes..1000).find(|&t| last(t) == 4 * last(lo_passes)).unwrap();
    let scene = load(name);
    let renderer = Renderer::new(&scene, "ppg", name);
    let label = format!("{name} [ppg]");
    let hi = renderer.run(4 * hi_passes, 7, false);
    assert_eq!(hi.nonfinite_samples, 0, "{label}: non-finite samples");
    assert!(hi.training_passes >= 3, "{label}: {} training iterations", hi.training_passes);
    eprintln!(
        "{label}: {} spp kept of {}, {} leaves, {} bytes",
        hi.spp,
        4 * hi_passes,
        hi.cache_records,
        hi.guiding_memory_bytes
    );
    check_mean(name, &label, &hi);
    check_blocks(name, &label, &hi, 8);
    let lo = renderer.run(4 * lo_passes, 101, false);
    check_convergence(name, "ppg", &label, &lo, &hi);
}

#[test]
fn ppg_cbox_matches_mitsuba() {
    full_check_ppg("cbox");
}

#[test]
fn ppg_cbox_glossy_matches_mitsuba() {
    full_check_ppg("cbox-glossy");
}

#[test]
fn ppg_veach_mis_matches_mitsuba() {
    full_check_ppg("veach-mis");
}

#[test]
fn ppg_living_room_matches_mitsuba() {
    full_check_ppg("living-room");
}

/// `ppg`'s options that change what it learns: the BSDF fraction learnt by Adam (both losses)
/// and the box and stochastic splatting filters. The image's expectation must not change.
#[test]
fn ppg_learnt_fraction_and_filters_match_mitsuba() {
    let name = "cbox-glossy";
    let scene = load(name);
    let props = &scene.integrator.props;
    for extra in [
        [("bsdf_fraction_loss", "kl"), ("spatial_filter", "box"), ("directional_filter", "box")],
        [("bsdf_fraction_loss", "var"), ("spatial_filter", "stochastic"), ("directional_filter", "nearest")],
    ] {
        let mut opts: Options = ["max_depth", "rr_depth"]
            .iter()
            .filter(|k| props.has(k))
            .map(|k| (k.to_string(), props.int(k, 0).unwrap().to_string()))
            .collect();
        opts.extend(extra.iter().map(|(k, v)| (k.to_string(), v.to_string())));
        let integrator = Integrator::new("ppg", Some(props), &opts).unwrap_or_else(|e| panic!("{e}"));
        let settings = RenderSettings { spp: 108, seed: 17, ..Default::default() };
        let out = integrator::render(&scene, &integrator, &settings, &|_| {}).unwrap_or_else(|e| panic!("{e}"));
        let label = format!("{name} [ppg {extra:?}]");
        assert_eq!(out.nonfinite_samples, 0, "{label}: non-finite samples");
        assert!(out.training_passes >= 3, "{label}");
        check_mean(name, &label, &out);
        check_blocks(name, &label, &out, 8);
    }
}

/// `ppg` trains and renders the same image at 1 and 2 threads.
#[test]
fn ppg_same_seed_is_bit_identical_at_any_thread_count() {
    let scene = load("cbox-glossy");
    let renderer = Renderer::new(&scene, "ppg", "determinism");
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| renderer.run(32, 3, false));
    let two = pool(2).install(|| renderer.run(32, 3, false));
    assert!(one.training_passes > 0);
    assert_eq!(one.cache_records, two.cache_records);
    assert!(bit_identical(&one.image, &two.image), "ppg: images differ between 1 and 2 threads");
    let other = renderer.run(32, 4, false);
    assert_ne!(one.image, other.image, "ppg: a different seed must give a different image");
}

/// Samples per pixel of the guided integrators' mean and block tests: fewer than `path`'s, to
/// keep the file's run time down (the thresholds are statistical, so fewer samples lower the
/// tests' power, not their false-alarm rate), and 4 × 8 so that this render is also the 32-spp
/// image of the convergence test.
const GUIDED_SPP: u32 = 32;

fn bit_identical(a: &Image, b: &Image) -> bool {
    a.data.len() == b.data.len()
        && a.data.iter().zip(&b.data).all(|(x, y)| x.to_array().map(f32::to_bits) == y.to_array().map(f32::to_bits))
}

#[test]
fn same_seed_is_bit_identical_at_any_thread_count() {
    let scene = load("cbox-glossy");
    let renderer = Renderer::new(&scene, "path", "determinism");
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| renderer.render(4, 3));
    let two = pool(2).install(|| renderer.render(4, 3));
    assert!(bit_identical(&one.image, &two.image));
    let other = renderer.render(4, 4);
    assert_ne!(one.image, other.image, "a different seed must give a different image");
}

/// Training and rendering of the guided integrators: the same seeds give the same cache file
/// and a bit-identical image at 1 and 2 threads (each pool trains its own cache).
#[test]
fn guided_same_seed_is_bit_identical_at_any_thread_count() {
    let scene = load("cbox-glossy");
    for integrator in ["vorba", "product"] {
        let r1 = Renderer::new(&scene, integrator, "determinism-1");
        let r2 = Renderer::new(&scene, integrator, "determinism-2");
        let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
        let one = pool(1).install(|| r1.train_and_render(4, 3));
        let two = pool(2).install(|| r2.train_and_render(4, 3));
        let (c1, c2) = (r1.cache.as_ref().unwrap(), r2.cache.as_ref().unwrap());
        let (b1, b2) = (std::fs::read(c1).unwrap(), std::fs::read(c2).unwrap());
        assert!(!b1.is_empty() && b1 == b2, "{integrator}: the trained caches differ between 1 and 2 threads");
        assert_eq!(one.cache_records, two.cache_records);
        assert!(one.cache_records > 0, "{integrator}: training created no records");
        assert!(bit_identical(&one.image, &two.image), "{integrator}: images differ between 1 and 2 threads");
        // The loaded cache renders the same image as the freshly trained one.
        let loaded = pool(2).install(|| r1.render(4, 3));
        assert!(bit_identical(&one.image, &loaded.image), "{integrator}: a loaded cache renders differently");
        let other = r1.render(4, 4);
        assert_ne!(one.image, other.image, "{integrator}: a different seed must give a different image");
    }
}

/// `guided` on every shared scene: the mean and block tests on a render that learns from its
/// own camera paths and combines its iterations by inverse-variance weights (the combination
/// must stay unbiased), and the convergence of relMSE as 1/spp with the field it learnt, loaded.
fn full_check_guided(name: &str) {
    let scene = load(name);
    let renderer = Renderer::new(&scene, "guided", name);
    let out = renderer.train_and_render(GUIDED_SPP, 7);
    let label = format!("{name} [guided]");
    assert_eq!(out.nonfinite_samples, 0, "{label}: non-finite samples");
    check_mean(name, &label, &out);
    check_blocks(name, &label, &out, 8);
    // Both with the learnt field, loaded: a learning render's early iterations guide worse, so
    // its error per sample is not that of the loaded field's (see `guided_learning_renders_converge`).
    let lo = renderer.render(8, 101);
    let hi = renderer.render(32, 202);
    check_convergence(name, "guided", &label, &lo, &hi);
}

#[test]
fn guided_cbox_matches_mitsuba() {
    full_check_guided("cbox");
}

#[test]
fn guided_cbox_glossy_matches_mitsuba() {
    full_check_guided("cbox-glossy");
}

#[test]
fn guided_veach_mis_matches_mitsuba() {
    full_check_guided("veach-mis");
}

#[test]
fn guided_living_room_matches_mitsuba() {
    full_check_guided("living-room");
}

#[test]
fn guided_caustic_glass_matches_mitsuba() {
    caustic_check("guided", GUIDED_SPP);
}

/// A learning `guided` render's relMSE falls at least as 1/spp: 16 against 64 spp, both
/// learning from scratch (the larger learns longer, which can only lower its error further, so
/// a bias floor, e.g. from the combination's weights, still shows as a ratio above 0.40), and
/// both with `combine=last` and the default combination. The combination beats keeping the last
/// iteration alone.
#[test]
fn guided_learning_renders_converge() {
    let name = "cbox-glossy";
    let scene = load(name);
    let reference = exr(name, "reference.exr");
    let mut at64 = Vec::new();
    for combine in ["inverse_variance", "last"] {
        let props = &scene.integrator.props;
        let opts: Options = vec![("combine".into(), combine.into())];
        let integrator = Integrator::new("guided", Some(props), &opts).unwrap_or_else(|e| panic!("{e}"));
        let run = |spp, seed| {
            let settings = RenderSettings { spp, seed, ..Default::default() };
            integrator::render(&scene, &integrator, &settings, &|_| {}).unwrap_or_else(|e| panic!("{e}"))
        };
        let label = format!("{name} [guided, combine={combine}]");
        let (lo, hi) = (run(16, 31), run(64, 32));
        assert_eq!((lo.spp, hi.spp), (16, 64));
        let e_lo = metrics::relmse_trimmed(&lo.image, &reference).unwrap();
        let e_hi = metrics::relmse_trimmed(&hi.image, &reference).unwrap();
        let ratio = e_hi / e_lo;
        eprintln!("{label}: trimmed relMSE 16 spp {e_lo:.4e}, 64 spp {e_hi:.4e}, ratio {ratio:.3}");
        assert!(ratio <= 0.40, "{label}: trimmed relMSE ratio {ratio:.3} for 4x spp is above 0.40");
        at64.push(e_hi);
    }
    assert!(at64[0] < at64[1], "combining the iterations ({:.4e}) must beat the last alone ({:.4e})", at64[0], at64[1]);
}

/// `guided` learns and renders the same image at 1 and 2 threads, and saves the same field.
#[test]
fn guided_online_same_seed_is_bit_identical_at_any_thread_count() {
    let scene = load("cbox-glossy");
    let r1 = Renderer::new(&scene, "guided", "determinism-1");
    let r2 = Renderer::new(&scene, "guided", "determinism-2");
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| r1.train_and_render(8, 3));
    let two = pool(2).install(|| r2.train_and_render(8, 3));
    let (c1, c2) = (r1.cache.as_ref().unwrap(), r2.cache.as_ref().unwrap());
    let (b1, b2) = (std::fs::read(c1).unwrap(), std::fs::read(c2).unwrap());
    assert!(!b1.is_empty() && b1 == b2, "guided: the learnt fields differ between 1 and 2 threads");
    assert!(one.cache_records > 0, "guided: learning created no records");
    assert!(bit_identical(&one.image, &two.image), "guided: images differ between 1 and 2 threads");
    let other = r1.render(8, 4);
    assert_ne!(one.image, other.image, "guided: a different seed must give a different image");
}

/// scenes/rings: small rough-metal rings on a large floor whose roughness is a texture (the
/// product's lobe comes from the texture's roughness rows; records sized by sample density).
/// Its convergence is checked on the plain relMSE ([`PLAIN_CONVERGENCE`]).
#[test]
fn rings_matches_mitsuba() {
    full_check("rings", "path", 256, 8);
}

#[test]
fn product_rings_matches_mitsuba() {
    full_check("rings", "product", GUIDED_SPP, 8);
}

#[test]
fn guided_rings_matches_mitsuba() {
    full_check_guided("rings");
}

/// scenes/blend-normalmap: a `blendbsdf` sphere (rough gold and diffuse blue, a checkerboard
/// weight) on a `normalmap` rough-plastic floor: the two adapters against Mitsuba 3.9.1.
#[test]
fn blend_normalmap_matches_mitsuba() {
    full_check("blend-normalmap", "path", 256, 8);
}

/// At 4 × [`GUIDED_SPP`] (the image is a third of the others' size, so the cost is alike): at 32
/// spp the block test's own variance estimate misses the tail of the blend's gold reflections
/// (seed 7 failed one block at p = 8.3e-6 against 1.3e-5, seeds 8 and 9 passed, and 128 spp with
/// seed 10 passed, with the image mean within 0.2 %).
#[test]
fn product_blend_normalmap_matches_mitsuba() {
    full_check("blend-normalmap", "product", 4 * GUIDED_SPP, 8);
}

#[test]
fn guided_blend_normalmap_matches_mitsuba() {
    full_check_guided("blend-normalmap");
}
