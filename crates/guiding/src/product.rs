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

use crate::gmm::{fast_exp, fast_ln, spd_inverse, Mixture, LN_2PI};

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
/// or no pair gives a valid component. Pairs whose product is numerically invalid are dropped;
/// pairs whose weight is below e⁻⁶⁹ ≈ 1e−30 of the largest get weight exactly 0.
///
/// Per factor component the covariance, the information vector Λμ and ln λ + ln normaliser are
/// computed once; the pairs are then formed four lanes at a time (a row of the first factor
/// against blocks of four components of the second), with one `fast_ln` per pair for the
/// product's log normaliser and one `fast_exp` per pair for its weight. Factors of more than
/// 16 components take a plain per-pair path.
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
    let n = ka * kb;
    if ka > LANES || kb > LANES || !C.is_multiple_of(4) {
        return product_into_reference(a, b, out);
    }
    let (mut fa, mut fb) = (Factor::EMPTY, Factor::EMPTY);
    fa.fill(a)?;
    fb.fill(b)?;
    // Pass 1: pair (i, j) → lane i·kb + j. Log weights without −ln_norm_c and det Λc go to
    // scratch lanes; means and precisions straight to the output. A row is computed over kb
    // rounded up to four lanes (the loop the compiler vectorises); the extra lanes spill into
    // the next row, which overwrites them, and past the last row they are reset below.
    let mut log_w = [0f32; C];
    let mut det_c = [1f32; C];
    let kb4 = (kb.div_ceil(4) * 4).min(LANES);
    for i in 0..ka {
        let row = i * kb;
        let len = ((row + kb4).min(C) - row).min(LANES);
        let (pxx, pxy, pyy) = (fa.pxx[i], fa.pxy[i], fa.pyy[i]);
        let (eta_x, eta_y) = (fa.eta_x[i], fa.eta_y[i]);
        let (cxx, cxy, cyy) = (fa.cxx[i], fa.cxy[i], fa.cyy[i]);
        let (mx, my, la) = (fa.mx[i], fa.my[i], fa.log_weight_norm[i]);
        let (o_mx, o_my) = (&mut out.mean_x[row..row + len], &mut out.mean_y[row..row + len]);
        let o_xx = &mut out.prec_xx[row..row + len];
        let o_xy = &mut out.prec_xy[row..row + len];
        let o_yy = &mut out.prec_yy[row..row + len];
        let (o_dc, o_lw) = (&mut det_c[row..row + len], &mut log_w[row..row + len]);
        for j in 0..len {
            // Precision form of the product component: Λc = Λa + Λb, ηc = ηa + ηb, c = Λc⁻¹ηc.
            let (qxx, qxy, qyy) = (pxx + fb.pxx[j], pxy + fb.pxy[j], pyy + fb.pyy[j]);
            let dc = qxx * qyy - qxy * qxy;
            let (tx, ty) = (eta_x + fb.eta_x[j], eta_y + fb.eta_y[j]);
            let inv_dc = 1.0 / dc;
            o_mx[j] = (qyy * tx - qxy * ty) * inv_dc;
            o_my[j] = (qxx * ty - qxy * tx) * inv_dc;
            o_xx[j] = qxx;
            o_xy[j] = qxy;
            o_yy[j] = qyy;
            o_dc[j] = dc;
            // ln z = ln N(a | b, A + B): the quadratic form uses (A + B)⁻¹ directly (no
            // cancellation between large precisions); the normaliser follows from the stored
            // ones, since det(A + B) = det A · det(Λa + Λb) · det B:
            // −ln 2π − ½ ln det(A + B) = ln_norm_a + ln_norm_b − ln_norm_c.
            let (sxx, sxy, syy) = (cxx + fb.cxx[j], cxy + fb.cxy[j], cyy + fb.cyy[j]);
            let ds = sxx * syy - sxy * sxy;
            // A non-positive det(A + B) gives q = ±∞ or NaN: the pair is dropped below. (A cheap
            // select, not a branch around the division, keeps the loop vectorised.)
            let ds = if ds > 0.0 { ds } else { 0.0 };
            let (dx, dy) = (mx - fb.mx[j], my - fb.my[j]);
            let q = (syy * dx * dx - 2.0 * sxy * dx * dy + sxx * dy * dy) / ds;
            o_lw[j] = la + fb.log_weight_norm[j] - 0.5 * q;
        }
    }
    // Lanes past n written by the last row go back to zero (and benign scratch values).
    for k in n..(n + 3).min(C) {
        out.mean_x[k] = 0.0;
        out.mean_y[k] = 0.0;
        out.prec_xx[k] = 0.0;
        out.prec_xy[k] = 0.0;
        out.prec_yy[k] = 0.0;
        det_c[k] = 1.0;
        log_w[k] = 0.0;
    }
    // Pass 2: log normalisers and complete log weights over n rounded up to four lanes.
    let n4 = (n.div_ceil(4) * 4).min(C); // a multiple of 4 since C is
    for k in 0..n4 {
        let ln_c = 0.5 * fast_ln(det_c[k]) - LN_2PI;
        out.log_norm[k] = ln_c;
        log_w[k] -= ln_c;
    }
    // Maximum and validity, four accumulators: 0·p is 0 for a finite p and NaN otherwise,
    // so `bad` stays 0 exactly when every valid lane's values are finite.
    let mut maxv = [f32::NEG_INFINITY; 4];
    let mut bad = [0f32; 4];
    for g in 0..n4 / 4 {
        for l in 0..4 {
            let k = g * 4 + l;
            let lw = log_w[k];
            let probe = lw + out.log_norm[k] + out.mean_x[k] + out.mean_y[k];
            let inside = k < n;
            bad[l] += if inside { probe * 0.0 } else { 0.0 };
            maxv[l] = if inside && lw > maxv[l] { lw } else { maxv[l] };
        }
    }
    for k in n..n4 {
        out.log_norm[k] = 0.0;
    }
    let max = maxv[0].max(maxv[1]).max(maxv[2].max(maxv[3]));
    out.len = n;
    if bad.iter().any(|&b| b != 0.0) {
        // Rare (numerically degenerate pairs): compact the valid lanes, zero the rest.
        let mut m = 0;
        let mut max_ok = f32::NEG_INFINITY;
        for k in 0..n {
            let ok = log_w[k].is_finite()
                && out.log_norm[k].is_finite()
                && out.mean_x[k].is_finite()
                && out.mean_y[k].is_finite();
            if ok {
                log_w[m] = log_w[k];
                max_ok = max_ok.max(log_w[k]);
                out.mean_x[m] = out.mean_x[k];
                out.mean_y[m] = out.mean_y[k];
                out.prec_xx[m] = out.prec_xx[k];
                out.prec_xy[m] = out.prec_xy[k];
                out.prec_yy[m] = out.prec_yy[k];
                out.log_norm[m] = out.log_norm[k];
                m += 1;
            }
        }
        for k in m..n {
            out.mean_x[k] = 0.0;
            out.mean_y[k] = 0.0;
            out.prec_xx[k] = 0.0;
            out.prec_xy[k] = 0.0;
            out.prec_yy[k] = 0.0;
            out.log_norm[k] = 0.0;
        }
        out.len = m;
        return finish(out, &mut log_w, max_ok);
    }
    finish(out, &mut log_w, max)
}

/// Pass 3 of [`product_into`]: weights from the log weights in `log_w` (lanes `0..out.len`) and
/// their maximum `max`; returns ln of the unnormalised mass, or `None` (and `out` cleared).
///
/// Weights below e⁻⁶⁹ ≈ 1e−30 of the largest are set to exactly zero (log weight −∞) in both the
/// weights that sampling uses and the log weights that the pdf uses, so the two describe the
/// same mixture and no subnormal number is ever formed.
#[inline(always)]
fn finish<const C: usize>(out: &mut Mixture<C>, log_w: &mut [f32; C], max: f32) -> Option<f32> {
    const NEGLIGIBLE: f32 = -69.0;
    let n = out.len;
    if n == 0 || !max.is_finite() {
        out.clear();
        return None;
    }
    let n4 = (n.div_ceil(4) * 4).min(C);
    for k in 0..n4 {
        let rel = log_w[k] - max;
        let keep = k < n && rel >= NEGLIGIBLE;
        let rel = if keep { rel } else { f32::NEG_INFINITY };
        out.weight[k] = fast_exp(rel);
        log_w[k] = rel;
    }
    let mut sumv = [0f32; 4];
    for g in 0..n4 / 4 {
        for l in 0..4 {
            sumv[l] += out.weight[g * 4 + l];
        }
    }
    for k in n4 / 4 * 4..n {
        sumv[0] += out.weight[k];
    }
    // sum ≥ 1 (the largest lane contributes e⁰ = 1).
    let sum = (sumv[0] + sumv[1]) + (sumv[2] + sumv[3]);
    let inv = 1.0 / sum;
    let ln_sum = fast_ln(sum);
    for k in 0..n4 {
        out.weight[k] *= inv;
        out.log_weight[k] = log_w[k] - ln_sum;
    }
    Some(max + ln_sum)
}

/// Removes from `m` the components whose weight is below `min_weight` times the largest weight
/// and renormalises the rest; returns the removed fraction of the weight (0 if nothing was
/// removed; the largest component always stays).
///
/// The pruned mixture is a mixture like any other: [`Mixture::sample`] draws from it and
/// [`Mixture::pdf`] is its exact density, so sampling a pruned product and reporting its pdf
/// stays consistent (unbiased). It differs from the unpruned product by at most the removed
/// fraction in total variation, and it is cheaper to evaluate: a product of two 8-component
/// factors has 64 components, most of them negligible where the factors' lobes do not overlap.
/// The mass ∫ a·b returned by [`product_into`] is that of the unpruned product.
pub fn prune<const N: usize>(m: &mut Mixture<N>, min_weight: f32) -> f32 {
    let n = m.len();
    if n == 0 || !(min_weight > 0.0) {
        return 0.0;
    }
    let wmax = m.weight[..n].iter().fold(0f32, |a, &b| a.max(b));
    let cut = wmax * min_weight;
    let mut kept = 0;
    let mut removed = 0f32;
    for k in 0..n {
        if m.weight[k] >= cut {
            if kept != k {
                m.weight[kept] = m.weight[k];
                m.log_weight[kept] = m.log_weight[k];
                m.mean_x[kept] = m.mean_x[k];
                m.mean_y[kept] = m.mean_y[k];
                m.prec_xx[kept] = m.prec_xx[k];
                m.prec_xy[kept] = m.prec_xy[k];
                m.prec_yy[kept] = m.prec_yy[k];
                m.log_norm[kept] = m.log_norm[k];
            }
            kept += 1;
        } else {
            removed += m.weight[k];
        }
    }
    if kept == n {
        return 0.0;
    }
    // Zero the freed lanes (the lane-parallel pdf relies on it), then renormalise.
    for k in kept..n {
        m.weight[k] = 0.0;
        m.log_weight[k] = f32::NEG_INFINITY;
        m.mean_x[k] = 0.0;
        m.mean_y[k] = 0.0;
        m.prec_xx[k] = 0.0;
        m.prec_xy[k] = 0.0;
        m.prec_yy[k] = 0.0;
        m.log_norm[k] = 0.0;
    }
    m.len = kept;
    // Renormalise: one logarithm for all the log weights.
    let total: f32 = m.weight[..kept].iter().sum();
    let (inv, ln_total) = (1.0 / total, fast_ln(total));
    for k in 0..kept {
        m.weight[k] *= inv;
        m.log_weight[k] -= ln_total;
    }
    removed
}

/// Lanes of a [`Factor`]: factors of up to this many components take the blocked path.
const LANES: usize = 16;

/// The straightforward per-pair product (library `ln`/`exp`, one pair at a time): the path for
/// factors too large for the blocked one, and the reference the tests compare it with.
fn product_into_reference<const A: usize, const B: usize, const C: usize>(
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

/// Per-component quantities of a factor, structure of arrays of [`LANES`] lanes. Lanes past the
/// factor's length are benign (identity precision and covariance, log weight −∞), so blocks of
/// four lanes never divide by zero.
struct Factor {
    /// Precision Λ = Σ⁻¹ `[xx, xy, yy]`.
    pxx: [f32; LANES],
    pxy: [f32; LANES],
    pyy: [f32; LANES],
    /// η = Λμ, the precision-weighted mean (the information vector of the module docs' ηc =
    /// Λa a + Λb b): products add these.
    eta_x: [f32; LANES],
    eta_y: [f32; LANES],
    /// Covariance Σ `[xx, xy, yy]`.
    cxx: [f32; LANES],
    cxy: [f32; LANES],
    cyy: [f32; LANES],
    /// Mean μ.
    mx: [f32; LANES],
    my: [f32; LANES],
    /// ln λ + ln normaliser: the log weight plus the log normaliser ln(1/(2π√det Σ)).
    log_weight_norm: [f32; LANES],
}

impl Factor {
    /// No component: every lane benign.
    const EMPTY: Factor = Factor {
        pxx: [1.0; LANES],
        pxy: [0.0; LANES],
        pyy: [1.0; LANES],
        eta_x: [0.0; LANES],
        eta_y: [0.0; LANES],
        cxx: [1.0; LANES],
        cxy: [0.0; LANES],
        cyy: [1.0; LANES],
        mx: [0.0; LANES],
        my: [0.0; LANES],
        log_weight_norm: [f32::NEG_INFINITY; LANES],
    };

    /// Writes the components of `m` (at most [`LANES`]) into the first lanes of an
    /// [`Factor::EMPTY`]; `None` if a precision cannot be inverted.
    #[inline]
    fn fill<const N: usize>(&mut self, m: &Mixture<N>) -> Option<()> {
        let f = self;
        for i in 0..m.len().min(LANES) {
            let (pxx, pxy, pyy) = (m.prec_xx[i], m.prec_xy[i], m.prec_yy[i]);
            let (c, _) = spd_inverse([pxx, pxy, pyy])?;
            let (mx, my) = (m.mean_x[i], m.mean_y[i]);
            f.pxx[i] = pxx;
            f.pxy[i] = pxy;
            f.pyy[i] = pyy;
            f.cxx[i] = c[0];
            f.cxy[i] = c[1];
            f.cyy[i] = c[2];
            f.mx[i] = mx;
            f.my[i] = my;
            f.eta_x[i] = pxx * mx + pxy * my;
            f.eta_y[i] = pxy * mx + pyy * my;
            // ln 0 = −∞ for a zero weight: its pairs are dropped as invalid.
            f.log_weight_norm[i] = m.log_weight[i] + m.log_norm[i];
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chart::{Chart, LambertDisk};
    use crate::gmm::tests::{comp, cov_rot, iso, pdf64};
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

    /// A mixture of `k` random anisotropic components over the Lambert disk.
    fn random_mixture(k: usize, seed: u64) -> Gmm {
        let mut rng = chi2::Uniform::new(seed);
        let cs: Vec<Component> = (0..k)
            .map(|_| {
                let r = 1.2 * rng.next_f32().sqrt();
                let phi = std::f32::consts::TAU * rng.next_f32();
                let (s1, s2, a) = (0.02 + 0.3 * rng.next_f32(), 0.02 + 0.2 * rng.next_f32(), 3.0 * rng.next_f32());
                comp(0.05 + rng.next_f32(), [r * phi.cos(), r * phi.sin()], cov_rot(s1, s2, a))
            })
            .collect();
        Gmm::from_components(&cs).unwrap()
    }

    /// Unused lanes must stay zero (log weight −∞) for the lane-parallel pdf.
    fn assert_clean_tail<const C: usize>(m: &Mixture<C>) {
        for k in m.len()..C {
            assert_eq!(
                (m.weight[k], m.mean_x[k], m.mean_y[k], m.prec_xx[k], m.prec_xy[k], m.prec_yy[k], m.log_norm[k]),
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                "lane {k}"
            );
            assert_eq!(m.log_weight[k], f32::NEG_INFINITY, "lane {k}");
        }
    }

    #[test]
    fn blocked_product_matches_the_reference_product() {
        // All shapes up to 8×8, including rows that are not a multiple of four lanes, into the
        // 64-lane product and into a 16-lane mixture where the last row's spill reaches the end.
        for ka in 1..=8 {
            for kb in 1..=8 {
                let a = random_mixture(ka, 10 * ka as u64 + kb as u64);
                let b = random_mixture(kb, 1000 + 10 * ka as u64 + kb as u64);
                let mut fast = ProductGmm::new();
                let mut slow = ProductGmm::new();
                // Dirty the outputs first: product_into must clear them.
                product_into(&random_mixture(8, 5), &random_mixture(8, 6), &mut fast);
                let lf = product_into(&a, &b, &mut fast).unwrap();
                let ls = product_into_reference(&a, &b, &mut slow).unwrap();
                assert_eq!(fast.len(), slow.len());
                assert!((lf - ls).abs() < 2e-5 * (1.0 + ls.abs()), "{ka}×{kb}: {lf} vs {ls}");
                for k in 0..fast.len() {
                    let (f, s) = (fast.component(k), slow.component(k));
                    assert!((f.weight - s.weight).abs() <= 2e-5 * s.weight + 1e-30, "{ka}×{kb} #{k}");
                    assert!((fast.log_weight[k] - s.weight.ln()).abs() < 2e-5 || s.weight < 1e-30);
                    assert_eq!(fast.precision(k), slow.precision(k));
                    // The same formula, with a reciprocal instead of two divisions.
                    for d in 0..2 {
                        let (mf, ms) = (fast.mean(k)[d], slow.mean(k)[d]);
                        assert!((mf - ms).abs() <= 1e-6 * (1.0 + ms.abs()), "{ka}×{kb} #{k}: {mf} vs {ms}");
                    }
                    assert!((fast.log_norm(k) - slow.log_norm(k)).abs() < 1e-5 * (1.0 + slow.log_norm(k).abs()));
                }
                assert_clean_tail(&fast);
                if ka * kb <= 16 {
                    let mut small = Mixture::<16>::new();
                    product_into(&random_mixture(4, 7), &random_mixture(4, 8), &mut small);
                    let l16 = product_into(&a, &b, &mut small).unwrap();
                    assert_eq!(l16, lf);
                    assert_eq!(small.len(), fast.len());
                    assert_clean_tail(&small);
                }
            }
        }
    }

    #[test]
    fn pruning_keeps_a_consistent_mixture() {
        // Factors whose lobes overlap only in part: many of the 64 pairs are negligible.
        let (a, b) = (random_mixture(8, 31), random_mixture(8, 32));
        let full = product(&a, &b).unwrap().mixture;
        let mut pruned = full;
        let removed = prune(&mut pruned, 1e-3);
        assert!(pruned.len() < full.len() && removed > 0.0 && removed < 0.05, "{} {removed}", pruned.len());
        assert_clean_tail(&pruned);
        let w: f32 = (0..pruned.len()).map(|i| pruned.weight(i)).sum();
        assert!((w - 1.0).abs() < 1e-6);
        // The pdf is the kept components' sum, renormalised by the kept mass.
        let kept: Vec<Component> = full.components().filter(|c| c.weight >= 1e-3 * max_weight(&full)).collect();
        assert_eq!(kept.len(), pruned.len());
        let mass: f64 = kept.iter().map(|c| c.weight as f64).sum();
        assert!((mass - (1.0 - removed as f64)).abs() < 1e-5);
        let mut rng = chi2::Uniform::new(3);
        for _ in 0..2000 {
            let p = [rng.next_f32() * 2.8 - 1.4, rng.next_f32() * 2.8 - 1.4];
            let want = pdf64(&kept, [p[0] as f64, p[1] as f64]) / mass;
            let got = pruned.pdf(p) as f64;
            assert!((got - want).abs() <= 1e-4 * want + 1e-9, "{got} vs {want}");
        }
        // Sampling follows the pruned pdf.
        let chart = LambertDisk;
        let cfg = chi2::Config { res_x: 80, res_y: 40, test_count: 1, ..chi2::Config::default() };
        chi2::test_directions(&cfg, |u| pruned.sample_dir(&chart, u), |d| pruned.pdf_dir(&chart, d) as f64)
            .unwrap_or_else(|e| panic!("{e}"));
        // Nothing to prune, or no threshold: unchanged.
        let mut same = full;
        assert_eq!(prune(&mut same, 0.0), 0.0);
        assert_eq!(same, full);
        // A tiny threshold drops only the components of weight exactly zero (the product
        // flushes those below e⁻⁶⁹ of the largest), which changes nothing in the density.
        assert_eq!(prune(&mut same, 1e-30), 0.0);
        assert_eq!(same.len(), full.components().filter(|c| c.weight > 0.0).count());
        for _ in 0..200 {
            let p = [rng.next_f32() * 2.8 - 1.4, rng.next_f32() * 2.8 - 1.4];
            assert!((same.pdf(p) - full.pdf(p)).abs() <= 1e-5 * full.pdf(p) + 1e-30);
        }
    }

    fn max_weight<const N: usize>(m: &Mixture<N>) -> f32 {
        (0..m.len()).map(|i| m.weight(i)).fold(0.0, f32::max)
    }

    #[test]
    fn capacity_and_empty_factors() {
        let one = [comp(1.0, [0.0, 0.0], iso(0.3))];
        let g16 = Mixture::<16>::from_components(&[one[0]; 16]).unwrap();
        let g4 = Gmm::from_components(&[one[0]; 4]).unwrap();
        let g5 = Gmm::from_components(&[one[0]; 5]).unwrap();
        assert!(product(&g16, &g4).is_some()); // 64 components
        assert!(product(&g16, &g5).is_none()); // 80 > 64
        assert!(product(&Gmm::new(), &g4).is_none());
        // Two reduced 4-component factors fit a 16-component mixture.
        let mut out = Mixture::<16>::new();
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
