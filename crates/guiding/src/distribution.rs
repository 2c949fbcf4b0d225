//! The distributions a guided vertex samples at render time, laid out for the few evaluations
//! a vertex makes (Open PGL's "sampling distribution").
//!
//! Training keeps mixtures in the form EM updates ([`Mixture`]); a frozen record or a lobe-table
//! bin is evaluated many millions of times and never updated, so it keeps, per component,
//! everything a vertex needs precomputed: the weight (sampling), ln λ (the product's mass),
//! ln λ + ln normaliser (density), mean, precision and covariance.
//!
//! * [`GuideMixture<N>`]: a radiance mixture, structure of arrays in lanes of four (the width
//!   the baseline x86-64 and AArch64 vector units take), so that every size is on the
//!   vectorised path.
//! * [`LobeMixture`]: a BSDF lobe mixture in the same layout, rotatable about the normal; a
//!   product broadcasts each lobe component against the four radiance lanes.
//! * [`ProductTerms`]: the product of a radiance mixture of four lanes with a lobe, in the
//!   form that costs least per vertex. With N_a·N_b = z·N_c (z = N(μa | μb, Σa + Σb)), the
//!   normalised product's density at x is L(x)·F(x)/M with M = Σ λ_i φ_j z_ij, so a vertex
//!   computes only the K_L × K_B terms λ_i φ_j z_ij (one exponential and one square root each);
//!   evaluating the density costs the two factors' densities; sampling picks a pair by its term
//!   and draws from that pair's Gaussian alone, the only one whose mean and covariance it
//!   forms.
//!
//! As everywhere in this crate the Gaussians are untruncated over the plane of the
//! [`LambertDisk`] chart: samples outside the disk fail (`None`), densities are the untruncated
//! ones inside it and zero outside.

use crate::bsdf_table::MAX_LOBE_COMPONENTS;
use crate::chart::{Chart, Dir, LambertDisk, Point};
use crate::gmm::{fast_ln, spd_inverse, Component, Mixture};
use crate::simd::F4;
use std::f32::consts::PI;

/// Lanes of one vector step.
const LANES: usize = 4;

/// A radiance mixture of at most `N` components (`N` a multiple of four) laid out for
/// rendering (see the module docs). Unused lanes have weight 0 and log weights −∞.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct GuideMixture<const N: usize> {
    len: usize,
    weight: [f32; N],
    log_weight: [f32; N],
    log_scale: [f32; N],
    mean_x: [f32; N],
    mean_y: [f32; N],
    prec_xx: [f32; N],
    prec_xy: [f32; N],
    prec_yy: [f32; N],
    cov_xx: [f32; N],
    cov_xy: [f32; N],
    cov_yy: [f32; N],
}

impl<const N: usize> Default for GuideMixture<N> {
    fn default() -> Self {
        Self::EMPTY
    }
}

/// Lanes `4g .. 4g + 4` of `a` (g < N/4).
#[inline(always)]
fn lanes<const N: usize>(a: &[f32; N], g: usize) -> F4 {
    let o = g * LANES;
    F4::new([a[o], a[o + 1], a[o + 2], a[o + 3]])
}

/// sin and cos of 2πu for u in [0, 1] without a library call: the quarter turn nearest to u, and
/// Taylor polynomials over the remaining |angle| ≤ π/4 (errors below 0.785⁹/9! ≈ 3.1e−7 and
/// 0.785¹⁰/10! ≈ 2.5e−8).
#[inline(always)]
fn sin_cos_2pi(u: f32) -> (f32, f32) {
    let q = (4.0 * u + 0.5) as i32;
    let a = 2.0 * PI * (u - 0.25 * q as f32);
    let a2 = a * a;
    let sin = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0))));
    let cos = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40320.0))));
    match q & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// Draws a point of N(μ, Λ⁻¹) from `u1`, `u2` by Box–Muller and the Cholesky factor of the
/// covariance computed from the precision (pivoting on y, as [`Mixture::sample`]).
#[inline]
fn gaussian_sample(mean: Point, prec: [f32; 3], u1: f32, u2: f32) -> Option<Point> {
    let r = (-2.0 * fast_ln((1.0 - u1).max(f32::MIN_POSITIVE))).sqrt();
    let (s, c) = sin_cos_2pi(u2);
    let (z0, z1) = (r * c, r * s);
    let (pxx, pxy, pyy) = (prec[0], prec[1], prec[2]);
    let det = pxx * pyy - pxy * pxy;
    let l11 = (pyy / det).sqrt();
    let l21 = -pxy * l11 / pyy;
    let l22 = 1.0 / pyy.sqrt();
    let p = [mean[0] + l11 * z0, mean[1] + l21 * z0 + l22 * z1];
    (p[0].is_finite() && p[1].is_finite()).then_some(p)
}

/// The chart point of a local direction, or `None` below the horizon.
#[inline(always)]
fn chart_point(d: Dir) -> Option<Point> {
    LambertDisk.to_chart(d)
}

impl<const N: usize> GuideMixture<N> {
    /// The empty mixture.
    pub const EMPTY: Self = GuideMixture {
        len: 0,
        weight: [0.0; N],
        log_weight: [f32::NEG_INFINITY; N],
        log_scale: [f32::NEG_INFINITY; N],
        mean_x: [0.0; N],
        mean_y: [0.0; N],
        prec_xx: [0.0; N],
        prec_xy: [0.0; N],
        prec_yy: [0.0; N],
        cov_xx: [0.0; N],
        cov_xy: [0.0; N],
        cov_yy: [0.0; N],
    };

    /// The mixture `m` in this layout; `None` if it is empty, has more than `N` components, or a
    /// precision is not invertible.
    pub fn from_mixture<const M: usize>(m: &Mixture<M>) -> Option<Self> {
        const { assert!(N.is_multiple_of(LANES), "GuideMixture needs a multiple of four lanes") };
        let k = m.len();
        if k == 0 || k > N {
            return None;
        }
        let mut out = Self::EMPTY;
        out.len = k;
        for i in 0..k {
            let (cov, _) = spd_inverse(m.precision(i))?;
            out.weight[i] = m.weight[i];
            out.log_weight[i] = m.log_weight[i];
            out.log_scale[i] = m.log_weight[i] + m.log_norm[i];
            out.mean_x[i] = m.mean_x[i];
            out.mean_y[i] = m.mean_y[i];
            out.prec_xx[i] = m.prec_xx[i];
            out.prec_xy[i] = m.prec_xy[i];
            out.prec_yy[i] = m.prec_yy[i];
            out.cov_xx[i] = cov[0];
            out.cov_xy[i] = cov[1];
            out.cov_yy[i] = cov[2];
        }
        Some(out)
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

    /// The components in covariance form (for inspection and tests).
    pub fn components(&self) -> impl Iterator<Item = Component> + '_ {
        (0..self.len).map(|i| Component {
            weight: self.weight[i],
            mean: [self.mean_x[i], self.mean_y[i]],
            cov: [self.cov_xx[i], self.cov_xy[i], self.cov_yy[i]],
        })
    }

    /// The untruncated density over the plane at `p` (0 for a non-finite point), four lanes at a
    /// time, each term one exponential.
    #[inline(always)]
    pub fn pdf(&self, p: Point) -> f32 {
        if !p[0].is_finite() || !p[1].is_finite() {
            return 0.0;
        }
        let (x, y) = (F4::splat(p[0]), F4::splat(p[1]));
        let (two, half) = (F4::splat(2.0), F4::splat(0.5));
        let mut acc = F4::splat(0.0);
        for g in 0..N / LANES {
            if g * LANES >= self.len {
                break;
            }
            let dx = x - lanes(&self.mean_x, g);
            let dy = y - lanes(&self.mean_y, g);
            let q = lanes(&self.prec_xx, g) * dx * dx
                + two * lanes(&self.prec_xy, g) * dx * dy
                + lanes(&self.prec_yy, g) * dy * dy;
            acc = acc + (lanes(&self.log_scale, g) - half * q).exp();
        }
        let sum = acc.sum();
        if sum.is_finite() {
            sum
        } else {
            0.0
        }
    }

    /// Density per steradian at the local direction `d` (the Lambert disk's Jacobian is 1);
    /// zero below the horizon.
    #[inline]
    pub fn pdf_dir(&self, d: Dir) -> f32 {
        match chart_point(d) {
            Some(p) if LambertDisk.domain().contains(p) => self.pdf(p),
            _ => 0.0,
        }
    }

    /// A point of the plane: `u[0]` picks the component by the weights, `u[1]`, `u[2]` the
    /// Gaussian. `None` for an empty mixture.
    #[inline]
    pub fn sample(&self, u: [f32; 3]) -> Option<Point> {
        if self.len == 0 {
            return None;
        }
        let mut i = 0;
        let mut cdf = self.weight[0];
        while u[0] >= cdf && i + 1 < self.len {
            i += 1;
            cdf += self.weight[i];
        }
        while self.weight[i] == 0.0 && i > 0 {
            i -= 1;
        }
        let prec = [self.prec_xx[i], self.prec_xy[i], self.prec_yy[i]];
        gaussian_sample([self.mean_x[i], self.mean_y[i]], prec, u[1], u[2])
    }

    /// A local direction drawn through the Lambert disk, or `None` (outside the disk).
    #[inline]
    pub fn sample_dir(&self, u: [f32; 3]) -> Option<Dir> {
        LambertDisk.to_dir(self.sample(u)?)
    }

    /// This mixture rotated about the origin by the angle of cosine `c` and sine `s`
    /// (c² + s² = 1), written into `out`: μ' = Rμ, Λ' = RΛRᵀ, Σ' = RΣRᵀ. In the Lambert disk a
    /// rotation of the plane is exactly a rotation of the directional distribution about the
    /// normal. Only the lanes in use are written (whole groups of four).
    #[inline]
    pub fn rotate_into(&self, c: f32, s: f32, out: &mut Self) {
        out.len = self.len;
        let (cc, cs, ss) = (c * c, c * s, s * s);
        for k in 0..(self.len.div_ceil(LANES) * LANES).min(N) {
            out.weight[k] = self.weight[k];
            out.log_weight[k] = self.log_weight[k];
            out.log_scale[k] = self.log_scale[k];
            let (x, y) = (self.mean_x[k], self.mean_y[k]);
            out.mean_x[k] = c * x - s * y;
            out.mean_y[k] = s * x + c * y;
            let (a, b, d) = (self.prec_xx[k], self.prec_xy[k], self.prec_yy[k]);
            out.prec_xx[k] = cc * a - 2.0 * cs * b + ss * d;
            out.prec_xy[k] = cs * (a - d) + (cc - ss) * b;
            out.prec_yy[k] = ss * a + 2.0 * cs * b + cc * d;
            let (a, b, d) = (self.cov_xx[k], self.cov_xy[k], self.cov_yy[k]);
            out.cov_xx[k] = cc * a - 2.0 * cs * b + ss * d;
            out.cov_xy[k] = cs * (a - d) + (cc - ss) * b;
            out.cov_yy[k] = ss * a + 2.0 * cs * b + cc * d;
        }
    }

    /// Memory of one mixture in bytes.
    pub const fn bytes() -> usize {
        std::mem::size_of::<Self>()
    }
}

/// A BSDF lobe mixture of at most [`MAX_LOBE_COMPONENTS`] components in the same layout as the
/// radiance mixtures; a vertex rotates it about the normal into the record's chart
/// ([`GuideMixture::rotate_into`]).
pub type LobeMixture = GuideMixture<MAX_LOBE_COMPONENTS>;

/// Most terms of a product: four radiance lanes times the largest lobe.
pub const PRODUCT_TERMS: usize = LANES * MAX_LOBE_COMPONENTS;

/// R·m·Rᵀ for the symmetric `[xx, xy, yy]` and the rotation of cosine `c`, sine `s`.
#[inline(always)]
fn rotate_sym(c: f32, s: f32, m: [f32; 3]) -> [f32; 3] {
    let (a, b, d) = (m[0], m[1], m[2]);
    let (cc, cs, ss) = (c * c, c * s, s * s);
    [cc * a - 2.0 * cs * b + ss * d, cs * (a - d) + (cc - ss) * b, ss * a + 2.0 * cs * b + cc * d]
}

/// The product of a radiance mixture of four lanes with a lobe rotated about the normal, as its
/// terms λ_i φ_j z_ij (see the module docs): term `4·j + i` pairs radiance component i with lobe
/// component j. The lobe is not copied: the rotation is applied to the few quantities each step
/// needs (the means and covariances of the terms, the point a density is evaluated at, the one
/// component a sample draws from).
#[derive(Clone, Copy, Debug)]
pub struct ProductTerms {
    terms: [f32; PRODUCT_TERMS],
    count: usize,
    mass: f32,
    inv_mass: f32,
    rotation: [f32; 2],
}

impl Default for ProductTerms {
    fn default() -> Self {
        ProductTerms { terms: [0.0; PRODUCT_TERMS], count: 0, mass: 0.0, inv_mass: 0.0, rotation: [1.0, 0.0] }
    }
}

impl ProductTerms {
    /// The terms of `radiance` × `lobe` rotated by the angle of cosine and sine `rotation`
    /// (c² + s² = 1); `false` (and the terms unusable) when the mass ∫ L·F = Σ terms is not
    /// positive and finite (factors that do not overlap at all).
    #[inline]
    pub fn compute(&mut self, radiance: &GuideMixture<4>, lobe: &LobeMixture, rotation: [f32; 2]) -> bool {
        let a = radiance;
        let [c, s] = rotation;
        self.rotation = rotation;
        let mut total = F4::splat(0.0);
        // 1/(2π) of z = exp(−½ q)/(2π √det(A + B)).
        const INV_2PI: f32 = 1.0 / (2.0 * PI);
        let (acx, acy, acz) = (lanes(&a.cov_xx, 0), lanes(&a.cov_xy, 0), lanes(&a.cov_yy, 0));
        let (amx, amy, alw) = (lanes(&a.mean_x, 0), lanes(&a.mean_y, 0), lanes(&a.log_weight, 0));
        let (one, two, half, inv_2pi) = (F4::splat(1.0), F4::splat(2.0), F4::splat(0.5), F4::splat(INV_2PI));
        let k = lobe.len().min(MAX_LOBE_COMPONENTS);
        for j in 0..k {
            let [bcx, bcy, bcz] = rotate_sym(c, s, [lobe.cov_xx[j], lobe.cov_xy[j], lobe.cov_yy[j]]);
            let (x, y) = (lobe.mean_x[j], lobe.mean_y[j]);
            let sxx = acx + F4::splat(bcx);
            let sxy = acy + F4::splat(bcy);
            let syy = acz + F4::splat(bcz);
            let inv_det = one / (sxx * syy - sxy * sxy);
            let dx = amx - F4::splat(c * x - s * y);
            let dy = amy - F4::splat(s * x + c * y);
            let q = (syy * dx * dx - two * sxy * dx * dy + sxx * dy * dy) * inv_det;
            let t = (alw + F4::splat(lobe.log_weight[j]) - half * q).exp() * (inv_2pi * inv_det.sqrt());
            // Unused radiance lanes have ln λ = −∞ (t = 0); a degenerate pair (t not finite: NaN
            // or ∞) is dropped.
            let t = F4::select(t.lt(F4::splat(f32::INFINITY)), t, F4::splat(0.0));
            let row = t.to_array();
            self.terms[j * LANES..j * LANES + LANES].copy_from_slice(&row);
            total = total + t;
        }
        self.count = k * LANES;
        let mass = total.sum();
        self.mass = mass;
        self.inv_mass = 1.0 / mass;
        mass > 0.0 && mass.is_finite() && self.inv_mass.is_finite()
    }

    /// ∫ L·F over the plane.
    #[inline]
    pub fn mass(&self) -> f32 {
        self.mass
    }

    /// The normalised product's density at `p`: L(p)·F(R⁻¹p)/M.
    #[inline(always)]
    pub fn pdf(&self, radiance: &GuideMixture<4>, lobe: &LobeMixture, p: Point) -> f32 {
        let [c, s] = self.rotation;
        let q = [c * p[0] + s * p[1], c * p[1] - s * p[0]];
        let v = radiance.pdf(p) * lobe.pdf(q) * self.inv_mass;
        if v.is_finite() {
            v
        } else {
            0.0
        }
    }

    /// [`ProductTerms::pdf`] at the local direction `d`; zero below the horizon.
    #[inline(always)]
    pub fn pdf_dir(&self, radiance: &GuideMixture<4>, lobe: &LobeMixture, d: Dir) -> f32 {
        match chart_point(d) {
            Some(p) if LambertDisk.domain().contains(p) => self.pdf(radiance, lobe, p),
            _ => 0.0,
        }
    }

    /// A point of the normalised product: `u[0]` picks the pair by its term, `u[1]`, `u[2]` draw
    /// from that pair's Gaussian N(Λc⁻¹(Λa μa + Λb μb), (Λa + Λb)⁻¹).
    #[inline]
    pub fn sample(&self, radiance: &GuideMixture<4>, lobe: &LobeMixture, u: [f32; 3]) -> Option<Point> {
        if self.count == 0 {
            return None;
        }
        let target = u[0] * self.mass;
        let mut k = 0;
        let mut cdf = self.terms[0];
        while target >= cdf && k + 1 < self.count {
            k += 1;
            cdf += self.terms[k];
        }
        // Rounding slack must not select a trailing term of weight zero.
        while self.terms[k] == 0.0 && k > 0 {
            k -= 1;
        }
        let (i, j) = (k % LANES, (k / LANES).min(MAX_LOBE_COMPONENTS - 1));
        let a = radiance;
        // The lobe component, rotated into the chart.
        let [c, s] = self.rotation;
        let [bxx, bxy, byy] = rotate_sym(c, s, [lobe.prec_xx[j], lobe.prec_xy[j], lobe.prec_yy[j]]);
        let (x, y) = (lobe.mean_x[j], lobe.mean_y[j]);
        let (bx, by) = (c * x - s * y, s * x + c * y);
        let (pxx, pxy, pyy) = (a.prec_xx[i] + bxx, a.prec_xy[i] + bxy, a.prec_yy[i] + byy);
        // Information vectors Λμ of both factors, summed; the mean solves Λc μc = ηc.
        let (ax, ay) = (a.mean_x[i], a.mean_y[i]);
        let tx = a.prec_xx[i] * ax + a.prec_xy[i] * ay + bxx * bx + bxy * by;
        let ty = a.prec_xy[i] * ax + a.prec_yy[i] * ay + bxy * bx + byy * by;
        let inv_det = 1.0 / (pxx * pyy - pxy * pxy);
        let mean = [(pyy * tx - pxy * ty) * inv_det, (pxx * ty - pxy * tx) * inv_det];
        gaussian_sample(mean, [pxx, pxy, pyy], u[1], u[2])
    }

    /// [`ProductTerms::sample`] through the Lambert disk: a local direction, or `None`.
    #[inline]
    pub fn sample_dir(&self, radiance: &GuideMixture<4>, lobe: &LobeMixture, u: [f32; 3]) -> Option<Dir> {
        LambertDisk.to_dir(self.sample(radiance, lobe, u)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsdf_table::LobeGmm;
    use crate::gmm::tests::{comp, cov_rot, disk_mixtures, iso, pdf64};
    use crate::product::product;

    fn random_mixture<const N: usize>(seed: u64, k: usize) -> (Mixture<N>, Vec<Component>) {
        let mut rng = chi2::Uniform::new(seed);
        let cs: Vec<Component> = (0..k)
            .map(|_| {
                let r = 1.2 * rng.next_f32().sqrt();
                let phi = std::f32::consts::TAU * rng.next_f32();
                let (s1, s2, a) = (0.03 + 0.3 * rng.next_f32(), 0.03 + 0.2 * rng.next_f32(), 3.0 * rng.next_f32());
                comp(0.05 + rng.next_f32(), [r * phi.cos(), r * phi.sin()], cov_rot(s1, s2, a))
            })
            .collect();
        let m = Mixture::<N>::from_components(&cs).unwrap();
        let normalised = m.components().collect();
        (m, normalised)
    }

    #[test]
    fn sin_cos_of_a_turn_fraction() {
        for i in 0..=100_000 {
            let u = i as f32 / 100_000.0;
            let (s, c) = sin_cos_2pi(u);
            let a = 2.0 * std::f64::consts::PI * u as f64;
            assert!((s as f64 - a.sin()).abs() < 1e-6 && (c as f64 - a.cos()).abs() < 1e-6, "{u}: {s} {c}");
        }
    }

    /// e^x of one lane.
    fn exp(x: f32) -> f32 {
        F4::splat(x).exp().to_array()[0]
    }

    #[test]
    fn exp_has_a_small_relative_error() {
        let mut worst = 0f64;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -87.0 + (88.7 + 87.0) * i as f32 / n as f32;
            worst = worst.max((exp(x) as f64 / (x as f64).exp() - 1.0).abs());
        }
        for k in -125..=127 {
            for d in [-1e-4f32, -1e-7, 0.0, 1e-7, 1e-4] {
                let x = k as f32 * std::f32::consts::LN_2 + d;
                let want = (x as f64).exp();
                if x >= -87.0 && want < f32::MAX as f64 {
                    worst = worst.max((exp(x) as f64 / want - 1.0).abs());
                }
            }
        }
        assert!(worst < 4e-7, "worst relative error {worst}");
        assert_eq!(exp(-87.5), 0.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(89.0), f32::INFINITY);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp(0.0), 1.0);
        // Four different lanes at once give the lanes' own results.
        let lanes = F4::new([-3.0, 0.5, 40.0, -100.0]).exp().to_array();
        assert_eq!(lanes, [exp(-3.0), exp(0.5), exp(40.0), exp(-100.0)]);
    }

    #[test]
    fn guide_mixture_density_matches_an_independent_evaluation() {
        for k in 1..=8 {
            let (m, cs) = random_mixture::<8>(k as u64, k);
            let g = GuideMixture::<8>::from_mixture(&m).unwrap();
            assert_eq!(g.len(), k);
            let mut rng = chi2::Uniform::new(100 + k as u64);
            for _ in 0..2000 {
                let p = [rng.next_f32() * 3.0 - 1.5, rng.next_f32() * 3.0 - 1.5];
                let want = pdf64(&cs, [p[0] as f64, p[1] as f64]);
                let got = g.pdf(p) as f64;
                assert!((got - want).abs() <= 2e-5 * want + 1e-12, "k={k} at {p:?}: {got} vs {want}");
            }
        }
        // Four components in four lanes (the product's radiance factor).
        let (m, cs) = random_mixture::<4>(9, 3);
        let g = GuideMixture::<4>::from_mixture(&m).unwrap();
        let p = [0.1, -0.2];
        assert!((g.pdf(p) as f64 - pdf64(&cs, [0.1, -0.2])).abs() < 1e-5);
        // Too many components, or none.
        assert!(GuideMixture::<4>::from_mixture(&random_mixture::<8>(3, 5).0).is_none());
        assert!(GuideMixture::<4>::from_mixture(&Mixture::<8>::new()).is_none());
        assert_eq!(GuideMixture::<4>::EMPTY.pdf(p), 0.0);
        assert_eq!(g.pdf([f32::NAN, 0.0]), 0.0);
    }

    #[test]
    fn chi2_sampling_guide_mixtures() {
        for (name, m) in disk_mixtures() {
            let g = GuideMixture::<8>::from_mixture(&m).unwrap();
            let cfg = chi2::Config { res_x: 80, res_y: 40, test_count: 3, ..chi2::Config::default() };
            chi2::test_directions(&cfg, |u| g.sample_dir(u), |d| g.pdf_dir(d) as f64)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    fn lobe_and_radiance() -> (GuideMixture<4>, LobeMixture, Mixture<4>, LobeGmm) {
        let l = Mixture::<4>::from_components(&[
            comp(0.5, [-0.4, 0.2], cov_rot(0.3, 0.12, 0.4)),
            comp(0.3, [0.5, 0.5], iso(0.2)),
            comp(0.2, [0.1, -0.7], cov_rot(0.25, 0.05, -1.0)),
        ])
        .unwrap();
        let f = LobeGmm::from_components(&[
            comp(0.7, [0.2, 0.3], cov_rot(0.15, 0.08, 0.9)),
            comp(0.3, [0.0, 0.0], iso(0.35)),
        ])
        .unwrap();
        (GuideMixture::from_mixture(&l).unwrap(), LobeMixture::from_mixture(&f).unwrap(), l, f)
    }

    #[test]
    fn product_terms_agree_with_the_closed_form_product() {
        let (g, lobe, l, f) = lobe_and_radiance();
        let mut t = ProductTerms::default();
        assert!(t.compute(&g, &lobe, [1.0, 0.0]));
        let p = product(&l, &f).unwrap();
        // The mass is ∫ L·F (the closed-form product's, computed in log space).
        assert!((t.mass() as f64 / p.mass() as f64 - 1.0).abs() < 1e-5, "{} vs {}", t.mass(), p.mass());
        let mut rng = chi2::Uniform::new(4);
        for _ in 0..2000 {
            let q = [rng.next_f32() * 3.0 - 1.5, rng.next_f32() * 3.0 - 1.5];
            let want = p.mixture.pdf(q) as f64;
            let got = t.pdf(&g, &lobe, q) as f64;
            assert!((got - want).abs() <= 1e-4 * want + 1e-9, "at {q:?}: {got} vs {want}");
        }
    }

    #[test]
    fn chi2_sampling_the_product_terms() {
        let (g, lobe, _, _) = lobe_and_radiance();
        let mut t = ProductTerms::default();
        assert!(t.compute(&g, &lobe, [1.0, 0.0]));
        let cfg = chi2::Config { res_x: 60, res_y: 30, test_count: 2, ..chi2::Config::default() };
        chi2::test_directions(&cfg, |u| t.sample_dir(&g, &lobe, u), |d| t.pdf_dir(&g, &lobe, d) as f64)
            .unwrap_or_else(|e| panic!("{e}"));
        // The same lobe rotated by 70° about the normal: as terms of the unrotated lobe, and as
        // terms of the lobe rotated beforehand (the same density).
        let (s, c) = 70f32.to_radians().sin_cos();
        assert!(t.compute(&g, &lobe, [c, s]));
        chi2::test_directions(&cfg, |u| t.sample_dir(&g, &lobe, u), |d| t.pdf_dir(&g, &lobe, d) as f64)
            .unwrap_or_else(|e| panic!("rotated: {e}"));
        let mut rotated = LobeMixture::default();
        lobe.rotate_into(c, s, &mut rotated);
        let mut t2 = ProductTerms::default();
        assert!(t2.compute(&g, &rotated, [1.0, 0.0]));
        assert!((t.mass() - t2.mass()).abs() <= 1e-5 * t2.mass());
        let mut rng = chi2::Uniform::new(12);
        for _ in 0..500 {
            let q = [rng.next_f32() * 2.8 - 1.4, rng.next_f32() * 2.8 - 1.4];
            let (a, b) = (t.pdf(&g, &lobe, q), t2.pdf(&g, &rotated, q));
            assert!((a - b).abs() <= 1e-4 * b + 1e-7, "{a} vs {b}");
        }
    }

    #[test]
    fn rotation_rotates_the_density() {
        let (_, lobe, _, f) = lobe_and_radiance();
        let a = 1.1f32;
        let (s, c) = a.sin_cos();
        let mut r = LobeMixture::default();
        lobe.rotate_into(c, s, &mut r);
        let reference = f.rotated(a);
        let mut rng = chi2::Uniform::new(8);
        for _ in 0..500 {
            let q = [rng.next_f32() * 2.8 - 1.4, rng.next_f32() * 2.8 - 1.4];
            let (got, want) = (r.pdf(q), reference.pdf(q));
            assert!((got - want).abs() <= 1e-4 * want + 1e-7, "{got} vs {want}");
            // And the density at the rotated point is the unrotated one's.
            let back = [c * q[0] + s * q[1], -s * q[0] + c * q[1]];
            assert!((r.pdf(q) - lobe.pdf(back)).abs() <= 1e-4 * want + 1e-7);
        }
    }

    #[test]
    fn factors_that_do_not_overlap_have_no_product() {
        // Two narrow lobes far apart: every term underflows.
        let l = Mixture::<4>::from_components(&[comp(1.0, [-1.2, 0.0], iso(0.01))]).unwrap();
        let f = LobeGmm::from_components(&[comp(1.0, [1.2, 0.0], iso(0.01))]).unwrap();
        let mut t = ProductTerms::default();
        assert!(!t.compute(
            &GuideMixture::from_mixture(&l).unwrap(),
            &LobeMixture::from_mixture(&f).unwrap(),
            [1.0, 0.0]
        ));
    }
}
