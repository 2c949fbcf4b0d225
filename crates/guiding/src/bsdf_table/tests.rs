//! Tests of the BSDF tables: fitting against analytic lobes, lookup, the format, the store.

use super::*;
use crate::binary::fnv1a64;
use crate::chart::{Chart, Dir, LambertDisk};
use crate::gmm::tests::pdf64;
use crate::gmm::Component;
use std::f64::consts::PI as PI64;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

// ---- Test lobes with exact sampling (f·cos / pdf is known in closed form). ----------------

/// Orthonormal frame (t, b, a) around the unit vector `a`.
fn frame(a: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let t = if a[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let dot = t[0] * a[0] + t[1] * a[1] + t[2] * a[2];
    let t = [t[0] - dot * a[0], t[1] - dot * a[1], t[2] - dot * a[2]];
    let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    let t = [t[0] / l, t[1] / l, t[2] / l];
    let b = [a[1] * t[2] - a[2] * t[1], a[2] * t[0] - a[0] * t[2], a[0] * t[1] - a[1] * t[0]];
    (t, b)
}

fn d64(d: Dir) -> [f64; 3] {
    d.map(|v| v as f64)
}

/// The von Mises–Fisher density on the sphere with axis `a` and concentration `k`:
/// k/(2π(1 − e^{−2k})) · exp(k(cos α − 1)).
fn vmf_pdf(a: [f64; 3], k: f64, wo: [f64; 3]) -> f64 {
    let c = a[0] * wo[0] + a[1] * wo[1] + a[2] * wo[2];
    k / (2.0 * PI64 * (1.0 - (-2.0 * k).exp())) * (k * (c - 1.0)).exp()
}

/// Exact vMF sampling: cos α = 1 + ln(u + (1 − u)e^{−2k})/k, φ uniform.
fn vmf_sample(a: [f64; 3], k: f64, u: [f32; 2]) -> [f64; 3] {
    let u0 = u[0] as f64;
    let c = (1.0 + (u0 + (1.0 - u0) * (-2.0 * k).exp()).ln() / k).clamp(-1.0, 1.0);
    let s = (1.0 - c * c).max(0.0).sqrt();
    let phi = 2.0 * PI64 * u[1] as f64;
    let (t, b) = frame(a);
    let (x, y) = (s * phi.cos(), s * phi.sin());
    [x * t[0] + y * b[0] + c * a[0], x * t[1] + y * b[1] + c * a[1], x * t[2] + y * b[2] + c * a[2]]
}

fn mirror(wi: Dir) -> [f64; 3] {
    [-wi[0] as f64, -wi[1] as f64, wi[2] as f64]
}

/// Phong-like lobe around the mirror direction: f·cos(wo) = ρ·vMF_k(wo; mirror(wi)) above
/// the tangent plane, with k = 2/roughness². Sampling the vMF exactly gives weight ρ, and
/// no sample (None) below the plane.
const PHONG_ALBEDO: f64 = 0.8;

fn phong_k(roughness: f32) -> f64 {
    2.0 / (roughness as f64 * roughness as f64)
}

fn phong_sample(r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
    let wo = vmf_sample(mirror(wi), phong_k(r), [u[0], u[1]]);
    (wo[2] > 0.0).then(|| (wo.map(|v| v as f32), PHONG_ALBEDO as f32))
}

fn phong_eval(r: f32, wi: Dir, wo: Dir) -> f32 {
    if wo[2] > 0.0 {
        (PHONG_ALBEDO * vmf_pdf(mirror(wi), phong_k(r), d64(wo))) as f32
    } else {
        0.0
    }
}

/// Lambertian lobe f·cos = ρ cos θ/π, sampled exactly (cosine-weighted, weight ρ).
const DIFFUSE_ALBEDO: f32 = 0.7;

fn cosine_dir(u: [f32; 2]) -> [f64; 3] {
    let r = (u[0] as f64).sqrt();
    let phi = 2.0 * PI64 * u[1] as f64;
    [r * phi.cos(), r * phi.sin(), (1.0 - u[0] as f64).max(0.0).sqrt()]
}

fn diffuse_sample(_r: f32, _wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
    let wo = cosine_dir([u[0], u[1]]);
    (wo[2] > 0.0).then(|| (wo.map(|v| v as f32), DIFFUSE_ALBEDO))
}

fn diffuse_eval(_r: f32, _wi: Dir, wo: Dir) -> f32 {
    if wo[2] > 0.0 {
        DIFFUSE_ALBEDO * wo[2] / std::f32::consts::PI
    } else {
        0.0
    }
}

/// Two lobes: f·cos = 0.24 cos θ/π + 0.56 vMF_k(mirror) (upper hemisphere), sampled by
/// picking the cosine lobe with probability 0.3; the weight f·cos/pdf is then 0.8 wherever
/// both are defined.
fn two_lobe_fcos(r: f32, wi: Dir, wo: [f64; 3]) -> f64 {
    if wo[2] > 0.0 {
        0.24 * wo[2] / PI64 + 0.56 * vmf_pdf(mirror(wi), phong_k(r), wo)
    } else {
        0.0
    }
}

fn two_lobe_sample(r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
    let wo = if u[0] < 0.3 {
        cosine_dir([u[0] / 0.3, u[1]])
    } else {
        vmf_sample(mirror(wi), phong_k(r), [(u[0] - 0.3) / 0.7, u[1]])
    };
    if !(wo[2] > 0.0) {
        return None;
    }
    let pdf = 0.3 * wo[2] / PI64 + 0.7 * vmf_pdf(mirror(wi), phong_k(r), wo);
    Some((wo.map(|v| v as f32), (two_lobe_fcos(r, wi, wo) / pdf) as f32))
}

fn two_lobe_eval(r: f32, wi: Dir, wo: Dir) -> f32 {
    two_lobe_fcos(r, wi, d64(wo)) as f32
}

/// An anisotropic lobe fixed in the tangent frame: a Gaussian in the Lambert chart centred
/// on the mirror direction with standard deviations (0.25, 0.08) along (x, y), truncated to
/// the disk: f·cos(wo) = ρ N(chart(wo); chart(mirror), Σ). Sampled exactly in the chart
/// (weight ρ); samples beyond the disk fail.
const ANISO_SIGMA: [f64; 2] = [0.25, 0.08];

fn aniso_mean(wi: Dir) -> [f64; 2] {
    let m = mirror(wi).map(|v| v as f32);
    let p = LambertDisk.to_chart(m).unwrap();
    [p[0] as f64, p[1] as f64]
}

fn aniso_density(wi: Dir, p: [f64; 2]) -> f64 {
    let m = aniso_mean(wi);
    let (zx, zy) = ((p[0] - m[0]) / ANISO_SIGMA[0], (p[1] - m[1]) / ANISO_SIGMA[1]);
    (-0.5 * (zx * zx + zy * zy)).exp() / (2.0 * PI64 * ANISO_SIGMA[0] * ANISO_SIGMA[1])
}

fn aniso_sample(_r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
    let m = aniso_mean(wi);
    let rad = (-2.0 * (1.0 - u[0] as f64).max(1e-300).ln()).sqrt();
    let phi = 2.0 * PI64 * u[1] as f64;
    let p = [(m[0] + ANISO_SIGMA[0] * rad * phi.cos()) as f32, (m[1] + ANISO_SIGMA[1] * rad * phi.sin()) as f32];
    LambertDisk.to_dir(p).filter(|d| d[2] > 0.0).map(|d| (d, 0.6))
}

fn aniso_eval(_r: f32, wi: Dir, wo: Dir) -> f32 {
    match LambertDisk.to_chart(wo) {
        Some(p) if wo[2] > 0.0 => (0.6 * aniso_density(wi, [p[0] as f64, p[1] as f64])) as f32,
        _ => 0.0,
    }
}

// ---- Independent quadrature over the chart (polar midpoint rule on the disk). -----------

/// Points of the disk of radius √2 with their areas: a polar midpoint grid, aligned with
/// the boundary (the horizon), so a lobe cut by the horizon is integrated accurately.
fn disk_grid(nr: usize, na: usize) -> Vec<([f64; 2], f64)> {
    let rmax = std::f64::consts::SQRT_2;
    let (dr, da) = (rmax / nr as f64, 2.0 * PI64 / na as f64);
    let mut v = Vec::with_capacity(nr * na);
    for i in 0..nr {
        let r = (i as f64 + 0.5) * dr;
        for j in 0..na {
            let a = (j as f64 + 0.5) * da;
            v.push(([r * a.cos(), r * a.sin()], r * dr * da));
        }
    }
    v
}

/// The normalised lobe on the grid: (albedo, mean, covariance, ∫ p ln p).
struct Moments {
    albedo: f64,
    mean: [f64; 2],
    cov: [f64; 3],
    neg_entropy: f64,
}

fn lobe_on_grid(grid: &[([f64; 2], f64)], f: &dyn Fn([f64; 2]) -> f64) -> (Vec<f64>, Moments) {
    let vals: Vec<f64> = grid.iter().map(|(p, _)| f(*p)).collect();
    let a: f64 = grid.iter().zip(&vals).map(|((_, da), v)| v * da).sum();
    let (mut m, mut c, mut h) = ([0.0; 2], [0.0; 3], 0.0);
    for ((p, da), v) in grid.iter().zip(&vals) {
        let w = v * da / a;
        m[0] += w * p[0];
        m[1] += w * p[1];
    }
    for ((p, da), v) in grid.iter().zip(&vals) {
        let w = v * da / a;
        let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
        c[0] += w * dx * dx;
        c[1] += w * dx * dy;
        c[2] += w * dy * dy;
        if *v > 0.0 {
            h += w * (v / a).ln();
        }
    }
    (vals, Moments { albedo: a, mean: m, cov: c, neg_entropy: h })
}

/// KL(p‖q) by quadrature for a reference mixture q (covariance form, f64 evaluation).
fn kl_quadrature(grid: &[([f64; 2], f64)], vals: &[f64], mo: &Moments, q: &[Component]) -> f64 {
    let mut cross = 0.0;
    for ((p, da), v) in grid.iter().zip(vals) {
        if *v > 0.0 {
            cross += v / mo.albedo * da * pdf64(q, *p).max(1e-300).ln();
        }
    }
    mo.neg_entropy - cross
}

/// KL of the best single Gaussian (the moment match, which minimises KL(p‖·) over
/// Gaussians): ∫ p ln p + ln 2π + ½ ln det Σ + 1.
fn kl_moment_match(mo: &Moments) -> f64 {
    let det = mo.cov[0] * mo.cov[2] - mo.cov[1] * mo.cov[1];
    mo.neg_entropy + (2.0 * PI64).ln() + 0.5 * det.ln() + 1.0
}

fn moment_component(mo: &Moments, weight: f64) -> Component {
    Component { weight: weight as f32, mean: mo.mean.map(|v| v as f32), cov: mo.cov.map(|v| v as f32) }
}

/// KL(p‖q) by Monte Carlo with `n` exact lobe samples (independent of the fit's), with the
/// quadrature albedo A: the mean over attempts of (w/A)(ln(f/A) − ln q). (estimate, s.e.)
fn kl_monte_carlo(
    sample: &dyn Fn([f32; 3]) -> Option<(Dir, f32)>,
    eval: &dyn Fn(Dir) -> f32,
    albedo: f64,
    q: &LobeGmm,
    n: usize,
    seed: u64,
) -> (f64, f64) {
    let mut rng = chi2::Uniform::new(seed);
    let (mut s, mut s2) = (0.0, 0.0);
    for _ in 0..n {
        let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
        let Some((wo, w)) = sample(u) else { continue };
        let f = eval(wo) as f64;
        let lq = q.pdf_dir(&LambertDisk, wo) as f64;
        let t = w as f64 / albedo * ((f / albedo).ln() - lq.max(1e-300).ln());
        s += t;
        s2 += t * t;
    }
    let mean = s / n as f64;
    let var = (s2 / n as f64 - mean * mean) * n as f64 / (n as f64 - 1.0);
    (mean, (var / n as f64).sqrt())
}

/// The bound of the KL tests. The fit keeps the first reduced candidate within
/// `kl_tolerance` of the full K-component EM fit (validation estimates, standard error
/// `kl_se`), and the full fit maximises the weighted likelihood over a family containing the
/// reference mixture q_ref (a moment-matched single Gaussian, which minimises KL(p‖·) over
/// Gaussians, or a per-lobe moment match), so up to estimation error
/// KL(p‖fit) ≤ KL(p‖q_ref) + tolerance. The estimation error of a maximum-likelihood fit of
/// d = 6K − 1 free parameters on N samples is ≲ (d + 4√(2d))/(2N) (the χ²_d quantile of
/// 2N·KL, Wilks); the validation noise of the selection is 3·kl_se; the Monte Carlo
/// estimate itself gets 3 of its standard errors.
fn kl_bound(kl_ref: f64, config: &TableConfig, bin: &BinFit, se_test: f64) -> f64 {
    let d = (6 * config.max_components - 1) as f64;
    let n = config.fit_samples as f64;
    kl_ref
        + config.kl_tolerance as f64
        + (d + 4.0 * (2.0 * d).sqrt()) / (2.0 * n)
        + 3.0 * bin.kl_se as f64
        + 3.0 * se_test
}

fn small_config(theta_bins: usize, roughness: Vec<f32>) -> TableConfig {
    TableConfig { theta_bins, roughness, fit_samples: 8192, validation_samples: 8192, ..TableConfig::default() }
}

fn chart_of(d: [f64; 2]) -> Dir {
    LambertDisk.to_dir([d[0] as f32, d[1] as f32]).unwrap_or([0.0, 0.0, -1.0])
}

#[test]
fn cosine_lobe_fit_is_within_the_bound_and_albedo_is_exact() {
    let config = small_config(6, vec![0.0]);
    let table = BsdfTable::fit(&config, diffuse_sample, diffuse_eval).unwrap();
    let grid = disk_grid(400, 800);
    for t in [0, 2, 5] {
        let wi = table.bin_direction(0, t);
        let bin = table.bin(0, 0, t);
        // Every cosine sample is valid with weight ρ: the estimate is exact.
        assert!((bin.albedo - DIFFUSE_ALBEDO).abs() < 1e-5, "albedo {}", bin.albedo);
        let (_, mo) = lobe_on_grid(&grid, &|p| diffuse_eval(0.0, wi, chart_of(p)) as f64);
        assert!((mo.albedo - DIFFUSE_ALBEDO as f64).abs() < 1e-4, "quadrature albedo {}", mo.albedo);
        let kl_mm = kl_moment_match(&mo);
        let (kl, se) = kl_monte_carlo(
            &|u| diffuse_sample(0.0, wi, u),
            &|wo| diffuse_eval(0.0, wi, wo),
            mo.albedo,
            &bin.mixture,
            100_000,
            77 + t as u64,
        );
        let bound = kl_bound(kl_mm, &config, bin, se);
        println!(
            "cosine θ bin {t}: {} components, KL {kl:.4} ± {se:.4} (validation {:.4}), single Gaussian {kl_mm:.4}, bound {bound:.4}",
            bin.mixture.len(),
            bin.kl
        );
        assert!(kl < bound, "θ bin {t}: KL {kl} ≥ {bound}");
        // The fit's own validation estimate agrees with the independent one.
        assert!((kl - bin.kl as f64).abs() < 4.0 * (se + bin.kl_se as f64) + 1e-3);
    }
}

#[test]
fn phong_lobe_fits_within_the_bound_with_the_right_albedo() {
    let config = small_config(8, vec![0.1, 0.25, 0.5]);
    let table = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
    let grid = disk_grid(1000, 2000);
    for (row, &r) in config.roughness.iter().enumerate() {
        for t in [0, 4, 7] {
            let wi = table.bin_direction(0, t);
            let bin = table.bin(row, 0, t);
            let (_, mo) = lobe_on_grid(&grid, &|p| phong_eval(r, wi, chart_of(p)) as f64);
            // Albedo: ρ × the vMF mass above the tangent plane. At normal incidence it is
            // ρ(1 − e^{−k})/(1 − e^{−2k}) in closed form, elsewhere the quadrature.
            let k = phong_k(r);
            let want = if t == 0 && wi[2] > 0.9999 {
                PHONG_ALBEDO * (1.0 - (-k).exp()) / (1.0 - (-2.0 * k).exp())
            } else {
                mo.albedo
            };
            // Binomial error of ρ·(fraction of valid samples) over all the bin's samples.
            let n = (config.fit_samples + config.validation_samples) as f64;
            let pv = (want / PHONG_ALBEDO).min(1.0);
            let sigma = PHONG_ALBEDO * (pv * (1.0 - pv) / n).sqrt();
            assert!(
                (bin.albedo as f64 - want).abs() < 4.0 * sigma + 2e-3 * want,
                "r {r}, θ bin {t}: albedo {} vs {want} (σ {sigma})",
                bin.albedo
            );
            let (kl, se) = kl_monte_carlo(
                &|u| phong_sample(r, wi, u),
                &|wo| phong_eval(r, wi, wo),
                mo.albedo,
                &bin.mixture,
                100_000,
                3 + t as u64,
            );
            let kl_mm = kl_moment_match(&mo);
            let bound = kl_bound(kl_mm, &config, bin, se);
            println!(
                "phong r {r} θ bin {t}: {} comp., albedo {:.4} ({want:.4}), KL {kl:.4} ± {se:.4}, single Gaussian {kl_mm:.4}, bound {bound:.4}",
                bin.mixture.len(),
                bin.albedo
            );
            assert!(kl < bound, "r {r}, θ bin {t}: KL {kl} ≥ {bound}");
        }
    }
}

#[test]
fn two_lobes_are_fitted_with_several_components() {
    let config = small_config(4, vec![0.2]);
    let table = BsdfTable::fit(&config, two_lobe_sample, two_lobe_eval).unwrap();
    let grid = disk_grid(1000, 2000);
    for t in [0, 2] {
        let wi = table.bin_direction(0, t);
        let bin = table.bin(0, 0, t);
        let (vals, mo) = lobe_on_grid(&grid, &|p| two_lobe_eval(0.2, wi, chart_of(p)) as f64);
        // Reference: each lobe's own moment match, weighted by its share of the albedo.
        let (_, md) = lobe_on_grid(&grid, &|p| diffuse_eval(0.0, wi, chart_of(p)) as f64);
        let (_, ms) = lobe_on_grid(&grid, &|p| phong_eval(0.2, wi, chart_of(p)) as f64);
        let (ad, as_) = (0.24 / DIFFUSE_ALBEDO as f64 * md.albedo, 0.56 / PHONG_ALBEDO * ms.albedo);
        let reference = [moment_component(&md, ad / (ad + as_)), moment_component(&ms, as_ / (ad + as_))];
        let kl_ref = kl_quadrature(&grid, &vals, &mo, &reference);
        let kl_mm = kl_moment_match(&mo);
        let (kl, se) = kl_monte_carlo(
            &|u| two_lobe_sample(0.2, wi, u),
            &|wo| two_lobe_eval(0.2, wi, wo),
            mo.albedo,
            &bin.mixture,
            100_000,
            11,
        );
        let bound = kl_bound(kl_ref, &config, bin, se);
        println!(
            "two lobes θ bin {t}: {} comp., KL {kl:.4} ± {se:.4}, per-lobe reference {kl_ref:.4}, single Gaussian {kl_mm:.4}, bound {bound:.4}",
            bin.mixture.len()
        );
        assert!(kl_ref < kl_mm, "the reference should beat one Gaussian");
        assert!(kl < bound, "θ bin {t}: KL {kl} ≥ {bound}");
        // One Gaussian cannot represent two lobes: the criterion must keep more.
        assert!(bin.mixture.len() >= 2);
        assert!(kl < kl_mm - 3.0 * se, "no better than one Gaussian: {kl} vs {kl_mm}");
        assert!((bin.albedo as f64 / mo.albedo - 1.0).abs() < 0.02, "albedo {} vs {}", bin.albedo, mo.albedo);
    }
}

#[test]
fn anisotropic_lobe_with_phi_bins() {
    let config = TableConfig { phi_bins: 8, ..small_config(4, vec![0.0]) };
    let table = BsdfTable::fit(&config, aniso_sample, aniso_eval).unwrap();
    let grid = disk_grid(600, 1200);
    for (p, t) in [(0, 1), (1, 2), (3, 3), (6, 2)] {
        let wi = table.bin_direction(p, t);
        let bin = table.bin(0, p, t);
        let (vals, mo) = lobe_on_grid(&grid, &|x| aniso_eval(0.0, wi, chart_of(x)) as f64);
        // The lobe is a Gaussian G cut by the disk D: KL(p‖G) = −ln P(D), P(D) = A/ρ.
        let m = aniso_mean(wi);
        let g = Component {
            weight: 1.0,
            mean: m.map(|v| v as f32),
            cov: [(ANISO_SIGMA[0] * ANISO_SIGMA[0]) as f32, 0.0, (ANISO_SIGMA[1] * ANISO_SIGMA[1]) as f32],
        };
        let kl_g = kl_quadrature(&grid, &vals, &mo, &[g]);
        assert!((kl_g + (mo.albedo / 0.6).ln()).abs() < 1e-3, "{kl_g} vs −ln P(D) {}", -(mo.albedo / 0.6).ln());
        let (kl, se) = kl_monte_carlo(
            &|u| aniso_sample(0.0, wi, u),
            &|wo| aniso_eval(0.0, wi, wo),
            mo.albedo,
            &bin.mixture,
            100_000,
            5,
        );
        let bound = kl_bound(kl_g.min(kl_moment_match(&mo)), &config, bin, se);
        println!("aniso φ bin {p} θ bin {t}: {} comp., KL {kl:.4} ± {se:.4}, bound {bound:.4}", bin.mixture.len());
        assert!(kl < bound, "φ bin {p}, θ bin {t}: KL {kl} ≥ {bound}");
    }
    // Looking up at a bin centre gives that bin's mixture unrotated (up to the rounding of
    // φ); in between, the nearest bin rotated by the residual angle.
    let wi = table.bin_direction(3, 2);
    let lobe = table.lookup(0.0, wi).unwrap();
    let want = table.bin(0, 3, 2).mixture;
    for i in 0..want.len() {
        for d in 0..2 {
            assert!((lobe.mixture.mean(i)[d] - want.mean(i)[d]).abs() < 1e-5);
        }
    }
}

/// Weighted mean direction of a mixture's components (through the chart).
fn mean_direction(m: &LobeGmm) -> [f64; 3] {
    let mut d = [0.0; 3];
    for c in m.components() {
        let v = LambertDisk.to_dir(c.mean).unwrap_or([0.0; 3]);
        for k in 0..3 {
            d[k] += c.weight as f64 * v[k] as f64;
        }
    }
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    d.map(|v| v / l)
}

#[test]
fn lookups_follow_the_mirror_direction_and_interpolate_rows() {
    let config = small_config(12, vec![0.1, 0.2, 0.4]);
    let table = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
    // Rotation: at the centre θ = 33.75° of θ bin 4 and any φ, the lookup is the bin's
    // mixture rotated by φ, and the narrow lobe's mixture points to the mirror direction
    // (within 1.5°: the lobe's mean in the chart is not exactly the mirror's chart point).
    let t = 33.75f32.to_radians();
    let bin = table.bin(0, 0, 4).mixture;
    for phi in [0.0f32, 0.7, 2.0, -2.5, 3.1] {
        let wi = [t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos()];
        let lobe = table.lookup(0.1, wi).unwrap();
        let rotated = bin.rotated(phi);
        for (a, b) in lobe.mixture.components().zip(rotated.components()) {
            assert!((a.weight - b.weight).abs() < 1e-6);
            for d in 0..2 {
                assert!((a.mean[d] - b.mean[d]).abs() < 1e-5, "φ {phi}");
            }
        }
        let m = mean_direction(&lobe.mixture);
        let want = mirror(wi);
        let cos = m[0] * want[0] + m[1] * want[1] + m[2] * want[2];
        assert!(cos > 1.5f64.to_radians().cos(), "φ {phi}: mean direction {m:?} vs mirror {want:?}");
    }
    assert!(table.lookup(0.1, [0.6, 0.0, -0.8]).is_none());
    assert!(table.lookup(0.1, [f32::NAN, 0.0, 1.0]).is_none());
    // Every bin's own direction finds that bin (at φ = 0 no rotation is applied).
    for t in 0..config.theta_bins {
        let lobe = table.lookup(0.2, table.bin_direction(0, t)).unwrap();
        assert_eq!(lobe.mixture, table.bin(1, 0, t).mixture, "θ bin {t}");
    }
    // At the rows themselves the lookup is the row's bin; beyond them it is clamped.
    let wi = table.bin_direction(0, 3);
    for (row, r) in [(0, 0.1f32), (1, 0.2), (2, 0.4), (0, 0.01), (2, 0.9)] {
        let lobe = table.lookup(r, wi).unwrap();
        assert_eq!(lobe.mixture, table.bin(row, 0, 3).mixture.rotated(0.0), "r {r}");
        assert_eq!(lobe.albedo, table.bin(row, 0, 3).albedo);
    }
    // Between rows: a valid, normalised mixture, close to the lobe at that roughness.
    let grid = disk_grid(1000, 2000);
    for (r, lo, hi) in [(0.15f32, 0, 1), (0.3, 1, 2)] {
        let lobe = table.lookup(r, wi).unwrap();
        let m = &lobe.mixture;
        assert!(!m.is_empty() && m.len() <= MAX_LOBE_COMPONENTS);
        let wsum: f32 = (0..m.len()).map(|i| m.weight(i)).sum();
        assert!((wsum - 1.0).abs() < 1e-5);
        for c in m.components() {
            assert!(c.weight > 0.0 && c.cov[0] > 0.0 && c.cov[0] * c.cov[2] - c.cov[1] * c.cov[1] > 0.0);
        }
        // The density integrates to one over the plane (midpoint rule over [−4, 4]², which
        // holds every component's mass: the table's lobes lie within the disk of radius √2).
        let h = 0.004f64;
        let mut mass = 0.0;
        for i in 0..2000 {
            for j in 0..2000 {
                let p = [-4.0 + (i as f64 + 0.5) * h, -4.0 + (j as f64 + 0.5) * h];
                mass += m.pdf([p[0] as f32, p[1] as f32]) as f64 * h * h;
            }
        }
        assert!((mass - 1.0).abs() < 1e-3, "r {r}: mass {mass}");
        let (b0, b1) = (table.bin(lo, 0, 3), table.bin(hi, 0, 3));
        let f = (r - config.roughness[lo]) / (config.roughness[hi] - config.roughness[lo]);
        assert!((lobe.albedo - ((1.0 - f) * b0.albedo + f * b1.albedo)).abs() < 1e-6);
        // Interpolating serves an intermediate roughness better than either neighbour row.
        let (_, mo) = lobe_on_grid(&grid, &|p| phong_eval(r, wi, chart_of(p)) as f64);
        let kl_of = |q: &LobeGmm| {
            kl_monte_carlo(&|u| phong_sample(r, wi, u), &|wo| phong_eval(r, wi, wo), mo.albedo, q, 50_000, 8)
        };
        let (kl_i, se_i) = kl_of(m);
        let (kl_0, _) = kl_of(&b0.mixture);
        let (kl_1, _) = kl_of(&b1.mixture);
        println!("r {r}: KL interpolated {kl_i:.4} ± {se_i:.4}, rows {kl_0:.4} / {kl_1:.4}");
        assert!(kl_i < kl_0.min(kl_1), "r {r}: interpolation no better than a row");
    }
    // Continuity: just past a row (t = 1e−3 of the way to the next) the mixture is close to
    // the row's in total variation, ∫|a − b| = E_b|1 − a/b| (Monte Carlo over samples of b).
    let near = table.lookup(0.1 + 1e-4, wi).unwrap().mixture;
    let row = table.bin(0, 0, 3).mixture;
    let mut rng = chi2::Uniform::new(4);
    let n = 20_000;
    let tv: f64 = (0..n)
        .filter_map(|_| row.sample([rng.next_f32(), rng.next_f32(), rng.next_f32()]))
        .map(|p| (1.0 - near.pdf(p) as f64 / row.pdf(p) as f64).abs())
        .sum::<f64>()
        / n as f64;
    assert!(tv < 5e-3, "total variation {tv}");
}

#[test]
fn chi2_sampling_looked_up_mixtures() {
    let phong = BsdfTable::fit(&small_config(6, vec![0.15, 0.3]), phong_sample, phong_eval).unwrap();
    let diffuse = BsdfTable::fit(&small_config(3, vec![0.0]), diffuse_sample, diffuse_eval).unwrap();
    let aniso =
        BsdfTable::fit(&TableConfig { phi_bins: 6, ..small_config(3, vec![0.0]) }, aniso_sample, aniso_eval).unwrap();
    let t = 50f32.to_radians();
    let wi = [t.sin() * 1.3f32.cos(), t.sin() * 1.3f32.sin(), t.cos()];
    let cases = [
        ("phong interpolated, rotated", phong.lookup(0.2, wi).unwrap().mixture),
        ("diffuse", diffuse.lookup(0.0, wi).unwrap().mixture),
        ("anisotropic, residual rotation", aniso.lookup(0.0, wi).unwrap().mixture),
    ];
    for (name, m) in cases {
        let cfg = chi2::Config { res_x: 80, res_y: 40, test_count: 3, ..chi2::Config::default() };
        let r = chi2::test_directions(&cfg, |u| m.sample_dir(&LambertDisk, u), |d| m.pdf_dir(&LambertDisk, d) as f64)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        println!("{name}: {} components, valid fraction {:.4}", m.len(), r.valid_fraction);
        assert!(r.valid_fraction > 0.8, "{name}");
    }
}

#[test]
fn mixture_lerp_interpolates_between_valid_endpoints() {
    let a = LobeGmm::from_components(&[
        Component { weight: 0.5, mean: [0.2, 0.1], cov: [0.02, 0.005, 0.01] },
        Component { weight: 0.3, mean: [-0.4, 0.3], cov: [0.05, 0.0, 0.05] },
        Component { weight: 0.2, mean: [0.0, -0.6], cov: [0.01, -0.002, 0.03] },
    ])
    .unwrap();
    let b = LobeGmm::from_components(&[
        Component { weight: 0.6, mean: [0.25, 0.15], cov: [0.03, 0.004, 0.02] },
        Component { weight: 0.4, mean: [-0.3, 0.2], cov: [0.08, 0.01, 0.06] },
    ])
    .unwrap();
    for (x, y) in [(a, b), (b, a)] {
        let l = MixtureLerp::new(&x, &y).unwrap();
        assert_eq!(l.len(), 3);
        let mut rng = chi2::Uniform::new(1);
        for _ in 0..2000 {
            let p = [rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 2.0 - 1.0];
            for (t, want) in [(0.0, x.pdf(p)), (1.0, y.pdf(p))] {
                let got = l.at(t).pdf(p);
                assert!((got - want).abs() <= 1e-5 * want + 1e-7, "t {t}: {got} vs {want}");
            }
        }
        for t in [0.1f32, 0.5, 0.9] {
            let m = l.at(t);
            let w: f32 = (0..m.len()).map(|i| m.weight(i)).sum();
            assert!((w - 1.0).abs() < 1e-6);
            for c in m.components() {
                assert!(c.cov[0] > 0.0 && c.cov[0] * c.cov[2] - c.cov[1] * c.cov[1] > 0.0);
            }
        }
        // The nearest components are paired: the two lobes near (0.2, 0.1) travel together.
        let half = l.at(0.5);
        assert!(half.components().any(|c| (c.mean[0] - 0.225).abs() < 1e-4 && (c.mean[1] - 0.125).abs() < 1e-4));
    }
    assert!(MixtureLerp::new(&LobeGmm::new(), &a).is_none());
}

#[test]
fn fitting_is_deterministic_and_independent_of_threads() {
    let config = TableConfig { fit_samples: 2048, validation_samples: 1024, ..small_config(3, vec![0.2, 0.4]) };
    let a = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = pool.install(|| BsdfTable::fit(&config, phong_sample, phong_eval).unwrap());
    assert_eq!(a, b);
    let c = BsdfTable::fit(&TableConfig { seed: 1, ..config.clone() }, phong_sample, phong_eval).unwrap();
    assert_ne!(a, c);
}

#[test]
fn invalid_configurations_are_refused() {
    let ok = TableConfig::default();
    for bad in [
        TableConfig { theta_bins: 0, ..ok.clone() },
        TableConfig { phi_bins: 5000, ..ok.clone() },
        TableConfig { roughness: vec![], ..ok.clone() },
        TableConfig { roughness: vec![0.2, 0.1], ..ok.clone() },
        TableConfig { roughness: vec![0.1, f32::NAN], ..ok.clone() },
        TableConfig { max_components: 9, ..ok.clone() },
        TableConfig { max_components: 0, ..ok.clone() },
        TableConfig { fit_samples: 3, ..ok.clone() },
        TableConfig { em_iterations: 0, ..ok.clone() },
        TableConfig { kl_tolerance: -1.0, ..ok.clone() },
    ] {
        assert!(matches!(BsdfTable::fit(&bad, phong_sample, phong_eval), Err(TableError::Config(_))), "{bad:?}");
    }
}

#[test]
fn a_lobe_without_upper_mass_gives_empty_bins() {
    // Pure transmission: every sample below the tangent plane.
    let config = TableConfig { fit_samples: 256, validation_samples: 256, ..small_config(2, vec![0.0]) };
    let table = BsdfTable::fit(&config, |_, _, u| Some(([0.0, 0.6, -0.8], 1.0 + u[0])), |_, _, _| 0.0).unwrap();
    assert!(table.bins().iter().all(|b| b.mixture.is_empty() && b.albedo == 0.0));
    assert!(table.lookup(0.0, [0.0, 0.0, 1.0]).is_none());
    // Failed samples count in the albedo: half the attempts fail here.
    let table = BsdfTable::fit(
        &config,
        |r, wi, u| if u[2] < 0.5 { diffuse_sample(r, wi, u) } else { None },
        |r, wi, wo| 0.5 * diffuse_eval(r, wi, wo),
    )
    .unwrap();
    let a = table.bin(0, 0, 0).albedo;
    // Binomial: 512 attempts, success 1/2, weight 0.7: σ = 0.7·√(1/4/512) ≈ 0.015.
    assert!((a - 0.35).abs() < 0.06, "{a}");
}

fn tiny_table() -> BsdfTable {
    let config = TableConfig { fit_samples: 1024, validation_samples: 512, ..small_config(3, vec![0.2, 0.3]) };
    BsdfTable::fit(&config, two_lobe_sample, two_lobe_eval).unwrap().with_key("two-lobe r=0.2..0.3")
}

/// Recomputes the trailing checksum after an edit, so that the other checks are reached.
fn reseal(mut bytes: Vec<u8>) -> Vec<u8> {
    let n = bytes.len() - 8;
    let h = fnv1a64(&bytes[..n]);
    bytes[n..].copy_from_slice(&h.to_le_bytes());
    bytes
}

#[test]
fn tables_round_trip_and_corrupt_data_is_refused() {
    let table = tiny_table();
    let bytes = table.to_bytes();
    let back = BsdfTable::from_bytes(&bytes).unwrap();
    assert_eq!(back, table);
    assert_eq!(back.key(), "two-lobe r=0.2..0.3");
    // Every truncation is refused.
    for n in 0..bytes.len() {
        assert!(BsdfTable::from_bytes(&bytes[..n]).is_err(), "truncated to {n}");
    }
    // Any flipped bit is caught by the checksum.
    for i in (0..bytes.len()).step_by(7) {
        let mut b = bytes.clone();
        b[i] ^= 0x10;
        assert!(matches!(BsdfTable::from_bytes(&b), Err(TableError::Format(_))), "byte {i}");
    }
    // Trailing data, another version, a bad magic: refused even with a valid checksum.
    let mut longer = bytes.clone();
    longer.insert(bytes.len() - 8, 0);
    assert!(BsdfTable::from_bytes(&reseal(longer)).is_err());
    let mut v2 = bytes.clone();
    v2[8] = 2;
    let e = BsdfTable::from_bytes(&reseal(v2)).unwrap_err();
    assert!(e.to_string().contains("version"), "{e}");
    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert!(BsdfTable::from_bytes(&magic).is_err());
    // A component with a non-positive-definite precision, resealed: refused on validation.
    let first_bin = 8 + 4 + 8 * 4 + 8 + 4 + 8 + 4 * 2 + 4 + table.key().len();
    assert!(bytes[first_bin] > 0, "the first bin has components");
    let mut bad = bytes.clone();
    let prec_xx = first_bin + 1 + 12 + 12;
    bad[prec_xx..prec_xx + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
    let e = BsdfTable::from_bytes(&reseal(bad)).unwrap_err();
    assert!(e.to_string().contains("positive definite"), "{e}");
    // Through a file.
    let dir = std::env::temp_dir().join(format!("pathguide-bsdftable-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("t.pgbt");
    table.save(&f).unwrap();
    assert_eq!(BsdfTable::load(&f).unwrap(), table);
    assert!(matches!(BsdfTable::load(&dir.join("missing.pgbt")), Err(TableError::Io(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_store_caches_in_memory_and_on_disk() {
    let dir = std::env::temp_dir().join(format!("pathguide-bsdfstore-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let fits = AtomicUsize::new(0);
    let config = TableConfig { fit_samples: 512, validation_samples: 256, ..small_config(2, vec![0.2]) };
    let sample = |r: f32, wi: Dir, u: [f32; 3]| {
        fits.fetch_add(1, Ordering::Relaxed);
        phong_sample(r, wi, u)
    };
    let store = TableStore::with_dir(&dir);
    let (a, s) = store.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
    assert_eq!(s, TableSource::Fitted);
    let calls = fits.load(Ordering::Relaxed);
    assert!(calls > 0);
    let (b, s) = store.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
    assert_eq!(s, TableSource::Memory);
    assert!(Arc::ptr_eq(&a, &b));
    // A new store (a new process) reads the file: no sampling.
    let store2 = TableStore::with_dir(&dir);
    let (c, s) = store2.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
    assert_eq!(s, TableSource::Disk);
    assert_eq!(*c, *a);
    assert_eq!(fits.load(Ordering::Relaxed), calls);
    // Another key or configuration is another table.
    let (_, s) = store2.get_or_fit("phong r=0.3", &config, sample, phong_eval).unwrap();
    assert_eq!(s, TableSource::Fitted);
    let other = TableConfig { seed: 9, ..config.clone() };
    assert_ne!(TableStore::file_for(&dir, "phong r=0.2", &config), TableStore::file_for(&dir, "phong r=0.2", &other));
    // A corrupt file is refitted and rewritten.
    let f = TableStore::file_for(&dir, "phong r=0.2", &config);
    let mut bytes = std::fs::read(&f).unwrap();
    let n = bytes.len() / 2;
    bytes[n] ^= 1;
    std::fs::write(&f, &bytes).unwrap();
    let (d, s) = TableStore::with_dir(&dir).get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
    assert_eq!(s, TableSource::Fitted);
    assert_eq!(*d, *a);
    assert_eq!(BsdfTable::load(&f).unwrap(), *a);
    // In memory only.
    let mem = TableStore::in_memory();
    assert_eq!(mem.get_or_fit("x", &config, sample, phong_eval).unwrap().1, TableSource::Fitted);
    assert_eq!(mem.get_or_fit("x", &config, sample, phong_eval).unwrap().1, TableSource::Memory);
    std::fs::remove_dir_all(&dir).unwrap();
}
