//! The closed-form product of two Gaussian mixtures (Herholz et al. 2016's product sampling).
//!
//! For components N(x|a, A) of L and N(x|b, B) of F (standard identity, exact):
//!
//! ```text
//! N(x|a,A)·N(x|b,B) = z·N(x|c,C)
//! Λc = Λa + Λb          ηc = Λa a + Λb b          c = Λc⁻¹ ηc          (precision form)
//! ln z = ln N(a | b, A + B) = −ln 2π − ½ ln det(A+B) − ½ (a−b)ᵀ(A+B)⁻¹(a−b)
//! L·F = Σ_ij λ_i φ_j z_ij N(x|c_ij, C_ij),    ∫ L·F dx = Σ_ij λ_i φ_j z_ij
//! ```
//!
//! The weights λ_i φ_j z_ij are formed in log space and normalised by their log-sum-exp, so two
//! narrow, distant lobes (z far below the smallest f32) still give a valid product and a finite
//! log mass. The mass is over the whole plane (the factors are untruncated, as everywhere in this
//! crate); the product mixture is sampled and evaluated like any other mixture, with samples
//! outside the chart's domain failing.

use crate::gmm::{spd_inverse, Mixture, LN_2PI};

/// Capacity of a product mixture: the product of two 8-component factors.
pub const PRODUCT_CAPACITY: usize = 64;

/// A product mixture of up to [`PRODUCT_CAPACITY`] components.
pub type ProductGmm = Mixture<PRODUCT_CAPACITY>;

/// The normalised product of two mixtures and its mass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Product {
    /// The normalised product density L·F / ∫L·F.
    pub mixture: ProductGmm,
    /// ln ∫ L·F over the plane.
    pub log_mass: f32,
}

impl Product {
    /// ∫ L·F over the plane (may underflow to 0 where `log_mass` stays finite).
    #[inline]
    pub fn mass(&self) -> f32 {
        self.log_mass.exp()
    }
}

/// The product of `a` and `b` into a [`ProductGmm`]. `None` if either is empty, the product has
/// more than [`PRODUCT_CAPACITY`] components, or no pair gives a valid component.
pub fn product<const A: usize, const B: usize>(a: &Mixture<A>, b: &Mixture<B>) -> Option<Product> {
    let mut mixture = ProductGmm::new();
    let log_mass = product_into(a, b, &mut mixture)?;
    Some(Product { mixture, log_mass })
}

/// The product of `a` and `b` written into `out` (which is cleared first), returning
/// ln ∫ a·b. `None` (and `out` empty) if either factor is empty, `a.len()·b.len()` exceeds `C`,
/// or no pair gives a valid component. Pairs whose product is numerically invalid are dropped.
pub fn product_into<const A: usize, const B: usize, const C: usize>(
    a: &Mixture<A>,
    b: &Mixture<B>,
    out: &mut Mixture<C>,
) -> Option<f32> {
    out.clear();
    let (ka, kb) = (a.len(), b.len());
    if ka == 0 || kb == 0 || ka * kb > C {
        return None;
    }
    // Per factor component, once: covariance (for (A+B)⁻¹), ln weight, mean in information form.
    let mut cov_a = [[0f32; 3]; A];
    let mut cov_b = [[0f32; 3]; B];
    for i in 0..ka {
        cov_a[i] = spd_inverse(a.precision(i))?.0;
    }
    for j in 0..kb {
        cov_b[j] = spd_inverse(b.precision(j))?.0;
    }
    // Log weights first (into the weight lanes), normalised afterwards.
    let mut max = f32::NEG_INFINITY;
    for i in 0..ka {
        let (pa, ma) = (a.precision(i), a.mean(i));
        let la = a.weight(i).ln() + a.log_norm(i);
        let ea = [pa[0] * ma[0] + pa[1] * ma[1], pa[1] * ma[0] + pa[2] * ma[1]];
        for j in 0..kb {
            let (pb, mb) = (b.precision(j), b.mean(j));
            // Precision form of the product component.
            let pc = [pa[0] + pb[0], pa[1] + pb[1], pa[2] + pb[2]];
            let det_c = pc[0] * pc[2] - pc[1] * pc[1];
            let eb = [pb[0] * mb[0] + pb[1] * mb[1], pb[1] * mb[0] + pb[2] * mb[1]];
            let eta = [ea[0] + eb[0], ea[1] + eb[1]];
            let mc = [(pc[2] * eta[0] - pc[1] * eta[1]) / det_c, (pc[0] * eta[1] - pc[1] * eta[0]) / det_c];
            let log_norm_c = 0.5 * det_c.ln() - LN_2PI;
            // ln z = ln N(a | b, A + B). Its quadratic form uses (A + B)⁻¹ directly (no
            // cancellation between large precisions); its normaliser follows from the stored
            // ones, since det(A + B) = det A · det(Λa + Λb) · det B:
            // −ln 2π − ½ ln det(A + B) = ln_norm_a + ln_norm_b − ln_norm_c (one logarithm per pair).
            let s = [cov_a[i][0] + cov_b[j][0], cov_a[i][1] + cov_b[j][1], cov_a[i][2] + cov_b[j][2]];
            let det_s = s[0] * s[2] - s[1] * s[1];
            let (dx, dy) = (ma[0] - mb[0], ma[1] - mb[1]);
            let q = (s[2] * dx * dx - 2.0 * s[1] * dx * dy + s[0] * dy * dy) / det_s;
            let log_w = la + b.weight(j).ln() + b.log_norm(j) - log_norm_c - 0.5 * q;
            let ok = det_s > 0.0
                && det_c > 0.0
                && log_w.is_finite()
                && log_norm_c.is_finite()
                && mc[0].is_finite()
                && mc[1].is_finite();
            if ok {
                out.push_raw(log_w, mc, pc, log_norm_c);
                max = max.max(log_w);
            }
        }
    }
    if out.is_empty() || !max.is_finite() {
        out.clear();
        return None;
    }
    let mut sum = 0.0;
    for i in 0..out.len() {
        let w = (out.weight(i) - max).exp();
        out.set_weight(i, w);
        sum += w;
    }
    out.normalize();
    Some(max + sum.ln())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chart::{Chart, LambertDisk};
    use crate::gmm::tests::{comp, cov_rot, iso};
    use crate::gmm::{Component, Gmm};

    /// A radiance-like factor (broad and medium lobes) and a BSDF-like factor (a glossy lobe
    /// plus a diffuse-ish one), in the Lambert disk.
    fn factors() -> (Gmm, Gmm) {
        let l = Gmm::from_components(&[
            comp(0.5, [-0.4, 0.2], iso(0.25)),
            comp(0.3, [0.5, 0.5], cov_rot(0.12, 0.05, 0.4)),
            comp(0.2, [0.1, -0.8], iso(0.08)),
        ])
        .unwrap();
        let f =
            Gmm::from_components(&[comp(0.7, [0.3, 0.35], cov_rot(0.15, 0.07, -0.3)), comp(0.3, [0.0, 0.0], iso(0.6))])
                .unwrap();
        (l, f)
    }

    #[test]
    fn product_density_is_the_normalised_pointwise_product() {
        let (l, f) = factors();
        let p = product(&l, &f).unwrap();
        assert_eq!(p.mixture.len(), 6);
        // Midpoint rule over [−5, 5]² (the factors are negligible beyond): spectrally accurate
        // for these smooth integrands at h = 0.004 (narrowest product σ ≈ 0.045).
        let (lo, h, n) = (-5.0f64, 0.004f64, 2500usize);
        let mut mass = 0.0;
        for i in 0..n {
            let x = lo + (i as f64 + 0.5) * h;
            for j in 0..n {
                let y = lo + (j as f64 + 0.5) * h;
                let q = [x as f32, y as f32];
                mass += l.pdf(q) as f64 * f.pdf(q) as f64;
            }
        }
        mass *= h * h;
        assert!((p.mass() as f64 / mass - 1.0).abs() < 1e-4, "mass {} vs {mass}", p.mass());
        let mut rng = chi2::Uniform::new(2);
        for _ in 0..5000 {
            let q = [rng.next_f32() * 3.0 - 1.5, rng.next_f32() * 3.0 - 1.5];
            let want = l.pdf(q) as f64 * f.pdf(q) as f64 / mass;
            let got = p.mixture.pdf(q) as f64;
            assert!((got - want).abs() <= 2e-4 * want + 1e-9, "at {q:?}: {got} vs {want}");
        }
        let w: f32 = (0..p.mixture.len()).map(|i| p.mixture.weight(i)).sum();
        assert!((w - 1.0).abs() < 1e-6);
    }

    #[test]
    fn narrow_distant_lobes_do_not_underflow() {
        // z = N(a | b, A + B) ≈ exp(−8200): zero in f32 and f64, finite in log space.
        let (sa, sb) = (0.004f64, 0.003f64);
        let (a, b) = ([0.2f64, 0.2], [0.7f64, 0.6]);
        let l = Gmm::from_components(&[comp(1.0, [a[0] as f32, a[1] as f32], iso(sa as f32))]).unwrap();
        let f = Gmm::from_components(&[comp(1.0, [b[0] as f32, b[1] as f32], iso(sb as f32))]).unwrap();
        let p = product(&l, &f).unwrap();
        let s = sa * sa + sb * sb;
        let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
        let want = -(2.0 * std::f64::consts::PI * s).ln() - 0.5 * d2 / s;
        assert!(want < -8000.0);
        assert!((p.log_mass as f64 - want).abs() < 1e-4 * want.abs(), "{} vs {want}", p.log_mass);
        assert_eq!(p.mass(), 0.0);
        // Product of isotropic Gaussians: precision-weighted mean, variance σa²σb²/(σa²+σb²).
        let (wa, wb) = (1.0 / (sa * sa), 1.0 / (sb * sb));
        let c = p.mixture.component(0);
        for k in 0..2 {
            let m = (wa * a[k] + wb * b[k]) / (wa + wb);
            assert!((c.mean[k] as f64 - m).abs() < 1e-5, "{:?}", c.mean);
        }
        let v = sa * sa * sb * sb / s;
        assert!((c.cov[0] as f64 / v - 1.0).abs() < 1e-3 && (c.cov[2] as f64 / v - 1.0).abs() < 1e-3);
        assert!(c.cov[1].abs() < 1e-9);
        assert!(p.mixture.pdf(c.mean).is_finite() && p.mixture.pdf(c.mean) > 0.0);
        // Mixed: the underflowing pair gets weight 0 next to a well-overlapping pair, no NaN.
        let l2 = Gmm::from_components(&[comp(0.5, [0.2, 0.2], iso(0.004)), comp(0.5, [0.6, 0.6], iso(0.2))]).unwrap();
        let p2 = product(&l2, &f).unwrap();
        assert_eq!(p2.mixture.len(), 2);
        assert!(p2.mixture.weight(0) < 1e-30 && (p2.mixture.weight(1) - 1.0).abs() < 1e-6);
        assert!(p2.log_mass.is_finite());
    }

    #[test]
    fn capacity_and_empty_factors() {
        let one = [comp(1.0, [0.0, 0.0], iso(0.3))];
        let g16 = Gmm::from_components(&[one[0]; 16]).unwrap();
        let g4 = Gmm::from_components(&[one[0]; 4]).unwrap();
        let g5 = Gmm::from_components(&[one[0]; 5]).unwrap();
        assert!(product(&g16, &g4).is_some()); // 64 components
        assert!(product(&g16, &g5).is_none()); // 80 > 64
        assert!(product(&Gmm::new(), &g4).is_none());
        // Two reduced 4-component factors fit a 16-component mixture.
        let mut out = Gmm::new();
        let lm = product_into(&g4, &g4, &mut out).unwrap();
        assert_eq!(out.len(), 16);
        // Identical factors N(0, 0.09 I)²: ∫ = N(0 | 0, 0.18 I) = 1/(2π·0.18).
        let want = -(2.0 * std::f32::consts::PI * 0.18).ln();
        assert!((lm - want).abs() < 1e-5);
        assert!(product_into(&g5, &g4, &mut out).is_none());
        assert!(out.is_empty());
    }

    #[test]
    fn chi2_sampling_the_product() {
        let (l, f) = factors();
        let p = product(&l, &f).unwrap().mixture;
        let chart = LambertDisk;
        let s = LambertDisk::RADIUS as f64;
        let cfg = chi2::Config { res_x: 50, res_y: 50, test_count: 2, ..chi2::Config::default() };
        chi2::test_planar(
            &cfg,
            (-s, s),
            (-s, s),
            |u| p.sample_in(&chart, u),
            |q| p.pdf_in(&chart, [q[0] as f32, q[1] as f32]) as f64,
        )
        .unwrap_or_else(|e| panic!("planar: {e}"));
        let cfg = chi2::Config { res_x: 80, res_y: 40, test_count: 2, ..chi2::Config::default() };
        let r = chi2::test_directions(&cfg, |u| p.sample_dir(&chart, u), |d| p.pdf_dir(&chart, d) as f64)
            .unwrap_or_else(|e| panic!("directions: {e}"));
        assert!(r.valid_fraction > 0.9);
        assert!(chart.contains(p.mean(0)));
    }

    #[test]
    fn product_commutes_with_rotation_in_the_lambert_disk() {
        // Rotating both factors about the normal rotates the product and keeps its mass.
        let (l, f) = factors();
        let p = product(&l, &f).unwrap();
        let pr = product(&l.rotated(0.7), &f.rotated(0.7)).unwrap();
        assert!((p.log_mass - pr.log_mass).abs() < 1e-5);
        let want: Vec<Component> = p.mixture.rotated(0.7).components().collect();
        for (a, b) in want.iter().zip(pr.mixture.components()) {
            assert!((a.weight - b.weight).abs() < 1e-5);
            for k in 0..2 {
                assert!((a.mean[k] - b.mean[k]).abs() < 1e-5);
            }
            for k in 0..3 {
                assert!((a.cov[k] - b.cov[k]).abs() < 1e-5);
            }
        }
    }
}
