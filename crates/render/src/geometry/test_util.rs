//! Shared checks for the shape tests: self-intersection of spawned rays, Monte Carlo
//! consistency of `sample_direction` / `pdf_direction`, and the chi-square test of
//! `sample_direction` against `pdf_direction` (with the `chi2` harness).

use super::*;
use crate::math::{Frame, PI};
use crate::sampler::Sampler;

/// Uniform direction on the unit sphere.
pub fn uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Spawn `n` random rays off random hit points of `shapes[0]` and count those that hit the same
/// shape again "at t ≈ 0" (t < `eps`, for directions not within ~0.6° of the tangent plane), or
/// the very same triangle at any t (a planar primitive cannot see itself).
pub fn spawn_self_intersections(shapes: &[Shape], accel: &Accel, n: usize, eps: f32) -> usize {
    let shape = &shapes[0];
    let scale = shape.bbox().diagonal().max(1e-3);
    let is_mesh = matches!(shape.kind, ShapeKind::Mesh(_));
    let mut rng = Sampler::from_seed(42, 7);
    let mut bad = 0;
    let mut tested = 0;
    while tested < n {
        // Find a surface point by shooting at a sampled point from a random side.
        let ps = shape.sample_position(rng.next_2d());
        let w = uniform_sphere(rng.next_2d());
        let ray = Ray::new(ps.p + w * scale, -w);
        let Some(hit) = accel.intersect(&ray) else { continue };
        let si = shapes[hit.shape as usize].interaction(&ray, &hit, hit.shape);
        let d = uniform_sphere(rng.next_2d());
        let grazing = d.dot(si.ng).abs() < 1e-2;
        tested += 1;
        if let Some(h2) = accel.intersect(&si.spawn_ray(d)) {
            let same_prim = is_mesh && h2.shape == si.shape && h2.prim == si.prim;
            let near = h2.shape == si.shape && h2.t < eps && !grazing;
            if same_prim || near {
                bad += 1;
            }
        }
        // The shadow-ray variant toward a point beyond: must not be blocked by the start itself.
        let target = si.p + d * scale * 0.5;
        let r2 = si.spawn_ray_to(target);
        if let Some(h2) = accel.intersect(&r2) {
            if is_mesh && h2.shape == si.shape && h2.prim == si.prim {
                bad += 1;
            }
        }
    }
    bad
}

/// Sum of `pdf_direction` over the hits of the ray from `ref_p` along `d` (the first hit only,
/// or every hit when `all_hits`).
pub fn pdf_along(shape: &Shape, accel: &Accel, ref_p: Vec3, d: Vec3, all_hits: bool) -> f64 {
    let mut ray = Ray::new(ref_p, d);
    let mut sum = 0.0f64;
    for _ in 0..32 {
        let Some(hit) = accel.intersect(&ray) else { break };
        let si = shape.interaction(&ray, &hit, 0);
        let pdf = shape.pdf_direction(ref_p, si.p, si.ng);
        assert!(pdf.is_finite() && pdf >= 0.0, "pdf {} at {:?}", pdf, si.p);
        sum += pdf as f64;
        if !all_hits {
            break;
        }
        ray = si.spawn_ray(d);
    }
    sum
}

/// The bin of direction `d` for the distribution check: 8 azimuth sectors around `axis` times 2
/// rings split at `cos_split`.
fn bin_of(frame: &Frame, cos_split: f32, d: Vec3) -> usize {
    let l = frame.to_local(d);
    let phi = l.y.atan2(l.x) + PI;
    let sector = ((phi / (2.0 * PI) * 8.0) as usize).min(7);
    sector * 2 + (l.z > cos_split) as usize
}

/// Check `shape`'s direction sampling seen from `ref_p`:
///
/// 1. ∫ pdf_direction dω = 1, estimated with `n` uniform sphere directions traced against the
///    shape (summing over every hit along a ray when `all_hits`, as area sampling reaches hidden
///    points too; the first hit otherwise), within 5 standard errors;
/// 2. each sample's pdf equals `pdf_direction` at the sampled point, the point lies on the shape
///    along `d` at `dist`;
/// 3. the fractions of samples in 16 direction bins match the integrals of the pdf over the bins
///    (estimated as in 1), within 5 combined standard errors.
pub fn check_direction_sampling(shape: &Shape, ref_p: Vec3, n: usize, all_hits: bool) {
    let shapes = std::slice::from_ref(shape);
    let accel = Accel::new(shapes).unwrap();
    let mut rng = Sampler::from_seed(1234, 99);

    // Bins around the axis toward the shape, split at the median cos of a pilot set.
    let axis = (shape.bbox().center() - ref_p).normalize();
    let frame = Frame::from_normal(axis);
    let mut pilot: Vec<f32> =
        (0..2001).filter_map(|_| shape.sample_direction(ref_p, rng.next_2d())).map(|ds| ds.d.dot(axis)).collect();
    assert!(pilot.len() > 1900, "too many failed samples: {}", 2001 - pilot.len());
    pilot.sort_by(|a, b| a.total_cmp(b));
    let cos_split = pilot[pilot.len() / 2];

    // 1. and the expected bin masses.
    let inv_q = 4.0 * std::f64::consts::PI;
    let (mut sum, mut sum2) = (0.0f64, 0.0f64);
    let mut bin_sum = [0.0f64; 16];
    let mut bin_sum2 = [0.0f64; 16];
    for _ in 0..n {
        let d = uniform_sphere(rng.next_2d());
        let f = pdf_along(shape, &accel, ref_p, d, all_hits) * inv_q;
        sum += f;
        sum2 += f * f;
        if f > 0.0 {
            let b = bin_of(&frame, cos_split, d);
            bin_sum[b] += f;
            bin_sum2[b] += f * f;
        }
    }
    let nf = n as f64;
    let mean = sum / nf;
    let se = ((sum2 / nf - mean * mean).max(0.0) / nf).sqrt();
    assert!((mean - 1.0).abs() < 5.0 * se + 2e-3, "∫pdf dω = {} ± {} (expected 1)", mean, se);

    // 2. and the observed bin counts.
    let m = n / 2;
    let mut counts = [0u32; 16];
    let mut got = 0usize;
    for _ in 0..m {
        let Some(ds) = shape.sample_direction(ref_p, rng.next_2d()) else { continue };
        got += 1;
        assert!(ds.pdf.is_finite() && ds.pdf > 0.0);
        assert!((ds.d.length() - 1.0).abs() < 1e-5);
        assert!(((ds.p - ref_p).length() - ds.dist).abs() <= 1e-4 * ds.dist.max(1.0));
        assert!((ds.p - ref_p - ds.d * ds.dist).length() <= 1e-4 * ds.dist.max(1.0));
        assert!((ds.n.length() - 1.0).abs() < 1e-4);
        let pdf = shape.pdf_direction(ref_p, ds.p, ds.n);
        assert!((pdf - ds.pdf).abs() <= 1e-3 * ds.pdf, "sampled pdf {} vs pdf_direction {}", ds.pdf, pdf);
        // The point lies on the shape along the ray.
        let mut ray = Ray::new(ref_p, ds.d);
        let mut found = false;
        for _ in 0..32 {
            let Some(hit) = accel.intersect(&ray) else { break };
            let si = shape.interaction(&ray, &hit, 0);
            let dist = (si.p - ref_p).length();
            if (dist - ds.dist).abs() <= 2e-3 * ds.dist.max(1.0) {
                found = true;
                break;
            }
            if !all_hits || dist > ds.dist * 1.01 {
                break;
            }
            ray = si.spawn_ray(ds.d);
        }
        // Samples that graze the silhouette may miss the tessellation/analytic test by a hair.
        let grazing = ds.d.dot(ds.n).abs() < 1e-3;
        assert!(found || grazing, "sampled point {:?} at dist {} not found along the ray", ds.p, ds.dist);
        counts[bin_of(&frame, cos_split, ds.d)] += 1;
    }
    assert!(got as f64 > 0.99 * m as f64, "too many failed samples: {} of {}", m - got, m);

    // 3.
    for b in 0..16 {
        let e = bin_sum[b] / nf;
        let e_var = ((bin_sum2[b] / nf - e * e).max(0.0)) / nf;
        let o = counts[b] as f64 / got as f64;
        let o_var = (o * (1.0 - o)).max(1.0 / got as f64) / got as f64;
        let tol = 5.0 * (e_var + o_var).sqrt() + 1e-3;
        assert!((o - e).abs() < tol, "bin {}: sampled fraction {} vs ∫pdf {} (tol {})", b, o, e, tol);
    }
}

/// Number of chi-square tests in the geometry family (Šidák correction).
pub const CHI2_TESTS: usize = 5;

/// Chi-square goodness-of-fit test of `shape.sample_direction(ref_p, ·)` against the density of
/// directions given by `pdf_direction` at the points a ray along each direction hits (summed
/// over every hit when `all_hits`, as area sampling reaches hidden points too). Directions are
/// expressed in a frame whose z axis points at the shape, so its image covers whole rings of
/// the (φ, cos θ) grid.
pub fn chi2_direction_sampling(shape: &Shape, ref_p: Vec3, all_hits: bool) {
    let shapes = std::slice::from_ref(shape);
    let accel = Accel::new(shapes).unwrap();
    let axis = (shape.bbox().center() - ref_p).normalize();
    let frame = Frame::from_normal(axis);
    let cfg = chi2::Config { sample_count: 500_000, test_count: CHI2_TESTS, ..chi2::Config::default() };
    let report = chi2::test_directions(
        &cfg,
        |u| shape.sample_direction(ref_p, Vec2::new(u[0], u[1])).map(|ds| frame.to_local(ds.d).to_array()),
        |d| pdf_along(shape, &accel, ref_p, frame.to_world(Vec3::from_array(d)).normalize(), all_hits),
    );
    if let Err(e) = report {
        panic!("chi-square test of sample_direction from {:?} failed: {}", ref_p, e);
    }
}
