//! Consistency of `eval`, `pdf` and `sample` at arbitrary direction pairs: what a vertex that
//! mixes BSDF sampling with another strategy relies on. The guided vertex (one-sample MIS with
//! BSDF fraction c) weighs a direction ω by f(ω)/(c·p_bsdf(ω) + (1 − c)·p_guide(ω)) ≤ (1/c)·f/p_bsdf
//! and evaluates `eval`/`pdf` at directions the BSDF's own sampler did not produce; next-event
//! estimation does too. So, over random pairs (wi, wo) covering both hemispheres, grazing angles,
//! the lobes and their edges, and the wedges between the shading tangent plane and a tilted
//! geometric one (the directions a mesh with vertex normals produces):
//!
//! 1. wherever `eval(wo)` > 0, `pdf(wo)` > 0 (else a guide or light sample there would get an
//!    unbounded weight, and a BSDF sampler would miss light it is supposed to reach);
//! 2. eval/pdf ≤ B, a bound derived per family below (with a relative 1e-3 for f32 rounding);
//! 3. `eval_pdf` = (`eval`, `pdf`);
//! 4. `sample()`'s weight is eval/pdf and its pdf `pdf()` at its own direction (relative 1e-3),
//!    also at random, grazing (to 89.4°) and wedge incident directions (the χ² tests cover
//!    fixed ones).
//!
//! The BSDFs see directions in the shading frame only, so a direction between the two tangent
//! planes is one with a small |z| on either side: the geometric normal enters only through the
//! choice of test directions, as it enters the renderer only through ray offsets.
//!
//! Bounds (f·|cos θo| / pdf, visible-normal sampling, s = specular factor, ρ = albedo):
//! - `diffuse`: eval/pdf = ρ.
//! - `roughconductor`: F(wi·h)·s·G1(wo, h)·G1(wi, h)/G1exact(wi, h) ≤ s·K, K = 1 for GGX and
//!   1.0032 for Beckmann (Mitsuba's rational fit of G1 against the exact Smith term, which the
//!   visible-normal sampler follows; measured maximum 1.00313 over a ∈ (0, 8]).
//! - `roughdielectric`: reflection s_R·K; transmission s_T·K/η'² in radiance mode (η' the
//!   relative IOR of the far side: 1/η'² = 0.44 going in, 2.26 coming out of glass), s_T·K in
//!   importance mode.
//! - `roughplastic`: f and pdf are sums of a specular and a diffuse part chosen with probability
//!   p(wi) = (1 − T_i)w / ((1 − T_i)w + T_i(1 − w)); by the mediant inequality eval/pdf ≤
//!   max(K·s·F(wi·h)/p, ρ'·T_o·max(w, 1 − w)/(η²(1 − w))) with ρ' the internal-scattering
//!   albedo and T_o ≤ 1.
//! - `plastic` (smooth part: the diffuse lobe, chosen with 1 − p, p = F_i w/(F_i w + (1 − F_i)(1 − w))):
//!   ρ'·(1 − F_o)·max(w, 1 − w)/(η²(1 − w)).
//! - `twosided`: the nested BSDF's bound on the side of wi.
//! - `conductor`, `dielectric`, `thindielectric`: no smooth lobe, eval = pdf = 0 everywhere.
//! - `sample_visible = false`: D(m)·cos θm sampling has eval/pdf = F·G·|wo·h|/(cos θi·cos θm),
//!   unbounded as θm → 90°: only properties 1, 3 and 4 are checked.

use super::*;
use crate::bsdf::fresnel::{fresnel_dielectric, fresnel_diffuse_reflectance};
use crate::bsdf::plastic::{internal_scattering, specular_sampling_weight};
use crate::error::Location;
use crate::math::{reflect, PI};
use crate::scene::properties::Value;
use chi2::Uniform;
use std::sync::Arc;

const UV: Vec2 = Vec2::ZERO;
const RAD: TransportMode = TransportMode::Radiance;
const IMP: TransportMode = TransportMode::Importance;

/// Relative slack of the bound for f32 rounding (eval and pdf are computed separately).
const ROUNDING: f32 = 1e-3;

/// Property 4 is checked for |cos θi| at least this (89.4°).
const GRAZING_SAMPLE_LIMIT: f32 = 1e-2;

/// Beckmann's rational G1 over the exact Smith term, at most (see the module docs).
const K_BECKMANN: f32 = 1.0032;

fn make(plugin: &str, params: &[(&str, Value)]) -> Bsdf {
    let mut p = Properties::new(plugin, Location::default());
    for (name, v) in params {
        p.set(*name, v.clone(), None).unwrap();
    }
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

fn flipz(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.y, -v.z)
}

fn uniform_sphere(rng: &mut Uniform) -> Vec3 {
    let z = 1.0 - 2.0 * rng.next_f32();
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * rng.next_f32();
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// A direction at |cos θ| = 10^−k, k ∈ [0.5, 6], on a random side.
fn grazing(rng: &mut Uniform) -> Vec3 {
    let z = 10f32.powf(-0.5 - 5.5 * rng.next_f32());
    let r = (1.0 - z * z).sqrt();
    let phi = 2.0 * PI * rng.next_f32();
    let z = if rng.next_f32() < 0.5 { z } else { -z };
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// A direction between the shading tangent plane (z = 0) and the tangent plane of a geometric
/// normal tilted by 0.5°–35° from the shading normal: w·ng and w.z of opposite signs.
fn wedge(rng: &mut Uniform) -> Vec3 {
    let tilt = (0.5 + 34.5 * rng.next_f32()).to_radians();
    let phi = 2.0 * PI * rng.next_f32();
    let ng = Vec3::new(tilt.sin() * phi.cos(), tilt.sin() * phi.sin(), tilt.cos());
    loop {
        let w = uniform_sphere(rng);
        if w.dot(ng) * w.z < 0.0 {
            return w;
        }
    }
}

/// `v` rotated by a random angle up to `max_angle` (radians) about a random axis.
fn jitter(rng: &mut Uniform, v: Vec3, max_angle: f32) -> Vec3 {
    let axis = uniform_sphere(rng).cross(v).normalize_or_zero();
    if axis == Vec3::ZERO {
        return v;
    }
    let a = max_angle * rng.next_f32();
    (v * a.cos() + axis.cross(v) * a.sin() + axis * axis.dot(v) * (1.0 - a.cos())).normalize()
}

/// Incident directions: uniform over the sphere, grazing, and in the tangent-plane wedges.
fn incident_directions(rng: &mut Uniform, n: usize) -> Vec<Vec3> {
    (0..n)
        .map(|i| match i % 3 {
            0 => uniform_sphere(rng),
            1 => grazing(rng),
            _ => wedge(rng),
        })
        .collect()
}

/// Outgoing directions for `wi`: uniform, grazing, wedge, the mirror and the (η = 1.5) refracted
/// directions and the BSDF's own samples, each jittered by up to 0.5°–20°.
fn outgoing_directions(rng: &mut Uniform, b: &Bsdf, mode: TransportMode, wi: Vec3, n: usize) -> Vec<Vec3> {
    let mirror = Vec3::new(-wi.x, -wi.y, wi.z);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let spread = (0.5 + 19.5 * rng.next_f32() * rng.next_f32()).to_radians();
        let w = match i % 6 {
            0 => uniform_sphere(rng),
            1 => grazing(rng),
            2 => wedge(rng),
            3 => jitter(rng, mirror, spread),
            4 => {
                let (_, cos_t, _, eta_ti) = fresnel_dielectric(wi.z, 1.5);
                let t = if cos_t != 0.0 { fresnel::refract(wi, Vec3::Z, cos_t, eta_ti) } else { -wi };
                jitter(rng, t.normalize(), spread)
            }
            _ => match b.sample(mode, UV, wi, rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32())) {
                Some(s) if i % 12 == 5 => s.wo,
                Some(s) => jitter(rng, s.wo.normalize(), 0.2 * spread),
                None => uniform_sphere(rng),
            },
        };
        out.push(w);
    }
    out
}

/// The bound of eval/pdf at (wi, wo), or `None` where no bound is claimed.
type Bound = Box<dyn Fn(TransportMode, Vec3, Vec3) -> Option<f32>>;

struct Case {
    name: String,
    bsdf: Bsdf,
    bound: Bound,
}

fn k_g(kind: &str) -> f32 {
    if kind == "beckmann" {
        K_BECKMANN
    } else {
        1.0
    }
}

fn diffuse_case(name: &str, refl: f32) -> Case {
    let bsdf = make("diffuse", &[("reflectance", f(refl))]);
    Case { name: name.into(), bsdf, bound: Box::new(move |_, _, _| Some(refl)) }
}

fn rough_conductor_case(distr: &'static str, params: Vec<(&'static str, Value)>, spec: f32, visible: bool) -> Case {
    let mut p = params;
    p.push(("distribution", st(distr)));
    p.push(("specular_reflectance", f(spec)));
    p.push(("sample_visible", Value::Bool(visible)));
    let name = format!("roughconductor {distr} {p:?}");
    let bsdf = make("roughconductor", &p);
    let k = k_g(distr);
    Case { name, bsdf, bound: Box::new(move |_, _, _| visible.then_some(k * spec)) }
}

fn rough_dielectric_case(distr: &'static str, params: Vec<(&'static str, Value)>, visible: bool) -> Case {
    let mut p = params;
    p.push(("distribution", st(distr)));
    p.push(("sample_visible", Value::Bool(visible)));
    let name = format!("roughdielectric {distr} {p:?}");
    let bsdf = make("roughdielectric", &p);
    let Bsdf::RoughDielectric(rd) = &bsdf else { unreachable!() };
    let eta = rd.eta;
    let s_r = rd.specular_reflectance.as_ref().map_or(1.0, |t| t.eval(UV).max_element());
    let s_t = rd.specular_transmittance.as_ref().map_or(1.0, |t| t.eval(UV).max_element());
    let k = k_g(distr);
    let bound = move |mode: TransportMode, wi: Vec3, wo: Vec3| {
        if !visible {
            return None;
        }
        Some(if wi.z * wo.z > 0.0 {
            k * s_r
        } else {
            let far = if wi.z > 0.0 { eta } else { 1.0 / eta };
            let scale = if mode == TransportMode::Radiance { 1.0 / (far * far) } else { 1.0 };
            k * s_t * scale
        })
    };
    Case { name, bsdf, bound: Box::new(bound) }
}

fn rough_plastic_case(distr: &'static str, params: Vec<(&'static str, Value)>) -> Case {
    let mut p = params;
    p.push(("distribution", st(distr)));
    let name = format!("roughplastic {distr} {p:?}");
    let bsdf = make("roughplastic", &p);
    let Bsdf::RoughPlastic(rp) = &bsdf else { unreachable!() };
    let rp = rp.clone();
    let w = specular_sampling_weight(&rp.diffuse_reflectance, rp.specular_reflectance.as_ref());
    let s = rp.specular_reflectance.as_ref().map_or(1.0, |t| t.eval(UV).max_element());
    let nonlinear = p.iter().any(|(n, v)| *n == "nonlinear" && matches!(v, Value::Bool(true)));
    let rho =
        internal_scattering(rp.diffuse_reflectance.eval(UV), rp.tables().internal_reflectance, nonlinear).max_element();
    let k = k_g(distr);
    let visible = rp.distr.sample_visible;
    let bound = move |_: TransportMode, wi: Vec3, wo: Vec3| {
        if !visible || wi.z <= 0.0 || wo.z <= 0.0 {
            return visible.then_some(0.0);
        }
        let t_i = rp.transmittance(wi.z);
        let p = (1.0 - t_i) * w / ((1.0 - t_i) * w + t_i * (1.0 - w));
        let h = (wi + wo).normalize();
        let spec = k * s * fresnel_dielectric(wi.dot(h), rp.eta).0 / p;
        let diff = rho * w.max(1.0 - w) / (rp.eta * rp.eta * (1.0 - w));
        Some(spec.max(diff))
    };
    Case { name, bsdf, bound: Box::new(bound) }
}

fn plastic_case(params: Vec<(&'static str, Value)>) -> Case {
    let name = format!("plastic {params:?}");
    let bsdf = make("plastic", &params);
    let Bsdf::Plastic(pl) = &bsdf else { unreachable!() };
    let w = specular_sampling_weight(&pl.diffuse_reflectance, pl.specular_reflectance.as_ref());
    let nonlinear = params.iter().any(|(n, v)| *n == "nonlinear" && matches!(v, Value::Bool(true)));
    let rho =
        internal_scattering(pl.diffuse_reflectance.eval(UV), fresnel_diffuse_reflectance(1.0 / pl.eta), nonlinear)
            .max_element();
    let eta = pl.eta;
    let bound = move |_: TransportMode, _: Vec3, wo: Vec3| {
        let f_o = fresnel_dielectric(wo.z.max(0.0), eta).0;
        Some(rho * (1.0 - f_o) * w.max(1.0 - w) / (eta * eta * (1.0 - w)))
    };
    Case { name, bsdf, bound: Box::new(bound) }
}

/// `twosided` around `front` (and `back`), with the nested cases' bounds on each side.
fn two_sided_case(front: Case, back: Option<Case>) -> Case {
    let name = format!("twosided({}, {})", front.name, back.as_ref().map_or("same", |b| b.name.as_str()));
    let mut p = vec![("a", Value::Bsdf(Arc::new(front.bsdf.clone())))];
    if let Some(b) = &back {
        p.push(("b", Value::Bsdf(Arc::new(b.bsdf.clone()))));
    }
    let bsdf = make("twosided", &p);
    let (fb, bb) = (front.bound, back.map(|b| b.bound));
    let bound = move |mode: TransportMode, wi: Vec3, wo: Vec3| {
        if wi.z >= 0.0 {
            fb(mode, wi, wo)
        } else {
            bb.as_ref().unwrap_or(&fb)(mode, flipz(wi), flipz(wo))
        }
    };
    Case { name, bsdf, bound: Box::new(bound) }
}

fn cases() -> Vec<Case> {
    let mut v = vec![diffuse_case("diffuse 0.5", 0.5), diffuse_case("diffuse 1", 1.0)];
    for distr in ["beckmann", "ggx"] {
        for (a, spec) in [(0.5f32, 1.0f32), (0.1, 0.7), (0.02, 1.0)] {
            v.push(rough_conductor_case(distr, vec![("alpha", f(a))], spec, true));
        }
        v.push(rough_conductor_case(distr, vec![("alpha_u", f(0.3)), ("alpha_v", f(0.05))], 1.0, true));
        v.push(rough_conductor_case(distr, vec![("alpha", f(0.2))], 1.0, false));
        for a in [0.5f32, 0.2, 0.05, 0.01] {
            v.push(rough_dielectric_case(distr, vec![("alpha", f(a)), ("int_ior", f(1.5)), ("ext_ior", f(1.0))], true));
        }
        v.push(rough_dielectric_case(
            distr,
            vec![("alpha_u", f(0.3)), ("alpha_v", f(0.08)), ("int_ior", f(1.33)), ("specular_transmittance", f(0.8))],
            true,
        ));
        v.push(rough_dielectric_case(distr, vec![("alpha", f(0.2))], false));
        for a in [0.4f32, 0.1, 0.03] {
            v.push(rough_plastic_case(distr, vec![("alpha", f(a))]));
        }
        v.push(rough_plastic_case(
            distr,
            vec![
                ("alpha", f(0.2)),
                ("nonlinear", Value::Bool(true)),
                ("diffuse_reflectance", rgb(0.1, 0.5, 0.9)),
                ("specular_reflectance", f(0.7)),
            ],
        ));
    }
    v.push(plastic_case(vec![]));
    v.push(plastic_case(vec![
        ("diffuse_reflectance", rgb(0.8, 0.4, 0.1)),
        ("specular_reflectance", f(0.3)),
        ("int_ior", f(1.8)),
        ("nonlinear", Value::Bool(true)),
    ]));
    v.push(two_sided_case(diffuse_case("diffuse 0.8", 0.8), None));
    v.push(two_sided_case(
        rough_plastic_case("ggx", vec![("alpha", f(0.1))]),
        Some(rough_conductor_case("beckmann", vec![("alpha", f(0.05))], 1.0, true)),
    ));
    v.push(two_sided_case(rough_conductor_case("ggx", vec![("alpha", f(0.05))], 0.9, true), None));
    v
}

/// Largest eval/pdf over bound seen, for the report of a passing run.
#[derive(Default)]
struct Worst {
    ratio_over_bound: f32,
    at: String,
}

/// eval, pdf and eval_pdf of a BSDF (or of a deliberately broken one, in the harness's test).
type Query<'a> = &'a dyn Fn(TransportMode, Vec3, Vec3) -> (Rgb, f32, (Rgb, f32));

fn query(b: &Bsdf) -> impl Fn(TransportMode, Vec3, Vec3) -> (Rgb, f32, (Rgb, f32)) + '_ {
    move |mode, wi, wo| (b.eval(mode, UV, wi, wo), b.pdf(mode, UV, wi, wo), b.eval_pdf(mode, UV, wi, wo))
}

/// Properties 1–3 at one pair; the message of the first one violated.
fn check_pair(
    name: &str,
    q: Query,
    bound: &Bound,
    mode: TransportMode,
    wi: Vec3,
    wo: Vec3,
    worst: &mut Worst,
) -> std::result::Result<(), String> {
    let (v, p, (v2, p2)) = q(mode, wi, wo);
    let at = || format!("{name} {mode:?} wi {wi} (z {:e}) wo {wo} (z {:e})", wi.z, wo.z);
    if (v - v2).abs().max_element() > 1e-6 * v.max_element() || (p - p2).abs() > 1e-6 * p {
        return Err(format!("{}: eval_pdf ({v2}, {p2}) vs eval {v}, pdf {p}", at()));
    }
    let fmax = v.max_element();
    if fmax > 0.0 && !(p > 0.0) {
        return Err(format!("{}: eval {v} > 0 where pdf = {p}", at()));
    }
    if fmax > 0.0 {
        if let Some(bound) = bound(mode, wi, wo) {
            let r = fmax / p;
            if !(r <= bound * (1.0 + ROUNDING)) {
                return Err(format!("{}: eval/pdf = {r} (eval {v}, pdf {p}) above the bound {bound}", at()));
            }
            if bound > 0.0 && r / bound > worst.ratio_over_bound {
                *worst = Worst { ratio_over_bound: r / bound, at: at() };
            }
        }
    }
    Ok(())
}

fn check_samples(case: &Case, mode: TransportMode, wi: Vec3, rng: &mut Uniform, n: usize) {
    let b = &case.bsdf;
    for _ in 0..n {
        let Some(s) = b.sample(mode, UV, wi, rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32())) else {
            continue;
        };
        if s.lobe & flags::DELTA != 0 {
            continue;
        }
        let (v, p) = b.eval_pdf(mode, UV, wi, s.wo);
        let at = format!("{} {mode:?} wi {wi} (z {:e}) sampled wo {} (z {:e})", case.name, wi.z, s.wo, s.wo.z);
        assert!(p > 0.0, "{at}: pdf() = 0 at a sampled direction (sample pdf {})", s.pdf);
        assert!((s.pdf - p).abs() <= 1e-3 * p, "{at}: sample pdf {} vs pdf() {p}", s.pdf);
        let w = v / p;
        let tol = 1e-3 * w.max_element().max(s.weight.max_element()) + 1e-7;
        assert!((s.weight - w).abs().max_element() <= tol, "{at}: weight {} vs eval/pdf {w}", s.weight);
    }
}

fn run(filter: impl Fn(&str) -> bool) {
    for case in cases().into_iter().filter(|c| filter(&c.name)) {
        let mut rng = Uniform::new(0x5eed ^ case.name.len() as u64);
        let mut worst = Worst::default();
        let modes: &[TransportMode] =
            if case.bsdf.flags() & flags::GLOSSY_TRANSMISSION != 0 { &[RAD, IMP] } else { &[RAD] };
        for &mode in modes {
            for wi in incident_directions(&mut rng, 600) {
                for wo in outgoing_directions(&mut rng, &case.bsdf, mode, wi, 240) {
                    if let Err(e) = check_pair(&case.name, &query(&case.bsdf), &case.bound, mode, wi, wo, &mut worst) {
                        panic!("{e}");
                    }
                }
                // Closer to grazing, the half vector recomputed from (wi, wo) in f32 differs from
                // the sampled microfacet normal enough to move the pdf by more than 1e-3.
                if wi.z.abs() >= GRAZING_SAMPLE_LIMIT {
                    check_samples(&case, mode, wi, &mut rng, 24);
                }
            }
        }
        eprintln!("{}: largest eval/pdf / bound {:.5} ({})", case.name, worst.ratio_over_bound, worst.at);
    }
}

#[test]
fn eval_implies_pdf_and_bounded_weight_reflection() {
    run(|n| !n.starts_with("roughdielectric"));
}

#[test]
fn eval_implies_pdf_and_bounded_weight_rough_dielectric() {
    run(|n| n.starts_with("roughdielectric"));
}

/// Families without smooth lobes: zero eval and pdf everywhere (their delta lobes never meet a
/// direction another strategy produced), and a weight-1 furnace for the sampled lobe.
#[test]
fn delta_families_have_no_smooth_values() {
    let mut rng = Uniform::new(77);
    for (name, b) in [
        ("conductor", make("conductor", &[])),
        ("dielectric", make("dielectric", &[])),
        ("thindielectric", make("thindielectric", &[])),
        ("twosided(conductor)", make("twosided", &[("a", Value::Bsdf(Arc::new(make("conductor", &[]))))])),
    ] {
        for wi in incident_directions(&mut rng, 300) {
            for wo in [uniform_sphere(&mut rng), grazing(&mut rng), wedge(&mut rng), reflect(wi, Vec3::Z), -wi] {
                for mode in [RAD, IMP] {
                    assert_eq!(b.eval_pdf(mode, UV, wi, wo), (Rgb::ZERO, 0.0), "{name} wi {wi} wo {wo}");
                }
            }
        }
    }
}

/// The checks reject the inconsistencies they are meant to find, planted in a rough dielectric
/// (GGX, α = 0.2, η = 1.5): a pdf that is 0 from inside the medium (a side-convention error:
/// property 1), the density of a 4× smoother lobe with the rough lobe's values (a sampler
/// narrower than its BSDF: property 2), and the pdf of the swapped interface η = 1/1.5 (the
/// relative IOR taken on the wrong side: both).
#[test]
fn the_checks_reject_inconsistent_bsdfs() {
    let good = rough_dielectric_case("ggx", vec![("alpha", f(0.2)), ("int_ior", f(1.5)), ("ext_ior", f(1.0))], true);
    let narrow = make("roughdielectric", &[("alpha", f(0.05)), ("int_ior", f(1.5)), ("distribution", st("ggx"))]);
    let swapped = make(
        "roughdielectric",
        &[("alpha", f(0.2)), ("int_ior", f(1.0)), ("ext_ior", f(1.5)), ("distribution", st("ggx"))],
    );
    let b = &good.bsdf;
    let with_pdf = |pdf: &dyn Fn(TransportMode, Vec3, Vec3) -> f32, mode: TransportMode, wi: Vec3, wo: Vec3| {
        let (v, p) = (b.eval(mode, UV, wi, wo), pdf(mode, wi, wo));
        (v, p, (v, p))
    };
    let inside_zero =
        |m, wi: Vec3, wo| with_pdf(&|m, wi: Vec3, wo| if wi.z < 0.0 { 0.0 } else { b.pdf(m, UV, wi, wo) }, m, wi, wo);
    let narrower = |m, wi, wo| with_pdf(&|m, wi, wo| narrow.pdf(m, UV, wi, wo), m, wi, wo);
    let wrong_side = |m, wi, wo| with_pdf(&|m, wi, wo| swapped.pdf(m, UV, wi, wo), m, wi, wo);
    let count = |q: Query, what: &str| {
        let mut rng = Uniform::new(3);
        let mut worst = Worst::default();
        let mut n = 0;
        for wi in incident_directions(&mut rng, 200) {
            for wo in outgoing_directions(&mut rng, b, RAD, wi, 60) {
                if let Err(e) = check_pair("planted", q, &good.bound, RAD, wi, wo, &mut worst) {
                    n += e.contains(what) as usize;
                }
            }
        }
        n
    };
    assert_eq!(count(&query(b), ""), 0);
    assert!(count(&inside_zero, "where pdf = 0") > 100);
    assert!(count(&narrower, "above the bound") > 100);
    assert!(count(&wrong_side, "where pdf = 0") > 100);
    assert!(count(&wrong_side, "above the bound") > 100);
}
