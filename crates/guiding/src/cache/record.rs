//! Cache records: a directional mixture at a surface point, with its frame and validity radius.
//!
//! A record's distribution lives in the [`LambertDisk`] chart of its local frame (z = the
//! record's normal): a world direction `d` maps to the chart point
//! `LambertDisk.to_chart(frame.to_local(d))`, and since the chart's Jacobian is 1 the
//! mixture's density there is directly the density per unit solid angle. Rotating the frame
//! about the normal rotates the chart rigidly ([`crate::Mixture::rotated`]), so a product with a
//! BSDF mixture tabulated in another tangent frame needs one planar rotation.

use super::math::{dot, Vec3};
use crate::chart::{Chart, LambertDisk};
use crate::em::EmState;
use crate::gmm::Gmm;

/// A right-handed orthonormal frame: `tangent × bitangent = normal`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Local x axis.
    pub tangent: Vec3,
    /// Local y axis.
    pub bitangent: Vec3,
    /// Local z axis (the surface normal).
    pub normal: Vec3,
}

impl Frame {
    /// The frame of a unit normal, by the branchless construction of Duff et al. (2017,
    /// "Building an orthonormal basis, revisited"): continuous except across n.z = 0⁻/0⁺, and
    /// deterministic (a function of the normal's bits).
    pub fn from_normal(n: Vec3) -> Frame {
        let sign = 1.0f32.copysign(n[2]);
        let a = -1.0 / (sign + n[2]);
        let b = n[0] * n[1] * a;
        Frame {
            tangent: [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]],
            bitangent: [b, sign + n[1] * n[1] * a, -n[1]],
            normal: n,
        }
    }

    /// World → local coordinates.
    #[inline]
    pub fn to_local(&self, d: Vec3) -> Vec3 {
        [dot(d, self.tangent), dot(d, self.bitangent), dot(d, self.normal)]
    }

    /// Local → world coordinates.
    #[inline]
    pub fn to_world(&self, d: Vec3) -> Vec3 {
        let (t, b, n) = (self.tangent, self.bitangent, self.normal);
        [
            d[0] * t[0] + d[1] * b[0] + d[2] * n[0],
            d[0] * t[1] + d[1] * b[1] + d[2] * n[1],
            d[0] * t[2] + d[1] * b[2] + d[2] * n[2],
        ]
    }
}

/// What a record has seen of the particles (Vorba's `CacheStats`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordStats {
    /// Particles (after the hemisphere filter) absorbed in total, over all passes.
    pub particles: u64,
    /// Sum of their weights.
    pub weight_sum: f64,
    /// Sum of weight × particle distance (for the mean distance of R_α).
    pub weighted_distance: f64,
    /// Radius of the latest kNN search (farthest particle kept by the filter; 0 if none).
    pub search_radius: f32,
    /// Particles kept by the filter in the latest kNN search.
    pub last_found: u32,
    /// Whether the fit is still considered unreliable (fewer than `undersampled_coef · K`
    /// particles): its radius is then not taken from the KL criterion.
    pub undersampled: bool,
    /// Training pass in which the record was created.
    pub created_pass: u32,
    /// Progressive updates (refreshes with at least one particle) since creation.
    pub updates: u32,
}

impl RecordStats {
    /// Weighted mean particle distance (Vorba's `avgParticleDistance`, with the same guards:
    /// max(Σwd, 1e−5)/max(Σw, 1e−5)); infinite if any distance was unknown.
    pub fn mean_distance(&self) -> f32 {
        (self.weighted_distance.max(1e-5) / self.weight_sum.max(1e-5)) as f32
    }
}

/// A cache record.
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    pub(crate) position: Vec3,
    pub(crate) frame: Frame,
    pub(crate) radius: f32,
    pub(crate) em: EmState,
    pub(crate) reduced: Gmm,
    pub(crate) stats: RecordStats,
}

impl Record {
    /// Position (where the record was created).
    #[inline]
    pub fn position(&self) -> Vec3 {
        self.position
    }

    /// Unit normal (the z axis of the frame).
    #[inline]
    pub fn normal(&self) -> Vec3 {
        self.frame.normal
    }

    /// The local frame of the mixture's chart.
    #[inline]
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The chart of the mixture (Lambert azimuthal equal-area, Jacobian 1).
    #[inline]
    pub fn chart(&self) -> LambertDisk {
        LambertDisk
    }

    /// Validity radius.
    #[inline]
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// The learned mixture over the chart.
    #[inline]
    pub fn mixture(&self) -> &Gmm {
        self.em.mixture()
    }

    /// The mixture reduced up front for products (moment-preserving merges, see
    /// [`crate::reduce()`]; at most `FieldConfig::reduce_components` components).
    #[inline]
    pub fn reduced(&self) -> &Gmm {
        &self.reduced
    }

    /// The stepwise-EM state (mixture and sufficient statistics).
    #[inline]
    pub fn em(&self) -> &EmState {
        &self.em
    }

    /// Particle statistics.
    #[inline]
    pub fn stats(&self) -> &RecordStats {
        &self.stats
    }

    /// Chart point of a world direction, or `None` below the record's tangent plane.
    #[inline]
    pub fn to_chart(&self, d: Vec3) -> Option<[f32; 2]> {
        LambertDisk.to_chart(self.frame.to_local(d))
    }

    /// Density per unit solid angle of [`Record::sample`] at the world direction `d` (zero
    /// below the tangent plane).
    #[inline]
    pub fn pdf(&self, d: Vec3) -> f32 {
        self.mixture().pdf_dir(&LambertDisk, self.frame.to_local(d))
    }

    /// A world direction drawn from the mixture, or `None` (a failed sample: the planar sample
    /// fell outside the chart).
    #[inline]
    pub fn sample(&self, u: [f32; 3]) -> Option<Vec3> {
        self.mixture().sample_dir(&LambertDisk, u).map(|d| self.frame.to_world(d))
    }
}

/// Vorba's KL validity criterion R_α (`GaussianMultiMix::validityRadius`), in the Lambert disk.
///
/// For each component, with λ the largest eigenvalue of its precision matrix, the chart offset
/// at which the Mahalanobis distance along the narrowest axis reaches the threshold is
/// `δ = √(kl_threshold/λ)` (at most the disk radius √2). Taken from the chart's centre, it is the
/// polar angle θ with `1 − cos θ = δ²/2` (Lambert: ρ² = 2(1 − cos θ)); with cos θ clamped to
/// [0.01, 0.99999] as in the code, R_α is the weighted harmonic mean of tan θ times the mean
/// particle distance: `R_α = d̄ / Σ_i (w_i / tan θ_i)`. (Vorba measures δ in his unit square from
/// its centre, where `1 − cos θ = 4δ²`; the disk's geometry replaces it here.)
pub(crate) fn r_alpha(mixture: &Gmm, kl_threshold: f32, mean_distance: f32) -> f32 {
    let mut sum = 0.0f64;
    for i in 0..mixture.len() {
        let [a, b, c] = mixture.precision(i).map(|v| v as f64);
        let tr = a + c;
        let det = a * c - b * b;
        let lambda = 0.5 * (tr + (tr * tr - 4.0 * det).max(0.0).sqrt());
        if !(lambda > 0.0) {
            continue;
        }
        let delta = (kl_threshold as f64 / lambda).sqrt().min(std::f64::consts::SQRT_2);
        let cos = (1.0 - 0.5 * delta * delta).clamp(1e-2, 0.99999);
        let tan = (1.0 - cos * cos).sqrt() / cos;
        sum += mixture.weight(i) as f64 / tan;
    }
    let r = mean_distance as f64 / sum;
    if r.is_nan() {
        f32::INFINITY
    } else {
        r as f32
    }
}

/// The inputs of Vorba's validity-radius rule (`computeValidityCriteria`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct RadiusInputs {
    /// kNN search radius (farthest filtered particle).
    pub search_radius: f32,
    /// Filtered particles of that search.
    pub found: u32,
    /// Whether the record is undersampled.
    pub undersampled: bool,
    /// The KL criterion R_α.
    pub r_alpha: f32,
    /// Neighbour bound min(|x − x_q| + R_q) (∞ without neighbours or clamping).
    pub r_near: f32,
    /// The record's current radius (∞ for a new record).
    pub current: f32,
}

/// The constants of the rule, in world units.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RadiusRule {
    pub clamp_min: f32,
    pub clamp_max: f32,
    pub min_validity: f32,
    pub max_validity: f32,
}

impl RadiusRule {
    /// `R_tent = min(R_near, R_max, R_α)`, `R = clamp(min(max(R_min, R_tent), R_current),
    /// minValidity, maxValidity)` with `R_min = clamp_min·r`, `R_max = clamp_max·r` (r the search
    /// radius), `R_min = r` if undersampled, `R_min = maxValidity` with fewer than 5 particles.
    pub(crate) fn radius(&self, i: &RadiusInputs) -> f32 {
        let r = i.search_radius;
        let mut r_min = self.clamp_min * r;
        let r_max = self.clamp_max * r;
        if i.undersampled {
            r_min = r;
        }
        if i.found < 5 {
            r_min = self.max_validity;
        }
        let tent = i.r_near.min(r_max).min(i.r_alpha);
        let v = r_min.max(tent).min(i.current);
        if v.is_nan() {
            self.max_validity
        } else {
            v.clamp(self.min_validity, self.max_validity)
        }
    }

    /// The largest radius the rule can give a new record with this search (before R_α and
    /// neighbours are known): an upper bound used to select where to create records.
    pub(crate) fn upper_bound(&self, search_radius: f32, found: u32) -> f32 {
        let v = if found < 5 { self.max_validity } else { self.clamp_min.max(self.clamp_max).max(1.0) * search_radius };
        if v.is_nan() {
            self.max_validity
        } else {
            v.clamp(self.min_validity, self.max_validity)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::{comp, cov_rot, iso};
    use crate::gmm::Component;

    fn cross(a: Vec3, b: Vec3) -> Vec3 {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    }

    #[test]
    fn frames_are_orthonormal_and_invert() {
        let mut rng = chi2::Uniform::new(4);
        let mut normals: Vec<Vec3> = vec![[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        for _ in 0..2000 {
            let z = 2.0 * rng.next_f32() - 1.0;
            let a = std::f32::consts::TAU * rng.next_f32();
            let s = (1.0 - z * z).sqrt();
            normals.push([s * a.cos(), s * a.sin(), z]);
        }
        for n in normals {
            let f = Frame::from_normal(n);
            for (u, v) in [(f.tangent, f.bitangent), (f.tangent, f.normal), (f.bitangent, f.normal)] {
                assert!(dot(u, v).abs() < 1e-5, "{n:?}");
            }
            for u in [f.tangent, f.bitangent] {
                assert!((dot(u, u) - 1.0).abs() < 1e-5);
            }
            let c = cross(f.tangent, f.bitangent);
            assert!((dot(c, n) - 1.0).abs() < 1e-5, "left-handed at {n:?}");
            let d = [0.3, -0.5, 0.812];
            let back = f.to_local(f.to_world(d));
            assert!((0..3).all(|k| (back[k] - d[k]).abs() < 1e-5));
            assert!((f.to_local(n)[2] - 1.0).abs() < 1e-5);
        }
    }

    /// R_α computed independently: eigenvalues of the covariance (the narrowest standard
    /// deviation σ), then the Lambert-disk angle of the chart offset √5·σ.
    fn r_alpha_reference(cs: &[Component], mean_distance: f64) -> f64 {
        let wsum: f64 = cs.iter().map(|c| c.weight as f64).sum();
        let mut inv = 0.0;
        for c in cs {
            let (a, b, d) = (c.cov[0] as f64, c.cov[1] as f64, c.cov[2] as f64);
            let min_var = 0.5 * (a + d) - (0.25 * (a - d) * (a - d) + b * b).sqrt();
            let offset = (5.0 * min_var).sqrt().min(2f64.sqrt());
            let theta = (1.0 - offset * offset / 2.0).clamp(0.01, 0.99999).acos();
            inv += c.weight as f64 / wsum / theta.tan();
        }
        mean_distance / inv
    }

    #[test]
    fn r_alpha_matches_the_criterion() {
        let cases = [
            vec![comp(1.0, [0.2, 0.1], iso(0.05))],
            vec![comp(0.7, [0.2, 0.1], cov_rot(0.3, 0.02, 0.4)), comp(0.3, [-0.5, 0.4], iso(0.4))],
            // Broad: the offset reaches the horizon, cos θ is clamped to 0.01.
            vec![comp(1.0, [0.0, 0.0], iso(2.0))],
            // Very narrow: cos θ is clamped to 0.99999.
            vec![comp(1.0, [0.0, 0.0], iso(1e-4))],
        ];
        for cs in cases {
            let g = Gmm::from_components(&cs).unwrap();
            for dist in [0.01f32, 1.0, 30.0] {
                let got = r_alpha(&g, 5.0, dist) as f64;
                let want = r_alpha_reference(&cs, dist as f64);
                assert!((got / want - 1.0).abs() < 1e-4, "{cs:?} at {dist}: {got} vs {want}");
            }
            assert_eq!(r_alpha(&g, 5.0, f32::INFINITY), f32::INFINITY);
        }
        // A sharper lobe is valid over a smaller region.
        let sharp = Gmm::from_components(&[comp(1.0, [0.0, 0.0], iso(0.02))]).unwrap();
        let broad = Gmm::from_components(&[comp(1.0, [0.0, 0.0], iso(0.2))]).unwrap();
        assert!(r_alpha(&sharp, 5.0, 1.0) < 0.2 * r_alpha(&broad, 5.0, 1.0));
        assert_eq!(r_alpha(&Gmm::new(), 5.0, 1.0), f32::INFINITY);
    }

    #[test]
    fn radius_rule_branches() {
        let rule = RadiusRule { clamp_min: 0.5, clamp_max: 1.0, min_validity: 0.1, max_validity: 1.0 };
        let base = RadiusInputs {
            search_radius: 0.6,
            found: 250,
            undersampled: false,
            r_alpha: f32::INFINITY,
            r_near: f32::INFINITY,
            current: f32::INFINITY,
        };
        // R_α does not limit: the kNN radius (R_max = 1.0 × 0.6).
        assert_eq!(rule.radius(&base), 0.6);
        // R_α between R_min and R_max.
        assert_eq!(rule.radius(&RadiusInputs { r_alpha: 0.4, ..base }), 0.4);
        // R_α below R_min = 0.3: R_min.
        assert_eq!(rule.radius(&RadiusInputs { r_alpha: 0.01, ..base }), 0.3);
        // Undersampled: R_min = the search radius.
        assert_eq!(rule.radius(&RadiusInputs { r_alpha: 0.01, undersampled: true, ..base }), 0.6);
        // Fewer than 5 particles: R_min = max validity.
        assert_eq!(rule.radius(&RadiusInputs { r_alpha: 0.01, found: 4, ..base }), 1.0);
        // Neighbours bound R_tent, but never below R_min.
        assert_eq!(rule.radius(&RadiusInputs { r_near: 0.45, ..base }), 0.45);
        assert_eq!(rule.radius(&RadiusInputs { r_near: 0.2, ..base }), 0.3);
        // The current radius is an upper bound (radii never grow on refresh).
        assert_eq!(rule.radius(&RadiusInputs { current: 0.35, ..base }), 0.35);
        // Clamps to [min, max] validity.
        assert_eq!(rule.radius(&RadiusInputs { search_radius: 0.05, ..base }), 0.1);
        assert_eq!(rule.radius(&RadiusInputs { search_radius: 3.0, ..base }), 1.0);
        assert_eq!(rule.radius(&RadiusInputs { search_radius: f32::NAN, r_alpha: f32::NAN, ..base }), 1.0);
        // The upper bound holds over every branch.
        for sr in [0.01f32, 0.15, 0.6, 2.0] {
            for found in [0u32, 4, 5, 39, 250] {
                let ub = rule.upper_bound(sr, found);
                for undersampled in [false, true] {
                    for r_alpha in [0.0f32, 0.2, f32::INFINITY] {
                        let r = rule.radius(&RadiusInputs { search_radius: sr, found, undersampled, r_alpha, ..base });
                        assert!(r <= ub, "{sr} {found} {undersampled} {r_alpha}: {r} > {ub}");
                    }
                }
            }
        }
    }
}
