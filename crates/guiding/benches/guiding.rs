//! Criterion benchmarks of the per-sample and per-vertex operations of the guiding library.
//!
//! Run with `cargo bench -p guiding -- --warm-up-time 1 --measurement-time 3` (short times: the
//! machine's 2 cores are shared). See docs/GUIDING_PERFORMANCE.md for the numbers.
//!
//! The times are the benchmark thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), not wall-clock
//! time, so that other jobs on the shared cores do not count; `GUIDING_BENCH_WALL=1` switches to
//! wall-clock time (criterion's default).

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{criterion_group, BatchSize, Criterion};
use guiding::{product_into, reduce, Component, EmConfig, EmState, Gmm, LambertDisk, ProductGmm, Sample};
use std::hint::black_box;

/// CPU time of the calling thread, in nanoseconds.
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux supports.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Criterion measurement of the thread's CPU time (values in nanoseconds, shown like durations).
struct ThreadCpuTime(WallTime);

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().saturating_sub(start)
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

/// SplitMix64 uniforms for deterministic inputs.
struct Rng(u64);

impl Rng {
    fn f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 40) as f32 * (1.0 / 16_777_216.0)
    }
    fn u3(&mut self) -> [f32; 3] {
        [self.f32(), self.f32(), self.f32()]
    }
}

/// A mixture of `k` random anisotropic components spread over the Lambert disk (radius √2).
fn random_mixture(k: usize, seed: u64) -> Gmm {
    let mut rng = Rng(seed);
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
    Gmm::from_components(&cs).expect("valid components")
}

/// Points over the disk at which densities are evaluated.
fn points(n: usize) -> Vec<[f32; 2]> {
    let mut rng = Rng(99);
    (0..n).map(|_| [2.8 * rng.f32() - 1.4, 2.8 * rng.f32() - 1.4]).collect()
}

fn mixtures<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let pts = points(256);
    for k in [8, 16] {
        let g = random_mixture(k, k as u64);
        let mut i = 0;
        c.bench_function(&format!("pdf/{k}"), |b| {
            b.iter(|| {
                i = (i + 1) & 255;
                black_box(&g).pdf(black_box(pts[i]))
            })
        });
    }
    let g = random_mixture(8, 8);
    let mut rng = Rng(5);
    c.bench_function("sample/8", |b| b.iter(|| black_box(&g).sample(black_box(rng.u3()))));
    c.bench_function("sample_dir+pdf_dir/8", |b| {
        b.iter(|| {
            let d = black_box(&g).sample_dir(&LambertDisk, black_box(rng.u3()));
            d.map(|d| g.pdf_dir(&LambertDisk, d))
        })
    });
}

fn em<M: Measurement + 'static>(c: &mut Criterion<M>) {
    // A state that has absorbed a batch fit, then one on-line sample per iteration.
    let truth = random_mixture(8, 3);
    let mut rng = Rng(11);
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
    let mut rng = Rng(17);
    for k in [4, 8] {
        let (l, _) = reduce(&random_mixture(16, 100 + k as u64), k, 0.0);
        let (f, _) = reduce(&random_mixture(16, 200 + k as u64), k, 0.0);
        assert_eq!((l.len(), f.len()), (k, k));
        let mut out = ProductGmm::new();
        c.bench_function(&format!("product+sample/{k}x{k}"), |b| {
            b.iter(|| {
                let lm = product_into(black_box(&l), black_box(&f), &mut out);
                (lm, out.sample(black_box(rng.u3())))
            })
        });
        product_into(&l, &f, &mut out);
        let pts = points(256);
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
    let g = random_mixture(16, 42);
    c.bench_function("reduce/16to8", |b| {
        b.iter_batched(|| g, |g| reduce(black_box(&g), 8, 0.0), BatchSize::SmallInput)
    });
}

fn cpu_time() -> Criterion<ThreadCpuTime> {
    Criterion::default().with_measurement(ThreadCpuTime(WallTime))
}

criterion_group! {
    name = cpu_benches;
    config = cpu_time();
    targets = mixtures, em, products, reduction
}
criterion_group!(wall_benches, mixtures, em, products, reduction);

fn main() {
    if std::env::var_os("GUIDING_BENCH_WALL").is_some() {
        wall_benches();
    } else {
        cpu_benches();
    }
    Criterion::default().configure_from_args().final_summary();
}
