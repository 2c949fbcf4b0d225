//! 2D Gaussian mixtures over a chart's plane: density, sampling, and density over directions.
//!
//! A [`Mixture<N>`] holds at most `N` components in fixed-capacity arrays (structure of arrays,
//! no heap). Each component is stored as Vorba et al.'s code stores it: weight, mean, precision
//! matrix Λ = Σ⁻¹ (symmetric 2×2: `xx, xy, yy`) and the log normaliser
//! `ln(1/(2π√det Σ)) = ½ ln det Λ − ln 2π`, so evaluation needs no inversion.
//! [`Gmm`] is the mixture of up to [`MAX_COMPONENTS`] = 8 components used for guiding
//! distributions; the product of two of them lives in a larger `Mixture<64>` (see `product`).
//! The weights of a mixture always sum to one.
//!
//! **Truncation (Vorba et al.'s convention).** The Gaussians are not truncated to the chart's
//! domain. Sampling draws from the untruncated mixture over the whole plane; a point that falls
//! outside the domain is a *failed* sample (`None`), never mapped elsewhere. The densities
//! [`Mixture::pdf_in`] and [`Mixture::pdf_dir`] are the untruncated density inside the domain and
//! zero outside, so they integrate to the mixture's mass inside the domain, which is below 1:
//! exactly the fraction of valid samples. This is consistent for Monte Carlo estimation as long
//! as a failed sample contributes zero.

use crate::chart::{Chart, Dir, Point};
use std::f32::consts::PI;

/// Capacity of a guiding mixture [`Gmm`].
pub const MAX_COMPONENTS: usize = 8;

/// A guiding mixture: at most [`MAX_COMPONENTS`] components.
pub type Gmm = Mixture<MAX_COMPONENTS>;

/// ln(2π).
pub(crate) const LN_2PI: f32 = 1.837_877_1;

/// e^x in f32 without a library call, written so that loops over arrays of it vectorise.
///
/// Range reduction x = n·ln 2 + r with n = round(x/ln 2) (by the 1.5·2²³ rounding trick) and
/// |r| ≤ ln 2/2 (ln 2 split in a high part exact in f32 and a low part), then the Taylor
/// polynomial of e^r to degree 7, whose truncation error is below r⁸/8! ≤ 5.2e−9 relative,
/// then the scale 2ⁿ built in the exponent bits. With the rounding of the f32 arithmetic the
/// relative error stays below 4e−7 (a few ulp; tested against f64 over the whole normal range).
/// Results below e⁻⁸⁷ ≈ 1.6e−38 (just above the smallest normal f32) are flushed to 0, so no
/// step ever produces a subnormal (which costs a microcode assist per operation on x86);
/// results beyond f32::MAX (x > 88.72) are +∞; NaN gives NaN.
#[inline(always)]
pub(crate) fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 = LN2_HI + LN2_LO, with LN2_HI = 0.693359375 (9 significant bits: n·LN2_HI is exact).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³
                                     // Plain selects (not `clamp`, whose NaN handling keeps loops scalar).
    let xc = if x < -87.0 { -87.0 } else { x };
    let xc = if xc > 88.722_84 { 88.722_84 } else { xc };
    let t = xc * LOG2E + ROUND;
    let n = t - ROUND;
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    // Taylor polynomial of e^r to degree 7 (Horner).
    let mut p = 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2ⁿ for n ∈ [−126, 128] as 2^⌊n/2⌋·2^⌈n/2⌉, both factors normal.
    // The integer n sits in the low mantissa bits of t (no float-to-int conversion, which
    // would not vectorise).
    let ni = t.to_bits() as i32 - ROUND.to_bits() as i32;
    let h = ni >> 1;
    let s1 = f32::from_bits(((h + 127) as u32) << 23);
    let s2 = f32::from_bits(((ni - h + 127) as u32) << 23);
    let y = p * s1 * s2;
    let y = if x < -87.0 { 0.0 } else { y };
    if x > 88.722_84 {
        f32::INFINITY
    } else {
        y
    }
}

/// Natural logarithm in f32 without a library call, vectorisable.
///
/// x = m·2ᵉ with m ∈ [√½, √2), then ln m = 2 atanh s with s = (m − 1)/(m + 1), |s| ≤ 0.1716,
/// by the series 2(s + s³/3 + … + s⁹/9), whose truncation error is below
/// 2·s¹¹/(11(1 − s²)) ≤ 1.1e−9. The error stays below 2e−7 + 6e−8·|ln x| (a few units of
/// f32 rounding of the result; tested against f64 over the whole normal range).
///
/// For x ≤ 0, subnormal x, +∞ or NaN the result is NaN, so callers can tell a failure by
/// `is_finite`.
#[inline(always)]
pub(crate) fn fast_ln(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const SQRT2: u32 = 0x3fb5_04f3; // bits of √2 (rounded)
    let bits = x.to_bits();
    // Mantissa in [1, 2) and unbiased exponent; mantissas ≥ √2 are halved (exponent + 1).
    let m_bits = (bits & 0x007f_ffff) | 0x3f80_0000;
    let big = m_bits >= SQRT2;
    let m = f32::from_bits(if big { m_bits - 0x0080_0000 } else { m_bits });
    let e = ((bits >> 23) & 0xff) as i32 - 127 + big as i32;
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut p = 1.0 / 9.0;
    p = p * s2 + 1.0 / 7.0;
    p = p * s2 + 1.0 / 5.0;
    p = p * s2 + 1.0 / 3.0;
    p = p * s2 + 1.0;
    // e·ln 2 in two parts (the high part times e is exact) so that large |e| loses nothing.
    let ef = e as f32;
    let y = ef * LN2_HI + (2.0 * s * p + ef * LN2_LO);
    if (f32::MIN_POSITIVE..=f32::MAX).contains(&x) {
        y
    } else {
        f32::NAN
    }
}

/// One component in covariance form, for building and inspecting mixtures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Component {
    /// Mixture weight (non-negative; mixtures normalise the weights to sum to one).
    pub weight: f32,
    /// Mean in the chart's plane.
    pub mean: Point,
    /// Covariance `[Σxx, Σxy, Σyy]` (symmetric positive definite).
    pub cov: [f32; 3],
}

/// A 2D Gaussian mixture of at most `N` components, stored as structure of arrays.
///
/// Unused slots hold weight 0 (log weight −∞), mean 0, precision 0 and log normaliser 0, so a
/// loop over all `N` lanes evaluates to the same density as a loop over the first
/// [`Mixture::len`] ones. The log weights are kept beside the weights so that a component's
/// whole term is one exponential (no subnormal products of small weights and small densities).
///
/// The layout is fixed (`repr(C)`, cache-line aligned) with the length first, so that a lookup
/// that checks the length and reads the weights touches one cache line, not two.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct Mixture<const N: usize> {
    pub(crate) len: usize,
    pub(crate) weight: [f32; N],
    pub(crate) log_weight: [f32; N],
    pub(crate) mean_x: [f32; N],
    pub(crate) mean_y: [f32; N],
    pub(crate) prec_xx: [f32; N],
    pub(crate) prec_xy: [f32; N],
    pub(crate) prec_yy: [f32; N],
    pub(crate) log_norm: [f32; N],
}

impl<const N: usize> Default for Mixture<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// Inverse of the symmetric 2×2 matrix `[xx, xy, yy]`, with its determinant, or `None` if it is
/// not positive definite (or not finite).
#[inline]
pub(crate) fn spd_inverse(m: [f32; 3]) -> Option<([f32; 3], f32)> {
    let det = m[0] * m[2] - m[1] * m[1];
    if !(m[0] > 0.0) || !(m[2] > 0.0) || !(det > 0.0) || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let r = [m[2] * inv, -m[1] * inv, m[0] * inv];
    if r.iter().all(|v| v.is_finite()) {
        Some((r, det))
    } else {
        None
    }
}

impl<const N: usize> Mixture<N> {
    /// Maximum number of components.
    pub const CAPACITY: usize = N;

    /// The empty mixture (its density is zero and it cannot be sampled).
    pub const fn new() -> Self {
        Mixture {
            len: 0,
            weight: [0.0; N],
            log_weight: [f32::NEG_INFINITY; N],
            mean_x: [0.0; N],
            mean_y: [0.0; N],
            prec_xx: [0.0; N],
            prec_xy: [0.0; N],
            prec_yy: [0.0; N],
            log_norm: [0.0; N],
        }
    }

    /// A mixture of the given components, weights normalised to sum to one. `None` if there are
    /// more than `N` or none, a covariance is not positive definite, a value is not finite, a
    /// weight is negative, or all weights are zero.
    pub fn from_components(components: &[Component]) -> Option<Self> {
        if components.is_empty() || components.len() > N {
            return None;
        }
        let mut m = Self::new();
        for c in components {
            if !(c.weight >= 0.0) || !c.weight.is_finite() || !c.mean[0].is_finite() || !c.mean[1].is_finite() {
                return None;
            }
            let (prec, _) = spd_inverse(c.cov)?;
            m.push_precision(c.weight, c.mean, prec)?;
        }
        m.normalize().then_some(m)
    }

    /// Removes every component, zeroing only the lanes that were in use.
    #[inline]
    pub(crate) fn clear(&mut self) {
        let n = self.len;
        self.weight[..n].fill(0.0);
        self.log_weight[..n].fill(f32::NEG_INFINITY);
        self.mean_x[..n].fill(0.0);
        self.mean_y[..n].fill(0.0);
        self.prec_xx[..n].fill(0.0);
        self.prec_xy[..n].fill(0.0);
        self.prec_yy[..n].fill(0.0);
        self.log_norm[..n].fill(0.0);
        self.len = 0;
    }

    /// Appends a component given in precision form (weights are not renormalised). `None` if the
    /// mixture is full or the precision is not positive definite.
    pub(crate) fn push_precision(&mut self, weight: f32, mean: Point, prec: [f32; 3]) -> Option<()> {
        if self.len >= N {
            return None;
        }
        let det = prec[0] * prec[2] - prec[1] * prec[1];
        if !(prec[0] > 0.0) || !(prec[2] > 0.0) || !(det > 0.0) || !det.is_finite() {
            return None;
        }
        let log_norm = 0.5 * det.ln() - LN_2PI;
        self.push_raw(weight, mean, prec, log_norm);
        Some(())
    }

    /// Appends a component with a precomputed log normaliser (no checks).
    #[inline]
    pub(crate) fn push_raw(&mut self, weight: f32, mean: Point, prec: [f32; 3], log_norm: f32) {
        let i = self.len;
        self.weight[i] = weight;
        self.log_weight[i] = weight.ln();
        self.mean_x[i] = mean[0];
        self.mean_y[i] = mean[1];
        self.prec_xx[i] = prec[0];
        self.prec_xy[i] = prec[1];
        self.prec_yy[i] = prec[2];
        self.log_norm[i] = log_norm;
        self.len = i + 1;
    }

    /// Overwrites component `i` (< len) in covariance form; `false` (component unchanged) if the
    /// covariance is not positive definite.
    pub(crate) fn set_covariance(&mut self, i: usize, weight: f32, mean: Point, cov: [f32; 3]) -> bool {
        let Some((prec, det_cov)) = spd_inverse(cov) else { return false };
        self.weight[i] = weight;
        self.log_weight[i] = weight.ln();
        self.mean_x[i] = mean[0];
        self.mean_y[i] = mean[1];
        self.prec_xx[i] = prec[0];
        self.prec_xy[i] = prec[1];
        self.prec_yy[i] = prec[2];
        self.log_norm[i] = -0.5 * det_cov.ln() - LN_2PI;
        true
    }

    /// Sets the weight of component `i` (no renormalisation).
    #[inline]
    pub(crate) fn set_weight(&mut self, i: usize, w: f32) {
        self.weight[i] = w;
        self.log_weight[i] = w.ln();
    }

    /// Scales the weights to sum to one; `false` if their sum is not positive and finite.
    pub(crate) fn normalize(&mut self) -> bool {
        let total: f32 = self.weight[..self.len].iter().sum();
        if !(total > 0.0) || !total.is_finite() {
            return false;
        }
        let inv = 1.0 / total;
        for (w, lw) in self.weight[..self.len].iter_mut().zip(&mut self.log_weight[..self.len]) {
            *w *= inv;
            *lw = w.ln();
        }
        true
    }

    /// Number of components.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the mixture has no component.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Weight of component `i` (panics if `i >= len`).
    #[inline]
    pub fn weight(&self, i: usize) -> f32 {
        assert!(i < self.len);
        self.weight[i]
    }

    /// Mean of component `i`.
    #[inline]
    pub fn mean(&self, i: usize) -> Point {
        assert!(i < self.len);
        [self.mean_x[i], self.mean_y[i]]
    }

    /// Precision matrix `[Λxx, Λxy, Λyy]` of component `i`.
    #[inline]
    pub fn precision(&self, i: usize) -> [f32; 3] {
        assert!(i < self.len);
        [self.prec_xx[i], self.prec_xy[i], self.prec_yy[i]]
    }

    /// Log normaliser `ln(1/(2π√det Σ))` of component `i`.
    #[inline]
    pub fn log_norm(&self, i: usize) -> f32 {
        assert!(i < self.len);
        self.log_norm[i]
    }

    /// Covariance `[Σxx, Σxy, Σyy]` of component `i`.
    pub fn covariance(&self, i: usize) -> [f32; 3] {
        let p = self.precision(i);
        spd_inverse(p).map(|(c, _)| c).unwrap_or([0.0; 3])
    }

    /// Component `i` in covariance form.
    pub fn component(&self, i: usize) -> Component {
        Component { weight: self.weight(i), mean: self.mean(i), cov: self.covariance(i) }
    }

    /// The components in covariance form.
    pub fn components(&self) -> impl Iterator<Item = Component> + '_ {
        (0..self.len).map(|i| self.component(i))
    }

    /// Log density ln N_i(p) of component `i` alone (without its weight) at `p`.
    #[inline]
    pub(crate) fn component_log_pdf(&self, i: usize, p: Point) -> f32 {
        let dx = p[0] - self.mean_x[i];
        let dy = p[1] - self.mean_y[i];
        let q = self.prec_xx[i] * dx * dx + 2.0 * self.prec_xy[i] * dx * dy + self.prec_yy[i] * dy * dy;
        self.log_norm[i] - 0.5 * q
    }

    /// The untruncated mixture density over the plane at `p` (0 for a non-finite point).
    ///
    /// Evaluated eight lanes at a time, each component's term ln λ + ln N(p) by one `fast_exp`
    /// (relative error below 4e−7, the accuracy of the f32 library exponential to a few ulp;
    /// terms below e⁻⁸⁷ are dropped). Lanes past `len` have log weight −∞, so whole groups of
    /// eight can be summed.
    #[inline]
    pub fn pdf(&self, p: Point) -> f32 {
        if !p[0].is_finite() || !p[1].is_finite() {
            return 0.0;
        }
        let (x, y) = (p[0], p[1]);
        let mut acc = [0f32; 8];
        let groups = self.len.div_ceil(8);
        if groups * 8 <= N {
            for g in 0..groups {
                let r = g * 8..g * 8 + 8;
                let lane = |a: &[f32; N]| -> [f32; 8] { a[r.clone()].try_into().unwrap_or([0.0; 8]) };
                let (mx, my, lw, ln) =
                    (lane(&self.mean_x), lane(&self.mean_y), lane(&self.log_weight), lane(&self.log_norm));
                let (pxx, pxy, pyy) = (lane(&self.prec_xx), lane(&self.prec_xy), lane(&self.prec_yy));
                for l in 0..8 {
                    let dx = x - mx[l];
                    let dy = y - my[l];
                    let q = pxx[l] * dx * dx + 2.0 * pxy[l] * dx * dy + pyy[l] * dy * dy;
                    acc[l] += fast_exp((lw[l] + ln[l]) - 0.5 * q);
                }
            }
        } else {
            for i in 0..self.len {
                acc[i & 7] += fast_exp(self.log_weight[i] + self.component_log_pdf(i, p));
            }
        }
        let sum = (acc[0] + acc[4]) + (acc[1] + acc[5]) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        if sum.is_finite() {
            sum
        } else {
            0.0
        }
    }

    /// Natural log of the density at `p`, computed stably (log-sum-exp) so that points far from
    /// every component do not underflow to −∞; −∞ for an empty mixture or a non-finite point.
    pub fn log_pdf(&self, p: Point) -> f32 {
        if self.len == 0 || !p[0].is_finite() || !p[1].is_finite() {
            return f32::NEG_INFINITY;
        }
        let mut terms = [0f32; N];
        let mut max = f32::NEG_INFINITY;
        for (i, t) in terms.iter_mut().enumerate().take(self.len) {
            *t = self.log_weight[i] + self.component_log_pdf(i, p);
            max = max.max(*t);
        }
        if !max.is_finite() {
            return f32::NEG_INFINITY;
        }
        // fast_exp/fast_ln (relative error < 4e−7): EM fits evaluate this once per sample and sweep.
        let s: f32 = terms[..self.len].iter().map(|t| fast_exp(t - max)).sum();
        max + fast_ln(s)
    }

    /// Draws a point of the plane from the untruncated mixture: `u[0]` chooses the component by
    /// the CDF of the weights, `u[1]`, `u[2]` give a standard normal by Box–Muller, transformed by
    /// the Cholesky factor of the component's covariance. `None` for an empty mixture.
    pub fn sample(&self, u: [f32; 3]) -> Option<Point> {
        if self.len == 0 {
            return None;
        }
        // Component by CDF (weights sum to one; the last component takes any rounding slack).
        let mut i = 0;
        let mut cdf = self.weight[0];
        while u[0] >= cdf && i + 1 < self.len {
            i += 1;
            cdf += self.weight[i];
        }
        // Rounding slack must not select a trailing component of weight zero.
        while self.weight[i] == 0.0 && i > 0 {
            i -= 1;
        }
        // Box–Muller: 1 − u ∈ (0, 1] keeps the logarithm finite.
        let r = (-2.0 * (1.0 - u[1]).max(f32::MIN_POSITIVE).ln()).sqrt();
        let (s, c) = (2.0 * PI * u[2]).sin_cos();
        let (z0, z1) = (r * c, r * s);
        // Cholesky factor L (Σ = L Lᵀ) from the precision: with det = det Λ,
        // Σ = [Λyy, −Λxy, Λxx]/det, so L22 = 1/√Λyy (on the row of y), L11 = √(Λyy/det),
        // L21 = −Λxy·L11/Λyy. Pivoting on y keeps L22 independent of the correlation.
        let (pxx, pxy, pyy) = (self.prec_xx[i], self.prec_xy[i], self.prec_yy[i]);
        let det = pxx * pyy - pxy * pxy;
        let l11 = (pyy / det).sqrt();
        let l21 = -pxy * l11 / pyy;
        let l22 = 1.0 / pyy.sqrt();
        let p = [self.mean_x[i] + l11 * z0, self.mean_y[i] + l21 * z0 + l22 * z1];
        (p[0].is_finite() && p[1].is_finite()).then_some(p)
    }

    /// The density over the chart's plane restricted to its domain: [`Mixture::pdf`] inside, zero
    /// outside (integrates to the fraction of valid samples of [`Mixture::sample_in`]).
    #[inline]
    pub fn pdf_in(&self, chart: &impl Chart, p: Point) -> f32 {
        if chart.contains(p) {
            self.pdf(p)
        } else {
            0.0
        }
    }

    /// A sample of [`Mixture::sample`], or `None` (a failure) if it falls outside the chart's
    /// domain.
    #[inline]
    pub fn sample_in(&self, chart: &impl Chart, u: [f32; 3]) -> Option<Point> {
        self.sample(u).filter(|&p| chart.contains(p))
    }

    /// Density per unit solid angle of [`Mixture::sample_dir`] at the unit direction `d` (local
    /// frame): the chart density divided by the chart's Jacobian; zero below the tangent plane.
    #[inline]
    pub fn pdf_dir(&self, chart: &impl Chart, d: Dir) -> f32 {
        match chart.to_chart(d) {
            Some(p) => self.pdf_in(chart, p) / chart.jacobian(),
            None => 0.0,
        }
    }

    /// A direction (local frame) drawn through the chart, or `None` if the planar sample falls
    /// outside the chart's domain.
    #[inline]
    pub fn sample_dir(&self, chart: &impl Chart, u: [f32; 3]) -> Option<Dir> {
        chart.to_dir(self.sample(u)?)
    }

    /// The mixture rotated by `angle` radians about the origin of the plane: μ' = Rμ,
    /// Λ' = RΛRᵀ. In the [`crate::LambertDisk`] chart this is exactly the rotation of the
    /// directional distribution by `angle` about the normal.
    pub fn rotated(&self, angle: f32) -> Self {
        let (s, c) = angle.sin_cos();
        self.rotated_cs(c, s)
    }

    /// [`Mixture::rotated`] by the angle whose cosine and sine are `c` and `s` (c² + s² = 1).
    pub(crate) fn rotated_cs(&self, c: f32, s: f32) -> Self {
        let mut m = *self;
        for i in 0..self.len {
            let (x, y) = (self.mean_x[i], self.mean_y[i]);
            m.mean_x[i] = c * x - s * y;
            m.mean_y[i] = s * x + c * y;
            let (a, b, d) = (self.prec_xx[i], self.prec_xy[i], self.prec_yy[i]);
            // R Λ Rᵀ with R = [[c, −s], [s, c]].
            m.prec_xx[i] = c * c * a - 2.0 * c * s * b + s * s * d;
            m.prec_xy[i] = c * s * (a - d) + (c * c - s * s) * b;
            m.prec_yy[i] = s * s * a + 2.0 * c * s * b + c * c * d;
        }
        m
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::chart::{ConcentricSquare, LambertDisk};

    /// Rotated anisotropic covariance with standard deviations `s1`, `s2` and angle `a`.
    pub(crate) fn cov_rot(s1: f32, s2: f32, a: f32) -> [f32; 3] {
        let (s, c) = a.sin_cos();
        let (v1, v2) = (s1 * s1, s2 * s2);
        [c * c * v1 + s * s * v2, c * s * (v1 - v2), s * s * v1 + c * c * v2]
    }

    pub(crate) fn iso(s: f32) -> [f32; 3] {
        [s * s, 0.0, s * s]
    }

    pub(crate) fn comp(weight: f32, mean: Point, cov: [f32; 3]) -> Component {
        Component { weight, mean, cov }
    }

    /// Test mixtures on Vorba's unit square: one narrow lobe, two distant lobes, an anisotropic
    /// lobe close to the edge y = 1 (with a fraction of its mass beyond it).
    pub(crate) fn square_mixtures() -> Vec<(&'static str, Gmm)> {
        vec![
            ("narrow", Gmm::from_components(&[comp(1.0, [0.42, 0.61], iso(0.02))]).unwrap()),
            (
                "two distant lobes",
                Gmm::from_components(&[
                    comp(0.6, [0.2, 0.25], iso(0.05)),
                    comp(0.4, [0.78, 0.72], cov_rot(0.08, 0.04, 0.6)),
                ])
                .unwrap(),
            ),
            (
                "anisotropic at the edge",
                Gmm::from_components(&[comp(1.0, [0.5, 0.93], cov_rot(0.15, 0.025, 0.15))]).unwrap(),
            ),
        ]
    }

    /// The same shapes in the Lambert disk (radius √2): the edge lobe sits near the horizon.
    pub(crate) fn disk_mixtures() -> Vec<(&'static str, Gmm)> {
        vec![
            ("narrow", Gmm::from_components(&[comp(1.0, [0.5, 0.3], iso(0.05))]).unwrap()),
            (
                "two distant lobes",
                Gmm::from_components(&[
                    comp(0.5, [-0.7, -0.5], iso(0.12)),
                    comp(0.5, [0.8, 0.6], cov_rot(0.2, 0.07, -0.4)),
                ])
                .unwrap(),
            ),
            (
                "anisotropic at the edge",
                // Elongated along the rim, centred at radius 1.3 of √2 ≈ 1.414.
                Gmm::from_components(&[comp(1.0, [0.0, 1.3], cov_rot(0.35, 0.05, 0.0))]).unwrap(),
            ),
        ]
    }

    /// Independent f64 evaluation of a mixture given in covariance form.
    pub(crate) fn pdf64(cs: &[Component], p: [f64; 2]) -> f64 {
        cs.iter()
            .map(|c| {
                let (a, b, d) = (c.cov[0] as f64, c.cov[1] as f64, c.cov[2] as f64);
                let det = a * d - b * b;
                let (dx, dy) = (p[0] - c.mean[0] as f64, p[1] - c.mean[1] as f64);
                let q = (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
                c.weight as f64 * (-0.5 * q).exp() / (2.0 * std::f64::consts::PI * det.sqrt())
            })
            .sum()
    }

    #[test]
    fn fast_exp_has_a_small_relative_error() {
        // Dense sweep of the whole normal range plus the edges, against f64.
        let mut worst = 0f64;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -87.0 + (88.7 + 87.0) * i as f32 / n as f32;
            let want = (x as f64).exp();
            let got = fast_exp(x) as f64;
            worst = worst.max((got / want - 1.0).abs());
        }
        // Near zero (where r is tiny) and at multiples of ln 2 (where n switches).
        for k in -125..=127 {
            for d in [-1e-4f32, -1e-7, 0.0, 1e-7, 1e-4] {
                let x = k as f32 * std::f32::consts::LN_2 + d;
                let want = (x as f64).exp();
                if x >= -87.0 && want < f32::MAX as f64 {
                    worst = worst.max((fast_exp(x) as f64 / want - 1.0).abs());
                }
            }
        }
        println!("fast_exp: worst relative error {worst:.3e}");
        assert!(worst < 4e-7, "relative error {worst}");
        assert_eq!(fast_exp(0.0), 1.0);
        assert_eq!(fast_exp(-87.01), 0.0);
        // Never a subnormal result: either zero or at least the smallest normal f32.
        for i in 0..10_000 {
            let y = fast_exp(-90.0 + 4.0 * i as f32 / 10_000.0);
            assert!(y == 0.0 || y >= f32::MIN_POSITIVE, "{y:e}");
        }
        assert_eq!(fast_exp(-1e30), 0.0);
        assert_eq!(fast_exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(fast_exp(89.0), f32::INFINITY);
        assert!(fast_exp(f32::NAN).is_nan());
        // Monotone across a reduction boundary (no jump where n changes).
        let x0 = 10.0 * std::f32::consts::LN_2;
        let (below, above) = (fast_exp(f32::from_bits(x0.to_bits() - 1)), fast_exp(f32::from_bits(x0.to_bits() + 1)));
        assert!(below <= fast_exp(x0) && fast_exp(x0) <= above);
    }

    #[test]
    fn fast_ln_has_a_small_error() {
        let mut worst = 0f64;
        let mut rng = chi2::Uniform::new(12);
        for _ in 0..2_000_000 {
            // Log-uniform over [1e−30, 1e30], and a dense sweep near 1 (where ln is small).
            let x = 10f32.powf(60.0 * rng.next_f32() - 30.0);
            let y = 0.5 + rng.next_f32();
            for v in [x, y] {
                let want = (v as f64).ln();
                // In units of the allowed error: 2e−7 absolute plus one ulp of the result.
                worst = worst.max((fast_ln(v) as f64 - want).abs() / (2e-7 + 6e-8 * want.abs()));
            }
        }
        for x in [
            1.0f32,
            std::f32::consts::SQRT_2,
            1.414_213_4,
            std::f32::consts::FRAC_1_SQRT_2,
            f32::from_bits(std::f32::consts::FRAC_1_SQRT_2.to_bits() - 1),
            f32::MIN_POSITIVE,
            f32::MAX,
        ] {
            let want = (x as f64).ln();
            worst = worst.max((fast_ln(x) as f64 - want).abs() / (2e-7 + 6e-8 * want.abs()));
        }
        println!("fast_ln: worst error {worst:.3} of the bound");
        assert!(worst < 1.0, "error {worst} of the bound");
        assert_eq!(fast_ln(1.0), 0.0);
        for bad in [0.0, -1.0, f32::INFINITY, f32::NAN, 1e-40] {
            assert!(fast_ln(bad).is_nan(), "{bad}");
        }
    }

    #[test]
    fn construction_normalises_and_rejects_bad_input() {
        let g = Gmm::from_components(&[comp(2.0, [0.1, 0.2], iso(0.1)), comp(6.0, [0.5, 0.5], cov_rot(0.2, 0.1, 0.3))])
            .unwrap();
        assert_eq!(g.len(), 2);
        assert!((g.weight(0) - 0.25).abs() < 1e-7 && (g.weight(1) - 0.75).abs() < 1e-7);
        let c = g.component(1);
        let want = cov_rot(0.2, 0.1, 0.3);
        for k in 0..3 {
            assert!((c.cov[k] - want[k]).abs() < 1e-6);
        }
        // log normaliser = −ln(2π √det Σ)
        let det = (want[0] * want[2] - want[1] * want[1]) as f64;
        assert!((g.log_norm(1) as f64 + (2.0 * std::f64::consts::PI * det.sqrt()).ln()).abs() < 1e-5);
        assert!(Gmm::from_components(&[]).is_none());
        assert!(Gmm::from_components(&[comp(1.0, [0.0, 0.0], [1.0, 1.0, 1.0])]).is_none());
        assert!(Gmm::from_components(&[comp(-1.0, [0.0, 0.0], iso(1.0))]).is_none());
        assert!(Gmm::from_components(&[comp(0.0, [0.0, 0.0], iso(1.0))]).is_none());
        assert!(Gmm::from_components(&[comp(1.0, [f32::NAN, 0.0], iso(1.0))]).is_none());
        assert!(Gmm::from_components(&vec![comp(1.0, [0.0, 0.0], iso(1.0)); MAX_COMPONENTS + 1]).is_none());
        assert!(Gmm::from_components(&[comp(1.0, [0.0, 0.0], iso(1.0)); MAX_COMPONENTS]).is_some());
    }

    #[test]
    fn pdf_matches_an_independent_evaluation() {
        for (name, g) in square_mixtures().into_iter().chain(disk_mixtures()) {
            let cs: Vec<Component> = g.components().collect();
            let mut rng = chi2::Uniform::new(3);
            for _ in 0..2000 {
                let p = [rng.next_f32() * 3.0 - 1.5, rng.next_f32() * 3.0 - 1.5];
                let want = pdf64(&cs, [p[0] as f64, p[1] as f64]);
                let got = g.pdf(p) as f64;
                // f32 exponents of size |ln want| carry a relative error of ~1e−7·|ln want|.
                assert!(
                    (got - want).abs() <= want * (1e-5 + 1e-6 * want.max(1e-300).ln().abs()) + 1e-30,
                    "{name} at {p:?}: {got} vs {want}"
                );
                if want > 1e-30 {
                    assert!((g.log_pdf(p) as f64 - want.ln()).abs() < 1e-4, "{name}");
                }
            }
        }
        assert_eq!(Gmm::new().pdf([0.0, 0.0]), 0.0);
        let g = &square_mixtures()[0].1;
        assert_eq!(g.pdf([f32::NAN, 0.0]), 0.0);
        // Far from every component the density underflows but its logarithm does not.
        assert_eq!(g.pdf([30.0, 30.0]), 0.0);
        assert!(g.log_pdf([30.0, 30.0]).is_finite());
    }

    fn chi2_cfg(res: usize) -> chi2::Config {
        // Šidák correction over the χ² tests of this module.
        chi2::Config { res_x: res, res_y: res, sample_count: 1_000_000, test_count: 12, ..chi2::Config::default() }
    }

    #[test]
    fn chi2_planar_concentric_square() {
        let chart = ConcentricSquare;
        for (name, g) in square_mixtures() {
            let r = chi2::test_planar(
                &chi2_cfg(50),
                (0.0, 1.0),
                (0.0, 1.0),
                |u| g.sample_in(&chart, u),
                |p| g.pdf_in(&chart, [p[0] as f32, p[1] as f32]) as f64,
            );
            let r = r.unwrap_or_else(|e| panic!("{name}: {e}"));
            if name == "anisotropic at the edge" {
                // Some mass is past the edge: those samples fail, and the pdf integrates to less.
                assert!(r.valid_fraction < 0.99 && r.valid_fraction > 0.8, "{name}: {}", r.valid_fraction);
            }
        }
    }

    #[test]
    fn chi2_planar_lambert_disk() {
        let chart = LambertDisk;
        let s = LambertDisk::RADIUS as f64;
        for (name, g) in disk_mixtures() {
            let r = chi2::test_planar(
                &chi2_cfg(50),
                (-s, s),
                (-s, s),
                |u| g.sample_in(&chart, u),
                |p| g.pdf_in(&chart, [p[0] as f32, p[1] as f32]) as f64,
            );
            let r = r.unwrap_or_else(|e| panic!("{name}: {e}"));
            if name == "anisotropic at the edge" {
                assert!(r.valid_fraction < 0.99 && r.valid_fraction > 0.5, "{name}: {}", r.valid_fraction);
            }
        }
    }

    #[test]
    fn chi2_directions_through_the_lambert_disk() {
        let chart = LambertDisk;
        for (name, g) in disk_mixtures() {
            let cfg = chi2::Config { res_x: 80, res_y: 40, ..chi2_cfg(0) };
            let r = chi2::test_directions(&cfg, |u| g.sample_dir(&chart, u), |d| g.pdf_dir(&chart, d) as f64);
            r.unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn chi2_directions_through_the_concentric_square() {
        let chart = ConcentricSquare;
        for (name, g) in square_mixtures() {
            let cfg = chi2::Config { res_x: 80, res_y: 40, ..chi2_cfg(0) };
            let r = chi2::test_directions(&cfg, |u| g.sample_dir(&chart, u), |d| g.pdf_dir(&chart, d) as f64);
            r.unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn failed_samples_are_exactly_the_mass_outside_the_domain() {
        // A lobe centred on the edge x = 1 of the square: half of its mass is outside.
        let g = Gmm::from_components(&[comp(1.0, [1.0, 0.5], cov_rot(0.05, 0.1, 0.0))]).unwrap();
        let mut rng = chi2::Uniform::new(5);
        let n = 200_000;
        let mut valid = 0;
        for _ in 0..n {
            if let Some(p) = g.sample_in(&ConcentricSquare, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) {
                assert!(ConcentricSquare.contains(p));
                valid += 1;
            }
        }
        let f = valid as f64 / n as f64;
        // Binomial standard error √(¼/n) ≈ 1.1e-3; 5σ.
        assert!((f - 0.5).abs() < 5.6e-3, "{f}");
        // Outside the domain the densities are zero.
        assert_eq!(g.pdf_in(&ConcentricSquare, [1.01, 0.5]), 0.0);
        assert!(g.pdf([1.01, 0.5]) > 0.0);
        assert_eq!(g.pdf_dir(&ConcentricSquare, [0.0, 0.6, -0.8]), 0.0);
    }

    #[test]
    fn rotation_in_the_lambert_disk_rotates_the_directional_density() {
        let l = LambertDisk;
        let g = disk_mixtures()[1].1;
        let beta = 1.1f32;
        let r = g.rotated(beta);
        let (s, c) = beta.sin_cos();
        let mut rng = chi2::Uniform::new(9);
        for _ in 0..2000 {
            let z = rng.next_f32();
            let phi = 2.0 * PI * rng.next_f32();
            let st = (1.0 - z * z).sqrt();
            let d = [st * phi.cos(), st * phi.sin(), z];
            let rd = [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]];
            let (a, b) = (g.pdf_dir(&l, d), r.pdf_dir(&l, rd));
            assert!((a - b).abs() <= 1e-4 * a.max(b) + 1e-12, "{a} vs {b}");
        }
        assert_eq!(g.log_norm(1), r.log_norm(1));
    }
}
