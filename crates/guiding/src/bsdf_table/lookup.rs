//! Lookup ([`BsdfTable::locate`], [`BsdfTable::lookup`]): the nearest θ and φ bin, rows
//! interpolated by matched components ([`MixtureLerp`]), rotated to φ of `wi`.

use super::{BsdfTable, Lobe, LobeGmm, MAX_LOBE_COMPONENTS};
use crate::chart::Dir;
use crate::gmm::{fast_ln, Component, LN_2PI};
use std::f32::consts::TAU;

/// Matched-component linear interpolation between two mixtures (Vorba's `mixtureLerp` idea).
///
/// The pairing is computed once. Let X be the mixture with more components and Y the other.
/// Pairs are chosen greedily by increasing Bhattacharyya distance, one-to-one until every
/// component of Y has a partner; each remaining component of X joins its nearest Y component.
/// A Y component with several partners is split among them in proportion to their weights
/// (copies of one Gaussian whose weights sum to its own: the density of Y is unchanged). Each
/// pair then interpolates weight, mean and covariance linearly: at t = 0 the density is that of
/// `a`, at t = 1 that of `b`, the weights always sum to one and every covariance, a convex
/// combination of positive definite matrices, stays positive definite.
#[derive(Clone, Debug, PartialEq)]
pub struct MixtureLerp {
    len: usize,
    a: [Component; MAX_LOBE_COMPONENTS],
    b: [Component; MAX_LOBE_COMPONENTS],
}

const ZERO_COMPONENT: Component = Component { weight: 0.0, mean: [0.0, 0.0], cov: [0.0, 0.0, 0.0] };

/// Bhattacharyya distance between two Gaussians (covariance form), in f64.
fn bhattacharyya(a: &Component, b: &Component) -> f64 {
    let ca = a.cov.map(|v| v as f64);
    let cb = b.cov.map(|v| v as f64);
    let s = [(ca[0] + cb[0]) / 2.0, (ca[1] + cb[1]) / 2.0, (ca[2] + cb[2]) / 2.0];
    let det = |c: [f64; 3]| c[0] * c[2] - c[1] * c[1];
    let (ds, da, db) = (det(s), det(ca), det(cb));
    let (dx, dy) = (a.mean[0] as f64 - b.mean[0] as f64, a.mean[1] as f64 - b.mean[1] as f64);
    let q = (s[2] * dx * dx - 2.0 * s[1] * dx * dy + s[0] * dy * dy) / ds;
    let d = q / 8.0 + 0.5 * (ds / (da * db).sqrt()).ln();
    if d.is_finite() {
        d
    } else {
        f64::INFINITY
    }
}

impl MixtureLerp {
    /// The pairing of `a` and `b`; `None` if either is empty.
    pub fn new(a: &LobeGmm, b: &LobeGmm) -> Option<Self> {
        if a.is_empty() || b.is_empty() {
            return None;
        }
        let swap = a.len() < b.len();
        let (x, y) = if swap { (b, a) } else { (a, b) };
        let xs: Vec<Component> = x.components().collect();
        let ys: Vec<Component> = y.components().collect();
        let (kx, ky) = (xs.len(), ys.len());
        let mut cost = [[0f64; MAX_LOBE_COMPONENTS]; MAX_LOBE_COMPONENTS];
        for i in 0..kx {
            for j in 0..ky {
                cost[i][j] = bhattacharyya(&xs[i], &ys[j]);
            }
        }
        let mut partner = [usize::MAX; MAX_LOBE_COMPONENTS];
        let mut y_used = [false; MAX_LOBE_COMPONENTS];
        for _ in 0..ky {
            let mut best = (f64::INFINITY, usize::MAX, usize::MAX);
            for i in 0..kx {
                if partner[i] != usize::MAX {
                    continue;
                }
                for j in 0..ky {
                    // Ties and infinite costs go to the lowest indices: deterministic.
                    if !y_used[j] && (cost[i][j] < best.0 || best.1 == usize::MAX) {
                        best = (cost[i][j], i, j);
                    }
                }
            }
            partner[best.1] = best.2;
            y_used[best.2] = true;
        }
        for i in 0..kx {
            if partner[i] == usize::MAX {
                let mut j_best = 0;
                for j in 1..ky {
                    if cost[i][j] < cost[i][j_best] {
                        j_best = j;
                    }
                }
                partner[i] = j_best;
            }
        }
        let mut share = [0f64; MAX_LOBE_COMPONENTS];
        let mut count = [0usize; MAX_LOBE_COMPONENTS];
        for i in 0..kx {
            share[partner[i]] += xs[i].weight as f64;
            count[partner[i]] += 1;
        }
        let mut out = MixtureLerp { len: kx, a: [ZERO_COMPONENT; MAX_LOBE_COMPONENTS], b: [ZERO_COMPONENT; 8] };
        for i in 0..kx {
            let j = partner[i];
            let frac = if share[j] > 0.0 { xs[i].weight as f64 / share[j] } else { 1.0 / count[j] as f64 };
            let ysplit = Component { weight: (ys[j].weight as f64 * frac) as f32, ..ys[j] };
            if swap {
                out.a[i] = ysplit;
                out.b[i] = xs[i];
            } else {
                out.a[i] = xs[i];
                out.b[i] = ysplit;
            }
        }
        Some(out)
    }

    /// Number of interpolated components (the larger of the two mixtures' counts).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there is no component (never, for a pairing that [`MixtureLerp::new`] built).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The interpolated mixture at `t` (clamped to [0, 1]).
    pub fn at(&self, t: f32) -> LobeGmm {
        let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
        let s = 1.0 - t;
        let mut m = LobeGmm::new();
        let mut skipped = false;
        for k in 0..self.len {
            let (a, b) = (&self.a[k], &self.b[k]);
            let w = s * a.weight + t * b.weight;
            if !(w > 0.0) {
                continue;
            }
            let mean = [s * a.mean[0] + t * b.mean[0], s * a.mean[1] + t * b.mean[1]];
            let cov = [s * a.cov[0] + t * b.cov[0], s * a.cov[1] + t * b.cov[1], s * a.cov[2] + t * b.cov[2]];
            // Σ⁻¹ and ln(1/(2π√det Σ)) directly, with the vectorisable logarithm (the weights
            // sum to one by construction: no renormalisation).
            let det = cov[0] * cov[2] - cov[1] * cov[1];
            if !(det > 0.0) || !(cov[0] > 0.0) || !det.is_finite() {
                // Only through rounding of a degenerate input: drop it, renormalise below.
                skipped = true;
                continue;
            }
            let inv = 1.0 / det;
            let i = m.len;
            m.weight[i] = w;
            m.log_weight[i] = fast_ln(w);
            m.mean_x[i] = mean[0];
            m.mean_y[i] = mean[1];
            m.prec_xx[i] = cov[2] * inv;
            m.prec_xy[i] = -cov[1] * inv;
            m.prec_yy[i] = cov[0] * inv;
            m.log_norm[i] = -0.5 * fast_ln(det) - LN_2PI;
            m.len = i + 1;
        }
        if skipped {
            m.normalize();
        }
        m
    }
}

impl BsdfTable {
    /// Where the fixed direction `wi` (upper hemisphere) falls: the index `φ bin · θ bins + θ
    /// bin` of its bin within a roughness row, and the cosine and sine of the rotation about the
    /// normal from the bin's azimuth to that of `wi` (the rotation [`BsdfTable::lookup`] applies
    /// to the bin's mixture). `None` for a direction below the horizon or not finite.
    #[inline]
    pub fn locate(&self, wi: Dir) -> Option<(usize, f32, f32)> {
        if !(wi[2] >= 0.0) || !wi[0].is_finite() || !wi[1].is_finite() || !wi[2].is_finite() {
            return None;
        }
        let c = &self.config;
        let (nt, np) = (c.theta_bins, c.phi_bins);
        let st = (wi[0] * wi[0] + wi[1] * wi[1]).sqrt();
        // θ bin by comparing cos θ with the edges (no inverse trigonometry): the edges descend,
        // so the bin is the number of edges at or above cos θ, counted without branches.
        let z = wi[2] / (st * st + wi[2] * wi[2]).sqrt();
        let t = self.cos_edges.iter().map(|&c| (c >= z) as usize).sum::<usize>().min(nt - 1);
        // cos φ, sin φ of wi (φ = 0 at the pole).
        let (cp, sp) = if st > 0.0 { (wi[0] / st, wi[1] / st) } else { (1.0, 0.0) };
        // The φ bin and the rotation (cos, sin) by φ − φ_c.
        let (p, rc, rs) = if np == 1 {
            (0, cp, sp)
        } else {
            let step = TAU / np as f32;
            let phi = sp.atan2(cp).rem_euclid(TAU);
            let p = ((phi / step).round() as usize) % np;
            let (sc, cc) = (p as f32 * step).sin_cos();
            (p, cp * cc + sp * sc, sp * cc - cp * sc)
        };
        Some((p * nt + t, rc, rs))
    }

    /// The lobe for the fixed direction `wi` (local frame, unit, z ≥ 0) and `roughness`
    /// (clamped to the rows' range): the nearest θ bin and φ bin, rows interpolated, rotated
    /// about the normal to φ of `wi`. `None` for `wi` below the tangent plane or not finite, or
    /// where the lobe has no mass in the upper hemisphere.
    pub fn lookup(&self, roughness: f32, wi: Dir) -> Option<Lobe> {
        let (cell, rc, rs) = self.locate(wi)?;
        let c = &self.config;
        let (nt, np) = (c.theta_bins, c.phi_bins);
        let rows = &c.roughness;
        let r = if roughness.is_finite() { roughness.clamp(rows[0], rows[rows.len() - 1]) } else { rows[0] };
        // Row segment: the last row ≤ r (rows ascending), and the weight of the next one.
        let s = rows.partition_point(|&x| x <= r).saturating_sub(1);
        let (mixture, albedo) = if s + 1 >= rows.len() {
            let b = &self.bins[s * np * nt + cell];
            (b.mixture, b.albedo)
        } else {
            let (b0, b1) = (&self.bins[s * np * nt + cell], &self.bins[(s + 1) * np * nt + cell]);
            let f = (r - rows[s]) / (rows[s + 1] - rows[s]);
            let albedo = (1.0 - f) * b0.albedo + f * b1.albedo;
            let m = if f <= 0.0 {
                b0.mixture
            } else if f >= 1.0 {
                b1.mixture
            } else {
                match &self.lerps[s * np * nt + cell] {
                    Some(l) => l.at(f),
                    // One side has no mass: the other one is the only mixture there is.
                    None if b0.mixture.is_empty() => b1.mixture,
                    None => b0.mixture,
                }
            };
            (m, albedo)
        };
        if mixture.is_empty() {
            return None;
        }
        let mixture = if rs != 0.0 || rc != 1.0 { mixture.rotated_cs(rc, rs) } else { mixture };
        Some(Lobe { mixture, albedo })
    }
}
