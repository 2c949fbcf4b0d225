//! Weighted stepwise (on-line) EM with MAP regularisation, as in Vorba et al.'s code.
//!
//! This follows LibImportance (`em/stepwise_emsse.h`, `gaussian/gaussian_stepwise_emsse.h`,
//! `gaussian/gaussiansse.h`, `gaussian/gaussianfactorysse.h`). Data are weighted points of a
//! chart's plane (a particle's chart position and its flux or importance). For every sample, in
//! order, with k the number of samples the distribution has seen so far:
//!
//! ```text
//! η   = (k + 1)^(−α)                                    α = 0.7
//! γ_h = π_h N(x|μ_h,Σ_h) / Σ_l π_l N(x|μ_l,Σ_l)         (E-step posterior)
//! W̄   ← (1−η) W̄ + η w                                  (running mean of the weights)
//! S0_h ← (1−η) S0_h + η w γ_h;  S1_h ← … η w γ_h x;  S2_h ← … η w γ_h x xᵀ
//! k ← k + 1;  every 10 samples: M-step for all components
//! ```
//!
//! and the MAP M-step, with n = min(k, dataset size) and K the number of components:
//!
//! ```text
//! μ_h = S1_h / S0_h
//! D_h = S2_h − S1_h μ_hᵀ − μ_h S1_hᵀ + S0_h μ_h μ_hᵀ
//! Σ_h = (b·I + n·D_h/W̄) / (a + n·S0_h/W̄)               a = 1e−2, b = 5e−4
//! π_h = (n·S0_h/W̄ + v) / (n + K·v)                      v = 1e−2
//! ```
//!
//! with means and covariances updated only where `S0_h > FLT_MIN`, and a covariance whose
//! determinant falls below 1e−12 is reset to 0.1·I.
//!
//! [`EmState::fit_batch`] is Vorba's `stepwiseStaticEM` for a new distribution: a random
//! initialisation (`randomInit`: means uniform over the domain, covariance 0.1·I, weights 1/K),
//! then the same per-sample recursion swept repeatedly over the batch (k keeps growing across
//! sweeps) until the weighted log-likelihood changes by a relative 1e−3 or 250 sweeps have run;
//! n is capped by the batch size. [`EmState::update`] is Vorba's `stepwiseEM` for later passes:
//! one sweep over new samples that continues the same sufficient statistics and count k (never
//! reinitialising), with n = k as in the code (the progressive path sets no dataset size).
//!
//! **Units.** Vorba's constants (b, the initial and reset covariance 0.1·I, the determinant
//! threshold) are in units of his unit-square chart, of area 1. [`EmConfig::for_chart`] scales
//! them by the chart's area A (A = 1 for [`crate::ConcentricSquare`], so the constants are
//! Vorba's exactly; A = 2π for [`crate::LambertDisk`]): covariances by A, determinants by A²,
//! so that the prior and the guards mean the same solid angle in every equal-area chart.
//!
//! Deviations from the code, for robustness; they matter only for points far from every
//! component, invalid input, or components that receive no data:
//! * posteriors are computed in log space (log-sum-exp); the code's ratio of f32 densities is
//!   0/0 for a point far from every component;
//! * samples with a non-finite point or a negative or non-finite weight are skipped;
//! * masking applies to means and covariances only: every weight takes the MAP update, which is
//!   defined for S0 = 0 (it decays to v/(n + K·v)) and keeps Σ_h π_h = 1 since Σ_h S0_h = W̄
//!   (the code also keeps a masked weight, leaving the weights un-normalised); the weights are
//!   then renormalised against rounding;
//! * a masked component keeps its mean and covariance exactly (the code's SIMD blend keeps the
//!   stored *precision* matrix and then inverts it again in `init()`);
//! * Vorba's `statsGamma_w` statistic is not kept: it is unused by the MAP update;
//! * random restarts are not offered (Vorba's default `nRandomRestarts` is 0).

use crate::chart::{Chart, ConcentricSquare, Domain, Point};
use crate::gmm::{fast_exp, fast_ln, Gmm, MAX_COMPONENTS};
use crate::simd::F4;
use splitmix::SplitMix64;

/// A weighted point of a chart's plane: a training particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Chart position.
    pub point: Point,
    /// Weight (flux or importance), non-negative.
    pub weight: f32,
}

impl Sample {
    /// The sample of a particle arriving from the unit direction `d` (local frame, pointing away
    /// from the surface), or `None` if `d` is below the tangent plane.
    pub fn from_dir(chart: &impl Chart, d: crate::chart::Dir, weight: f32) -> Option<Sample> {
        chart.to_chart(d).map(|point| Sample { point, weight })
    }
}

/// Parameters of the stepwise EM. [`Default`] is Vorba's configuration in his unit-square chart.
#[derive(Clone, Debug, PartialEq)]
pub struct EmConfig {
    /// Number of components K (1..=8 = `MAX_COMPONENTS`; Vorba: `nMaxComponents` = 8).
    pub components: usize,
    /// Step-size exponent α of η = (k+1)^−α, in (0.5, 1] (Vorba: 0.7).
    pub alpha: f32,
    /// Samples between M-steps (Vorba: `batchSize` = 10).
    pub batch_size: u32,
    /// Prior strength a of the covariance (Vorba: `PRIOR_A` = 1e−2).
    pub prior_a: f32,
    /// Prior scale b of the covariance, b·I (Vorba: `PRIOR_B` = 5e−4, unit square).
    pub prior_b: f32,
    /// Dirichlet pseudo-count v of the weights (Vorba: `PRIOR_V` = 1e−2).
    pub prior_v: f32,
    /// A covariance with a smaller determinant is reset (Vorba: `MIN_DETERMINANT` = 1e−12).
    pub min_determinant: f32,
    /// Variance of the random initialisation and of the reset covariance (Vorba: 0.1).
    pub init_variance: f32,
    /// Relative change of the log-likelihood that ends a batch fit (Vorba: 1e−3).
    pub tolerance: f32,
    /// Maximum number of sweeps of a batch fit (Vorba: `nMaxEMIter` = 250).
    pub max_sweeps: u32,
    /// Domain over which the random initialisation draws the means (Vorba: the unit square).
    pub domain: Domain,
}

impl Default for EmConfig {
    fn default() -> Self {
        EmConfig {
            components: 8,
            alpha: 0.7,
            batch_size: 10,
            prior_a: 1e-2,
            prior_b: 5e-4,
            prior_v: 1e-2,
            min_determinant: 1e-12,
            init_variance: 0.1,
            tolerance: 1e-3,
            max_sweeps: 250,
            domain: ConcentricSquare.domain(),
        }
    }
}

impl EmConfig {
    /// Vorba's configuration transferred to `chart`: the domain is the chart's, and the
    /// constants with units of area are scaled by the chart's area (see the module docs).
    pub fn for_chart(chart: &impl Chart) -> Self {
        let domain = chart.domain();
        let area = domain.area();
        let d = EmConfig::default();
        EmConfig {
            prior_b: d.prior_b * area,
            init_variance: d.init_variance * area,
            min_determinant: d.min_determinant * area * area,
            domain,
            ..d
        }
    }
}

/// Result of a batch fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitInfo {
    /// Sweeps over the batch.
    pub sweeps: u32,
    /// Weighted log-likelihood Σ w ln p(x) of the batch under the final mixture.
    pub log_likelihood: f64,
    /// Samples of the batch that were used (valid ones).
    pub samples: usize,
}

/// Groups of four lanes over the components.
const GROUPS: usize = MAX_COMPONENTS / 4;

/// Lanes `4g .. 4g + 4` of `a`.
#[inline(always)]
fn lanes(a: &[f32; MAX_COMPONENTS], g: usize) -> F4 {
    let o = g * 4;
    F4::new([a[o], a[o + 1], a[o + 2], a[o + 3]])
}

/// The state of one distribution's stepwise EM: the mixture and its sufficient statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct EmState {
    config: EmConfig,
    mixture: Gmm,
    log_weight: [f32; MAX_COMPONENTS],
    s0: [f32; MAX_COMPONENTS],
    s1x: [f32; MAX_COMPONENTS],
    s1y: [f32; MAX_COMPONENTS],
    s2xx: [f32; MAX_COMPONENTS],
    s2xy: [f32; MAX_COMPONENTS],
    s2yy: [f32; MAX_COMPONENTS],
    mean_weight: f32,
    k: u64,
    n_cap: u64,
    rng: SplitMix64,
}

impl EmState {
    /// A new state with a random initial mixture (Vorba's `randomInit`), deterministic given
    /// `seed`, and empty statistics. Out-of-range settings are clamped: K to 1..=8, α to
    /// (0.5, 1] (0.7 if not finite), the batch size to ≥ 1.
    pub fn new(config: EmConfig, seed: u64) -> Self {
        let mut config = config;
        config.components = config.components.clamp(1, MAX_COMPONENTS);
        config.alpha = if config.alpha.is_finite() { config.alpha.clamp(0.500_001, 1.0) } else { 0.7 };
        config.batch_size = config.batch_size.max(1);
        if !(config.init_variance > 0.0) || !config.init_variance.is_finite() {
            config.init_variance = EmConfig::default().init_variance * config.domain.area().max(f32::MIN_POSITIVE);
        }
        let mut s = EmState {
            config,
            mixture: Gmm::new(),
            log_weight: [0.0; MAX_COMPONENTS],
            s0: [0.0; MAX_COMPONENTS],
            s1x: [0.0; MAX_COMPONENTS],
            s1y: [0.0; MAX_COMPONENTS],
            s2xx: [0.0; MAX_COMPONENTS],
            s2xy: [0.0; MAX_COMPONENTS],
            s2yy: [0.0; MAX_COMPONENTS],
            mean_weight: 0.0,
            k: 0,
            n_cap: u64::MAX,
            rng: SplitMix64::new(seed),
        };
        s.random_init();
        s
    }

    /// A new state starting from a given mixture (its component count overrides
    /// `config.components`), with empty statistics. `None` for an empty mixture.
    pub fn from_mixture(config: EmConfig, mixture: &Gmm, seed: u64) -> Option<Self> {
        if mixture.is_empty() {
            return None;
        }
        let mut s = EmState::new(EmConfig { components: mixture.len(), ..config }, seed);
        s.mixture = *mixture;
        s.refresh_log_weights();
        Some(s)
    }

    /// The current mixture.
    #[inline]
    pub fn mixture(&self) -> &Gmm {
        &self.mixture
    }

    /// The configuration in use (after clamping).
    #[inline]
    pub fn config(&self) -> &EmConfig {
        &self.config
    }

    /// Number of samples the statistics have absorbed (k).
    #[inline]
    pub fn samples_seen(&self) -> u64 {
        self.k
    }

    /// Running mean W̄ of the absorbed weights.
    #[inline]
    pub fn mean_weight(&self) -> f32 {
        self.mean_weight
    }

    /// Fits a new distribution to a batch (Vorba's `stepwiseStaticEM`): draws a fresh random
    /// initial mixture from this state's generator, clears the statistics, and sweeps the
    /// per-sample recursion over the batch until the relative change of the weighted
    /// log-likelihood is below `tolerance` or `max_sweeps` sweeps have run. An empty batch (or
    /// one of zero total weight) leaves the random initialisation, as the code does for
    /// undersampled records.
    pub fn fit_batch(&mut self, samples: &[Sample]) -> FitInfo {
        self.random_init();
        let valid = samples.iter().filter(|s| is_valid(s)).count();
        let total: f64 = samples.iter().filter(|s| is_valid(s)).map(|s| s.weight as f64).sum();
        if valid == 0 || !(total > 0.0) {
            return FitInfo { sweeps: 0, log_likelihood: 0.0, samples: 0 };
        }
        self.n_cap = valid as u64;
        let mut curr = -f64::MAX;
        let mut sweeps = 0;
        loop {
            sweeps += 1;
            let prev = curr;
            for s in samples {
                self.step(s);
            }
            curr = self.log_likelihood(samples);
            // Vorba's test: continue while |prev/curr − 1| ≥ tolerance (NaN stops).
            if !((prev / curr - 1.0).abs() >= self.config.tolerance as f64) || sweeps >= self.config.max_sweeps {
                break;
            }
        }
        self.n_cap = u64::MAX;
        FitInfo { sweeps, log_likelihood: curr, samples: valid }
    }

    /// Continues the statistics with new samples, one sweep (Vorba's `stepwiseEM` on a later
    /// pass), with n = k in the M-step. On a state fresh from [`EmState::new`] this is Vorba's
    /// pure on-line mode (`isPureOnline`). Returns the number of samples used.
    pub fn update(&mut self, samples: &[Sample]) -> usize {
        samples.iter().filter(|s| self.step(s)).count()
    }

    /// Weighted log-likelihood Σ w ln p(x) of valid samples under the current mixture.
    pub fn log_likelihood(&self, samples: &[Sample]) -> f64 {
        samples.iter().filter(|s| is_valid(s)).map(|s| s.weight as f64 * self.mixture.log_pdf(s.point) as f64).sum()
    }

    fn random_init(&mut self) {
        let kc = self.config.components;
        let mut m = Gmm::new();
        let v = self.config.init_variance;
        let prec = [1.0 / v, 0.0, 1.0 / v];
        for _ in 0..kc {
            let u = [self.rng.next_f32(), self.rng.next_f32()];
            let mean = self.config.domain.uniform(u);
            // Cannot fail: the capacity is MAX_COMPONENTS ≥ K and init_variance > 0 (checked in `new`).
            let pushed = m.push_precision(1.0 / kc as f32, mean, prec);
            debug_assert!(pushed.is_some());
        }
        self.mixture = m;
        self.refresh_log_weights();
        self.s0 = [0.0; MAX_COMPONENTS];
        self.s1x = [0.0; MAX_COMPONENTS];
        self.s1y = [0.0; MAX_COMPONENTS];
        self.s2xx = [0.0; MAX_COMPONENTS];
        self.s2xy = [0.0; MAX_COMPONENTS];
        self.s2yy = [0.0; MAX_COMPONENTS];
        self.mean_weight = 0.0;
        self.k = 0;
        self.n_cap = u64::MAX;
    }

    fn refresh_log_weights(&mut self) {
        for h in 0..self.mixture.len() {
            let w = self.mixture.weight(h);
            self.log_weight[h] = if w >= f32::MIN_POSITIVE { fast_ln(w) } else { w.ln() };
        }
    }

    /// One sample of the recursion; `false` if the sample was skipped.
    #[inline]
    fn step(&mut self, s: &Sample) -> bool {
        if !is_valid(s) {
            return false;
        }
        let kc = self.mixture.len();
        let x = s.point;
        // E-step in log space, four components at a time (lanes past K are masked to −∞).
        let m = &self.mixture;
        let (px, py) = (F4::splat(x[0]), F4::splat(x[1]));
        let (two, half) = (F4::splat(2.0), F4::splat(0.5));
        let mut log_post = [F4::splat(f32::NEG_INFINITY); GROUPS];
        let mut max = f32::NEG_INFINITY;
        for g in 0..kc.div_ceil(4) {
            let dx = px - lanes(&m.mean_x, g);
            let dy = py - lanes(&m.mean_y, g);
            let q =
                lanes(&m.prec_xx, g) * dx * dx + two * lanes(&m.prec_xy, g) * dx * dy + lanes(&m.prec_yy, g) * dy * dy;
            let lp = lanes(&self.log_weight, g) + lanes(&m.log_norm, g) - half * q;
            let used = F4::new(std::array::from_fn(|l| (g * 4 + l) as f32)).lt(F4::splat(kc as f32));
            let lp = F4::select(used, lp, F4::splat(f32::NEG_INFINITY));
            for v in lp.to_array() {
                max = max.max(v);
            }
            log_post[g] = lp;
        }
        if !max.is_finite() {
            return false;
        }
        let mut post = [F4::splat(0.0); GROUPS];
        let mut denom = F4::splat(0.0);
        for g in 0..kc.div_ceil(4) {
            post[g] = (log_post[g] - F4::splat(max)).exp();
            denom = denom + post[g];
        }
        let inv_denom = 1.0 / denom.sum();
        let eta = fast_exp(-self.config.alpha * fast_ln((self.k + 1) as f32));
        let keep = 1.0 - eta;
        let w = s.weight;
        self.mean_weight = keep * self.mean_weight + eta * w;
        let (xx, xy, yy) = (x[0] * x[0], x[0] * x[1], x[1] * x[1]);
        let (keep4, scale) = (F4::splat(keep), F4::splat(eta * w * inv_denom));
        for g in 0..kc.div_ceil(4) {
            let b = scale * post[g];
            let update = |stat: &mut [f32; MAX_COMPONENTS], v: f32| {
                let new = keep4 * lanes(stat, g) + b * F4::splat(v);
                stat[g * 4..g * 4 + 4].copy_from_slice(&new.to_array());
            };
            update(&mut self.s0, 1.0);
            update(&mut self.s1x, x[0]);
            update(&mut self.s1y, x[1]);
            update(&mut self.s2xx, xx);
            update(&mut self.s2xy, xy);
            update(&mut self.s2yy, yy);
        }
        self.k += 1;
        if self.k.is_multiple_of(self.config.batch_size as u64) {
            self.m_step();
        }
        true
    }

    /// The MAP M-step for all components.
    fn m_step(&mut self) {
        if !(self.mean_weight > f32::MIN_POSITIVE) {
            return;
        }
        let c = &self.config;
        let kc = self.mixture.len();
        let n = self.k.min(self.n_cap) as f32;
        let inv_w = 1.0 / self.mean_weight;
        let (a, b, v) = (c.prior_a, c.prior_b, c.prior_v);
        let reset = [c.init_variance, 0.0, c.init_variance];
        let weight_denom = n + kc as f32 * v;
        for h in 0..kc {
            let s0 = self.s0[h];
            // The weight's MAP update is defined for any S0 ≥ 0 (it decays to v/(n + K·v)).
            let weight = (n * s0 * inv_w + v) / weight_denom;
            if !(s0 > f32::MIN_POSITIVE) {
                // Masked: mean and covariance stay as they are.
                if weight.is_finite() {
                    self.mixture.set_weight(h, weight);
                }
                continue;
            }
            let (mx, my) = (self.s1x[h] / s0, self.s1y[h] / s0);
            let dxx = self.s2xx[h] - 2.0 * self.s1x[h] * mx + s0 * mx * mx;
            let dxy = self.s2xy[h] - self.s1x[h] * my - self.s1y[h] * mx + s0 * mx * my;
            let dyy = self.s2yy[h] - 2.0 * self.s1y[h] * my + s0 * my * my;
            let inv_den = 1.0 / (a + n * s0 * inv_w);
            let cov = [(b + n * dxx * inv_w) * inv_den, n * dxy * inv_w * inv_den, (b + n * dyy * inv_w) * inv_den];
            let det = cov[0] * cov[2] - cov[1] * cov[1];
            let mean = [mx, my];
            if !mean[0].is_finite() || !mean[1].is_finite() || !weight.is_finite() {
                continue;
            }
            // Degenerate (or non-positive-definite through rounding): reset to init_variance·I.
            if !(det >= c.min_determinant) || !self.mixture.set_covariance(h, weight, mean, cov) {
                self.mixture.set_covariance(h, weight, mean, reset);
            }
        }
        if !self.mixture.normalize() {
            for h in 0..kc {
                self.mixture.set_weight(h, 1.0 / kc as f32);
            }
        }
        self.refresh_log_weights();
    }
}

/// The complete dynamic state of an [`EmState`] (everything but its configuration), as plain
/// data for persistence.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EmRaw {
    pub mixture: Gmm,
    pub log_weight: [f32; MAX_COMPONENTS],
    pub s0: [f32; MAX_COMPONENTS],
    pub s1x: [f32; MAX_COMPONENTS],
    pub s1y: [f32; MAX_COMPONENTS],
    pub s2xx: [f32; MAX_COMPONENTS],
    pub s2xy: [f32; MAX_COMPONENTS],
    pub s2yy: [f32; MAX_COMPONENTS],
    pub mean_weight: f32,
    pub k: u64,
    pub n_cap: u64,
    pub rng: u64,
}

impl EmState {
    /// The dynamic state, for persistence.
    pub(crate) fn to_raw(&self) -> EmRaw {
        EmRaw {
            mixture: self.mixture,
            log_weight: self.log_weight,
            s0: self.s0,
            s1x: self.s1x,
            s1y: self.s1y,
            s2xx: self.s2xx,
            s2xy: self.s2xy,
            s2yy: self.s2yy,
            mean_weight: self.mean_weight,
            k: self.k,
            n_cap: self.n_cap,
            rng: self.rng.state(),
        }
    }

    /// A state from its parts: `config` is clamped as by [`EmState::new`] and must then be
    /// unchanged (it is the `config()` of a live state). `None` if the configuration or the
    /// mixture's component count do not match, or a statistic is not finite.
    pub(crate) fn from_raw(config: EmConfig, raw: EmRaw) -> Option<Self> {
        let mut s = EmState::new(config.clone(), 0);
        let finite = |a: &[f32; MAX_COMPONENTS]| a.iter().all(|v| v.is_finite());
        let stats_ok = finite(&raw.s0)
            && finite(&raw.s1x)
            && finite(&raw.s1y)
            && finite(&raw.s2xx)
            && finite(&raw.s2xy)
            && finite(&raw.s2yy)
            && raw.log_weight[..raw.mixture.len()].iter().all(|v| !v.is_nan())
            && raw.mean_weight.is_finite();
        if s.config != config || raw.mixture.len() != config.components || !stats_ok {
            return None;
        }
        s.mixture = raw.mixture;
        s.log_weight = raw.log_weight;
        s.s0 = raw.s0;
        s.s1x = raw.s1x;
        s.s1y = raw.s1y;
        s.s2xx = raw.s2xx;
        s.s2xy = raw.s2xy;
        s.s2yy = raw.s2yy;
        s.mean_weight = raw.mean_weight;
        s.k = raw.k;
        s.n_cap = raw.n_cap;
        s.rng = SplitMix64::new(raw.rng);
        Some(s)
    }
}

#[inline]
fn is_valid(s: &Sample) -> bool {
    s.point[0].is_finite() && s.point[1].is_finite() && s.weight >= 0.0 && s.weight.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chart::LambertDisk;
    use crate::gmm::tests::{comp, cov_rot, disk_mixtures, iso, square_mixtures};

    /// `n` samples of `truth` inside the chart's domain (failed samples are redrawn).
    fn draw(truth: &Gmm, chart: &impl Chart, n: usize, seed: u64) -> Vec<Sample> {
        let mut rng = chi2::Uniform::new(seed);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            if let Some(p) = truth.sample_in(chart, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) {
                out.push(Sample { point: p, weight: 1.0 });
            }
        }
        out
    }

    /// KL(p_D ‖ q) by Monte Carlo with `m` samples of the truth restricted to the domain D,
    /// p_D = p/P(D), q the fitted density (untruncated, so sub-normalised on D: the estimate also
    /// charges the fit for its mass outside D). Returns (estimate, standard error).
    fn kl_from_truth(truth: &Gmm, fit: &Gmm, chart: &impl Chart, m: usize, seed: u64) -> (f64, f64) {
        let mut rng = chi2::Uniform::new(seed);
        let (mut inside, mut tries) = (Vec::with_capacity(m), 0usize);
        while inside.len() < m {
            tries += 1;
            if let Some(p) = truth.sample_in(chart, [rng.next_f32(), rng.next_f32(), rng.next_f32()]) {
                inside.push(p);
            }
        }
        let ln_pd = (m as f64 / tries as f64).ln();
        let terms: Vec<f64> = inside.iter().map(|&p| truth.log_pdf(p) as f64 - ln_pd - fit.log_pdf(p) as f64).collect();
        mean_se(&terms)
    }

    /// KL(a ‖ b) over the whole plane by Monte Carlo with samples of a.
    fn kl_plane(a: &Gmm, b: &Gmm, m: usize, seed: u64) -> (f64, f64) {
        let mut rng = chi2::Uniform::new(seed);
        let terms: Vec<f64> = (0..m)
            .map(|_| {
                let p = a.sample([rng.next_f32(), rng.next_f32(), rng.next_f32()]).unwrap();
                a.log_pdf(p) as f64 - b.log_pdf(p) as f64
            })
            .collect();
        mean_se(&terms)
    }

    fn mean_se(t: &[f64]) -> (f64, f64) {
        let n = t.len() as f64;
        let mean = t.iter().sum::<f64>() / n;
        let var = t.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, (var / n).sqrt())
    }

    /// Free parameters of a K-component 2D mixture: K·(1 weight + 2 mean + 3 covariance) − 1.
    fn free_parameters(k: usize) -> f64 {
        (6 * k - 1) as f64
    }

    /// The bound used by the KL tests (see `fitted_mixtures_are_close_to_the_truth`).
    fn kl_bound(k: usize, n_eff: f64, mass_in_domain: f64) -> f64 {
        let d = free_parameters(k);
        -mass_in_domain.ln() + (d + 4.0 * (2.0 * d).sqrt()) / (2.0 * n_eff)
    }

    fn mass_in_domain(g: &Gmm, chart: &impl Chart) -> f64 {
        let mut rng = chi2::Uniform::new(1234);
        let n = 200_000;
        let v =
            (0..n).filter(|_| g.sample_in(chart, [rng.next_f32(), rng.next_f32(), rng.next_f32()]).is_some()).count();
        v as f64 / n as f64
    }

    /// Kish's effective sample size (Σw)²/Σw².
    fn n_eff(data: &[Sample]) -> f64 {
        let sw: f64 = data.iter().map(|s| s.weight as f64).sum();
        let sw2: f64 = data.iter().map(|s| (s.weight as f64).powi(2)).sum();
        sw * sw / sw2
    }

    // Bound on the KL divergence of a fit (all KL tests). For a maximum-likelihood fit of a model
    // with d free parameters that contains the truth, 2N·KL(p‖q̂) is asymptotically χ²_d
    // (Wilks; Akaike), so KL(p‖q̂) ≤ (d + 4√(2d))/(2N) but for a ~1e−4 tail; here d = 6K − 1 =
    // 47 for Vorba's K = 8 (a mixture with more components than the truth has fewer effective
    // parameters, which only loosens the bound). For weighted samples N is Kish's effective
    // sample size (Σw)²/Σw². When the truth is cut by the chart's edge, the data are those of
    // the truncated truth p_D, which the (untruncated) model does not contain; the population ML
    // fit is then at least as good as the truth itself, untruncated, whose divergence is
    // KL(p_D‖p) = −ln P(D): that term is added. The Monte Carlo estimate of KL must stay below
    // the bound by three of its standard errors. Stepwise EM is not exactly ML (MAP prior of
    // strength 1/n, stopping tolerance 1e−3); over 20 seeds per case the estimate stayed below
    // 0.7 of the bound.
    #[test]
    fn fitted_mixtures_are_close_to_the_truth() {
        let n = 2000;
        let cases: Vec<(&str, Gmm, bool)> = square_mixtures()
            .into_iter()
            .map(|(name, g)| (name, g, true))
            .chain(disk_mixtures().into_iter().map(|(name, g)| (name, g, false)))
            .collect();
        for (i, (name, truth, square)) in cases.into_iter().enumerate() {
            let (kl, se, bound, info) = if square {
                let data = draw(&truth, &ConcentricSquare, n, 100 + i as u64);
                let mut em = EmState::new(EmConfig::default(), i as u64);
                let info = em.fit_batch(&data);
                let (kl, se) = kl_from_truth(&truth, em.mixture(), &ConcentricSquare, 40_000, 99);
                (kl, se, kl_bound(8, n as f64, mass_in_domain(&truth, &ConcentricSquare)), info)
            } else {
                let data = draw(&truth, &LambertDisk, n, 100 + i as u64);
                let mut em = EmState::new(EmConfig::for_chart(&LambertDisk), i as u64);
                let info = em.fit_batch(&data);
                let (kl, se) = kl_from_truth(&truth, em.mixture(), &LambertDisk, 40_000, 99);
                (kl, se, kl_bound(8, n as f64, mass_in_domain(&truth, &LambertDisk)), info)
            };
            let chart = if square { "square" } else { "disk" };
            println!("{chart} {name}: {} sweeps, KL {kl:.4} ± {se:.4} (bound {bound:.4})", info.sweeps);
            assert!(info.sweeps >= 1 && info.sweeps <= 250 && info.samples == n);
            assert!(kl + 3.0 * se < bound, "{chart} {name}: KL {kl} ± {se} ≥ {bound}");
        }
    }

    #[test]
    fn weighted_samples_with_a_few_huge_weights() {
        // Importance-weighted particles: uniform over the square, weighted by the truth's density.
        // The narrow lobes are undersampled, so the few samples landing in them carry weights up
        // to ~40× the mean: photon-like data.
        let truth = square_mixtures()[1].1;
        let n = 8000;
        let mut rng = chi2::Uniform::new(500);
        let data: Vec<Sample> = (0..n)
            .map(|_| {
                let p = [rng.next_f32(), rng.next_f32()];
                Sample { point: p, weight: truth.pdf(p) }
            })
            .collect();
        let mean = data.iter().map(|s| s.weight as f64).sum::<f64>() / n as f64;
        let max = data.iter().map(|s| s.weight as f64).fold(0.0, f64::max);
        assert!(max > 30.0 * mean, "weights are not heavy-tailed enough: {max} vs {mean}");
        let mut em = EmState::new(EmConfig::default(), 3);
        em.fit_batch(&data);
        let (kl, se) = kl_from_truth(&truth, em.mixture(), &ConcentricSquare, 40_000, 99);
        let bound = kl_bound(8, n_eff(&data), mass_in_domain(&truth, &ConcentricSquare));
        println!(
            "weighted: N_eff {:.0}, max/mean weight {:.1}, KL {kl:.4} ± {se:.4} (bound {bound:.4})",
            n_eff(&data),
            max / mean
        );
        assert!(kl + 3.0 * se < bound, "KL {kl} ± {se} ≥ {bound}");
        // The weights matter: the same points unweighted describe the uniform proposal instead.
        let unweighted: Vec<Sample> = data.iter().map(|s| Sample { weight: 1.0, ..*s }).collect();
        let mut em_u = EmState::new(EmConfig::default(), 3);
        em_u.fit_batch(&unweighted);
        let (kl_u, _) = kl_from_truth(&truth, em_u.mixture(), &ConcentricSquare, 40_000, 99);
        assert!(kl_u > 10.0 * bound, "unweighted fit too close to the truth: {kl_u}");
    }

    /// Effective sample size of the stepwise average over the count positions k0+1 ..= k1:
    /// sample j enters the final statistics with ω_j = η_j Π_{i>j} (1 − η_i).
    fn stepwise_n_eff(alpha: f32, k0: u64, k1: u64) -> f64 {
        let (mut s, mut s2, mut tail) = (0.0, 0.0, 1.0f64);
        for j in (k0 + 1..=k1).rev() {
            let eta = (j as f64).powf(-(alpha as f64));
            let w = eta * tail;
            s += w;
            s2 += w * w;
            tail *= 1.0 - eta;
        }
        s * s / s2
    }

    #[test]
    fn online_fit_of_a_stream_approaches_the_batch_fit() {
        for (i, (name, truth)) in square_mixtures().into_iter().enumerate() {
            let stream = draw(&truth, &ConcentricSquare, 20_000, 23 + i as u64);
            let mut batch = EmState::new(EmConfig::default(), 2);
            batch.fit_batch(&stream);
            // On-line: a batch fit of the first 250 particles (Vorba's kNN), then passes of 1000.
            let mut online = EmState::new(EmConfig::default(), 2);
            online.fit_batch(&stream[..250]);
            let initial = *online.mixture();
            let k0 = online.samples_seen();
            for pass in stream[250..].chunks(1000) {
                assert_eq!(online.update(pass), pass.len());
            }
            assert_eq!(online.samples_seen(), k0 + 19_750);
            let (kl, se) = kl_plane(batch.mixture(), online.mixture(), 40_000, 7);
            let (kl0, _) = kl_plane(batch.mixture(), &initial, 40_000, 7);
            // Both are estimates of the same truth with the errors of the KL bound; their
            // difference has the variance of both: KL(b‖o) ≲ (d + 4√(2d))·(1/N_b + 1/N_o)/2,
            // with N_o the effective sample size of the stepwise average over the stream.
            let d = free_parameters(8);
            let n_o = stepwise_n_eff(0.7, k0, k0 + 19_750);
            let bound = (d + 4.0 * (2.0 * d).sqrt()) * (1.0 / 20_000.0 + 1.0 / n_o) / 2.0;
            println!("{name}: KL(batch‖online) {kl:.5} ± {se:.5} (bound {bound:.4}, N_o {n_o:.0}); from the first fit {kl0:.4}");
            assert!(kl + 3.0 * se < bound, "{name}: {kl} ± {se} ≥ {bound}");
            assert!(kl < kl0, "{name}: the stream did not bring the fit closer ({kl} ≥ {kl0})");
        }
    }

    #[test]
    fn statistics_continue_across_calls() {
        let truth = square_mixtures()[1].1;
        let data = draw(&truth, &ConcentricSquare, 1500, 77);
        let mut a = EmState::new(EmConfig::default(), 9);
        let info = a.fit_batch(&data[..250]);
        assert_eq!(a.samples_seen(), 250 * info.sweeps as u64);
        let mut b = a.clone();
        // One call with everything, or many calls of odd sizes: the same recursion, bit for bit
        // (the M-step cadence follows the global count k, not the call boundaries).
        a.update(&data[250..]);
        let mut rest = &data[250..];
        for size in [1, 7, 13, 100, 3, 250].iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let s = (*size).min(rest.len());
            b.update(&rest[..s]);
            rest = &rest[s..];
        }
        assert_eq!(a, b);
        assert_eq!(a.samples_seen(), 250 * info.sweeps as u64 + 1250);
        // Continuing is not restarting: a fresh fit of the same data ends elsewhere.
        let mut c = EmState::new(EmConfig::default(), 9);
        c.fit_batch(&data[250..]);
        assert_ne!(a.mixture(), c.mixture());
        // A later batch fit does start over (new distribution): k counts its sweeps only.
        let info2 = b.fit_batch(&data[..500]);
        assert_eq!(b.samples_seen(), 500 * info2.sweeps as u64);
    }

    #[test]
    fn random_init_is_deterministic_given_the_seed() {
        let a = EmState::new(EmConfig::default(), 42);
        let b = EmState::new(EmConfig::default(), 42);
        let c = EmState::new(EmConfig::default(), 43);
        assert_eq!(a, b);
        assert_ne!(a.mixture(), c.mixture());
        let m = a.mixture();
        assert_eq!(m.len(), 8);
        for i in 0..8 {
            // Vorba's randomInit: means in the unit square, covariance 0.1·I, weights 1/K.
            let p = m.mean(i);
            assert!((0.0..1.0).contains(&p[0]) && (0.0..1.0).contains(&p[1]));
            let cv = m.covariance(i);
            assert!((cv[0] - 0.1).abs() < 1e-6 && cv[1].abs() < 1e-9 && (cv[2] - 0.1).abs() < 1e-6);
            assert!((m.weight(i) - 0.125).abs() < 1e-7);
        }
        let data = draw(&square_mixtures()[1].1, &ConcentricSquare, 500, 1);
        let (mut x, mut y) = (a.clone(), b.clone());
        assert_eq!(x.fit_batch(&data), y.fit_batch(&data));
        assert_eq!(x, y);
        // In the disk the means are drawn over the disk and the variance scales with its area.
        let d = EmState::new(EmConfig::for_chart(&LambertDisk), 42);
        for i in 0..8 {
            assert!(LambertDisk.contains(d.mixture().mean(i)));
            let cv = d.mixture().covariance(i);
            assert!((cv[0] - 0.2 * std::f32::consts::PI).abs() < 1e-5);
        }
    }

    #[test]
    fn one_component_m_step_matches_the_map_formula() {
        // With K = 1 the posterior is 1, and with α = 1 (η = 1/(k+1)) the statistics are plain
        // averages, so the M-step has a closed form: μ = weighted mean, Σ = (b·I + n·C)/(a + n)
        // with C the weighted (biased) covariance, n = number of samples.
        let cfg = EmConfig { components: 1, alpha: 1.0, ..EmConfig::default() };
        let mut em = EmState::new(cfg, 5);
        let mut rng = chi2::Uniform::new(8);
        let data: Vec<Sample> = (0..1000)
            .map(|_| Sample {
                point: [0.3 + 0.2 * rng.next_f32(), 0.5 + 0.1 * rng.next_f32() * rng.next_f32()],
                weight: 0.1 + 3.0 * rng.next_f32(),
            })
            .collect();
        em.update(&data);
        let sw: f64 = data.iter().map(|s| s.weight as f64).sum();
        let mx = data.iter().map(|s| s.weight as f64 * s.point[0] as f64).sum::<f64>() / sw;
        let my = data.iter().map(|s| s.weight as f64 * s.point[1] as f64).sum::<f64>() / sw;
        let c = |f: &dyn Fn(&Sample) -> f64| data.iter().map(|s| s.weight as f64 * f(s)).sum::<f64>() / sw;
        let cxx = c(&|s| (s.point[0] as f64 - mx).powi(2));
        let cxy = c(&|s| (s.point[0] as f64 - mx) * (s.point[1] as f64 - my));
        let cyy = c(&|s| (s.point[1] as f64 - my).powi(2));
        let (a, b, n) = (1e-2, 5e-4, 1000.0);
        let want = [(b + n * cxx) / (a + n), n * cxy / (a + n), (b + n * cyy) / (a + n)];
        let m = em.mixture();
        let got = m.covariance(0);
        assert!((m.mean(0)[0] as f64 - mx).abs() < 1e-4 && (m.mean(0)[1] as f64 - my).abs() < 1e-4);
        for k in 0..3 {
            assert!((got[k] as f64 - want[k]).abs() < 1e-3 * want[0].max(want[2]), "{k}: {got:?} vs {want:?}");
        }
        assert!((em.mean_weight() as f64 - sw / 1000.0).abs() < 1e-4 * sw / 1000.0);
    }

    #[test]
    fn degenerate_covariance_is_reset() {
        // All particles on one point: Σ = b·I/(a + n), det = (b/(a + n))², below 1e−12 once
        // n > b/1e−6 − a ≈ 500; then the covariance is reset to 0.1·I.
        let cfg = EmConfig { components: 1, ..EmConfig::default() };
        let mut em = EmState::new(cfg, 5);
        let p = [0.25, 0.75];
        let data = vec![Sample { point: p, weight: 2.0 }; 1000];
        em.update(&data[..100]);
        let want = 5e-4 / (1e-2 + 100.0);
        let cv = em.mixture().covariance(0);
        assert!((cv[0] / want - 1.0).abs() < 1e-3 && cv[1].abs() < 1e-12, "{cv:?} vs {want}");
        em.update(&data[100..]);
        let cv = em.mixture().covariance(0);
        assert!((cv[0] - 0.1).abs() < 1e-6 && cv[1] == 0.0 && (cv[2] - 0.1).abs() < 1e-6, "{cv:?}");
        let m = em.mixture().mean(0);
        assert!((m[0] - p[0]).abs() < 1e-6 && (m[1] - p[1]).abs() < 1e-6);
    }

    #[test]
    fn components_without_data_keep_mean_and_covariance() {
        // Component 1 is so far from the data that its posterior underflows to exactly zero:
        // S0 stays 0, its mean and covariance are kept, its weight decays to v/(n + K·v).
        let start =
            Gmm::from_components(&[comp(0.5, [0.3, 0.3], iso(0.1)), comp(0.5, [5.0, 5.0], cov_rot(0.02, 0.01, 0.3))])
                .unwrap();
        let mut em = EmState::from_mixture(EmConfig::default(), &start, 1).unwrap();
        let data =
            draw(&Gmm::from_components(&[comp(1.0, [0.3, 0.35], iso(0.05))]).unwrap(), &ConcentricSquare, 300, 4);
        em.update(&data);
        let m = em.mixture();
        assert_eq!(m.mean(1), start.mean(1));
        assert_eq!(m.precision(1), start.precision(1));
        let (n, k, v) = (300.0f32, 2.0f32, 1e-2f32);
        assert!((m.weight(1) - v / (n + k * v)).abs() < 1e-7, "{}", m.weight(1));
        assert!((m.weight(0) + m.weight(1) - 1.0).abs() < 1e-6);
        assert_ne!(m.mean(0), start.mean(0));
    }

    #[test]
    fn samples_from_directions() {
        let d = [0.0, 0.6, 0.8];
        let s = Sample::from_dir(&LambertDisk, d, 2.0).unwrap();
        assert_eq!(s.weight, 2.0);
        assert_eq!(Some(s.point), LambertDisk.to_chart(d));
        assert!(Sample::from_dir(&LambertDisk, [0.0, 0.6, -0.8], 2.0).is_none());
    }

    #[test]
    fn invalid_samples_are_skipped_and_nothing_becomes_nan() {
        let mut em = EmState::new(EmConfig::default(), 1);
        let bad = [
            Sample { point: [f32::NAN, 0.5], weight: 1.0 },
            Sample { point: [0.5, f32::INFINITY], weight: 1.0 },
            Sample { point: [0.5, 0.5], weight: -1.0 },
            Sample { point: [0.5, 0.5], weight: f32::NAN },
            Sample { point: [0.5, 0.5], weight: f32::INFINITY },
        ];
        assert_eq!(em.update(&bad), 0);
        assert_eq!(em.samples_seen(), 0);
        // Zero weights count (k advances) but carry no information; no M-step divides by W̄ = 0.
        let zeros = vec![Sample { point: [0.5, 0.5], weight: 0.0 }; 30];
        assert_eq!(em.update(&zeros), 30);
        assert_eq!(em.samples_seen(), 30);
        let info = em.fit_batch(&zeros);
        assert_eq!(info.sweeps, 0);
        let info = em.fit_batch(&[]);
        assert_eq!(info.samples, 0);
        // Far-away points (posteriors underflow in f32) are absorbed without NaN.
        let far = vec![Sample { point: [40.0, -40.0], weight: 1.0 }; 20];
        assert_eq!(em.update(&far), 20);
        let m = em.mixture();
        for i in 0..m.len() {
            let c = m.component(i);
            assert!(
                c.weight.is_finite() && c.mean.iter().all(|v| v.is_finite()) && c.cov.iter().all(|v| v.is_finite())
            );
        }
        assert!(em.mixture().pdf([0.5, 0.5]).is_finite());
    }
}
