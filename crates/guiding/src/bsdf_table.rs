//! BSDF mixture tables (Herholz et al. 2016's reflectance factor), with rows over roughness.
//!
//! A table approximates a BSDF lobe f·cos, normalised over the upper hemisphere, by small 2D
//! Gaussian mixtures in the [`LambertDisk`] chart (local frame, z = normal, x = tangent), as a
//! function of the fixed direction and of a roughness parameter. It knows the BSDF only through
//! two closures (the renderer wraps its BSDF in them):
//!
//! * `sample(roughness, wi, u) -> Option<(wo, weight)>`: a direction `wo` drawn by the BSDF's
//!   own sampling routine from three uniform numbers, with `weight = f·cos(wo) / pdf(wo)` (the
//!   luminance of Mitsuba's sample weight);
//! * `eval(roughness, wi, wo) -> f32`: the luminance of f·cos(wo).
//!
//! Naming follows Mitsuba: `wi` is the fixed direction (towards the previous path vertex, the
//! paper's ω_o, "outgoing") and `wo` the sampled one (towards the light, the paper's ω_i). The
//! table's mixtures are densities over `wo`, per unit solid angle = per unit chart area (the
//! chart's Jacobian is 1), and each bin keeps its albedo ∫ f·cos dω over the upper hemisphere
//! beside the normalised mixture. Samples below the tangent plane (transmission) are outside the
//! chart: they count as zero in the albedo and the fit, so the table represents the reflection
//! lobe only.
//!
//! **Layout.** Rows over [`TableConfig::roughness`] (ascending; one row for a material without a
//! varying parameter), `phi_bins` bins over φ of `wi` and `theta_bins` bins over θ of `wi`,
//! uniform in θ ∈ [0, π/2]. Each bin is fitted at its centre direction: θ at the middle of the
//! bin, φ_c = 2π·p/phi_bins. With `phi_bins = 1` (isotropic lobes) φ_c = 0 and a lookup rotates
//! the mixture by φ of `wi` ([`Mixture::rotated`], exact in this chart); with more φ bins
//! (anisotropic lobes) the nearest φ bin is taken and rotated by the residual φ − φ_c.
//!
//! **Lookup** ([`BsdfTable::lookup`]): the nearest θ bin; between the two roughness rows around
//! the query, the mixtures are interpolated by matched-component parameter interpolation (the
//! pairing idea of Vorba's `mixtureLerp`, see [`MixtureLerp`]): components are paired once per
//! bin and row pair, and weights, means and covariances are interpolated linearly, which always
//! gives a valid, normalised mixture of at most 8 components. Roughness outside the rows is
//! clamped. Interpolation and the nearest-bin choice only approximate the true lobe: the
//! integrator samples from the mixture it got and uses that mixture's own pdf, so the
//! approximation costs variance, never bias.
//!
//! **Fitting** ([`BsdfTable::fit`]), per bin, deterministic given the seed, bins in parallel
//! (rayon):
//!
//! 1. `fit_samples` BSDF samples form a weighted data set (chart point, importance weight
//!    f·cos/pdf); `validation_samples` more, with `eval` at each, serve to estimate KL
//!    divergences from the normalised lobe p = f·cos/albedo: KL(p‖q) ≈ (1/n) Σ (w/A)(ln(f/A) −
//!    ln q(x)) over the n attempts (failed ones count zero), A the albedo estimate.
//! 2. If the single moment-matched Gaussian (the weighted mean and covariance) is already
//!    within `kl_tolerance` of the lobe, it is the bin's mixture (no mixture can beat it by more,
//!    KL being ≥ 0): narrow lobes away from the horizon end here.
//! 3. Otherwise a batch weighted EM fits `max_components` components (weighted k-means++
//!    seeding; covariances regularised by 1e−8 sr; components below 1e−5 of the weight dropped).
//! 4. Candidates with k < `max_components` components (the full fit reduced to k by Runnalls'
//!    moment-preserving merges, [`crate::reduce()`], then refined by `refine_iterations` EM
//!    iterations) are scored on the validation samples; the smallest k within `kl_tolerance` nats
//!    of the full fit is kept (k = 1, 2, 4, … then bisection, the divergence decreasing with k).
//!
//! The paper's non-linear (Levenberg–Marquardt) refinement is replaced by the EM refinement of
//! step 4. The table fits whatever `eval` returns: f·cos as named here; an integrator whose
//! radiance mixtures already carry the cosine (photon flux) should pass f alone (and weights
//! f/pdf), or the cosine is counted twice.
//!
//! **Persistence.** [`BsdfTable::to_bytes`] / [`BsdfTable::from_bytes`] write and read a small
//! versioned little-endian format with a checksum; corrupt, truncated or oversized input is
//! refused with [`TableError::Format`]. [`TableStore`] caches tables by a caller-chosen key (the
//! material's parameters) in memory and, optionally, in a directory.

use crate::chart::{Chart, Dir, LambertDisk, Point};
use crate::gmm::{fast_exp, fast_ln, Component, Mixture, LN_2PI};
use crate::reduce::reduce;
use crate::rng::SplitMix64;
use rayon::prelude::*;
use std::collections::HashMap;
use std::f32::consts::{FRAC_PI_2, TAU};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Most components of a lobe mixture.
pub const MAX_LOBE_COMPONENTS: usize = 8;

/// A lobe mixture: at most [`MAX_LOBE_COMPONENTS`] components, in the [`LambertDisk`] chart.
pub type LobeGmm = Mixture<MAX_LOBE_COMPONENTS>;

/// Covariance regularisation of the EM (chart units², i.e. steradians): a standard deviation of
/// 1e−4 rad, far below any lobe a renderer distinguishes.
const COV_EPSILON: f64 = 1e-8;

/// Components whose share of the data falls below this are dropped by the EM.
const MIN_COMPONENT_WEIGHT: f64 = 1e-5;

/// Valid samples per component below which a bin fits fewer components.
const SAMPLES_PER_COMPONENT: usize = 64;

/// How a table is laid out and fitted.
#[derive(Clone, Debug, PartialEq)]
pub struct TableConfig {
    /// Bins over θ of `wi`, uniform in [0, π/2] (1..=1024; default 24).
    pub theta_bins: usize,
    /// Bins over φ of `wi` (1..=1024; default 1: an isotropic lobe, rotated at lookup).
    pub phi_bins: usize,
    /// Roughness values of the rows, strictly ascending and finite (default `[0.0]`: a single
    /// row; the closures receive these values as their first argument).
    pub roughness: Vec<f32>,
    /// Most components per bin (1..=8; default 8).
    pub max_components: usize,
    /// BSDF samples per bin for the fit (default 8192).
    pub fit_samples: usize,
    /// Independent BSDF samples per bin for the KL estimates and the albedo (default 8192).
    pub validation_samples: usize,
    /// Most EM iterations of the full fit (default 60).
    pub em_iterations: usize,
    /// The full fit stops when the weighted mean log-likelihood changes by less than this
    /// (default 1e−4).
    pub em_tolerance: f64,
    /// EM iterations refining each reduced candidate (default 8).
    pub refine_iterations: usize,
    /// A candidate with fewer components is kept if its KL divergence from the lobe exceeds
    /// the full fit's by at most this many nats (default 0.01).
    pub kl_tolerance: f32,
    /// Seed of the per-bin random numbers.
    pub seed: u64,
}

impl Default for TableConfig {
    fn default() -> Self {
        TableConfig {
            theta_bins: 24,
            phi_bins: 1,
            roughness: vec![0.0],
            max_components: MAX_LOBE_COMPONENTS,
            fit_samples: 8192,
            validation_samples: 8192,
            em_iterations: 60,
            em_tolerance: 1e-4,
            refine_iterations: 8,
            kl_tolerance: 0.01,
            seed: 0x5eed_b5df,
        }
    }
}

impl TableConfig {
    fn validate(&self) -> Result<(), TableError> {
        let bad = |m: &str| Err(TableError::Config(m.to_string()));
        if !(1..=1024).contains(&self.theta_bins) {
            return bad("theta_bins must be in 1..=1024");
        }
        if !(1..=1024).contains(&self.phi_bins) {
            return bad("phi_bins must be in 1..=1024");
        }
        if self.roughness.is_empty() || self.roughness.len() > 1024 {
            return bad("roughness needs 1..=1024 rows");
        }
        if self.roughness.iter().any(|r| !r.is_finite()) || self.roughness.windows(2).any(|w| !(w[0] < w[1])) {
            return bad("roughness rows must be finite and strictly ascending");
        }
        if !(1..=MAX_LOBE_COMPONENTS).contains(&self.max_components) {
            return bad("max_components must be in 1..=8");
        }
        if self.fit_samples < 16 || self.validation_samples < 16 {
            return bad("fit_samples and validation_samples must be at least 16");
        }
        if self.fit_samples > 1 << 24 || self.validation_samples > 1 << 24 {
            return bad("at most 2^24 samples per bin");
        }
        if self.em_iterations == 0 || self.em_iterations > 10_000 || self.refine_iterations > 10_000 {
            return bad("em_iterations must be in 1..=10000, refine_iterations at most 10000");
        }
        if !(self.em_tolerance >= 0.0) || !self.em_tolerance.is_finite() {
            return bad("em_tolerance must be finite and non-negative");
        }
        if !(self.kl_tolerance >= 0.0) || !self.kl_tolerance.is_finite() {
            return bad("kl_tolerance must be finite and non-negative");
        }
        Ok(())
    }
}

/// Why a table could not be built, read or written.
#[derive(Debug)]
pub enum TableError {
    /// An invalid [`TableConfig`].
    Config(String),
    /// A file or byte string that is not a valid table (corrupt, truncated, wrong version).
    Format(String),
    /// Reading or writing a file failed.
    Io(std::io::Error),
}

impl fmt::Display for TableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TableError::Config(m) => write!(f, "invalid BSDF table configuration: {m}"),
            TableError::Format(m) => write!(f, "invalid BSDF table data: {m}"),
            TableError::Io(e) => write!(f, "BSDF table I/O: {e}"),
        }
    }
}

impl std::error::Error for TableError {}

impl From<std::io::Error> for TableError {
    fn from(e: std::io::Error) -> Self {
        TableError::Io(e)
    }
}

/// One fitted bin.
#[derive(Clone, Debug, PartialEq)]
pub struct BinFit {
    /// The normalised lobe's mixture over `wo` (empty if no sample reached the upper
    /// hemisphere).
    pub mixture: LobeGmm,
    /// ∫ f·cos dω over the upper hemisphere (luminance), estimated from all the bin's samples.
    pub albedo: f32,
    /// Estimated KL divergence (nats) of the mixture from the normalised lobe, on the
    /// validation samples.
    pub kl: f32,
    /// Standard error of `kl`.
    pub kl_se: f32,
}

/// A lobe looked up for a fixed direction: the mixture to sample and its albedo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lobe {
    /// Normalised mixture over `wo` in the [`LambertDisk`] chart (density per steradian).
    pub mixture: LobeGmm,
    /// Interpolated albedo ∫ f·cos dω.
    pub albedo: f32,
}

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

/// A table of lobe mixtures over (roughness row, φ bin, θ bin).
#[derive(Clone, Debug, PartialEq)]
pub struct BsdfTable {
    key: String,
    config: TableConfig,
    /// Index `(row·phi_bins + phi)·theta_bins + theta`.
    bins: Vec<BinFit>,
    /// Pairings between row r and row r + 1, same index with `row < rows − 1`.
    lerps: Vec<Option<MixtureLerp>>,
    /// cos θ at the inner θ bin edges, descending: θ bin of wi = #{edges with cos ≥ wi.z}.
    cos_edges: Vec<f32>,
}

/// The direction `wi` at the centre of θ bin `t` and φ bin `p`.
fn bin_centre(config: &TableConfig, t: usize, p: usize) -> Dir {
    let theta = (t as f32 + 0.5) * FRAC_PI_2 / config.theta_bins as f32;
    let phi = TAU * p as f32 / config.phi_bins as f32;
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    [st * cp, st * sp, ct]
}

impl BsdfTable {
    /// Fits a table to the lobe given by the closures (see the module docs for their meaning),
    /// all bins in parallel. Deterministic: the result depends only on the configuration and
    /// the closures, not on the number of threads.
    pub fn fit<S, E>(config: &TableConfig, sample: S, eval: E) -> Result<BsdfTable, TableError>
    where
        S: Fn(f32, Dir, [f32; 3]) -> Option<(Dir, f32)> + Sync,
        E: Fn(f32, Dir, Dir) -> f32 + Sync,
    {
        config.validate()?;
        let (nt, np, nr) = (config.theta_bins, config.phi_bins, config.roughness.len());
        let bins: Vec<BinFit> = (0..nr * np * nt)
            .into_par_iter()
            .map(|idx| {
                let (t, p, r) = (idx % nt, (idx / nt) % np, idx / (nt * np));
                let wi = bin_centre(config, t, p);
                let rough = config.roughness[r];
                let seed = config.seed ^ (idx as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(17);
                fit_bin(config, seed, |u| sample(rough, wi, u), |wo| eval(rough, wi, wo))
            })
            .collect();
        Ok(Self::assemble(String::new(), config.clone(), bins))
    }

    fn assemble(key: String, config: TableConfig, bins: Vec<BinFit>) -> BsdfTable {
        let (nt, np, nr) = (config.theta_bins, config.phi_bins, config.roughness.len());
        let lerps = (0..nr.saturating_sub(1) * np * nt)
            .map(|idx| MixtureLerp::new(&bins[idx].mixture, &bins[idx + np * nt].mixture))
            .collect();
        let cos_edges = (1..nt).map(|j| (j as f32 * FRAC_PI_2 / nt as f32).cos()).collect();
        BsdfTable { key, config, bins, lerps, cos_edges }
    }

    /// The table with its key set (the material description it was fitted for).
    pub fn with_key(mut self, key: &str) -> Self {
        self.key = key.to_string();
        self
    }

    /// The key (empty unless set by [`BsdfTable::with_key`] or a [`TableStore`]).
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The configuration the table was fitted with.
    pub fn config(&self) -> &TableConfig {
        &self.config
    }

    /// The bin of roughness row `row`, φ bin `phi` and θ bin `theta` (panics if out of range).
    pub fn bin(&self, row: usize, phi: usize, theta: usize) -> &BinFit {
        let c = &self.config;
        assert!(row < c.roughness.len() && phi < c.phi_bins && theta < c.theta_bins);
        &self.bins[(row * c.phi_bins + phi) * c.theta_bins + theta]
    }

    /// All bins, index `(row·phi_bins + phi)·theta_bins + theta`.
    pub fn bins(&self) -> &[BinFit] {
        &self.bins
    }

    /// The direction `wi` at which bin (`phi`, `theta`) was fitted.
    pub fn bin_direction(&self, phi: usize, theta: usize) -> Dir {
        bin_centre(&self.config, theta, phi)
    }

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

    /// The table in the versioned binary format (see [`BsdfTable::from_bytes`]).
    ///
    /// Layout, little endian: the magic `PGBSDFT\0`, the format version (u32), the
    /// configuration, the key (u32 length + UTF-8), then per bin the component count (u8),
    /// albedo, KL and its standard error (f32), and per component the weight, mean and
    /// precision `[xx, xy, yy]` (six f32); last, the FNV-1a 64 checksum of everything before.
    pub fn to_bytes(&self) -> Vec<u8> {
        let c = &self.config;
        let mut w = Vec::with_capacity(64 + self.bins.len() * (13 + 24 * 4));
        w.extend_from_slice(MAGIC);
        put_u32(&mut w, FORMAT_VERSION);
        put_config(&mut w, c);
        put_u32(&mut w, self.key.len() as u32);
        w.extend_from_slice(self.key.as_bytes());
        for b in &self.bins {
            let m = &b.mixture;
            w.push(m.len() as u8);
            put_f32(&mut w, b.albedo);
            put_f32(&mut w, b.kl);
            put_f32(&mut w, b.kl_se);
            for i in 0..m.len() {
                let (mean, prec) = (m.mean(i), m.precision(i));
                for v in [m.weight(i), mean[0], mean[1], prec[0], prec[1], prec[2]] {
                    put_f32(&mut w, v);
                }
            }
        }
        let h = fnv1a64(&w);
        w.extend_from_slice(&h.to_le_bytes());
        w
    }

    /// Reads a table written by [`BsdfTable::to_bytes`]. Refuses (with
    /// [`TableError::Format`]) a wrong magic or version, a checksum mismatch, truncated or
    /// trailing data, an invalid configuration, and any component that is not finite, has a
    /// non-positive weight or a precision that is not positive definite, or a mixture whose
    /// weights do not sum to one.
    pub fn from_bytes(bytes: &[u8]) -> Result<BsdfTable, TableError> {
        let bad = |m: &str| TableError::Format(m.to_string());
        if bytes.len() < MAGIC.len() + 4 + 8 {
            return Err(bad("too short"));
        }
        if &bytes[..MAGIC.len()] != MAGIC {
            return Err(bad("not a BSDF table (bad magic)"));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let version = u32::from_le_bytes(bytes[MAGIC.len()..MAGIC.len() + 4].try_into().map_err(|_| bad("short"))?);
        if version != FORMAT_VERSION {
            return Err(TableError::Format(format!("format version {version}, expected {FORMAT_VERSION}")));
        }
        let stored = u64::from_le_bytes(tail.try_into().map_err(|_| bad("short"))?);
        if fnv1a64(body) != stored {
            return Err(bad("checksum mismatch (corrupt or truncated)"));
        }
        let mut r = Reader { data: body, pos: MAGIC.len() + 4 };
        let config = get_config(&mut r)?;
        config.validate().map_err(|e| TableError::Format(e.to_string()))?;
        let key_len = r.u32()? as usize;
        if key_len > 1 << 16 {
            return Err(bad("key too long"));
        }
        let key = String::from_utf8(r.bytes(key_len)?.to_vec()).map_err(|_| bad("key is not UTF-8"))?;
        let n = config.theta_bins * config.phi_bins * config.roughness.len();
        if n > 1 << 22 {
            return Err(bad("too many bins"));
        }
        let mut bins = Vec::with_capacity(n);
        for _ in 0..n {
            let k = r.u8()? as usize;
            if k > config.max_components {
                return Err(bad("more components than max_components"));
            }
            let (albedo, kl, kl_se) = (r.f32()?, r.f32()?, r.f32()?);
            if !(albedo >= 0.0) || !albedo.is_finite() || !kl.is_finite() || !kl_se.is_finite() {
                return Err(bad("invalid albedo or KL"));
            }
            let mut m = LobeGmm::new();
            let mut sum = 0.0;
            for _ in 0..k {
                let v = [r.f32()?, r.f32()?, r.f32()?, r.f32()?, r.f32()?, r.f32()?];
                if v.iter().any(|x| !x.is_finite()) || !(v[0] > 0.0) || v[0] > 1.0 {
                    return Err(bad("invalid component"));
                }
                m.push_precision(v[0], [v[1], v[2]], [v[3], v[4], v[5]])
                    .ok_or_else(|| bad("precision not positive definite"))?;
                sum += v[0];
            }
            if k > 0 && !((sum - 1.0).abs() < 1e-4) {
                return Err(bad("weights do not sum to one"));
            }
            bins.push(BinFit { mixture: m, albedo, kl, kl_se });
        }
        if r.pos != body.len() {
            return Err(bad("trailing data"));
        }
        Ok(Self::assemble(key, config, bins))
    }

    /// Writes [`BsdfTable::to_bytes`] to `path` (through a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), TableError> {
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, self.to_bytes())?;
        std::fs::rename(&tmp, path).inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })?;
        Ok(())
    }

    /// Reads a table saved by [`BsdfTable::save`].
    pub fn load(path: &Path) -> Result<BsdfTable, TableError> {
        let bytes = std::fs::read(path)?;
        Self::from_bytes(&bytes)
    }
}

// ---------------------------------------------------------------------------------------------
// Fitting one bin.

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

/// A component in f64 covariance form.
#[derive(Clone, Copy, Debug)]
struct G {
    w: f64,
    m: [f64; 2],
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

/// Sum (or maximum) of the lanes by a balanced tree, which the compiler keeps in registers.
#[inline(always)]
fn tree<const L: usize>(v: [f32; L], op: impl Fn(f32, f32) -> f32) -> f32 {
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
    fn new(gs: &[G]) -> Self {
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
        let m = tree(t, |a, b| if a > b { a } else { b });
        (t, m)
    }

    /// The terms e^(t − max) and their sum.
    #[inline(always)]
    fn weights(t: &[f32; L], m: f32) -> ([f32; L], f32) {
        let mut r = [0f32; L];
        for h in 0..L {
            r[h] = fast_exp(t[h] - m);
        }
        (r, tree(r, |a, b| a + b))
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
fn em(data: &Data, init: &[G], iters: usize, tol: f64) -> (Vec<G>, f64) {
    let mut gs: Vec<G> = init.to_vec();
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
            next.push(G { w, m, c });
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
fn e_step<const L: usize>(data: &Data, gs: &[G]) -> ([[f64; 8]; 6], f64) {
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
fn seed_components(data: &Data, k: usize, rng: &mut SplitMix64) -> Vec<G> {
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
        gs.push(G { w: a[0] / total, m, c: cov });
    }
    gs
}

fn to_gs(m: &LobeGmm) -> Vec<G> {
    m.components()
        .map(|c| G {
            w: c.weight as f64,
            m: [c.mean[0] as f64, c.mean[1] as f64],
            c: [c.cov[0] as f64, c.cov[1] as f64, c.cov[2] as f64],
        })
        .collect()
}

/// The f32 mixture of `gs` in canonical form: built by `push_precision` from (weight, mean,
/// precision), exactly as [`BsdfTable::from_bytes`] rebuilds it, so tables round-trip bit for bit.
fn to_mixture(gs: &[G]) -> Option<LobeGmm> {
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
    let e = Eval::<8>::new(&to_gs(q));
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

fn fit_bin(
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
        let (refined, _) = em(&data, &to_gs(&reduced), config.refine_iterations, 0.0);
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

// ---------------------------------------------------------------------------------------------
// Binary format.

const MAGIC: &[u8; 8] = b"PGBSDFT\0";
const FORMAT_VERSION: u32 = 1;

fn fnv1a64(data: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn put_u32(w: &mut Vec<u8>, v: u32) {
    w.extend_from_slice(&v.to_le_bytes());
}

fn put_f32(w: &mut Vec<u8>, v: f32) {
    w.extend_from_slice(&v.to_le_bytes());
}

fn put_config(w: &mut Vec<u8>, c: &TableConfig) {
    for v in [
        c.theta_bins,
        c.phi_bins,
        c.roughness.len(),
        c.max_components,
        c.fit_samples,
        c.validation_samples,
        c.em_iterations,
        c.refine_iterations,
    ] {
        put_u32(w, v as u32);
    }
    w.extend_from_slice(&c.em_tolerance.to_le_bytes());
    put_f32(w, c.kl_tolerance);
    w.extend_from_slice(&c.seed.to_le_bytes());
    for &r in &c.roughness {
        put_f32(w, r);
    }
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn bytes(&mut self, n: usize) -> Result<&[u8], TableError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| TableError::Format("truncated".to_string()))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, TableError> {
        Ok(self.bytes(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, TableError> {
        let b = self.bytes(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, TableError> {
        let b = self.bytes(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn f32(&mut self) -> Result<f32, TableError> {
        Ok(f32::from_bits(self.u32()?))
    }
}

fn get_config(r: &mut Reader) -> Result<TableConfig, TableError> {
    let mut v = [0usize; 8];
    for x in &mut v {
        *x = r.u32()? as usize;
    }
    let em_tolerance = f64::from_bits(r.u64()?);
    let kl_tolerance = r.f32()?;
    let seed = r.u64()?;
    if v[2] > 1024 {
        return Err(TableError::Format("too many roughness rows".to_string()));
    }
    let mut roughness = Vec::with_capacity(v[2]);
    for _ in 0..v[2] {
        roughness.push(r.f32()?);
    }
    Ok(TableConfig {
        theta_bins: v[0],
        phi_bins: v[1],
        roughness,
        max_components: v[3],
        fit_samples: v[4],
        validation_samples: v[5],
        em_iterations: v[6],
        refine_iterations: v[7],
        em_tolerance,
        kl_tolerance,
        seed,
    })
}

// ---------------------------------------------------------------------------------------------
// Cache.

/// Tables by (key, encoded configuration).
type TableMap = HashMap<(String, Vec<u8>), Arc<BsdfTable>>;

/// Where [`TableStore::get_or_fit`] found a table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableSource {
    /// Already in the store's memory.
    Memory,
    /// Read from the store's directory.
    Disk,
    /// Fitted now (and written to the directory, if the store has one).
    Fitted,
}

/// A cache of BSDF tables keyed by a material description and the table configuration: in
/// memory, and optionally as files `<hash>.pgbt` in a directory (a file that is missing,
/// corrupt, or for another key or configuration is refitted and rewritten). Two threads asking
/// for the same missing table at once may both fit it; the results are identical.
#[derive(Debug, Default)]
pub struct TableStore {
    dir: Option<PathBuf>,
    tables: Mutex<TableMap>,
}

impl TableStore {
    /// A store that keeps tables in memory only.
    pub fn in_memory() -> Self {
        TableStore::default()
    }

    /// A store that also keeps tables as files in `dir` (created if needed).
    pub fn with_dir(dir: impl Into<PathBuf>) -> Self {
        TableStore { dir: Some(dir.into()), tables: Mutex::default() }
    }

    /// The file that holds the table of `key` and `config` in `dir`.
    pub fn file_for(dir: &Path, key: &str, config: &TableConfig) -> PathBuf {
        let mut bytes = key.as_bytes().to_vec();
        bytes.push(0);
        put_config(&mut bytes, config);
        dir.join(format!("{:016x}.pgbt", fnv1a64(&bytes)))
    }

    /// The table of the material `key` (any string that determines the closures' lobe, e.g. the
    /// BSDF's type and parameters) under `config`: from memory, else from the directory, else
    /// fitted with the closures (see [`BsdfTable::fit`]) and stored.
    pub fn get_or_fit<S, E>(
        &self,
        key: &str,
        config: &TableConfig,
        sample: S,
        eval: E,
    ) -> Result<(Arc<BsdfTable>, TableSource), TableError>
    where
        S: Fn(f32, Dir, [f32; 3]) -> Option<(Dir, f32)> + Sync,
        E: Fn(f32, Dir, Dir) -> f32 + Sync,
    {
        let mut cfg = Vec::new();
        put_config(&mut cfg, config);
        let id = (key.to_string(), cfg);
        if let Some(t) = self.tables.lock().unwrap_or_else(|e| e.into_inner()).get(&id) {
            return Ok((Arc::clone(t), TableSource::Memory));
        }
        let file = self.dir.as_ref().map(|d| Self::file_for(d, key, config));
        let from_disk =
            file.as_ref().and_then(|f| BsdfTable::load(f).ok()).filter(|t| t.key() == key && t.config() == config);
        let (table, source) = match from_disk {
            Some(t) => (t, TableSource::Disk),
            None => {
                let t = BsdfTable::fit(config, sample, eval)?.with_key(key);
                if let (Some(dir), Some(f)) = (&self.dir, &file) {
                    std::fs::create_dir_all(dir)?;
                    t.save(f)?;
                }
                (t, TableSource::Fitted)
            }
        };
        let table = Arc::new(table);
        self.tables.lock().unwrap_or_else(|e| e.into_inner()).insert(id, Arc::clone(&table));
        Ok((table, source))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::pdf64;
    use std::f64::consts::PI as PI64;
    use std::sync::atomic::{AtomicUsize, Ordering};

    // ---- Test lobes with exact sampling (f·cos / pdf is known in closed form). ----------------

    /// Orthonormal frame (t, b, a) around the unit vector `a`.
    fn frame(a: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let t = if a[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
        let dot = t[0] * a[0] + t[1] * a[1] + t[2] * a[2];
        let t = [t[0] - dot * a[0], t[1] - dot * a[1], t[2] - dot * a[2]];
        let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
        let t = [t[0] / l, t[1] / l, t[2] / l];
        let b = [a[1] * t[2] - a[2] * t[1], a[2] * t[0] - a[0] * t[2], a[0] * t[1] - a[1] * t[0]];
        (t, b)
    }

    fn d64(d: Dir) -> [f64; 3] {
        d.map(|v| v as f64)
    }

    /// The von Mises–Fisher density on the sphere with axis `a` and concentration `k`:
    /// k/(2π(1 − e^{−2k})) · exp(k(cos α − 1)).
    fn vmf_pdf(a: [f64; 3], k: f64, wo: [f64; 3]) -> f64 {
        let c = a[0] * wo[0] + a[1] * wo[1] + a[2] * wo[2];
        k / (2.0 * PI64 * (1.0 - (-2.0 * k).exp())) * (k * (c - 1.0)).exp()
    }

    /// Exact vMF sampling: cos α = 1 + ln(u + (1 − u)e^{−2k})/k, φ uniform.
    fn vmf_sample(a: [f64; 3], k: f64, u: [f32; 2]) -> [f64; 3] {
        let u0 = u[0] as f64;
        let c = (1.0 + (u0 + (1.0 - u0) * (-2.0 * k).exp()).ln() / k).clamp(-1.0, 1.0);
        let s = (1.0 - c * c).max(0.0).sqrt();
        let phi = 2.0 * PI64 * u[1] as f64;
        let (t, b) = frame(a);
        let (x, y) = (s * phi.cos(), s * phi.sin());
        [x * t[0] + y * b[0] + c * a[0], x * t[1] + y * b[1] + c * a[1], x * t[2] + y * b[2] + c * a[2]]
    }

    fn mirror(wi: Dir) -> [f64; 3] {
        [-wi[0] as f64, -wi[1] as f64, wi[2] as f64]
    }

    /// Phong-like lobe around the mirror direction: f·cos(wo) = ρ·vMF_k(wo; mirror(wi)) above
    /// the tangent plane, with k = 2/roughness². Sampling the vMF exactly gives weight ρ, and
    /// no sample (None) below the plane.
    const PHONG_ALBEDO: f64 = 0.8;

    fn phong_k(roughness: f32) -> f64 {
        2.0 / (roughness as f64 * roughness as f64)
    }

    fn phong_sample(r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
        let wo = vmf_sample(mirror(wi), phong_k(r), [u[0], u[1]]);
        (wo[2] > 0.0).then(|| (wo.map(|v| v as f32), PHONG_ALBEDO as f32))
    }

    fn phong_eval(r: f32, wi: Dir, wo: Dir) -> f32 {
        if wo[2] > 0.0 {
            (PHONG_ALBEDO * vmf_pdf(mirror(wi), phong_k(r), d64(wo))) as f32
        } else {
            0.0
        }
    }

    /// Lambertian lobe f·cos = ρ cos θ/π, sampled exactly (cosine-weighted, weight ρ).
    const DIFFUSE_ALBEDO: f32 = 0.7;

    fn cosine_dir(u: [f32; 2]) -> [f64; 3] {
        let r = (u[0] as f64).sqrt();
        let phi = 2.0 * PI64 * u[1] as f64;
        [r * phi.cos(), r * phi.sin(), (1.0 - u[0] as f64).max(0.0).sqrt()]
    }

    fn diffuse_sample(_r: f32, _wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
        let wo = cosine_dir([u[0], u[1]]);
        (wo[2] > 0.0).then(|| (wo.map(|v| v as f32), DIFFUSE_ALBEDO))
    }

    fn diffuse_eval(_r: f32, _wi: Dir, wo: Dir) -> f32 {
        if wo[2] > 0.0 {
            DIFFUSE_ALBEDO * wo[2] / std::f32::consts::PI
        } else {
            0.0
        }
    }

    /// Two lobes: f·cos = 0.24 cos θ/π + 0.56 vMF_k(mirror) (upper hemisphere), sampled by
    /// picking the cosine lobe with probability 0.3; the weight f·cos/pdf is then 0.8 wherever
    /// both are defined.
    fn two_lobe_fcos(r: f32, wi: Dir, wo: [f64; 3]) -> f64 {
        if wo[2] > 0.0 {
            0.24 * wo[2] / PI64 + 0.56 * vmf_pdf(mirror(wi), phong_k(r), wo)
        } else {
            0.0
        }
    }

    fn two_lobe_sample(r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
        let wo = if u[0] < 0.3 {
            cosine_dir([u[0] / 0.3, u[1]])
        } else {
            vmf_sample(mirror(wi), phong_k(r), [(u[0] - 0.3) / 0.7, u[1]])
        };
        if !(wo[2] > 0.0) {
            return None;
        }
        let pdf = 0.3 * wo[2] / PI64 + 0.7 * vmf_pdf(mirror(wi), phong_k(r), wo);
        Some((wo.map(|v| v as f32), (two_lobe_fcos(r, wi, wo) / pdf) as f32))
    }

    fn two_lobe_eval(r: f32, wi: Dir, wo: Dir) -> f32 {
        two_lobe_fcos(r, wi, d64(wo)) as f32
    }

    /// An anisotropic lobe fixed in the tangent frame: a Gaussian in the Lambert chart centred
    /// on the mirror direction with standard deviations (0.25, 0.08) along (x, y), truncated to
    /// the disk: f·cos(wo) = ρ N(chart(wo); chart(mirror), Σ). Sampled exactly in the chart
    /// (weight ρ); samples beyond the disk fail.
    const ANISO_SIGMA: [f64; 2] = [0.25, 0.08];

    fn aniso_mean(wi: Dir) -> [f64; 2] {
        let m = mirror(wi).map(|v| v as f32);
        let p = LambertDisk.to_chart(m).unwrap();
        [p[0] as f64, p[1] as f64]
    }

    fn aniso_density(wi: Dir, p: [f64; 2]) -> f64 {
        let m = aniso_mean(wi);
        let (zx, zy) = ((p[0] - m[0]) / ANISO_SIGMA[0], (p[1] - m[1]) / ANISO_SIGMA[1]);
        (-0.5 * (zx * zx + zy * zy)).exp() / (2.0 * PI64 * ANISO_SIGMA[0] * ANISO_SIGMA[1])
    }

    fn aniso_sample(_r: f32, wi: Dir, u: [f32; 3]) -> Option<(Dir, f32)> {
        let m = aniso_mean(wi);
        let rad = (-2.0 * (1.0 - u[0] as f64).max(1e-300).ln()).sqrt();
        let phi = 2.0 * PI64 * u[1] as f64;
        let p = [(m[0] + ANISO_SIGMA[0] * rad * phi.cos()) as f32, (m[1] + ANISO_SIGMA[1] * rad * phi.sin()) as f32];
        LambertDisk.to_dir(p).filter(|d| d[2] > 0.0).map(|d| (d, 0.6))
    }

    fn aniso_eval(_r: f32, wi: Dir, wo: Dir) -> f32 {
        match LambertDisk.to_chart(wo) {
            Some(p) if wo[2] > 0.0 => (0.6 * aniso_density(wi, [p[0] as f64, p[1] as f64])) as f32,
            _ => 0.0,
        }
    }

    // ---- Independent quadrature over the chart (polar midpoint rule on the disk). -----------

    /// Points of the disk of radius √2 with their areas: a polar midpoint grid, aligned with
    /// the boundary (the horizon), so a lobe cut by the horizon is integrated accurately.
    fn disk_grid(nr: usize, na: usize) -> Vec<([f64; 2], f64)> {
        let rmax = std::f64::consts::SQRT_2;
        let (dr, da) = (rmax / nr as f64, 2.0 * PI64 / na as f64);
        let mut v = Vec::with_capacity(nr * na);
        for i in 0..nr {
            let r = (i as f64 + 0.5) * dr;
            for j in 0..na {
                let a = (j as f64 + 0.5) * da;
                v.push(([r * a.cos(), r * a.sin()], r * dr * da));
            }
        }
        v
    }

    /// The normalised lobe on the grid: (albedo, mean, covariance, ∫ p ln p).
    struct Moments {
        albedo: f64,
        mean: [f64; 2],
        cov: [f64; 3],
        neg_entropy: f64,
    }

    fn lobe_on_grid(grid: &[([f64; 2], f64)], f: &dyn Fn([f64; 2]) -> f64) -> (Vec<f64>, Moments) {
        let vals: Vec<f64> = grid.iter().map(|(p, _)| f(*p)).collect();
        let a: f64 = grid.iter().zip(&vals).map(|((_, da), v)| v * da).sum();
        let (mut m, mut c, mut h) = ([0.0; 2], [0.0; 3], 0.0);
        for ((p, da), v) in grid.iter().zip(&vals) {
            let w = v * da / a;
            m[0] += w * p[0];
            m[1] += w * p[1];
        }
        for ((p, da), v) in grid.iter().zip(&vals) {
            let w = v * da / a;
            let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
            c[0] += w * dx * dx;
            c[1] += w * dx * dy;
            c[2] += w * dy * dy;
            if *v > 0.0 {
                h += w * (v / a).ln();
            }
        }
        (vals, Moments { albedo: a, mean: m, cov: c, neg_entropy: h })
    }

    /// KL(p‖q) by quadrature for a reference mixture q (covariance form, f64 evaluation).
    fn kl_quadrature(grid: &[([f64; 2], f64)], vals: &[f64], mo: &Moments, q: &[Component]) -> f64 {
        let mut cross = 0.0;
        for ((p, da), v) in grid.iter().zip(vals) {
            if *v > 0.0 {
                cross += v / mo.albedo * da * pdf64(q, *p).max(1e-300).ln();
            }
        }
        mo.neg_entropy - cross
    }

    /// KL of the best single Gaussian (the moment match, which minimises KL(p‖·) over
    /// Gaussians): ∫ p ln p + ln 2π + ½ ln det Σ + 1.
    fn kl_moment_match(mo: &Moments) -> f64 {
        let det = mo.cov[0] * mo.cov[2] - mo.cov[1] * mo.cov[1];
        mo.neg_entropy + (2.0 * PI64).ln() + 0.5 * det.ln() + 1.0
    }

    fn moment_component(mo: &Moments, weight: f64) -> Component {
        Component { weight: weight as f32, mean: mo.mean.map(|v| v as f32), cov: mo.cov.map(|v| v as f32) }
    }

    /// KL(p‖q) by Monte Carlo with `n` exact lobe samples (independent of the fit's), with the
    /// quadrature albedo A: the mean over attempts of (w/A)(ln(f/A) − ln q). (estimate, s.e.)
    fn kl_monte_carlo(
        sample: &dyn Fn([f32; 3]) -> Option<(Dir, f32)>,
        eval: &dyn Fn(Dir) -> f32,
        albedo: f64,
        q: &LobeGmm,
        n: usize,
        seed: u64,
    ) -> (f64, f64) {
        let mut rng = chi2::Uniform::new(seed);
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
            let Some((wo, w)) = sample(u) else { continue };
            let f = eval(wo) as f64;
            let lq = q.pdf_dir(&LambertDisk, wo) as f64;
            let t = w as f64 / albedo * ((f / albedo).ln() - lq.max(1e-300).ln());
            s += t;
            s2 += t * t;
        }
        let mean = s / n as f64;
        let var = (s2 / n as f64 - mean * mean) * n as f64 / (n as f64 - 1.0);
        (mean, (var / n as f64).sqrt())
    }

    /// The bound of the KL tests. The fit keeps the first reduced candidate within
    /// `kl_tolerance` of the full K-component EM fit (validation estimates, standard error
    /// `kl_se`), and the full fit maximises the weighted likelihood over a family containing the
    /// reference mixture q_ref (a moment-matched single Gaussian, which minimises KL(p‖·) over
    /// Gaussians, or a per-lobe moment match), so up to estimation error
    /// KL(p‖fit) ≤ KL(p‖q_ref) + tolerance. The estimation error of a maximum-likelihood fit of
    /// d = 6K − 1 free parameters on N samples is ≲ (d + 4√(2d))/(2N) (the χ²_d quantile of
    /// 2N·KL, Wilks); the validation noise of the selection is 3·kl_se; the Monte Carlo
    /// estimate itself gets 3 of its standard errors.
    fn kl_bound(kl_ref: f64, config: &TableConfig, bin: &BinFit, se_test: f64) -> f64 {
        let d = (6 * config.max_components - 1) as f64;
        let n = config.fit_samples as f64;
        kl_ref
            + config.kl_tolerance as f64
            + (d + 4.0 * (2.0 * d).sqrt()) / (2.0 * n)
            + 3.0 * bin.kl_se as f64
            + 3.0 * se_test
    }

    fn small_config(theta_bins: usize, roughness: Vec<f32>) -> TableConfig {
        TableConfig { theta_bins, roughness, fit_samples: 8192, validation_samples: 8192, ..TableConfig::default() }
    }

    fn chart_of(d: [f64; 2]) -> Dir {
        LambertDisk.to_dir([d[0] as f32, d[1] as f32]).unwrap_or([0.0, 0.0, -1.0])
    }

    #[test]
    fn cosine_lobe_fit_is_within_the_bound_and_albedo_is_exact() {
        let config = small_config(6, vec![0.0]);
        let table = BsdfTable::fit(&config, diffuse_sample, diffuse_eval).unwrap();
        let grid = disk_grid(400, 800);
        for t in [0, 2, 5] {
            let wi = table.bin_direction(0, t);
            let bin = table.bin(0, 0, t);
            // Every cosine sample is valid with weight ρ: the estimate is exact.
            assert!((bin.albedo - DIFFUSE_ALBEDO).abs() < 1e-5, "albedo {}", bin.albedo);
            let (_, mo) = lobe_on_grid(&grid, &|p| diffuse_eval(0.0, wi, chart_of(p)) as f64);
            assert!((mo.albedo - DIFFUSE_ALBEDO as f64).abs() < 1e-4, "quadrature albedo {}", mo.albedo);
            let kl_mm = kl_moment_match(&mo);
            let (kl, se) = kl_monte_carlo(
                &|u| diffuse_sample(0.0, wi, u),
                &|wo| diffuse_eval(0.0, wi, wo),
                mo.albedo,
                &bin.mixture,
                100_000,
                77 + t as u64,
            );
            let bound = kl_bound(kl_mm, &config, bin, se);
            println!(
                "cosine θ bin {t}: {} components, KL {kl:.4} ± {se:.4} (validation {:.4}), single Gaussian {kl_mm:.4}, bound {bound:.4}",
                bin.mixture.len(),
                bin.kl
            );
            assert!(kl < bound, "θ bin {t}: KL {kl} ≥ {bound}");
            // The fit's own validation estimate agrees with the independent one.
            assert!((kl - bin.kl as f64).abs() < 4.0 * (se + bin.kl_se as f64) + 1e-3);
        }
    }

    #[test]
    fn phong_lobe_fits_within_the_bound_with_the_right_albedo() {
        let config = small_config(8, vec![0.1, 0.25, 0.5]);
        let table = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
        let grid = disk_grid(1000, 2000);
        for (row, &r) in config.roughness.iter().enumerate() {
            for t in [0, 4, 7] {
                let wi = table.bin_direction(0, t);
                let bin = table.bin(row, 0, t);
                let (_, mo) = lobe_on_grid(&grid, &|p| phong_eval(r, wi, chart_of(p)) as f64);
                // Albedo: ρ × the vMF mass above the tangent plane. At normal incidence it is
                // ρ(1 − e^{−k})/(1 − e^{−2k}) in closed form, elsewhere the quadrature.
                let k = phong_k(r);
                let want = if t == 0 && wi[2] > 0.9999 {
                    PHONG_ALBEDO * (1.0 - (-k).exp()) / (1.0 - (-2.0 * k).exp())
                } else {
                    mo.albedo
                };
                // Binomial error of ρ·(fraction of valid samples) over all the bin's samples.
                let n = (config.fit_samples + config.validation_samples) as f64;
                let pv = (want / PHONG_ALBEDO).min(1.0);
                let sigma = PHONG_ALBEDO * (pv * (1.0 - pv) / n).sqrt();
                assert!(
                    (bin.albedo as f64 - want).abs() < 4.0 * sigma + 2e-3 * want,
                    "r {r}, θ bin {t}: albedo {} vs {want} (σ {sigma})",
                    bin.albedo
                );
                let (kl, se) = kl_monte_carlo(
                    &|u| phong_sample(r, wi, u),
                    &|wo| phong_eval(r, wi, wo),
                    mo.albedo,
                    &bin.mixture,
                    100_000,
                    3 + t as u64,
                );
                let kl_mm = kl_moment_match(&mo);
                let bound = kl_bound(kl_mm, &config, bin, se);
                println!(
                    "phong r {r} θ bin {t}: {} comp., albedo {:.4} ({want:.4}), KL {kl:.4} ± {se:.4}, single Gaussian {kl_mm:.4}, bound {bound:.4}",
                    bin.mixture.len(),
                    bin.albedo
                );
                assert!(kl < bound, "r {r}, θ bin {t}: KL {kl} ≥ {bound}");
            }
        }
    }

    #[test]
    fn two_lobes_are_fitted_with_several_components() {
        let config = small_config(4, vec![0.2]);
        let table = BsdfTable::fit(&config, two_lobe_sample, two_lobe_eval).unwrap();
        let grid = disk_grid(1000, 2000);
        for t in [0, 2] {
            let wi = table.bin_direction(0, t);
            let bin = table.bin(0, 0, t);
            let (vals, mo) = lobe_on_grid(&grid, &|p| two_lobe_eval(0.2, wi, chart_of(p)) as f64);
            // Reference: each lobe's own moment match, weighted by its share of the albedo.
            let (_, md) = lobe_on_grid(&grid, &|p| diffuse_eval(0.0, wi, chart_of(p)) as f64);
            let (_, ms) = lobe_on_grid(&grid, &|p| phong_eval(0.2, wi, chart_of(p)) as f64);
            let (ad, as_) = (0.24 / DIFFUSE_ALBEDO as f64 * md.albedo, 0.56 / PHONG_ALBEDO * ms.albedo);
            let reference = [moment_component(&md, ad / (ad + as_)), moment_component(&ms, as_ / (ad + as_))];
            let kl_ref = kl_quadrature(&grid, &vals, &mo, &reference);
            let kl_mm = kl_moment_match(&mo);
            let (kl, se) = kl_monte_carlo(
                &|u| two_lobe_sample(0.2, wi, u),
                &|wo| two_lobe_eval(0.2, wi, wo),
                mo.albedo,
                &bin.mixture,
                100_000,
                11,
            );
            let bound = kl_bound(kl_ref, &config, bin, se);
            println!(
                "two lobes θ bin {t}: {} comp., KL {kl:.4} ± {se:.4}, per-lobe reference {kl_ref:.4}, single Gaussian {kl_mm:.4}, bound {bound:.4}",
                bin.mixture.len()
            );
            assert!(kl_ref < kl_mm, "the reference should beat one Gaussian");
            assert!(kl < bound, "θ bin {t}: KL {kl} ≥ {bound}");
            // One Gaussian cannot represent two lobes: the criterion must keep more.
            assert!(bin.mixture.len() >= 2);
            assert!(kl < kl_mm - 3.0 * se, "no better than one Gaussian: {kl} vs {kl_mm}");
            assert!((bin.albedo as f64 / mo.albedo - 1.0).abs() < 0.02, "albedo {} vs {}", bin.albedo, mo.albedo);
        }
    }

    #[test]
    fn anisotropic_lobe_with_phi_bins() {
        let config = TableConfig { phi_bins: 8, ..small_config(4, vec![0.0]) };
        let table = BsdfTable::fit(&config, aniso_sample, aniso_eval).unwrap();
        let grid = disk_grid(600, 1200);
        for (p, t) in [(0, 1), (1, 2), (3, 3), (6, 2)] {
            let wi = table.bin_direction(p, t);
            let bin = table.bin(0, p, t);
            let (vals, mo) = lobe_on_grid(&grid, &|x| aniso_eval(0.0, wi, chart_of(x)) as f64);
            // The lobe is a Gaussian G cut by the disk D: KL(p‖G) = −ln P(D), P(D) = A/ρ.
            let m = aniso_mean(wi);
            let g = Component {
                weight: 1.0,
                mean: m.map(|v| v as f32),
                cov: [(ANISO_SIGMA[0] * ANISO_SIGMA[0]) as f32, 0.0, (ANISO_SIGMA[1] * ANISO_SIGMA[1]) as f32],
            };
            let kl_g = kl_quadrature(&grid, &vals, &mo, &[g]);
            assert!((kl_g + (mo.albedo / 0.6).ln()).abs() < 1e-3, "{kl_g} vs −ln P(D) {}", -(mo.albedo / 0.6).ln());
            let (kl, se) = kl_monte_carlo(
                &|u| aniso_sample(0.0, wi, u),
                &|wo| aniso_eval(0.0, wi, wo),
                mo.albedo,
                &bin.mixture,
                100_000,
                5,
            );
            let bound = kl_bound(kl_g.min(kl_moment_match(&mo)), &config, bin, se);
            println!("aniso φ bin {p} θ bin {t}: {} comp., KL {kl:.4} ± {se:.4}, bound {bound:.4}", bin.mixture.len());
            assert!(kl < bound, "φ bin {p}, θ bin {t}: KL {kl} ≥ {bound}");
        }
        // Looking up at a bin centre gives that bin's mixture unrotated (up to the rounding of
        // φ); in between, the nearest bin rotated by the residual angle.
        let wi = table.bin_direction(3, 2);
        let lobe = table.lookup(0.0, wi).unwrap();
        let want = table.bin(0, 3, 2).mixture;
        for i in 0..want.len() {
            for d in 0..2 {
                assert!((lobe.mixture.mean(i)[d] - want.mean(i)[d]).abs() < 1e-5);
            }
        }
    }

    /// Weighted mean direction of a mixture's components (through the chart).
    fn mean_direction(m: &LobeGmm) -> [f64; 3] {
        let mut d = [0.0; 3];
        for c in m.components() {
            let v = LambertDisk.to_dir(c.mean).unwrap_or([0.0; 3]);
            for k in 0..3 {
                d[k] += c.weight as f64 * v[k] as f64;
            }
        }
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|v| v / l)
    }

    #[test]
    fn lookups_follow_the_mirror_direction_and_interpolate_rows() {
        let config = small_config(12, vec![0.1, 0.2, 0.4]);
        let table = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
        // Rotation: at the centre θ = 33.75° of θ bin 4 and any φ, the lookup is the bin's
        // mixture rotated by φ, and the narrow lobe's mixture points to the mirror direction
        // (within 1.5°: the lobe's mean in the chart is not exactly the mirror's chart point).
        let t = 33.75f32.to_radians();
        let bin = table.bin(0, 0, 4).mixture;
        for phi in [0.0f32, 0.7, 2.0, -2.5, 3.1] {
            let wi = [t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos()];
            let lobe = table.lookup(0.1, wi).unwrap();
            let rotated = bin.rotated(phi);
            for (a, b) in lobe.mixture.components().zip(rotated.components()) {
                assert!((a.weight - b.weight).abs() < 1e-6);
                for d in 0..2 {
                    assert!((a.mean[d] - b.mean[d]).abs() < 1e-5, "φ {phi}");
                }
            }
            let m = mean_direction(&lobe.mixture);
            let want = mirror(wi);
            let cos = m[0] * want[0] + m[1] * want[1] + m[2] * want[2];
            assert!(cos > 1.5f64.to_radians().cos(), "φ {phi}: mean direction {m:?} vs mirror {want:?}");
        }
        assert!(table.lookup(0.1, [0.6, 0.0, -0.8]).is_none());
        assert!(table.lookup(0.1, [f32::NAN, 0.0, 1.0]).is_none());
        // Every bin's own direction finds that bin (at φ = 0 no rotation is applied).
        for t in 0..config.theta_bins {
            let lobe = table.lookup(0.2, table.bin_direction(0, t)).unwrap();
            assert_eq!(lobe.mixture, table.bin(1, 0, t).mixture, "θ bin {t}");
        }
        // At the rows themselves the lookup is the row's bin; beyond them it is clamped.
        let wi = table.bin_direction(0, 3);
        for (row, r) in [(0, 0.1f32), (1, 0.2), (2, 0.4), (0, 0.01), (2, 0.9)] {
            let lobe = table.lookup(r, wi).unwrap();
            assert_eq!(lobe.mixture, table.bin(row, 0, 3).mixture.rotated(0.0), "r {r}");
            assert_eq!(lobe.albedo, table.bin(row, 0, 3).albedo);
        }
        // Between rows: a valid, normalised mixture, close to the lobe at that roughness.
        let grid = disk_grid(1000, 2000);
        for (r, lo, hi) in [(0.15f32, 0, 1), (0.3, 1, 2)] {
            let lobe = table.lookup(r, wi).unwrap();
            let m = &lobe.mixture;
            assert!(!m.is_empty() && m.len() <= MAX_LOBE_COMPONENTS);
            let wsum: f32 = (0..m.len()).map(|i| m.weight(i)).sum();
            assert!((wsum - 1.0).abs() < 1e-5);
            for c in m.components() {
                assert!(c.weight > 0.0 && c.cov[0] > 0.0 && c.cov[0] * c.cov[2] - c.cov[1] * c.cov[1] > 0.0);
            }
            // The density integrates to one over the plane (midpoint rule over [−4, 4]², which
            // holds every component's mass: the table's lobes lie within the disk of radius √2).
            let h = 0.004f64;
            let mut mass = 0.0;
            for i in 0..2000 {
                for j in 0..2000 {
                    let p = [-4.0 + (i as f64 + 0.5) * h, -4.0 + (j as f64 + 0.5) * h];
                    mass += m.pdf([p[0] as f32, p[1] as f32]) as f64 * h * h;
                }
            }
            assert!((mass - 1.0).abs() < 1e-3, "r {r}: mass {mass}");
            let (b0, b1) = (table.bin(lo, 0, 3), table.bin(hi, 0, 3));
            let f = (r - config.roughness[lo]) / (config.roughness[hi] - config.roughness[lo]);
            assert!((lobe.albedo - ((1.0 - f) * b0.albedo + f * b1.albedo)).abs() < 1e-6);
            // Interpolating serves an intermediate roughness better than either neighbour row.
            let (_, mo) = lobe_on_grid(&grid, &|p| phong_eval(r, wi, chart_of(p)) as f64);
            let kl_of = |q: &LobeGmm| {
                kl_monte_carlo(&|u| phong_sample(r, wi, u), &|wo| phong_eval(r, wi, wo), mo.albedo, q, 50_000, 8)
            };
            let (kl_i, se_i) = kl_of(m);
            let (kl_0, _) = kl_of(&b0.mixture);
            let (kl_1, _) = kl_of(&b1.mixture);
            println!("r {r}: KL interpolated {kl_i:.4} ± {se_i:.4}, rows {kl_0:.4} / {kl_1:.4}");
            assert!(kl_i < kl_0.min(kl_1), "r {r}: interpolation no better than a row");
        }
        // Continuity: just past a row (t = 1e−3 of the way to the next) the mixture is close to
        // the row's in total variation, ∫|a − b| = E_b|1 − a/b| (Monte Carlo over samples of b).
        let near = table.lookup(0.1 + 1e-4, wi).unwrap().mixture;
        let row = table.bin(0, 0, 3).mixture;
        let mut rng = chi2::Uniform::new(4);
        let n = 20_000;
        let tv: f64 = (0..n)
            .filter_map(|_| row.sample([rng.next_f32(), rng.next_f32(), rng.next_f32()]))
            .map(|p| (1.0 - near.pdf(p) as f64 / row.pdf(p) as f64).abs())
            .sum::<f64>()
            / n as f64;
        assert!(tv < 5e-3, "total variation {tv}");
    }

    #[test]
    fn chi2_sampling_looked_up_mixtures() {
        let phong = BsdfTable::fit(&small_config(6, vec![0.15, 0.3]), phong_sample, phong_eval).unwrap();
        let diffuse = BsdfTable::fit(&small_config(3, vec![0.0]), diffuse_sample, diffuse_eval).unwrap();
        let aniso =
            BsdfTable::fit(&TableConfig { phi_bins: 6, ..small_config(3, vec![0.0]) }, aniso_sample, aniso_eval)
                .unwrap();
        let t = 50f32.to_radians();
        let wi = [t.sin() * 1.3f32.cos(), t.sin() * 1.3f32.sin(), t.cos()];
        let cases = [
            ("phong interpolated, rotated", phong.lookup(0.2, wi).unwrap().mixture),
            ("diffuse", diffuse.lookup(0.0, wi).unwrap().mixture),
            ("anisotropic, residual rotation", aniso.lookup(0.0, wi).unwrap().mixture),
        ];
        for (name, m) in cases {
            let cfg = chi2::Config { res_x: 80, res_y: 40, test_count: 3, ..chi2::Config::default() };
            let r =
                chi2::test_directions(&cfg, |u| m.sample_dir(&LambertDisk, u), |d| m.pdf_dir(&LambertDisk, d) as f64)
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
            println!("{name}: {} components, valid fraction {:.4}", m.len(), r.valid_fraction);
            assert!(r.valid_fraction > 0.8, "{name}");
        }
    }

    #[test]
    fn mixture_lerp_interpolates_between_valid_endpoints() {
        let a = LobeGmm::from_components(&[
            Component { weight: 0.5, mean: [0.2, 0.1], cov: [0.02, 0.005, 0.01] },
            Component { weight: 0.3, mean: [-0.4, 0.3], cov: [0.05, 0.0, 0.05] },
            Component { weight: 0.2, mean: [0.0, -0.6], cov: [0.01, -0.002, 0.03] },
        ])
        .unwrap();
        let b = LobeGmm::from_components(&[
            Component { weight: 0.6, mean: [0.25, 0.15], cov: [0.03, 0.004, 0.02] },
            Component { weight: 0.4, mean: [-0.3, 0.2], cov: [0.08, 0.01, 0.06] },
        ])
        .unwrap();
        for (x, y) in [(a, b), (b, a)] {
            let l = MixtureLerp::new(&x, &y).unwrap();
            assert_eq!(l.len(), 3);
            let mut rng = chi2::Uniform::new(1);
            for _ in 0..2000 {
                let p = [rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 2.0 - 1.0];
                for (t, want) in [(0.0, x.pdf(p)), (1.0, y.pdf(p))] {
                    let got = l.at(t).pdf(p);
                    assert!((got - want).abs() <= 1e-5 * want + 1e-7, "t {t}: {got} vs {want}");
                }
            }
            for t in [0.1f32, 0.5, 0.9] {
                let m = l.at(t);
                let w: f32 = (0..m.len()).map(|i| m.weight(i)).sum();
                assert!((w - 1.0).abs() < 1e-6);
                for c in m.components() {
                    assert!(c.cov[0] > 0.0 && c.cov[0] * c.cov[2] - c.cov[1] * c.cov[1] > 0.0);
                }
            }
            // The nearest components are paired: the two lobes near (0.2, 0.1) travel together.
            let half = l.at(0.5);
            assert!(half.components().any(|c| (c.mean[0] - 0.225).abs() < 1e-4 && (c.mean[1] - 0.125).abs() < 1e-4));
        }
        assert!(MixtureLerp::new(&LobeGmm::new(), &a).is_none());
    }

    #[test]
    fn fitting_is_deterministic_and_independent_of_threads() {
        let config = TableConfig { fit_samples: 2048, validation_samples: 1024, ..small_config(3, vec![0.2, 0.4]) };
        let a = BsdfTable::fit(&config, phong_sample, phong_eval).unwrap();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let b = pool.install(|| BsdfTable::fit(&config, phong_sample, phong_eval).unwrap());
        assert_eq!(a, b);
        let c = BsdfTable::fit(&TableConfig { seed: 1, ..config.clone() }, phong_sample, phong_eval).unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn invalid_configurations_are_refused() {
        let ok = TableConfig::default();
        for bad in [
            TableConfig { theta_bins: 0, ..ok.clone() },
            TableConfig { phi_bins: 5000, ..ok.clone() },
            TableConfig { roughness: vec![], ..ok.clone() },
            TableConfig { roughness: vec![0.2, 0.1], ..ok.clone() },
            TableConfig { roughness: vec![0.1, f32::NAN], ..ok.clone() },
            TableConfig { max_components: 9, ..ok.clone() },
            TableConfig { max_components: 0, ..ok.clone() },
            TableConfig { fit_samples: 3, ..ok.clone() },
            TableConfig { em_iterations: 0, ..ok.clone() },
            TableConfig { kl_tolerance: -1.0, ..ok.clone() },
        ] {
            assert!(matches!(BsdfTable::fit(&bad, phong_sample, phong_eval), Err(TableError::Config(_))), "{bad:?}");
        }
    }

    #[test]
    fn a_lobe_without_upper_mass_gives_empty_bins() {
        // Pure transmission: every sample below the tangent plane.
        let config = TableConfig { fit_samples: 256, validation_samples: 256, ..small_config(2, vec![0.0]) };
        let table = BsdfTable::fit(&config, |_, _, u| Some(([0.0, 0.6, -0.8], 1.0 + u[0])), |_, _, _| 0.0).unwrap();
        assert!(table.bins().iter().all(|b| b.mixture.is_empty() && b.albedo == 0.0));
        assert!(table.lookup(0.0, [0.0, 0.0, 1.0]).is_none());
        // Failed samples count in the albedo: half the attempts fail here.
        let table = BsdfTable::fit(
            &config,
            |r, wi, u| if u[2] < 0.5 { diffuse_sample(r, wi, u) } else { None },
            |r, wi, wo| 0.5 * diffuse_eval(r, wi, wo),
        )
        .unwrap();
        let a = table.bin(0, 0, 0).albedo;
        // Binomial: 512 attempts, success 1/2, weight 0.7: σ = 0.7·√(1/4/512) ≈ 0.015.
        assert!((a - 0.35).abs() < 0.06, "{a}");
    }

    fn tiny_table() -> BsdfTable {
        let config = TableConfig { fit_samples: 1024, validation_samples: 512, ..small_config(3, vec![0.2, 0.3]) };
        BsdfTable::fit(&config, two_lobe_sample, two_lobe_eval).unwrap().with_key("two-lobe r=0.2..0.3")
    }

    /// Recomputes the trailing checksum after an edit, so that the other checks are reached.
    fn reseal(mut bytes: Vec<u8>) -> Vec<u8> {
        let n = bytes.len() - 8;
        let h = fnv1a64(&bytes[..n]);
        bytes[n..].copy_from_slice(&h.to_le_bytes());
        bytes
    }

    #[test]
    fn tables_round_trip_and_corrupt_data_is_refused() {
        let table = tiny_table();
        let bytes = table.to_bytes();
        let back = BsdfTable::from_bytes(&bytes).unwrap();
        assert_eq!(back, table);
        assert_eq!(back.key(), "two-lobe r=0.2..0.3");
        // Every truncation is refused.
        for n in 0..bytes.len() {
            assert!(BsdfTable::from_bytes(&bytes[..n]).is_err(), "truncated to {n}");
        }
        // Any flipped bit is caught by the checksum.
        for i in (0..bytes.len()).step_by(7) {
            let mut b = bytes.clone();
            b[i] ^= 0x10;
            assert!(matches!(BsdfTable::from_bytes(&b), Err(TableError::Format(_))), "byte {i}");
        }
        // Trailing data, another version, a bad magic: refused even with a valid checksum.
        let mut longer = bytes.clone();
        longer.insert(bytes.len() - 8, 0);
        assert!(BsdfTable::from_bytes(&reseal(longer)).is_err());
        let mut v2 = bytes.clone();
        v2[8] = 2;
        let e = BsdfTable::from_bytes(&reseal(v2)).unwrap_err();
        assert!(e.to_string().contains("version"), "{e}");
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(BsdfTable::from_bytes(&magic).is_err());
        // A component with a non-positive-definite precision, resealed: refused on validation.
        let first_bin = 8 + 4 + 8 * 4 + 8 + 4 + 8 + 4 * 2 + 4 + table.key().len();
        assert!(bytes[first_bin] > 0, "the first bin has components");
        let mut bad = bytes.clone();
        let prec_xx = first_bin + 1 + 12 + 12;
        bad[prec_xx..prec_xx + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
        let e = BsdfTable::from_bytes(&reseal(bad)).unwrap_err();
        assert!(e.to_string().contains("positive definite"), "{e}");
        // Through a file.
        let dir = std::env::temp_dir().join(format!("pathguide-bsdftable-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("t.pgbt");
        table.save(&f).unwrap();
        assert_eq!(BsdfTable::load(&f).unwrap(), table);
        assert!(matches!(BsdfTable::load(&dir.join("missing.pgbt")), Err(TableError::Io(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_store_caches_in_memory_and_on_disk() {
        let dir = std::env::temp_dir().join(format!("pathguide-bsdfstore-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let fits = AtomicUsize::new(0);
        let config = TableConfig { fit_samples: 512, validation_samples: 256, ..small_config(2, vec![0.2]) };
        let sample = |r: f32, wi: Dir, u: [f32; 3]| {
            fits.fetch_add(1, Ordering::Relaxed);
            phong_sample(r, wi, u)
        };
        let store = TableStore::with_dir(&dir);
        let (a, s) = store.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
        assert_eq!(s, TableSource::Fitted);
        let calls = fits.load(Ordering::Relaxed);
        assert!(calls > 0);
        let (b, s) = store.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
        assert_eq!(s, TableSource::Memory);
        assert!(Arc::ptr_eq(&a, &b));
        // A new store (a new process) reads the file: no sampling.
        let store2 = TableStore::with_dir(&dir);
        let (c, s) = store2.get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
        assert_eq!(s, TableSource::Disk);
        assert_eq!(*c, *a);
        assert_eq!(fits.load(Ordering::Relaxed), calls);
        // Another key or configuration is another table.
        let (_, s) = store2.get_or_fit("phong r=0.3", &config, sample, phong_eval).unwrap();
        assert_eq!(s, TableSource::Fitted);
        let other = TableConfig { seed: 9, ..config.clone() };
        assert_ne!(
            TableStore::file_for(&dir, "phong r=0.2", &config),
            TableStore::file_for(&dir, "phong r=0.2", &other)
        );
        // A corrupt file is refitted and rewritten.
        let f = TableStore::file_for(&dir, "phong r=0.2", &config);
        let mut bytes = std::fs::read(&f).unwrap();
        let n = bytes.len() / 2;
        bytes[n] ^= 1;
        std::fs::write(&f, &bytes).unwrap();
        let (d, s) = TableStore::with_dir(&dir).get_or_fit("phong r=0.2", &config, sample, phong_eval).unwrap();
        assert_eq!(s, TableSource::Fitted);
        assert_eq!(*d, *a);
        assert_eq!(BsdfTable::load(&f).unwrap(), *a);
        // In memory only.
        let mem = TableStore::in_memory();
        assert_eq!(mem.get_or_fit("x", &config, sample, phong_eval).unwrap().1, TableSource::Fitted);
        assert_eq!(mem.get_or_fit("x", &config, sample, phong_eval).unwrap().1, TableSource::Memory);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
