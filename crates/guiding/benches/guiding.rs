//! Criterion benchmarks of the per-sample and per-vertex operations of the guiding library.
//!
//! Run with `cargo bench -p guiding -- --warm-up-time 1 --measurement-time 3` (short times: the
//! machine's 2 cores are shared). See docs/GUIDING_PERFORMANCE.md for the numbers, and the
//! "Guiding library" section of docs/PERFORMANCE.md for `cache_lookup` (spatial cache lookups).
//!
//! The times are the benchmark thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), not wall-clock
//! time, so that other jobs on the shared cores do not count; `GUIDING_BENCH_WALL=1` switches to
//! wall-clock time (criterion's default).

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{criterion_group, BatchSize, Criterion};
use guiding::{
    product_into, prune, reduce, Bounds, BsdfTable, Component, Dir, EmConfig, EmState, FieldConfig, Frame, FrozenField,
    FrozenMixture, Gmm, GuideMixture, GuidingField, LambertDisk, LobeMixture, Mixture, Particle, ProductGmm,
    ProductTerms, Sample, TableConfig,
};
use std::hint::black_box;

/// CPU time of the calling thread (or of the whole process), in nanoseconds.
fn cpu_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; the clock ids used are constants Linux supports.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Criterion measurement of CPU time (values in nanoseconds, shown like durations): of the
/// benchmark thread, or of the whole process (for the parallel table fit).
struct CpuTime(WallTime, libc::clockid_t);

impl Measurement for CpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        cpu_ns(self.1)
    }
    fn end(&self, start: u64) -> u64 {
        cpu_ns(self.1).saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // Durations in nanoseconds are what the wall-clock formatter expects.
        self.0.formatter()
    }
}

/// SplitMix64 uniforms for deterministic inputs (the workspace's generator).
struct Rng(guiding::SplitMix64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(guiding::SplitMix64::new(seed))
    }
    fn f32(&mut self) -> f32 {
        self.0.next_f32()
    }
    fn u3(&mut self) -> [f32; 3] {
        [self.f32(), self.f32(), self.f32()]
    }
}

/// A mixture of `k` random anisotropic components spread over the Lambert disk (radius √2).
fn random_mixture<const N: usize>(k: usize, seed: u64) -> Mixture<N> {
    let mut rng = Rng::new(seed);
    let cs: Vec<Component> = (0..k)
        .map(|_| {
            let r = 1.2 * rng.f32().sqrt();
            let phi = std::f32::consts::TAU * rng.f32();
            let (s1, s2, a) = (0.05 + 0.3 * rng.f32(), 0.05 + 0.2 * rng.f32(), std::f32::consts::PI * rng.f32());
            let (s, c) = a.sin_cos();
            let (v1, v2) = (s1 * s1, s2 * s2);
            let cov = [c * c * v1 + s * s * v2, c * s * (v1 - v2), s * s * v1 + c * c * v2];
            Component { weight: 0.2 + rng.f32(), mean: [r * phi.cos(), r * phi.sin()], cov }
        })
        .collect();
    Mixture::<N>::from_components(&cs).expect("valid components")
}

/// Points over the disk at which densities are evaluated.
fn points(n: usize) -> Vec<[f32; 2]> {
    let mut rng = Rng::new(99);
    (0..n).map(|_| [2.8 * rng.f32() - 1.4, 2.8 * rng.f32() - 1.4]).collect()
}

fn mixtures<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let pts = points(256);
    let g8 = random_mixture::<8>(8, 8);
    let mut i = 0;
    c.bench_function("pdf/8", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&g8).pdf(black_box(pts[i]))
        })
    });
    // 16 components (as a product of 4 × 4).
    let g16 = random_mixture::<16>(16, 16);
    c.bench_function("pdf/16", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&g16).pdf(black_box(pts[i]))
        })
    });
    let g = random_mixture::<8>(8, 8);
    let mut rng = Rng::new(5);
    c.bench_function("sample/8", |b| b.iter(|| black_box(&g).sample(black_box(rng.u3()))));
    c.bench_function("sample_dir+pdf_dir/8", |b| {
        b.iter(|| {
            let d = black_box(&g).sample_dir(&LambertDisk, black_box(rng.u3()));
            d.map(|d| g.pdf_dir(&LambertDisk, d))
        })
    });
}

/// The render-time distributions of a guided vertex (`guiding::distribution`): a radiance
/// mixture's density (4 and 8 components), the product terms of a 4-component radiance mixture
/// with a 2-component lobe rotated into its chart, their density and a sample.
fn vertex<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let dirs: Vec<Dir> = {
        let mut rng = Rng::new(7);
        (0..256)
            .map(|_| {
                let (z, phi) = (rng.f32(), std::f32::consts::TAU * rng.f32());
                let r = (1.0 - z * z).sqrt();
                [r * phi.cos(), r * phi.sin(), z]
            })
            .collect()
    };
    let g8 = GuideMixture::<8>::from_mixture(&random_mixture::<8>(8, 8)).expect("8 components");
    let four: Vec<Component> = random_mixture::<8>(4, 4).components().collect();
    let g4 = GuideMixture::<4>::from_mixture(&Mixture::<4>::from_components(&four).expect("4 components"))
        .expect("4 components");
    let lobe = LobeMixture::from_mixture(&random_mixture::<8>(2, 2)).expect("a lobe");
    let mut i = 0;
    c.bench_function("guide_pdf_dir/4", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&g4).pdf_dir(black_box(dirs[i]))
        })
    });
    c.bench_function("guide_pdf_dir/8", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&g8).pdf_dir(black_box(dirs[i]))
        })
    });
    let (s, co) = 0.7f32.sin_cos();
    let mut terms = ProductTerms::default();
    c.bench_function("product_terms/4x2", |b| {
        b.iter(|| black_box(&mut terms).compute(black_box(&g4), black_box(&lobe), [co, s]))
    });
    terms.compute(&g4, &lobe, [co, s]);
    c.bench_function("product_terms_pdf_dir/4x2", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&terms).pdf_dir(&g4, &lobe, black_box(dirs[i]))
        })
    });
    let mut rng = Rng::new(5);
    c.bench_function("product_terms_sample_dir/4x2", |b| {
        b.iter(|| black_box(&terms).sample_dir(&g4, &lobe, black_box(rng.u3())))
    });
}

fn em<M: Measurement + 'static>(c: &mut Criterion<M>) {
    // A state that has absorbed a batch fit, then one on-line sample per iteration.
    let truth = random_mixture::<8>(8, 3);
    let mut rng = Rng::new(11);
    let data: Vec<Sample> = (0..4096)
        .filter_map(|_| truth.sample_in(&LambertDisk, rng.u3()).map(|p| Sample { point: p, weight: 0.5 + rng.f32() }))
        .collect();
    let mut state = EmState::new(EmConfig::for_chart(&LambertDisk), 1);
    state.fit_batch(&data[..1000]);
    let mut i = 0;
    c.bench_function("em/update_one_sample", |b| {
        b.iter(|| {
            i = (i + 1) % data.len();
            state.update(black_box(&data[i..i + 1]))
        })
    });
}

fn products<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let mut rng = Rng::new(17);
    for k in [4, 8] {
        let (l, _) = reduce(&random_mixture::<16>(16, 100 + k as u64), k, 0.0);
        let (f, _) = reduce(&random_mixture::<16>(16, 200 + k as u64), k, 0.0);
        assert_eq!((l.len(), f.len()), (k, k));
        let mut out = ProductGmm::new();
        c.bench_function(&format!("product+sample/{k}x{k}"), |b| {
            b.iter(|| {
                let lm = product_into(black_box(&l), black_box(&f), &mut out);
                (lm, out.sample(black_box(rng.u3())))
            })
        });
        c.bench_function(&format!("product+prune+sample/{k}x{k}"), |b| {
            b.iter(|| {
                let lm = product_into(black_box(&l), black_box(&f), &mut out);
                prune(&mut out, 1e-4);
                (lm, out.sample(black_box(rng.u3())))
            })
        });
        product_into(&l, &f, &mut out);
        let mut pruned = out;
        prune(&mut pruned, 1e-4);
        println!("{k}x{k}: {} of {} product components above 1e-4 of the largest", pruned.len(), out.len());
        let pts = points(256);
        let mut j = 0;
        c.bench_function(&format!("product_pdf_pruned/{k}x{k}"), |b| {
            b.iter(|| {
                j = (j + 1) & 255;
                black_box(&pruned).pdf(black_box(pts[j]))
            })
        });
        let mut i = 0;
        c.bench_function(&format!("product_pdf/{}", k * k), |b| {
            b.iter(|| {
                i = (i + 1) & 255;
                black_box(&out).pdf(black_box(pts[i]))
            })
        });
    }
}

fn reduction<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let g = random_mixture::<16>(16, 42);
    c.bench_function("reduce/16to8", |b| {
        b.iter_batched(|| g, |g| reduce(black_box(&g), 8, 0.0), BatchSize::SmallInput)
    });
}

/// The Phong-like test lobe of the table tests: f·cos = 0.8·vMF_k(wo; mirror(wi)) above the
/// tangent plane, k = 2/roughness², sampled exactly (weight 0.8).
fn phong_sample(r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
    let k = 2.0 / (r as f64 * r as f64);
    let a = [-wi[0] as f64, -wi[1] as f64, wi[2] as f64];
    let c = (1.0 + (u[0] as f64 + (1.0 - u[0] as f64) * (-2.0 * k).exp()).ln() / k).clamp(-1.0, 1.0);
    let s = (1.0 - c * c).max(0.0).sqrt();
    let phi = std::f64::consts::TAU * u[1] as f64;
    let t = if a[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let d = t[0] * a[0] + t[1] * a[1] + t[2] * a[2];
    let t = [t[0] - d * a[0], t[1] - d * a[1], t[2] - d * a[2]];
    let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    let t = [t[0] / l, t[1] / l, t[2] / l];
    let b = [a[1] * t[2] - a[2] * t[1], a[2] * t[0] - a[0] * t[2], a[0] * t[1] - a[1] * t[0]];
    let (x, y) = (s * phi.cos(), s * phi.sin());
    let wo = [x * t[0] + y * b[0] + c * a[0], x * t[1] + y * b[1] + c * a[1], x * t[2] + y * b[2] + c * a[2]];
    (wo[2] > 0.0).then(|| (wo.map(|v| v as f32), 0.8))
}

fn phong_eval(r: f32, wi: Dir, wo: Dir) -> f32 {
    let k = 2.0 / (r as f64 * r as f64);
    let c = -wi[0] as f64 * wo[0] as f64 - wi[1] as f64 * wo[1] as f64 + wi[2] as f64 * wo[2] as f64;
    let v = 0.8 * k / (std::f64::consts::TAU * (1.0 - (-2.0 * k).exp())) * (k * (c - 1.0)).exp();
    if wo[2] > 0.0 {
        v as f32
    } else {
        0.0
    }
}

/// The table of the benchmarks and of docs/GUIDING_PERFORMANCE.md: 24 θ bins, 4 roughness rows.
fn bench_table_config() -> TableConfig {
    TableConfig { theta_bins: 24, roughness: vec![0.1, 0.2, 0.35, 0.5], ..TableConfig::default() }
}

fn tables<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let table = BsdfTable::fit(&bench_table_config(), phong_sample, phong_eval).expect("valid configuration");
    let mut rng = Rng::new(23);
    let wis: Vec<Dir> = (0..256)
        .map(|_| {
            let (z, phi) = (rng.f32(), std::f32::consts::TAU * rng.f32());
            let s = (1.0 - z * z).sqrt();
            [s * phi.cos(), s * phi.sin(), z]
        })
        .collect();
    let mut i = 0;
    c.bench_function("bsdf_table/lookup_interpolated_rotated", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(&table).lookup(black_box(0.27), black_box(wis[i]))
        })
    });
    let bytes = table.to_bytes();
    println!("table file: {} bytes for {} bins", bytes.len(), table.bins().len());
    c.bench_function("bsdf_table/from_bytes_96_bins", |b| b.iter(|| BsdfTable::from_bytes(black_box(&bytes))));
    // The per-vertex pipeline: lobe lookup, product with a reduced 8-component radiance
    // mixture, one sample.
    let (radiance, _) = reduce(&random_mixture::<16>(16, 77), 8, 0.0);
    let mut out = ProductGmm::new();
    c.bench_function("bsdf_table/lookup+product+sample", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            let lobe = black_box(&table).lookup(0.27, black_box(wis[i]))?;
            product_into(black_box(&radiance), &lobe.mixture, &mut out)?;
            out.sample(black_box(rng.u3()))
        })
    });
}

fn table_fit<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("bsdf_table_fit");
    g.sample_size(10);
    g.bench_function("phong_24x4", |b| {
        b.iter(|| BsdfTable::fit(black_box(&bench_table_config()), phong_sample, phong_eval))
    });
    g.finish();
}

/// 3-vectors of the spatial cache.
type V3 = [f32; 3];

fn v_add(a: V3, b: V3, s: f32) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn unit(v: V3) -> V3 {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

fn iso(s: f32) -> [f32; 3] {
    [s * s, 0.0, s * s]
}

fn cov_rot(s1: f32, s2: f32, a: f32) -> [f32; 3] {
    let (s, c) = a.sin_cos();
    let (v1, v2) = (s1 * s1, s2 * s2);
    [c * c * v1 + s * s * v2, c * s * (v1 - v2), s * s * v1 + c * c * v2]
}

fn gmm(cs: &[(f32, [f32; 2], [f32; 3])]) -> Gmm {
    let cs: Vec<Component> = cs.iter().map(|&(weight, mean, cov)| Component { weight, mean, cov }).collect();
    Gmm::from_components(&cs).expect("valid components")
}

/// The synthetic scene of the cache's `lookup_timing` test (crates/guiding/src/cache/tests.rs),
/// rebuilt from the public API: three unit squares (floor, wall, ramp) in the unit cube with a
/// particle density rising along one tangent, each with its own true directional distribution.
struct CacheScene {
    surfaces: Vec<(V3, Frame, Gmm)>,
}

impl CacheScene {
    fn new() -> Self {
        let broad = gmm(&[(0.6, [0.3, -0.2], iso(0.35)), (0.4, [-0.5, 0.4], cov_rot(0.3, 0.15, 0.5))]);
        let sharp = gmm(&[(1.0, [0.2, 0.1], iso(0.04))]);
        let two_lobes = gmm(&[(0.5, [-0.7, -0.5], iso(0.12)), (0.5, [0.8, 0.6], cov_rot(0.2, 0.07, -0.4))]);
        CacheScene {
            surfaces: vec![
                ([0.5, 0.5, 0.0], Frame::from_normal([0.0, 0.0, 1.0]), broad),
                ([0.0, 0.5, 0.5], Frame::from_normal([1.0, 0.0, 0.0]), sharp),
                ([0.6, 0.6, 0.5], Frame::from_normal(unit([0.0, -0.5, 0.85])), two_lobes),
            ],
        }
    }

    fn point(&self, rng: &mut chi2::Uniform, s: usize) -> V3 {
        let (c, f, _) = &self.surfaces[s];
        let u = rng.next_f32().powf(0.4) - 0.5;
        let v = rng.next_f32() - 0.5;
        v_add(v_add(*c, f.tangent, u), f.bitangent, v)
    }

    fn direction(rng: &mut chi2::Uniform, g: &Gmm, f: &Frame) -> V3 {
        loop {
            if let Some(d) = g.sample_dir(&LambertDisk, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) {
                if d[2] >= 0.01 {
                    return f.to_world(d);
                }
            }
        }
    }

    fn particles(&self, seed: u64, count: usize) -> Vec<Particle> {
        let mut rng = chi2::Uniform::new(seed);
        (0..count)
            .map(|i| {
                let s = i % self.surfaces.len();
                let (_, f, g) = &self.surfaces[s];
                Particle {
                    position: self.point(&mut rng, s),
                    normal: f.normal,
                    direction: Self::direction(&mut rng, g, f),
                    weight: 0.2 + rng.next_f32(),
                    distance: 0.3 + rng.next_f32(),
                }
            })
            .collect()
    }

    fn queries(&self, seed: u64, count: usize) -> Vec<(V3, V3)> {
        let mut rng = chi2::Uniform::new(seed);
        (0..count)
            .map(|i| {
                let s = i % self.surfaces.len();
                (self.point(&mut rng, s), self.surfaces[s].1.normal)
            })
            .collect()
    }

    /// Three passes of 100 000 particles, each followed by 5000 record queries (as the test).
    fn train(&self) -> GuidingField {
        let config = FieldConfig { size_mult: 0.1, ..FieldConfig::default() };
        let mut field =
            GuidingField::new(config, Bounds { min: [0.0; 3], max: [1.0; 3] }).expect("valid field configuration");
        for pass in 0..3u64 {
            field.add_particles(&self.particles(100 + pass, 100_000));
            field.end_pass();
            for (p, n) in self.queries(200 + pass, 5000) {
                field.query_or_create(p, n);
            }
        }
        field.flush();
        field
    }

    /// Lookup queries: points a little off the surfaces, normals perturbed (some beyond the
    /// lookup's normal limit), 5% flipped.
    fn lookup_queries(&self, seed: u64, count: usize) -> Vec<(V3, V3)> {
        let mut rng = chi2::Uniform::new(seed);
        let mut qs = self.queries(seed, count);
        for q in qs.iter_mut() {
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
}

fn cache_lookup<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let scene = CacheScene::new();
    let field = scene.train();
    const N: usize = 1 << 20;
    let mut qs = scene.lookup_queries(3, N);
    let hits = qs.iter().filter(|&&(p, n)| field.lookup(p, n).is_some()).count();
    println!(
        "cache: {} records, {} bytes; {:.1}% of {N} queries find a record",
        field.records().len(),
        field.memory_bytes(),
        100.0 * hits as f64 / N as f64
    );
    let mut i = 0;
    c.bench_function("cache_lookup/random", |b| {
        b.iter(|| {
            i = (i + 1) & (N - 1);
            let (p, n) = qs[i];
            black_box(&field).lookup(black_box(p), black_box(n)).map(|r| r.index)
        })
    });
    // The frozen field rendering reads, same queries.
    let frozen: FrozenField<4> = field.freeze(FrozenMixture::Reduced);
    c.bench_function("frozen_lookup/random", |b| {
        b.iter(|| {
            i = (i + 1) & (N - 1);
            let (p, n) = qs[i];
            black_box(&frozen).lookup(black_box(p), black_box(n)).map(|r| r.index)
        })
    });
    // Coherent order, as neighbouring pixels query neighbouring points: sorted by 1/64 cells.
    qs.sort_by_key(|q| ((q.0[0] * 64.0) as i32, (q.0[1] * 64.0) as i32, (q.0[2] * 64.0) as i32));
    c.bench_function("cache_lookup/sorted", |b| {
        b.iter(|| {
            i = (i + 1) & (N - 1);
            let (p, n) = qs[i];
            black_box(&field).lookup(black_box(p), black_box(n)).map(|r| r.index)
        })
    });
    c.bench_function("frozen_lookup/sorted", |b| {
        b.iter(|| {
            i = (i + 1) & (N - 1);
            let (p, n) = qs[i];
            black_box(&frozen).lookup(black_box(p), black_box(n)).map(|r| r.index)
        })
    });
}

fn cpu_time(clock: libc::clockid_t) -> Criterion<CpuTime> {
    Criterion::default().with_measurement(CpuTime(WallTime, clock))
}

criterion_group! {
    name = cpu_benches;
    config = cpu_time(libc::CLOCK_THREAD_CPUTIME_ID);
    targets = mixtures, vertex, em, products, reduction, tables, cache_lookup
}
criterion_group! {
    name = cpu_fit;
    config = cpu_time(libc::CLOCK_PROCESS_CPUTIME_ID);
    targets = table_fit
}
criterion_group!(wall_benches, mixtures, vertex, em, products, reduction, tables, cache_lookup, table_fit);

fn main() {
    if std::env::var_os("GUIDING_BENCH_WALL").is_some() {
        wall_benches();
    } else {
        cpu_benches();
        cpu_fit();
    }
    Criterion::default().configure_from_args().final_summary();
}
