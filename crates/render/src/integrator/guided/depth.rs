//! `guide_depth=auto`: how deep `guided` guides, chosen per render from what guiding each depth
//! removes from the variance and what a guided vertex costs.
//!
//! **The variance side** is measured on the training paths, which guide every depth. A guided
//! vertex whose sampled direction brought the path the contribution C (the radiance found after
//! it, times the throughput before it) with the density p of the one-sample mixture would,
//! sampled by the BSDF alone (density p_b), bring C·p/p_b from directions drawn with p_b, whose
//! second moment is E_p[C²·p/p_b]: guiding that vertex removes E_p[C²·(p/p_b − 1)] from the
//! camera sample's second moment, everything else on the path unchanged. Each path's terms are
//! weighted as relMSE weighs its pixel, 1/(R² + 0.01) per channel (R the pixel's estimate from
//! the iterations before), and summed per depth ([`DEPTH_BINS`]: the first three depths, and all
//! deeper ones together). With V the guided paths' squared error against R, guiding the depths
//! below K gains `(V + removed) / (V + removed at depths ≥ K)` per sample over the BSDF alone.
//! The paths with the largest BSDF-only second moment (V's and the removed terms' sum), 0.1 % of
//! them, are left out, as the trimmed relMSE leaves out its largest values: without that, the
//! rare paths that Russian roulette amplified at depth ≥ 4 dominated the sums, and the measure
//! put most of the gain where the trimmed metric sees none (docs/RESULTS.md, "Guiding the first
//! bounces only").
//!
//! **The cost side** is the render's own clock: an unguided probe iteration's seconds per
//! sample t₀ against a guided iteration's t, both over passes that record no training samples
//! and use the same roulette. With N(K) the guided vertices per path at depths below K (counted
//! on the training paths), a guided vertex costs δ = (t/t₀ − 1)/N(K_t) of an unguided sample,
//! K_t the depth that iteration guided, and guiding the depths below K costs 1 + δ·N(K).
//!
//! The chosen K maximises gain / cost over K = 0 (no guiding), 1, 2, 3 and every depth, a
//! guided K only when it is estimated [`GUIDING_MARGIN`] times as efficient as none.

use super::GuideDepth;
use crate::metrics::trimmed_count;

/// Depths the measure tells apart: 0, 1, 2, and every deeper one in the last bin.
pub const DEPTH_BINS: usize = 4;

/// The candidates, in the order of [`DepthModel::gains`]: guiding the depths below 0, 1, 2, 3,
/// and every depth.
pub const CANDIDATES: [GuideDepth; DEPTH_BINS + 1] =
    [GuideDepth::Below(0), GuideDepth::Below(1), GuideDepth::Below(2), GuideDepth::Below(3), GuideDepth::Every];

/// The index in [`CANDIDATES`] of the candidate that guides what `depth` guides (every depth
/// for `auto` and for depths beyond the last bin).
pub fn candidate_index(depth: GuideDepth) -> usize {
    match depth {
        GuideDepth::Every | GuideDepth::Auto => DEPTH_BINS,
        GuideDepth::Below(k) => (k.max(0) as usize).min(DEPTH_BINS),
    }
}

/// The bin of a vertex after `depth` scattering events.
#[inline]
pub fn bin(depth: u32) -> usize {
    (depth as usize).min(DEPTH_BINS - 1)
}

/// One training path's terms, before its pixel's weight: the removed second moment per depth
/// and channel, and its guided vertices per depth.
#[derive(Clone, Copy, Debug, Default)]
pub struct PathTerms {
    removed: [[f64; 3]; DEPTH_BINS],
    guided: [u32; DEPTH_BINS],
}

impl PathTerms {
    /// A guided vertex in `bin`.
    #[inline]
    pub fn guided(&mut self, bin: usize) {
        self.guided[bin] += 1;
    }

    /// A guided vertex in `bin` that sampled a direction with the mixture's density `pdf` and
    /// the BSDF's `bsdf_pdf`, after which the path found `contribution` (times the throughput
    /// before it): C²·(p/p_b − 1) per channel.
    #[inline]
    pub fn removed(&mut self, bin: usize, pdf: f32, bsdf_pdf: f32, contribution: [f32; 3]) {
        if !(bsdf_pdf > 0.0) {
            return;
        }
        let excess = (pdf / bsdf_pdf) as f64 - 1.0;
        for (t, c) in self.removed[bin].iter_mut().zip(contribution) {
            *t += (c as f64).powi(2) * excess;
        }
    }
}

/// The measure of a set of training paths (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct DepthModel {
    /// Per path: its squared error V, then its removed terms per depth, weighted.
    paths: Vec<[f32; DEPTH_BINS + 1]>,
    /// Guided vertices per depth, over every path.
    guided: [u64; DEPTH_BINS],
}

impl DepthModel {
    /// The path just traced brought `l` to a pixel whose estimate is `reference`, with `terms`.
    /// A path whose terms are not finite is left out.
    pub fn close_path(&mut self, terms: &PathTerms, l: [f32; 3], reference: [f32; 3]) {
        let w: [f64; 3] = std::array::from_fn(|c| 1.0 / ((reference[c] as f64).powi(2) + 0.01));
        let variance: f64 = (0..3).map(|c| w[c] * (l[c] as f64 - reference[c] as f64).powi(2)).sum();
        let mut entry = [variance as f32; DEPTH_BINS + 1];
        for d in 0..DEPTH_BINS {
            entry[d + 1] = (0..3).map(|c| w[c] * terms.removed[d][c]).sum::<f64>() as f32;
        }
        if !entry.iter().all(|x| x.is_finite()) {
            return;
        }
        self.paths.push(entry);
        for (g, t) in self.guided.iter_mut().zip(terms.guided) {
            *g += t as u64;
        }
    }

    /// Appends `other`'s paths.
    pub fn merge(&mut self, other: &DepthModel) {
        self.paths.extend_from_slice(&other.paths);
        for (g, o) in self.guided.iter_mut().zip(other.guided) {
            *g += o;
        }
    }

    /// Guided vertices per path at depths below each candidate of [`CANDIDATES`].
    pub fn guided_per_path(&self) -> [f64; DEPTH_BINS + 1] {
        let n = self.paths.len().max(1) as f64;
        std::array::from_fn(|k| self.guided[..k.min(DEPTH_BINS)].iter().sum::<u64>() as f64 / n)
    }

    /// The per-sample gain over BSDF sampling alone of each candidate of [`CANDIDATES`] (the
    /// first is 1), without the 0.1 % of paths of largest BSDF-only second moment. None without
    /// paths or with a non-positive variance.
    pub fn gains(&self) -> Option<[f64; DEPTH_BINS + 1]> {
        let size = |e: &[f32; DEPTH_BINS + 1]| e[0] as f64 + e[1..].iter().map(|&x| (x as f64).max(0.0)).sum::<f64>();
        let mut order: Vec<(f64, usize)> = self.paths.iter().enumerate().map(|(i, e)| (size(e), i)).collect();
        let keep = order.len() - trimmed_count(order.len());
        if keep < order.len() {
            order.select_nth_unstable_by(keep, |a, b| a.0.total_cmp(&b.0));
        }
        let (mut variance, mut removed) = (0f64, [0f64; DEPTH_BINS]);
        for &(_, i) in &order[..keep] {
            let e = &self.paths[i];
            variance += e[0] as f64;
            for d in 0..DEPTH_BINS {
                removed[d] += e[d + 1] as f64;
            }
        }
        if !(variance > 0.0) {
            return None;
        }
        let total: f64 = removed.iter().sum();
        Some(std::array::from_fn(|k| {
            let kept: f64 = removed[k.min(DEPTH_BINS)..].iter().sum();
            (variance + total) / (variance + kept).max(f64::MIN_POSITIVE)
        }))
    }
}

/// What a guided vertex costs, in unguided samples: δ of the module docs, from the seconds per
/// sample `guided` of an iteration that guided `guided_per_path` vertices per path and
/// `unguided` of the probe. None when either is unmeasured or nothing was guided.
pub fn vertex_cost(guided: f64, unguided: f64, guided_per_path: f64) -> Option<f64> {
    (guided > 0.0 && unguided > 0.0 && guided_per_path > 0.0 && guided.is_finite() && unguided.is_finite())
        .then(|| ((guided / unguided - 1.0) / guided_per_path).max(0.0))
}

/// How much more efficient than no guiding a guided candidate must be estimated to be chosen.
/// The measure overstates the per-sample gain where it is small (on veach-mis 1.06 against a
/// measured 1.02, on caustic-glass 1.17–1.26 against 1.07–1.14; docs/RESULTS.md, "Guiding the
/// first bounces only"), and with no guiding training stops sooner.
pub const GUIDING_MARGIN: f64 = 1.05;

/// The candidate of largest gain / cost (no guiding unless a guided one is estimated
/// [`GUIDING_MARGIN`] times as efficient), with each candidate's efficiency relative to no
/// guiding (see the module docs).
pub fn choose(
    gains: &[f64; DEPTH_BINS + 1],
    guided_per_path: &[f64; DEPTH_BINS + 1],
    vertex_cost: f64,
) -> (GuideDepth, [f64; DEPTH_BINS + 1]) {
    let efficiency: [f64; DEPTH_BINS + 1] =
        std::array::from_fn(|k| gains[k] / (1.0 + vertex_cost * guided_per_path[k]));
    let mut best = 1;
    for k in 2..=DEPTH_BINS {
        if efficiency[k] > efficiency[best] {
            best = k;
        }
    }
    if efficiency[best] < GUIDING_MARGIN * efficiency[0] {
        best = 0;
    }
    (CANDIDATES[best], efficiency)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(model: &mut DepthModel, l: f32, removed: [f64; DEPTH_BINS], guided: [u32; DEPTH_BINS]) {
        let mut t = PathTerms::default();
        for d in 0..DEPTH_BINS {
            for _ in 0..guided[d] {
                t.guided(d);
            }
            // C = 1, p = (1 + removed)·p_b.
            t.removed(d, 1.0 + removed[d] as f32, 1.0, [1.0; 3]);
        }
        // Reference 0: weight 100 per channel, V = 300 l².
        model.close_path(&t, [l; 3], [0.0; 3]);
    }

    #[test]
    fn the_gain_of_each_depth_follows_the_removed_second_moments() {
        let mut m = DepthModel::default();
        // V = 300 (l = 1), removed 300 at depth 0 and 150 at depth 1, per path.
        for _ in 0..10 {
            path(&mut m, 1.0, [1.0, 0.5, 0.0, 0.0], [1, 1, 0, 0]);
        }
        let g = m.gains().unwrap();
        // BSDF alone: 300 + 450 = 750; guiding depth 0: 750 / (300 + 150); both: 750 / 300.
        let expect = [1.0, 750.0 / 450.0, 2.5, 2.5, 2.5];
        for (a, b) in g.iter().zip(expect) {
            assert!((a - b).abs() < 1e-5, "{g:?}");
        }
        assert_eq!(m.guided_per_path(), [0.0, 1.0, 2.0, 2.0, 2.0]);
    }

    #[test]
    fn the_largest_paths_are_left_out() {
        let mut m = DepthModel::default();
        for _ in 0..1999 {
            path(&mut m, 1.0, [0.0; DEPTH_BINS], [1, 0, 0, 0]);
        }
        // 2001 paths: the largest two (0.1 %, rounded down) are left out.
        path(&mut m, 1.0, [0.0, 0.0, 0.0, 1e6], [1, 0, 0, 0]);
        path(&mut m, 1.0, [0.0, 0.0, 0.0, 1e6], [1, 0, 0, 0]);
        assert_eq!(m.gains().unwrap(), [1.0; DEPTH_BINS + 1]);
        // With fewer than 1000 paths nothing is dropped.
        let mut m = DepthModel::default();
        path(&mut m, 1.0, [0.0; DEPTH_BINS], [1, 0, 0, 0]);
        path(&mut m, 1.0, [0.0, 0.0, 0.0, 1.0], [1, 0, 0, 0]);
        assert!(m.gains().unwrap()[DEPTH_BINS] > 1.0);
    }

    #[test]
    fn no_gain_chooses_no_guiding_and_a_cheap_gain_guides() {
        let flat = [1.0; DEPTH_BINS + 1];
        let n = [0.0, 1.0, 1.8, 2.4, 3.0];
        assert_eq!(choose(&flat, &n, 0.3).0, GuideDepth::Below(0));
        // Gain only at the first vertex: guide it alone.
        let first = [1.0, 1.5, 1.5, 1.5, 1.5];
        assert_eq!(choose(&first, &n, 0.3).0, GuideDepth::Below(1));
        // Gain growing with depth, free vertices: every depth.
        let growing = [1.0, 1.5, 2.0, 2.5, 3.0];
        assert_eq!(choose(&growing, &n, 0.0).0, GuideDepth::Every);
        let (_, e) = choose(&growing, &n, 0.5);
        assert!((e[4] - 3.0 / 2.5).abs() < 1e-12, "{e:?}");
        // A gain within the margin does not guide.
        let marginal = [1.0, 1.04, 1.04, 1.04, 1.04];
        assert_eq!(choose(&marginal, &n, 0.0).0, GuideDepth::Below(0));
        let enough = [1.0, 1.06, 1.06, 1.06, 1.06];
        assert_eq!(choose(&enough, &n, 0.0).0, GuideDepth::Below(1));
    }

    #[test]
    fn a_guided_vertex_costs_the_time_it_adds() {
        assert_eq!(vertex_cost(3.0, 2.0, 2.0), Some(0.25));
        // Faster guided passes (timing noise) cost nothing, not less.
        assert_eq!(vertex_cost(1.9, 2.0, 2.0), Some(0.0));
        assert_eq!(vertex_cost(3.0, 0.0, 2.0), None);
        assert_eq!(vertex_cost(3.0, 2.0, 0.0), None);
    }
}
