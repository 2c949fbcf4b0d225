//! Up-front reduction of a mixture by moment-preserving pairwise merges (Runnalls 2007).
//!
//! Merging components 1 and 2 (weights w1, w2; w = w1 + w2) into the single Gaussian with the
//! same mass, mean and covariance:
//!
//! ```text
//! μ = (w1 μ1 + w2 μ2)/w
//! Σ = [w1 (Σ1 + (μ1−μ)(μ1−μ)ᵀ) + w2 (Σ2 + (μ2−μ)(μ2−μ)ᵀ)] / w
//! ```
//!
//! costs at most Runnalls' upper bound on the Kullback–Leibler divergence it introduces,
//!
//! ```text
//! B(1,2) = ½ [ w ln det Σ − w1 ln det Σ1 − w2 ln det Σ2 ]   (= w1 KL(N1‖N) + w2 KL(N2‖N))
//! ```
//!
//! with the weights of the normalised mixture, so B is in nats of the whole mixture. [`reduce`]
//! merges the cheapest pair while there are more than `max_components` components or the cheapest
//! bound is below `tau`. Because each merge is moment preserving, the whole mixture's mass, mean
//! and covariance never change; and the bounds of successive merges add up to an upper bound on
//! KL(original ‖ reduced) (joint convexity of KL; the sum telescopes to the bound of merging each
//! final group at once).
//!
//! The arithmetic is in f64: reduction runs once per factor (per cache record or BSDF bin),
//! not per sample, and the bound is a small difference of log-determinants.

use crate::gmm::Mixture;

/// What a reduction did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReduceInfo {
    /// Number of merges.
    pub merges: usize,
    /// Largest bound B of the merges made (0 if none).
    pub max_bound: f64,
    /// Sum of the bounds of the merges made: an upper bound on KL(original ‖ reduced).
    pub total_bound: f64,
}

/// A component as the merges need it: weight, mean and covariance (the moments a merge
/// preserves) in f64, with ln det Σ for Runnalls' bound.
#[derive(Clone, Copy)]
struct MomentGaussian {
    /// Weight.
    w: f64,
    /// Mean.
    m: [f64; 2],
    /// Covariance `[Σxx, Σxy, Σyy]`.
    c: [f64; 3],
    /// ln det Σ.
    ld: f64,
}

fn merged(a: &MomentGaussian, b: &MomentGaussian) -> MomentGaussian {
    let w = a.w + b.w;
    if !(w > 0.0) {
        return MomentGaussian { w: 0.0, ..*a };
    }
    let (fa, fb) = (a.w / w, b.w / w);
    let m = [fa * a.m[0] + fb * b.m[0], fa * a.m[1] + fb * b.m[1]];
    let (ax, ay) = (a.m[0] - m[0], a.m[1] - m[1]);
    let (bx, by) = (b.m[0] - m[0], b.m[1] - m[1]);
    let c = [
        fa * (a.c[0] + ax * ax) + fb * (b.c[0] + bx * bx),
        fa * (a.c[1] + ax * ay) + fb * (b.c[1] + bx * by),
        fa * (a.c[2] + ay * ay) + fb * (b.c[2] + by * by),
    ];
    let ld = (c[0] * c[2] - c[1] * c[1]).ln();
    MomentGaussian { w, m, c, ld }
}

/// Runnalls' bound for merging `a` and `b`, with the merged component.
fn bound(a: &MomentGaussian, b: &MomentGaussian) -> (f64, MomentGaussian) {
    let g = merged(a, b);
    let bnd = 0.5 * (g.w * g.ld - a.w * a.ld - b.w * b.ld);
    // Non-negative in exact arithmetic (w ln det is convex along moment-preserving merges).
    (if bnd.is_finite() { bnd.max(0.0) } else { f64::INFINITY }, g)
}

/// Reduces `mix` by greedy moment-preserving merges: while the mixture has more than
/// `max_components` components, or the cheapest pair's bound B is below `tau`, the cheapest
/// pair is merged. `max_components = 0` is treated as 1; `tau ≤ 0` lets only the count drive
/// the reduction.
pub fn reduce<const N: usize>(mix: &Mixture<N>, max_components: usize, tau: f64) -> (Mixture<N>, ReduceInfo) {
    let k = mix.len();
    let max_components = max_components.max(1);
    let mut info = ReduceInfo::default();
    if k <= 1 {
        return (*mix, info);
    }
    let mut gs = [MomentGaussian { w: 0.0, m: [0.0; 2], c: [0.0; 3], ld: 0.0 }; N];
    for (i, g) in gs.iter_mut().enumerate().take(k) {
        let c = mix.covariance(i).map(|v| v as f64);
        let m = mix.mean(i).map(|v| v as f64);
        *g = MomentGaussian { w: mix.weight(i) as f64, m, c, ld: (c[0] * c[2] - c[1] * c[1]).ln() };
    }
    let mut alive = [false; N];
    alive[..k].fill(true);
    let mut touched = [false; N];
    let mut count = k;
    // Pairwise costs (upper triangle), refreshed for the merged component only.
    let mut cost = [[f64::INFINITY; N]; N];
    for i in 0..k {
        for j in i + 1..k {
            cost[i][j] = bound(&gs[i], &gs[j]).0;
        }
    }
    while count > 1 {
        let (mut bi, mut bj, mut best) = (0, 0, f64::INFINITY);
        for i in 0..k {
            if !alive[i] {
                continue;
            }
            for j in i + 1..k {
                if alive[j] && cost[i][j] < best {
                    (bi, bj, best) = (i, j, cost[i][j]);
                }
            }
        }
        if !best.is_finite() || !(count > max_components || best < tau) {
            break;
        }
        let (b, g) = bound(&gs[bi], &gs[bj]);
        gs[bi] = g;
        alive[bj] = false;
        touched[bi] = true;
        count -= 1;
        info.merges += 1;
        info.max_bound = info.max_bound.max(b);
        info.total_bound += b;
        for (j, gj) in gs.iter().enumerate().take(k) {
            if alive[j] && j != bi {
                let c = bound(&gs[bi], gj).0;
                if j < bi {
                    cost[j][bi] = c;
                } else {
                    cost[bi][j] = c;
                }
            }
        }
    }
    if info.merges == 0 {
        return (*mix, info);
    }
    let mut out = Mixture::<N>::new();
    for i in 0..k {
        if alive[i] && !touched[i] {
            // Untouched components are copied exactly.
            out.push_raw(mix.weight(i), mix.mean(i), mix.precision(i), mix.log_norm(i));
        } else if alive[i] {
            let g = &gs[i];
            let prec = {
                let det = g.c[0] * g.c[2] - g.c[1] * g.c[1];
                [(g.c[2] / det) as f32, (-g.c[1] / det) as f32, (g.c[0] / det) as f32]
            };
            if out.push_precision(g.w as f32, [g.m[0] as f32, g.m[1] as f32], prec).is_none() {
                // Only possible for a covariance that f32 cannot represent: keep the input.
                return (*mix, ReduceInfo::default());
            }
        }
    }
    out.normalize();
    (out, info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::{comp, cov_rot, iso};
    use crate::gmm::Gmm;

    /// Mass, mean and covariance of a density by the midpoint rule over [−4, 4]².
    fn grid_moments(pdf: impl Fn([f32; 2]) -> f32) -> (f64, [f64; 2], [f64; 3]) {
        let (lo, h, n) = (-4.0f64, 0.005f64, 1600usize);
        let (mut m0, mut m1, mut m2) = (0.0, [0.0; 2], [0.0; 3]);
        for i in 0..n {
            let x = lo + (i as f64 + 0.5) * h;
            for j in 0..n {
                let y = lo + (j as f64 + 0.5) * h;
                let p = pdf([x as f32, y as f32]) as f64;
                m0 += p;
                m1[0] += p * x;
                m1[1] += p * y;
                m2[0] += p * x * x;
                m2[1] += p * x * y;
                m2[2] += p * y * y;
            }
        }
        let mean = [m1[0] / m0, m1[1] / m0];
        let cov = [m2[0] / m0 - mean[0] * mean[0], m2[1] / m0 - mean[0] * mean[1], m2[2] / m0 - mean[1] * mean[1]];
        (m0 * h * h, mean, cov)
    }

    fn six() -> Gmm {
        Gmm::from_components(&[
            comp(0.2, [-0.5, 0.1], iso(0.1)),
            comp(0.1, [-0.45, 0.2], cov_rot(0.12, 0.05, 0.3)),
            comp(0.25, [0.6, 0.4], iso(0.2)),
            comp(0.15, [0.3, -0.6], cov_rot(0.2, 0.04, -0.8)),
            comp(0.2, [0.0, 0.0], iso(0.3)),
            comp(0.1, [0.9, -0.2], iso(0.05)),
        ])
        .unwrap()
    }

    #[test]
    fn merges_preserve_mass_mean_and_covariance() {
        let g = six();
        let (m0, mean0, cov0) = grid_moments(|p| g.pdf(p));
        for k in [5, 3, 1] {
            let (r, info) = reduce(&g, k, 0.0);
            assert_eq!(r.len(), k);
            assert_eq!(info.merges, 6 - k);
            let w: f32 = (0..r.len()).map(|i| r.weight(i)).sum();
            assert!((w - 1.0).abs() < 1e-6);
            let (m, mean, cov) = grid_moments(|p| r.pdf(p));
            assert!((m - m0).abs() < 1e-5, "k={k}: mass {m} vs {m0}");
            for i in 0..2 {
                assert!((mean[i] - mean0[i]).abs() < 1e-5, "k={k}: mean {mean:?} vs {mean0:?}");
            }
            for i in 0..3 {
                assert!((cov[i] - cov0[i]).abs() < 1e-5, "k={k}: cov {cov:?} vs {cov0:?}");
            }
            if k == 1 {
                // The single Gaussian left is the moment match of the whole mixture.
                let c = r.component(0);
                for i in 0..2 {
                    assert!((c.mean[i] as f64 - mean0[i]).abs() < 1e-5);
                }
                for i in 0..3 {
                    assert!((c.cov[i] as f64 - cov0[i]).abs() < 1e-5);
                }
            }
        }
    }

    /// Runnalls' bound, computed here independently from two components in covariance form.
    fn runnalls(a: crate::gmm::Component, b: crate::gmm::Component) -> f64 {
        let (wa, wb) = (a.weight as f64, b.weight as f64);
        let w = wa + wb;
        let ma = a.mean.map(|v| v as f64);
        let mb = b.mean.map(|v| v as f64);
        let m = [(wa * ma[0] + wb * mb[0]) / w, (wa * ma[1] + wb * mb[1]) / w];
        let ca = a.cov.map(|v| v as f64);
        let cb = b.cov.map(|v| v as f64);
        let cov = |c: [f64; 3], mu: [f64; 2]| {
            let d = [mu[0] - m[0], mu[1] - m[1]];
            [c[0] + d[0] * d[0], c[1] + d[0] * d[1], c[2] + d[1] * d[1]]
        };
        let (pa, pb) = (cov(ca, ma), cov(cb, mb));
        let c: Vec<f64> = (0..3).map(|i| (wa * pa[i] + wb * pb[i]) / w).collect();
        let det = |c: &[f64]| c[0] * c[2] - c[1] * c[1];
        0.5 * (w * det(&c).ln() - wa * det(&ca).ln() - wb * det(&cb).ln())
    }

    #[test]
    fn threshold_driven_merges_stay_below_tau() {
        // Four near-duplicate pairs (cheap to merge) and four distinct lobes.
        let mut cs = Vec::new();
        for (i, c) in [[-0.8f32, -0.8], [-0.8, 0.8], [0.8, -0.8], [0.8, 0.8]].iter().enumerate() {
            cs.push(comp(0.1, *c, iso(0.1)));
            cs.push(comp(0.05, [c[0] + 0.01 * i as f32, c[1] + 0.015], cov_rot(0.11, 0.09, 0.5)));
        }
        for c in [[0.0f32, 0.0], [0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]] {
            cs.push(comp(0.1, c, iso(0.05)));
        }
        let g = Mixture::<16>::from_components(&cs).unwrap();
        let tau = 0.005;
        let (r, info) = reduce(&g, 16, tau);
        assert_eq!(info.merges, 4, "{info:?}");
        assert_eq!(r.len(), 8);
        assert!(info.max_bound < tau && info.max_bound > 0.0);
        // The reduction stopped because every remaining pair costs at least τ.
        let rc: Vec<_> = r.components().collect();
        for i in 0..rc.len() {
            for j in i + 1..rc.len() {
                let b = runnalls(rc[i], rc[j]);
                assert!(b >= tau, "pair ({i},{j}) costs {b} < {tau}");
            }
        }
        // The summed bounds bound the true divergence (Monte Carlo, samples of the original).
        let mut rng = chi2::Uniform::new(4);
        let m = 100_000;
        let t: Vec<f64> = (0..m)
            .map(|_| {
                let p = g.sample([rng.next_f32(), rng.next_f32(), rng.next_f32()]).unwrap();
                g.log_pdf(p) as f64 - r.log_pdf(p) as f64
            })
            .collect();
        let kl = t.iter().sum::<f64>() / m as f64;
        let se = (t.iter().map(|x| (x - kl).powi(2)).sum::<f64>() / (m as f64 - 1.0) / m as f64).sqrt();
        assert!(kl - 3.0 * se <= info.total_bound, "KL {kl} ± {se} > Σ bounds {}", info.total_bound);
        assert!(info.total_bound <= 4.0 * tau);
    }

    #[test]
    fn count_driven_reduction_and_trivial_cases() {
        let g = six();
        let (r, info) = reduce(&g, 2, 0.0);
        assert_eq!(r.len(), 2);
        assert_eq!(info.merges, 4);
        assert!(info.total_bound >= info.max_bound);
        // Nothing to do.
        let (r, info) = reduce(&g, 8, 0.0);
        assert_eq!(r, g);
        assert_eq!(info.merges, 0);
        let one = Gmm::from_components(&[comp(1.0, [0.1, 0.2], iso(0.3))]).unwrap();
        assert_eq!(reduce(&one, 0, 1.0).0, one);
        assert!(reduce(&Gmm::new(), 1, 1.0).0.is_empty());
        // The cheapest pair goes first: reducing by one merges the two overlapping lobes 0 and 1.
        let (r, _) = reduce(&g, 5, 0.0);
        let means: Vec<_> = r.components().map(|c| c.mean).collect();
        assert!(means.iter().all(|m| *m != g.mean(0) && *m != g.mean(1)));
        assert!(means.contains(&g.mean(2)) && means.contains(&g.mean(5)));
    }
}
