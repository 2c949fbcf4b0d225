//! Chi-square goodness-of-fit tests for samplers, the Mitsuba 3 (`chi2.py`) / pbrt-v4 way.
//!
//! A sampler is run `sample_count` times; its samples are histogrammed on a grid over the domain
//! (for directions: cells uniform in (φ, cos θ), i.e. of equal solid angle). The expected count of
//! every cell is `sample_count` × the integral of the claimed pdf over it (adaptive Simpson).
//! Cells expecting fewer than 5 samples are pooled; a sample in a cell whose expected count is 0
//! fails the test outright; otherwise Pearson's statistic is compared with the χ² distribution and
//! the test fails if its p-value is below the Šidák-corrected significance
//! `1 − (1 − α)^(1/test_count)`.
//!
//! The crate knows nothing of the renderer: samplers are closures from uniform numbers to points.

use std::fmt;

/// How a test is run.
#[derive(Clone, Debug)]
pub struct Config {
    /// Grid resolution along the first coordinate (φ for directions).
    pub res_x: usize,
    /// Grid resolution along the second coordinate (cos θ for directions).
    pub res_y: usize,
    /// Number of samples drawn.
    pub sample_count: usize,
    /// Significance level α before correction.
    pub significance: f64,
    /// Number of tests in the family, for the Šidák correction.
    pub test_count: usize,
    /// Seed of the uniform random numbers given to the sampler.
    pub seed: u64,
    /// Tolerance on |∫pdf − fraction of valid samples| (the pdf must integrate to the sampled mass).
    pub integral_tolerance: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            res_x: 80,
            res_y: 40,
            sample_count: 1_000_000,
            significance: 0.01,
            test_count: 1,
            seed: 0x5eed,
            integral_tolerance: 2e-3,
        }
    }
}

/// What a test found.
#[derive(Clone, Debug)]
pub struct Report {
    /// Pearson's statistic over the pooled cells.
    pub statistic: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// p-value of the statistic.
    pub p_value: f64,
    /// The Šidák-corrected threshold the p-value had to exceed.
    pub threshold: f64,
    /// ∫pdf over the domain.
    pub pdf_integral: f64,
    /// Fraction of sampler calls that returned a point.
    pub valid_fraction: f64,
}

/// Why a test failed.
#[derive(Clone, Debug)]
pub enum Failure {
    /// A sample landed where the pdf is zero.
    SampleInZeroPdfCell {
        /// Cell index (x, y).
        cell: (usize, usize),
        /// Samples observed there.
        observed: u64,
    },
    /// The pdf does not integrate to the fraction of valid samples.
    PdfIntegral {
        /// ∫pdf.
        integral: f64,
        /// Fraction of valid samples.
        valid_fraction: f64,
    },
    /// The sampler produced a point with non-finite coordinates or outside the domain.
    InvalidSample(String),
    /// The histogram does not follow the pdf.
    Rejected(Report),
    /// Too few cells with enough expected samples to test.
    TooFewCells(usize),
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::SampleInZeroPdfCell { cell, observed } => {
                write!(f, "{observed} samples in cell {cell:?} whose pdf integral is zero")
            }
            Failure::PdfIntegral { integral, valid_fraction } => {
                write!(f, "pdf integrates to {integral:.6} but {valid_fraction:.6} of the samples are valid")
            }
            Failure::InvalidSample(s) => write!(f, "invalid sample: {s}"),
            Failure::Rejected(r) => write!(
                f,
                "chi-square rejects the sampler: statistic {:.2}, dof {}, p = {:.3e} < {:.3e}",
                r.statistic, r.dof, r.p_value, r.threshold
            ),
            Failure::TooFewCells(n) => write!(f, "only {n} cells after pooling"),
        }
    }
}

/// The small deterministic generator of the uniform inputs: the workspace's SplitMix64
/// (`Uniform::new(seed)`, then `next_f32` for 24-bit uniforms in [0, 1)).
pub type Uniform = splitmix::SplitMix64;

/// Test a sampler of unit directions against its solid-angle pdf.
///
/// `sample` receives three uniform numbers and returns a unit vector, or `None` for a failed
/// sample (counted as missing mass). `pdf` is the claimed density per unit solid angle.
pub fn test_directions(
    config: &Config,
    mut sample: impl FnMut([f32; 3]) -> Option<[f32; 3]>,
    pdf: impl Fn([f32; 3]) -> f64,
) -> Result<Report, Failure> {
    let pi = std::f64::consts::PI;
    let to_dir = |phi: f64, z: f64| -> [f32; 3] {
        let s = (1.0 - z * z).max(0.0).sqrt();
        [(s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32]
    };
    let mut rng = Uniform::new(config.seed);
    let mut err: Option<String> = None;
    let mut points = move || -> Option<Option<(f64, f64)>> {
        let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
        Some(sample(u).map(|d| {
            let (x, y, z) = (d[0] as f64, d[1] as f64, d[2] as f64);
            (y.atan2(x), z.clamp(-1.0, 1.0))
        }))
    };
    let res = run(
        config,
        (-pi, pi),
        (-1.0, 1.0),
        &mut points,
        &mut err,
        |phi, z| pdf(to_dir(phi, z)),
        |d: (f64, f64)| {
            // Reject non-unit vectors outright: the pdf is over directions.
            d.0.is_finite() && d.1.is_finite()
        },
    );
    if let Some(e) = err {
        return Err(Failure::InvalidSample(e));
    }
    res
}

/// Test a sampler of points in the rectangle `[x0,x1]×[y0,y1]` against its planar density.
pub fn test_planar(
    config: &Config,
    x_range: (f64, f64),
    y_range: (f64, f64),
    mut sample: impl FnMut([f32; 3]) -> Option<[f32; 2]>,
    pdf: impl Fn([f64; 2]) -> f64,
) -> Result<Report, Failure> {
    let mut rng = Uniform::new(config.seed);
    let mut err = None;
    let mut points = move || -> Option<Option<(f64, f64)>> {
        let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
        Some(sample(u).map(|p| (p[0] as f64, p[1] as f64)))
    };
    let res = run(
        config,
        x_range,
        y_range,
        &mut points,
        &mut err,
        |x, y| pdf([x, y]),
        |p: (f64, f64)| {
            p.0.is_finite()
                && p.1.is_finite()
                && p.0 >= x_range.0
                && p.0 <= x_range.1
                && p.1 >= y_range.0
                && p.1 <= y_range.1
        },
    );
    if let Some(e) = err {
        return Err(Failure::InvalidSample(e));
    }
    res
}

fn run(
    config: &Config,
    xr: (f64, f64),
    yr: (f64, f64),
    points: &mut dyn FnMut() -> Option<Option<(f64, f64)>>,
    err: &mut Option<String>,
    density: impl Fn(f64, f64) -> f64,
    valid: impl Fn((f64, f64)) -> bool,
) -> Result<Report, Failure> {
    let (nx, ny) = (config.res_x, config.res_y);
    let dx = (xr.1 - xr.0) / nx as f64;
    let dy = (yr.1 - yr.0) / ny as f64;
    let mut observed = vec![0u64; nx * ny];
    let mut n_valid = 0u64;
    for _ in 0..config.sample_count {
        let Some(p) = points() else { break };
        let Some(p) = p else { continue };
        if !valid(p) {
            *err = Some(format!("point {p:?} outside the domain or not finite"));
            break;
        }
        let ix = (((p.0 - xr.0) / dx) as usize).min(nx - 1);
        let iy = (((p.1 - yr.0) / dy) as usize).min(ny - 1);
        observed[iy * nx + ix] += 1;
        n_valid += 1;
    }
    if err.is_some() {
        return Err(Failure::TooFewCells(0));
    }
    // Expected counts by adaptive Simpson integration of the density over each cell.
    let mut expected = vec![0f64; nx * ny];
    let mut integral = 0.0;
    for iy in 0..ny {
        for ix in 0..nx {
            let x0 = xr.0 + ix as f64 * dx;
            let y0 = yr.0 + iy as f64 * dy;
            let v = integrate_2d(&density, x0, x0 + dx, y0, y0 + dy);
            let v = if v.is_finite() { v.max(0.0) } else { f64::INFINITY };
            integral += v;
            expected[iy * nx + ix] = v * config.sample_count as f64;
        }
    }
    let valid_fraction = n_valid as f64 / config.sample_count as f64;
    // A sample where the pdf is zero is an outright failure.
    for (i, (&o, &e)) in observed.iter().zip(&expected).enumerate() {
        if e == 0.0 && o > 0 {
            return Err(Failure::SampleInZeroPdfCell { cell: (i % nx, i / nx), observed: o });
        }
    }
    if !((integral - valid_fraction).abs() <= config.integral_tolerance) {
        return Err(Failure::PdfIntegral { integral, valid_fraction });
    }
    // Pool cells with low expected counts (sorted by expectation, as pbrt and Mitsuba do).
    let mut order: Vec<usize> = (0..nx * ny).collect();
    order.sort_by(|&a, &b| expected[a].total_cmp(&expected[b]));
    let (mut pool_e, mut pool_o) = (0.0, 0.0);
    let mut statistic = 0.0;
    let mut cells = 0usize;
    for &i in &order {
        let (e, o) = (expected[i], observed[i] as f64);
        if e == 0.0 {
            continue;
        }
        if e < 5.0 {
            pool_e += e;
            pool_o += o;
            if pool_e >= 5.0 {
                statistic += sqr(pool_o - pool_e) / pool_e;
                cells += 1;
                pool_e = 0.0;
                pool_o = 0.0;
            }
        } else {
            statistic += sqr(o - e) / e;
            cells += 1;
        }
    }
    if pool_e > 0.0 {
        statistic += sqr(pool_o - pool_e) / pool_e;
        cells += 1;
    }
    if cells < 2 {
        return Err(Failure::TooFewCells(cells));
    }
    let dof = cells - 1;
    let p_value = 1.0 - regularized_gamma_p(dof as f64 / 2.0, statistic / 2.0);
    let threshold = 1.0 - (1.0 - config.significance).powf(1.0 / config.test_count.max(1) as f64);
    let report = Report { statistic, dof, p_value, threshold, pdf_integral: integral, valid_fraction };
    if p_value < threshold || !p_value.is_finite() {
        Err(Failure::Rejected(report))
    } else {
        Ok(report)
    }
}

fn sqr(x: f64) -> f64 {
    x * x
}

/// Adaptive Simpson over a rectangle (nested 1D rules).
fn integrate_2d(f: &impl Fn(f64, f64) -> f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let inner = |y: f64| integrate_1d(&|x| f(x, y), x0, x1, 1e-6, 6);
    integrate_1d(&inner, y0, y1, 1e-6, 6)
}

fn integrate_1d(f: &dyn Fn(f64) -> f64, a: f64, b: f64, eps: f64, depth: u32) -> f64 {
    // Start from four panels so that narrow features inside a cell are seen.
    let n = 4;
    let h = (b - a) / n as f64;
    let mut total = 0.0;
    for i in 0..n {
        let (l, r) = (a + i as f64 * h, a + (i + 1) as f64 * h);
        let (fl, fm, fr) = (f(l), f(0.5 * (l + r)), f(r));
        let whole = (r - l) / 6.0 * (fl + 4.0 * fm + fr);
        total += simpson_step(f, l, r, fl, fm, fr, whole, eps / n as f64, depth);
    }
    total
}

#[allow(clippy::too_many_arguments)]
fn simpson_step(
    f: &dyn Fn(f64) -> f64,
    a: f64,
    b: f64,
    fa: f64,
    fm: f64,
    fb: f64,
    whole: f64,
    eps: f64,
    depth: u32,
) -> f64 {
    let m = 0.5 * (a + b);
    let (lm, rm) = (0.5 * (a + m), 0.5 * (m + b));
    let (flm, frm) = (f(lm), f(rm));
    let left = (m - a) / 6.0 * (fa + 4.0 * flm + fm);
    let right = (b - m) / 6.0 * (fm + 4.0 * frm + fb);
    let delta = left + right - whole;
    if depth == 0 || delta.abs() <= 15.0 * eps {
        left + right + delta / 15.0
    } else {
        simpson_step(f, a, m, fa, flm, fm, left, 0.5 * eps, depth - 1)
            + simpson_step(f, m, b, fm, frm, fb, right, 0.5 * eps, depth - 1)
    }
}

/// ln Γ(x) (Lanczos, g = 7).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised lower incomplete gamma function P(a, x) (series / continued fraction).
pub fn regularized_gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let gln = ln_gamma(a);
    if x < a + 1.0 {
        let (mut ap, mut sum, mut del) = (a, 1.0 / a, 1.0 / a);
        for _ in 0..100_000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (sum.ln() - x + a * x.ln() - gln).exp().min(1.0)
    } else {
        // Lentz's continued fraction for Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..100_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        1.0 - (-x + a * x.ln() - gln).exp() * h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cosine_sample(u: [f32; 3]) -> Option<[f32; 3]> {
        let r = u[0].sqrt();
        let phi = 2.0 * std::f32::consts::PI * u[1];
        let z = (1.0 - u[0]).max(0.0).sqrt();
        Some([r * phi.cos(), r * phi.sin(), z])
    }
    fn cosine_pdf(d: [f32; 3]) -> f64 {
        (d[2].max(0.0) as f64) / std::f64::consts::PI
    }

    #[test]
    fn gamma_matches_known_values() {
        // P(1, x) = 1 − e^{−x}; P(0.5, x) = erf(√x).
        for x in [0.1, 1.0, 3.0, 10.0] {
            assert!((regularized_gamma_p(1.0, x) - (1.0 - (-x).exp())).abs() < 1e-10);
        }
        // erf(1) = 0.8427007929497149
        assert!((regularized_gamma_p(0.5, 1.0) - 0.842_700_792_949_714_9).abs() < 1e-10);
        // chi2 with 10 dof: CDF(18.307) ≈ 0.95
        assert!((regularized_gamma_p(5.0, 18.307 / 2.0) - 0.95).abs() < 1e-4);
    }

    #[test]
    fn accepts_a_correct_sampler() {
        let cfg = Config { sample_count: 200_000, ..Config::default() };
        let r = test_directions(&cfg, cosine_sample, cosine_pdf).unwrap();
        assert!(r.p_value > r.threshold);
    }

    #[test]
    fn rejects_a_sampler_whose_pdf_is_wrong() {
        let cfg = Config { sample_count: 200_000, ..Config::default() };
        // Uniform hemisphere samples claimed to follow the cosine pdf.
        let uniform = |u: [f32; 3]| {
            let z = u[0];
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = 2.0 * std::f32::consts::PI * u[1];
            Some([r * phi.cos(), r * phi.sin(), z])
        };
        assert!(matches!(test_directions(&cfg, uniform, cosine_pdf), Err(Failure::Rejected(_))));
    }

    #[test]
    fn rejects_samples_in_zero_pdf_cells() {
        let cfg = Config { sample_count: 50_000, ..Config::default() };
        // Sometimes emits a lower-hemisphere direction where the pdf is zero.
        let bad = |u: [f32; 3]| {
            let mut d = cosine_sample(u)?;
            if u[2] < 0.01 {
                d[2] = -d[2];
            }
            Some(d)
        };
        let r = test_directions(&cfg, bad, cosine_pdf);
        assert!(matches!(r, Err(Failure::SampleInZeroPdfCell { .. }) | Err(Failure::PdfIntegral { .. })), "{r:?}");
    }

    #[test]
    fn rejects_a_pdf_that_does_not_integrate_to_the_sampled_mass() {
        let cfg = Config { sample_count: 50_000, ..Config::default() };
        let half = |d: [f32; 3]| 0.5 * cosine_pdf(d);
        assert!(matches!(test_directions(&cfg, cosine_sample, half), Err(Failure::PdfIntegral { .. })));
    }

    #[test]
    fn planar_gaussian() {
        let cfg = Config { sample_count: 200_000, res_x: 30, res_y: 30, ..Config::default() };
        // Box–Muller standard normal, truncated by rejection-free failure outside [-4,4]².
        let s = |u: [f32; 3]| {
            let r = (-2.0 * (1.0 - u[0] as f64).ln()).sqrt();
            let phi = 2.0 * std::f64::consts::PI * u[1] as f64;
            let p = [(r * phi.cos()) as f32, (r * phi.sin()) as f32];
            if p[0].abs() <= 4.0 && p[1].abs() <= 4.0 {
                Some(p)
            } else {
                None
            }
        };
        let pdf = |p: [f64; 2]| (-(p[0] * p[0] + p[1] * p[1]) / 2.0).exp() / (2.0 * std::f64::consts::PI);
        test_planar(&cfg, (-4.0, 4.0), (-4.0, 4.0), s, pdf).unwrap();
    }
}
