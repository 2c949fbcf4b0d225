//! Fitting one bin of a [`BsdfTable`](super::BsdfTable) (steps 1–4 of the module docs).
//!
//! **Why a second EM.** The crate's main EM ([`crate::em`]) is Vorba's *stepwise* (on-line) EM
//! with MAP priors, in f32 SIMD lanes: it follows a stream of particles that keeps arriving,
//! and its priors (Vorba's a, b, v) pull every component towards a broad default, which is
//! right for sparse, noisy training data. A bin's fit is the opposite case: a fixed data set of
//! thousands of exact BSDF samples, fitted once, where the maximum-likelihood answer is wanted
//! (the KL test of step 2 and the candidate scoring of step 4 assume it), from a k-means++
//! seeding rather than Vorba's random means, with components that lose their data dropped
//! instead of decaying to the prior, and M-steps in f64 (the narrow lobes of smooth materials
//! have covariances of 1e−6 sr and below). Batch ML EM with these rules is what is written
//! here; running the stepwise MAP EM instead would fit other, worse-matched mixtures (and
//! change every table, hence every `product` image).

use super::{BinFit, LobeGmm, TableConfig};
use crate::chart::{Chart, Dir, LambertDisk, Point};
use crate::gmm::{fast_exp, fast_ln, Component, LN_2PI};
use crate::reduce::reduce;
use splitmix::SplitMix64;

/// Covariance regularisation of the EM (chart units², i.e. steradians): a standard deviation of
/// 1e−4 rad, far below any lobe a renderer distinguishes.
const COV_EPSILON: f64 = 1e-8;

/// Components whose share of the data falls below this are dropped by the EM.
const MIN_COMPONENT_WEIGHT: f64 = 1e-5;

/// Valid samples per component below which a bin fits fewer components.
const SAMPLES_PER_COMPONENT: usize = 64;

/// Weighted points of the chart plane, with the lobe's value f·cos at each (validation only).
struct Data {
    x: Vec<Point>,
    w: Vec<f32>,
    f: Vec<f32>,
    /// BSDF samples drawn, including failed ones and those below the tangent plane.
    attempts: usize,
    /// Σ w over the valid samples (f64).
    weight_sum: f64,
}

fn draw(
    n: usize,
    rng: &mut SplitMix64,
    sample: &impl Fn([f32; 3]) -> Option<(Dir, f32)>,
    eval: Option<&dyn Fn(Dir) -> f32>,
) -> Data {
    let mut d =
        Data { x: Vec::with_capacity(n), w: Vec::with_capacity(n), f: Vec::new(), attempts: n, weight_sum: 0.0 };
    for _ in 0..n {
        let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
        let Some((wo, w)) = sample(u) else { continue };
        if !(w > 0.0) || !w.is_finite() || !(wo[2] > 0.0) {
            continue;
        }
        let Some(p) = LambertDisk.to_chart(wo) else { continue };
        if let Some(e) = eval {
            let f = e(wo);
            if !(f > 0.0) || !f.is_finite() {
                // A sampled direction where the lobe is zero: inconsistent closures; skip it.
                continue;
            }
            d.f.push(f);
        }
        d.x.push(p);
        d.w.push(w);
        d.weight_sum += w as f64;
    }
    d
}

/// A weighted Gaussian in f64 covariance form: the EM's working precision.
#[derive(Clone, Copy, Debug)]
struct Gaussian64 {
    /// Weight.
    w: f64,
    /// Mean in the chart's plane.
    m: [f64; 2],
    /// Covariance `[Σxx, Σxy, Σyy]`.
    c: [f64; 3],
}

/// The f32 evaluation form of up to `L` components (lanes past `k` have log weight −∞).
struct Eval<const L: usize> {
    lw: [f32; L],
    ln: [f32; L],
    mx: [f32; L],
    my: [f32; L],
    pxx: [f32; L],
    pxy: [f32; L],
    pyy: [f32; L],
}

/// Reduces the lanes to one value with `op` (a sum or a maximum) pairwise, as a balanced tree
/// (lane i with lane i + n/2, then again on the first half), which the compiler keeps in
/// registers; the order of the operations is part of the results (f32 sums).
#[inline(always)]
fn reduce_lanes<const L: usize>(v: [f32; L], op: impl Fn(f32, f32) -> f32) -> f32 {
    let mut v = v;
    let mut n = L;
    while n > 1 {
        n /= 2;
        for i in 0..n {
            v[i] = op(v[i], v[i + n]);
        }
    }
    v[0]
}

impl<const L: usize> Eval<L> {
    fn new(gs: &[Gaussian64]) -> Self {
        let mut e = Eval {
            lw: [f32::NEG_INFINITY; L],
            ln: [0.0; L],
            mx: [0.0; L],
            my: [0.0; L],
            pxx: [1.0; L],
            pxy: [0.0; L],
            pyy: [1.0; L],
        };
        for (h, g) in gs.iter().enumerate().take(L) {
            let det = g.c[0] * g.c[2] - g.c[1] * g.c[1];
            e.lw[h] = g.w.ln() as f32;
            e.ln[h] = (-0.5 * det.ln() - LN_2PI as f64) as f32;
            e.mx[h] = g.m[0] as f32;
            e.my[h] = g.m[1] as f32;
            e.pxx[h] = (g.c[2] / det) as f32;
            e.pxy[h] = (-g.c[1] / det) as f32;
            e.pyy[h] = (g.c[0] / det) as f32;
        }
        e
    }

    /// Log terms ln π_h + ln N_h(p) of all lanes and their maximum.
    #[inline(always)]
    fn terms(&self, p: Point) -> ([f32; L], f32) {
        let mut t = [0f32; L];
        for h in 0..L {
            let (dx, dy) = (p[0] - self.mx[h], p[1] - self.my[h]);
            let q = self.pxx[h] * dx * dx + 2.0 * self.pxy[h] * dx * dy + self.pyy[h] * dy * dy;
            t[h] = self.lw[h] + self.ln[h] - 0.5 * q;
        }
        let m = reduce_lanes(t, |a, b| if a > b { a } else { b });
        (t, m)
    }

    /// The terms e^(t − max) and their sum.
    #[inline(always)]
    fn weights(t: &[f32; L], m: f32) -> ([f32; L], f32) {
        let mut r = [0f32; L];
        for h in 0..L {
            r[h] = fast_exp(t[h] - m);
        }
        (r, reduce_lanes(r, |a, b| a + b))
    }

    /// ln q(p).
    #[inline]
    fn log_pdf(&self, p: Point) -> f32 {
        let (t, m) = self.terms(p);
        if !m.is_finite() {
            return f32::NEG_INFINITY;
        }
        let (_, s) = Self::weights(&t, m);
        m + fast_ln(s)
    }
}

/// Weighted EM from `init` for at most `iters` iterations (stopping when the weighted mean
/// log-likelihood changes by less than `tol`); returns the components and that log-likelihood.
fn em(data: &Data, init: &[Gaussian64], iters: usize, tol: f64) -> (Vec<Gaussian64>, f64) {
    let mut gs: Vec<Gaussian64> = init.to_vec();
    let mut prev = f64::NEG_INFINITY;
    let mut ll = f64::NEG_INFINITY;
    for _ in 0..iters {
        // Four lanes suffice for the small candidates; eight for the full fit.
        let (s, lsum) = if gs.len() <= 4 { e_step::<4>(data, &gs) } else { e_step::<8>(data, &gs) };
        ll = lsum / data.weight_sum;
        let k = gs.len();
        let s0: f64 = s[0][..k].iter().sum();
        if !(s0 > 0.0) {
            break;
        }
        let mut next = Vec::with_capacity(k);
        for h in 0..k {
            let w = s[0][h] / s0;
            if !(w >= MIN_COMPONENT_WEIGHT) {
                continue;
            }
            let inv = 1.0 / s[0][h];
            let m = [s[1][h] * inv, s[2][h] * inv];
            let c = [
                (s[3][h] * inv - m[0] * m[0]).max(0.0) + COV_EPSILON,
                s[4][h] * inv - m[0] * m[1],
                (s[5][h] * inv - m[1] * m[1]).max(0.0) + COV_EPSILON,
            ];
            let det = c[0] * c[2] - c[1] * c[1];
            if !(det > 0.0) || !det.is_finite() || !m[0].is_finite() || !m[1].is_finite() {
                continue;
            }
            next.push(Gaussian64 { w, m, c });
        }
        if next.is_empty() {
            break;
        }
        let total: f64 = next.iter().map(|g| g.w).sum();
        for g in &mut next {
            g.w /= total;
        }
        gs = next;
        if (ll - prev).abs() < tol * (1.0 + ll.abs()) {
            break;
        }
        prev = ll;
    }
    (gs, ll)
}

/// One E-step: the weighted sufficient statistics Σ wγ, Σ wγx, Σ wγy, Σ wγx², Σ wγxy, Σ wγy²
/// per component (f32 blocks of 256 samples summed in f64) and Σ w ln q.
fn e_step<const L: usize>(data: &Data, gs: &[Gaussian64]) -> ([[f64; 8]; 6], f64) {
    let e = Eval::<L>::new(gs);
    let mut s = [[0f64; 8]; 6];
    let mut lsum = 0f64;
    for (xs, ws) in data.x.chunks(256).zip(data.w.chunks(256)) {
        let mut b = [[0f32; L]; 6];
        let mut lb = 0f32;
        for (&p, &w) in xs.iter().zip(ws) {
            let (t, m) = e.terms(p);
            if !m.is_finite() {
                continue;
            }
            let (r, sum) = Eval::<L>::weights(&t, m);
            let f = w / sum;
            lb += w * (m + fast_ln(sum));
            let (xx, xy, yy) = (p[0] * p[0], p[0] * p[1], p[1] * p[1]);
            for h in 0..L {
                let g = f * r[h];
                b[0][h] += g;
                b[1][h] += g * p[0];
                b[2][h] += g * p[1];
                b[3][h] += g * xx;
                b[4][h] += g * xy;
                b[5][h] += g * yy;
            }
        }
        for (sa, ba) in s.iter_mut().zip(&b) {
            for h in 0..L {
                sa[h] += ba[h] as f64;
            }
        }
        lsum += lb as f64;
    }
    (s, lsum)
}

/// Weighted k-means++ seeding of `k` components, each with the weighted moments of the points
/// nearest to its centre.
fn seed_components(data: &Data, k: usize, rng: &mut SplitMix64) -> Vec<Gaussian64> {
    let n = data.x.len();
    let pick = |score: &dyn Fn(usize) -> f64, rng: &mut SplitMix64| -> usize {
        let total: f64 = (0..n).map(score).sum();
        let mut u = rng.next_f32() as f64 * total;
        for i in 0..n {
            u -= score(i);
            if u < 0.0 {
                return i;
            }
        }
        n - 1
    };
    let mut centres: Vec<Point> = vec![data.x[pick(&|i| data.w[i] as f64, rng)]];
    let mut d2 = vec![f64::INFINITY; n];
    while centres.len() < k {
        let c = centres[centres.len() - 1];
        for i in 0..n {
            let (dx, dy) = ((data.x[i][0] - c[0]) as f64, (data.x[i][1] - c[1]) as f64);
            d2[i] = d2[i].min(dx * dx + dy * dy);
        }
        if d2.iter().zip(&data.w).all(|(d, &w)| *d * w as f64 == 0.0) {
            break; // every point sits on a centre
        }
        let i = pick(&|i| data.w[i] as f64 * d2[i], rng);
        centres.push(data.x[i]);
    }
    // Hard assignment and weighted moments per centre.
    let kc = centres.len();
    let mut s = vec![[0f64; 6]; kc];
    for (p, &w) in data.x.iter().zip(&data.w) {
        let mut best = (f32::INFINITY, 0);
        for (h, c) in centres.iter().enumerate() {
            let d = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
            if d < best.0 {
                best = (d, h);
            }
        }
        let (x, y, w) = (p[0] as f64, p[1] as f64, w as f64);
        let a = &mut s[best.1];
        a[0] += w;
        a[1] += w * x;
        a[2] += w * y;
        a[3] += w * x * x;
        a[4] += w * x * y;
        a[5] += w * y * y;
    }
    let total: f64 = s.iter().map(|a| a[0]).sum();
    let mut gs = Vec::with_capacity(kc);
    for (a, c) in s.iter().zip(&centres) {
        if !(a[0] > 0.0) {
            continue;
        }
        let m = [a[1] / a[0], a[2] / a[0]];
        let cov = [
            (a[3] / a[0] - m[0] * m[0]).max(0.0) + COV_EPSILON,
            a[4] / a[0] - m[0] * m[1],
            (a[5] / a[0] - m[1] * m[1]).max(0.0) + COV_EPSILON,
        ];
        let det = cov[0] * cov[2] - cov[1] * cov[1];
        let cov = if det > 0.0 { cov } else { [COV_EPSILON * 1e2, 0.0, COV_EPSILON * 1e2] };
        let m = if m[0].is_finite() && m[1].is_finite() { m } else { [c[0] as f64, c[1] as f64] };
        gs.push(Gaussian64 { w: a[0] / total, m, c: cov });
    }
    gs
}

fn to_gaussians(m: &LobeGmm) -> Vec<Gaussian64> {
    m.components()
        .map(|c| Gaussian64 {
            w: c.weight as f64,
            m: [c.mean[0] as f64, c.mean[1] as f64],
            c: [c.cov[0] as f64, c.cov[1] as f64, c.cov[2] as f64],
        })
        .collect()
}

/// The f32 mixture of `gs` in canonical form: built by `push_precision` from (weight, mean,
/// precision), exactly as [`BsdfTable::from_bytes`](super::BsdfTable::from_bytes) rebuilds it,
/// so tables round-trip bit for bit.
fn to_mixture(gs: &[Gaussian64]) -> Option<LobeGmm> {
    let cs: Vec<Component> = gs
        .iter()
        .map(|g| Component {
            weight: g.w as f32,
            mean: [g.m[0] as f32, g.m[1] as f32],
            cov: [g.c[0] as f32, g.c[1] as f32, g.c[2] as f32],
        })
        .collect();
    let m = LobeGmm::from_components(&cs)?;
    Some(canonical(&m))
}

fn canonical(m: &LobeGmm) -> LobeGmm {
    let mut c = LobeGmm::new();
    for i in 0..m.len() {
        // Cannot fail: the components come from a valid mixture.
        let _ = c.push_precision(m.weight(i), m.mean(i), m.precision(i));
    }
    c
}

/// KL(p‖q) of the normalised lobe p from `q`, estimated on the validation data: with
/// A = Σw/attempts the albedo estimate, KL = (1/attempts) Σ (w/A)(ln(f/A) − ln q(x)), the failed
/// attempts contributing 0. Returns (estimate, standard error).
fn kl_estimate(val: &Data, q: &LobeGmm) -> (f64, f64) {
    let n = val.attempts as f64;
    let a = val.weight_sum / n;
    if !(a > 0.0) || q.is_empty() {
        return (f64::INFINITY, 0.0);
    }
    let e = Eval::<8>::new(&to_gaussians(q));
    let (mut s, mut s2) = (0f64, 0f64);
    for i in 0..val.x.len() {
        let lq = e.log_pdf(val.x[i]) as f64;
        let lp = (val.f[i] as f64).ln() - a.ln();
        let t = val.w[i] as f64 / a * (lp - lq);
        s += t;
        s2 += t * t;
    }
    let mean = s / n;
    let var = (s2 / n - mean * mean).max(0.0) * n / (n - 1.0).max(1.0);
    if mean.is_finite() {
        (mean, (var / n).sqrt())
    } else {
        (f64::INFINITY, 0.0)
    }
}

/// Fits one bin from `sample` and `eval` (the lobe at the bin's `wi` and roughness), with the
/// per-bin `seed` (steps 1–4 of the module docs).
pub(super) fn fit_bin(
    config: &TableConfig,
    seed: u64,
    sample: impl Fn([f32; 3]) -> Option<(Dir, f32)>,
    eval: impl Fn(Dir) -> f32,
) -> BinFit {
    let mut rng = SplitMix64::new(seed);
    let data = draw(config.fit_samples, &mut rng, &sample, None);
    let val = draw(config.validation_samples, &mut rng, &sample, Some(&eval));
    let attempts = (data.attempts + val.attempts) as f64;
    let albedo = ((data.weight_sum + val.weight_sum) / attempts) as f32;
    let empty = BinFit { mixture: LobeGmm::new(), albedo, kl: 0.0, kl_se: 0.0 };
    if data.x.len() < 4 || !(data.weight_sum > 0.0) || val.x.is_empty() {
        return empty;
    }
    // Shortcut: the maximum-likelihood single Gaussian (the weighted moments). If it is
    // already within the tolerance of the lobe itself (KL ≥ 0 for every fit), no mixture can
    // be more than `kl_tolerance` better, so it is the answer.
    if let Some(single) = seed_components(&data, 1, &mut rng.clone()).first().and_then(|g| to_mixture(&[*g])) {
        let (kl, se) = kl_estimate(&val, &single);
        if kl <= config.kl_tolerance as f64 {
            return BinFit { mixture: single, albedo, kl: kl as f32, kl_se: se as f32 };
        }
    }
    let k_max = (data.x.len() / SAMPLES_PER_COMPONENT).clamp(1, config.max_components);
    let init = seed_components(&data, k_max, &mut rng);
    if init.is_empty() {
        return empty;
    }
    let (full, _) = em(&data, &init, config.em_iterations, config.em_tolerance);
    let Some(full) = to_mixture(&full) else { return empty };
    let (kl_full, se_full) = kl_estimate(&val, &full);
    // The smallest k whose candidate is within the tolerance (the KL of the candidates
    // decreases with k; the full fit itself qualifies): k = 1, 2, 4, … until one qualifies,
    // then bisection below it. Most lobes stop at k = 1 or 2.
    let threshold = kl_full + config.kl_tolerance as f64;
    let candidate = |k: usize| -> Option<(LobeGmm, f64, f64)> {
        let (reduced, _) = reduce(&full, k, 0.0);
        let (refined, _) = em(&data, &to_gaussians(&reduced), config.refine_iterations, 0.0);
        let m = to_mixture(&refined)?;
        let (kl, se) = kl_estimate(&val, &m);
        (kl <= threshold).then_some((m, kl, se))
    };
    let mut best = (full, kl_full, se_full);
    let (mut lo, mut hi) = (1, full.len());
    let mut k = 1;
    while k < hi {
        match candidate(k) {
            Some(c) => {
                best = c;
                hi = k;
            }
            None => {
                lo = k + 1;
                k *= 2;
            }
        }
    }
    while lo < hi {
        let k = (lo + hi) / 2;
        match candidate(k) {
            Some(c) => {
                best = c;
                hi = k;
            }
            None => lo = k + 1,
        }
    }
    BinFit { mixture: best.0, albedo, kl: best.1 as f32, kl_se: best.2 as f32 }
}
