//! The `path` integrator against the Mitsuba 3.9.1 references in `scenes/`.
//!
//! For every scene of the test set:
//! - the per-channel image mean lies within 3 standard errors of the reference's (our error from
//!   the render's own per-pixel variance, the reference's from its two independent halves) and
//!   never more than 2 % off;
//! - a z-test on 8×8-pixel block means passes with Šidák-corrected α = 0.01;
//! - trimmed relMSE (largest 0.1 % of per-value errors dropped; relMSE = mean over pixels and
//!   channels of (I−R)²/(R²+0.01)) falls as 1/spp: relMSE(4N)/relMSE(N) ∈ [0.15, 0.40], so there
//!   is no bias floor.
//!
//! Scenes and spp are chosen so the whole file runs in a few minutes on 2 cores.

use std::path::PathBuf;

use render::film::Image;
use render::integrator::{self, Integrator, RenderOutput, RenderSettings};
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

fn render_path(scene: &Scene, spp: u32, seed: u64) -> RenderOutput {
    let integrator = Integrator::new("path", Some(&scene.integrator.props), &vec![]).unwrap();
    let settings = RenderSettings { spp, time_budget: None, seed, ..Default::default() };
    integrator::render(scene, &integrator, &settings, &|_| {}).unwrap()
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

fn check_mean(name: &str, out: &RenderOutput) {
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
            "{name} channel {c}: mean {:.6} ref {:.6} rel {:+.4}% z {:.2}",
            mean[c],
            ref_mean[c],
            rel * 100.0,
            diff / se
        );
        assert!(
            diff.abs() <= CHECKS.mean_sigmas * se,
            "{name}: channel {c} mean {} vs reference {} is {:.2} standard errors off",
            mean[c],
            ref_mean[c],
            diff / se
        );
        assert!(rel.abs() <= CHECKS.mean_rel_tolerance, "{name}: channel {c} mean off by {:.3}%", rel * 100.0);
    }
}

fn check_blocks(name: &str, out: &RenderOutput, block: u32) {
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
        "{name}: worst block p = {:.3e} (threshold {:.3e}) at block ({}, {}) channel {}",
        worst.0, alpha, worst.1, worst.2, worst.3
    );
    assert!(
        worst.0 >= alpha,
        "{name}: block ({}, {}) channel {} fails the z-test, p = {:.3e} < {:.3e}",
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

fn check_convergence(name: &str, scene: &Scene, n: u32) {
    let reference = exr(name, "reference.exr");
    let lo = render_path(scene, n, 101);
    let hi = render_path(scene, 4 * n, 202);
    let e_lo = metrics::relmse_trimmed(&lo.image, &reference).unwrap();
    let e_hi = metrics::relmse_trimmed(&hi.image, &reference).unwrap();
    let ratio = e_hi / e_lo;
    eprintln!("{name}: trimmed relMSE {n} spp {e_lo:.4e}, {} spp {e_hi:.4e}, ratio {ratio:.3}", 4 * n);
    assert!(
        (0.15..=0.40).contains(&ratio),
        "{name}: trimmed relMSE ratio {ratio:.3} for 4x spp is outside [0.15, 0.40]"
    );
}

fn full_check(name: &str, spp_mean: u32, spp_convergence: u32) {
    let scene = load(name);
    let out = render_path(&scene, spp_mean, 7);
    assert_eq!(out.nonfinite_samples, 0, "{name}: non-finite samples");
    check_mean(name, &out);
    check_blocks(name, &out, 8);
    check_convergence(name, &scene, spp_convergence);
}

#[test]
fn cbox_matches_mitsuba() {
    full_check("cbox", 256, 8);
}

#[test]
fn cbox_glossy_matches_mitsuba() {
    full_check("cbox-glossy", 256, 8);
}

#[test]
fn veach_mis_matches_mitsuba() {
    full_check("veach-mis", 256, 8);
}

#[test]
fn living_room_matches_mitsuba() {
    full_check("living-room", 128, 8);
}

#[test]
fn same_seed_is_bit_identical_at_any_thread_count() {
    let scene = load("cbox-glossy");
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| render_path(&scene, 4, 3));
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| render_path(&scene, 4, 3));
    assert!(one
        .image
        .data
        .iter()
        .zip(&two.image.data)
        .all(|(a, b)| a.to_array().map(f32::to_bits) == b.to_array().map(f32::to_bits)));
    let other = render_path(&scene, 4, 4);
    assert_ne!(one.image, other.image, "a different seed must give a different image");
}
