//! The cache ADRRS and EARS read: an octree over the scene's bounding box whose children hold,
//! per bin of the incoming direction, statistics of the reflected-radiance estimates of the
//! branches that left a vertex there (see the module docs of [`super`]).
//!
//! The layout follows the EARS authors' octree: a node has eight children; a child is a leaf or
//! points to a node; it holds training statistics (sums, gathered while a pass renders) and
//! sampling statistics (means, read while a pass renders) for each of 4×4 direction bins.
//! [`RrsCache::learn`] adds a pass's sums, splits leaves that received more than
//! [`SPLIT_WEIGHT`] samples and keeps the sums (training goes on over all passes).
//! (The authors' nodes hold 24 MiB at most; [`MAX_NODES`] here.) A lookup
//! reads the deepest node on its way whose bin holds at least [`READ_WEIGHT`] samples (the root's
//! children always answer). That answer is found once per leaf when the cache is rebuilt, so a
//! lookup walks a compact table of child links (32 bytes a node) and reads one estimate: the
//! walk through the training nodes (11 KB each) took 14 % of an EARS render's time in cache
//! misses.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use rayon::prelude::*;

use crate::math::{Aabb, Vec3};
use crate::spectrum::Rgb;

/// Bins of the incoming direction per axis (cos θ and φ of the world direction).
pub const BINS_PER_AXIS: usize = 4;
/// Direction bins per child.
pub const BINS: usize = BINS_PER_AXIS * BINS_PER_AXIS;
// [`RrsCache::bin`] finds the φ bin as a quadrant.
const _: () = assert!(BINS_PER_AXIS == 4);
/// A leaf splits once a bin holds more samples than this (the authors' 20000).
pub const SPLIT_WEIGHT: f64 = 20_000.0;
/// A node's bin is read once it holds this many samples (the authors' 40000).
pub const READ_WEIGHT: f64 = 40_000.0;
/// Most nodes (each ≈ 13 KB; the authors cap the tree at 24 MiB).
pub const MAX_NODES: usize = 2000;

/// Sums of the estimates of one bin. An estimate is a branch's reflected radiance Lr = NEE +
/// B, where B is what the branch brought back; splitting divides the variance of B only (NEE
/// runs once per vertex), so the moments EARS reads are those of B and of its cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sums {
    /// Number of estimates.
    pub weight: f64,
    /// Σ Lr per channel.
    pub first: [f64; 3],
    /// Σ B per channel.
    pub branch_first: [f64; 3],
    /// Σ B² per channel.
    pub branch_second: [f64; 3],
    /// Σ cost of B (rays).
    pub cost: f64,
}

impl Sums {
    /// Add one estimate: reflected radiance `nee + branch`, the branch part costing `cost` rays.
    #[inline]
    pub fn add(&mut self, nee: Rgb, branch: Rgb, cost: f64) {
        let (n, b) = (nee.to_array(), branch.to_array());
        self.weight += 1.0;
        for c in 0..3 {
            let (n, b) = (n[c] as f64, b[c] as f64);
            self.first[c] += n + b;
            self.branch_first[c] += b;
            self.branch_second[c] += b * b;
        }
        self.cost += cost;
    }

    /// Add another bin's sums.
    pub fn merge(&mut self, o: &Sums) {
        self.weight += o.weight;
        for c in 0..3 {
            self.first[c] += o.first[c];
            self.branch_first[c] += o.branch_first[c];
            self.branch_second[c] += o.branch_second[c];
        }
        self.cost += o.cost;
    }
}

/// What a lookup reads: the means of one bin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    /// Mean reflected radiance L̂r.
    pub lr: Rgb,
    /// Second moment of a branch's part B over its mean cost.
    pub second_per_cost: Rgb,
    /// Variance of B over its mean cost.
    pub variance_per_cost: Rgb,
    /// Samples behind it (0: nothing known).
    pub weight: f32,
}

impl Estimate {
    /// The means of sums `s`.
    pub fn of(s: &Sums) -> Estimate {
        if s.weight <= 0.0 {
            return Estimate::default();
        }
        let n = s.weight;
        let cost = s.cost / n;
        let mean = s.first.map(|f| f / n);
        let branch = s.branch_first.map(|f| f / n);
        let second = s.branch_second.map(|q| q / n);
        let rgb = |v: [f64; 3]| Rgb::new(v[0] as f32, v[1] as f32, v[2] as f32);
        let (m, v) = if cost > 0.0 {
            (second.map(|q| q / cost), [0, 1, 2].map(|c| (second[c] - branch[c] * branch[c]).max(0.0) / cost))
        } else {
            ([0.0; 3], [0.0; 3])
        };
        Estimate { lr: rgb(mean), second_per_cost: rgb(m), variance_per_cost: rgb(v), weight: n as f32 }
    }
}

#[derive(Clone, Debug)]
struct Child {
    /// 0: a leaf; else the node it points to.
    node: u32,
    training: [Sums; BINS],
}

impl Default for Child {
    fn default() -> Self {
        Child { node: 0, training: [Sums::default(); BINS] }
    }
}

/// A child link of the lookup table: the node it points to, or (with this bit) a leaf's index
/// in the answers.
const LEAF: u32 = 1 << 31;

#[derive(Clone, Debug, Default)]
struct Node {
    children: [Child; 8],
}

/// Where a vertex's estimate is trained: a leaf child and a direction bin.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Slot(u64);

impl Slot {
    fn new(node: u32, child: usize, bin: usize) -> Slot {
        Slot(((node as u64) << 8) | ((child as u64) << 4) | bin as u64)
    }
    fn parts(self) -> (usize, usize, usize) {
        ((self.0 >> 8) as usize, ((self.0 >> 4) & 7) as usize, (self.0 & 15) as usize)
    }
}

/// The learnt cache of ADRRS and EARS.
#[derive(Clone, Debug)]
pub struct RrsCache {
    nodes: Vec<Node>,
    bounds: Aabb,
    /// Per node, its children's links (see [`LEAF`]), for lookups.
    links: Vec<[u32; 8]>,
    /// Per leaf, what a lookup there reads in each bin.
    answers: Vec<[Estimate; BINS]>,
}

/// The estimates a pass gathers in one tile: sums per slot, merged in tile order.
#[derive(Clone, Debug, Default)]
pub struct TileSums {
    sums: HashMap<Slot, Sums, BuildHasherDefault<SlotHasher>>,
    /// EARS: the estimates of the camera rays' hits, per pixel index, in the order the pixels
    /// were rendered (a pixel's samples follow one another, so a list whose last entry is
    /// extended replaces a hash map).
    pub(super) primary: Vec<(u32, Sums)>,
}

/// A hasher for slots (one u64 each, inserted at every vertex): a multiply and a fold instead
/// of SipHash, which made the insert a visible part of a vertex's cost.
#[derive(Default)]
pub struct SlotHasher(u64);

impl Hasher for SlotHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(v as u64);
    }
    fn write_u64(&mut self, v: u64) {
        let m = (self.0 ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        self.0 = m ^ (m >> 29);
    }
}

impl TileSums {
    /// Add an estimate to `slot` (see [`Sums::add`]).
    #[inline]
    pub fn add(&mut self, slot: Slot, nee: Rgb, branch: Rgb, cost: f64) {
        self.sums.entry(slot).or_default().add(nee, branch, cost);
    }

    /// Add an estimate of a camera ray's hit in pixel `pixel` (see [`Sums::add`]).
    #[inline]
    pub fn add_primary(&mut self, pixel: u32, nee: Rgb, branch: Rgb, cost: f64) {
        match self.primary.last_mut() {
            Some((last, sums)) if *last == pixel => sums.add(nee, branch, cost),
            _ => {
                let mut sums = Sums::default();
                sums.add(nee, branch, cost);
                self.primary.push((pixel, sums));
            }
        }
    }
}

impl RrsCache {
    /// An empty cache over `bounds` (cubified, so that cells are cubes).
    pub fn new(bounds: Aabb) -> RrsCache {
        let (lo, hi) = (bounds.min, bounds.max);
        let size = (hi - lo).max_element().max(1e-6);
        let centre = (lo + hi) * 0.5;
        let half = Vec3::splat(size * 0.5 * 1.001);
        RrsCache {
            nodes: vec![Node::default()],
            bounds: Aabb { min: centre - half, max: centre + half },
            links: vec![[LEAF; 8]],
            answers: vec![[Estimate::default(); BINS]],
        }
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Memory held in bytes: the training nodes, the lookup links and the leaves' answers.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        size_of::<Self>()
            + self.nodes.capacity() * size_of::<Node>()
            + self.links.capacity() * size_of::<[u32; 8]>()
            + self.answers.capacity() * size_of::<[Estimate; BINS]>()
    }

    /// The direction bin of a ray arriving along `d` (world).
    #[inline]
    pub fn bin(d: Vec3) -> usize {
        if !d.is_finite() {
            return 0;
        }
        let cos = d.z.clamp(-1.0, 1.0);
        let u = ((cos + 1.0) * 0.5 * BINS_PER_AXIS as f32) as usize;
        // Four φ bins are the quadrants of (x, y), counted anticlockwise from +x: two sign
        // tests instead of an atan2, which took 2 % of an EARS render.
        let v = match (d.y >= 0.0, d.x > 0.0, d.x < 0.0) {
            (true, true, _) => 0,
            (true, false, _) => 1,
            (false, _, true) => 2,
            (false, _, false) => 3,
        };
        u.min(BINS_PER_AXIS - 1) + v * BINS_PER_AXIS
    }

    /// The estimate at `p` for rays arriving along `d`, and the slot that trains there.
    #[inline]
    pub fn lookup(&self, p: Vec3, d: Vec3) -> (Estimate, Slot) {
        let bin = Self::bin(d);
        let size = self.bounds.max - self.bounds.min;
        let mut q = ((p - self.bounds.min) / size).clamp(Vec3::ZERO, Vec3::splat(0.999_999));
        let mut node = 0usize;
        loop {
            let mut child = 0usize;
            for axis in 0..3 {
                let bit = (q[axis] >= 0.5) as usize;
                child |= bit << axis;
                q[axis] = q[axis] * 2.0 - bit as f32;
            }
            let link = self.links[node][child];
            if link & LEAF != 0 {
                return (self.answers[(link & !LEAF) as usize][bin], Slot::new(node as u32, child, bin));
            }
            node = link as usize;
        }
    }

    /// Add the sums of a pass's tiles (in tile order), then rebuild: means from all the sums so
    /// far, and leaves that grew past [`SPLIT_WEIGHT`] split.
    pub fn learn<'a>(&mut self, tiles: impl IntoIterator<Item = &'a TileSums>) {
        let mut any = false;
        // Each tile's slots sorted in parallel, then added in tile order (the same sums at any
        // thread count).
        let tiles: Vec<&TileSums> = tiles.into_iter().collect();
        let sorted: Vec<Vec<(&Slot, &Sums)>> = tiles
            .par_iter()
            .map(|tile| {
                let mut slots: Vec<(&Slot, &Sums)> = tile.sums.iter().collect();
                slots.sort_unstable_by_key(|(s, _)| **s);
                slots
            })
            .collect();
        for slots in sorted {
            for (slot, sums) in slots {
                let (node, child, bin) = slot.parts();
                if let Some(c) = self.nodes.get_mut(node).map(|n| &mut n.children[child]) {
                    c.training[bin].merge(sums);
                    any = true;
                }
            }
        }
        if any {
            self.build(0);
            self.links = vec![[LEAF; 8]; self.nodes.len()];
            self.answers.clear();
            self.index(0, &[Estimate::default(); BINS]);
        }
    }

    /// The lookup table of the subtree of `node`, whose parent bins answer `inherited`.
    fn index(&mut self, node: usize, inherited: &[Estimate; BINS]) {
        for child in 0..8 {
            let c = &self.nodes[node].children[child];
            let mut answer = [Estimate::default(); BINS];
            for ((a, training), up) in answer.iter_mut().zip(&c.training).zip(inherited) {
                let e = Estimate::of(training);
                *a = if node == 0 || e.weight as f64 >= READ_WEIGHT { e } else { *up };
            }
            let inner = c.node as usize;
            if inner == 0 {
                self.links[node][child] = LEAF | self.answers.len() as u32;
                self.answers.push(answer);
            } else {
                self.links[node][child] = inner as u32;
                self.index(inner, &answer);
            }
        }
    }

    /// Sums of the subtree of `node` (children's sums added into interior children), and
    /// splits; returns the subtree's sums per bin.
    fn build(&mut self, node: usize) -> [Sums; BINS] {
        let mut total = [Sums::default(); BINS];
        for child in 0..8 {
            let inner = self.nodes[node].children[child].node;
            if inner != 0 {
                let sums = self.build(inner as usize);
                self.nodes[node].children[child].training = sums;
            } else {
                let heaviest = self.nodes[node].children[child].training.iter().map(|s| s.weight).fold(0.0, f64::max);
                if heaviest > SPLIT_WEIGHT && self.nodes.len() < MAX_NODES {
                    // The new leaves start empty; this child keeps its sums until they
                    // replace them at the next build.
                    self.nodes.push(Node::default());
                    self.nodes[node].children[child].node = (self.nodes.len() - 1) as u32;
                }
            }
            for (training, sum) in self.nodes[node].children[child].training.iter().zip(total.iter_mut()) {
                sum.merge(training);
            }
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> RrsCache {
        RrsCache::new(Aabb { min: Vec3::ZERO, max: Vec3::ONE })
    }

    #[test]
    fn bins_cover_the_sphere() {
        let mut seen = [false; BINS];
        for i in 0..64 {
            for j in 0..64 {
                let cos = -1.0 + 2.0 * (i as f32 + 0.5) / 64.0;
                let phi = 2.0 * std::f32::consts::PI * (j as f32 + 0.5) / 64.0;
                let s = (1.0 - cos * cos).sqrt();
                seen[RrsCache::bin(Vec3::new(s * phi.cos(), s * phi.sin(), cos))] = true;
            }
        }
        assert!(seen.iter().all(|&b| b));
        assert_eq!(RrsCache::bin(Vec3::new(f32::NAN, 0.0, 0.0)), 0);
    }

    #[test]
    fn the_phi_bins_are_quarters_of_the_angle_from_plus_x() {
        // Against φ = atan2(y, x) in [0, 2π), away from the bins' edges.
        let mut rng = guiding::SplitMix64::new(3);
        for _ in 0..100_000 {
            let cos: f64 = 2.0 * rng.next_f64() - 1.0;
            let phi = 2.0 * std::f64::consts::PI * rng.next_f64();
            let quarter = phi / (0.5 * std::f64::consts::PI);
            let band = (cos + 1.0) * 0.5 * BINS_PER_AXIS as f64;
            if (quarter - quarter.round()).abs() < 1e-4 || (band - band.round()).abs() < 1e-4 {
                continue;
            }
            let s = (1.0 - cos * cos).sqrt();
            let d = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, cos as f32);
            let u = (band as usize).min(BINS_PER_AXIS - 1);
            assert_eq!(RrsCache::bin(d) % BINS_PER_AXIS, u, "{d:?}");
            assert_eq!(RrsCache::bin(d) / BINS_PER_AXIS, quarter as usize, "{d:?}");
        }
    }

    #[test]
    fn means_moments_and_costs_are_learnt_per_bin() {
        let mut cache = cube();
        let (p, d) = (Vec3::splat(0.25), Vec3::Z);
        let (_, slot) = cache.lookup(p, d);
        let mut tile = TileSums::default();
        // Branch parts 1 and 3 at cost 2 and 4, with NEE 0.5: mean Lr 2.5; B's second moment 5,
        // variance 1, cost 3.
        tile.add(slot, Rgb::splat(0.5), Rgb::splat(1.0), 2.0);
        tile.add(slot, Rgb::splat(0.5), Rgb::splat(3.0), 4.0);
        cache.learn([&tile]);
        let (e, again) = cache.lookup(p, d);
        assert_eq!(again, slot);
        assert_eq!(e.weight, 2.0);
        assert!((e.lr.x - 2.5).abs() < 1e-6);
        assert!((e.second_per_cost.y - 5.0 / 3.0).abs() < 1e-6);
        assert!((e.variance_per_cost.z - 1.0 / 3.0).abs() < 1e-6);
        // Another bin and another child know nothing.
        assert_eq!(cache.lookup(p, -d).0.weight, 0.0);
        assert_eq!(cache.lookup(Vec3::splat(0.75), d).0.weight, 0.0);
    }

    #[test]
    fn a_pixels_camera_hits_add_up_in_one_entry() {
        let mut tile = TileSums::default();
        tile.add_primary(7, Rgb::ZERO, Rgb::splat(1.0), 2.0);
        tile.add_primary(7, Rgb::ZERO, Rgb::splat(3.0), 4.0);
        tile.add_primary(8, Rgb::ZERO, Rgb::splat(5.0), 1.0);
        assert_eq!(tile.primary.len(), 2);
        assert_eq!((tile.primary[0].0, tile.primary[0].1.weight, tile.primary[0].1.cost), (7, 2.0, 6.0));
        assert_eq!(tile.primary[0].1.branch_second[1], 10.0);
        assert_eq!((tile.primary[1].0, tile.primary[1].1.weight), (8, 1.0));
    }

    #[test]
    fn heavy_leaves_split_and_children_answer_once_they_know_enough() {
        let mut cache = cube();
        let (p, d) = (Vec3::new(0.1, 0.1, 0.1), Vec3::Z);
        let mut tile = TileSums::default();
        let (_, slot) = cache.lookup(p, d);
        for _ in 0..(SPLIT_WEIGHT as usize + 1) {
            tile.add(slot, Rgb::ZERO, Rgb::splat(1.0), 1.0);
        }
        let one_node = cache.memory_bytes();
        cache.learn([&tile]);
        assert_eq!(cache.nodes(), 2);
        // A node's training sums, links and answers: at least 8 × 16 bins of sums more.
        assert!(cache.memory_bytes() >= one_node + 8 * BINS * std::mem::size_of::<Sums>(), "{}", cache.memory_bytes());
        // The new leaf is empty: the root's child still answers.
        let (e, deeper) = cache.lookup(p, d);
        assert_ne!(deeper, slot);
        assert!((e.lr.x - 1.0).abs() < 1e-6);
        // Once the new leaf holds enough samples of another value, it answers.
        let mut tile = TileSums::default();
        for _ in 0..(READ_WEIGHT as usize) {
            tile.add(deeper, Rgb::ZERO, Rgb::splat(4.0), 1.0);
        }
        cache.learn([&tile]);
        let (e, _) = cache.lookup(p, d);
        assert!((e.lr.x - 4.0).abs() < 1e-6, "{e:?}");
    }
}
