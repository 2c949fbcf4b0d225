//! Image error metrics against a reference, as the path-guiding literature reports them.
//!
//! relMSE = mean over pixels and channels of (I−R)²/(R²+0.01) (tev's and sdmm-mitsuba's
//! definition, ε = 0.01); the trimmed variant drops the largest 0.1 % of the per-value errors
//! before averaging (Ruppert et al. 2020), which keeps a few fireflies from dominating.

use crate::error::{Error, Result};
use crate::film::Image;

/// ε added to R² in relMSE.
pub const RELMSE_EPSILON: f64 = 0.01;
/// Fraction of the largest per-value errors the trimmed relMSE drops.
pub const TRIM_FRACTION: f64 = 0.001;

/// The definitions, in words, to print next to every number.
pub const RELMSE_DEFINITION: &str = "relMSE = mean over pixels and channels of (I−R)²/(R²+0.01), I the render and R \
the reference; trimmed relMSE = the same mean with the largest 0.1 % of the per-value errors dropped (Ruppert et al. \
2020). Lower is better. Speed-up = relMSE(path)/relMSE(method) at the same scene and budget.";

/// The short ASCII definition `pathguide compare --json` (and Python's `compare`) report.
pub const COMPARE_DEFINITION: &str =
    "mean over pixels and channels of (I-R)^2/(R^2+0.01); trimmed: largest 0.1% of per-value errors dropped";

/// The metrics `pathguide compare` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// mean (I−R)²/(R²+0.01)
    pub relmse: f64,
    /// relMSE with the largest 0.1 % per-value errors dropped.
    pub relmse_trimmed: f64,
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

/// Mean of `errors` after dropping the largest `TRIM_FRACTION` of them.
pub fn trimmed_mean(mut errors: Vec<f64>) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    let drop = (errors.len() as f64 * TRIM_FRACTION).floor() as usize;
    let keep = errors.len() - drop;
    errors.select_nth_unstable_by(keep.saturating_sub(1), |a, b| a.total_cmp(b));
    errors[..keep].iter().sum::<f64>() / keep as f64
}

/// relMSE with the largest 0.1 % of per-value errors dropped.
pub fn relmse_trimmed(test: &Image, reference: &Image) -> Result<f64> {
    Ok(trimmed_mean(relative_squared_errors(test, reference)?))
}

/// All metrics of `test` against `reference`.
pub fn compare(test: &Image, reference: &Image) -> Result<Comparison> {
    let rel = relative_squared_errors(test, reference)?;
    let n = rel.len().max(1) as f64;
    let relmse = rel.iter().sum::<f64>() / n;
    let relmse_trimmed = trimmed_mean(rel);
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
        relmse,
        relmse_trimmed,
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
}
