//! Tests of every BSDF family: χ² goodness of fit of `sample` against `pdf` (smooth lobes), the
//! sample weight against eval / pdf, energy (white furnace / albedo ≤ 1 against independent
//! quadratures of `eval`), reciprocity and parameter handling.

use super::*;
use crate::error::Location;
use crate::math::{reflect, sqr, PI};
use crate::scene::properties::Value;
use crate::spectrum;
use chi2::{test_directions, Config, Uniform};
use std::sync::Arc;

const UV: Vec2 = Vec2::ZERO;
const RAD: TransportMode = TransportMode::Radiance;
const IMP: TransportMode = TransportMode::Importance;

fn props(plugin: &str, params: &[(&str, Value)]) -> Properties {
    let mut p = Properties::new(plugin, Location::default());
    for (name, v) in params {
        p.set(*name, v.clone(), None).unwrap();
    }
    p
}

fn make(plugin: &str, params: &[(&str, Value)]) -> Bsdf {
    let p = props(plugin, params);
    let b = Bsdf::from_props(&p).unwrap_or_else(|e| panic!("{plugin}: {e}"));
    p.check_unused().unwrap();
    b
}

fn f(v: f32) -> Value {
    Value::Float(v as f64)
}
fn st(v: &str) -> Value {
    Value::String(v.to_string())
}
fn rgb(r: f32, g: f32, b: f32) -> Value {
    Value::Rgb(Rgb::new(r, g, b))
}

/// A direction at polar angle `theta` (degrees) and azimuth `phi` (degrees).
fn dir(theta: f32, phi: f32) -> Vec3 {
    let (t, p) = (theta.to_radians(), phi.to_radians());
    Vec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
}

/// Normal, 45° and grazing (85°) incidence.
fn wis() -> [Vec3; 3] {
    [Vec3::Z, dir(45.0, 30.0), dir(85.0, 200.0)]
}

fn flipz(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.y, -v.z)
}

/// χ² test of the smooth lobes of `b` at `wi`: samples of delta lobes are discarded, so the
/// pdf must integrate to the probability of choosing a smooth lobe.
///
/// The histogram is taken in a rotated frame (solid angle is preserved, so the test is the same)
/// whose pole is perpendicular to the plane of incidence: every reflection / refraction lobe
/// centre then lies on the histogram's equator, where the (φ, cos θ) cells resolve narrow lobes,
/// instead of at its poles, where a near-specular lobe would fall within one sliver of cos θ. The
/// shading normal maps to φ = 0, so the horizon (the pdf's discontinuity) is the cell boundary
/// φ = ±π/2.
fn chi2_smooth(name: &str, b: &Bsdf, wi: Vec3, mode: TransportMode, test_count: usize) {
    let horiz = Vec3::new(wi.x, wi.y, 0.0);
    let hz = if horiz.length() > 1e-4 { Vec3::Z.cross(horiz).normalize() } else { Vec3::Y };
    let hx = Vec3::Z;
    let hy = hz.cross(hx);
    let to_h = |d: Vec3| Vec3::new(d.dot(hx), d.dot(hy), d.dot(hz));
    let from_h = |d: Vec3| hx * d.x + hy * d.y + hz * d.z;
    let integral_tolerance = 2e-3;
    let cfg = Config { sample_count: 300_000, test_count, integral_tolerance, ..Config::default() };
    let r = test_directions(
        &cfg,
        |u| {
            let s = b.sample(mode, UV, wi, u[0], Vec2::new(u[1], u[2]))?;
            if s.lobe & flags::DELTA != 0 {
                return None;
            }
            Some(to_h(s.wo.normalize()).to_array())
        },
        |d| b.pdf(mode, UV, wi, from_h(Vec3::from_array(d))) as f64,
    );
    if let Err(e) = r {
        panic!("{name} wi {wi}: {e}");
    }
}

/// For smooth-lobe samples: `pdf` equals `pdf()` at the sampled direction and the weight equals
/// eval / pdf there (relative 1e-3); `eval_pdf` agrees with `eval` and `pdf`.
fn check_weights(name: &str, b: &Bsdf, wi: Vec3, mode: TransportMode, n: usize) -> usize {
    let mut rng = Uniform::new(0xabc);
    let mut smooth = 0;
    for _ in 0..n {
        let (u1, u2) = (rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32()));
        let Some(s) = b.sample(mode, UV, wi, u1, u2) else {
            continue;
        };
        assert!((s.wo.length() - 1.0).abs() < 1e-3, "{name}: |wo| = {}", s.wo.length());
        assert!(s.weight.min_element() >= 0.0, "{name}: negative weight {}", s.weight);
        if s.lobe & flags::DELTA != 0 {
            continue;
        }
        smooth += 1;
        let (v, p) = b.eval_pdf(mode, UV, wi, s.wo);
        let (v2, p2) = (b.eval(mode, UV, wi, s.wo), b.pdf(mode, UV, wi, s.wo));
        assert!((v - v2).abs().max_element() <= 1e-6 * (1.0 + v.max_element()), "{name}: eval_pdf {v} vs eval {v2}");
        assert!((p - p2).abs() <= 1e-6 * (1.0 + p), "{name}: eval_pdf {p} vs pdf {p2}");
        assert!(p > 0.0, "{name} wi {wi}: sampled wo {} has pdf() = 0 (sample pdf {})", s.wo, s.pdf);
        assert!((s.pdf - p).abs() <= 1e-3 * p, "{name} wi {wi} wo {}: sample pdf {} vs pdf() {p}", s.wo, s.pdf);
        let w = v / p;
        let tol = 1e-3 * w.max_element().max(s.weight.max_element()) + 1e-7;
        assert!(
            (s.weight - w).abs().max_element() <= tol,
            "{name} wi {wi} wo {}: weight {} vs eval/pdf {w}",
            s.wo,
            s.weight
        );
    }
    smooth
}

/// Mean and standard error of the sample weights (the directional albedo, delta lobes included).
fn albedo_sampled(b: &Bsdf, wi: Vec3, mode: TransportMode, n: usize) -> (Rgb, Rgb) {
    let mut rng = Uniform::new(0x1234);
    let (mut sum, mut sum2) = (Rgb::ZERO, Rgb::ZERO);
    for _ in 0..n {
        let (u1, u2) = (rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32()));
        let w = b.sample(mode, UV, wi, u1, u2).map_or(Rgb::ZERO, |s| s.weight);
        sum += w;
        sum2 += w * w;
    }
    let mean = sum / n as f32;
    let var = (sum2 / n as f32 - mean * mean).max(Rgb::ZERO);
    (mean, (var / n as f32).powf(0.5))
}

/// Tolerances of the albedo comparisons: 4 standard errors of the sampled estimate (a false
/// failure rate of ~6e-5 per channel) plus 2e-3 (3e-3 with transmission) for the quadrature's
/// own discretisation error for narrow or grazing lobes (on a diffuse lobe these grids are
/// exact to < 1e-5, see the diffuse furnace).
///
/// ∫ eval dωo over the sphere by midpoint quadrature in the half-vector domain, where the lobes
/// of microfacet models are concentrated near the pole (cells with z = 1 − t², uniform t).
/// Reflection uses dωo/dωh = 4 |wo·h|; transmission (relative IOR `eta` inside/outside, 0 for
/// none) uses dωo/dωh = (wi·h + η' wo·h)² / (η'² |wo·h|) with η' the far-side relative IOR.
fn albedo_quadrature_h(b: &Bsdf, wi: Vec3, mode: TransportMode, eta: f32, nt: usize, nphi: usize) -> Rgb {
    let mut total = glam::DVec3::ZERO;
    let up = if wi.z >= 0.0 { 1.0 } else { -1.0 };
    for j in 0..nt {
        let (t0, t1) = (j as f64 / nt as f64, (j + 1) as f64 / nt as f64);
        let tm = 0.5 * (t0 + t1);
        let z = 1.0 - tm * tm;
        let dz = t1 * t1 - t0 * t0;
        let sz = (1.0 - z * z).max(0.0).sqrt();
        for i in 0..nphi {
            let phi = (i as f64 + 0.5) / nphi as f64 * 2.0 * std::f64::consts::PI;
            let h = Vec3::new((sz * phi.cos()) as f32, (sz * phi.sin()) as f32, z as f32);
            let dwh = dz * 2.0 * std::f64::consts::PI / nphi as f64;
            // Reflection.
            // Only microfacets facing wi contribute (both lobes; G1(wi, h) = 0 otherwise), and
            // each wo has exactly one such half vector.
            if wi.dot(h) * wi.z <= 0.0 {
                continue;
            }
            let wo = reflect(wi, h);
            if wo.z * up > 0.0 {
                let jac = 4.0 * wo.dot(h).abs();
                total += (b.eval(mode, UV, wi, wo) * jac).as_dvec3() * dwh;
            }
            // Transmission.
            if eta > 0.0 {
                let (_, cos_t, eta_it, eta_ti) = fresnel::fresnel_dielectric(wi.dot(h), eta);
                if cos_t != 0.0 {
                    let wo = fresnel::refract(wi, h, cos_t, eta_ti);
                    if wo.z * up < 0.0 {
                        let d_o = wo.dot(h);
                        let jac = sqr(wi.dot(h) + eta_it * d_o) / (eta_it * eta_it * d_o.abs());
                        total += (b.eval(mode, UV, wi, wo) * jac).as_dvec3() * dwh;
                    }
                }
            }
        }
    }
    total.as_vec3()
}

/// ∫ eval dωo over the sphere by stratified uniform-sphere Monte Carlo; returns mean and a
/// (conservative, unstratified) standard error.
fn albedo_uniform(b: &Bsdf, wi: Vec3, mode: TransportMode, n_side: usize) -> (Rgb, Rgb) {
    let mut rng = Uniform::new(99);
    let (mut sum, mut sum2) = (glam::DVec3::ZERO, glam::DVec3::ZERO);
    let n = n_side * n_side;
    for j in 0..n_side {
        for i in 0..n_side {
            let u = (i as f32 + rng.next_f32()) / n_side as f32;
            let v = (j as f32 + rng.next_f32()) / n_side as f32;
            let z = 1.0 - 2.0 * u;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = 2.0 * PI * v;
            let wo = Vec3::new(r * phi.cos(), r * phi.sin(), z);
            let x = (b.eval(mode, UV, wi, wo) * (4.0 * PI)).as_dvec3();
            sum += x;
            sum2 += x * x;
        }
    }
    let mean = sum / n as f64;
    let var = (sum2 / n as f64 - mean * mean).max(glam::DVec3::ZERO);
    (mean.as_vec3(), (var / n as f64).as_vec3().powf(0.5))
}

fn assert_close_rgb(name: &str, a: Rgb, b: Rgb, tol: Rgb) {
    assert!((a - b).abs().cmple(tol).all(), "{name}: {a} vs {b} (tolerance {tol})");
}

// ---------------------------------------------------------------------------------------------
// diffuse

#[test]
fn diffuse_chi2_weights_furnace_reciprocity() {
    let b = make("diffuse", &[]);
    assert_eq!(b.flags(), flags::DIFFUSE_REFLECTION | flags::FRONT_SIDE);
    for wi in wis() {
        chi2_smooth("diffuse", &b, wi, RAD, 3);
        assert!(check_weights("diffuse", &b, wi, RAD, 20_000) > 10_000);
    }
    // Default albedo 0.5; white furnace with reflectance 1, by quadrature of eval.
    let white = make("diffuse", &[("reflectance", f(1.0))]);
    for wi in wis() {
        let a = albedo_quadrature_h(&white, wi, RAD, 0.0, 400, 200);
        let (u, err) = albedo_uniform(&white, wi, RAD, 400);
        assert_close_rgb("diffuse furnace (half-vector quadrature)", a, Rgb::ONE, Rgb::splat(1e-4));
        assert_close_rgb("diffuse furnace (uniform MC)", u, Rgb::ONE, 4.0 * err + 1e-4);
        assert_close_rgb(
            "diffuse albedo (sampled)",
            albedo_sampled(&b, wi, RAD, 1000).0,
            Rgb::splat(0.5),
            Rgb::splat(1e-6),
        );
    }
    // One-sided.
    assert!(b.sample(RAD, UV, flipz(dir(30.0, 0.0)), 0.5, Vec2::splat(0.5)).is_none());
    assert_eq!(b.eval(RAD, UV, flipz(dir(30.0, 0.0)), dir(10.0, 0.0)), Rgb::ZERO);
    check_reciprocity_reflection("diffuse", &b);
}

/// eval(wi, wo)/cos θo = eval(wo, wi)/cos θi for reflection pairs (upper hemisphere).
fn check_reciprocity_reflection(name: &str, b: &Bsdf) {
    let mut rng = Uniform::new(5);
    for _ in 0..2000 {
        let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let a = b.eval(RAD, UV, wi, wo) / wo.z;
        let c = b.eval(RAD, UV, wo, wi) / wi.z;
        assert!(
            (a - c).abs().max_element() <= 1e-4 * a.max_element().max(c.max_element()) + 1e-9,
            "{name} wi {wi} wo {wo}: {a} vs {c}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// conductor

#[test]
fn conductor_mirror_presets_and_errors() {
    let b = make("conductor", &[]);
    assert!(b.is_delta());
    for wi in wis() {
        let s = b.sample(RAD, UV, wi, 0.3, Vec2::splat(0.7)).unwrap();
        assert_eq!(s.lobe, flags::DELTA_REFLECTION);
        assert_eq!(s.pdf, 1.0);
        assert!((s.wo - Vec3::new(-wi.x, -wi.y, wi.z)).length() < 1e-6);
        // 'none' is a perfect mirror: white furnace.
        assert_close_rgb("conductor none", s.weight, Rgb::ONE, Rgb::splat(1e-6));
        assert_eq!(b.eval(RAD, UV, wi, s.wo), Rgb::ZERO);
        assert_eq!(b.pdf(RAD, UV, wi, s.wo), 0.0);
    }
    assert!(b.sample(RAD, UV, flipz(Vec3::Z), 0.3, Vec2::splat(0.7)).is_none());

    // A preset: weight = Fresnel of its (η, k), ≤ 1, and grazing → 1.
    let au = make("conductor", &[("material", st("Au"))]);
    let (eta, k) = ior::conductor_preset("Au").unwrap();
    let s0 = au.sample(RAD, UV, Vec3::Z, 0.5, Vec2::ZERO).unwrap();
    assert_close_rgb("Au normal", s0.weight, fresnel::conductor_normal_reflectance(eta, k), Rgb::splat(1e-5));
    let sg = au.sample(RAD, UV, dir(89.9, 0.0), 0.5, Vec2::ZERO).unwrap();
    assert!(sg.weight.min_element() > 0.97 && sg.weight.max_element() <= 1.0, "{}", sg.weight);
    // Explicit eta/k and a reflectance factor.
    let c =
        make("conductor", &[("eta", rgb(0.2, 0.9, 1.1)), ("k", rgb(3.9, 2.4, 2.1)), ("specular_reflectance", f(0.5))]);
    let w = c.sample(RAD, UV, Vec3::Z, 0.5, Vec2::ZERO).unwrap().weight;
    let expect = 0.5 * fresnel::conductor_normal_reflectance(Rgb::new(0.2, 0.9, 1.1), Rgb::new(3.9, 2.4, 2.1));
    assert_close_rgb("eta/k", w, expect, Rgb::splat(1e-5));

    // Errors: unknown preset, preset together with eta.
    let p = props("conductor", &[("material", st("Unobtainium"))]);
    let e = Bsdf::from_props(&p).unwrap_err();
    assert!(e.to_string().contains("Unobtainium") && e.to_string().contains("Au"), "{e}");
    let p = props("conductor", &[("material", st("Au")), ("eta", f(1.0))]);
    assert!(Bsdf::from_props(&p).is_err());
    // Every preset loads.
    for name in ior::conductor_preset_names() {
        make("roughconductor", &[("material", st(name))]);
    }
}

// ---------------------------------------------------------------------------------------------
// roughconductor

fn rough_conductor_configs() -> Vec<(String, Vec<(&'static str, Value)>)> {
    let mut v = Vec::new();
    for distr in ["beckmann", "ggx"] {
        for vis in [true, false] {
            for (au, av) in [(0.5, 0.5), (0.2, 0.2), (0.03, 0.03), (0.3, 0.08)] {
                let mut p = vec![("distribution", st(distr)), ("sample_visible", Value::Bool(vis))];
                if au == av {
                    p.push(("alpha", f(au)));
                } else {
                    p.push(("alpha_u", f(au)));
                    p.push(("alpha_v", f(av)));
                }
                v.push((format!("roughconductor {distr} vis={vis} α=({au},{av})"), p));
            }
        }
    }
    v
}

fn rough_conductor_chi2(distr: &str) {
    let cfgs = rough_conductor_configs();
    let n = cfgs.len() * wis().len();
    for (name, p) in cfgs.iter().filter(|(n, _)| n.contains(distr)) {
        let b = make("roughconductor", p);
        for wi in wis() {
            chi2_smooth(name, &b, wi, RAD, n);
        }
    }
}

#[test]
fn roughconductor_chi2_beckmann() {
    rough_conductor_chi2("beckmann");
}

#[test]
fn roughconductor_chi2_ggx() {
    rough_conductor_chi2("ggx");
}

#[test]
fn roughconductor_weights_energy_reciprocity() {
    for (name, p) in rough_conductor_configs() {
        let b = make("roughconductor", &p);
        for wi in wis() {
            check_weights(&name, &b, wi, RAD, 20_000);
            // Perfect mirror facets (F = 1): albedo from the sampler agrees with a quadrature
            // of eval, and is ≤ 1 (single scattering loses energy).
            let (a, err) = albedo_sampled(&b, wi, RAD, 100_000);
            let q = albedo_quadrature_h(&b, wi, RAD, 0.0, 600, 240);
            assert_close_rgb(&format!("{name} wi {wi}: sampled vs quadrature"), a, q, 4.0 * err + 2e-3);
            assert!(q.max_element() <= 1.0 + 1e-3, "{name} wi {wi}: albedo {q}");
        }
        check_reciprocity_reflection(&name, &b);
    }
    // Nearly smooth: nearly no loss at normal incidence.
    let b = make("roughconductor", &[("alpha", f(0.02)), ("distribution", st("ggx"))]);
    let q = albedo_quadrature_h(&b, Vec3::Z, RAD, 0.0, 800, 200);
    assert!(q.min_element() > 0.99 && q.max_element() <= 1.0 + 1e-3, "{q}");
    // Default: beckmann, α = 0.1, visible sampling, 'none'.
    let Bsdf::RoughConductor(rc) = make("roughconductor", &[]) else { panic!() };
    let d = rc.distr.at(UV);
    assert_eq!(
        (d.kind, d.alpha_u, d.alpha_v, d.sample_visible),
        (microfacet::MicrofacetType::Beckmann, 0.1, 0.1, true)
    );
    // Fresnel of a preset enters as F(wi·h).
    let cu = make("roughconductor", &[("material", st("Cu")), ("alpha", f(0.3))]);
    let none = make("roughconductor", &[("alpha", f(0.3))]);
    let (eta, k) = ior::conductor_preset("Cu").unwrap();
    let (wi, wo) = (dir(40.0, 10.0), dir(20.0, 150.0));
    let h = (wi + wo).normalize();
    let expect = none.eval(RAD, UV, wi, wo) * fresnel::fresnel_conductor(wi.dot(h), eta, k);
    assert_close_rgb("Cu", cu.eval(RAD, UV, wi, wo), expect, Rgb::splat(1e-6));
    // Parameter errors.
    assert!(Bsdf::from_props(&props("roughconductor", &[("alpha_u", f(0.1))])).is_err());
    assert!(Bsdf::from_props(&props("roughconductor", &[("alpha", f(0.1)), ("alpha_u", f(0.1)), ("alpha_v", f(0.1))]))
        .is_err());
    assert!(Bsdf::from_props(&props("roughconductor", &[("distribution", st("phong"))])).is_err());
}

// ---------------------------------------------------------------------------------------------
// plastic

fn plastic_configs() -> Vec<(String, Vec<(&'static str, Value)>)> {
    vec![
        ("plastic default".into(), vec![]),
        (
            "plastic nonlinear".into(),
            vec![
                ("diffuse_reflectance", rgb(0.8, 0.4, 0.1)),
                ("specular_reflectance", f(0.3)),
                ("int_ior", f(1.8)),
                ("nonlinear", Value::Bool(true)),
            ],
        ),
    ]
}

#[test]
fn plastic_chi2_weights_energy() {
    let cfgs = plastic_configs();
    let n = cfgs.len() * wis().len();
    for (name, p) in &cfgs {
        let b = make("plastic", p);
        for wi in wis() {
            chi2_smooth(name, &b, wi, RAD, n);
            check_weights(name, &b, wi, RAD, 20_000);
            // The sampled albedo (delta + diffuse) equals F(θi)·spec + ∫ diffuse eval.
            let (a, err) = albedo_sampled(&b, wi, RAD, 200_000);
            let Bsdf::Plastic(pl) = &b else { panic!() };
            let spec = pl.specular_reflectance.as_ref().map_or(Rgb::ONE, |t| t.eval(UV));
            let q =
                albedo_quadrature_h(&b, wi, RAD, 0.0, 400, 200) + spec * fresnel::fresnel_dielectric(wi.z, pl.eta).0;
            assert_close_rgb(&format!("{name} wi {wi}"), a, q, 4.0 * err + 2e-3);
            // The delta lobe is chosen with the documented probability.
            let f_i = fresnel::fresnel_dielectric(wi.z, pl.eta).0;
            let w = if name.contains("default") { 1.0 / 1.5 } else { 0.3 / (0.3 + 1.3 / 3.0) };
            let ps = f_i * w / (f_i * w + (1.0 - f_i) * (1.0 - w));
            let s = b.sample(RAD, UV, wi, 0.5 * ps, Vec2::splat(0.3)).unwrap();
            assert_eq!(s.lobe, flags::DELTA_REFLECTION);
            assert!((s.pdf - ps).abs() < 1e-5, "{} vs {ps}", s.pdf);
            let s = b.sample(RAD, UV, wi, ps + 0.5 * (1.0 - ps), Vec2::splat(0.3)).unwrap();
            assert_eq!(s.lobe, flags::DIFFUSE_REFLECTION);
        }
        check_reciprocity_reflection(name, &b);
    }
    // Energy ≤ 1 with a white base, at every angle (diffuse + specular).
    let white = make("plastic", &[("diffuse_reflectance", f(1.0))]);
    for t in [0.0f32, 30.0, 60.0, 80.0, 89.0] {
        let wi = dir(t, 0.0);
        let Bsdf::Plastic(pl) = &white else { panic!() };
        let total = albedo_quadrature_h(&white, wi, RAD, 0.0, 300, 120).max_element()
            + fresnel::fresnel_dielectric(wi.z, pl.eta).0;
        assert!(total <= 1.0 + 2e-3, "θ {t}: {total}");
    }
}

// ---------------------------------------------------------------------------------------------
// roughplastic

fn rough_plastic_configs() -> Vec<(String, Vec<(&'static str, Value)>)> {
    let mut v = Vec::new();
    for distr in ["beckmann", "ggx"] {
        for a in [0.5, 0.2, 0.03] {
            v.push((format!("roughplastic {distr} α={a}"), vec![("distribution", st(distr)), ("alpha", f(a))]));
        }
        v.push((
            format!("roughplastic {distr} α=0.2 not visible, nonlinear"),
            vec![
                ("distribution", st(distr)),
                ("alpha", f(0.2)),
                ("sample_visible", Value::Bool(false)),
                ("nonlinear", Value::Bool(true)),
                ("diffuse_reflectance", rgb(0.1, 0.5, 0.9)),
                ("specular_reflectance", f(0.7)),
            ],
        ));
    }
    v
}

fn rough_plastic_chi2(distr: &str) {
    let cfgs = rough_plastic_configs();
    let n = cfgs.len() * wis().len();
    for (name, p) in cfgs.iter().filter(|(n, _)| n.contains(distr)) {
        let b = make("roughplastic", p);
        for wi in wis() {
            chi2_smooth(name, &b, wi, RAD, n);
        }
    }
}

#[test]
fn roughplastic_chi2_beckmann() {
    rough_plastic_chi2("beckmann");
}

#[test]
fn roughplastic_chi2_ggx() {
    rough_plastic_chi2("ggx");
}

#[test]
fn roughplastic_weights_energy_reciprocity() {
    for (name, p) in rough_plastic_configs() {
        let b = make("roughplastic", &p);
        for wi in wis() {
            check_weights(&name, &b, wi, RAD, 20_000);
            let (a, err) = albedo_sampled(&b, wi, RAD, 100_000);
            let q = albedo_quadrature_h(&b, wi, RAD, 0.0, 600, 240);
            assert_close_rgb(&format!("{name} wi {wi}: sampled vs quadrature"), a, q, 4.0 * err + 2e-3);
        }
        check_reciprocity_reflection(&name, &b);
    }
    // Energy ≤ 1 with a white base.
    for distr in ["beckmann", "ggx"] {
        for a in [0.05f32, 0.3, 0.8] {
            let b =
                make("roughplastic", &[("distribution", st(distr)), ("alpha", f(a)), ("diffuse_reflectance", f(1.0))]);
            for t in [0.0f32, 45.0, 80.0] {
                let q = albedo_quadrature_h(&b, dir(t, 0.0), RAD, 0.0, 400, 160);
                assert!(q.max_element() <= 1.0 + 2e-3, "{distr} α {a} θ {t}: {q}");
            }
        }
    }
    // Defaults and errors.
    let Bsdf::RoughPlastic(rp) = make("roughplastic", &[]) else { panic!() };
    assert_eq!(
        (rp.distr.kind, rp.distr.alpha_u, rp.distr.sample_visible),
        (microfacet::MicrofacetType::Beckmann, 0.1, true)
    );
    assert!((rp.eta - 1.49 / 1.000277).abs() < 1e-6);
    assert!(Bsdf::from_props(&props("roughplastic", &[("alpha_u", f(0.1)), ("alpha_v", f(0.2))])).is_err());
    assert!(Bsdf::from_props(&props("roughplastic", &[("int_ior", f(1.0)), ("ext_ior", f(1.0))])).is_err());
}

/// The precomputed tables against an independent estimate: the rough dielectric BSDF's own
/// transmission (from outside) and inside reflection, integrated by Monte Carlo with its sampler.
#[test]
fn roughplastic_tables_match_rough_dielectric() {
    for (distr, alpha) in [("beckmann", 0.3f32), ("ggx", 0.1), ("ggx", 0.5)] {
        let eta = 1.49f32 / 1.000277;
        let Bsdf::RoughPlastic(rp) = make("roughplastic", &[("distribution", st(distr)), ("alpha", f(alpha))]) else {
            panic!()
        };
        let rd = make(
            "roughdielectric",
            &[("distribution", st(distr)), ("alpha", f(alpha)), ("int_ior", f(1.49)), ("ext_ior", f(1.000277))],
        );
        let split = |wi: Vec3, n: usize| {
            // (transmitted, reflected) albedo in Importance mode (no radiance scaling).
            let mut rng = Uniform::new(3);
            let (mut t, mut r) = (0.0f64, 0.0f64);
            for _ in 0..n {
                if let Some(s) = rd.sample(IMP, UV, wi, rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32())) {
                    if s.wo.z * wi.z < 0.0 {
                        t += s.weight.x as f64;
                    } else {
                        r += s.weight.x as f64;
                    }
                }
            }
            (t / n as f64, r / n as f64)
        };
        for i in [1usize, 16, 32, 48, 63] {
            let mu = i as f32 / 63.0;
            let wi = Vec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
            let (t, _) = split(wi, 100_000);
            let table = rp.tables().external_transmittance[i] as f64;
            // MC standard error ≲ 1.5e-3 (weights ≤ 1).
            assert!((t - table).abs() < 6e-3, "{distr} α {alpha} μ {mu}: table {table} vs MC {t}");
        }
        // Inside reflectance: 2·mean_i R_int(μ_i) μ_i over Mitsuba's 64 nodes.
        let mut sum = 0.0;
        for i in 0..64 {
            let mu = (i as f32 / 63.0).max(1e-6);
            let wi = Vec3::new((1.0 - mu * mu).sqrt(), 0.0, -mu);
            sum += split(wi, 20_000).1 * mu as f64;
        }
        let r_int = 2.0 * sum / 64.0;
        let table = rp.tables().internal_reflectance as f64;
        assert!((r_int - table).abs() < 5e-3, "{distr} α {alpha}: R_int table {table} vs MC {r_int}");
        // Sanity: the smooth-interface value (Fresnel diffuse reflectance) is close for small α.
        if alpha <= 0.1 {
            let fdr = fresnel::fresnel_diffuse_reflectance(1.0 / eta) as f64;
            assert!((table - fdr).abs() < 0.05, "{table} vs Fdr {fdr}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// dielectric

#[test]
fn dielectric_fresnel_choice_refraction_and_furnace() {
    let b = make("dielectric", &[]);
    assert!(b.is_delta());
    let eta = 1.5046f32 / 1.000277;
    let mut rng = Uniform::new(11);
    for wi in [
        Vec3::Z,
        dir(45.0, 30.0),
        dir(85.0, 200.0),
        flipz(dir(30.0, 10.0)),
        flipz(dir(41.0, 80.0)),
        flipz(dir(60.0, 0.0)),
    ] {
        let (f_ref, ..) = fresnel::fresnel_dielectric(wi.z, eta);
        let n = 100_000;
        let (mut nr, mut sum_imp) = (0usize, 0.0f64);
        for _ in 0..n {
            let s = b.sample(IMP, UV, wi, rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32())).unwrap();
            if s.lobe == flags::DELTA_REFLECTION {
                nr += 1;
                assert!((s.wo - Vec3::new(-wi.x, -wi.y, wi.z)).length() < 1e-6);
                assert!((s.pdf - f_ref).abs() < 1e-6 && s.eta == 1.0);
            } else {
                assert_eq!(s.lobe, flags::DELTA_TRANSMISSION);
                assert!((s.pdf - (1.0 - f_ref)).abs() < 1e-6);
                // Snell's law with the relative IOR along the direction of travel.
                let (si, so) = ((1.0 - wi.z * wi.z).sqrt(), (1.0 - s.wo.z * s.wo.z).max(0.0).sqrt());
                assert!((si - s.eta * so).abs() < 1e-4, "{si} vs {} {so}", s.eta);
                assert!(s.wo.z * wi.z < 0.0 && (s.wo.length() - 1.0).abs() < 1e-5);
                let eta_expect = if wi.z > 0.0 { eta } else { 1.0 / eta };
                assert!((s.eta - eta_expect).abs() < 1e-6);
                // Radiance mode scales by 1/η² along the direction of travel.
                let sr = b.sample(RAD, UV, wi, 0.999_999, Vec2::ZERO).unwrap();
                assert!((sr.weight.x - 1.0 / (s.eta * s.eta)).abs() < 1e-5);
            }
            sum_imp += s.weight.x as f64;
        }
        // White furnace: R + T = 1 (every importance weight is 1, each lobe's weight being
        // F/F or T/T); the reflection frequency follows F (binomial 4σ).
        assert!((sum_imp / n as f64 - 1.0).abs() < 1e-6);
        let p = nr as f64 / n as f64;
        let sigma = (f_ref as f64 * (1.0 - f_ref as f64) / n as f64).sqrt();
        assert!((p - f_ref as f64).abs() <= 4.0 * sigma + 1e-6, "wi {wi}: {p} vs F {f_ref}");
    }
    // Total internal reflection from inside beyond the critical angle.
    let s = b.sample(RAD, UV, flipz(dir(60.0, 0.0)), 0.999, Vec2::ZERO).unwrap();
    assert_eq!((s.lobe, s.pdf), (flags::DELTA_REFLECTION, 1.0));
    // Named IORs and factors.
    let w =
        make("dielectric", &[("int_ior", st("water")), ("ext_ior", st("vacuum")), ("specular_transmittance", f(0.5))]);
    let Bsdf::Dielectric(d) = &w else { panic!() };
    assert!((d.eta - 1.333).abs() < 1e-6);
    assert!((w.sample(IMP, UV, Vec3::Z, 0.9, Vec2::ZERO).unwrap().weight.x - 0.5).abs() < 1e-6);
    assert!(Bsdf::from_props(&props("dielectric", &[("int_ior", st("kryptonite"))])).is_err());
    assert!(Bsdf::from_props(&props("dielectric", &[("int_ior", f(-1.0))])).is_err());
    assert_eq!(b.eval(RAD, UV, Vec3::Z, -Vec3::Z), Rgb::ZERO);
    assert_eq!(b.pdf(RAD, UV, Vec3::Z, -Vec3::Z), 0.0);
}

#[test]
fn thindielectric_interreflection_and_furnace() {
    let b = make("thindielectric", &[]);
    assert!(b.is_delta());
    let eta = 1.5046f32 / 1.000277;
    let mut rng = Uniform::new(13);
    for wi in [Vec3::Z, dir(45.0, 30.0), dir(85.0, 200.0), flipz(dir(60.0, 10.0))] {
        // R' = R + T²R / (1 − R²) summed independently.
        let r = fresnel::fresnel_dielectric(wi.z.abs(), eta).0;
        let t = 1.0 - r;
        let r_total = r + t * t * r / (1.0 - r * r);
        let n = 100_000;
        let mut nr = 0;
        for _ in 0..n {
            let s = b.sample(RAD, UV, wi, rng.next_f32(), Vec2::ZERO).unwrap();
            assert_eq!(s.weight, Rgb::ONE);
            assert_eq!(s.eta, 1.0);
            if s.lobe == flags::DELTA_REFLECTION {
                nr += 1;
                assert!((s.pdf - r_total).abs() < 1e-5);
                assert!((s.wo - Vec3::new(-wi.x, -wi.y, wi.z)).length() < 1e-6);
            } else {
                assert!((s.pdf - (1.0 - r_total)).abs() < 1e-5);
                assert!((s.wo + wi).length() < 1e-6);
            }
        }
        let p = nr as f64 / n as f64;
        let sigma = (r_total as f64 * (1.0 - r_total as f64) / n as f64).sqrt();
        assert!((p - r_total as f64).abs() <= 4.0 * sigma + 1e-6, "wi {wi}: {p} vs {r_total}");
    }
}

// ---------------------------------------------------------------------------------------------
// roughdielectric

fn rough_dielectric_configs() -> Vec<(String, Vec<(&'static str, Value)>)> {
    let mut v = Vec::new();
    for distr in ["beckmann", "ggx"] {
        for a in [0.5f32, 0.2, 0.03] {
            v.push((format!("roughdielectric {distr} α={a}"), vec![("distribution", st(distr)), ("alpha", f(a))]));
        }
        v.push((
            format!("roughdielectric {distr} α=0.2 not visible"),
            vec![("distribution", st(distr)), ("alpha", f(0.2)), ("sample_visible", Value::Bool(false))],
        ));
        v.push((
            format!("roughdielectric {distr} α=(0.3,0.08)"),
            vec![("distribution", st(distr)), ("alpha_u", f(0.3)), ("alpha_v", f(0.08)), ("int_ior", f(1.33))],
        ));
    }
    v
}

/// Outside (normal, 45°, 85°) and inside (normal, 30°, 70°: beyond the critical angle).
fn wis_two_sided() -> [Vec3; 6] {
    let [a, b, c] = wis();
    [a, b, c, flipz(Vec3::Z), flipz(dir(30.0, 60.0)), flipz(dir(70.0, 250.0))]
}

fn rough_dielectric_chi2(distr: &str, inside: bool) {
    let cfgs = rough_dielectric_configs();
    let n = cfgs.len() * wis_two_sided().len();
    for (name, p) in cfgs.iter().filter(|(n, _)| n.contains(distr)) {
        let b = make("roughdielectric", p);
        for wi in wis_two_sided().into_iter().filter(|w| (w.z < 0.0) == inside) {
            chi2_smooth(name, &b, wi, RAD, n);
        }
    }
}

#[test]
fn roughdielectric_chi2_beckmann_outside() {
    rough_dielectric_chi2("beckmann", false);
}

#[test]
fn roughdielectric_chi2_beckmann_inside() {
    rough_dielectric_chi2("beckmann", true);
}

#[test]
fn roughdielectric_chi2_ggx_outside() {
    rough_dielectric_chi2("ggx", false);
}

#[test]
fn roughdielectric_chi2_ggx_inside() {
    rough_dielectric_chi2("ggx", true);
}

#[test]
fn roughdielectric_weights_energy_reciprocity() {
    for (name, p) in rough_dielectric_configs() {
        let b = make("roughdielectric", &p);
        let Bsdf::RoughDielectric(rd) = &b else { panic!() };
        for wi in wis_two_sided() {
            for mode in [RAD, IMP] {
                check_weights(&name, &b, wi, mode, 10_000);
            }
            // Importance mode: no radiance scaling, so R + T ≤ 1; the sampled albedo agrees with
            // a half-vector quadrature of eval over both lobes.
            let (a, err) = albedo_sampled(&b, wi, IMP, 100_000);
            let q = albedo_quadrature_h(&b, wi, IMP, rd.eta, 600, 240);
            assert_close_rgb(&format!("{name} wi {wi}: sampled vs quadrature"), a, q, 4.0 * err + 3e-3);
            assert!(q.max_element() <= 1.0 + 2e-3, "{name} wi {wi}: R + T = {q}");
        }
        // Generalised reciprocity: f_rad(wi, wo)/|cos θo| = f_imp(wo, wi)/|cos θi|, for
        // reflection and transmission, from both sides (θ ≤ 80°: closer to grazing, f32
        // cancellation in the cosines makes the steep Fresnel factor differ by ~1e-3).
        let mut rng = Uniform::new(17);
        for _ in 0..4000 {
            let mut wi = dir(80.0 * rng.next_f32(), 360.0 * rng.next_f32());
            let mut wo = dir(80.0 * rng.next_f32(), 360.0 * rng.next_f32());
            if rng.next_f32() < 0.5 {
                wi = flipz(wi);
            }
            if rng.next_f32() < 0.5 {
                wo = flipz(wo);
            }
            let x = b.eval(RAD, UV, wi, wo) / wo.z.abs();
            let y = b.eval(IMP, UV, wo, wi) / wi.z.abs();
            assert!(
                (x - y).abs().max_element() <= 2e-4 * x.max_element().max(y.max_element()) + 1e-5,
                "{name} wi {wi} wo {wo}: {x} vs {y}"
            );
        }
    }
    // Nearly smooth: R + T ≈ 1 at normal incidence.
    let b = make("roughdielectric", &[("alpha", f(0.02)), ("distribution", st("ggx"))]);
    let q = albedo_quadrature_h(&b, Vec3::Z, IMP, 1.5046 / 1.000277, 1000, 200);
    assert!(q.x > 0.985 && q.x <= 1.0 + 2e-3, "{q}");
    // Radiance mode: transmitted radiance is compressed by 1/η².
    let b = make("roughdielectric", &[("alpha", f(0.3))]);
    let (wi, wo) = (dir(30.0, 0.0), flipz(dir(15.0, 180.0)));
    let eta = 1.5046f32 / 1.000277;
    let ratio = b.eval(RAD, UV, wi, wo).x / b.eval(IMP, UV, wi, wo).x;
    assert!((ratio - 1.0 / (eta * eta)).abs() < 1e-5, "{ratio}");
    // Defaults and errors.
    let Bsdf::RoughDielectric(rd) = make("roughdielectric", &[]) else { panic!() };
    let d = rd.distr.at(UV);
    assert_eq!((d.kind, d.alpha_u, d.sample_visible), (microfacet::MicrofacetType::Beckmann, 0.1, true));
    assert!((rd.eta - 1.5046 / 1.000277).abs() < 1e-6);
    assert!(Bsdf::from_props(&props("roughdielectric", &[("int_ior", f(1.2)), ("ext_ior", f(1.2))])).is_err());
}

// ---------------------------------------------------------------------------------------------
// twosided

#[test]
fn twosided_mirrors_the_back_side() {
    let diff = Arc::new(make("diffuse", &[("reflectance", rgb(0.2, 0.4, 0.6))]));
    let rough = Arc::new(make("roughconductor", &[("alpha", f(0.3)), ("distribution", st("ggx"))]));
    let one = make("twosided", &[("a", Value::Bsdf(diff.clone()))]);
    let two = make("twosided", &[("a", Value::Bsdf(diff.clone())), ("b", Value::Bsdf(rough.clone()))]);
    assert_eq!(one.flags(), flags::DIFFUSE_REFLECTION);
    assert_eq!(two.flags(), flags::DIFFUSE_REFLECTION | flags::GLOSSY_REFLECTION);
    let mut rng = Uniform::new(23);
    for _ in 0..2000 {
        let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        // Front: the nested BSDF; back: the nested BSDF with both directions mirrored.
        assert_eq!(one.eval(RAD, UV, wi, wo), diff.eval(RAD, UV, wi, wo));
        assert_eq!(one.eval(RAD, UV, flipz(wi), flipz(wo)), diff.eval(RAD, UV, wi, wo));
        assert_eq!(two.eval(RAD, UV, flipz(wi), flipz(wo)), rough.eval(RAD, UV, wi, wo));
        assert_eq!(two.pdf(RAD, UV, flipz(wi), flipz(wo)), rough.pdf(RAD, UV, wi, wo));
        // No transmission through a two-sided reflector.
        assert_eq!(one.eval(RAD, UV, flipz(wi), wo), Rgb::ZERO);
        assert_eq!(two.eval(RAD, UV, wi, flipz(wo)), Rgb::ZERO);
        let (u1, u2) = (rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32()));
        if let Some(s) = two.sample(RAD, UV, flipz(wi), u1, u2) {
            assert!(s.wo.z < 0.0);
            let r = rough.sample(RAD, UV, wi, u1, u2).unwrap();
            assert!((s.wo - flipz(r.wo)).length() < 1e-6 && s.weight == r.weight);
        }
    }
    for wi in wis() {
        chi2_smooth("twosided(diffuse) back", &one, flipz(wi), RAD, 6);
        chi2_smooth("twosided(diffuse, roughconductor) back", &two, flipz(wi), RAD, 6);
        check_weights("twosided back", &two, flipz(wi), RAD, 10_000);
    }
    // Transmission is refused unless allowed; 0 or 3 nested BSDFs are errors.
    let glass = Arc::new(make("dielectric", &[]));
    assert!(Bsdf::from_props(&props("twosided", &[("a", Value::Bsdf(glass.clone()))])).is_err());
    make("twosided", &[("a", Value::Bsdf(glass)), ("allow_transmission", Value::Bool(true))]);
    assert!(Bsdf::from_props(&props("twosided", &[])).is_err());
    let three = props(
        "twosided",
        &[("a", Value::Bsdf(diff.clone())), ("b", Value::Bsdf(diff.clone())), ("c", Value::Bsdf(diff))],
    );
    assert!(Bsdf::from_props(&three).is_err());
}

// ---------------------------------------------------------------------------------------------
// blendbsdf

fn blend(weight: f32, a: &Arc<Bsdf>, b: &Arc<Bsdf>) -> Bsdf {
    make("blendbsdf", &[("weight", f(weight)), ("a", Value::Bsdf(a.clone())), ("b", Value::Bsdf(b.clone()))])
}

#[test]
fn blendbsdf_chi2_weights_and_mixture() {
    let diff = Arc::new(make("diffuse", &[("reflectance", rgb(0.2, 0.4, 0.6))]));
    let rough = Arc::new(make("roughconductor", &[("alpha", f(0.2)), ("distribution", st("ggx"))]));
    let mirror = Arc::new(make("conductor", &[("material", st("Au"))]));
    let plastic = Arc::new(make("roughplastic", &[("alpha", f(0.3))]));
    let glossy_diffuse = blend(0.3, &rough, &diff);
    // A delta component: its samples are discarded, so the smooth pdf integrates to 0.6.
    let delta_smooth = blend(0.6, &mirror, &plastic);
    assert_eq!(glossy_diffuse.flags(), rough.flags() | diff.flags());
    for wi in wis() {
        chi2_smooth("blendbsdf(roughconductor, diffuse)", &glossy_diffuse, wi, RAD, 6);
        chi2_smooth("blendbsdf(conductor, roughplastic)", &delta_smooth, wi, RAD, 6);
        assert!(check_weights("blendbsdf(roughconductor, diffuse)", &glossy_diffuse, wi, RAD, 20_000) > 10_000);
        check_weights("blendbsdf(conductor, roughplastic)", &delta_smooth, wi, RAD, 20_000);
        // The sampled albedo (delta lobes included) is the weighted sum of the components'.
        for (name, b, w, c0, c1) in [
            ("glossy/diffuse", &glossy_diffuse, 0.3, &rough, &diff),
            ("delta/smooth", &delta_smooth, 0.6, &mirror, &plastic),
        ] {
            let (m, err) = albedo_sampled(b, wi, RAD, 200_000);
            let (m0, e0) = albedo_sampled(c0, wi, RAD, 200_000);
            let (m1, e1) = albedo_sampled(c1, wi, RAD, 200_000);
            let want = m0 * (1.0 - w) + m1 * w;
            let tol = 4.0 * (err + e0 * (1.0 - w) + e1 * w) + 1e-3;
            assert_close_rgb(&format!("blendbsdf {name} albedo wi {wi}"), m, want, tol);
        }
    }
    // eval and pdf are the weighted sums of the components'.
    let mut rng = Uniform::new(31);
    for _ in 0..2000 {
        let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let want = rough.eval(RAD, UV, wi, wo) * 0.7 + diff.eval(RAD, UV, wi, wo) * 0.3;
        let got = glossy_diffuse.eval(RAD, UV, wi, wo);
        assert!((got - want).abs().max_element() <= 1e-6 * (1.0 + want.max_element()), "{got} vs {want}");
        let want = rough.pdf(RAD, UV, wi, wo) * 0.7 + diff.pdf(RAD, UV, wi, wo) * 0.3;
        assert!((glossy_diffuse.pdf(RAD, UV, wi, wo) - want).abs() <= 1e-6 * (1.0 + want));
    }
    // Weights 0 and 1 are the components themselves (out-of-range weights are clamped).
    for (w, c) in [(0.0, &rough), (1.0, &diff), (-2.0, &rough), (3.0, &diff)] {
        let b = blend(w, &rough, &diff);
        for _ in 0..200 {
            let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
            let (u1, u2) = (rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32()));
            let (s, r) = (b.sample(RAD, UV, wi, u1, u2), c.sample(RAD, UV, wi, u1, u2));
            assert_eq!(s.is_some(), r.is_some(), "weight {w}");
            if let (Some(s), Some(r)) = (s, r) {
                assert!((s.wo - r.wo).length() < 1e-6 && (s.pdf - r.pdf).abs() <= 1e-6 * r.pdf);
                assert!((s.weight - r.weight).abs().max_element() <= 1e-5 * r.weight.max_element() + 1e-7);
            }
        }
    }
    // Exactly two nested BSDFs.
    assert!(Bsdf::from_props(&props("blendbsdf", &[("a", Value::Bsdf(diff.clone()))])).is_err());
    let three = props(
        "blendbsdf",
        &[("a", Value::Bsdf(diff.clone())), ("b", Value::Bsdf(diff.clone())), ("c", Value::Bsdf(diff))],
    );
    assert!(Bsdf::from_props(&three).is_err());
}

// ---------------------------------------------------------------------------------------------
// normalmap

fn normalmap(c: Rgb, nested: &Arc<Bsdf>, extra: &[(&str, Value)]) -> Bsdf {
    let mut params = vec![("normalmap", Value::Rgb(c)), ("a", Value::Bsdf(nested.clone()))];
    params.extend(extra.iter().cloned());
    make("normalmap", &params)
}

/// Estevez et al. 2019's shadowing for a bump normal at polar angle `theta_n` and a direction at
/// polar angle `theta_o` (their eqs. 1-3: α² = tan²θn / 8, clamped to 1).
fn estevez(theta_n: f32, theta_o: f32) -> f32 {
    let a2 = (theta_n.tan().powi(2) / 8.0).min(1.0);
    2.0 / (1.0 + (1.0 + a2 * theta_o.tan().powi(2)).sqrt())
}

#[test]
fn normalmap_chi2_weights_and_frame() {
    let diff = Arc::new(make("diffuse", &[("reflectance", rgb(0.2, 0.4, 0.6))]));
    let rough = Arc::new(make("roughconductor", &[("alpha", f(0.2)), ("distribution", st("ggx"))]));
    let glass = Arc::new(make("roughdielectric", &[("alpha", f(0.3)), ("distribution", st("ggx"))]));
    // c = (0.65, 0.4, 0.9): the normal (0.3, −0.2, 0.8), normalised.
    let c = Rgb::new(0.65, 0.4, 0.9);
    let n = Vec3::new(0.3, -0.2, 0.8).normalize();
    for (name, b) in [
        ("normalmap(diffuse)", normalmap(c, &diff, &[])),
        ("normalmap(roughconductor)", normalmap(c, &rough, &[])),
        ("normalmap(roughdielectric)", normalmap(c, &glass, &[("use_shadowing_function", Value::Bool(false))])),
    ] {
        assert_eq!(
            b.flags(),
            if name.contains("dielectric") {
                glass.flags()
            } else if name.contains("diffuse") {
                diff.flags()
            } else {
                rough.flags()
            }
        );
        for wi in wis() {
            chi2_smooth(name, &b, wi, RAD, 9);
            check_weights(name, &b, wi, RAD, 20_000);
        }
    }
    // A diffuse nested BSDF in the perturbed frame, in closed form: ρ/π (wo·n) times the
    // shadowing, where wi and wo are above both the shading and the perturbed plane.
    let b = normalmap(c, &diff, &[]);
    let no_shadow = normalmap(c, &diff, &[("use_shadowing_function", Value::Bool(false))]);
    let rho = Rgb::new(0.2, 0.4, 0.6);
    let mut rng = Uniform::new(41);
    let mut tested = 0;
    for _ in 0..4000 {
        let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        if wi.dot(n) <= 0.0 {
            continue;
        }
        let cos = wo.dot(n).max(0.0);
        let want = rho * (cos / PI);
        let shadow = estevez(n.z.acos(), wo.z.acos());
        let got = b.eval(RAD, UV, wi, wo);
        assert!((got - want * shadow).abs().max_element() <= 1e-5, "wi {wi} wo {wo}: {got} vs {}", want * shadow);
        let got = no_shadow.eval(RAD, UV, wi, wo);
        assert!((got - want).abs().max_element() <= 1e-5, "wi {wi} wo {wo}: {got} vs {want}");
        let p = b.pdf(RAD, UV, wi, wo);
        assert!((p - cos / PI).abs() <= 1e-5, "pdf {p} vs {}", cos / PI);
        tested += 1;
    }
    assert!(tested > 1000);
    // wi below the perturbed plane: the normal's tangential part is mirrored (flip_invalid_normals).
    let wi = Vec3::new(-0.9, 0.3, 0.2).normalize();
    assert!(wi.dot(n) < 0.0);
    let flipped = Vec3::new(-n.x, -n.y, n.z);
    let wo = dir(20.0, 60.0);
    let want = rho * (wo.dot(flipped).max(0.0) / PI);
    let got = no_shadow.eval(RAD, UV, wi, wo);
    assert!((got - want).abs().max_element() <= 1e-5, "flipped: {got} vs {want}");
    let unflipped = normalmap(
        c,
        &diff,
        &[("use_shadowing_function", Value::Bool(false)), ("flip_invalid_normals", Value::Bool(false))],
    );
    assert_eq!(unflipped.eval(RAD, UV, wi, wo), Rgb::ZERO);
    // The flat map (0.5, 0.5, 1) is the nested BSDF itself.
    let flat = normalmap(Rgb::new(0.5, 0.5, 1.0), &rough, &[]);
    for _ in 0..500 {
        let wi = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(89.0 * rng.next_f32(), 360.0 * rng.next_f32());
        assert_eq!(flat.eval(RAD, UV, wi, wo), rough.eval(RAD, UV, wi, wo));
        assert_eq!(flat.pdf(RAD, UV, wi, wo), rough.pdf(RAD, UV, wi, wo));
    }
    // Exactly one nested BSDF and a normal map.
    assert!(Bsdf::from_props(&props("normalmap", &[("normalmap", Value::Rgb(c))])).is_err());
    assert!(Bsdf::from_props(&props("normalmap", &[("a", Value::Bsdf(diff.clone()))])).is_err());
    let two =
        props("normalmap", &[("normalmap", Value::Rgb(c)), ("a", Value::Bsdf(diff.clone())), ("b", Value::Bsdf(diff))]);
    assert!(Bsdf::from_props(&two).is_err());
}

#[test]
fn unknown_plugins_and_parameters_are_refused() {
    let e = Bsdf::from_props(&props("principled", &[])).unwrap_err();
    assert!(e.to_string().contains("principled"), "{e}");
    // Unknown parameters stay unused, so the loader's check refuses them.
    let p = props("diffuse", &[("roughness", f(0.3))]);
    Bsdf::from_props(&p).unwrap();
    assert!(p.check_unused().is_err());
}

#[test]
fn no_nan_on_degenerate_input() {
    let all = [
        make("diffuse", &[]),
        make("conductor", &[("material", st("Cu"))]),
        make("roughconductor", &[("alpha", f(0.0))]),
        make(
            "roughconductor",
            &[("alpha", f(0.3)), ("distribution", st("ggx")), ("sample_visible", Value::Bool(false))],
        ),
        make("plastic", &[]),
        make("roughplastic", &[("alpha", f(0.0001))]),
        make("dielectric", &[]),
        make("roughdielectric", &[("alpha", f(0.0))]),
        make("roughdielectric", &[("alpha", f(0.3)), ("sample_visible", Value::Bool(false))]),
        make("thindielectric", &[]),
    ];
    let dirs = [
        Vec3::Z,
        -Vec3::Z,
        Vec3::X,
        -Vec3::Y,
        Vec3::new(1.0, 0.0, 1e-7).normalize(),
        Vec3::new(0.0, 1.0, -1e-7).normalize(),
    ];
    let us = [0.0f32, 1e-7, 0.5, 0.999_999_94, 1.0];
    for b in &all {
        for wi in dirs {
            for wo in dirs {
                let (v, p) = b.eval_pdf(RAD, UV, wi, wo);
                assert!(spectrum::is_finite(v) && p.is_finite(), "{b:?}: {wi} {wo}");
            }
            for &u1 in &us {
                for &ux in &us {
                    for &uy in &us {
                        if let Some(s) = b.sample(RAD, UV, wi, u1, Vec2::new(ux, uy)) {
                            assert!(spectrum::is_finite(s.weight) && s.pdf > 0.0 && s.wo.is_finite(), "{b:?}: {s:?}");
                        }
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// closed forms (f64, from the textbook formulas, independent of the implementation)

fn fresnel64(cos_i: f64, eta: f64) -> f64 {
    let (c, e) = if cos_i < 0.0 { (-cos_i, 1.0 / eta) } else { (cos_i, eta) };
    let st2 = (1.0 - c * c) / (e * e);
    if st2 >= 1.0 {
        return 1.0;
    }
    let ct = (1.0 - st2).sqrt();
    let rs = (c - e * ct) / (c + e * ct);
    let rp = (e * c - ct) / (e * c + ct);
    0.5 * (rs * rs + rp * rp)
}

fn d64(v: Vec3) -> glam::DVec3 {
    v.as_dvec3()
}

/// Isotropic GGX: D(h) = α² / (π cos⁴θ (α² + tan²θ)²), G1(v) = 2 / (1 + √(1 + α² tan²θv)).
fn ggx_d(h: glam::DVec3, a: f64) -> f64 {
    let c2 = h.z * h.z;
    let t2 = (1.0 - c2) / c2;
    a * a / (std::f64::consts::PI * c2 * c2 * (a * a + t2).powi(2))
}
fn ggx_g1(v: glam::DVec3, a: f64) -> f64 {
    let t2 = (1.0 - v.z * v.z) / (v.z * v.z);
    2.0 / (1.0 + (1.0 + a * a * t2).sqrt())
}

#[test]
fn closed_forms() {
    let mut rng = Uniform::new(31);
    let a = 0.35f64;
    let rc = make("roughconductor", &[("alpha", f(a as f32)), ("distribution", st("ggx"))]);
    let rd = make(
        "roughdielectric",
        &[("alpha", f(a as f32)), ("distribution", st("ggx")), ("int_ior", f(1.5)), ("ext_ior", f(1.0))],
    );
    let pl = make("plastic", &[("diffuse_reflectance", rgb(0.3, 0.6, 0.9)), ("int_ior", f(1.6)), ("ext_ior", f(1.0))]);
    let rel = |x: f64, y: f64| (x - y).abs() <= 2e-4 * x.abs().max(y.abs()) + 1e-7;
    for _ in 0..500 {
        let wi = dir(80.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let wo = dir(80.0 * rng.next_f32(), 360.0 * rng.next_f32());
        let (i, o) = (d64(wi), d64(wo));
        // Rough conductor (F = 1): f cos θo = D G / (4 cos θi).
        let h = (i + o).normalize();
        let expect = ggx_d(h, a) * ggx_g1(i, a) * ggx_g1(o, a) / (4.0 * i.z);
        let got = rc.eval(RAD, UV, wi, wo).x as f64;
        assert!(rel(got, expect), "roughconductor {wi} {wo}: {got} vs {expect}");
        // Rough dielectric reflection: F(i·h) D G / (4 cos θi).
        let expect_r = fresnel64(i.dot(h), 1.5) * expect;
        let got = rd.eval(RAD, UV, wi, wo).x as f64;
        assert!(rel(got, expect_r), "roughdielectric R {wi} {wo}: {got} vs {expect_r}");
        // Rough dielectric transmission into the glass (η = 1.5), Walter et al. eq. 21, times
        // cos θo and the radiance compression 1/η².
        let ot = glam::DVec3::new(o.x, o.y, -o.z);
        let eta = 1.5;
        let ht = {
            let m = -(i + eta * ot).normalize();
            if m.z < 0.0 {
                -m
            } else {
                m
            }
        };
        let (dih, doh) = (i.dot(ht), ot.dot(ht));
        let valid = dih > 0.0 && doh < 0.0;
        let walter = if valid {
            (dih * doh).abs() * eta * eta * (1.0 - fresnel64(dih, eta)) * ggx_d(ht, a) * ggx_g1(i, a) * ggx_g1(ot, a)
                / (i.z.abs() * ot.z.abs() * (dih + eta * doh).powi(2))
        } else {
            0.0
        };
        let expect_t = walter * ot.z.abs() / (eta * eta);
        let got = rd.eval(RAD, UV, wi, ot.as_vec3()).x as f64;
        assert!(rel(got, expect_t), "roughdielectric T {wi} {ot}: {got} vs {expect_t}");
        // Plastic diffuse lobe: ρ/(1 − Fdr) (1 − F(θi))(1 − F(θo)) / η² cos θo / π.
        let fdr = fresnel::fresnel_diffuse_reflectance(1.0 / 1.6) as f64;
        let expect_p = 0.6 / (1.0 - fdr) * (1.0 - fresnel64(i.z, 1.6)) * (1.0 - fresnel64(o.z, 1.6)) / (1.6 * 1.6)
            * o.z
            / std::f64::consts::PI;
        let got = pl.eval(RAD, UV, wi, wo).y as f64;
        assert!(rel(got, expect_p), "plastic {wi} {wo}: {got} vs {expect_p}");
    }
}

#[test]
fn reflectance_parameters_are_range_checked_like_mitsuba() {
    // <rgb> reflectances outside [0, 1] are refused; floats and unbounded IOR colours are not.
    assert!(Bsdf::from_props(&props("diffuse", &[("reflectance", rgb(1.2, 0.5, 0.5))])).is_err());
    assert!(Bsdf::from_props(&props("plastic", &[("specular_reflectance", rgb(-0.1, 0.5, 0.5))])).is_err());
    make("diffuse", &[("reflectance", f(1.5))]);
    make("conductor", &[("eta", rgb(1.5, 2.0, 3.0)), ("k", rgb(4.0, 3.0, 2.0))]);
}
