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
//!
//! **Files.** This module holds the table's types and its layout; `lookup` the lookup and the
//! interpolation between rows ([`MixtureLerp`]); `fit` the per-bin fitting (its batch EM and
//! k-means++ seeding); `format` the binary format (over the crate's shared `binary` reader and
//! checksum); `store` the [`TableStore`] cache.
//!
//! [`LambertDisk`]: crate::LambertDisk

mod fit;
mod format;
mod lookup;
mod store;
#[cfg(test)]
mod tests;

pub use lookup::MixtureLerp;
pub use store::{TableSource, TableStore};

use crate::chart::Dir;
use crate::gmm::Mixture;
use rayon::prelude::*;
use std::f32::consts::{FRAC_PI_2, TAU};
use std::fmt;

/// Most components of a lobe mixture.
pub const MAX_LOBE_COMPONENTS: usize = 8;

/// A lobe mixture: at most [`MAX_LOBE_COMPONENTS`] components, in the [`LambertDisk`] chart.
///
/// [`LambertDisk`]: crate::LambertDisk
pub type LobeGmm = Mixture<MAX_LOBE_COMPONENTS>;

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
    /// Normalised mixture over `wo` in the [`LambertDisk`](crate::LambertDisk) chart (density per
    /// steradian).
    pub mixture: LobeGmm,
    /// Interpolated albedo ∫ f·cos dω.
    pub albedo: f32,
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
                fit::fit_bin(config, seed, |u| sample(rough, wi, u), |wo| eval(rough, wi, wo))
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
}
