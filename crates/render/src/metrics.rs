//! Image error metrics against a reference, as the path-guiding literature reports them.
//!
//! relMSE = mean over pixels and channels of (I−R)²/(R²+0.01) (tev's and sdmm-mitsuba's
//! definition, ε = 0.01); the trimmed variant drops the largest 0.1 % of the per-value errors
//! before averaging (Ruppert et al. 2020), which keeps a few fireflies from dominating.
//!
//! A reference is itself a Monte Carlo estimate with noise of its own: E[(I−R)²] = Var(I) +
//! Var(R) (+ bias²), so every error carries Var(R) and every ratio of errors is pulled towards 1.
//! With the reference's two independent halves A and B (R = (A+B)/2, each half with half the
//! samples), (A−B)²/4 is an unbiased per-value estimate of Var(R); the *noise-corrected* relMSE
//! subtracts it before averaging: mean of ((I−R)² − (A−B)²/4)/(R²+0.01). See [`ReferenceNoise`]
//! and [`relmse_all`].

use crate::error::{Error, Result};
use crate::film::Image;

/// ε added to R² in relMSE.
pub const RELMSE_EPSILON: f64 = 0.01;
/// Fraction of the largest per-value errors the trimmed relMSE drops.
pub const TRIM_FRACTION: f64 = 0.001;

/// The definitions, in words, to print next to every number.
pub const RELMSE_DEFINITION: &str = "relMSE = mean over pixels and channels of (I−R)²/(R²+0.01), I the render and R \
the reference; trimmed relMSE = the same mean with the largest 0.1 % of the per-value errors dropped (Ruppert et al. \
2020); noise-corrected relMSE = mean of ((I−R)² − (A−B)²/4)/(R²+0.01), A and B the reference's two independent \
halves, whose (A−B)²/4 estimates the reference's own variance (it can be ≤ 0 when the render is below the \
reference's noise); trimmed noise-corrected = that mean over the values the trimmed relMSE keeps. Lower is better. \
Speed-up = relMSE(path)/relMSE(method) at the same scene and budget.";

/// The short ASCII definition `pathguide compare --json` (and Python's `compare`) report.
pub const COMPARE_DEFINITION: &str = "mean over pixels and channels of (I-R)^2/(R^2+0.01); trimmed: largest 0.1% of \
per-value errors dropped; corrected: mean of ((I-R)^2-(A-B)^2/4)/(R^2+0.01), A and B the reference's independent \
halves (the reference's own noise removed, may be <= 0); trimmed corrected: that mean over the values trimmed keeps";

/// The metrics `pathguide compare` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// mean (I−R)²/(R²+0.01)
    pub relmse: f64,
    /// relMSE with the largest 0.1 % per-value errors dropped.
    pub relmse_trimmed: f64,
    /// Noise-corrected relMSE (see [`RelMse::corrected`]); None without the reference's halves.
    pub relmse_corrected: Option<f64>,
    /// Trimmed noise-corrected relMSE (see [`RelMse::trimmed_corrected`]); None without halves.
    pub relmse_trimmed_corrected: Option<f64>,
    /// mean (I−R)²
    pub mse: f64,
    /// mean |I−R|/(|R|+0.01)
    pub mape: f64,
    /// per channel mean(I)/mean(R)
    pub mean_ratio: [f64; 3],
    /// per channel mean(I)
    pub mean_test: [f64; 3],
    /// per channel mean(R)
    pub mean_reference: [f64; 3],
    /// Values of the test image that are NaN or infinite (they count as errors of 0 in the means).
    pub nonfinite_values: u64,
}

fn check_sizes(test: &Image, reference: &Image) -> Result<()> {
    if test.width != reference.width || test.height != reference.height {
        return Err(Error::msg(format!(
            "image sizes differ: {}x{} vs reference {}x{}",
            test.width, test.height, reference.width, reference.height
        )));
    }
    Ok(())
}

/// Per-value relative squared errors (I−R)²/(R²+ε), row-major, RGB interleaved.
pub fn relative_squared_errors(test: &Image, reference: &Image) -> Result<Vec<f64>> {
    check_sizes(test, reference)?;
    let mut v = Vec::with_capacity(test.data.len() * 3);
    for (t, r) in test.data.iter().zip(&reference.data) {
        for c in 0..3 {
            let (i, r) = (t[c] as f64, r[c] as f64);
            let e = if i.is_finite() && r.is_finite() { (i - r) * (i - r) / (r * r + RELMSE_EPSILON) } else { 0.0 };
            v.push(e);
        }
    }
    Ok(v)
}

/// relMSE = mean (I−R)²/(R²+0.01) over pixels and channels.
pub fn relmse(test: &Image, reference: &Image) -> Result<f64> {
    let e = relative_squared_errors(test, reference)?;
    Ok(e.iter().sum::<f64>() / e.len().max(1) as f64)
}

/// How many of `n` per-value errors the trimmed means drop: the largest ⌊0.1 % · n⌋.
pub fn trimmed_count(n: usize) -> usize {
    (n as f64 * TRIM_FRACTION).floor() as usize
}

/// Which of `errors` the trimmed means drop (`true`): the largest [`trimmed_count`] of them, ties
/// broken towards the later index so that the choice is the same on every run.
fn trim_mask(errors: &[f64]) -> Vec<bool> {
    let mut dropped = vec![false; errors.len()];
    let drop = trimmed_count(errors.len());
    if drop == 0 {
        return dropped;
    }
    // Largest first: by error, then by index.
    let larger_first = |a: &usize, b: &usize| errors[*b].total_cmp(&errors[*a]).then(b.cmp(a));
    let mut order: Vec<usize> = (0..errors.len()).collect();
    order.select_nth_unstable_by(drop - 1, larger_first);
    for &i in &order[..drop] {
        dropped[i] = true;
    }
    dropped
}

/// Mean of `errors` after dropping the largest `TRIM_FRACTION` of them.
pub fn trimmed_mean(errors: Vec<f64>) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    let dropped = trim_mask(&errors);
    let keep = errors.len() - trimmed_count(errors.len());
    errors.iter().zip(&dropped).filter(|(_, d)| !**d).map(|(e, _)| e).sum::<f64>() / keep as f64
}

/// relMSE with the largest 0.1 % of per-value errors dropped.
pub fn relmse_trimmed(test: &Image, reference: &Image) -> Result<f64> {
    Ok(trimmed_mean(relative_squared_errors(test, reference)?))
}

/// The noise of a reference R = (A+B)/2, estimated from its two independent halves A and B
/// (each rendered with half of R's samples): per value Var(R) ≈ (A−B)²/4, which is unbiased
/// because E[(A−B)²] = Var(A) + Var(B) = 4·Var(R) when the halves are independent estimates of
/// the same image.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceNoise {
    /// Width of the halves in pixels.
    pub width: u32,
    /// Height of the halves in pixels.
    pub height: u32,
    /// (A−B)²/4 per value, row-major, RGB interleaved; 0 where A or B is not finite.
    pub variance: Vec<f64>,
}

impl ReferenceNoise {
    /// The noise estimate from the halves `a` and `b`; their sizes must agree (a one-line error
    /// says how they differ; the caller names the file).
    pub fn from_halves(a: &Image, b: &Image) -> Result<ReferenceNoise> {
        if (a.width, a.height) != (b.width, b.height) {
            return Err(Error::msg(format!(
                "reference halves differ in size: {}x{} vs {}x{}",
                a.width, a.height, b.width, b.height
            )));
        }
        let mut variance = Vec::with_capacity(a.data.len() * 3);
        for (pa, pb) in a.data.iter().zip(&b.data) {
            for c in 0..3 {
                let (x, y) = (pa[c] as f64, pb[c] as f64);
                variance.push(if x.is_finite() && y.is_finite() { (x - y) * (x - y) / 4.0 } else { 0.0 });
            }
        }
        Ok(ReferenceNoise { width: a.width, height: a.height, variance })
    }

    /// Mean over pixels and channels of (A−B)²/4/(R²+0.01): the part of a plain relMSE against
    /// `reference` that is the reference's own noise. Errors if the sizes differ.
    pub fn relmse_part(&self, reference: &Image) -> Result<f64> {
        self.check(reference)?;
        let n = self.variance.len().max(1) as f64;
        Ok(self
            .variance
            .iter()
            .zip(reference_values(reference))
            .map(|(v, r)| v / (r * r + RELMSE_EPSILON))
            .sum::<f64>()
            / n)
    }

    fn check(&self, reference: &Image) -> Result<()> {
        if (self.width, self.height) != (reference.width, reference.height) {
            return Err(Error::msg(format!(
                "reference halves are {}x{} but the reference is {}x{}",
                self.width, self.height, reference.width, reference.height
            )));
        }
        Ok(())
    }
}

/// The values of `img` as f64, row-major, RGB interleaved.
fn reference_values(img: &Image) -> impl Iterator<Item = f64> + '_ {
    img.data.iter().flat_map(|p| [p.x as f64, p.y as f64, p.z as f64])
}

/// The four relMSE figures of one image, from one pass over its per-value errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelMse {
    /// relMSE = mean (I−R)²/(R²+0.01).
    pub plain: f64,
    /// The same mean with the largest 0.1 % of the per-value errors dropped.
    pub trimmed: f64,
    /// Noise-corrected relMSE = mean of ((I−R)² − (A−B)²/4)/(R²+0.01): the reference's own
    /// variance subtracted from every value before averaging. Per-value terms can be negative and
    /// are kept (the mean is what is unbiased for mean Var(I)/(R²+0.01) + bias terms); the mean
    /// itself can be ≤ 0 when the render's error is below the reference's noise. None without
    /// halves.
    pub corrected: Option<f64>,
    /// Trimmed noise-corrected relMSE: the values dropped are the same as for [`RelMse::trimmed`]
    /// (the largest 0.1 % of the *plain* per-value errors, i.e. the render's outliers, so that the
    /// corrected figure keeps exactly the values the trimmed one judges), then the mean of the
    /// *corrected* per-value errors over the kept values. None without halves.
    pub trimmed_corrected: Option<f64>,
}

/// relMSE, trimmed relMSE and, with the reference's `noise`, their noise-corrected versions (see
/// [`RelMse`]). Non-finite values of the test or reference count as errors of 0 (and their
/// correction as 0). Errors if the sizes differ.
pub fn relmse_all(test: &Image, reference: &Image, noise: Option<&ReferenceNoise>) -> Result<RelMse> {
    let plain = relative_squared_errors(test, reference)?;
    let n = plain.len();
    if let Some(noise) = noise {
        noise.check(reference)?;
    }
    let corrected: Option<Vec<f64>> = noise.map(|noise| {
        plain
            .iter()
            .zip(&noise.variance)
            .zip(test.data.iter().flat_map(|p| [p.x, p.y, p.z]).zip(reference_values(reference)))
            .map(|((e, v), (i, r))| if i.is_finite() && r.is_finite() { e - v / (r * r + RELMSE_EPSILON) } else { *e })
            .collect()
    });
    let dropped = trim_mask(&plain);
    let keep = (n - trimmed_count(n)).max(1) as f64;
    let all = n.max(1) as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / all;
    let kept_mean = |v: &[f64]| v.iter().zip(&dropped).filter(|(_, d)| !**d).map(|(e, _)| e).sum::<f64>() / keep;
    Ok(RelMse {
        plain: mean(&plain),
        trimmed: kept_mean(&plain),
        corrected: corrected.as_deref().map(mean),
        trimmed_corrected: corrected.as_deref().map(kept_mean),
    })
}

/// All metrics of `test` against `reference`.
pub fn compare(test: &Image, reference: &Image) -> Result<Comparison> {
    compare_with_noise(test, reference, None)
}

/// All metrics of `test` against `reference`, noise-corrected ones too when the reference's
/// `noise` (from its halves) is given. Errors if any sizes differ.
pub fn compare_with_noise(test: &Image, reference: &Image, noise: Option<&ReferenceNoise>) -> Result<Comparison> {
    let rel = relmse_all(test, reference, noise)?;
    let n = (test.data.len() * 3).max(1) as f64;
    let (mut mse, mut mape) = (0.0, 0.0);
    let mut nonfinite = 0u64;
    for (t, r) in test.data.iter().zip(&reference.data) {
        for c in 0..3 {
            let (i, r) = (t[c] as f64, r[c] as f64);
            if !i.is_finite() {
                nonfinite += 1;
                continue;
            }
            mse += (i - r) * (i - r);
            mape += (i - r).abs() / (r.abs() + RELMSE_EPSILON);
        }
    }
    let mt = test.mean();
    let mr = reference.mean();
    let ratio = [0, 1, 2].map(|c| if mr[c] != 0.0 { mt[c] / mr[c] } else { f64::NAN });
    Ok(Comparison {
        relmse: rel.plain,
        relmse_trimmed: rel.trimmed,
        relmse_corrected: rel.corrected,
        relmse_trimmed_corrected: rel.trimmed_corrected,
        mse: mse / n,
        mape: mape / n,
        mean_ratio: ratio,
        mean_test: mt,
        mean_reference: mr,
        nonfinite_values: nonfinite,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spectrum::Rgb;

    #[test]
    fn relmse_by_hand() {
        let r = Image { width: 2, height: 1, data: vec![Rgb::new(1.0, 0.0, 0.5), Rgb::splat(0.1)] };
        let mut t = r.clone();
        t.data[0].x = 2.0; // (1)^2/(1+0.01)
        t.data[1].z = 0.2; // (0.1)^2/(0.01+0.01)
        let expect = (1.0 / 1.01 + 0.01 / 0.02) / 6.0;
        assert!((relmse(&t, &r).unwrap() - expect).abs() < 1e-6);
        let c = compare(&t, &r).unwrap();
        assert!((c.mse - (1.0 + 0.01) / 6.0).abs() < 1e-6);
        assert!(relmse(&t, &Image::new(3, 1)).is_err());
    }

    #[test]
    fn trimming_drops_the_largest_values() {
        let mut e = vec![1.0; 999];
        e.push(1e9);
        assert_eq!(trimmed_mean(e), 1.0);
        // Fewer than 1000 values: nothing is dropped.
        assert_eq!(trimmed_mean(vec![1.0, 3.0]), 2.0);
    }

    /// SplitMix64 and Box–Muller: standard normal draws, the same on every run.
    struct Normal(guiding::SplitMix64);
    impl Normal {
        fn next(&mut self) -> f64 {
            let u1 = self.0.next_f64().max(1e-300);
            let u2 = self.0.next_f64();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    /// A synthetic measurement with known variances: a true image T, halves A = T + N(0, 2σ_R²)
    /// and B likewise (independent), R = (A+B)/2 (so Var(R) = σ_R²), and I = T + N(0, σ_I²),
    /// with σ_R = `rel_r`·T and σ_I = `rel_i`·T per value. Returns (I, R, A, B, σ_I² per value,
    /// σ_R² per value).
    #[allow(clippy::type_complexity)]
    fn synthetic(
        w: u32,
        h: u32,
        rel_i: f64,
        rel_r: f64,
        seed: u64,
    ) -> (Image, Image, Image, Image, Vec<f64>, Vec<f64>) {
        let mut g = Normal(guiding::SplitMix64::new(seed));
        let n = (w * h) as usize;
        let (mut i, mut r, mut a, mut b) = (Image::new(w, h), Image::new(w, h), Image::new(w, h), Image::new(w, h));
        let (mut var_i, mut var_r) = (Vec::new(), Vec::new());
        for p in 0..n {
            for c in 0..3 {
                let t = 0.3 + 1.7 * g.0.next_f64();
                let (si, sr) = (rel_i * t, rel_r * t);
                let av = t + (2.0f64).sqrt() * sr * g.next();
                let bv = t + (2.0f64).sqrt() * sr * g.next();
                let iv = t + si * g.next();
                // Stored as f32 (as images are); the variances are those of the f64 draws.
                a.data[p][c] = av as f32;
                b.data[p][c] = bv as f32;
                r.data[p][c] = ((av + bv) / 2.0) as f32;
                i.data[p][c] = iv as f32;
                var_i.push(si * si);
                var_r.push(sr * sr);
            }
        }
        (i, r, a, b, var_i, var_r)
    }

    fn values(img: &Image) -> Vec<f64> {
        img.data.iter().flat_map(|p| [p.x as f64, p.y as f64, p.z as f64]).collect()
    }

    /// Mean and standard error of the mean of `v`.
    fn mean_se(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, (var / n).sqrt())
    }

    #[test]
    fn corrected_relmse_estimates_the_renders_own_error() {
        // σ_R = 3 % and σ_I = 10 % of the value: the reference's noise is 9 % of the render's, a
        // bias of the plain relMSE many standard errors wide at 120 000 values.
        let (i, r, a, b, var_i, var_r) = synthetic(200, 200, 0.10, 0.03, 7);
        let noise = ReferenceNoise::from_halves(&a, &b).unwrap();
        let m = relmse_all(&i, &r, Some(&noise)).unwrap();
        let (iv, rv, av, bv) = (values(&i), values(&r), values(&a), values(&b));
        let den: Vec<f64> = rv.iter().map(|r| r * r + 0.01).collect();
        // The target: the render's own error, mean σ_I²/(R²+0.01).
        let target = var_i.iter().zip(&den).map(|(v, d)| v / d).sum::<f64>() / den.len() as f64;
        let reference_part = var_r.iter().zip(&den).map(|(v, d)| v / d).sum::<f64>() / den.len() as f64;
        // Per-value corrected and plain terms, computed here from their definitions.
        let plain_terms: Vec<f64> = iv.iter().zip(&rv).zip(&den).map(|((i, r), d)| (i - r) * (i - r) / d).collect();
        let corrected_terms: Vec<f64> = plain_terms
            .iter()
            .zip(av.iter().zip(&bv))
            .zip(&den)
            .map(|((e, (a, b)), d)| e - (a - b) * (a - b) / 4.0 / d)
            .collect();
        let (c_mean, c_se) = mean_se(&corrected_terms);
        let (p_mean, p_se) = mean_se(&plain_terms);
        let corrected = m.corrected.unwrap();
        assert!((corrected - c_mean).abs() <= 1e-12 * c_mean.abs(), "{corrected} vs {c_mean}");
        assert!((m.plain - p_mean).abs() <= 1e-12 * p_mean, "{} vs {p_mean}", m.plain);
        // Unbiased: within 4 standard errors of the render's own error.
        assert!((corrected - target).abs() < 4.0 * c_se, "corrected {corrected}, target {target}, se {c_se}");
        // The plain relMSE is biased upward by the reference's part (itself > 10 standard errors).
        assert!(reference_part > 10.0 * p_se, "test too weak: part {reference_part}, se {p_se}");
        assert!((m.plain - target - reference_part).abs() < 4.0 * p_se, "plain {}, target {target}", m.plain);
        assert!((m.plain - target).abs() > 6.0 * p_se, "the plain bias should show");
        // The halves' own estimate of the reference's part, within 4 of its standard errors.
        let part_terms: Vec<f64> =
            av.iter().zip(&bv).zip(&den).map(|((a, b), d)| (a - b) * (a - b) / 4.0 / d).collect();
        let (part_mean, part_se) = mean_se(&part_terms);
        let part = noise.relmse_part(&r).unwrap();
        assert!((part - part_mean).abs() <= 1e-12 * part_mean);
        assert!((part - reference_part).abs() < 4.0 * part_se, "{part} vs {reference_part}, se {part_se}");
    }

    #[test]
    fn trimmed_corrected_drops_the_plain_outliers() {
        let (mut i, r, a, b, _, _) = synthetic(50, 40, 0.10, 0.05, 3);
        // Fireflies in the render: they must be the values dropped.
        for p in [5, 77, 1000] {
            i.data[p].y += 50.0;
        }
        let noise = ReferenceNoise::from_halves(&a, &b).unwrap();
        let m = relmse_all(&i, &r, Some(&noise)).unwrap();
        let (iv, rv, av, bv) = (values(&i), values(&r), values(&a), values(&b));
        let n = iv.len();
        let plain: Vec<f64> = iv.iter().zip(&rv).map(|(i, r)| (i - r) * (i - r) / (r * r + 0.01)).collect();
        let corr: Vec<f64> =
            (0..n).map(|k| plain[k] - (av[k] - bv[k]) * (av[k] - bv[k]) / 4.0 / (rv[k] * rv[k] + 0.01)).collect();
        // Independently: a full sort of the plain errors, the largest ⌊0.1 % · n⌋ dropped.
        let drop = n / 1000;
        assert_eq!(drop, 6);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&x, &y| plain[y].total_cmp(&plain[x]));
        for p in [5usize, 77, 1000] {
            assert!(order[..drop].contains(&(3 * p + 1)), "firefly {p} is among the dropped");
        }
        let kept = &order[drop..];
        let t_plain = kept.iter().map(|&k| plain[k]).sum::<f64>() / kept.len() as f64;
        let t_corr = kept.iter().map(|&k| corr[k]).sum::<f64>() / kept.len() as f64;
        assert!((m.trimmed - t_plain).abs() <= 1e-12 * t_plain, "{} vs {t_plain}", m.trimmed);
        let tc = m.trimmed_corrected.unwrap();
        assert!((tc - t_corr).abs() <= 1e-12 * t_corr.abs(), "{tc} vs {t_corr}");
        // The plain trimmed value agrees with the older function.
        assert!((m.trimmed - relmse_trimmed(&i, &r).unwrap()).abs() <= 1e-12 * m.trimmed);
        assert_eq!(m.plain, relmse(&i, &r).unwrap());
    }

    #[test]
    fn identical_halves_change_nothing() {
        let (i, r, a, _, _, _) = synthetic(40, 30, 0.2, 0.05, 11);
        let noise = ReferenceNoise::from_halves(&a, &a).unwrap();
        assert!(noise.variance.iter().all(|v| *v == 0.0));
        let m = relmse_all(&i, &r, Some(&noise)).unwrap();
        assert_eq!(m.corrected, Some(m.plain));
        assert_eq!(m.trimmed_corrected, Some(m.trimmed));
        let plain = relmse_all(&i, &r, None).unwrap();
        assert_eq!(
            (plain.plain, plain.trimmed, plain.corrected, plain.trimmed_corrected),
            (m.plain, m.trimmed, None, None)
        );
        let c = compare_with_noise(&i, &r, Some(&noise)).unwrap();
        assert_eq!((c.relmse_corrected, c.relmse_trimmed_corrected), (Some(c.relmse), Some(c.relmse_trimmed)));
        assert_eq!(compare(&i, &r).unwrap().relmse_corrected, None);
    }

    #[test]
    fn corrected_values_below_the_reference_noise_stay_negative() {
        // The reference itself as the render: no error of its own, so the corrected relMSE is
        // minus the reference's part, reported as it is (no clamping).
        let (_, r, a, b, _, _) = synthetic(40, 30, 0.1, 0.10, 5);
        let noise = ReferenceNoise::from_halves(&a, &b).unwrap();
        let m = relmse_all(&r, &r, Some(&noise)).unwrap();
        assert_eq!((m.plain, m.trimmed), (0.0, 0.0));
        let part = noise.relmse_part(&r).unwrap();
        assert!(part > 0.0);
        assert!((m.corrected.unwrap() + part).abs() <= 1e-12 * part, "{m:?}");
        assert!(m.trimmed_corrected.unwrap() < 0.0, "{m:?}");
    }

    #[test]
    fn halves_of_the_wrong_size_are_one_line_errors() {
        let (i, r, a, b, _, _) = synthetic(8, 6, 0.1, 0.1, 1);
        let small = Image::new(8, 5);
        let e = ReferenceNoise::from_halves(&a, &small).unwrap_err().to_string();
        assert!(e.contains("8x6") && e.contains("8x5") && !e.contains('\n'), "{e}");
        let other = ReferenceNoise::from_halves(&small, &small).unwrap();
        let e = relmse_all(&i, &r, Some(&other)).unwrap_err().to_string();
        assert!(e.contains("halves are 8x5") && e.contains("reference is 8x6") && !e.contains('\n'), "{e}");
        assert!(other.relmse_part(&r).is_err());
        assert!(relmse_all(&i, &r, Some(&ReferenceNoise::from_halves(&a, &b).unwrap())).is_ok());
    }
}
