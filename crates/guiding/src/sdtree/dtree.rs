//! The D-tree: a quadtree over the full sphere of directions (PPG's `QuadTreeNode` / `DTree`).
//!
//! Directions live on the unit square through the cylindrical equal-area map
//! `x = (cos θ + 1)/2`, `y = φ/(2π)`; a square density `q` is the solid-angle density `q/(4π)`.
//! Node `i`'s quadrant `c ∈ 0..4` is the half `c & 1` along x and `c >> 1 & 1` along y; child
//! index 0 means "leaf" (the root, index 0, is nobody's child). Children always have larger
//! indices than their parent, so [`DTree::build`] is a single reverse sweep.

use super::DirectionalFilter;
use std::f64::consts::PI;

const INV_4PI: f64 = 1.0 / (4.0 * PI);
/// Largest f64 below 1: keeps rescaled uniform numbers in [0, 1).
const ONE_MINUS_EPS: f64 = 1.0 - f64::EPSILON / 2.0;

/// One quadtree node: the sums of its four quadrants and their children (0 = leaf).
///
/// PPG stores 16-bit child indices (a tree has at most 65 536 nodes); so do we.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct QNode {
    pub(crate) sum: [f32; 4],
    pub(crate) child: [u16; 4],
}

impl QNode {
    fn total(&self) -> f64 {
        self.sum.iter().map(|&s| s as f64).sum()
    }
}

/// One quadtree over the sphere of world directions, holding sums of irradiance estimates.
///
/// The renderer reads it ([`pdf`](DTree::pdf), [`sample`](DTree::sample)); the [`SdTree`](super::SdTree)
/// writes it.
#[derive(Clone, Debug)]
pub struct DTree {
    pub(crate) nodes: Vec<QNode>,
    /// Total of the root's sums after [`DTree::build`] (0 before).
    pub(crate) sum: f64,
    /// Sum of the statistical weights of the recorded estimates. PPG keeps an atomic float; a
    /// double here so that large sample counts stay exact (the S-tree splits on it).
    pub(crate) weight: f64,
    max_depth: u32,
}

impl Default for DTree {
    fn default() -> Self {
        DTree::new()
    }
}

/// The point of the unit square of direction `d` (PPG's `dirToCanonical`, in double precision so
/// that depth-20 leaves, 2^-20 wide, are resolved).
pub(crate) fn dir_to_canonical(d: [f32; 3]) -> [f64; 2] {
    if !(d[0].is_finite() && d[1].is_finite() && d[2].is_finite()) {
        return [0.0, 0.0];
    }
    let z = (d[2] as f64).clamp(-1.0, 1.0);
    let mut phi = (d[1] as f64).atan2(d[0] as f64);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    [(z + 1.0) * 0.5, (phi / (2.0 * PI)).clamp(0.0, 1.0)]
}

/// The direction of point `p` of the unit square (PPG's `canonicalToDir`); a unit vector.
pub(crate) fn canonical_to_dir(p: [f64; 2]) -> [f32; 3] {
    let z = (2.0 * p[0] - 1.0).clamp(-1.0, 1.0);
    let phi = 2.0 * PI * p[1];
    let s = (1.0 - z * z).max(0.0).sqrt();
    [(s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32]
}

/// The quadrant of `p` in the current node, and `p` rescaled into that quadrant (PPG's
/// `childIndex`; exact in binary floating point).
#[inline]
fn child_index(p: &mut [f64; 2]) -> usize {
    let mut res = 0;
    for (i, v) in p.iter_mut().enumerate() {
        if *v < 0.5 {
            *v *= 2.0;
        } else {
            *v = (*v - 0.5) * 2.0;
            res |= 1 << i;
        }
    }
    res
}

/// Area of the intersection of two axis-aligned squares given by origin and side.
fn overlap_area(o1: [f64; 2], s1: f64, o2: [f64; 2], s2: f64) -> f64 {
    let mut a = 1.0;
    for i in 0..2 {
        a *= ((o1[i] + s1).min(o2[i] + s2) - o1[i].max(o2[i])).max(0.0);
    }
    a
}

impl DTree {
    /// An empty tree: one root node without energy (uniform [`pdf`](DTree::pdf) and
    /// [`sample`](DTree::sample)).
    pub fn new() -> DTree {
        // PPG's constructor reports depth 0; the root is depth 1 everywhere else, so here too.
        DTree { nodes: vec![QNode::default()], sum: 0.0, weight: 0.0, max_depth: 1 }
    }

    /// Solid-angle density of [`sample`](DTree::sample) at unit direction `d` (1/(4π) when the
    /// tree holds no energy).
    pub fn pdf(&self, d: [f32; 3]) -> f32 {
        if !(self.mean() > 0.0) {
            return INV_4PI as f32;
        }
        let mut p = dir_to_canonical(d);
        let mut node = 0usize;
        let mut density = 1.0f64;
        loop {
            let n = &self.nodes[node];
            let i = child_index(&mut p);
            let s = n.sum[i] as f64;
            if !(s > 0.0) {
                return 0.0;
            }
            density *= 4.0 * s / n.total();
            if n.child[i] == 0 {
                return (density * INV_4PI) as f32;
            }
            node = n.child[i] as usize;
        }
    }

    /// Sample a unit direction from 3 uniform numbers in [0, 1).
    ///
    /// `u[0]` chooses the leaf: at every node it picks the x half, then the y half, in
    /// proportion to the quadrants' sums, and is rescaled to [0, 1) after each choice (in double
    /// precision, so that depth-20 trees keep their resolution). `u[1]`, `u[2]` place the
    /// direction uniformly in the leaf. PPG draws a fresh number per level; one rescaled number
    /// is the same distribution and keeps the sampler a function of three numbers. The sphere is
    /// sampled uniformly when the tree holds no energy.
    pub fn sample(&self, u: [f32; 3]) -> [f32; 3] {
        self.sample_descent(u).0
    }

    /// [`sample`](DTree::sample) and the [`pdf`](DTree::pdf) of the returned direction, from the
    /// same descent (bit-identical to calling `pdf`, for half the work).
    pub fn sample_with_pdf(&self, u: [f32; 3]) -> ([f32; 3], f32) {
        match self.sample_descent(u) {
            (d, Some(density)) => (d, (density * INV_4PI) as f32),
            (d, None) => (d, self.pdf(d)),
        }
    }

    /// The sampled direction and, when the descent determined it exactly, the square density of
    /// its leaf (computed as [`pdf`](DTree::pdf) does).
    fn sample_descent(&self, u: [f32; 3]) -> ([f32; 3], Option<f64>) {
        // Out-of-range numbers are clamped into [0, 1), NaN taken as 0.
        let unit = |v: f32| if v.is_nan() { 0.0 } else { (v as f64).clamp(0.0, ONE_MINUS_EPS) };
        let (u1, u2) = (unit(u[1]), unit(u[2]));
        if !(self.mean() > 0.0) {
            return (canonical_to_dir([u1, u2]), Some(1.0));
        }
        let mut s = unit(u[0]);
        let mut origin = [0.0f64; 2];
        let mut size = 1.0f64;
        let mut node = 0usize;
        // The product of the chosen quadrants' 4·sum/total, as `pdf` multiplies them; None once
        // the descent left the regular path (a broken node).
        let mut density = Some(1.0f64);
        loop {
            let n = &self.nodes[node];
            let q = n.sum.map(|v| v as f64);
            let (left, right) = (q[0] + q[2], q[1] + q[3]);
            let total = left + right;
            // Only a numerically broken node lands here (PPG: "numerical instabilities"):
            // uniform in the node's square.
            if !(total > 0.0) {
                density = None;
                break;
            }
            let mut index = 0usize;
            let boundary = left / total;
            let lower = if s < boundary {
                s /= boundary;
                q[0] / left
            } else {
                s = (s - boundary) / (1.0 - boundary);
                index |= 1;
                q[1] / right
            };
            s = s.min(ONE_MINUS_EPS);
            if s < lower {
                s /= lower;
            } else {
                s = (s - lower) / (1.0 - lower);
                index |= 2;
            }
            s = s.min(ONE_MINUS_EPS);
            size *= 0.5;
            if index & 1 != 0 {
                origin[0] += size;
            }
            if index & 2 != 0 {
                origin[1] += size;
            }
            let chosen = n.sum[index] as f64;
            density = density.filter(|_| chosen > 0.0).map(|d| d * (4.0 * chosen / n.total()));
            let c = n.child[index];
            if c == 0 {
                break;
            }
            node = c as usize;
        }
        let p = [(origin[0] + size * u1).clamp(0.0, 1.0), (origin[1] + size * u2).clamp(0.0, 1.0)];
        // Within rounding of the leaf's edge (or at a pole, or the φ seam) the f32 direction may
        // map back into a neighbouring leaf, possibly one of zero density: then move the point
        // towards the leaf's centre until it round-trips. Only a band of the order of f32
        // rounding (~1e-7 of the square) is affected; elsewhere one comparison is the cost.
        const MARGIN: f64 = 1e-6;
        let hi = [origin[0] + size, origin[1] + size];
        if (0..2).all(|i| p[i] - origin[i] >= MARGIN && hi[i] - p[i] >= MARGIN) {
            return (canonical_to_dir(p), density);
        }
        let inside = |c: [f64; 2]| (0..2).all(|i| c[i] >= origin[i] && (c[i] < hi[i] || hi[i] == 1.0));
        let centre = [origin[0] + 0.5 * size, origin[1] + 0.5 * size];
        for t in [0.0, 1.0 / 1024.0, 1.0 / 32.0] {
            let q = [p[0] + t * (centre[0] - p[0]), p[1] + t * (centre[1] - p[1])];
            let d = canonical_to_dir(q);
            if inside(dir_to_canonical(d)) {
                return (d, None);
            }
        }
        // Only a leaf narrower than f32 directions can resolve gets here.
        (canonical_to_dir(centre), None)
    }

    /// Number of quadtree nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Depth of the deepest node (the root is depth 1).
    pub fn depth(&self) -> u32 {
        self.max_depth
    }

    /// Mean radiance, `sum / (4π · statistical weight)`; 0 when nothing was recorded.
    pub fn mean(&self) -> f32 {
        if !(self.weight > 0.0) {
            return 0.0;
        }
        (self.sum * INV_4PI / self.weight) as f32
    }

    /// Sum of the statistical weights of the estimates recorded into this tree.
    pub fn statistical_weight(&self) -> f64 {
        self.weight
    }

    /// Approximate heap and inline footprint in bytes (PPG's `approxMemoryFootprint`).
    pub(crate) fn memory_bytes(&self) -> u64 {
        (self.nodes.capacity() * std::mem::size_of::<QNode>() + std::mem::size_of::<DTree>()) as u64
    }

    /// Number of quadtree levels above the leaf containing `p` (PPG's `depthAt`).
    fn depth_at(&self, mut p: [f64; 2]) -> u32 {
        let mut node = 0usize;
        let mut depth = 1;
        loop {
            let i = child_index(&mut p);
            let c = self.nodes[node].child[i];
            if c == 0 {
                return depth;
            }
            depth += 1;
            node = c as usize;
        }
    }

    /// Record an irradiance estimate at square point `p` with statistical weight `weight`
    /// (PPG's `recordIrradiance`): the weight counts if it is finite and positive, the energy
    /// `irradiance · weight` is deposited if the irradiance is also finite and positive.
    pub(crate) fn record(&mut self, p: [f64; 2], irradiance: f32, weight: f32, filter: DirectionalFilter) {
        if !(weight.is_finite() && weight > 0.0) {
            return;
        }
        self.weight += weight as f64;
        if !(irradiance.is_finite() && irradiance > 0.0) {
            return;
        }
        let value = irradiance as f64 * weight as f64;
        // Deviation: an estimate beyond f32 range would make the sums infinite and the pdf NaN.
        if !((value as f32).is_finite()) {
            return;
        }
        match filter {
            DirectionalFilter::Nearest => {
                let mut q = p;
                let mut node = 0usize;
                loop {
                    let i = child_index(&mut q);
                    let c = self.nodes[node].child[i];
                    if c == 0 {
                        self.nodes[node].sum[i] += value as f32;
                        return;
                    }
                    node = c as usize;
                }
            }
            DirectionalFilter::Box => {
                // A square the size of the leaf containing p, centred at p. As in PPG the part
                // outside the unit square (beyond the poles or the φ seam) is dropped.
                let size = 0.5f64.powi(self.depth_at(p) as i32);
                let origin = [p[0] - 0.5 * size, p[1] - 0.5 * size];
                self.record_box(0, origin, size, [0.0, 0.0], 1.0, value / (size * size));
            }
        }
    }

    /// Deposit `density ·` overlap area into every leaf overlapping the square (origin, size),
    /// below node `node` covering the square (node_origin, node_size).
    fn record_box(
        &mut self,
        node: usize,
        origin: [f64; 2],
        size: f64,
        node_origin: [f64; 2],
        node_size: f64,
        density: f64,
    ) {
        let half = 0.5 * node_size;
        for i in 0..4 {
            let mut o = node_origin;
            if i & 1 != 0 {
                o[0] += half;
            }
            if i & 2 != 0 {
                o[1] += half;
            }
            let w = overlap_area(origin, size, o, half);
            if w > 0.0 {
                let c = self.nodes[node].child[i];
                if c == 0 {
                    self.nodes[node].sum[i] += (density * w) as f32;
                } else {
                    self.record_box(c as usize, origin, size, o, half, density);
                }
            }
        }
    }

    /// Make every interior quadrant's sum the total of its child, and the tree's sum the
    /// root's total (PPG's `DTree::build`). Leaves were written by [`DTree::record`].
    pub(crate) fn build(&mut self) {
        for j in (0..self.nodes.len()).rev() {
            for i in 0..4 {
                let c = self.nodes[j].child[i] as usize;
                if c != 0 {
                    debug_assert!(c > j);
                    self.nodes[j].sum[i] = self.nodes[c].total() as f32;
                }
            }
        }
        self.sum = self.nodes[0].total();
    }

    /// Become the refined topology of `previous` with zero sums and weight (PPG's
    /// `DTree::reset`): a quadrant at node depth `depth` is subdivided when
    /// `depth < max_depth` and its share of `previous`'s energy exceeds `rho` (`4^-depth` when
    /// `previous` is empty). A quadrant that is a leaf of `previous` is refined further on a
    /// quarter of its energy per child, so one reset may add several levels.
    pub(crate) fn reset_from(&mut self, previous: &DTree, max_depth: u32, rho: f32) {
        /// Where a node's quadrant sums come from: a node of `previous`, or a new node of
        /// `self` carrying a quarter of its parent quadrant's energy.
        #[derive(Clone, Copy)]
        enum Source {
            Previous(usize),
            Own(usize),
        }
        self.nodes.clear();
        self.nodes.push(QNode::default());
        self.sum = 0.0;
        self.weight = 0.0;
        self.max_depth = 0;
        let total = previous.sum;
        let mut stack: Vec<(usize, Source, u32)> = vec![(0, Source::Previous(0), 1)];
        'outer: while let Some((index, source, depth)) = stack.pop() {
            self.max_depth = self.max_depth.max(depth);
            let src = match source {
                Source::Previous(i) => previous.nodes[i],
                Source::Own(i) => self.nodes[i],
            };
            for i in 0..4 {
                let fraction = if total > 0.0 { src.sum[i] as f64 / total } else { 0.25f64.powi(depth as i32) };
                if depth < max_depth && fraction > rho as f64 {
                    let new = self.nodes.len();
                    let child_source = match source {
                        Source::Previous(_) if src.child[i] != 0 => Source::Previous(src.child[i] as usize),
                        _ => Source::Own(new),
                    };
                    stack.push((new, child_source, depth + 1));
                    self.nodes[index].child[i] = new as u16;
                    self.nodes.push(QNode { sum: [src.sum[i] / 4.0; 4], child: [0; 4] });
                    // PPG's 16-bit limit: stop refining when the indices are exhausted.
                    if self.nodes.len() > u16::MAX as usize {
                        break 'outer;
                    }
                }
            }
        }
        for n in &mut self.nodes {
            n.sum = [0.0; 4];
        }
    }

    /// The bit patterns of everything the tree holds (for bit-identity tests).
    #[cfg(test)]
    pub(crate) fn fingerprint(&self, out: &mut Vec<u64>) {
        out.push(self.nodes.len() as u64);
        for n in &self.nodes {
            for i in 0..4 {
                out.push(n.sum[i].to_bits() as u64);
                out.push(n.child[i] as u64);
            }
        }
        out.push(self.sum.to_bits());
        out.push(self.weight.to_bits());
        out.push(self.max_depth as u64);
    }

    /// The cells (level, ix, iy) of all nodes, the root being (0, 0, 0).
    #[cfg(test)]
    pub(crate) fn node_cells(&self) -> Vec<(u32, u64, u64)> {
        let mut out = vec![];
        let mut stack = vec![(0usize, 0u32, 0u64, 0u64)];
        while let Some((node, level, ix, iy)) = stack.pop() {
            out.push((level, ix, iy));
            for i in 0..4 {
                let c = self.nodes[node].child[i];
                if c != 0 {
                    stack.push((c as usize, level + 1, 2 * ix + (i as u64 & 1), 2 * iy + (i as u64 >> 1)));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{dir, unit, vmf};
    use super::*;
    use chi2::Uniform;
    use std::collections::BTreeSet;

    /// A lobe of the training distribution: mean direction, concentration, relative weight.
    type Lobe = ([f64; 3], f64, f64);

    /// PPG's iteration on one D-tree: `cycles` times reset from the sampling tree, record `n`
    /// unit irradiance estimates at directions drawn from the lobes, build.
    fn train(lobes: &[Lobe], cycles: usize, n: usize, max_depth: u32, rho: f32, seed: u64) -> DTree {
        let mut rng = Uniform::new(seed);
        let mut sampling = DTree::new();
        let mut building = DTree::new();
        let total: f64 = lobes.iter().map(|l| l.2).sum();
        for _ in 0..cycles {
            building.reset_from(&sampling, max_depth, rho);
            for _ in 0..n {
                let mut pick = rng.next_f32() as f64 * total;
                let mut lobe = lobes[lobes.len() - 1];
                for l in lobes {
                    if pick < l.2 {
                        lobe = *l;
                        break;
                    }
                    pick -= l.2;
                }
                let d = vmf(&mut rng, unit(lobe.0), lobe.1);
                building.record(dir_to_canonical(d), 1.0, 1.0, DirectionalFilter::Nearest);
            }
            building.build();
            sampling = building.clone();
        }
        sampling
    }

    /// Two lobes near the poles, one across the φ = 0 seam and one broad lobe.
    fn refined_tree() -> DTree {
        let lobes = [
            ([0.1, 0.05, 0.99], 300.0, 1.0),
            ([0.0, -0.1, -0.99], 500.0, 0.5),
            ([1.0, 0.0, 0.1], 400.0, 1.0),
            ([-0.5, 0.6, 0.2], 5.0, 0.5),
        ];
        train(&lobes, 5, 20_000, 20, 0.01, 7)
    }

    /// Two sharp lobes: leaves down to depth ≥ 10.
    const DEEP_LOBES: [Lobe; 2] = [([0.3, -0.8, 0.2], 3.0e4, 1.0), ([1.0, 0.02, -0.3], 2.0e4, 1.0)];

    fn deep_tree() -> DTree {
        train(&DEEP_LOBES, 6, 20_000, 20, 0.01, 11)
    }

    /// One very sharp lobe (σ ≈ 3e-4 rad): leaves down to depth ≥ 15.
    const DEEPER_LOBE: [Lobe; 1] = [([-0.4, 0.5, 0.6], 1.0e7, 1.0)];

    fn deeper_tree() -> DTree {
        train(&DEEPER_LOBE, 8, 20_000, 20, 0.01, 13)
    }

    /// Number of χ² tests in this module (Šidák correction).
    const CHI2_TESTS: usize = 6;

    fn chi2_config() -> chi2::Config {
        // 64 × 32 cells: cell edges at dyadic square coordinates (φ from −π is y = 1/2).
        chi2::Config { res_x: 64, res_y: 32, sample_count: 400_000, test_count: CHI2_TESTS, ..chi2::Config::default() }
    }

    fn chi2_tree(t: &DTree) -> Result<chi2::Report, chi2::Failure> {
        let r = chi2::test_directions(&chi2_config(), |u| Some(t.sample(u)), |d| t.pdf(d) as f64);
        eprintln!("sphere: depth {} nodes {}: {r:?}", t.depth(), t.node_count());
        r
    }

    /// χ² on a window of the square around direction `mu` (half-sides `h` in square
    /// coordinates), where the sphere-wide grid is too coarse for deep leaves: samples outside
    /// the window count as missing mass, the square density is 4π × the solid-angle pdf.
    fn chi2_zoom(t: &DTree, mu: [f64; 3], h: [f64; 2]) -> Result<chi2::Report, chi2::Failure> {
        let m = unit(mu);
        let c = dir_to_canonical([m[0] as f32, m[1] as f32, m[2] as f32]);
        let (xr, yr) = ((c[0] - h[0], c[0] + h[0]), (c[1] - h[1], c[1] + h[1]));
        assert!(xr.0 >= 0.0 && xr.1 <= 1.0 && yr.0 >= 0.0 && yr.1 <= 1.0);
        let cfg = chi2::Config { res_x: 48, res_y: 48, ..chi2_config() };
        let r = chi2::test_planar(
            &cfg,
            xr,
            yr,
            |u| {
                let p = dir_to_canonical(t.sample(u)).map(|v| v as f32);
                let (x, y) = (p[0] as f64, p[1] as f64);
                (x >= xr.0 && x <= xr.1 && y >= yr.0 && y <= yr.1).then_some(p)
            },
            |p| 4.0 * PI * t.pdf(canonical_to_dir(p)) as f64,
        );
        eprintln!("zoom: depth {} nodes {}: {r:?}", t.depth(), t.node_count());
        r
    }

    #[test]
    fn sdtree_dtree_chi2_empty_is_uniform() {
        let t = DTree::new();
        assert_eq!(t.pdf([0.0, 0.0, 1.0]), (INV_4PI) as f32);
        chi2_tree(&t).unwrap_or_else(|e| panic!("{e}"));
    }

    #[test]
    fn sdtree_dtree_chi2_refined_lobes_poles_and_seam() {
        let t = refined_tree();
        assert!(t.depth() >= 6, "depth {}", t.depth());
        // The seam lobe really straddles φ = 0: energy on both sides.
        assert!(t.pdf(dir(0.1, 0.01).map(|v| v as f32)) > 1.0);
        assert!(t.pdf(dir(0.1, -0.01).map(|v| v as f32)) > 1.0);
        let r = chi2_tree(&t).unwrap_or_else(|e| panic!("{e}"));
        assert!((r.pdf_integral - 1.0).abs() < 2e-3);
    }

    #[test]
    fn sdtree_dtree_chi2_deep() {
        let t = deep_tree();
        assert!(t.depth() >= 10, "depth {}", t.depth());
        chi2_tree(&t).unwrap_or_else(|e| panic!("sphere: {e}"));
        // Zoomed on each lobe (about ±4σ): the grid cells are about 2^-13 of the square.
        for (mu, h) in [(DEEP_LOBES[0].0, [0.012, 0.004]), (DEEP_LOBES[1].0, [0.012, 0.003])] {
            let r = chi2_zoom(&t, mu, h).unwrap_or_else(|e| panic!("zoom at {mu:?}: {e}"));
            assert!(r.valid_fraction > 0.3 && r.dof > 500, "{r:?}");
        }
    }

    #[test]
    fn sdtree_dtree_chi2_deeper() {
        let t = deeper_tree();
        assert!(t.depth() >= 15, "depth {}", t.depth());
        // No sphere-wide test: the harness's adaptive Simpson cannot integrate 2^-16 leaves on
        // a 64 × 32 grid (its ∫pdf comes out 1.3 % off); the zoom resolves them.
        let r = chi2_zoom(&t, DEEPER_LOBE[0].0, [8e-4, 4e-4]).unwrap_or_else(|e| panic!("zoom: {e}"));
        assert!(r.valid_fraction > 0.9 && r.dof > 500, "{r:?}");
    }

    /// Midpoint rule on a fine grid of n × 2n cells uniform in (cos θ, φ), independent of the
    /// tree's structure; the cells overlapping the window (`mu`, half-sides in square
    /// coordinates) are split into m × m.
    fn integrate_pdf(t: &DTree, n: usize, window: Option<([f64; 3], [f64; 2], usize)>) -> f64 {
        let (nx, ny) = (n, 2 * n);
        let (hx, hy) = (1.0 / nx as f64, 1.0 / ny as f64);
        let win = window.map(|(mu, h, m)| {
            let m3 = unit(mu);
            let c = dir_to_canonical([m3[0] as f32, m3[1] as f32, m3[2] as f32]);
            ([c[0] - h[0], c[0] + h[0]], [c[1] - h[1], c[1] + h[1]], m)
        });
        // pdf at square point (x, y) = ((cos θ + 1)/2, φ/2π), through independent trigonometry.
        let f = |x: f64, y: f64| t.pdf(dir(2.0 * x - 1.0, 2.0 * PI * y).map(|v| v as f32)) as f64;
        let mut total = 0.0;
        for i in 0..nx {
            let x0 = i as f64 * hx;
            for j in 0..ny {
                let y0 = j as f64 * hy;
                let split = win.and_then(|(wx, wy, m)| {
                    (x0 < wx[1] && x0 + hx > wx[0] && y0 < wy[1] && y0 + hy > wy[0]).then_some(m)
                });
                let m = split.unwrap_or(1);
                let mut cell = 0.0;
                for a in 0..m {
                    for b in 0..m {
                        cell += f(x0 + (a as f64 + 0.5) * hx / m as f64, y0 + (b as f64 + 0.5) * hy / m as f64);
                    }
                }
                total += cell / (m * m) as f64;
            }
        }
        total * 4.0 * PI * hx * hy
    }

    #[test]
    fn sdtree_dtree_pdf_integrates_to_one() {
        for (name, t) in [("empty", DTree::new()), ("refined", refined_tree()), ("deep", deep_tree())] {
            let i = integrate_pdf(&t, 2048, None);
            assert!((i - 1.0).abs() < 1e-4, "{name}: ∫pdf = {i}");
        }
        // Depth 16 is beyond the 2^-11 grid: refine it 64 × 64 around the lobe.
        let t = deeper_tree();
        let i = integrate_pdf(&t, 1024, Some((DEEPER_LOBE[0].0, [2e-3, 1e-3], 64)));
        assert!((i - 1.0).abs() < 1e-4, "deeper: ∫pdf = {i}");
    }

    #[test]
    fn sdtree_dtree_samples_are_unit_and_finite() {
        let mut rng = Uniform::new(3);
        let edge = [0.0, 1.0 - f32::EPSILON / 2.0];
        let mut us: Vec<[f32; 3]> = (0..8).map(|i| [edge[i & 1], edge[i >> 1 & 1], edge[i >> 2 & 1]]).collect();
        us.extend([[f32::NAN; 3], [-1.0, 2.0, f32::INFINITY], [1.0, 1.0, 1.0]]);
        us.extend((0..50_000).map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()]));
        for t in [DTree::new(), refined_tree(), deep_tree(), deeper_tree()] {
            for &u in &us {
                let d = t.sample(u);
                let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                assert!(d.iter().all(|v| v.is_finite()) && (l - 1.0).abs() < 1e-5, "{u:?} -> {d:?}");
                assert!(t.pdf(d) > 0.0, "depth {}: sampled {d:?} where the pdf is 0", t.depth());
                // The fused variant returns the same direction and exactly the pdf's value.
                let (d2, pdf) = t.sample_with_pdf(u);
                assert_eq!(d2, d, "{u:?}");
                assert_eq!(pdf.to_bits(), t.pdf(d).to_bits(), "depth {}: {u:?} -> {d:?}", t.depth());
            }
        }
    }

    /// Recording L/p for directions drawn from a known p estimates the mean radiance
    /// (1/4π)∫L = 2 for L = 1 + 3 cos²θ, p = (2 + cos θ)/(8π).
    #[test]
    fn sdtree_dtree_mean_radiance_estimate() {
        let mut rng = Uniform::new(99);
        let mut sampling = DTree::new();
        let mut t = DTree::new();
        let n = 200_000;
        for cycle in 0..2 {
            t.reset_from(&sampling, 20, 0.01);
            let (mut s1, mut s2) = (0.0f64, 0.0f64);
            for _ in 0..n {
                let u = rng.next_f32() as f64;
                // Inverse CDF of the density (2 + z)/4 of z on [-1, 1].
                let z = ((1.0 + 8.0 * u).sqrt() - 2.0).clamp(-1.0, 1.0);
                let phi = 2.0 * PI * rng.next_f32() as f64;
                let d = dir(z, phi).map(|v| v as f32);
                let radiance = 1.0 + 3.0 * z * z;
                let pdf = (2.0 + z) / (8.0 * PI);
                let e = (radiance / pdf) as f32;
                s1 += e as f64;
                s2 += (e as f64) * (e as f64);
                t.record(dir_to_canonical(d), e, 1.0, DirectionalFilter::Nearest);
            }
            t.build();
            // Standard error of the mean radiance from the sample variance of the estimates.
            let var = (s2 / n as f64 - (s1 / n as f64).powi(2)) / n as f64;
            let sigma = var.sqrt() / (4.0 * PI);
            let m = t.mean() as f64;
            assert!((m - 2.0).abs() < 4.0 * sigma + 1e-5, "cycle {cycle}: mean {m} vs 2 (σ {sigma})");
            assert!(sigma < 0.01);
            // Equal to the plain average of the estimates (up to f32 summation).
            assert!((m - s1 / n as f64 / (4.0 * PI)).abs() < 1e-4 * m);
            sampling = t.clone();
        }
    }

    #[test]
    fn sdtree_dtree_box_filter_spreads_by_overlap() {
        // A uniform depth-4 topology (the reset of an empty tree): leaves of side 1/16.
        let mut t = DTree::new();
        t.reset_from(&DTree::new(), 20, 0.01);
        assert_eq!(t.depth(), 4);
        assert_eq!(t.node_count(), 1 + 4 + 16 + 64);
        let p = [0.5 + 0.3 / 16.0, 0.25 + 0.6 / 16.0];
        t.record(p, 2.0, 1.5, DirectionalFilter::Box);
        t.build();
        assert!((t.sum - 3.0).abs() < 1e-6, "deposited {}", t.sum);
        // The leaf box [p - 1/32, p + 1/32] overlaps four leaves; each gets its area share.
        let h = 1.0 / 16.0;
        let (lo, hi) = ([p[0] - h / 2.0, p[1] - h / 2.0], [p[0] + h / 2.0, p[1] + h / 2.0]);
        let mut checked = 0.0;
        for ix in 0..16 {
            for iy in 0..16 {
                let (x0, y0) = (ix as f64 * h, iy as f64 * h);
                let ox = (hi[0].min(x0 + h) - lo[0].max(x0)).max(0.0);
                let oy = (hi[1].min(y0 + h) - lo[1].max(y0)).max(0.0);
                let want = ox * oy / (h * h);
                let d = canonical_to_dir([x0 + h / 2.0, y0 + h / 2.0]);
                let got = t.pdf(d) as f64 * 4.0 * PI * h * h;
                assert!((got - want).abs() < 1e-5, "leaf ({ix},{iy}): {got} vs {want}");
                checked += want;
            }
        }
        assert!((checked - 1.0).abs() < 1e-12);
    }

    /// The expected refined topology by brute force: the energy share of every square cell from
    /// the previous tree's pdf (constant on its leaves, evaluated on the grid of its finest
    /// leaves), a cell at level l being a node iff its parent is one, l < max_depth and its
    /// share exceeds ρ.
    fn expected_cells(prev: &DTree, max_depth: u32, rho: f32) -> BTreeSet<(u32, u64, u64)> {
        let res_level = prev.depth();
        assert!(res_level <= 11, "grid too fine: {res_level}");
        let n = 1u64 << res_level;
        // Pyramid of shares, finest level first.
        let mut levels: Vec<Vec<f64>> = vec![vec![0.0; (n * n) as usize]];
        for ix in 0..n {
            for iy in 0..n {
                let c = [(ix as f64 + 0.5) / n as f64, (iy as f64 + 0.5) / n as f64];
                let pdf = prev.pdf(canonical_to_dir(c)) as f64;
                levels[0][(ix * n + iy) as usize] = pdf * 4.0 * PI / (n * n) as f64;
            }
        }
        let mut m = n;
        while m > 1 {
            let h = m / 2;
            let fine = levels.last().unwrap();
            let mut coarse = vec![0.0; (h * h) as usize];
            for ix in 0..h {
                for iy in 0..h {
                    let mut s = 0.0;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        s += fine[((2 * ix + dx) * m + 2 * iy + dy) as usize];
                    }
                    coarse[(ix * h + iy) as usize] = s;
                }
            }
            levels.push(coarse);
            m = h;
        }
        levels.reverse(); // levels[l] has 2^l × 2^l cells
        let share = |l: u32, ix: u64, iy: u64| -> f64 {
            if l <= res_level {
                levels[l as usize][(ix * (1 << l) + iy) as usize]
            } else {
                // Inside one of the previous tree's leaves: constant density.
                let k = 1u64 << l;
                let c = [(ix as f64 + 0.5) / k as f64, (iy as f64 + 0.5) / k as f64];
                prev.pdf(canonical_to_dir(c)) as f64 * 4.0 * PI / (k * k) as f64
            }
        };
        let mut out = BTreeSet::new();
        let mut stack = vec![(0u32, 0u64, 0u64)];
        while let Some((l, ix, iy)) = stack.pop() {
            out.insert((l, ix, iy));
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (cl, cx, cy) = (l + 1, 2 * ix + dx, 2 * iy + dy);
                if cl < max_depth && share(cl, cx, cy) > rho as f64 {
                    stack.push((cl, cx, cy));
                }
            }
        }
        out
    }

    #[test]
    fn sdtree_dtree_reset_refines_iff_share_exceeds_rho() {
        let lobes = [([0.2, 0.3, 0.9], 200.0, 1.0), ([-0.7, 0.1, -0.3], 50.0, 1.0)];
        let prev = train(&lobes, 3, 20_000, 20, 0.01, 5);
        assert!(prev.depth() >= 6);
        let cases =
            [(DTree::new(), 20, 0.01), (prev.clone(), 20, 0.01), (prev.clone(), 5, 0.001), (prev.clone(), 20, 0.05)];
        for (k, (p, max_depth, rho)) in cases.iter().enumerate() {
            let mut t = DTree::new();
            t.reset_from(p, *max_depth, *rho);
            let got: BTreeSet<_> = t.node_cells().into_iter().collect();
            assert_eq!(got.len(), t.node_count(), "case {k}: duplicate cells");
            let want = expected_cells(p, *max_depth, *rho);
            assert_eq!(got, want, "case {k}: topology differs from the brute force");
            assert!(t.depth() <= *max_depth, "case {k}: depth {} > {max_depth}", t.depth());
            let deepest = got.iter().map(|c| c.0 + 1).max().unwrap();
            assert_eq!(t.depth(), deepest, "case {k}");
            assert!(t.nodes.iter().all(|n| n.sum == [0.0; 4]) && t.sum == 0.0 && t.weight == 0.0);
        }
        // The max-depth case really was limited by the maximum depth.
        let mut t = DTree::new();
        t.reset_from(&prev, 5, 0.001);
        assert_eq!(t.depth(), 5);
    }
}
