//! The SD-tree of Müller, Gross and Novák 2017, "Practical Path Guiding for Efficient
//! Light-Transport Simulation" (PPG, EGSR 2017), as a renderer-agnostic library.
//!
//! An SD-tree approximates the incident radiance field `L(x, ω)` of a scene by two nested
//! piecewise-constant structures:
//!
//! * the **S-tree** ([`SdTree`]): a binary kd-tree over the scene's bounding box, enlarged to a
//!   cube, whose nodes split at the middle and cycle their axis x → y → z with depth. A leaf is
//!   split when the statistical weight recorded in it during the last iteration exceeds a
//!   threshold (PPG: `c·sqrt(2^k · spp_per_pass / 4)` at iteration k), so the spatial resolution
//!   follows the sample density;
//! * in every S-tree leaf, a **D-tree** ([`DTree`]): a quadtree over the full sphere of world
//!   directions, parameterised by the cylindrical equal-area map `x = (cos θ + 1)/2`,
//!   `y = φ/(2π)`, `φ = atan2(d.y, d.x) ∈ [0, 2π)`. Every node holds the sums of the irradiance
//!   estimates (`radiance / pdf`) recorded in its four quadrants; sampling descends in
//!   proportion to these sums, and the density is piecewise constant per leaf (square density
//!   / 4π per unit solid angle). A quadrant is refined when it holds more than a fraction ρ of
//!   the tree's energy (PPG: ρ = 0.01, maximum depth 20).
//!
//! Each leaf keeps two D-trees: the *sampling* tree built at the end of the previous iteration
//! (what the renderer samples from) and the *building* tree that collects this iteration's
//! estimates on the sampling tree's refined topology. It also holds an [`Adam`] optimiser of the
//! fraction of directions sampled from the BSDF rather than the D-tree (the authors' repository
//! extension "learned BSDF sampling fraction", with a KL or variance loss).
//!
//! # Life cycle (PPG's `resetSDTree` / `buildSDTree`)
//!
//! ```text
//! let mut tree = SdTree::new(scene_min, scene_max);
//! for k in 0.. {
//!     tree.refine_and_reset(c * (2f64.powi(k) * spp_per_pass / 4.0).sqrt(), 20, 0.01);
//!     // render passes: for each path vertex p, direction d, ...
//!     //   let (leaf, size) = tree.leaf_at(p);            sample tree.sampling(leaf) / bsdf_fraction(leaf)
//!     //   collect SdRecord { leaf, .. } (or splat_box(p, size, ..) for the box spatial filter)
//!     tree.record(&records, DirectionalFilter::Nearest, FractionLoss::None);
//!     tree.build();
//! }
//! ```
//!
//! The code follows the authors' `guided_path.cpp` (Tom94/practical-path-guiding); deviations
//! are commented where they occur. Applying records is deterministic: per leaf in slice order,
//! in parallel over leaves.

mod adam;
mod dtree;
mod stree;

pub use adam::Adam;
pub use dtree::DTree;
pub use stree::SdTree;

/// What a path vertex contributes to one S-tree leaf; the renderer fills it (PPG's `DTreeRecord`).
#[derive(Clone, Copy, Debug)]
pub struct SdRecord {
    /// The S-tree leaf, from [`SdTree::leaf_at`] or [`SdTree::splat_box`].
    pub leaf: u32,
    /// The sampled world direction (unit vector).
    pub d: [f32; 3],
    /// Incident radiance along `d` (a luminance-like scalar, ≥ 0).
    pub radiance: f32,
    /// The density `d` was sampled with (the mixture's, per unit solid angle).
    pub wo_pdf: f32,
    /// The BSDF's density of `d` (for the learnt fraction).
    pub bsdf_pdf: f32,
    /// The D-tree's density of `d` (for the learnt fraction).
    pub dtree_pdf: f32,
    /// Radiance times the BSDF's `f·cos` as a scalar (for the learnt fraction).
    pub product: f32,
    /// Statistical weight: 1, or a splat weight.
    pub weight: f32,
}

/// How an irradiance estimate is deposited into a D-tree (PPG's `EDirectionalFilter`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DirectionalFilter {
    /// Into the leaf containing the direction.
    Nearest,
    /// Over a square the size of that leaf centred at the direction, in proportion to the
    /// overlapped area of every leaf.
    Box,
}

/// The loss whose gradient steps the learnt BSDF sampling fraction (PPG's
/// `EBsdfSamplingFractionLoss`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FractionLoss {
    /// No learning: the fraction stays at its initial 0.5.
    None,
    /// Kullback–Leibler divergence between the normalised product and the mixture.
    Kl,
    /// Variance of the estimator `product / mixture`.
    Variance,
}

#[cfg(test)]
pub(crate) mod test_util {
    //! Shared helpers for the SD-tree tests.

    use chi2::Uniform;

    /// Unit vector of `v`.
    pub fn unit(v: [f64; 3]) -> [f64; 3] {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    }

    /// Direction from (cos θ, φ).
    pub fn dir(z: f64, phi: f64) -> [f64; 3] {
        let s = (1.0 - z * z).max(0.0).sqrt();
        [s * phi.cos(), s * phi.sin(), z]
    }

    /// A sample of the von Mises–Fisher distribution of mean `mu` and concentration `kappa`.
    pub fn vmf(rng: &mut Uniform, mu: [f64; 3], kappa: f64) -> [f32; 3] {
        let (u, v) = (rng.next_f32() as f64, rng.next_f32() as f64);
        // w = cos of the angle to mu, by the inverse CDF (stable form).
        let w = 1.0 + (u + (1.0 - u) * (-2.0 * kappa).exp()).max(1e-300).ln() / kappa;
        let w = w.clamp(-1.0, 1.0);
        let s = (1.0 - w * w).max(0.0).sqrt();
        let phi = 2.0 * std::f64::consts::PI * v;
        // Frame around mu (Duff et al. 2017).
        let sign = 1f64.copysign(mu[2]);
        let a = -1.0 / (sign + mu[2]);
        let b = mu[0] * mu[1] * a;
        let t = [1.0 + sign * mu[0] * mu[0] * a, sign * b, -sign * mu[0]];
        let bt = [b, sign + mu[1] * mu[1] * a, -mu[1]];
        let d = [
            s * phi.cos() * t[0] + s * phi.sin() * bt[0] + w * mu[0],
            s * phi.cos() * t[1] + s * phi.sin() * bt[1] + w * mu[1],
            s * phi.cos() * t[2] + s * phi.sin() * bt[2] + w * mu[2],
        ];
        let d = unit(d);
        [d[0] as f32, d[1] as f32, d[2] as f32]
    }
}
