//! The S-tree: a binary kd-tree over the cubified scene box whose leaves hold D-trees
//! (PPG's `STreeNode` / `STree` and `DTreeWrapper`).

use super::adam::Adam;
use super::dtree::{dir_to_canonical, DTree};
use super::{DirectionalFilter, FractionLoss, SdRecord};
use rayon::prelude::*;

/// Fewer records than this are applied on the calling thread (the result is the same).
const PARALLEL_MIN_RECORDS: usize = 4096;

/// A spatial node: a leaf (index = its leaf id) or an interior node split at the middle of
/// `axis` (children `index` and `index + 1`, lower half first).
#[derive(Clone, Copy, Debug)]
struct SNode {
    axis: u8,
    is_leaf: bool,
    index: u32,
}

/// What an S-tree leaf holds (PPG's `DTreeWrapper`).
#[derive(Clone, Debug, Default)]
struct Leaf {
    /// Collects this iteration's estimates.
    building: DTree,
    /// Built at the end of the previous iteration; what the renderer samples.
    sampling: DTree,
    /// The learnt BSDF sampling fraction.
    adam: Adam,
}

impl Leaf {
    /// PPG's `DTreeWrapper::record`, after the record's validity checks.
    fn apply(&mut self, rec: &SdRecord, filter: DirectionalFilter, loss: FractionLoss) {
        if !(rec.weight.is_finite() && rec.weight > 0.0 && rec.d.iter().all(|v| v.is_finite())) {
            return;
        }
        // The weight counts even without energy; the energy only if finite and positive.
        let irradiance = rec.radiance / rec.wo_pdf;
        self.building.record(dir_to_canonical(rec.d), irradiance, rec.weight, filter);
        if loss != FractionLoss::None && rec.product > 0.0 && rec.product.is_finite() {
            self.adam.optimize(rec, loss);
        }
    }
}

/// Spatial binary tree over the (cubified) scene box; each leaf holds a building and a
/// sampling [`DTree`] and an [`Adam`] optimiser of its BSDF sampling fraction.
///
/// Leaf ids (`u32`) index the leaves; they stay valid until the next
/// [`refine_and_reset`](SdTree::refine_and_reset), which may split leaves (a split leaf keeps
/// its id for its lower child, the upper child gets a new id).
#[derive(Clone, Debug)]
pub struct SdTree {
    min: [f64; 3],
    /// Side of the cube.
    side: f64,
    nodes: Vec<SNode>,
    leaves: Vec<Leaf>,
    /// Scratch of [`SdTree::record`]: record indices grouped by leaf, and group offsets.
    order: Vec<u32>,
    offsets: Vec<usize>,
    cursor: Vec<usize>,
}

/// Volume of the intersection of two boxes given by corners.
fn overlap_volume(min1: [f64; 3], max1: [f64; 3], min2: [f64; 3], max2: [f64; 3]) -> f64 {
    let mut v = 1.0;
    for i in 0..3 {
        v *= (max1[i].min(max2[i]) - min1[i].max(min2[i])).max(0.0);
    }
    v
}

impl SdTree {
    /// One leaf over the box `min`–`max` enlarged to a cube of the largest side from `min`, as
    /// PPG does. Deviation: the corners are ordered per axis first, and a degenerate or
    /// non-finite box becomes a unit cube at the finite corner (PPG would divide by zero).
    pub fn new(min: [f32; 3], max: [f32; 3]) -> SdTree {
        let mut lo = [0.0f64; 3];
        let mut side = 0.0f64;
        for i in 0..3 {
            let (a, b) = (min[i] as f64, max[i] as f64);
            lo[i] = if a.is_finite() && b.is_finite() {
                a.min(b)
            } else if a.is_finite() {
                a
            } else {
                0.0
            };
            side = side.max((b - a).abs());
        }
        if !(side.is_finite() && side > 0.0) {
            side = 1.0;
        }
        SdTree {
            min: lo,
            side,
            nodes: vec![SNode { axis: 0, is_leaf: true, index: 0 }],
            leaves: vec![Leaf::default()],
            order: vec![],
            offsets: vec![],
            cursor: vec![],
        }
    }

    /// The cube the tree covers, as (min, max) corners.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        (self.min.map(|v| v as f32), self.min.map(|v| (v + self.side) as f32))
    }

    /// Leaf containing `p` (clamped into the box) and that leaf's box size.
    pub fn leaf_at(&self, p: [f32; 3]) -> (u32, [f32; 3]) {
        let mut q = [0.0f64; 3];
        for i in 0..3 {
            let v = (p[i] as f64 - self.min[i]) / self.side;
            q[i] = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        }
        let mut size = [self.side; 3];
        let mut node = self.nodes[0];
        while !node.is_leaf {
            let a = node.axis as usize;
            size[a] *= 0.5;
            let upper = q[a] >= 0.5;
            q[a] = if upper { (q[a] - 0.5) * 2.0 } else { q[a] * 2.0 };
            node = self.nodes[node.index as usize + upper as usize];
        }
        (node.index, size.map(|v| v as f32))
    }

    /// The box (min, max corners) of every leaf, indexed by leaf id.
    pub fn leaf_boxes(&self) -> Vec<([f32; 3], [f32; 3])> {
        let mut boxes = vec![([0.0f32; 3], [0.0f32; 3]); self.leaves.len()];
        let mut stack = vec![(0usize, self.min, [self.side; 3])];
        while let Some((i, lo, size)) = stack.pop() {
            let node = self.nodes[i];
            if node.is_leaf {
                let hi: [f64; 3] = std::array::from_fn(|k| lo[k] + size[k]);
                boxes[node.index as usize] = (lo.map(|v| v as f32), hi.map(|v| v as f32));
                continue;
            }
            let a = node.axis as usize;
            let mut half = size;
            half[a] *= 0.5;
            let mut upper = lo;
            upper[a] += half[a];
            stack.push((node.index as usize, lo, half));
            stack.push((node.index as usize + 1, upper, half));
        }
        boxes
    }

    /// Box spatial filter (PPG's `EBox`): calls `f(leaf, weight)` for each leaf overlapping the
    /// box of size `size` centred at `p`, with weight = overlap volume / box volume (so the
    /// weights sum to 1 when the box lies inside the scene box, less when it sticks out).
    /// Deviation: a box of zero or non-finite volume calls `f(leaf_at(p), 1)` (PPG would divide
    /// by zero).
    pub fn splat_box(&self, p: [f32; 3], size: [f32; 3], mut f: impl FnMut(u32, f32)) {
        let volume = size.iter().map(|&s| s as f64).product::<f64>();
        if !(volume.is_finite() && volume > 0.0 && p.iter().all(|v| v.is_finite())) {
            f(self.leaf_at(p).0, 1.0);
            return;
        }
        let bmin = std::array::from_fn(|i| p[i] as f64 - 0.5 * size[i] as f64);
        let bmax = std::array::from_fn(|i| p[i] as f64 + 0.5 * size[i] as f64);
        self.splat_node(0, self.min, [self.side; 3], bmin, bmax, 1.0 / volume, &mut f);
    }

    #[allow(clippy::too_many_arguments)]
    fn splat_node(
        &self,
        node: usize,
        nmin: [f64; 3],
        nsize: [f64; 3],
        bmin: [f64; 3],
        bmax: [f64; 3],
        inv_volume: f64,
        f: &mut impl FnMut(u32, f32),
    ) {
        let nmax = std::array::from_fn(|i| nmin[i] + nsize[i]);
        let w = overlap_volume(bmin, bmax, nmin, nmax);
        if !(w > 0.0) {
            return;
        }
        let n = self.nodes[node];
        if n.is_leaf {
            f(n.index, (w * inv_volume) as f32);
            return;
        }
        let a = n.axis as usize;
        let mut half = nsize;
        half[a] *= 0.5;
        let mut upper = nmin;
        upper[a] += half[a];
        self.splat_node(n.index as usize, nmin, half, bmin, bmax, inv_volume, f);
        self.splat_node(n.index as usize + 1, upper, half, bmin, bmax, inv_volume, f);
    }

    /// The sampling tree of a leaf (what was built at the end of the previous iteration).
    pub fn sampling(&self, leaf: u32) -> &DTree {
        &self.leaves[leaf as usize].sampling
    }

    /// The learnt BSDF fraction of a leaf (logistic of its Adam variable; 0.5 initially).
    pub fn bsdf_fraction(&self, leaf: u32) -> f32 {
        self.leaves[leaf as usize].adam.fraction()
    }

    /// The Adam optimiser of a leaf's BSDF sampling fraction.
    pub fn adam(&self, leaf: u32) -> &Adam {
        &self.leaves[leaf as usize].adam
    }

    /// Apply records to the building trees, in slice order per leaf (so the result does not
    /// depend on how the caller's threads produced them, nor on how a sequence of records is
    /// split into calls). Records with weight ≤ 0, a non-finite weight or direction, or a leaf
    /// id out of range are skipped; the energy is `radiance / wo_pdf · weight` when finite and
    /// positive, the weight counts regardless (as PPG). If `loss` is not
    /// [`FractionLoss::None`] and `product > 0`, the leaf's [`Adam`] steps exactly as PPG's
    /// `optimizeBsdfSamplingFraction`. Runs in parallel over leaves; bit-identical to a serial
    /// application.
    pub fn record(&mut self, records: &[SdRecord], filter: DirectionalFilter, loss: FractionLoss) {
        let parallel = records.len() >= PARALLEL_MIN_RECORDS && self.leaves.len() > 1;
        self.record_with(records, filter, loss, parallel);
    }

    fn record_with(&mut self, records: &[SdRecord], filter: DirectionalFilter, loss: FractionLoss, parallel: bool) {
        let n = self.leaves.len();
        // Counting sort of the record indices by leaf, stable (slice order within a leaf).
        let offsets = &mut self.offsets;
        offsets.clear();
        offsets.resize(n + 1, 0);
        for r in records {
            if (r.leaf as usize) < n {
                offsets[r.leaf as usize + 1] += 1;
            }
        }
        for l in 0..n {
            offsets[l + 1] += offsets[l];
        }
        self.cursor.clear();
        self.cursor.extend_from_slice(&offsets[..n]);
        self.order.clear();
        self.order.resize(offsets[n], 0);
        for (i, r) in records.iter().enumerate() {
            let l = r.leaf as usize;
            if l < n {
                self.order[self.cursor[l]] = i as u32;
                self.cursor[l] += 1;
            }
        }
        let (order, offsets) = (&self.order, &self.offsets);
        let apply = |(l, leaf): (usize, &mut Leaf)| {
            for &i in &order[offsets[l]..offsets[l + 1]] {
                leaf.apply(&records[i as usize], filter, loss);
            }
        };
        if parallel {
            self.leaves.par_iter_mut().enumerate().for_each(apply);
        } else {
            self.leaves.iter_mut().enumerate().for_each(apply);
        }
    }

    /// End of an iteration: every leaf's sampling tree becomes its (built) building tree
    /// (PPG's `buildSDTree`).
    pub fn build(&mut self) {
        self.leaves.par_iter_mut().for_each(|l| {
            l.building.build();
            l.sampling.clone_from(&l.building);
        });
    }

    /// Start of an iteration (PPG's `resetSDTree`): split leaves whose building statistical
    /// weight exceeds `spatial_threshold` (the caller passes `c·sqrt(2^k · spp_per_pass / 4)`),
    /// then reset every building tree to the refined topology of its sampling tree (`max_depth`,
    /// `rho`) with zero sums.
    ///
    /// A split halves the box along the node's axis (x, y, z cyclically with depth) and copies
    /// the leaf's trees and optimiser into both children with half the building weight; the
    /// children split again while they still exceed the threshold. A threshold that is not
    /// positive splits nothing (deviation: PPG would split until the weight underflows).
    pub fn refine_and_reset(&mut self, spatial_threshold: f64, max_depth: u32, rho: f32) {
        self.refine(spatial_threshold);
        self.leaves.par_iter_mut().for_each(|l| {
            let Leaf { building, sampling, .. } = l;
            building.reset_from(sampling, max_depth, rho);
        });
    }

    /// PPG's `STree::refine` without the memory cap.
    fn refine(&mut self, threshold: f64) {
        if !(threshold > 0.0) {
            return;
        }
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let n = self.nodes[i];
            if n.is_leaf && self.leaves[n.index as usize].building.weight > threshold {
                self.subdivide(i);
            }
            let n = self.nodes[i];
            if !n.is_leaf {
                stack.push(n.index as usize);
                stack.push(n.index as usize + 1);
            }
        }
    }

    /// PPG's `STree::subdivide`: the leaf's content goes to both children with half the
    /// building weight; the lower child keeps the leaf id.
    fn subdivide(&mut self, node: usize) {
        let n = self.nodes[node];
        let (lower_id, upper_id) = (n.index, self.leaves.len() as u32);
        let leaf = &mut self.leaves[lower_id as usize];
        leaf.building.weight *= 0.5;
        let copy = leaf.clone();
        self.leaves.push(copy);
        let axis = (n.axis + 1) % 3;
        let first = self.nodes.len() as u32;
        self.nodes.push(SNode { axis, is_leaf: true, index: lower_id });
        self.nodes.push(SNode { axis, is_leaf: true, index: upper_id });
        self.nodes[node] = SNode { axis: n.axis, is_leaf: false, index: first };
    }

    /// Number of leaves.
    pub fn leaf_count(&self) -> usize {
        self.leaves.len()
    }

    /// Number of spatial nodes (interior and leaves).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Approximate footprint of all trees in bytes.
    pub fn memory_bytes(&self) -> u64 {
        let leaves: u64 = self
            .leaves
            .iter()
            .map(|l| l.building.memory_bytes() + l.sampling.memory_bytes() + std::mem::size_of::<Adam>() as u64)
            .sum();
        leaves
            + (self.nodes.capacity() * std::mem::size_of::<SNode>()) as u64
            + ((self.order.capacity() * 4 + (self.offsets.capacity() + self.cursor.capacity()) * 8) as u64)
            + std::mem::size_of::<SdTree>() as u64
    }

    /// The bit patterns of all leaves' trees and optimisers (for bit-identity tests).
    #[cfg(test)]
    fn fingerprint(&self) -> Vec<u64> {
        let mut out = vec![];
        for l in &self.leaves {
            l.building.fingerprint(&mut out);
            l.sampling.fingerprint(&mut out);
            out.push(l.adam.variable().to_bits() as u64);
            out.push(l.adam.steps());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::vmf;
    use super::*;
    use chi2::Uniform;

    fn rec(leaf: u32, d: [f32; 3], radiance: f32, weight: f32) -> SdRecord {
        SdRecord { leaf, d, radiance, wo_pdf: 0.25, bsdf_pdf: 0.3, dtree_pdf: 0.1, product: radiance * 0.5, weight }
    }

    /// A tree split a few times by weight (threshold 1000 on 4000-ish weights per leaf).
    fn split_tree() -> SdTree {
        let mut t = SdTree::new([-1.0, -2.0, 0.0], [3.0, 1.0, 1.0]);
        let mut rng = Uniform::new(1);
        for _ in 0..3 {
            t.refine_and_reset(1000.0, 20, 0.01);
            let recs: Vec<SdRecord> = (0..8000)
                .map(|_| {
                    let p = [rng.next_f32() * 4.0 - 1.0, rng.next_f32() * 4.0 - 2.0, rng.next_f32() * 4.0];
                    let d = vmf(&mut rng, [0.0, 0.6, 0.8], 30.0);
                    rec(t.leaf_at(p).0, d, 1.0, 1.0)
                })
                .collect();
            t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
            t.build();
        }
        t.refine_and_reset(1000.0, 20, 0.01);
        t
    }

    #[test]
    fn sdtree_stree_cube_and_leaf_at_clamps() {
        let t = SdTree::new([-1.0, -2.0, 0.0], [3.0, 1.0, 1.0]);
        assert_eq!(t.bounds(), ([-1.0, -2.0, 0.0], [3.0, 2.0, 4.0]));
        assert_eq!(t.leaf_at([0.0, 0.0, 0.0]), (0, [4.0; 3]));
        let t = split_tree();
        assert!(t.leaf_count() >= 8, "{} leaves", t.leaf_count());
        for p in [[-100.0, 0.5, 0.5], [0.5, 50.0, -7.0], [f32::INFINITY, f32::NEG_INFINITY, 2.0], [f32::NAN, 0.0, 1.0]]
        {
            let c = std::array::from_fn(|i| {
                let v = if p[i].is_nan() { -1e30 } else { p[i] };
                v.clamp(t.bounds().0[i], t.bounds().1[i])
            });
            assert_eq!(t.leaf_at(p), t.leaf_at(c), "{p:?} vs clamped {c:?}");
        }
        // The corners map to distinct leaves of the right size.
        let (a, sa) = t.leaf_at([-1.0, -2.0, 0.0]);
        let (b, sb) = t.leaf_at([3.0, 2.0, 4.0]);
        assert_ne!(a, b);
        assert!(sa.iter().chain(&sb).all(|&s| s > 0.0 && s <= 4.0));
    }

    #[test]
    fn sdtree_stree_split_iff_weight_exceeds_threshold() {
        // One leaf of weight 10: threshold 3 splits it (5 > 3) and its children (2.5 ≤ 3 stop)
        // into 4 leaves; threshold 2.4 goes one level deeper; threshold 10 splits nothing.
        for (threshold, leaves, size) in [(3.0, 4, [0.5, 0.5, 1.0]), (2.4, 8, [0.5, 0.5, 0.5]), (10.0, 1, [1.0; 3])] {
            let mut t = SdTree::new([0.0; 3], [1.0; 3]);
            let recs: Vec<_> = (0..10).map(|_| rec(0, [0.0, 0.0, 1.0], 1.0, 1.0)).collect();
            t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
            t.build();
            assert_eq!(t.leaves[0].building.weight, 10.0);
            t.refine(threshold);
            assert_eq!(t.leaf_count(), leaves, "threshold {threshold}");
            assert_eq!(t.node_count(), 2 * leaves - 1);
            let w = 10.0 / leaves as f64;
            for l in &t.leaves {
                assert_eq!(l.building.weight, w, "children get half the weight per split");
                assert!(w <= threshold || leaves == 1);
                // The sampling tree is copied into both children.
                assert_eq!(l.sampling.mean(), t.leaves[0].sampling.mean());
                assert_eq!(l.sampling.node_count(), t.leaves[0].sampling.node_count());
            }
            // Axes cycle x → y → z: sizes of every leaf, and all eight octants are distinct.
            for c in 0..8 {
                let p =
                    [0.25 + 0.5 * (c & 1) as f32, 0.25 + 0.5 * (c >> 1 & 1) as f32, 0.25 + 0.5 * (c >> 2 & 1) as f32];
                assert_eq!(t.leaf_at(p).1, size, "threshold {threshold}");
            }
        }
        // Splits follow weight: after another round only the heavy half splits further.
        let mut t = SdTree::new([0.0; 3], [1.0; 3]);
        let mut recs: Vec<_> = (0..10).map(|_| rec(0, [0.0, 0.0, 1.0], 1.0, 1.0)).collect();
        t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
        t.refine_and_reset(6.0, 20, 0.01); // 10 → 5 + 5
        assert_eq!(t.leaf_count(), 2);
        assert!(t.leaves.iter().all(|l| l.building.weight == 0.0), "reset zeroes the weights");
        let heavy = t.leaf_at([0.75, 0.5, 0.5]).0;
        recs.iter_mut().for_each(|r| r.leaf = heavy);
        t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
        t.refine_and_reset(6.0, 20, 0.01);
        assert_eq!(t.leaf_count(), 3);
        assert_eq!(t.leaf_at([0.25, 0.5, 0.5]).1, [0.5, 1.0, 1.0]);
        assert_eq!(t.leaf_at([0.75, 0.25, 0.5]).1, [0.5, 0.5, 1.0]);
        assert_eq!(t.leaf_at([0.75, 0.75, 0.5]).1, [0.5, 0.5, 1.0]);
        t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
        t.refine_and_reset(0.0, 20, 0.01);
        assert_eq!(t.leaf_count(), 3, "a threshold of 0 splits nothing");
    }

    #[test]
    fn sdtree_stree_splat_box_weights() {
        let t = split_tree();
        let mut rng = Uniform::new(4);
        let (lo, hi) = t.bounds();
        for _ in 0..200 {
            let p: [f32; 3] = std::array::from_fn(|i| lo[i] + (0.1 + 0.8 * rng.next_f32()) * (hi[i] - lo[i]));
            let (leaf, size) = t.leaf_at(p);
            let size = size.map(|s| s.min(0.4));
            let mut sum = 0.0f64;
            let mut hit_own = false;
            let mut seen = vec![];
            t.splat_box(p, size, |l, w| {
                assert!(w > 0.0 && w <= 1.0);
                assert!(!seen.contains(&l), "leaf {l} twice");
                seen.push(l);
                sum += w as f64;
                hit_own |= l == leaf;
            });
            assert!((sum - 1.0).abs() < 1e-5, "weights sum to {sum}");
            assert!(hit_own);
        }
        // A box half outside the scene box keeps half its weight; a degenerate box is nearest.
        let mut sum = 0.0;
        t.splat_box([lo[0], 0.0, 2.0], [0.2; 3], |_, w| sum += w as f64);
        assert!((sum - 0.5).abs() < 1e-5, "{sum}");
        let mut calls = vec![];
        t.splat_box([0.3, 0.1, 1.0], [0.0; 3], |l, w| calls.push((l, w)));
        assert_eq!(calls, vec![(t.leaf_at([0.3, 0.1, 1.0]).0, 1.0)]);
    }

    fn random_records(t: &SdTree, n: usize, seed: u64) -> Vec<SdRecord> {
        let mut rng = Uniform::new(seed);
        let (lo, hi) = t.bounds();
        (0..n)
            .map(|i| {
                let p: [f32; 3] = std::array::from_fn(|k| lo[k] + rng.next_f32() * (hi[k] - lo[k]));
                let d = vmf(&mut rng, [0.3, -0.4, 0.7], 20.0);
                let mut r = rec(t.leaf_at(p).0, d, 0.1 + 10.0 * rng.next_f32(), 0.25 + rng.next_f32());
                r.wo_pdf = 0.05 + rng.next_f32();
                r.bsdf_pdf = rng.next_f32();
                r.dtree_pdf = rng.next_f32();
                if i % 97 == 0 {
                    r.weight = 0.0; // skipped
                }
                if i % 89 == 0 {
                    r.radiance = f32::NAN; // weight only
                }
                r
            })
            .collect()
    }

    #[test]
    fn sdtree_stree_record_is_order_deterministic() {
        let base = split_tree();
        let recs = random_records(&base, 30_000, 9);
        for (filter, loss) in [
            (DirectionalFilter::Nearest, FractionLoss::Kl),
            (DirectionalFilter::Box, FractionLoss::Variance),
            (DirectionalFilter::Box, FractionLoss::None),
        ] {
            let mut one = base.clone();
            one.record(&recs, filter, loss);
            let mut chunks = base.clone();
            for c in recs.chunks(7_000) {
                chunks.record(c, filter, loss);
            }
            let mut serial = base.clone();
            serial.record_with(&recs, filter, loss, false);
            let mut parallel = base.clone();
            parallel.record_with(&recs, filter, loss, true);
            // Parallel on several threads explicitly.
            let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
            let mut pooled = base.clone();
            pool.install(|| pooled.record_with(&recs, filter, loss, true));
            let f = one.fingerprint();
            assert!(f != base.fingerprint(), "records changed nothing");
            assert!(f == chunks.fingerprint(), "{filter:?}/{loss:?}: one call vs chunks");
            assert!(f == serial.fingerprint(), "{filter:?}/{loss:?}: vs serial");
            assert!(f == parallel.fingerprint(), "{filter:?}/{loss:?}: vs parallel");
            assert!(f == pooled.fingerprint(), "{filter:?}/{loss:?}: vs 3 threads");
            if loss != FractionLoss::None {
                assert!((0..one.leaf_count() as u32).any(|l| one.bsdf_fraction(l) != 0.5));
            } else {
                assert!((0..one.leaf_count() as u32).all(|l| one.bsdf_fraction(l) == 0.5));
            }
        }
        // A permutation across leaves but not within them gives the same trees too.
        let mut sorted = recs.clone();
        sorted.sort_by_key(|r| std::cmp::Reverse(r.leaf));
        let (mut a, mut b) = (base.clone(), base.clone());
        a.record(&recs, DirectionalFilter::Nearest, FractionLoss::Kl);
        b.record(&sorted, DirectionalFilter::Nearest, FractionLoss::Kl);
        assert!(a.fingerprint() == b.fingerprint());
    }

    /// The full pipeline: records of L/p through SdRecord, build, the sampling tree's mean is the
    /// known mean radiance (1/4π)∫L = 2 for L = 1 + 3 cos²θ, sampled uniformly (p = 1/4π), on a
    /// tree split into several leaves; skipped records do not count.
    #[test]
    fn sdtree_stree_mean_radiance_through_records() {
        let mut t = SdTree::new([0.0; 3], [1.0; 3]);
        let mut rng = Uniform::new(5);
        let n = 100_000;
        let mut recs = Vec::with_capacity(n + 2);
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let z = 2.0 * rng.next_f32() as f64 - 1.0;
            let phi = 2.0 * std::f64::consts::PI * rng.next_f32() as f64;
            let s = (1.0 - z * z).sqrt();
            let d = [(s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32];
            let l = (1.0 + 3.0 * z * z) as f32;
            let mut r = rec(0, d, l, 1.0);
            r.wo_pdf = (0.25 / std::f64::consts::PI) as f32;
            let e = (l / r.wo_pdf) as f64;
            s1 += e;
            s2 += e * e;
            recs.push(r);
        }
        recs.push(rec(0, [0.0, 0.0, 1.0], 1e9, -1.0));
        recs.push(rec(0, [f32::NAN, 0.0, 1.0], 1e9, 1.0));
        t.refine_and_reset(1e9, 20, 0.01);
        t.record(&recs, DirectionalFilter::Nearest, FractionLoss::None);
        t.build();
        let m = t.sampling(0).mean() as f64;
        let sigma = ((s2 / n as f64 - (s1 / n as f64).powi(2)) / n as f64).sqrt() / (4.0 * std::f64::consts::PI);
        assert_eq!(t.sampling(0).statistical_weight(), n as f64);
        assert!((m - 2.0).abs() < 4.0 * sigma, "mean {m} vs 2 (σ {sigma})");
        assert!(sigma < 0.01);
    }

    #[test]
    fn sdtree_stree_memory_and_counts() {
        let t = split_tree();
        let nodes: usize = t.leaves.iter().map(|l| l.sampling.node_count() + l.building.node_count()).sum();
        assert!(t.memory_bytes() >= (nodes * 24) as u64);
        assert_eq!(t.node_count(), 2 * t.leaf_count() - 1);
    }
}
