//! Tests of the guiding field: creation, radii, lookups, refresh, determinism.

use super::*;
use crate::gmm::tests::{comp, cov_rot, iso};
use crate::gmm::Gmm;

pub(crate) fn v_add(a: Vec3, b: Vec3, s: f32) -> Vec3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn unit(v: Vec3) -> Vec3 {
    normalize(v).unwrap()
}

/// A frame turned by `beta` about its normal.
fn turned(f: &Frame, beta: f32) -> Frame {
    let (s, c) = beta.sin_cos();
    let t = [0, 1, 2].map(|k| c * f.tangent[k] + s * f.bitangent[k]);
    let b = [0, 1, 2].map(|k| -s * f.tangent[k] + c * f.bitangent[k]);
    Frame { tangent: t, bitangent: b, normal: f.normal }
}

/// A point uniform in the disk of radius `r` about `c` in the plane of `f`.
fn disk_point(rng: &mut chi2::Uniform, c: Vec3, f: &Frame, r: f32) -> Vec3 {
    let rr = r * rng.next_f32().sqrt();
    let a = 2.0 * std::f32::consts::PI * rng.next_f32();
    v_add(v_add(c, f.tangent, rr * a.cos()), f.bitangent, rr * a.sin())
}

/// A world direction drawn from `truth` in the Lambert disk of `f` (failures redrawn).
fn truth_dir(rng: &mut chi2::Uniform, truth: &Gmm, f: &Frame) -> Vec3 {
    // Directions within 0.6° of the horizon are redrawn too: the particle filter keeps only
    // directions with a cosine ≥ 1e−3 to the normal.
    loop {
        if let Some(d) = truth.sample_dir(&LambertDisk, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) {
            if d[2] >= 0.01 {
                return f.to_world(d);
            }
        }
    }
}

/// `count` particles on the disk (c, r) of the plane with normal `f.normal`, directions from
/// `truth` in the chart of `f`.
pub(crate) fn disk_particles(
    rng: &mut chi2::Uniform,
    c: Vec3,
    f: &Frame,
    r: f32,
    count: usize,
    truth: &Gmm,
    distance: f32,
) -> Vec<Particle> {
    (0..count)
        .map(|_| Particle {
            position: disk_point(rng, c, f, r),
            normal: f.normal,
            direction: truth_dir(rng, truth, f),
            weight: 0.5 + rng.next_f32(),
            distance,
        })
        .collect()
}

fn bounds10() -> Bounds {
    // Diagonal 10√3: P = 0.1732, radii in [0.01732, 0.1732].
    Bounds { min: [0.0; 3], max: [10.0; 3] }
}

fn broad() -> Gmm {
    Gmm::from_components(&[comp(0.6, [0.3, -0.2], iso(0.35)), comp(0.4, [-0.5, 0.4], cov_rot(0.3, 0.15, 0.5))]).unwrap()
}

fn sharp() -> Gmm {
    Gmm::from_components(&[comp(1.0, [0.2, 0.1], iso(0.04))]).unwrap()
}

/// Creates one record at (p, n) from `particles` in a fresh field.
fn one_record(config: FieldConfig, particles: &[Particle], p: Vec3, n: Vec3) -> GuidingField {
    let mut field = GuidingField::new(config, bounds10()).unwrap();
    field.add_particles(particles);
    field.end_pass();
    assert!(field.query_or_create(p, n).is_none());
    let r = field.flush();
    assert_eq!(r.created, 1, "{r:?}");
    field
}

fn mean_se(t: &[f64]) -> (f64, f64) {
    let n = t.len() as f64;
    let mean = t.iter().sum::<f64>() / n;
    let var = t.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The KL bound of the EM tests (see `em::tests::fitted_mixtures_are_close_to_the_truth`):
/// −ln P(D) + (d + 4√(2d))/(2N), d = 6K − 1.
fn kl_bound(k: usize, n: f64, mass_in_domain: f64) -> f64 {
    let d = (6 * k - 1) as f64;
    -mass_in_domain.ln() + (d + 4.0 * (2.0 * d).sqrt()) / (2.0 * n)
}

#[test]
fn records_recover_the_directional_distribution() {
    // A tilted surface; the truth lives in a frame turned by 1 rad about the normal, so the
    // record's chart is a rotation of the truth's: the test goes through world directions.
    let n = unit([0.3, -0.2, 0.93]);
    let frame = Frame::from_normal(n);
    let truth_frame = turned(&frame, 1.0);
    let c = [5.0, 5.0, 5.0];
    let mut rng = chi2::Uniform::new(21);
    for (name, truth) in [("two lobes", broad()), ("sharp", sharp())] {
        let mut ps = disk_particles(&mut rng, c, &truth_frame, 0.05, 400, &truth, 1.0);
        let true_count = ps.len();
        // Distractors at the same places, to be removed by the hemisphere filter: directions
        // below the surface, and particles on a surface at 60° (normal dot 0.5 < 0.707).
        let other = Frame::from_normal(unit(v_add(n, frame.tangent, 3f32.sqrt())));
        let mut distractors = disk_particles(&mut rng, c, &truth_frame, 0.05, 240, &truth, 1.0);
        for (i, p) in distractors.iter_mut().enumerate() {
            if i % 2 == 0 {
                p.direction = [-p.direction[0], -p.direction[1], -p.direction[2]];
            } else {
                p.normal = other.normal;
            }
        }
        ps.extend(distractors);
        // Far particles (beyond the maximum radius 0.17) of another distribution.
        ps.extend(disk_particles(&mut rng, v_add(c, frame.tangent, 0.5), &frame, 0.1, 500, &sharp(), 1.0));
        let field = one_record(FieldConfig::default(), &ps, c, n);
        let rec = field.lookup(c, n).unwrap();
        // The kNN radius covers the 250 nearest of the near disk: the far disk is not used, and
        // of the 250 nearest, those of the true distribution are kept.
        let mut d2: Vec<(f32, usize)> = ps.iter().enumerate().map(|(i, p)| (dist2(p.position, c), i)).collect();
        d2.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let kept = d2[..250].iter().filter(|t| t.1 < true_count).count();
        assert_eq!(rec.stats().last_found as usize, kept, "{name}");
        assert_eq!(rec.em().samples_seen() % kept as u64, 0);
        // KL(p_D ‖ q) by Monte Carlo over world directions of the truth.
        let m = 40_000;
        let (mut terms, mut tries) = (Vec::with_capacity(m), 0usize);
        while terms.len() < m {
            tries += 1;
            let Some(x) = truth.sample_in(&LambertDisk, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) else {
                continue;
            };
            let d = truth_frame.to_world(LambertDisk.to_dir(x).unwrap());
            let y = rec.to_chart(d).unwrap_or([9.0, 9.0]);
            terms.push(truth.log_pdf(x) as f64 - rec.mixture().log_pdf(y) as f64);
        }
        let p_d = m as f64 / tries as f64;
        let (kl, se) = mean_se(&terms);
        let kl = kl - p_d.ln();
        let bound = kl_bound(8, kept as f64, p_d);
        println!("{name}: {kept} particles, KL {kl:.4} ± {se:.4} (bound {bound:.4})");
        assert!(kl + 3.0 * se < bound, "{name}: KL {kl} ± {se} ≥ {bound}");
        // The same particles without the filter would describe another distribution: the
        // directions below the surface cannot even be charted, so the filter is what made the
        // fit possible. Check the record's density in world terms against the truth instead.
        let probe = truth_frame.to_world(LambertDisk.to_dir(truth.mean(0)).unwrap());
        let want = truth.pdf(truth.mean(0));
        let got = rec.pdf(probe);
        assert!(got > 0.5 * want && got < 2.0 * want, "{name}: pdf at the main lobe {got} vs {want}");
    }
}

#[test]
fn sampling_a_record_matches_its_pdf_chi2() {
    let n = unit([-0.4, 0.1, 0.9]);
    let frame = Frame::from_normal(n);
    let mut rng = chi2::Uniform::new(8);
    let c = [2.0, 3.0, 4.0];
    let ps = disk_particles(&mut rng, c, &frame, 0.05, 300, &broad(), 1.0);
    let field = one_record(FieldConfig::default(), &ps, c, n);
    let rec = field.lookup(c, n).unwrap();
    // Directions in the record's local frame for the harness (its pdf is per solid angle).
    let cfg = chi2::Config { res_x: 60, res_y: 30, test_count: 1, ..chi2::Config::default() };
    let f = *rec.frame();
    chi2::test_directions(&cfg, |u| rec.sample(u).map(|d| f.to_local(d)), |d| rec.pdf(f.to_world(d)) as f64)
        .unwrap_or_else(|e| panic!("{e}"));
}

/// R_α computed independently from a record's mixture: the narrowest standard deviation of each
/// component from its covariance, the Lambert-disk angle of the offset √5·σ.
fn r_alpha_ref(g: &Gmm, mean_distance: f64) -> f64 {
    let mut inv = 0.0;
    for c in g.components() {
        let (a, b, d) = (c.cov[0] as f64, c.cov[1] as f64, c.cov[2] as f64);
        let min_var = 0.5 * (a + d) - (0.25 * (a - d) * (a - d) + b * b).sqrt();
        let off = (5.0 * min_var).sqrt().min(2f64.sqrt());
        let theta = (1.0 - off * off / 2.0).clamp(0.01, 0.99999).acos();
        inv += c.weight as f64 / theta.tan();
    }
    mean_distance / inv
}

#[test]
fn validity_radius_clamps_and_criteria() {
    let n = [0.0, 0.0, 1.0];
    let frame = Frame::from_normal(n);
    let c = [5.0, 5.0, 5.0];
    let probe = GuidingField::new(FieldConfig::default(), bounds10()).unwrap();
    let (min_v, max_v) = probe.radius_range();
    let p_unit = 10.0 * 3f32.sqrt() * 0.01;
    assert!((min_v - 0.1 * p_unit).abs() < 1e-6 && (max_v - p_unit).abs() < 1e-6);
    let mut rng = chi2::Uniform::new(31);
    let kth_distance = |ps: &[Particle], k: usize| {
        let mut d: Vec<f32> = ps.iter().map(|p| dist2(p.position, c)).filter(|&d| d <= max_v * max_v).collect();
        d.sort_by(f32::total_cmp);
        d[k.min(d.len()) - 1].sqrt()
    };

    // Dense particles: the kNN radius is below the minimum, R = min validity.
    let ps = disk_particles(&mut rng, c, &frame, 0.2 * min_v, 1000, &broad(), 1.0);
    let f = one_record(FieldConfig::default(), &ps, c, n);
    assert_eq!(f.records()[0].radius(), min_v);
    assert!(!f.records()[0].stats().undersampled);

    // Fewer than 5 particles: R_min = max validity.
    let ps = disk_particles(&mut rng, c, &frame, 0.5 * min_v, 4, &broad(), 1.0);
    let f = one_record(FieldConfig::default(), &ps, c, n);
    assert_eq!(f.records()[0].radius(), max_v);
    assert!(f.records()[0].stats().undersampled);

    // Undersampled (5 ≤ found < 40): R = the kNN radius (between the clamps).
    let ps = disk_particles(&mut rng, c, &frame, 0.6 * max_v, 30, &broad(), 1.0);
    let f = one_record(FieldConfig::default(), &ps, c, n);
    let rec = &f.records()[0];
    assert!(rec.stats().undersampled && rec.stats().last_found == 30);
    assert_eq!(rec.radius(), kth_distance(&ps, 30));

    // Well sampled: R = clamp(max(0.5·r, min(r, R_α))) with r the distance of the 250th
    // particle; R_α scales with the particles' distance, so a sweep of distances visits the
    // three branches (R_min, R_α, R_max).
    let mut branches = [false; 3];
    let cases = [
        (sharp(), 1e-4f32),
        (broad(), 0.003),
        (sharp(), 0.8),
        (broad(), 0.15),
        (broad(), 0.25),
        (sharp(), 100.0),
        (broad(), 1.0),
    ];
    for (truth, dist) in cases {
        let ps = disk_particles(&mut rng, c, &frame, 0.9 * max_v, 600, &truth, dist);
        let f = one_record(FieldConfig::default(), &ps, c, n);
        let rec = &f.records()[0];
        assert!(!rec.stats().undersampled);
        let r = kth_distance(&ps, 250) as f64;
        let ra = r_alpha_ref(rec.mixture(), dist as f64);
        let want = (0.5 * r).max(r.min(ra)).clamp(min_v as f64, max_v as f64);
        let got = rec.radius() as f64;
        println!("distance {dist}: r {r:.4}, R_α {ra:.4}, R {got:.4}");
        assert!((got / want - 1.0).abs() < 1e-4, "distance {dist}: R {got} vs {want} (r {r}, R_α {ra})");
        branches[if ra <= 0.5 * r {
            0
        } else if ra < r {
            1
        } else {
            2
        }] = true;
    }
    assert_eq!(branches, [true; 3], "not every branch of the rule was exercised");
}

#[test]
fn neighbour_clamping() {
    let mut rng = chi2::Uniform::new(41);
    let c = [5.0, 5.0, 5.0];
    let n_a = [0.0, 0.0, 1.0];
    let fa = Frame::from_normal(n_a);
    // B's normal at dot 0.6 with A's: a neighbour for clamping (> 0.4), rejected by lookups.
    let n_b = unit([0.8, 0.0, 0.6]);
    let fb = Frame::from_normal(n_b);
    // C's normal at dot 0.3: not a neighbour.
    let n_c = unit([(1.0f32 - 0.09).sqrt(), 0.0, 0.3]);
    let fc = Frame::from_normal(n_c);
    let cfg = FieldConfig::default();
    let (min_v, max_v) = GuidingField::new(cfg.clone(), bounds10()).unwrap().radius_range();

    // 1. A large record (4 particles: R = max) is clamped back by a small new neighbour.
    let mut field = GuidingField::new(cfg.clone(), bounds10()).unwrap();
    field.add_particles(&disk_particles(&mut rng, c, &fa, 0.1 * min_v, 4, &broad(), 1.0));
    field.end_pass();
    field.query_or_create(c, n_a);
    field.flush();
    assert_eq!(field.records()[0].radius(), max_v);
    let d = 0.05;
    let pb = v_add(c, [1.0, 0.0, 0.0], d);
    let pc = v_add(c, [0.0, 1.0, 0.0], d);
    let mut ps = disk_particles(&mut rng, pb, &fb, 0.1 * min_v, 500, &broad(), 1.0);
    ps.extend(disk_particles(&mut rng, pc, &fc, 0.1 * min_v, 500, &broad(), 1.0));
    field.add_particles(&ps);
    field.end_pass();
    // A saw no particle of its hemisphere: its radius stays.
    assert_eq!(field.records()[0].radius(), max_v);
    assert!(field.lookup(pb, n_b).is_none() && field.lookup(pc, n_c).is_none());
    // C first (dot 0.3: no clamping either way), then B.
    field.query_or_create(pc, n_c);
    field.query_or_create(pb, n_b);
    let r = field.flush();
    assert_eq!(r.created, 2);
    let rb = field.lookup(pb, n_b).unwrap();
    let rc = field.lookup(pc, n_c).unwrap();
    assert_eq!(rb.radius(), min_v);
    assert_eq!(rc.radius(), min_v);
    let want = (min_v + dist2(pb, c).sqrt()).min(max_v);
    assert!((field.records()[0].radius() - want).abs() < 1e-6, "{} vs {want}", field.records()[0].radius());

    // 2. A new record's radius is bounded by a neighbour's reach: R_near = |x_B − x_A| + R_A.
    let mut field = GuidingField::new(cfg.clone(), bounds10()).unwrap();
    field.add_particles(&disk_particles(&mut rng, c, &fa, 0.2 * min_v, 1000, &broad(), 1.0));
    field.end_pass();
    field.query_or_create(c, n_a);
    field.flush();
    let ra = field.records()[0].radius();
    assert_eq!(ra, min_v);
    let d = 0.6 * min_v;
    let pb = v_add(c, [1.0, 0.0, 0.0], d);
    let ps = disk_particles(&mut rng, pb, &fb, 0.5 * max_v, 1500, &broad(), 100.0);
    field.add_particles(&ps);
    field.end_pass();
    field.query_or_create(pb, n_b);
    assert_eq!(field.flush().created, 1);
    let rec_b = &field.records()[1];
    let mut dd: Vec<f32> = ps.iter().map(|p| dist2(p.position, pb)).collect();
    dd.sort_by(f32::total_cmp);
    let r = dd[249].sqrt();
    let r_near = d + ra;
    assert!(r_near > 0.5 * r && r_near < r, "test geometry: {r_near} vs kNN radius {r}");
    assert!((rec_b.radius() - r_near).abs() < 1e-6, "{} vs {r_near}", rec_b.radius());

    // 3. Without neighbour clamping neither happens.
    let cfg_off = FieldConfig { neighbour_clamping: false, ..cfg };
    let mut field = GuidingField::new(cfg_off, bounds10()).unwrap();
    field.add_particles(&disk_particles(&mut rng, c, &fa, 0.2 * min_v, 1000, &broad(), 1.0));
    field.end_pass();
    field.query_or_create(c, n_a);
    field.flush();
    field.add_particles(&ps);
    field.end_pass();
    field.query_or_create(pb, n_b);
    field.flush();
    assert!((field.records()[1].radius() - r).abs() < 1e-6);
}

/// A scene of three surfaces (floor, wall, ramp) in the unit cube with a non-uniform particle
/// density, `size_mult` 0.1 so that radii span [0.0173, 0.173].
pub(crate) struct Scene {
    pub surfaces: Vec<(Vec3, Frame, Gmm)>,
}

impl Scene {
    pub(crate) fn new() -> Self {
        let ramp = Frame::from_normal(unit([0.0, -0.5, 0.85]));
        Scene {
            surfaces: vec![
                ([0.5, 0.5, 0.0], Frame::from_normal([0.0, 0.0, 1.0]), broad()),
                ([0.0, 0.5, 0.5], Frame::from_normal([1.0, 0.0, 0.0]), sharp()),
                ([0.6, 0.6, 0.5], ramp, crate::gmm::tests::disk_mixtures()[1].1),
            ],
        }
    }

    pub(crate) fn config() -> FieldConfig {
        FieldConfig { size_mult: 0.1, ..FieldConfig::default() }
    }

    pub(crate) fn bounds() -> Bounds {
        Bounds { min: [0.0; 3], max: [1.0; 3] }
    }

    /// A point on surface `s` (square of side 1 about its centre), density rising along the
    /// tangent.
    fn point(&self, rng: &mut chi2::Uniform, s: usize) -> Vec3 {
        let (c, f, _) = &self.surfaces[s];
        let u = rng.next_f32().powf(0.4) - 0.5;
        let v = rng.next_f32() - 0.5;
        v_add(v_add(*c, f.tangent, u), f.bitangent, v)
    }

    pub(crate) fn particles(&self, seed: u64, count: usize) -> Vec<Particle> {
        let mut rng = chi2::Uniform::new(seed);
        (0..count)
            .map(|i| {
                let s = i % self.surfaces.len();
                let (_, f, g) = &self.surfaces[s];
                Particle {
                    position: self.point(&mut rng, s),
                    normal: f.normal,
                    direction: truth_dir(&mut rng, g, f),
                    weight: 0.2 + rng.next_f32(),
                    distance: 0.3 + rng.next_f32(),
                }
            })
            .collect()
    }

    pub(crate) fn queries(&self, seed: u64, count: usize) -> Vec<(Vec3, Vec3)> {
        let mut rng = chi2::Uniform::new(seed);
        (0..count)
            .map(|i| {
                let s = i % self.surfaces.len();
                (self.point(&mut rng, s), self.surfaces[s].1.normal)
            })
            .collect()
    }
}

/// Trains a field on the scene: `passes` passes of particles, each followed by queries.
pub(crate) fn train(scene: &Scene, passes: u32, particles: usize, queries: usize) -> GuidingField {
    let mut field = GuidingField::new(Scene::config(), Scene::bounds()).unwrap();
    for pass in 0..passes {
        field.add_particles(&scene.particles(100 + pass as u64, particles));
        field.end_pass();
        for (p, n) in scene.queries(200 + pass as u64, queries) {
            field.query_or_create(p, n);
        }
    }
    field.flush();
    field
}

/// The answer of the lookup rule by brute force over all records.
fn brute_lookup(field: &GuidingField, p: Vec3, n: Vec3) -> Option<u32> {
    let (_, max_v) = field.radius_range();
    let mut best: Option<(f32, u32)> = None;
    for (i, r) in field.records().iter().enumerate() {
        let d = dist2(p, r.position()).sqrt();
        let nt = 2.0 * (1.001 - dot(n, r.normal())).max(0.0).sqrt();
        if d > r.radius() || nt > 1.0 {
            continue;
        }
        let score = d / max_v + nt;
        if best.is_none_or(|(s, _)| score < s) {
            best = Some((score, i as u32));
        }
    }
    best.map(|b| b.1)
}

fn lookup_queries(scene: &Scene, seed: u64, count: usize) -> Vec<(Vec3, Vec3)> {
    let mut rng = chi2::Uniform::new(seed);
    let mut qs = scene.queries(seed, count);
    for q in qs.iter_mut() {
        // Off the surface a little, normals perturbed (some beyond the 41° limit), a few flipped.
        q.0 = v_add(q.0, q.1, 0.02 * (rng.next_f32() - 0.5));
        let k = rng.next_f32();
        let jitter = [rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5];
        q.1 = unit(v_add(q.1, jitter, if k < 0.5 { 0.3 } else { 1.6 }));
        if k > 0.95 {
            q.1 = [-q.1[0], -q.1[1], -q.1[2]];
        }
    }
    qs
}

#[test]
fn lookups_return_the_nearest_valid_record() {
    let scene = Scene::new();
    let field = train(&scene, 2, 30_000, 3000);
    let nrec = field.records().len();
    println!("{nrec} records, {} bytes", field.memory_bytes());
    assert!(nrec > 50, "{nrec}");
    let radii: Vec<f32> = field.records().iter().map(|r| r.radius()).collect();
    let (lo, hi) = field.radius_range();
    assert!(radii.iter().all(|&r| r >= lo && r <= hi));
    assert!(radii.iter().any(|&r| r < 0.5 * hi) && radii.iter().any(|&r| r > 0.5 * hi), "radii should vary");
    let qs = lookup_queries(&scene, 7, 20_000);
    let (mut found, mut rejected) = (0, 0);
    for &(p, n) in &qs {
        let got = field.lookup(p, n).map(|r| r.index);
        assert_eq!(got, brute_lookup(&field, p, n), "at {p:?} {n:?}");
        if got.is_some() {
            found += 1;
        } else {
            rejected += 1;
        }
    }
    assert!(found > 10_000 && rejected > 1000, "{found} found, {rejected} rejected");
    // Wrong normals are rejected at a record's own position; beyond the radius too.
    for (i, r) in field.records().iter().enumerate().step_by(7) {
        let p = r.position();
        let nn = r.normal();
        assert_eq!(field.lookup(p, nn).map(|x| x.index), brute_lookup(&field, p, nn));
        assert!(field.lookup(p, nn).is_some(), "record {i} does not answer at its own position");
        let flipped = [-nn[0], -nn[1], -nn[2]];
        assert!(field.lookup(p, flipped).is_none());
        // At 45° from its normal (dot 0.707 < 0.751) the record itself is rejected.
        let tilted = unit(v_add(nn, r.frame().tangent, 1.0));
        if let Some(x) = field.lookup(p, tilted) {
            assert_ne!(x.index as usize, i);
        }
    }
}

#[test]
fn an_isolated_record_is_valid_within_its_radius_only() {
    let mut rng = chi2::Uniform::new(2);
    let c = [5.0, 5.0, 5.0];
    let n = [0.0, 0.0, 1.0];
    let f = Frame::from_normal(n);
    let field = one_record(FieldConfig::default(), &disk_particles(&mut rng, c, &f, 0.1, 400, &broad(), 1.0), c, n);
    let r = field.records()[0].radius();
    assert!(field.lookup(v_add(c, f.tangent, 0.999 * r), n).is_some());
    assert!(field.lookup(v_add(c, f.tangent, 1.001 * r), n).is_none());
    assert!(field.lookup(v_add(c, n, 0.999 * r), n).is_some());
    // Normal limit: dot ≥ 0.751 passes, below fails.
    let at = |cos: f32| unit(v_add([0.0, 0.0, cos], [1.0, 0.0, 0.0], (1.0 - cos * cos).sqrt()));
    assert!(field.lookup(c, at(0.76)).is_some());
    assert!(field.lookup(c, at(0.74)).is_none());
    assert!(field.lookup([f32::NAN, 0.0, 0.0], n).is_none());
}

#[test]
fn lookups_from_many_threads_equal_single_threaded() {
    let scene = Scene::new();
    let field = train(&scene, 1, 20_000, 1500);
    let qs = lookup_queries(&scene, 9, 40_000);
    let single: Vec<Option<u32>> = qs.iter().map(|&(p, n)| field.lookup(p, n).map(|r| r.index)).collect();
    let field_ref = &field;
    let parts: Vec<Vec<Option<u32>>> = std::thread::scope(|s| {
        let handles: Vec<_> = qs
            .chunks(qs.len() / 4 + 1)
            .map(|chunk| s.spawn(move || chunk.iter().map(|&(p, n)| field_ref.lookup(p, n).map(|r| r.index)).collect()))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(parts.concat(), single);
    assert!(single.iter().filter(|x| x.is_some()).count() > 20_000);
}

#[test]
fn flush_covers_every_queried_point() {
    let scene = Scene::new();
    let mut field = GuidingField::new(Scene::config(), Scene::bounds()).unwrap();
    // An aborted pass leaves nothing.
    field.add_particles(&scene.particles(9, 100));
    field.begin_pass();
    assert_eq!(field.end_pass().particles, 0);
    // Queries before any particle: dropped.
    field.query_or_create([0.5, 0.5, 0.0], [0.0, 0.0, 1.0]);
    let r = field.flush();
    assert_eq!((r.queries, r.failed, r.created), (1, 1, 0));
    field.add_particles(&scene.particles(1, 20_000));
    field.end_pass();
    let qs = scene.queries(2, 2000);
    for &(p, n) in &qs {
        assert!(field.query_or_create(p, n).is_none());
    }
    // Duplicates collapse.
    field.query_or_create(qs[0].0, qs[0].1);
    assert_eq!(field.pending_queries(), 2001);
    let r = field.flush();
    println!("{r:?}");
    assert_eq!(r.queries, 2000);
    assert_eq!(r.created + r.covered + r.failed, 2000);
    assert_eq!(r.created, field.records().len());
    assert!(r.rounds >= 2, "selection should defer points covered by provisional spheres");
    assert_eq!(field.pending_queries(), 0);
    for &(p, n) in &qs {
        assert!(field.lookup(p, n).is_some(), "{p:?} not covered");
        assert!(field.query_or_create(p, n).is_some());
    }
    assert_eq!(field.pending_queries(), 0);
    // Far fewer records than queries: creation reuses coverage.
    assert!(r.created < 600, "{r:?}");
    // One round defers nothing: every uncovered point is selected at once, so more records
    // are made for the same coverage.
    let mut one = GuidingField::new(FieldConfig { max_rounds: 1, ..Scene::config() }, Scene::bounds()).unwrap();
    one.add_particles(&scene.particles(1, 20_000));
    one.end_pass();
    for &(p, n) in &qs {
        one.query_or_create(p, n);
    }
    let r1 = one.flush();
    assert_eq!(r1.rounds, 1);
    assert!(r1.created > r.created, "{r1:?} vs {r:?}");
    assert!(qs.iter().all(|&(p, n)| one.lookup(p, n).is_some()));
    // A point without particles on its hemisphere gets no record.
    field.query_or_create([0.5, 0.5, 0.0], [0.0, 0.0, -1.0]);
    let r = field.flush();
    assert_eq!((r.failed, r.created), (1, 0));
    // Invalid queries are ignored.
    field.query_or_create([f32::NAN, 0.0, 0.0], [0.0, 0.0, 1.0]);
    field.query_or_create([0.5, 0.5, 0.0], [0.0, 0.0, 0.0]);
    assert_eq!(field.pending_queries(), 0);
}

#[test]
fn refresh_continues_the_statistics() {
    let scene = Scene::new();
    let mut field = GuidingField::new(Scene::config(), Scene::bounds()).unwrap();
    field.add_particles(&scene.particles(1, 15_000));
    field.end_pass();
    for (p, n) in scene.queries(2, 500) {
        field.query_or_create(p, n);
    }
    field.flush();
    let before: Vec<Record> = field.records().to_vec();
    field.add_particles(&scene.particles(3, 15_000));
    let report = field.end_pass();
    assert_eq!(report.records, before.len());
    assert!(report.refreshed > before.len() * 9 / 10, "{report:?}");
    let mut changed = 0;
    for (a, b) in before.iter().zip(field.records()) {
        let found = b.stats().last_found as u64;
        // One sweep over the new particles, continuing the count: never reset.
        assert_eq!(b.em().samples_seen(), a.em().samples_seen() + found);
        assert_eq!(b.stats().particles, a.stats().particles + found);
        assert!(b.radius() <= a.radius());
        assert_eq!(b.position(), a.position());
        if found > 0 {
            assert_eq!(b.stats().updates, a.stats().updates + 1);
            assert_ne!(b.mixture(), a.mixture());
            changed += 1;
            // Continuing equals updating the old state with the same samples.
            let mut em = a.em().clone();
            let g = field.gather_settings();
            let gth = g.gather(b.position(), b.frame(), &mut Vec::new());
            em.update(&gth.samples);
            assert_eq!(&em, b.em());
        }
    }
    assert!(changed > 0);
    // A pass without particles near a record leaves it untouched.
    field.add_particles(&scene.particles(4, 300)[..3]);
    let snapshot = field.records().to_vec();
    field.end_pass();
    let untouched = snapshot.iter().zip(field.records()).filter(|(a, b)| a.em() == b.em()).count();
    assert!(untouched > snapshot.len() / 2);
}

/// Trains the scene with a given rayon thread count, submitting particles and queries from
/// `submitters` threads in a scrambled order.
fn train_scrambled(threads: usize, submitters: usize, seed: u64) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let scene = Scene::new();
        let cfg = FieldConfig { seed, ..Scene::config() };
        let mut field = GuidingField::new(cfg, Scene::bounds()).unwrap();
        for pass in 0..3u64 {
            let mut ps = scene.particles(10 + pass, 12_000);
            let mut qs = scene.queries(20 + pass, 800);
            if submitters > 1 {
                ps.reverse();
                qs.reverse();
                qs.extend_from_within(..100); // duplicates
            }
            let chunk_p = ps.len() / submitters + 1;
            let chunk_q = qs.len() / submitters + 1;
            let f = &field;
            std::thread::scope(|s| {
                for (cp, cq) in ps.chunks(chunk_p).zip(qs.chunks(chunk_q)) {
                    s.spawn(move || {
                        for batch in cp.chunks(97) {
                            f.add_particles(batch);
                        }
                        for &(p, n) in cq {
                            f.query_or_create(p, n);
                        }
                    });
                }
            });
            field.end_pass();
        }
        field.flush();
        field.to_bytes()
    })
}

#[test]
fn training_is_deterministic_regardless_of_threads() {
    let a = train_scrambled(1, 1, 0);
    let b = train_scrambled(2, 3, 0);
    let c = train_scrambled(4, 8, 0);
    assert!(a.len() > 10_000);
    assert!(a == b, "1 vs 2 threads differ");
    assert!(a == c, "1 vs 4 threads differ");
    let d = train_scrambled(2, 1, 1);
    assert!(a != d, "the seed should matter");
}

#[test]
fn records_expose_a_reduced_mixture() {
    let scene = Scene::new();
    let field = train(&scene, 1, 10_000, 200);
    for r in field.records() {
        let red = r.reduced();
        assert!(!red.is_empty() && red.len() <= 4);
        assert!(red.len() <= r.mixture().len());
        // Moment preserving: the means of the mixtures agree.
        let mean = |g: &Gmm| {
            (0..g.len())
                .fold([0.0f32; 2], |m, i| [m[0] + g.weight(i) * g.mean(i)[0], m[1] + g.weight(i) * g.mean(i)[1]])
        };
        let (a, b) = (mean(r.mixture()), mean(red));
        assert!((a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4);
    }
}

#[test]
fn the_field_is_shareable_between_threads() {
    fn sync_send<T: Sync + Send>() {}
    sync_send::<GuidingField>();
    sync_send::<Record>();
}

#[test]
fn invalid_configurations_are_refused() {
    let b = bounds10();
    assert_eq!(
        GuidingField::new(FieldConfig::default(), Bounds { min: [0.0; 3], max: [0.0; 3] }).unwrap_err(),
        FieldError::InvalidBounds
    );
    assert!(GuidingField::new(FieldConfig::default(), Bounds { min: [0.0; 3], max: [f32::NAN, 1.0, 1.0] }).is_err());
    assert!(GuidingField::new(FieldConfig::default(), Bounds { min: [1.0; 3], max: [0.0; 3] }).is_err());
    for cfg in [
        FieldConfig { knn: 0, ..FieldConfig::default() },
        FieldConfig { knn: 1001, ..FieldConfig::default() },
        FieldConfig { min_radius: 2.0, ..FieldConfig::default() },
        FieldConfig { size_mult: -1.0, ..FieldConfig::default() },
        FieldConfig { kl_threshold: f32::NAN, ..FieldConfig::default() },
        FieldConfig { max_rounds: 0, ..FieldConfig::default() },
        FieldConfig { em: EmConfig::default(), ..FieldConfig::default() },
    ] {
        let e = GuidingField::new(cfg, b).unwrap_err();
        assert!(matches!(e, FieldError::InvalidConfig(_)));
        assert!(!e.to_string().is_empty());
    }
}

#[test]
fn memory_is_reported() {
    let scene = Scene::new();
    let field = train(&scene, 1, 10_000, 300);
    let m = field.memory_bytes();
    assert!(m >= std::mem::size_of_val(field.records()) + field.particles().len() * 44, "{m}");
}

/// CPU time of this thread in ns (Linux schedstat; the machine may be shared, so wall time
/// overstates the cost), or 0 where unavailable.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Lookup and kNN timing (run with `--ignored --nocapture`; no assertion on time).
#[test]
#[ignore]
fn lookup_timing() {
    let scene = Scene::new();
    let field = train(&scene, 3, 100_000, 5000);
    let mut qs = lookup_queries(&scene, 3, 1 << 20);
    for round in 0..4 {
        if round == 3 {
            // Coherent order (as neighbouring pixels query neighbouring points).
            qs.sort_by_key(|q| ((q.0[0] * 64.0) as i32, (q.0[1] * 64.0) as i32, (q.0[2] * 64.0) as i32));
            println!("spatially sorted queries:");
        }
        let (t, c) = (std::time::Instant::now(), thread_cpu_ns());
        let mut hits = 0u64;
        for &(p, n) in &qs {
            hits += field.lookup(p, n).map_or(0, |r| r.index as u64 + 1);
        }
        let (dt, dc) = (t.elapsed(), thread_cpu_ns() - c);
        println!(
            "{} records, {} bytes: {:.1} ns per lookup wall, {:.1} ns CPU (checksum {hits})",
            field.records().len(),
            field.memory_bytes(),
            dt.as_nanos() as f64 / qs.len() as f64,
            dc as f64 / qs.len() as f64
        );
    }
    let ps = scene.particles(5, 300_000);
    let tree = ParticleTree::build(ps);
    let mut out = Vec::new();
    let (t, c) = (std::time::Instant::now(), thread_cpu_ns());
    for &(p, _) in qs.iter().take(20_000) {
        tree.knn(p, 250, 0.03, &mut out);
    }
    println!(
        "kNN 250 of 300k: {:.2} µs wall, {:.2} µs CPU per query",
        t.elapsed().as_secs_f64() * 1e6 / 20_000.0,
        (thread_cpu_ns() - c) as f64 * 1e-3 / 20_000.0
    );
}

#[test]
#[ignore]
fn lookup_candidate_stats() {
    let scene = Scene::new();
    let field = train(&scene, 3, 100_000, 5000);
    let qs = lookup_queries(&scene, 3, 100_000);
    let mut cands = 0usize;
    let mut valid = 0usize;
    for &(p, _) in &qs {
        field.grid.for_each_candidate(p, |i| {
            cands += 1;
            let e = &field.entries[i as usize];
            if dist2(p, e.center) <= e.radius2 {
                valid += 1;
            }
        });
    }
    let mut levels = [0usize; 8];
    for r in field.records() {
        levels[field.params.level_of(r.radius()) as usize] += 1;
    }
    println!(
        "candidates per lookup {:.1}, containing {:.1}; records per level {levels:?}; entries {}",
        cands as f64 / qs.len() as f64,
        valid as f64 / qs.len() as f64,
        field.grid.entries()
    );
}

/// Particles on a disk of radius 0.4 lit by a point 1 above its centre: seen from the disk's
/// points the source's direction spreads over ±22°; from the centre it is one direction.
fn point_lit_particles(c: Vec3, f: &Frame, distance_known: bool) -> Vec<Particle> {
    let mut rng = chi2::Uniform::new(11);
    let source = v_add(c, f.normal, 1.0);
    (0..600)
        .map(|_| {
            let position = disk_point(&mut rng, c, f, 0.4);
            let d = [0, 1, 2].map(|k| source[k] - position[k]);
            let len = dot(d, d).sqrt();
            Particle {
                position,
                normal: f.normal,
                direction: unit(d),
                weight: 1.0,
                distance: if distance_known { len } else { f32::INFINITY },
            }
        })
        .collect()
}

#[test]
fn parallax_compensation_refits_samples_at_the_record_centre() {
    let c = [5.0, 5.0, 5.0];
    let n = [0.0, 0.0, 1.0];
    let f = Frame::from_normal(n);
    // A search range that takes the 250 nearest particles (r ≈ 0.26: directions within ±15°).
    let config = |parallax| FieldConfig { parallax, size_mult: 0.1, ..FieldConfig::default() };
    let density_towards_source = |field: &GuidingField| {
        let rec = &field.records()[0];
        rec.mixture().pdf_dir(&LambertDisk, rec.frame().to_local(n))
    };
    let particles = point_lit_particles(c, &f, true);
    let plain = one_record(config(false), &particles, c, n);
    let compensated = one_record(config(true), &particles, c, n);
    let (p, q) = (density_towards_source(&plain), density_towards_source(&compensated));
    // Without compensation the fit is the spread of directions; with it every sample points at
    // the source from the centre: a far sharper peak.
    assert!(q > 10.0 * p, "density towards the source: {q} compensated, {p} plain");
    // Samples of unknown distance (environment light) are not moved: identical records.
    let distant = point_lit_particles(c, &f, false);
    let (a, b) = (one_record(config(false), &distant, c, n), one_record(config(true), &distant, c, n));
    assert_eq!(format!("{:?}", a.records()[0].mixture()), format!("{:?}", b.records()[0].mixture()));
}
