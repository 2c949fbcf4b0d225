//! Tests of the guided sampling routine at one vertex, exactly as the integrators call it:
//! χ² goodness of fit of [`GuidedBsdf::sample`] against the combined density
//! [`GuidedBsdf::eval_pdf`] the integrator divides by (BSDF only, the radiance guide of `vorba`
//! and the product guide of `product`), the sample weights, unbiasedness of the one-sample MIS
//! estimator against plain BSDF sampling, robustness on adversarial input, and the rotation of
//! [`MaterialLobes::lobe`] from the shading frame into the record frame.
//!
//! What the χ² harness sees. [`GuidedBsdf::sample`] returns `None` for a direction where
//! f = 0 (such a sample would contribute nothing); delta-lobe samples are excluded from the
//! histogram (the closure returns `None`) like the failed ones. The law of the remaining samples
//! therefore has the density `pdf(d)·[f(d) ≠ 0]`, which integrates to the probability of a
//! returned non-delta sample, `c·(1 − P_delta)·M_bsdf + (1 − c)·M_guide` with M_bsdf the mass
//! of the smooth BSDF lobes where f ≠ 0 and M_guide that of the guide inside its chart where
//! f ≠ 0. The harness checks both that integral against the fraction of valid samples and the
//! histogram against the density.
//!
//! The harness hands the sampler three uniform numbers; the routine needs four. The fourth
//! (`u_sel`, the strategy choice) comes from an independent SplitMix64 stream of our own, one
//! draw per call, so every sampler input is still an independent uniform.

use std::sync::{Arc, OnceLock};

use chi2::{test_directions, Config, Uniform};
use guiding::sdtree::{DTree, DirectionalFilter, FractionLoss, SdRecord, SdTree};
use guiding::{reduce, Chart, Component, Gmm, GuideMixture, LambertDisk, LobeMixture, Mixture, ProductTerms};

use super::lobes::{roughness_rows, LobeConfig, MaterialLobes, MAX_ROUGHNESS_ROWS, ROW_RATIO};
use super::vertex::{Guide, GuidedBsdf};
use super::GuideDepth;
use crate::bsdf::{flags, Bsdf, TransportMode};
use crate::error::Location;
use crate::integrator::trace::ScatterSample as GuidedSample;
use crate::math::{Frame, Vec2, Vec3};
use crate::scene::properties::{Properties, Value};
use crate::spectrum::{self, luminance, Rgb};

const UV: Vec2 = Vec2::ZERO;
const RAD: TransportMode = TransportMode::Radiance;

/// Samples per χ² test.
const CHI2_SAMPLES: usize = 200_000;

/// Seed of the stream of strategy choices `u_sel` (independent of the harness's seed 0x5eed).
const SEL_SEED: u64 = 0x00c0_ffee_5e1e_c7ed;

// ---------------------------------------------------------------------------------------------
// materials and vertices

fn make(plugin: &str, params: &[(&str, Value)]) -> Bsdf {
    let mut p = Properties::new(plugin, Location::default());
    for (name, v) in params {
        p.set(*name, v.clone(), None).unwrap();
    }
    let b = Bsdf::from_props(&p).unwrap_or_else(|e| panic!("{plugin}: {e}"));
    p.check_unused().unwrap();
    b
}

fn fl(v: f32) -> Value {
    Value::Float(v as f64)
}

fn st(v: &str) -> Value {
    Value::String(v.to_string())
}

/// A direction at polar angle `theta` and azimuth `phi` (degrees).
fn dir(theta: f32, phi: f32) -> Vec3 {
    let (t, p) = (theta.to_radians(), phi.to_radians());
    Vec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
}

fn flipz(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.y, -v.z)
}

/// Indices into [`Fixture::bsdfs`].
const DIFFUSE: usize = 0;
const ROUGHPLASTIC: usize = 1;
const ROUGHCONDUCTOR: usize = 2;
const ANISOTROPIC: usize = 3;
const ROUGHDIELECTRIC: usize = 4;
const PLASTIC: usize = 5;
const TWOSIDED_MIXED: usize = 6;
const TWOSIDED_GLOSSY: usize = 7;

/// The test materials and their lobe tables, fitted once (cheaply) for every test.
struct Fixture {
    bsdfs: Vec<Bsdf>,
    lobes: MaterialLobes,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let rough = |a: f32| Arc::new(make("roughconductor", &[("alpha", fl(a)), ("distribution", st("ggx"))]));
        let bsdfs = vec![
            make("diffuse", &[("reflectance", fl(0.7))]),
            make("roughplastic", &[("alpha", fl(0.25)), ("distribution", st("ggx"))]),
            make("roughconductor", &[("alpha", fl(0.2)), ("material", st("Cu"))]),
            make("roughconductor", &[("alpha_u", fl(0.35)), ("alpha_v", fl(0.1)), ("distribution", st("ggx"))]),
            make("roughdielectric", &[("alpha", fl(0.3)), ("distribution", st("ggx"))]),
            make("plastic", &[]),
            make(
                "twosided",
                &[
                    ("a", Value::Bsdf(Arc::new(make("diffuse", &[("reflectance", fl(0.4))])))),
                    ("b", Value::Bsdf(rough(0.25))),
                ],
            ),
            make("twosided", &[("a", Value::Bsdf(rough(0.2)))]),
        ];
        let lobes = MaterialLobes::build(&bsdfs, &LobeConfig { samples: 1024, ..LobeConfig::default() })
            .unwrap_or_else(|e| panic!("{e}"));
        Fixture { bsdfs, lobes }
    })
}

/// A test case: a material and the directions `wi` (shading frame) to test it at.
struct Case {
    name: &'static str,
    bsdf: usize,
    wis: Vec<Vec3>,
}

fn cases() -> Vec<Case> {
    let front = || vec![dir(10.0, 30.0), dir(45.0, 120.0), dir(75.0, 250.0)];
    vec![
        Case { name: "diffuse", bsdf: DIFFUSE, wis: front() },
        Case { name: "roughplastic", bsdf: ROUGHPLASTIC, wis: front() },
        Case { name: "roughconductor Cu", bsdf: ROUGHCONDUCTOR, wis: front() },
        Case { name: "roughconductor anisotropic", bsdf: ANISOTROPIC, wis: front() },
        // Outside, inside (transmission out), inside beyond the critical angle (reflection).
        Case {
            name: "roughdielectric",
            bsdf: ROUGHDIELECTRIC,
            wis: vec![dir(40.0, 30.0), flipz(dir(25.0, 60.0)), flipz(dir(60.0, 250.0))],
        },
        Case { name: "plastic", bsdf: PLASTIC, wis: front() },
        Case {
            name: "twosided(diffuse, roughconductor) back",
            bsdf: TWOSIDED_MIXED,
            wis: vec![flipz(dir(30.0, 40.0)), flipz(dir(70.0, 200.0))],
        },
    ]
}

/// The glossy cases (those with a lobe table, i.e. a product guide).
fn glossy_cases() -> Vec<Case> {
    cases().into_iter().filter(|c| fixture().lobes.has_table(c.bsdf as u32)).collect()
}

/// The shading frame of the test vertex (world): a generic orientation.
fn shading_frame() -> Frame {
    Frame::from_normal(Vec3::new(0.3, -0.2, 1.0).normalize())
}

/// A record frame on the side of `wi` (shading frame) whose normal is tilted by `tilt` degrees
/// from the shading normal towards azimuth `azimuth`, with a tangent of its own (so it is also
/// rotated about the normal relative to the shading frame).
fn record_frame(shading: &Frame, wi: Vec3, tilt: f32, azimuth: f32) -> Frame {
    let side = if wi.z < 0.0 { -1.0 } else { 1.0 };
    let l = dir(tilt, azimuth);
    Frame::from_normal(shading.to_world(Vec3::new(l.x, l.y, l.z * side)).normalize())
}

/// The record frame of the χ² tests: tilted by 30°.
fn test_record(shading: &Frame, wi: Vec3) -> Frame {
    record_frame(shading, wi, 30.0, 100.0)
}

/// The mirror direction of `wi` (world).
fn mirror_world(shading: &Frame, wi: Vec3) -> Vec3 {
    shading.to_world(Vec3::new(-wi.x, -wi.y, wi.z))
}

/// A hand-built incident-radiance mixture in the Lambert disk of `record`: a lobe near the
/// mirror direction of `wi` (where a product has mass), a narrow correlated one elsewhere and a
/// broad one that spills over the disk's rim (failed samples).
fn radiance_mixture(shading: &Frame, wi: Vec3, record: &Frame) -> Gmm {
    let m = LambertDisk.to_chart(record.to_local(mirror_world(shading, wi)).to_array()).unwrap_or([0.0, 0.0]);
    Gmm::from_components(&[
        Component { weight: 0.4, mean: [m[0] + 0.1, m[1] - 0.05], cov: [0.03, 0.01, 0.05] },
        Component { weight: 0.35, mean: [-0.45, 0.5], cov: [0.02, -0.008, 0.03] },
        Component { weight: 0.25, mean: [0.0, 0.1], cov: [0.25, 0.02, 0.2] },
    ])
    .expect("a valid mixture")
}

/// The reduced radiance mixture as a frozen record keeps it (at most 4 components, bound 1e-3),
/// leaked (tests only).
fn reduced_guide_mixture(radiance: &Gmm) -> &'static GuideMixture<4> {
    let (reduced, _) = reduce(radiance, 4, 1e-3);
    let reduced = Mixture::<4>::from_components(&reduced.components().collect::<Vec<_>>()).expect("4 components");
    Box::leak(Box::new(GuideMixture::from_mixture(&reduced).expect("a valid mixture")))
}

/// The product guide as the integrator builds it (leaked: tests only): the reduced radiance
/// mixture times the material's lobe rotated into the record chart, `None` if they do not
/// overlap.
fn try_product_guide(bsdf: usize, shading: &Frame, wi: Vec3, record: &Frame, radiance: &Gmm) -> Option<Guide<'static>> {
    let (lobe, rotation) = fixture().lobes.lobe_at(bsdf as u32, Vec2::new(0.5, 0.5), shading, wi, record)?;
    let reduced = reduced_guide_mixture(radiance);
    let terms: &'static mut ProductTerms = Box::leak(Box::default());
    terms.compute(reduced, lobe, rotation).then_some(Guide::Product { frame: *record, radiance: reduced, lobe, terms })
}

/// [`try_product_guide`], which must succeed.
fn product_guide(bsdf: usize, shading: &Frame, wi: Vec3, record: &Frame, radiance: &Gmm) -> Guide<'static> {
    try_product_guide(bsdf, shading, wi, record, radiance)
        .unwrap_or_else(|| panic!("material {bsdf} wi {wi}: no lobe or no product"))
}

/// The frozen (render-time) form of a learnt mixture, leaked (tests only).
fn learnt_guide_mixture(m: &Gmm) -> &'static GuideMixture<8> {
    Box::leak(Box::new(GuideMixture::from_mixture(m).expect("a valid mixture")))
}

fn vertex<'a>(bsdf: &'a Bsdf, shading: Frame, wi: Vec3, guide: Guide<'a>, bsdf_fraction: f32) -> GuidedBsdf<'a> {
    GuidedBsdf { bsdf, mode: RAD, uv: UV, shading, wi, guide, bsdf_fraction }
}

// ---------------------------------------------------------------------------------------------
// χ²

/// χ² test of the non-delta samples of `gb` against `pdf(d)·[f(d) ≠ 0]` (see the module docs).
///
/// As in the BSDF tests, the histogram is taken in a frame whose pole is perpendicular to the
/// plane of incidence (in the shading frame), so that reflection and refraction lobes lie on its
/// equator, and the shading horizon (a discontinuity of the density) lies on the cell boundary
/// φ = ±π/2.
fn chi2_vertex(name: &str, gb: &GuidedBsdf, test_count: usize) {
    let (shading, wi) = (gb.shading, gb.wi);
    let horiz = Vec3::new(wi.x, wi.y, 0.0);
    let hz = if horiz.length() > 1e-4 { Vec3::Z.cross(horiz).normalize() } else { Vec3::Y };
    let hx = Vec3::Z;
    let hy = hz.cross(hx);
    let to_h = |d: Vec3| {
        let l = shading.to_local(d);
        Vec3::new(l.dot(hx), l.dot(hy), l.dot(hz))
    };
    let from_h = |d: Vec3| shading.to_world(hx * d.x + hy * d.y + hz * d.z);
    let cfg = Config { sample_count: CHI2_SAMPLES, test_count, ..Config::default() };
    let mut sel = Uniform::new(SEL_SEED);
    let r = test_directions(
        &cfg,
        |u| {
            let u_sel = sel.next_f32();
            let s = gb.sample(u_sel, u[0], Vec2::new(u[1], u[2]))?;
            if s.delta {
                return None;
            }
            Some(to_h(s.d).to_array())
        },
        |d| {
            let (f, pdf) = gb.eval_pdf(from_h(Vec3::from_array(d)));
            if f == Rgb::ZERO {
                0.0
            } else {
                pdf as f64
            }
        },
    );
    if let Err(e) = r {
        panic!("{name} wi {wi} c {}: {e}", gb.bsdf_fraction);
    }
}

fn count_wis(cases: &[Case]) -> usize {
    cases.iter().map(|c| c.wis.len()).sum()
}

#[test]
fn chi2_bsdf_only() {
    let fx = fixture();
    let cases = cases();
    let n = count_wis(&cases);
    let shading = shading_frame();
    for case in &cases {
        for &wi in &case.wis {
            // bsdf_fraction is irrelevant without a guide.
            let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, Guide::None, 0.3);
            chi2_vertex(case.name, &gb, n);
        }
    }
}

fn chi2_radiance(bsdf_fraction: f32) {
    let fx = fixture();
    let cases = cases();
    // Three forms of the radiance guide: as training learns it, frozen for `vorba`, and
    // reduced and frozen (`product` at diffuse vertices).
    let n = 3 * count_wis(&cases);
    let shading = shading_frame();
    for case in &cases {
        for &wi in &case.wis {
            let record = test_record(&shading, wi);
            let mixture = radiance_mixture(&shading, wi, &record);
            let guides = [
                ("radiance guide", Guide::Radiance { frame: record, mixture: &mixture }),
                ("frozen radiance guide", Guide::Learnt { frame: record, mixture: learnt_guide_mixture(&mixture) }),
                ("reduced radiance guide", Guide::Reduced { frame: record, mixture: reduced_guide_mixture(&mixture) }),
            ];
            for (name, guide) in guides {
                let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, guide, bsdf_fraction);
                chi2_vertex(&format!("{} ({name})", case.name), &gb, n);
            }
        }
    }
}

#[test]
fn chi2_radiance_guide_half_bsdf() {
    chi2_radiance(0.5);
}

#[test]
fn chi2_radiance_guide_fifth_bsdf() {
    chi2_radiance(0.2);
}

fn chi2_product(bsdf_fraction: f32) {
    let fx = fixture();
    let cases = glossy_cases();
    let n = count_wis(&cases);
    let shading = shading_frame();
    for case in &cases {
        for &wi in &case.wis {
            let record = test_record(&shading, wi);
            let radiance = radiance_mixture(&shading, wi, &record);
            let guide = product_guide(case.bsdf, &shading, wi, &record, &radiance);
            let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, guide, bsdf_fraction);
            chi2_vertex(&format!("{} (product guide)", case.name), &gb, n);
        }
    }
}

#[test]
fn chi2_product_guide_half_bsdf() {
    chi2_product(0.5);
}

#[test]
fn chi2_product_guide_fifth_bsdf() {
    chi2_product(0.2);
}

/// The ends of the range `guided`'s learnt selection renders with ([0.1, 0.9]).
#[test]
fn chi2_product_guide_at_the_learnt_selection_bounds() {
    chi2_product(0.1);
    chi2_product(0.9);
}

/// A quadtree as `ppg` learns it, leaked (tests only): four iterations of splats concentrated
/// around the mirror direction of `wi`, around a second direction on the other side of the
/// surface, and a uniform floor, each refined with ρ = 0.01 from the previous one.
fn tree_guide(shading: &Frame, wi: Vec3) -> &'static DTree {
    let mut tree = SdTree::new([-1.0; 3], [1.0; 3]);
    let (leaf, _) = tree.leaf_at([0.0; 3]);
    let targets = [mirror_world(shading, wi), shading.to_world(flipz(dir(50.0, 200.0)))];
    let mut rng = Uniform::new(0x7ee5);
    for _ in 0..4 {
        // A spatial threshold no leaf reaches: one leaf.
        tree.refine_and_reset(1e30, 20, 0.01);
        let mut splats = Vec::new();
        for i in 0..30_000 {
            let jitter = Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5);
            let d = match i % 3 {
                0 => (targets[0] + 0.2 * jitter).normalize(),
                1 => (targets[1] + 0.5 * jitter).normalize(),
                _ => (jitter + Vec3::splat(1e-3)).normalize(),
            };
            let radiance = if i % 3 == 2 { 0.05 } else { 1.0 };
            splats.push(SdRecord {
                leaf,
                d: d.to_array(),
                radiance,
                wo_pdf: 1.0,
                bsdf_pdf: 0.0,
                dtree_pdf: 0.0,
                product: 0.0,
                weight: 1.0,
            });
        }
        tree.record(&splats, DirectionalFilter::Nearest, FractionLoss::None);
        tree.build();
    }
    let tree: &'static SdTree = Box::leak(Box::new(tree));
    let sampling = tree.sampling(leaf);
    assert!(sampling.depth() >= 4 && sampling.mean() > 0.0, "the test tree learnt nothing");
    sampling
}

fn chi2_tree(bsdf_fraction: f32) {
    let fx = fixture();
    let cases = cases();
    let n = count_wis(&cases);
    let shading = shading_frame();
    for case in &cases {
        for &wi in &case.wis {
            let guide = Guide::Tree { tree: tree_guide(&shading, wi) };
            let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, guide, bsdf_fraction);
            chi2_vertex(&format!("{} (quadtree guide)", case.name), &gb, n);
        }
    }
}

#[test]
fn chi2_tree_guide_half_bsdf() {
    chi2_tree(0.5);
}

#[test]
fn chi2_tree_guide_fifth_bsdf() {
    chi2_tree(0.2);
}

#[test]
fn only_glossy_materials_have_lobes() {
    let fx = fixture();
    let shading = shading_frame();
    let wi = dir(30.0, 10.0);
    let record = test_record(&shading, wi);
    for (i, b) in fx.bsdfs.iter().enumerate() {
        // Transmissive materials are not guided, so they have no table.
        let transmissive = b.flags() & (flags::GLOSSY_TRANSMISSION | flags::DIFFUSE_TRANSMISSION) != 0;
        let glossy = b.flags() & flags::GLOSSY_REFLECTION != 0 && !transmissive;
        assert_eq!(fx.lobes.has_table(i as u32), glossy, "material {i}");
        // wi is on the front side: a lobe exists iff the front side itself is glossy.
        let front = match b {
            Bsdf::TwoSided(t) => &*t.front,
            other => other,
        };
        let front_glossy = front.flags() & flags::GLOSSY_REFLECTION != 0 && !transmissive;
        assert_eq!(
            fx.lobes.lobe(i as u32, Vec2::new(0.5, 0.5), &shading, wi, &record).is_some(),
            front_glossy,
            "material {i}"
        );
    }
    assert_eq!(glossy_cases().len(), 4);
}

// ---------------------------------------------------------------------------------------------
// weights, unbiasedness, robustness

/// Every guide of the tests for `case` at `wi`, with the mixtures they borrow kept alive by the
/// caller.
fn with_guides(case: &Case, wi: Vec3, mut run: impl FnMut(&str, Guide, f32)) {
    let shading = shading_frame();
    let record = test_record(&shading, wi);
    let radiance = radiance_mixture(&shading, wi, &record);
    run("none", Guide::None, 1.0);
    for c in [0.5, 0.2] {
        run("radiance", Guide::Radiance { frame: record, mixture: &radiance }, c);
        run("frozen radiance", Guide::Learnt { frame: record, mixture: learnt_guide_mixture(&radiance) }, c);
        run("reduced radiance", Guide::Reduced { frame: record, mixture: reduced_guide_mixture(&radiance) }, c);
        run("quadtree", Guide::Tree { tree: tree_guide(&shading, wi) }, c);
        if fixture().lobes.has_table(case.bsdf as u32) {
            run("product", product_guide(case.bsdf, &shading, wi, &record, &radiance), c);
        }
    }
}

/// Checks one returned sample: finite, consistent directions, and for a non-delta one
/// weight·pdf = f·|cos| and pdf = the routine's density at `d` (relative 1e-3).
fn check_sample(what: &str, gb: &GuidedBsdf, s: &GuidedSample) {
    assert!(s.d.is_finite() && (s.d.length() - 1.0).abs() < 1e-3, "{what}: d {}", s.d);
    assert!((gb.shading.to_world(s.wo) - s.d).length() < 1e-4, "{what}: wo {} vs d {}", s.wo, s.d);
    assert!(spectrum::is_finite(s.weight) && s.weight.min_element() >= 0.0, "{what}: weight {}", s.weight);
    assert!(s.pdf > 0.0 && s.pdf.is_finite(), "{what}: pdf {}", s.pdf);
    assert!(s.eta > 0.0 && s.eta.is_finite(), "{what}: eta {}", s.eta);
    if s.delta {
        assert!(gb.bsdf.flags() & (flags::DELTA_REFLECTION | flags::DELTA_TRANSMISSION) != 0, "{what}: delta");
        return;
    }
    let (f, pdf) = gb.eval_pdf(s.d);
    assert!((s.pdf - pdf).abs() <= 1e-3 * pdf, "{what} d {}: sample pdf {} vs pdf() {pdf}", s.d, s.pdf);
    assert!((gb.pdf(s.d) - pdf).abs() <= 1e-6 * pdf, "{what}: pdf() vs eval_pdf()");
    let wf = s.weight * s.pdf;
    assert!(
        (wf - f).abs().max_element() <= 1e-3 * f.max_element() + 1e-7,
        "{what} d {}: weight·pdf {wf} vs f·cos {f}",
        s.d
    );
}

#[test]
fn sample_weights_and_densities_agree() {
    let fx = fixture();
    let shading = shading_frame();
    for case in cases() {
        for &wi in &case.wis {
            with_guides(&case, wi, |guide_name, guide, c| {
                let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, guide, c);
                let what = format!("{} wi {wi} guide {guide_name} c {c}", case.name);
                let mut rng = Uniform::new(0x77);
                let (mut smooth, mut delta) = (0usize, 0usize);
                let n = 20_000;
                for _ in 0..n {
                    let u = [rng.next_f32(), rng.next_f32(), rng.next_f32(), rng.next_f32()];
                    if let Some(s) = gb.sample(u[0], u[1], Vec2::new(u[2], u[3])) {
                        check_sample(&what, &gb, &s);
                        if s.delta {
                            delta += 1;
                        } else {
                            smooth += 1;
                        }
                    }
                }
                // Most calls return a sample (the guides put most of their mass where f ≠ 0).
                assert!(smooth + delta > n / 4, "{what}: {smooth} + {delta} samples of {n}");
                if case.bsdf == PLASTIC {
                    assert!(delta > 0, "{what}: no delta sample");
                }
            });
        }
    }
}

/// Mean and standard error of the routine's sample weights (delta samples included, failed
/// samples as zero): an estimate of the directional albedo ∫ f·|cos| dω + delta albedo.
fn mean_weight(gb: &GuidedBsdf, seed: u64, n: usize) -> (Rgb, Rgb) {
    let mut rng = Uniform::new(seed);
    let (mut sum, mut sum2) = (glam::DVec3::ZERO, glam::DVec3::ZERO);
    for _ in 0..n {
        let u = [rng.next_f32(), rng.next_f32(), rng.next_f32(), rng.next_f32()];
        let w = gb.sample(u[0], u[1], Vec2::new(u[2], u[3])).map_or(Rgb::ZERO, |s| s.weight).as_dvec3();
        sum += w;
        sum2 += w * w;
    }
    let mean = sum / n as f64;
    let var = (sum2 / n as f64 - mean * mean).max(glam::DVec3::ZERO);
    (mean.as_vec3(), (var / n as f64).powf(0.5).as_vec3())
}

/// The one-sample MIS estimator is unbiased: with every guide its mean weight is the
/// directional albedo estimated independently by plain BSDF sampling (agreement within 4
/// combined standard errors per channel). This checks the delta weights `bs.weight / c` too.
#[test]
fn guided_estimator_matches_bsdf_sampling() {
    let fx = fixture();
    let shading = shading_frame();
    let n = 100_000;
    for case in cases() {
        for &wi in &case.wis {
            let plain = vertex(&fx.bsdfs[case.bsdf], shading, wi, Guide::None, 1.0);
            let (expect, expect_err) = mean_weight(&plain, 0x1234, n);
            with_guides(&case, wi, |guide_name, guide, c| {
                if !guide.is_some() {
                    return;
                }
                let gb = vertex(&fx.bsdfs[case.bsdf], shading, wi, guide, c);
                let (got, err) = mean_weight(&gb, 0x4321, n);
                let tol = 4.0 * (err * err + expect_err * expect_err).powf(0.5) + 1e-6;
                assert!(
                    (got - expect).abs().cmple(tol).all(),
                    "{} wi {wi} guide {guide_name} c {c}: mean weight {got} vs BSDF sampling {expect} (± {tol})",
                    case.name
                );
            });
        }
    }
}

/// Mixtures that stress the sampler: a near-singular component, an almost degenerate
/// correlation, one so broad that nearly every sample fails, a needle on the disk's rim and one
/// far outside the disk.
fn adversarial_mixtures() -> Vec<Gmm> {
    let c = |weight: f32, mean: [f32; 2], cov: [f32; 3]| Component { weight, mean, cov };
    let mixtures = [
        vec![c(1.0, [0.2, 0.1], [1e-9, 0.0, 1e-9])],
        vec![c(0.5, [0.0, 0.0], [0.5, 0.499_99, 0.5]), c(0.5, [0.3, -0.3], [1e-7, 0.0, 1e-2])],
        vec![c(1.0, [0.0, 0.0], [1e4, 0.0, 1e4])],
        vec![c(0.9, [LambertDisk::RADIUS, 0.0], [1e-6, 0.0, 1e-6]), c(0.1, [0.0, 0.0], [0.1, 0.0, 0.1])],
        vec![c(1.0, [3.0, -3.0], [0.01, 0.0, 0.01])],
    ];
    mixtures.iter().map(|m| Gmm::from_components(m).expect("a valid mixture")).collect()
}

#[test]
fn no_nan_or_inf_on_adversarial_input() {
    let fx = fixture();
    let mut bsdfs: Vec<(usize, &Bsdf)> = fx.bsdfs.iter().enumerate().collect();
    let extra = [
        make("conductor", &[("material", st("Au"))]),
        make("dielectric", &[]),
        make("thindielectric", &[]),
        make("roughconductor", &[("alpha", fl(1e-4)), ("distribution", st("ggx"))]),
    ];
    bsdfs.extend(extra.iter().map(|b| (usize::MAX, b)));
    let shading = shading_frame();
    let wis = [
        Vec3::Z,
        -Vec3::Z,
        Vec3::X,
        Vec3::new(1.0, 0.0, 1e-6).normalize(),
        Vec3::new(0.0, 1.0, -1e-6).normalize(),
        dir(89.9, 33.0),
        flipz(dir(60.0, 10.0)),
    ];
    let us = [0.0f32, 1e-7, 0.5, 0.999_999_94, 1.0];
    let probes: Vec<Vec3> =
        (0..64).map(|i| dir(180.0 * (i / 8) as f32 / 7.0, 360.0 * (i % 8) as f32 / 8.0 + 7.0)).collect();
    let mixtures = adversarial_mixtures();
    for &(index, bsdf) in &bsdfs {
        for wi in wis {
            // A record tilted a little, one tilted to the horizon and one facing away from wi.
            for tilt in [20.0, 89.0, 170.0] {
                let record = record_frame(&shading, wi, tilt, 45.0);
                let mut guides = vec![("none", usize::MAX, Guide::None)];
                for (k, m) in mixtures.iter().enumerate() {
                    guides.push(("radiance", k, Guide::Radiance { frame: record, mixture: m }));
                    guides.push((
                        "frozen radiance",
                        k,
                        Guide::Learnt { frame: record, mixture: learnt_guide_mixture(m) },
                    ));
                    if index != usize::MAX {
                        if let Some(g) = try_product_guide(index, &shading, wi, &record, m) {
                            guides.push(("product", k, g));
                        }
                    }
                }
                for (kind, k, guide) in guides {
                    for c in [0.5, 0.05] {
                        let gb = vertex(bsdf, shading, wi, guide, c);
                        let what = || format!("{bsdf:?} wi {wi} tilt {tilt} guide {kind} mixture {k} c {c}");
                        for &d in &probes {
                            let (f, pdf) = gb.eval_pdf(d);
                            assert!(
                                spectrum::is_finite(f) && pdf.is_finite() && pdf >= 0.0,
                                "{}: eval_pdf({d})",
                                what()
                            );
                        }
                        for &u_sel in &[0.0, 0.3, 0.7, 0.999_999_94] {
                            for &u1 in &us {
                                for &ux in &us {
                                    for &uy in &us {
                                        if let Some(s) = gb.sample(u_sel, u1, Vec2::new(ux, uy)) {
                                            assert!(
                                                s.d.is_finite()
                                                    && (s.d.length() - 1.0).abs() < 1e-3
                                                    && spectrum::is_finite(s.weight)
                                                    && s.weight.min_element() >= 0.0
                                                    && s.pdf > 0.0
                                                    && s.pdf.is_finite(),
                                                "{}: {s:?}",
                                                what()
                                            );
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// lobe rotation

/// Mean and covariance `[xx, xy, yy]` of a mixture (untruncated, over the plane).
fn mixture_moments(m: &LobeMixture) -> ([f64; 2], [f64; 3]) {
    let (mut mean, mut second) = ([0f64; 2], [0f64; 3]);
    for c in m.components() {
        let (w, mu, cov) = (c.weight as f64, c.mean.map(|v| v as f64), c.cov.map(|v| v as f64));
        mean[0] += w * mu[0];
        mean[1] += w * mu[1];
        second[0] += w * (cov[0] + mu[0] * mu[0]);
        second[1] += w * (cov[1] + mu[0] * mu[1]);
        second[2] += w * (cov[2] + mu[1] * mu[1]);
    }
    (mean, [second[0] - mean[0] * mean[0], second[1] - mean[0] * mean[1], second[2] - mean[1] * mean[1]])
}

/// Mean and covariance, in the Lambert disk of `record`, of the normalised BSDF value f
/// (without the cosine, as the tables fit it) over the reflected directions on the side of
/// `wi`, by BSDF sampling: sample weights f·|cos|/pdf divided by |cos θo|.
fn lobe_moments_sampled(bsdf: &Bsdf, shading: &Frame, wi: Vec3, record: &Frame, n: usize) -> ([f64; 2], [f64; 3]) {
    let mut rng = Uniform::new(0xfeed);
    let (mut sw, mut m, mut s) = (0f64, [0f64; 2], [0f64; 3]);
    for _ in 0..n {
        let Some(bs) = bsdf.sample(RAD, UV, wi, rng.next_f32(), Vec2::new(rng.next_f32(), rng.next_f32())) else {
            continue;
        };
        if bs.lobe & flags::DELTA != 0 || !(bs.wo.z * wi.z > 0.0) {
            continue;
        }
        let Some(p) = LambertDisk.to_chart(record.to_local(shading.to_world(bs.wo)).to_array()) else { continue };
        let w = (luminance(bs.weight) / bs.wo.z.abs()) as f64;
        let (x, y) = (p[0] as f64, p[1] as f64);
        sw += w;
        m[0] += w * x;
        m[1] += w * y;
        s[0] += w * x * x;
        s[1] += w * x * y;
        s[2] += w * y * y;
    }
    let mean = [m[0] / sw, m[1] / sw];
    (mean, [s[0] / sw - mean[0] * mean[0], s[1] / sw - mean[0] * mean[1], s[2] / sw - mean[1] * mean[1]])
}

/// `shading` rotated about its normal by `angle` degrees, flipped to the side of `wi`
/// (right-handed: (s', −t', −n)), as a record frame.
fn rotated_record(shading: &Frame, wi: Vec3, angle: f32) -> Frame {
    let (sn, cs) = angle.to_radians().sin_cos();
    let s = shading.s * cs + shading.t * sn;
    let t = shading.t * cs - shading.s * sn;
    if wi.z < 0.0 {
        Frame { s, t: -t, n: -shading.n }
    } else {
        Frame { s, t, n: shading.n }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The record frame equal to the shading frame flipped to the side of `wi`.
fn identity_record(shading: &Frame, wi: Vec3) -> Frame {
    rotated_record(shading, wi, 0.0)
}

/// `a` and `b` have the same components (means 1e-4 absolute, covariances 1e-4 relative).
fn assert_same_lobe(what: &str, a: &LobeMixture, b: &LobeMixture) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (ca, cb) in a.components().zip(b.components()) {
        let scale = ca.cov[0].abs().max(ca.cov[2].abs());
        assert!(
            (ca.weight - cb.weight).abs() < 1e-6
                && (ca.mean[0] - cb.mean[0]).abs() < 1e-4
                && (ca.mean[1] - cb.mean[1]).abs() < 1e-4
                && ca.cov.iter().zip(&cb.cov).all(|(x, y)| (x - y).abs() <= 1e-4 * scale),
            "{what}: {ca:?} vs {cb:?}"
        );
    }
}

/// `lobe` rotated by `angle` radians about the normal.
fn rotated_lobe(lobe: &LobeMixture, angle: f32) -> LobeMixture {
    let (s, c) = angle.sin_cos();
    let mut out = LobeMixture::default();
    lobe.rotate_into(c, s, &mut out);
    out
}

/// With the record frame rotated about the normal relative to the shading frame, the lobe of an
/// isotropic rough conductor (front side, and the back side of a two-sided one) is centred on the
/// mirror direction of `wi` in the record's chart.
///
/// The sharp check is equivariance: for a record rotated by β about the normal, a point with
/// coordinates p in the chart of the (side-flipped) shading frame has coordinates R(∓β)·p (−β
/// on the front; +β on the back, where the flipped frame (s, −t, −n) turns the other way), so
/// the lobe must be the unrotated one turned by that angle ([`Mixture::rotated`]) to rounding.
/// The physical checks: the mean is within 0.1 of the mirror direction and within 0.06 of the
/// centroid of f sampled from the BSDF (the table snaps wi to the nearest of 24 θ bins, ≤ 1.9°
/// or 0.03 in the chart; fitting 1024 samples of a lobe of standard deviation ≈ 0.25 adds about
/// 0.01; the f lobe's centroid sits a little off the mirror direction), while a wrong rotation
/// sign would put the centre 2·r·sin β ≥ 0.9 away in these cases.
#[test]
fn lobe_of_isotropic_material_follows_the_mirror_direction() {
    let fx = fixture();
    let shading = shading_frame();
    let cases = [
        (ROUGHCONDUCTOR, dir(30.0, 15.0)),
        (ROUGHCONDUCTOR, dir(50.0, 200.0)),
        (TWOSIDED_GLOSSY, flipz(dir(30.0, 15.0))),
        (TWOSIDED_GLOSSY, flipz(dir(50.0, 200.0))),
    ];
    for (index, wi) in cases {
        let unrotated = fx
            .lobes
            .lobe(index as u32, Vec2::new(0.5, 0.5), &shading, wi, &identity_record(&shading, wi))
            .expect("a lobe");
        for angle in [70.0f32, -120.0] {
            let what = format!("material {index} wi {wi} rotation {angle}°");
            let record = rotated_record(&shading, wi, angle);
            let lobe = fx.lobes.lobe(index as u32, Vec2::new(0.5, 0.5), &shading, wi, &record).expect("a lobe");
            let turn = if wi.z < 0.0 { angle } else { -angle };
            assert_same_lobe(&what, &lobe, &rotated_lobe(&unrotated, turn.to_radians()));
            let (mean, _) = mixture_moments(&lobe);
            let mirror = LambertDisk.to_chart(record.to_local(mirror_world(&shading, wi)).to_array()).expect("mirror");
            let mirror = mirror.map(|v| v as f64);
            let (sampled, _) = lobe_moments_sampled(&fx.bsdfs[index], &shading, wi, &record, 100_000);
            assert!(dist(mean, mirror) < 0.1, "{what}: lobe mean {mean:?} vs mirror {mirror:?}");
            assert!(dist(mean, sampled) < 0.06, "{what}: lobe mean {mean:?} vs sampled centroid {sampled:?}");
        }
    }
}

/// Orientation (radians, modulo π) of the major axis of the covariance `[xx, xy, yy]`.
fn major_axis(c: [f64; 3]) -> f64 {
    0.5 * (2.0 * c[1]).atan2(c[0] - c[2])
}

/// The smallest angle between two axes (modulo π).
fn axis_difference(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

/// An anisotropic rough conductor (α_u = 0.35 along the shading tangent s, α_v = 0.1) seen from a
/// record frame whose tangent is the shading bitangent (rotated by +90°: s_r = t, t_r = −s).
///
/// Sharp check: the lobe is the unrotated one turned by −90°. Physical checks against f
/// sampled from the BSDF: the major axis of the lobe's covariance lies within 10° of the sampled
/// one (a swapped axis is 90° off; the variances differ by a factor ≥ 5, so the axis is well
/// defined), at normal incidence it is the record's y axis (s = −t_r), and the mean is within
/// 0.15 of the sampled centroid. That last tolerance is loose: the lobe spans much of the disk
/// (standard deviation ≈ 0.7 along its major axis, so the rim truncates it and the untruncated
/// mixture's mean differs from the samples'), and a 1024-sample fit of it is noisy, but it is
/// still a sixth of the ≥ 0.9 a wrong rotation sign would make (wi at 30–40°). wi lies on the
/// centres of the table's φ bins (multiples of 45°).
#[test]
fn lobe_of_anisotropic_material_follows_the_tangent() {
    let fx = fixture();
    let shading = shading_frame();
    let record = Frame { s: shading.t, t: -shading.s, n: shading.n };
    for wi in [Vec3::Z, dir(35.0, 0.0), dir(35.0, 90.0), dir(40.0, 45.0), dir(30.0, 225.0)] {
        let lobe = fx.lobes.lobe(ANISOTROPIC as u32, Vec2::new(0.5, 0.5), &shading, wi, &record).expect("a lobe");
        let unrotated = fx.lobes.lobe(ANISOTROPIC as u32, Vec2::new(0.5, 0.5), &shading, wi, &shading).expect("a lobe");
        assert_same_lobe(&format!("wi {wi}"), &lobe, &rotated_lobe(&unrotated, -std::f32::consts::FRAC_PI_2));
        let (mean, cov) = mixture_moments(&lobe);
        let (s_mean, s_cov) = lobe_moments_sampled(&fx.bsdfs[ANISOTROPIC], &shading, wi, &record, 200_000);
        let what = format!("wi {wi}: lobe mean {mean:?} cov {cov:?}, sampled mean {s_mean:?} cov {s_cov:?}");
        assert!(s_cov[0].max(s_cov[2]) > 5.0 * s_cov[0].min(s_cov[2]), "{what}");
        assert!(axis_difference(major_axis(cov), major_axis(s_cov)) < 10f64.to_radians(), "{what}");
        if wi == Vec3::Z {
            let y = std::f64::consts::FRAC_PI_2;
            assert!(axis_difference(major_axis(cov), y) < 10f64.to_radians(), "{what}");
        }
        assert!(dist(mean, s_mean) < 0.15, "{what}");
    }
}

/// The lobe of a two-sided material's back side is the back BSDF's: for
/// `twosided(diffuse, roughconductor)` the back side's lobe is the conductor's, centred on the
/// mirror direction (a table fitted on the diffuse front would be centred on the normal). Same
/// checks and tolerances as for the isotropic conductor above.
#[test]
fn lobe_of_a_twosided_back_side_is_its_own() {
    let fx = fixture();
    let shading = shading_frame();
    for wi in [flipz(dir(30.0, 15.0)), flipz(dir(50.0, 200.0))] {
        let record = identity_record(&shading, wi);
        let lobe = fx.lobes.lobe(TWOSIDED_MIXED as u32, Vec2::new(0.5, 0.5), &shading, wi, &record).expect("a lobe");
        let (mean, _) = mixture_moments(&lobe);
        let mirror = LambertDisk.to_chart(record.to_local(mirror_world(&shading, wi)).to_array()).expect("mirror");
        let mirror = mirror.map(|v| v as f64);
        let (sampled, _) = lobe_moments_sampled(&fx.bsdfs[TWOSIDED_MIXED], &shading, wi, &record, 100_000);
        assert!(dist(mean, mirror) < 0.1, "wi {wi}: lobe mean {mean:?} vs mirror {mirror:?}");
        assert!(dist(mean, sampled) < 0.06, "wi {wi}: lobe mean {mean:?} vs sampled centroid {sampled:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// weight bound and the materials that are guided

/// Materials for the weight bound: the fixture's, and transmissive, two-sided and delta ones.
fn bound_materials() -> Vec<(usize, Bsdf)> {
    let mut out: Vec<(usize, Bsdf)> = fixture().bsdfs.iter().cloned().enumerate().collect();
    let extra = [
        make("roughdielectric", &[("alpha", fl(0.05)), ("distribution", st("ggx"))]),
        make("roughdielectric", &[("alpha", fl(0.5)), ("distribution", st("beckmann")), ("int_ior", fl(2.4))]),
        make("thindielectric", &[]),
        make("dielectric", &[]),
        make("twosided", &[("a", Value::Bsdf(Arc::new(make("roughplastic", &[("alpha", fl(0.1))]))))]),
        make("roughconductor", &[("alpha", fl(0.02)), ("distribution", st("beckmann"))]),
    ];
    out.extend(extra.into_iter().map(|b| (usize::MAX, b)));
    out
}

/// With one-sample MIS at fraction c a vertex's weight f/(c·p_bsdf + (1 − c)·p_guide) never
/// exceeds 1/c times f/p_bsdf, what BSDF sampling alone gives at that direction, and where the
/// guided routine returns a direction with f > 0 the BSDF's density there is positive. Over
/// random inputs: every material family (transmissive, two-sided, delta), incident directions
/// on both sides down to grazing, record frames tilted from the shading normal up to facing away
/// from it (a shading normal that differs from the surface the record was made on), every guide
/// (learnt, frozen, reduced, product, quadtree) and fractions from 0.05 to 0.9. A guide that
/// proposed a direction a BSDF's `eval` covers but its `pdf` does not would break the bound.
#[test]
fn guided_weight_is_bounded_by_bsdf_sampling() {
    let shading = shading_frame();
    let mut rng = Uniform::new(0xb0_0d);
    let materials = bound_materials();
    let mut checked = 0usize;
    for trial in 0..600 {
        let (index, bsdf) = &materials[trial % materials.len()];
        let theta = if trial % 7 == 0 { 89.9 } else { 85.0 * rng.next_f32() };
        let mut wi = dir(theta, 360.0 * rng.next_f32());
        if rng.next_f32() < 0.4 {
            wi = flipz(wi);
        }
        let record = record_frame(&shading, wi, 175.0 * rng.next_f32() * rng.next_f32(), 360.0 * rng.next_f32());
        let radiance = radiance_mixture(&shading, wi, &record);
        let mut guides = vec![
            ("radiance", Guide::Radiance { frame: record, mixture: &radiance }),
            ("frozen radiance", Guide::Learnt { frame: record, mixture: learnt_guide_mixture(&radiance) }),
            ("reduced radiance", Guide::Reduced { frame: record, mixture: reduced_guide_mixture(&radiance) }),
            ("quadtree", Guide::Tree { tree: tree_guide(&shading, wi) }),
        ];
        if *index != usize::MAX {
            guides.extend(try_product_guide(*index, &shading, wi, &record, &radiance).map(|g| ("product", g)));
        }
        let c = [0.05, 0.2, 0.5, 0.9][trial % 4];
        for (kind, guide) in guides {
            let gb = vertex(bsdf, shading, wi, guide, c);
            for _ in 0..200 {
                let u = [rng.next_f32(), rng.next_f32(), rng.next_f32(), rng.next_f32()];
                let Some(s) = gb.sample(u[0], u[1], Vec2::new(u[2], u[3])) else { continue };
                if s.delta {
                    continue;
                }
                let (f, p_bsdf) = bsdf.eval_pdf(RAD, UV, wi, s.wo);
                let what = || format!("{bsdf:?} wi {wi} c {c} guide {kind}: {s:?}, f {f}, p_bsdf {p_bsdf}");
                if s.weight.max_element() > 0.0 {
                    assert!(p_bsdf > 0.0, "{}: a direction with f > 0 that BSDF sampling cannot produce", what());
                }
                let bound = f / p_bsdf.max(f32::MIN_POSITIVE) / c;
                assert!(s.weight.cmple(bound * (1.0 + 1e-4) + Rgb::splat(1e-12)).all(), "{}: above {bound}", what());
                checked += 1;
            }
        }
    }
    assert!(checked > 100_000, "{checked}");
}

/// Every material the guided integrators guide scatters only to the side of `wi`, the
/// hemisphere the guide's chart covers (so a BSDF sample never carries an uncovered 1/c: see
/// [`super::GuidedSettings::guides`]), and no transmissive material is guided.
#[test]
fn guided_materials_scatter_only_on_the_guide_side() {
    let settings =
        super::GuidedSettings::from_props(super::GuideKind::Product, &Properties::new("product", Location::default()))
            .expect("default settings");
    let mut rng = Uniform::new(0x51de);
    let mut guided = 0;
    for (_, bsdf) in bound_materials() {
        let transmissive = bsdf.flags() & (flags::GLOSSY_TRANSMISSION | flags::DIFFUSE_TRANSMISSION) != 0;
        for k in 0..40 {
            let mut wi = dir(80.0 * rng.next_f32(), 360.0 * rng.next_f32());
            if k % 2 == 1 {
                wi = flipz(wi);
            }
            if !settings.guides(&bsdf, UV, wi) {
                continue;
            }
            assert!(!transmissive, "{bsdf:?} is transmissive but guided");
            guided += 1;
            for _ in 0..2000 {
                let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
                if let Some(bs) = bsdf.sample(RAD, UV, wi, u[0], Vec2::new(u[1], u[2])) {
                    if bs.lobe & flags::DELTA == 0 {
                        assert!(bs.wo.z * wi.z > 0.0, "{bsdf:?} wi {wi}: sampled {} on the other side", bs.wo);
                    }
                }
            }
        }
    }
    assert!(guided > 100, "{guided}");
}

/// KL(p‖q) of two lobes, estimated with samples of p (both are normalised densities).
fn lobe_kl(p: &LobeMixture, q: &LobeMixture, n: usize) -> f64 {
    let mut rng = Uniform::new(7);
    let (mut sum, mut count) = (0.0f64, 0usize);
    for _ in 0..n {
        let Some(x) = p.sample([rng.next_f32(), rng.next_f32(), rng.next_f32()]) else { continue };
        let (pp, qq) = (p.pdf(x) as f64, q.pdf(x) as f64);
        if pp > 0.0 {
            sum += (pp / qq.max(1e-30)).ln();
            count += 1;
        }
    }
    sum / count.max(1) as f64
}

/// A textured roughness picks its row at the hit: the lobe at a texel of alpha a is the lobe of
/// the material with constant alpha a (up to the noise of two independent fits: KL 0.02–0.06 at
/// 2048–8192 samples per bin), far from the lobes of the other texels' alphas (KL 0.5–2.5).
#[test]
fn textured_roughness_picks_the_row_at_the_hit() {
    use crate::texture::{BitmapTexture, FilterType, RgbImage, Texture, UvTransform, WrapMode};
    // The texture's range gives rows over [0.05, 0.5]; the middle texel takes the alpha of an
    // inner row, so every texel's own lobe is a row (up to the fits' noise).
    let rows = roughness_rows(0.05, 0.5);
    let alphas = [0.05f32, rows[rows.len() / 2], 0.5];
    // Three texels (nearest filter): u in [0, 1/3), [1/3, 2/3) and [2/3, 1).
    let image = RgbImage { width: 3, height: 1, data: alphas.iter().map(|&a| Vec3::splat(a)).collect(), grey: true };
    let texture = Texture::Bitmap(Arc::new(BitmapTexture::new(
        image,
        FilterType::Nearest,
        WrapMode::Clamp,
        UvTransform::IDENTITY,
    )));
    assert_eq!(texture.range_1(), (0.05, 0.5));
    let conductor = |alpha: Value| make("roughconductor", &[("alpha", alpha), ("distribution", st("ggx"))]);
    let mut bsdfs = vec![conductor(Value::Texture(texture))];
    bsdfs.extend(alphas.iter().map(|&a| conductor(fl(a))));
    let lobes = MaterialLobes::build(&bsdfs, &LobeConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let shading = Frame::from_normal(Vec3::Z);
    let wi = dir(35.0, 70.0);
    let lobe =
        |bsdf: usize, u: f32| lobes.lobe(bsdf as u32, Vec2::new(u, 0.5), &shading, wi, &shading).expect("a lobe");
    let texel_u = [1.0 / 6.0, 0.5, 5.0 / 6.0];
    for (i, &u) in texel_u.iter().enumerate() {
        let textured = lobe(0, u);
        let own = lobe_kl(&textured, &lobe(1 + i, 0.5), 20_000);
        // Without rows every texel would get one lobe, and this fails for two of the three.
        for j in (0..3).filter(|&j| j != i) {
            let other = lobe_kl(&textured, &lobe(1 + j, 0.5), 20_000);
            assert!(
                own < 0.1 * other,
                "alpha {}: KL to its own lobe {own}, to alpha {}'s {other}",
                alphas[i],
                alphas[j]
            );
        }
    }
}

/// The rows cover the range geometrically, within the spacing and count limits.
#[test]
fn roughness_rows_cover_the_range() {
    for (lo, hi) in [(0.05f32, 0.5f32), (0.01, 1.0), (0.001, 2.0), (0.2, 0.21)] {
        let rows = roughness_rows(lo, hi);
        assert!(rows.len() <= MAX_ROUGHNESS_ROWS && rows.len() >= 2, "{lo}..{hi}: {rows:?}");
        assert_eq!(rows[0], lo);
        assert!((rows[rows.len() - 1] / hi - 1.0).abs() < 1e-5, "{lo}..{hi}: {rows:?}");
        let ratio = rows.windows(2).map(|w| w[1] / w[0]).fold(0.0f32, f32::max);
        let needed = (hi / lo).powf(1.0 / (MAX_ROUGHNESS_ROWS - 1) as f32).max(ROW_RATIO);
        assert!(ratio > 1.0 && ratio <= needed * 1.0001, "{lo}..{hi}: ratio {ratio}");
    }
    // A constant texture: one row.
    assert_eq!(roughness_rows(0.3, 0.3), vec![0.3]);
}

/// The guiding's questions to `blendbsdf` and `normalmap` (their `BsdfModel` answers): a blend
/// of a glossy and a diffuse part is guided and gets a lobe table fitted to the blend; a blend
/// of two rough metals has the smaller roughness where both are present, and only the present
/// one's at weight 0 or 1; a normal-mapped material has the nested roughness and no table
/// (its lobes tilt over the surface: radiance-only product guiding).
#[test]
fn blend_and_normalmap_answer_the_guiding() {
    let bsdf = |b: Bsdf| Value::Bsdf(Arc::new(b));
    let rough = |alpha: f32| make("roughconductor", &[("alpha", fl(alpha)), ("distribution", st("ggx"))]);
    let diffuse = make("diffuse", &[]);
    let blend = |w: f32, a: Bsdf, b: Bsdf| make("blendbsdf", &[("weight", fl(w)), ("a", bsdf(a)), ("b", bsdf(b))]);
    let glossy_diffuse = blend(0.5, rough(0.01), diffuse.clone());
    let metals = blend(0.5, rough(0.02), rough(0.3));
    let first_only = blend(0.0, rough(0.02), rough(0.3));
    let second_only = blend(1.0, rough(0.02), rough(0.3));
    let mapped = make("normalmap", &[("normalmap", Value::Rgb(Rgb::new(0.6, 0.5, 0.9))), ("a", bsdf(rough(0.2)))]);
    let wi = dir(30.0, 10.0);
    let r = |b: &Bsdf| super::lobes::specular_roughness(b, UV, wi);
    assert_eq!(r(&glossy_diffuse), f32::INFINITY);
    assert_eq!(r(&metals), 0.02);
    assert_eq!(r(&first_only), 0.02);
    assert_eq!(r(&second_only), 0.3);
    assert_eq!(r(&mapped), 0.2);
    let settings =
        super::GuidedSettings::from_props(super::GuideKind::Product, &Properties::new("product", Location::default()))
            .unwrap();
    assert!(settings.guides(&glossy_diffuse, UV, wi));
    assert!(!settings.guides(&metals, UV, wi), "a near-delta part is not guided");
    assert!(settings.guides(&second_only, UV, wi));
    assert!(settings.guides(&mapped, UV, wi));
    let bsdfs = vec![glossy_diffuse, metals, mapped, blend(0.5, diffuse.clone(), diffuse)];
    let lobes =
        MaterialLobes::build(&bsdfs, &LobeConfig { samples: 256, theta_bins: 4, ..LobeConfig::default() }).unwrap();
    let has: Vec<bool> = (0..4).map(|i| lobes.has_table(i)).collect();
    assert_eq!(has, [true, true, false, false]);
    let shading = shading_frame();
    let record = test_record(&shading, wi);
    assert!(lobes.lobe(0, UV, &shading, wi, &record).is_some());
    assert!(lobes.lobe(2, UV, &shading, wi, &record).is_none());
}

#[test]
fn guide_depth_limits_the_guided_vertices() {
    let build = |v: &str| {
        let opts = [("guide_depth".to_string(), v.to_string())].into_iter().collect();
        crate::integrator::Integrator::new("guided", None, &opts)
    };
    let every = build("-1").unwrap();
    let every = every.guided().unwrap();
    assert!((0..100).all(|d| every.guides_depth(d)));
    let two = build("2").unwrap();
    let two = two.guided().unwrap();
    assert!(two.guides_depth(0) && two.guides_depth(1) && !two.guides_depth(2) && !two.guides_depth(7));
    let none = build("0").unwrap();
    assert!(!none.guided().unwrap().guides_depth(0));
    let err = build("-2").unwrap_err().to_string();
    assert!(err.contains("guide_depth"), "{err}");
    let err = build("deep").unwrap_err().to_string();
    assert!(err.contains("guide_depth") && err.contains("deep"), "{err}");
    // `auto` is `guided`'s default; `vorba` and `product` guide every vertex unless told.
    assert_eq!(build("auto").unwrap().guided().unwrap().guide_depth, GuideDepth::Auto);
    let default = |name: &str| {
        let i = crate::integrator::Integrator::new(name, None, &Default::default()).unwrap();
        i.guided().unwrap().guide_depth
    };
    assert_eq!(default("guided"), GuideDepth::Auto);
    assert_eq!(default("vorba"), GuideDepth::Every);
    assert_eq!(default("product"), GuideDepth::Every);
    // Where `auto` does not choose, it guides every vertex.
    assert!((0..100).all(|d| GuideDepth::Auto.guides(d)));
}
